//! `encode --fallback` files judged by loaders that do not know our extension: the Khronos
//! validator finds no errors, the extension is optional (`extensionsUsed`, not
//! `extensionsRequired`), tinygltf plays the uncompressed frames kept beside the stream and they
//! are the input's frames bit for bit; and our decoder gives from a fallback file exactly what
//! it gives from the same stream without the fallback data.

use crate::support;

use coddyac::codec::{Params, Quality};
use coddyac::deblock::DeblockParams;
use coddyac::gltf::extension::EXTENSION;
use coddyac::gltf::{Document, ReadOptions};
use coddyac::pipeline::{self, Loaded};
use coddyac::Animation;
use serde_json::Value;
use std::path::Path;

fn same_bits(a: &[f32], b: &[f32]) -> bool {
    a.len() == b.len() && a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits())
}

fn names(doc: &Document, key: &str) -> Vec<String> {
    doc.list(key).iter().filter_map(Value::as_str).map(str::to_string).collect()
}

/// Encodes `loaded` with and without fallback data into `dir`; returns the two reloaded files.
fn encode_both(loaded: &Loaded, dir: &Path, name: &str) -> [(std::path::PathBuf, Document); 2] {
    let params = Params { clusters: 8, ..Params::preset(Quality::Medium) };
    [(false, "plain"), (true, "fallback")].map(|(fallback, tag)| {
        let (doc, _) =
            pipeline::encode_with(loaded, &params, name, fallback).unwrap_or_else(|e| panic!("{name}: encode ({tag}): {e}"));
        let path = dir.join(format!("{name}.{tag}.cdy.glb"));
        doc.save(&path).unwrap_or_else(|e| panic!("save {}: {e}", path.display()));
        let back = Document::load(&path).unwrap_or_else(|e| panic!("reload {}: {e}", path.display()));
        (path, back)
    })
}

fn check(input: &Path, name: &str) {
    let loaded = pipeline::load(input, &ReadOptions::default()).unwrap_or_else(|e| panic!("load {}: {e}", input.display()));
    assert_eq!(loaded.items.len(), 1, "{name}: one animated primitive expected");
    let (r, a): &(_, Animation) = &loaded.items[0];
    let dir = support::tempdir();
    let [(plain_path, plain), (fb_path, fb)] = encode_both(&loaded, dir.path(), name);

    // The extension is optional in the fallback file and required in the plain one.
    assert!(names(&fb, "extensionsUsed").iter().any(|e| e == EXTENSION), "{name}: fallback: {EXTENSION} not in extensionsUsed");
    assert!(
        !names(&fb, "extensionsRequired").iter().any(|e| e == EXTENSION),
        "{name}: fallback: {EXTENSION} in extensionsRequired {:?}",
        names(&fb, "extensionsRequired")
    );
    assert!(names(&plain, "extensionsRequired").iter().any(|e| e == EXTENSION), "{name}: plain file: extension not required");

    // Khronos validator: no errors; our extension only as an INFO it cannot look into.
    let v = support::validator(&fb_path);
    assert!(v.fatal.is_none(), "{name}: validator could not read the fallback file: {:?}", v.fatal);
    assert_eq!(v.errors, 0, "{name}: fallback file has validator errors:\n{}", v.error_summary());
    for i in v.issues.iter().filter(|i| i.code == "UNSUPPORTED_EXTENSION") {
        assert!(i.severity >= 2, "{name}: UNSUPPORTED_EXTENSION with severity {}", i.severity);
    }

    // tinygltf ignores the extension and plays the kept data: the input's frames, bitwise.
    let tiny = support::tinygltf_frames(&fb_path);
    let recs: Vec<_> = tiny.iter().filter(|t| t.mesh == r.mesh && t.primitive == r.primitive && t.animation.is_some()).collect();
    assert_eq!(recs.len(), 1, "{name}: tinygltf records for mesh {} primitive {}: {}", r.mesh, r.primitive, recs.len());
    let t = recs[0];
    assert_eq!((t.vertex_count, t.frame_count), (a.vertex_count, a.frame_count), "{name}: tinygltf counts");
    assert!(same_bits(&t.times, &a.times), "{name}: tinygltf key times differ from the input's");
    assert_eq!(t.triangles, a.triangles, "{name}: tinygltf triangles differ from the input's");
    let differing = (0..a.frame_count).filter(|&f| !same_bits(t.frame(f), a.frame(f))).collect::<Vec<_>>();
    assert!(differing.is_empty(), "{name}: tinygltf frames differ from the input's at frames {differing:?}");
    // Without the fallback data tinygltf cannot play the input (so the check above means something).
    if let Ok(tp) = support::try_tinygltf_frames(&plain_path) {
        let same = tp.iter().any(|x| x.mesh == r.mesh && x.primitive == r.primitive && same_bits(&x.positions, &a.positions));
        assert!(!same, "{name}: the plain compressed file already gives tinygltf the input's frames");
    }

    // Our decoder: the same frames from either file, bitwise, in the streams and in the files.
    let params = DeblockParams::default();
    let (dp, sp) = pipeline::decode(&plain, None, &params).unwrap_or_else(|e| panic!("{name}: decode plain: {e}"));
    let (df, sf) = pipeline::decode(&fb, None, &params).unwrap_or_else(|e| panic!("{name}: decode fallback: {e}"));
    assert_eq!(sp.len(), sf.len(), "{name}: stream count");
    // The CLI's decode (a window of frames at a time) writes the same file from the fallback one.
    let (wf, _) = pipeline::decode_document(&fb, None, &params).unwrap_or_else(|e| panic!("{name}: windowed decode fallback: {e}"));
    assert!(wf.to_glb().unwrap() == df.to_glb().unwrap(), "{name}: the windowed decode of the fallback file differs");
    let to_file = dir.path().join(format!("{name}.to-file.glb"));
    pipeline::decode_to_file(fb.clone(), None, &params, &to_file).unwrap_or_else(|e| panic!("{name}: decode fallback to a file: {e}"));
    assert!(std::fs::read(&to_file).unwrap() == df.to_glb().unwrap(), "{name}: the decode of the fallback file to a file differs");
    for ((_, x), (_, y)) in sp.iter().zip(&sf) {
        assert_eq!((x.vertex_count, x.frame_count), (y.vertex_count, y.frame_count), "{name}: decoded counts");
        assert!(same_bits(&x.positions, &y.positions), "{name}: decoded streams differ");
        assert!(same_bits(&x.times, &y.times), "{name}: decoded key times differ");
    }
    let reread = |doc: &Document, tag: &str| -> Animation {
        let p = dir.path().join(format!("{name}.{tag}.decoded.glb"));
        doc.save(&p).unwrap_or_else(|e| panic!("save {}: {e}", p.display()));
        let l = pipeline::load(&p, &ReadOptions::default()).unwrap_or_else(|e| panic!("load {}: {e}", p.display()));
        assert_eq!(l.items.len(), 1, "{name}: {tag} decoded file: one animation expected");
        l.items.into_iter().next().unwrap().1
    };
    let (xp, xf) = (reread(&dp, "plain"), reread(&df, "fallback"));
    assert!(same_bits(&xp.positions, &xf.positions), "{name}: decoded files' frames differ");
    assert!(same_bits(&xp.times, &xf.times), "{name}: decoded files' key times differ");
    assert_eq!(xp.triangles, xf.triangles, "{name}: decoded files' triangles differ");
    // A lossy codec: the decoded frames are not the kept input frames (the decoder read the stream).
    assert!(!same_bits(&xf.positions, &a.positions), "{name}: decoding the fallback file returned the uncompressed data");
    eprintln!(
        "{name}: {} vertices × {} frames; plain {} B, fallback {} B; validator {} warnings, {} infos",
        a.vertex_count,
        a.frame_count,
        std::fs::metadata(&plain_path).map(|m| m.len()).unwrap_or(0),
        std::fs::metadata(&fb_path).map(|m| m.len()).unwrap_or(0),
        v.warnings,
        v.infos
    );
}

#[test]
fn fallback_sample_through_validator_and_tinygltf() {
    check(&support::crate_root().join("samples/waving_cloth.glb"), "waving_cloth");
}

#[test]
fn fallback_shared_file_through_validator_and_tinygltf() {
    let Some(pcow) = support::shared_file("pcow/pcow.glb") else { return };
    check(&pcow, "pcow");
}
