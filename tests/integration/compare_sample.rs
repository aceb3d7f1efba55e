//! `coddyac compare` end to end on a generated sample: every output is written, the CSV holds
//! every codec family, the charts decode, a missing tool is said plainly, and the Draco vertex
//! correspondence is exact enough that a fine quantisation measures as a tiny error.

use crate::support;

use coddyac::compare::{self, Options, Tools};
use std::path::Path;
use std::process::Command;

fn write_sample(dir: &Path) -> std::path::PathBuf {
    let a = coddyac::samples::generate("waving_cloth").expect("sample exists");
    let doc = coddyac::gltf::document_from_animation(&a, "waving_cloth").expect("document");
    let path = dir.join("waving_cloth.glb");
    doc.save(&path).expect("save sample");
    path
}

fn csv_rows(path: &Path) -> Vec<Vec<String>> {
    let text = std::fs::read_to_string(path).expect("points.csv");
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().expect("header").split(',').collect();
    assert_eq!(&header[..7], &["codec", "setting", "bytes", "file_bytes", "bpfv", "kg", "sted"]);
    // The notes may hold commas inside quotes; the first columns never do.
    lines.map(|l| l.split(',').map(str::to_string).collect()).collect()
}

#[test]
fn compare_command_writes_every_output() {
    let tmp = support::tempdir();
    let input = write_sample(tmp.path());
    let out = tmp.path().join("cmp");
    let status = Command::new(env!("CARGO_BIN_EXE_coddyac"))
        .args(["compare", input.to_str().unwrap(), "--out", out.to_str().unwrap(), "--quick"])
        .status()
        .expect("run coddyac");
    assert!(status.success(), "coddyac compare failed: {status}");
    for f in ["points.csv", "points.json", "rd_sted.svg", "rd_sted.png", "rd_kg.svg", "rd_kg.png", "report.md"] {
        let p = out.join(f);
        assert!(p.is_file() && std::fs::metadata(&p).unwrap().len() > 0, "{f} missing or empty");
    }
    let rows = csv_rows(&out.join("points.csv"));
    for codec in [compare::OURS, compare::OURS_DEBLOCKED, compare::DRACO, compare::GLTFPACK, compare::GLTF_TRANSFORM] {
        assert!(rows.iter().any(|r| r[0] == codec), "no {codec} rows in points.csv");
    }
    let (v, f) = (1200.0, 60.0); // waving_cloth
    for r in &rows {
        let bytes: f64 = r[2].parse().unwrap();
        let bpfv: f64 = r[4].parse().unwrap();
        let (kg, sted): (f64, f64) = (r[5].parse().unwrap(), r[6].parse().unwrap());
        assert!(bytes > 0.0 && (bpfv - bytes * 8.0 / (v * f)).abs() < 1e-4, "bpfv of {r:?}");
        assert!(kg.is_finite() && kg >= 0.0 && sted.is_finite() && sted >= 0.0, "metrics of {r:?}");
    }
    // Coarser Draco quantisation must cost fewer bytes and give a larger error.
    let draco: Vec<&Vec<String>> = rows.iter().filter(|r| r[0] == compare::DRACO).collect();
    assert_eq!(draco.len(), 2);
    let (q10, q12) = (draco[0], draco[1]);
    assert!(q10[2].parse::<u64>().unwrap() < q12[2].parse::<u64>().unwrap());
    assert!(q10[5].parse::<f64>().unwrap() > q12[5].parse::<f64>().unwrap());
    for png in ["rd_sted.png", "rd_kg.png"] {
        let img = image::open(out.join(png)).expect("PNG decodes");
        assert_eq!((img.width(), img.height()), (1000, 700));
        // Not a blank canvas: a chart has dark pixels (axes, text) and coloured ones (lines).
        let rgb = img.to_rgb8();
        let dark = rgb.pixels().filter(|p| p.0.iter().all(|&c| c < 60)).count();
        let red = rgb.pixels().filter(|p| p.0[0] > 180 && p.0[1] < 80 && p.0[2] < 80).count();
        assert!(dark > 500 && red > 50, "{png}: {dark} dark and {red} red pixels");
    }
    let svg = std::fs::read_to_string(out.join("rd_sted.svg")).unwrap();
    assert!(svg.contains("bpfv") && svg.contains("STED") && svg.contains("draco"), "SVG lacks its labels");
    let json: serde_json::Value = serde_json::from_slice(&std::fs::read(out.join("points.json")).unwrap()).unwrap();
    assert_eq!(json["points"].as_array().unwrap().len(), rows.len());
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(md.contains("## Winner at each error level") && md.contains("| draco | -qp 12 |"), "report.md:\n{md}");
}

#[test]
fn missing_tools_are_reported_and_ours_still_runs() {
    let tmp = support::tempdir();
    let input = write_sample(tmp.path());
    let mut opts = Options::new(tmp.path().join("cmp"));
    opts.quick = true;
    opts.tools = Tools::default(); // nothing found
    let s = compare::run(&input, &opts).expect("compare runs without external tools");
    assert!(s.points.iter().all(|p| p.codec == compare::OURS || p.codec == compare::OURS_DEBLOCKED));
    assert_eq!(s.points.len(), 4, "two quick settings, plain and deblocked");
    let md = std::fs::read_to_string(&s.report).unwrap();
    assert!(md.contains("Draco") && md.contains("was not found") && md.contains("glTF-Transform"), "report.md:\n{md}");
    assert!(tmp.path().join("cmp/rd_sted.png").is_file());
}

#[test]
fn draco_correspondence_is_exact_at_fine_quantisation() {
    let tools = Tools::find();
    assert!(tools.draco_encoder.is_some(), "draco_encoder not found: run `bash setup.sh`");
    let tmp = support::tempdir();
    let input = write_sample(tmp.path());
    let mut opts = Options::new(tmp.path().join("cmp"));
    opts.codecs = vec!["draco".into()];
    opts.draco_qp = Some(vec![8, 16]);
    let s = compare::run(&input, &opts).unwrap();
    let (q8, q16) = (&s.points[0], &s.points[1]);
    // At 16 bits the step is 1/65535 of the extent: a wrong match would show as a large error.
    assert!(q16.kg < 0.01 && q16.sted < 1e-3, "qp 16: KG {} STED {}", q16.kg, q16.sted);
    // The lattice bound: every coordinate is off by at most half a step, so KG is bounded
    // by sqrt(3)·step/2 relative to the spread; at 8 bits the error must be clearly visible.
    assert!(q8.kg > 20.0 * q16.kg, "qp 8 KG {} vs qp 16 KG {}", q8.kg, q16.kg);
}
