//! Plain per-vertex position errors.

use rayon::prelude::*;

use super::{check_pair, dist2, MetricsError};
use crate::animation::Animation;

/// Euclidean distance between original and decoded position, over all vertex-frames.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct VertexError {
    /// The largest distance.
    pub max: f64,
    /// The root of the mean squared distance.
    pub rms: f64,
}

/// Max and RMS of the per vertex-frame Euclidean distance (in the animation's units).
pub fn vertex_error(original: &Animation, decoded: &Animation) -> Result<VertexError, MetricsError> {
    check_pair(original, decoded)?;
    let per_frame: Vec<(f64, f64)> =
        (0..original.frame_count).into_par_iter().map(|f| frame_terms(original.frame(f), decoded.frame(f))).collect();
    let (max2, sum2) = per_frame.iter().fold((0.0f64, 0.0f64), |(m, s), &(fm, fs)| (m.max(fm), s + fs));
    Ok(from_sums(max2, sum2, original.vertex_count * original.frame_count))
}

/// One frame's largest and summed squared distances.
pub(crate) fn frame_terms(a: &[f32], b: &[f32]) -> (f64, f64) {
    a.chunks_exact(3).zip(b.chunks_exact(3)).fold((0.0f64, 0.0f64), |(mx, s), (p, q)| {
        let d2 = dist2(p, q);
        (mx.max(d2), s + d2)
    })
}

/// The errors from the frames' terms reduced in order, over `n` vertex-frames.
pub(crate) fn from_sums(max2: f64, sum2: f64, n: usize) -> VertexError {
    let rms = if n == 0 { 0.0 } else { (sum2 / n as f64).sqrt() };
    VertexError { max: max2.sqrt(), rms }
}
