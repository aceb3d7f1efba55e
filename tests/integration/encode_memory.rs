//! Issue 7, round 2: encoding without holding the frames' data in the documents. The encoder
//! writes the per-frame document without the target data, keeps per-target bounds instead of
//! the default decoded frames, and drops the input's morph-target data once read; these tests
//! check that the file stays the one the full path writes, and bound the command's peak.

use crate::support;

use coddyac::codec::{self, Params};
use coddyac::deblock::DeblockParams;
use coddyac::gltf::{extension, ReadOptions};
use coddyac::pipeline;
use serde_json::Value;

fn params() -> Params {
    Params { clusters: 8, ..Params::default() }
}

/// The file as the full path writes it: the per-frame document with every frame's data, each
/// stream decoded again and deblocked the decoder's default way for the accessors' bounds
/// (what `extension::attach` is given by other callers), then attached.
fn encoded_the_full_way(loaded: &pipeline::Loaded, params: &Params) -> Vec<u8> {
    let mut doc = pipeline::to_per_frame(loaded).unwrap();
    let slots = extension::locate(&doc, &loaded.items).unwrap();
    let mut streams = Vec::new();
    let mut frames = Vec::new();
    for (_, a) in &loaded.items {
        let e = codec::encode(a, params).unwrap();
        let mut d = codec::decode(&e).unwrap();
        pipeline::deblock_decoded(&mut d, None, &DeblockParams::default(), "test").unwrap();
        streams.push(e);
        frames.push(d.animation);
    }
    let attachments: Vec<extension::Attachment> = slots
        .into_iter()
        .zip(streams)
        .zip(&frames)
        .map(|((slots, stream), decoded)| extension::Attachment { slots, stream, decoded })
        .collect();
    extension::attach(&mut doc, &attachments).unwrap();
    doc.to_glb().unwrap()
}

#[test]
fn encoding_without_the_frames_data_writes_the_same_file() {
    // One clip (horse-gallop) and several clips of one primitive (Fox: the stream that fills
    // POSITION is not the first item, so its bounds come in the second pass).
    for rel in ["horse-gallop/horse-gallop.glb", "Fox/Fox.glb"] {
        let Some(path) = support::shared_file(rel) else { return };
        let loaded = pipeline::load(&path, &ReadOptions::default()).unwrap();
        let full = encoded_the_full_way(&loaded, &params());
        let (doc, _) = pipeline::encode(&loaded, &params(), rel).unwrap();
        let lean = doc.to_glb().unwrap();
        assert_eq!(full.len(), lean.len(), "{rel}: file size");
        assert!(full == lean, "{rel}: the files differ");
        // And the accessors it replaced carry bounds, not data.
        let stripped = doc.list("accessors").iter().filter(|a| a.get("bufferView").is_none() && a.get("min").is_some()).count();
        assert!(stripped >= loaded.items[0].1.frame_count, "{rel}: only {stripped} accessors without data");
    }
}

#[test]
fn dropping_the_inputs_target_data_keeps_the_file() {
    let Some(path) = support::shared_file("horse-gallop/horse-gallop.glb") else { return };
    let opts = ReadOptions::default();
    let kept = pipeline::load(&path, &opts).unwrap();
    let mut dropped = pipeline::load(&path, &opts).unwrap();
    dropped.drop_replaced_data().unwrap();
    let before: usize = kept.doc.buffers.iter().map(Vec::len).sum();
    let after: usize = dropped.doc.buffers.iter().map(Vec::len).sum();
    // 47 targets of 8,431 vertices were nearly all of the buffer.
    assert!(after * 10 < before, "input buffer {before} -> {after} bytes");
    let frames = dropped.items[0].1.positions.len() * 4;
    assert!(after < frames / 20, "input buffer still {after} bytes against {frames} of frames");
    for fallback in [false, true] {
        let a = pipeline::encode_with(&kept, &params(), "kept", fallback).unwrap().0.to_glb().unwrap();
        let b = pipeline::encode_with(&dropped, &params(), "dropped", fallback).unwrap().0.to_glb().unwrap();
        assert!(a == b, "fallback {fallback}: the files differ");
    }
    // The fallback still holds every frame (from the items, not from the dropped data).
    let (doc, _) = pipeline::encode_with(&dropped, &params(), "dropped", true).unwrap();
    let with_data = doc.list("accessors").iter().filter(|a| a.get("bufferView").is_some() && a.get("type") == Some(&Value::from("VEC3"))).count();
    assert!(with_data >= dropped.items[0].1.frame_count, "{with_data} VEC3 accessors with data");
}

/// `pipeline::load_replacing`, as `encode`, `convert` and `roundtrip` load their input, reads a
/// GLB's frames from the file a range at a time (its binary chunk never in memory beside them)
/// and ends where `load` then `drop_replaced_data` end: the same document, bytes and frames.
/// The project's samples always; the shared files' layouts (per-frame morphs, skinning,
/// skinning with morph weights, a `.gltf` with its buffer in a data URI) where present.
#[test]
fn loading_for_encoding_ends_where_loading_then_dropping_ends() {
    let mut files: Vec<_> = ["bending_tube.glb", "twisting_bar.glb", "waving_cloth.glb"].iter().map(|f| support::crate_root().join("samples").join(f)).collect();
    for rel in ["horse-gallop/horse-gallop.glb", "Fox/Fox.glb", "CesiumMan/CesiumMan.glb", "RobotExpressive/RobotExpressive.glb", "MorphStressTest/MorphStressTest.gltf"] {
        files.extend(support::shared_file(rel));
    }
    let opts = ReadOptions::default();
    for path in &files {
        let mut expected = pipeline::load(path, &opts).unwrap();
        expected.drop_replaced_data().unwrap();
        let got = pipeline::load_replacing(path, &opts).unwrap();
        let name = path.display();
        assert!(!got.items.is_empty(), "{name}: no animation");
        assert!(got.items == expected.items, "{name}: the frames differ");
        assert!(got.doc == expected.doc, "{name}: the documents differ");
        assert_eq!(got.input_bytes, expected.input_bytes, "{name}");
    }
}

#[test]
fn target_data_used_elsewhere_is_kept() {
    let Some(path) = support::shared_file("horse-gallop/horse-gallop.glb") else { return };
    let mut loaded = pipeline::load(&path, &ReadOptions::default()).unwrap();
    // Make target 3's accessor the POSITION of a second mesh too: its data must stay.
    let t3 = loaded.doc.json["meshes"][0]["primitives"][0]["targets"][3]["POSITION"].as_u64().unwrap();
    let meshes = loaded.doc.json["meshes"].as_array_mut().unwrap();
    meshes.push(serde_json::json!({"primitives": [{"attributes": {"POSITION": t3}}]}));
    loaded.drop_replaced_data().unwrap();
    let prim = &loaded.doc.json["meshes"][1]["primitives"][0];
    let acc = prim["attributes"]["POSITION"].as_u64().unwrap() as usize;
    assert!(loaded.doc.list("accessors")[acc].get("bufferView").is_some(), "a shared accessor lost its data");
    let other = loaded.doc.json["meshes"][0]["primitives"][0]["targets"][4]["POSITION"].as_u64().unwrap() as usize;
    assert!(loaded.doc.list("accessors")[other].get("bufferView").is_none(), "an unshared target kept its data");
}

/// Max RSS of `coddyac encode samba.glb ARGS` over the float32 frames, or `None` (said)
/// without the data or `/usr/bin/time`.
fn samba_encode_peak_ratio(args: &[&str]) -> Option<(f64, f64)> {
    samba_encode(args).map(|e| (e.kib / 1024.0, e.kib * 1024.0 / e.frames_bytes))
}

/// What [`samba_encode`] ran: its output, the float32 frames' size and the peak.
struct Encoded {
    _dir: tempfile::TempDir,
    out: std::path::PathBuf,
    frames_bytes: f64,
    kib: f64,
}

/// `command ARGS` under `/usr/bin/time`; its stdout and max RSS in KiB.
fn peak_of(args: &[&std::ffi::OsStr], dir: &std::path::Path) -> (Vec<u8>, f64) {
    let report = dir.join("peak.txt");
    let status = std::process::Command::new("/usr/bin/time").args(["-f", "%M", "-o"]).arg(&report).arg(env!("CARGO_BIN_EXE_coddyac")).args(args).output().unwrap();
    assert!(status.status.success(), "{}", String::from_utf8_lossy(&status.stderr));
    let kib: f64 = std::fs::read_to_string(&report).unwrap().lines().last().unwrap().trim().parse().unwrap();
    (status.stdout, kib)
}

fn samba_encode(args: &[&str]) -> Option<Encoded> {
    let path = support::shared_file("samba/samba.glb")?;
    if !std::path::Path::new("/usr/bin/time").exists() {
        eprintln!("skipped: no /usr/bin/time to read the peak with");
        return None;
    }
    let dir = support::tempdir();
    let out = dir.path().join("samba.glb");
    let mut all: Vec<&std::ffi::OsStr> = vec!["encode".as_ref(), path.as_os_str(), "-o".as_ref(), out.as_os_str(), "--json".as_ref()];
    all.extend(args.iter().map(std::ffi::OsStr::new));
    let (stdout, kib) = peak_of(&all, dir.path());
    let v: Value = serde_json::from_slice(&stdout).unwrap();
    let item = &v["files"][0]["items"][0];
    let frames_bytes = item["vertices"].as_f64().unwrap() * item["frames"].as_f64().unwrap() * 12.0;
    Some(Encoded { _dir: dir, out, frames_bytes, kib })
}

/// Max RSS of the whole `coddyac encode` on samba (medium) over its float32 frames: 6.4×
/// two rounds ago, 4.5× after the third, 2.4× since the report measures its deblocking
/// variants and the encoder scores its own a window of decoded frames at a time, 2.0–2.1×
/// since the input's binary chunk stays in the file while the frames are read (it was held
/// beside them at the load: 2.33–2.34×; 2 cores, this machine). The bounds: the aim,
/// three times the frames, and 2.25×, which holding the chunk beside the frames again exceeds.
///
/// Then `coddyac decode` of that file, to `.glb` and `.gltf`: 1.7× and 5.3× the frames while
/// buffer 0 held the morph targets' deltas (and a `.gltf` their base64 too), 0.7× since they go
/// to a file beside the output as each window is made. The bound, the frames' size once, fails
/// if they are held again.
#[test]
fn encode_command_peak_stays_below_three_times_the_frames() {
    let Some(e) = samba_encode(&[]) else { return };
    let (mib, ratio) = (e.kib / 1024.0, e.kib * 1024.0 / e.frames_bytes);
    assert!(ratio < 3.0, "encode peak {mib:.1} MiB = {ratio:.2}× the float32 frames");
    assert!(ratio < 2.25, "encode peak {mib:.1} MiB = {ratio:.2}× the float32 frames: the load holds the input's targets beside the frames?");
    for ext in ["decoded.glb", "decoded.gltf"] {
        let decoded = e.out.with_extension(ext);
        let (_, kib) = peak_of(&["decode".as_ref(), e.out.as_os_str(), "-o".as_ref(), decoded.as_os_str()], e.out.parent().unwrap());
        let ratio = kib * 1024.0 / e.frames_bytes;
        assert!(ratio < 1.0, "{ext}: decode peak {:.1} MiB = {ratio:.2}× the float32 frames", kib / 1024.0);
        assert!(std::fs::metadata(&decoded).unwrap().len() as f64 > e.frames_bytes, "{ext}: the decoded file holds the frames");
    }
}

/// `coddyac encode --fallback` and `coddyac convert` on samba: the frames' data goes to a file
/// beside the output as it is written. They peaked at 2.77–2.88× and 2.41× the float32 frames
/// while it was built in buffer 0 beside the frames; 2.0× and 1.4× since (2 cores, this
/// machine). The bounds, 2.4× and 1.9×, fail if it is held in memory again. And `coddyac
/// decode` of the fallback file, bounded as for a plain one.
#[test]
fn fallback_and_convert_peaks_leave_the_frames_data_on_disk() {
    let Some(e) = samba_encode(&["--fallback"]) else { return };
    let ratio = e.kib * 1024.0 / e.frames_bytes;
    assert!(ratio < 2.4, "encode --fallback peak {:.1} MiB = {ratio:.2}× the float32 frames", e.kib / 1024.0);
    assert!(std::fs::metadata(&e.out).unwrap().len() as f64 > e.frames_bytes, "the fallback file holds the frames");
    // Its decode never reads the uncompressed frames in: 1.6× while it did, 0.7× since.
    let decoded = e.out.with_extension("decoded.glb");
    let (_, kib) = peak_of(&["decode".as_ref(), e.out.as_os_str(), "-o".as_ref(), decoded.as_os_str()], e.out.parent().unwrap());
    let ratio = kib * 1024.0 / e.frames_bytes;
    assert!(ratio < 1.0, "decode of the fallback file peak {:.1} MiB = {ratio:.2}× the float32 frames", kib / 1024.0);
    let Some(input) = support::shared_file("samba/samba.glb") else { return };
    let converted = e.out.with_extension("converted.glb");
    let (_, kib) = peak_of(&["convert".as_ref(), input.as_os_str(), "-o".as_ref(), converted.as_os_str()], e.out.parent().unwrap());
    let ratio = kib * 1024.0 / e.frames_bytes;
    assert!(ratio < 1.9, "convert peak {:.1} MiB = {ratio:.2}× the float32 frames", kib / 1024.0);
    assert!(std::fs::metadata(&converted).unwrap().len() as f64 > e.frames_bytes, "the converted file holds the frames");
}

/// The same with rate control (`--target-sted 0.01`; about 40 trials over several cluster counts
/// since the search moves quarter bits): 5.1× (two analyses, each with up to 200 principal
/// directions per cluster in f64), then 3.0–3.2× once the decompositions keep only the directions
/// the search's errors take and only the best trial's stream is held. The bound leaves room for
/// this machine's RSS noise (±2 MiB) over that.
#[test]
fn rate_control_peak_stays_near_three_times_the_frames() {
    let Some((mib, ratio)) = samba_encode_peak_ratio(&["--target-sted", "0.01"]) else { return };
    assert!(ratio < 3.5, "rate control peak {mib:.1} MiB = {ratio:.2}× the float32 frames");
}

/// `pipeline::encode_to_file`, as `coddyac encode` writes its output, gives the file that
/// `encode_owned`'s document saved gives: with `fallback` the frames' data goes to a file
/// beside the output as it is made instead of into memory, and the result is the same, as GLB
/// and as `.gltf`. The project's samples always; several clips of a primitive (Fox), a skin
/// (CesiumMan) and a `.gltf` input (MorphStressTest) where present.
#[test]
fn encoding_to_a_file_writes_the_document_encoding_gives() {
    let mut files: Vec<_> = ["twisting_bar.glb", "waving_cloth.glb"].iter().map(|f| support::crate_root().join("samples").join(f)).collect();
    for rel in ["Fox/Fox.glb", "CesiumMan/CesiumMan.glb", "MorphStressTest/MorphStressTest.gltf"] {
        files.extend(support::shared_file(rel));
    }
    let opts = ReadOptions::default();
    let settings = pipeline::Settings::Fixed(params());
    let dir = tempfile::tempdir().unwrap();
    for path in &files {
        let name = path.display().to_string();
        for fallback in [false, true] {
            for ext in ["glb", "gltf"] {
                let (expected, reports) = pipeline::encode_owned(pipeline::load_replacing(path, &opts).unwrap(), &settings, &name, fallback).unwrap();
                let want = dir.path().join(format!("want.{ext}"));
                expected.save(&want).unwrap();
                let out = dir.path().join(format!("out.{ext}"));
                let got = pipeline::encode_to_file(pipeline::load_replacing(path, &opts).unwrap(), &settings, &name, fallback, &out).unwrap();
                assert!(std::fs::read(&out).unwrap() == std::fs::read(&want).unwrap(), "{name}, fallback {fallback}, .{ext}: the files differ");
                assert_eq!(untimed(serde_json::to_value(&got).unwrap()), untimed(serde_json::to_value(&reports).unwrap()), "{name}: the reports differ");
                let left: Vec<_> = std::fs::read_dir(dir.path()).unwrap().filter_map(|e| e.ok()).filter(|e| e.file_name().to_string_lossy().contains("tmp")).collect();
                assert!(left.is_empty(), "{name}: temporary files left: {left:?}");
            }
        }
        // `coddyac convert` the same way: `convert_to_file` gives `to_per_frame`'s document saved.
        let loaded = pipeline::load_replacing(path, &opts).unwrap();
        for ext in ["glb", "gltf"] {
            let want = dir.path().join(format!("want.{ext}"));
            pipeline::to_per_frame(&loaded).unwrap().save(&want).unwrap();
            let out = dir.path().join(format!("out.{ext}"));
            pipeline::convert_to_file(&loaded, &out).unwrap();
            assert!(std::fs::read(&out).unwrap() == std::fs::read(&want).unwrap(), "{name}, convert to .{ext}: the files differ");
        }
    }
}

/// A report without its times (`…_seconds`), which differ from run to run.
fn untimed(v: Value) -> Value {
    match v {
        Value::Object(o) => Value::Object(o.into_iter().filter(|(k, _)| !k.ends_with("seconds")).map(|(k, v)| (k, untimed(v))).collect()),
        Value::Array(a) => Value::Array(a.into_iter().map(untimed).collect()),
        x => x,
    }
}

/// `pipeline::load_for_decoding`, as `coddyac decode` loads its input, leaves a fallback file's
/// uncompressed frames in the file, and decoding what it loads gives the file that decoding the
/// loaded document gives: fallback and plain files, GLB and `.gltf`. The project's samples
/// always; several clips of a primitive (Fox) and a skin (CesiumMan) where present.
#[test]
fn loading_for_decoding_skips_the_fallback_and_decodes_the_same() {
    let mut files: Vec<_> = ["twisting_bar.glb", "waving_cloth.glb"].iter().map(|f| support::crate_root().join("samples").join(f)).collect();
    for rel in ["Fox/Fox.glb", "CesiumMan/CesiumMan.glb"] {
        files.extend(support::shared_file(rel));
    }
    let opts = ReadOptions::default();
    let settings = pipeline::Settings::Fixed(params());
    let deblock = DeblockParams::default();
    let dir = tempfile::tempdir().unwrap();
    for path in &files {
        let name = path.display().to_string();
        for fallback in [false, true] {
            for ext in ["glb", "gltf"] {
                let compressed = dir.path().join(format!("in.{ext}"));
                pipeline::encode_to_file(pipeline::load_replacing(path, &opts).unwrap(), &settings, &name, fallback, &compressed).unwrap();
                let loaded = coddyac::gltf::Document::load(&compressed).unwrap();
                let lean = pipeline::load_for_decoding(&compressed).unwrap();
                let held = |d: &coddyac::gltf::Document| d.buffers.iter().map(Vec::len).sum::<usize>();
                if fallback {
                    let frames: usize = pipeline::load(path, &opts).unwrap().items.iter().map(|(_, a)| a.positions.len() * 4).sum();
                    assert!(held(&lean) + frames / 2 < held(&loaded), "{name}, .{ext}: {} bytes held against {}", held(&lean), held(&loaded));
                }
                let (a, b) = (dir.path().join(format!("a.{ext}")), dir.path().join(format!("b.{ext}")));
                pipeline::decode_to_file(loaded, None, &deblock, &a).unwrap();
                pipeline::decode_to_file(lean, None, &deblock, &b).unwrap();
                assert!(std::fs::read(&a).unwrap() == std::fs::read(&b).unwrap(), "{name}, fallback {fallback}, .{ext}: the decoded files differ");
            }
        }
    }
}
