//! coddyac: clustered Coddyac compression of animated triangle meshes in glTF,
//! with the mesh deblocking post-process of Rus and Váša (GRAPP 2012).
//!
//! Data flows one way: glTF (or OBJ/PLY) → [`animation::Animation`] → [`codec`] →
//! bytes in the `CODDYAC_mesh_animation_compression` glTF extension → [`codec`] →
//! frames and cluster labels → [`deblock`] → glTF.
//!
//! See ARCHITECTURE.md for a map of the code and its invariants.
//!
//! ```
//! use coddyac::codec::{self, Params};
//! let anim = coddyac::samples::generate("bending_tube").unwrap();
//! let stream = codec::encode(&anim, &Params::default()).unwrap();
//! let decoded = codec::decode(&stream).unwrap();
//! assert_eq!(decoded.animation.frame_count, anim.frame_count);
//! assert!(coddyac::metrics::kg(&anim, &decoded.animation).unwrap() < 1.0);
//! ```
#![forbid(unsafe_code)]

pub mod animation;
pub mod bench;
pub mod codec;
pub mod compare;
pub mod deblock;
pub mod gltf;
pub mod metrics;
pub mod pipeline;
#[cfg(feature = "tool")]
pub mod render;
pub mod samples;
pub mod seq;

pub use animation::{Animation, Welding};
