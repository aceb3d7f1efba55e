//! The metrics against independent, straight-from-the-definition implementations
//! (tests/integration/metrics_common), on random small animations, generated samples and real data.

use crate::metrics_common;

use coddyac::animation::{Animation, Source};
use coddyac::metrics::{kg, sted, vertex_error, MetricsError, StedContext, StedParams};
use coddyac::samples;
use metrics_common::{agree, load_per_frame, naive_sted, noisy, Rng};

/// A random nx × ny grid mesh with smooth random motion over `frames` frames.
fn random_grid(r: &mut Rng, nx: usize, ny: usize, frames: usize) -> Animation {
    let (a1, a2, k1, k2) = (r.next(), r.next(), 1.0 + 3.0 * r.next(), 1.0 + 3.0 * r.next());
    let mut base = Vec::new();
    for j in 0..ny {
        for i in 0..nx {
            base.push([i as f32 + r.sym(0.3), j as f32 + r.sym(0.3), r.sym(0.5)]);
        }
    }
    let mut positions = Vec::new();
    for f in 0..frames {
        let t = f as f64 * 0.2;
        for p in &base {
            let z = a1 * (k1 * p[0] as f64 * 0.3 + t).sin() + a2 * (k2 * p[1] as f64 * 0.3 - t).cos();
            positions.extend([p[0] * (1.0 + 0.02 * f as f32), p[1], p[2] + z as f32]);
        }
    }
    let mut triangles = Vec::new();
    for j in 0..ny - 1 {
        for i in 0..nx - 1 {
            let a = (j * nx + i) as u32;
            let (b, c, d) = (a + 1, a + nx as u32, a + nx as u32 + 1);
            if r.next() < 0.5 {
                triangles.extend([[a, b, d], [a, d, c]]);
            } else {
                triangles.extend([[a, b, c], [b, d, c]]);
            }
        }
    }
    Animation {
        vertex_count: nx * ny,
        frame_count: frames,
        positions,
        triangles,
        times: (0..frames).map(|f| f as f32 / 30.0).collect(),
        source: Source::default(),
    }
}

/// The same animation stored as a triangle soup (three own vertices per triangle).
fn soup(a: &Animation) -> Animation {
    let corners: Vec<usize> = a.triangles.iter().flatten().map(|&i| i as usize).collect();
    let mut positions = Vec::new();
    for f in 0..a.frame_count {
        for &i in &corners {
            positions.extend(a.position(f, i));
        }
    }
    Animation {
        vertex_count: corners.len(),
        frame_count: a.frame_count,
        positions,
        triangles: (0..a.triangles.len() as u32).map(|t| [3 * t, 3 * t + 1, 3 * t + 2]).collect(),
        times: a.times.clone(),
        source: Source::default(),
    }
}

fn naive_kg(a: &Animation, b: &Animation) -> f64 {
    let (mut num, mut den) = (0.0f64, 0.0f64);
    for f in 0..a.frame_count {
        let mut e = [0.0f64; 3];
        for v in 0..a.vertex_count {
            for (e, x) in e.iter_mut().zip(a.position(f, v)) {
                *e += x as f64 / a.vertex_count as f64;
            }
        }
        for v in 0..a.vertex_count {
            for ((x, y), e) in a.position(f, v).into_iter().zip(b.position(f, v)).zip(e) {
                num += (x as f64 - y as f64).powi(2);
                den += (x as f64 - e).powi(2);
            }
        }
    }
    100.0 * (num / den).sqrt()
}

fn assert_matches_naive(a: &Animation, b: &Animation, p: &StedParams, what: &str) {
    let fast = sted(a, b, p).unwrap();
    let (n_sted, n_s, n_t) = naive_sted(a, b, p.width, p.window, p.dt, p.c);
    assert!(agree(fast.sted, n_sted, 6), "{what}: STED {} vs naive {n_sted}", fast.sted);
    assert!(agree(fast.spatial, n_s, 6), "{what}: STED_s {} vs naive {n_s}", fast.spatial);
    assert!(agree(fast.temporal, n_t, 6), "{what}: STED_t {} vs naive {n_t}", fast.temporal);
    eprintln!(
        "{what}: STED {:.6e} (naive {n_sted:.6e}), STED_s {:.6e}, STED_t {:.6e}",
        fast.sted, fast.spatial, fast.temporal
    );
    let k = kg(a, b).unwrap();
    assert!(agree(k, naive_kg(a, b), 6), "{what}: KG {k} vs naive {}", naive_kg(a, b));
}

#[test]
fn sted_and_kg_match_naive_on_random_animations() {
    for seed in 0..24u64 {
        let mut r = Rng::new(seed + 1);
        let nx = 3 + (r.next() * 6.0) as usize;
        let ny = 2 + (r.next() * 6.0) as usize;
        let frames = 2 + (r.next() * 12.0) as usize;
        let mut a = random_grid(&mut r, nx, ny, frames);
        if seed % 5 == 3 {
            // A zero-length edge in one frame: vertices 0 and 1 meet (but are not welded).
            let p = a.position(frames / 2, 0);
            a.frame_mut(frames / 2)[3..6].copy_from_slice(&p);
        }
        if seed % 3 == 1 {
            a = soup(&a); // welding must reconnect the neighbourhoods
        }
        let params = StedParams {
            width: (seed % 4) as usize,
            window: 1 + (seed % 6) as usize,
            dt: 1e-4 + 1e-3 * r.next(),
            c: 1e-4 + r.next(),
        };
        let b = noisy(&a, 0.05, seed + 100);
        assert_matches_naive(&a, &b, &params, &format!("seed {seed}"));
    }
}

#[test]
fn soup_and_indexed_mesh_give_the_same_sted() {
    let mut r = Rng::new(7);
    let a = random_grid(&mut r, 6, 5, 8);
    let b = noisy(&a, 0.05, 8);
    let (sa, sb) = (soup(&a), soup(&b));
    let p = StedParams::default();
    let (x, y) = (sted(&a, &b, &p).unwrap(), sted(&sa, &sb, &p).unwrap());
    assert!(agree(x.sted, y.sted, 12), "{x:?} vs {y:?}");
}

#[test]
fn identical_samples_give_zero() {
    for &name in samples::NAMES {
        let a = samples::generate(name).unwrap();
        let s = sted(&a, &a, &StedParams::default()).unwrap();
        assert_eq!((s.sted, s.spatial, s.temporal), (0.0, 0.0, 0.0), "{name}");
        assert_eq!(kg(&a, &a).unwrap(), 0.0, "{name}");
        let e = vertex_error(&a, &a).unwrap();
        assert_eq!((e.max, e.rms), (0.0, 0.0));
    }
}

#[test]
fn delay_by_one_frame_is_seen_by_the_temporal_part() {
    let a = samples::generate("waving_cloth").unwrap();
    let mut b = a.clone();
    for f in (1..a.frame_count).rev() {
        let prev = a.frame(f - 1).to_vec();
        b.frame_mut(f).copy_from_slice(&prev);
    }
    let s = sted(&a, &b, &StedParams::default()).unwrap();
    assert!(s.temporal > 0.0, "{s:?}");
    assert_matches_naive(&a, &b, &StedParams::default(), "delayed cloth");
}

#[test]
fn vertex_error_matches_definition() {
    let a = samples::generate("bending_tube").unwrap();
    let b = noisy(&a, 0.01, 3);
    let (mut max, mut sum) = (0.0f64, 0.0f64);
    for f in 0..a.frame_count {
        for v in 0..a.vertex_count {
            let (p, q) = (a.position(f, v), b.position(f, v));
            let d = (0..3).map(|c| (p[c] as f64 - q[c] as f64).powi(2)).sum::<f64>().sqrt();
            max = max.max(d);
            sum += d * d;
        }
    }
    let e = vertex_error(&a, &b).unwrap();
    assert!(agree(e.max, max, 12) && agree(e.rms, (sum / (a.frame_count * a.vertex_count) as f64).sqrt(), 10));
    assert!(e.max <= 0.01 * 3f64.sqrt() && e.max > 0.0);
}

#[test]
fn mismatched_inputs_are_errors() {
    let a = samples::generate("twisting_bar").unwrap();
    let p = StedParams::default();

    let mut fewer_frames = a.clone();
    fewer_frames.frame_count -= 1;
    fewer_frames.times.pop();
    fewer_frames.positions.truncate(fewer_frames.frame_count * a.vertex_count * 3);
    let e = MetricsError::FrameCountMismatch { original: a.frame_count, decoded: a.frame_count - 1 };
    assert_eq!(kg(&a, &fewer_frames).unwrap_err(), e);
    assert_eq!(sted(&a, &fewer_frames, &p).unwrap_err(), e);
    assert_eq!(vertex_error(&a, &fewer_frames).unwrap_err(), e);

    let other = samples::generate("bending_tube").unwrap();
    assert!(matches!(kg(&a, &other), Err(MetricsError::VertexCountMismatch { .. })));
    assert!(matches!(sted(&a, &other, &p), Err(MetricsError::VertexCountMismatch { .. })));

    let mut retriangulated = a.clone();
    retriangulated.triangles[10] = [0, 1, 2];
    assert!(matches!(sted(&a, &retriangulated, &p), Err(MetricsError::TriangleMismatch { .. })));
    assert!(matches!(kg(&a, &retriangulated), Err(MetricsError::TriangleMismatch { .. })));

    let mut broken = a.clone();
    broken.positions.pop();
    assert!(matches!(sted(&a, &broken, &p), Err(MetricsError::Invalid { which: "decoded", .. })));
    assert!(matches!(StedContext::new(&broken, &p), Err(MetricsError::Invalid { which: "original", .. })));
    // Messages say what is wrong.
    assert!(e.to_string().contains("frame counts differ"));
}

#[test]
fn real_data_matches_naive() {
    // Whole meshes, first frames only: the naive D is O(V²) and the naive sets are slow.
    for (file, frames) in [("pcow/pcow.glb", 24), ("horse-gallop/horse-gallop.glb", 6)] {
        let Some(a) = load_per_frame(file, frames) else { return };
        a.validate().unwrap();
        let ctx = StedContext::new(&a, &StedParams::default()).unwrap();
        // Noise of about a thousandth of the mesh size, as a coarse codec would leave.
        let b = noisy(&a, 1e-3 * ctx.diameter(), 11);
        assert_matches_naive(&a, &b, &StedParams::default(), file);
        // A copy delayed by one frame too (a large temporal error).
        let mut c = a.clone();
        for f in (1..a.frame_count).rev() {
            let prev = a.frame(f - 1).to_vec();
            c.frame_mut(f).copy_from_slice(&prev);
        }
        assert_matches_naive(&a, &c, &StedParams::default(), &format!("{file} delayed"));
    }
}
