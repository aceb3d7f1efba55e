//! The fuzz targets' checks (fuzz/src/lib.rs) on the committed corpus and on every crash input
//! kept in tests/fuzz_regressions/<target>/, so fixed crashes stay fixed on stable Rust.
//! `cargo test --release --test integration hostile_fuzz::write_corpus -- --ignored` regenerates the seeds.

#[path = "../../fuzz/src/lib.rs"]
mod checks;
use crate::support;

use coddyac::animation::{Animation, Source};
use coddyac::codec::{self, Params};
use coddyac::gltf::{self, Document, ReadOptions};
use coddyac::pipeline::{self, Loaded};
use std::path::{Path, PathBuf};

/// A fuzz target: its name and its check.
type Target = (&'static str, fn(&[u8]));

const TARGETS: [Target; 4] = [
    ("stream_decode", checks::stream_decode),
    ("gltf_read", checks::gltf_read),
    ("decode_path", checks::decode_path),
    ("roundtrip", checks::roundtrip),
];

fn files(dir: &Path) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir).map(|d| d.flatten().map(|e| e.path()).collect()).unwrap_or_default();
    v.sort();
    v
}

fn replay(root: &str, min_files: usize) {
    for (name, check) in TARGETS {
        let dir = support::crate_root().join(root).join(name);
        let inputs = files(&dir);
        assert!(inputs.len() >= min_files, "{}: {} files, expected at least {min_files}", dir.display(), inputs.len());
        for p in inputs {
            let bytes = std::fs::read(&p).unwrap();
            if let Err(e) = std::panic::catch_unwind(|| check(&bytes)) {
                panic!("{name}: {} fails its check: {:?}", p.display(), e.downcast_ref::<String>());
            }
        }
    }
}

#[test]
fn corpus_passes_every_check() {
    replay("fuzz/corpus", 3);
}

#[test]
fn fuzz_crash_inputs_stay_fixed() {
    replay("tests/fuzz_regressions", 0);
}

// ---- seeds --------------------------------------------------------------------------------

/// A small waving grid: `nx × ny` vertices, `frames` frames.
pub fn grid(nx: usize, ny: usize, frames: usize) -> Animation {
    let mut triangles = Vec::new();
    for j in 0..ny - 1 {
        for i in 0..nx - 1 {
            let a = (j * nx + i) as u32;
            let (b, c, d) = (a + 1, a + 1 + nx as u32, a + nx as u32);
            triangles.push([a, b, c]);
            triangles.push([a, c, d]);
        }
    }
    let mut positions = Vec::new();
    for f in 0..frames {
        for j in 0..ny {
            for i in 0..nx {
                let (x, y) = (i as f32 / nx as f32, j as f32 / ny as f32);
                positions.extend_from_slice(&[x, y, 0.1 * (3.0 * x + 0.7 * f as f32).sin() * y]);
            }
        }
    }
    Animation {
        vertex_count: nx * ny,
        frame_count: frames,
        positions,
        triangles,
        times: (0..frames).map(|f| f as f32 / 30.0).collect(),
        source: Source { clip_name: Some("grid".into()), ..Source::default() },
    }
}

/// The first `frames` frames of a generated sample.
fn sample_head(name: &str, frames: usize) -> Animation {
    let mut a = coddyac::samples::generate(name).unwrap();
    a.positions.truncate(a.vertex_count * frames * 3);
    a.times.truncate(frames);
    a.frame_count = frames;
    a
}

/// Per-frame glb of an animation, as the reader sees it.
pub fn per_frame_glb(a: &Animation) -> Vec<u8> {
    gltf::document_from_animation(a, "seed").unwrap().to_glb().unwrap()
}

/// The compressed glb of an animation (through `pipeline::encode`).
pub fn compressed_glb(a: &Animation, params: &Params) -> Vec<u8> {
    let doc = Document::from_slice(&per_frame_glb(a), None, "seed.glb").unwrap();
    let opts = ReadOptions::default();
    let items = gltf::find_animations(&doc, &opts)
        .unwrap()
        .into_iter()
        .map(|r| {
            let a = gltf::read_animation(&doc, &r, &opts).unwrap();
            (r, a)
        })
        .collect();
    let loaded = Loaded { doc, items, input_bytes: 0 };
    pipeline::encode(&loaded, params, "seed.glb").unwrap().0.to_glb().unwrap()
}

#[test]
#[ignore = "writes fuzz/corpus; run by hand"]
fn write_corpus() {
    let root = support::crate_root().join("fuzz/corpus");
    let put = |target: &str, name: &str, bytes: &[u8]| {
        assert!(bytes.len() < 64 * 1024, "{target}/{name}: {} bytes", bytes.len());
        let dir = root.join(target);
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join(name), bytes).unwrap();
    };
    let small = Params { clusters: 3, ..Params::default() };
    let anims = [
        ("grid3x3_f2", grid(3, 3, 2)),
        ("grid4x3_f2", grid(4, 3, 2)),
        ("grid5x4_f5", grid(5, 4, 5)),
        ("grid8x6_f9", grid(8, 6, 9)),
    ];
    for (name, a) in &anims {
        let p = Params { segment_frames: 4, ..small.clone() };
        put("stream_decode", &format!("{name}.cdy"), &codec::encode(a, &p).unwrap());
        put("gltf_read", &format!("{name}.glb"), &per_frame_glb(a));
        put("decode_path", &format!("{name}.cdy.glb"), &compressed_glb(a, &p));
    }
    for s in coddyac::samples::NAMES {
        put("stream_decode", &format!("{s}_f3.cdy"), &codec::encode(&sample_head(s, 3), &small).unwrap());
    }
    // The glTF text form with a data URI, and a minimal static document.
    let doc = gltf::document_from_animation(&anims[1].1, "seed").unwrap();
    put("gltf_read", "grid4x3_f2.gltf", &doc.to_gltf().unwrap());
    put("gltf_read", "static.gltf", br#"{"asset":{"version":"2.0"},"scenes":[{"nodes":[]}]}"#);
    // Morph targets driven by a LINEAR weights clip, by hand.
    put("gltf_read", "morph.gltf", MORPH_GLTF.as_bytes());
    for (i, seed) in [&b"\x05\x02\x04\x01\x03\x02"[..], b"\x0c\x04\x1f\x05\x09\x03abcdefghijklmnopqrstuvwxyz0123456789", b"\x00\x00\x00\x00"]
        .iter()
        .enumerate()
    {
        put("roundtrip", &format!("seed{i}"), seed);
    }
    let mut long = vec![15u8, 5, 31, 3, 4, 2];
    long.extend((0..400u32).map(|i| (i * 37 % 251) as u8));
    put("roundtrip", "seed_long", &long);
}

/// A triangle with one morph target, a two-key LINEAR weights animation; buffer as a data URI:
/// positions (3 × VEC3), target deltas (3 × VEC3), times [0, 1], weights [0, 1].
const MORPH_GLTF: &str = r#"{"asset":{"version":"2.0"},"scene":0,"scenes":[{"nodes":[0]}],"nodes":[{"mesh":0}],
"meshes":[{"primitives":[{"attributes":{"POSITION":0},"targets":[{"POSITION":1}]}],"weights":[0]}],
"animations":[{"channels":[{"sampler":0,"target":{"node":0,"path":"weights"}}],"samplers":[{"input":2,"output":3,"interpolation":"LINEAR"}]}],
"accessors":[{"bufferView":0,"componentType":5126,"count":3,"type":"VEC3","min":[0,0,0],"max":[1,1,0]},
{"bufferView":1,"componentType":5126,"count":3,"type":"VEC3"},
{"bufferView":2,"componentType":5126,"count":2,"type":"SCALAR","min":[0],"max":[1]},
{"bufferView":3,"componentType":5126,"count":2,"type":"SCALAR"}],
"bufferViews":[{"buffer":0,"byteOffset":0,"byteLength":36},{"buffer":0,"byteOffset":36,"byteLength":36},{"buffer":0,"byteOffset":72,"byteLength":8},{"buffer":0,"byteOffset":80,"byteLength":8}],
"buffers":[{"byteLength":88,"uri":"data:application/octet-stream;base64,AAAAAAAAAAAAAAAAAACAPwAAAAAAAAAAAAAAAAAAgD8AAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAIA/AAAAAAAAgD8AAAAAAACAPw=="}]}"#;

