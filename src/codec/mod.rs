//! The clustered Coddyac codec. Works on [`crate::animation::Animation`] and on bytes;
//! knows nothing of glTF or files.

pub mod connectivity;
pub mod entropy;
