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
    check_flags(enabled, fc)?;
    if fc == 0 {
        return Ok(Vec::new());
    }
    let stride = 3 * vertex_count;
    let on = |f: usize| enabled.map_or(true, |e| e[f]);
    let per_frame: Vec<FrameCorrections> =
        frames.par_chunks(stride).enumerate().map(|(f, frame)| frame_corrections(topo, frame, params, on(f))).collect::<Result<_, _>>()?;
    let nets = smooth_corrections(&per_frame, window, enabled);
    frames.par_chunks_mut(stride).zip(&nets).for_each(|(frame, nets)| apply_smoothed(topo, frame, nets));
    Ok(per_frame.into_iter().map(|p| p.report).collect())
}

/// One frame's raw deblocking report, each cluster's correction and decoded centroid: what
/// the smoothing averages (see [`smooth_corrections`]).
pub struct FrameCorrections {
    pub report: FrameReport,
    corrections: Vec<Correction>,
    centroids: Vec<Vector3<f64>>,
}

/// The corrections of one frame (V × 3 floats, V of `topo`); a frame whose flag is off
/// (`on` false) counts as identity corrections.
pub fn frame_corrections(topo: &DeblockTopology, frame: &[f32], params: &DeblockParams, on: bool) -> Result<FrameCorrections, DeblockError> {
    let identity = Correction { q: UnitQuaternion::identity(), u: Vector3::zeros(), moved: false };
    if frame.len() != 3 * topo.vertex_count() {
        return Err(DeblockError::PositionCount { found: frame.len(), expected: 3 * topo.vertex_count() });
    }
    let centroids: Vec<Vector3<f64>> = topo.clusters.iter().map(|ct| centroid(&ct.vertices, frame)).collect();
    if !on {
        return Ok(FrameCorrections { report: FrameReport::default(), corrections: vec![identity; topo.cluster_count()], centroids });
    }
    let (nets, report) = cluster_transforms(topo, frame, params)?;
    let corrections = nets
        .iter()
        .zip(&centroids)
        .map(|(n, c)| {
            if n.is_identity() {
                return identity;
            }
            let moved_c = Vector3::from(n.apply((*c).into()));
            Correction { q: n.quaternion(), u: moved_c - c, moved: true }
        })
        .collect();
    Ok(FrameCorrections { report, corrections, centroids })
}

/// Each cluster's smoothed net transform in each frame (`None`: left as decoded) from every
/// frame's corrections, in frame order: the second half of [`deblock_frames_smoothed`], so
/// that a caller that has the frames a window at a time can then apply them frame by frame
/// ([`apply_smoothed`]).
pub fn smooth_corrections(per_frame: &[FrameCorrections], window: usize, enabled: Option<&[bool]>) -> Vec<Vec<Option<RigidTransform>>> {
    let fc = per_frame.len();
    let on = |f: usize| enabled.map_or(true, |e| e[f]);
    (0..fc)
        .into_par_iter()
        .map(|f| {
            (0..per_frame[f].corrections.len())
                .map(|k| {
                    if !on(f) {
                        return None;
                    }
                    let range = f.saturating_sub(window)..=(f + window).min(fc - 1);
                    if !range.clone().any(|g| per_frame[g].corrections[k].moved) {
                        return None;
                    }
                    let reference = per_frame[f].corrections[k].q.into_inner();
                    let (mut qs, mut us) = (Quaternion::new(0.0, 0.0, 0.0, 0.0), Vector3::zeros());
                    let n = range.clone().count() as f64;
                    for g in range {
                        let c = &per_frame[g].corrections[k];
                        let q = c.q.into_inner();
                        qs += if q.dot(&reference) < 0.0 { -q } else { q };
                        us += c.u;
                    }
                    let q = UnitQuaternion::new_normalize(qs);
                    let u = us / n;
                    let c = per_frame[f].centroids[k];
                    // x ↦ R̄ (x − c) + c + ū
                    let r = RigidTransform::from_quaternion(&q, [0.0; 3]);
                    let rc = Vector3::from(r.apply(c.into()));
                    Some(RigidTransform { translation: (c + u - rc).into(), ..r })
                })
                .collect()
        })
        .collect()
}

/// Applies one frame's smoothed cluster transforms (from [`smooth_corrections`]) in place.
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
