//! Cluster labels and feature vectors (PCA coefficients) along the traversal.
//!
//! Labels are predicted from the traversal neighbour and coded as "same" or the label.
//! Feature vectors are quantised with one step δ and predicted by the parallelogram rule
//! (equation 2) when the gate triangle's three vertices share the vertex's cluster; the
//! prediction is exact in the integer domain, so quantisation is closed-loop by
//! construction. Since bitstream 1.2 a cluster may predict halfway between that and the mean
//! of the near vertices (a flag per cluster and segment). Where the neighbours lie in other
//! clusters, their decoded trajectories are combined by the same rule and projected into this
//! cluster's basis; with no neighbour the prediction is zero.

use super::basis::ClusterBasis;
use super::connectivity::Predictor;
use super::entropy::{BitModel, IntModel, RangeDecoder, RangeEncoder, SymbolModel};

/// The vertex that holds the geometry of coded vertex `k` (itself, or the vertex it copies).
pub fn root(predictors: &[Predictor], mut k: usize) -> usize {
    while let Predictor::CopyOf(j) = predictors[k] {
        if j as usize >= k {
            break; // malformed; the decoder rejects this earlier
        }
        k = j as usize;
    }
    k
}

fn label_reference(predictors: &[Predictor], k: usize) -> Option<usize> {
    match predictors[k] {
        Predictor::Parallelogram { left, .. } => Some(left as usize),
        Predictor::Neighbour(j) => Some(j as usize),
        Predictor::None if k > 0 => Some(k - 1),
        _ => None,
    }
}

fn label_bits(k: usize) -> u32 {
    (usize::BITS - (k.max(2) - 1).leading_zeros()).max(1)
}

/// Largest magnitude of a cluster's step exponent (quarter powers of two).
pub const MAX_STEP_EXPONENT: i32 = 32;

/// The per-cluster step exponents e_c: δ_c = δ · 2^(e_c / 4).
pub fn encode_step_exponents(enc: &mut RangeEncoder, exponents: &[i32]) {
    let mut m = IntModel::new();
    for &e in exponents {
        m.encode_signed(enc, e);
    }
}

pub fn decode_step_exponents(dec: &mut RangeDecoder, k: usize) -> Result<Vec<i32>, String> {
    let mut m = IntModel::new();
    (0..k)
        .map(|c| {
            let e = m.decode_signed(dec).ok_or("bad step exponent")?;
            if e.abs() > MAX_STEP_EXPONENT {
                return Err(format!("cluster {c}: step exponent {e} out of range"));
            }
            Ok(e)
        })
        .collect()
}

pub fn encode_labels(enc: &mut RangeEncoder, predictors: &[Predictor], labels: &[u32], k: usize) {
    let mut same = [BitModel::default(); 2];
    let mut symbol = SymbolModel::new(label_bits(k));
    for v in 0..predictors.len() {
        if matches!(predictors[v], Predictor::CopyOf(_)) {
            continue;
        }
        let reference = label_reference(predictors, v).map(|r| labels[root(predictors, r)]);
        let ctx = matches!(predictors[v], Predictor::Parallelogram { .. }) as usize;
        if let Some(r) = reference {
            let hit = r == labels[v];
            enc.encode_bit(&mut same[ctx], hit);
            if hit {
                continue;
            }
        }
        symbol.encode(enc, labels[v]);
    }
}

pub fn decode_labels(dec: &mut RangeDecoder, predictors: &[Predictor], k: usize) -> Result<Vec<u32>, String> {
    let mut same = [BitModel::default(); 2];
    let mut symbol = SymbolModel::new(label_bits(k));
    let mut labels = vec![0u32; predictors.len()];
    for v in 0..predictors.len() {
        if matches!(predictors[v], Predictor::CopyOf(_)) {
            labels[v] = labels[root(predictors, v)];
            continue;
        }
        let reference = label_reference(predictors, v).map(|r| labels[root(predictors, r)]);
        let ctx = matches!(predictors[v], Predictor::Parallelogram { .. }) as usize;
        if let Some(r) = reference {
            if dec.decode_bit(&mut same[ctx]) {
                labels[v] = r;
                continue;
            }
        }
        let l = symbol.decode(dec);
        if l as usize >= k {
            return Err(format!("vertex {v}: cluster label {l} out of range (K = {k})"));
        }
        labels[v] = l;
        if dec.overrun() {
            return Err("labels end early".into());
        }
    }
    Ok(labels)
}

const CONTEXTS: usize = 3;
const COEFFICIENT_BUCKETS: usize = 16;


/// Adaptive models for the feature residuals: by predictor kind and coefficient index. They
/// carry the stream's minor version, which picks the prediction (1.2 mixes in the neighbours).
pub struct FeatureModels {
    models: Vec<IntModel>,
    /// 1.2: each cluster's choice of the mixed prediction, at the start of each segment.
    mixing: BitModel,
    minor: u8,
}

impl Default for FeatureModels {
    fn default() -> Self {
        FeatureModels::for_minor(super::stream::VERSION_MINOR)
    }
}

impl FeatureModels {
    pub fn for_minor(minor: u8) -> Self {
        FeatureModels { models: (0..CONTEXTS * COEFFICIENT_BUCKETS).map(|_| IntModel::new()).collect(), mixing: BitModel::default(), minor }
    }

    fn get(&mut self, ctx: usize, j: usize) -> &mut IntModel {
        &mut self.models[ctx * COEFFICIENT_BUCKETS + j.min(COEFFICIENT_BUCKETS - 1)]
    }
}

/// The state both sides share while walking one segment in stream order.
pub struct SegmentGeometry<'a> {
    pub predictors: &'a [Predictor],
    pub labels: &'a [u32],
    pub bases: &'a [ClusterBasis],
    /// Quantisation step δ_c of each cluster's feature vectors.
    pub steps: &'a [f64],
    /// For each vertex, every parallelogram (left, right, base) of earlier vertices.
    pub parallelograms: &'a [Vec<[u32; 3]>],
    /// Quantised feature vector of each coded vertex (empty for copies).
    pub features: Vec<Vec<i32>>,
    /// 1.2: the clusters whose prediction inside the cluster mixes in the neighbours' mean.
    mixed: Vec<bool>,
    /// The encoder's estimate of each cluster's residual bits, plain and mixed.
    costs: Vec<[u64; 2]>,
}

impl<'a> SegmentGeometry<'a> {
    pub fn new(
        predictors: &'a [Predictor],
        labels: &'a [u32],
        bases: &'a [ClusterBasis],
        steps: &'a [f64],
        parallelograms: &'a [Vec<[u32; 3]>],
    ) -> Self {
        SegmentGeometry {
            predictors,
            labels,
            bases,
            steps,
            parallelograms,
            features: vec![Vec::new(); predictors.len()],
            mixed: vec![false; bases.len()],
            costs: vec![[0; 2]; bases.len()],
        }
    }

    /// Decoded trajectory of an already coded vertex.
    fn trajectory(&self, v: usize) -> Vec<f64> {
        let v = root(self.predictors, v);
        let cluster = self.labels[v] as usize;
        let b = &self.bases[cluster];
        let mut t = b.mean.clone();
        // Columns as contiguous slices (the basis is column-major): the same sums in the same
        // order, without nalgebra's strided iterators (a hot loop of the decoder).
        let dim = t.len();
        let columns = b.basis.as_slice();
        for (j, &q) in self.features[v].iter().enumerate() {
            let c = q as f64 * self.steps[cluster];
            for (x, e) in t.iter_mut().zip(&columns[j * dim..(j + 1) * dim]) {
                *x += c * e;
            }
        }
        t
    }

    fn project(&self, cluster: usize, trajectory: &[f64]) -> Vec<i32> {
        let b = &self.bases[cluster];
        (0..b.projector.nrows())
            .map(|j| {
                let c: f64 = b.projector.row(j).iter().zip(trajectory.iter().zip(&b.mean)).map(|(p, (t, m))| p * (t - m)).sum();
                quantise(c / self.steps[cluster])
            })
            .collect()
    }

    /// Prediction context and predicted quantised feature vector of vertex `v`, with its cluster's
    /// mixing choice.
    fn predict(&self, v: usize) -> (usize, Vec<i32>) {
        let inside = self.inside(v);
        if inside.is_empty() {
            return self.predict_outside(v);
        }
        let averages = self.averages(v, &inside);
        (0, if self.mixed[self.labels[v] as usize] { self.mix(&inside, &averages) } else { plain(averages) })
    }

    /// Every parallelogram inside the cluster (`inside`, not empty), averaged and rounded in
    /// integers (so both sides agree exactly), unclamped: several predictions cancel part of
    /// each other's error.
    fn averages(&self, v: usize, inside: &[&[u32; 3]]) -> Vec<i64> {
        let n = self.bases[self.labels[v] as usize].basis.ncols();
        let q = |u: u32| &self.features[root(self.predictors, u as usize)];
        let count = inside.len() as i64;
        (0..n)
            .map(|j| {
                let sum: i64 = inside.iter().map(|t| q(t[0])[j] as i64 + q(t[1])[j] as i64 - q(t[2])[j] as i64).sum();
                (2 * sum + count).div_euclid(2 * count)
            })
            .collect()
    }

    /// The mixed prediction (1.2): halfway between the parallelograms' `averages` and the mean
    /// of their near vertices (each once). The parallelogram extrapolates, the mean smooths;
    /// on scanned meshes their errors partly cancel (crane's features −3%), on smooth regular
    /// ones the parallelogram is near exact (the samples' features +40–70% mixed), hence a
    /// choice per cluster.
    fn mix(&self, inside: &[&[u32; 3]], averages: &[i64]) -> Vec<i32> {
        let q = |u: u32| &self.features[root(self.predictors, u as usize)];
        let mut near: Vec<u32> = inside.iter().flat_map(|t| [t[0], t[1]]).collect();
        near.sort_unstable();
        near.dedup();
        let m = near.len() as i64;
        averages
            .iter()
            .enumerate()
            .map(|(j, &average)| {
                let sum: i64 = near.iter().map(|&u| q(u)[j] as i64).sum();
                clamp((average + (2 * sum + m).div_euclid(2 * m) + 1).div_euclid(2))
            })
            .collect()
    }

    /// The prediction of a vertex with no parallelogram inside its cluster.
    fn predict_outside(&self, v: usize) -> (usize, Vec<i32>) {
        let c = self.labels[v];
        let same = |u: u32| self.labels[root(self.predictors, u as usize)] == c;
        let q = |u: u32| &self.features[root(self.predictors, u as usize)];
        match self.predictors[v] {
            Predictor::Parallelogram { left, right, base } => {
                if let Some(&u) = [left, right].iter().find(|&&u| same(u)) {
                    return (1, q(u).clone());
                }
                let (l, r, b) = (self.trajectory(left as usize), self.trajectory(right as usize), self.trajectory(base as usize));
                let t: Vec<f64> = l.iter().zip(&r).zip(&b).map(|((x, y), z)| x + y - z).collect();
                (1, self.project(c as usize, &t))
            }
            Predictor::Neighbour(u) if same(u) => (1, q(u).clone()),
            Predictor::Neighbour(u) => (1, self.project(c as usize, &self.trajectory(u as usize))),
            _ => (2, vec![0; self.bases[c as usize].basis.ncols()]),
        }
    }

    /// The parallelograms of `v` whose three vertices share its cluster.
    fn inside(&self, v: usize) -> Vec<&[u32; 3]> {
        let c = self.labels[v];
        self.parallelograms[v].iter().filter(|t| t.iter().all(|&u| self.labels[root(self.predictors, u as usize)] == c)).collect()
    }

    /// The encoder's first pass, vertex by vertex in stream order: holds `features` and, where
    /// `models` are of 1.2 or later, adds its residuals' estimated bits, plain and mixed, to its
    /// cluster's.
    pub fn record_vertex(&mut self, v: usize, features: Vec<i32>, models: &FeatureModels) {
        if matches!(self.predictors[v], Predictor::CopyOf(_)) {
            return;
        }
        // Only a prediction inside the cluster can mix (the others cost the same either way).
        let inside = if models.minor >= 2 { self.inside(v) } else { Vec::new() };
        if !inside.is_empty() {
            // About what an IntModel spends: the length's symbol, then its mantissa.
            let bits = |p: &[i32]| -> u64 { features.iter().zip(p).map(|(&x, &y)| 2 * (32 - x.wrapping_sub(y).unsigned_abs().leading_zeros()) as u64 + 1).sum() };
            let averages = self.averages(v, &inside);
            let mixed = bits(&self.mix(&inside, &averages));
            let cost = &mut self.costs[self.labels[v] as usize];
            cost[0] += bits(&plain(averages));
            cost[1] += mixed;
        }
        self.features[v] = features;
    }

    /// The encoder's second pass: each cluster's mixing choice (1.2), the one its estimate
    /// prefers, then the residuals of every vertex recorded.
    pub fn encode_recorded(&mut self, enc: &mut RangeEncoder, models: &mut FeatureModels) {
        if models.minor >= 2 {
            self.mixed = self.costs.iter().map(|c| c[1] < c[0]).collect();
            for &m in &self.mixed {
                enc.encode_bit(&mut models.mixing, m);
            }
        }
        for v in 0..self.predictors.len() {
            if matches!(self.predictors[v], Predictor::CopyOf(_)) {
                continue;
            }
            let (ctx, p) = self.predict(v);
            for (j, (&x, &y)) in self.features[v].iter().zip(&p).enumerate() {
                models.get(ctx, j).encode_signed(enc, x.wrapping_sub(y));
            }
        }
    }

    /// The decoder's mirror of [`Self::encode_recorded`]'s start: each cluster's mixing choice
    /// (1.2), before the segment's first vertex.
    pub fn decode_mixing(&mut self, dec: &mut RangeDecoder, models: &mut FeatureModels) {
        if models.minor >= 2 {
            self.mixed.iter_mut().for_each(|m| *m = dec.decode_bit(&mut models.mixing));
        }
    }

    pub fn decode_vertex(&mut self, dec: &mut RangeDecoder, models: &mut FeatureModels, v: usize) -> Option<()> {
        if matches!(self.predictors[v], Predictor::CopyOf(_)) {
            return Some(());
        }
        let (ctx, p) = self.predict(v);
        let mut f = Vec::with_capacity(p.len());
        for (j, &y) in p.iter().enumerate() {
            f.push(models.get(ctx, j).decode_signed(dec)?.wrapping_add(y));
        }
        self.features[v] = f;
        Some(())
    }
}

/// For each coded vertex k, the parallelograms (left, right, base) around it whose three
/// vertices all come before k: each triangle (k, left, right) with the triangle across
/// the edge (left, right) and its third vertex `base`.
pub fn parallelograms(vertex_count: usize, triangles: &[[u32; 3]]) -> Vec<Vec<[u32; 3]>> {
    // Each edge's opposite vertices as one sorted list of (edge key, vertex): a binary search
    // finds them (a map with a vector per edge cost the decoder more than its labels).
    let key = |a: u32, b: u32| ((a.min(b) as u64) << 32) | a.max(b) as u64;
    let mut across: Vec<(u64, u32)> = Vec::with_capacity(3 * triangles.len());
    for t in triangles {
        for e in 0..3 {
            across.push((key(t[e], t[(e + 1) % 3]), t[(e + 2) % 3]));
        }
    }
    across.sort_unstable();
    let mut out = vec![Vec::new(); vertex_count];
    for t in triangles {
        for e in 0..3 {
            let (k, a, b) = (t[e], t[(e + 1) % 3], t[(e + 2) % 3]);
            if (k as usize) >= vertex_count || a >= k || b >= k {
                continue;
            }
            let edge = key(a, b);
            let start = across.partition_point(|x| x.0 < edge);
            for &(_, c) in across[start..].iter().take_while(|x| x.0 == edge) {
                if c < k && c != a && c != b {
                    out[k as usize].push([a, b, c]);
                }
            }
        }
    }
    for list in &mut out {
        list.sort_unstable();
        list.dedup();
    }
    out
}

pub fn quantise(x: f64) -> i32 {
    if x.is_finite() { x.round().clamp(-(1 << 30) as f64, (1 << 30) as f64) as i32 } else { 0 }
}

fn clamp(x: i64) -> i32 {
    x.clamp(i32::MIN as i64, i32::MAX as i64) as i32
}

/// The plain prediction inside a cluster (1.0's and 1.1's; 1.2's where a cluster does not mix):
/// the parallelograms' average, clamped.
fn plain(averages: Vec<i64>) -> Vec<i32> {
    averages.into_iter().map(clamp).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The map-based construction `parallelograms` replaced.
    fn parallelograms_reference(vertex_count: usize, triangles: &[[u32; 3]]) -> Vec<Vec<[u32; 3]>> {
        use std::collections::HashMap;
        let mut across: HashMap<(u32, u32), Vec<u32>> = HashMap::new();
        for t in triangles {
            for e in 0..3 {
                let (a, b, c) = (t[e], t[(e + 1) % 3], t[(e + 2) % 3]);
                across.entry((a.min(b), a.max(b))).or_default().push(c);
            }
        }
        let mut out = vec![Vec::new(); vertex_count];
        for t in triangles {
            for e in 0..3 {
                let (k, a, b) = (t[e], t[(e + 1) % 3], t[(e + 2) % 3]);
                if (k as usize) >= vertex_count || a >= k || b >= k {
                    continue;
                }
                for &c in &across[&(a.min(b), a.max(b))] {
                    if c < k && c != a && c != b {
                        out[k as usize].push([a, b, c]);
                    }
                }
            }
        }
        for list in &mut out {
            list.sort_unstable();
            list.dedup();
        }
        out
    }

    /// Codes `features` (one cluster on a grid of `nx` × `ny`, no traversal predictors: every
    /// prediction is the parallelograms' or zero) in a stream of minor version `minor`; returns
    /// the bytes and whether the cluster chose the mixed prediction.
    fn code(nx: usize, ny: usize, features: &[Vec<i32>], minor: u8) -> (Vec<u8>, bool) {
        let (predictors, para, bases) = grid_geometry(nx, ny, features[0].len());
        let labels = vec![0u32; nx * ny];
        let mut g = SegmentGeometry::new(&predictors, &labels, &bases, &[1.0], &para);
        let mut models = FeatureModels::for_minor(minor);
        for (v, f) in features.iter().enumerate() {
            g.record_vertex(v, f.clone(), &models);
        }
        let mut enc = RangeEncoder::new();
        g.encode_recorded(&mut enc, &mut models);
        (enc.finish(), g.mixed[0])
    }

    fn grid_geometry(nx: usize, ny: usize, n: usize) -> (Vec<Predictor>, Vec<Vec<[u32; 3]>>, Vec<ClusterBasis>) {
        let para = parallelograms(nx * ny, &crate::samples::grid_triangles(nx, ny));
        let basis = ClusterBasis { mean: vec![0.0; 3], basis: nalgebra::DMatrix::zeros(3, n), projector: nalgebra::DMatrix::zeros(n, 3) };
        (vec![Predictor::None; nx * ny], para, vec![basis])
    }

    fn decode(nx: usize, ny: usize, n: usize, bytes: &[u8], minor: u8) -> Option<Vec<Vec<i32>>> {
        let (predictors, para, bases) = grid_geometry(nx, ny, n);
        let labels = vec![0u32; nx * ny];
        let mut g = SegmentGeometry::new(&predictors, &labels, &bases, &[1.0], &para);
        let (mut dec, mut models) = (RangeDecoder::new(bytes), FeatureModels::for_minor(minor));
        g.decode_mixing(&mut dec, &mut models);
        for v in 0..nx * ny {
            g.decode_vertex(&mut dec, &mut models, v)?;
        }
        Some(g.features)
    }

    #[test]
    fn each_cluster_mixes_its_prediction_only_where_that_codes_smaller() {
        let (nx, ny) = (24, 20);
        let mut next = crate::samples::soup_draws(11);
        // A plane, which the parallelogram predicts exactly, and a rough surface, where the
        // neighbours' mean cancels part of its error.
        let plane: Vec<Vec<i32>> = (0..nx * ny).map(|v| (0..4).map(|j| (5 * (v % nx) + 3 * (v / nx) + j) as i32).collect()).collect();
        let rough: Vec<Vec<i32>> = (0..nx * ny)
            .map(|v| (0..4).map(|j| (((v % nx) as f64 / (2.0 + j as f64)).sin() * 60.0) as i32 + next(41) as i32 - 20).collect())
            .collect();
        for (name, features, mixes) in [("plane", &plane, false), ("rough", &rough, true)] {
            let (old, _) = code(nx, ny, features, 1);
            let (new, mixed) = code(nx, ny, features, 2);
            assert_eq!(mixed, mixes, "{name}");
            if mixes {
                assert!(new.len() < old.len() * 97 / 100, "{name}: {} bytes mixed against {}", new.len(), old.len());
            } else {
                assert!(new.len() <= old.len() + 1, "{name}: {} bytes against {}", new.len(), old.len());
            }
            // Each version decodes by its own rule.
            assert_eq!(decode(nx, ny, 4, &new, 2).as_ref(), Some(features), "{name}");
            assert_eq!(decode(nx, ny, 4, &old, 1).as_ref(), Some(features), "{name}");
        }
    }

    #[test]
    fn parallelograms_match_the_map_construction() {
        // A grid, and random soups with repeated, non-manifold and degenerate triangles.
        let grid = crate::samples::grid_triangles(9, 7);
        assert_eq!(parallelograms(63, &grid), parallelograms_reference(63, &grid));
        assert!(parallelograms(63, &grid).iter().any(|l| l.len() >= 2));
        let mut next = crate::samples::soup_draws(7);
        for _ in 0..20 {
            let v = 5 + next(40);
            let tris: Vec<[u32; 3]> = (0..next(120)).map(|_| [next(v), next(v), next(v)]).collect();
            assert_eq!(parallelograms(v as usize, &tris), parallelograms_reference(v as usize, &tris));
        }
    }
}
