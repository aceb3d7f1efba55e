//! Per-cluster trajectory PCA: mean trajectory A, eigenvectors of the autocorrelation
//! C = S·Sᵀ (or of the smaller Gram matrix SᵀS, which has the same non-zero spectrum),
//! and the basis size N chosen by equation 3 of the paper.

use nalgebra::{DMatrix, DVector, SymmetricEigen};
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
    /// Eigenvalues, largest first, with their unit eigenvectors as the columns of `vectors`.
    values: Vec<f64>,
    vectors: DMatrix<f64>,
    dim: usize,
    /// Equation-3 errors with 0, 1, 2, … vectors, as far as a truncation needed them: a
    /// later threshold that they answer costs nothing.
    curve: Mutex<ErrorCurve>,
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
}

/// The decomposition of `rows` (n × D row-major) into at most `max_basis` directions.
pub fn decompose(rows: &[f32], dim: usize, max_basis: usize) -> Decomposition {
    let mean = mean_trajectory(rows, dim);
    let n = rows.len() / dim;
    let limit = max_basis.min(dim).min(n.saturating_sub(1));
    let curve = Mutex::new(ErrorCurve::default());
    if limit == 0 {
        return Decomposition { mean, values: Vec::new(), vectors: DMatrix::zeros(dim, 0), dim, curve };
    }
    let s = centred(rows, dim, &mean);
    let (values, vectors) = principal_directions(&s, limit);
    Decomposition { mean, values, vectors, dim, curve }
}

impl Decomposition {
    /// The smallest basis whose equation-3 error on `rows` (the rows it was computed from)
    /// is at most `threshold`.
    pub fn truncate(&self, rows: &[f32], edge_length: f64, threshold: f64) -> ClusterPca {
        let mut curve = self.curve.lock().unwrap_or_else(|e| e.into_inner());
        if curve.edge_length != edge_length || curve.errors.is_empty() {
            *curve = ErrorCurve { edge_length, errors: vec![centred_error(rows, self.dim, &self.mean, edge_length)], ..Default::default() };
            curve.complete = self.values.is_empty();
        }
        let known = curve.errors.iter().position(|&e| e <= threshold);
        let chosen = match known {
            Some(n) => n,
            None if curve.complete => curve.errors.len() - 1,
            None => self.extend(&mut curve, rows, threshold),
        };
        ClusterPca {
            mean: self.mean.clone(),
            basis: self.vectors.columns(0, chosen).into_owned(),
            coefficient_rms: curve.rms[..chosen].to_vec(),
            error: curve.errors[chosen],
        }
    }

    /// Keeps only the vectors that [`Decomposition::truncate`] takes at `threshold`: the
    /// same truncation afterwards, without holding up to `max_basis` directions per cluster
    /// (on samba, 17 MB of f64 at the encoder's peak). A smaller threshold must not be asked
    /// after this (the caller, [`super::encoder::Analysis`], refuses it).
    pub fn retain_for(&mut self, rows: &[f32], edge_length: f64, threshold: f64) {
        let chosen = self.truncate(rows, edge_length, threshold).basis.ncols();
        if chosen < self.vectors.ncols() {
            self.vectors = self.vectors.columns(0, chosen).into_owned();
            self.values.truncate(chosen);
        }
    }

    /// Takes vectors beyond those `curve` knows until the error is at most `threshold` or
    /// no vector is left; returns how many are taken.
    fn extend(&self, curve: &mut ErrorCurve, rows: &[f32], threshold: f64) -> usize {
        let dim = self.dim;
        let n = rows.len() / dim;
        let s = centred(rows, dim, &self.mean);
        let scale = 1.0 / (curve.edge_length.max(f64::MIN_POSITIVE) * (n * dim).max(1) as f64);
        let mut residual = s.clone();
        let known = curve.errors.len() - 1;
        for j in 0..self.vectors.ncols() {
            if self.values[j] <= RANK_TOLERANCE * self.values[0].max(1e-300) {
                curve.complete = true;
                break;
            }
            let e = self.vectors.column(j);
            let y = coefficients(&s, &e);
            // Residual and its absolute sum in one pass, in the column-major order of the
            // one-threshold code (so the errors are the same bits).
            let mut sum = 0.0;
            for d in 0..dim {
                for i in 0..n {
                    residual[(i, d)] -= y[i] * e[d];
                    sum += residual[(i, d)].abs();
                }
            }
            if j >= known {
                // nalgebra's norm (as the one-threshold code had it), so both give the same bits.
                curve.rms.push((nalgebra::DVector::from_column_slice(&y).norm_squared() / n as f64).sqrt());
                curve.errors.push(sum * scale);
                if sum * scale <= threshold {
                    return j + 1;
                }
            }
        }
        curve.complete = true;
        curve.errors.len() - 1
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

/// S as an n × D matrix (one centred trajectory per row).
fn centred(rows: &[f32], dim: usize, mean: &[f64]) -> DMatrix<f64> {
    DMatrix::from_fn(rows.len() / dim, dim, |i, d| rows[i * dim + d] as f64 - mean[d])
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

/// S·e in a fixed summation order (over D, in order).
fn coefficients(s: &DMatrix<f64>, e: &nalgebra::DVectorView<f64>) -> Vec<f64> {
    let (n, dim) = s.shape();
    let mut y = vec![0f64; n];
    for k in 0..dim {
        let x = e[k];
        let sk = s.column(k);
        for i in 0..n {
            y[i] += sk[i] * x;
        }
    }
    y
}

/// Eigenvalues below this fraction of the largest are taken as zero (beyond the rank).
const RANK_TOLERANCE: f64 = 1e-12;

/// The top `m` eigenpairs of SᵀS (D × D), computed from whichever of SᵀS and SSᵀ is smaller.
fn principal_directions(s: &DMatrix<f64>, m: usize) -> (Vec<f64>, DMatrix<f64>) {
    let (n, dim) = s.shape();
    let (values, vectors) = if n >= dim {
        let c = gram(s, true);
        let eig = SymmetricEigen::new(c);
        let order = descending(&eig.eigenvalues);
        let vals: Vec<f64> = order.iter().take(m).map(|&i| eig.eigenvalues[i].max(0.0)).collect();
        let vecs = DMatrix::from_fn(dim, vals.len(), |d, j| eig.eigenvectors[(d, order[j])]);
        (vals, vecs)
    } else {
        let g = gram(s, false);
        let eig = SymmetricEigen::new(g);
        let order = descending(&eig.eigenvalues);
        let mut vals = Vec::new();
        let mut cols: Vec<DVector<f64>> = Vec::new();
        let top = order.first().map_or(0.0, |&i| eig.eigenvalues[i]);
        for &i in order.iter().take(m) {
            let lambda = eig.eigenvalues[i];
            // Beyond the rank, eigenvalues are rounding noise and Sᵀu points anywhere.
            if lambda <= RANK_TOLERANCE * top.max(1e-300) {
                break;
            }
            let u = eig.eigenvectors.column(i);
            let mut v = DVector::from_fn(dim, |d, _| (0..n).fold(0.0, |acc, r| acc + s[(r, d)] * u[r]));
            // Re-orthogonalise against the vectors already taken (rounding in Sᵀu).
            for c in &cols {
                let dot = c.dot(&v);
                v -= c * dot;
            }
            let norm = v.norm();
            if !(norm > 0.0) {
                break;
            }
            vals.push(lambda);
            cols.push(v / norm);
        }
        let vecs = if cols.is_empty() { DMatrix::zeros(dim, 0) } else { DMatrix::from_columns(&cols) };
        (vals, vecs)
    };
    // Fix each vector's sign (largest component positive) so the output is canonical.
    let mut vectors = vectors;
    for mut col in vectors.column_iter_mut() {
        let (imax, _) = col.iter().enumerate().fold((0, 0.0f64), |b, (i, &x)| if x.abs() > b.1 { (i, x.abs()) } else { b });
        if col[imax] < 0.0 {
            col.neg_mut();
        }
    }
    (values, vectors)
}

/// SᵀS (`columns`) or SSᵀ, symmetric, by plain loops in a fixed order: BLAS-style kernels
/// pick fused multiply-adds at run time, and the encoder's output must not depend on the
/// machine. Each entry is one dot product of two contiguous columns summed in index order
/// (the order of the first release's loops, so the same bits); the lower triangle mirrors
/// the upper (x·y = y·x in IEEE arithmetic); columns in parallel.
fn gram(s: &DMatrix<f64>, columns: bool) -> DMatrix<f64> {
    use rayon::prelude::*;
    let t;
    let m = if columns {
        s
    } else {
        t = s.transpose();
        &t
    };
    let size = m.ncols();
    let upper: Vec<Vec<f64>> = (0..size)
        .into_par_iter()
        .map(|j| {
            let column = |c: usize| &m.as_slice()[c * m.nrows()..(c + 1) * m.nrows()];
            let cj = column(j);
            let mut out = vec![0f64; j + 1];
            // Eight entries at a time: eight independent sums (each still in index order)
            // that the compiler can keep in vector lanes.
            const W: usize = 8;
            let mut i0 = 0;
            while i0 + W <= j + 1 {
                let cs: [&[f64]; W] = std::array::from_fn(|l| column(i0 + l));
                let mut acc = [0f64; W];
                for (k, &y) in cj.iter().enumerate() {
                    for l in 0..W {
                        acc[l] += cs[l][k] * y;
                    }
                }
                out[i0..i0 + W].copy_from_slice(&acc);
                i0 += W;
            }
            for (i, o) in out.iter_mut().enumerate().skip(i0) {
                let mut acc = 0.0;
                for (x, y) in column(i).iter().zip(cj) {
                    acc += x * y;
                }
                *o = acc;
            }
            out
        })
        .collect();
    let mut out = DMatrix::zeros(size, size);
    for (j, col) in upper.iter().enumerate() {
        for (i, &v) in col.iter().enumerate() {
            out[(i, j)] = v;
            out[(j, i)] = v;
        }
    }
    out
}

fn descending(v: &DVector<f64>) -> Vec<usize> {
    let mut order: Vec<usize> = (0..v.len()).collect();
    order.sort_by(|&a, &b| v[b].total_cmp(&v[a]).then(a.cmp(&b)));
    order
}

#[cfg(test)]
mod tests {
    use super::*;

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
}
