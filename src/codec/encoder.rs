//! The encoder: animation → stream. Mirrored by `decoder.rs`, stage by stage.

use super::basis::{self, BasisModels, ClusterBasis, QuantisedBasis};
use super::cluster::{kmeans_l1, Trajectories};
use super::connectivity::{self, Predictor};
use super::entropy::RangeEncoder;
use super::error::CodecError;
use super::features::{self, FeatureModels, SegmentGeometry};
use super::layout;
use super::params::Params;
use super::pca::cluster_pca;
use super::stream::{put_f32, put_u32, tag, StreamWriter};
use super::{segments, Header, SectionSizes};
use crate::animation::Animation;
use rayon::prelude::*;
use serde::Serialize;

/// Frames used for clustering at most; longer clips are subsampled in time for k-means.
const CLUSTERING_FRAMES: usize = 96;
const KMEANS_ITERATIONS: usize = 40;

/// What the encoder did, for reports.
#[derive(Clone, Debug, Serialize)]
pub struct EncodeReport {
    pub vertices: usize,
    pub frames: usize,
    pub triangles: usize,
    pub welded_vertices: usize,
    pub coded_vertices: usize,
    pub clusters: usize,
    pub kmeans_iterations: usize,
    /// Basis size N of each cluster, per segment.
    pub basis_sizes: Vec<Vec<usize>>,
    pub feature_step: f64,
    pub average_edge_length: f64,
    pub sections: SectionSizes,
    pub bytes: usize,
    /// Frames flagged for deblocking (when signalled).
    pub deblock_flags: Option<Vec<bool>>,
}

/// A stream with its report.
pub struct Encoded {
    pub bytes: Vec<u8>,
    pub report: EncodeReport,
}

/// Encodes an animation; the same input and parameters give the same bytes, whatever the thread count.
pub fn encode(anim: &Animation, params: &Params) -> Result<Encoded, CodecError> {
    anim.validate().map_err(|e| CodecError::invalid_input(e.to_string()))?;
    check_params(params)?;
    let (v, f) = (anim.vertex_count, anim.frame_count);
    if v == 0 {
        return Err(CodecError::invalid_input("the animation has no vertices"));
    }
    if v > super::MAX_VERTICES as usize || f > super::MAX_FRAMES as usize {
        return Err(CodecError::invalid_input(format!("{v} vertices × {f} frames exceed the stream limits")));
    }

    // Layout and connectivity.
    let welding = anim.weld();
    let welded_triangles = welding.triangles(&anim.triangles);
    let mut enc = RangeEncoder::new();
    layout::encode_welding(&mut enc, &welding.welded_of);
    let conn = connectivity::encode(welding.welded_count(), &welded_triangles, true, &mut enc)
        .map(|e| e.connectivity)
        .map_err(|e| CodecError::invalid_input(format!("connectivity: {e}")))?;
    let identity = welding.is_identity();
    if !identity {
        layout::encode_corners(&mut enc, &welding.welded_of, &anim.triangles, &conn.input_triangles())
            .ok_or_else(|| CodecError::invalid_input("connectivity did not reproduce the input triangles"))?;
    }
    let connectivity_bytes = enc.finish();
    let coded = conn.coded_vertex_count();
    let source_owned: Vec<usize> = conn.input_vertex.iter().map(|&w| welding.representative[w as usize] as usize).collect();
    let source = &source_owned;
    let geometry_vertices: Vec<usize> =
        (0..coded).filter(|&k| !matches!(conn.predictors[k], Predictor::CopyOf(_))).collect();

    // Scale: bounding-box diagonal and average edge length (equation 3's l).
    let diagonal = bounding_diagonal(anim);
    let edge_length = average_edge_length(anim, &welded_triangles, &welding.welded_of, &welding.representative);
    // The decoder reads the step as f32 and refuses zero: a tiny (or zero, all vertices at one
    // point) diagonal must not underflow to 0 in f32.
    let feature_step = (diagonal / (params.feature_bits as f64).exp2()).max(f32::MIN_POSITIVE as f64);
    let feature_step = feature_step as f32 as f64;

    // Clusters over whole trajectories (subsampled in time for long clips).
    let stride = f.div_ceil(CLUSTERING_FRAMES).max(1);
    let sampled: Vec<usize> = (0..f).step_by(stride).collect();
    let dim = 3 * sampled.len();
    let rows: Vec<f32> = geometry_vertices
        .par_iter()
        .flat_map_iter(|&k| sampled.iter().flat_map(move |&fr| anim.position(fr, source[k])))
        .collect();
    let clustering = kmeans_l1(&Trajectories { data: &rows, dim }, params.clusters.min(geometry_vertices.len()), KMEANS_ITERATIONS);
    drop(rows);
    let k = clustering.k.max(1);
    let mut labels = vec![0u32; coded];
    for (i, &gk) in geometry_vertices.iter().enumerate() {
        labels[gk] = clustering.labels[i];
    }
    for kk in 0..coded {
        labels[kk] = labels[features::root(&conn.predictors, kk)];
    }
    // STED weighs edge-length errors relative to each edge: clusters of short edges
    // get a finer step, in proportion to their mean edge length. Never a coarser one, so
    // the error bound that the feature bits promise holds for every cluster.
    let exponents: Vec<i32> = cluster_edge_lengths(anim, &conn.triangles, &labels, source, k)
        .iter()
        .map(|&lc| if params.edge_adaptive_steps && lc > 0.0 { (4.0 * (lc / edge_length).log2()).round() as i32 } else { 0 })
        .map(|e| e.clamp(-features::MAX_STEP_EXPONENT, 0))
        .collect();
    let steps = super::cluster_steps(feature_step, &exponents);
    let mut enc = RangeEncoder::new();
    features::encode_labels(&mut enc, &conn.predictors, &labels, k);
    features::encode_step_exponents(&mut enc, &exponents);
    let label_bytes = enc.finish();

    // Per segment: PCA per cluster, basis coding, feature coding.
    let mut members: Vec<Vec<usize>> = vec![Vec::new(); k];
    for &gk in &geometry_vertices {
        members[labels[gk] as usize].push(gk);
    }
    let mut basis_enc = RangeEncoder::new();
    let mut basis_models = BasisModels::default();
    let mut feature_enc = RangeEncoder::new();
    let mut feature_models = FeatureModels::default();
    let mut basis_sizes = Vec::new();
    let parallelograms = features::parallelograms(coded, &conn.triangles);
    for range in segments(f, params.segment_frames) {
        let dim = 3 * range.len();
        let quantised: Option<Vec<QuantisedBasis>> = members
            .par_iter()
            .zip(steps.par_iter())
            .map(|(m, &step)| {
                let mean_step = step / (dim as f64).sqrt();
                let rows: Vec<f32> = m.iter().flat_map(|&kk| range.clone().flat_map(move |fr| anim.position(fr, source[kk]))).collect();
                let pca = cluster_pca(&rows, dim, edge_length, params.pca_error, params.max_basis);
                basis::quantise(&pca, params.basis_bits, mean_step)
            })
            .collect();
        let quantised = quantised.ok_or_else(|| {
            CodecError::invalid_input("coordinates too far from the origin for this many feature bits: lower the feature bits")
        })?;
        basis_sizes.push(quantised.iter().map(|q| q.len()).collect());
        for q in &quantised {
            basis::encode(&mut basis_enc, &mut basis_models, q);
        }
        let bases: Vec<ClusterBasis> =
            quantised.iter().zip(&steps).map(|(q, &step)| q.dequantise(step / (dim as f64).sqrt())).collect();
        // Quantised feature vectors of every geometry vertex (in parallel), then coded in order.
        let targets: Vec<Vec<i32>> = (0..coded)
            .into_par_iter()
            .map(|kk| {
                if matches!(conn.predictors[kk], Predictor::CopyOf(_)) {
                    return Vec::new();
                }
                let b = &bases[labels[kk] as usize];
                let t: Vec<f64> = range.clone().flat_map(|fr| anim.position(fr, source[kk])).map(|x| x as f64).collect();
                (0..b.projector.nrows())
                    .map(|j| {
                        let c: f64 = b.projector.row(j).iter().zip(t.iter().zip(&b.mean)).map(|(p, (x, m))| p * (x - m)).sum();
                        features::quantise(c / steps[labels[kk] as usize])
                    })
                    .collect()
            })
            .collect();
        let mut geometry = SegmentGeometry::new(&conn.predictors, &labels, &bases, &steps, &parallelograms);
        for (kk, t) in targets.into_iter().enumerate() {
            geometry.encode_vertex(&mut feature_enc, &mut feature_models, kk, t);
        }
    }
    let basis_bytes = basis_enc.finish();
    let feature_bytes = feature_enc.finish();

    let header = Header {
        vertices: v as u32,
        frames: f as u32,
        clusters: k as u32,
        segment_frames: params.segment_frames.min(f) as u32,
        feature_step: feature_step as f32,
    };
    let mut head = Vec::new();
    header.write(&mut head);
    let mut times = Vec::new();
    put_u32(&mut times, anim.times.len() as u32);
    for &t in &anim.times {
        put_f32(&mut times, t);
    }
    let sections = SectionSizes {
        header: head.len(),
        times: times.len(),
        connectivity: connectivity_bytes.len(),
        labels: label_bytes.len(),
        basis: basis_bytes.len(),
        features: feature_bytes.len(),
        deblock: 0,
    };
    let mut w = StreamWriter::default();
    w.section(tag::HEADER, head);
    w.section(tag::TIMES, times);
    w.section(tag::CONNECTIVITY, connectivity_bytes);
    w.section(tag::LABELS, label_bytes);
    w.section(tag::BASIS, basis_bytes);
    w.section(tag::FEATURES, feature_bytes);
    let mut bytes = w.finish();
    let mut sections = sections;
    let mut deblock_flags = None;
    if params.signal_deblocking {
        // Score deblocking on exactly what the decoder will see.
        let decoded = super::decoder::decode(&bytes, &super::Limits::default())?;
        if let Ok(ctx) = crate::metrics::StedContext::new(anim, &crate::metrics::StedParams::default()) {
            // DBLK stores the threshold as f32: score with the value the decoder will read.
            let mut dp = crate::deblock::DeblockParams::default();
            dp.threshold = dp.threshold as f32 as f64;
            let flags = super::signal::choose_flags(anim, &decoded, &dp, &ctx)
                .map_err(|e| CodecError::invalid_input(format!("deblocking: {e}")))?;
            let section = super::signal::write_section(&super::Signalling { params: dp, flags: flags.clone() });
            sections.deblock = section.len();
            // Sections are appended: rewrite the count byte and add DBLK at the end.
            bytes[6] += 1;
            bytes.extend_from_slice(&tag::DEBLOCK);
            bytes.extend_from_slice(&(section.len() as u32).to_le_bytes());
            bytes.extend_from_slice(&section);
            deblock_flags = Some(flags);
        }
    }
    let report = EncodeReport {
        vertices: v,
        frames: f,
        triangles: anim.triangles.len(),
        welded_vertices: welding.welded_count(),
        coded_vertices: coded,
        clusters: k,
        kmeans_iterations: clustering.iterations,
        basis_sizes,
        feature_step,
        average_edge_length: edge_length,
        sections,
        bytes: bytes.len(),
        deblock_flags,
    };
    Ok(Encoded { bytes, report })
}

fn check_params(p: &Params) -> Result<(), CodecError> {
    let bad = |s: String| Err(CodecError::invalid_input(s));
    if !(p.pca_error.is_finite() && p.pca_error >= 0.0) {
        return bad(format!("PCA error threshold {} must be a finite number ≥ 0", p.pca_error));
    }
    if p.clusters == 0 || p.clusters > super::MAX_CLUSTERS as usize {
        return bad(format!("cluster count {} must be in 1..={}", p.clusters, super::MAX_CLUSTERS));
    }
    if !(1..=24).contains(&p.feature_bits) || !(1..=24).contains(&p.basis_bits) {
        return bad(format!("quantisation bits (feature {}, basis {}) must be in 1..=24", p.feature_bits, p.basis_bits));
    }
    if p.segment_frames == 0 || p.segment_frames > super::MAX_SEGMENT_FRAMES as usize {
        return bad(format!("segment length {} must be in 1..={}", p.segment_frames, super::MAX_SEGMENT_FRAMES));
    }
    Ok(())
}

/// Mean length, over frames, of the edges inside each cluster (0 where a cluster has none).
fn cluster_edge_lengths(anim: &Animation, triangles: &[[u32; 3]], labels: &[u32], source: &[usize], k: usize) -> Vec<f64> {
    let mut edges: Vec<(u32, u32)> = triangles
        .iter()
        .flat_map(|t| [(t[0], t[1]), (t[1], t[2]), (t[2], t[0])])
        .filter(|&(a, b)| a != b && labels[a as usize] == labels[b as usize])
        .map(|(a, b)| (a.min(b), a.max(b)))
        .collect();
    edges.sort_unstable();
    edges.dedup();
    let frames: Vec<usize> = (0..anim.frame_count).step_by(anim.frame_count.div_ceil(16).max(1)).collect();
    let mut sum = vec![0f64; k];
    let mut count = vec![0usize; k];
    for &(a, b) in &edges {
        let c = labels[a as usize] as usize;
        for &fr in &frames {
            let (p, q) = (anim.position(fr, source[a as usize]), anim.position(fr, source[b as usize]));
            sum[c] += (0..3).map(|i| (p[i] as f64 - q[i] as f64).powi(2)).sum::<f64>().sqrt();
            count[c] += 1;
        }
    }
    sum.iter().zip(&count).map(|(s, &n)| if n > 0 { s / n as f64 } else { 0.0 }).collect()
}

fn bounding_diagonal(anim: &Animation) -> f64 {
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for p in anim.positions.chunks(3) {
        for c in 0..3 {
            lo[c] = lo[c].min(p[c] as f64);
            hi[c] = hi[c].max(p[c] as f64);
        }
    }
    (0..3).map(|c| (hi[c] - lo[c]).powi(2)).sum::<f64>().sqrt()
}

/// Mean length of the unique edges of the welded mesh over all frames.
fn average_edge_length(anim: &Animation, welded_triangles: &[[u32; 3]], _welded_of: &[u32], representative: &[u32]) -> f64 {
    let mut edges: Vec<(u32, u32)> = welded_triangles
        .iter()
        .flat_map(|t| [(t[0], t[1]), (t[1], t[2]), (t[2], t[0])])
        .filter(|(a, b)| a != b)
        .map(|(a, b)| (a.min(b), a.max(b)))
        .collect();
    edges.sort_unstable();
    edges.dedup();
    if edges.is_empty() {
        return 1.0;
    }
    let total: f64 = (0..anim.frame_count)
        .into_par_iter()
        .map(|fr| {
            edges
                .iter()
                .map(|&(a, b)| {
                    let (p, q) = (anim.position(fr, representative[a as usize] as usize), anim.position(fr, representative[b as usize] as usize));
                    (0..3).map(|c| (p[c] as f64 - q[c] as f64).powi(2)).sum::<f64>().sqrt()
                })
                .sum::<f64>()
        })
        .collect::<Vec<f64>>()
        .iter()
        .sum();
    let l = total / (edges.len() * anim.frame_count) as f64;
    if l > 0.0 { l } else { 1.0 }
}
