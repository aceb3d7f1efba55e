//! The KG error of Karni and Gotsman.

use rayon::prelude::*;

use super::{check_pair, dist2, MetricsError};
use crate::animation::Animation;

/// `KG = 100 · ‖A − Ã‖_F / ‖A − E(A)‖_F`, where E(A) holds, for every vertex of frame f,
/// the centroid of frame f of the original (not the per-vertex mean over time).
pub fn kg(original: &Animation, decoded: &Animation) -> Result<f64, MetricsError> {
    check_pair(original, decoded)?;
    if original.vertex_count == 0 {
        return Err(MetricsError::NoVertices);
    }
    let per_frame: Vec<(f64, f64)> =
        (0..original.frame_count).into_par_iter().map(|f| frame_terms(original.frame(f), decoded.frame(f))).collect();
    let (num, den) = per_frame.iter().fold((0.0, 0.0), |(n, d), &(fnum, fden)| (n + fnum, d + fden));
    from_sums(num, den)
}

/// One frame's share of KG's squared norms: ‖A_f − Ã_f‖² and ‖A_f − E(A)_f‖².
pub(crate) fn frame_terms(a: &[f32], b: &[f32]) -> (f64, f64) {
    let v = (a.len() / 3) as f64;
    let mut centroid = [0.0f64; 3];
    for p in a.chunks_exact(3) {
        for c in 0..3 {
            centroid[c] += p[c] as f64;
        }
    }
    centroid.iter_mut().for_each(|c| *c /= v);
    let mut num = 0.0;
    let mut den = 0.0;
    for (p, q) in a.chunks_exact(3).zip(b.chunks_exact(3)) {
        num += dist2(p, q);
        den += (0..3).map(|c| (p[c] as f64 - centroid[c]).powi(2)).sum::<f64>();
    }
    (num, den)
}

/// KG from the squared norms summed over the frames in order.
pub(crate) fn from_sums(num: f64, den: f64) -> Result<f64, MetricsError> {
    if den == 0.0 {
        return Err(MetricsError::ZeroKgDenominator);
    }
    Ok(100.0 * num.sqrt() / den.sqrt())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::animation::Source;

    fn anim(positions: Vec<f32>, v: usize) -> Animation {
        let f = positions.len() / 3 / v;
        Animation {
            vertex_count: v,
            frame_count: f,
            positions,
            triangles: vec![],
            times: (0..f).map(|i| i as f32).collect(),
            source: Source::default(),
        }
    }

    #[test]
    fn identical_is_zero() {
        let a = anim(vec![0., 0., 0., 1., 2., 3., 5., 5., 5., 1., 1., 1.], 2);
        assert_eq!(kg(&a, &a).unwrap(), 0.0);
    }

    #[test]
    fn hand_computed_case() {
        // Two vertices, two frames.
        // Frame 0: (0,0,0), (2,0,0): centroid (1,0,0); spread 1² + 1² = 2.
        // Frame 1: (0,0,0), (0,4,0): centroid (0,2,0); spread 2² + 2² = 8.
        // ‖A − E(A)‖² = 10.  (A per-vertex temporal mean would give a different value.)
        // Decoded moves vertex 1 of frame 1 by (0,0,1) and vertex 0 of frame 0 by (0.5,0,0):
        // ‖A − Ã‖² = 1 + 0.25 = 1.25.  KG = 100 · sqrt(1.25 / 10) = 35.3553390593...
        let a = anim(vec![0., 0., 0., 2., 0., 0., 0., 0., 0., 0., 4., 0.], 2);
        let b = anim(vec![0.5, 0., 0., 2., 0., 0., 0., 0., 0., 0., 4., 1.], 2);
        let k = kg(&a, &b).unwrap();
        assert!((k - 35.355_339_059_327_38).abs() < 1e-9, "{k}");
    }

    #[test]
    fn degenerate_and_mismatched() {
        let a = anim(vec![1., 1., 1., 1., 1., 1.], 2);
        assert_eq!(kg(&a, &a), Err(MetricsError::ZeroKgDenominator));
        let b = anim(vec![0., 0., 0., 1., 0., 0., 2., 0., 0.], 3);
        assert!(matches!(kg(&a, &b), Err(MetricsError::VertexCountMismatch { original: 2, decoded: 3 })));
    }
}
