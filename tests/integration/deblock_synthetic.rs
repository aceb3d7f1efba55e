//! Deblocking on synthetic grids split into clusters, with known rigid offsets.

use coddyac::deblock::{
    choose_cluster_flags, choose_frame_flags, deblock_frame, deblock_frames, deblock_frames_cluster_flags,
    deblock_frames_smoothed, fit_rigid, mean_border_force, wobble, DeblockError, DeblockParams, DeblockTopology,
    StopReason, StopRule,
};
use nalgebra::{Rotation3, Unit, Vector3};

const H: f64 = 0.1; // grid spacing

struct Grid {
    n: usize,
    positions: Vec<f32>,
    triangles: Vec<[u32; 3]>,
}

/// n × n vertices, spacing H; `height` gives z of (x, y) (0 for a flat grid).
fn grid(n: usize, height: impl Fn(f64, f64) -> f64) -> Grid {
    let mut positions = Vec::new();
    for j in 0..n {
        for i in 0..n {
            let (x, y) = (i as f64 * H, j as f64 * H);
            positions.extend([x as f32, y as f32, height(x, y) as f32]);
        }
    }
    let id = |i: usize, j: usize| (j * n + i) as u32;
    let mut triangles = Vec::new();
    for j in 0..n - 1 {
        for i in 0..n - 1 {
            triangles.push([id(i, j), id(i + 1, j), id(i + 1, j + 1)]);
            triangles.push([id(i, j), id(i + 1, j + 1), id(i, j + 1)]);
        }
    }
    Grid { n, positions, triangles }
}

fn labels_by(n: usize, f: impl Fn(usize, usize) -> u32) -> Vec<u32> {
    (0..n * n).map(|v| f(v % n, v / n)).collect()
}

fn halves(n: usize) -> Vec<u32> {
    labels_by(n, |i, _| (i >= n / 2) as u32)
}

fn center_block(n: usize) -> Vec<u32> {
    labels_by(n, |i, j| (i >= n / 4 && i < 3 * n / 4 && j >= n / 4 && j < 3 * n / 4) as u32)
}

fn blocks(n: usize, per_side: usize) -> Vec<u32> {
    labels_by(n, |i, j| ((j * per_side / n) * per_side + i * per_side / n) as u32)
}

fn pos(frame: &[f32], v: usize) -> Vector3<f64> {
    Vector3::new(frame[v * 3] as f64, frame[v * 3 + 1] as f64, frame[v * 3 + 2] as f64)
}

/// Moves the vertices with `label` by rotation `angle` about `axis` through their centroid,
/// then by `shift`.
fn perturb(frame: &mut [f32], labels: &[u32], label: u32, axis: [f64; 3], angle: f64, shift: [f64; 3]) {
    let members: Vec<usize> = (0..labels.len()).filter(|&v| labels[v] == label).collect();
    let c = members.iter().map(|&v| pos(frame, v)).sum::<Vector3<f64>>() / members.len() as f64;
    let r = Rotation3::from_axis_angle(&Unit::new_normalize(Vector3::from(axis)), angle);
    for &v in &members {
        let x = r * (pos(frame, v) - c) + c + Vector3::from(shift);
        for k in 0..3 {
            frame[v * 3 + k] = x[k] as f32;
        }
    }
}

/// Mean over the given edges of |(x_a − x_b) − (o_a − o_b)|: how far the edge vectors are
/// from the original ones (blind to a common rigid translation).
fn edge_gap(edges: &[[u32; 2]], frame: &[f32], original: &[f32]) -> f64 {
    let s: f64 = edges
        .iter()
        .map(|&[a, b]| {
            let (a, b) = (a as usize, b as usize);
            ((pos(frame, a) - pos(frame, b)) - (pos(original, a) - pos(original, b))).norm()
        })
        .sum();
    s / edges.len() as f64
}

/// [`edge_gap`] after the best rigid alignment of the whole frame to the original, so that
/// a deblocking that moves the *other* clusters onto a rotated one also counts as closing the
/// gap (only the relative placement of the clusters matters for the artifacts).
fn aligned_gap(edges: &[[u32; 2]], frame: &[f32], original: &[f32]) -> f64 {
    let pts = |x: &[f32]| x.chunks_exact(3).map(|c| [c[0] as f64, c[1] as f64, c[2] as f64]).collect::<Vec<_>>();
    let t = fit_rigid(&pts(frame), &pts(original)).expect("alignment");
    let aligned: Vec<f32> = pts(frame).into_iter().flat_map(|p| t.apply(p).map(|x| x as f32)).collect();
    edge_gap(edges, &aligned, original)
}

fn all_edges(tris: &[[u32; 3]]) -> Vec<[u32; 2]> {
    let mut e: Vec<[u32; 2]> =
        tris.iter().flat_map(|t| (0..3).map(move |k| [t[k].min(t[(k + 1) % 3]), t[k].max(t[(k + 1) % 3])])).collect();
    e.sort_unstable();
    e.dedup();
    e
}

/// Edges whose end points carry different labels (where cracks and steps show).
fn crossing_edges(tris: &[[u32; 3]], labels: &[u32]) -> Vec<[u32; 2]> {
    all_edges(tris).into_iter().filter(|&[a, b]| labels[a as usize] != labels[b as usize]).collect()
}

/// Simple deterministic generator for test perturbations.
struct Lcg(u64);
impl Lcg {
    fn next(&mut self) -> f64 {
        self.0 = self.0.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        ((self.0 >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
    }
}

#[test]
fn wedges_follow_the_documented_definition() {
    let g = grid(8, |_, _| 0.0);
    let labels = halves(8);
    let topo = DeblockTopology::new(64, &g.triangles, &labels).unwrap();
    assert_eq!(topo.cluster_count(), 2);
    // Border triangles: exactly the strip between columns 3 and 4 (2 per row of quads).
    assert_eq!(topo.border_triangles().len(), 2 * 7);
    for &t in topo.border_triangles() {
        let tri = g.triangles[t as usize];
        assert!(tri.iter().any(|&v| labels[v as usize] == 0) && tri.iter().any(|&v| labels[v as usize] == 1));
    }
    // Boundary vertices of cluster 0 lie on column 3, those of cluster 1 on column 4.
    for (k, col) in [(0usize, 3usize), (1, 4)] {
        let b = topo.boundary_vertices(k);
        assert!(!b.is_empty());
        assert!(b.iter().all(|&v| v as usize % 8 == col), "cluster {k}: {b:?}");
    }
    // On a flat regular grid the parallelogram rule is exact: no force anywhere.
    assert!(mean_border_force(&topo, &g.positions).unwrap() < 1e-6);
}

#[test]
fn translated_half_moves_back_by_translation_only() {
    let g = grid(16, |_, _| 0.0);
    let labels = halves(g.n);
    let topo = DeblockTopology::new(g.n * g.n, &g.triangles, &labels).unwrap();
    let mut frame = g.positions.clone();
    perturb(&mut frame, &labels, 1, [0.0, 0.0, 1.0], 0.0, [0.3 * H, 0.0, 0.4 * H]);
    let crossing = crossing_edges(&g.triangles, &labels);
    let before = edge_gap(&crossing, &frame, &g.positions);
    let force_before = mean_border_force(&topo, &frame).unwrap();
    let report = deblock_frame(&topo, &mut frame, &DeblockParams::default()).unwrap();
    let after = edge_gap(&crossing, &frame, &g.positions);
    let force_after = mean_border_force(&topo, &frame).unwrap();
    println!("halves: gap {before:.5} -> {after:.6}, force {force_before:.5} -> {force_after:.6}, {report:?}");
    assert!(before > 0.4 * H);
    assert!(after < 0.01 * before, "gap {before} -> {after}");
    assert!(force_after < 0.01 * force_before);
    // Both clusters' boundaries are straight lines: the rotation is undetermined.
    assert!(!report.moves.is_empty());
    assert!(report.moves.iter().all(|m| m.translated_only));
    // Interior edges stay as they were (rigid moves only).
    let gap_all = edge_gap(&all_edges(&g.triangles), &frame, &g.positions);
    assert!(gap_all <= after + 1e-6);
}

#[test]
fn rotated_block_is_fitted_back_rigidly() {
    let g = grid(20, |_, _| 0.0);
    let labels = center_block(g.n);
    let topo = DeblockTopology::new(g.n * g.n, &g.triangles, &labels).unwrap();
    let mut frame = g.positions.clone();
    perturb(&mut frame, &labels, 1, [1.0, 0.7, 0.3], 3f64.to_radians(), [0.1 * H, -0.05 * H, 0.3 * H]);
    let crossing = crossing_edges(&g.triangles, &labels);
    let before = aligned_gap(&crossing, &frame, &g.positions);
    let report = deblock_frame(&topo, &mut frame, &DeblockParams::default()).unwrap();
    let after = aligned_gap(&crossing, &frame, &g.positions);
    println!("block: gap {before:.5} -> {after:.7}, {report:?}");
    assert!(!report.moves[0].translated_only, "{report:?}");
    assert!(after < 0.01 * before, "gap {before} -> {after}");
    // The first move undoes the known rotation (or applies it to the outside): 3 degrees.
    let r = report.moves[0].rotation;
    let angle = ((r[0][0] + r[1][1] + r[2][2] - 1.0) / 2.0).clamp(-1.0, 1.0).acos();
    assert!((angle.to_degrees() - 3.0).abs() < 0.01, "angle {}", angle.to_degrees());
}

#[test]
fn several_perturbed_clusters_shrink_the_gap() {
    let g = grid(24, |x, y| 0.3 * (2.0 * x).sin() * (1.5 * y).cos());
    let labels = blocks(g.n, 2);
    let topo = DeblockTopology::new(g.n * g.n, &g.triangles, &labels).unwrap();
    let crossing = crossing_edges(&g.triangles, &labels);
    for rule in [StopRule::Prose, StopRule::Pseudocode] {
        let mut rng = Lcg(7);
        let mut frame = g.positions.clone();
        for label in 0..4 {
            let axis = [rng.next(), rng.next(), rng.next()];
            let shift = [0.3 * H * rng.next(), 0.3 * H * rng.next(), 0.3 * H * rng.next()];
            perturb(&mut frame, &labels, label, axis, 1.5f64.to_radians() * rng.next(), shift);
        }
        let before = aligned_gap(&crossing, &frame, &g.positions);
        let params = DeblockParams { stop_rule: rule, ..DeblockParams::default() };
        let report = deblock_frame(&topo, &mut frame, &params).unwrap();
        let after = aligned_gap(&crossing, &frame, &g.positions);
        println!("{rule:?}: gap {before:.5} -> {after:.5}, {} moves, stop {:?}", report.moves.len(), report.stop);
        match rule {
            StopRule::Prose => {
                assert!(after < 0.5 * before, "{rule:?}: gap {before} -> {after}");
                assert!(report.moves.len() >= 2);
            }
            // Literal pseudocode with threshold 0.001: one move, then it stops (see StopRule).
            StopRule::Pseudocode => {
                assert!(after < before, "{rule:?}: gap {before} -> {after}");
                assert_eq!(report.moves.len(), 1);
            }
        }
    }
}

#[test]
fn exact_frame_is_unchanged_and_not_flagged() {
    let g = grid(16, |_, _| 0.0);
    let labels = blocks(g.n, 2);
    let topo = DeblockTopology::new(g.n * g.n, &g.triangles, &labels).unwrap();
    let mut frame = g.positions.clone();
    let report = deblock_frame(&topo, &mut frame, &DeblockParams::default()).unwrap();
    assert!(report.moves.is_empty(), "{report:?}");
    assert_eq!(report.stop, StopReason::Negligible);
    assert_eq!(frame, g.positions);

    // Two frames: exact, and one with a shifted cluster. An edge-based score flags only the second.
    let mut shifted = g.positions.clone();
    perturb(&mut shifted, &labels, 2, [0.0, 0.0, 1.0], 0.0, [0.0, 0.0, 0.5 * H]);
    let decoded = [g.positions.clone(), shifted].concat();
    let edges = all_edges(&g.triangles);
    let original = g.positions.clone();
    let score = |_f: usize, cand: &[f32]| edge_gap(&edges, cand, &original);
    let params = DeblockParams::default();
    let flags = choose_frame_flags(&topo, &decoded, g.n * g.n, 2, &params, score).unwrap();
    assert_eq!(flags, vec![false, true]);

    // Decoder side reproduces exactly what the encoder scored.
    let mut out = decoded.clone();
    deblock_frames(&topo, &mut out, g.n * g.n, &params, Some(&flags)).unwrap();
    let stride = g.n * g.n * 3;
    assert_eq!(&out[..stride], &decoded[..stride]);
    let mut second = decoded[stride..].to_vec();
    deblock_frame(&topo, &mut second, &params).unwrap();
    assert_eq!(&out[stride..], &second[..]);
    assert!(score(1, &out[stride..]) < 0.05 * score(1, &decoded[stride..]));
}

/// A wavy animation whose clusters get a different rigid perturbation in every frame.
fn jittered_animation(n: usize, frames: usize, per_side: usize, seed: u64) -> (Grid, Vec<u32>, Vec<f32>, Vec<f32>) {
    let g = grid(n, |x, y| 0.2 * (3.0 * x).sin() + 0.1 * (2.0 * y).cos());
    let labels = blocks(n, per_side);
    let mut rng = Lcg(seed);
    let (mut original, mut decoded) = (Vec::new(), Vec::new());
    for f in 0..frames {
        // The original moves: a slow bend over time.
        let mut frame = g.positions.clone();
        for v in 0..n * n {
            let x = frame[v * 3] as f64;
            frame[v * 3 + 2] += (0.05 * (f as f64 * 0.3 + x).sin()) as f32;
        }
        original.extend_from_slice(&frame);
        for label in 0..(per_side * per_side) as u32 {
            let axis = [rng.next(), rng.next(), rng.next()];
            let shift = [0.2 * H * rng.next(), 0.2 * H * rng.next(), 0.2 * H * rng.next()];
            perturb(&mut frame, &labels, label, axis, 1f64.to_radians() * rng.next(), shift);
        }
        decoded.extend_from_slice(&frame);
    }
    (g, labels, original, decoded)
}

fn bits(x: &[f32]) -> Vec<u32> {
    x.iter().map(|v| v.to_bits()).collect()
}

#[test]
fn results_do_not_depend_on_thread_count() {
    let (g, labels, _, decoded) = jittered_animation(20, 9, 3, 11);
    let v = g.n * g.n;
    let topo = DeblockTopology::new(v, &g.triangles, &labels).unwrap();
    let params = DeblockParams::default();
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        pool.install(|| {
            let mut a = decoded.clone();
            let ra = deblock_frames(&topo, &mut a, v, &params, None).unwrap();
            let mut b = decoded.clone();
            deblock_frames_smoothed(&topo, &mut b, v, &params, 2, None).unwrap();
            (bits(&a), ra, bits(&b))
        })
    };
    let (a1, r1, b1) = run(1);
    let (a2, r2, b2) = run(2);
    assert_eq!(a1, a2);
    assert_eq!(r1, r2);
    assert_eq!(b1, b2);
    assert_ne!(a1, bits(&decoded), "something must have moved");
}

#[test]
fn cluster_flags_never_lose_to_either_extreme() {
    let (g, labels, original, decoded) = jittered_animation(16, 6, 2, 3);
    let v = g.n * g.n;
    let stride = v * 3;
    let topo = DeblockTopology::new(v, &g.triangles, &labels).unwrap();
    let params = DeblockParams::default();
    // A score that is not translation-blind: mean vertex distance to the original.
    let score = |f: usize, cand: &[f32]| {
        let o = &original[f * stride..(f + 1) * stride];
        (0..v).map(|i| (pos(cand, i) - pos(o, i)).norm()).sum::<f64>() / v as f64
    };
    let flags = choose_cluster_flags(&topo, &decoded, v, 6, &params, score).unwrap();
    assert_eq!(flags.len(), 6 * topo.cluster_count());
    let mut out = decoded.clone();
    deblock_frames_cluster_flags(&topo, &mut out, v, &params, &flags).unwrap();
    let mut full = decoded.clone();
    deblock_frames(&topo, &mut full, v, &params, None).unwrap();
    for f in 0..6 {
        let r = f * stride..(f + 1) * stride;
        let (s_out, s_dec, s_full) =
            (score(f, &out[r.clone()]), score(f, &decoded[r.clone()]), score(f, &full[r.clone()]));
        assert!(s_out <= s_dec && s_out <= s_full + 1e-7, "frame {f}: {s_out} vs {s_dec}, {s_full}");
        if !flags[f * 4..(f + 1) * 4].iter().any(|&b| b) {
            assert_eq!(&out[r.clone()], &decoded[r]);
        }
    }
}

#[test]
fn smoothing_reduces_wobble_and_window_zero_is_raw() {
    // Cluster 3 gets an offset that flips sign every frame on an otherwise exact flat grid.
    let g = grid(16, |_, _| 0.0);
    let labels = blocks(g.n, 2);
    let v = g.n * g.n;
    let topo = DeblockTopology::new(v, &g.triangles, &labels).unwrap();
    let frames = 12;
    let mut decoded = Vec::new();
    for f in 0..frames {
        let mut frame = g.positions.clone();
        let s = if f % 2 == 0 { 0.3 } else { -0.3 } * H;
        perturb(&mut frame, &labels, 3, [0.0, 0.0, 1.0], 0.0, [0.0, 0.0, s]);
        decoded.extend_from_slice(&frame);
    }
    let params = DeblockParams::default();
    let mut raw = decoded.clone();
    deblock_frames(&topo, &mut raw, v, &params, None).unwrap();
    let mut w0 = decoded.clone();
    deblock_frames_smoothed(&topo, &mut w0, v, &params, 0, None).unwrap();
    let max_diff = raw.iter().zip(&w0).map(|(a, b)| (a - b).abs()).fold(0.0f32, f32::max);
    assert!(max_diff < 1e-5, "window 0 differs from raw by {max_diff}");
    let mut w2 = decoded.clone();
    deblock_frames_smoothed(&topo, &mut w2, v, &params, 2, None).unwrap();
    let (wr, ws) = (wobble(&decoded, &raw, v).unwrap(), wobble(&decoded, &w2, v).unwrap());
    println!("wobble raw {wr:.5}, smoothed(±2) {ws:.5}");
    assert!(wr > 0.0);
    assert!(ws < 0.5 * wr, "raw {wr}, smoothed {ws}");
    // Disabled frames stay exactly as decoded under smoothing.
    let enabled: Vec<bool> = (0..frames).map(|f| f % 3 != 0).collect();
    let mut part = decoded.clone();
    deblock_frames_smoothed(&topo, &mut part, v, &params, 2, Some(&enabled)).unwrap();
    for f in (0..frames).filter(|f| f % 3 == 0) {
        assert_eq!(&part[f * v * 3..(f + 1) * v * 3], &decoded[f * v * 3..(f + 1) * v * 3]);
    }
}

#[test]
fn degenerate_inputs_behave() {
    let g = grid(6, |_, _| 0.0);
    let v = 36;
    // One cluster: no border, nothing moves.
    let topo = DeblockTopology::new(v, &g.triangles, &[5; 36]).unwrap();
    assert_eq!(topo.cluster_count(), 1);
    assert!(topo.border_triangles().is_empty());
    let mut frame = g.positions.clone();
    frame[7] += 0.3;
    let before = frame.clone();
    let r = deblock_frame(&topo, &mut frame, &DeblockParams::default()).unwrap();
    assert!(r.moves.is_empty());
    assert_eq!(r.stop, StopReason::NoCandidate);
    assert_eq!(frame, before);
    // No triangles at all.
    let topo = DeblockTopology::new(v, &[], &halves(6)).unwrap();
    assert!(topo.border_triangles().is_empty());
    assert!(deblock_frame(&topo, &mut frame, &DeblockParams::default()).unwrap().moves.is_empty());
    assert_eq!(frame, before);
    // Degenerate triangles are ignored.
    let topo = DeblockTopology::new(3, &[[0, 0, 1], [1, 2, 2]], &[0, 1, 1]).unwrap();
    assert!(topo.border_triangles().is_empty());
    // Shape errors.
    assert_eq!(
        DeblockTopology::new(v, &g.triangles, &[0; 35]).unwrap_err(),
        DeblockError::LabelCount { found: 35, expected: 36 }
    );
    assert!(matches!(
        DeblockTopology::new(3, &[[0, 1, 3]], &[0, 0, 1]),
        Err(DeblockError::IndexOutOfRange { triangle: 0, vertex: 3, .. })
    ));
    let topo = DeblockTopology::new(v, &g.triangles, &halves(6)).unwrap();
    let p = DeblockParams::default();
    assert!(matches!(deblock_frame(&topo, &mut frame[..10], &p), Err(DeblockError::PositionCount { .. })));
    let mut two = [g.positions.clone(), g.positions.clone()].concat();
    assert!(matches!(deblock_frames(&topo, &mut two, v, &p, Some(&[true])), Err(DeblockError::FlagCount { .. })));
    assert!(matches!(deblock_frames(&topo, &mut two, 35, &p, None), Err(DeblockError::VertexCount { .. })));
    assert!(matches!(deblock_frames(&topo, &mut two[..100], v, &p, None), Err(DeblockError::PositionCount { .. })));
    assert!(matches!(wobble(&two, &two[..108], v), Err(DeblockError::PositionCount { .. })));
    // Empty mesh.
    let topo = DeblockTopology::new(0, &[], &[]).unwrap();
    assert!(deblock_frames(&topo, &mut [], 0, &p, None).unwrap().is_empty());
    // Non-finite positions do not panic and do not spread into finite clusters.
    let topo = DeblockTopology::new(v, &g.triangles, &halves(6)).unwrap();
    // Vertex 13 = (1, 2) is in cluster 0 and feeds cluster 1's predictions; cluster 1 is
    // shifted so that there is something to do.
    let mut bad = g.positions.clone();
    perturb(&mut bad, &halves(6), 1, [0.0, 0.0, 1.0], 0.0, [0.0, 0.0, 0.3 * H]);
    bad[13 * 3] = f32::NAN;
    let r = deblock_frame(&topo, &mut bad, &p).unwrap();
    assert!(!r.moves.is_empty());
    for (i, x) in bad.iter().enumerate() {
        assert!(x.is_finite() || i / 3 == 13, "float {i} became {x}");
    }
}

#[test]
fn timing_10k_vertices() {
    // 100 × 100 grid, 16 clusters, each perturbed per frame. Run in release for the figure:
    // cargo test --release --test integration deblock_synthetic::timing -- --nocapture
    let (g, labels, _, decoded) = jittered_animation(100, 8, 4, 5);
    let v = g.n * g.n;
    let topo_start = std::time::Instant::now();
    let topo = DeblockTopology::new(v, &g.triangles, &labels).unwrap();
    let topo_time = topo_start.elapsed();
    let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
    let mut out = decoded.clone();
    let start = std::time::Instant::now();
    let reports = pool.install(|| deblock_frames(&topo, &mut out, v, &DeblockParams::default(), None).unwrap());
    let per_frame = start.elapsed().as_secs_f64() / 8.0;
    let moves: usize = reports.iter().map(|r| r.moves.len()).sum();
    println!(
        "10k vertices, 16 clusters, 1 thread: topology {:.2} ms; {:.3} ms per frame = {:.4} ms per frame per 1000 vertices ({} moves over 8 frames)",
        topo_time.as_secs_f64() * 1e3,
        per_frame * 1e3,
        per_frame * 1e3 / (v as f64 / 1000.0),
        moves
    );
    assert!(moves >= 8);
}
