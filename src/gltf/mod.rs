//! The glTF layer: reads animations from glTF documents and writes them back.
//!
//! The document is kept as a `serde_json::Value` (with preserved field order) plus its
//! buffers, so that everything this layer does not touch — unknown extensions, extras,
//! cameras, materials, images, names — is written out exactly as it was read.
//!
//! * [`Document`]: loading (GLB, .gltf with external or data-URI buffers), saving
//!   (atomic), low-level editing and [`Document::compact`].
//! * [`find_animations`] / [`read_animation`]: every clip × every animated primitive, in
//!   the layouts of [`Layout`] (morph weights, per-frame one-hot morph targets, skinning,
//!   skinning with morph targets, flipbooks).
//! * [`write_per_frame`]: replaces animated primitives by the standard per-frame layout.
//!
//! Output conventions (decided here, relied upon elsewhere):
//! * `.glb` output: all buffers are merged into the single binary chunk.
//! * `.gltf` output: all buffers are merged into one buffer embedded as a base64 data
//!   URI, so the file is self-contained and can be written atomically.

mod accessor;
mod read;
mod write;

pub mod extension;
pub mod reorder;
pub use accessor::{read_accessor_f32, read_accessor_u32, AccessorData};
pub use read::{find_animations, read_animation, AnimationRef, Layout, ReadOptions};
pub use write::{document_from_animation, per_frame_room, write_per_frame, write_per_frame_without_data, Bases};

use base64::Engine as _;
use serde_json::{json, Map, Value};
use std::borrow::Cow;
use std::collections::{BTreeMap, BTreeSet, HashMap};
use std::path::{Path, PathBuf};

/// Whether `a` and `b` name the same file: their canonical paths are equal, or, where either
/// cannot be resolved (an output not written yet), the paths as given. The one check behind
/// every "refusing to overwrite the input".
pub fn same_file(a: &Path, b: &Path) -> bool {
    match (std::fs::canonicalize(a), std::fs::canonicalize(b)) {
        (Ok(x), Ok(y)) => x == y,
        _ => a == b,
    }
}

/// An error of the glTF layer: the file, the JSON path inside it and what is wrong.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{}", self.render())]
pub struct GltfError {
    /// The file (or document name) the error is about.
    pub file: String,
    /// JSON path inside the document, e.g. `meshes[2].primitives[0]` (may be empty).
    pub path: String,
    /// What is wrong.
    pub message: String,
}

impl GltfError {
    pub(crate) fn new(file: &str, path: impl Into<String>, message: impl Into<String>) -> Self {
        GltfError { file: file.to_string(), path: path.into(), message: message.into() }
    }

    /// Prefixes the JSON path with an outer location (`outer: inner`).
    pub(crate) fn within(mut self, outer: &str) -> Self {
        self.path = if self.path.is_empty() { outer.to_string() } else { format!("{outer}: {}", self.path) };
        self
    }

    fn render(&self) -> String {
        match (self.file.is_empty(), self.path.is_empty()) {
            (false, false) => format!("{}: {}: {}", self.file, self.path, self.message),
            (false, true) => format!("{}: {}", self.file, self.message),
            (true, false) => format!("{}: {}", self.path, self.message),
            (true, true) => self.message.clone(),
        }
    }
}

/// A glTF document: its JSON and the bytes of its buffers.
#[derive(Clone, Debug, PartialEq)]
pub struct Document {
    /// The document JSON, field order preserved.
    pub json: Value,
    /// The bytes of each `buffers[i]` (exactly `byteLength` bytes each).
    pub buffers: Vec<Vec<u8>>,
    /// File name used in error messages.
    pub name: String,
    /// The file the document was loaded from, if any (save refuses to overwrite it).
    pub path: Option<PathBuf>,
    /// Directory that external URIs are resolved against.
    pub base_dir: Option<PathBuf>,
    /// Whether the document came from a GLB container.
    pub glb: bool,
    /// Buffer 0 while it is still in the file ([`Document::load_deferred`]): `buffers[0]` is
    /// empty until [`Document::compact`] or [`Document::read_deferred`] reads it in.
    pub(crate) on_disk: Option<OnDisk>,
}

/// A GLB's binary chunk left in its file: `len` bytes (the buffer's `byteLength`) from
/// byte `start`. Read a range at a time, so that reading the frames out of the morph
/// targets never holds the targets' bytes and the frames at once.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct OnDisk {
    file: PathBuf,
    start: u64,
    len: usize,
    /// The file's length and modification time when it was loaded: a file changed since is
    /// an error, not other bytes read as the checked ones.
    stamp: (u64, Option<std::time::SystemTime>),
}

impl OnDisk {
    /// Bytes `range` of the chunk, or what went wrong, naming the file and its bytes.
    fn read(&self, range: std::ops::Range<usize>) -> Result<Vec<u8>, String> {
        let at = self.start + range.start as u64;
        let read = || -> std::io::Result<Vec<u8>> {
            let mut f = std::fs::File::open(&self.file)?;
            let m = f.metadata()?;
            if (m.len(), m.modified().ok()) != self.stamp {
                return Err(std::io::Error::other("the file changed since it was loaded"));
            }
            read_exact_at(&mut f, at, range.len())
        };
        read().map_err(|e| format!("cannot read bytes {at}..{} of {}: {e}", at + range.len() as u64, self.file.display()))
    }
}

/// `len` bytes of `f` from byte `at`.
fn read_exact_at(f: &mut std::fs::File, at: u64, len: usize) -> std::io::Result<Vec<u8>> {
    use std::io::{Read, Seek, SeekFrom};
    f.seek(SeekFrom::Start(at))?;
    let mut out = vec![0u8; len];
    f.read_exact(&mut out)?;
    Ok(out)
}

/// The binary chunk as [`Document::with_buffers`] takes it: in memory, or left in the file.
enum Bin {
    Bytes(Vec<u8>),
    OnDisk(OnDisk),
}

const GLB_MAGIC: &[u8; 4] = b"glTF";
const CHUNK_JSON: u32 = 0x4E4F_534A;
const CHUNK_BIN: u32 = 0x004E_4942;

/// Reads a non-negative integer field; `Ok(None)` when absent.
pub(crate) fn get_index(v: &Value, key: &str, file: &str, path: &str) -> Result<Option<usize>, GltfError> {
    match v.get(key) {
        None => Ok(None),
        Some(x) => x
            .as_u64()
            .and_then(|n| usize::try_from(n).ok())
            .map(Some)
            .ok_or_else(|| GltfError::new(file, path, format!("{key} must be a non-negative integer, found {x}"))),
    }
}

/// The array under `key`, or an empty slice.
pub(crate) fn arr<'a>(v: &'a Value, key: &str) -> &'a [Value] {
    v.get(key).and_then(Value::as_array).map(Vec::as_slice).unwrap_or(&[])
}

/// Decodes `%XX` escapes in a relative URI.
fn percent_decode(uri: &str) -> String {
    let b = uri.as_bytes();
    let mut out = Vec::with_capacity(b.len());
    let mut i = 0;
    while i < b.len() {
        if b[i] == b'%' && i + 2 < b.len() && uri.is_char_boundary(i + 1) && uri.is_char_boundary(i + 3) {
            if let Ok(h) = u8::from_str_radix(&uri[i + 1..i + 3], 16) {
                out.push(h);
                i += 3;
                continue;
            }
        }
        out.push(b[i]);
        i += 1;
    }
    String::from_utf8_lossy(&out).into_owned()
}

/// The JSON of a `.gltf` or `.glb` and, for a GLB, the byte range of its binary chunk.
fn parse_container(bytes: &[u8], name: &str) -> Result<(Value, Option<std::ops::Range<usize>>, bool), GltfError> {
    parse_container_with(bytes.len(), |r| Ok(bytes.get(r).map(Cow::Borrowed)), name)
}

/// [`parse_container`] over a container of `len` bytes that `get` reads a range at a time
/// (`None` past the end): of a GLB in a file, only its header, chunk headers and JSON chunk
/// are read, never the binary chunk, which is the size of the frames.
fn parse_container_with<'a>(
    len: usize,
    mut get: impl FnMut(std::ops::Range<usize>) -> Result<Option<Cow<'a, [u8]>>, GltfError>,
    name: &str,
) -> Result<(Value, Option<std::ops::Range<usize>>, bool), GltfError> {
    let err = |path: &str, msg: String| GltfError::new(name, path, msg);
    let mut u32_at = |at: usize| -> Result<Option<u32>, GltfError> {
        let Some(end) = at.checked_add(4) else { return Ok(None) };
        Ok(get(at..end)?.map(|s| u32::from_le_bytes([s[0], s[1], s[2], s[3]])))
    };
    let is_glb = u32_at(0)? == Some(u32::from_le_bytes(*GLB_MAGIC));
    let (json_range, bin, glb) = if is_glb {
        let version = u32_at(4)?.ok_or_else(|| err("", "truncated GLB header (12 bytes needed)".into()))?;
        let length = u32_at(8)?.ok_or_else(|| err("", "truncated GLB header (12 bytes needed)".into()))? as usize;
        if version != 2 {
            return Err(err("", format!("GLB version 2 required, found {version}")));
        }
        if length > len {
            return Err(err("", format!("truncated GLB: header says {length} bytes, file has {len}")));
        }
        let mut at = 12;
        let mut json_chunk = None;
        let mut bin_chunk = None;
        while at < length {
            let (Some(clen), Some(ctype)) = (u32_at(at)?, u32_at(at + 4)?) else {
                return Err(err("", format!("truncated GLB chunk header at byte {at}")));
            };
            let start = at + 8;
            let end = start.checked_add(clen as usize).filter(|&e| e <= length).ok_or_else(|| {
                err("", format!("GLB chunk at byte {at} ({clen} bytes) runs past the end of the file ({length} bytes)"))
            })?;
            match ctype {
                CHUNK_JSON if json_chunk.is_none() && at == 12 => json_chunk = Some(start..end),
                CHUNK_BIN if bin_chunk.is_none() && json_chunk.is_some() => bin_chunk = Some(start..end),
                CHUNK_JSON | CHUNK_BIN => return Err(err("", format!("unexpected GLB chunk at byte {at}"))),
                _ => {} // unknown chunks are skipped, as the spec asks
            }
            at = end;
        }
        let json_chunk = json_chunk.ok_or_else(|| err("", "GLB has no JSON chunk".into()))?;
        (json_chunk, bin_chunk, true)
    } else {
        (0..len, None, false)
    };
    // Within `length` ≤ `len`, or the whole container: present.
    let json_bytes = get(json_range)?.unwrap_or_default();
    let json: Value = serde_json::from_slice(&json_bytes).map_err(|e| err("", format!("invalid JSON: {e}")))?;
    if !json.is_object() {
        return Err(err("", "the document is not a JSON object".into()));
    }
    Ok((json, bin, glb))
}

/// The folder a file's relative URIs resolve against, and its name for messages.
fn file_names(path: &Path) -> (Option<PathBuf>, String) {
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_else(|| path.display().to_string());
    let base = path.parent().map(|p| if p.as_os_str().is_empty() { PathBuf::from(".") } else { p.to_path_buf() });
    (base, name)
}

/// A file's bytes, the folder its relative URIs resolve against, and its name for messages.
fn read_file(path: &Path) -> Result<(Vec<u8>, Option<PathBuf>, String), GltfError> {
    let (base, name) = file_names(path);
    let bytes = std::fs::read(path).map_err(|e| cannot_read(path, e))?;
    Ok((bytes, base, name))
}

fn cannot_read(path: &Path, e: std::io::Error) -> GltfError {
    GltfError::new(&path.display().to_string(), "", format!("cannot read: {e}"))
}

fn decode_data_uri(uri: &str) -> Option<Vec<u8>> {
    let comma = uri.find(',')?;
    let (head, data) = (&uri[..comma], &uri[comma + 1..]);
    if !head.ends_with(";base64") {
        return None;
    }
    base64::engine::general_purpose::STANDARD.decode(data.trim()).ok()
}

impl Document {
    /// A document from its parts, held in memory (no file behind it).
    pub fn new(json: Value, buffers: Vec<Vec<u8>>, name: &str, glb: bool) -> Document {
        Document { json, buffers, name: name.to_string(), path: None, base_dir: None, glb, on_disk: None }
    }

    /// Loads a `.glb` or `.gltf` file (the container is recognised by its magic bytes).
    pub fn load(path: &Path) -> Result<Document, GltfError> {
        let (bytes, base, name) = read_file(path)?;
        let mut doc = Document::from_vec(bytes, base.as_deref(), &name)?;
        doc.path = Some(path.to_path_buf());
        Ok(doc)
    }

    /// [`Document::load`] that leaves a GLB's binary chunk in the file: only the header, the
    /// chunk headers and the JSON chunk are read (and checked as `load` checks them, with the
    /// same errors); accessors read their bytes from the file until
    /// [`Document::compact`] or [`Document::read_deferred`] brings buffer 0 into memory, which
    /// must come before anything else looks at `buffers` or edits the document. A `.gltf`,
    /// or what is not a regular file (a pipe cannot be read twice), loads as with `load`.
    pub fn load_deferred(path: &Path) -> Result<Document, GltfError> {
        let meta = match std::fs::metadata(path) {
            Ok(m) if m.is_file() => m,
            _ => return Document::load(path),
        };
        let (Ok(len), stamp) = (usize::try_from(meta.len()), (meta.len(), meta.modified().ok())) else {
            return Document::load(path);
        };
        let (base, name) = file_names(path);
        let mut file = std::fs::File::open(path).map_err(|e| cannot_read(path, e))?;
        let read = |r: std::ops::Range<usize>| -> Result<Option<Cow<'static, [u8]>>, GltfError> {
            if r.end > len {
                return Ok(None);
            }
            read_exact_at(&mut file, r.start as u64, r.len()).map(|b| Some(Cow::Owned(b))).map_err(|e| cannot_read(path, e))
        };
        let (json, bin, glb) = parse_container_with(len, read, &name)?;
        let bin = bin.map(|r| Bin::OnDisk(OnDisk { file: path.to_path_buf(), start: r.start as u64, len: r.len(), stamp }));
        let mut doc = Document::with_buffers(json, bin, glb, base.as_deref(), &name)?;
        doc.path = Some(path.to_path_buf());
        Ok(doc)
    }

    /// Reads buffer 0 into memory if [`Document::load_deferred`] left it in the file.
    pub fn read_deferred(&mut self) -> Result<(), GltfError> {
        if let Some(d) = self.on_disk.take() {
            self.buffers[0] = d.read(0..d.len).map_err(|m| self.err("buffers[0]", m))?;
        }
        Ok(())
    }

    /// Parses a document from bytes; external buffers are resolved against `base_dir`.
    pub fn from_slice(bytes: &[u8], base_dir: Option<&Path>, name: &str) -> Result<Document, GltfError> {
        let (json, bin, glb) = parse_container(bytes, name)?;
        Document::with_buffers(json, bin.map(|r| Bin::Bytes(bytes[r].to_vec())), glb, base_dir, name)
    }

    /// [`Document::from_slice`] that keeps the GLB's binary chunk in the file's own allocation
    /// (moved to its front), rather than a copy beside it: the chunk is the size of the frames.
    pub fn from_vec(mut bytes: Vec<u8>, base_dir: Option<&Path>, name: &str) -> Result<Document, GltfError> {
        let (json, bin, glb) = parse_container(&bytes, name)?;
        let bin = bin.map(|r| {
            bytes.truncate(r.end);
            bytes.drain(..r.start);
            Bin::Bytes(bytes)
        });
        Document::with_buffers(json, bin, glb, base_dir, name)
    }

    fn with_buffers(json: Value, mut bin: Option<Bin>, glb: bool, base_dir: Option<&Path>, name: &str) -> Result<Document, GltfError> {
        let err = |path: &str, msg: String| GltfError::new(name, path, msg);
        let mut buffers = Vec::new();
        let mut on_disk = None;
        for (i, b) in arr(&json, "buffers").iter().enumerate() {
            let path = format!("buffers[{i}]");
            let len = get_index(b, "byteLength", name, &path)?.ok_or_else(|| err(&path, "byteLength missing".into()))?;
            let data = match b.get("uri").and_then(Value::as_str) {
                Some(uri) if uri.starts_with("data:") => {
                    decode_data_uri(uri).ok_or_else(|| err(&path, "uri is not a valid base64 data URI".into()))?
                }
                Some(uri) => {
                    let dir = base_dir.ok_or_else(|| err(&path, format!("external buffer {uri:?} but no base directory")))?;
                    let file = dir.join(percent_decode(uri));
                    std::fs::read(&file).map_err(|e| err(&path, format!("missing buffer {}: {e}", file.display())))?
                }
                None if i == 0 && bin.is_some() => match bin.take() {
                    Some(Bin::OnDisk(d)) => {
                        on_disk = Some(d);
                        Vec::new()
                    }
                    Some(Bin::Bytes(v)) => v,
                    None => Vec::new(),
                },
                None if b.get("extensions").is_some() => Vec::new(), // e.g. meshopt fallback buffers
                None => return Err(err(&path, "buffer has no uri and there is no GLB binary chunk for it".into())),
            };
            // A chunk left on disk has its length, not its bytes, here.
            let chunk_on_disk = if i == 0 { on_disk.as_mut() } else { None };
            let present = chunk_on_disk.as_ref().map_or(data.len(), |d| d.len);
            if present < len && !(present == 0 && b.get("extensions").is_some()) {
                return Err(err(&path, format!("byteLength is {len} but only {present} bytes are present")));
            }
            if let Some(d) = chunk_on_disk {
                d.len = d.len.min(len);
            }
            let mut data = data;
            data.truncate(len);
            buffers.push(data);
        }
        Ok(Document { json, buffers, name: name.to_string(), path: None, base_dir: base_dir.map(Path::to_path_buf), glb, on_disk })
    }

    pub fn err(&self, path: impl Into<String>, msg: impl Into<String>) -> GltfError {
        GltfError::new(&self.name, path, msg)
    }

    /// The array `key` of the document (empty when absent).
    pub fn list(&self, key: &str) -> &[Value] {
        arr(&self.json, key)
    }

    pub(crate) fn list_mut(&mut self, key: &str) -> &mut Vec<Value> {
        let obj = self.json.as_object_mut().expect("document is an object (checked on load)");
        let v = obj.entry(key.to_string()).or_insert_with(|| Value::Array(Vec::new()));
        if !v.is_array() {
            *v = Value::Array(Vec::new());
        }
        v.as_array_mut().expect("just made an array")
    }

    /// The bytes of `bufferViews[i]`, bounds-checked.
    pub fn buffer_view_bytes(&self, i: usize) -> Result<Cow<'_, [u8]>, GltfError> {
        let (b, range) = self.buffer_view_range(i)?;
        self.buffer_bytes(b, range, i)
    }

    /// Bytes `range` of buffer `b` (checked against its length by the caller), for
    /// `bufferViews[view]`: borrowed, or read from the file while buffer 0 is on disk (a
    /// range at a time: a view may hold many accessors).
    fn buffer_bytes(&self, b: usize, range: std::ops::Range<usize>, view: usize) -> Result<Cow<'_, [u8]>, GltfError> {
        match &self.on_disk {
            Some(d) if b == 0 => d.read(range).map(Cow::Owned).map_err(|m| self.err(format!("bufferViews[{view}]"), m)),
            _ => Ok(Cow::Borrowed(&self.buffers[b][range])),
        }
    }

    /// The length of buffer `b` as held, or as left on disk.
    fn buffer_len(&self, b: usize) -> usize {
        match &self.on_disk {
            Some(d) if b == 0 => d.len,
            _ => self.buffers[b].len(),
        }
    }

    /// The buffer and byte range of bufferView `i`, checked against the buffer's length.
    fn buffer_view_range(&self, i: usize) -> Result<(usize, std::ops::Range<usize>), GltfError> {
        let views = self.list("bufferViews");
        let path = format!("bufferViews[{i}]");
        let v = views.get(i).ok_or_else(|| self.err("", format!("bufferView {i} out of range ({} bufferViews)", views.len())))?;
        let b = get_index(v, "buffer", &self.name, &path)?.ok_or_else(|| self.err(&path, "buffer missing"))?;
        let off = get_index(v, "byteOffset", &self.name, &path)?.unwrap_or(0);
        let len = get_index(v, "byteLength", &self.name, &path)?.ok_or_else(|| self.err(&path, "byteLength missing"))?;
        if b >= self.buffers.len() {
            return Err(self.err(&path, format!("buffer {b} out of range ({} buffers)", self.buffers.len())));
        }
        let held = self.buffer_len(b);
        let end = off.checked_add(len).filter(|&e| e <= held).ok_or_else(|| {
            self.err(&path, format!("bytes {off}..{} past the end of buffers[{b}] ({held} bytes)", off as u128 + len as u128))
        })?;
        Ok((b, off..end))
    }

    /// The JSON with all buffers merged into one (each aligned to 4 bytes) and bufferViews
    /// rebased, and the logical length of that buffer; the bytes are not copied
    /// ([`Document::merged_bytes`] does).
    fn merged_json(&self) -> Result<(Value, usize), GltfError> {
        if self.on_disk.is_some() {
            return Err(self.err("buffers[0]", "internal: buffer 0 is still on disk (read_deferred or compact first)"));
        }
        let mut json = self.json.clone();
        let mut starts = Vec::with_capacity(self.buffers.len());
        let mut len = 0usize;
        for b in &self.buffers {
            starts.push(len);
            len = (len + b.len()).next_multiple_of(4);
        }
        if let Some(views) = json.get_mut("bufferViews").and_then(Value::as_array_mut) {
            for (i, v) in views.iter_mut().enumerate() {
                let path = format!("bufferViews[{i}]");
                let b = get_index(v, "buffer", &self.name, &path)?.unwrap_or(0);
                let start = *starts.get(b).ok_or_else(|| self.err(&path, format!("buffer {b} out of range")))?;
                let off = get_index(v, "byteOffset", &self.name, &path)?.unwrap_or(0);
                v["buffer"] = json!(0);
                if start + off != 0 || v.get("byteOffset").is_some() {
                    v["byteOffset"] = json!(start + off);
                }
            }
        }
        let first = self.list("buffers").first().cloned().unwrap_or_else(|| json!({}));
        let mut buf0 = first.as_object().cloned().unwrap_or_default();
        buf0.remove("uri");
        // Keep the logical length; the padding to 4 bytes stays outside byteLength.
        let logical = starts.last().map(|&s| s + self.buffers.last().map_or(0, Vec::len)).unwrap_or(0);
        buf0.insert("byteLength".into(), json!(logical));
        if let Some(obj) = json.as_object_mut() {
            if logical == 0 && self.buffers.is_empty() {
                obj.remove("buffers");
            } else {
                obj.insert("buffers".into(), Value::Array(vec![Value::Object(buf0)]));
            }
        }
        Ok((json, logical))
    }

    /// [`Document::merged_json`] of the document with `tail` more bytes after buffer 0's (its
    /// only buffer), which are written from elsewhere ([`Document::save_with_tail`]).
    fn merged_json_with_tail(&self, tail: usize) -> Result<(Value, usize), GltfError> {
        let (mut json, mut logical) = self.merged_json()?;
        if tail > 0 {
            if self.buffers.len() != 1 {
                return Err(self.err("buffers", "internal: bytes after buffer 0 in a document of several buffers"));
            }
            logical += tail;
            json["buffers"][0]["byteLength"] = json!(logical);
        }
        Ok((json, logical))
    }

    /// Writes the merged buffer's bytes (`logical` of them, then zeros to `padded`).
    fn write_merged_bytes(&self, w: &mut impl std::io::Write, logical: usize, padded: usize) -> std::io::Result<()> {
        let mut written = 0usize;
        for b in &self.buffers {
            w.write_all(b)?;
            written += b.len();
            // Between buffers only: the last one ends the logical length.
            let pad = written.next_multiple_of(4).min(logical) - written;
            w.write_all(&[0u8; 3][..pad])?;
            written += pad;
        }
        w.write_all(&vec![0u8; padded.saturating_sub(written)])
    }

    /// Writes the document as a GLB: one JSON chunk and one binary chunk holding all
    /// buffers, streamed from the buffers (no merged copy is made).
    pub fn write_glb(&self, w: &mut impl std::io::Write) -> Result<(), GltfError> {
        let (head, logical, bin_len) = self.glb_head()?;
        let io = |e: std::io::Error| self.err("", format!("cannot write: {e}"));
        w.write_all(&head).map_err(io)?;
        if let Some(bin_len) = bin_len {
            self.write_merged_bytes(w, logical, bin_len).map_err(io)?;
        }
        Ok(())
    }

    /// Everything of the GLB before the buffers' bytes (header, JSON chunk, binary chunk
    /// header), the buffers' logical length, and the binary chunk's length if there is one.
    fn glb_head(&self) -> Result<(Vec<u8>, usize, Option<usize>), GltfError> {
        self.glb_head_with_tail(0)
    }

    /// [`Document::glb_head`] with `tail` more bytes after buffer 0's ([`Document::merged_json_with_tail`]).
    fn glb_head_with_tail(&self, tail: usize) -> Result<(Vec<u8>, usize, Option<usize>), GltfError> {
        let (json, logical) = self.merged_json_with_tail(tail)?;
        let mut js = serde_json::to_vec(&json).map_err(|e| self.err("", format!("cannot serialise JSON: {e}")))?;
        while js.len() % 4 != 0 {
            js.push(b' ');
        }
        let has_bin = json.get("buffers").is_some();
        let bin_len = logical.next_multiple_of(4);
        let total = 12 + 8 + js.len() + if has_bin { 8 + bin_len } else { 0 };
        let total32 = u32::try_from(total).map_err(|_| self.err("", format!("GLB would be {total} bytes, over the 4 GiB limit")))?;
        let mut head = Vec::with_capacity(12 + 8 + js.len() + 8);
        head.extend_from_slice(GLB_MAGIC);
        head.extend_from_slice(&2u32.to_le_bytes());
        head.extend_from_slice(&total32.to_le_bytes());
        head.extend_from_slice(&(js.len() as u32).to_le_bytes());
        head.extend_from_slice(&CHUNK_JSON.to_le_bytes());
        head.extend_from_slice(&js);
        if has_bin {
            head.extend_from_slice(&(bin_len as u32).to_le_bytes());
            head.extend_from_slice(&CHUNK_BIN.to_le_bytes());
        }
        Ok((head, logical, has_bin.then_some(bin_len)))
    }

    /// The document as a GLB: one JSON chunk and one binary chunk holding all buffers.
    pub fn to_glb(&self) -> Result<Vec<u8>, GltfError> {
        let mut out = Vec::new();
        self.write_glb(&mut out)?;
        Ok(out)
    }

    /// [`Document::to_glb`], consuming the document: with one buffer the GLB is made in that
    /// buffer's memory (its bytes moved up behind the header and JSON, memory already written)
    /// instead of copied into fresh memory, which costs a page fault per 4 KiB (the decoder's
    /// output: the frames' size again).
    pub fn into_glb(mut self) -> Result<Vec<u8>, GltfError> {
        if self.buffers.len() != 1 {
            return self.to_glb();
        }
        let (head, logical, bin_len) = self.glb_head()?;
        let Some(bin_len) = bin_len else { return self.to_glb() };
        let mut glb = std::mem::take(&mut self.buffers[0]);
        debug_assert_eq!(glb.len(), logical);
        let n = glb.len();
        glb.resize(head.len() + bin_len, 0);
        glb.copy_within(0..n, head.len());
        glb[..head.len()].copy_from_slice(&head);
        Ok(glb)
    }

    /// The document as `.gltf` JSON with all buffers merged into one base64 data URI.
    pub fn to_gltf(&self) -> Result<Vec<u8>, GltfError> {
        let mut out = Vec::new();
        self.write_gltf(&mut out, None)?;
        Ok(out)
    }

    /// Writes [`Document::to_gltf`]'s bytes, the base64 streamed from the buffers (and from
    /// `tail`, buffer 0's bytes past those held, as in [`Document::save_with_tail`]) rather
    /// than made in memory: the merged bytes, their base64 and the JSON text holding it were
    /// 5.3× the frames of a decoded samba.
    fn write_gltf(&self, w: &mut impl std::io::Write, tail: Option<(&mut std::fs::File, usize)>) -> Result<(), GltfError> {
        use base64::write::EncoderWriter;
        // Not base64 (`@`, `-`), so no data URI holds it; the JSON is split there.
        const MARK: &str = "@coddyac-buffer-0-base64@";
        let io = |e: std::io::Error| self.err("", format!("cannot write: {e}"));
        let tail_len = tail.as_ref().map_or(0, |t| t.1);
        let (mut json, logical) = self.merged_json_with_tail(tail_len)?;
        let has_buffer = match json.get_mut("buffers").and_then(|b| b.get_mut(0)).and_then(Value::as_object_mut) {
            Some(b) => {
                b.insert("uri".into(), Value::String(format!("data:application/octet-stream;base64,{MARK}")));
                true
            }
            None => false,
        };
        let text = serde_json::to_vec_pretty(&json).map_err(|e| self.err("", format!("cannot serialise JSON: {e}")))?;
        if !has_buffer {
            return w.write_all(&text).map_err(io);
        }
        // The merged bytes, base64-encoded as they are written.
        let put_bytes = |out: &mut dyn std::io::Write, tail: Option<(&mut std::fs::File, usize)>| -> Result<(), GltfError> {
            match tail {
                None => self.write_merged_bytes(&mut &mut *out, logical, logical).map_err(io),
                Some((file, len)) => {
                    out.write_all(&self.buffers[0]).map_err(io)?;
                    copy_from_start(file, len, out).map_err(io)
                }
            }
        };
        let marks: Vec<usize> = text.windows(MARK.len()).enumerate().filter(|(_, x)| *x == MARK.as_bytes()).map(|(i, _)| i).collect();
        let [at] = marks[..] else {
            // The mark in some string of the document itself: the base64 made in memory.
            let mut bin = Vec::with_capacity(logical);
            put_bytes(&mut bin, tail)?;
            let uri = format!("data:application/octet-stream;base64,{}", base64::engine::general_purpose::STANDARD.encode(&bin));
            json["buffers"][0]["uri"] = Value::String(uri);
            return w.write_all(&serde_json::to_vec_pretty(&json).map_err(|e| self.err("", format!("cannot serialise JSON: {e}")))?).map_err(io);
        };
        w.write_all(&text[..at]).map_err(io)?;
        let mut enc = EncoderWriter::new(&mut *w, &base64::engine::general_purpose::STANDARD);
        put_bytes(&mut enc, tail)?;
        enc.finish().map_err(io)?;
        drop(enc);
        w.write_all(&text[at + MARK.len()..]).map_err(io)
    }

    /// Saves as `.glb` or `.gltf` by the extension of `path`, atomically (temporary file in
    /// the same directory, then rename). Refuses to overwrite the file it was loaded from.
    pub fn save(&self, path: &Path) -> Result<(), GltfError> {
        let glb = self.output_kind(path)?;
        // Both stream from the buffers into the file: no whole-file copy in memory.
        write_atomically(path, |w, _| {
            if glb {
                self.write_glb(w)
            } else {
                self.write_gltf(w, None)
            }
        })
    }

    /// Whether `path` asks for a GLB (`.glb`) or JSON (`.gltf`); an error for anything else
    /// and for the file the document was loaded from.
    pub fn output_kind(&self, path: &Path) -> Result<bool, GltfError> {
        let shown = path.display().to_string();
        let ext = path.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase);
        let glb = match ext.as_deref() {
            Some("glb") => true,
            Some("gltf") => false,
            _ => return Err(GltfError::new(&shown, "", "output must end in .glb or .gltf")),
        };
        if let Some(src) = &self.path {
            if same_file(src, path) {
                return Err(GltfError::new(&shown, "", "refusing to overwrite the input file"));
            }
        }
        Ok(glb)
    }

    /// [`Document::save`] of the document whose buffer 0 goes on with the `tail_len` bytes of
    /// `tail` (read from its start): the large views that the decoder wrote to a file as it
    /// made them instead of holding them (`extension::fill_windows_to`). The file is the one
    /// [`Document::save`] writes of the document holding those bytes in buffer 0. In a GLB the
    /// kernel copies them file to file (`copy_file_range`): they never enter this process.
    pub fn save_with_tail(&self, path: &Path, tail: &mut std::fs::File, tail_len: u64) -> Result<(), GltfError> {
        use std::io::Write as _;
        let shown = path.display().to_string();
        let glb = self.output_kind(path)?;
        let tail_len = usize::try_from(tail_len).map_err(|_| GltfError::new(&shown, "", "output over the address space"))?;
        if !glb {
            return write_atomically(path, |w, _| self.write_gltf(w, Some((tail, tail_len))));
        }
        let (head, logical, bin_len) = self.glb_head_with_tail(tail_len)?;
        write_atomically(path, |w, io| {
            w.write_all(&head).map_err(io)?;
            let Some(bin_len) = bin_len else { return Ok(()) };
            let held = self.buffers.first().map_or(&[][..], Vec::as_slice);
            w.write_all(held).map_err(io)?;
            copy_from_start(tail, tail_len, w).map_err(io)?;
            w.write_all(&vec![0u8; bin_len - logical]).map_err(io)
        })
    }

    /// Appends `bytes` as a new bufferView at the end of buffer 0 (aligned to 4 bytes);
    /// returns its index.
    pub fn add_buffer_view(&mut self, bytes: &[u8], target: Option<u32>) -> usize {
        if self.buffers.is_empty() {
            self.buffers.push(Vec::new());
            self.list_mut("buffers").push(json!({"byteLength": 0}));
        }
        let buf = &mut self.buffers[0];
        while buf.len() % 4 != 0 {
            buf.push(0);
        }
        let offset = buf.len();
        buf.extend_from_slice(bytes);
        let total = buf.len();
        self.push_view(offset, bytes.len(), total, target)
    }

    /// [`Document::add_buffer_view`] of `len` bytes that the caller writes later: the JSON (view,
    /// buffer 0's byteLength) as if they had been appended at `*end`, which stands for buffer 0's
    /// length with earlier deferred views and moves past this one. The caller then makes
    /// `buffers[0]` that long, writing each deferred view at its `byteOffset` (zeros between), so
    /// that large views can be written in one pass, in parallel, with no copy.
    pub fn add_buffer_view_deferred(&mut self, end: &mut usize, len: usize, target: Option<u32>) -> (usize, usize) {
        if self.buffers.is_empty() {
            self.buffers.push(Vec::new());
            self.list_mut("buffers").push(json!({"byteLength": 0}));
        }
        let offset = end.next_multiple_of(4);
        *end = offset + len;
        (self.push_view(offset, len, *end, target), offset)
    }

    fn push_view(&mut self, offset: usize, len: usize, total: usize, target: Option<u32>) -> usize {
        if let Some(b) = self.list_mut("buffers").get_mut(0).and_then(Value::as_object_mut) {
            b.insert("byteLength".into(), json!(total));
        }
        let mut view = Map::new();
        view.insert("buffer".into(), json!(0));
        view.insert("byteOffset".into(), json!(offset));
        view.insert("byteLength".into(), json!(len));
        if let Some(t) = target {
            view.insert("target".into(), json!(t));
        }
        let views = self.list_mut("bufferViews");
        views.push(Value::Object(view));
        views.len() - 1
    }

    /// Appends an accessor object; returns its index.
    pub fn add_accessor(&mut self, accessor: Value) -> usize {
        let a = self.list_mut("accessors");
        a.push(accessor);
        a.len() - 1
    }

    /// How many times each accessor is referenced (where [`Document::compact`] looks).
    pub fn accessor_ref_counts(&mut self) -> BTreeMap<usize, usize> {
        let mut counts = BTreeMap::new();
        visit_accessor_refs(&mut self.json, &mut |v: &mut Value| {
            if let Some(i) = v.as_u64() {
                *counts.entry(i as usize).or_default() += 1;
            }
        });
        counts
    }

    /// A copy with room for `extra` more bytes in buffer 0, so that appending them does not
    /// reallocate (a reallocation holds the old and the doubled buffer at once).
    pub fn clone_with_room(&self, extra: usize) -> Document {
        let buffers = self
            .buffers
            .iter()
            .enumerate()
            .map(|(i, b)| {
                let mut c = Vec::with_capacity(b.len() + if i == 0 { extra } else { 0 });
                c.extend_from_slice(b);
                c
            })
            .collect();
        Document {
            json: self.json.clone(),
            buffers,
            name: self.name.clone(),
            path: self.path.clone(),
            base_dir: self.base_dir.clone(),
            glb: self.glb,
            on_disk: self.on_disk.clone(),
        }
    }

    /// Drops accessors and bufferViews that nothing references, renumbers the references
    /// (meshes incl. targets, skins, animations, sparse, images, EXT_mesh_gpu_instancing,
    /// and every `bufferView` key inside an `extensions` object, e.g. Draco or ours),
    /// and repacks all bytes into buffer 0.
    pub fn compact(&mut self) -> Result<(), GltfError> {
        self.compact_deferred(usize::MAX, 0).map(|_| ())
    }

    /// [`Document::compact`] of a document whose bufferViews from index `first` on were made by
    /// [`Document::add_buffer_view_deferred`] and have no bytes yet (buffer 0 is `end` bytes long
    /// in the JSON but holds only what comes before them): they are placed as compaction places
    /// them, without bytes. Buffer 0 then holds the kept bytes before them; the caller writes
    /// them where [`Compacted`] says, zeros between.
    pub(crate) fn compact_deferred(&mut self, first: usize, end: usize) -> Result<Compacted, GltfError> {
        let held = self.buffers.first().map_or(0, Vec::len);
        // Accessor references, as mutable JSON slots.
        let n_acc = self.list("accessors").len();
        let mut used_acc = BTreeSet::new();
        visit_accessor_refs(&mut self.json, &mut |v: &mut Value| {
            if let Some(i) = v.as_u64() {
                used_acc.insert(i as usize);
            }
        });
        if let Some(&bad) = used_acc.iter().find(|&&i| i >= n_acc) {
            return Err(self.err("", format!("accessor {bad} is referenced but there are only {n_acc} accessors")));
        }
        let acc_map: HashMap<usize, usize> = used_acc.iter().enumerate().map(|(new, &old)| (old, new)).collect();
        visit_accessor_refs(&mut self.json, &mut |v: &mut Value| {
            if let Some(i) = v.as_u64() {
                *v = json!(acc_map[&(i as usize)]);
            }
        });
        let old_acc = std::mem::take(self.list_mut("accessors"));
        let kept: Vec<Value> = old_acc.into_iter().enumerate().filter(|(i, _)| used_acc.contains(i)).map(|(_, a)| a).collect();
        *self.list_mut("accessors") = kept;

        // BufferView references.
        let n_views = self.list("bufferViews").len();
        let mut used_views = BTreeSet::new();
        visit_view_refs(&mut self.json, &mut |v: &mut Value| {
            if let Some(i) = v.as_u64() {
                used_views.insert(i as usize);
            }
        });
        if let Some(&bad) = used_views.iter().find(|&&i| i >= n_views) {
            return Err(self.err("", format!("bufferView {bad} is referenced but there are only {n_views} bufferViews")));
        }
        // Repack the kept views into buffer 0, in index order, each 8-byte aligned (any
        // component and matrix alignment stays valid).
        let mut plan = Vec::with_capacity(used_views.len());
        let mut deferred = Vec::new();
        let mut packed = 0usize;
        for &i in &used_views {
            let path = format!("bufferViews[{i}]");
            let view = &self.list("bufferViews")[i];
            if view.get("extensions").and_then(|e| e.get("EXT_meshopt_compression")).is_some() {
                return Err(self.err(&path, "compact does not repack EXT_meshopt_compression bufferViews"));
            }
            let off = packed.next_multiple_of(8);
            let start = get_index(view, "byteOffset", &self.name, &path)?.unwrap_or(0);
            let len = get_index(view, "byteLength", &self.name, &path)?.unwrap_or(0);
            if i >= first {
                // Views in index order: every deferred view comes after the views with bytes.
                if get_index(view, "buffer", &self.name, &path)? != Some(0) || start < held || start.checked_add(len).map_or(true, |e| e > end) {
                    return Err(self.err(&path, format!("internal: a view still to be written outside bytes {held}..{end} of buffer 0")));
                }
                deferred.push((start, len, off));
                packed = off + len;
                continue;
            }
            let (buffer, range) = self.buffer_view_range(i).map_err(|e| e.within(&path))?;
            packed = off + range.len();
            plan.push((buffer, range, off, i));
        }
        // In place when every view moves towards the start of the one buffer (then no
        // view's bytes are overwritten before they are moved): no second copy in memory.
        // (Not when buffer 0 is still on disk: its views are read into the new buffer.)
        let in_place = self.on_disk.is_none() && self.buffers.len() == 1 && plan.iter().all(|(b, r, off, _)| *b == 0 && *off <= r.start);
        let held_end = plan.last().map_or(0, |(_, r, off, _)| off + r.len());
        let bin = if in_place {
            let mut bin = std::mem::take(&mut self.buffers[0]);
            let mut written = 0usize;
            for (_, r, off, _) in &plan {
                bin[written..*off].fill(0);
                // A view already in place (the decoder writes its large views where they end up).
                if r.start != *off {
                    bin.copy_within(r.clone(), *off);
                }
                written = off + r.len();
            }
            bin.truncate(held_end);
            bin.shrink_to_fit();
            bin
        } else {
            let mut bin = Vec::with_capacity(if deferred.is_empty() { packed } else { held_end });
            for (b, r, off, i) in &plan {
                bin.resize(*off, 0);
                bin.extend_from_slice(&self.buffer_bytes(*b, r.clone(), *i)?);
            }
            bin
        };
        self.on_disk = None;
        let mut new_views = Vec::with_capacity(used_views.len());
        let offsets = plan.iter().map(|p| p.2).chain(deferred.iter().map(|d| d.2));
        for (&i, off) in used_views.iter().zip(offsets) {
            let mut view = self.list("bufferViews")[i].clone();
            view["buffer"] = json!(0);
            view["byteOffset"] = json!(off);
            new_views.push(view);
        }
        let view_map: HashMap<usize, usize> = used_views.iter().enumerate().map(|(new, &old)| (old, new)).collect();
        visit_view_refs(&mut self.json, &mut |v: &mut Value| {
            if let Some(i) = v.as_u64() {
                *v = json!(view_map[&(i as usize)]);
            }
        });
        *self.list_mut("bufferViews") = new_views;
        let first = self.list("buffers").first().cloned().unwrap_or_else(|| json!({}));
        let mut buf0 = first.as_object().cloned().unwrap_or_default();
        buf0.remove("uri");
        let length = if deferred.is_empty() { bin.len() } else { packed };
        buf0.insert("byteLength".into(), json!(length));
        self.buffers = vec![bin];
        *self.list_mut("buffers") = vec![Value::Object(buf0)];
        if self.list("bufferViews").is_empty() {
            if let Some(o) = self.json.as_object_mut() {
                o.remove("bufferViews");
                if self.buffers[0].is_empty() {
                    o.remove("buffers");
                    self.buffers.clear();
                }
            }
        }
        if self.list("accessors").is_empty() {
            if let Some(o) = self.json.as_object_mut() {
                o.remove("accessors");
            }
        }
        Ok(Compacted { accessors: acc_map, deferred, end: length })
    }
}

/// Where [`Document::compact_deferred`] moved things: accessor indices (old → new), the
/// deferred views (old offset, length, new offset; in the order of their old offsets) and
/// buffer 0's length.
pub(crate) struct Compacted {
    pub accessors: HashMap<usize, usize>,
    pub deferred: Vec<(usize, usize, usize)>,
    pub end: usize,
}

/// Copies the first `len` bytes of `from` to `to`; file to file (a GLB's `BufWriter<File>`) the
/// kernel copies them (`copy_file_range`), without this process's memory.
fn copy_from_start<W: std::io::Write + ?Sized>(from: &mut std::fs::File, len: usize, to: &mut W) -> std::io::Result<()> {
    std::io::Seek::seek(from, std::io::SeekFrom::Start(0))?;
    let copied = std::io::copy(&mut std::io::Read::take(&mut *from, len as u64), to)?;
    if copied == len as u64 {
        Ok(())
    } else {
        Err(std::io::Error::new(std::io::ErrorKind::UnexpectedEof, format!("{copied} of the {len} bytes written apart came back")))
    }
}

/// A temporary file's name beside `path`, in its directory (so that a rename is atomic and a
/// copy stays on its file system): `.NAME.PID.KIND`.
pub(crate) fn temporary_beside(path: &Path, kind: &str) -> PathBuf {
    let dir = path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
    let fname = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    dir.join(format!(".{fname}.{}.{kind}", std::process::id()))
}

/// Writes `path` atomically: `write` fills a temporary file in the same directory, which is
/// then renamed to `path`; on any error the temporary file is removed and `path` untouched.
fn write_atomically(
    path: &Path,
    write: impl FnOnce(&mut std::io::BufWriter<std::fs::File>, &dyn Fn(std::io::Error) -> GltfError) -> Result<(), GltfError>,
) -> Result<(), GltfError> {
    use std::io::Write as _;
    let shown = path.display().to_string();
    let tmp = temporary_beside(path, "tmp");
    let io = |e: std::io::Error| GltfError::new(&shown, "", format!("cannot write: {e}"));
    let written = (|| -> Result<(), GltfError> {
        let file = std::fs::File::create(&tmp).map_err(io)?;
        let mut w = std::io::BufWriter::with_capacity(1 << 20, file);
        write(&mut w, &io)?;
        w.flush().map_err(io)?;
        w.into_inner().map_err(|e| io(e.into_error()))?;
        Ok(())
    })();
    if let Err(e) = written {
        let _ = std::fs::remove_file(&tmp);
        return Err(e);
    }
    std::fs::rename(&tmp, path).map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        io(e)
    })
}

/// Calls `f` on every JSON slot holding an accessor index.
fn visit_accessor_refs(json: &mut Value, f: &mut dyn FnMut(&mut Value)) {
    let visit_map = |m: Option<&mut Value>, f: &mut dyn FnMut(&mut Value)| {
        if let Some(Value::Object(m)) = m {
            for v in m.values_mut() {
                f(v);
            }
        }
    };
    if let Some(meshes) = json.get_mut("meshes").and_then(Value::as_array_mut) {
        for m in meshes {
            if let Some(prims) = m.get_mut("primitives").and_then(Value::as_array_mut) {
                for p in prims {
                    visit_map(p.get_mut("attributes"), f);
                    if let Some(i) = p.get_mut("indices") {
                        f(i);
                    }
                    // Our extension holds the indices accessor of a compressed primitive.
                    if let Some(i) = p.pointer_mut(&format!("/extensions/{}/indices", extension::EXTENSION)) {
                        f(i);
                    }
                    if let Some(ts) = p.get_mut("targets").and_then(Value::as_array_mut) {
                        for t in ts {
                            visit_map(Some(t), f);
                        }
                    }
                }
            }
        }
    }
    if let Some(skins) = json.get_mut("skins").and_then(Value::as_array_mut) {
        for s in skins {
            if let Some(i) = s.get_mut("inverseBindMatrices") {
                f(i);
            }
        }
    }
    if let Some(anims) = json.get_mut("animations").and_then(Value::as_array_mut) {
        for a in anims {
            if let Some(ss) = a.get_mut("samplers").and_then(Value::as_array_mut) {
                for s in ss {
                    for k in ["input", "output"] {
                        if let Some(i) = s.get_mut(k) {
                            f(i);
                        }
                    }
                }
            }
        }
    }
    if let Some(nodes) = json.get_mut("nodes").and_then(Value::as_array_mut) {
        for n in nodes {
            let inst = n.get_mut("extensions").and_then(|e| e.get_mut("EXT_mesh_gpu_instancing"));
            visit_map(inst.and_then(|i| i.get_mut("attributes")), f);
        }
    }
}

/// Calls `f` on every JSON slot holding a bufferView index.
fn visit_view_refs(json: &mut Value, f: &mut dyn FnMut(&mut Value)) {
    fn in_extensions(v: &mut Value, inside: bool, f: &mut dyn FnMut(&mut Value)) {
        match v {
            Value::Object(m) => {
                for (k, x) in m.iter_mut() {
                    if inside && k == "bufferView" && x.is_u64() {
                        f(x);
                    } else {
                        in_extensions(x, inside || k == "extensions", f);
                    }
                }
            }
            Value::Array(a) => a.iter_mut().for_each(|x| in_extensions(x, inside, f)),
            _ => {}
        }
    }
    if let Some(accs) = json.get_mut("accessors").and_then(Value::as_array_mut) {
        for a in accs {
            if let Some(v) = a.get_mut("bufferView") {
                f(v);
            }
            if let Some(sp) = a.get_mut("sparse") {
                for k in ["indices", "values"] {
                    if let Some(v) = sp.get_mut(k).and_then(|x| x.get_mut("bufferView")) {
                        f(v);
                    }
                }
            }
        }
    }
    if let Some(imgs) = json.get_mut("images").and_then(Value::as_array_mut) {
        for im in imgs {
            if let Some(v) = im.get_mut("bufferView") {
                f(v);
            }
        }
    }
    // Extension objects anywhere (Draco primitives, compressed-animation extensions, …).
    if let Value::Object(m) = json {
        for (k, x) in m.iter_mut() {
            if k != "accessors" && k != "images" && k != "bufferViews" {
                in_extensions(x, k == "extensions", f);
            } else if k != "bufferViews" {
                // extensions nested inside accessors/images still count
                if let Value::Array(items) = x {
                    for it in items {
                        if let Some(e) = it.get_mut("extensions") {
                            in_extensions(e, true, f);
                        }
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn same_file_sees_through_spellings_and_needs_no_output_yet() {
        let dir = tempfile::tempdir().unwrap();
        let input = dir.path().join("in.glb");
        std::fs::write(&input, b"x").unwrap();
        let other = dir.path().join(".").join("sub").join("..").join("in.glb");
        std::fs::create_dir(dir.path().join("sub")).unwrap();
        assert!(same_file(&input, &other));
        let missing = dir.path().join("out.glb");
        assert!(!same_file(&input, &missing));
        assert!(same_file(&missing, &missing), "an output not written yet, named twice");
    }

    #[test]
    fn percent_decoding() {
        assert_eq!(percent_decode("a%20b.bin"), "a b.bin");
        assert_eq!(percent_decode("100%"), "100%");
    }

    #[test]
    fn into_glb_is_to_glb() {
        let mut doc = Document::from_slice(br#"{"asset":{"version":"2.0"}}"#, None, "t.gltf").unwrap();
        assert_eq!(doc.clone().into_glb().unwrap(), doc.to_glb().unwrap());
        doc.add_buffer_view(&[1, 2, 3, 4, 5], None);
        doc.add_buffer_view(&[6, 7, 8, 9, 10, 11], None);
        assert_eq!(doc.clone().into_glb().unwrap(), doc.to_glb().unwrap());
        doc.buffers.push(vec![1, 2, 3]);
        doc.list_mut("buffers").push(json!({"byteLength": 3}));
        assert_eq!(doc.clone().into_glb().unwrap(), doc.to_glb().unwrap());
    }

    /// Compaction before the deferred views are written, then writing them where it says, is
    /// the document that writing them first and compacting gives.
    #[test]
    fn compact_deferred_places_the_views_as_compact_does() {
        let make = || {
            let mut doc = Document::from_slice(br#"{"asset":{"version":"2.0"}}"#, None, "t.gltf").unwrap();
            let dropped = doc.add_buffer_view(&[1, 2, 3, 4, 5], None);
            let kept = doc.add_buffer_view(&[6, 7, 8, 9, 10, 11], None);
            doc.add_accessor(json!({"bufferView": dropped, "componentType": 5121, "count": 5, "type": "SCALAR"}));
            doc.add_accessor(json!({"bufferView": kept, "componentType": 5121, "count": 6, "type": "SCALAR"}));
            let mut end = doc.buffers[0].len();
            let (empty, at_empty) = doc.add_buffer_view_deferred(&mut end, 0, None);
            let (full, at_full) = doc.add_buffer_view_deferred(&mut end, 7, None);
            doc.add_accessor(json!({"bufferView": empty, "componentType": 5121, "count": 0, "type": "SCALAR"}));
            doc.add_accessor(json!({"bufferView": full, "componentType": 5121, "count": 7, "type": "SCALAR"}));
            doc.json["meshes"] = json!([{"primitives": [{"attributes": {"POSITION": 1}, "targets": [{"POSITION": 2}, {"POSITION": 3}]}]}]);
            (doc, end, at_empty, at_full)
        };
        let bytes = [21u8, 22, 23, 24, 25, 26, 27];
        let (mut first, end, _, at) = make();
        first.buffers[0].resize(end, 0);
        first.buffers[0][at..at + 7].copy_from_slice(&bytes);
        first.compact().unwrap();

        let (mut later, end, at_empty, at) = make();
        let moved = later.compact_deferred(2, end).unwrap();
        assert_eq!(moved.accessors.get(&3), Some(&2), "the accessors renumbered");
        assert_eq!(moved.deferred.iter().map(|d| (d.0, d.1)).collect::<Vec<_>>(), vec![(at_empty, 0), (at, 7)]);
        assert!(later.buffers[0].len() < moved.end, "the deferred bytes are not held");
        let new_at = moved.deferred[1].2;
        later.buffers[0].resize(moved.end, 0);
        later.buffers[0][new_at..new_at + 7].copy_from_slice(&bytes);
        assert_eq!(later.json, first.json);
        assert_eq!(later.buffers, first.buffers);
    }

    #[test]
    fn a_deferred_glb_reads_and_compacts_as_a_loaded_one() {
        let mut doc = Document::from_slice(br#"{"asset":{"version":"2.0"}}"#, None, "t.glb").unwrap();
        let shared = doc.add_buffer_view(&[1, 2, 3, 4, 5, 6, 7, 8], None);
        let own = doc.add_buffer_view(&[9, 10, 11, 12], None);
        doc.add_accessor(json!({"bufferView": shared, "componentType": 5121, "count": 4, "type": "SCALAR"}));
        doc.add_accessor(json!({"bufferView": shared, "byteOffset": 4, "componentType": 5121, "count": 4, "type": "SCALAR"}));
        doc.add_accessor(json!({"bufferView": own, "componentType": 5121, "count": 4, "type": "SCALAR"}));
        doc.json["meshes"] = json!([{"primitives": [{"attributes": {"POSITION": 0}, "targets": [{"POSITION": 1}, {"POSITION": 2}]}]}]);
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("t.glb");
        std::fs::write(&path, doc.to_glb().unwrap()).unwrap();

        let loaded = Document::load(&path).unwrap();
        let deferred = Document::load_deferred(&path).unwrap();
        assert!(deferred.buffers[0].is_empty() && deferred.on_disk.is_some(), "the binary chunk is not held");
        for a in 0..3 {
            assert_eq!(read_accessor_f32(&deferred, a).unwrap().values, read_accessor_f32(&loaded, a).unwrap().values, "accessor {a}");
        }
        assert_eq!(&*deferred.buffer_view_bytes(shared).unwrap(), &*loaded.buffer_view_bytes(shared).unwrap());
        assert!(deferred.to_glb().unwrap_err().to_string().contains("still on disk"));

        // Compaction reads the kept views in: the document compacting the loaded one gives.
        let (mut a, mut b) = (loaded.clone(), deferred.clone());
        for d in [&mut a, &mut b] {
            d.list_mut("accessors")[2].as_object_mut().unwrap().remove("bufferView");
            d.compact().unwrap();
        }
        assert!(b.on_disk.is_none());
        assert_eq!(a, b);
        let mut whole = deferred.clone();
        whole.read_deferred().unwrap();
        assert_eq!(whole, loaded);

        // A pipe cannot be read twice: it loads whole.
        #[cfg(unix)]
        {
            let fifo = dir.path().join("fifo.glb");
            assert!(std::process::Command::new("mkfifo").arg(&fifo).status().unwrap().success());
            let bytes = std::fs::read(&path).unwrap();
            let writer = {
                let fifo = fifo.clone();
                std::thread::spawn(move || std::fs::write(fifo, bytes).unwrap())
            };
            let piped = Document::load_deferred(&fifo).unwrap();
            writer.join().unwrap();
            assert!(piped.on_disk.is_none());
            assert_eq!((&piped.json, &piped.buffers), (&loaded.json, &loaded.buffers));
        }

        // The file changed after loading (here: cut short): the read names the file, the bytes
        // and the view, rather than reading other bytes than those checked.
        let len = std::fs::metadata(&path).unwrap().len();
        std::fs::OpenOptions::new().write(true).open(&path).unwrap().set_len(len - 6).unwrap();
        let e = read_accessor_f32(&deferred, 2).unwrap_err().to_string();
        assert!(e.contains("cannot read bytes") && e.contains("t.glb") && e.contains("bufferViews[1]") && e.contains("changed"), "{e}");
    }

    /// `load_deferred` walks a GLB's chunk headers in the file instead of reading it whole:
    /// every prefix of a GLB, and each byte of its header and chunk headers changed, fails or
    /// loads with `load`'s result, message for message.
    #[test]
    fn a_deferred_load_reads_the_containers_of_a_loaded_one() {
        let mut doc = Document::from_slice(br#"{"asset":{"version":"2.0"}}"#, None, "t.glb").unwrap();
        let v = doc.add_buffer_view(&[1, 2, 3, 4, 5, 6, 7, 8], None);
        doc.add_accessor(json!({"bufferView": v, "componentType": 5121, "count": 8, "type": "SCALAR"}));
        let glb = doc.to_glb().unwrap();
        let json_len = u32::from_le_bytes([glb[12], glb[13], glb[14], glb[15]]) as usize;
        let bin_header = 20 + json_len;
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("t.glb");
        let same = |bytes: &[u8], what: &str| {
            std::fs::write(&path, bytes).unwrap();
            match (Document::load(&path), Document::load_deferred(&path)) {
                (Ok(a), Ok(mut b)) => {
                    b.read_deferred().unwrap();
                    assert_eq!((&a.json, &a.buffers, a.glb), (&b.json, &b.buffers, b.glb), "{what}");
                }
                (Err(a), Err(b)) => assert_eq!(a.to_string(), b.to_string(), "{what}"),
                (a, b) => panic!("{what}: load gave {:?}, load_deferred {:?}", a.map(|_| ()), b.map(|_| ())),
            }
        };
        for cut in 0..=glb.len() {
            same(&glb[..cut], &format!("the first {cut} bytes"));
        }
        // A chunk after the binary one, which both skip.
        let mut extra = glb.clone();
        extra.extend_from_slice(&[4, 0, 0, 0, b'X', b'T', b'R', b'A', 0, 0, 0, 0]);
        let total = extra.len() as u32;
        extra[8..12].copy_from_slice(&total.to_le_bytes());
        same(&extra, "an unknown chunk at the end");
        for at in (0..20).chain(bin_header..bin_header + 8) {
            for flip in [0x01u8, 0x80, 0xff] {
                let mut bad = extra.clone();
                bad[at] ^= flip;
                same(&bad, &format!("byte {at} ^ {flip:#x}"));
            }
        }
    }

    #[test]
    fn compact_drops_unused_and_renumbers() {
        let mut doc = Document::from_slice(br#"{"asset":{"version":"2.0"}}"#, None, "t.gltf").unwrap();
        let v0 = doc.add_buffer_view(&[1, 2, 3, 4], None);
        let v1 = doc.add_buffer_view(&[5, 6, 7, 8, 9, 10, 11, 12], None);
        let a0 = doc.add_accessor(json!({"bufferView": v0, "componentType": 5126, "count": 1, "type": "SCALAR"}));
        let a1 = doc.add_accessor(json!({"bufferView": v1, "componentType": 5126, "count": 2, "type": "SCALAR"}));
        assert_eq!((a0, a1), (0, 1));
        doc.json["skins"] = json!([{"joints": [0], "inverseBindMatrices": 1}]);
        doc.compact().unwrap();
        assert_eq!(doc.list("accessors").len(), 1);
        assert_eq!(doc.json["skins"][0]["inverseBindMatrices"], json!(0));
        assert_eq!(doc.json["accessors"][0]["bufferView"], json!(0));
        assert_eq!(&*doc.buffer_view_bytes(0).unwrap(), &[5, 6, 7, 8, 9, 10, 11, 12]);
        assert_eq!(doc.buffers[0].len(), 8);
    }
}
