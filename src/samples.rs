//! Small generated animations the project ships: smooth, non-rigid motion (twist, wave,
//! bend) on clean manifold meshes with consistent orientation, so that clustering and
//! PCA have something meaningful to do. Deterministic: the same name gives the same bits.

use std::f32::consts::PI;

use crate::animation::{Animation, Source};

/// Names accepted by [`generate`].
pub const NAMES: &[&str] = &["twisting_bar", "waving_cloth", "bending_tube"];

/// Frames per second of every sample.
const FPS: f32 = 30.0;

/// The sample called `name`, or None for an unknown name.
pub fn generate(name: &str) -> Option<Animation> {
    match name {
        "twisting_bar" => Some(twisting_bar()),
        "waving_cloth" => Some(waving_cloth()),
        "bending_tube" => Some(bending_tube()),
        _ => parse_large(name).map(|(v, f)| large(v, f)),
    }
}

/// `large-<V>x<F>` (e.g. `large-100000x200`): the [`large`] animation of that size.
fn parse_large(name: &str) -> Option<(usize, usize)> {
    let (v, f) = name.strip_prefix("large-")?.split_once('x')?;
    let (v, f) = (v.parse::<usize>().ok()?, f.parse::<usize>().ok()?);
    // At least a 2 × 2 grid and two frames; at most what the codec accepts.
    ((4..=1 << 24).contains(&v) && (2..=1 << 20).contains(&f) && (v as u64) * (f as u64) <= 1 << 28).then_some((v, f))
}

/// A large animation for benchmarks and scaling runs: a near-square sheet of about
/// `vertices` vertices (an nx × ny grid, nx·ny ≤ `vertices`) over `frames` frames, with
/// travelling waves of a few wavelengths across it, a slow twist and a breathing stretch,
/// so that clustering and PCA see motion that varies across the mesh. Generated in memory,
/// deterministic, and the per-vertex cost is constant: time and memory to make it grow
/// linearly with vertices × frames.
pub fn large(vertices: usize, frames: usize) -> Animation {
    let nx = ((vertices as f64).sqrt().floor() as usize).max(2);
    let ny = (vertices / nx).max(2);
    let frames = frames.max(2);
    let vertex_count = nx * ny;
    let (width, height) = (2.0f32, 2.0 * ny as f32 / nx as f32);
    let mut positions = Vec::with_capacity(vertex_count * frames * 3);
    for f in 0..frames {
        // A period of 100 frames whatever the length: long clips repeat, short ones see part of it.
        let phase = 2.0 * PI * f as f32 / 100.0;
        let twist = 0.4 * phase.sin();
        let stretch = 1.0 + 0.05 * (2.0 * phase).sin();
        for j in 0..ny {
            let v = j as f32 / (ny - 1) as f32;
            let y = height * v;
            for i in 0..nx {
                let u = i as f32 / (nx - 1) as f32;
                let x = width * u;
                let wave = 0.10 * u * (2.0 * PI * 3.0 * u - 2.0 * phase + 4.0 * v).sin()
                    + 0.05 * v * (2.0 * PI * 2.0 * v + phase + 2.0 * u).sin()
                    + 0.02 * (2.0 * PI * 5.0 * (u + v) - 3.0 * phase).sin();
                let angle = twist * (u - 0.5);
                let (sin, cos) = angle.sin_cos();
                let yc = (y - 0.5 * height) * stretch;
                positions.extend([x, yc * cos - wave * sin + 0.5 * height, yc * sin + wave * cos]);
            }
        }
    }
    let triangles = grid_triangles(nx, ny);
    animation(&format!("large-{vertex_count}x{frames}"), vertex_count, frames, positions, triangles)
}

fn animation(
    name: &str,
    vertex_count: usize,
    frame_count: usize,
    positions: Vec<f32>,
    triangles: Vec<[u32; 3]>,
) -> Animation {
    Animation {
        vertex_count,
        frame_count,
        positions,
        triangles,
        times: (0..frame_count).map(|f| f as f32 / FPS).collect(),
        source: Source { clip_name: Some(name.to_string()), layout: "generated".to_string(), ..Source::default() },
    }
}

/// Two triangles per cell of an `nx` × `ny` grid of vertices numbered row by row.
pub(crate) fn grid_triangles(nx: usize, ny: usize) -> Vec<[u32; 3]> {
    let mut triangles = Vec::with_capacity(2 * (nx - 1) * (ny - 1));
    for j in 0..ny - 1 {
        for i in 0..nx - 1 {
            let a = (j * nx + i) as u32;
            let (b, c, d) = (a + 1, a + nx as u32, a + nx as u32 + 1);
            triangles.push([a, b, d]);
            triangles.push([a, d, c]);
        }
    }
    triangles
}

/// Triangles of a closed tube: `rings` rings of `around` vertices (vertex `j * around + k`),
/// then a bottom and a top cap centre. Ring points run counter-clockwise in (x, z) seen
/// the way (cos θ, sin θ) turns, with rings going up the axis, so normals point outward.
fn tube_triangles(around: usize, rings: usize) -> Vec<[u32; 3]> {
    let idx = |j: usize, k: usize| (j * around + k % around) as u32;
    let bottom = (rings * around) as u32;
    let top = bottom + 1;
    let mut t = Vec::with_capacity(2 * around * rings);
    for j in 0..rings - 1 {
        for k in 0..around {
            let (a, b, c, d) = (idx(j, k), idx(j, k + 1), idx(j + 1, k + 1), idx(j + 1, k));
            t.push([a, d, c]);
            t.push([a, c, b]);
        }
    }
    for k in 0..around {
        t.push([bottom, idx(0, k), idx(0, k + 1)]);
        t.push([top, idx(rings - 1, k + 1), idx(rings - 1, k)]);
    }
    t
}

/// A square bar (side 0.2, length 1 along y) twisting back and forth about its axis,
/// the twist growing from the clamped bottom to the top, with a slight sway.
fn twisting_bar() -> Animation {
    let (per_side, rings, frames) = (8usize, 49usize, 48usize);
    let around = 4 * per_side;
    let (half, length) = (0.1f32, 1.0f32);
    // The square's perimeter, corners in the order (cos θ, sin θ) visits them.
    let corners = [(half, -half), (half, half), (-half, half), (-half, -half)];
    let section: Vec<(f32, f32)> = (0..around)
        .map(|k| {
            let (side, t) = (k / per_side, (k % per_side) as f32 / per_side as f32);
            let (p, q) = (corners[side], corners[(side + 1) % 4]);
            (p.0 + t * (q.0 - p.0), p.1 + t * (q.1 - p.1))
        })
        .collect();
    let vertex_count = around * rings + 2;
    let mut positions = Vec::with_capacity(vertex_count * frames * 3);
    for f in 0..frames {
        let phase = 2.0 * PI * f as f32 / frames as f32;
        let max_twist = 0.75 * PI * phase.sin();
        let sway = 0.08 * (phase + 0.5).sin();
        let place = |x: f32, y: f32, z: f32| {
            let s = y / length;
            let angle = max_twist * s * s.sqrt(); // twist grows faster near the top
            let (sin, cos) = angle.sin_cos();
            [x * cos - z * sin + sway * s * s, y, x * sin + z * cos]
        };
        for j in 0..rings {
            let y = length * j as f32 / (rings - 1) as f32;
            for &(x, z) in &section {
                positions.extend(place(x, y, z));
            }
        }
        positions.extend(place(0.0, 0.0, 0.0));
        positions.extend(place(0.0, length, 0.0));
    }
    animation("twisting_bar", vertex_count, frames, positions, tube_triangles(around, rings))
}

/// A 40 × 30 sheet pinned along its left edge, with a travelling wave whose amplitude
/// grows away from the pin, and a little droop.
fn waving_cloth() -> Animation {
    let (nx, ny, frames) = (40usize, 30usize, 60usize);
    let (width, height) = (1.2f32, 0.9f32);
    let vertex_count = nx * ny;
    let mut positions = Vec::with_capacity(vertex_count * frames * 3);
    for f in 0..frames {
        let phase = 2.0 * PI * f as f32 / frames as f32;
        for j in 0..ny {
            for i in 0..nx {
                let (x, y) = (width * i as f32 / (nx - 1) as f32, height * j as f32 / (ny - 1) as f32);
                let u = x / width;
                let wave = 0.12 * u * (2.0 * PI * 1.3 * u - 2.0 * phase + 1.5 * y).sin()
                    + 0.03 * u * u * (2.0 * PI * 0.7 * y / height + phase).sin();
                let droop = 0.06 * u * u * (1.0 + 0.3 * phase.cos());
                positions.extend([x * (1.0 - 0.04 * u * (phase.sin() * 0.5 + 0.5)), y - droop, wave]);
            }
        }
    }
    let triangles = grid_triangles(nx, ny);
    animation("waving_cloth", vertex_count, frames, positions, triangles)
}

/// A round tube (radius 0.1, length 1) bending into an arc and back, with a bulge
/// travelling along it.
fn bending_tube() -> Animation {
    let (around, rings, frames) = (24usize, 41usize, 40usize);
    let (radius, length) = (0.1f32, 1.0f32);
    let vertex_count = around * rings + 2;
    let mut positions = Vec::with_capacity(vertex_count * frames * 3);
    for f in 0..frames {
        let phase = 2.0 * PI * f as f32 / frames as f32;
        // Curvature from straight to a 120° arc and back.
        let kappa = (2.0 * PI / 3.0 / length) * 0.5 * (1.0 - phase.cos());
        // Axis point, in-plane normal of the arc at arc length s (bends towards +x).
        let frame_at = |s: f32| -> ([f32; 3], [f32; 3]) {
            let a = kappa * s;
            let centre = if kappa.abs() < 1e-6 {
                [0.5 * kappa * s * s, s, 0.0]
            } else {
                [(1.0 - a.cos()) / kappa, a.sin() / kappa, 0.0]
            };
            (centre, [a.cos(), -a.sin(), 0.0])
        };
        for j in 0..rings {
            let s = length * j as f32 / (rings - 1) as f32;
            let (centre, normal) = frame_at(s);
            let r = radius * (1.0 + 0.12 * (4.0 * PI * s / length - phase).sin());
            for k in 0..around {
                let theta = 2.0 * PI * k as f32 / around as f32;
                let (sin, cos) = theta.sin_cos();
                // Radial direction cos θ·N + sin θ·B with binormal B = +z.
                positions.extend([
                    centre[0] + r * cos * normal[0],
                    centre[1] + r * cos * normal[1],
                    centre[2] + r * sin,
                ]);
            }
        }
        positions.extend(frame_at(0.0).0);
        positions.extend(frame_at(length).0);
    }
    animation("bending_tube", vertex_count, frames, positions, tube_triangles(around, rings))
}

/// Random triangle soups for the tests: `next(n)` is a deterministic draw in `0..n`.
#[cfg(test)]
pub(crate) fn soup_draws(mut seed: u64) -> impl FnMut(u32) -> u32 {
    move |n: u32| {
        seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        ((seed >> 33) % n as u64) as u32
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::HashMap;

    /// Each directed edge at most once and each undirected edge in at most two triangles:
    /// an edge-manifold, consistently oriented mesh. Returns the number of boundary edges.
    fn check_manifold(a: &Animation) -> usize {
        let mut directed: HashMap<(u32, u32), usize> = HashMap::new();
        for t in &a.triangles {
            assert!(t[0] != t[1] && t[1] != t[2] && t[2] != t[0], "degenerate triangle {t:?}");
            for k in 0..3 {
                *directed.entry((t[k], t[(k + 1) % 3])).or_default() += 1;
            }
        }
        assert!(directed.values().all(|&n| n == 1), "a directed edge is used twice: orientation is inconsistent");
        directed.keys().filter(|&&(x, y)| !directed.contains_key(&(y, x))).count()
    }

    /// Signed volume of a closed mesh in frame f (positive when normals point outward).
    fn volume(a: &Animation, f: usize) -> f64 {
        a.triangles
            .iter()
            .map(|t| {
                let [p, q, r] = t.map(|i| a.position(f, i as usize).map(|x| x as f64));
                (p[0] * (q[1] * r[2] - q[2] * r[1]) - p[1] * (q[0] * r[2] - q[2] * r[0])
                    + p[2] * (q[0] * r[1] - q[1] * r[0]))
                    / 6.0
            })
            .sum()
    }

    #[test]
    fn samples_are_valid_and_move() {
        for &name in NAMES {
            let a = generate(name).unwrap();
            a.validate().unwrap();
            assert!((300..=5000).contains(&a.vertex_count), "{name}: {} vertices", a.vertex_count);
            assert!((30..=60).contains(&a.frame_count), "{name}: {} frames", a.frame_count);
            assert_eq!(a.source.layout, "generated");
            assert!((a.times[1] - 1.0 / 30.0).abs() < 1e-7 && a.times[0] == 0.0);
            // Every vertex is used by some triangle.
            let mut used = vec![false; a.vertex_count];
            a.triangles.iter().flatten().for_each(|&i| used[i as usize] = true);
            assert!(used.iter().all(|&u| u), "{name}: unused vertex");
            // Consecutive frames differ, and the motion is not a rigid one: some edge
            // lengths change between frame 0 and the middle frame.
            for f in 1..a.frame_count {
                assert_ne!(a.frame(f), a.frame(f - 1), "{name}: frames {f} and {} are equal", f - 1);
            }
            let mid = a.frame_count / 2;
            let len = |f: usize, i: u32, j: u32| {
                let (p, q) = (a.position(f, i as usize), a.position(f, j as usize));
                ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)).sqrt()
            };
            let changed =
                a.triangles.iter().filter(|t| (len(0, t[0], t[1]) - len(mid, t[0], t[1])).abs() > 1e-3).count();
            assert!(changed * 10 > a.triangles.len(), "{name}: motion looks rigid ({changed} edges changed)");
            assert_eq!(generate(name).unwrap(), a, "{name}: not deterministic");
        }
        assert!(generate("no_such_sample").is_none());
    }

    #[test]
    fn large_has_the_asked_size_and_is_a_clean_moving_sheet() {
        let a = generate("large-1000x30").unwrap();
        a.validate().unwrap();
        // 31 × 32 = 992 ≤ 1000 vertices.
        assert_eq!((a.vertex_count, a.frame_count), (31 * 32, 30));
        assert_eq!(check_manifold(&a), 2 * (30 + 31));
        assert_eq!(a, large(1000, 30), "not deterministic");
        for f in 1..a.frame_count {
            assert_ne!(a.frame(f), a.frame(f - 1));
        }
        for bad in ["large-", "large-10", "large-x5", "large-3x5", "large-100x1", "large-100000000x100000"] {
            assert!(generate(bad).is_none(), "{bad}");
        }
    }

    #[test]
    fn meshes_are_manifold_and_outward() {
        for name in ["twisting_bar", "bending_tube"] {
            let a = generate(name).unwrap();
            assert_eq!(check_manifold(&a), 0, "{name} should be closed");
            for f in 0..a.frame_count {
                assert!(volume(&a, f) > 0.0, "{name}: frame {f} is inside out");
            }
        }
        let cloth = generate("waving_cloth").unwrap();
        // A 40 × 30 grid has 2·(39 + 29) boundary edges.
        assert_eq!(check_manifold(&cloth), 2 * (39 + 29));
    }
}
