//! The `coddyac` command: every subcommand on a generated sample, outputs judged by the Khronos
//! validator, JSON outputs parsed, and the exit codes of the failure cases.

use crate::support;

use serde_json::Value;
use std::path::Path;
use std::process::{Command, Output};

fn coddyac(dir: &Path, args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_coddyac")).current_dir(dir).args(args).output().expect("cannot run coddyac")
}

fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

/// Runs and asserts the exit code; returns stdout.
fn ok(dir: &Path, args: &[&str]) -> String {
    let o = coddyac(dir, args);
    assert_eq!(o.status.code(), Some(0), "coddyac {args:?} failed:\nstdout: {}\nstderr: {}", text(&o.stdout), text(&o.stderr));
    text(&o.stdout)
}

fn fails(dir: &Path, args: &[&str], code: i32) -> String {
    let o = coddyac(dir, args);
    assert_eq!(o.status.code(), Some(code), "coddyac {args:?}: wanted exit {code}\nstdout: {}\nstderr: {}", text(&o.stdout), text(&o.stderr));
    text(&o.stderr)
}

fn files_in(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
    v.sort();
    v
}

fn assert_valid(dir: &Path, names: &[&str]) {
    let paths: Vec<_> = names.iter().map(|n| dir.join(n)).collect();
    for (p, r) in paths.iter().zip(support::validator_many(&paths)) {
        assert!(r.fatal.is_none(), "{}: {:?}", p.display(), r.fatal);
        assert_eq!(r.errors, 0, "{}: validator errors:\n{}", p.display(), r.error_summary());
    }
}

#[test]
fn inspect_samba() {
    let Some(samba) = support::shared_file("samba/samba.glb") else { return };
    let dir = support::tempdir();
    let s = samba.to_str().unwrap();
    let out = ok(dir.path(), &["inspect", s]);
    assert!(out.contains("9971 vertices") && out.contains("19938 triangles") && out.contains("175 frames"), "{out}");
    let j: Value = serde_json::from_str(&ok(dir.path(), &["inspect", s, "--json"])).expect("inspect --json is JSON");
    let anims = j["animations"].as_array().unwrap();
    assert_eq!(anims.len(), 1);
    assert_eq!((anims[0]["vertices"].as_u64(), anims[0]["triangles"].as_u64(), anims[0]["frames"].as_u64()), (Some(9971), Some(19938), Some(175)));
}

#[test]
fn every_command_on_a_sample() {
    let dir = support::tempdir();
    let d = dir.path();
    let out = ok(d, &["sample", "waving_cloth", "-o", "x.glb"]);
    assert!(out.starts_with("waving_cloth:") && out.contains("vertices"), "{out}");

    let out = ok(d, &["encode", "x.glb", "-o", "y.glb", "--report", "rep.json"]);
    for line in ["x.glb -> y.glb", "clusters", "stream ", "bpfv", "KG ", "STED ", "deblocked:", "encoded 1 of 1 file(s)"] {
        assert!(out.contains(line), "encode summary lacks {line:?}:\n{out}");
    }
    let rep: Value = serde_json::from_str(&std::fs::read_to_string(d.join("rep.json")).unwrap()).expect("--report is JSON");
    let item = &rep["files"][0]["items"][0];
    assert!(item["stream_bytes"].as_u64().unwrap() > 0 && item["plain"]["kg"].as_f64().unwrap() > 0.0, "{rep}");
    let j: Value = serde_json::from_str(&ok(d, &["encode", "x.glb", "-o", "y2.glb", "--json", "--quality", "low"])).expect("encode --json is JSON");
    assert!(j["files"][0]["items"][0]["stream_bytes"].as_u64().unwrap() > 0);

    let out = ok(d, &["decode", "y.glb", "-o", "z.glb"]);
    assert!(out.contains("1 stream(s) decoded") && out.contains("deblocking auto"), "{out}");
    let out = ok(d, &["decode", "y.glb", "-o", "z_off.glb", "--deblock", "off"]);
    assert!(out.contains("deblocking off"), "{out}");
    let j: Value = serde_json::from_str(&ok(d, &["decode", "y.glb", "-o", "z_json.glb", "--json"])).expect("decode --json is JSON");
    assert_eq!(j["output_bytes"].as_u64(), Some(std::fs::metadata(d.join("z_json.glb")).unwrap().len()), "{j}");
    let s = &j["streams"][0];
    assert!(s["vertices"].as_u64().is_some_and(|v| v > 0) && s["vertices"] == item["vertices"] && s["frames"] == item["frames"], "{j}\n{item}");
    assert!(s["stream_bytes"] == item["stream_bytes"] && s["deblock"].is_string(), "{j}");
    assert!(std::fs::read(d.join("z_json.glb")).unwrap() == std::fs::read(d.join("z.glb")).unwrap(), "--json changed the file");

    // A closed stdout (`… --json | head -1`) ends the job quietly, not with a panic.
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_coddyac"))
        .current_dir(d)
        .args(["encode", "x.glb", "-o", "piped.glb", "--json"])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    drop(child.stdout.take());
    let done = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&done.stderr);
    assert!(done.status.success() && !err.contains("panicked"), "{:?}: {err}", done.status);

    let j: Value = serde_json::from_str(&ok(d, &["metrics", "x.glb", "z.glb", "--json"])).expect("metrics --json is JSON");
    let m = &j[0]["metrics"];
    for k in ["kg", "sted", "sted_spatial", "sted_temporal", "max_error", "rms_error"] {
        assert!(m[k].as_f64().is_some_and(|x| x.is_finite() && x >= 0.0), "metrics.{k}: {j}");
    }
    // The decoded file's KG is the one the encode report gives for the default (signalled) deblocking.
    let stated = item["signalled"]["kg"].as_f64().unwrap();
    let measured = m["kg"].as_f64().unwrap();
    assert!((stated - measured).abs() <= 1e-9 * stated, "metrics KG {measured} vs encode report {stated}");
    let out = ok(d, &["metrics", "x.glb", "z.glb"]);
    assert!(out.contains("KG ") && out.contains("STED "), "{out}");

    let out = ok(d, &["roundtrip", "x.glb", "-o", "r.glb", "--report", "rt.json"]);
    assert!(out.contains("x.glb -> r.glb") && out.contains("KG "), "{out}");
    let rt: Value = serde_json::from_str(&std::fs::read_to_string(d.join("rt.json")).unwrap()).expect("roundtrip report is JSON");
    assert!(rt["compressed_bytes"].as_u64().unwrap() > 0);

    let out = ok(d, &["convert", "x.glb", "-o", "c.gltf"]);
    assert!(out.contains("x.glb -> c.gltf") && out.contains("1 animation(s)"), "{out}");

    assert_valid(d, &["x.glb", "y.glb", "y2.glb", "z.glb", "z_off.glb", "r.glb", "c.gltf"]);
    assert!(files_in(d).iter().all(|f| !f.ends_with(".tmp")), "temp files left: {:?}", files_in(d));
}

#[test]
fn exit_codes() {
    let dir = support::tempdir();
    let d = dir.path();
    ok(d, &["sample", "twisting_bar", "-o", "x.glb"]);
    let original = std::fs::read(d.join("x.glb")).unwrap();

    // Usage errors: 2.
    fails(d, &["encode", "x.glb", "-o", "y.glb", "--no-such-flag"], 2);
    fails(d, &["frobnicate"], 2);
    fails(d, &["encode", "x.glb"], 2);

    // A missing input: 1, named on stderr.
    let e = fails(d, &["encode", "missing-input.glb", "-o", "y.glb"], 1);
    assert!(e.contains("missing-input.glb"), "{e}");
    let e = fails(d, &["inspect", "missing-input.glb"], 1);
    assert!(e.contains("missing-input.glb"), "{e}");

    // Decoding a file without streams: 1.
    let e = fails(d, &["decode", "x.glb", "-o", "z.glb"], 1);
    assert!(e.contains("x.glb") && e.contains("streams"), "{e}");
    assert!(!d.join("z.glb").exists());

    // -o equal to the input: 1, the input unchanged.
    for cmd in ["encode", "convert", "roundtrip"] {
        let e = fails(d, &[cmd, "x.glb", "-o", "x.glb"], 1);
        assert!(e.contains("x.glb"), "{cmd}: {e}");
        fails(d, &[cmd, "x.glb", "-o", "./x.glb"], 1);
        assert!(std::fs::read(d.join("x.glb")).unwrap() == original, "{cmd} changed its input");
    }
    ok(d, &["encode", "x.glb", "-o", "y.glb"]);
    let compressed = std::fs::read(d.join("y.glb")).unwrap();
    fails(d, &["decode", "y.glb", "-o", "y.glb"], 1);
    assert!(std::fs::read(d.join("y.glb")).unwrap() == compressed, "decode changed its input");

    // A failed encode leaves neither an output nor a temp file.
    std::fs::write(d.join("bad.glb"), b"glTF this is not").unwrap();
    let before = files_in(d);
    let e = fails(d, &["encode", "bad.glb", "-o", "bad-out.glb"], 1);
    assert!(e.contains("bad.glb"), "{e}");
    fails(d, &["encode", "x.glb", "-o", "out.txt"], 1);
    fails(d, &["encode", "x.glb", "-o", "no-such-dir/deeper/out.glb"], 1);
    // Encoding a compressed file again is refused (its positions are not stored).
    let e = fails(d, &["encode", "y.glb", "-o", "again.glb"], 1);
    assert!(e.contains("y.glb") && e.contains("already compressed"), "{e}");
    assert_eq!(files_in(d), before, "a failed encode left files behind");
}

#[test]
fn many_inputs() {
    let dir = support::tempdir();
    let d = dir.path();
    ok(d, &["sample", "waving_cloth", "-o", "a.glb"]);
    ok(d, &["sample", "bending_tube", "-o", "b.glb"]);
    let out = ok(d, &["encode", "a.glb", "b.glb", "-o", "outdir/"]);
    assert!(out.contains("encoded 2 of 2 file(s)"), "{out}");
    assert_eq!(files_in(&d.join("outdir")), vec!["a.glb", "b.glb"]);
    assert_valid(&d.join("outdir"), &["a.glb", "b.glb"]);
    // Each output is the single-file encode of its input.
    ok(d, &["encode", "b.glb", "-o", "b-alone.glb"]);
    assert!(std::fs::read(d.join("outdir/b.glb")).unwrap() == std::fs::read(d.join("b-alone.glb")).unwrap(), "parallel encode differs");

    // One failing input: exit 1, the other still written.
    std::fs::write(d.join("broken.glb"), b"{ not json").unwrap();
    let o = coddyac(d, &["encode", "a.glb", "broken.glb", "-o", "out2"]);
    assert_eq!(o.status.code(), Some(1), "stderr: {}", text(&o.stderr));
    assert!(text(&o.stderr).contains("broken.glb"), "{}", text(&o.stderr));
    assert!(text(&o.stdout).contains("encoded 1 of 2 file(s)"), "{}", text(&o.stdout));
    assert_eq!(files_in(&d.join("out2")), vec!["a.glb"]);
    assert_valid(&d.join("out2"), &["a.glb"]);
}

/// Rate control's choice, read back with `--params` from its JSON report or as the `params`
/// object alone, gives the same file without a search; a flag overrides it; a misspelt field,
/// items with different settings and a target beside it are refused.
#[test]
fn params_from_a_report_repeat_rate_controls_choice() {
    let dir = support::tempdir();
    let sample = Path::new(env!("CARGO_MANIFEST_DIR")).join("samples/waving_cloth.glb");
    let s = sample.to_str().unwrap();
    let report = ok(dir.path(), &["encode", s, "-o", "searched.glb", "--target-sted", "0.006", "--reorder", "--json"]);
    std::fs::write(dir.path().join("report.json"), &report).unwrap();
    ok(dir.path(), &["encode", s, "-o", "again.glb", "--params", "report.json"]);
    let bytes = |n: &str| std::fs::read(dir.path().join(n)).unwrap();
    assert!(bytes("searched.glb") == bytes("again.glb"), "--params from the report gave another file");

    let j: Value = serde_json::from_str(&report).unwrap();
    let params = &j["files"][0]["items"][0]["params"];
    std::fs::write(dir.path().join("params.json"), params.to_string()).unwrap();
    ok(dir.path(), &["encode", s, "-o", "object.glb", "--params", "params.json"]);
    assert!(bytes("searched.glb") == bytes("object.glb"), "--params from the params object gave another file");

    let k = params["clusters"].as_u64().unwrap() + 1;
    let out: Value = serde_json::from_str(&ok(dir.path(), &["encode", s, "-o", "more.glb", "--params", "params.json", "--clusters", &k.to_string(), "--json"])).unwrap();
    assert_eq!(out["files"][0]["items"][0]["params"]["clusters"].as_u64(), Some(k));

    let mut misspelt = params.clone();
    misspelt["feature_bitz"] = Value::from(11);
    std::fs::write(dir.path().join("misspelt.json"), misspelt.to_string()).unwrap();
    let err = fails(dir.path(), &["encode", s, "-o", "x.glb", "--params", "misspelt.json"], 1);
    assert!(err.contains("misspelt.json") && err.contains("feature_bitz"), "{err}");

    let mut two = j.clone();
    let mut other = two["files"][0]["items"][0].clone();
    other["params"]["clusters"] = Value::from(k);
    two["files"][0]["items"].as_array_mut().unwrap().push(other);
    std::fs::write(dir.path().join("two.json"), two.to_string()).unwrap();
    let err = fails(dir.path(), &["encode", s, "-o", "x.glb", "--params", "two.json"], 1);
    assert!(err.contains("$.files[0].items[1].params differs from $.files[0].items[0].params"), "{err}");

    fails(dir.path(), &["encode", s, "-o", "x.glb", "--params", "report.json", "--target-sted", "0.01"], 2);

    // Every setting has a flag: quarter bits, the rate–distortion steps and the equal-slope
    // sizes spelt as flags give the file that the same settings in JSON give.
    let mut rich = params.clone();
    rich["feature_quarters"] = Value::from(2);
    rich["basis_quarters"] = Value::from(1);
    rich["rd_basis_steps"] = Value::from(true);
    rich["basis_size"] = serde_json::json!({"Lagrangian": 0.75});
    rich["edge_metric_weight"] = Value::from(2.5);
    rich["edge_fit_weight"] = Value::from(7.5);
    std::fs::write(dir.path().join("rich.json"), rich.to_string()).unwrap();
    ok(dir.path(), &["encode", s, "-o", "rich.glb", "--params", "rich.json"]);
    let preset: Value = serde_json::from_str(&ok(dir.path(), &["encode", s, "-o", "x.glb", "--json"])).unwrap();
    for key in ["max_basis", "edge_adaptive_steps", "signal_deblocking"] {
        assert_eq!(rich[key], preset["files"][0]["items"][0]["params"][key], "{key}: the flags below start from the preset");
    }
    let num = |k: &str| rich[k].as_f64().unwrap();
    let (error, clusters, segment) = (rich["pca_error"].to_string(), rich["clusters"].to_string(), rich["segment_frames"].to_string());
    let (fb, bb) = ((num("feature_bits") + 0.5).to_string(), (num("basis_bits") + 0.25).to_string());
    let mut flags = vec!["encode", s, "-o", "flags.glb", "--error", &error, "--clusters", &clusters, "--segment-frames", &segment];
    flags.extend(["--feature-bits", &fb, "--basis-bits", &bb, "--rd-basis-steps", "--basis-sizes", "equal-slope:0.75", "--edge-metric", "2.5", "--edge-fit", "7.5"]);
    if rich["reorder_vertices"] == true {
        flags.push("--reorder");
    }
    ok(dir.path(), &flags);
    assert!(bytes("rich.glb") == bytes("flags.glb"), "the flags gave another file than the same settings in JSON");
    // A whole number of bits over a report's quarters sets the quarters to 0.
    let whole: Value = serde_json::from_str(&ok(dir.path(), &["encode", s, "-o", "x.glb", "--params", "rich.json", "--feature-bits", "11", "--json"])).unwrap();
    let p = &whole["files"][0]["items"][0]["params"];
    assert!(p["feature_bits"] == 11 && p.get("feature_quarters").is_none(), "{p}");
    let err = fails(dir.path(), &["encode", s, "-o", "x.glb", "--feature-bits", "12.3"], 2);
    assert!(err.contains("multiple of 0.25"), "{err}");
    let err = fails(dir.path(), &["encode", s, "-o", "x.glb", "--basis-sizes", "equal-slope:-1"], 2);
    assert!(err.contains("RHO"), "{err}");
    // The PCA's metric: the presets' is the paper's (weight 0, left out of the settings, as
    // in a report from before the metric), a weight asks for the edge metric, and nothing
    // but a weight is taken.
    assert!(preset["files"][0]["items"][0]["params"].get("edge_metric_weight").is_none(), "the presets' PCA is the plain one");
    ok(dir.path(), &["encode", s, "-o", "plain.glb"]);
    let metric: Value = serde_json::from_str(&ok(dir.path(), &["encode", s, "-o", "metric.glb", "--edge-metric", "4", "--json"])).unwrap();
    assert_eq!(metric["files"][0]["items"][0]["params"]["edge_metric_weight"], 4.0);
    assert!(bytes("plain.glb") != bytes("metric.glb"), "--edge-metric 4 gave the plain PCA's file");
    // The feature fit, alike: the presets project, a weight fits, and the fit keeps the
    // stream's layout (the same sections, the same basis bytes: only the feature vectors move).
    assert!(preset["files"][0]["items"][0]["params"].get("edge_fit_weight").is_none(), "the presets project orthogonally");
    let fit: Value = serde_json::from_str(&ok(dir.path(), &["encode", s, "-o", "fit.glb", "--edge-fit", "10", "--json"])).unwrap();
    let plain_report: Value = serde_json::from_str(&ok(dir.path(), &["encode", s, "-o", "plain.glb", "--json"])).unwrap();
    let (fi, pi) = (&fit["files"][0]["items"][0], &plain_report["files"][0]["items"][0]);
    assert_eq!(fi["params"]["edge_fit_weight"], 10.0);
    assert!(bytes("plain.glb") != bytes("fit.glb"), "--edge-fit 10 gave the orthogonal projection's file");
    assert_eq!(fi["sections"]["basis"], pi["sections"]["basis"], "the fit moved the basis");
    for bad in ["=-1", "=nan", "=1e9", "=four"] {
        for name in ["--edge-metric", "--edge-fit"] {
            let flag = format!("{name}{bad}");
            let err = fails(dir.path(), &["encode", s, "-o", "x.glb", &flag], 2);
            assert!(err.contains("weight"), "{name}{bad}: {err}");
        }
    }
    // A KG target never fits: asking for a fit there is refused, not ignored.
    let err = fails(dir.path(), &["encode", s, "-o", "x.glb", "--target-kg", "0.5", "--edge-fit", "10"], 2);
    assert!(err.contains("--edge-fit") && err.contains("--target-kg"), "{err}");
}
