//! The largest eigenpairs of a symmetric matrix, for the PCA: Householder reduction to a
//! tridiagonal matrix T, T's eigenvalues by implicit QL, the wanted eigenvectors of T by
//! inverse iteration, and the reflections applied back to them (the scheme of LAPACK's
//! `dsytrd`, `dsterf`, `dstein` and `dormtr`).
//!
//! Why not a full decomposition (nalgebra's `SymmetricEigen`): it accumulates all D
//! eigenvectors, in a second D × D matrix beside the reflections, by rotations that cost
//! several times the reduction; a cluster's basis takes a few of its D (768 with the default
//! segments of 256 frames) directions. Here the matrix given is the only D × D block, and
//! the vectors cost D² per direction taken.
//!
//! Plain loops in a fixed order: the encoder's output must not depend on the machine or the
//! thread count.

use nalgebra::DMatrix;

/// The largest eigenvalues of the symmetric `a` (its lower triangle is read) that exceed
/// `floor` times the largest, at most `count` of them, largest first, and the unit
/// eigenvectors (as columns) of the first `vectors(those values)` of them. A vector depends
/// only on the matrix and the vectors before it, so fewer vectors are the first columns of
/// more, with the same bits. Eigenvalues so close that their vectors are ill-determined get
/// orthonormal vectors of their common subspace.
pub(crate) fn largest(a: DMatrix<f64>, count: usize, floor: f64, vectors: impl FnOnce(&[f64]) -> usize) -> (Vec<f64>, DMatrix<f64>) {
    let n = a.nrows();
    debug_assert_eq!(n, a.ncols());
    if n == 0 || count == 0 {
        return (Vec::new(), DMatrix::zeros(n, 0));
    }
    let tri = Tridiagonal::new(a);
    // T scaled to norm 1: the tolerances below are then plain multiples of ε, and the
    // inverse iteration's solves cannot overflow for a matrix of tiny or huge entries.
    let norm = tri.norm();
    if !(norm > 0.0 && norm.is_finite()) {
        return (Vec::new(), DMatrix::zeros(n, 0));
    }
    let diagonal: Vec<f64> = tri.diagonal.iter().map(|x| x / norm).collect();
    let off: Vec<f64> = tri.off.iter().map(|x| x / norm).collect();
    let mut scaled = eigenvalues(&diagonal, &off);
    scaled.sort_by(|a, b| b.total_cmp(a));
    let top = scaled[0].max(0.0);
    let taken = scaled.iter().take(count).take_while(|&&v| v > floor * top && v > 0.0).count();
    scaled.truncate(taken);
    let values: Vec<f64> = scaled.iter().map(|v| v * norm).collect();
    let wanted = vectors(&values).min(taken);
    let mut vectors = DMatrix::zeros(n, wanted);
    inverse_iteration(&diagonal, &off, &scaled[..wanted], &mut vectors);
    tri.apply_reflections(&mut vectors);
    (values, vectors)
}

/// A = Q T Qᵀ with T tridiagonal and Q = H₀ H₁ ⋯ H_{n−3}, Hₖ = I − βₖ vₖ vₖᵀ acting on
/// coordinates k+1 … n−1 (vₖ kept in column k of the reduced matrix, below the diagonal).
struct Tridiagonal {
    reflectors: DMatrix<f64>,
    beta: Vec<f64>,
    diagonal: Vec<f64>,
    off: Vec<f64>,
}

impl Tridiagonal {
    /// Golub and Van Loan's algorithm 8.3.1 on the lower triangle, in place.
    fn new(mut a: DMatrix<f64>) -> Tridiagonal {
        let n = a.nrows();
        let mut beta = vec![0f64; n.saturating_sub(2)];
        let mut off = vec![0f64; n.saturating_sub(1)];
        let mut v = Vec::with_capacity(n);
        let mut p = Vec::with_capacity(n);
        let s = a.as_mut_slice();
        for k in 0..n.saturating_sub(2) {
            let m = n - k - 1;
            v.clear();
            v.extend_from_slice(&s[k * n + k + 1..(k + 1) * n]);
            let x0 = v[0];
            let sigma: f64 = v[1..].iter().map(|x| x * x).sum();
            if sigma == 0.0 {
                // Already reduced in this column: Hₖ = I.
                off[k] = x0;
                s[k * n + k + 1..(k + 1) * n].fill(0.0);
                continue;
            }
            let length = (x0 * x0 + sigma).sqrt();
            let alpha = if x0 >= 0.0 { -length } else { length };
            v[0] = x0 - alpha;
            let b = 2.0 / (v[0] * v[0] + sigma);
            beta[k] = b;
            off[k] = alpha;
            // p = β A₂₂ v from A₂₂'s lower triangle, column by column.
            p.clear();
            p.resize(m, 0.0);
            for jj in 0..m {
                let column = &s[(k + 1 + jj) * n + k + 1..(k + 2 + jj) * n];
                let vj = v[jj];
                for (pi, ci) in p[jj + 1..].iter_mut().zip(&column[jj + 1..]) {
                    *pi += ci * vj;
                }
                p[jj] += column[jj] * vj + dot(&column[jj + 1..], &v[jj + 1..]);
            }
            let mut pv = 0.0;
            for (pi, vi) in p.iter_mut().zip(&v) {
                *pi *= b;
                pv += *pi * vi;
            }
            // w = p − (β pᵀv / 2) v; A₂₂ −= v wᵀ + w vᵀ.
            let half = 0.5 * b * pv;
            for (pi, vi) in p.iter_mut().zip(&v) {
                *pi -= half * vi;
            }
            for jj in 0..m {
                let column = &mut s[(k + 1 + jj) * n + k + 1..(k + 2 + jj) * n];
                let (vj, wj) = (v[jj], p[jj]);
                for ii in jj..m {
                    column[ii] -= v[ii] * wj + p[ii] * vj;
                }
            }
            s[k * n + k + 1..(k + 1) * n].copy_from_slice(&v);
        }
        if n >= 2 {
            off[n - 2] = s[(n - 2) * n + n - 1];
        }
        let diagonal = (0..n).map(|i| s[i * n + i]).collect();
        Tridiagonal { reflectors: a, beta, diagonal, off }
    }

    /// The largest row sum of |T|.
    fn norm(&self) -> f64 {
        let n = self.diagonal.len();
        (0..n)
            .map(|i| self.diagonal[i].abs() + if i > 0 { self.off[i - 1].abs() } else { 0.0 } + if i + 1 < n { self.off[i].abs() } else { 0.0 })
            .fold(0.0, f64::max)
    }

    /// x ← Q x for each column: H_{n−3} first, H₀ last; columns a block at a time, so that
    /// each reflector is read once per block rather than once per column.
    fn apply_reflections(&self, x: &mut DMatrix<f64>) {
        const BLOCK: usize = 16;
        let n = self.reflectors.nrows();
        let s = self.reflectors.as_slice();
        let mut dots = [0f64; BLOCK];
        for block in x.as_mut_slice().chunks_mut(BLOCK * n.max(1)) {
            let columns = block.len() / n;
            for k in (0..self.beta.len()).rev() {
                let b = self.beta[k];
                if b == 0.0 {
                    continue;
                }
                let v = &s[k * n + k + 1..(k + 1) * n];
                for (c, d) in dots[..columns].iter_mut().enumerate() {
                    let tail = &block[c * n + k + 1..(c + 1) * n];
                    *d = b * dot(v, tail);
                }
                for (c, &dot) in dots[..columns].iter().enumerate() {
                    let tail = &mut block[c * n + k + 1..(c + 1) * n];
                    for (t, vi) in tail.iter_mut().zip(v) {
                        *t -= dot * vi;
                    }
                }
            }
        }
    }
}

/// All eigenvalues of the tridiagonal matrix (diagonal, off-diagonal), unordered: implicit QL
/// with Wilkinson shifts, without vectors.
fn eigenvalues(diagonal: &[f64], off: &[f64]) -> Vec<f64> {
    let n = diagonal.len();
    let mut d = diagonal.to_vec();
    let mut e = off.to_vec();
    e.push(0.0);
    for l in 0..n {
        // 30 sweeps per eigenvalue is far past QL's usual two or three; a pathological
        // matrix leaves the eigenvalue where it is rather than looping.
        for _ in 0..30 {
            let mut m = l;
            while m + 1 < n {
                let dd = d[m].abs() + d[m + 1].abs();
                if e[m].abs() <= f64::EPSILON * dd {
                    break;
                }
                m += 1;
            }
            if m == l {
                break;
            }
            let mut g = (d[l + 1] - d[l]) / (2.0 * e[l]);
            // Plain square roots, not `hypot`: T has norm 1, so nothing here overflows.
            let mut r = (g * g + 1.0).sqrt();
            g = d[m] - d[l] + e[l] / (g + r.copysign(g));
            let (mut s, mut c, mut p) = (1.0f64, 1.0f64, 0.0f64);
            let mut underflow = false;
            for i in (l..m).rev() {
                let f = s * e[i];
                let b = c * e[i];
                r = (f * f + g * g).sqrt();
                e[i + 1] = r;
                if r == 0.0 {
                    d[i + 1] -= p;
                    e[m] = 0.0;
                    underflow = true;
                    break;
                }
                s = f / r;
                c = g / r;
                g = d[i + 1] - p;
                r = (d[i] - g) * s + 2.0 * c * b;
                p = s * r;
                d[i + 1] = g + p;
                g = c * r - b;
            }
            if underflow {
                continue;
            }
            d[l] -= p;
            e[l] = g;
            e[m] = 0.0;
        }
    }
    d
}

/// The unit eigenvectors of T (norm 1) for `values` (largest first) into the columns of
/// `vectors`: two solves of (T − λI) y = b each from a fixed pseudo-random start, the
/// factorisation once. Eigenvalues within 10⁻³ of each other form a group, whose vectors are
/// kept orthogonal to each other after every solve (without that, close eigenvalues would
/// give nearly the same vector).
fn inverse_iteration(diagonal: &[f64], off: &[f64], values: &[f64], vectors: &mut DMatrix<f64>) {
    const GROUP: f64 = 1e-3;
    const SOLVES: usize = 2;
    let n = diagonal.len();
    let mut group_start = 0;
    let mut shift_before = f64::INFINITY;
    let mut y = vec![0f64; n];
    let mut state = 0x9E37_79B9_7F4A_7C15u64;
    for (j, &value) in values.iter().enumerate() {
        if j > 0 && values[j - 1] - value > GROUP {
            group_start = j;
        }
        // Equal eigenvalues would give the same factorisation: each shift a little below the last.
        let mut shift = value;
        if j > group_start {
            shift = shift.min(shift_before - 10.0 * f64::EPSILON * shift_before.abs().max(f64::EPSILON));
        }
        shift_before = shift;
        let factors = Factors::new(diagonal, off, shift);
        for x in y.iter_mut() {
            // xorshift64*: the same start on every machine.
            state ^= state >> 12;
            state ^= state << 25;
            state ^= state >> 27;
            *x = (state.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 11) as f64 / (1u64 << 53) as f64 - 0.5;
        }
        let group = &vectors.as_slice()[group_start * n..j * n];
        for _ in 0..SOLVES {
            normalise(&mut y);
            factors.solve(&mut y);
            orthogonalise(&mut y, group);
        }
        if !normalise(&mut y) {
            // Nothing left after the group's vectors (cannot happen for a distinct eigenvalue):
            // a unit vector made orthogonal to them.
            y.iter_mut().for_each(|x| *x = 0.0);
            y[j % n] = 1.0;
            orthogonalise(&mut y, group);
            normalise(&mut y);
        }
        vectors.column_mut(j).copy_from_slice(&y);
    }
}

/// y minus its projections on the unit columns of `group` (D-long, one after another), one
/// column at a time (modified Gram–Schmidt).
fn orthogonalise(y: &mut [f64], group: &[f64]) {
    for other in group.chunks_exact(y.len()) {
        let d = dot(other, y);
        for (yi, oi) in y.iter_mut().zip(other) {
            *yi -= d * oi;
        }
    }
}

/// Σ aᵢbᵢ in four running sums (i mod 4) added at the end: a fixed order, which the compiler
/// can keep in vector registers (a single running sum is one add at a time).
fn dot(a: &[f64], b: &[f64]) -> f64 {
    let mut sums = [0f64; 4];
    let (a4, b4) = (a.chunks_exact(4), b.chunks_exact(4));
    let tail: f64 = a4.remainder().iter().zip(b4.remainder()).map(|(x, y)| x * y).sum();
    for (x, y) in a4.zip(b4) {
        for k in 0..4 {
            sums[k] += x[k] * y[k];
        }
    }
    (sums[0] + sums[1]) + (sums[2] + sums[3]) + tail
}

/// Scales `y` to unit length; false (and `y` unchanged) where its length is 0 or not finite.
fn normalise(y: &mut [f64]) -> bool {
    let largest = y.iter().fold(0.0f64, |m, x| m.max(x.abs()));
    if !(largest > 0.0 && largest.is_finite()) {
        return false;
    }
    let length = y.iter().map(|x| (x / largest).powi(2)).sum::<f64>().sqrt() * largest;
    y.iter_mut().for_each(|x| *x /= length);
    true
}

/// T − σI = P L U by Gaussian elimination with partial pivoting (LAPACK's `dgttrf`), its
/// pivots kept off zero by ε (T has norm 1): the solves then grow the eigenvector's part of
/// the start by about 1 / ε.
struct Factors {
    lower: Vec<f64>,
    diagonal: Vec<f64>,
    upper: Vec<f64>,
    upper2: Vec<f64>,
    swapped: Vec<bool>,
}

impl Factors {
    fn new(diagonal: &[f64], off: &[f64], shift: f64) -> Factors {
        let n = diagonal.len();
        let tiny = f64::EPSILON;
        let keep_off_zero = |x: f64| if x.abs() < tiny { if x < 0.0 { -tiny } else { tiny } } else { x };
        let mut d: Vec<f64> = diagonal.iter().map(|x| x - shift).collect();
        let mut lower = off.to_vec();
        let mut upper = off.to_vec();
        let mut upper2 = vec![0f64; n.saturating_sub(2)];
        let mut swapped = vec![false; n.saturating_sub(1)];
        for i in 0..n.saturating_sub(1) {
            if d[i].abs() >= lower[i].abs() {
                d[i] = keep_off_zero(d[i]);
                let f = lower[i] / d[i];
                lower[i] = f;
                d[i + 1] -= f * upper[i];
            } else {
                let f = d[i] / lower[i];
                d[i] = lower[i];
                lower[i] = f;
                let t = upper[i];
                upper[i] = d[i + 1];
                d[i + 1] = t - f * d[i + 1];
                if i + 2 < n {
                    upper2[i] = upper[i + 1];
                    upper[i + 1] *= -f;
                }
                swapped[i] = true;
            }
        }
        d[n - 1] = keep_off_zero(d[n - 1]);
        Factors { lower, diagonal: d, upper, upper2, swapped }
    }

    /// b ← (T − σI)⁻¹ b, up to a positive scale (rescaled on the way where it would overflow).
    fn solve(&self, b: &mut [f64]) {
        let n = b.len();
        for i in 0..n - 1 {
            if self.swapped[i] {
                b.swap(i, i + 1);
            }
            b[i + 1] -= self.lower[i] * b[i];
        }
        for i in (0..n).rev() {
            let mut x = b[i];
            if i + 1 < n {
                x -= self.upper[i] * b[i + 1];
            }
            if i + 2 < n {
                x -= self.upper2[i] * b[i + 2];
            }
            x /= self.diagonal[i];
            b[i] = x;
            if x.abs() > 1e150 {
                b.iter_mut().for_each(|y| *y *= 1e-150);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::SymmetricEigen;

    fn random_symmetric(n: usize, seed: u64) -> DMatrix<f64> {
        let mut state = seed.max(1);
        let mut next = || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        };
        let m = DMatrix::from_fn(n, n, |_, _| next());
        &m * m.transpose()
    }

    /// ‖A v − λ v‖ small against ‖A‖, the vectors orthonormal, the values those of a full
    /// decomposition.
    fn check(a: &DMatrix<f64>, count: usize, floor: f64) -> usize {
        let (values, vectors) = largest(a.clone(), count, floor, |v| v.len());
        let scale = a.norm();
        for (j, &value) in values.iter().enumerate() {
            let v = vectors.column(j);
            let residual = (a * v - v * value).norm();
            assert!(residual <= 1e-11 * scale, "pair {j}: residual {residual} against {scale}");
        }
        let gram = vectors.transpose() * &vectors;
        for i in 0..values.len() {
            for j in 0..values.len() {
                let expected = if i == j { 1.0 } else { 0.0 };
                assert!((gram[(i, j)] - expected).abs() <= 1e-10, "vectors {i} and {j}: {}", gram[(i, j)]);
            }
        }
        let mut full: Vec<f64> = SymmetricEigen::new(a.clone()).eigenvalues.iter().copied().collect();
        full.sort_by(|a, b| b.total_cmp(a));
        for (j, &value) in values.iter().enumerate() {
            assert!((value - full[j]).abs() <= 1e-11 * scale, "value {j}: {value} against {}", full[j]);
        }
        values.len()
    }

    #[test]
    fn the_largest_pairs_of_a_full_rank_matrix_are_those_of_a_full_decomposition() {
        for (n, count) in [(1, 1), (2, 2), (3, 2), (17, 17), (60, 12), (200, 200)] {
            assert_eq!(check(&random_symmetric(n, n as u64), count, 1e-12), count.min(n));
        }
    }

    #[test]
    fn a_matrix_of_low_rank_gives_its_rank_and_orthonormal_vectors() {
        // Rank 5 in 40 dimensions, and equal eigenvalues: the identity's 40 and a block's.
        let m = DMatrix::from_fn(40, 5, |i, j| ((i * 7 + j * 3) % 11) as f64 - 5.0);
        assert_eq!(check(&(&m * m.transpose()), 40, 1e-12), 5);
        assert_eq!(check(&DMatrix::identity(40, 40), 40, 1e-12), 40);
        let mut block = DMatrix::identity(30, 30) * 2.0;
        block.view_mut((0, 0), (10, 10)).fill(1.0);
        check(&block, 30, 1e-12);
    }

    #[test]
    fn a_decaying_spectrum_with_repeated_values_gives_orthonormal_pairs() {
        // A PCA's spectrum: eigenvalues falling over ten decades, in runs of four equal ones,
        // in the eigenvectors of a random rotation (Q of a QR), so that the tail is one group.
        let n = 80;
        let q = random_symmetric(n, 11).qr().q();
        let values = DMatrix::from_fn(n, n, |i, j| if i == j { 10f64.powf(-((i / 4) as f64) / 2.0) } else { 0.0 });
        let a = &q * values * q.transpose();
        assert_eq!(check(&a, 60, 1e-12), 60);
        assert_eq!(check(&a, n, 3e-8), 64, "eigenvalues under 3e-8 of the largest are left out");
    }

    #[test]
    fn nothing_of_a_zero_or_empty_matrix() {
        assert_eq!(largest(DMatrix::zeros(8, 8), 8, 1e-12, |v| v.len()).0.len(), 0);
        assert_eq!(largest(DMatrix::zeros(0, 0), 8, 1e-12, |v| v.len()).1.ncols(), 0);
        assert_eq!(largest(DMatrix::from_element(1, 1, -2.0), 1, 1e-12, |v| v.len()).0.len(), 0);
    }

    #[test]
    fn the_same_bits_on_every_call_and_for_fewer_vectors() {
        let a = random_symmetric(90, 5);
        let (v1, e1) = largest(a.clone(), 30, 1e-12, |v| v.len());
        let (v2, e2) = largest(a, 30, 1e-12, |_| 12);
        assert_eq!(v1, v2);
        assert_eq!(e1.columns(0, 12), e2, "twelve vectors are the first twelve of thirty");
    }

    /// Not a test: the time of a PCA-sized decomposition against nalgebra's.
    #[test]
    #[ignore]
    fn timing() {
        let a = random_symmetric(612, 3);
        for count in [40, 200] {
            let t = std::time::Instant::now();
            let (v, _) = largest(a.clone(), count, 1e-12, |v| v.len());
            eprintln!("largest {count}: {:?} ({} pairs)", t.elapsed(), v.len());
        }
        let t = std::time::Instant::now();
        let e = SymmetricEigen::new(a);
        eprintln!("SymmetricEigen: {:?} ({})", t.elapsed(), e.eigenvalues.len());
    }
}
