//! Renumbering the vertices of a primitive (glTF gives vertex order no meaning): every
//! vertex attribute (POSITION, NORMAL, TANGENT, TEXCOORD_n, COLOR_n, JOINTS_n, WEIGHTS_n,
//! custom `_X`), every morph target attribute, and the indices move together, so each vertex
//! keeps all its data and the triangles stay the same triangles.
//!
//! Permuted accessors are written as new accessors in new bufferViews (tightly packed,
//! vertex attributes padded to 4-byte elements, sparse accessors made dense); the old ones
//! are left unreferenced for [`Document::compact`] to drop. Nothing else of the document
//! changes. A primitive whose accessors another part of the document also uses is refused:
//! renumbering one user would scramble the other.

use super::accessor::{component_size, read_accessor_raw};
use super::{arr, read_accessor_u32, Document, GltfError};
use serde_json::{json, Value};
use std::collections::BTreeMap;

const ARRAY_BUFFER: u32 = 34962;
const ELEMENT_ARRAY_BUFFER: u32 = 34963;
/// Primitive extensions that do not describe vertex data (safe to keep as they are).
const HARMLESS_EXTENSIONS: &[&str] = &["KHR_materials_variants"];

/// Per accessor of the primitive: `None` (no data: zeros in any order) or its components per
/// element and raw component bytes.
type Plan = Option<(usize, Vec<[u8; 4]>)>;

/// Every accessor slot of the document outside primitive `(mesh, prim)`, with where it is.
fn other_accessor_users(doc: &Document, mesh: usize, prim: usize) -> Vec<(usize, String)> {
    let mut out = Vec::new();
    let push_map = |v: Option<&Value>, at: String, out: &mut Vec<(usize, String)>| {
        if let Some(m) = v.and_then(Value::as_object) {
            for (k, x) in m {
                if let Some(i) = x.as_u64() {
                    out.push((i as usize, format!("{at}.{k}")));
                }
            }
        }
    };
    for (mi, m) in doc.list("meshes").iter().enumerate() {
        for (pi, p) in arr(m, "primitives").iter().enumerate() {
            if (mi, pi) == (mesh, prim) {
                continue;
            }
            let at = format!("meshes[{mi}].primitives[{pi}]");
            push_map(p.get("attributes"), format!("{at}.attributes"), &mut out);
            if let Some(i) = p.get("indices").and_then(Value::as_u64) {
                out.push((i as usize, format!("{at}.indices")));
            }
            for (ti, t) in arr(p, "targets").iter().enumerate() {
                push_map(Some(t), format!("{at}.targets[{ti}]"), &mut out);
            }
            if let Some(i) = p.pointer(&format!("/extensions/{}/indices", super::extension::EXTENSION)).and_then(Value::as_u64) {
                out.push((i as usize, format!("{at}.extensions.{}.indices", super::extension::EXTENSION)));
            }
        }
    }
    for (si, s) in doc.list("skins").iter().enumerate() {
        if let Some(i) = s.get("inverseBindMatrices").and_then(Value::as_u64) {
            out.push((i as usize, format!("skins[{si}].inverseBindMatrices")));
        }
    }
    for (ai, a) in doc.list("animations").iter().enumerate() {
        for (si, s) in arr(a, "samplers").iter().enumerate() {
            for k in ["input", "output"] {
                if let Some(i) = s.get(k).and_then(Value::as_u64) {
                    out.push((i as usize, format!("animations[{ai}].samplers[{si}].{k}")));
                }
            }
        }
    }
    for (ni, n) in doc.list("nodes").iter().enumerate() {
        let inst = n.pointer("/extensions/EXT_mesh_gpu_instancing/attributes");
        push_map(inst, format!("nodes[{ni}].extensions.EXT_mesh_gpu_instancing.attributes"), &mut out);
    }
    out
}

/// Index component type for values up to `max`: the smallest of the allowed ones whose
/// largest value (reserved for primitive restart) stays unused, and never smaller than `at_least`.
fn index_type(max: u32, at_least: u64) -> u64 {
    let fits = |ct: u64| match ct {
        5121 => max < 0xff,
        5123 => max < 0xffff,
        _ => true,
    };
    [5121u64, 5123, 5125].into_iter().filter(|&ct| ct >= at_least).find(|&ct| fits(ct)).unwrap_or(5125)
}

fn index_bytes(values: &[u32], ct: u64) -> Vec<u8> {
    match ct {
        5121 => values.iter().map(|&v| v as u8).collect(),
        5123 => values.iter().flat_map(|&v| (v as u16).to_le_bytes()).collect(),
        _ => values.iter().flat_map(|&v| v.to_le_bytes()).collect(),
    }
}

/// Renumbers the vertices of `meshes[mesh].primitives[prim]`: new vertex `i` is old vertex
/// `order[i]`. Refuses (touching nothing) a primitive with an accessor used elsewhere in the
/// document, without indices in a mode other than TRIANGLES, with an extension that may
/// describe vertex data, or whose attributes do not all have one element per vertex.
pub fn reorder_primitive(doc: &mut Document, mesh: usize, prim: usize, order: &[u32]) -> Result<(), GltfError> {
    let path = format!("meshes[{mesh}].primitives[{prim}]");
    let refuse = |doc: &Document, msg: String| Err(doc.err(&path, format!("cannot renumber the vertices: {msg}")));
    let pj = doc
        .list("meshes")
        .get(mesh)
        .and_then(|m| arr(m, "primitives").get(prim))
        .cloned()
        .ok_or_else(|| doc.err(&path, "no such primitive"))?;
    let inverse = crate::codec::order::inverse(order).ok_or_else(|| doc.err(&path, "the new order is not a permutation"))?;
    let v = order.len();
    let mode = pj.get("mode").and_then(Value::as_u64).unwrap_or(4);
    if !(4..=6).contains(&mode) {
        return refuse(doc, format!("mode {mode} is not a triangle mode"));
    }
    let indices = pj.get("indices").map(|i| i.as_u64().map(|i| i as usize));
    if indices == Some(None) {
        return refuse(doc, "indices is not an accessor index".into());
    }
    let indices = indices.flatten();
    if indices.is_none() && mode != 4 {
        return refuse(doc, format!("a strip or fan (mode {mode}) without indices would need its vertices in strip order"));
    }
    if let Some(ext) = pj.get("extensions").and_then(Value::as_object).and_then(|e| e.keys().find(|k| !HARMLESS_EXTENSIONS.contains(&k.as_str()))) {
        return refuse(doc, format!("its extension {ext} may describe vertex data"));
    }

    // The vertex-data slots: (JSON pointer inside the primitive, accessor).
    let mut slots: Vec<(String, usize)> = Vec::new();
    let mut collect = |v: Option<&Value>, prefix: &str| -> Result<(), String> {
        if let Some(m) = v.and_then(Value::as_object) {
            for (k, x) in m {
                let i = x.as_u64().ok_or_else(|| format!("{prefix}.{k} is not an accessor index"))?;
                slots.push((format!("{prefix}/{k}"), i as usize));
            }
        }
        Ok(())
    };
    let gathered = collect(pj.get("attributes"), "/attributes")
        .and_then(|_| arr(&pj, "targets").iter().enumerate().try_for_each(|(t, x)| collect(Some(x), &format!("/targets/{t}"))));
    if let Err(m) = gathered {
        return refuse(doc, m);
    }
    if !slots.iter().any(|(s, _)| s == "/attributes/POSITION") {
        return refuse(doc, "attributes.POSITION missing".into());
    }

    // Shared accessors: renumbering this primitive would scramble their other user.
    let mine: Vec<usize> = slots.iter().map(|s| s.1).chain(indices).collect();
    if let Some((i, at)) = other_accessor_users(doc, mesh, prim).into_iter().find(|(i, _)| mine.contains(i)) {
        return refuse(doc, format!("accessors[{i}] is also used by {at}"));
    }

    // Check every accessor before writing anything.
    let n_acc = doc.list("accessors").len();
    let mut plans: BTreeMap<usize, Plan> = BTreeMap::new();
    for (slot, i) in &slots {
        if plans.contains_key(i) {
            continue; // one accessor in two slots of this primitive: permuted once
        }
        let at = format!("{}{}", path, slot.replace('/', "."));
        let Some(a) = doc.list("accessors").get(*i).cloned() else {
            return Err(doc.err(&at, format!("accessor {i} out of range ({n_acc} accessors)")));
        };
        let count = a.get("count").and_then(Value::as_u64).unwrap_or(u64::MAX);
        if count != v as u64 {
            return refuse(doc, format!("{} (accessors[{i}]) has {count} elements for {v} vertices", &slot[1..]));
        }
        if a.get("type").and_then(Value::as_str).is_some_and(|t| t.starts_with("MAT")) {
            return refuse(doc, format!("{} (accessors[{i}]) is a matrix attribute", &slot[1..]));
        }
        if a.get("bufferView").is_none() && a.get("sparse").is_none() {
            plans.insert(*i, None); // all zeros: the same in any order
            continue;
        }
        let raw = read_accessor_raw(doc, *i).map_err(|e| e.within(&at))?;
        plans.insert(*i, Some((raw.components, raw.values)));
    }
    let new_indices: Option<(Vec<u32>, u64, Value)> = match indices {
        Some(i) => {
            let at = format!("{path}.indices");
            let a = read_accessor_u32(doc, i).map_err(|e| e.within(&at))?;
            if a.components != 1 {
                return Err(doc.err(&at, format!("accessors[{i}]: SCALAR required")));
            }
            let mut values = Vec::with_capacity(a.values.len());
            for (k, &x) in a.values.iter().enumerate() {
                match inverse.get(x as usize) {
                    Some(&n) => values.push(n),
                    None => return Err(doc.err(&at, format!("accessors[{i}]: index {x} at {k} out of range ({v} vertices)"))),
                }
            }
            let acc = doc.list("accessors")[i].clone();
            let ct = acc.get("componentType").and_then(Value::as_u64).unwrap_or(5125);
            Some((values, ct, acc))
        }
        // Non-indexed triangles: vertex k of the old list is now vertex inverse[k].
        None => Some((inverse.clone(), 5121, json!({"type": "SCALAR"}))),
    };

    // Write the permuted accessors.
    let mut replaced: BTreeMap<usize, usize> = BTreeMap::new();
    for (&i, plan) in &plans {
        let Some((components, values)) = plan else { continue };
        let mut a = doc.list("accessors")[i].clone();
        let ct = a.get("componentType").and_then(Value::as_u64).unwrap_or(5126);
        let csize = component_size(ct).unwrap_or(4);
        let elem = components * csize;
        // glTF: vertex attribute elements start on 4-byte boundaries.
        let stride = elem.div_ceil(4) * 4;
        let mut bytes = vec![0u8; stride * v];
        for (new, &old) in order.iter().enumerate() {
            for c in 0..*components {
                let src = &values[old as usize * components + c];
                bytes[new * stride + c * csize..][..csize].copy_from_slice(&src[..csize]);
            }
        }
        let view = doc.add_buffer_view(&bytes, Some(ARRAY_BUFFER));
        if stride != elem {
            doc.list_mut("bufferViews")[view]["byteStride"] = json!(stride);
        }
        if let Some(o) = a.as_object_mut() {
            o.remove("byteOffset");
            o.remove("sparse");
            o.insert("bufferView".into(), json!(view));
        }
        replaced.insert(i, doc.add_accessor(a));
    }
    let mut pj = pj;
    for (slot, i) in &slots {
        if let (Some(&n), Some(x)) = (replaced.get(i), pj.pointer_mut(slot)) {
            *x = json!(n);
        }
    }
    if let Some((values, ct, mut acc)) = new_indices {
        let max = values.iter().copied().max().unwrap_or(0);
        let ct = index_type(max, ct);
        let view = doc.add_buffer_view(&index_bytes(&values, ct), Some(ELEMENT_ARRAY_BUFFER));
        if let Some(o) = acc.as_object_mut() {
            o.remove("byteOffset");
            o.remove("sparse");
            o.insert("bufferView".into(), json!(view));
            o.insert("componentType".into(), json!(ct));
            o.insert("count".into(), json!(values.len()));
            if o.contains_key("min") || o.contains_key("max") {
                let min = values.iter().copied().min().unwrap_or(0);
                o.insert("min".into(), json!([min]));
                o.insert("max".into(), json!([max]));
            }
        }
        pj["indices"] = json!(doc.add_accessor(acc));
    }
    doc.json["meshes"][mesh]["primitives"][prim] = pj;
    Ok(())
}
