//! Issue 6: what a web user sees. Our decoded files (and an original per-frame file) are loaded
//! by three.js's GLTFLoader in headless Chromium (`tools/threejs-frame.mjs`), posed with an
//! AnimationMixer at a frame's key time, and the morphed vertex positions three computes must
//! equal the frames `coddyac::pipeline::load` reads from the same file, within 1e-6 of the
//! bounding-box diagonal (three sums base + Σ wᵢ·Δᵢ in double, we read float32 accessors). The
//! neighbouring frame must differ by far more, so a wrong key time cannot pass.

use crate::support;

use coddyac::codec::{Params, Quality};
use coddyac::deblock::DeblockParams;
use coddyac::gltf::{Document, ReadOptions};
use coddyac::pipeline;
use coddyac::Animation;
use std::path::{Path, PathBuf};
use std::process::Command;

/// Tolerance, relative to the bounding-box diagonal.
const REL_TOL: f64 = 1e-6;
/// The neighbouring frame must differ by at least this many tolerances.
const WRONG_FRAME_FACTOR: f64 = 100.0;

#[derive(serde::Deserialize)]
#[serde(rename_all = "camelCase")]
struct ThreeReport {
    three: String,
    clip: String,
    vertex_count: usize,
    morph_targets: usize,
    morph_targets_relative: bool,
    key_count: usize,
    frames: Vec<ThreeFrame>,
}

#[derive(serde::Deserialize)]
struct ThreeFrame {
    frame: usize,
    time: f64,
    influences: Vec<(usize, f64)>,
    positions: Vec<f64>,
}

/// The script, after checking that the browser set-up is there.
fn script() -> PathBuf {
    let root = support::crate_root();
    let script = root.join("tools/threejs-frame.mjs");
    assert!(script.is_file(), "{} is missing", script.display());
    for module in ["three", "playwright-core"] {
        let p = root.join("tools/node_modules").join(module).join("package.json");
        assert!(p.is_file(), "{} missing: run bash setup.sh --with-browser", p.display());
    }
    assert!(
        Path::new("/usr/bin/chromium").is_file(),
        "/usr/bin/chromium missing: run bash setup.sh --with-browser"
    );
    script
}

/// Runs three.js on `file` at `frames` (one browser session).
fn three_frames(file: &Path, frames: &[usize]) -> ThreeReport {
    let out = Command::new("node")
        .arg(script())
        .arg(file)
        .args(frames.iter().map(|f| f.to_string()))
        .output()
        .unwrap_or_else(|e| panic!("cannot run node ({e}): run bash setup.sh --with-browser"));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "threejs-frame.mjs on {} failed ({}):\n{stderr}", file.display(), out.status);
    serde_json::from_slice(&out.stdout)
        .unwrap_or_else(|e| panic!("unexpected threejs-frame.mjs output for {} ({e}); stderr: {stderr}", file.display()))
}

fn load_one(path: &Path) -> Animation {
    let loaded = pipeline::load(path, &ReadOptions::default()).unwrap_or_else(|e| panic!("load {}: {e}", path.display()));
    assert_eq!(loaded.items.len(), 1, "{}: one animated primitive expected", path.display());
    loaded.items.into_iter().next().unwrap().1
}

/// Encode, save, reload, decode (default deblocking), save: the decoded file's path.
fn encode_decode(input: &Path, dir: &Path, name: &str) -> PathBuf {
    let loaded = pipeline::load(input, &ReadOptions::default()).unwrap_or_else(|e| panic!("load {}: {e}", input.display()));
    let params = Params { clusters: 8, ..Params::preset(Quality::Medium) };
    let (doc, _) = pipeline::encode(&loaded, &params, name).unwrap_or_else(|e| panic!("encode {name}: {e}"));
    let compressed = dir.join(format!("{name}.cdy.glb"));
    doc.save(&compressed).unwrap_or_else(|e| panic!("save {}: {e}", compressed.display()));
    let doc = Document::load(&compressed).unwrap_or_else(|e| panic!("reload {}: {e}", compressed.display()));
    let (decoded, _) = pipeline::decode(&doc, None, &DeblockParams::default()).unwrap_or_else(|e| panic!("decode {name}: {e}"));
    let out = dir.join(format!("{name}.glb"));
    decoded.save(&out).unwrap_or_else(|e| panic!("save {}: {e}", out.display()));
    out
}

fn bbox_diagonal(a: &Animation) -> f64 {
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for p in a.positions.chunks_exact(3) {
        for k in 0..3 {
            lo[k] = lo[k].min(p[k] as f64);
            hi[k] = hi[k].max(p[k] as f64);
        }
    }
    (0..3).map(|k| (hi[k] - lo[k]).powi(2)).sum::<f64>().sqrt()
}

/// Largest per-coordinate difference between three's positions and our frame `f`.
fn max_diff(three: &[f64], ours: &Animation, f: usize) -> f64 {
    assert_eq!(three.len(), ours.vertex_count * 3);
    three.iter().zip(ours.frame(f)).map(|(t, &o)| (t - o as f64).abs()).fold(0.0, f64::max)
}

/// three at the first, a middle and the last frame of `file` against `pipeline::load` of it.
fn check_file(file: &Path, what: &str) {
    let ours = load_one(file);
    let n = ours.frame_count;
    assert!(n >= 3, "{what}: too few frames ({n})");
    let frames = [0, n / 2, n - 1];
    let report = three_frames(file, &frames);
    let diag = bbox_diagonal(&ours);
    let tol = REL_TOL * diag;
    eprintln!(
        "{what}: three r{} clip {:?}, {} vertices, {} targets, {} keys; diagonal {diag:.4}",
        report.three, report.clip, report.vertex_count, report.morph_targets, report.key_count
    );
    // three's mesh is ours, vertex for vertex, and its clip has one key per frame.
    assert_eq!(report.vertex_count, ours.vertex_count, "{what}: vertex count");
    assert_eq!(report.key_count, n, "{what}: key count");
    assert!(report.morph_targets_relative, "{what}: glTF morph targets are deltas");
    assert_eq!(report.frames.len(), frames.len(), "{what}: frames reported");
    for (fr, &f) in report.frames.iter().zip(&frames) {
        assert_eq!(fr.frame, f, "{what}: frame order");
        assert_eq!(fr.time as f32, ours.times[f], "{what}: key time of frame {f}");
        let weight: f64 = fr.influences.iter().map(|(_, w)| w).sum();
        assert!(fr.influences.iter().all(|&(i, _)| i < report.morph_targets), "{what}: influence index");
        assert!(weight <= 1.0 + 1e-6, "{what}: frame {f}: weights sum to {weight}");
        let d = max_diff(&fr.positions, &ours, f);
        // The neighbouring frame (an off-by-one in the key time) must be told apart.
        let g = if f + 1 < n { f + 1 } else { f - 1 };
        let wrong = max_diff(&fr.positions, &ours, g);
        eprintln!(
            "{what}: frame {f} (t = {:.4}): max |three − ours| = {d:.3e} ({:.2e} diag); against frame {g}: {wrong:.3e} ({:.2e} diag)",
            fr.time,
            d / diag,
            wrong / diag
        );
        assert!(d <= tol, "{what}: frame {f}: three differs from ours by {d:e} > {tol:e} (1e-6 of the diagonal)");
        assert!(
            wrong > WRONG_FRAME_FACTOR * tol,
            "{what}: frame {f}: frame {g} is as close ({wrong:e}), the check could not tell frames apart"
        );
    }
}

#[test]
fn decoded_sample_in_threejs() {
    let sample = support::crate_root().join("samples/waving_cloth.glb");
    let dir = support::tempdir();
    let decoded = encode_decode(&sample, dir.path(), "waving_cloth");
    check_file(&decoded, "waving_cloth decoded");
}

#[test]
fn shared_per_frame_file_in_threejs() {
    let Some(horse) = support::shared_file("horse-gallop/horse-gallop.glb") else { return };
    // The original (STEP, one-hot weights, frame 0 in the base) and our decoded file (LINEAR).
    check_file(&horse, "horse-gallop original");
    let dir = support::tempdir();
    let decoded = encode_decode(&horse, dir.path(), "horse-gallop");
    check_file(&decoded, "horse-gallop decoded");
}
