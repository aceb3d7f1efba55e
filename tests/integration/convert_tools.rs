//! Issue 2 end to end: every shared-data file goes through `pipeline::load` + `to_per_frame` +
//! save, and the outputs are judged by the Khronos validator and by tinygltf, against our own
//! reader of the output and against the frames read from the input.

use crate::support;

use coddyac::gltf::{find_animations, read_animation, AnimationRef, Document, Layout, ReadOptions};
use coddyac::pipeline;
use coddyac::Animation;
use std::collections::BTreeSet;
use std::path::Path;

fn same_bits(a: &[f32], b: &[f32]) -> bool {
    a.len() == b.len() && a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits())
}

fn bbox_diagonal(p: &[f32]) -> f64 {
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for q in p.chunks_exact(3) {
        for c in 0..3 {
            lo[c] = lo[c].min(q[c] as f64);
            hi[c] = hi[c].max(q[c] as f64);
        }
    }
    (0..3).map(|c| (hi[c] - lo[c]).powi(2)).sum::<f64>().sqrt()
}

fn worst_diff(a: &[f32], b: &[f32]) -> f64 {
    assert_eq!(a.len(), b.len());
    a.iter().zip(b).map(|(x, y)| (*x as f64 - *y as f64).abs()).fold(0.0, f64::max)
}

/// Inputs whose frames are stored verbatim (no skinning evaluation), so equality is bitwise.
fn exact_layout(l: Layout) -> bool {
    matches!(l, Layout::PerFrameMorph | Layout::MorphWeights | Layout::Flipbook)
}

fn error_codes(r: &support::ValidatorReport) -> BTreeSet<String> {
    r.issues_of(0).map(|i| i.code.clone()).collect()
}

fn check(rel: &str, exts: &[&str]) {
    let Some(input) = support::shared_file(rel) else { return };
    let t0 = std::time::Instant::now();
    let opts = ReadOptions::default();
    let loaded = pipeline::load(&input, &opts).unwrap_or_else(|e| panic!("{rel}: load: {e}"));
    let doc = pipeline::to_per_frame(&loaded).unwrap_or_else(|e| panic!("{rel}: to_per_frame: {e}"));
    let dir = support::tempdir();
    let outs: Vec<_> = exts.iter().map(|e| dir.path().join(format!("out.{e}"))).collect();
    for o in &outs {
        doc.save(o).unwrap_or_else(|e| panic!("{rel}: save {}: {e}", o.display()));
    }

    // Khronos validator: input and outputs in one Node process.
    let mut paths: Vec<&Path> = vec![input.as_path()];
    paths.extend(outs.iter().map(|p| p.as_path()));
    let reports = support::validator_many(&paths);
    let input_codes = error_codes(&reports[0]);
    for (o, r) in outs.iter().zip(&reports[1..]) {
        assert!(r.fatal.is_none(), "{rel}: validator could not read {}: {:?}", o.display(), r.fatal);
        if input_codes.is_empty() {
            assert_eq!(r.errors, 0, "{rel}: {} has validator errors:\n{}", o.display(), r.error_summary());
        } else {
            // Errors inherited from the input (RobotExpressive's skin weights) may remain; no new kind.
            let new: Vec<_> = error_codes(r).difference(&input_codes).cloned().collect();
            assert!(new.is_empty(), "{rel}: {} has error codes the input lacks: {new:?}\n{}", o.display(), r.error_summary());
        }
    }

    for o in &outs {
        let back = Document::load(o).unwrap_or_else(|e| panic!("{rel}: reload: {e}"));
        let refs = find_animations(&back, &opts).unwrap();
        assert_eq!(refs.len(), loaded.items.len(), "{rel}: animations after conversion");
        let ours: Vec<(AnimationRef, Animation)> = refs.iter().map(|r| (r.clone(), read_animation(&back, r, &opts).unwrap())).collect();
        let tiny = support::tinygltf_frames(o);
        for (r, a) in &loaded.items {
            let (br, b) = ours
                .iter()
                .find(|(b, _)| b.mesh == r.mesh && b.primitive == r.primitive && b.clip_name == r.clip_name)
                .unwrap_or_else(|| panic!("{rel}: {r:?} not found in the output"));
            assert_eq!(br.layout, Layout::PerFrameMorph, "{rel}: output layout");
            // Against the input frames (the writer stores every frame exactly, whatever the layout).
            assert!(same_bits(&b.times, &a.times), "{rel}: {r:?}: key times changed");
            if exact_layout(r.layout) {
                assert!(same_bits(&b.positions, &a.positions), "{rel}: {r:?}: frames differ from the input's");
            } else {
                let tol = 1e-5 * bbox_diagonal(&a.positions);
                let w = worst_diff(&b.positions, &a.positions);
                assert!(w <= tol, "{rel}: {r:?}: frames off the input's by {w} (tolerance {tol})");
            }
            // tinygltf: records are per (primitive × weights channel); the output's clip index is
            // the animation tinygltf names.
            let recs: Vec<_> = tiny
                .iter()
                .filter(|t| t.mesh == br.mesh && t.primitive == br.primitive && t.animation == br.clip)
                .collect();
            assert!(!recs.is_empty(), "{rel}: tinygltf has no record for {br:?}");
            for t in recs {
                assert_eq!((t.vertex_count, t.frame_count), (b.vertex_count, b.frame_count), "{rel}: tinygltf counts for {br:?}");
                assert!(same_bits(&t.times, &b.times), "{rel}: tinygltf key times for {br:?}");
                assert_eq!(t.triangles, b.triangles, "{rel}: tinygltf triangles for {br:?}");
                if exact_layout(r.layout) {
                    assert!(same_bits(&t.positions, &b.positions), "{rel}: tinygltf frames differ from ours for {br:?}");
                } else {
                    let tol = 1e-5 * bbox_diagonal(&b.positions);
                    let w = worst_diff(&t.positions, &b.positions);
                    assert!(w <= tol, "{rel}: tinygltf frames off ours by {w} (tolerance {tol}) for {br:?}");
                }
            }
        }
    }
    println!("{rel}: {} animation(s) checked in {:.2} s", loaded.items.len(), t0.elapsed().as_secs_f64());
}

#[test]
fn horse_gallop() {
    check("horse-gallop/horse-gallop.glb", &["glb"]);
}
#[test]
fn samba() {
    check("samba/samba.glb", &["glb"]);
}
#[test]
fn crane() {
    check("crane/crane.glb", &["glb"]);
}
#[test]
fn pcow() {
    check("pcow/pcow.glb", &["glb"]);
}
#[test]
fn morph_stress_test() {
    // Also as .gltf (external .bin beside it).
    check("MorphStressTest/MorphStressTest.gltf", &["glb", "gltf"]);
}
#[test]
fn robot_expressive() {
    check("RobotExpressive/RobotExpressive.glb", &["glb"]);
}
#[test]
fn cesium_man() {
    check("CesiumMan/CesiumMan.glb", &["glb"]);
}
#[test]
fn fox() {
    check("Fox/Fox.glb", &["glb"]);
}
