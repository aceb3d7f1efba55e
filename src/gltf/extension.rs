//! The `CODDYAC_mesh_animation_compression` extension: where the streams sit in a
//! document and which accessors they fill (see `extension-spec/`).
//!
//! Encoding starts from a document in the standard per-frame layout (the writer's
//! output): base POSITION, one morph target per frame, one-hot weights. Each clip of
//! each animated primitive gets a stream in a bufferView; the accessors it replaces lose
//! their bufferView. Decoding fills those accessors again and removes the extension.

use super::{arr, read_accessor_f32, AnimationRef, Document, GltfError};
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

fn accessor_mut<'a>(doc: &'a mut Document, i: usize) -> &'a mut Map<String, Value> {
    doc.list_mut("accessors")[i].as_object_mut().expect("accessor is an object")
}

/// Target deltas such that `base + delta` in f32 gives the decoded frame bit for bit wherever
/// some f32 delta does (plain `x - b` can round off by an ulp, so the saved file would not hold
/// the frames the encoder measured); elsewhere the nearest delta.
fn deltas(frame: &[f32], base: &[f32]) -> Vec<f32> {
    frame.iter().zip(base).map(|(&x, &b)| super::write::exact_delta(b, x).unwrap_or(x - b)).collect()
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
                *x = b + super::write::exact_delta(b, *x).unwrap_or(*x - b);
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
/// ([`super::write_per_frame_with`]): both give the same file.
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
        let position = index(&prim, "/attributes/POSITION").ok_or_else(|| doc.err(&path, "attributes.POSITION missing"))?;
        let targets: Vec<usize> =
            arr(&prim, "targets").iter().map(|t| index(t, "/POSITION")).collect::<Option<_>>().ok_or_else(|| doc.err(&path, "a target has no POSITION"))?;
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

fn fill_floats(doc: &mut Document, accessor: usize, values: &[f32], target: Option<u32>, with_min_max: bool, path: &str) -> Result<(), GltfError> {
    // Sized up front: a flat_map collect would grow the vector many times.
    let mut bytes = Vec::with_capacity(values.len() * 4);
    for x in values {
        bytes.extend_from_slice(&x.to_le_bytes());
    }
    fill_bytes(doc, accessor, &bytes, target, with_min_max.then(|| bounds(values)), path)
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

/// A morph target's deltas as little-endian bytes, with their bounds.
fn delta_bytes(frame: &[f32], base: &[f32]) -> (Vec<u8>, [f32; 3], [f32; 3]) {
    let d = deltas(frame, base);
    let (lo, hi) = bounds(&d);
    let mut bytes = Vec::with_capacity(d.len() * 4);
    for x in &d {
        bytes.extend_from_slice(&x.to_le_bytes());
    }
    (bytes, lo, hi)
}

/// Points a FLOAT accessor at new bytes (a new bufferView), with `min`/`max` when given.
fn fill_bytes(doc: &mut Document, accessor: usize, bytes: &[u8], target: Option<u32>, min_max: Option<([f32; 3], [f32; 3])>, path: &str) -> Result<(), GltfError> {
    let n = doc.list("accessors").len();
    let a = doc.list("accessors").get(accessor).ok_or_else(|| doc.err(path, format!("accessor {accessor} out of range ({n} accessors)")))?;
    if a.get("componentType").and_then(Value::as_u64) != Some(FLOAT) {
        return Err(doc.err(format!("accessors[{accessor}]"), format!("{path}: the decoder fills FLOAT accessors only")));
    }
    let view = doc.add_buffer_view(bytes, target);
    if let Some((lo, hi)) = min_max {
        let a = accessor_mut(doc, accessor);
        a.insert("min".into(), json!(lo));
        a.insert("max".into(), json!(hi));
    }
    let a = accessor_mut(doc, accessor);
    a.insert("bufferView".into(), json!(view));
    a.remove("byteOffset");
    Ok(())
}

/// Fills the accessors of each stream with its decoded frames (and triangles), removes
/// the extension and the stream bytes: the result is standard glTF.
pub fn fill(doc: &mut Document, decoded: &[(StreamRef, Animation)]) -> Result<(), GltfError> {
    let mut by_primitive: BTreeMap<(usize, usize), Vec<&(StreamRef, Animation)>> = BTreeMap::new();
    for d in decoded {
        by_primitive.entry((d.0.slots.mesh, d.0.slots.primitive)).or_default().push(d);
    }
    // The frames go to the end of buffer 0: room for all of them at once, so that the buffer
    // is not reallocated (and briefly held twice) as it doubles.
    // Per stream: base positions and one delta per frame, indices, a weight per frame and
    // target, and alignment padding per view.
    let frame_bytes: usize = decoded
        .iter()
        .map(|(_, a)| 4 * (a.positions.len() + 3 * a.vertex_count + 3 * a.triangles.len() + a.frame_count * a.frame_count) + 16 * (a.frame_count + 4))
        .sum();
    if let Some(b) = doc.buffers.first_mut() {
        b.reserve(frame_bytes);
    }
    for ((m, p), list) in by_primitive {
        let path = format!("meshes[{m}].primitives[{p}]");
        let prim = doc.json["meshes"][m]["primitives"][p].clone();
        let position = index(&prim, "/attributes/POSITION").ok_or_else(|| doc.err(&path, "attributes.POSITION missing"))?;
        let targets: Vec<usize> =
            arr(&prim, "targets").iter().map(|t| index(t, "/POSITION")).collect::<Option<_>>().ok_or_else(|| doc.err(&path, "a target has no POSITION"))?;
        let count = doc.list("accessors").get(position).and_then(|a| a.get("count")).and_then(Value::as_u64).unwrap_or(0) as usize;
        for (s, a) in &list {
            if a.vertex_count != count || a.frame_count != s.slots.frame_count {
                return Err(doc.err(
                    &path,
                    format!(
                        "stream decodes to {} vertices × {} frames, the accessors hold {count} vertices × {} frames",
                        a.vertex_count, a.frame_count, s.slots.frame_count
                    ),
                ));
            }
        }
        if list.iter().filter(|d| d.0.slots.fills_position).count() > 1 {
            return Err(doc.err(&path, "more than one stream has fillsPosition"));
        }
        let base = list.iter().find(|d| d.0.slots.fills_position);
        let base_positions = match base {
            Some(d) => {
                let b = d.1.frame(0).to_vec();
                fill_floats(doc, position, &b, Some(ARRAY_BUFFER), true, &format!("{path}.attributes.POSITION"))?;
                b
            }
            None => read_accessor_f32(doc, position)?.values,
        };
        for (s, a) in &list {
            let sl = &s.slots;
            let mut weights = vec![0f32; sl.frame_count * targets.len()];
            let mut jobs = Vec::with_capacity(sl.frame_count);
            for k in 0..sl.frame_count {
                let Some(t) = sl.target_of(k) else { continue };
                let acc = *targets.get(t).ok_or_else(|| doc.err(&path, format!("firstTarget: target {t} out of range ({} targets)", targets.len())))?;
                jobs.push((k, t, acc));
            }
            // Deltas, their bytes and bounds in parallel, a few frames per thread at a time
            // (bounded extra memory); appended in frame order, so the file is the same for any
            // thread count.
            let chunk = 4 * rayon::current_num_threads().max(1);
            for group in jobs.chunks(chunk) {
                use rayon::prelude::*;
                let done: Vec<(Vec<u8>, [f32; 3], [f32; 3])> = group.par_iter().map(|&(k, _, _)| delta_bytes(a.frame(k), &base_positions)).collect();
                for (&(k, t, acc), (bytes, lo, hi)) in group.iter().zip(done) {
                    fill_bytes(doc, acc, &bytes, Some(ARRAY_BUFFER), Some((lo, hi)), &format!("{path}.targets[{t}]"))?;
                    weights[k * targets.len() + t] = 1.0;
                }
            }
            let output = doc.json["animations"][sl.animation]["samplers"][sl.sampler]["output"].as_u64().unwrap_or(u64::MAX) as usize;
            if output >= doc.list("accessors").len() {
                return Err(doc.err(&path, "weights sampler output out of range"));
            }
            let expected = doc.list("accessors")[output].get("count").and_then(Value::as_u64).unwrap_or(0) as usize;
            if expected != weights.len() {
                return Err(doc.err(format!("accessors[{output}]"), format!("weights accessor holds {expected} values, the stream needs {}", weights.len())));
            }
            fill_floats(doc, output, &weights, None, false, &format!("animations[{}].samplers[{}].output", sl.animation, sl.sampler))?;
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
            let a = &list[0].1;
            let acc = doc
                .list("accessors")
                .get(ind)
                .cloned()
                .ok_or_else(|| doc.err(format!("{path}.indices"), format!("accessor {ind} out of range")))?;
            let n = acc.get("count").and_then(Value::as_u64).unwrap_or(0) as usize;
            if n != 3 * a.triangles.len() {
                return Err(doc.err(format!("accessors[{ind}]"), format!("indices count {n}, the stream decodes {} triangles", a.triangles.len())));
            }
            let flat = a.triangles.iter().flatten();
            let bytes: Vec<u8> = match acc.get("componentType").and_then(Value::as_u64) {
                Some(5121) if count <= 256 => flat.map(|&i| i as u8).collect(),
                Some(5123) if count <= 65536 => flat.flat_map(|&i| (i as u16).to_le_bytes()).collect(),
                Some(5125) => flat.flat_map(|&i| i.to_le_bytes()).collect(),
                other => return Err(doc.err(format!("accessors[{ind}]"), format!("componentType {other:?} cannot hold {count} vertex indices"))),
            };
            let view = doc.add_buffer_view(&bytes, Some(ELEMENT_ARRAY_BUFFER));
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
    doc.compact()
}
