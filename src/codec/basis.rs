//! Coding of each cluster's mean trajectory and basis vectors, in the spirit of COBRA:
//! both are smooth in time, so each sample is predicted from the earlier samples of the
//! same coordinate (x, y or z) and only the quantised residual is coded. Since 1.1 a signal
//! may also be predicted from P frames back: a periodic motion repeats its trajectories, so
//! its means and basis vectors repeat too (horse-gallop is two copies of one cycle).
//!
//! Quantisation: the mean trajectory with step `mean_step`; basis vector j with step
//! 2^(-e_j/4), where e_j comes from the basis bits and the spread of vector j's
//! coefficients (a vector whose coefficients are small tolerates a coarser step).

use super::entropy::{BitModel, IntModel, RangeDecoder, RangeEncoder};
use super::pca::ClusterPca;
use super::params::Params;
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

/// Quantises one cluster's PCA; `None` when a value would not fit the wire range
/// (coordinates very far from the origin at a very fine step). `feature_step` (δ_c) and
/// `vertices` (V_c) are the cluster's, used by the rate–distortion rule only.
pub fn quantise(pca: &ClusterPca, params: &Params, mean_step: f64, feature_step: f64, vertices: usize) -> Option<QuantisedBasis> {
    if pca.mean.iter().any(|&m| (m / mean_step).abs() > MAX_SAMPLE) {
        return None;
    }
    let mean = pca.mean.iter().map(|&m| quantise_value(m, mean_step)).collect();
    let first = pca.coefficient_rms.first().copied().unwrap_or(1.0);
    // The stream carries each exponent (in quarter bits): the basis bits may have quarters too.
    let e0 = if params.rd_basis_steps {
        // Both rules step vector j at 2^(-e0/4) · rms_0 / rms_j; the rate–distortion one puts
        // the first vector's step at δ_c / (√V_c · rms_0), offset by basis − feature bits.
        let optimum = feature_step / ((vertices.max(1) as f64).sqrt() * first.max(f64::MIN_POSITIVE));
        let offset = params.basis_step_bits() - params.feature_step_bits();
        (4.0 * (offset - optimum.log2())).clamp(0.0, MAX_EXPONENT as f64)
    } else {
        4.0 * params.basis_step_bits()
    };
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

/// Adaptive models shared by all clusters and segments of a stream, for the stream's
/// minor version (1.1 adds the lag modes of [`Prediction`]).
pub struct BasisModels {
    minor: u8,
    count: IntModel,
    exponent: IntModel,
    mean: IntModel,
    order: BitModel,
    /// 1.1: whether a signal is predicted from P frames back, and whether on the lag difference.
    lag: BitModel,
    lag_delta: BitModel,
    period: IntModel,
    vector: Vec<IntModel>,
    /// 1.1: residuals of the samples a plain lag predicts (near zero in a periodic motion),
    /// apart from the others so that each model adapts to its own magnitudes (horse-gallop's
    /// basis 10,960 → 9,588 B).
    lagged_mean: IntModel,
    lagged_vector: Vec<IntModel>,
}

impl Default for BasisModels {
    /// The models of the version the encoder writes.
    fn default() -> Self {
        BasisModels::for_minor(super::stream::VERSION_MINOR)
    }
}

impl BasisModels {
    pub fn for_minor(minor: u8) -> Self {
        BasisModels {
            minor,
            count: IntModel::new(),
            exponent: IntModel::new(),
            mean: IntModel::new(),
            order: BitModel::default(),
            lag: BitModel::default(),
            lag_delta: BitModel::default(),
            period: IntModel::new(),
            vector: (0..8).map(|_| IntModel::new()).collect(),
            lagged_mean: IntModel::new(),
            lagged_vector: (0..8).map(|_| IntModel::new()).collect(),
        }
    }
}

/// How the samples of a coordinate-interleaved signal (x0 y0 z0 x1 …) are predicted from the
/// earlier samples of the same coordinate: order 1 (x[t−1]) or 2 (2x[t−1] − x[t−2]), and in
/// 1.1 optionally from P frames back for frames t ≥ P (a periodic motion repeats its
/// trajectories, hence its means and bases); the order serves the frames before P.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Prediction {
    pub second_order: bool,
    pub lag: Lag,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Lag {
    None,
    /// x[t−P].
    Plain(usize),
    /// x[t−P] + x[t−1] − x[t−1−P]: order 1 on the lag difference.
    Delta(usize),
}

impl Prediction {
    const ORDER_1: Prediction = Prediction { second_order: false, lag: Lag::None };

    /// The prediction of sample `i` from `q[..i]` (exact, in i64), and whether its residual
    /// goes to the lagged models: those of a plain lag only (a lag difference behaves like
    /// an order-1 residual, and small lags of it serve smooth signals: the golden sample's
    /// stream was 5,913 B with its residuals in the lagged models, 5,837 B without).
    #[inline]
    fn of(self, q: &[i32], i: usize) -> (i64, bool) {
        let back = |d: usize| q[i - d] as i64;
        match self.lag {
            Lag::Plain(p) if i >= 3 * p => return (back(3 * p), true),
            Lag::Delta(p) if i >= 3 * p + 3 => return (back(3 * p) + back(3) - back(3 * p + 3), false),
            Lag::Delta(p) if i >= 3 * p => return (back(3 * p), false),
            _ => {}
        }
        let p = if self.second_order && i >= 6 {
            2 * back(3) - back(6)
        } else if i >= 3 {
            back(3)
        } else {
            0
        };
        (p, false)
    }

}

/// Estimated bits of residual `r`: its Exp-Golomb code (the IntModel's shape) and its sign. A
/// closer estimate of the coded size than the sum of |r| that 1.0's encoder used
/// (horse-gallop's basis 9,588 → 9,362 B).
#[inline]
fn bits(r: i64) -> u64 {
    let k = (64 - (r.unsigned_abs() + 1).leading_zeros()) as u64;
    2 * k - 1 + (r != 0) as u64
}

/// Bits of the samples before each index under order 1 or 2: `cost[i]` for samples `0..i`,
/// valid for `i ≤` the returned bound (the first residual that does not fit in i32).
fn order_costs(q: &[i32], second_order: bool) -> (Vec<u64>, usize) {
    let mode = Prediction { second_order, lag: Lag::None };
    let mut cost = Vec::with_capacity(q.len() + 1);
    cost.push(0);
    let mut sum = 0u64;
    for i in 0..q.len() {
        let r = q[i] as i64 - mode.of(q, i).0;
        if i32::try_from(r).is_err() {
            return (cost, i);
        }
        sum += bits(r);
        cost.push(sum);
    }
    (cost, q.len())
}

/// Bits of the samples from frame P on under `lag`, or `None` when a residual does not fit in
/// i32 or the bits reach `bound`. Plain loops per kind (this search is most of the encoder's
/// basis time: pcow tries 400 lag modes per signal).
fn lag_cost(q: &[i32], lag: Lag, bound: u64) -> Option<u64> {
    let (s, delta) = match lag {
        Lag::Plain(p) => (3 * p, false),
        Lag::Delta(p) => (3 * p, true),
        Lag::None => return Some(0),
    };
    // The residuals a frame at a time, checked against the bound after each frame.
    let residual = |i: usize| {
        let p = q[i - s] as i64 + if delta && i >= s + 3 { q[i - 3] as i64 - q[i - s - 3] as i64 } else { 0 };
        q[i] as i64 - p
    };
    let mut sum = 0u64;
    let mut i = s;
    while i < q.len() {
        let end = (i + 3).min(q.len());
        let mut fits = true;
        for j in i..end {
            let r = residual(j);
            fits &= i32::try_from(r).is_ok();
            sum += bits(r);
        }
        if !fits || sum >= bound {
            return None;
        }
        i = end;
    }
    Some(sum)
}

/// The cheapest prediction of a signal by estimated bits (Exp-Golomb lengths; a later candidate must be
/// strictly cheaper), among those the version has. Order-1 residuals always fit in i32
/// (samples are within ±2^29); another mode is taken only if all of its residuals fit too.
/// The order serves the frames before the lag, so each lag's cost is its own part plus the
/// cheaper order's prefix, both computed once.
pub fn choose_prediction(q: &[i32], minor: u8) -> Prediction {
    let (first, _) = order_costs(q, false);
    let (second, second_fits) = order_costs(q, true);
    let n = q.len();
    let mut best = (Prediction::ORDER_1, first[n]);
    if second_fits == n && second[n] < best.1 {
        best = (Prediction { second_order: true, lag: Lag::None }, second[n]);
    }
    if minor >= 1 {
        let frames = n / 3;
        for p in 2..=frames / 2 {
            let s = 3 * p;
            let prefix = [Some(first[s]), (s <= second_fits).then(|| second[s])];
            let cheapest = prefix.iter().flatten().min().copied().unwrap_or(u64::MAX);
            for lag in [Lag::Plain(p), Lag::Delta(p)] {
                let Some(tail) = lag_cost(q, lag, best.1.saturating_sub(cheapest)) else { continue };
                for (o, head) in prefix.iter().enumerate() {
                    if let Some(c) = head.map(|h| h + tail) {
                        if c < best.1 {
                            best = (Prediction { second_order: o == 1, lag }, c);
                        }
                    }
                }
            }
        }
    }
    best.0
}

struct SignalModels<'a> {
    minor: u8,
    order: &'a mut BitModel,
    lag: &'a mut BitModel,
    lag_delta: &'a mut BitModel,
    period: &'a mut IntModel,
}

impl BasisModels {
    /// The mode models and the residual model of one signal (`None`: the mean).
    fn signal(&mut self, vector: Option<usize>) -> (SignalModels<'_>, [&mut IntModel; 2]) {
        let residual = match vector {
            None => [&mut self.mean, &mut self.lagged_mean],
            Some(j) => [&mut self.vector[j.min(7)], &mut self.lagged_vector[j.min(7)]],
        };
        let modes = SignalModels {
            minor: self.minor,
            order: &mut self.order,
            lag: &mut self.lag,
            lag_delta: &mut self.lag_delta,
            period: &mut self.period,
        };
        (modes, residual)
    }
}

fn encode_signal(enc: &mut RangeEncoder, m: SignalModels, model: [&mut IntModel; 2], q: &[i32], mode: Prediction) {
    enc.encode_bit(m.order, mode.second_order);
    if m.minor >= 1 {
        enc.encode_bit(m.lag, mode.lag != Lag::None);
        if let Lag::Plain(p) | Lag::Delta(p) = mode.lag {
            enc.encode_bit(m.lag_delta, matches!(mode.lag, Lag::Delta(_)));
            m.period.encode_unsigned(enc, p as u32);
        }
    }
    for i in 0..q.len() {
        let (p, lagged) = mode.of(q, i);
        model[lagged as usize].encode_signed(enc, (q[i] as i64 - p) as i32);
    }
}

fn decode_signal(dec: &mut RangeDecoder, m: SignalModels, model: [&mut IntModel; 2], dim: usize) -> Result<Vec<i32>, String> {
    let second_order = dec.decode_bit(m.order);
    let lag = if m.minor >= 1 && dec.decode_bit(m.lag) {
        let delta = dec.decode_bit(m.lag_delta);
        let p = m.period.decode_unsigned(dec).ok_or("bad lag")? as usize;
        if p == 0 || p >= dim / 3 {
            return Err(format!("lag {p} frames outside 1 … {} (the segment's frames − 1)", (dim / 3).saturating_sub(1)));
        }
        if delta {
            Lag::Delta(p)
        } else {
            Lag::Plain(p)
        }
    } else {
        Lag::None
    };
    let mode = Prediction { second_order, lag };
    let mut q: Vec<i32> = Vec::with_capacity(dim);
    for i in 0..dim {
        let (p, lagged) = mode.of(&q, i);
        let r = model[lagged as usize].decode_signed(dec).ok_or("bad residual")? as i64;
        q.push(i32::try_from(p + r).map_err(|_| "sample out of range")?);
    }
    Ok(q)
}

pub fn encode(enc: &mut RangeEncoder, m: &mut BasisModels, b: &QuantisedBasis) {
    use rayon::prelude::*;
    // The lag search is the costly part and each signal's own: in parallel, then coded in order.
    let signals: Vec<&[i32]> = std::iter::once(&b.mean).chain(&b.vectors).map(|v| v.as_slice()).collect();
    let minor = m.minor;
    let chosen: Vec<Prediction> = signals.par_iter().map(|q| choose_prediction(q, minor)).collect();
    m.count.encode_unsigned(enc, b.vectors.len() as u32);
    let (modes, model) = m.signal(None);
    encode_signal(enc, modes, model, &b.mean, chosen[0]);
    let mut previous = 0i32;
    for (j, v) in b.vectors.iter().enumerate() {
        m.exponent.encode_signed(enc, b.exponents[j] as i32 - previous);
        previous = b.exponents[j] as i32;
        let (modes, model) = m.signal(Some(j));
        encode_signal(enc, modes, model, v, chosen[j + 1]);
    }
}

/// Decodes one cluster's basis of dimension `dim`; `max_basis` bounds N.
pub fn decode(dec: &mut RangeDecoder, m: &mut BasisModels, dim: usize, max_basis: usize) -> Result<QuantisedBasis, String> {
    let n = m.count.decode_unsigned(dec).ok_or("bad basis size")? as usize;
    if n > max_basis || dec.overrun() {
        return Err(format!("basis size {n} exceeds the limit {max_basis} or the data"));
    }
    let (modes, model) = m.signal(None);
    let mean = decode_signal(dec, modes, model, dim).map_err(|e| format!("mean trajectory: {e}"))?;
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
        let (modes, model) = m.signal(Some(j));
        vectors.push(decode_signal(dec, modes, model, dim).map_err(|e| format!("basis vector {j}: {e}"))?);
        if dec.overrun() {
            return Err("basis data ends early".into());
        }
    }
    Ok(QuantisedBasis { mean, exponents, vectors })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn roundtrip(minor: u8, b: &QuantisedBasis) -> Result<QuantisedBasis, String> {
        let mut enc = RangeEncoder::new();
        encode(&mut enc, &mut BasisModels::for_minor(minor), b);
        let bytes = enc.finish();
        decode(&mut RangeDecoder::new(&bytes), &mut BasisModels::for_minor(minor), b.mean.len(), 8)
    }

    /// A trajectory of `frames` frames repeating every `period`, slightly perturbed.
    fn periodic(frames: usize, period: usize, wobble: i32) -> Vec<i32> {
        (0..3 * frames)
            .map(|i| {
                let (t, c) = (i / 3, i % 3);
                let phase = (t % period) as f64 / period as f64 * std::f64::consts::TAU;
                ((phase + c as f64).sin() * 5000.0) as i32 + if t >= period { wobble * (i as i32 % 3 - 1) } else { 0 }
            })
            .collect()
    }

    #[test]
    fn periodic_signals_take_their_lag_and_decode_exactly() {
        let mean = periodic(48, 24, 0);
        assert_eq!(choose_prediction(&mean, 1).lag, Lag::Plain(24));
        assert_eq!(choose_prediction(&mean, 0).lag, Lag::None, "1.0 has no lag");
        let b = QuantisedBasis { mean, exponents: vec![40, 44], vectors: vec![periodic(48, 24, 1), periodic(48, 16, 3)] };
        for minor in [0, 1] {
            assert_eq!(roundtrip(minor, &b).unwrap(), b);
        }
        let smaller = |minor: u8| {
            let mut enc = RangeEncoder::new();
            encode(&mut enc, &mut BasisModels::for_minor(minor), &b);
            enc.finish().len()
        };
        assert!(smaller(1) * 3 < smaller(0) * 2, "{} against {}", smaller(1), smaller(0));
    }

    #[test]
    fn extreme_samples_keep_to_modes_whose_residuals_fit() {
        let big = (1 << 29) - 1;
        let mean: Vec<i32> = (0..60).map(|i| if (i / 3) % 2 == 0 { big } else { -big }).collect();
        let b = QuantisedBasis { mean, exponents: vec![], vectors: vec![] };
        assert_eq!(roundtrip(1, &b).unwrap(), b);
    }

    /// A basis record whose mean trajectory claims lag `p`.
    fn with_lag(p: u32, dim: usize) -> Result<QuantisedBasis, String> {
        let mut enc = RangeEncoder::new();
        let mut m = BasisModels::for_minor(1);
        m.count.encode_unsigned(&mut enc, 0);
        enc.encode_bit(&mut m.order, false);
        enc.encode_bit(&mut m.lag, true);
        enc.encode_bit(&mut m.lag_delta, false);
        m.period.encode_unsigned(&mut enc, p);
        for i in 0..dim {
            let model = if i >= 3 * p as usize { &mut m.lagged_mean } else { &mut m.mean };
            model.encode_signed(&mut enc, 1);
        }
        let bytes = enc.finish();
        decode(&mut RangeDecoder::new(&bytes), &mut BasisModels::for_minor(1), dim, 8)
    }

    #[test]
    fn lags_outside_the_segment_are_refused() {
        for p in [0, 10, 11, 1000] {
            let e = with_lag(p, 30).unwrap_err();
            assert!(e.contains(&format!("lag {p} frames")), "{e}");
        }
        for p in [1, 9] {
            assert_eq!(with_lag(p, 30).unwrap().mean.len(), 30);
        }
    }
}
