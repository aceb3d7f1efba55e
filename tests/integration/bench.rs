//! `coddyac bench` and the benchmark library: the JSON has its fields, the figures are
//! positive and consistent with each other; the staged decode equals `pipeline::decode`;
//! decoding gives the same bits with 1 and 2 threads, on segmented clips too.
//! No timing thresholds: speed is measured by benchmarks, not asserted.

use crate::support;

use coddyac::codec::{self, Params};
use coddyac::deblock::DeblockParams;
use coddyac::gltf::Document;
use coddyac::{bench, pipeline, samples};
use serde_json::Value;
use std::process::Command;

fn run(args: &[&str]) -> Value {
    let o = Command::new(env!("CARGO_BIN_EXE_coddyac")).args(args).output().expect("cannot run coddyac");
    assert!(o.status.success(), "coddyac {args:?} failed: {}", String::from_utf8_lossy(&o.stderr));
    serde_json::from_slice(&o.stdout).unwrap_or_else(|e| panic!("not JSON ({e}): {}", String::from_utf8_lossy(&o.stdout)))
}

fn f(v: &Value, k: &str) -> f64 {
    v[k].as_f64().unwrap_or_else(|| panic!("{k} missing or not a number in {v}"))
}

/// Checks one file's figures against each other.
fn check_file(b: &Value, vertices: f64, frames: f64) {
    assert_eq!(f(b, "vertices"), vertices);
    assert_eq!(f(b, "vertex_frames"), vertices * frames);
    assert_eq!(f(b, "float32_bytes"), 12.0 * vertices * frames);
    if !b["encode_command_seconds"].is_null() {
        assert!(f(b, "encode_command_seconds") > 0.0);
    }
    for k in ["encode_seconds", "decode_seconds", "decode_staged_seconds", "write_frames_seconds", "stream_bytes", "compressed_file_bytes"] {
        assert!(f(b, k) > 0.0, "{k} = {}", b[k]);
    }
    let vf = vertices * frames;
    assert!((f(b, "encode_vertex_frames_per_second") * f(b, "encode_seconds") / vf - 1.0).abs() < 1e-9);
    assert!((f(b, "decode_vertex_frames_per_second") * f(b, "decode_seconds") / vf - 1.0).abs() < 1e-9);
    assert!((f(b, "decode_over_write_frames") * f(b, "write_frames_seconds") / f(b, "decode_seconds") - 1.0).abs() < 1e-9);
    assert!((f(b, "decode_over_write_frames_touched") * f(b, "write_frames_touched_seconds") / f(b, "decode_seconds") - 1.0).abs() < 1e-9);
    assert!(f(b, "compressed_file_bytes") >= f(b, "stream_bytes"));
    // Stage times sum to no more than the run they come from.
    let st = &b["decode_stages"];
    let codec: f64 = ["connectivity", "labels", "entropy", "reconstruction", "layout"].iter().map(|k| f(&st["codec"], k)).sum();
    let total = f(st, "parse") + codec + f(st, "deblock") + f(st, "write");
    assert!(total > 0.0 && total <= f(b, "decode_staged_seconds") * 1.0001, "stages {total} s, run {} s", b["decode_staged_seconds"]);
    assert!(f(&st["codec"], "reconstruction") > 0.0 && f(&st["codec"], "entropy") > 0.0);
    // Linux: peaks are read from /proc; the decoded frames alone need their float32 bytes.
    if std::path::Path::new("/proc/self/status").exists() {
        for k in ["encode_peak_rss_bytes", "decode_peak_rss_bytes"] {
            assert!(f(b, k) > f(b, "float32_bytes"), "{k} = {} below the frames' own {} bytes", b[k], b["float32_bytes"]);
        }
        assert!((f(b, "decode_peak_over_float32") - f(b, "decode_peak_rss_bytes") / f(b, "float32_bytes")).abs() < 1e-9);
        // Run from the coddyac executable, the decode peak is a fresh process's.
        assert_eq!(b["decode_peak_fresh_process"], Value::Bool(true));
    }
}

#[test]
fn bench_command_reports_consistent_figures_for_a_generated_sample() {
    let v = run(&["bench", "large-3000x40", "--threads", "1", "--repeat", "2", "--json"]);
    assert_eq!(v["threads"], 1);
    let files = v["files"].as_array().unwrap();
    assert_eq!(files.len(), 1);
    let b = &files[0];
    assert_eq!(b["threads"], 1);
    assert_eq!(b["repeat"], 2);
    // 54 × 55 grid (54 = ⌊√3000⌋, 55 = ⌊3000 / 54⌋).
    check_file(b, 54.0 * 55.0, 40.0);
    assert!(f(b, "encode_command_seconds") > 0.0);
}

#[test]
fn bench_command_on_a_file_and_the_scaling_run() {
    let dir = support::tempdir();
    let input = dir.path().join("cloth.glb");
    let a = samples::generate("waving_cloth").unwrap();
    coddyac::gltf::document_from_animation(&a, "cloth").unwrap().save(&input).unwrap();
    let v = run(&["bench", input.to_str().unwrap(), "--scaling", "--size", "400x10", "--size", "1600x20", "--repeat", "1", "--json"]);
    check_file(&v["files"][0], a.vertex_count as f64, a.frame_count as f64);
    let rows = v["scaling"].as_array().unwrap();
    assert_eq!(rows.len(), 2);
    for (r, (vx, fr)) in rows.iter().zip([(20.0 * 20.0, 10.0), (40.0 * 40.0, 20.0)]) {
        assert_eq!((f(r, "vertices"), f(r, "frames")), (vx, fr));
        check_file(&r["bench"], vx, fr);
        assert!(r["bench"]["encode_command_seconds"].is_null());
        assert!((f(r, "decode_seconds_per_mvf") - f(&r["bench"], "decode_seconds") / (vx * fr / 1e6)).abs() < 1e-9);
        assert!(["parse", "connectivity", "labels", "entropy", "reconstruction", "layout", "deblock", "write"].contains(&r["decode_dominant_stage"].as_str().unwrap()));
    }
}

#[test]
fn bench_command_refuses_bad_requests() {
    for args in [&["bench"][..], &["bench", "--size", "3x1", "--scaling"], &["bench", "no-such-file.glb"], &["bench", "large-100x10", "--threads", "0"]] {
        let o = Command::new(env!("CARGO_BIN_EXE_coddyac")).args(args).output().unwrap();
        assert!(!o.status.success(), "{args:?} succeeded");
        assert!(!o.stderr.is_empty());
    }
}

/// Our decode against Draco's and meshopt's: where the tools are installed, every figure is
/// there and the ratios are the times' ratios.
#[test]
fn decoder_comparison_has_every_figure() {
    let tools = coddyac::compare::Tools::find();
    let dir = support::tempdir();
    let input = dir.path().join("tube.glb");
    let a = samples::generate("bending_tube").unwrap();
    coddyac::gltf::document_from_animation(&a, "tube").unwrap().save(&input).unwrap();
    let d = bench::compare_decoders(&input, dir.path(), &tools, 1).unwrap();
    assert_eq!((d.vertices, d.frames), (a.vertex_count, a.frame_count));
    assert!(d.ours_seconds > 0.0 && d.ours_no_deblock_seconds > 0.0 && d.ours_bytes > 0);
    if tools.draco_decoder.is_some() && tools.draco_encoder.is_some() {
        let (s, up) = (d.draco_seconds.unwrap(), d.draco_startup_seconds.unwrap());
        assert!(s > 0.0 && up > 0.0 && d.draco_bytes.unwrap() > 0);
        assert!((d.draco_over_ours.unwrap() - s / d.ours_seconds).abs() < 1e-9);
        assert!((d.draco_minus_startup_over_ours.unwrap() - (s - up).max(0.0) / d.ours_seconds).abs() < 1e-9);
        // DracoPy: `setup.sh` installs it in tools/venv, and where that venv is there (as in CI)
        // its figure and ratio must be too.
        let venv = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tools/venv/bin/python3");
        if venv.is_file() {
            assert!(d.dracopy_seconds.is_some(), "tools/venv exists but DracoPy gave no figure: {:?}", d.notes);
        }
        if let Some(p) = d.dracopy_seconds {
            assert!(p > 0.0 && (d.dracopy_over_ours.unwrap() - p / d.ours_seconds).abs() < 1e-9);
        }
    } else {
        eprintln!("draco absent: Draco figures not checked");
        assert!(d.draco_seconds.is_none());
    }
    if tools.gltfpack.is_some() && tools.gltf_transform.is_some() {
        let s = d.meshopt_seconds.unwrap();
        assert!(s > 0.0 && d.meshopt_bytes.unwrap() > 0 && d.meshopt_startup_seconds.unwrap() > 0.0);
        assert!((d.meshopt_over_ours.unwrap() - s / d.ours_seconds).abs() < 1e-9);
    } else {
        eprintln!("meshopt tools absent: meshopt figures not checked");
    }
    // Scratch files are gone.
    let left: Vec<_> = std::fs::read_dir(dir.path()).unwrap().map(|e| e.unwrap().file_name()).collect();
    assert!(left.iter().all(|n| !n.to_string_lossy().starts_with(".bench-")), "{left:?}");
}

#[test]
fn staged_decode_equals_the_pipeline_decode() {
    let a = samples::generate("bending_tube").unwrap();
    let doc = coddyac::gltf::document_from_animation(&a, "tube").unwrap();
    let loaded = pipeline::Loaded {
        items: vec![(coddyac::gltf::find_animations(&doc, &Default::default()).unwrap().remove(0), a.clone())],
        doc,
        input_bytes: 0,
    };
    let compressed = pipeline::encode(&loaded, &Params::default(), "tube").unwrap().0.to_glb().unwrap();
    let (glb, frames, stages) = bench::decode_staged(&compressed, "tube").unwrap();
    let doc = Document::from_slice(&compressed, None, "tube").unwrap();
    let (out, streams) = pipeline::decode(&doc, None, &DeblockParams::default()).unwrap();
    assert_eq!(glb, out.to_glb().unwrap());
    assert_eq!(bench::decode_windowed(&compressed, "tube").unwrap().0, glb, "the windowed decode (coddyac decode's) gives another file");
    assert_eq!(frames.len(), 1);
    assert_eq!(frames[0].positions, streams[0].1.positions);
    assert!(stages.codec.total() > 0.0);
}

/// Decoding (reconstruction in parallel over clusters and frame tiles) gives the same bits for
/// 1 and 2 threads, with several segments and with deblocking.
#[test]
fn decoding_is_the_same_for_one_and_two_threads() {
    for (name, segment) in [("bending_tube", 256), ("bending_tube", 7), ("large-2500x45", 16)] {
        let a = samples::generate(name).unwrap();
        let bytes = codec::encode(&a, &Params { segment_frames: segment, ..Params::default() }).unwrap();
        let decode = |n: usize| {
            rayon::ThreadPoolBuilder::new().num_threads(n).build().unwrap().install(|| {
                let mut d = codec::decode(&bytes).unwrap();
                let plain = d.animation.positions.clone();
                d.deblock(codec::DeblockMode::Paper, &DeblockParams::default()).unwrap();
                (plain, d.animation.positions)
            })
        };
        let (one, two) = (decode(1), decode(2));
        assert!(one.0.iter().zip(&two.0).all(|(x, y)| x.to_bits() == y.to_bits()), "{name}/{segment}: decoded frames differ");
        assert!(one.1.iter().zip(&two.1).all(|(x, y)| x.to_bits() == y.to_bits()), "{name}/{segment}: deblocked frames differ");
        // And the decode is close to the input (the kernel's output lands at the right vertices and frames).
        let kg = coddyac::metrics::kg(&a, &codec::decode(&bytes).unwrap().animation).unwrap();
        assert!(kg < 5.0, "{name}/{segment}: KG {kg}");
    }
}

/// The encoder's peak memory (after loading) on a generated sample large enough that the
/// process's fixed ~10 MiB is under half the float32 frames: 12.7× before the STED context
/// stopped caching 4× the frames in f64 and the signalling stopped copying all frames, 6.8×
/// after, 2.7× since the load holds no copy beside the frames and the signalling decodes a
/// window of frames at a time (2 threads, this machine). The bound, the aim of three
/// times the frames, fails if a copy of the frames comes back.
#[test]
fn encode_peak_memory_stays_below_three_times_the_frames() {
    if !std::path::Path::new("/proc/self/status").exists() {
        return; // peaks are read from /proc
    }
    let v = run(&["bench", "large-40000x60", "--threads", "2", "--repeat", "1", "--json"]);
    let b = &v["files"][0];
    let ratio = f(b, "encode_peak_over_float32");
    assert!(ratio < 3.0, "encode peak {ratio:.2}× the float32 frames ({} bytes)", b["float32_bytes"]);
}
