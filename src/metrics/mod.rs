//! Error measures: KG, STED, vertex errors, bpfv.
