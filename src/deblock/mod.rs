//! Mesh deblocking (section 3 of Rus & Váša, GRAPP 2012), signalled deblocking and
//! temporal smoothing of the deblocking moves.
//!
//! Uses only what a decoder has: decoded positions, triangles and one cluster label per
//! vertex. Per frame: find the cluster whose boundary is worst fitted to its surroundings
//! (largest mean parallelogram-prediction force, eq. 4 and 7), move it rigidly onto the
//! predictions (Arun et al. 1987, eq. 6; a translation by the mean force, eq. 5, where no
//! rotation can be fitted), repeat until the stop rule says so.
//!
//! The paper first describes the estimate as "an arithmetic average of the lengths of the
//! edges of the incident border triangles" and later defines it as l_avg, the mean force
//! length (eq. 7); we use eq. 7, which is also what the pseudocode selects on.
//! Ties between clusters go to the lower cluster index.
//!
//! Everything that depends on triangles and labels only is precomputed in
//! [`DeblockTopology`]. Frames run in parallel (rayon); each frame's work is sequential and
//! in a fixed order, so results do not depend on the number of threads.

mod rigid;
mod smooth;
mod topology;

use rayon::prelude::*;

pub use rigid::{fit_rigid, RigidTransform, SINGULAR_TOLERANCE};
pub use smooth::{apply_smoothed, deblock_frames_smoothed, frame_corrections, smooth_corrections, wobble, FrameCorrections};
pub use topology::DeblockTopology;

/// Errors of the deblocking: shapes that do not fit together.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum DeblockError {
    #[error("{found} cluster labels given, expected one per vertex ({expected})")]
    LabelCount { found: usize, expected: usize },
    #[error("triangle {triangle} refers to vertex {vertex}, but there are only {vertices} vertices")]
    IndexOutOfRange { triangle: usize, vertex: u32, vertices: usize },
    #[error("vertex count {found} differs from the topology's {expected}")]
    VertexCount { found: usize, expected: usize },
    #[error("{found} position floats given, expected {expected}")]
    PositionCount { found: usize, expected: usize },
    #[error("{found} flags given, expected {expected}")]
    FlagCount { found: usize, expected: usize },
}

/// How the iteration decides to stop (section 3.1; the prose and the pseudocode disagree).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum StopRule {
    /// The prose: "candidates … are iteratively selected and transformed while the estimated
    /// reduction of artifact size is decreasing … when the difference between two consecutive
    /// estimations is lower than a specified threshold (0.1%) the iterative algorithm stops".
    /// Our reading: the estimate is the best cluster's l_avg; the first round always runs;
    /// a later round runs only if its best l_avg is lower than the previous round's by at
    /// least `threshold` *relative* to it (`last − best ≥ threshold · last`; "0.1%" is a
    /// relative figure). An estimate that grows or stalls stops the iteration, and the
    /// round's candidate is then not moved.
    #[default]
    Prose,
    /// The pseudocode, literally: `if (best_l_avg > threshold * last_best_l_avg) break; else
    /// last_best_l_avg = best_l_avg`, with `last_best_l_avg` starting at +∞ (starting at 0
    /// would never move anything). With threshold 0.001 this moves the single worst cluster
    /// and then continues only when the next estimate is a thousandth of the last, i.e. it
    /// nearly always stops after one move. We take the pseudocode's `threshold` to have been
    /// meant as a ratio close to 1 (0.999 makes it the prose rule with ≥ instead of >); it is
    /// kept literal here so the two can be compared.
    Pseudocode,
}

/// Parameters of the deblocking.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DeblockParams {
    /// The stop threshold (0.001 = 0.1% in the paper); see [`StopRule`].
    pub threshold: f64,
    pub stop_rule: StopRule,
    /// Hard cap on the rounds per frame; `None` = 4 × the number of clusters that have
    /// wedges, so the iteration always ends.
    pub max_iterations: Option<usize>,
}

impl Default for DeblockParams {
    fn default() -> Self {
        Self { threshold: 0.001, stop_rule: StopRule::Prose, max_iterations: None }
    }
}

/// Forces shorter than this fraction of the frame's mean border edge length are taken as
/// no artifact at all and stop the iteration: they are at the level of f32 rounding
/// (≈1e-7 relative), and moving clusters by them would only add noise to exact frames.
pub const NEGLIGIBLE_FORCE: f64 = 1e-6;

/// A fitted rotation that moves any vertex of its cluster by more than this many times the
/// largest boundary force is taken as a failed fit (translation instead; see `deblock_frame`).
pub const MAX_MOVE_FACTOR: f64 = 2.0;

/// One rigid move of one cluster: its vertices x become `rotation · x + translation`.
#[derive(Clone, Debug, PartialEq)]
pub struct ClusterMove {
    /// The cluster's label (as given to [`DeblockTopology::new`]).
    pub cluster: u32,
    pub rotation: [[f64; 3]; 3],
    pub translation: [f64; 3],
    /// The rotation could not be fitted (eq. 5 path): a translation by the mean force; the
    /// cluster is no longer a candidate in this frame.
    pub translated_only: bool,
    /// The cluster's mean force length (eq. 7) when it was chosen.
    pub l_avg: f64,
}

/// Why a frame's iteration ended.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum StopReason {
    /// The frame was not processed (flag off), or nothing to do.
    #[default]
    NotRun,
    /// No cluster has wedges left as candidates (or all estimates are non-finite).
    NoCandidate,
    /// The best l_avg is below [`NEGLIGIBLE_FORCE`] × mean border edge length.
    Negligible,
    /// The stop rule fired.
    Converged,
    /// The iteration cap was reached.
    IterationCap,
}

/// What the deblocking did in one frame.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct FrameReport {
    /// Rounds of candidate selection evaluated (including the one that stopped).
    pub iterations: usize,
    /// The moves applied, in order.
    pub moves: Vec<ClusterMove>,
    pub stop: StopReason,
}

type P3 = [f64; 3];

fn read_frame(frame: &[f32]) -> Vec<P3> {
    frame.chunks_exact(3).map(|c| [c[0] as f64, c[1] as f64, c[2] as f64]).collect()
}

fn write_frame(pos: &[P3], frame: &mut [f32]) {
    for (c, p) in frame.chunks_exact_mut(3).zip(pos) {
        for k in 0..3 {
            c[k] = p[k] as f32;
        }
    }
}

fn dist(a: P3, b: P3) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

/// Forces on the boundary vertices of cluster `k` (eq. 4): for each boundary vertex d, the
/// mean over its wedges of (a + b − c) − d. Returns l_avg (eq. 7); fills `d_out`/`p_out`
/// with D and P = D + f when given.
fn cluster_forces(topo: &DeblockTopology, k: usize, pos: &[P3], mut out: Option<(&mut Vec<P3>, &mut Vec<P3>)>) -> f64 {
    let ct = &topo.clusters[k];
    if let Some((d_out, p_out)) = out.as_mut() {
        d_out.clear();
        p_out.clear();
    }
    let mut sum = 0.0;
    for (i, &v) in ct.boundary.iter().enumerate() {
        let d = pos[v as usize];
        let ws = &ct.wedges[ct.wedge_start[i] as usize..ct.wedge_start[i + 1] as usize];
        let mut f = [0.0; 3];
        for w in ws {
            let (a, b, c) = (pos[w.a as usize], pos[w.b as usize], pos[w.c as usize]);
            for j in 0..3 {
                f[j] += a[j] + b[j] - c[j] - d[j];
            }
        }
        let n = ws.len() as f64;
        let f = f.map(|x| x / n);
        sum += (f[0] * f[0] + f[1] * f[1] + f[2] * f[2]).sqrt();
        if let Some((d_out, p_out)) = out.as_mut() {
            d_out.push(d);
            p_out.push([d[0] + f[0], d[1] + f[1], d[2] + f[2]]);
        }
    }
    sum / ct.boundary.len() as f64
}

fn mean_border_edge_length(topo: &DeblockTopology, pos: &[P3]) -> f64 {
    // Non-finite positions are skipped so that one bad vertex does not disable the frame.
    let (s, n) = topo
        .border_edges
        .iter()
        .map(|&[a, b]| dist(pos[a as usize], pos[b as usize]))
        .filter(|l| l.is_finite())
        .fold((0.0, 0usize), |(s, n), l| (s + l, n + 1));
    if n == 0 {
        0.0
    } else {
        s / n as f64
    }
}

/// The deblocking of one frame on f64 positions. Returns the report and each cluster's net
/// transform (the composition of its moves; identity where it did not move).
fn run_frame(topo: &DeblockTopology, pos: &mut [P3], params: &DeblockParams) -> (FrameReport, Vec<RigidTransform>) {
    let kc = topo.clusters.len();
    let mut nets = vec![RigidTransform::IDENTITY; kc];
    let mut report = FrameReport::default();
    let mut candidate: Vec<bool> = topo.clusters.iter().map(|c| !c.wedges.is_empty()).collect();
    let cap = params.max_iterations.unwrap_or(4 * candidate.iter().filter(|&&c| c).count());
    let floor = NEGLIGIBLE_FORCE * mean_border_edge_length(topo, pos);
    let mut last = f64::INFINITY;
    let (mut d, mut p) = (Vec::new(), Vec::new());
    report.stop = StopReason::NoCandidate;
    for round in 0..=cap {
        if round == cap {
            // Only reached when a candidate still existed after `cap` rounds.
            if candidate.iter().any(|&c| c) {
                report.stop = StopReason::IterationCap;
            }
            break;
        }
        report.iterations += 1;
        // Best candidate; ties go to the lower cluster index (strict >), non-finite skipped.
        let mut best: Option<(usize, f64)> = None;
        for k in (0..kc).filter(|&k| candidate[k]) {
            let l = cluster_forces(topo, k, pos, None);
            if l.is_finite() && best.map_or(true, |(_, b)| l > b) {
                best = Some((k, l));
            }
        }
        let Some((k, l_avg)) = best else {
            report.stop = StopReason::NoCandidate;
            break;
        };
        if l_avg <= floor {
            report.stop = StopReason::Negligible;
            break;
        }
        let stop = match params.stop_rule {
            StopRule::Prose => last.is_finite() && last - l_avg < params.threshold * last,
            StopRule::Pseudocode => l_avg > params.threshold * last,
        };
        if stop {
            report.stop = StopReason::Converged;
            break;
        }
        last = l_avg;

        cluster_forces(topo, k, pos, Some((&mut d, &mut p)));
        // Ambiguity: the paper says the rotation may "fail" and then "not describe the
        // rotation we are looking for". We also take as failed a fit that would move some
        // vertex of the cluster by more than MAX_MOVE_FACTOR × the largest boundary force:
        // a rotation fitted to a short or nearly straight boundary swings the far side of
        // the cluster, which no border artifact asks for (seen on thin, open meshes).
        let largest_force = d.iter().zip(&p).map(|(d, p)| dist(*d, *p)).fold(0.0, f64::max);
        let plausible = |t: &RigidTransform| {
            topo.clusters[k].vertices.iter().all(|&v| {
                let x = pos[v as usize];
                dist(t.apply(x), x) <= MAX_MOVE_FACTOR * largest_force
            })
        };
        let (mv, translated_only) = match fit_rigid(&d, &p).filter(plausible) {
            Some(t) => (t, false),
            None => {
                // Eq. 5: t = mean force = centroid(P) − centroid(D).
                let m = d.len() as f64;
                let t: P3 = std::array::from_fn(|j| d.iter().zip(&p).map(|(d, p)| p[j] - d[j]).sum::<f64>() / m);
                candidate[k] = false;
                if !t.iter().all(|x| x.is_finite()) {
                    continue;
                }
                (RigidTransform::translation(t), true)
            }
        };
        for &v in &topo.clusters[k].vertices {
            pos[v as usize] = mv.apply(pos[v as usize]);
        }
        nets[k] = mv.after(&nets[k]);
        report.moves.push(ClusterMove {
            cluster: topo.labels[k],
            rotation: mv.rotation,
            translation: mv.translation,
            translated_only,
            l_avg,
        });
    }
    (report, nets)
}

fn check_frame(topo: &DeblockTopology, frame: &[f32]) -> Result<(), DeblockError> {
    let expected = topo.vertex_count * 3;
    if frame.len() != expected {
        return Err(DeblockError::PositionCount { found: frame.len(), expected });
    }
    Ok(())
}

/// Number of frames in `frames` (F × V × 3 floats), checking the shapes.
fn frame_count_of(topo: &DeblockTopology, frames: &[f32], vertex_count: usize) -> Result<usize, DeblockError> {
    if vertex_count != topo.vertex_count {
        return Err(DeblockError::VertexCount { found: vertex_count, expected: topo.vertex_count });
    }
    if vertex_count == 0 {
        if !frames.is_empty() {
            return Err(DeblockError::PositionCount { found: frames.len(), expected: 0 });
        }
        return Ok(0);
    }
    if frames.len() % (3 * vertex_count) != 0 {
        let f = frames.len() / (3 * vertex_count);
        return Err(DeblockError::PositionCount { found: frames.len(), expected: (f + 1) * 3 * vertex_count });
    }
    Ok(frames.len() / (3 * vertex_count))
}

fn check_flags(flags: Option<&[bool]>, expected: usize) -> Result<(), DeblockError> {
    match flags {
        Some(f) if f.len() != expected => Err(DeblockError::FlagCount { found: f.len(), expected }),
        _ => Ok(()),
    }
}

/// Deblocks one frame (V × 3 floats) in place.
pub fn deblock_frame(
    topo: &DeblockTopology,
    frame: &mut [f32],
    params: &DeblockParams,
) -> Result<FrameReport, DeblockError> {
    check_frame(topo, frame)?;
    let mut pos = read_frame(frame);
    let (report, _) = run_frame(topo, &mut pos, params);
    if !report.moves.is_empty() {
        write_frame(&pos, frame);
    }
    Ok(report)
}

/// Deblocks every frame of `frames` (F × V × 3 floats) in place, frames in parallel.
/// `enabled` (one flag per frame, e.g. from [`choose_frame_flags`]) skips frames whose flag
/// is off; their report is empty.
pub fn deblock_frames(
    topo: &DeblockTopology,
    frames: &mut [f32],
    vertex_count: usize,
    params: &DeblockParams,
    enabled: Option<&[bool]>,
) -> Result<Vec<FrameReport>, DeblockError> {
    let fc = frame_count_of(topo, frames, vertex_count)?;
    check_flags(enabled, fc)?;
    if fc == 0 {
        return Ok(Vec::new());
    }
    frames
        .par_chunks_mut(3 * vertex_count)
        .enumerate()
        .map(|(f, frame)| {
            if enabled.is_some_and(|e| !e[f]) {
                Ok(FrameReport::default())
            } else {
                deblock_frame(topo, frame, params)
            }
        })
        .collect()
}

/// Signalled deblocking, encoder side: deblocks each frame of `decoded` (F × V × 3) and
/// flags it when `score` (lower is better; e.g. STED of the frame against the original)
/// is strictly lower for the deblocked frame than for the decoded one. Frames in which
/// deblocking moves nothing get `false`. The decoder reproduces exactly the scored
/// positions with `deblock_frames(…, Some(&flags))`.
pub fn choose_frame_flags(
    topo: &DeblockTopology,
    decoded: &[f32],
    vertex_count: usize,
    frame_count: usize,
    params: &DeblockParams,
    score: impl Fn(usize, &[f32]) -> f64 + Sync,
) -> Result<Vec<bool>, DeblockError> {
    let fc = frame_count_of(topo, decoded, vertex_count)?;
    if fc != frame_count {
        return Err(DeblockError::PositionCount { found: decoded.len(), expected: frame_count * 3 * vertex_count });
    }
    if fc == 0 {
        return Ok(Vec::new());
    }
    decoded
        .par_chunks(3 * vertex_count)
        .enumerate()
        .map(|(f, frame)| {
            let mut candidate = frame.to_vec();
            let report = deblock_frame(topo, &mut candidate, params)?;
            Ok(!report.moves.is_empty() && score(f, &candidate) < score(f, frame))
        })
        .collect()
}

/// Each cluster's net rigid transform in one frame (the composition of its moves, identity
/// where it did not move; indexed by cluster index, see [`DeblockTopology::labels`]) and the
/// frame's report. The frame itself is not changed.
pub fn cluster_transforms(
    topo: &DeblockTopology,
    frame: &[f32],
    params: &DeblockParams,
) -> Result<(Vec<RigidTransform>, FrameReport), DeblockError> {
    check_frame(topo, frame)?;
    let mut pos = read_frame(frame);
    let (report, nets) = run_frame(topo, &mut pos, params);
    Ok((nets, report))
}

/// Applies per-cluster transforms to a frame, for the clusters where `apply(k)` holds.
fn apply_transforms(topo: &DeblockTopology, frame: &mut [f32], nets: &[RigidTransform], apply: impl Fn(usize) -> bool) {
    for (k, ct) in topo.clusters.iter().enumerate() {
        if !apply(k) || nets[k].is_identity() {
            continue;
        }
        for &v in &ct.vertices {
            let i = v as usize * 3;
            let x = nets[k].apply([frame[i] as f64, frame[i + 1] as f64, frame[i + 2] as f64]);
            for j in 0..3 {
                frame[i + j] = x[j] as f32;
            }
        }
    }
}

/// Signalled deblocking per frame *and cluster*, encoder side. The full deblocking of a
/// frame is run once; each cluster's net transform (see [`cluster_transforms`]) is then a
/// separate option. Greedy choice, in cluster order: start from all moved clusters applied;
/// drop a cluster's transform when that lowers the score; if the result does not beat the
/// decoded frame, flag nothing. Costs 2 + (moved clusters) score calls per frame.
///
/// Returns F × K flags, flat: `flags[f * K + k]` for cluster index k (K =
/// [`DeblockTopology::cluster_count`]). The decoder side is
/// [`deblock_frames_cluster_flags`]. Worth it where one cluster's fit is wrong (e.g. a
/// curved boundary biases its prediction) while the others' are right.
pub fn choose_cluster_flags(
    topo: &DeblockTopology,
    decoded: &[f32],
    vertex_count: usize,
    frame_count: usize,
    params: &DeblockParams,
    score: impl Fn(usize, &[f32]) -> f64 + Sync,
) -> Result<Vec<bool>, DeblockError> {
    let fc = frame_count_of(topo, decoded, vertex_count)?;
    if fc != frame_count {
        return Err(DeblockError::PositionCount { found: decoded.len(), expected: frame_count * 3 * vertex_count });
    }
    let kc = topo.cluster_count();
    if fc == 0 {
        return Ok(Vec::new());
    }
    let per_frame: Vec<Vec<bool>> = decoded
        .par_chunks(3 * vertex_count)
        .enumerate()
        .map(|(f, frame)| {
            let (nets, _) = cluster_transforms(topo, frame, params)?;
            let mut on: Vec<bool> = nets.iter().map(|n| !n.is_identity()).collect();
            if !on.iter().any(|&b| b) {
                return Ok(on);
            }
            let eval = |on: &[bool]| {
                let mut c = frame.to_vec();
                apply_transforms(topo, &mut c, &nets, |k| on[k]);
                score(f, &c)
            };
            let mut current = eval(&on);
            for k in 0..kc {
                if !on[k] {
                    continue;
                }
                on[k] = false;
                let s = eval(&on);
                if s < current {
                    current = s;
                } else {
                    on[k] = true;
                }
            }
            if current.partial_cmp(&score(f, frame)) != Some(std::cmp::Ordering::Less) {
                on.iter_mut().for_each(|b| *b = false);
            }
            Ok(on)
        })
        .collect::<Result<_, DeblockError>>()?;
    Ok(per_frame.concat())
}

/// Decoder side of [`choose_cluster_flags`]: runs the deblocking of each frame that has a
/// flag on and applies the net transforms of the flagged clusters only, reproducing the
/// encoder's scored positions exactly.
pub fn deblock_frames_cluster_flags(
    topo: &DeblockTopology,
    frames: &mut [f32],
    vertex_count: usize,
    params: &DeblockParams,
    flags: &[bool],
) -> Result<Vec<FrameReport>, DeblockError> {
    let fc = frame_count_of(topo, frames, vertex_count)?;
    let kc = topo.cluster_count();
    check_flags(Some(flags), fc * kc)?;
    if fc == 0 {
        return Ok(Vec::new());
    }
    frames
        .par_chunks_mut(3 * vertex_count)
        .enumerate()
        .map(|(f, frame)| {
            let on = &flags[f * kc..(f + 1) * kc];
            if !on.iter().any(|&b| b) {
                return Ok(FrameReport::default());
            }
            let (nets, mut report) = cluster_transforms(topo, frame, params)?;
            apply_transforms(topo, frame, &nets, |k| on[k]);
            report.moves.retain(|m| topo.labels.binary_search(&m.cluster).is_ok_and(|k| on[k]));
            Ok(report)
        })
        .collect()
}

/// A decoder-side artifact estimate for reports: the mean force length (eq. 4) over the
/// boundary vertices of all clusters of one frame (V × 3). 0 when there are no wedges.
pub fn mean_border_force(topo: &DeblockTopology, frame: &[f32]) -> Result<f64, DeblockError> {
    check_frame(topo, frame)?;
    let pos = read_frame(frame);
    let (mut sum, mut n) = (0.0, 0usize);
    for k in 0..topo.clusters.len() {
        let m = topo.clusters[k].boundary.len();
        if m > 0 {
            sum += cluster_forces(topo, k, &pos, None) * m as f64;
            n += m;
        }
    }
    Ok(if n == 0 { 0.0 } else { sum / n as f64 })
}
