//! Broken input end to end: every truncated prefix of a valid stream and of a valid compressed
//! glb is an error; the CLI's exit codes are those the README states (0 success, 1 bad input,
//! 2 usage); a failed run leaves no output file and does not touch its input; the same input and
//! options give the same bytes with 1 and 2 threads.

use crate::support;

use coddyac::codec;
use coddyac::deblock::DeblockParams;
use coddyac::gltf::Document;
use coddyac::pipeline::{self, DeblockMode};
use std::path::{Path, PathBuf};
use std::process::Command;

fn corpus(target: &str, name: &str) -> PathBuf {
    support::crate_root().join("fuzz/corpus").join(target).join(name)
}

#[test]
fn every_truncated_stream_is_an_error() {
    for name in ["grid5x4_f5.cdy", "grid8x6_f9.cdy", "twisting_bar_f3.cdy"] {
        let bytes = std::fs::read(corpus("stream_decode", name)).unwrap();
        codec::decode(&bytes).unwrap_or_else(|e| panic!("{name}: {e}"));
        for cut in 0..bytes.len() {
            let e = match codec::decode(&bytes[..cut]) {
                Ok(_) => panic!("{name}: the prefix of {cut} of {} bytes decoded", bytes.len()),
                Err(e) => e,
            };
            assert!(e.offset() <= cut, "{name}[..{cut}]: offset {} past the end: {e}", e.offset());
            assert!(e.to_string().contains("stream section"), "{e}");
        }
    }
}

#[test]
fn every_truncated_glb_is_an_error() {
    for name in ["grid4x3_f2.cdy.glb", "grid5x4_f5.cdy.glb"] {
        let bytes = std::fs::read(corpus("decode_path", name)).unwrap();
        let full = Document::from_slice(&bytes, None, name).unwrap();
        pipeline::decode(&full, Some(DeblockMode::Paper), &DeblockParams::default()).unwrap();
        for cut in 0..bytes.len() {
            let r = Document::from_slice(&bytes[..cut], None, name)
                .map_err(|e| e.to_string())
                .and_then(|d| pipeline::decode(&d, Some(DeblockMode::Paper), &DeblockParams::default()).map_err(|e| e.to_string()));
            match r {
                Ok(_) => panic!("{name}: the prefix of {cut} of {} bytes decoded", bytes.len()),
                Err(msg) => assert!(msg.starts_with(name), "error does not name the file: {msg}"),
            }
        }
    }
}

fn coddyac(args: &[&str], threads: Option<&str>) -> (i32, String) {
    let mut c = Command::new(env!("CARGO_BIN_EXE_coddyac"));
    c.args(args);
    if let Some(t) = threads {
        c.env("RAYON_NUM_THREADS", t);
    }
    let out = c.output().unwrap();
    (out.status.code().unwrap_or(-1), String::from_utf8_lossy(&out.stderr).into_owned())
}

fn names(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir).unwrap().flatten().map(|e| e.file_name().to_string_lossy().into_owned()).collect();
    v.sort();
    v
}

#[test]
fn exit_codes_and_failed_runs_leave_nothing() {
    let dir = support::tempdir();
    let d = dir.path();
    let s = |p: &Path| p.to_str().unwrap().to_string();
    // Usage errors: 2.
    assert_eq!(coddyac(&[], None).0, 2);
    assert_eq!(coddyac(&["frobnicate"], None).0, 2);
    assert_eq!(coddyac(&["encode"], None).0, 2);
    assert_eq!(coddyac(&["encode", "x.glb", "-o", "y.glb", "--clusters", "many"], None).0, 2);

    // Bad input: 1, no output file (nor a temporary one) left, the input unchanged.
    let good = std::fs::read(corpus("decode_path", "grid5x4_f5.cdy.glb")).unwrap();
    let cases: Vec<(&str, Vec<u8>)> = vec![
        ("garbage.glb", b"glTF\x02\0\0\0garbage".to_vec()),
        ("truncated.cdy.glb", good[..good.len() / 2].to_vec()),
        ("flipped.cdy.glb", {
            // A byte of the stream flipped (inside the binary chunk, past the JSON).
            let mut b = good.clone();
            let at = b.len() - 40;
            b[at] ^= 0x5a;
            b
        }),
    ];
    for (name, bytes) in &cases {
        let input = d.join(name);
        std::fs::write(&input, bytes).unwrap();
        let before = names(d);
        for cmd in ["decode", "encode", "inspect"] {
            let out = d.join(format!("out-{cmd}.glb"));
            let (code, err) = if cmd == "inspect" {
                coddyac(&[cmd, &s(&input)], None)
            } else {
                coddyac(&[cmd, &s(&input), "-o", &s(&out)], None)
            };
            if cmd == "decode" && *name == "flipped.cdy.glb" && code == 0 {
                // A flipped feature bit may still decode (to other positions): that is not a failure.
                std::fs::remove_file(&out).unwrap();
                continue;
            }
            if cmd == "inspect" && code == 0 {
                continue; // inspect of a compressed file reads only its JSON
            }
            assert_eq!(code, 1, "{cmd} {name}: exit {code}, stderr {err}");
            assert!(err.contains(name), "{cmd} {name}: error does not name the file: {err}");
            assert_eq!(names(d), before, "{cmd} {name} left files behind");
            assert_eq!(&std::fs::read(&input).unwrap(), bytes, "{cmd} {name} touched its input");
        }
    }

    // Success: 0; 1 and 2 threads give the same bytes.
    let input = d.join("in.glb");
    std::fs::copy(corpus("gltf_read", "grid8x6_f9.glb"), &input).unwrap();
    let original = std::fs::read(&input).unwrap();
    let mut outputs = Vec::new();
    for t in ["1", "2"] {
        let out = d.join(format!("t{t}.cdy.glb"));
        let (code, err) = coddyac(&["encode", &s(&input), "-o", &s(&out)], Some(t));
        assert_eq!(code, 0, "{err}");
        let dec = d.join(format!("t{t}.glb"));
        let (code, err) = coddyac(&["decode", &s(&out), "-o", &s(&dec)], Some(t));
        assert_eq!(code, 0, "{err}");
        outputs.push((std::fs::read(&out).unwrap(), std::fs::read(&dec).unwrap()));
    }
    assert!(outputs[0].0 == outputs[1].0, "encoded bytes differ between 1 and 2 threads");
    assert!(outputs[0].1 == outputs[1].1, "decoded bytes differ between 1 and 2 threads");
    assert_eq!(std::fs::read(&input).unwrap(), original, "encode touched its input");
    // Writing over the input is refused (1) and leaves it as it was.
    let (code, _) = coddyac(&["convert", &s(&input), "-o", &s(&input)], None);
    assert_eq!(code, 1);
    assert_eq!(std::fs::read(&input).unwrap(), original);
}
