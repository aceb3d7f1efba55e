//! Exact diameter (largest distance between two points) of a point set.
//!
//! Brute force is O(V²): 0.9e9 pair checks for 42k vertices. Instead a k-d tree is
//! searched in pairs of nodes with branch and bound: a pair of boxes whose largest
//! possible distance cannot beat the best distance found so far is skipped. The bounds
//! are conservative, so the result is the exact maximum over all pairs of points.

/// Points per leaf of the k-d tree.
const LEAF: usize = 8;

struct Node {
    lo: [f64; 3],
    hi: [f64; 3],
    start: usize,
    end: usize,
    /// Children, for inner nodes.
    children: Option<(usize, usize)>,
}

/// The largest Euclidean distance between two of the points `xyz` (x, y, z triples;
/// a trailing partial triple is ignored). 0 for fewer than two points.
pub fn diameter(xyz: &[f32]) -> f64 {
    let points: Vec<[f64; 3]> = xyz.chunks_exact(3).map(|p| [p[0] as f64, p[1] as f64, p[2] as f64]).collect();
    diameter2(&points).sqrt()
}

fn d2(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    (0..3).map(|c| (a[c] - b[c]).powi(2)).sum()
}

/// Squared diameter.
fn diameter2(points: &[[f64; 3]]) -> f64 {
    if points.len() < 2 {
        return 0.0;
    }
    let mut order: Vec<usize> = (0..points.len()).collect();
    let mut nodes = Vec::new();
    build(points, &mut order, 0, points.len(), &mut nodes);

    // A good first lower bound from the extreme points along 13 directions.
    let dirs: [[f64; 3]; 13] = [
        [1., 0., 0.],
        [0., 1., 0.],
        [0., 0., 1.],
        [1., 1., 0.],
        [1., -1., 0.],
        [1., 0., 1.],
        [1., 0., -1.],
        [0., 1., 1.],
        [0., 1., -1.],
        [1., 1., 1.],
        [1., 1., -1.],
        [1., -1., 1.],
        [-1., 1., 1.],
    ];
    let mut extremes = Vec::with_capacity(26);
    for d in &dirs {
        let dot = |p: &[f64; 3]| p[0] * d[0] + p[1] * d[1] + p[2] * d[2];
        let (mut imin, mut imax) = (0, 0);
        for (i, p) in points.iter().enumerate() {
            if dot(p) < dot(&points[imin]) {
                imin = i;
            }
            if dot(p) > dot(&points[imax]) {
                imax = i;
            }
        }
        extremes.push(imin);
        extremes.push(imax);
    }
    let mut best = 0.0f64;
    for (k, &i) in extremes.iter().enumerate() {
        for &j in &extremes[k + 1..] {
            best = best.max(d2(&points[i], &points[j]));
        }
    }

    // Depth-first search over node pairs, most promising pair first.
    let mut stack = vec![(0usize, 0usize)];
    while let Some((a, b)) = stack.pop() {
        if upper_bound(&nodes[a], &nodes[b]) <= best {
            continue;
        }
        match (nodes[a].children, nodes[b].children) {
            (None, None) => {
                let (na, nb) = (&nodes[a], &nodes[b]);
                for i in na.start..na.end {
                    let first = if a == b { i + 1 } else { nb.start };
                    for j in first..nb.end {
                        best = best.max(d2(&points[order[i]], &points[order[j]]));
                    }
                }
            }
            _ => {
                let mut pairs: Vec<(usize, usize)> = Vec::with_capacity(3);
                if a == b {
                    let (l, r) = nodes[a].children.expect("inner node when a == b and not both leaves");
                    pairs.extend([(l, l), (l, r), (r, r)]);
                } else {
                    // Split the larger (or the only inner) node.
                    let split_a = match (nodes[a].children, nodes[b].children) {
                        (Some(_), None) => true,
                        (None, Some(_)) => false,
                        _ => extent2(&nodes[a]) >= extent2(&nodes[b]),
                    };
                    if split_a {
                        let (l, r) = nodes[a].children.expect("checked");
                        pairs.extend([(l, b), (r, b)]);
                    } else {
                        let (l, r) = nodes[b].children.expect("checked");
                        pairs.extend([(a, l), (a, r)]);
                    }
                }
                // Push the smaller bounds first so the largest is searched next.
                let mut scored: Vec<(f64, (usize, usize))> =
                    pairs.into_iter().map(|(x, y)| (upper_bound(&nodes[x], &nodes[y]), (x, y))).collect();
                scored.sort_by(|p, q| p.0.total_cmp(&q.0));
                for (ub, pair) in scored {
                    if ub > best {
                        stack.push(pair);
                    }
                }
            }
        }
    }
    best
}

fn extent2(n: &Node) -> f64 {
    d2(&n.lo, &n.hi)
}

/// Largest possible squared distance between a point of box `a` and one of box `b`,
/// widened by a relative 1e-12 so rounding can never prune the true maximum.
fn upper_bound(a: &Node, b: &Node) -> f64 {
    let s: f64 = (0..3)
        .map(|c| {
            let d = (a.hi[c] - b.lo[c]).abs().max((b.hi[c] - a.lo[c]).abs());
            d * d
        })
        .sum();
    s * (1.0 + 1e-12)
}

fn build(points: &[[f64; 3]], order: &mut [usize], start: usize, end: usize, nodes: &mut Vec<Node>) -> usize {
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for &i in &order[start..end] {
        for c in 0..3 {
            lo[c] = lo[c].min(points[i][c]);
            hi[c] = hi[c].max(points[i][c]);
        }
    }
    let id = nodes.len();
    nodes.push(Node { lo, hi, start, end, children: None });
    if end - start > LEAF {
        let axis = (0..3).max_by(|&x, &y| (hi[x] - lo[x]).total_cmp(&(hi[y] - lo[y]))).unwrap_or(0);
        let mid = (start + end) / 2;
        order[start..end].select_nth_unstable_by(mid - start, |&i, &j| points[i][axis].total_cmp(&points[j][axis]));
        let l = build(points, order, start, mid, nodes);
        let r = build(points, order, mid, end, nodes);
        nodes[id].children = Some((l, r));
    }
    id
}

#[cfg(test)]
mod tests {
    use super::*;

    fn brute(xyz: &[f32]) -> f64 {
        let p: Vec<&[f32]> = xyz.chunks_exact(3).collect();
        let mut best = 0.0f64;
        for i in 0..p.len() {
            for j in i + 1..p.len() {
                best = best.max(super::super::dist2(p[i], p[j]));
            }
        }
        best.sqrt()
    }

    /// xorshift64*, to make test point clouds without a dependency.
    fn rng(seed: u64) -> impl FnMut() -> f32 {
        let mut s = seed.max(1);
        move || {
            s ^= s >> 12;
            s ^= s << 25;
            s ^= s >> 27;
            ((s.wrapping_mul(0x2545_f491_4f6c_dd1d) >> 40) as f32) / (1u64 << 24) as f32
        }
    }

    #[test]
    fn matches_brute_force() {
        for seed in 1..40u64 {
            let mut r = rng(seed);
            let n = 2 + (seed as usize * 37) % 700;
            let mut xyz: Vec<f32> = Vec::with_capacity(n * 3);
            for k in 0..n {
                let (u, v, w) = (r(), r(), r());
                match seed % 4 {
                    // Uniform cube, thin elongated box, points on a sphere, many duplicates.
                    0 => xyz.extend([u, v, w]),
                    1 => xyz.extend([10.0 * u, 0.1 * v, 0.01 * w]),
                    2 => {
                        let (th, ph) = (u * std::f32::consts::TAU, (2.0 * v - 1.0).acos());
                        xyz.extend([th.cos() * ph.sin(), th.sin() * ph.sin(), ph.cos()]);
                    }
                    _ => xyz.extend([(k % 5) as f32, 0.0, (k % 3) as f32]),
                }
            }
            assert_eq!(diameter(&xyz), brute(&xyz), "seed {seed}");
        }
    }

    #[test]
    fn small_sets() {
        assert_eq!(diameter(&[]), 0.0);
        assert_eq!(diameter(&[1.0, 2.0, 3.0]), 0.0);
        assert_eq!(diameter(&[0.0, 0.0, 0.0, 3.0, 4.0, 0.0]), 5.0);
        assert_eq!(diameter(&[1.0; 30]), 0.0);
    }
}
