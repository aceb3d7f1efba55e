//! coddyac: clustered Coddyac compression of animated triangle meshes in glTF,
//! with the mesh deblocking post-process of Rus and Váša (GRAPP 2012).
//!
//! Data flows one way: glTF (or OBJ/PLY) → [`animation::Animation`] → [`codec`] →
//! bytes in the `CODDYAC_mesh_animation_compression` glTF extension → [`codec`] →
//! frames and cluster labels → [`deblock`] → glTF.
//!
//! See ARCHITECTURE.md for a map of the code and its invariants.
#![forbid(unsafe_code)]

pub mod animation;
pub mod codec;
pub mod compare;
pub mod deblock;
pub mod gltf;
pub mod metrics;
pub mod pipeline;
pub mod render;
pub mod samples;
pub mod seq;

pub use animation::{Animation, Welding};
