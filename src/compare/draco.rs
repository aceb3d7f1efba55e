//! Draco per frame: Draco has no temporal mode (and KHR_draco_mesh_compression leaves morph
//! targets raw), so the baseline for an animation is every frame encoded as its own Draco mesh
//! (Edgebreaker, `-cl 7`, `-qp N`), bytes summed over the frames. Frames go in and out as
//! binary PLY (exact float32 both ways; Draco's OBJ writer prints six decimals). Decoded frames
//! come back reordered and possibly merged: each original vertex is matched to its nearest
//! decoded vertex of the same frame, which is exact for Draco (see [`super::nearest`]).

use super::nearest::match_nearest;
use super::{io_err, reindexed, run_tool, transformed, CompareError, Point, Subject, DRACO};
use rayon::prelude::*;
use std::ffi::OsStr;
use std::path::{Path, PathBuf};
use std::time::Instant;

pub(crate) fn write_ply(path: &Path, positions: &[f32], triangles: &[[u32; 3]]) -> Result<(), CompareError> {
    let v = positions.len() / 3;
    let mut out = format!(
        "ply\nformat binary_little_endian 1.0\nelement vertex {v}\nproperty float x\nproperty float y\nproperty float z\nelement face {}\nproperty list uchar int vertex_indices\nend_header\n",
        triangles.len()
    )
    .into_bytes();
    out.reserve(v * 12 + triangles.len() * 13);
    for x in positions {
        out.extend_from_slice(&x.to_le_bytes());
    }
    for t in triangles {
        out.push(3);
        for &i in t {
            out.extend_from_slice(&(i as i32).to_le_bytes());
        }
    }
    std::fs::write(path, out).map_err(io_err(path))
}

/// Reads the vertex positions of a binary PLY written by `draco_decoder`.
pub(crate) fn read_ply_positions(path: &Path) -> Result<Vec<f32>, CompareError> {
    let bytes = std::fs::read(path).map_err(io_err(path))?;
    let bad = |at: usize, msg: &str| CompareError::Input { file: path.display().to_string(), msg: format!("PLY at byte {at}: {msg}") };
    let end = bytes.windows(11).position(|w| w == b"end_header\n").ok_or_else(|| bad(0, "no end_header line"))? + 11;
    let header = std::str::from_utf8(&bytes[..end]).map_err(|_| bad(0, "header is not text"))?;
    let mut vertices = None;
    let mut props = Vec::new();
    let mut in_vertex = false;
    let mut binary_le = false;
    for line in header.lines() {
        let w: Vec<&str> = line.split_whitespace().collect();
        match w.as_slice() {
            ["format", "binary_little_endian", _] => binary_le = true,
            ["element", "vertex", n] => {
                vertices = Some(n.parse::<usize>().map_err(|_| bad(0, "bad vertex count"))?);
                in_vertex = true;
            }
            ["element", ..] => in_vertex = false,
            ["property", ty, name] if in_vertex => props.push((ty.to_string(), name.to_string())),
            _ => {}
        }
    }
    if !binary_le {
        return Err(bad(0, "expected binary_little_endian"));
    }
    let n = vertices.ok_or_else(|| bad(0, "no vertex element"))?;
    // Draco writes float x, y, z first; other float attributes may follow.
    if props.len() < 3 || props[..3].iter().map(|(_, n)| n.as_str()).ne(["x", "y", "z"]) || props.iter().any(|(t, _)| t != "float") {
        return Err(bad(0, &format!("unexpected vertex properties {props:?}")));
    }
    let stride = props.len() * 4;
    let need = n.checked_mul(stride).and_then(|b| b.checked_add(end)).ok_or_else(|| bad(end, "vertex count overflows"))?;
    if bytes.len() < need {
        return Err(bad(bytes.len(), &format!("file ends before its {n} vertices")));
    }
    let mut out = Vec::with_capacity(n * 3);
    for i in 0..n {
        let at = end + i * stride;
        for c in 0..3 {
            let b = &bytes[at + c * 4..at + c * 4 + 4];
            out.push(f32::from_le_bytes([b[0], b[1], b[2], b[3]]));
        }
    }
    Ok(out)
}

pub(crate) fn run(subject: &Subject, encoder: &Path, decoder: &Path, qps: &[u8], work: &Path) -> Result<Vec<Point>, CompareError> {
    let a = &subject.mesh_space;
    let (v, frames) = (a.vertex_count, a.frame_count);
    let dir = work.join("draco");
    std::fs::create_dir_all(&dir).map_err(io_err(&dir))?;
    let inputs: Vec<PathBuf> = (0..frames).map(|f| dir.join(format!("f{f:05}.ply"))).collect();
    inputs.par_iter().enumerate().try_for_each(|(f, p)| write_ply(p, a.frame(f), &a.triangles))?;
    let mut points = Vec::new();
    for &qp in qps {
        let qps = qp.to_string();
        let drc: Vec<PathBuf> = (0..frames).map(|f| dir.join(format!("f{f:05}-q{qp}.drc"))).collect();
        let dec: Vec<PathBuf> = (0..frames).map(|f| dir.join(format!("f{f:05}-q{qp}.ply"))).collect();
        let t = Instant::now();
        (0..frames).into_par_iter().try_for_each(|f| {
            let args: [&OsStr; 8] = ["-i".as_ref(), inputs[f].as_os_str(), "-o".as_ref(), drc[f].as_os_str(), "-qp".as_ref(), qps.as_ref(), "-cl".as_ref(), "7".as_ref()];
            run_tool(encoder, &args, &format!("{} frame {f}", subject.name))
        })?;
        let encode_seconds = t.elapsed().as_secs_f64();
        let bytes: u64 = drc.iter().map(|p| std::fs::metadata(p).map(|m| m.len()).map_err(io_err(p))).sum::<Result<u64, _>>()?;
        let t = Instant::now();
        (0..frames).into_par_iter().try_for_each(|f| {
            let args: [&OsStr; 4] = ["-i".as_ref(), drc[f].as_os_str(), "-o".as_ref(), dec[f].as_os_str()];
            run_tool(decoder, &args, &format!("{} frame {f}", subject.name))
        })?;
        let decode_seconds = t.elapsed().as_secs_f64();
        // Correspondence and re-layout (not part of Draco's time).
        let per_frame: Vec<(Vec<f32>, usize)> = (0..frames)
            .into_par_iter()
            .map(|f| {
                let d = read_ply_positions(&dec[f])?;
                let map = match_nearest(a.frame(f), &d).ok_or_else(|| CompareError::Input { file: dec[f].display().to_string(), msg: "decoded frame has no vertices".into() })?;
                let merged = d.len() / 3;
                let frame: Vec<f32> = map.iter().flat_map(|&m| d[m as usize * 3..m as usize * 3 + 3].to_vec()).collect();
                Ok((frame, merged))
            })
            .collect::<Result<_, CompareError>>()?;
        let decoded_vertices = per_frame.iter().map(|x| x.1).min().unwrap_or(0);
        let positions: Vec<f32> = per_frame.into_iter().flat_map(|x| x.0).collect();
        let identity: Vec<u32> = (0..v as u32).collect();
        let mesh = reindexed(subject, &positions, &identity, v, frames);
        let q = subject.measure(&transformed(&mesh, &subject.transform))?;
        let mut p = subject.point(DRACO, format!("-qp {qp}"), bytes, "sum of the per-frame .drc files", &q);
        p.encode_seconds = encode_seconds;
        p.decode_seconds = decode_seconds;
        p.note = format!(
            "each frame its own mesh (Edgebreaker, -cl 7); nearest decoded vertex of the same frame ({decoded_vertices} of {v} vertices decoded in the frame with fewest); times are wall clock of all frames, {} processes at a time", rayon::current_num_threads()
        );
        points.push(p);
        for p in drc.iter().chain(&dec) {
            let _ = std::fs::remove_file(p);
        }
    }
    Ok(points)
}
