//! Criterion benchmarks of each codec stage on the shared animations (`../shared/data`:
//! samba, crane, horse-gallop, pcow) and on the project's large animation
//! (`samples::large`, `CODDYAC_BENCH_LARGE=VxF`, default 25000x200 so that `cargo bench` stays
//! within a few minutes on 2 cores; `CODDYAC_BENCH_LARGE=100000x200` for the full ~100k × 200).
//!
//! Short settings (10 flat samples, 0.3 s warm-up, 1 s measurement) keep `cargo bench` within a
//! few minutes on 2 cores. `CODDYAC_BENCH_FILES=samba,pcow` narrows the shared files (an empty
//! value skips them); `CODDYAC_BENCH_LARGE=off` skips the large animation. The encoder-side
//! stages (connectivity, clustering, PCA, basis and feature coding, entropy coding) are
//! measured through the public API on the same inputs the encoder gives them; the large
//! animation gets the glTF read and the decoder-side stages only (whole encodes, and the
//! encoder at every size, are timed by `coddyac bench` and `coddyac bench --scaling`).

use coddyac::animation::Animation;
use coddyac::codec::basis::{self, BasisModels};
use coddyac::codec::cluster::{kmeans_l1, Trajectories};
use coddyac::codec::entropy::{IntModel, RangeDecoder, RangeEncoder};
use coddyac::codec::{self, connectivity, pca, DeblockMode, Params};
use coddyac::deblock::DeblockParams;
use coddyac::gltf::{self, extension, Document, ReadOptions};
use criterion::{criterion_group, criterion_main, BatchSize, Criterion, SamplingMode};
use std::hint::black_box;
use std::path::PathBuf;
use std::time::Duration;

struct Subject {
    name: String,
    anim: Animation,
    /// The animation as a per-frame GLB (what `coddyac encode` reads).
    glb: Vec<u8>,
    /// The compressed GLB (what `coddyac decode` reads) and its stream.
    compressed: Vec<u8>,
    stream: Vec<u8>,
    encoder_stages: bool,
}

fn shared_data() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/data")
}

fn subject(name: String, anim: Animation, glb: Vec<u8>, encoder_stages: bool) -> Subject {
    let doc = Document::from_slice(&glb, None, &name).expect("input GLB reads back");
    let loaded = coddyac::pipeline::Loaded {
        items: gltf::find_animations(&doc, &ReadOptions::default())
            .expect("animations")
            .into_iter()
            .map(|r| {
                let a = gltf::read_animation(&doc, &r, &ReadOptions::default()).expect("animation");
                (r, a)
            })
            .collect(),
        doc,
        input_bytes: glb.len() as u64,
    };
    let compressed = coddyac::bench::compress(&loaded, &Params::default(), &name).expect("encodes");
    let cdoc = Document::from_slice(&compressed, None, &name).expect("compressed GLB reads back");
    let stream = extension::streams(&cdoc).expect("streams").remove(0).bytes;
    Subject { name, anim, glb, compressed, stream, encoder_stages }
}

fn subjects() -> Vec<Subject> {
    let mut out = Vec::new();
    let files = std::env::var("CODDYAC_BENCH_FILES").unwrap_or_else(|_| "samba,crane,horse-gallop,pcow".into());
    for name in files.split(',').filter(|s| !s.is_empty()) {
        let path = shared_data().join(name).join(format!("{name}.glb"));
        let Ok(glb) = std::fs::read(&path) else {
            eprintln!("{}: shared data absent, skipped", path.display());
            continue;
        };
        let loaded = coddyac::pipeline::load(&path, &ReadOptions::default()).expect("loads");
        let anim = loaded.items[0].1.clone();
        out.push(subject(name.to_string(), anim, glb, true));
    }
    let large = std::env::var("CODDYAC_BENCH_LARGE").unwrap_or_else(|_| "25000x200".into());
    if large != "off" {
        let (v, f) = coddyac::bench::parse_size(&large).expect("CODDYAC_BENCH_LARGE is VxF");
        let anim = coddyac::samples::large(v, f);
        let name = format!("large-{}x{}", anim.vertex_count, anim.frame_count);
        let glb = gltf::document_from_animation(&anim, &name).expect("document").to_glb().expect("GLB");
        out.push(subject(name, anim, glb, false));
    }
    out
}

/// The rows the encoder clusters: welded geometry trajectories, subsampled to at most 96 frames.
fn clustering_rows(a: &Animation) -> (Vec<f32>, usize) {
    let stride = a.frame_count.div_ceil(96).max(1);
    let frames: Vec<usize> = (0..a.frame_count).step_by(stride).collect();
    let w = a.weld();
    let rows = w.representative.iter().flat_map(|&v| frames.iter().flat_map(move |&f| a.position(f, v as usize))).collect();
    (rows, 3 * frames.len())
}

/// Mean edge length of frame 0 (equation 3's l, as the encoder takes it).
fn average_edge_length(a: &Animation) -> f64 {
    let mut sum = 0.0;
    for t in &a.triangles {
        for e in 0..3 {
            let (p, q) = (a.position(0, t[e] as usize), a.position(0, t[(e + 1) % 3] as usize));
            sum += (0..3).map(|i| (p[i] as f64 - q[i] as f64).powi(2)).sum::<f64>().sqrt();
        }
    }
    sum / (3 * a.triangles.len()).max(1) as f64
}

fn stages(c: &mut Criterion) {
    let subjects = subjects();
    let params = Params::default();
    for s in &subjects {
        let mut g = c.benchmark_group(&s.name);
        // Flat sampling: 10 samples of equal iteration counts. Criterion's default (linear) mode
        // runs 1 + 2 + … + 10 = 55 iterations of a stage slower than the measurement time
        // (k-means and PCA of samba and crane), which made `cargo bench` take 7 minutes.
        g.sample_size(10).sampling_mode(SamplingMode::Flat).warm_up_time(Duration::from_millis(300)).measurement_time(Duration::from_secs(1));
        let a = &s.anim;

        g.bench_function("gltf_read", |b| {
            b.iter(|| {
                let doc = Document::from_slice(&s.glb, None, &s.name).unwrap();
                let r = gltf::find_animations(&doc, &ReadOptions::default()).unwrap();
                black_box(gltf::read_animation(&doc, &r[0], &ReadOptions::default()).unwrap())
            })
        });
        let (rows, dim) = clustering_rows(a);
        if s.encoder_stages {
            g.bench_function("clustering", |b| b.iter(|| black_box(kmeans_l1(&Trajectories { data: &rows, dim }, params.clusters, 40))));
            let w = a.weld();
            let tris = w.triangles(&a.triangles);
            g.bench_function("connectivity_coding", |b| {
                b.iter(|| {
                    let mut enc = RangeEncoder::new();
                    connectivity::encode(w.welded_count(), &tris, true, &mut enc).unwrap();
                    black_box(enc.finish())
                })
            });
            // PCA and basis coding of the clusters k-means gives (one segment: the whole clip up to 256 frames).
            let k = kmeans_l1(&Trajectories { data: &rows, dim }, params.clusters, 40);
            let frames = a.frame_count.min(params.segment_frames);
            let seg_dim = 3 * frames;
            let cluster_rows: Vec<Vec<f32>> = (0..k.k)
                .map(|c| {
                    let rep = &w.representative;
                    k.labels
                        .iter()
                        .enumerate()
                        .filter(|(_, &l)| l as usize == c)
                        .flat_map(|(i, _)| (0..frames).flat_map(move |f| a.position(f, rep[i] as usize)))
                        .collect()
                })
                .collect();
            let edge = average_edge_length(a);
            g.bench_function("pca", |b| {
                b.iter(|| {
                    use rayon::prelude::*;
                    let p: Vec<_> = cluster_rows.par_iter().map(|r| pca::cluster_pca(r, seg_dim, edge, params.pca_error, params.max_basis)).collect();
                    black_box(p)
                })
            });
            let pcas: Vec<_> = cluster_rows.iter().map(|r| pca::cluster_pca(r, seg_dim, edge, params.pca_error, params.max_basis)).collect();
            // (the feature step and vertex count serve the rate–distortion step rule only, off here)
            let quantised: Vec<_> = pcas.iter().zip(&cluster_rows).map(|(p, r)| basis::quantise(p, &params, 1e-4, 1e-4, r.len() / seg_dim).unwrap()).collect();
            g.bench_function("basis_coding", |b| {
                b.iter(|| {
                    let mut enc = RangeEncoder::new();
                    let mut m = BasisModels::default();
                    for q in &quantised {
                        basis::encode(&mut enc, &mut m, q);
                    }
                    black_box(enc.finish())
                })
            });
            // Entropy coding alone: the adaptive integer model on the quantised basis samples.
            let values: Vec<i32> = quantised.iter().flat_map(|q| q.vectors.iter().flatten().copied()).collect();
            let coded = {
                let mut enc = RangeEncoder::new();
                let mut m = IntModel::new();
                values.iter().for_each(|&v| m.encode_signed(&mut enc, v));
                enc.finish()
            };
            g.bench_function("entropy_coding", |b| {
                b.iter(|| {
                    let mut enc = RangeEncoder::new();
                    let mut m = IntModel::new();
                    values.iter().for_each(|&v| m.encode_signed(&mut enc, v));
                    black_box(enc.finish())
                })
            });
            g.bench_function("entropy_decoding", |b| {
                b.iter(|| {
                    let mut dec = RangeDecoder::new(&coded);
                    let mut m = IntModel::new();
                    black_box((0..values.len()).map(|_| m.decode_signed(&mut dec).unwrap_or(0)).fold(0i64, |s, v| s + v as i64))
                })
            });
        }
        // Decoding: the codec alone (entropy decoding, feature prediction, reconstruction).
        g.bench_function("decoding", |b| b.iter(|| black_box(codec::decode(&s.stream).unwrap())));
        let (_, times) = codec::decode_timed(&s.stream).unwrap();
        eprintln!("{}: decode stages {:?}", s.name, times);
        let decoded = codec::decode(&s.stream).unwrap();
        g.bench_function("deblocking_paper", |b| {
            b.iter_batched(|| decoded.clone(), |mut d| d.deblock(DeblockMode::Paper, &DeblockParams::default()).unwrap(), BatchSize::LargeInput)
        });
        g.bench_function("deblocking_signalled", |b| {
            b.iter_batched(|| decoded.clone(), |mut d| d.deblock(DeblockMode::Signalled, &DeblockParams::default()).unwrap(), BatchSize::LargeInput)
        });
        // glTF write: filling the per-frame accessors and serialising the GLB.
        let doc = Document::from_slice(&s.compressed, None, &s.name).unwrap();
        let streams = extension::streams(&doc).unwrap();
        let filled: Vec<_> = streams.into_iter().map(|st| (st, decoded.animation.clone())).collect();
        g.bench_function("gltf_write", |b| {
            b.iter(|| {
                let mut d = doc.clone();
                extension::fill(&mut d, &filled).unwrap();
                black_box(d.to_glb().unwrap())
            })
        });
        // `coddyac decode`'s work in memory (frames made a window at a time), and the same with
        // every frame made at once.
        g.bench_function("decode_command", |b| b.iter(|| black_box(coddyac::bench::decode_windowed(&s.compressed, &s.name).unwrap())));
        g.bench_function("decode_all_frames", |b| b.iter(|| black_box(coddyac::bench::decode_staged(&s.compressed, &s.name).unwrap())));
        g.finish();
    }
}

criterion_group!(benches, stages);
criterion_main!(benches);
