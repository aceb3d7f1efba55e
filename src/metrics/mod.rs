//! Error measures: KG, STED, vertex errors, bpfv.
//!
//! Definitions follow `shared/docs/metrics.md` exactly. All sums are accumulated in
//! f64; work is parallelised over frames and per-frame sums are reduced in frame order,
//! so results do not depend on the number of threads.

mod diameter;
mod frames;
mod kg;
mod rate;
mod sted;
mod vertex_error;

pub use diameter::diameter;
pub use frames::{FrameByFrame, Measures};
pub use kg::kg;
pub use rate::bpfv;
pub use sted::{sted, Sted, StedContext, StedParams};
pub use vertex_error::{vertex_error, VertexError};

use crate::animation::{Animation, ModelError};

/// Why a measure could not be computed.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum MetricsError {
    #[error("the {which} animation is malformed: {source}")]
    Invalid {
        which: &'static str,
        #[source]
        source: ModelError,
    },
    #[error("vertex counts differ: original has {original}, decoded has {decoded}")]
    VertexCountMismatch { original: usize, decoded: usize },
    #[error("frame counts differ: original has {original}, decoded has {decoded}")]
    FrameCountMismatch { original: usize, decoded: usize },
    #[error("triangle sets differ: original has {original} triangles, decoded has {decoded}; first difference at sorted triangle {first_difference}")]
    TriangleMismatch { original: usize, decoded: usize, first_difference: usize },
    #[error("decoded positions hold {found} floats, expected {expected}")]
    PositionCount { found: usize, expected: usize },
    #[error("frame {frame} is out of range (the animation has {frames} frames; temporal terms start at frame 1)")]
    FrameOutOfRange { frame: usize, frames: usize },
    #[error("decoded positions contain a non-finite value at float {index}")]
    NotFinite { index: usize },
    #[error("the original animation has no vertices")]
    NoVertices,
    #[error("the original's frame 0 has zero extent (all vertices coincide), so STED cannot be normalised")]
    ZeroDiameter,
    #[error("the original has zero spread about its per-frame centroids, so KG is undefined")]
    ZeroKgDenominator,
    #[error("invalid STED parameter: {0}")]
    InvalidParams(String),
}

/// Checks that both animations are well formed and have the same V, F and triangle list.
/// Triangles rotated to start at their smallest index, sorted.
fn canonical(tris: &[[u32; 3]]) -> Vec<[u32; 3]> {
    let mut v: Vec<[u32; 3]> = tris
        .iter()
        .map(|t| {
            let r = (0..3).min_by_key(|&r| t[r]).unwrap_or(0);
            [t[r], t[(r + 1) % 3], t[(r + 2) % 3]]
        })
        .collect();
    v.sort_unstable();
    v
}

pub(crate) fn check_pair(original: &Animation, decoded: &Animation) -> Result<(), MetricsError> {
    original.validate().map_err(|source| MetricsError::Invalid { which: "original", source })?;
    decoded.validate().map_err(|source| MetricsError::Invalid { which: "decoded", source })?;
    check_shape(original, decoded)
}

/// The V, F and triangle checks of [`check_pair`], without reading `decoded`'s positions.
pub(crate) fn check_shape(original: &Animation, decoded: &Animation) -> Result<(), MetricsError> {
    if original.vertex_count != decoded.vertex_count {
        return Err(MetricsError::VertexCountMismatch {
            original: original.vertex_count,
            decoded: decoded.vertex_count,
        });
    }
    if original.frame_count != decoded.frame_count {
        return Err(MetricsError::FrameCountMismatch { original: original.frame_count, decoded: decoded.frame_count });
    }
    // The same set of triangles (each up to rotation) in any order: codecs reorder them.
    if original.triangles != decoded.triangles && canonical(&original.triangles) != canonical(&decoded.triangles) {
        let (a, b) = (canonical(&original.triangles), canonical(&decoded.triangles));
        let first_difference = a.iter().zip(&b).position(|(x, y)| x != y).unwrap_or(a.len().min(b.len()));
        return Err(MetricsError::TriangleMismatch {
            original: original.triangles.len(),
            decoded: decoded.triangles.len(),
            first_difference,
        });
    }
    Ok(())
}

#[inline]
pub(crate) fn dist2(a: &[f32], b: &[f32]) -> f64 {
    let dx = a[0] as f64 - b[0] as f64;
    let dy = a[1] as f64 - b[1] as f64;
    let dz = a[2] as f64 - b[2] as f64;
    dx * dx + dy * dy + dz * dz
}
