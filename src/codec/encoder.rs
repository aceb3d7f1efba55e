//! The encoder: animation → stream. Mirrored by `decoder.rs`, stage by stage.

use super::basis::{self, BasisModels, ClusterBasis, QuantisedBasis};
use super::cluster::{kmeans_l1, Trajectories};
use super::connectivity::{self, Predictor};
use super::entropy::{RangeEncoder, Recording};
use super::error::CodecError;
use super::features::{self, FeatureModels, SegmentGeometry};
use super::fit;
use super::layout;
use super::params::{check_weight, BasisSize, Params};
use super::pca::{self, decompose_with, Decomposition, EdgeMetric};
use super::stream::{put_f32, put_u32, tag, StreamWriter};
use super::{segments, Header, SectionSizes};
use crate::animation::Animation;
use rayon::prelude::*;
use serde::Serialize;

/// Frames used for clustering at most; longer clips are subsampled in time for k-means.
const CLUSTERING_FRAMES: usize = 96;
/// Vertices whose feature vectors are quantised together (in parallel) before they are coded.
const FEATURE_BLOCK: usize = 4096;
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
#[derive(Clone)]
pub struct Encoded {
    pub bytes: Vec<u8>,
    pub report: EncodeReport,
}

/// Encodes an animation; the same input and parameters give the same bytes, whatever the thread count.
pub fn encode(anim: &Animation, params: &Params) -> Result<Encoded, CodecError> {
    check_params(params)?;
    let prepared = prepare(anim)?;
    let analysis = prepared.analyse_for(params, false);
    analysis.finish(params)
}

/// What the encoder derives from the animation alone (layout, connectivity, scale): the
/// same for every parameter choice, so rate control computes it once.
pub struct Prepared<'a> {
    anim: &'a Animation,
    welding: crate::animation::Welding,
    connectivity_bytes: Vec<u8>,
    conn: connectivity::Connectivity,
    /// Input vertex whose trajectory each coded vertex takes.
    source: Vec<usize>,
    /// Coded vertices that carry geometry (not copies of another).
    geometry_vertices: Vec<usize>,
    diagonal: f64,
    /// Equation 3's l: the mean edge length over all frames.
    edge_length: f64,
    parallelograms: Vec<Vec<[u32; 3]>>,
    /// Whether the range encoders record what they code (see [`encode_recorded`]).
    record: bool,
    connectivity_recording: Option<Recording>,
}

/// The symbols each section's range encoder coded, by section name, for comparing entropy
/// coders on the same symbols (`examples/entropy_compare.rs`).
pub type SectionRecordings = Vec<(&'static str, Recording)>;

/// [`encode_with_report`](super::encode_with_report), also returning what the range encoders
/// of the connectivity, labels, basis and features sections coded. The stream is the same bytes.
pub fn encode_recorded(anim: &Animation, params: &Params) -> Result<(Encoded, SectionRecordings), CodecError> {
    check_params(params)?;
    let prepared = prepare_with(anim, true)?;
    let analysis = prepared.analyse(params);
    let (encoded, _, coded) = analysis.finish_inner(params, None, false)?;
    let mut out = Vec::new();
    out.extend(prepared.connectivity_recording.clone().map(|r| ("connectivity", r)));
    out.extend(analysis.label_recording.clone().map(|r| ("labels", r)));
    out.extend(coded.into_iter().flatten());
    Ok((encoded, out))
}

fn new_encoder(record: bool) -> RangeEncoder {
    if record { RangeEncoder::recording() } else { RangeEncoder::new() }
}

/// Checks the animation and codes its connectivity.
pub fn prepare(anim: &Animation) -> Result<Prepared<'_>, CodecError> {
    prepare_with(anim, false)
}

fn prepare_with(anim: &Animation, record: bool) -> Result<Prepared<'_>, CodecError> {
    anim.validate().map_err(|e| CodecError::invalid_input(e.to_string()))?;
    let (v, f) = (anim.vertex_count, anim.frame_count);
    if v == 0 {
        return Err(CodecError::invalid_input("the animation has no vertices"));
    }
    if v > super::MAX_VERTICES as usize || f > super::MAX_FRAMES as usize {
        return Err(CodecError::invalid_input(format!("{v} vertices × {f} frames exceed the stream limits")));
    }
    let welding = anim.weld();
    let welded_triangles = welding.triangles(&anim.triangles);
    let mut enc = new_encoder(record);
    layout::encode_welding(&mut enc, &welding.welded_of);
    let conn = connectivity::encode(welding.welded_count(), &welded_triangles, true, &mut enc)
        .map(|e| e.connectivity)
        .map_err(|e| CodecError::invalid_input(format!("connectivity: {e}")))?;
    if !welding.is_identity() {
        layout::encode_corners(&mut enc, &welding.welded_of, &anim.triangles, &conn.input_triangles())
            .ok_or_else(|| CodecError::invalid_input("connectivity did not reproduce the input triangles"))?;
    }
    let (connectivity_bytes, connectivity_recording) = enc.finish_recorded();
    let coded = conn.coded_vertex_count();
    let source: Vec<usize> = conn.input_vertex.iter().map(|&w| welding.representative[w as usize] as usize).collect();
    let geometry_vertices: Vec<usize> =
        (0..coded).filter(|&k| !matches!(conn.predictors[k], Predictor::CopyOf(_))).collect();
    let diagonal = bounding_diagonal(anim);
    let edge_length = average_edge_length(anim, &welded_triangles, &welding.representative);
    let parallelograms = features::parallelograms(coded, &conn.triangles);
    Ok(Prepared {
        anim,
        welding,
        connectivity_bytes,
        conn,
        source,
        geometry_vertices,
        diagonal,
        edge_length,
        parallelograms,
        record,
        connectivity_recording,
    })
}

/// The clusters and the PCA of each cluster and segment for one cluster count and
/// segment length: the expensive half of encoding, shared by every choice of PCA error
/// and quantisation bits.
pub struct Analysis<'p, 'a> {
    prepared: &'p Prepared<'a>,
    /// The parameters the analysis depends on (see [`Analysis::serves`]).
    clusters_asked: usize,
    segment_frames: usize,
    max_basis: usize,
    edge_adaptive_steps: bool,
    edge_metric_weight: f64,
    k: usize,
    kmeans_iterations: usize,
    labels: Vec<u32>,
    /// Per-cluster step exponents e_c (δ_c = δ · 2^(e_c/4)).
    exponents: Vec<i32>,
    label_bytes: Vec<u8>,
    label_recording: Option<Recording>,
    members: Vec<Vec<usize>>,
    /// Per segment, per cluster.
    decompositions: Vec<Vec<Decomposition>>,
    /// Whether the decompositions keep spare directions beyond those the PCA errors asked so far take (see [`Prepared::analyse_for`]).
    /// Without, the analysis is [`encode`]'s, finished once: a finish drops every direction
    /// as soon as its cluster is truncated (held, they were 1 MB of pcow's peak, when the
    /// encoder decodes its stream to score deblocking).
    spare: bool,
}

impl<'a> Prepared<'a> {
    /// Bytes every stream of this animation spends whatever the parameters: container,
    /// header, frame times and connectivity (with the vertex order).
    pub fn fixed_bytes(&self) -> usize {
        // Magic, version, section count; then a tag and a length per section.
        const CONTAINER: usize = 4 + 2 + 2 + 6 * 8;
        CONTAINER + 20 + 4 + 4 * self.anim.times.len() + self.connectivity_bytes.len()
    }

    /// Clusters the trajectories and decomposes every cluster and segment, for PCA errors
    /// around `params.pca_error` (any other is served too, at the cost of computing
    /// directions again).
    pub fn analyse(&self, params: &Params) -> Analysis<'_, 'a> {
        self.analyse_for(params, true)
    }

    /// [`Prepared::analyse`]. Each decomposition keeps the directions that `params.pca_error`
    /// takes; with `spare` (rate control, which moves the error around it) it reserves those
    /// a quarter of that error takes, and releases keep spare (see [`Decomposition::release`]);
    /// without, a finish keeps none (another finish computes them again, with the same bits).
    pub(crate) fn analyse_for(&self, params: &Params, spare: bool) -> Analysis<'_, 'a> {
        let (anim, source, f) = (self.anim, &self.source, self.anim.frame_count);
        let coded = self.conn.coded_vertex_count();
        // Clusters over whole trajectories (subsampled in time for long clips).
        let stride = f.div_ceil(CLUSTERING_FRAMES).max(1);
        let sampled: Vec<usize> = (0..f).step_by(stride).collect();
        let dim = 3 * sampled.len();
        // Filled in place: a parallel collect of a flat map grows and joins per-thread vectors,
        // up to twice these rows again at the encoder's peak (they are the size of the frames).
        let mut rows = vec![0f32; dim * self.geometry_vertices.len()];
        rows.par_chunks_mut(dim.max(1)).zip(self.geometry_vertices.par_iter()).for_each(|(row, &k)| {
            for (x, &fr) in row.chunks_exact_mut(3).zip(&sampled) {
                x.copy_from_slice(&anim.position(fr, source[k]));
            }
        });
        let clustering =
            kmeans_l1(&Trajectories { data: &rows, dim }, params.clusters.min(self.geometry_vertices.len()), KMEANS_ITERATIONS);
        drop(rows);
        let k = clustering.k.max(1);
        let mut labels = vec![0u32; coded];
        for (i, &gk) in self.geometry_vertices.iter().enumerate() {
            labels[gk] = clustering.labels[i];
        }
        for kk in 0..coded {
            labels[kk] = labels[features::root(&self.conn.predictors, kk)];
        }
        // STED weighs edge-length errors relative to each edge: clusters of short edges
        // get a finer step, in proportion to their mean edge length. Never a coarser one, so
        // the error bound that the feature bits promise holds for every cluster.
        let edge_length = self.edge_length;
        let exponents: Vec<i32> = cluster_edge_lengths(anim, &self.conn.triangles, &labels, source, k)
            .iter()
            .map(|&lc| if params.edge_adaptive_steps && lc > 0.0 { (4.0 * (lc / edge_length).log2()).round() as i32 } else { 0 })
            .map(|e| e.clamp(-features::MAX_STEP_EXPONENT, 0))
            .collect();
        let mut enc = new_encoder(self.record);
        features::encode_labels(&mut enc, &self.conn.predictors, &labels, k);
        features::encode_step_exponents(&mut enc, &exponents);
        let (label_bytes, label_recording) = enc.finish_recorded();
        let mut members: Vec<Vec<usize>> = vec![Vec::new(); k];
        for &gk in &self.geometry_vertices {
            members[labels[gk] as usize].push(gk);
        }
        let weight = params.edge_metric_weight;
        let edges = if weight > 0.0 { cluster_edges(&self.conn, &labels, &members) } else { vec![Vec::new(); k] };
        let decompositions = segments(f, params.segment_frames)
            .map(|range| {
                let dim = 3 * range.len();
                members
                    .par_iter()
                    .zip(edges.par_iter())
                    .map(|(m, edges)| {
                        let rows = self.cluster_rows(m, range.clone());
                        let metric = (weight > 0.0).then(|| EdgeMetric::new(&rows, dim, edges, weight, edge_length));
                        // Rate control's first steps go to finer errors: directions computed, and
                        // kept, for a quarter of this one (a finer one computes them again).
                        let finer = params.pca_error / 4.0;
                        let threshold = if spare { finer } else { params.pca_error };
                        let d = decompose_with(&rows, dim, params.max_basis, metric, pca::First::ForError { edge_length, threshold });
                        let taken = d.truncate(&rows, edge_length, params.pca_error).basis.ncols();
                        let n = rows.len() / dim.max(1);
                        if spare {
                            d.reserve(taken.max(d.estimated_count(n, edge_length, finer)) + 8);
                        } else if params.basis_size == BasisSize::Equation3 {
                            d.keep(taken);
                        } else {
                            // The finish sizes this basis by another rule, from every cluster's
                            // eigenvalues: room for it to take more than equation 3 did without
                            // the PCA again (pcow at its rate-controlled settings: 6 clusters of
                            // 12 took 1 to 6 more, each of them decomposed twice).
                            d.keep(taken + taken / 4 + 4);
                        }
                        d
                    })
                    .collect()
            })
            .collect();
        Analysis {
            prepared: self,
            clusters_asked: params.clusters,
            segment_frames: params.segment_frames,
            max_basis: params.max_basis,
            edge_adaptive_steps: params.edge_adaptive_steps,
            edge_metric_weight: params.edge_metric_weight,
            k,
            kmeans_iterations: clustering.iterations,
            labels,
            exponents,
            label_bytes,
            label_recording,
            members,
            decompositions,
            spare,
        }
    }

    /// The trajectories of the coded vertices `m` over `range`, row-major.
    fn cluster_rows(&self, m: &[usize], range: std::ops::Range<usize>) -> Vec<f32> {
        let mut rows = Vec::with_capacity(3 * range.len() * m.len());
        for &kk in m {
            for fr in range.clone() {
                rows.extend_from_slice(&self.anim.position(fr, self.source[kk]));
            }
        }
        rows
    }
}

/// A cluster's PCA truncated by `params.basis_size`'s rule (`n` trajectories of `dim`
/// samples; `slope` that of [`pca::equal_slope`] for the equal-slope rule).
fn truncate(dec: &Decomposition, rows: &[f32], edge_length: f64, params: &Params, dim: usize, n: usize, slope: f64) -> pca::ClusterPca {
    match params.basis_size {
        BasisSize::Equation3 => dec.truncate(rows, edge_length, params.pca_error),
        BasisSize::Lagrangian(rho) => dec.truncate_to(rows, edge_length, equal_slope_count(dec, rho, dim, n, slope)),
    }
}

/// The size [`truncate`] takes, where it is known without a pass over the rows (see
/// [`Analysis::known_basis_sizes`]): the two must agree for rate control's reuse of trials.
fn known_size(dec: &Decomposition, edge_length: f64, params: &Params, dim: usize, n: usize, slope: f64) -> Option<usize> {
    match params.basis_size {
        BasisSize::Equation3 => dec.known_count(edge_length, params.pca_error),
        BasisSize::Lagrangian(rho) => Some(equal_slope_count(dec, rho, dim, n, slope)),
    }
}

/// The equal-slope size of a cluster of `n` trajectories.
fn equal_slope_count(dec: &Decomposition, rho: f64, dim: usize, n: usize, slope: f64) -> usize {
    dec.count_at_slope(slope, vector_cost(rho, dim, n))
}

/// What one basis vector of a cluster of `n` trajectories costs, in coefficients: `dim`
/// samples at ρ coefficients' bits each, and its `n` coefficients.
fn vector_cost(rho: f64, dim: usize, n: usize) -> f64 {
    rho * dim as f64 + n as f64
}

impl Analysis<'_, '_> {
    /// The equal-slope sizes' slope for one segment's decompositions (0 for equation 3's).
    fn slope(&self, decompositions: &[Decomposition], params: &Params, dim: usize) -> f64 {
        match params.basis_size {
            BasisSize::Lagrangian(rho) => {
                let clusters = decompositions.iter().zip(&self.members).map(|(d, m)| (d, m.len(), vector_cost(rho, dim, m.len())));
                pca::equal_slope(clusters, self.prepared.edge_length, params.pca_error)
            }
            BasisSize::Equation3 => 0.0,
        }
    }

    /// The basis sizes (per segment, per cluster) that [`Analysis::finish`] takes with
    /// `params`, where they are known without a pass over the trajectories: the equal-slope
    /// sizes always, equation 3's where the decompositions' measured errors tell them. Two
    /// parameter sets that differ only in the PCA error and take the same sizes code the same
    /// stream (rate control's trials reuse each other's figures so).
    pub(crate) fn known_basis_sizes(&self, params: &Params) -> Option<Vec<Vec<usize>>> {
        let (f, edge_length) = (self.prepared.anim.frame_count, self.prepared.edge_length);
        segments(f, params.segment_frames)
            .zip(&self.decompositions)
            .map(|(range, decompositions)| {
                let dim = 3 * range.len();
                let slope = self.slope(decompositions, params, dim);
                decompositions.iter().zip(&self.members).map(|(d, m)| known_size(d, edge_length, params, dim, m.len(), slope)).collect()
            })
            .collect()
    }

    /// Drops the spare directions (rate control, while another analysis is tried).
    pub(crate) fn release_spare(&self) {
        self.decompositions.iter().flatten().for_each(|d| d.release(false));
    }

    /// Whether this analysis is the one `params` would compute (same clusters, segments,
    /// basis bound and step rule); PCA error and quantisation bits may differ.
    pub fn serves(&self, params: &Params) -> bool {
        self.clusters_asked == params.clusters
            && self.segment_frames == params.segment_frames
            && self.max_basis == params.max_basis
            && self.edge_adaptive_steps == params.edge_adaptive_steps
            && self.edge_metric_weight == params.edge_metric_weight
    }

    /// Quantises and codes everything with `params`' PCA error and bits: the same bytes as
    /// [`encode_with_report`](super::encode_with_report) with `params` (which
    /// [`Analysis::serves`] must accept).
    pub fn finish(&self, params: &Params) -> Result<Encoded, CodecError> {
        self.finish_inner(params, None, false).map(|(e, _, _)| e)
    }

    /// [`Analysis::finish`] with the animation's STED context when the caller has one (it is
    /// costly, and the signalling needs it on every call), also giving the decoded stream
    /// when the encoder had to decode it anyway (to choose the deblocking flags): labels and
    /// signalling as `codec::decode` of the bytes gives them, the frames made on demand.
    pub(crate) fn finish_decoded(
        &self,
        params: &Params,
        sted_context: Option<&crate::metrics::StedContext>,
    ) -> Result<(Encoded, Option<super::Parts>), CodecError> {
        self.finish_inner(params, sted_context, true).map(|(e, d, _)| (e, d))
    }

    #[allow(clippy::type_complexity)]
    fn finish_inner(
        &self,
        params: &Params,
        sted_context: Option<&crate::metrics::StedContext>,
        want_decoded: bool,
    ) -> Result<(Encoded, Option<super::Parts>, [Option<(&'static str, Recording)>; 2]), CodecError> {
        check_params(params)?;
        if !self.serves(params) {
            return Err(CodecError::invalid_input("internal: the analysis was made for other clusters or segments"));
        }
        let p = self.prepared;
        let (anim, source, conn) = (p.anim, &p.source, &p.conn);
        let (v, f) = (anim.vertex_count, anim.frame_count);
        let coded = conn.coded_vertex_count();
        let (labels, k) = (&self.labels, self.k);
        // The decoder reads the step as f32 and refuses zero: a tiny (or zero, all vertices at one
        // point) diagonal must not underflow to 0 in f32.
        let feature_step = (p.diagonal / params.feature_step_bits().exp2()).max(f32::MIN_POSITIVE as f64);
        let feature_step = feature_step as f32 as f64;
        let steps = super::cluster_steps(feature_step, &self.exponents);

        // Per segment: PCA truncation per cluster, basis coding, feature coding.
        let mut basis_enc = new_encoder(p.record);
        let mut basis_models = BasisModels::default();
        let mut feature_enc = new_encoder(p.record);
        let mut feature_models = FeatureModels::default();
        let mut basis_sizes = Vec::new();
        for (range, decompositions) in segments(f, params.segment_frames).zip(&self.decompositions) {
            let dim = 3 * range.len();
            let slope = self.slope(decompositions, params, dim);
            let quantised: Option<Vec<QuantisedBasis>> = self
                .members
                .par_iter()
                .zip(steps.par_iter())
                .zip(decompositions.par_iter())
                .map(|((m, &step), dec)| {
                    let mean_step = step / (dim as f64).sqrt();
                    let rows = p.cluster_rows(m, range.clone());
                    let pca = truncate(dec, &rows, p.edge_length, params, dim, m.len(), slope);
                    if self.spare { dec.release(true) } else { dec.keep(0) }
                    basis::quantise(&pca, params, mean_step, step, m.len())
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
            drop(quantised);
            // Quantised feature vectors of the geometry vertices, a block at a time in parallel
            // (not all their trajectories held: they were the bases' size again at the peak of a
            // fine trial), recorded in order, then coded once the segment's are all known: 1.2's
            // mixing flags, which come first, are chosen from them.
            let mut geometry = SegmentGeometry::new(&conn.predictors, labels, &bases, &steps, &p.parallelograms);
            // The fit needs a cluster's feature vectors together: all of them (V × N values),
            // instead of a block at a time. Each cluster's are quantised as soon as they are
            // fitted: kept in f64 they were pcow's heap peak (7.9 MB beside 7.1 of frames).
            let fitted = (params.edge_fit_weight > 0.0).then(|| {
                let edges = cluster_edges(conn, labels, &self.members);
                // One cluster at a time (the fit is parallel inside): two at once held two
                // clusters' trajectory-space buffers, crane's rate control 62 → 72 MiB.
                let per_cluster: Vec<Vec<i32>> = self
                    .members
                    .iter()
                    .zip(&edges)
                    .zip(bases.iter().zip(&steps))
                    .map(|((m, e), (b, &step))| {
                        let vertices: Vec<u32> = m.iter().map(|&kk| p.source[kk] as u32).collect();
                        let frames = fit::ClusterFrames::new(&p.anim.positions, p.anim.vertex_count, range.clone(), &vertices);
                        let fitted = fit::fit_features(frames, e, b, params.edge_fit_weight);
                        fitted.iter().map(|&c| features::quantise(c / step)).collect()
                    })
                    .collect();
                (per_cluster, member_slots(&self.members, coded))
            });
            for block in (0..coded).step_by(FEATURE_BLOCK) {
                let targets: Vec<Vec<i32>> = (block..coded.min(block + FEATURE_BLOCK))
                    .into_par_iter()
                    .map(|kk| {
                        if matches!(conn.predictors[kk], Predictor::CopyOf(_)) {
                            return Vec::new();
                        }
                        let b = &bases[labels[kk] as usize];
                        if let Some((per_cluster, slot)) = &fitted {
                            let nb = b.projector.nrows();
                            let i = slot[kk] as usize;
                            return per_cluster[labels[kk] as usize][i * nb..(i + 1) * nb].to_vec();
                        }
                        let step = steps[labels[kk] as usize];
                        let t: Vec<f64> = range.clone().flat_map(|fr| anim.position(fr, source[kk])).map(|x| x as f64).collect();
                        (0..b.projector.nrows())
                            .map(|j| {
                                let c: f64 = b.projector.row(j).iter().zip(t.iter().zip(&b.mean)).map(|(p, (x, m))| p * (x - m)).sum();
                                features::quantise(c / step)
                            })
                            .collect()
                    })
                    .collect();
                for (kk, t) in (block..).zip(targets) {
                    geometry.record_vertex(kk, t, &feature_models);
                }
            }
            geometry.encode_recorded(&mut feature_enc, &mut feature_models);
        }
        let (basis_bytes, basis_recording) = basis_enc.finish_recorded();
        let (feature_bytes, feature_recording) = feature_enc.finish_recorded();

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
        let mut sections = SectionSizes {
            header: head.len(),
            times: times.len(),
            connectivity: p.connectivity_bytes.len(),
            labels: self.label_bytes.len(),
            basis: basis_bytes.len(),
            features: feature_bytes.len(),
            deblock: 0,
        };
        let mut w = StreamWriter::default();
        w.section(tag::HEADER, head);
        w.section(tag::TIMES, times);
        w.section(tag::CONNECTIVITY, p.connectivity_bytes.clone());
        w.section(tag::LABELS, self.label_bytes.clone());
        w.section(tag::BASIS, basis_bytes);
        w.section(tag::FEATURES, feature_bytes);
        let mut bytes = w.finish();
        let mut deblock_flags = None;
        let mut own_decoded = None;
        if params.signal_deblocking {
            // Score deblocking on exactly what the decoder will see.
            let (parts, _) = super::decoder::decode_parts(&bytes, &super::Limits::default())?;
            let own;
            let ctx = match sted_context {
                Some(c) => Some(c),
                None => {
                    own = crate::metrics::StedContext::new(anim, &crate::metrics::StedParams::default()).ok();
                    own.as_ref()
                }
            };
            if let Some(ctx) = ctx {
                // DBLK stores the threshold as f32: score with the value the decoder will read.
                let mut dp = crate::deblock::DeblockParams::default();
                dp.threshold = dp.threshold as f32 as f64;
                let flags = super::signal::choose_flags(anim, &parts, &dp, ctx)
                    .map_err(|e| CodecError::invalid_input(format!("deblocking: {e}")))?;
                let section = super::signal::write_section(&super::Signalling { params: dp, flags: flags.clone() });
                sections.deblock = section.len();
                // Sections are appended: rewrite the count byte and add DBLK at the end.
                bytes[6] += 1;
                bytes.extend_from_slice(&tag::DEBLOCK);
                bytes.extend_from_slice(&(section.len() as u32).to_le_bytes());
                bytes.extend_from_slice(&section);
                deblock_flags = Some(flags.clone());
                if want_decoded {
                    let mut parts = parts;
                    parts.decoded.signalling = Some(super::Signalling { params: dp, flags });
                    own_decoded = Some(parts);
                }
            }
        }
        let report = EncodeReport {
            vertices: v,
            frames: f,
            triangles: anim.triangles.len(),
            welded_vertices: p.welding.welded_count(),
            coded_vertices: coded,
            clusters: k,
            kmeans_iterations: self.kmeans_iterations,
            basis_sizes,
            feature_step,
            average_edge_length: p.edge_length,
            sections,
            bytes: bytes.len(),
            deblock_flags,
        };
        let recordings = [basis_recording.map(|r| ("basis", r)), feature_recording.map(|r| ("features", r))];
        Ok((Encoded { bytes, report }, own_decoded, recordings))
    }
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
    if !(-3..=3).contains(&p.feature_quarters) || !(-3..=3).contains(&p.basis_quarters) {
        return bad(format!("quarter bits (feature {}, basis {}) must be in -3..=3", p.feature_quarters, p.basis_quarters));
    }
    // Under the rate–distortion rule the basis bits are an offset from the optimum step.
    if p.rd_basis_steps && (p.basis_step_bits() - p.feature_step_bits()).abs() > 8.0 {
        return bad(format!(
            "with rate–distortion basis steps, basis bits {} must be within 8 of the feature bits {}",
            p.basis_step_bits(),
            p.feature_step_bits()
        ));
    }
    check_weight("edge metric", p.edge_metric_weight, super::params::MAX_EDGE_METRIC).or_else(bad)?;
    if let BasisSize::Lagrangian(rho) = p.basis_size {
        if !(rho.is_finite() && rho >= 0.0) {
            return bad(format!("equal-slope basis sizes: ρ {rho} must be a finite number ≥ 0"));
        }
    }
    check_weight("edge fit", p.edge_fit_weight, super::params::MAX_EDGE_FIT).or_else(bad)?;
    if p.segment_frames == 0 || p.segment_frames > super::MAX_SEGMENT_FRAMES as usize {
        return bad(format!("segment length {} must be in 1..={}", p.segment_frames, super::MAX_SEGMENT_FRAMES));
    }
    Ok(())
}

/// Each coded vertex's index in its cluster's `members` (u32::MAX for vertices in none: copies).
fn member_slots(members: &[Vec<usize>], coded: usize) -> Vec<u32> {
    let mut slot = vec![u32::MAX; coded];
    for m in members {
        for (i, &v) in m.iter().enumerate() {
            slot[v] = i as u32;
        }
    }
    slot
}

/// Each cluster's edges between two of its members (as indices into `members[c]`; copies
/// stand for their roots), each once, sorted.
fn cluster_edges(conn: &connectivity::Connectivity, labels: &[u32], members: &[Vec<usize>]) -> Vec<Vec<(u32, u32)>> {
    let position = member_slots(members, labels.len());
    let mut out = vec![Vec::new(); members.len()];
    for t in &conn.triangles {
        for e in 0..3 {
            let a = features::root(&conn.predictors, t[e] as usize);
            let b = features::root(&conn.predictors, t[(e + 1) % 3] as usize);
            if a != b && labels[a] == labels[b] && position[a] != u32::MAX && position[b] != u32::MAX {
                let (i, j) = (position[a], position[b]);
                out[labels[a] as usize].push((i.min(j), i.max(j)));
            }
        }
    }
    for list in &mut out {
        list.sort_unstable();
        list.dedup();
    }
    out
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
fn average_edge_length(anim: &Animation, welded_triangles: &[[u32; 3]], representative: &[u32]) -> f64 {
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
