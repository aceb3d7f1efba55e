//! Coding of each cluster's mean trajectory and basis vectors, in the spirit of COBRA:
//! both are smooth in time, so each sample is predicted from the earlier samples of the
//! same coordinate (x, y or z) and only the quantised residual is coded.
//!
//! Quantisation: the mean trajectory with step `mean_step`; basis vector j with step
//! 2^(-e_j/4), where e_j comes from the basis bits and the spread of vector j's
//! coefficients (a vector whose coefficients are small tolerates a coarser step).

use super::entropy::{BitModel, IntModel, RangeDecoder, RangeEncoder};
use super::pca::ClusterPca;
use nalgebra::DMatrix;

/// Largest step exponent (step 2^-32).
pub const MAX_EXPONENT: u32 = 128;
/// How much coarser than the first vector any basis vector may be quantised.
const MAX_COARSENING: f64 = 64.0;

/// The quantised mean and basis of one cluster, exactly as in the stream.
#[derive(Clone, Debug, PartialEq)]
pub struct QuantisedBasis {
    pub mean: Vec<i32>,
    /// Step exponents e_j of the basis vectors.
    pub exponents: Vec<u32>,
    /// Basis vectors, each `dim` quantised samples.
    pub vectors: Vec<Vec<i32>>,
}

/// The dequantised mean and basis, with the least-squares projector onto the basis.
pub struct ClusterBasis {
    pub mean: Vec<f64>,
    /// D × N.
    pub basis: DMatrix<f64>,
    /// N × D: (ÊᵀÊ)⁻¹Êᵀ, the coefficients of a trajectory in the quantised basis.
    pub projector: DMatrix<f64>,
}

pub fn step_of(exponent: u32) -> f64 {
    (-(exponent as f64) / 4.0).exp2()
}

/// Quantises one cluster's PCA.
/// Quantises one cluster's PCA; `None` when a value would not fit the wire range
/// (coordinates very far from the origin at a very fine step).
pub fn quantise(pca: &ClusterPca, basis_bits: u8, mean_step: f64) -> Option<QuantisedBasis> {
    if pca.mean.iter().any(|&m| (m / mean_step).abs() > MAX_SAMPLE) {
        return None;
    }
    let mean = pca.mean.iter().map(|&m| quantise_value(m, mean_step)).collect();
    let first = pca.coefficient_rms.first().copied().unwrap_or(1.0);
    let e0 = 4.0 * basis_bits as f64;
    let mut exponents = Vec::new();
    let mut vectors = Vec::new();
    for (j, col) in pca.basis.column_iter().enumerate() {
        let coarsening = (first / pca.coefficient_rms[j].max(f64::MIN_POSITIVE)).clamp(1.0, MAX_COARSENING);
        let e = (e0 - 4.0 * coarsening.log2()).round().clamp(0.0, MAX_EXPONENT as f64) as u32;
        let step = step_of(e);
        exponents.push(e);
        vectors.push(col.iter().map(|&x| quantise_value(x, step)).collect());
    }
    Some(QuantisedBasis { mean, exponents, vectors })
}

/// Quantised samples stay within ±2^29 so that every order-1 residual fits in i32.
const MAX_SAMPLE: f64 = (1u32 << 29) as f64;

fn quantise_value(x: f64, step: f64) -> i32 {
    (x / step).round().clamp(-MAX_SAMPLE, MAX_SAMPLE) as i32
}

impl QuantisedBasis {
    pub fn len(&self) -> usize {
        self.vectors.len()
    }

    pub fn is_empty(&self) -> bool {
        self.vectors.is_empty()
    }

    pub fn dequantise(&self, mean_step: f64) -> ClusterBasis {
        let dim = self.mean.len();
        let mean: Vec<f64> = self.mean.iter().map(|&q| q as f64 * mean_step).collect();
        let n = self.vectors.len();
        let basis = DMatrix::from_fn(dim, n, |d, j| self.vectors[j][d] as f64 * step_of(self.exponents[j]));
        // Plain loops, not a BLAS-style product: fused multiply-adds chosen at run time
        // would make the projector, and so the predictions, differ between machines.
        let gram = DMatrix::from_fn(n, n, |a, b| {
            let mut s = 0f64;
            for d in 0..dim {
                s += basis[(d, a)] * basis[(d, b)];
            }
            s
        });
        // A basis vector quantised to nothing makes the Gram matrix singular: the
        // pseudo-inverse then gives it zero weight.
        let inverse = gram.clone().cholesky().map(|c| c.inverse()).unwrap_or_else(|| {
            gram.pseudo_inverse(1e-12).unwrap_or_else(|_| DMatrix::zeros(n, n))
        });
        let projector = DMatrix::from_fn(n, dim, |j, d| {
            let mut s = 0f64;
            for i in 0..n {
                s += inverse[(j, i)] * basis[(d, i)];
            }
            s
        });
        ClusterBasis { mean, basis, projector }
    }
}

/// Adaptive models shared by all clusters and segments of a stream.
pub struct BasisModels {
    count: IntModel,
    exponent: IntModel,
    mean: IntModel,
    order: BitModel,
    vector: Vec<IntModel>,
}

impl Default for BasisModels {
    fn default() -> Self {
        BasisModels {
            count: IntModel::new(),
            exponent: IntModel::new(),
            mean: IntModel::new(),
            order: BitModel::default(),
            vector: (0..8).map(|_| IntModel::new()).collect(),
        }
    }
}

/// Residuals of a coordinate-interleaved signal (x0 y0 z0 x1 …) under a prediction of
/// order 1 (previous sample) or 2 (linear extrapolation), per coordinate.
fn residuals(q: &[i32], second_order: bool) -> Vec<i64> {
    (0..q.len())
        .map(|i| {
            let x = q[i] as i64;
            let p = if i >= 6 && second_order {
                2 * q[i - 3] as i64 - q[i - 6] as i64
            } else if i >= 3 {
                q[i - 3] as i64
            } else {
                0
            };
            x - p
        })
        .collect()
}

fn encode_signal(enc: &mut RangeEncoder, order: &mut BitModel, model: &mut IntModel, q: &[i32]) {
    let cost = |r: &[i64]| r.iter().map(|x| x.unsigned_abs()).sum::<u64>();
    let (r1, r2) = (residuals(q, false), residuals(q, true));
    // Order-1 residuals always fit in i32 (samples are within ±2^29); order 2 is taken
    // only when it is cheaper and all of its residuals fit too.
    let fits = |r: &[i64]| r.iter().all(|&x| i32::try_from(x).is_ok());
    let second = cost(&r2) < cost(&r1) && fits(&r2);
    enc.encode_bit(order, second);
    for r in if second { r2 } else { r1 } {
        model.encode_signed(enc, r as i32);
    }
}

fn decode_signal(dec: &mut RangeDecoder, order: &mut BitModel, model: &mut IntModel, dim: usize) -> Option<Vec<i32>> {
    let second = dec.decode_bit(order);
    let mut q: Vec<i32> = Vec::with_capacity(dim);
    for i in 0..dim {
        let r = model.decode_signed(dec)? as i64;
        let p = if i >= 6 && second {
            2 * q[i - 3] as i64 - q[i - 6] as i64
        } else if i >= 3 {
            q[i - 3] as i64
        } else {
            0
        };
        q.push(i32::try_from(p + r).ok()?);
    }
    Some(q)
}

pub fn encode(enc: &mut RangeEncoder, m: &mut BasisModels, b: &QuantisedBasis) {
    m.count.encode_unsigned(enc, b.vectors.len() as u32);
    encode_signal(enc, &mut m.order, &mut m.mean, &b.mean);
    let mut previous = 0i32;
    for (j, v) in b.vectors.iter().enumerate() {
        m.exponent.encode_signed(enc, b.exponents[j] as i32 - previous);
        previous = b.exponents[j] as i32;
        encode_signal(enc, &mut m.order, &mut m.vector[j.min(7)], v);
    }
}

/// Decodes one cluster's basis of dimension `dim`; `max_basis` bounds N.
pub fn decode(dec: &mut RangeDecoder, m: &mut BasisModels, dim: usize, max_basis: usize) -> Result<QuantisedBasis, String> {
    let n = m.count.decode_unsigned(dec).ok_or("bad basis size")? as usize;
    if n > max_basis || dec.overrun() {
        return Err(format!("basis size {n} exceeds the limit {max_basis} or the data"));
    }
    let mean = decode_signal(dec, &mut m.order, &mut m.mean, dim).ok_or("bad mean trajectory")?;
    let mut exponents = Vec::with_capacity(n);
    let mut vectors = Vec::with_capacity(n);
    let mut previous = 0i64;
    for j in 0..n {
        let e = previous + m.exponent.decode_signed(dec).ok_or("bad step exponent")? as i64;
        if !(0..=MAX_EXPONENT as i64).contains(&e) {
            return Err(format!("step exponent {e} out of range"));
        }
        previous = e;
        exponents.push(e as u32);
        vectors.push(decode_signal(dec, &mut m.order, &mut m.vector[j.min(7)], dim).ok_or("bad basis vector")?);
        if dec.overrun() {
            return Err("basis data ends early".into());
        }
    }
    Ok(QuantisedBasis { mean, exponents, vectors })
}
