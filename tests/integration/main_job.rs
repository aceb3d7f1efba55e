//! Issue 4 end to end: encode → save → reload → decode (deblocking off and paper) → save →
//! reload, on every shared-data file; the figures the encoder reports are recomputed from the
//! saved decoded files; external tools judge the compressed and the decoded files; a synthetic
//! document keeps everything we do not replace; bad streams give errors, not panics; the
//! output bytes do not depend on the thread count.

use crate::support;

use coddyac::codec::{Params, Quality};
use coddyac::deblock::DeblockParams;
use coddyac::gltf::extension::EXTENSION;
use coddyac::gltf::{find_animations, read_animation, AnimationRef, Document, Layout, ReadOptions};
use coddyac::metrics::{self, StedParams};
use coddyac::pipeline::{self, DeblockMode, ItemReport, Loaded};
use coddyac::Animation;
use serde_json::{json, Value};
use std::path::{Path, PathBuf};

fn same_bits(a: &[f32], b: &[f32]) -> bool {
    a.len() == b.len() && a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits())
}

/// KG from its definition (shared/docs/metrics.md), a plain loop in f64:
/// 100 · ‖A − Ã‖_F / ‖A − E(A)‖_F with E(A) the per-frame centroid of the original.
// Index loops on purpose: they read as the formula does.
#[allow(clippy::needless_range_loop)]
fn naive_kg(a: &Animation, b: &Animation) -> f64 {
    assert_eq!((a.vertex_count, a.frame_count), (b.vertex_count, b.frame_count));
    let (v, f) = (a.vertex_count, a.frame_count);
    let (mut num, mut den) = (0.0f64, 0.0f64);
    for fr in 0..f {
        let mut c = [0.0f64; 3];
        for i in 0..v {
            for k in 0..3 {
                c[k] += a.positions[(fr * v + i) * 3 + k] as f64;
            }
        }
        for k in 0..3 {
            c[k] /= v as f64;
        }
        for i in 0..v {
            for k in 0..3 {
                let x = a.positions[(fr * v + i) * 3 + k] as f64;
                let y = b.positions[(fr * v + i) * 3 + k] as f64;
                num += (x - y) * (x - y);
                den += (x - c[k]) * (x - c[k]);
            }
        }
    }
    100.0 * num.sqrt() / den.sqrt()
}

fn close(x: f64, y: f64, rel: f64) -> bool {
    (x - y).abs() <= rel * x.abs().max(y.abs()).max(1e-300)
}

fn read_all(path: &Path) -> Vec<(AnimationRef, Animation)> {
    let doc = Document::load(path).unwrap_or_else(|e| panic!("reload {}: {e}", path.display()));
    let opts = ReadOptions::default();
    find_animations(&doc, &opts)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .into_iter()
        .map(|r| {
            let a = read_animation(&doc, &r, &opts).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
            (r, a)
        })
        .collect()
}

/// The decoded file's item for an input item: same mesh, primitive and clip name.
fn matching<'a>(items: &'a [(AnimationRef, Animation)], r: &AnimationRef, what: &str) -> &'a (AnimationRef, Animation) {
    items
        .iter()
        .find(|(b, _)| b.mesh == r.mesh && b.primitive == r.primitive && b.clip_name == r.clip_name)
        .unwrap_or_else(|| panic!("{what}: no animation for mesh {} primitive {} clip {:?}", r.mesh, r.primitive, r.clip_name))
}

/// The compressed file: validator 0 errors (our extension is reported as unsupported, an info
/// at most), tinygltf loads it.
fn check_compressed(path: &Path, what: &str) {
    let r = support::validator(path);
    assert!(r.fatal.is_none(), "{what}: validator: {:?}", r.fatal);
    assert_eq!(r.errors, 0, "{what}: compressed file has validator errors:\n{}", r.error_summary());
    for i in r.issues.iter().filter(|i| i.code == "UNSUPPORTED_EXTENSION") {
        assert!(i.severity >= 2, "{what}: UNSUPPORTED_EXTENSION with severity {}", i.severity);
    }
    if let Err(e) = support::try_tinygltf_frames(path) {
        panic!("{what}: tinygltf refuses the compressed file: {e}");
    }
}

/// The decoded file: validator 0 errors, tinygltf's frames equal ours bitwise.
fn check_decoded(path: &Path, ours: &[(AnimationRef, Animation)], what: &str) {
    let r = support::validator(path);
    assert!(r.fatal.is_none(), "{what}: validator: {:?}", r.fatal);
    assert_eq!(r.errors, 0, "{what}: decoded file has validator errors:\n{}", r.error_summary());
    let tiny = support::tinygltf_frames(path);
    for (br, b) in ours {
        assert_eq!(br.layout, Layout::PerFrameMorph, "{what}: decoded layout");
        let recs: Vec<_> = tiny.iter().filter(|t| t.mesh == br.mesh && t.primitive == br.primitive && t.animation == br.clip).collect();
        assert!(!recs.is_empty(), "{what}: tinygltf has no record for {br:?}");
        for t in recs {
            assert!(same_bits(&t.times, &b.times), "{what}: tinygltf key times for {br:?}");
            assert!(same_bits(&t.positions, &b.positions), "{what}: tinygltf frames differ from ours for {br:?}");
        }
    }
}

struct Run {
    stream_bytes: usize,
    worst_plain_kg: f64,
    worst_deblocked_kg: f64,
}

fn run_quality(rel: &str, loaded: &Loaded, q: Quality, dir: &Path) -> Run {
    let what = format!("{rel} {q:?}");
    let t0 = std::time::Instant::now();
    let params = Params::preset(q);
    let (compressed, reports) = pipeline::encode(loaded, &params, rel).unwrap_or_else(|e| panic!("{what}: encode: {e}"));
    let t_enc = t0.elapsed().as_secs_f64();
    assert_eq!(reports.len(), loaded.items.len(), "{what}: one report per item");
    let cpath = dir.join(format!("compressed-{q:?}.glb"));
    compressed.save(&cpath).unwrap();
    check_compressed(&cpath, &what);
    let cdoc = Document::load(&cpath).unwrap();
    for mode in [DeblockMode::Off, DeblockMode::Paper, DeblockMode::Signalled, DeblockMode::Smoothed] {
        let what = format!("{what} deblock {mode:?}");
        let (decoded, streams) = pipeline::decode(&cdoc, Some(mode), &DeblockParams::default()).unwrap_or_else(|e| panic!("{what}: decode: {e}"));
        assert_eq!(streams.len(), loaded.items.len(), "{what}: one stream per item");
        // The CLI's decode (frames made a window at a time, never all held) writes the same file.
        let (windowed, _) = pipeline::decode_document(&cdoc, Some(mode), &DeblockParams::default()).unwrap_or_else(|e| panic!("{what}: windowed decode: {e}"));
        assert!(windowed.to_glb().unwrap() == decoded.to_glb().unwrap(), "{what}: the windowed decode gives another file");
        // And the CLI's decode to a file, whose deltas go to a file beside it as they are made.
        let fpath = dir.join(format!("to-file-{q:?}-{mode:?}.glb"));
        pipeline::decode_to_file(cdoc.clone(), Some(mode), &DeblockParams::default(), &fpath).unwrap_or_else(|e| panic!("{what}: decode to a file: {e}"));
        assert!(std::fs::read(&fpath).unwrap() == decoded.to_glb().unwrap(), "{what}: the decode to a file gives another file");
        std::fs::remove_file(&fpath).unwrap();
        let dpath = dir.join(format!("decoded-{q:?}-{mode:?}.glb"));
        decoded.save(&dpath).unwrap();
        let back = read_all(&dpath);
        assert_eq!(back.len(), loaded.items.len(), "{what}: animations in the decoded file");
        check_decoded(&dpath, &back, &what);
        for ((r, a), rep) in loaded.items.iter().zip(&reports) {
            assert_eq!((rep.mesh, rep.primitive, &rep.clip), (r.mesh, r.primitive, &r.clip_name), "{what}: report order");
            let (_, b) = matching(&back, r, &what);
            let stated = match mode {
                DeblockMode::Off => &rep.plain,
                DeblockMode::Paper => &rep.deblocked,
                DeblockMode::Signalled => rep.signalled.as_ref().expect("the encoder signals deblocking by default"),
                DeblockMode::Smoothed => &rep.smoothed,
            };
            let kg = naive_kg(a, b);
            assert!(close(kg, stated.kg, 1e-9), "{what}: {r:?}: KG of the saved decoded frames {kg} != reported {}", stated.kg);
            let s = metrics::sted(a, b, &StedParams::default()).unwrap_or_else(|e| panic!("{what}: sted: {e}"));
            assert!(close(s.sted, stated.sted, 1e-9), "{what}: {r:?}: STED {} != reported {}", s.sted, stated.sted);
        }
    }
    let run = Run {
        stream_bytes: reports.iter().map(|r| r.stream_bytes).sum(),
        worst_plain_kg: reports.iter().map(|r| r.plain.kg).fold(0.0, f64::max),
        worst_deblocked_kg: reports.iter().map(|r| r.deblocked.kg).fold(0.0, f64::max),
    };
    let vf: usize = reports.iter().map(|r| r.vertices * r.frames).sum();
    println!(
        "{what}: {} items, stream {} B = {:.4} bpfv, worst KG {:.4} (deblocked {:.4}), mean STED {:.5} (deblocked {:.5}); encode {t_enc:.2} s, all {:.2} s",
        reports.len(),
        run.stream_bytes,
        run.stream_bytes as f64 * 8.0 / vf as f64,
        run.worst_plain_kg,
        run.worst_deblocked_kg,
        mean(&reports, |r| r.plain.sted),
        mean(&reports, |r| r.deblocked.sted),
        t0.elapsed().as_secs_f64()
    );
    run
}

fn mean(r: &[ItemReport], f: impl Fn(&ItemReport) -> f64) -> f64 {
    r.iter().map(f).sum::<f64>() / r.len().max(1) as f64
}

fn roundtrip(rel: &str, qualities: &[Quality]) {
    let Some(input) = support::shared_file(rel) else { return };
    let loaded = pipeline::load(&input, &ReadOptions::default()).unwrap_or_else(|e| panic!("{rel}: load: {e}"));
    let dir = support::tempdir();
    let runs: Vec<(Quality, Run)> = qualities.iter().map(|&q| (q, run_quality(rel, &loaded, q, dir.path()))).collect();
    for (q, r) in &runs {
        let bound = match q {
            Quality::Low => 10.0,
            Quality::High => 2.0,
            Quality::Medium => 5.0,
        };
        assert!(r.worst_plain_kg < bound, "{rel} {q:?}: KG {} not below {bound}", r.worst_plain_kg);
        assert!(r.worst_plain_kg > 0.0, "{rel} {q:?}: KG exactly 0: is anything compressed?");
    }
    if let (Some((_, low)), Some((_, high))) = (runs.iter().find(|r| r.0 == Quality::Low), runs.iter().find(|r| r.0 == Quality::High)) {
        assert!(high.stream_bytes > low.stream_bytes, "{rel}: High stream {} B not bigger than Low {} B", high.stream_bytes, low.stream_bytes);
    }
}

const BOTH: &[Quality] = &[Quality::Low, Quality::High];

#[test]
fn horse_gallop() {
    roundtrip("horse-gallop/horse-gallop.glb", BOTH);
}
#[test]
fn samba_low() {
    // Big file: one quality level keeps the suite's runtime modest.
    roundtrip("samba/samba.glb", &[Quality::Low]);
}
#[test]
fn crane_high() {
    roundtrip("crane/crane.glb", &[Quality::High]);
}
#[test]
fn pcow() {
    roundtrip("pcow/pcow.glb", BOTH);
}
#[test]
fn morph_stress_test() {
    roundtrip("MorphStressTest/MorphStressTest.gltf", BOTH);
}
#[test]
fn robot_expressive() {
    roundtrip("RobotExpressive/RobotExpressive.glb", BOTH);
}
#[test]
fn cesium_man() {
    roundtrip("CesiumMan/CesiumMan.glb", BOTH);
}
#[test]
fn fox() {
    roundtrip("Fox/Fox.glb", BOTH);
}

// ---------------------------------------------------------------------------------------------
// A synthetic document with everything that must survive
// ---------------------------------------------------------------------------------------------

const FRAMES: usize = 8;

/// A grid of `nx × ny` vertices moving with a wave; frame-major positions.
fn grid(nx: usize, ny: usize, phase: f32, offset: f32) -> (Vec<f32>, Vec<u16>) {
    let mut pos = Vec::new();
    for f in 0..FRAMES {
        let t = f as f32 / FRAMES as f32;
        for j in 0..ny {
            for i in 0..nx {
                let (x, y) = (i as f32 / (nx - 1) as f32, j as f32 / (ny - 1) as f32);
                let z = 0.2 * (6.0 * x + 4.0 * t + phase).sin() * (1.0 + y);
                pos.extend_from_slice(&[x + offset, y, z]);
            }
        }
    }
    let mut idx = Vec::new();
    for j in 0..ny - 1 {
        for i in 0..nx - 1 {
            let a = (j * nx + i) as u16;
            let (b, c, d) = (a + 1, a + nx as u16, a + nx as u16 + 1);
            idx.extend_from_slice(&[a, b, d, a, d, c]);
        }
    }
    (pos, idx)
}

/// The shared builder, with this file's two shapes of data: indices, and a primitive
/// animated by per-frame targets. Vertex data (VEC2/VEC3) is an ARRAY_BUFFER; animation
/// data has no target.
struct Builder(support::GlbBuilder);

impl Builder {
    fn view(&mut self, bytes: &[u8], target: Option<u32>) -> usize {
        self.0.view(bytes, target, None)
    }
    fn floats(&mut self, values: &[f32], ty: &str, comps: usize, min_max: bool) -> usize {
        self.0.floats(values, ty, comps, if comps > 1 { Some(34962) } else { None }, min_max)
    }
    fn indices(&mut self, idx: &[u16]) -> usize {
        let bytes: Vec<u8> = idx.iter().flat_map(|x| x.to_le_bytes()).collect();
        let view = self.view(&bytes, Some(34963));
        self.0.accessor(json!({"bufferView": view, "componentType": 5123, "count": idx.len(), "type": "SCALAR"}))
    }
    /// A primitive animated by per-frame targets: base = frame 0, target k = frame k+1 − base.
    fn animated(&mut self, pos: &[f32], v: usize) -> (usize, Vec<usize>) {
        let base = &pos[..v * 3];
        let p = self.floats(base, "VEC3", 3, true);
        let targets = (1..FRAMES)
            .map(|f| {
                let d: Vec<f32> = pos[f * v * 3..(f + 1) * v * 3].iter().zip(base).map(|(x, b)| x - b).collect();
                self.floats(&d, "VEC3", 3, true)
            })
            .collect();
        (p, targets)
    }
}

/// One mesh with two animated primitives of different sizes (the first textured), one static
/// mesh, a camera, extras and an unknown optional extension.
fn synthetic_document() -> Document {
    let mut b = Builder(support::GlbBuilder::default());
    let (pos0, idx0) = grid(7, 6, 0.0, 0.0);
    let (pos1, idx1) = grid(4, 5, 1.3, 1.5);
    let (pos2, idx2) = grid(3, 3, 0.0, -2.0);
    let (v0, v1, v2) = (42, 20, 9);
    let (p0, t0) = b.animated(&pos0, v0);
    let uv: Vec<f32> = pos0[..v0 * 3].chunks(3).flat_map(|p| [p[0], p[1]]).collect();
    let uv0 = b.floats(&uv, "VEC2", 2, false);
    let i0 = b.indices(&idx0);
    let (p1, t1) = b.animated(&pos1, v1);
    let i1 = b.indices(&idx1);
    let p2 = b.floats(&pos2[..v2 * 3], "VEC3", 3, true);
    let i2 = b.indices(&idx2);
    // A sparse accessor (no bufferView of its own): two of the static mesh's 9 UVs set.
    let sparse_idx = b.view(&[2u32, 7].iter().flat_map(|i| i.to_le_bytes()).collect::<Vec<u8>>(), None);
    let sparse_val = b.view(&[0.25f32, 0.5, 0.75, 1.0].iter().flat_map(|x| x.to_le_bytes()).collect::<Vec<u8>>(), None);
    let uv2 = b.0.accessor(json!({"componentType": 5126, "count": v2, "type": "VEC2",
        "sparse": {"count": 2, "indices": {"bufferView": sparse_idx, "componentType": 5125}, "values": {"bufferView": sparse_val}}}));
    let times: Vec<f32> = (0..FRAMES).map(|f| f as f32 / 30.0).collect();
    let time_acc = b.floats(&times, "SCALAR", 1, true);
    let mut weights = vec![0f32; FRAMES * (FRAMES - 1)];
    for f in 1..FRAMES {
        weights[f * (FRAMES - 1) + f - 1] = 1.0;
    }
    let w_acc = b.floats(&weights, "SCALAR", 1, false);
    let png = support::png_2x2();
    let img_view = b.view(&png, None);
    let targets = |t: &[usize]| t.iter().map(|&a| json!({"POSITION": a})).collect::<Vec<_>>();
    let json = json!({
        "asset": {"version": "2.0", "generator": "coddyac main_job test", "extras": {"note": "asset extras"}},
        "extensionsUsed": ["EXT_test_unknown", "KHR_lights_punctual"],
        "extensions": {"KHR_lights_punctual": {"lights": [{"type": "point", "color": [1.0, 0.9, 0.8], "intensity": 3.0, "name": "lamp"}]}},
        "extras": {"root": [1, 2, 3]},
        "scene": 0,
        "scenes": [{"name": "scene", "nodes": [0, 1, 2, 3], "extras": {"s": true}}, {"name": "second", "nodes": [1]}],
        "nodes": [
            {"name": "animated", "mesh": 0, "translation": [0.0, 1.0, 0.0], "extras": {"tag": "a"},
             "extensions": {"EXT_test_unknown": {"payload": {"k": [1, 2]}}}},
            {"name": "static", "mesh": 1, "scale": [2.0, 2.0, 2.0]},
            {"name": "camera", "camera": 0, "translation": [0.0, 0.0, 5.0]},
            {"name": "light", "translation": [1.0, 3.0, 1.0], "extensions": {"KHR_lights_punctual": {"light": 0}}}
        ],
        "cameras": [{"type": "perspective", "perspective": {"yfov": 0.8, "znear": 0.1, "zfar": 100.0}, "name": "cam"}],
        "meshes": [
            {"name": "two-part", "extras": {"m": 1}, "weights": vec![0.0; FRAMES - 1], "primitives": [
                {"attributes": {"POSITION": p0, "TEXCOORD_0": uv0}, "indices": i0, "material": 0, "mode": 4, "targets": targets(&t0),
                 "extras": {"prim": 0}},
                {"attributes": {"POSITION": p1}, "indices": i1, "material": 1, "mode": 4, "targets": targets(&t1)}
            ]},
            {"name": "still", "primitives": [{"attributes": {"POSITION": p2, "TEXCOORD_0": uv2}, "indices": i2, "material": 1}]}
        ],
        "materials": [
            {"name": "textured", "pbrMetallicRoughness": {"baseColorTexture": {"index": 0}, "metallicFactor": 0.0}, "doubleSided": true},
            {"name": "plain", "pbrMetallicRoughness": {"baseColorFactor": [0.8, 0.2, 0.1, 1.0]}, "extras": {"mat": "x"}}
        ],
        "textures": [{"sampler": 0, "source": 0}],
        "samplers": [{"magFilter": 9729, "minFilter": 9987, "wrapS": 10497, "wrapT": 33648}],
        "images": [{"name": "tex", "mimeType": "image/png", "bufferView": img_view}],
        "animations": [{"name": "wave", "channels": [{"sampler": 0, "target": {"node": 0, "path": "weights"}}],
                        "samplers": [{"input": time_acc, "output": w_acc, "interpolation": "STEP"}]}],
        "accessors": b.0.accessors,
        "bufferViews": b.0.views,
        "buffers": [{"byteLength": b.0.bin.len()}],
    });
    Document::new(json, vec![b.0.bin], "synthetic.glb", true)
}

fn small_params() -> Params {
    // A few clusters: the primitives have 20 and 42 vertices.
    Params { clusters: 3, ..Params::preset(Quality::High) }
}

/// The synthetic document, saved, loaded and encoded; (input path, input doc, compressed doc).
fn synthetic_compressed(dir: &Path) -> (PathBuf, Document, Document) {
    let input = dir.join("synthetic.glb");
    synthetic_document().save(&input).unwrap();
    let in_doc = Document::load(&input).unwrap();
    let loaded = pipeline::load(&input, &ReadOptions::default()).unwrap();
    assert_eq!(loaded.items.len(), 2, "two animated primitives");
    let (compressed, reports) = pipeline::encode(&loaded, &small_params(), "synthetic.glb").unwrap();
    for r in &reports {
        println!("synthetic primitive {}: {} B, KG {:.4} (deblocked {:.4}), STED {:.5} (deblocked {:.5})", r.primitive, r.stream_bytes, r.plain.kg, r.deblocked.kg, r.plain.sted, r.deblocked.sted);
    }
    let cpath = dir.join("compressed.glb");
    compressed.save(&cpath).unwrap();
    (input, in_doc, Document::load(&cpath).unwrap())
}

fn accessor_values(doc: &Document, i: usize) -> Vec<f32> {
    coddyac::gltf::read_accessor_f32(doc, i).unwrap().values
}

fn image_bytes(doc: &Document) -> Vec<u8> {
    let view = doc.json["images"][0]["bufferView"].as_u64().unwrap() as usize;
    doc.buffer_view_bytes(view).unwrap().to_vec()
}

#[test]
fn synthetic_document_keeps_everything() {
    let dir = support::tempdir();
    let (input, src, compressed) = synthetic_compressed(dir.path());
    let r = support::validator(&input);
    assert_eq!(r.errors, 0, "the test's own input is invalid:\n{}", r.error_summary());
    check_compressed(&dir.path().join("compressed.glb"), "synthetic");
    // Both primitives carry a stream; the static mesh does not.
    for p in 0..2 {
        assert!(compressed.json["meshes"][0]["primitives"][p]["extensions"][EXTENSION]["streams"].is_array(), "primitive {p} has no stream");
    }
    assert!(compressed.json["meshes"][1]["primitives"][0].get("extensions").is_none());
    assert!(compressed.json["extensionsRequired"].as_array().unwrap().iter().any(|e| e == EXTENSION));

    for (stage, doc) in [("compressed", compressed.clone()), ("decoded", {
        let (d, _) = pipeline::decode(&compressed, Some(DeblockMode::Paper), &DeblockParams::default()).unwrap();
        for mode in [None, Some(DeblockMode::Off), Some(DeblockMode::Paper), Some(DeblockMode::Smoothed)] {
            let (whole, _) = pipeline::decode(&compressed, mode, &DeblockParams::default()).unwrap();
            let (windowed, _) = pipeline::decode_document(&compressed, mode, &DeblockParams::default()).unwrap();
            assert!(windowed.to_glb().unwrap() == whole.to_glb().unwrap(), "{mode:?}: the windowed decode gives another file");
            // The CLI's decode to a file (GLB: the deltas through a file beside it; glTF: in memory).
            for (ext, bytes) in [("glb", whole.to_glb().unwrap()), ("gltf", whole.to_gltf().unwrap())] {
                let p = dir.path().join(format!("to-file.{ext}"));
                pipeline::decode_to_file(compressed.clone(), mode, &DeblockParams::default(), &p).unwrap();
                assert!(std::fs::read(&p).unwrap() == bytes, "{mode:?}: the decode to a .{ext} file gives another file");
                std::fs::remove_file(&p).unwrap();
            }
        }
        // A decode that cannot write leaves nothing behind; the input is never overwritten.
        let nowhere = dir.path().join("missing").join("x.glb");
        let e = pipeline::decode_to_file(compressed.clone(), None, &DeblockParams::default(), &nowhere).unwrap_err().to_string();
        assert!(e.contains("cannot write"), "{e}");
        let cpath = dir.path().join("compressed.glb");
        let e = pipeline::decode_to_file(compressed.clone(), None, &DeblockParams::default(), &cpath).unwrap_err().to_string();
        assert!(e.contains("refusing to overwrite"), "{e}");
        let left: Vec<_> = std::fs::read_dir(dir.path()).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).filter(|n| n.ends_with(".tmp")).collect();
        assert!(left.is_empty(), "temporary files left behind: {left:?}");
        let p = dir.path().join("decoded.glb");
        d.save(&p).unwrap();
        let r = support::validator(&p);
        assert_eq!(r.errors, 0, "decoded synthetic:\n{}", r.error_summary());
        Document::load(&p).unwrap()
    })] {
        let (a, b) = (&src.json, &doc.json);
        // Untouched top-level parts: equal as JSON.
        for key in ["asset", "extensions", "extras", "scene", "scenes", "nodes", "cameras", "materials", "textures", "samplers"] {
            assert_eq!(a[key], b[key], "{stage}: `{key}` changed");
        }
        // Intended differences, listed:
        // - accessors, bufferViews, buffers: replaced and renumbered (checked by value below);
        // - meshes[0]: POSITION, targets and indices are replaced (accessor numbers change), and
        //   `weights` is rewritten (all zero, one per per-frame target);
        // - animations: the weights sampler is the writer's (LINEAR, one key per frame, new
        //   accessors); names and channel targets stay;
        // - images[].bufferView: renumbered, same bytes;
        // - extensionsUsed gains our extension, and extensionsRequired holds it, in the
        //   compressed file only.
        let used: Vec<&Value> = b["extensionsUsed"].as_array().unwrap().iter().filter(|e| *e != EXTENSION).collect();
        assert_eq!(used, vec![&json!("EXT_test_unknown"), &json!("KHR_lights_punctual")], "{stage}: extensionsUsed");
        if stage == "decoded" {
            assert!(b.get("extensionsRequired").is_none(), "decoded: extensionsRequired left: {}", b["extensionsRequired"]);
            assert!(!b["extensionsUsed"].as_array().unwrap().iter().any(|e| e == EXTENSION), "decoded: our extension still used");
            let text = serde_json::to_string(b).unwrap();
            assert!(!text.contains(EXTENSION), "decoded: the extension is still referenced");
        }
        let mut img = b["images"][0].clone();
        img["bufferView"] = a["images"][0]["bufferView"].clone();
        assert_eq!(a["images"][0], img, "{stage}: image changed apart from its bufferView");
        assert_eq!(image_bytes(&doc), support::png_2x2(), "{stage}: image bytes");
        let (ma, mb) = (&a["meshes"][0], &b["meshes"][0]);
        assert_eq!((&ma["name"], &ma["extras"]), (&mb["name"], &mb["extras"]), "{stage}: mesh name/extras");
        for p in 0..2 {
            let (pa, pb) = (&ma["primitives"][p], &mb["primitives"][p]);
            for k in ["material", "mode", "extras"] {
                assert_eq!(pa[k], pb[k], "{stage}: primitives[{p}].{k}");
            }
            let keys = |x: &Value| x["attributes"].as_object().unwrap().keys().cloned().collect::<Vec<_>>();
            assert_eq!(keys(pa), keys(pb), "{stage}: primitives[{p}] attributes");
        }
        let uv = |d: &Document, j: &Value| accessor_values(d, j["meshes"][0]["primitives"][0]["attributes"]["TEXCOORD_0"].as_u64().unwrap() as usize);
        assert!(same_bits(&uv(&src, a), &uv(&doc, b)), "{stage}: TEXCOORD_0 values");
        assert_eq!(a["meshes"][1]["name"], b["meshes"][1]["name"]);
        let still = |d: &Document, j: &Value| accessor_values(d, j["meshes"][1]["primitives"][0]["attributes"]["POSITION"].as_u64().unwrap() as usize);
        assert!(same_bits(&still(&src, a), &still(&doc, b)), "{stage}: static mesh positions");
        // The sparse accessor keeps its values (and stays sparse: no bufferView of its own).
        let uv2 = |d: &Document, j: &Value| {
            let i = j["meshes"][1]["primitives"][0]["attributes"]["TEXCOORD_0"].as_u64().unwrap() as usize;
            (accessor_values(d, i), j["accessors"][i].get("bufferView").is_none() && j["accessors"][i]["sparse"]["count"] == 2)
        };
        let (uv_a, uv_b) = (uv2(&src, a), uv2(&doc, b));
        assert!(same_bits(&uv_a.0, &uv_b.0) && uv_b.1, "{stage}: sparse accessor");
        assert_eq!(uv_a.0[4..6], [0.25, 0.5], "{stage}: sparse values applied");
        let (aa, ab) = (&a["animations"][0], &b["animations"][0]);
        assert_eq!(aa["name"], ab["name"], "{stage}: animation name");
        assert_eq!(aa["channels"][0]["target"], ab["channels"][0]["target"], "{stage}: channel target");
        assert_eq!(b["animations"].as_array().unwrap().len(), 1, "{stage}: animations count");
    }

    // The decoded animations (without deblocking, which does badly on these small open grids:
    // see the report printed above) are the input's, within the codec's error.
    let (plain, _) = pipeline::decode(&compressed, Some(DeblockMode::Off), &DeblockParams::default()).unwrap();
    let plain_path = dir.path().join("plain.glb");
    plain.save(&plain_path).unwrap();
    let orig = read_all(&input);
    let dec = read_all(&plain_path);
    assert_eq!(dec.len(), 2);
    for (r, a) in &orig {
        let (_, b) = matching(&dec, r, "synthetic decoded");
        let kg = naive_kg(a, b);
        assert!(kg > 0.0 && kg < 1.0, "synthetic: {r:?}: KG {kg}");
    }
}

// ---------------------------------------------------------------------------------------------
// Bad compressed documents: errors naming the file and the JSON path or stream section
// ---------------------------------------------------------------------------------------------

fn stream_view(doc: &Document, prim: usize) -> usize {
    doc.json["meshes"][0]["primitives"][prim]["extensions"][EXTENSION]["streams"][0]["bufferView"].as_u64().unwrap() as usize
}

fn decode_err(doc: &Document) -> String {
    // Whatever is wrong, decoding returns (no panic), with an error.
    let e = match std::panic::catch_unwind(|| pipeline::decode(doc, Some(DeblockMode::Paper), &DeblockParams::default())) {
        Ok(Ok(_)) => panic!("decoding a broken document succeeded"),
        Ok(Err(e)) => e.to_string(),
        Err(_) => panic!("decoding a broken document panicked"),
    };
    // The CLI's decode, a window of frames at a time, refuses it with the same words.
    match std::panic::catch_unwind(|| pipeline::decode_document(doc, Some(DeblockMode::Paper), &DeblockParams::default())) {
        Ok(Ok(_)) => panic!("decoding a broken document a window at a time succeeded"),
        Ok(Err(w)) => assert_eq!(w.to_string(), e, "the windowed decode's error differs"),
        Err(_) => panic!("decoding a broken document a window at a time panicked"),
    }
    e
}

#[test]
fn broken_streams_are_errors() {
    let dir = support::tempdir();
    let (_, _, good) = synthetic_compressed(dir.path());
    let name = good.name.clone();
    assert_eq!(name, "compressed.glb");
    pipeline::decode(&good, Some(DeblockMode::Paper), &DeblockParams::default()).expect("the unbroken document decodes");
    let view_start = |d: &Document, v: usize| d.json["bufferViews"][v]["byteOffset"].as_u64().unwrap_or(0) as usize;

    // A newer major version byte (offset 4 of the stream).
    let mut d = good.clone();
    let v = stream_view(&d, 0);
    let at = view_start(&d, v) + 4;
    d.buffers[0][at] += 1;
    let e = decode_err(&d);
    println!("newer version: {e}");
    assert!(e.contains(&name) && e.contains("meshes[0].primitives[0]"), "{e}");
    assert!(e.to_lowercase().contains("version"), "{e}");

    // bufferView missing, and out of range.
    let mut d = good.clone();
    d.json["meshes"][0]["primitives"][1]["extensions"][EXTENSION]["streams"][0].as_object_mut().unwrap().remove("bufferView");
    let e = decode_err(&d);
    println!("missing bufferView: {e}");
    assert!(e.contains(&name) && e.contains("meshes[0].primitives[1]") && e.contains("bufferView"), "{e}");
    let mut d = good.clone();
    d.json["meshes"][0]["primitives"][1]["extensions"][EXTENSION]["streams"][0]["bufferView"] = json!(9999);
    let e = decode_err(&d);
    println!("bufferView out of range: {e}");
    assert!(e.contains(&name) && e.contains("meshes[0].primitives[1]") && e.contains("bufferView"), "{e}");
    assert!(e.contains("9999"), "{e}");

    // The streams of the two primitives (42 and 20 vertices) swapped.
    let mut d = good.clone();
    let (a, b) = (stream_view(&d, 0), stream_view(&d, 1));
    d.json["meshes"][0]["primitives"][0]["extensions"][EXTENSION]["streams"][0]["bufferView"] = json!(b);
    d.json["meshes"][0]["primitives"][1]["extensions"][EXTENSION]["streams"][0]["bufferView"] = json!(a);
    let e = decode_err(&d);
    println!("swapped streams: {e}");
    assert!(e.contains(&name) && e.contains("meshes[0].primitives[0]"), "{e}");
    assert!(e.contains("20") && e.contains("42"), "the message should give both vertex counts: {e}");

    // Truncated streams: the view shortened, at several lengths.
    let full = good.json["bufferViews"][stream_view(&good, 0)]["byteLength"].as_u64().unwrap();
    for len in [0, 3, 8, 13, full / 2, full - 1] {
        let mut d = good.clone();
        let v = stream_view(&d, 0);
        d.json["bufferViews"][v]["byteLength"] = json!(len);
        let e = decode_err(&d);
        println!("truncated to {len}: {e}");
        assert!(e.contains(&name) && e.contains("meshes[0].primitives[0]"), "{e}");
        assert!(e.contains("stream section") && e.contains("at byte"), "no section and offset in: {e}");
    }
}

// ---------------------------------------------------------------------------------------------
// Determinism
// ---------------------------------------------------------------------------------------------

#[test]
fn output_bytes_depend_only_on_input_and_options() {
    let Some(input) = support::shared_file("horse-gallop/horse-gallop.glb") else { return };
    let loaded = pipeline::load(&input, &ReadOptions::default()).unwrap();
    let params = Params::preset(Quality::Low);
    let bytes = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        pool.install(|| pipeline::encode(&loaded, &params, "horse").unwrap().0.to_glb().unwrap())
    };
    let one = bytes(1);
    let two = bytes(2);
    let again = bytes(2);
    assert!(one == two, "1 thread and 2 threads give different bytes");
    assert!(two == again, "two runs give different bytes");
    // And the decoded file too.
    let doc = Document::from_slice(&one, None, "horse.glb").unwrap();
    let dec = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        pool.install(|| pipeline::decode(&doc, Some(DeblockMode::Paper), &DeblockParams::default()).unwrap().0.to_glb().unwrap())
    };
    assert!(dec(1) == dec(2), "decoding with 1 and 2 threads gives different bytes");
    // The synthetic document (two primitives in one mesh) too.
    let dir = support::tempdir();
    let (_, _, c1) = synthetic_compressed(dir.path());
    let dir2 = support::tempdir();
    let (_, _, c2) = synthetic_compressed(dir2.path());
    assert!(c1.to_glb().unwrap() == c2.to_glb().unwrap(), "synthetic: two encodes differ");
}

