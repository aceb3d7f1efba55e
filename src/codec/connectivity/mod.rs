//! Edgebreaker (CLERS) connectivity coding.
