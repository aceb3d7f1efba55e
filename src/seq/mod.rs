//! OBJ and PLY frame sequences: one file per frame, in a folder or matched by a glob
//! (`*` and `?` in the file name), sorted naturally by the numbers in their names.
//! All frames must have the same vertex count and faces; polygons are fan-triangulated.
//! PLY: ASCII and binary little-endian; OBJ: `v` and `f` lines (negative indices and
//! `v/vt/vn` forms accepted), everything else ignored.

use crate::animation::{Animation, Source};
use std::cmp::Ordering;
use std::path::{Path, PathBuf};

/// An error reading a frame sequence; names the file and, for parse errors, the line.
#[derive(Debug, thiserror::Error)]
pub enum SeqError {
    #[error("{path}: {source}")]
    Io { path: String, source: std::io::Error },
    #[error("{file}:{line}: {message}")]
    Parse { file: String, line: usize, message: String },
    #[error("{file}: {message}")]
    Mismatch { file: String, message: String },
    #[error("{0}: no OBJ or PLY frames found")]
    NoFrames(String),
}

fn io_err(p: &Path) -> impl FnOnce(std::io::Error) -> SeqError + '_ {
    move |source| SeqError::Io { path: p.display().to_string(), source }
}

/// Compares names with digit runs ordered by their numeric value ("f2" < "f10").
pub fn natural_cmp(a: &str, b: &str) -> Ordering {
    let (a, b) = (a.as_bytes(), b.as_bytes());
    let (mut i, mut j) = (0, 0);
    while i < a.len() && j < b.len() {
        if a[i].is_ascii_digit() && b[j].is_ascii_digit() {
            let (si, sj) = (i, j);
            while i < a.len() && a[i].is_ascii_digit() {
                i += 1;
            }
            while j < b.len() && b[j].is_ascii_digit() {
                j += 1;
            }
            let na = std::str::from_utf8(&a[si..i]).unwrap_or("0").trim_start_matches('0');
            let nb = std::str::from_utf8(&b[sj..j]).unwrap_or("0").trim_start_matches('0');
            let ord = na.len().cmp(&nb.len()).then_with(|| na.cmp(nb));
            if ord != Ordering::Equal {
                return ord;
            }
        } else {
            if a[i] != b[j] {
                return a[i].cmp(&b[j]);
            }
            i += 1;
            j += 1;
        }
    }
    (a.len() - i).cmp(&(b.len() - j))
}

fn glob_match(pat: &[u8], s: &[u8]) -> bool {
    match (pat.first(), s.first()) {
        (None, None) => true,
        (Some(b'*'), _) => glob_match(&pat[1..], s) || (!s.is_empty() && glob_match(pat, &s[1..])),
        (Some(b'?'), Some(_)) => glob_match(&pat[1..], &s[1..]),
        (Some(p), Some(c)) if p == c => glob_match(&pat[1..], &s[1..]),
        _ => false,
    }
}

fn is_frame_file(p: &Path) -> bool {
    matches!(p.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase).as_deref(), Some("obj" | "ply"))
}

/// The frame files of a folder (all .obj/.ply) or of a glob, naturally sorted.
pub fn list_frames(pattern: &Path) -> Result<Vec<PathBuf>, SeqError> {
    let (dir, pat) = if pattern.is_dir() {
        (pattern.to_path_buf(), None)
    } else {
        let dir = pattern.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new(".")).to_path_buf();
        (dir, Some(pattern.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default()))
    };
    let mut files = Vec::new();
    for e in std::fs::read_dir(&dir).map_err(io_err(&dir))? {
        let p = e.map_err(io_err(&dir))?.path();
        let name = p.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        let ok = match &pat {
            Some(pat) => glob_match(pat.as_bytes(), name.as_bytes()) && p.is_file(),
            None => is_frame_file(&p) && p.is_file(),
        };
        if ok {
            files.push(p);
        }
    }
    files.sort_by(|a, b| natural_cmp(&a.file_name().unwrap_or_default().to_string_lossy(), &b.file_name().unwrap_or_default().to_string_lossy()));
    if files.is_empty() {
        return Err(SeqError::NoFrames(pattern.display().to_string()));
    }
    Ok(files)
}

/// One frame: positions (V × 3) and triangles.
#[derive(Clone, Debug, PartialEq)]
pub struct Frame {
    pub positions: Vec<f32>,
    pub triangles: Vec<[u32; 3]>,
}

fn fan(poly: &[u32], out: &mut Vec<[u32; 3]>) {
    for i in 1..poly.len().saturating_sub(1) {
        out.push([poly[0], poly[i], poly[i + 1]]);
    }
}

/// Parses an OBJ file's vertices and faces.
pub fn parse_obj(text: &str, file: &str) -> Result<Frame, SeqError> {
    let perr = |line: usize, message: String| SeqError::Parse { file: file.to_string(), line, message };
    let mut positions = Vec::new();
    let mut faces: Vec<(usize, Vec<i64>)> = Vec::new();
    for (ln, line) in text.lines().enumerate() {
        let ln = ln + 1;
        let mut it = line.split_whitespace();
        match it.next() {
            Some("v") => {
                let xyz: Vec<f32> = it.take(3).map(|s| s.parse::<f32>().map_err(|_| perr(ln, format!("bad coordinate {s:?}")))).collect::<Result<_, _>>()?;
                if xyz.len() != 3 {
                    return Err(perr(ln, "vertex needs 3 coordinates".into()));
                }
                if xyz.iter().any(|x| !x.is_finite()) {
                    return Err(perr(ln, "vertex coordinate is not finite".into()));
                }
                positions.extend(xyz);
            }
            Some("f") => {
                let idx: Vec<i64> = it
                    .map(|s| s.split('/').next().unwrap_or("").parse::<i64>().map_err(|_| perr(ln, format!("bad face index {s:?}"))))
                    .collect::<Result<_, _>>()?;
                if idx.len() < 3 {
                    return Err(perr(ln, "face needs at least 3 vertices".into()));
                }
                faces.push((ln, idx));
            }
            _ => {}
        }
    }
    let v = positions.len() / 3;
    let mut triangles = Vec::new();
    for (ln, idx) in faces {
        let poly: Vec<u32> = idx
            .iter()
            .map(|&i| {
                let k = if i < 0 { v as i64 + i } else { i - 1 };
                if k < 0 || k >= v as i64 {
                    Err(perr(ln, format!("face index {i} out of range ({v} vertices)")))
                } else {
                    Ok(k as u32)
                }
            })
            .collect::<Result<_, _>>()?;
        fan(&poly, &mut triangles);
    }
    Ok(Frame { positions, triangles })
}

#[derive(Clone, Copy)]
enum PlyType {
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    F32,
    F64,
}

impl PlyType {
    fn parse(s: &str) -> Option<PlyType> {
        Some(match s {
            "char" | "int8" => PlyType::I8,
            "uchar" | "uint8" => PlyType::U8,
            "short" | "int16" => PlyType::I16,
            "ushort" | "uint16" => PlyType::U16,
            "int" | "int32" => PlyType::I32,
            "uint" | "uint32" => PlyType::U32,
            "float" | "float32" => PlyType::F32,
            "double" | "float64" => PlyType::F64,
            _ => return None,
        })
    }
    fn size(self) -> usize {
        match self {
            PlyType::I8 | PlyType::U8 => 1,
            PlyType::I16 | PlyType::U16 => 2,
            PlyType::I32 | PlyType::U32 | PlyType::F32 => 4,
            PlyType::F64 => 8,
        }
    }
    fn read(self, b: &[u8]) -> f64 {
        match self {
            PlyType::I8 => b[0] as i8 as f64,
            PlyType::U8 => b[0] as f64,
            PlyType::I16 => i16::from_le_bytes([b[0], b[1]]) as f64,
            PlyType::U16 => u16::from_le_bytes([b[0], b[1]]) as f64,
            PlyType::I32 => i32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
            PlyType::U32 => u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
            PlyType::F32 => f32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
            PlyType::F64 => f64::from_le_bytes([b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]]),
        }
    }
}

struct Prop {
    name: String,
    ty: PlyType,
    list_count: Option<PlyType>,
}

struct Element {
    name: String,
    count: usize,
    props: Vec<Prop>,
}

/// Parses a PLY file (ASCII or binary little-endian): `vertex` x/y/z and `face` lists.
pub fn parse_ply(bytes: &[u8], file: &str) -> Result<Frame, SeqError> {
    let perr = |line: usize, message: String| SeqError::Parse { file: file.to_string(), line, message };
    // Header lines up to end_header.
    let mut at = 0;
    let mut lines = Vec::new();
    loop {
        let end = bytes[at..].iter().position(|&b| b == b'\n').ok_or_else(|| perr(lines.len() + 1, "header has no end_header".into()))?;
        let line = String::from_utf8_lossy(&bytes[at..at + end]).trim_end_matches('\r').to_string();
        at += end + 1;
        let done = line.trim() == "end_header";
        lines.push(line);
        if done {
            break;
        }
    }
    if lines.first().map(|l| l.trim()) != Some("ply") {
        return Err(perr(1, "not a PLY file (no 'ply' magic)".into()));
    }
    let mut binary = None;
    let mut elements: Vec<Element> = Vec::new();
    for (i, l) in lines.iter().enumerate() {
        let ln = i + 1;
        let w: Vec<&str> = l.split_whitespace().collect();
        match w.first().copied() {
            Some("format") => {
                binary = Some(match w.get(1).copied() {
                    Some("ascii") => false,
                    Some("binary_little_endian") => true,
                    other => return Err(perr(ln, format!("unsupported PLY format {other:?} (ascii or binary_little_endian)"))),
                })
            }
            Some("element") => {
                let count = w.get(2).and_then(|c| c.parse().ok()).ok_or_else(|| perr(ln, "bad element count".into()))?;
                elements.push(Element { name: w.get(1).unwrap_or(&"").to_string(), count, props: Vec::new() });
            }
            Some("property") => {
                let e = elements.last_mut().ok_or_else(|| perr(ln, "property before element".into()))?;
                let p = if w.get(1) == Some(&"list") {
                    let ct = w.get(2).and_then(|t| PlyType::parse(t)).ok_or_else(|| perr(ln, "bad list count type".into()))?;
                    let ty = w.get(3).and_then(|t| PlyType::parse(t)).ok_or_else(|| perr(ln, "bad list item type".into()))?;
                    Prop { name: w.get(4).unwrap_or(&"").to_string(), ty, list_count: Some(ct) }
                } else {
                    let ty = w.get(1).and_then(|t| PlyType::parse(t)).ok_or_else(|| perr(ln, "bad property type".into()))?;
                    Prop { name: w.get(2).unwrap_or(&"").to_string(), ty, list_count: None }
                };
                e.props.push(p);
            }
            _ => {}
        }
    }
    let binary = binary.ok_or_else(|| perr(2, "format line missing".into()))?;
    let header_lines = lines.len();
    let mut positions = Vec::new();
    let mut triangles = Vec::new();
    let mut vcount = 0usize;
    // Text tokens for ASCII bodies, one line per element item.
    let text = if binary { String::new() } else { String::from_utf8_lossy(&bytes[at..]).into_owned() };
    let mut text_lines = text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty());
    for e in &elements {
        let is_vertex = e.name == "vertex";
        let is_face = e.name == "face";
        let xyz: Vec<Option<usize>> = ["x", "y", "z"].iter().map(|n| e.props.iter().position(|p| p.name == *n)).collect();
        if is_vertex {
            if xyz.iter().any(Option::is_none) {
                return Err(perr(header_lines, "vertex element lacks x, y or z".into()));
            }
            vcount = e.count;
            // Each vertex needs at least one byte (or one text line): bound the allocation.
            if e.count > bytes.len() {
                return Err(perr(header_lines, format!("{} vertices cannot fit in {} bytes", e.count, bytes.len())));
            }
            positions.reserve(e.count * 3);
        }
        for item in 0..e.count {
            let mut vals: Vec<Vec<f64>> = Vec::with_capacity(e.props.len());
            let line_no;
            if binary {
                line_no = header_lines;
                for p in &e.props {
                    let read = |at: &mut usize, ty: PlyType| -> Result<f64, SeqError> {
                        let s = bytes.get(*at..*at + ty.size()).ok_or_else(|| perr(header_lines, format!("binary body ends inside {} {item}", e.name)))?;
                        *at += ty.size();
                        Ok(ty.read(s))
                    };
                    match p.list_count {
                        Some(ct) => {
                            let n = read(&mut at, ct)? as usize;
                            let v = (0..n).map(|_| read(&mut at, p.ty)).collect::<Result<Vec<f64>, _>>()?;
                            vals.push(v);
                        }
                        None => vals.push(vec![read(&mut at, p.ty)?]),
                    }
                }
            } else {
                let (li, l) = text_lines.next().ok_or_else(|| perr(header_lines, format!("file ends inside {} {item}", e.name)))?;
                line_no = header_lines + li + 1;
                let mut toks = l.split_whitespace().map(|t| t.parse::<f64>().map_err(|_| perr(line_no, format!("bad number {t:?}"))));
                for p in &e.props {
                    let mut next = || toks.next().unwrap_or_else(|| Err(perr(line_no, "too few values".into())));
                    match p.list_count {
                        Some(_) => {
                            let n = next()? as usize;
                            vals.push((0..n).map(|_| next()).collect::<Result<_, _>>()?);
                        }
                        None => vals.push(vec![next()?]),
                    }
                }
            }
            if is_vertex {
                for c in xyz.iter().flatten() {
                    let x = vals[*c][0] as f32;
                    if !x.is_finite() {
                        return Err(perr(line_no, format!("vertex {item}: coordinate is not finite")));
                    }
                    positions.push(x);
                }
            } else if is_face {
                let li = e.props.iter().position(|p| p.list_count.is_some() && (p.name == "vertex_indices" || p.name == "vertex_index"));
                let li = li.ok_or_else(|| perr(header_lines, "face element lacks vertex_indices".into()))?;
                let poly: Vec<u32> = vals[li]
                    .iter()
                    .map(|&x| if x >= 0.0 && (x as usize) < vcount { Ok(x as u32) } else { Err(perr(line_no, format!("face {item}: index {x} out of range ({vcount} vertices)"))) })
                    .collect::<Result<_, _>>()?;
                if poly.len() < 3 {
                    return Err(perr(line_no, format!("face {item} has fewer than 3 vertices")));
                }
                fan(&poly, &mut triangles);
            }
        }
    }
    Ok(Frame { positions, triangles })
}

/// Reads one OBJ or PLY frame file.
pub fn read_frame(path: &Path) -> Result<Frame, SeqError> {
    let bytes = std::fs::read(path).map_err(io_err(path))?;
    let name = path.display().to_string();
    match path.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase).as_deref() {
        Some("ply") => parse_ply(&bytes, &name),
        _ => parse_obj(&String::from_utf8_lossy(&bytes), &name),
    }
}

/// Reads a frame sequence (folder or glob) into an animation at `fps` frames per second.
pub fn read_sequence(pattern: &Path, fps: f32) -> Result<Animation, SeqError> {
    let files = list_frames(pattern)?;
    let first = read_frame(&files[0])?;
    let v = first.positions.len() / 3;
    let mut positions = Vec::with_capacity(v * 3 * files.len());
    positions.extend_from_slice(&first.positions);
    for f in &files[1..] {
        let fr = read_frame(f)?;
        let file = f.display().to_string();
        if fr.positions.len() != first.positions.len() {
            return Err(SeqError::Mismatch { file, message: format!("{} vertices, the first frame has {v}", fr.positions.len() / 3) });
        }
        if fr.triangles != first.triangles {
            return Err(SeqError::Mismatch { file, message: "faces differ from the first frame".into() });
        }
        positions.extend_from_slice(&fr.positions);
    }
    let n = files.len();
    Ok(Animation {
        vertex_count: v,
        frame_count: n,
        positions,
        triangles: first.triangles,
        times: (0..n).map(|k| k as f32 / fps).collect(),
        source: Source { clip_name: Some(pattern.display().to_string()), layout: "OBJ/PLY frame sequence".into(), ..Source::default() },
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn natural_order() {
        let mut v = vec!["f10.obj", "f2.obj", "f1.obj", "f002b.obj"];
        v.sort_by(|a, b| natural_cmp(a, b));
        assert_eq!(v, ["f1.obj", "f2.obj", "f002b.obj", "f10.obj"]);
        assert!(glob_match(b"frame_*.ply", b"frame_0001.ply"));
        assert!(!glob_match(b"frame_*.ply", b"frame_0001.obj"));
    }

    #[test]
    fn obj_and_ply_agree() {
        let obj = "# quad\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nvn 0 0 1\nf 1//1 2//1 3//1 4//1\n";
        let a = parse_obj(obj, "q.obj").unwrap();
        assert_eq!(a.triangles, vec![[0, 1, 2], [0, 2, 3]]);
        let ply = "ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\nproperty float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n1 1 0\n0 1 0\n4 0 1 2 3\n";
        assert_eq!(parse_ply(ply.as_bytes(), "q.ply").unwrap(), a);
        let mut bin = b"ply\nformat binary_little_endian 1.0\nelement vertex 4\nproperty float x\nproperty float y\nproperty float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n".to_vec();
        for p in a.positions.chunks(3) {
            p.iter().for_each(|x| bin.extend(x.to_le_bytes()));
        }
        bin.push(4);
        [0i32, 1, 2, 3].iter().for_each(|i| bin.extend(i.to_le_bytes()));
        assert_eq!(parse_ply(&bin, "q.ply").unwrap(), a);
        // Truncated binary body and bad index are errors, not panics.
        for cut in 0..bin.len() {
            let _ = parse_ply(&bin[..cut], "cut.ply");
        }
        let err = parse_obj("v 0 0 0\nf 1 2 3\n", "bad.obj").unwrap_err().to_string();
        assert!(err.contains("bad.obj:2"), "{err}");
    }
}
