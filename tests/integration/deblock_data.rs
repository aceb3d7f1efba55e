//! Deblocking on a real animation (horse-gallop from ../shared/data) with spatial clusters
//! and known per-cluster rigid offsets standing in for codec artifacts.

use coddyac::deblock::{choose_frame_flags, deblock_frames, fit_rigid, DeblockParams, DeblockTopology};
use nalgebra::{Rotation3, Unit, Vector3};

const DATA: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../shared/data");

/// Frames (F × V × 3, base + morph deltas) and triangles of the first primitive.
fn load(path: &str, frames: &[usize]) -> (usize, Vec<f32>, Vec<[u32; 3]>) {
    let (doc, buffers, _) = gltf::import(path).expect("import");
    let prim = doc.meshes().next().unwrap().primitives().next().unwrap();
    let reader = prim.reader(|b| Some(&buffers[b.index()]));
    let base: Vec<[f32; 3]> = reader.read_positions().unwrap().collect();
    let idx: Vec<u32> = reader.read_indices().unwrap().into_u32().collect();
    let triangles = idx.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect();
    let targets: Vec<Vec<[f32; 3]>> =
        reader.read_morph_targets().map(|(p, _, _)| p.map(|it| it.collect()).unwrap_or_default()).collect();
    let mut out = Vec::new();
    for &f in frames {
        for (v, b) in base.iter().enumerate() {
            let d = if f == 0 { [0.0; 3] } else { targets[f - 1][v] };
            out.extend((0..3).map(|c| b[c] + d[c]));
        }
    }
    (base.len(), out, triangles)
}

fn p(frame: &[f32], v: usize) -> Vector3<f64> {
    Vector3::new(frame[v * 3] as f64, frame[v * 3 + 1] as f64, frame[v * 3 + 2] as f64)
}

/// k-means on frame-0 positions, seeded by farthest points from vertex 0.
fn spatial_clusters(frame: &[f32], v: usize, k: usize) -> Vec<u32> {
    let mut centres = vec![p(frame, 0)];
    while centres.len() < k {
        let far = (0..v)
            .max_by(|&a, &b| {
                let da = centres.iter().map(|c| (p(frame, a) - c).norm()).fold(f64::MAX, f64::min);
                let db = centres.iter().map(|c| (p(frame, b) - c).norm()).fold(f64::MAX, f64::min);
                da.total_cmp(&db)
            })
            .unwrap();
        centres.push(p(frame, far));
    }
    let mut labels = vec![0u32; v];
    for _ in 0..10 {
        for (i, l) in labels.iter_mut().enumerate() {
            let x = p(frame, i);
            *l = (0..k).min_by(|&a, &b| (x - centres[a]).norm().total_cmp(&(x - centres[b]).norm())).unwrap() as u32;
        }
        for (c, centre) in centres.iter_mut().enumerate() {
            let m: Vec<usize> = (0..v).filter(|&i| labels[i] == c as u32).collect();
            if !m.is_empty() {
                *centre = m.iter().map(|&i| p(frame, i)).sum::<Vector3<f64>>() / m.len() as f64;
            }
        }
    }
    labels
}

fn edges(tris: &[[u32; 3]]) -> Vec<[u32; 2]> {
    let mut e: Vec<[u32; 2]> =
        tris.iter().flat_map(|t| (0..3).map(move |k| [t[k].min(t[(k + 1) % 3]), t[k].max(t[(k + 1) % 3])])).collect();
    e.sort_unstable();
    e.dedup();
    e
}

/// Mean edge-vector deviation from the original after the best global rigid alignment.
fn aligned_gap(edges: &[[u32; 2]], frame: &[f32], original: &[f32]) -> f64 {
    let pts = |x: &[f32]| x.chunks_exact(3).map(|c| [c[0] as f64, c[1] as f64, c[2] as f64]).collect::<Vec<_>>();
    let t = fit_rigid(&pts(frame), &pts(original)).expect("alignment");
    let a: Vec<f32> = pts(frame).into_iter().flat_map(|q| t.apply(q).map(|x| x as f32)).collect();
    edges
        .iter()
        .map(|&[i, j]| {
            ((p(&a, i as usize) - p(&a, j as usize)) - (p(original, i as usize) - p(original, j as usize))).norm()
        })
        .sum::<f64>()
        / edges.len() as f64
}

#[test]
fn horse_gallop_perturbed_clusters() {
    let path = format!("{DATA}/horse-gallop/horse-gallop.glb");
    if !std::path::Path::new(&path).exists() {
        println!("data absent: {path} not found, skipping");
        return;
    }
    let picks = [0usize, 8, 16, 24, 32, 40];
    let (v, original, tris) = load(&path, &picks);
    let fc = picks.len();
    let stride = 3 * v;
    let labels = spatial_clusters(&original[..stride], v, 8);
    let topo = DeblockTopology::new(v, &tris, &labels).unwrap();
    let all = edges(&tris);
    let crossing: Vec<[u32; 2]> =
        all.iter().copied().filter(|&[a, b]| labels[a as usize] != labels[b as usize]).collect();
    let mean_edge = all.iter().map(|&[a, b]| (p(&original, a as usize) - p(&original, b as usize)).norm()).sum::<f64>()
        / all.len() as f64;

    // Perturb every cluster of every frame rigidly (≤ 1°, ≤ 0.4 mean edge length).
    let mut decoded = original.clone();
    let mut seed = 99u64;
    let mut rnd = || {
        seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        ((seed >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
    };
    for f in 0..fc {
        let frame = &mut decoded[f * stride..(f + 1) * stride];
        for k in 0..8u32 {
            let m: Vec<usize> = (0..v).filter(|&i| labels[i] == k).collect();
            let c = m.iter().map(|&i| p(frame, i)).sum::<Vector3<f64>>() / m.len().max(1) as f64;
            let r =
                Rotation3::from_axis_angle(&Unit::new_normalize(Vector3::new(rnd(), rnd(), rnd())), rnd().to_radians());
            let t = Vector3::new(rnd(), rnd(), rnd()) * 0.4 * mean_edge;
            for &i in &m {
                let x = r * (p(frame, i) - c) + c + t;
                (0..3).for_each(|j| frame[i * 3 + j] = x[j] as f32);
            }
        }
    }
    let params = DeblockParams::default();
    let mut out = decoded.clone();
    let reports = deblock_frames(&topo, &mut out, v, &params, None).unwrap();
    let mut exact = original.clone();
    deblock_frames(&topo, &mut exact, v, &params, None).unwrap();
    let (mut before, mut after, mut exact_after) = (0.0, 0.0, 0.0);
    for f in 0..fc {
        let r = f * stride..(f + 1) * stride;
        before += aligned_gap(&crossing, &decoded[r.clone()], &original[r.clone()]) / fc as f64;
        after += aligned_gap(&crossing, &out[r.clone()], &original[r.clone()]) / fc as f64;
        exact_after += aligned_gap(&crossing, &exact[r.clone()], &original[r.clone()]) / fc as f64;
    }
    let moves: usize = reports.iter().map(|r| r.moves.len()).sum();
    println!(
        "horse-gallop V={v}, 8 clusters, {} border triangles, mean edge {mean_edge:.5}: crossing-edge gap \
         perturbed {before:.5} -> deblocked {after:.5} ({:.1}% less, {moves} moves in {fc} frames); \
         exact frames -> deblocked {exact_after:.5} (error the deblocking adds where there is no artifact)",
        topo.border_triangles().len(),
        100.0 * (1.0 - after / before)
    );
    assert!(after < 0.7 * before, "gap {before} -> {after}");

    // A STED_s-like score: mean relative edge-length deviation from the original.
    let score = |f: usize, cand: &[f32]| {
        let o = &original[f * stride..(f + 1) * stride];
        all.iter()
            .map(|&[a, b]| {
                let (a, b) = (a as usize, b as usize);
                let lo = (p(o, a) - p(o, b)).norm();
                ((p(cand, a) - p(cand, b)).norm() - lo).abs() / mean_edge
            })
            .sum::<f64>()
            / all.len() as f64
    };
    // Signalling on exact frames never flags: nothing beats zero error.
    let flags = choose_frame_flags(&topo, &original, v, fc, &params, score).unwrap();
    assert!(flags.iter().all(|&b| !b), "{flags:?}");
    let flags = choose_frame_flags(&topo, &decoded, v, fc, &params, score).unwrap();
    let mut signalled = decoded.clone();
    deblock_frames(&topo, &mut signalled, v, &params, Some(&flags)).unwrap();
    let mean_score = |x: &[f32]| (0..fc).map(|f| score(f, &x[f * stride..(f + 1) * stride])).sum::<f64>() / fc as f64;
    let (s_dec, s_deb, s_sig) = (mean_score(&decoded), mean_score(&out), mean_score(&signalled));
    println!("edge-length score: decoded {s_dec:.5}, deblocked {s_deb:.5}, signalled {s_sig:.5}; flags {flags:?}");
    assert!(s_sig <= s_dec && s_sig <= s_deb);
}
