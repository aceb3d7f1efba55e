//! Vertex correspondence between an original frame and a decoded one whose vertices a codec
//! reordered (and possibly merged): nearest neighbours through a uniform grid.
//!
//! Why nearest neighbour is the right match for Draco: every decoded position lies on Draco's
//! quantisation lattice, and the lattice point nearest to an original vertex is the one it was
//! rounded to (per-axis rounding is the nearest point of a cubic lattice), which is occupied by
//! that vertex's own decoded copy. So the nearest decoded vertex is its own decoded copy, or one
//! at exactly the same place (merged or coincident), whose error is the same.
//! For meshopt the lattice argument does not hold for morph deltas, so the match is made on the
//! base frame and refined by whole trajectories (see [`match_trajectories`]).

use std::collections::HashMap;

/// A uniform grid over points in 3D, for nearest and radius queries.
pub struct Grid<'a> {
    points: &'a [f32],
    min: [f64; 3],
    cell: f64,
    cells: HashMap<[i64; 3], Vec<u32>>,
    count: usize,
}

impl<'a> Grid<'a> {
    /// `points`: xyz triples. The cell size aims at about two points per cell.
    pub fn new(points: &'a [f32]) -> Grid<'a> {
        let n = points.len() / 3;
        let mut min = [f64::INFINITY; 3];
        let mut max = [f64::NEG_INFINITY; 3];
        for p in points.chunks_exact(3) {
            for c in 0..3 {
                min[c] = min[c].min(p[c] as f64);
                max[c] = max[c].max(p[c] as f64);
            }
        }
        if n == 0 {
            min = [0.0; 3];
            max = [0.0; 3];
        }
        let ext: Vec<f64> = (0..3).map(|c| (max[c] - min[c]).max(0.0)).collect();
        let vol = ext.iter().map(|e| e.max(1e-12)).product::<f64>();
        let mut cell = (vol * 2.0 / n.max(1) as f64).cbrt();
        let longest = ext.iter().cloned().fold(0.0, f64::max);
        // Flat or thin sets: keep cells no smaller than a fraction of the longest extent.
        cell = cell.max(longest / 4096.0).max(1e-30);
        if !cell.is_finite() {
            cell = 1.0;
        }
        let mut g = Grid { points, min, cell, cells: HashMap::new(), count: n };
        for i in 0..n {
            let k = g.key(&points[i * 3..i * 3 + 3]);
            g.cells.entry(k).or_default().push(i as u32);
        }
        g
    }

    fn key(&self, p: &[f32]) -> [i64; 3] {
        let mut k = [0i64; 3];
        for c in 0..3 {
            k[c] = ((p[c] as f64 - self.min[c]) / self.cell).floor() as i64;
        }
        k
    }

    fn d2(&self, i: u32, p: &[f32]) -> f64 {
        let q = &self.points[i as usize * 3..i as usize * 3 + 3];
        (0..3).map(|c| (q[c] as f64 - p[c] as f64).powi(2)).sum()
    }

    /// Index and squared distance of the point nearest to `p` (`None` on an empty grid).
    pub fn nearest(&self, p: &[f32]) -> Option<(u32, f64)> {
        if self.count == 0 {
            return None;
        }
        let k = self.key(p);
        let mut best: Option<(u32, f64)> = None;
        let mut r: i64 = 0;
        loop {
            // Visit the shell of cells at Chebyshev distance r.
            for dx in -r..=r {
                for dy in -r..=r {
                    for dz in -r..=r {
                        if dx.abs().max(dy.abs()).max(dz.abs()) != r {
                            continue;
                        }
                        if let Some(list) = self.cells.get(&[k[0] + dx, k[1] + dy, k[2] + dz]) {
                            for &i in list {
                                let d = self.d2(i, p);
                                if best.map_or(true, |(_, b)| d < b) {
                                    best = Some((i, d));
                                }
                            }
                        }
                    }
                }
            }
            // Any point in shell r+1 or beyond is at least r·cell away.
            if let Some((_, b)) = best {
                if b.sqrt() <= r as f64 * self.cell {
                    return best;
                }
            }
            r += 1;
            if r > 1 << 20 {
                return best;
            }
        }
    }

    /// Indices of all points within `radius` of `p`.
    pub fn within(&self, p: &[f32], radius: f64) -> Vec<u32> {
        let k = self.key(p);
        let r = (radius / self.cell).ceil() as i64;
        let r2 = radius * radius;
        let mut out = Vec::new();
        if r > 64 {
            // A huge radius: scan everything rather than walk a huge block of cells.
            return (0..self.count as u32).filter(|&i| self.d2(i, p) <= r2).collect();
        }
        for dx in -r..=r {
            for dy in -r..=r {
                for dz in -r..=r {
                    if let Some(list) = self.cells.get(&[k[0] + dx, k[1] + dy, k[2] + dz]) {
                        out.extend(list.iter().copied().filter(|&i| self.d2(i, p) <= r2));
                    }
                }
            }
        }
        out
    }
}

/// For each vertex of `original` (xyz triples), the index of the nearest vertex of `decoded`.
/// Returns `None` when `decoded` is empty.
pub fn match_nearest(original: &[f32], decoded: &[f32]) -> Option<Vec<u32>> {
    let g = Grid::new(decoded);
    original.chunks_exact(3).map(|p| g.nearest(p).map(|(i, _)| i)).collect()
}

/// Matches vertices of two animations given frame-major positions (`frames` frames each).
/// Candidates are the decoded vertices near the original one in frame 0 (within three times the
/// nearest distance plus a small slack); among them the one with the smallest squared distance
/// summed over all frames wins. This tells apart vertices that coarse quantisation put close
/// together in one frame but that move differently.
pub fn match_trajectories(original: &[f32], ov: usize, decoded: &[f32], dv: usize, frames: usize) -> Option<Vec<u32>> {
    if dv == 0 || frames == 0 {
        return None;
    }
    let g = Grid::new(&decoded[..dv * 3]);
    let mut out = Vec::with_capacity(ov);
    for v in 0..ov {
        let p = &original[v * 3..v * 3 + 3];
        let (first, d2) = g.nearest(p)?;
        let radius = 3.0 * d2.sqrt() + 1e-9 + 1e-6 * g.cell;
        let cands = g.within(p, radius);
        let mut best = (first, f64::INFINITY);
        for &c in if cands.is_empty() { std::slice::from_ref(&first) } else { &cands[..] } {
            let mut s = 0.0;
            for f in 0..frames {
                let a = &original[(f * ov + v) * 3..(f * ov + v) * 3 + 3];
                let b = &decoded[(f * dv + c as usize) * 3..(f * dv + c as usize) * 3 + 3];
                s += (0..3).map(|k| (a[k] as f64 - b[k] as f64).powi(2)).sum::<f64>();
                if s >= best.1 {
                    break;
                }
            }
            if s < best.1 {
                best = (c, s);
            }
        }
        out.push(best.0);
    }
    Some(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nearest_matches_brute_force() {
        // A deterministic scatter (LCG), shuffled copy with small noise.
        let mut s: u64 = 7;
        let mut rnd = || {
            s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            ((s >> 33) as f64 / (1u64 << 31) as f64) as f32
        };
        let pts: Vec<f32> = (0..3000).map(|_| rnd() * 10.0).collect();
        let queries: Vec<f32> = (0..300).map(|_| rnd() * 11.0 - 0.5).collect();
        let g = Grid::new(&pts);
        for q in queries.chunks_exact(3) {
            let (i, d) = g.nearest(q).unwrap();
            let brute = pts
                .chunks_exact(3)
                .map(|p| (0..3).map(|c| (p[c] as f64 - q[c] as f64).powi(2)).sum::<f64>())
                .fold(f64::INFINITY, f64::min);
            assert!((d - brute).abs() < 1e-9, "grid {d} brute {brute} at {i}");
        }
    }

    #[test]
    fn trajectories_separate_coincident_base_vertices() {
        // Two vertices at the same base position that move apart: the match must follow motion.
        let orig = vec![0.0, 0.0, 0.0, 0.0, 0.0, 0.0, /* f1 */ 1.0, 0.0, 0.0, -1.0, 0.0, 0.0];
        let dec = vec![0.0, 0.0, 0.0, 0.0, 0.0, 0.0, /* f1 */ -1.0, 0.0, 0.0, 1.0, 0.0, 0.0];
        assert_eq!(match_trajectories(&orig, 2, &dec, 2, 2).unwrap(), vec![1, 0]);
    }
}
