//! Per-cluster trajectory PCA: mean trajectory A, eigenvectors of the autocorrelation
//! C = S·Sᵀ (or of the smaller Gram matrix SᵀS, which has the same non-zero spectrum),
//! and the basis size N chosen by equation 3 of the paper.

use super::eigen;
use nalgebra::{DMatrix, DVector};
use std::sync::Mutex;

/// The PCA of one cluster's trajectories (before quantisation).
pub struct ClusterPca {
    /// Mean trajectory A (length D = 3F).
    pub mean: Vec<f64>,
    /// Basis vectors E_j as columns (D × N), most important first, orthonormal.
    pub basis: DMatrix<f64>,
    /// Root-mean-square of each basis vector's coefficients over the cluster.
    pub coefficient_rms: Vec<f64>,
    /// The average PCA error (equation 3) reached with N vectors.
    pub error: f64,
}

/// `rows`: the cluster's trajectories, n × D row-major. `edge_length`: the average edge
/// length l of the animation. Picks the smallest N ≤ `max_basis` whose equation-3 error
/// is at most `threshold`.
pub fn cluster_pca(rows: &[f32], dim: usize, edge_length: f64, threshold: f64, max_basis: usize) -> ClusterPca {
    let mean = mean_trajectory(rows, dim);
    let n = rows.len() / dim;
    let limit = max_basis.min(dim).min(n.saturating_sub(1));
    // Nothing to decompose when the mean alone is good enough (static parts).
    let error = centred_error(rows, dim, &mean, edge_length);
    if error <= threshold || limit == 0 {
        return ClusterPca { mean, basis: DMatrix::zeros(dim, 0), coefficient_rms: Vec::new(), error };
    }
    decompose(rows, dim, max_basis).truncate(rows, edge_length, threshold)
}

/// The eigen-decomposition of one cluster's trajectories, before N is chosen: computed
/// once and truncated for any number of thresholds (rate control tries many).
pub struct Decomposition {
    pub mean: Vec<f64>,
    /// Eigenvalues of every direction found, largest first.
    values: Vec<f64>,
    /// The first of those directions (unit eigenvectors as columns), as many as [`First`]
    /// asked for and [`Decomposition::release`] left: the directions of up to `max_basis` per
    /// cluster are the frames' size again (17 MB of f64 on samba), and a threshold takes a few
    /// of them. A threshold that needs more computes them again from the rows, the same bits.
    held: Mutex<DMatrix<f64>>,
    /// The `decompose` bound and metric, to compute the directions again.
    max_basis: usize,
    edges: Option<EdgeMetric>,
    dim: usize,
    /// Equation-3 errors with 0, 1, 2, … vectors, as far as a truncation needed them: a
    /// later threshold that they answer costs nothing.
    curve: Mutex<ErrorCurve>,
}

/// Where a truncation stops: at an equation-3 error, or at a basis size.
#[derive(Clone, Copy)]
enum Stop {
    Error(f64),
    Count(usize),
}

#[derive(Default)]
struct ErrorCurve {
    edge_length: f64,
    /// `errors[n]`: the error with the first n vectors.
    errors: Vec<f64>,
    /// Root-mean-square coefficient of each vector taken.
    rms: Vec<f64>,
    /// No further vector can be taken (rank reached or all vectors taken).
    complete: bool,
    /// How many vectors the last truncation took, and the most any took.
    last: usize,
    most: usize,
    /// Directions [`Decomposition::reserve`] asked to keep.
    room: usize,
}

impl ErrorCurve {
    /// Whether the errors were measured for this edge length (an empty curve measured none).
    fn measures(&self, edge_length: f64) -> bool {
        self.edge_length == edge_length && !self.errors.is_empty()
    }

    /// Where a truncation stops, if the errors measured so far tell it: the first size that
    /// meets the error or the count, or the last one once no vector is left.
    fn answer(&self, stop: Stop) -> Option<usize> {
        let known = match stop {
            Stop::Error(threshold) => self.errors.iter().position(|&e| e <= threshold),
            Stop::Count(c) => (c < self.errors.len()).then_some(c),
        };
        known.or_else(|| self.complete.then(|| self.errors.len() - 1))
    }
}

/// The decomposition of `rows` (n × D row-major) into at most `max_basis` directions.
pub fn decompose(rows: &[f32], dim: usize, max_basis: usize) -> Decomposition {
    decompose_with(rows, dim, max_basis, None, First::All)
}

/// [`decompose`] in the metric of `edges` when given (see [`EdgeMetric`]), with the
/// directions that `first` asks for computed at once (the others when a truncation needs them).
pub fn decompose_with(rows: &[f32], dim: usize, max_basis: usize, edges: Option<EdgeMetric>, first: First) -> Decomposition {
    let mean = mean_trajectory(rows, dim);
    let (values, vectors) = directions(rows, dim, &mean, max_basis, edges.as_ref(), first);
    Decomposition { mean, values, held: Mutex::new(vectors), max_basis, dim, edges, curve: Mutex::new(ErrorCurve::default()) }
}

/// Which directions a decomposition computes at once. Its eigenvalues are all known first,
/// and in the paper's metric each vector costs D² (the reduction D³): a cluster's basis takes
/// 20 to 40 of `max_basis` (200). In the edge metric a direction's value is its plain energy,
/// known only from its vector, so every one is computed there.
#[derive(Clone, Copy, Debug)]
pub enum First {
    All,
    /// Those that the eigenvalues say equation 3 takes at `threshold` for `edge_length`
    /// ([`Decomposition::estimated_count`]), and half as many again and 8 more.
    ForError { edge_length: f64, threshold: f64 },
    Count(usize),
}

impl First {
    fn count(self, values: &[f64], n: usize, dim: usize) -> usize {
        match self {
            First::All => values.len(),
            First::ForError { edge_length, threshold } => {
                let c = estimated_count(values, n, dim, edge_length, threshold);
                c + c / 2 + 8
            }
            First::Count(c) => c,
        }
    }
}

/// Edges between a cluster's trajectories and their weights: the directions are then those
/// of C = Sᵀ(I + Λ + L)S, with L the graph Laplacian of the weighted edges (and Λ the weight of
/// rows that no edge touches, see [`EdgeMetric::lone`]), instead of SᵀS. A
/// direction is so chosen for the squared error of the trajectories plus that of the
/// weighted differences along edges. STED (the error the encoder is asked to meet) sees
/// edges' relative changes in length, not where a neighbourhood sits: with weight
/// (w · l / l_e)², what a basis leaves out of an edge of length l_e counts as STED counts it.
pub struct EdgeMetric {
    /// Row r's neighbours are `neighbours[offsets[r]..offsets[r + 1]]` (each edge both ways).
    offsets: Vec<u32>,
    neighbours: Vec<(u32, f64)>,
    /// The weight of a row that no edge touches, on its own error: the mean of the rows'
    /// summed edge weights, so that it counts as much as a row with edges (a vertex in no
    /// triangle, or whose neighbours are all in other clusters, would otherwise be left to
    /// a basis that serves the others: twice the error of the plain PCA in
    /// `tests/integration/hostile_geometry.rs`).
    lone: f64,
}

impl EdgeMetric {
    /// `edges`: pairs of row indices (each once, in any order) of `rows` (n × D); each
    /// weighted (`weight` · `edge_length` / its mean length over the rows' frames)². Pairs
    /// of coincident trajectories (length 0) are left out.
    pub fn new(rows: &[f32], dim: usize, edges: &[(u32, u32)], weight: f64, edge_length: f64) -> EdgeMetric {
        let n = rows.len() / dim.max(1);
        let frames = (dim / 3).max(1) as f64;
        let mut weighted: Vec<(u32, u32, f64)> = Vec::with_capacity(2 * edges.len());
        for &(a, b) in edges {
            let (ra, rb) = (&rows[a as usize * dim..(a as usize + 1) * dim], &rows[b as usize * dim..(b as usize + 1) * dim]);
            let length = ra
                .chunks_exact(3)
                .zip(rb.chunks_exact(3))
                .map(|(p, q)| (0..3).map(|c| (p[c] as f64 - q[c] as f64).powi(2)).sum::<f64>().sqrt())
                .sum::<f64>()
                / frames;
            if length > 0.0 && length.is_finite() {
                let k = (weight * edge_length / length).powi(2);
                weighted.push((a, b, k));
                weighted.push((b, a, k));
            }
        }
        weighted.sort_unstable_by_key(|x| (x.0, x.1));
        let mut offsets = vec![0u32; n + 1];
        for &(a, _, _) in &weighted {
            offsets[a as usize + 1] += 1;
        }
        for r in 0..n {
            offsets[r + 1] += offsets[r];
        }
        let connected = (0..n).filter(|&r| offsets[r + 1] > offsets[r]).count();
        let lone = if connected > 0 { weighted.iter().map(|w| w.2).sum::<f64>() / connected as f64 } else { 0.0 };
        EdgeMetric { offsets, neighbours: weighted.into_iter().map(|(_, b, k)| (b, k)).collect(), lone }
    }

    /// The row's edges, each with its weight.
    fn edges_of(&self, r: usize) -> &[(u32, f64)] {
        &self.neighbours[self.offsets[r] as usize..self.offsets[r + 1] as usize]
    }

    /// The weight on the row's own error beyond 1: [`EdgeMetric::lone`] for a row without edges.
    fn own(&self, r: usize) -> f64 {
        if self.offsets[r + 1] > self.offsets[r] { 0.0 } else { self.lone }
    }

    /// Row r of (I + Λ + L)S for S the rows centred on `mean`: (1 + λ_r)(s_r − m) + Σ k (s_r − s_u),
    /// λ_r the [`EdgeMetric::own`] weight.
    fn row(&self, rows: &[f32], dim: usize, mean: &[f64], r: usize, out: &mut [f64]) {
        let own = &rows[r * dim..(r + 1) * dim];
        let scale = 1.0 + self.own(r);
        for ((o, &x), &m) in out.iter_mut().zip(own).zip(mean) {
            *o = scale * (x as f64 - m);
        }
        for &(u, k) in self.edges_of(r) {
            let other = &rows[u as usize * dim..(u as usize + 1) * dim];
            for ((o, &x), &y) in out.iter_mut().zip(own).zip(other) {
                *o += k * (x as f64 - y as f64);
            }
        }
    }
}

/// The principal directions of `rows` around `mean` (in the metric of `edges`): the same bits
/// on every call.
fn directions(rows: &[f32], dim: usize, mean: &[f64], max_basis: usize, edges: Option<&EdgeMetric>, first: First) -> (Vec<f64>, DMatrix<f64>) {
    let n = rows.len() / dim;
    let limit = max_basis.min(dim).min(n.saturating_sub(1));
    if limit == 0 {
        return (Vec::new(), DMatrix::zeros(dim, 0));
    }
    match edges {
        Some(e) if !e.neighbours.is_empty() => metric_directions(rows, dim, mean, limit, e),
        _ => principal_directions(rows, dim, mean, limit, first),
    }
}

/// The top `m` eigenpairs of Sᵀ(I + Λ + L)S (D × D), from whichever of the D × D and the n × n
/// matrices is smaller.
fn metric_directions(rows: &[f32], dim: usize, mean: &[f64], m: usize, edges: &EdgeMetric) -> (Vec<f64>, DMatrix<f64>) {
    let vectors = canonical_signs(if rows.len() / dim < dim {
        small_metric_directions(rows, dim, mean, m, edges)
    } else {
        gram_metric_directions(rows, dim, mean, m, edges)
    });
    (plain_energies(rows, mean, &vectors), vectors)
}

/// Each direction's plain energy Σ (s·e)², what it takes off the squared error: equation 3's
/// estimates and the equal-slope gains read the values so, whatever chose the vectors.
fn plain_energies(rows: &[f32], mean: &[f64], vectors: &DMatrix<f64>) -> Vec<f64> {
    use rayon::prelude::*;
    (0..vectors.ncols()).into_par_iter().map(|j| coefficients(rows, mean, &vectors.column(j)).iter().map(|y| y * y).sum()).collect()
}

/// [`metric_directions`] from the D × D matrix, made as the upper triangle of Sᵀ·Z with
/// Z = (I + Λ + L)S, a block of rows at a time (a symmetric matrix: only rounding tells the
/// triangles apart, and one of them is kept).
fn gram_metric_directions(rows: &[f32], dim: usize, mean: &[f64], m: usize, edges: &EdgeMetric) -> DMatrix<f64> {
    let n = rows.len() / dim;
    let mut upper = upper_zeros(dim);
    let (mut s, mut z) = (Vec::new(), Vec::new());
    let mut row = vec![0f64; dim];
    // Two blocks (S's and Z's) in flight per worker: a quarter of the Gram's block each.
    const BLOCK: usize = GRAM_BLOCK / 4;
    for start in (0..n).step_by(BLOCK) {
        let r = BLOCK.min(n - start);
        s.clear();
        s.resize(r * dim, 0f64);
        z.clear();
        z.resize(r * dim, 0f64);
        for i in 0..r {
            let own = &rows[(start + i) * dim..(start + i + 1) * dim];
            edges.row(rows, dim, mean, start + i, &mut row);
            for d in 0..dim {
                s[d * r + i] = own[d] as f64 - mean[d];
                z[d * r + i] = row[d];
            }
        }
        add_cross(&mut upper, &s, &z, r);
    }
    eigen::largest(mirror(upper), m, RANK_TOLERANCE, |v| v.len()).1
}

/// Locks, taking the data of a poisoned lock (a panic elsewhere leaves it consistent).
fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

impl Decomposition {
    /// The smallest basis whose equation-3 error on `rows` (the rows it was computed from)
    /// is at most `threshold`.
    pub fn truncate(&self, rows: &[f32], edge_length: f64, threshold: f64) -> ClusterPca {
        self.truncate_by(rows, edge_length, Stop::Error(threshold))
    }

    /// The first `count` vectors (fewer where the rank or `max_basis` runs out): a basis
    /// size chosen by another rule than equation 3.
    pub fn truncate_to(&self, rows: &[f32], edge_length: f64, count: usize) -> ClusterPca {
        self.truncate_by(rows, edge_length, Stop::Count(count))
    }

    /// The size [`Decomposition::truncate`] takes at `threshold`, where the errors already
    /// measured tell it (`None` where it would have to measure more): no pass over the rows.
    pub fn known_count(&self, edge_length: f64, threshold: f64) -> Option<usize> {
        let curve = lock(&self.curve);
        curve.measures(edge_length).then(|| curve.answer(Stop::Error(threshold))).flatten()
    }

    /// The eigenvalues λ_j = Σ_i y_ij² (n · rms_j²) of the directions before the rank: what
    /// vector j takes off the cluster's squared error, known without a pass over the rows.
    pub fn gains(&self) -> &[f64] {
        &self.values[..self.usable()]
    }

    /// The basis size at equal slope: vectors are taken while λ_j ≥ `slope` · `cost`, the
    /// gain of each paying for its bits (λ_j fall, so the first that does not ends it).
    pub fn count_at_slope(&self, slope: f64, cost: f64) -> usize {
        let gains = self.gains();
        gains.iter().position(|&g| g < slope * cost).unwrap_or(gains.len())
    }

    /// λ / cost where equation 3 at `threshold` (as the eigenvalues estimate it, for `n`
    /// rows) ends this cluster's basis: between the last vector it takes and the first it
    /// leaves. `None` without any direction.
    fn slope_at(&self, n: usize, edge_length: f64, threshold: f64, cost: f64) -> Option<f64> {
        let gains = self.gains();
        let last = gains.len().checked_sub(1)?;
        let count = self.estimated_count(n, edge_length, threshold).min(last + 1);
        let (a, b) = (gains[count.saturating_sub(1)], gains[count.min(last)]);
        Some((a * b).sqrt() / cost)
    }

    fn truncate_by(&self, rows: &[f32], edge_length: f64, stop: Stop) -> ClusterPca {
        let mut curve = lock(&self.curve);
        if !curve.measures(edge_length) {
            *curve = ErrorCurve { edge_length, errors: vec![centred_error(rows, self.dim, &self.mean, edge_length)], ..Default::default() };
            curve.complete = self.values.is_empty();
        }
        let mut held = lock(&self.held);
        let chosen = match curve.answer(stop) {
            Some(n) => n,
            None => self.extend(&mut curve, &mut held, rows, stop),
        };
        self.hold_at_least(&mut held, rows, chosen);
        curve.last = chosen;
        curve.most = curve.most.max(chosen);
        ClusterPca {
            mean: self.mean.clone(),
            basis: held.columns(0, chosen).into_owned(),
            coefficient_rms: curve.rms[..chosen].to_vec(),
            error: curve.errors[chosen],
        }
    }

    /// Drops the directions beyond those needed soon. With `spare` (the analysis rate
    /// control is trying), keeps those the most demanding truncation took and 8 more, since the
    /// search comes back to its earlier thresholds and computing the directions again costs
    /// the PCA again; without, those the last truncation took and half as many again (the
    /// best shape's analysis, which the search comes back to near its last threshold).
    pub fn release(&self, spare: bool) {
        let curve = lock(&self.curve);
        let keep = if spare { (curve.most + 8).max(curve.room) } else { curve.last + curve.last / 2 + 8 };
        drop(curve);
        self.keep(keep);
    }

    /// Keeps the first `count` directions, also through later releases with spare.
    pub fn reserve(&self, count: usize) {
        lock(&self.curve).room = count;
        self.keep(count);
    }

    /// Drops the directions beyond the first `count`.
    pub fn keep(&self, count: usize) {
        let mut held = lock(&self.held);
        if count < held.ncols() {
            *held = held.columns(0, count).into_owned();
        }
    }

    /// How many vectors the eigenvalues say an error of `threshold` takes, for `n` rows: the
    /// mean absolute residual is about 0.8 of its root mean square (cheap: no pass over the rows).
    pub fn estimated_count(&self, n: usize, edge_length: f64, threshold: f64) -> usize {
        estimated_count(&self.values[..self.usable()], n, self.dim, edge_length, threshold)
    }

    /// The directions before the rank: beyond it, eigenvalues are rounding noise and no
    /// vector there is taken.
    fn usable(&self) -> usize {
        usable(&self.values)
    }

    /// Makes sure the first `count` directions are held, computing them again (and half as
    /// many more, as a truncation that needs more may soon need more again) if released or
    /// never computed.
    fn hold_at_least(&self, held: &mut DMatrix<f64>, rows: &[f32], count: usize) {
        if held.ncols() < count.min(self.values.len()) {
            let first = First::Count(count + count / 2 + 8);
            let (values, vectors) = directions(rows, self.dim, &self.mean, self.max_basis, self.edges.as_ref(), first);
            debug_assert_eq!(values, self.values, "the directions are computed again with other bits");
            *held = vectors;
        }
    }

    /// Takes vectors beyond those `curve` knows until the error is at most `threshold` or
    /// no vector is left; returns how many are taken.
    ///
    /// The residual S − Σ yⱼeⱼᵀ is not held (it is the size of the cluster's trajectories in
    /// f64): the errors of a round of vectors are summed in one pass over the elements, each
    /// element's residual made by its chain of subtractions over the vectors in order and
    /// added to each vector's sum in the elements' column-major order. Those are the
    /// operations, in the order, of subtracting one vector at a time from a held residual:
    /// the same bits.
    fn extend(&self, curve: &mut ErrorCurve, held: &mut DMatrix<f64>, rows: &[f32], stop: Stop) -> usize {
        let dim = self.dim;
        let n = rows.len() / dim;
        let scale = 1.0 / (curve.edge_length.max(f64::MIN_POSITIVE) * (n * dim).max(1) as f64);
        let usable = self.usable();
        let mut known = curve.errors.len() - 1;
        let mut y: Vec<Vec<f64>> = Vec::new();
        while known < usable {
            // The round ends a little past where the eigenvalues say the error falls under the
            // threshold, and at least doubles the vectors, so that a poor guess costs few rounds.
            let guess = match stop {
                Stop::Error(threshold) => self.estimated_count(n, curve.edge_length, threshold),
                Stop::Count(c) => c,
            };
            let mut end = usable.min((guess + 4).max(2 * known + 8));
            // The directions held come first: more are computed again only when those run out.
            if held.ncols() > known {
                end = end.min(held.ncols());
            }
            self.hold_at_least(held, rows, end);
            while y.len() < end {
                y.push(coefficients(rows, &self.mean, &held.column(y.len())));
            }
            // Each row's coefficients side by side, for the chains' inner loop.
            let mut by_row = vec![0f64; n * end];
            for (j, yj) in y.iter().take(end).enumerate() {
                for (i, &c) in yj.iter().enumerate() {
                    by_row[i * end + j] = c;
                }
            }
            let mut sums = vec![0f64; end];
            let mut e = vec![0f64; end];
            for d in 0..dim {
                for (j, x) in e.iter_mut().enumerate() {
                    *x = held[(d, j)];
                }
                let m = self.mean[d];
                for (i, yi) in by_row.chunks_exact(end).enumerate() {
                    let mut r = rows[i * dim + d] as f64 - m;
                    for ((&c, &ej), sum) in yi.iter().zip(&e).zip(sums.iter_mut()) {
                        r -= c * ej;
                        *sum += r.abs();
                    }
                }
            }
            for j in known..end {
                // nalgebra's norm (as the one-threshold code had it), so both give the same bits.
                curve.rms.push((nalgebra::DVector::from_column_slice(&y[j]).norm_squared() / n as f64).sqrt());
                curve.errors.push(sums[j] * scale);
            }
            match stop {
                Stop::Error(threshold) => {
                    if let Some(p) = curve.errors[known + 1..].iter().position(|&x| x <= threshold) {
                        return known + 1 + p;
                    }
                }
                Stop::Count(c) if c < curve.errors.len() => return c,
                Stop::Count(_) => {}
            }
            known = end;
        }
        curve.complete = true;
        curve.errors.len() - 1
    }
}

/// The count of [`Decomposition::estimated_count`] from the eigenvalues (largest first) of
/// `n` rows of `dim`: the mean absolute residual is about 0.8 of its root mean square.
fn estimated_count(values: &[f64], n: usize, dim: usize, edge_length: f64, threshold: f64) -> usize {
    let usable = usable(values);
    let size = (n * dim).max(1) as f64;
    let error = |tail: f64| 0.8 * (tail.max(0.0) / size).sqrt() / edge_length.max(f64::MIN_POSITIVE);
    let mut tail: f64 = values[..usable].iter().sum();
    let mut count = 0;
    while count < usable && error(tail) > threshold {
        tail -= values[count];
        count += 1;
    }
    count
}

/// How many of `values` (largest first) come before the rank.
fn usable(values: &[f64]) -> usize {
    let top = values.first().copied().unwrap_or(0.0).max(1e-300);
    values.iter().position(|&v| v <= RANK_TOLERANCE * top).unwrap_or(values.len())
}

/// The slope of the equal-slope basis sizes ([`Decomposition::count_at_slope`]) for one
/// segment's clusters (each with its row count and the cost of one of its vectors): where
/// equation 3 at `threshold` would end them, on average in ln, weighted by rows. So the
/// threshold keeps its scale whatever the animation, and a larger one still takes fewer
/// vectors. Infinite (no vector) when no cluster has a direction.
pub fn equal_slope<'d>(clusters: impl Iterator<Item = (&'d Decomposition, usize, f64)>, edge_length: f64, threshold: f64) -> f64 {
    let (mut sum, mut weight) = (0.0, 0.0);
    for (d, n, cost) in clusters {
        if let Some(g) = d.slope_at(n, edge_length, threshold, cost).filter(|&g| g > 0.0) {
            sum += n as f64 * g.ln();
            weight += n as f64;
        }
    }
    if weight > 0.0 {
        (sum / weight).exp()
    } else {
        f64::INFINITY
    }
}

fn mean_trajectory(rows: &[f32], dim: usize) -> Vec<f64> {
    let n = rows.len() / dim;
    let mut mean = vec![0f64; dim];
    for r in rows.chunks(dim) {
        for (m, &x) in mean.iter_mut().zip(r) {
            *m += x as f64;
        }
    }
    mean.iter_mut().for_each(|m| *m /= n.max(1) as f64);
    mean
}

/// Equation 3 with no basis vector: the error of the mean trajectory alone.
fn centred_error(rows: &[f32], dim: usize, mean: &[f64], edge_length: f64) -> f64 {
    let n = rows.len() / dim;
    let scale = 1.0 / (edge_length.max(f64::MIN_POSITIVE) * (n * dim).max(1) as f64);
    // Summed in the order of `err_of` over S (column-major), so both give the same value.
    let mut sum = 0.0;
    for d in 0..dim {
        for i in 0..n {
            sum += (rows[i * dim + d] as f64 - mean[d]).abs();
        }
    }
    sum * scale
}

/// S·e for S the rows centred on `mean`: each coefficient summed over D in order (the
/// order, and the centring, of S·e over S as an f64 matrix, so the same bits).
fn coefficients(rows: &[f32], mean: &[f64], e: &nalgebra::DVectorView<f64>) -> Vec<f64> {
    rows.chunks_exact(mean.len().max(1))
        .map(|row| {
            let mut y = 0f64;
            for ((&x, &m), &ek) in row.iter().zip(mean).zip(e.iter()) {
                y += (x as f64 - m) * ek;
            }
            y
        })
        .collect()
}

/// Eigenvalues below this fraction of the largest are taken as zero (beyond the rank).
const RANK_TOLERANCE: f64 = 1e-12;

/// The top `m` eigenpairs of SᵀS (D × D) for S the rows centred on `mean`, computed from
/// whichever of SᵀS and SSᵀ is smaller.
fn principal_directions(rows: &[f32], dim: usize, mean: &[f64], m: usize, first: First) -> (Vec<f64>, DMatrix<f64>) {
    let n = rows.len() / dim;
    let wanted = |values: &[f64]| first.count(values, n, dim);
    let (values, vectors) = if n >= dim {
        // SᵀS straight from the rows: S in f64 (n × D) is not made, a large cluster's
        // biggest matrix beside the rows (two of them in flight at the encoder's peak).
        eigen::largest(gram_of_rows(rows, dim, mean), m, RANK_TOLERANCE, wanted)
    } else {
        // SSᵀ from the rows, a few coordinates at a time (Sᵀ in f64, D × n, was the largest
        // matrix of pcow's one-shot peak); Sᵀu is summed from the rows.
        // Beyond the rank (not returned), eigenvalues are rounding noise and Sᵀu points anywhere.
        let (mut vals, u) = eigen::largest(gram_between_rows(rows, dim, mean), m, RANK_TOLERANCE, wanted);
        let mut cols: Vec<DVector<f64>> = Vec::new();
        for i in 0..u.ncols() {
            let v = centred_product(rows, mean, u.column(i).as_slice());
            let Some(v) = orthonormal_to(&cols, v) else {
                vals.truncate(i);
                break;
            };
            cols.push(v);
        }
        // The n × n eigenvectors go before the columns are copied into one matrix.
        drop(u);
        let vecs = if cols.is_empty() { DMatrix::zeros(dim, 0) } else { DMatrix::from_columns(&cols) };
        (vals, vecs)
    };
    (values, canonical_signs(vectors))
}

/// [`metric_directions`] for fewer rows than dimensions, from n × n matrices (a cluster of a
/// few hundred trajectories of many frames: the D × D matrices would be the frames' size
/// again). With M = I + Λ + L = R·Rᵀ (Cholesky; M is positive definite), the eigenvectors y of
/// H = Rᵀ(SSᵀ)R give those of Sᵀ M S as Sᵀ R y, with the same eigenvalues.
fn small_metric_directions(rows: &[f32], dim: usize, mean: &[f64], m: usize, edges: &EdgeMetric) -> DMatrix<f64> {
    let n = rows.len() / dim;
    // Each n × n matrix is dropped as soon as the next is made: a cluster of nearly D rows
    // holds several of the frames' size in flight otherwise.
    let g = gram_between_rows(rows, dim, mean);
    // M, then its Cholesky factor in place (lower triangle, column-major), by plain loops;
    // what is above the diagonal (M's entries) is never read again.
    let mut r = vec![0f64; n * n];
    for row in 0..n {
        r[row * n + row] = 1.0 + edges.own(row);
        for &(u, k) in edges.edges_of(row) {
            r[row * n + row] += k;
            r[row * n + u as usize] -= k;
        }
    }
    for j in 0..n {
        let mut diagonal = r[j * n + j];
        for k in 0..j {
            diagonal -= r[k * n + j] * r[k * n + j];
        }
        let diagonal = diagonal.max(f64::MIN_POSITIVE).sqrt();
        r[j * n + j] = diagonal;
        for i in j + 1..n {
            let mut x = r[j * n + i];
            for k in 0..j {
                x -= r[k * n + i] * r[k * n + j];
            }
            r[j * n + i] = x / diagonal;
        }
    }
    // T = G·R, then H = Rᵀ·T (its upper triangle; R[k][j] = 0 for k < j).
    use rayon::prelude::*;
    let mut t = vec![0f64; n * n];
    t.par_chunks_mut(n).enumerate().for_each(|(j, column)| {
        for k in j..n {
            let rkj = r[j * n + k];
            for (i, x) in column.iter_mut().enumerate() {
                *x += g[(i, k)] * rkj;
            }
        }
    });
    drop(g);
    let mut upper = upper_zeros(n);
    upper.as_mut_slice().par_chunks_mut(n.max(1)).enumerate().for_each(|(j, column)| {
        for (i, x) in column[..=j].iter_mut().enumerate() {
            *x = (i..n).map(|k| r[i * n + k] * t[j * n + k]).sum();
        }
    });
    drop(t);
    let (_, eigenvectors) = eigen::largest(mirror(upper), m, RANK_TOLERANCE, |v| v.len());
    let mut cols: Vec<DVector<f64>> = Vec::new();
    for y in eigenvectors.column_iter() {
        let x: Vec<f64> = (0..n).map(|row| (0..=row).map(|k| r[k * n + row] * y[k]).sum()).collect();
        // Sᵀx from the rows (S is not held beside the n × n matrices).
        let Some(v) = orthonormal_to(&cols, centred_product(rows, mean, &x)) else { break };
        cols.push(v);
    }
    drop((eigenvectors, r));
    if cols.is_empty() { DMatrix::zeros(dim, 0) } else { DMatrix::from_columns(&cols) }
}

/// `v` re-orthogonalised against the vectors already taken (rounding in Sᵀu) and normalised;
/// `None` where nothing of it is left (a zero or NaN norm, which `norm <= 0.0` would let through).
fn orthonormal_to(cols: &[DVector<f64>], mut v: DVector<f64>) -> Option<DVector<f64>> {
    for c in cols {
        let dot = c.dot(&v);
        v -= c * dot;
    }
    let norm = v.norm();
    #[allow(clippy::neg_cmp_op_on_partial_ord)]
    if !(norm > 0.0) {
        return None;
    }
    Some(v / norm)
}

/// Fixes each vector's sign (largest component positive) so the output is canonical.
fn canonical_signs(mut vectors: DMatrix<f64>) -> DMatrix<f64> {
    for mut col in vectors.column_iter_mut() {
        let (imax, _) = col.iter().enumerate().fold((0, 0.0f64), |b, (i, &x)| if x.abs() > b.1 { (i, x.abs()) } else { b });
        if col[imax] < 0.0 {
            col.neg_mut();
        }
    }
    vectors
}

/// MᵀM of a column-major M, symmetric, by plain loops in a fixed order: BLAS-style kernels
/// pick fused multiply-adds at run time, and the encoder's output must not depend on the
/// machine. Each entry is one dot product of two columns summed in index order (the order of
/// the first release's loops, so the same bits). The blocked forms, [`gram_of_rows`] and
/// [`gram_between_rows`], are tested against it.
#[cfg(test)]
fn gram(m: &DMatrix<f64>) -> DMatrix<f64> {
    let mut upper = upper_zeros(m.ncols());
    add_gram(&mut upper, m.as_slice(), m.nrows());
    mirror(upper)
}

/// Sᵀx (length D) for S the rows centred on `mean`: each value summed over the rows in order.
fn centred_product(rows: &[f32], mean: &[f64], x: &[f64]) -> DVector<f64> {
    // A slice, not the vector's own iterator (a strided one, which the loop did not vectorise).
    let mut v = vec![0f64; mean.len()];
    for (row, &xr) in rows.chunks_exact(mean.len()).zip(x) {
        for ((o, &value), &m) in v.iter_mut().zip(row).zip(mean) {
            *o += (value as f64 - m) * xr;
        }
    }
    DVector::from_vec(v)
}

/// SᵀS for S the rows (n × D, row-major) centred on `mean`: the rows are taken
/// [`GRAM_BLOCK`] at a time into f64 columns and each block's products added onto the
/// entries, which so sum over the rows in order, as `gram` of S does (the same bits).
fn gram_of_rows(rows: &[f32], dim: usize, mean: &[f64]) -> DMatrix<f64> {
    let mut upper = upper_zeros(dim);
    let mut block = Vec::new();
    for chunk in rows.chunks(GRAM_BLOCK * dim) {
        let r = chunk.len() / dim;
        block.clear();
        block.resize(r * dim, 0f64);
        for (d, column) in block.chunks_exact_mut(r).enumerate() {
            for (x, row) in column.iter_mut().zip(chunk.chunks_exact(dim)) {
                *x = row[d] as f64 - mean[d];
            }
        }
        add_gram(&mut upper, &block, r);
    }
    mirror(upper)
}

/// Rows per block of [`gram_of_rows`]: its f64 block (256 × D) stays in cache.
const GRAM_BLOCK: usize = 256;

/// SSᵀ (n × n) for S the rows (n × D, row-major) centred on `mean`: Sᵀ is taken
/// [`GRAM_COORDINATES`] coordinates at a time into f64 columns and each block's products added
/// onto the entries, which so sum over the coordinates in order, as `gram` of Sᵀ does (the
/// same bits) without Sᵀ whole beside the rows.
fn gram_between_rows(rows: &[f32], dim: usize, mean: &[f64]) -> DMatrix<f64> {
    let n = rows.len() / dim.max(1);
    let mut upper = upper_zeros(n);
    let mut block = Vec::new();
    for start in (0..dim).step_by(GRAM_COORDINATES) {
        let coordinates = start..(start + GRAM_COORDINATES).min(dim);
        let r = coordinates.len();
        block.clear();
        block.resize(r * n, 0f64);
        for (column, row) in block.chunks_exact_mut(r).zip(rows.chunks_exact(dim)) {
            for ((x, &value), &m) in column.iter_mut().zip(&row[coordinates.clone()]).zip(&mean[coordinates.clone()]) {
                *x = value as f64 - m;
            }
        }
        add_gram(&mut upper, &block, r);
    }
    mirror(upper)
}

/// Coordinates per block of [`gram_between_rows`]: its f64 block (64 × n) stays in cache.
const GRAM_COORDINATES: usize = 64;

/// A square matrix of zeros whose upper triangle [`add_cross`] fills and [`mirror`] copies
/// down. One block, not a vector per column: D small blocks per cluster stayed in the malloc
/// arenas' free memory.
fn upper_zeros(size: usize) -> DMatrix<f64> {
    DMatrix::zeros(size, size)
}

/// Adds the column dot products of `m` (column-major, `rows` per column) onto the upper
/// triangle (`upper[(i, j)]`, i ≤ j), each continuing its sum in row order; columns in parallel.
fn add_gram(upper: &mut DMatrix<f64>, m: &[f64], rows: usize) {
    add_cross(upper, m, m, rows);
}

/// Adds AᵀB's upper triangle (`upper[(i, j)]` += column i of `a` · column j of `b`, i ≤ j,
/// in row order) for column-major `a` and `b` of `rows` rows; columns in parallel.
fn add_cross(upper: &mut DMatrix<f64>, a: &[f64], b: &[f64], rows: usize) {
    use rayon::prelude::*;
    let column = |c: usize| &a[c * rows..(c + 1) * rows];
    let size = upper.nrows().max(1);
    upper.as_mut_slice().par_chunks_mut(size).enumerate().for_each(|(j, out)| {
        let out = &mut out[..=j];
        let bj = &b[j * rows..(j + 1) * rows];
        // Eight entries at a time: eight independent sums (each still in index order)
        // that the compiler can keep in vector lanes.
        const W: usize = 8;
        let mut i0 = 0;
        while i0 + W <= j + 1 {
            let cs: [&[f64]; W] = std::array::from_fn(|l| column(i0 + l));
            let mut acc: [f64; W] = std::array::from_fn(|l| out[i0 + l]);
            for (k, &y) in bj.iter().enumerate() {
                for l in 0..W {
                    acc[l] += cs[l][k] * y;
                }
            }
            out[i0..i0 + W].copy_from_slice(&acc);
            i0 += W;
        }
        for (i, o) in out.iter_mut().enumerate().skip(i0) {
            let mut acc = *o;
            for (x, y) in column(i).iter().zip(bj) {
                acc += x * y;
            }
            *o = acc;
        }
    });
}

/// The symmetric matrix of an upper triangle, in place (x·y = y·x in IEEE arithmetic).
fn mirror(mut upper: DMatrix<f64>) -> DMatrix<f64> {
    for j in 0..upper.ncols() {
        for i in 0..j {
            upper[(j, i)] = upper[(i, j)];
        }
    }
    upper
}

#[cfg(test)]
mod tests {
    use super::*;

    /// S as an n × D matrix (one centred trajectory per row): the encoder no longer makes it.
    fn centred(rows: &[f32], dim: usize, mean: &[f64]) -> DMatrix<f64> {
        DMatrix::from_fn(rows.len() / dim, dim, |i, d| rows[i * dim + d] as f64 - mean[d])
    }

    #[test]
    fn rank_two_data_needs_two_vectors() {
        // Trajectories a·u + b·w + m: exactly rank 2 around the mean.
        let dim = 12;
        let u: Vec<f64> = (0..dim).map(|d| (d as f64 * 0.7).sin()).collect();
        let w: Vec<f64> = (0..dim).map(|d| (d as f64 * 0.3).cos()).collect();
        let mut rows = Vec::new();
        for i in 0..40 {
            let (a, b) = ((i as f64 * 1.3).sin() * 3.0, (i as f64 * 0.4).cos());
            for d in 0..dim {
                rows.push((a * u[d] + b * w[d] + 5.0) as f32);
            }
        }
        let p = cluster_pca(&rows, dim, 1.0, 1e-5, 10);
        assert_eq!(p.basis.ncols(), 2);
        assert!(p.error <= 1e-5);
        // A looser threshold takes fewer vectors, and N obeys equation 3 minimally.
        let loose = cluster_pca(&rows, dim, 1.0, 0.5, 10);
        assert!(loose.basis.ncols() <= 1);
        assert!((p.mean[0] - 5.0 - rows.chunks(dim).map(|r| r[0] as f64 - 5.0).sum::<f64>() / 40.0).abs() < 1e-4);
    }

    /// Smooth trajectories of rank about 12 plus noise: many vectors before the error falls.
    fn noisy_rows(n: usize, dim: usize) -> Vec<f32> {
        let mut rows = Vec::new();
        for i in 0..n {
            for d in 0..dim {
                let t = d as f64 / dim as f64;
                let mut x = 3.0;
                for r in 1..=12 {
                    x += ((i * r) as f64 * 0.37).sin() * (r as f64 * 7.0 * t).cos() / r as f64;
                }
                x += (((i * 31 + d * 17) % 97) as f64 / 97.0 - 0.5) * 1e-3;
                rows.push(x as f32);
            }
        }
        rows
    }

    /// The errors with each number of vectors, from a held residual one vector at a time:
    /// the plain form of `Decomposition::extend`.
    fn reference_errors(d: &Decomposition, rows: &[f32], edge_length: f64) -> Vec<f64> {
        let dim = d.dim;
        let n = rows.len() / dim;
        let scale = 1.0 / (edge_length * (n * dim) as f64);
        let held = lock(&d.held).clone();
        let mut residual = centred(rows, dim, &d.mean);
        let mut errors = vec![centred_error(rows, dim, &d.mean, edge_length)];
        for j in 0..held.ncols() {
            let e = held.column(j);
            let s = centred(rows, dim, &d.mean);
            let y: Vec<f64> = (0..n).map(|i| (0..dim).fold(0.0, |acc, k| acc + s[(i, k)] * e[k])).collect();
            let mut sum = 0.0;
            for k in 0..dim {
                for i in 0..n {
                    residual[(i, k)] -= y[i] * e[k];
                    sum += residual[(i, k)].abs();
                }
            }
            errors.push(sum * scale);
        }
        errors
    }

    #[test]
    fn errors_summed_without_the_residual_are_the_held_residuals_bits() {
        let (n, dim) = (300, 60);
        let rows = noisy_rows(n, dim);
        let d = decompose(&rows, dim, 40);
        let reference = reference_errors(&d, &rows, 0.5);
        // Thresholds in a falling order make extend run several rounds and calls.
        for &t in &[0.5, 0.05, 0.01, 1e-3, 1e-4, 1e-6] {
            let p = d.truncate(&rows, 0.5, t);
            let n_ref = reference.iter().position(|&e| e <= t).unwrap_or(reference.len() - 1);
            assert_eq!(p.basis.ncols(), n_ref, "threshold {t}");
            assert_eq!(p.error.to_bits(), reference[n_ref].to_bits(), "threshold {t}");
        }
    }

    #[test]
    fn released_directions_come_back_with_the_same_bits() {
        let (n, dim) = (300, 60);
        let rows = noisy_rows(n, dim);
        let fresh = decompose(&rows, dim, 40).truncate(&rows, 0.5, 1e-4);
        let d = decompose(&rows, dim, 40);
        let loose = d.truncate(&rows, 0.5, 0.05);
        d.keep(loose.basis.ncols());
        assert_eq!(lock(&d.held).ncols(), loose.basis.ncols());
        // A tighter threshold after the release computes the directions again.
        let tight = d.truncate(&rows, 0.5, 1e-4);
        assert!(tight.basis.ncols() > loose.basis.ncols());
        assert_eq!(tight.basis, fresh.basis);
        assert_eq!(tight.error.to_bits(), fresh.error.to_bits());
        assert_eq!(tight.coefficient_rms, fresh.coefficient_rms);
        // With spare, a looser truncation keeps what the tightest took (and 8 more);
        // without, what the last took and half as many again (and 8 more).
        d.truncate(&rows, 0.5, 0.05);
        d.release(true);
        assert_eq!(lock(&d.held).ncols(), (tight.basis.ncols() + 8).min(40));
        d.release(false);
        let last = loose.basis.ncols();
        assert_eq!(lock(&d.held).ncols(), (last + last / 2 + 8).min(tight.basis.ncols() + 8).min(40));
        // Room reserved stays through releases with spare, not through one without.
        let r = decompose(&rows, dim, 40);
        let first = r.truncate(&rows, 0.5, 0.05).basis.ncols();
        r.reserve(first + 20);
        r.truncate(&rows, 0.5, 0.05);
        r.release(true);
        assert_eq!(lock(&r.held).ncols(), (first + 20).min(40));
        r.release(false);
        assert_eq!(lock(&r.held).ncols(), (first + first / 2 + 8).min(first + 20).min(40));
    }

    #[test]
    fn a_truncation_to_a_count_is_the_threshold_truncation_of_that_count() {
        let (n, dim) = (300, 60);
        let rows = noisy_rows(n, dim);
        let d = decompose(&rows, dim, 40);
        let by_error = decompose(&rows, dim, 40);
        for &t in &[0.05, 1e-3, 1e-4] {
            let want = by_error.truncate(&rows, 0.5, t);
            let got = d.truncate_to(&rows, 0.5, want.basis.ncols());
            assert_eq!(got.basis, want.basis);
            assert_eq!(got.error.to_bits(), want.error.to_bits());
            assert_eq!(got.coefficient_rms, want.coefficient_rms);
        }
        // The gains are n · rms², falling; a steeper slope takes fewer vectors.
        let all = d.truncate_to(&rows, 0.5, 40);
        for (g, r) in d.gains().iter().zip(&all.coefficient_rms) {
            assert!((g - n as f64 * r * r).abs() <= 1e-6 * g.max(1.0));
        }
        assert!(d.gains().windows(2).all(|w| w[0] >= w[1]));
        let slope = equal_slope(std::iter::once((&d, n, 100.0)), 0.5, 1e-3);
        assert!(d.count_at_slope(slope * 4.0, 100.0) <= d.count_at_slope(slope, 100.0));
    }

    /// A chain of `n` trajectories (D = 12): a ramp along u (much energy, little difference
    /// between neighbours) plus ±b along w, alternating (little energy, all of it in the
    /// differences); and the chain's edges.
    #[allow(clippy::type_complexity)]
    fn ramp_and_zigzag(n: usize, b: f64) -> (Vec<f32>, usize, Vec<f64>, Vec<f64>, Vec<(u32, u32)>) {
        let dim = 12;
        let unit = |f: &dyn Fn(usize) -> f64| {
            let v: Vec<f64> = (0..dim).map(f).collect();
            let norm = v.iter().map(|x| x * x).sum::<f64>().sqrt();
            v.into_iter().map(|x| x / norm).collect::<Vec<f64>>()
        };
        let u = unit(&|d| 1.0 + d as f64);
        // Orthogonal to u: a sign pattern with Σ (1 + d) · s_d = 0 (1+4+6+7+9+12 = 2+3+5+8+10+11).
        let w = unit(&|d| {
            if [0, 3, 5, 6, 8, 11].contains(&d) {
                1.0
            } else {
                -1.0
            }
        });
        let mut rows = Vec::new();
        for i in 0..n {
            let a = 4.0 * (i as f64 / n as f64 - 0.5);
            let z = if i % 2 == 0 { b } else { -b };
            rows.extend((0..dim).map(|d| (10.0 + a * u[d] + z * w[d]) as f32));
        }
        let edges = (0..n as u32 - 1).map(|i| (i, i + 1)).collect();
        (rows, dim, u, w, edges)
    }

    #[test]
    fn the_edge_metric_takes_first_what_edges_see() {
        let (rows, dim, u, w, edges) = ramp_and_zigzag(60, 0.5);
        let along = |d: &Decomposition, v: &[f64]| lock(&d.held).column(0).iter().zip(v).map(|(a, b)| a * b).sum::<f64>().abs();
        let plain = decompose(&rows, dim, 4);
        assert!(along(&plain, &u) > 0.999, "the plain PCA takes the ramp first");
        let metric = decompose_with(&rows, dim, 4, Some(EdgeMetric::new(&rows, dim, &edges, 1.0, 1.0)), First::All);
        assert!(along(&metric, &w) > 0.999, "the edge metric takes the zigzag first");
        // Its values are each direction's plain energy (n · rms²), whatever the order.
        let all = metric.truncate_to(&rows, 1.0, 4);
        for (g, r) in metric.gains().iter().zip(&all.coefficient_rms) {
            assert!((g - 60.0 * r * r).abs() <= 1e-9 * g.max(1.0));
        }
        assert!(metric.gains()[0] < metric.gains()[1]);
        // No edges: the plain PCA, bit for bit.
        let none = decompose_with(&rows, dim, 4, Some(EdgeMetric::new(&rows, dim, &[], 1.0, 1.0)), First::All);
        assert_eq!(*lock(&none.held), *lock(&plain.held));
        assert_eq!(none.values, plain.values);
    }

    #[test]
    fn few_rows_give_the_edge_metric_directions_of_the_d_by_d_matrix() {
        let (n, dim) = (45, 60);
        let rows = noisy_rows(n, dim);
        let edges: Vec<(u32, u32)> = (0..n as u32 - 1).map(|i| (i, i + 1)).chain((0..n as u32 - 5).map(|i| (i, i + 5))).collect();
        let metric = EdgeMetric::new(&rows, dim, &edges, 1.5, 0.5);
        let mean = mean_trajectory(&rows, dim);
        let small = canonical_signs(small_metric_directions(&rows, dim, &mean, 20, &metric));
        let vectors = canonical_signs(gram_metric_directions(&rows, dim, &mean, 20, &metric));
        let (small_values, values) = (plain_energies(&rows, &mean, &small), plain_energies(&rows, &mean, &vectors));
        assert_eq!(small.ncols(), 20);
        for j in 0..20 {
            let dot: f64 = small.column(j).dot(&vectors.column(j));
            assert!(dot > 1.0 - 1e-8, "direction {j}: {dot}");
            assert!((small_values[j] - values[j]).abs() <= 1e-8 * values[j], "value {j}");
        }
    }

    #[test]
    fn released_directions_in_the_edge_metric_come_back_with_the_same_bits() {
        let (n, dim) = (300, 60);
        let rows = noisy_rows(n, dim);
        let edges: Vec<(u32, u32)> = (0..n as u32 - 1).map(|i| (i, i + 1)).chain((0..n as u32 - 7).map(|i| (i, i + 7))).collect();
        let metric = || Some(EdgeMetric::new(&rows, dim, &edges, 2.0, 0.5));
        let fresh = decompose_with(&rows, dim, 40, metric(), First::All).truncate(&rows, 0.5, 1e-4);
        let d = decompose_with(&rows, dim, 40, metric(), First::All);
        let loose = d.truncate(&rows, 0.5, 0.05);
        d.keep(loose.basis.ncols());
        let tight = d.truncate(&rows, 0.5, 1e-4);
        assert!(tight.basis.ncols() > loose.basis.ncols());
        assert_eq!(tight.basis, fresh.basis);
        assert_eq!(tight.error.to_bits(), fresh.error.to_bits());
        // Another basis than the plain PCA's.
        assert_ne!(decompose(&rows, dim, 40).truncate(&rows, 0.5, 1e-4).basis, fresh.basis);
    }

    #[test]
    fn the_gram_of_the_rows_in_blocks_is_the_gram_of_s() {
        // More rows than a block, so that sums carry across blocks.
        let (n, dim) = (GRAM_BLOCK * 2 + 37, 24);
        let rows = noisy_rows(n, dim);
        let mean = mean_trajectory(&rows, dim);
        let s = centred(&rows, dim, &mean);
        assert_eq!(gram_of_rows(&rows, dim, &mean), gram(&s));
    }

    #[test]
    fn the_gram_between_the_rows_in_blocks_is_the_gram_of_s_transposed() {
        // More coordinates than a block, so that sums carry across blocks.
        let (n, dim) = (41, GRAM_COORDINATES * 2 + 13);
        let rows = noisy_rows(n, dim);
        let mean = mean_trajectory(&rows, dim);
        let s = centred(&rows, dim, &mean);
        assert_eq!(gram_between_rows(&rows, dim, &mean), gram(&s.transpose()));
    }

    #[test]
    fn the_product_with_the_rows_is_that_of_s_in_f64() {
        let (n, dim) = (29, 60);
        let rows = noisy_rows(n, dim);
        let mean = mean_trajectory(&rows, dim);
        let st = centred(&rows, dim, &mean).transpose();
        let x: Vec<f64> = (0..n).map(|r| (r as f64 * 0.37).sin()).collect();
        let by_fold = DVector::from_fn(dim, |d, _| (0..n).fold(0.0, |acc, r| acc + st[(d, r)] * x[r]));
        assert_eq!(centred_product(&rows, &mean, &x), by_fold);
    }
}
