//! Temporal smoothing of the deblocking moves, and a wobble measure of their jitter.
//!
//! The per-frame deblocking decides each frame on its own, so a cluster's rigid correction
//! can jump from frame to frame, which shows as wobble in playback. Here each cluster's net
//! transform per frame is written about the cluster's decoded centroid c (rotation R̄ about
//! c, then a displacement u of c) so that it does not depend on where the origin is, then
//! averaged over a window of frames and applied instead of the raw moves.

use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use rayon::prelude::*;

use super::{
    check_flags, cluster_transforms, frame_count_of, rigid::RigidTransform, DeblockError, DeblockParams,
    DeblockTopology, FrameReport,
};

/// One cluster's correction in one frame, about the decoded centroid.
#[derive(Clone, Copy)]
struct Correction {
    q: UnitQuaternion<f64>,
    /// Displacement of the centroid.
    u: Vector3<f64>,
    moved: bool,
}

fn centroid(ct_vertices: &[u32], frame: &[f32]) -> Vector3<f64> {
    let mut s = Vector3::zeros();
    for &v in ct_vertices {
        let i = v as usize * 3;
        s += Vector3::new(frame[i] as f64, frame[i + 1] as f64, frame[i + 2] as f64);
    }
    s / ct_vertices.len().max(1) as f64
}

/// Deblocks `frames` (F × V × 3) in place with each cluster's net transform averaged over
/// the frames `f − window ..= f + window` (clamped to the sequence; equal weights): the
/// rotations as normalised sums of quaternions (sign-aligned to frame f's), the centroid
/// displacements as plain means. `window = 0` is the raw per-frame result up to rounding.
///
/// Frames whose `enabled` flag is off stay exactly as decoded and count as identity
/// corrections in their neighbours' averages (so a correction fades in and out next to
/// them rather than jumping). Returns the raw per-frame reports.
pub fn deblock_frames_smoothed(
    topo: &DeblockTopology,
    frames: &mut [f32],
    vertex_count: usize,
    params: &DeblockParams,
    window: usize,
    enabled: Option<&[bool]>,
) -> Result<Vec<FrameReport>, DeblockError> {
    let fc = frame_count_of(topo, frames, vertex_count)?;
    let stride = 3 * vertex_count;
    let (reports, nets) = {
        let frames: &[f32] = frames;
        smoothed_transforms(topo, fc, &|f| std::borrow::Cow::Borrowed(&frames[f * stride..(f + 1) * stride]), params, window, enabled)?
    };
    if fc > 0 {
        frames.par_chunks_mut(stride).zip(&nets).for_each(|(frame, nets)| apply_smoothed(topo, frame, nets));
    }
    Ok(reports)
}

/// Each cluster's smoothed net transform in each frame (`None`: left as decoded), and the raw
/// per-frame reports, of the `frame_count` frames that `frame` gives (V × 3 floats each, V of
/// `topo`): the first half of [`deblock_frames_smoothed`], which reads the frames only, so
/// that a caller can then apply them one frame at a time ([`apply_smoothed`]).
pub fn smoothed_transforms<'f>(
    topo: &DeblockTopology,
    frame_count: usize,
    frame: &(dyn Fn(usize) -> std::borrow::Cow<'f, [f32]> + Sync),
    params: &DeblockParams,
    window: usize,
    enabled: Option<&[bool]>,
) -> Result<(Vec<FrameReport>, Vec<Vec<Option<RigidTransform>>>), DeblockError> {
    let fc = frame_count;
    check_flags(enabled, fc)?;
    if fc == 0 {
        return Ok((Vec::new(), Vec::new()));
    }
    let on = |f: usize| enabled.map_or(true, |e| e[f]);
    let kc = topo.cluster_count();
    let identity = Correction { q: UnitQuaternion::identity(), u: Vector3::zeros(), moved: false };

    // Per frame: the raw report, each cluster's correction and decoded centroid.
    type PerFrame = (FrameReport, Vec<Correction>, Vec<Vector3<f64>>);
    let per_frame: Vec<PerFrame> = (0..fc)
        .into_par_iter()
        .map(|f| {
            let frame = frame(f);
            let frame: &[f32] = &frame;
            if frame.len() != 3 * topo.vertex_count() {
                return Err(DeblockError::PositionCount { found: frame.len(), expected: 3 * topo.vertex_count() });
            }
            let cents: Vec<Vector3<f64>> = topo.clusters.iter().map(|ct| centroid(&ct.vertices, frame)).collect();
            if !on(f) {
                return Ok((FrameReport::default(), vec![identity; kc], cents));
            }
            let (nets, report) = cluster_transforms(topo, frame, params)?;
            let corr = nets
                .iter()
                .zip(&cents)
                .map(|(n, c)| {
                    if n.is_identity() {
                        return identity;
                    }
                    let moved_c = Vector3::from(n.apply((*c).into()));
                    Correction { q: n.quaternion(), u: moved_c - c, moved: true }
                })
                .collect();
            Ok((report, corr, cents))
        })
        .collect::<Result<_, DeblockError>>()?;

    let smoothed: Vec<Vec<Option<RigidTransform>>> = (0..fc)
        .into_par_iter()
        .map(|f| {
            (0..kc)
                .map(|k| {
                    if !on(f) {
                        return None;
                    }
                    let range = f.saturating_sub(window)..=(f + window).min(fc - 1);
                    if !range.clone().any(|g| per_frame[g].1[k].moved) {
                        return None;
                    }
                    let reference = per_frame[f].1[k].q.into_inner();
                    let (mut qs, mut us) = (Quaternion::new(0.0, 0.0, 0.0, 0.0), Vector3::zeros());
                    let n = range.clone().count() as f64;
                    for g in range {
                        let c = &per_frame[g].1[k];
                        let q = c.q.into_inner();
                        qs += if q.dot(&reference) < 0.0 { -q } else { q };
                        us += c.u;
                    }
                    let q = UnitQuaternion::new_normalize(qs);
                    let u = us / n;
                    let c = per_frame[f].2[k];
                    // x ↦ R̄ (x − c) + c + ū
                    let r = RigidTransform::from_quaternion(&q, [0.0; 3]);
                    let rc = Vector3::from(r.apply(c.into()));
                    Some(RigidTransform { translation: (c + u - rc).into(), ..r })
                })
                .collect()
        })
        .collect();
    Ok((per_frame.into_iter().map(|p| p.0).collect(), smoothed))
}

/// Applies one frame's smoothed cluster transforms (from [`smoothed_transforms`]) in place.
pub fn apply_smoothed(topo: &DeblockTopology, frame: &mut [f32], nets: &[Option<RigidTransform>]) {
    for (k, net) in nets.iter().enumerate() {
        let Some(net) = net else { continue };
        for &v in &topo.clusters[k].vertices {
            let i = v as usize * 3;
            let x = net.apply([frame[i] as f64, frame[i + 1] as f64, frame[i + 2] as f64]);
            for j in 0..3 {
                frame[i + j] = x[j] as f32;
            }
        }
    }
}

/// Wobble of a deblocking: with δ_f(v) = deblocked − decoded position of vertex v in frame
/// f (the displacement the deblocking added), the mean over all vertices and the frames
/// 1..F−1 of |δ_{f+1}(v) − 2 δ_f(v) + δ_{f−1}(v)|, in model units. A constant or steadily
/// changing correction scores 0; one that flips on and off between frames scores high. It
/// is averaged over all vertices (also unmoved ones), so compare values on one topology.
/// 0 when there are fewer than 3 frames.
pub fn wobble(decoded: &[f32], deblocked: &[f32], vertex_count: usize) -> Result<f64, DeblockError> {
    if decoded.len() != deblocked.len() {
        return Err(DeblockError::PositionCount { found: deblocked.len(), expected: decoded.len() });
    }
    if vertex_count == 0 || decoded.len() % (3 * vertex_count) != 0 {
        return Err(DeblockError::PositionCount { found: decoded.len(), expected: 3 * vertex_count.max(1) });
    }
    let stride = 3 * vertex_count;
    let fc = decoded.len() / stride;
    if fc < 3 {
        return Ok(0.0);
    }
    let delta = |f: usize, v: usize| -> Vector3<f64> {
        let i = f * stride + v * 3;
        Vector3::from_fn(|j, _| deblocked[i + j] as f64 - decoded[i + j] as f64)
    };
    let sum: f64 = (1..fc - 1)
        .into_par_iter()
        .map(|f| (0..vertex_count).map(|v| (delta(f + 1, v) - 2.0 * delta(f, v) + delta(f - 1, v)).norm()).sum::<f64>())
        .collect::<Vec<f64>>()
        .iter()
        .sum();
    Ok(sum / ((fc - 2) * vertex_count) as f64)
}
