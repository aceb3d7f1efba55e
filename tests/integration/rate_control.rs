//! Rate control (`encode --target-bpfv/--target-sted/--target-kg`): the chosen stream meets
//! its target when measured independently from the written file, the search is
//! reproducible, and a target that cannot be met says the nearest reachable value.

use crate::support;

use coddyac::codec::rate::{self, RateError, RateOptions, Target};
use coddyac::codec::{self, Params};
use serde_json::Value;
use std::path::Path;
use std::process::{Command, Output};

fn coddyac(dir: &Path, args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_coddyac")).current_dir(dir).args(args).output().expect("cannot run coddyac")
}

fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

fn ok_json(dir: &Path, args: &[&str]) -> Value {
    let o = coddyac(dir, args);
    assert_eq!(o.status.code(), Some(0), "coddyac {args:?} failed:\nstdout: {}\nstderr: {}", text(&o.stdout), text(&o.stderr));
    serde_json::from_slice(&o.stdout).unwrap_or_else(|e| panic!("coddyac {args:?}: not JSON ({e}): {}", text(&o.stdout)))
}

fn sample(dir: &Path, name: &str) -> String {
    let file = format!("{name}.glb");
    let o = coddyac(dir, &["sample", name, "-o", &file]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    file
}

/// Decodes `compressed` the default way and measures it against `original` with
/// `coddyac metrics`: (STED, KG) of the file a user gets.
fn measured(dir: &Path, original: &str, compressed: &str) -> (f64, f64) {
    let decoded = format!("{compressed}.decoded.glb");
    let o = coddyac(dir, &["decode", compressed, "-o", &decoded]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let m = ok_json(dir, &["metrics", original, &decoded, "--json"]);
    let get = |k: &str| m[0]["metrics"][k].as_f64().unwrap_or_else(|| panic!("no {k} in {m}"));
    (get("sted"), get("kg"))
}

#[test]
fn each_target_is_met_by_the_written_file() {
    let tmp = support::tempdir();
    let dir = tmp.path();
    let input = sample(dir, "waving_cloth");
    for (flag, value) in [("--target-sted", 0.012), ("--target-bpfv", 0.9), ("--target-kg", 0.35)] {
        let out = format!("out{flag}.glb");
        let v = ok_json(dir, &["encode", &input, "-o", &out, flag, &value.to_string(), "--json"]);
        let item = &v["files"][0]["items"][0];
        let rc = &item["rate"];
        assert!(rc.is_object(), "no rate report: {item}");
        let trials = rc["trials"].as_array().unwrap();
        let chosen = &trials[rc["chosen"].as_u64().unwrap() as usize];
        assert!(trials.len() >= 2, "a search tries more than one point");
        assert!(rc["reason"].as_str().unwrap().contains("among"), "{rc}");
        // The report's own figures: the stream written is the chosen trial's.
        assert_eq!(chosen["bytes"], item["stream_bytes"], "{rc}");
        assert_eq!(item["params"], chosen["params"]);
        let bpfv = item["stream_bpfv"].as_f64().unwrap();
        // Independently: decode the written file as a user would and measure it.
        let (sted, kg) = measured(dir, &input, &out);
        match flag {
            "--target-sted" => {
                assert!(sted <= value, "STED {sted} over the target {value}");
                assert!(kg <= 1.0, "KG {kg} over the default bound");
            }
            "--target-bpfv" => {
                assert!(bpfv <= value, "stream bpfv {bpfv} over the target {value}");
                assert!(kg <= 1.0, "KG {kg} over the default bound");
            }
            _ => assert!(kg <= value, "KG {kg} over the target {value}"),
        }
        // The frontier is non-dominated and ordered by size.
        let front: Vec<&Value> = rc["frontier"].as_array().unwrap().iter().map(|i| &trials[i.as_u64().unwrap() as usize]).collect();
        assert!(!front.is_empty());
        let err = |t: &Value| if flag == "--target-kg" { t["kg"].as_f64().unwrap() } else { t["sted"].as_f64().unwrap() };
        for w in front.windows(2) {
            assert!(w[0]["bytes"].as_u64() <= w[1]["bytes"].as_u64() && err(w[1]) < err(w[0]), "frontier out of order: {rc}");
        }
        let r = support::validator(dir.join(&out));
        assert!(r.fatal.is_none() && r.errors == 0, "{}", r.error_summary());
    }
}

#[test]
fn the_search_is_reproducible_and_its_stream_is_a_plain_encode() {
    let anim = coddyac::samples::generate("twisting_bar").expect("sample");
    let options = RateOptions::new(Target::Sted(0.01));
    let a = rate::search(&anim, &options).expect("search");
    let b = rate::search(&anim, &options).expect("search");
    assert_eq!(a.encoded.bytes, b.encoded.bytes);
    assert_eq!(a.params, b.params);
    // Anyone can make the same stream again from the reported settings.
    assert_eq!(codec::encode(&anim, &a.params).unwrap(), a.encoded.bytes);
    let t = &a.trials[a.chosen];
    assert!(t.feasible && t.sted <= 0.01 && t.kg <= 1.0, "{t:?}");
    // Nothing feasible among the trials is smaller than the chosen one.
    for x in a.trials.iter().filter(|x| x.feasible) {
        assert!(x.bytes >= t.bytes, "trial {x:?} is feasible and smaller than the chosen {t:?}");
    }
    // A progress callback hears every trial, in order, and changes nothing.
    let heard = std::sync::Arc::new(std::sync::Mutex::new(Vec::new()));
    let log = heard.clone();
    let told = RateOptions {
        progress: Some(rate::Progress(std::sync::Arc::new(move |p: &rate::TrialProgress| {
            log.lock().unwrap().push((p.trials, p.spent, p.budget, p.best_bytes, p.stage.to_string()));
        }))),
        ..options.clone()
    };
    let c = rate::search(&anim, &told).expect("search");
    assert_eq!(c.encoded.bytes, a.encoded.bytes, "the callback changed the stream");
    let heard = heard.lock().unwrap();
    assert_eq!(heard.len(), a.trials.len(), "one call per trial");
    for (i, (n, spent, budget, best, stage)) in heard.iter().enumerate() {
        assert!(*n == i + 1 && spent >= n && stage == &a.trials[i].stage, "call {i}: {n} {spent}/{budget} {stage}");
        let smallest = a.trials[..=i].iter().filter(|t| t.feasible).map(|t| t.bytes).min();
        assert_eq!(*best, smallest, "call {i}: best so far");
    }
    // The PCA in the edge metric is tried last, beyond the budget: the search with the plain
    // PCA alone makes the same trials up to there, and a stream no smaller.
    let plain = rate::search(&anim, &RateOptions { edge_metric: 0.0, ..options.clone() }).expect("search");
    assert!(plain.trials.iter().all(|t| t.params.edge_metric_weight == 0.0 && !t.stage.contains("metric")));
    let first = a.trials.iter().position(|t| t.params.edge_metric_weight > 0.0).expect("a trial in the edge metric");
    assert_eq!(a.trials[first].stage, "PCA in the edge metric");
    assert_eq!(a.trials[first].params.edge_metric_weight, codec::DEFAULT_EDGE_METRIC);
    for (x, y) in a.trials[..first].iter().zip(&plain.trials) {
        assert!(x.params == y.params && x.bytes == y.bytes, "{x:?} against {y:?}");
    }
    assert!(a.encoded.bytes.len() <= plain.encoded.bytes.len(), "{} > {}", a.encoded.bytes.len(), plain.encoded.bytes.len());
    // Every trial of a STED target fits the feature vectors to the edges, and a KG target's
    // never (the fit trades the vertices' error for the edges'). A fixed cluster count keeps
    // that search short.
    assert!(a.trials.iter().all(|t| t.params.edge_fit_weight == codec::DEFAULT_EDGE_FIT), "a trial without the fit");
    let kg_options = RateOptions { base: Params { clusters: 7, ..Params::default() }, fixed_clusters: true, ..RateOptions::new(Target::Kg(0.5)) };
    let kg = rate::search(&anim, &kg_options).expect("search");
    assert!(kg.trials.iter().all(|t| t.params.edge_fit_weight == 0.0), "a KG target fitted");
    for bad in [f64::NAN, -1.0, 1e9] {
        let err = rate::search(&anim, &RateOptions { edge_fit: bad, ..options.clone() }).map(|o| o.reason).unwrap_err();
        assert!(matches!(err, RateError::InvalidTarget(ref e) if e.contains("edge fit weight")), "{bad}: {err:?}");
    }
    // A fixed cluster count is kept.
    let fixed = RateOptions { base: Params { clusters: 7, ..Params::default() }, fixed_clusters: true, ..options };
    let f = rate::search(&anim, &fixed).expect("search");
    assert!(f.trials.iter().all(|t| t.params.clusters == 7));
}

#[test]
fn unreachable_targets_name_the_nearest_value() {
    let anim = coddyac::samples::generate("waving_cloth").expect("sample");
    match rate::search(&anim, &RateOptions::new(Target::Sted(0.0))) {
        Err(RateError::Unreachable { nearest, detail, .. }) => {
            assert!(nearest > 0.0 && nearest.is_finite(), "{detail}");
            assert!(detail.contains(&format!("{nearest:.6}")), "{detail}");
        }
        other => panic!("STED 0 should be unreachable: {:?}", other.map(|o| o.reason)),
    }
    match rate::search(&anim, &RateOptions::new(Target::Bpfv(0.001))) {
        Err(RateError::Unreachable { nearest, detail, .. }) => {
            assert!(nearest > 0.001, "{detail}");
            assert!(detail.contains("smallest stream"), "{detail}");
        }
        other => panic!("0.001 bpfv should be unreachable: {:?}", other.map(|o| o.reason)),
    }

    // The command says so and exits 1 without writing anything; bad values are refused.
    let tmp = support::tempdir();
    let dir = tmp.path();
    let input = sample(dir, "waving_cloth");
    let o = coddyac(dir, &["encode", &input, "-o", "x.glb", "--target-sted", "0"]);
    assert_eq!(o.status.code(), Some(1));
    let err = text(&o.stderr);
    assert!(err.contains(&input) && err.contains("cannot be reached") && err.contains("lowest STED reached"), "{err}");
    assert!(!dir.join("x.glb").exists());
    let o = coddyac(dir, &["encode", &input, "-o", "x.glb", "--target-bpfv=-1"]);
    assert_eq!(o.status.code(), Some(1), "{}", text(&o.stderr));
    assert!(text(&o.stderr).contains("must be a finite number"), "{}", text(&o.stderr));
    // A target with explicit bits is a usage error.
    let o = coddyac(dir, &["encode", &input, "-o", "x.glb", "--target-bpfv", "1", "--feature-bits", "9"]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o.stderr));
}

#[test]
fn real_animation_meets_dracos_sted() {
    // horse-gallop at the STED that Draco reaches with 12 quantisation bits per frame
    // (docs/compare/horse-gallop): the chosen stream meets it as a user decodes it.
    let Some(file) = support::shared_file("horse-gallop/horse-gallop.glb") else {
        eprintln!("shared data absent: ../shared/data/horse-gallop");
        return;
    };
    let tmp = support::tempdir();
    let dir = tmp.path();
    let input = file.display().to_string();
    let v = ok_json(dir, &["encode", &input, "-o", "h.glb", "--target-sted", "0.0152", "--json"]);
    let item = &v["files"][0]["items"][0];
    let (sted, kg) = measured(dir, &input, "h.glb");
    assert!(sted <= 0.0152 && kg <= 1.0, "STED {sted}, KG {kg}");
    eprintln!("horse-gallop --target-sted 0.0152: {} B, {} bpfv, STED {sted}, KG {kg}; {}", item["stream_bytes"], item["stream_bpfv"], item["rate"]["reason"]);
}

#[test]
fn the_rate_distortion_step_rule_is_an_encoder_choice_within_bounds() {
    let anim = coddyac::samples::generate("twisting_bar").expect("sample");
    let spread = Params { feature_bits: 11, basis_bits: 9, ..Params::default() };
    let rd = Params { rd_basis_steps: true, ..spread.clone() };
    let (a, b) = (codec::encode(&anim, &spread).unwrap(), codec::encode(&anim, &rd).unwrap());
    assert_ne!(a, b, "the rule moves the basis steps");
    // The decoder needs nothing new: the steps are in the stream.
    let d = codec::decode(&b).expect("decodes");
    assert_eq!(d.animation.frame_count, anim.frame_count);
    // Off, the option is not in the settings' JSON (one-shot reports keep their bytes).
    assert!(!serde_json::to_string(&spread).unwrap().contains("rd_basis_steps"));
    assert!(serde_json::to_string(&rd).unwrap().contains("\"rd_basis_steps\":true"));
    // The basis bits are an offset from the optimum under the rule: at most 8 bits.
    let far = Params { basis_bits: 20, ..rd };
    assert!(codec::encode(&anim, &far).is_err());
}
