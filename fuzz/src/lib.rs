//! What each fuzz target checks, as plain functions of the input bytes: a violated property
//! panics (libFuzzer records the input as a crash). The crate's integration tests include this
//! file by path (`tests/integration/hostile_fuzz.rs`) and replay the committed corpus and every kept crash
//! input through the same functions, so a fixed crash stays fixed without nightly.
//!
//! Uses only the `coddyac` library.
#![forbid(unsafe_code)]
#![allow(dead_code)] // the tests use a subset

use coddyac::animation::{Animation, Source};
use coddyac::codec::{self, ErrorKind, Params};
use coddyac::deblock::DeblockParams;
use coddyac::gltf::{self, Document, ReadOptions};
use coddyac::pipeline::{self, DeblockMode};

/// Name given to fuzzed documents; every glTF error must carry it.
pub const NAME: &str = "fuzz.glb";

/// Target 1: the stream decoder on arbitrary bytes. It returns an error naming a section and an
/// offset inside the input, or a decoded animation whose parts agree with each other.
pub fn stream_decode(data: &[u8]) {
    match codec::decode(data) {
        Ok(d) => check_decoded(&d),
        Err(e) => {
            assert!(e.offset() <= data.len(), "error offset {} past the {} input bytes: {e}", e.offset(), data.len());
            assert!(!e.section().is_empty(), "error without a section: {e}");
        }
    }
}

fn check_decoded(d: &codec::Decoded) {
    let a = &d.animation;
    let (v, f) = (a.vertex_count, a.frame_count);
    assert!(v > 0 && f > 0, "decoded an empty animation");
    assert_eq!(a.positions.len(), v * f * 3);
    assert_eq!(a.times.len(), f);
    assert_eq!(d.labels.len(), v);
    assert_eq!(d.welded_of.len(), v);
    assert!(a.triangles.iter().flatten().all(|&i| (i as usize) < v), "triangle index out of range");
    let welded = d.welded_of.iter().map(|&w| w as usize + 1).max().unwrap_or(0);
    assert!(d.welded_triangles.iter().flatten().all(|&i| (i as usize) < welded), "welded triangle out of range");
}

/// Target 2: the glTF reader (container, JSON, accessors) and the animation finder and reader.
pub fn gltf_read(data: &[u8]) {
    let doc = match Document::from_slice(data, None, NAME) {
        Ok(doc) => doc,
        Err(e) => return check_gltf_error(&e),
    };
    let opts = ReadOptions::default();
    let refs = match gltf::find_animations(&doc, &opts) {
        Ok(r) => r,
        Err(e) => return check_gltf_error(&e),
    };
    for r in refs.iter().take(4) {
        match gltf::read_animation(&doc, r, &opts) {
            Ok(a) => {
                assert_eq!(a.vertex_count, r.vertex_count, "read {} vertices, found {}", a.vertex_count, r.vertex_count);
                assert_eq!(a.positions.len(), a.vertex_count * a.frame_count * 3);
                assert_eq!(a.times.len(), a.frame_count);
                assert!(a.triangles.iter().flatten().all(|&i| (i as usize) < a.vertex_count), "triangle index out of range");
            }
            Err(e) => check_gltf_error(&e),
        }
    }
}

fn check_gltf_error(e: &gltf::GltfError) {
    assert_eq!(e.file, NAME, "glTF error without the file name: {e}");
    assert!(!e.message.is_empty(), "glTF error without a message");
}

/// Target 3: the whole decode path, glTF bytes → streams → frames → deblocking → standard glTF,
/// then the output must serialise and parse again, and the windowed decode (`coddyac decode`'s)
/// must give the same file or the same error.
pub fn decode_path(data: &[u8]) {
    let doc = match Document::from_slice(data, None, NAME) {
        Ok(doc) => doc,
        Err(e) => return check_gltf_error(&e),
    };
    // The CLI's decode (frames a window at a time) must agree with the whole decode: the same
    // file, or the same error.
    let windowed = pipeline::decode_document(&doc, Some(DeblockMode::Paper), &DeblockParams::default());
    match pipeline::decode(&doc, Some(DeblockMode::Paper), &DeblockParams::default()) {
        Ok((out, decoded)) => {
            for (_, a) in &decoded {
                assert_eq!(a.positions.len(), a.vertex_count * a.frame_count * 3);
            }
            let glb = out.to_glb().expect("a decoded document serialises");
            Document::from_slice(&glb, None, NAME).expect("a decoded document parses again");
            let (w, _) = windowed.expect("the windowed decode fails where the whole decode succeeds");
            assert!(w.to_glb().expect("a decoded document serialises") == glb, "the windowed decode writes another file");
        }
        Err(e) => {
            assert!(!e.to_string().is_empty());
            let w = windowed.expect_err("the windowed decode succeeds where the whole decode fails");
            assert_eq!(w.to_string(), e.to_string());
        }
    }
}

/// Reads bytes one at a time, then zeros: the structured input of [`roundtrip`].
struct Bytes<'a>(&'a [u8], usize);

impl Bytes<'_> {
    fn next(&mut self) -> u8 {
        let b = self.0.get(self.1).copied().unwrap_or(0);
        self.1 += 1;
        b
    }
}

/// The animation and parameters [`roundtrip`] derives from fuzz bytes: 3 to 18 vertices, 1 to
/// 6 frames, 1 to 32 triangles (any indices: degenerate, duplicated, non-manifold, unreferenced
/// vertices all occur), coordinates on a coarse grid with per-frame motion.
pub fn structured_input(data: &[u8]) -> (Animation, Params) {
    let mut b = Bytes(data, 0);
    let v = 3 + b.next() as usize % 16;
    let f = 1 + b.next() as usize % 6;
    let t = 1 + b.next() as usize % 32;
    let clusters = 1 + b.next() as usize % 6;
    let feature_bits = 6 + b.next() % 10;
    let segment_frames = 1 + b.next() as usize % 6;
    let triangles = (0..t).map(|_| [0; 3].map(|_: u32| u32::from(b.next()) % v as u32)).collect();
    let base: Vec<[f32; 3]> = (0..v).map(|_| [0; 3].map(|_: u8| b.next() as i8 as f32 / 8.0)).collect();
    let motion: Vec<[f32; 3]> = (0..v).map(|_| [0; 3].map(|_: u8| b.next() as i8 as f32 / 64.0)).collect();
    // Read last, so the committed corpus keeps its meaning: the basis in the edge metric and
    // the feature vectors' fit to the edges too.
    let last = b.next();
    let edge_metric_weight = if last % 2 == 1 { codec::DEFAULT_EDGE_METRIC } else { 0.0 };
    let edge_fit_weight = if (last >> 1) % 2 == 1 { codec::DEFAULT_EDGE_FIT } else { 0.0 };
    let mut positions = Vec::with_capacity(v * f * 3);
    for fr in 0..f {
        for i in 0..v {
            for c in 0..3 {
                positions.push(base[i][c] + fr as f32 * motion[i][c]);
            }
        }
    }
    let anim = Animation {
        vertex_count: v,
        frame_count: f,
        positions,
        triangles,
        times: (0..f).map(|i| i as f32 / 30.0).collect(),
        source: Source::default(),
    };
    // A full basis: the error left is quantisation, which the bound below covers.
    let params = Params { pca_error: 0.0, clusters, feature_bits, basis_bits: 12, segment_frames, max_basis: 3 * f, edge_metric_weight, edge_fit_weight, ..Params::default() };
    (anim, params)
}

/// Canonical form of a triangle: rotated so that its smallest index comes first (orientation kept).
pub fn rotate_min(t: [u32; 3]) -> [u32; 3] {
    let r = (0..3).min_by_key(|&r| (t[r], t[(r + 1) % 3], t[(r + 2) % 3])).unwrap_or(0);
    [t[r], t[(r + 1) % 3], t[(r + 2) % 3]]
}

/// The triangles as a sorted multiset of canonical triangles.
pub fn triangle_set(ts: &[[u32; 3]]) -> Vec<[u32; 3]> {
    let mut s: Vec<[u32; 3]> = ts.iter().map(|&t| rotate_min(t)).collect();
    s.sort_unstable();
    s
}

/// Largest distance between a decoded and an original vertex, over all frames.
pub fn max_error(a: &Animation, b: &Animation) -> f64 {
    a.positions
        .chunks_exact(3)
        .zip(b.positions.chunks_exact(3))
        .map(|(p, q)| (0..3).map(|c| (p[c] as f64 - q[c] as f64).powi(2)).sum::<f64>().sqrt())
        .fold(0.0, f64::max)
}

/// Diagonal of the bounding box over all frames.
pub fn diagonal(a: &Animation) -> f64 {
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for p in a.positions.chunks_exact(3) {
        for c in 0..3 {
            lo[c] = lo[c].min(p[c] as f64);
            hi[c] = hi[c].max(p[c] as f64);
        }
    }
    (0..3).map(|c| (hi[c] - lo[c]).max(0.0).powi(2)).sum::<f64>().sqrt()
}

/// Relative error bound of [`roundtrip`]: with a full basis only the quantisation of features
/// (step diagonal / 2^bits, at least 6 bits) and of basis vectors (step 2^-12) remains; 5% of
/// the diagonal is far above both and far below any decoding mistake.
pub const ROUNDTRIP_BOUND: f64 = 0.05;

/// Target 4: encode a small structured animation, decode it: same triangles (as a set of
/// oriented triangles over the input's vertices), same counts and times, error under the bound.
/// Encoding may refuse an input only with an `InvalidInput` error.
pub fn roundtrip(data: &[u8]) {
    let (anim, params) = structured_input(data);
    let bytes = match codec::encode(&anim, &params) {
        Ok(b) => b,
        Err(e) => {
            assert!(matches!(e.kind(), ErrorKind::InvalidInput(_)), "encoding failed with a non-input error: {e}");
            return;
        }
    };
    let d = codec::decode(&bytes).unwrap_or_else(|e| panic!("our own stream does not decode: {e}"));
    check_decoded(&d);
    let out = &d.animation;
    assert_eq!((out.vertex_count, out.frame_count), (anim.vertex_count, anim.frame_count));
    assert_eq!(out.times, anim.times);
    assert_eq!(triangle_set(&out.triangles), triangle_set(&anim.triangles), "connectivity changed");
    let diag = diagonal(&anim);
    let err = max_error(&anim, out);
    assert!(err <= ROUNDTRIP_BOUND * diag + 1e-6, "max error {err} over the bound {} (diagonal {diag})", ROUNDTRIP_BOUND * diag);
    // The stream the encoder wrote must also survive every truncation.
    for cut in [bytes.len() / 2, bytes.len() - 1] {
        assert!(codec::decode(&bytes[..cut]).is_err(), "a prefix of {cut} of {} bytes decoded", bytes.len());
    }
}
