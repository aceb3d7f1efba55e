//! Our adaptive binary range coder against zstd and constriction on the same symbols.
//!
//! For each animation (default: horse-gallop, samba, crane, pcow from `../shared/data`, or the
//! files given), at the medium preset, this runs the encoder's stages with recording range
//! encoders (`RangeEncoder::recording`), so that every value a model codes is listed with its
//! context (one per model instance), section by section: connectivity (welding, CLERS
//! symbols and their flags, order map, corner choices), labels (cluster labels and step
//! exponents), basis (mean and basis-vector residuals), features (feature residuals). It
//! checks that the recorded sections have exactly the bytes of `codec::encode`, then codes
//! the same values with
//! 1. our coder: the section's bytes;
//! 2. zstd level 19 of the values as little-endian i32, and as zigzag LEB128 varints;
//! 3. constriction's range coder with one static categorical model per context (two passes:
//!    counts, then code); the payload, and the cost of sending the tables (per context the
//!    number of distinct values, then each value's gap from the previous and its count, in
//!    Elias-gamma codes) apart. constriction has no adaptive model of its own; an adaptive
//!    variant would rebuild a categorical model per symbol, so none is shown.
//!
//! Run: `cargo run --release --example entropy_compare [FILE.glb ...]`

use coddyac::codec::basis::{self, BasisModels, ClusterBasis, QuantisedBasis};
use coddyac::codec::cluster::{kmeans_l1, Trajectories};
use coddyac::codec::connectivity::{self, Predictor};
use coddyac::codec::entropy::{RangeEncoder, Recording};
use coddyac::codec::features::{self, FeatureModels, SegmentGeometry};
use coddyac::codec::layout;
use coddyac::codec::pca::cluster_pca;
use coddyac::codec::{self, Params, Quality};
use coddyac::gltf::ReadOptions;
use coddyac::{pipeline, Animation};
use constriction::stream::model::DefaultNonContiguousCategoricalEncoderModel;
use constriction::stream::queue::DefaultRangeEncoder;
use constriction::stream::Encode;
use rayon::prelude::*;
use std::collections::BTreeMap;
use std::path::PathBuf;

/// Same as the encoder's (`src/codec/encoder.rs`).
const CLUSTERING_FRAMES: usize = 96;
const KMEANS_ITERATIONS: usize = 40;

struct Section {
    name: &'static str,
    bytes: usize,
    recording: Recording,
}

fn finish(name: &'static str, enc: RangeEncoder) -> Section {
    let (bytes, recording) = enc.finish_recorded();
    Section { name, bytes: bytes.len(), recording: recording.expect("a recording encoder") }
}

/// The encoder's stages up to the FEAT section, as `src/codec/encoder.rs` runs them, with
/// recording range encoders.
fn record_sections(anim: &Animation, params: &Params) -> Result<Vec<Section>, String> {
    let f = anim.frame_count;
    let welding = anim.weld();
    let welded_triangles = welding.triangles(&anim.triangles);
    let mut enc = RangeEncoder::recording();
    layout::encode_welding(&mut enc, &welding.welded_of);
    let conn = connectivity::encode(welding.welded_count(), &welded_triangles, true, &mut enc).map_err(|e| e.to_string())?.connectivity;
    if !welding.is_identity() {
        layout::encode_corners(&mut enc, &welding.welded_of, &anim.triangles, &conn.input_triangles()).ok_or("corners")?;
    }
    let connectivity_section = finish("connectivity", enc);
    let coded = conn.coded_vertex_count();
    let source_owned: Vec<usize> = conn.input_vertex.iter().map(|&w| welding.representative[w as usize] as usize).collect();
    let source = &source_owned;
    let geometry_vertices: Vec<usize> = (0..coded).filter(|&k| !matches!(conn.predictors[k], Predictor::CopyOf(_))).collect();

    let diagonal = bounding_diagonal(anim);
    let edge_length = average_edge_length(anim, &welded_triangles, &welding.representative);
    let feature_step = (diagonal / (params.feature_bits as f64).exp2()).max(f32::MIN_POSITIVE as f64) as f32 as f64;

    let stride = f.div_ceil(CLUSTERING_FRAMES).max(1);
    let sampled: Vec<usize> = (0..f).step_by(stride).collect();
    let dim = 3 * sampled.len();
    let rows: Vec<f32> = geometry_vertices.par_iter().flat_map_iter(|&k| sampled.iter().flat_map(move |&fr| anim.position(fr, source[k]))).collect();
    let clustering = kmeans_l1(&Trajectories { data: &rows, dim }, params.clusters.min(geometry_vertices.len()), KMEANS_ITERATIONS);
    let k = clustering.k.max(1);
    let mut labels = vec![0u32; coded];
    for (i, &gk) in geometry_vertices.iter().enumerate() {
        labels[gk] = clustering.labels[i];
    }
    for kk in 0..coded {
        labels[kk] = labels[features::root(&conn.predictors, kk)];
    }
    let exponents: Vec<i32> = cluster_edge_lengths(anim, &conn.triangles, &labels, source, k)
        .iter()
        .map(|&lc| if params.edge_adaptive_steps && lc > 0.0 { (4.0 * (lc / edge_length).log2()).round() as i32 } else { 0 })
        .map(|e| e.clamp(-features::MAX_STEP_EXPONENT, 0))
        .collect();
    let steps: Vec<f64> = exponents.iter().map(|&e| feature_step * (e as f64 / 4.0).exp2()).collect();
    let mut enc = RangeEncoder::recording();
    features::encode_labels(&mut enc, &conn.predictors, &labels, k);
    features::encode_step_exponents(&mut enc, &exponents);
    let label_section = finish("labels", enc);

    let mut members: Vec<Vec<usize>> = vec![Vec::new(); k];
    for &gk in &geometry_vertices {
        members[labels[gk] as usize].push(gk);
    }
    let mut basis_enc = RangeEncoder::recording();
    let mut basis_models = BasisModels::default();
    let mut feature_enc = RangeEncoder::recording();
    let mut feature_models = FeatureModels::default();
    let parallelograms = features::parallelograms(coded, &conn.triangles);
    let seg = params.segment_frames.max(1);
    for range in (0..f.div_ceil(seg)).map(|i| i * seg..((i + 1) * seg).min(f)) {
        let dim = 3 * range.len();
        let quantised: Option<Vec<QuantisedBasis>> = members
            .par_iter()
            .zip(steps.par_iter())
            .map(|(m, &step)| {
                let rows: Vec<f32> = m.iter().flat_map(|&kk| range.clone().flat_map(move |fr| anim.position(fr, source[kk]))).collect();
                let pca = cluster_pca(&rows, dim, edge_length, params.pca_error, params.max_basis);
                basis::quantise(&pca, params.basis_bits, step / (dim as f64).sqrt())
            })
            .collect();
        let quantised = quantised.ok_or("basis quantisation")?;
        for q in &quantised {
            basis::encode(&mut basis_enc, &mut basis_models, q);
        }
        let bases: Vec<ClusterBasis> = quantised.iter().zip(&steps).map(|(q, &step)| q.dequantise(step / (dim as f64).sqrt())).collect();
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
    Ok(vec![connectivity_section, label_section, finish("basis", basis_enc), finish("features", feature_enc)])
}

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
    if l > 0.0 {
        l
    } else {
        1.0
    }
}

fn zigzag(v: i64) -> u64 {
    ((v << 1) ^ (v >> 63)) as u64
}

fn zstd19(bytes: &[u8]) -> usize {
    zstd::bulk::compress(bytes, 19).expect("zstd").len()
}

fn zstd_i32(r: &Recording) -> usize {
    let b: Vec<u8> = r.symbols.iter().flat_map(|&(_, v)| (v as i32).to_le_bytes()).collect();
    zstd19(&b)
}

fn zstd_varint(r: &Recording) -> usize {
    let mut b = Vec::with_capacity(r.symbols.len() * 2);
    for &(_, v) in &r.symbols {
        let mut z = zigzag(v);
        loop {
            let byte = (z & 0x7f) as u8;
            z >>= 7;
            if z == 0 {
                b.push(byte);
                break;
            }
            b.push(byte | 0x80);
        }
    }
    zstd19(&b)
}

fn gamma_bits(n: u64) -> u64 {
    // Elias gamma of n ≥ 1.
    2 * (63 - n.max(1).leading_zeros() as u64) + 1
}

/// constriction's range coder, one static categorical model per context: (payload bytes,
/// table bytes).
fn constriction_static(r: &Recording) -> (usize, usize) {
    let mut counts: Vec<BTreeMap<i64, u64>> = vec![BTreeMap::new(); r.contexts.len()];
    for &(c, v) in &r.symbols {
        *counts[c as usize].entry(v).or_default() += 1;
    }
    let mut table_bits = 0u64;
    let mut models = Vec::with_capacity(counts.len());
    for c in &counts {
        table_bits += gamma_bits(c.len() as u64);
        let mut prev: Option<i64> = None;
        for (&v, &n) in c {
            table_bits += gamma_bits(match prev {
                None => zigzag(v) + 1,
                Some(p) => (v - p) as u64,
            });
            table_bits += gamma_bits(n);
            prev = Some(v);
        }
        // A context with one value costs nothing to code.
        models.push((c.len() > 1).then(|| {
            let symbols: Vec<i64> = c.keys().copied().collect();
            let total: u64 = c.values().sum();
            let probs: Vec<f64> = c.values().map(|&n| n as f64 / total as f64).collect();
            DefaultNonContiguousCategoricalEncoderModel::from_symbols_and_floating_point_probabilities_fast(symbols, &probs, None)
                .expect("a categorical model")
        }));
    }
    let mut enc = DefaultRangeEncoder::new();
    for &(c, v) in &r.symbols {
        if let Some(m) = &models[c as usize] {
            enc.encode_symbol(v, m).expect("constriction encodes a symbol of its model");
        }
    }
    let words = enc.into_compressed().expect("constriction flushes");
    (words.len() * 4, table_bits.div_ceil(8) as usize)
}

fn main() {
    let args: Vec<PathBuf> = std::env::args().skip(1).map(PathBuf::from).collect();
    let data = PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../shared/data"));
    let files = if args.is_empty() {
        ["horse-gallop", "samba", "crane", "pcow"].iter().map(|n| data.join(n).join(format!("{n}.glb"))).collect()
    } else {
        args
    };
    let params = Params::preset(Quality::Medium);
    println!("| file | section | values | contexts | ours (B) | zstd-19 i32 (B) | zstd-19 varint (B) | constriction static (B) | + tables (B) |");
    println!("|---|---|---:|---:|---:|---:|---:|---:|---:|");
    let mut totals = [0usize; 5];
    let mut failed = false;
    for file in &files {
        let name = file.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
        let loaded = match pipeline::load(file, &ReadOptions::default()) {
            Ok(l) => l,
            Err(e) => {
                eprintln!("{}: {e}", file.display());
                failed = true;
                continue;
            }
        };
        let anim = &loaded.items[0].1;
        let real = codec::encode_with_report(anim, &params).expect("encode");
        let sections = record_sections(anim, &params).expect("record");
        let s = &real.report.sections;
        let expected = [s.connectivity, s.labels, s.basis, s.features];
        let mut sum = [0usize; 5];
        for (sec, &want) in sections.iter().zip(&expected) {
            if sec.bytes != want {
                // The stages here must be the encoder's: otherwise the symbols are not its symbols.
                eprintln!("{name}: {}: recorded {} B but the encoder writes {want} B; this example no longer follows src/codec/encoder.rs", sec.name, sec.bytes);
                failed = true;
            }
            let r = &sec.recording;
            let (zi, zv) = (zstd_i32(r), zstd_varint(r));
            let (cp, ct) = constriction_static(r);
            println!("| {name} | {} | {} | {} | {} | {zi} | {zv} | {cp} | {} |", sec.name, r.symbols.len(), r.contexts.len(), sec.bytes, cp + ct);
            for (t, x) in sum.iter_mut().zip([sec.bytes, zi, zv, cp, cp + ct]) {
                *t += x;
            }
        }
        println!("| {name} | **all four** | | | **{}** | **{}** | **{}** | **{}** | **{}** |", sum[0], sum[1], sum[2], sum[3], sum[4]);
        for (t, x) in totals.iter_mut().zip(sum) {
            *t += x;
        }
    }
    println!("| **all files** | | | | **{}** | **{}** | **{}** | **{}** | **{}** |", totals[0], totals[1], totals[2], totals[3], totals[4]);
    if failed {
        std::process::exit(1);
    }
}
