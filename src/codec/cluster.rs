//! k-means clustering of vertex trajectories with the L1 distance (the paper's best
//! choice), and the coding of the cluster labels.
//!
//! With the L1 distance the centre that minimises a cluster's cost is the
//! coordinate-wise median, so the update step takes medians (k-medians). Seeding is
//! k-means++ driven by a fixed-seed generator: the same input gives the same clusters
//! whatever the thread count.

use rayon::prelude::*;

/// Trajectories as a dense row-major matrix: one row of `dim` values per vertex.
pub struct Trajectories<'a> {
    pub data: &'a [f32],
    pub dim: usize,
}

impl Trajectories<'_> {
    pub fn len(&self) -> usize {
        self.data.len().checked_div(self.dim).unwrap_or(0)
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    fn row(&self, i: usize) -> &[f32] {
        &self.data[i * self.dim..(i + 1) * self.dim]
    }
}

fn l1(a: &[f32], b: &[f32]) -> f64 {
    // f32 partial sums in chunks keep this fast; the total goes to f64.
    a.chunks(64)
        .zip(b.chunks(64))
        .map(|(x, y)| x.iter().zip(y).map(|(p, q)| (p - q).abs()).sum::<f32>() as f64)
        .sum()
}

/// [`l1`], or `None` as soon as its partial sum shows that the distance is above `bound`
/// (or equal to it, unless `ties` count): partial sums only grow, so the answer is the same.
fn l1_below(a: &[f32], b: &[f32], bound: f64, ties: bool) -> Option<f64> {
    let mut sum = 0f64;
    for (x, y) in a.chunks(64).zip(b.chunks(64)) {
        sum += x.iter().zip(y).map(|(p, q)| (p - q).abs()).sum::<f32>() as f64;
        if sum > bound || (sum == bound && !ties) {
            return None;
        }
    }
    Some(sum)
}

/// A small deterministic generator (SplitMix64).
struct SplitMix(u64);

impl SplitMix {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    fn unit(&mut self) -> f64 {
        (self.next() >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// Result of clustering.
pub struct Clustering {
    /// Cluster of each trajectory, in `0..k`.
    pub labels: Vec<u32>,
    /// Number of clusters actually used (empty ones are removed and labels renumbered).
    pub k: usize,
    pub iterations: usize,
}

/// Clusters the trajectories into at most `k` clusters.
pub fn kmeans_l1(t: &Trajectories, k: usize, max_iterations: usize) -> Clustering {
    let n = t.len();
    let k = k.clamp(1, n.max(1));
    if n == 0 {
        return Clustering { labels: Vec::new(), k: 0, iterations: 0 };
    }
    let mut centres = seed(t, k);
    let mut labels = vec![u32::MAX; n];
    let mut iterations = 0;
    while iterations < max_iterations {
        iterations += 1;
        let new: Vec<(u32, f64)> = (0..n)
            .into_par_iter()
            .map(|i| {
                let row = t.row(i);
                // The previous centre first: it is usually the nearest, and its distance
                // lets the others stop early. The winner is the one an ascending scan with
                // strict `<` picks (least distance, then least index).
                let previous = labels[i];
                let first = if (previous as usize) < k { previous as usize } else { 0 };
                let mut best = (first as u32, l1(row, &centres[first * t.dim..(first + 1) * t.dim]));
                for (c, centre) in centres.chunks(t.dim).enumerate() {
                    if c == first {
                        continue;
                    }
                    if let Some(d) = l1_below(row, centre, best.1, (c as u32) < best.0) {
                        if d < best.1 || (d == best.1 && (c as u32) < best.0) {
                            best = (c as u32, d);
                        }
                    }
                }
                best
            })
            .collect();
        let changed = new.iter().zip(&labels).filter(|(a, b)| a.0 != **b).count();
        for (l, (c, _)) in labels.iter_mut().zip(&new) {
            *l = *c;
        }
        if changed == 0 {
            break;
        }
        // Update: coordinate-wise medians; an empty cluster takes the point farthest
        // from its centre, so that k clusters stay in use.
        let mut members: Vec<Vec<usize>> = vec![Vec::new(); k];
        for (i, &l) in labels.iter().enumerate() {
            members[l as usize].push(i);
        }
        let updated: Vec<Option<Vec<f32>>> = members.par_iter().map(|m| median(t, m)).collect();
        let mut taken = vec![false; n];
        for (c, u) in updated.into_iter().enumerate() {
            match u {
                Some(centre) => centres[c * t.dim..(c + 1) * t.dim].copy_from_slice(&centre),
                None => {
                    let far = (0..n)
                        .filter(|&i| !taken[i] && members[labels[i] as usize].len() > 1)
                        .max_by(|&a, &b| new[a].1.total_cmp(&new[b].1).then(b.cmp(&a)));
                    if let Some(i) = far {
                        taken[i] = true;
                        centres[c * t.dim..(c + 1) * t.dim].copy_from_slice(t.row(i));
                    }
                }
            }
        }
    }
    // Renumber so that used clusters are 0..k' in order of first appearance.
    let mut map = vec![u32::MAX; k];
    let mut next = 0u32;
    for l in labels.iter_mut() {
        if map[*l as usize] == u32::MAX {
            map[*l as usize] = next;
            next += 1;
        }
        *l = map[*l as usize];
    }
    Clustering { labels, k: next as usize, iterations }
}

fn median(t: &Trajectories, members: &[usize]) -> Option<Vec<f32>> {
    if members.is_empty() {
        return None;
    }
    let mut column = vec![0f32; members.len()];
    let mid = members.len() / 2;
    Some(
        (0..t.dim)
            .map(|d| {
                for (x, &i) in column.iter_mut().zip(members) {
                    *x = t.data[i * t.dim + d];
                }
                *column.select_nth_unstable_by(mid, |a, b| a.total_cmp(b)).1
            })
            .collect(),
    )
}

/// k-means++ seeding with L1 distances and a fixed seed.
fn seed(t: &Trajectories, k: usize) -> Vec<f32> {
    let n = t.len();
    let mut rng = SplitMix(0x00C0_DDAC);
    let first = (rng.next() % n as u64) as usize;
    let mut centres = t.row(first).to_vec();
    let mut dist: Vec<f64> = (0..n).into_par_iter().map(|i| l1(t.row(i), t.row(first))).collect();
    for _ in 1..k {
        let total: f64 = dist.iter().sum();
        let pick = if total > 0.0 {
            let mut target = rng.unit() * total;
            let mut chosen = n - 1;
            for (i, &d) in dist.iter().enumerate() {
                if target < d {
                    chosen = i;
                    break;
                }
                target -= d;
            }
            chosen
        } else {
            (rng.next() % n as u64) as usize
        };
        let c = t.row(pick).to_vec();
        dist.par_iter_mut().enumerate().for_each(|(i, d)| *d = d.min(l1(t.row(i), &c)));
        centres.extend_from_slice(&c);
    }
    centres
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn separates_obvious_groups_deterministically() {
        // Three groups of 1-D "trajectories" of dimension 4 around 0, 10 and 20.
        let mut data = Vec::new();
        for i in 0..60 {
            let base = (i % 3) as f32 * 10.0;
            for d in 0..4 {
                data.push(base + ((i * 7 + d) % 5) as f32 * 0.1);
            }
        }
        let t = Trajectories { data: &data, dim: 4 };
        let a = kmeans_l1(&t, 3, 50);
        assert_eq!(a.k, 3);
        for i in 0..60 {
            for j in 0..60 {
                assert_eq!(a.labels[i] == a.labels[j], i % 3 == j % 3);
            }
        }
        let b = kmeans_l1(&t, 3, 50);
        assert_eq!(a.labels, b.labels);
    }

    #[test]
    fn more_clusters_than_points_and_duplicates() {
        let data = vec![1.0f32; 12];
        let t = Trajectories { data: &data, dim: 3 };
        let c = kmeans_l1(&t, 8, 10);
        assert!(c.k >= 1 && c.k <= 4);
        assert!(c.labels.iter().all(|&l| (l as usize) < c.k));
    }
}
