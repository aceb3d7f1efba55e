//! The `CODDYAC_mesh_animation_compression` extension: where the streams sit in a
//! document and which accessors they fill (see `extension-spec/`).
//!
//! Encoding starts from a document in the standard per-frame layout (the writer's
//! output): base POSITION, one morph target per frame, one-hot weights. Each clip of
//! each animated primitive gets a stream in a bufferView; the accessors it replaces lose
//! their bufferView. Decoding fills those accessors again and removes the extension.

use super::{arr, read_accessor_f32, write, AnimationRef, Document, GltfError};
use crate::animation::Animation;
use serde_json::{json, Map, Value};
use std::collections::BTreeMap;

/// The extension's name, as it appears in the document.
pub const EXTENSION: &str = "CODDYAC_mesh_animation_compression";

const FLOAT: u64 = 5126;
const ARRAY_BUFFER: u32 = 34962;
const ELEMENT_ARRAY_BUFFER: u32 = 34963;

/// Where the frames of one clip of one primitive sit in a per-frame document.
#[derive(Clone, Debug, PartialEq)]
pub struct FrameSlots {
    pub mesh: usize,
    pub primitive: usize,
    /// The animation and its weights sampler that play the frames.
    pub animation: usize,
    pub sampler: usize,
    /// Frame 0 is the base POSITION (and frames 1.. are targets), or every frame is a target.
    pub base_frame: bool,
    /// The target of the first frame stored as a target.
    pub first_target: usize,
    pub frame_count: usize,
    /// Frame 0 of this stream fills POSITION (true with `base_frame`; also set on the
    /// first stream of a primitive none of whose streams has a base frame, so that the
    /// raw POSITION need not be stored).
    pub fills_position: bool,
}

impl FrameSlots {
    /// The morph target of frame `k`, or `None` for the base frame.
    pub fn target_of(&self, k: usize) -> Option<usize> {
        match (self.base_frame, k) {
            (true, 0) => None,
            (true, k) => Some(self.first_target + k - 1),
            (false, k) => Some(self.first_target + k),
        }
    }
}

fn index(v: &Value, pointer: &str) -> Option<usize> {
    v.pointer(pointer).and_then(Value::as_u64).map(|x| x as usize)
}

/// Finds, in a document written by [`super::write_per_frame`], the slots of each item
/// (matched by mesh, primitive and frame times; clips with equal times in item order).
pub fn locate(doc: &Document, items: &[(AnimationRef, Animation)]) -> Result<Vec<FrameSlots>, GltfError> {
    let nodes = doc.list("nodes");
    // (mesh, primitive, animation, sampler) taken: the primitives of a mesh share its weights
    // samplers, so each primitive may claim each sampler once.
    let mut used: Vec<(usize, usize, usize, usize)> = Vec::new();
    let mut out = Vec::with_capacity(items.len());
    for (r, a) in items {
        let path = format!("meshes[{}].primitives[{}]", r.mesh, r.primitive);
        let prim = doc
            .list("meshes")
            .get(r.mesh)
            .and_then(|m| arr(m, "primitives").get(r.primitive))
            .ok_or_else(|| doc.err(&path, "no such primitive"))?;
        let target_count = arr(prim, "targets").len();
        let instancing: Vec<usize> =
            (0..nodes.len()).filter(|&n| index(&nodes[n], "/mesh") == Some(r.mesh)).collect();
        let mut found = None;
        'search: for (ai, anim) in doc.list("animations").iter().enumerate() {
            for ch in arr(anim, "channels") {
                let (Some(node), Some(s)) = (index(ch, "/target/node"), index(ch, "/sampler")) else { continue };
                if ch.pointer("/target/path").and_then(Value::as_str) != Some("weights")
                    || !instancing.contains(&node)
                    || used.contains(&(r.mesh, r.primitive, ai, s))
                {
                    continue;
                }
                let sampler = &arr(anim, "samplers").get(s).cloned().unwrap_or(Value::Null);
                let (Some(input), Some(output)) = (index(sampler, "/input"), index(sampler, "/output")) else { continue };
                let times = read_accessor_f32(doc, input)?.values;
                if times.len() != a.frame_count || times.iter().zip(&a.times).any(|(x, y)| x.to_bits() != y.to_bits()) {
                    continue;
                }
                found = Some((ai, s, output));
                break 'search;
            }
        }
        let (animation, sampler, output) =
            found.ok_or_else(|| doc.err(&path, "no weights sampler plays these frames (not a per-frame document?)"))?;
        used.push((r.mesh, r.primitive, animation, sampler));
        // Which target each key shows, from the one-hot weights.
        let w = read_accessor_f32(doc, output)?.values;
        if w.len() != a.frame_count * target_count {
            return Err(doc.err(&path, format!("weights of animations[{animation}] do not fit {target_count} targets")));
        }
        let shown: Vec<Option<usize>> = w
            .chunks(target_count.max(1))
            .map(|row| row.iter().position(|&x| x == 1.0))
            .take(a.frame_count)
            .collect();
        let base_frame = shown.first().is_some_and(Option::is_none);
        let first_target = shown.iter().flatten().next().copied().unwrap_or(0);
        let slots = FrameSlots { mesh: r.mesh, primitive: r.primitive, animation, sampler, base_frame, first_target, frame_count: a.frame_count, fills_position: base_frame };
        if (0..a.frame_count).any(|k| slots.target_of(k) != shown[k]) {
            return Err(doc.err(&path, "frames are not stored as one contiguous run of targets"));
        }
        out.push(slots);
    }
    Ok(out)
}

/// The POSITION accessor of primitive `prim` (at `path`) and those of its targets, in order.
fn position_and_targets(doc: &Document, prim: &Value, path: &str) -> Result<(usize, Vec<usize>), GltfError> {
    let position = index(prim, "/attributes/POSITION").ok_or_else(|| doc.err(path, "attributes.POSITION missing"))?;
    let targets = arr(prim, "targets").iter().map(|t| index(t, "/POSITION")).collect::<Option<_>>().ok_or_else(|| doc.err(path, "a target has no POSITION"))?;
    Ok((position, targets))
}

/// How many times the streams fill each accessor on decoding: the targets of their frames,
/// and POSITION where a stream fills it (as [`fill_windows_to`] finds them).
pub fn filled_accessors(doc: &Document, streams: &[StreamRef]) -> Result<BTreeMap<usize, usize>, GltfError> {
    let mut filled = BTreeMap::new();
    for s in streams {
        let (m, p) = (s.slots.mesh, s.slots.primitive);
        let path = format!("meshes[{m}].primitives[{p}]");
        let (position, targets) = position_and_targets(doc, &doc.json["meshes"][m]["primitives"][p], &path)?;
        for t in (0..s.slots.frame_count).filter_map(|k| s.slots.target_of(k)) {
            let a = *targets.get(t).ok_or_else(|| doc.err(&path, format!("target {t} out of range")))?;
            *filled.entry(a).or_default() += 1;
        }
        if s.slots.fills_position {
            *filled.entry(position).or_default() += 1;
        }
    }
    Ok(filled)
}

fn accessor_mut(doc: &mut Document, i: usize) -> &mut Map<String, Value> {
    doc.list_mut("accessors")[i].as_object_mut().expect("accessor is an object")
}

/// Target deltas such that `base + delta` in f32 gives the decoded frame bit for bit wherever
/// some f32 delta does (plain `x - b` can round off by an ulp, so the saved file would not hold
/// the frames the encoder measured); elsewhere the nearest delta.
fn deltas(frame: &[f32], base: &[f32]) -> Vec<f32> {
    frame.iter().zip(base).map(|(&x, &b)| write::stored_delta(b, x)).collect()
}

/// The frames a decoded file holds for `frames` decoded into `slots`, when the primitive's
/// POSITION is `base`: a frame stored as a target reads back as `base + delta` in f32, which is
/// the frame itself except where no f32 delta reaches it (a coordinate near zero against a
/// large base: off by under an ulp of the base); the base frame reads back as `base`. What the
/// encoder measures, so that its figures are those of the decoded file.
pub fn as_stored(frames: &Animation, slots: &FrameSlots, base: &[f32]) -> Animation {
    let mut out = frames.clone();
    to_stored(&mut out, slots, base);
    out
}

/// [`as_stored`] in place (each frame's stored form depends on that frame and `base` only),
/// for callers that do not keep the frames as decoded.
pub fn to_stored(frames: &mut Animation, slots: &FrameSlots, base: &[f32]) {
    for k in 0..frames.frame_count.min(slots.frame_count) {
        frame_to_stored(slots, k, frames.frame_mut(k), base);
    }
}

/// [`to_stored`] of frame `k` alone, in place (frames past the slots are left as they are).
pub fn frame_to_stored(slots: &FrameSlots, k: usize, frame: &mut [f32], base: &[f32]) {
    if k >= slots.frame_count {
        return;
    }
    match slots.target_of(k) {
        None => frame.copy_from_slice(base),
        Some(_) => {
            for (x, &b) in frame.iter_mut().zip(base) {
                *x = b + write::stored_delta(b, *x);
            }
        }
    }
}

fn strip_data(doc: &mut Document, accessor: usize) {
    let a = accessor_mut(doc, accessor);
    a.remove("bufferView");
    a.remove("byteOffset");
}

fn add_extension_name(doc: &mut Document, key: &str) {
    let list = doc.list_mut(key);
    if !list.iter().any(|v| v.as_str() == Some(EXTENSION)) {
        list.push(json!(EXTENSION));
    }
}

/// One stream to attach: its slots, bytes, and the frames the decoder will produce
/// (the accessors' min/max describe the decoded data).
pub struct Attachment<'a> {
    pub slots: FrameSlots,
    pub stream: Vec<u8>,
    pub decoded: &'a Animation,
}

/// Coordinate-wise min and max of VEC3 values, as the accessors' `min`/`max` hold them.
pub type Bounds = ([f32; 3], [f32; 3]);

/// One stream to attach with only what [`attach_bounded`] needs of its decoded frames: frame 0
/// (the POSITION when this stream fills it) and the bounds of each target's deltas against the
/// primitive's POSITION (see [`target_bounds`]), so that the caller need not keep the frames.
pub struct BoundedAttachment {
    pub slots: FrameSlots,
    pub stream: Vec<u8>,
    pub frame0: Vec<f32>,
    /// One per frame stored as a target, in frame order.
    pub target_bounds: Vec<Bounds>,
}

/// Which stream of a primitive fills its POSITION with its decoded frame 0: the one with a
/// base frame, else the first (`list` in the order the streams are attached).
fn filling(list: &[&FrameSlots]) -> usize {
    list.iter().position(|s| s.base_frame).unwrap_or(0)
}

/// The frame 0 that fills POSITION for each of `slots` (index into `slots`): the one whose
/// frame 0 [`attach`] stores as the primitive's POSITION.
pub fn position_filler(slots: &[FrameSlots], i: usize) -> usize {
    let same: Vec<usize> = (0..slots.len()).filter(|&j| slots[j].mesh == slots[i].mesh && slots[j].primitive == slots[i].primitive).collect();
    let refs: Vec<&FrameSlots> = same.iter().map(|&j| &slots[j]).collect();
    same.get(filling(&refs)).copied().unwrap_or(i)
}

/// The bounds of the target deltas of `frames` (decoded into `slots`) against `base`, the
/// primitive's POSITION: what [`attach`] writes as the targets' min/max.
pub fn target_bounds(frames: &Animation, slots: &FrameSlots, base: &[f32]) -> Vec<Bounds> {
    (0..slots.frame_count).filter_map(|k| frame_target_bounds(slots, k, frames.frame(k), base)).collect()
}

/// [`target_bounds`]' entry for frame `k`: `None` when the frame is not stored as a target.
pub fn frame_target_bounds(slots: &FrameSlots, k: usize, frame: &[f32], base: &[f32]) -> Option<Bounds> {
    (k < slots.frame_count && slots.target_of(k).is_some()).then(|| bounds(&deltas(frame, base)))
}

/// Puts the streams into the document and strips the data they replace.
pub fn attach(doc: &mut Document, attachments: &[Attachment]) -> Result<(), GltfError> {
    attach_with(doc, attachments, false)
}

/// [`attach`], or with `fallback` keep the uncompressed data: the accessors keep their
/// bufferViews (and their min/max, which describe that data), the extension is listed in
/// `extensionsUsed` only, and a loader without it reads the file as plain glTF.
pub fn attach_with(doc: &mut Document, attachments: &[Attachment], fallback: bool) -> Result<(), GltfError> {
    let mut by_primitive: BTreeMap<(usize, usize), Vec<&Attachment>> = BTreeMap::new();
    for a in attachments {
        by_primitive.entry((a.slots.mesh, a.slots.primitive)).or_default().push(a);
    }
    let mut bounded = Vec::with_capacity(attachments.len());
    for a in attachments {
        let list = &by_primitive[&(a.slots.mesh, a.slots.primitive)];
        let refs: Vec<&FrameSlots> = list.iter().map(|x| &x.slots).collect();
        let base = list[filling(&refs)].decoded.frame(0);
        let target_bounds = if fallback { Vec::new() } else { target_bounds(a.decoded, &a.slots, base) };
        bounded.push(BoundedAttachment { slots: a.slots.clone(), stream: a.stream.clone(), frame0: a.decoded.frame(0).to_vec(), target_bounds });
    }
    attach_bounded(doc, &bounded, fallback)
}

/// [`attach_with`] from the streams' bounds (the `target_bounds` are not read with `fallback`).
/// The document may be the per-frame one or one written without the frames' data
/// ([`super::write_per_frame_without_data`]): both give the same file.
pub fn attach_bounded(doc: &mut Document, attachments: &[BoundedAttachment], fallback: bool) -> Result<(), GltfError> {
    let strip = |doc: &mut Document, accessor: usize, min_max: Option<Bounds>| {
        if !fallback {
            if let Some((lo, hi)) = min_max {
                let a = accessor_mut(doc, accessor);
                a.insert("min".into(), json!(lo));
                a.insert("max".into(), json!(hi));
            }
            strip_data(doc, accessor);
        }
    };
    let mut by_primitive: BTreeMap<(usize, usize), Vec<&BoundedAttachment>> = BTreeMap::new();
    for a in attachments {
        by_primitive.entry((a.slots.mesh, a.slots.primitive)).or_default().push(a);
    }
    for ((m, p), list) in by_primitive {
        let prim = doc.json["meshes"][m]["primitives"][p].clone();
        let path = format!("meshes[{m}].primitives[{p}]");
        let (position, targets) = position_and_targets(doc, &prim, &path)?;
        // One stream fills POSITION with its decoded frame 0: the base-frame one, else the first.
        let filler = filling(&list.iter().map(|a| &a.slots).collect::<Vec<_>>());
        let base_bounds = bounds(&list[filler].frame0);
        let mut streams = Vec::new();
        for (i, a) in list.iter().enumerate() {
            let s = &a.slots;
            let mut next = a.target_bounds.iter();
            for k in 0..s.frame_count {
                if let Some(t) = s.target_of(k) {
                    let acc = *targets.get(t).ok_or_else(|| doc.err(&path, format!("target {t} out of range")))?;
                    let b = if fallback {
                        None
                    } else {
                        Some(*next.next().ok_or_else(|| doc.err(&path, format!("no bounds given for target {t}")))?)
                    };
                    strip(doc, acc, b);
                }
            }
            let output = doc.json["animations"][s.animation]["samplers"][s.sampler]["output"].as_u64().unwrap_or(u64::MAX) as usize;
            if output >= doc.list("accessors").len() {
                return Err(doc.err(&path, "weights sampler output out of range"));
            }
            strip(doc, output, None);
            let view = doc.add_buffer_view(&a.stream, None);
            streams.push(json!({
                "bufferView": view,
                "animation": s.animation,
                "sampler": s.sampler,
                "firstTarget": s.first_target,
                "baseFrame": s.base_frame,
                "fillsPosition": i == filler,
            }));
        }
        strip(doc, position, Some(base_bounds));
        let indices = if fallback { None } else { index(&prim, "/indices") };
        if let Some(ind) = indices {
            strip_data(doc, ind);
        }
        let prim = doc.json["meshes"][m]["primitives"][p].as_object_mut().expect("primitive is an object");
        // The indices accessor has no data until decoding; loaders such as tinygltf refuse a
        // primitive whose `indices` accessor has no bufferView, so the reference moves into the
        // extension and comes back on decoding.
        if indices.is_some() {
            prim.remove("indices");
        }
        let ext = prim.entry("extensions").or_insert_with(|| json!({}));
        ext[EXTENSION] = match indices {
            Some(ind) => json!({ "streams": streams, "indices": ind }),
            None => json!({ "streams": streams }),
        };
    }
    add_extension_name(doc, "extensionsUsed");
    if !fallback {
        add_extension_name(doc, "extensionsRequired");
    }
    doc.compact()
}

/// One stream found in a compressed document.
#[derive(Clone, Debug)]
pub struct StreamRef {
    pub slots: FrameSlots,
    pub bytes: Vec<u8>,
}

/// Every stream of the document, in mesh, primitive and stream order. Errors name the JSON path.
pub fn streams(doc: &Document) -> Result<Vec<StreamRef>, GltfError> {
    let mut out = Vec::new();
    for (m, mesh) in doc.list("meshes").iter().enumerate() {
        for (p, prim) in arr(mesh, "primitives").iter().enumerate() {
            let Some(ext) = prim.pointer(&format!("/extensions/{EXTENSION}")) else { continue };
            let epath = format!("meshes[{m}].primitives[{p}].extensions.{EXTENSION}");
            let list = ext.get("streams").and_then(Value::as_array).ok_or_else(|| doc.err(&epath, "streams must be an array"))?;
            if list.is_empty() {
                return Err(doc.err(&epath, "streams is empty"));
            }
            for (i, s) in list.iter().enumerate() {
                let spath = format!("{epath}.streams[{i}]");
                let field = |k: &str| {
                    s.get(k).and_then(Value::as_u64).map(|x| x as usize).ok_or_else(|| doc.err(&spath, format!("{k} must be a non-negative integer")))
                };
                let view = field("bufferView")?;
                let (animation, sampler, first_target) = (field("animation")?, field("sampler")?, field("firstTarget")?);
                let flag = |k: &str, default: bool| match s.get(k) {
                    None => Ok(default),
                    Some(Value::Bool(b)) => Ok(*b),
                    Some(_) => Err(doc.err(&spath, format!("{k} must be a boolean"))),
                };
                let base_frame = flag("baseFrame", true)?;
                let fills_position = flag("fillsPosition", base_frame)?;
                let sampler_json = doc
                    .list("animations")
                    .get(animation)
                    .and_then(|a| arr(a, "samplers").get(sampler))
                    .ok_or_else(|| doc.err(&spath, format!("animations[{animation}].samplers[{sampler}] does not exist")))?;
                let input = index(sampler_json, "/input").ok_or_else(|| doc.err(&spath, "the sampler has no input"))?;
                let frame_count = doc
                    .list("accessors")
                    .get(input)
                    .and_then(|a| a.get("count"))
                    .and_then(Value::as_u64)
                    .ok_or_else(|| doc.err(&spath, "the sampler input accessor has no count"))? as usize;
                let bytes = doc.buffer_view_bytes(view).map_err(|e| e.within(&format!("{spath}.bufferView")))?.to_vec();
                out.push(StreamRef { slots: FrameSlots { mesh: m, primitive: p, animation, sampler, base_frame, first_target, frame_count, fills_position }, bytes });
            }
        }
    }
    Ok(out)
}

/// Coordinate-wise min and max of VEC3 values (zeros for none).
fn bounds(values: &[f32]) -> ([f32; 3], [f32; 3]) {
    let mut lo = [f32::INFINITY; 3];
    let mut hi = [f32::NEG_INFINITY; 3];
    for p in values.chunks_exact(3) {
        for c in 0..3 {
            lo[c] = lo[c].min(p[c]);
            hi[c] = hi[c].max(p[c]);
        }
    }
    if values.is_empty() {
        (lo, hi) = ([0.0; 3], [0.0; 3]);
    }
    (lo, hi)
}

fn put_floats(out: &mut [u8], values: &[f32]) {
    for (o, x) in out.chunks_exact_mut(4).zip(values) {
        o.copy_from_slice(&x.to_le_bytes());
    }
}

/// Writes a morph target's deltas ([`deltas`] of `frame` against `base`) as little-endian bytes
/// into `out` and returns their [`bounds`], in one pass: the same values (a block at a time, see
/// [`write::exact_delta_block`]), and the bounds from the same comparisons in the same order.
fn put_deltas(out: &mut [u8], frame: &[f32], base: &[f32]) -> Bounds {
    const B: usize = write::DELTA_BLOCK;
    let n = frame.len().min(base.len());
    let full = n / 3 * 3;
    let mut lo = [f32::INFINITY; 3];
    let mut hi = [f32::NEG_INFINITY; 3];
    let delta = |x: f32, b: f32| write::stored_delta(b, x);
    let mut put = |o: &mut [u8], d: &[f32]| {
        for (o, v) in o.chunks_exact_mut(12).zip(d.chunks_exact(3)) {
            for c in 0..3 {
                lo[c] = lo[c].min(v[c]);
                hi[c] = hi[c].max(v[c]);
                o[4 * c..4 * c + 4].copy_from_slice(&v[c].to_le_bytes());
            }
        }
    };
    // Whole blocks (B is a multiple of 3, so each starts a vertex), then the rest one by one.
    let blocked = full / B * B;
    let mut d = [0f32; B];
    for ((o, x), b) in out[..4 * blocked].chunks_exact_mut(4 * B).zip(frame[..blocked].chunks_exact(B)).zip(base[..blocked].chunks_exact(B)) {
        let (x, b): (&[f32; B], &[f32; B]) = (x.try_into().expect("block"), b.try_into().expect("block"));
        if !write::exact_delta_block(b, x, &mut d) {
            for i in 0..B {
                d[i] = delta(x[i], b[i]);
            }
        }
        put(o, &d);
    }
    let rest: Vec<f32> = (blocked..full).map(|i| delta(frame[i], base[i])).collect();
    put(&mut out[4 * blocked..4 * full], &rest);
    // A length that is not a multiple of 3 (an accessor that is not VEC3): bytes, no bounds.
    for i in full..n {
        out[4 * i..4 * i + 4].copy_from_slice(&delta(frame[i], base[i]).to_le_bytes());
    }
    if n == 0 {
        (lo, hi) = ([0.0; 3], [0.0; 3]);
    }
    (lo, hi)
}

/// What a view [`fill`] defers holds.
enum Data {
    /// `bases[i]` (the primitive's POSITION), with bounds.
    Base(usize),
    /// The morph-target deltas of frame `frame` of source `stream` against `bases[base]`, with
    /// bounds: written as the source's windows come ([`flush`]).
    Deltas { stream: usize, frame: usize, base: usize },
    /// Weights, no bounds.
    Floats(Vec<f32>),
    Bytes(Vec<u8>),
}

/// A view whose JSON [`fill`] has written and whose bytes it writes at `offset` in buffer 0 on
/// [`flush`]; `accessor` gets the bounds.
struct Deferred {
    offset: usize,
    len: usize,
    accessor: Option<usize>,
    data: Data,
}

impl Deferred {
    fn write(&self, out: &mut [u8], bases: &[Vec<f32>]) -> Option<Bounds> {
        match &self.data {
            Data::Base(i) => {
                put_floats(out, &bases[*i]);
                Some(bounds(&bases[*i]))
            }
            Data::Deltas { .. } => unreachable!("deltas are written window by window"),
            Data::Floats(v) => {
                put_floats(out, v);
                None
            }
            Data::Bytes(b) => {
                out.copy_from_slice(b);
                None
            }
        }
    }
}

/// Writes the deferred views into buffer 0, which becomes `end` bytes long: fresh zeroed memory
/// (the allocator's zero pages, no memset, first touched by the writers in parallel) with the
/// old bytes at its start, each view written in place, a frame per task. With `tail`, buffer 0
/// stays as it is and the bytes past it go to that file instead (at their offset less buffer
/// 0's length, zeros between), so that the frames' deltas are never all in memory. The results
/// are put into the accessors in view order, so the file is the same for any thread count.
fn flush(doc: &mut Document, pending: &mut Vec<Deferred>, bases: &[Vec<f32>], end: usize, sources: &[Source], tail: Option<&std::fs::File>) -> Result<(), GltfError> {
    use rayon::prelude::*;
    if pending.is_empty() {
        return Ok(());
    }
    let name = doc.name.clone();
    let Some(buf) = doc.buffers.first_mut() else { return Ok(()) };
    let mut found: Vec<Option<Bounds>> = vec![None; pending.len()];
    match tail {
        None => {
            if end > buf.len() {
                let mut grown = vec![0u8; end];
                grown[..buf.len()].copy_from_slice(buf);
                *buf = grown;
            }
            let slices = split_views(&mut buf[..], 0, pending.iter().map(|d| (d.offset, d.len)));
            // The views from memory, in parallel; the deltas apart, per source.
            let mut direct = Vec::new();
            let mut by_stream: BTreeMap<usize, Vec<DeltaJob<&mut [u8]>>> = BTreeMap::new();
            for (i, (out, d)) in slices.into_iter().zip(pending.iter()).enumerate() {
                match d.data {
                    Data::Deltas { stream, frame, base } => by_stream.entry(stream).or_default().push((frame, i, base, out)),
                    _ => direct.push((i, out)),
                }
            }
            let written: Vec<(usize, Option<Bounds>)> = direct.into_par_iter().map(|(i, out)| (i, pending[i].write(out, bases))).collect();
            for (i, b) in written {
                found[i] = b;
            }
            for (stream, items) in by_stream {
                // Each frame's deltas straight into its place in buffer 0, the window's in parallel.
                let put = |batch: &mut [DeltaJob<&mut [u8]>], w: &Window| {
                    Ok(put_batch(batch.par_iter_mut().map(|(k, i, base, out)| (*k, *i, *base, &mut **out)), w, bases))
                };
                write_deltas(&sources[stream], items, &mut found, &name, put)?;
            }
        }
        Some(file) => {
            let held = buf.len();
            let io = |e: std::io::Error| GltfError::new(&name, "", format!("cannot write the decoded views: {e}"));
            file.set_len((end.max(held) - held) as u64).map_err(io)?;
            let mut direct = Vec::new();
            // Each job's place in the file: (offset, length).
            let mut by_stream: BTreeMap<usize, Vec<DeltaJob<(usize, usize)>>> = BTreeMap::new();
            for (i, d) in pending.iter().enumerate() {
                match d.data {
                    Data::Deltas { stream, frame, base } => by_stream.entry(stream).or_default().push((frame, i, base, (d.offset - held, d.len))),
                    _ => direct.push(i),
                }
            }
            let written: Vec<Result<(usize, Option<Bounds>), std::io::Error>> = direct
                .into_par_iter()
                .map(|i| {
                    let mut out = vec![0u8; pending[i].len];
                    let b = pending[i].write(&mut out, bases);
                    write_at(file, &out, (pending[i].offset - held) as u64).map(|_| (i, b))
                })
                .collect();
            for w in written {
                let (i, b) = w.map_err(io)?;
                found[i] = b;
            }
            // A window's frames are made in parallel into one buffer, kept from window to window
            // (fresh memory per frame cost a page fault per 4 KiB), and written with one call:
            // parallel writes to one file wait on its lock in the kernel.
            let mut scratch: Vec<u8> = Vec::new();
            for (stream, jobs) in by_stream {
                let put = |batch: &mut [DeltaJob<(usize, usize)>], w: &Window| {
                    let (Some(first), Some(last)) = (batch.first(), batch.last()) else { return Ok(Vec::new()) };
                    let (start, end) = (first.3 .0, last.3 .0 + last.3 .1);
                    // The views of a stream's frames follow each other, fewer than 8 bytes of zeros
                    // between (alignment): the one write covers nothing else.
                    if batch.windows(2).any(|w| w[1].3 .0.checked_sub(w[0].3 .0 + w[0].3 .1).map_or(true, |gap| gap >= 8)) {
                        return Err("internal: a stream's morph targets do not follow each other".to_string());
                    }
                    scratch.clear();
                    scratch.resize(end - start, 0);
                    let slices = split_views(&mut scratch[..], start, batch.iter().map(|x| x.3));
                    let bounds = put_batch(batch.par_iter().zip(slices).map(|(&(k, i, base, _), out)| (k, i, base, out)), w, bases);
                    write_at(file, &scratch, start as u64).map_err(|e| format!("cannot write the decoded views: {e}"))?;
                    Ok(bounds)
                };
                write_deltas(&sources[stream], jobs, &mut found, &name, put)?;
            }
        }
    }
    for (d, b) in pending.iter().zip(found) {
        if let (Some(acc), Some((lo, hi))) = (d.accessor, b) {
            let a = accessor_mut(doc, acc);
            a.insert("min".into(), json!(lo));
            a.insert("max".into(), json!(hi));
        }
    }
    pending.clear();
    Ok(())
}

/// A window's delta jobs (frame, view index, base, the view's bytes), each frame's deltas
/// against its base written in parallel: (frame, view index, bounds; none for a frame the
/// window lacks), as [`write_deltas`]' `put` returns them.
fn put_batch<'a>(
    jobs: impl rayon::iter::IndexedParallelIterator<Item = (usize, usize, usize, &'a mut [u8])>,
    w: &Window,
    bases: &[Vec<f32>],
) -> Vec<(usize, usize, Option<Bounds>)> {
    use rayon::prelude::*;
    jobs.map(|(k, i, base, out)| (k, i, w.frame(k).map(|f| put_deltas(out, f, &bases[base])))).collect()
}

/// The disjoint parts of `buf` (which starts at offset `start`) that `views` name, as (offset,
/// length) in increasing order: each view's bytes, to be written in parallel.
fn split_views(buf: &mut [u8], start: usize, views: impl Iterator<Item = (usize, usize)>) -> Vec<&mut [u8]> {
    let mut slices = Vec::new();
    let mut rest = buf;
    let mut at = start;
    for (offset, len) in views {
        let (_, tail) = std::mem::take(&mut rest).split_at_mut(offset - at);
        let (mine, tail) = tail.split_at_mut(len);
        slices.push(mine);
        rest = tail;
        at = offset + len;
    }
    slices
}

/// Writes `bytes` at offset `at` of `file`, leaving its cursor alone where the platform can
/// (threads write their views at once).
fn write_at(file: &std::fs::File, bytes: &[u8], at: u64) -> std::io::Result<()> {
    #[cfg(unix)]
    {
        std::os::unix::fs::FileExt::write_all_at(file, bytes, at)
    }
    #[cfg(windows)]
    {
        let mut done = 0;
        while done < bytes.len() {
            match std::os::windows::fs::FileExt::seek_write(file, &bytes[done..], at + done as u64) {
                Ok(0) => return Err(std::io::ErrorKind::WriteZero.into()),
                Ok(n) => done += n,
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                Err(e) => return Err(e),
            }
        }
        Ok(())
    }
    #[cfg(not(any(unix, windows)))]
    {
        // No positional writes: `pipeline::decode_to_file` keeps the views in memory there.
        let _ = (file, bytes, at);
        Err(std::io::ErrorKind::Unsupported.into())
    }
}

/// One morph target's view for [`write_deltas`]: (frame, index in the pending views, base,
/// where its bytes go).
type DeltaJob<T> = (usize, usize, usize, T);

/// A window of a source's frames, from frame `first` on, `n` floats each.
struct Window<'w> {
    first: usize,
    frames: &'w [f32],
    n: usize,
}

impl<'w> Window<'w> {
    /// Frame `k`, or none where the window does not hold it.
    fn frame(&self, k: usize) -> Option<&'w [f32]> {
        k.checked_sub(self.first).and_then(|j| self.frames.get(j * self.n..(j + 1) * self.n))
    }
}

/// One source's frames a window at a time, in order (a decoder that makes its frames as they
/// are asked for never holds them all): `put` writes a window's batch of jobs and returns each
/// job's (frame, view index, bounds; none for a frame the window lacks); the bounds go to
/// `found` at the view's index.
fn write_deltas<T: Send>(
    source: &Source,
    mut items: Vec<DeltaJob<T>>,
    found: &mut [Option<Bounds>],
    name: &str,
    mut put: impl FnMut(&mut [DeltaJob<T>], &Window) -> Result<Vec<(usize, usize, Option<Bounds>)>, String>,
) -> Result<(), GltfError> {
    items.sort_by_key(|x| x.0);
    let n = 3 * source.frames.vertex_count();
    let mut next = 0;
    // A frame its window does not hold (a source whose windows skip frames): none written.
    let mut missing = None;
    let mut failed = None;
    let mut visit = |range: std::ops::Range<usize>, window: &[f32]| {
        if failed.is_some() {
            return;
        }
        let take = items[next..].iter().take_while(|x| x.0 < range.end).count();
        let batch = &mut items[next..next + take];
        next += take;
        match put(batch, &Window { first: range.start, frames: window, n }) {
            Ok(b) => {
                for (k, i, b) in b {
                    missing = missing.or(b.is_none().then_some(k));
                    found[i] = b;
                }
            }
            Err(e) => failed = Some(e),
        }
    };
    source.frames.for_each_window(&mut visit).map_err(|e| GltfError::new(name, &source.path, e))?;
    if let Some(e) = failed {
        return Err(GltfError::new(name, &source.path, e));
    }
    if let Some(k) = missing.or(items.get(next).map(|x| x.0)) {
        return Err(GltfError::new(name, &source.path, format!("the stream's frames lack frame {k}")));
    }
    Ok(())
}

/// A stream's decoded frames as [`fill_windows`] takes them: handed over a window of frames at
/// a time, in order, so that a decoder need not make every frame before the document holds
/// their deltas (`pipeline::decode_document` makes them from the stream's parts as they are
/// asked for).
pub trait FrameWindows: Sync {
    fn vertex_count(&self) -> usize;
    fn frame_count(&self) -> usize;
    fn triangles(&self) -> &[[u32; 3]];
    /// Frame 0, as the windows give it.
    fn first_frame(&self) -> Result<Vec<f32>, String>;
    /// Hands `visit` every frame in order, a window (`range`, V × 3 floats per frame) at a time.
    fn for_each_window(&self, visit: &mut dyn FnMut(std::ops::Range<usize>, &[f32])) -> Result<(), String>;
}

/// All frames in memory: one window, no copy.
impl FrameWindows for Animation {
    fn vertex_count(&self) -> usize {
        self.vertex_count
    }
    fn frame_count(&self) -> usize {
        self.frame_count
    }
    fn triangles(&self) -> &[[u32; 3]] {
        &self.triangles
    }
    fn first_frame(&self) -> Result<Vec<f32>, String> {
        Ok(if self.frame_count == 0 { Vec::new() } else { self.frame(0).to_vec() })
    }
    fn for_each_window(&self, visit: &mut dyn FnMut(std::ops::Range<usize>, &[f32])) -> Result<(), String> {
        visit(0..self.frame_count, &self.positions);
        Ok(())
    }
}

/// One source of [`fill_windows`], with the primitive's path for its errors.
struct Source<'a> {
    frames: &'a dyn FrameWindows,
    path: String,
}

/// Points a FLOAT accessor at a new bufferView of `len` bytes written later (see [`flush`]),
/// with `min`/`max` (placeholders until then: the keys take their place in the object now, as
/// they did when the bytes were written at once). Returns the view's offset in buffer 0.
fn fill_deferred(doc: &mut Document, end: &mut usize, accessor: usize, len: usize, target: Option<u32>, with_min_max: bool, path: &str) -> Result<usize, GltfError> {
    let n = doc.list("accessors").len();
    let a = doc.list("accessors").get(accessor).ok_or_else(|| doc.err(path, format!("accessor {accessor} out of range ({n} accessors)")))?;
    if a.get("componentType").and_then(Value::as_u64) != Some(FLOAT) {
        return Err(doc.err(format!("accessors[{accessor}]"), format!("{path}: the decoder fills FLOAT accessors only")));
    }
    let (view, offset) = doc.add_buffer_view_deferred(end, len, target);
    if with_min_max {
        let a = accessor_mut(doc, accessor);
        a.insert("min".into(), Value::Null);
        a.insert("max".into(), Value::Null);
    }
    let a = accessor_mut(doc, accessor);
    a.insert("bufferView".into(), json!(view));
    a.remove("byteOffset");
    Ok(offset)
}

/// Fills the accessors of each stream with its decoded frames (and triangles), removes
/// the extension and the stream bytes: the result is standard glTF.
pub fn fill(doc: &mut Document, decoded: &[(StreamRef, Animation)]) -> Result<(), GltfError> {
    let windows: Vec<(&StreamRef, &dyn FrameWindows)> = decoded.iter().map(|(s, a)| (s, a as &dyn FrameWindows)).collect();
    fill_windows(doc, &windows)
}

/// The frames' data that [`super::write_per_frame_without_data`] left out (each item's
/// base POSITION and morph-target deltas, as [`super::write_per_frame`] writes them), written
/// into `doc`, the document made from it (`convert`) and maybe attached since (`encode
/// --fallback`): the accessors are found again through `slots` ([`locate`]'s of that document) and `bases` (what
/// `write_per_frame_without_data` returned). The views go to the end of buffer 0, primitive by
/// primitive, the base first, then each item's targets in frame order; with `tail`, their
/// bytes go to that file instead, as [`Document::save_with_tail`] takes them (the document
/// is the same). Returns how many bytes went there.
pub fn write_frames_data(
    doc: &mut Document,
    items: &[(AnimationRef, Animation)],
    slots: &[FrameSlots],
    bases: &write::Bases,
    tail: Option<&std::fs::File>,
) -> Result<u64, GltfError> {
    if slots.len() != items.len() {
        return Err(doc.err("", format!("internal: {} slots for {} items", slots.len(), items.len())));
    }
    let mut by_primitive: BTreeMap<(usize, usize), Vec<usize>> = BTreeMap::new();
    for (i, s) in slots.iter().enumerate() {
        by_primitive.entry((s.mesh, s.primitive)).or_default().push(i);
    }
    let held = doc.buffers.first().map_or(0, Vec::len);
    let mut end = held;
    let mut put = |doc: &mut Document, accessor: usize, values: &[f32], path: &str| -> Result<(), GltfError> {
        if accessor >= doc.list("accessors").len() {
            return Err(doc.err(path, format!("accessor {accessor} out of range")));
        }
        let bytes = write::bytes_of(values);
        let view = match tail {
            None => doc.add_buffer_view(&bytes, Some(ARRAY_BUFFER)),
            Some(file) => {
                let (view, offset) = doc.add_buffer_view_deferred(&mut end, bytes.len(), Some(ARRAY_BUFFER));
                let shown = doc.name.clone();
                write_at(file, &bytes, (offset - held) as u64).map_err(|e| GltfError::new(&shown, path, format!("cannot write the frames' data: {e}")))?;
                view
            }
        };
        // Added last, so that stripping it again ([`attach`]) gives back the accessor as
        // `write_per_frame_without_data` wrote it (a removal moves the last key).
        let a = accessor_mut(doc, accessor);
        a.remove("byteOffset");
        a.insert("bufferView".into(), json!(view));
        Ok(())
    };
    if tail.is_none() {
        // Room for every view (padding included), so that buffer 0 is not reallocated on the way.
        let need: usize = by_primitive
            .iter()
            .map(|(key, list)| (bases.get(key).map_or(0, Vec::len) * 4 + 3) * (1 + list.iter().map(|&i| slots[i].frame_count).sum::<usize>()))
            .sum();
        if let Some(b) = doc.buffers.first_mut() {
            b.reserve_exact(need);
        }
    }
    for ((m, p), list) in by_primitive {
        let path = format!("meshes[{m}].primitives[{p}]");
        let base = bases.get(&(m, p)).ok_or_else(|| doc.err(&path, "internal: no base POSITION for the frames' data"))?;
        let prim = doc.json.pointer(&format!("/meshes/{m}/primitives/{p}")).ok_or_else(|| doc.err(&path, "no such primitive"))?;
        let (position, targets) = position_and_targets(doc, prim, &path)?;
        put(doc, position, base, &format!("{path}.attributes.POSITION"))?;
        for i in list {
            let (s, a) = (&slots[i], &items[i].1);
            if a.vertex_count * 3 != base.len() || a.frame_count != s.frame_count {
                return Err(doc.err(&path, format!("internal: item {i} does not fit its slots")));
            }
            for k in 0..s.frame_count {
                let Some(t) = s.target_of(k) else { continue };
                let acc = *targets.get(t).ok_or_else(|| doc.err(&path, format!("target {t} out of range")))?;
                put(doc, acc, &write::deltas(base, a.frame(k)).0, &format!("{path}.targets[{t}].POSITION"))?;
            }
        }
    }
    Ok(if tail.is_some() { (end - held) as u64 } else { 0 })
}

/// [`fill`] with each stream's frames from a [`FrameWindows`] (the same document).
pub fn fill_windows(doc: &mut Document, decoded: &[(&StreamRef, &dyn FrameWindows)]) -> Result<(), GltfError> {
    fill_windows_to(doc, decoded, None).map(|_| ())
}

/// [`fill_windows`]; with `tail`, the new views' bytes past what buffer 0 then holds (the
/// frames' deltas among them) go to that file, as [`Document::save_with_tail`] takes
/// them, instead of into memory. Returns how many bytes went there.
pub fn fill_windows_to(doc: &mut Document, decoded: &[(&StreamRef, &dyn FrameWindows)], tail: Option<&std::fs::File>) -> Result<u64, GltfError> {
    type Entry<'b> = (usize, &'b StreamRef, &'b dyn FrameWindows);
    let mut by_primitive: BTreeMap<(usize, usize), Vec<Entry>> = BTreeMap::new();
    for (i, &(s, a)) in decoded.iter().enumerate() {
        by_primitive.entry((s.slots.mesh, s.slots.primitive)).or_default().push((i, s, a));
    }
    let sources: Vec<Source> =
        decoded.iter().map(|&(s, a)| Source { frames: a, path: format!("meshes[{}].primitives[{}]", s.slots.mesh, s.slots.primitive) }).collect();
    // The new views go to the end of buffer 0, their JSON first and their bytes at once on
    // `flush` (one allocation of the final size, each view written in place, in parallel):
    // `end` is buffer 0's length with the views deferred so far.
    let mut end = doc.buffers.first().map_or(0, Vec::len);
    let mut pending: Vec<Deferred> = Vec::new();
    // The first of the views in `pending` (every view made from here on is deferred).
    let mut first_pending = doc.list("bufferViews").len();
    let mut bases: Vec<Vec<f32>> = Vec::new();
    for ((m, p), list) in by_primitive {
        let path = format!("meshes[{m}].primitives[{p}]");
        let prim = doc.json["meshes"][m]["primitives"][p].clone();
        let (position, targets) = position_and_targets(doc, &prim, &path)?;
        let count = doc.list("accessors").get(position).and_then(|a| a.get("count")).and_then(Value::as_u64).unwrap_or(0) as usize;
        for (_, s, a) in &list {
            if a.vertex_count() != count || a.frame_count() != s.slots.frame_count {
                return Err(doc.err(
                    &path,
                    format!(
                        "stream decodes to {} vertices × {} frames, the accessors hold {count} vertices × {} frames",
                        a.vertex_count(),
                        a.frame_count(),
                        s.slots.frame_count
                    ),
                ));
            }
        }
        if list.iter().filter(|d| d.1.slots.fills_position).count() > 1 {
            return Err(doc.err(&path, "more than one stream has fillsPosition"));
        }
        let base = list.iter().find(|d| d.1.slots.fills_position);
        let base_positions = match base {
            Some(d) => {
                let b = d.2.first_frame().map_err(|e| doc.err(&path, e))?;
                let offset = fill_deferred(doc, &mut end, position, 4 * b.len(), Some(ARRAY_BUFFER), true, &format!("{path}.attributes.POSITION"))?;
                pending.push(Deferred { offset, len: 4 * b.len(), accessor: Some(position), data: Data::Base(bases.len()) });
                b
            }
            None => {
                // The accessor may be one filled above (shared by two primitives): its bytes first.
                flush(doc, &mut pending, &bases, end, &sources, None)?;
                first_pending = doc.list("bufferViews").len();
                read_accessor_f32(doc, position)?.values
            }
        };
        let base_index = bases.len();
        bases.push(base_positions);
        let n_base = bases[base_index].len();
        for &(stream, s, a) in &list {
            let sl = &s.slots;
            let mut weights = vec![0f32; sl.frame_count * targets.len()];
            let mut jobs = Vec::with_capacity(sl.frame_count);
            for k in 0..sl.frame_count {
                let Some(t) = sl.target_of(k) else { continue };
                let acc = *targets.get(t).ok_or_else(|| doc.err(&path, format!("firstTarget: target {t} out of range ({} targets)", targets.len())))?;
                jobs.push((k, t, acc));
            }
            // Each frame's deltas and bounds are computed as its bytes are written (`flush`).
            let frame_len = 3 * a.vertex_count();
            for &(k, t, acc) in &jobs {
                let len = 4 * frame_len.min(n_base);
                let offset = fill_deferred(doc, &mut end, acc, len, Some(ARRAY_BUFFER), true, &format!("{path}.targets[{t}]"))?;
                pending.push(Deferred { offset, len, accessor: Some(acc), data: Data::Deltas { stream, frame: k, base: base_index } });
                weights[k * targets.len() + t] = 1.0;
            }
            let output = doc.json["animations"][sl.animation]["samplers"][sl.sampler]["output"].as_u64().unwrap_or(u64::MAX) as usize;
            if output >= doc.list("accessors").len() {
                return Err(doc.err(&path, "weights sampler output out of range"));
            }
            let expected = doc.list("accessors")[output].get("count").and_then(Value::as_u64).unwrap_or(0) as usize;
            if expected != weights.len() {
                return Err(doc.err(format!("accessors[{output}]"), format!("weights accessor holds {expected} values, the stream needs {}", weights.len())));
            }
            let len = 4 * weights.len();
            let offset = fill_deferred(doc, &mut end, output, len, None, false, &format!("animations[{}].samplers[{}].output", sl.animation, sl.sampler))?;
            pending.push(Deferred { offset, len, accessor: None, data: Data::Floats(weights) });
        }
        // Where the indices are: in the extension (see `attach`), or still on the primitive.
        let ext_indices = match prim.pointer(&format!("/extensions/{EXTENSION}/indices")) {
            None => None,
            Some(v) => Some(
                v.as_u64()
                    .map(|x| x as usize)
                    .filter(|&i| i < doc.list("accessors").len())
                    .ok_or_else(|| doc.err(format!("{path}.extensions.{EXTENSION}.indices"), format!("not an accessor index: {v}")))?,
            ),
        };
        if let Some(ind) = ext_indices.or_else(|| index(&prim, "/indices")) {
            let a = list[0].2;
            let acc = doc
                .list("accessors")
                .get(ind)
                .cloned()
                .ok_or_else(|| doc.err(format!("{path}.indices"), format!("accessor {ind} out of range")))?;
            let n = acc.get("count").and_then(Value::as_u64).unwrap_or(0) as usize;
            if n != 3 * a.triangles().len() {
                return Err(doc.err(format!("accessors[{ind}]"), format!("indices count {n}, the stream decodes {} triangles", a.triangles().len())));
            }
            let flat = a.triangles().iter().flatten();
            let bytes: Vec<u8> = match acc.get("componentType").and_then(Value::as_u64) {
                Some(5121) if count <= 256 => flat.map(|&i| i as u8).collect(),
                Some(5123) if count <= 65536 => flat.flat_map(|&i| (i as u16).to_le_bytes()).collect(),
                Some(5125) => flat.flat_map(|&i| i.to_le_bytes()).collect(),
                other => return Err(doc.err(format!("accessors[{ind}]"), format!("componentType {other:?} cannot hold {count} vertex indices"))),
            };
            let (view, offset) = doc.add_buffer_view_deferred(&mut end, bytes.len(), Some(ELEMENT_ARRAY_BUFFER));
            pending.push(Deferred { offset, len: bytes.len(), accessor: None, data: Data::Bytes(bytes) });
            let am = accessor_mut(doc, ind);
            am.insert("bufferView".into(), json!(view));
            am.remove("byteOffset");
        }
        let prim = doc.json["meshes"][m]["primitives"][p].as_object_mut().expect("primitive is an object");
        if let Some(ind) = ext_indices {
            prim.insert("indices".into(), json!(ind));
        }
        if let Some(ext) = prim.get_mut("extensions").and_then(Value::as_object_mut) {
            ext.remove(EXTENSION);
            if ext.is_empty() {
                prim.remove("extensions");
            }
        }
    }
    for key in ["extensionsUsed", "extensionsRequired"] {
        let obj = doc.json.as_object_mut().expect("document is an object");
        if let Some(list) = obj.get_mut(key).and_then(Value::as_array_mut) {
            list.retain(|v| v.as_str() != Some(EXTENSION));
            if list.is_empty() {
                obj.remove(key);
            }
        }
    }
    // Compacted before the last views are written, so that each is written once, where it
    // ends up (their offsets and accessors renumbered as compaction moves them).
    let moved = doc.compact_deferred(first_pending, end)?;
    pending.retain_mut(|d| {
        let Ok(j) = moved.deferred.binary_search_by_key(&(d.offset, d.len), |x| (x.0, x.1)) else { return false };
        d.offset = moved.deferred[j].2;
        d.accessor = d.accessor.and_then(|a| moved.accessors.get(&a).copied());
        true
    });
    flush(doc, &mut pending, &bases, moved.end, &sources, tail)?;
    let held = doc.buffers.first().map_or(0, Vec::len);
    Ok(if tail.is_some() { moved.end.saturating_sub(held) as u64 } else { 0 })
}
