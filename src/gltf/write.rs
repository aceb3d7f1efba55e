//! Writing animations back in the standard per-frame layout.
//!
//! For each mesh with animated primitives in the items: base POSITION = frame 0 of the
//! first clip, one morph target per further frame of every clip (float32 deltas with
//! min/max), `mesh.weights` all zero, and per clip one LINEAR weights sampler with one key
//! per frame and one-hot weights, on every node instancing the mesh. Deltas are chosen
//! so that `base + delta` in f32 reproduces each frame bit for bit (see [`exact_delta`]).
//! That is not always possible from frame 0 (from a base of 1000, no f32 delta lands on
//! 0.0123457 exactly); for such coordinates the base takes the primitive's rest pose,
//! else the vertex's value of least magnitude over the frames, else -0.0 (see
//! [`choose_base`]), and frame 0 then gets a target of its own. So every frame of every
//! input (per-frame, morph, skinned, sequences, decoder output) is stored exactly.
//!
//! Everything else stays: other meshes, nodes, materials, cameras, extras, extensions,
//! the vertex order and other attributes (NORMAL, TEXCOORD…). Baked skinned primitives
//! lose JOINTS_n/WEIGHTS_n and their nodes lose `skin` (the skeleton nodes and their
//! animation stay); their normals are kept but no longer follow the motion, as are the
//! normals of morph inputs (old NORMAL/TANGENT target deltas are replaced).
//! `mesh.extras.targetNames`, which names the replaced targets, is removed.
//! Weights channels of other clips on the rewritten meshes are removed (their target
//! count no longer fits); animations left without channels are removed.
//! Flipbooks: the first frame node keeps its mesh (made visible), the other frame nodes
//! lose theirs, their visibility channels in the clip are removed, and meshes no node
//! uses any more are dropped.

use super::accessor::read_finite;
use super::read::{AnimationRef, Layout};
use super::{arr, get_index, Document, GltfError};
use crate::animation::Animation;
use serde_json::{json, Value};
use std::collections::{BTreeMap, BTreeSet, HashSet};

fn f32_step(x: f32, up: bool) -> f32 {
    // The adjacent f32 (towards +inf when `up`), for finite x.
    if x == 0.0 {
        let tiny = f32::from_bits(1);
        return if up { tiny } else { -tiny };
    }
    let b = x.to_bits();
    let bigger = (x > 0.0) == up;
    f32::from_bits(if bigger { b + 1 } else { b - 1 })
}

/// A delta `d` with `base + d == t` bitwise in f32, if one exists. The set of such `d`
/// is an interval around `t - base`; its nearest f32 `fl(t - base)` lies in it when the
/// interval holds any float, so checking it and a few neighbours (ties) is enough.
///
/// Called once per coordinate and frame of every decode and every per-frame write: the common
/// case (a non-zero difference that adds back exactly) is inlined at the call, the search for
/// the rest is not.
#[inline]
pub(crate) fn exact_delta(base: f32, t: f32) -> Option<f32> {
    let d0 = t - base;
    if d0 != 0.0 && d0.is_finite() && (base + d0).to_bits() == t.to_bits() {
        return Some(d0);
    }
    exact_delta_search(base, t, d0)
}

#[inline(never)]
fn exact_delta_search(base: f32, t: f32, d0: f32) -> Option<f32> {
    if t.to_bits() == base.to_bits() {
        return Some(if base.to_bits() == (-0.0f32).to_bits() { -0.0 } else { 0.0 });
    }
    if !d0.is_finite() {
        return None;
    }
    let ok = |d: f32| (base + d).to_bits() == t.to_bits();
    if ok(d0) {
        return Some(d0);
    }
    // `base + d` rounds monotonically in `d`: when it lands below `t` no smaller delta can reach
    // `t`, and above, no larger one. So only one direction can succeed, and searching it alone
    // returns what searching up then down returns (the other direction's steps all fail). Away
    // from zero (more than 4 ulps) the 4 steps keep the sign, so each is the bits ± k.
    let s = base + d0;
    let b = d0.to_bits();
    if s != t && b & 0x7fff_ffff > 4 {
        let bigger = (d0 > 0.0) == (s < t);
        for k in 1..=4u32 {
            let d = f32::from_bits(if bigger { b + k } else { b - k });
            if ok(d) {
                return Some(d);
            }
        }
        return None;
    }
    for up in [true, false] {
        let mut d = d0;
        for _ in 0..4 {
            d = f32_step(d, up);
            if ok(d) {
                return Some(d);
            }
        }
    }
    None
}

/// The delta a morph target stores for coordinate `t` against `base`: the exact one where it
/// exists, else the plain difference (which reads back off by under an ulp of the base).
#[inline]
pub(crate) fn stored_delta(base: f32, t: f32) -> f32 {
    exact_delta(base, t).unwrap_or(t - base)
}

/// Coordinates per [`exact_delta_block`].
pub(crate) const DELTA_BLOCK: usize = 192;

/// `d[i] = stored_delta(b[i], x[i])` for a block of coordinates, without
/// branches so that the compiler vectorises it: on the decoded frames about one coordinate in six
/// has no plain exact difference, at random, and the branch to the search mispredicted (3× the
/// time). Each lane computes the plain difference `d0` and the four one-direction neighbours of
/// [`exact_delta_search`] and selects as it does (the first that adds back exactly, else `d0`,
/// which is also `x - b` when there is none). Returns false when a lane is one of the cases it
/// does not follow (equal bits, a difference that is not finite or within 4 ulps of zero, a sum
/// equal to `x` in value but not in bits): then `d` is not meaningful and the caller uses
/// [`exact_delta`].
#[inline]
pub(crate) fn exact_delta_block(b: &[f32; DELTA_BLOCK], x: &[f32; DELTA_BLOCK], d: &mut [f32; DELTA_BLOCK]) -> bool {
    let mut rare = false;
    for i in 0..DELTA_BLOCK {
        let (xi, bi) = (x[i], b[i]);
        let xb = xi.to_bits();
        let d0 = xi - bi;
        let s = bi + d0;
        let db = d0.to_bits();
        let mag = db & 0x7fff_ffff;
        let fast = (d0 != 0.0) & (mag < 0x7f80_0000) & (s.to_bits() == xb);
        // The search's direction and its steps as bits ± k (valid away from zero, see there).
        let inc = if (d0 > 0.0) == (s < xi) { 1u32 } else { u32::MAX };
        let c = [1u32, 2, 3, 4].map(|k| f32::from_bits(db.wrapping_add(inc.wrapping_mul(k))));
        let r = if (bi + c[3]).to_bits() == xb { c[3] } else { d0 };
        let r = if (bi + c[2]).to_bits() == xb { c[2] } else { r };
        let r = if (bi + c[1]).to_bits() == xb { c[1] } else { r };
        let r = if (bi + c[0]).to_bits() == xb { c[0] } else { r };
        d[i] = if fast { d0 } else { r };
        rare |= !fast & ((mag >= 0x7f80_0000) | (mag <= 4) | (s == xi) | (xb == bi.to_bits()));
    }
    !rare
}

/// The base POSITION: frame 0 wherever every frame is reachable from it as `base + d` in
/// f32; elsewhere (per coordinate) the rest pose, then the frame value of least
/// magnitude, then -0.0 (from which every finite value is reachable: `-0 + d = d`).
fn choose_base(frames: &[&[f32]], rest: &[f32]) -> Vec<f32> {
    let reaches = |b: f32, i: usize| frames.iter().all(|f| exact_delta(b, f[i]).is_some());
    (0..frames[0].len())
        .map(|i| {
            let smallest = frames.iter().map(|f| f[i]).fold(frames[0][i], |a, x| if x.abs() < a.abs() { x } else { a });
            [frames[0][i], rest.get(i).copied().unwrap_or(-0.0), smallest]
                .into_iter()
                .find(|&b| reaches(b, i))
                .unwrap_or(-0.0)
        })
        .collect()
}

/// Deltas of frame `frame` against `base`; returns whether all are exact.
pub(super) fn deltas(base: &[f32], frame: &[f32]) -> (Vec<f32>, bool) {
    let mut exact = true;
    let d = base
        .iter()
        .zip(frame)
        .map(|(&b, &t)| {
            exact_delta(b, t).unwrap_or_else(|| {
                exact = false;
                t - b
            })
        })
        .collect();
    (d, exact)
}

fn min_max(values: &[f32], comps: usize) -> (Vec<f32>, Vec<f32>) {
    let mut lo = vec![f32::INFINITY; comps];
    let mut hi = vec![f32::NEG_INFINITY; comps];
    for e in values.chunks_exact(comps) {
        for c in 0..comps {
            lo[c] = lo[c].min(e[c]);
            hi[c] = hi[c].max(e[c]);
        }
    }
    if values.is_empty() {
        (vec![0.0; comps], vec![0.0; comps])
    } else {
        (lo, hi)
    }
}

pub(super) fn bytes_of(values: &[f32]) -> Vec<u8> {
    values.iter().flat_map(|x| x.to_le_bytes()).collect()
}

/// Adds a float accessor (VEC3 or SCALAR) in its own bufferView; min/max when asked.
fn add_float_accessor(doc: &mut Document, values: &[f32], ty: &str, comps: usize, target: Option<u32>, with_min_max: bool) -> usize {
    let view = doc.add_buffer_view(&bytes_of(values), target);
    let mut a = json!({"bufferView": view, "componentType": 5126, "count": values.len() / comps, "type": ty});
    if with_min_max {
        let (lo, hi) = min_max(values, comps);
        a["min"] = json!(lo);
        a["max"] = json!(hi);
    }
    doc.add_accessor(a)
}

/// [`add_float_accessor`] (with min/max) without the data: the same object with `bufferView`
/// removed the way [`super::extension::attach`] strips it, so that both give the same JSON
/// (the key order is kept in the file, and removing a key moves the last one into its place).
fn add_float_accessor_without_data(doc: &mut Document, values: &[f32], ty: &str, comps: usize) -> usize {
    let mut a = json!({"bufferView": null, "componentType": 5126, "count": values.len() / comps, "type": ty});
    let (lo, hi) = min_max(values, comps);
    a["min"] = json!(lo);
    a["max"] = json!(hi);
    if let Some(o) = a.as_object_mut() {
        o.remove("bufferView");
    }
    doc.add_accessor(a)
}

const ARRAY_BUFFER: u32 = 34962;

/// A clip of the items: its animation index (or a name for a new one).
#[derive(Clone, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
enum ClipKey {
    Index(usize),
    New(String),
}

fn clip_key(r: &AnimationRef) -> ClipKey {
    match r.clip {
        Some(c) => ClipKey::Index(c),
        None => ClipKey::New(r.clip_name.clone().unwrap_or_else(|| "frames".into())),
    }
}

/// At least the bytes [`write_per_frame_without_data`] appends to buffer 0 for `items` (times
/// and weights, padding), for [`Document::clone_with_room`]; the frames' data makes its own room.
pub fn per_frame_room(items: &[(AnimationRef, Animation)]) -> usize {
    let frames: usize = items.iter().map(|(_, a)| a.frame_count).sum();
    (frames + 1) * (frames + 1) * 4 + 64 * (frames + 1) + 4096
}

/// Replaces each referenced animated primitive and clip by the per-frame layout (see the
/// module notes), then compacts the document: [`write_per_frame_without_data`], then that data
/// at the end of buffer 0 ([`super::extension::write_frames_data`]).
pub fn write_per_frame(doc: &mut Document, items: &[(AnimationRef, Animation)]) -> Result<(), GltfError> {
    let bases = write_per_frame_without_data(doc, items)?;
    let slots = super::extension::locate(doc, items)?;
    super::extension::write_frames_data(doc, items, &slots, &bases, None).map(|_| ())
}

/// The base POSITION that [`write_per_frame_without_data`] chose for each primitive it wrote,
/// by (mesh, primitive): what [`super::extension::write_frames_data`] writes the frames' data from.
pub type Bases = BTreeMap<(usize, usize), Vec<f32>>;

/// [`write_per_frame`] but for the frames' data: the base POSITION and the morph targets of
/// the items' primitives get their accessors (count, type, min/max) but no data, so that the
/// document reads as the per-frame one once [`super::extension::attach`] has stripped that data
/// (the times and weights are written in full: `extension::locate` reads them). Encoding
/// without a fallback never writes it; `write_per_frame`, `convert` and encoding with a
/// fallback write it afterwards, from the returned bases.
pub fn write_per_frame_without_data(doc: &mut Document, items: &[(AnimationRef, Animation)]) -> Result<Bases, GltfError> {
    let n_nodes = doc.list("nodes").len();
    // Check the items against the document before changing anything.
    let mut by_mesh: BTreeMap<usize, Vec<usize>> = BTreeMap::new();
    for (i, (r, a)) in items.iter().enumerate() {
        let ppath = format!("meshes[{}].primitives[{}]", r.mesh, r.primitive);
        a.validate().map_err(|e| doc.err(&ppath, format!("item {i}: {e}")))?;
        let prim = doc
            .list("meshes")
            .get(r.mesh)
            .map(|m| arr(m, "primitives"))
            .and_then(|p| p.get(r.primitive))
            .ok_or_else(|| doc.err(&ppath, format!("item {i}: no such primitive")))?;
        let pos = prim.pointer("/attributes/POSITION").and_then(Value::as_u64).ok_or_else(|| doc.err(&ppath, "attributes.POSITION missing"))?;
        let count = doc.list("accessors").get(pos as usize).and_then(|a| a.get("count")).and_then(Value::as_u64).unwrap_or(u64::MAX);
        if count != a.vertex_count as u64 {
            return Err(doc.err(&ppath, format!("item {i}: {} vertices, the primitive has {count}", a.vertex_count)));
        }
        if r.node.is_some_and(|n| n >= n_nodes) || r.flipbook_nodes.iter().any(|&n| n >= n_nodes) {
            return Err(doc.err(&ppath, format!("item {i}: node out of range")));
        }
        by_mesh.entry(r.mesh).or_default().push(i);
    }

    let mut detached_meshes = BTreeSet::new();
    // (animation key) → channels/samplers to add: (nodes, input accessor, output accessor)
    let mut additions: BTreeMap<ClipKey, Vec<(Vec<usize>, usize, usize)>> = BTreeMap::new();
    let mut clip_order: Vec<ClipKey> = Vec::new();
    // (node, path) channels to remove per clip; weights channels to remove from every clip.
    let mut remove_in_clip: BTreeMap<usize, HashSet<(usize, String)>> = BTreeMap::new();
    let mut weights_nodes_everywhere: HashSet<usize> = HashSet::new();

    let mut bases = Bases::new();
    for (&m, idxs) in &by_mesh {
        let mpath = format!("meshes[{m}]");
        // Clips of this mesh in order of appearance.
        let mut clips: Vec<ClipKey> = Vec::new();
        for &i in idxs {
            let k = clip_key(&items[i].0);
            if !clips.contains(&k) {
                clips.push(k.clone());
            }
            if !clip_order.contains(&k) {
                clip_order.push(k);
            }
        }
        // primitive → clip position → item
        let mut table: BTreeMap<usize, Vec<Option<usize>>> = BTreeMap::new();
        for &i in idxs {
            let r = &items[i].0;
            let c = clips.iter().position(|k| *k == clip_key(r)).unwrap_or(0);
            let row = table.entry(r.primitive).or_insert_with(|| vec![None; clips.len()]);
            if row[c].is_some() {
                return Err(doc.err(format!("{mpath}.primitives[{}]", r.primitive), "the same primitive and clip appear twice in the items"));
            }
            row[c] = Some(i);
        }
        let frames_of_clip: Vec<&Animation> = (0..clips.len())
            .map(|c| table.values().find_map(|row| row[c]).map(|i| &items[i].1).expect("every clip has an item"))
            .collect();
        for (&p, row) in &table {
            for (c, cell) in row.iter().enumerate() {
                let Some(i) = cell else {
                    return Err(doc.err(
                        format!("{mpath}.primitives[{p}]"),
                        format!("no frames given for clip {:?} although other primitives of the mesh have them", clips[c]),
                    ));
                };
                let (a, b) = (&items[*i].1, frames_of_clip[c]);
                if a.frame_count != b.frame_count || a.times.iter().zip(&b.times).any(|(x, y)| x.to_bits() != y.to_bits()) {
                    return Err(doc.err(format!("{mpath}.primitives[{p}]"), format!("frame times differ between primitives in clip {:?}", clips[c])));
                }
            }
        }
        let prims = arr(&doc.list("meshes")[m], "primitives").to_vec();
        for (p, pj) in prims.iter().enumerate() {
            if !table.contains_key(&p) && !arr(pj, "targets").is_empty() {
                return Err(doc.err(format!("{mpath}.primitives[{p}]"), "has morph targets but is not among the items; pass every animated primitive of a mesh"));
            }
        }

        // Choose a base per primitive and compute the deltas of every frame.
        struct Plan {
            base: Vec<f32>,
            /// The item of each clip; the deltas of its frames are computed as they are written
            /// (holding them all took the frames' size again while the buffer grew).
            anims: Vec<usize>,
            from_frame0: bool,
        }
        let mut plans: BTreeMap<usize, Plan> = BTreeMap::new();
        for (&p, row) in &table {
            let anims: Vec<&Animation> = row.iter().map(|i| &items[i.expect("checked")].1).collect();
            let frames: Vec<&[f32]> = anims.iter().flat_map(|a| (0..a.frame_count).map(move |k| a.frame(k))).collect();
            let pos = prims[p].pointer("/attributes/POSITION").and_then(Value::as_u64).unwrap_or(0) as usize;
            let original = read_finite(doc, pos, 3, &format!("{mpath}.primitives[{p}].attributes.POSITION"))?.values;
            let base = choose_base(&frames, &original);
            let from_frame0 = base.iter().zip(frames[0]).all(|(a, b)| a.to_bits() == b.to_bits());
            let plan = Plan { base, anims: row.iter().map(|i| i.expect("checked")).collect(), from_frame0 };
            plans.insert(p, plan);
        }
        bases.extend(plans.iter().map(|(&p, plan)| ((m, p), plan.base.clone())));
        // A single frame still gets one target (zero deltas) and a one-key clip, so that it
        // reads back as an animation of one frame rather than as an invalid empty accessor.
        let single = frames_of_clip.iter().map(|a| a.frame_count).sum::<usize>() == 1;
        let need_first = single || plans.values().any(|p| !p.from_frame0);
        // Target list: (clip, frame) for every frame except the base frame.
        let targets: Vec<(usize, usize)> = frames_of_clip
            .iter()
            .enumerate()
            .flat_map(|(c, a)| (0..a.frame_count).map(move |k| (c, k)))
            .filter(|&(c, k)| need_first || (c, k) != (0, 0))
            .collect();
        let t_count = targets.len();
        // Room for what is appended below (the clips' times and weights, a little to spare for
        // their padding), so that the buffer is not reallocated at twice its size on the way.
        let appended: usize = frames_of_clip.iter().map(|a| a.frame_count * (1 + t_count) * 4 + 64).sum::<usize>() + 4096;
        if let Some(b) = doc.buffers.first_mut() {
            b.reserve_exact(appended);
        }

        // Write the primitives.
        let mut new_prims = prims.clone();
        for (p, pj) in new_prims.iter_mut().enumerate() {
            let ppath = format!("{mpath}.primitives[{p}]");
            let target_json: Vec<Value> = match plans.get(&p) {
                Some(plan) => {
                    let add = |doc: &mut Document, values: &[f32]| add_float_accessor_without_data(doc, values, "VEC3", 3);
                    let base_acc = add(doc, &plan.base);
                    pj["attributes"]["POSITION"] = json!(base_acc);
                    targets
                        .iter()
                        .map(|&(c, k)| {
                            let d = deltas(&plan.base, items[plan.anims[c]].1.frame(k)).0;
                            json!({"POSITION": add(doc, &d)})
                        })
                        .collect()
                }
                None => {
                    if t_count == 0 {
                        Vec::new()
                    } else {
                        let pos = pj.pointer("/attributes/POSITION").and_then(Value::as_u64).ok_or_else(|| doc.err(&ppath, "attributes.POSITION missing"))?;
                        let count = doc.list("accessors").get(pos as usize).and_then(|a| a.get("count")).cloned().unwrap_or(json!(0));
                        // Static primitive: zero deltas, an accessor without bufferView.
                        let z = doc.add_accessor(json!({"componentType": 5126, "count": count, "type": "VEC3", "min": [0.0, 0.0, 0.0], "max": [0.0, 0.0, 0.0]}));
                        vec![json!({"POSITION": z}); t_count]
                    }
                }
            };
            let baked_skin = table
                .get(&p)
                .is_some_and(|row| row.iter().flatten().any(|&i| matches!(items[i].0.layout, Layout::Skinned | Layout::SkinnedMorph)));
            if let Some(attrs) = pj.get_mut("attributes").and_then(Value::as_object_mut) {
                if baked_skin {
                    attrs.retain(|k, _| !(k.starts_with("JOINTS_") || k.starts_with("WEIGHTS_")));
                }
            }
            if let Some(o) = pj.as_object_mut() {
                if target_json.is_empty() {
                    o.remove("targets");
                } else {
                    o.insert("targets".into(), Value::Array(target_json));
                }
            }
        }
        let any_skin = idxs.iter().any(|&i| matches!(items[i].0.layout, Layout::Skinned | Layout::SkinnedMorph));
        {
            let mesh = &mut doc.json["meshes"][m];
            mesh["primitives"] = Value::Array(new_prims);
            if let Some(o) = mesh.as_object_mut() {
                if t_count == 0 {
                    o.remove("weights");
                } else {
                    o.insert("weights".into(), json!(vec![0.0f32; t_count]));
                }
                if let Some(ex) = o.get_mut("extras").and_then(Value::as_object_mut) {
                    ex.remove("targetNames");
                }
            }
        }

        // Flipbooks: detach the other frame nodes, make the first visible.
        for &i in idxs {
            let r = &items[i].0;
            if r.layout != Layout::Flipbook {
                continue;
            }
            let keep = r.node.unwrap_or(usize::MAX);
            let ci = r.clip;
            for &n in r.flipbook_nodes.iter().chain(r.node.iter()) {
                if let Some(ci) = ci {
                    let set = remove_in_clip.entry(ci).or_default();
                    set.insert((n, "scale".into()));
                    set.insert((n, "pointer-visibility".into()));
                }
                let node = doc.json["nodes"][n].as_object_mut().expect("node is an object");
                if n == keep {
                    let hidden = node.get("scale").and_then(Value::as_array).is_some_and(|s| s.iter().any(|x| x.as_f64() == Some(0.0)));
                    if hidden {
                        node.remove("scale");
                    }
                    if let Some(v) = node.get_mut("extensions").and_then(|e| e.get_mut("KHR_node_visibility")).and_then(Value::as_object_mut) {
                        v.insert("visible".into(), json!(true));
                    }
                } else if let Some(old) = node.remove("mesh") {
                    if let Some(om) = old.as_u64() {
                        if om as usize != m {
                            detached_meshes.insert(om as usize);
                        }
                    }
                }
            }
        }

        // Nodes instancing the mesh: drop stale weights (and the skin once baked).
        let mut instancing = Vec::new();
        for n in 0..n_nodes {
            let node = &mut doc.json["nodes"][n];
            if node.get("mesh").and_then(Value::as_u64) == Some(m as u64) {
                instancing.push(n);
                if let Some(o) = node.as_object_mut() {
                    o.remove("weights");
                    if any_skin {
                        o.remove("skin");
                    }
                }
            }
        }
        weights_nodes_everywhere.extend(instancing.iter().copied());

        // One weights sampler per clip.
        for (c, a) in frames_of_clip.iter().enumerate() {
            let input = add_float_accessor(doc, &a.times, "SCALAR", 1, None, true);
            let mut w = vec![0.0f32; a.frame_count * t_count];
            for (t, &(tc, tk)) in targets.iter().enumerate() {
                if tc == c {
                    w[tk * t_count + t] = 1.0;
                }
            }
            let output = add_float_accessor(doc, &w, "SCALAR", 1, None, false);
            additions.entry(clips[c].clone()).or_default().push((instancing.clone(), input, output));
        }
    }

    // Edit the animations: drop replaced channels, add the new ones.
    let n_anims = doc.list("animations").len();
    for ci in 0..n_anims {
        let extra = remove_in_clip.get(&ci);
        let anim = &mut doc.json["animations"][ci];
        if let Some(chs) = anim.get_mut("channels").and_then(Value::as_array_mut) {
            chs.retain(|ch| {
                let t = ch.get("target");
                let node = t.and_then(|t| t.get("node")).and_then(Value::as_u64).map(|n| n as usize);
                let path = t.and_then(|t| t.get("path")).and_then(Value::as_str).unwrap_or("");
                if let Some(n) = node {
                    if path == "weights" && weights_nodes_everywhere.contains(&n) {
                        return false;
                    }
                    if extra.is_some_and(|e| e.contains(&(n, path.to_string()))) {
                        return false;
                    }
                }
                if path == "pointer" {
                    let ptr = t.and_then(|t| t.pointer("/extensions/KHR_animation_pointer/pointer")).and_then(Value::as_str).unwrap_or("");
                    let parts: Vec<&str> = ptr.split('/').collect();
                    if parts.len() == 6 && parts[1] == "nodes" && parts[3..] == ["extensions", "KHR_node_visibility", "visible"] {
                        if let Ok(n) = parts[2].parse::<usize>() {
                            if extra.is_some_and(|e| e.contains(&(n, "pointer-visibility".to_string()))) {
                                return false;
                            }
                        }
                    }
                }
                true
            });
        }
    }
    for key in &clip_order {
        let Some(adds) = additions.get(key) else { continue };
        let ci = match key {
            ClipKey::Index(ci) if *ci < n_anims => *ci,
            ClipKey::Index(ci) => return Err(doc.err("", format!("animation {ci} out of range ({n_anims} animations)"))),
            ClipKey::New(name) => {
                let anims = doc.json.as_object_mut().expect("object").entry("animations").or_insert_with(|| json!([]));
                let list = anims.as_array_mut().ok_or_else(|| GltfError::new("", "animations", "not an array"))?;
                list.push(json!({"name": name, "channels": [], "samplers": []}));
                list.len() - 1
            }
        };
        let anim = &mut doc.json["animations"][ci];
        if anim.get("samplers").and_then(Value::as_array).is_none() {
            anim["samplers"] = json!([]);
        }
        if anim.get("channels").and_then(Value::as_array).is_none() {
            anim["channels"] = json!([]);
        }
        for (nodes, input, output) in adds {
            let samplers = anim["samplers"].as_array_mut().expect("array");
            samplers.push(json!({"input": input, "interpolation": "LINEAR", "output": output}));
            let s = samplers.len() - 1;
            let channels = anim["channels"].as_array_mut().expect("array");
            for &n in nodes {
                channels.push(json!({"sampler": s, "target": {"node": n, "path": "weights"}}));
            }
        }
    }
    prune_animations(doc)?;
    drop_meshes(doc, &detached_meshes);
    doc.compact()?;
    Ok(bases)
}

/// A new document holding one animation (e.g. an OBJ/PLY sequence) in the per-frame
/// layout: one mesh with one primitive (POSITION + UNSIGNED_INT indices), one node, one
/// scene and one clip named after the animation's `source.clip_name`.
pub fn document_from_animation(anim: &Animation, name: &str) -> Result<Document, GltfError> {
    let mut doc = Document::from_slice(br#"{"asset":{"version":"2.0","generator":"coddyac"}}"#, None, name)?;
    anim.validate().map_err(|e| doc.err("", e.to_string()))?;
    let idx: Vec<u8> = anim.triangles.iter().flatten().flat_map(|i| i.to_le_bytes()).collect();
    let iview = doc.add_buffer_view(&idx, Some(34963));
    let indices = doc.add_accessor(json!({"bufferView": iview, "componentType": 5125, "count": anim.triangles.len() * 3, "type": "SCALAR"}));
    let pos = add_float_accessor(&mut doc, anim.frame(0), "VEC3", 3, Some(ARRAY_BUFFER), true);
    doc.json["meshes"] = json!([{"primitives": [{"attributes": {"POSITION": pos}, "indices": indices, "mode": 4}]}]);
    doc.json["nodes"] = json!([{"mesh": 0}]);
    doc.json["scenes"] = json!([{"nodes": [0]}]);
    doc.json["scene"] = json!(0);
    let r = AnimationRef {
        mesh: 0,
        primitive: 0,
        node: Some(0),
        clip: None,
        clip_name: Some(anim.source.clip_name.clone().unwrap_or_else(|| "frames".into())),
        layout: Layout::PerFrameMorph,
        vertex_count: anim.vertex_count,
        triangle_count: anim.triangles.len(),
        frame_count: anim.frame_count,
        flipbook_nodes: Vec::new(),
    };
    write_per_frame(&mut doc, &[(r, anim.clone())])?;
    Ok(doc)
}

/// Removes samplers no channel uses (renumbering channels) and animations left empty.
fn prune_animations(doc: &mut Document) -> Result<(), GltfError> {
    let name = doc.name.clone();
    let Some(anims) = doc.json.get_mut("animations").and_then(Value::as_array_mut) else { return Ok(()) };
    for (ai, a) in anims.iter_mut().enumerate() {
        let mut used = BTreeSet::new();
        for (k, ch) in arr(a, "channels").iter().enumerate() {
            let s = get_index(ch, "sampler", &name, &format!("animations[{ai}].channels[{k}]"))?.unwrap_or(0);
            used.insert(s);
        }
        let map: BTreeMap<usize, usize> = used.iter().enumerate().map(|(new, &old)| (old, new)).collect();
        if let Some(ss) = a.get_mut("samplers").and_then(Value::as_array_mut) {
            let old = std::mem::take(ss);
            *ss = old.into_iter().enumerate().filter(|(i, _)| used.contains(i)).map(|(_, s)| s).collect();
        }
        if let Some(chs) = a.get_mut("channels").and_then(Value::as_array_mut) {
            for ch in chs {
                if let Some(s) = ch.get("sampler").and_then(Value::as_u64) {
                    if let Some(&new) = map.get(&(s as usize)) {
                        ch["sampler"] = json!(new);
                    }
                }
            }
        }
    }
    anims.retain(|a| !arr(a, "channels").is_empty());
    if anims.is_empty() {
        if let Some(o) = doc.json.as_object_mut() {
            o.remove("animations");
        }
    }
    Ok(())
}

/// Drops the given meshes if no node references them any more; renumbers nodes' meshes.
fn drop_meshes(doc: &mut Document, candidates: &BTreeSet<usize>) {
    if candidates.is_empty() {
        return;
    }
    let used: HashSet<usize> =
        doc.list("nodes").iter().filter_map(|n| n.get("mesh").and_then(Value::as_u64)).map(|m| m as usize).collect();
    let drop: BTreeSet<usize> = candidates.iter().copied().filter(|m| !used.contains(m)).collect();
    if drop.is_empty() {
        return;
    }
    let n = doc.list("meshes").len();
    let map: Vec<Option<usize>> = {
        let mut next = 0;
        (0..n)
            .map(|i| {
                if drop.contains(&i) {
                    None
                } else {
                    next += 1;
                    Some(next - 1)
                }
            })
            .collect()
    };
    if let Some(nodes) = doc.json.get_mut("nodes").and_then(Value::as_array_mut) {
        for node in nodes {
            if let Some(m) = node.get("mesh").and_then(Value::as_u64) {
                if let Some(Some(new)) = map.get(m as usize) {
                    node["mesh"] = json!(new);
                }
            }
        }
    }
    if let Some(meshes) = doc.json.get_mut("meshes").and_then(Value::as_array_mut) {
        let old = std::mem::take(meshes);
        *meshes = old.into_iter().enumerate().filter(|(i, _)| !drop.contains(i)).map(|(_, m)| m).collect();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exact_delta_reproduces_reachable_frames() {
        let cases = [(1.0f32, 1.5f32), (0.3, -0.7), (-0.0, -0.0), (123.456, 123.457), (1e-3, 2e-3), (5.0, 5.0)];
        for (b, t) in cases {
            let d = exact_delta(b, t).expect("reachable");
            assert_eq!((b + d).to_bits(), t.to_bits(), "{b} -> {t}");
        }
        // Frames that were themselves base + delta are always reachable.
        let mut x = 0.123_456_7f32;
        for i in 0..10_000 {
            x = (x * 3.7 + 0.31).fract() - 0.5;
            let base = (i as f32 - 5000.0) * 0.0137;
            let t = base + x * 10f32.powi(i % 7 - 3);
            let d = exact_delta(base, t).expect("reachable");
            assert_eq!((base + d).to_bits(), t.to_bits());
        }
        // The one-direction search returns what the search up then down returns.
        let reference = |base: f32, t: f32| -> Option<f32> {
            let d0 = t - base;
            if t.to_bits() == base.to_bits() {
                return Some(if base.to_bits() == (-0.0f32).to_bits() { -0.0 } else { 0.0 });
            }
            if !d0.is_finite() {
                return None;
            }
            let ok = |d: f32| (base + d).to_bits() == t.to_bits();
            if ok(d0) {
                return Some(d0);
            }
            for up in [true, false] {
                let mut d = d0;
                for _ in 0..4 {
                    d = f32_step(d, up);
                    if ok(d) {
                        return Some(d);
                    }
                }
            }
            None
        };
        let mut state = 0x2545_f491_4f6c_dd1du64;
        let mut next = || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            state
        };
        let mut searched = [0usize; 3];
        for i in 0..200_000 {
            let r = next();
            // Bases and targets of very different magnitudes (where the plain difference fails),
            // raw bit patterns, signed zeros and neighbours.
            let base = match i % 4 {
                0 => f32::from_bits(r as u32),
                1 => ((r >> 40) as f32 - 8.0e6) * 1e-3,
                2 => [0.0, -0.0, 1.0, -1000.0][(r >> 60) as usize % 4],
                _ => f32::from_bits((r >> 32) as u32 & 0x4fff_ffff),
            };
            let t = match (i / 4) % 4 {
                0 => f32::from_bits((r >> 7) as u32 & 0xbfff_ffff),
                3 => -base * f32::from_bits(0x3f80_0000 - ((r >> 40) as u32 % (30 << 23))),
                1 => base + ((r >> 20) as u16 as f32 - 32768.0) * 1e-7,
                _ => f32::from_bits(base.to_bits().wrapping_add((r >> 50) as u32 % 7).wrapping_sub(3)),
            };
            let (a, b) = (exact_delta(base, t), reference(base, t));
            assert_eq!(a.map(f32::to_bits), b.map(f32::to_bits), "{base:e} -> {t:e}");
            let d0 = t - base;
            match b {
                Some(d) if d.to_bits() != d0.to_bits() => searched[usize::from(d > d0)] += 1,
                None if d0.is_finite() => searched[2] += 1,
                _ => {}
            }
        }
        // The search found deltas and failed to, many times each (found deltas are rare: ties
        // at powers of two, where the rounding interval is lopsided).
        assert!(searched[0] + searched[1] > 100 && searched[2] > 1000, "{searched:?}");
        // The block version agrees wherever it says it applies, and applies to most blocks of
        // ordinary coordinates.
        let (mut applied, mut blocks) = (0, 0);
        for i in 0..2_000 {
            let mut b = [0f32; DELTA_BLOCK];
            let mut x = [0f32; DELTA_BLOCK];
            for j in 0..DELTA_BLOCK {
                let r = next();
                b[j] = ((r >> 40) as f32 - 8.0e6) * 1e-4;
                x[j] = match (r >> 8) % 4 {
                    0 => b[j] + ((r >> 20) as u16 as f32 - 32768.0) * 1e-5,
                    1 => ((r >> 12) as u16 as f32 - 32768.0) * 1e-6,
                    2 => -b[j] * f32::from_bits(0x3f80_0000 - ((r >> 30) as u32 % (30 << 23))),
                    _ => b[j] * 1.5,
                };
                // Now and then one of the cases the block leaves to the scalar function.
                if i % 10 == 0 && j == (r >> 50) as usize % DELTA_BLOCK {
                    x[j] = [b[j], -0.0, f32::INFINITY, b[j] + f32::from_bits(3)][i / 10 % 4];
                }
            }
            let mut d = [0f32; DELTA_BLOCK];
            blocks += 1;
            if exact_delta_block(&b, &x, &mut d) {
                applied += 1;
                for j in 0..DELTA_BLOCK {
                    let want = exact_delta(b[j], x[j]).unwrap_or(x[j] - b[j]);
                    assert_eq!(d[j].to_bits(), want.to_bits(), "{:e} -> {:e}", b[j], x[j]);
                }
            }
        }
        assert!(applied > blocks / 2 && applied < blocks, "{applied} of {blocks}");
        // 1.0 + d is a multiple of 2^-24 near 0.3, so an odd multiple of 2^-25 is unreachable.
        let t = f32::from_bits(0.3f32.to_bits() | 1);
        assert!(exact_delta(1.0, t).is_none());
    }
}
