//! Cluster labels and feature vectors (PCA coefficients) along the traversal.
//!
//! Labels are predicted from the traversal neighbour and coded as "same" or the label.
//! Feature vectors are quantised with one step δ and predicted by the parallelogram rule
//! (equation 2) when the gate triangle's three vertices share the vertex's cluster; the
//! prediction is exact in the integer domain, so quantisation is closed-loop by
//! construction. Where the neighbours lie in other clusters, their decoded trajectories
//! are combined by the same rule and projected into this cluster's basis; with no
//! neighbour the prediction is zero.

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


/// Adaptive models for the feature residuals: by predictor kind and coefficient index.
pub struct FeatureModels {
    models: Vec<IntModel>,
}

impl Default for FeatureModels {
    fn default() -> Self {
        FeatureModels { models: (0..CONTEXTS * COEFFICIENT_BUCKETS).map(|_| IntModel::new()).collect() }
    }
}

impl FeatureModels {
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
}

impl<'a> SegmentGeometry<'a> {
    pub fn new(
        predictors: &'a [Predictor],
        labels: &'a [u32],
        bases: &'a [ClusterBasis],
        steps: &'a [f64],
        parallelograms: &'a [Vec<[u32; 3]>],
    ) -> Self {
        SegmentGeometry { predictors, labels, bases, steps, parallelograms, features: vec![Vec::new(); predictors.len()] }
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

    /// Prediction context and predicted quantised feature vector of vertex `v`.
    fn predict(&self, v: usize) -> (usize, Vec<i32>) {
        let c = self.labels[v];
        let n = self.bases[c as usize].basis.ncols();
        let same = |u: u32| self.labels[root(self.predictors, u as usize)] == c;
        let q = |u: u32| &self.features[root(self.predictors, u as usize)];
        // Every parallelogram inside the cluster, averaged (rounded in integers, so both
        // sides agree exactly): several predictions cancel part of each other's error.
        let inside: Vec<&[u32; 3]> = self.parallelograms[v].iter().filter(|t| t.iter().all(|&u| same(u))).collect();
        if !inside.is_empty() {
            let count = inside.len() as i64;
            let p = (0..n)
                .map(|j| {
                    let sum: i64 = inside.iter().map(|t| q(t[0])[j] as i64 + q(t[1])[j] as i64 - q(t[2])[j] as i64).sum();
                    (2 * sum + count).div_euclid(2 * count).clamp(i32::MIN as i64, i32::MAX as i64) as i32
                })
                .collect();
            return (0, p);
        }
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
            _ => (2, vec![0; n]),
        }
    }

    pub fn encode_vertex(&mut self, enc: &mut RangeEncoder, models: &mut FeatureModels, v: usize, features: Vec<i32>) {
        if matches!(self.predictors[v], Predictor::CopyOf(_)) {
            return;
        }
        let (ctx, p) = self.predict(v);
        for (j, (&x, &y)) in features.iter().zip(&p).enumerate() {
            models.get(ctx, j).encode_signed(enc, x.wrapping_sub(y));
        }
        self.features[v] = features;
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
