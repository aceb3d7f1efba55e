//! meshopt baselines on the per-frame glTF: gltfpack `-cc -kv -vp N` and glTF-Transform
//! `meshopt` (its default settings). Both quantise morph targets and compress them with
//! EXT_meshopt_compression; gltfpack also reorders and welds vertices and moves dequantisation
//! into node transforms. Decoded with `gltf-transform copy` (which decodes meshopt), read with
//! our reader, taken to world space with the node's global transform, and matched to the
//! original vertices by trajectories ([`super::nearest::match_trajectories`]).

use super::nearest::match_trajectories;
use super::{global_transform, io_err, reindexed, run_tool, transformed, CompareError, Point, Subject, GLTFPACK, GLTF_TRANSFORM};
use crate::gltf::ReadOptions;
use crate::pipeline;
use std::ffi::OsStr;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Writes the input in the standard per-frame layout (what the tools are given).
pub(crate) fn per_frame_input(subject: &Subject, work: &Path) -> Result<PathBuf, CompareError> {
    let path = work.join("per-frame.glb");
    let doc = pipeline::to_per_frame(&subject.loaded)?;
    doc.save(&path).map_err(pipeline::Error::from)?;
    Ok(path)
}

/// Decodes a meshopt file and measures it against the original.
fn measure_file(subject: &Subject, gt: &Path, encoded: &Path, work: &Path) -> Result<(pipeline::Quality, f64, String), CompareError> {
    let dec = work.join("decoded.glb");
    let t = Instant::now();
    run_tool(gt, &["copy".as_ref(), encoded.as_os_str(), dec.as_os_str()], &encoded.display().to_string())?;
    let loaded = pipeline::load(&dec, &ReadOptions::default())?;
    let decode_seconds = t.elapsed().as_secs_f64();
    let file = dec.display().to_string();
    let (r, a) = match loaded.items.as_slice() {
        [one] => one,
        items => return Err(CompareError::Input { file, msg: format!("expected one animated primitive after decoding, found {}", items.len()) }),
    };
    let (ov, frames) = (subject.world.vertex_count, subject.world.frame_count);
    if a.frame_count != frames {
        return Err(CompareError::Input { file, msg: format!("decoded animation has {} frames, the original {frames}", a.frame_count) });
    }
    let world = transformed(a, &global_transform(&loaded.doc, r.node)?);
    let map = match_trajectories(&subject.world.positions, ov, &world.positions, world.vertex_count, frames)
        .ok_or_else(|| CompareError::Input { file: file.clone(), msg: "decoded animation has no vertices".into() })?;
    let matched = reindexed(subject, &world.positions, &map, world.vertex_count, frames);
    let q = subject.measure(&matched)?;
    let note = format!(
        "world space; {} decoded vertices for {ov} original ones, matched by nearest trajectory; decode time includes gltf-transform copy (Node start-up) and our reader",
        world.vertex_count
    );
    let _ = std::fs::remove_file(&dec);
    Ok((q, decode_seconds, note))
}

fn file_bytes(p: &Path) -> Result<u64, CompareError> {
    Ok(std::fs::metadata(p).map_err(io_err(p))?.len())
}

/// gltfpack at each `-vp`. A setting that fails is reported in `failed` and the rest go on.
pub(crate) fn gltfpack(subject: &Subject, gp: &Path, gt: &Path, src: &Path, vps: &[u8], work: &Path, failed: &mut Vec<String>) -> Vec<Point> {
    let mut points = Vec::new();
    for &vp in vps {
        let out = work.join(format!("gltfpack-vp{vp}.glb"));
        let vps = vp.to_string();
        let r = (|| {
            let t = Instant::now();
            let args: [&OsStr; 8] = ["-i".as_ref(), src.as_os_str(), "-o".as_ref(), out.as_os_str(), "-cc".as_ref(), "-kv".as_ref(), "-vp".as_ref(), vps.as_ref()];
            run_tool(gp, &args, &subject.name)?;
            let encode_seconds = t.elapsed().as_secs_f64();
            let bytes = file_bytes(&out)?;
            let (q, decode_seconds, note) = measure_file(subject, gt, &out, work)?;
            let mut p = subject.point(GLTFPACK, format!("-vp {vp}"), bytes, "whole .glb file", &q);
            p.file_bytes = Some(bytes);
            p.encode_seconds = encode_seconds;
            p.decode_seconds = decode_seconds;
            p.note = note;
            Ok::<Point, CompareError>(p)
        })();
        match r {
            Ok(p) => points.push(p),
            Err(e) => failed.push(format!("gltfpack -cc -kv -vp {vp} failed: {e}")),
        }
        let _ = std::fs::remove_file(&out);
    }
    points
}

/// glTF-Transform `meshopt` at its default settings.
pub(crate) fn gltf_transform(subject: &Subject, gt: &Path, src: &Path, work: &Path, failed: &mut Vec<String>) -> Vec<Point> {
    let out = work.join("gltf-transform-meshopt.glb");
    let r = (|| {
        let t = Instant::now();
        run_tool(gt, &["meshopt".as_ref(), src.as_os_str(), out.as_os_str()], &subject.name)?;
        let encode_seconds = t.elapsed().as_secs_f64();
        let bytes = file_bytes(&out)?;
        let (q, decode_seconds, note) = measure_file(subject, gt, &out, work)?;
        let mut p = subject.point(GLTF_TRANSFORM, "default".into(), bytes, "whole .glb file", &q);
        p.file_bytes = Some(bytes);
        p.encode_seconds = encode_seconds;
        p.decode_seconds = decode_seconds;
        p.note = format!("{note}; encode time includes Node start-up");
        Ok::<Point, CompareError>(p)
    })();
    let _ = std::fs::remove_file(&out);
    match r {
        Ok(p) => vec![p],
        Err(e) => {
            failed.push(format!("gltf-transform meshopt failed: {e}"));
            Vec::new()
        }
    }
}
