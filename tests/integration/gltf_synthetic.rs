//! Documents built here: preservation of everything the writer does not replace, morph
//! sampling (LINEAR, CUBICSPLINE, sparse and normalised accessors), skin baking against
//! a closed form, flipbooks.

use coddyac::gltf::{document_from_animation, find_animations, read_accessor_f32, read_animation, write_per_frame, Document, Layout, ReadOptions};
use serde_json::{json, Value};
use std::path::PathBuf;

fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("coddyac-gltf-syn-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// For checking outputs by hand (e.g. with the Khronos validator).
fn keep(doc: &Document, name: &str) {
    if let Ok(dir) = std::env::var("CODDYAC_KEEP_OUTPUT") {
        doc.save(&std::path::Path::new(&dir).join(name)).unwrap();
    }
}

fn f32_bytes(v: &[f32]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

fn float_acc(doc: &mut Document, v: &[f32], ty: &str, comps: usize) -> usize {
    let view = doc.add_buffer_view(&f32_bytes(v), None);
    let mut a = json!({"bufferView": view, "componentType": 5126, "count": v.len() / comps, "type": ty});
    if ty == "SCALAR" || ty == "VEC3" {
        let lo: Vec<f32> = (0..comps).map(|c| v.iter().skip(c).step_by(comps).copied().fold(f32::INFINITY, f32::min)).collect();
        let hi: Vec<f32> = (0..comps).map(|c| v.iter().skip(c).step_by(comps).copied().fold(f32::NEG_INFINITY, f32::max)).collect();
        a["min"] = json!(lo);
        a["max"] = json!(hi);
    }
    doc.add_accessor(a)
}

fn u16_indices(doc: &mut Document, idx: &[u16]) -> usize {
    let mut b: Vec<u8> = idx.iter().flat_map(|x| x.to_le_bytes()).collect();
    while b.len() % 4 != 0 {
        b.push(0);
    }
    let view = doc.add_buffer_view(&b, Some(34963));
    doc.add_accessor(json!({"bufferView": view, "componentType": 5123, "count": idx.len(), "type": "SCALAR"}))
}

const QUAD: [f32; 12] = [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 1.0, 1.0, 0.0, 0.0, 1.0, 0.0];
const D0: [f32; 12] = [0.1, 0.0, 0.3, 0.0, 0.2, 0.0, -0.3, 0.0, 0.7, 0.0, 0.0, 0.01];
const D1: [f32; 12] = [0.0, 0.5, 0.0, 0.25, 0.0, 0.0, 0.0, -0.5, 0.0, 0.125, 0.0, 0.3];

/// Two animated primitives (one with a sparse target and normalised SHORT positions),
/// a static mesh, a textured material, a camera, extras and unknown extensions.
fn rich_document() -> Document {
    let mut doc = Document::from_slice(
        br#"{"asset":{"version":"2.0","generator":"coddyac test"},"extensionsUsed":["VENDOR_root","VENDOR_node","VENDOR_prim"],
            "extensions":{"VENDOR_root":{"answer":42,"list":[1,2,3]}},"extras":{"note":"keep me"}}"#,
        None,
        "rich.gltf",
    )
    .unwrap();
    let idx = u16_indices(&mut doc, &[0, 1, 2, 0, 2, 3]);
    let pos0 = float_acc(&mut doc, &QUAD, "VEC3", 3);
    let normals: Vec<f32> = (0..4).flat_map(|_| [0.0, 0.0, 1.0]).collect();
    let nrm = float_acc(&mut doc, &normals, "VEC3", 3);
    let uv = float_acc(&mut doc, &[0.0, 0.0, 1.0, 0.0, 1.0, 1.0, 0.0, 1.0], "VEC2", 2);
    let t00 = float_acc(&mut doc, &D0, "VEC3", 3);
    let t01 = float_acc(&mut doc, &D1, "VEC3", 3);
    // Primitive 1: normalised SHORT positions (x2 to keep in [-1, 1]) and a sparse target.
    let shorts: Vec<i16> = QUAD.iter().map(|&x| (x * 0.5 * 32767.0) as i16).collect();
    let sb: Vec<u8> = shorts.iter().flat_map(|x| x.to_le_bytes()).collect();
    let sview = doc.add_buffer_view(&sb, None);
    let pos1 = doc.add_accessor(json!({"bufferView": sview, "componentType": 5122, "normalized": true, "count": 4, "type": "VEC3"}));
    let sp_idx = doc.add_buffer_view(&[1u8, 3, 0, 0], None);
    let sp_val = doc.add_buffer_view(&f32_bytes(&[0.0, 0.0, 0.5, 0.0, 0.0, -0.5]), None);
    let t10 = doc.add_accessor(json!({"componentType": 5126, "count": 4, "type": "VEC3",
        "sparse": {"count": 2, "indices": {"bufferView": sp_idx, "componentType": 5121}, "values": {"bufferView": sp_val}}}));
    let t11 = float_acc(&mut doc, &D1, "VEC3", 3);
    let tri_idx = u16_indices(&mut doc, &[0, 1, 2]);
    let tri = float_acc(&mut doc, &[0.0, 0.0, 0.0, 2.0, 0.0, 0.0, 0.0, 2.0, 0.0], "VEC3", 3);
    // A real 1×1 PNG (the writer treats it as opaque bytes).
    let png = doc.add_buffer_view(&[137, 80, 78, 71, 13, 10, 26, 10, 0, 0, 0, 13, 73, 72, 68, 82, 0, 0, 0, 1, 0, 0, 0, 1, 8, 2, 0, 0, 0, 144, 119, 83, 222, 0, 0, 0, 12, 73, 68, 65, 84, 120, 156, 99, 248, 223, 192, 0, 0, 4, 1, 1, 128, 197, 42, 24, 93, 0, 0, 0, 0, 73, 69, 78, 68, 174, 66, 96, 130], None);
    // LINEAR clip: keys 0, 0.5, 1.
    let lin_in = float_acc(&mut doc, &[0.0, 0.5, 1.0], "SCALAR", 1);
    let lin_out = float_acc(&mut doc, &[0.0, 0.0, 1.0, 0.25, 0.0, 1.0], "SCALAR", 1);
    // CUBICSPLINE clip: keys 0, 1; per key [in-tangent(2), value(2), out-tangent(2)].
    let cub_in = float_acc(&mut doc, &[0.0, 1.0], "SCALAR", 1);
    let cub_out = float_acc(&mut doc, &[0.0, 0.0, 0.0, 0.0, 2.0, -1.0, 1.0, 1.0, 1.0, 0.5, 0.0, 0.0], "SCALAR", 1);
    let j = &mut doc.json;
    j["meshes"] = json!([
        {"name": "animated", "extras": {"m": 1}, "weights": [0.0, 0.0], "primitives": [
            {"attributes": {"POSITION": pos0, "NORMAL": nrm, "TEXCOORD_0": uv}, "indices": idx, "material": 0,
             "targets": [{"POSITION": t00}, {"POSITION": t01}], "extras": {"p": 0}, "extensions": {"VENDOR_prim": {"x": 1}}},
            {"attributes": {"POSITION": pos1, "NORMAL": nrm, "TEXCOORD_0": uv}, "indices": idx, "material": 0, "mode": 4,
             "targets": [{"POSITION": t10}, {"POSITION": t11}]}]},
        {"name": "static", "primitives": [{"attributes": {"POSITION": tri}, "indices": tri_idx}]}
    ]);
    j["nodes"] = json!([
        {"name": "root", "children": [1, 2, 3], "extras": {"n": "root"}, "extensions": {"VENDOR_node": {"flag": true}}},
        {"name": "anim", "mesh": 0, "translation": [1.0, 2.0, 3.0]},
        {"name": "static", "mesh": 1, "scale": [2.0, 2.0, 2.0]},
        {"name": "cam", "camera": 0}
    ]);
    j["scenes"] = json!([{"name": "scene", "nodes": [0]}]);
    j["scene"] = json!(0);
    j["cameras"] = json!([{"type": "perspective", "perspective": {"yfov": 0.8, "znear": 0.01, "aspectRatio": 1.5}, "name": "camera"}]);
    j["materials"] = json!([{"name": "textured", "pbrMetallicRoughness": {"baseColorTexture": {"index": 0}, "metallicFactor": 0.0}, "doubleSided": true}]);
    j["textures"] = json!([{"source": 0, "sampler": 0}]);
    j["samplers"] = json!([{"magFilter": 9729, "minFilter": 9987}]);
    j["images"] = json!([{"bufferView": png, "mimeType": "image/png", "name": "tex"}]);
    j["animations"] = json!([
        {"name": "linear", "extras": {"a": 1}, "samplers": [{"input": lin_in, "output": lin_out, "interpolation": "LINEAR"}],
         "channels": [{"sampler": 0, "target": {"node": 1, "path": "weights"}}]},
        {"name": "cubic", "samplers": [{"input": cub_in, "output": cub_out, "interpolation": "CUBICSPLINE"}],
         "channels": [{"sampler": 0, "target": {"node": 1, "path": "weights"}}]}
    ]);
    doc
}

fn accessor_signature(doc: &Document, i: usize) -> (Value, Vec<u32>) {
    let a = &doc.json["accessors"][i];
    let head = json!({"componentType": a["componentType"], "type": a["type"], "count": a["count"], "normalized": a.get("normalized")});
    let bits = read_accessor_f32(doc, i).unwrap().values.iter().map(|x| x.to_bits()).collect();
    (head, bits)
}

fn without(v: &Value, keys: &[&str]) -> Value {
    let mut o = v.as_object().unwrap().clone();
    for k in keys {
        o.remove(*k);
    }
    Value::Object(o)
}

fn frames_bits(a: &coddyac::Animation) -> Vec<u32> {
    a.positions.iter().map(|x| x.to_bits()).collect()
}

#[test]
fn morph_sampling_matches_the_spec() {
    let doc = rich_document();
    let refs = find_animations(&doc, &ReadOptions::default()).unwrap();
    assert_eq!(refs.len(), 4);
    assert!(refs.iter().all(|r| r.layout == Layout::MorphWeights));
    let lin = read_animation(&doc, &refs[0], &ReadOptions::default()).unwrap();
    assert_eq!(lin.times, vec![0.0, 0.5, 1.0]);
    // Key 1: weights (1, 0.25): base + (1·d0 + 0.25·d1), in f32.
    for c in 0..12 {
        let expect = QUAD[c] + (D0[c] + 0.25 * D1[c]);
        assert_eq!(lin.frame(1)[c].to_bits(), expect.to_bits(), "component {c}");
        assert_eq!(lin.frame(0)[c], QUAD[c]);
        assert_eq!(lin.frame(2)[c], QUAD[c] + D1[c]);
    }
    // Sparse target + normalised SHORT base on primitive 1, key 1: target0 moves vertices 1 and 3.
    let p1 = read_animation(&doc, &refs[1], &ReadOptions::default()).unwrap();
    let base1: Vec<f32> = QUAD.iter().map(|&x| ((x * 0.5 * 32767.0) as i16) as f32 / 32767.0).collect();
    let mut sparse = [0.0f32; 12];
    sparse[5] = 0.5;
    sparse[11] = -0.5;
    for c in 0..12 {
        assert_eq!(p1.frame(1)[c].to_bits(), (base1[c] + (sparse[c] + 0.25 * D1[c])).to_bits(), "component {c}");
    }
    // Cubic Hermite at t = 0.5 (resampled at 2 fps): s = 0.5, dt = 1.
    let opts = ReadOptions { fps: Some(2.0), animation: Some("cubic".into()) };
    let cr = find_animations(&doc, &opts).unwrap();
    assert_eq!(cr.len(), 2);
    let cub = read_animation(&doc, &cr[0], &opts).unwrap();
    assert_eq!(cub.frame_count, 3);
    let (v0, b0, v1, a1) = ([0.0f64, 0.0], [2.0f64, -1.0], [1.0f64, 0.5], [1.0f64, 1.0]);
    let w: Vec<f64> = (0..2).map(|i| 0.5 * v0[i] + 0.125 * b0[i] + 0.5 * v1[i] - 0.125 * a1[i]).collect();
    for c in 0..12 {
        let expect = QUAD[c] as f64 + w[0] * D0[c] as f64 + w[1] * D1[c] as f64;
        assert!((cub.frame(1)[c] as f64 - expect).abs() < 1e-6, "component {c}: {} vs {expect}", cub.frame(1)[c]);
    }
}

#[test]
fn writer_keeps_everything_it_does_not_replace() {
    let doc = rich_document();
    let opts = ReadOptions::default();
    let refs = find_animations(&doc, &opts).unwrap();
    let items: Vec<_> = refs.iter().map(|r| (r.clone(), read_animation(&doc, r, &opts).unwrap())).collect();
    let mut out = doc.clone();
    write_per_frame(&mut out, &items).unwrap();
    let dir = temp_dir("rich");
    for ext in ["gltf", "glb"] {
        let path = dir.join(format!("rich.{ext}"));
        out.save(&path).unwrap();
        let back = Document::load(&path).unwrap();
        keep(&back, &format!("synthetic-rich.{ext}"));
        // Untouched top-level parts, exactly.
        let skip = ["accessors", "bufferViews", "buffers", "meshes", "animations", "images"];
        assert_eq!(without(&back.json, &skip), without(&doc.json, &skip), "{ext}");
        // Image: same JSON apart from the bufferView index, same bytes.
        let (bi, di) = (&back.json["images"][0], &doc.json["images"][0]);
        assert_eq!(without(bi, &["bufferView"]), without(di, &["bufferView"]));
        let bytes = |d: &Document, i: &Value| {
            let v = i["bufferView"].as_u64().unwrap() as usize;
            let view = &d.json["bufferViews"][v];
            let (o, l) = (view.get("byteOffset").and_then(Value::as_u64).unwrap_or(0) as usize, view["byteLength"].as_u64().unwrap() as usize);
            d.buffers[view["buffer"].as_u64().unwrap() as usize][o..o + l].to_vec()
        };
        assert_eq!(bytes(&back, bi), bytes(&doc, di));
        // Static mesh: same JSON shape and same accessor contents.
        let (bm, dm) = (&back.json["meshes"][1], &doc.json["meshes"][1]);
        assert_eq!(bm["name"], dm["name"]);
        let (b, d) = (bm["primitives"][0]["attributes"]["POSITION"].as_u64().unwrap(), dm["primitives"][0]["attributes"]["POSITION"].as_u64().unwrap());
        assert_eq!(accessor_signature(&back, b as usize), accessor_signature(&doc, d as usize));
        // Animated mesh: everything but POSITION, targets and weights stays.
        let (bm, dm) = (&back.json["meshes"][0], &doc.json["meshes"][0]);
        assert_eq!(without(bm, &["primitives", "weights"]), without(dm, &["primitives", "weights"]));
        for p in 0..2 {
            let (bp, dp) = (&bm["primitives"][p], &dm["primitives"][p]);
            assert_eq!(without(bp, &["attributes", "targets", "indices"]), without(dp, &["attributes", "targets", "indices"]));
            let (bi, di) = (bp["indices"].as_u64().unwrap() as usize, dp["indices"].as_u64().unwrap() as usize);
            assert_eq!(accessor_signature(&back, bi), accessor_signature(&doc, di));
            for (k, v) in dp["attributes"].as_object().unwrap() {
                if k != "POSITION" {
                    let b = bp["attributes"][k].as_u64().unwrap() as usize;
                    assert_eq!(accessor_signature(&back, b), accessor_signature(&doc, v.as_u64().unwrap() as usize), "{k}");
                }
            }
        }
        // Animations: names and extras stay; frames come back bit for bit.
        let names = |d: &Document| d.json["animations"].as_array().unwrap().iter().map(|a| without(a, &["samplers", "channels"])).collect::<Vec<_>>();
        assert_eq!(names(&back), names(&doc));
        let back_refs = find_animations(&back, &opts).unwrap();
        assert_eq!(back_refs.len(), 4);
        for (r, a) in &items {
            let br = back_refs.iter().find(|b| b.primitive == r.primitive && b.clip == r.clip).unwrap();
            assert_eq!(br.layout, Layout::PerFrameMorph);
            let b = read_animation(&back, br, &opts).unwrap();
            assert_eq!(frames_bits(&b), frames_bits(a), "{ext}: {r:?}");
            assert_eq!(b.times, a.times);
        }
        // Targets: one per frame of every clip except the base frame (3 + 2 - 1).
        assert_eq!(back.json["meshes"][0]["weights"].as_array().unwrap().len(), 4);
    }
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn skin_is_baked_in_the_mesh_node_space() {
    // Joint 1 rotates from identity to 90° about Z (LINEAR); vertex 1 follows joint 1 only,
    // vertex 0 joint 0 only. The mesh node is translated by (5, 0, 0) and its parent is
    // scaled by 2: baked p' must satisfy M · p' = Σ w · G(joint) · IBM · p.
    let mut doc = Document::from_slice(br#"{"asset":{"version":"2.0"}}"#, None, "skin.gltf").unwrap();
    let pos = float_acc(&mut doc, &[1.0, 0.0, 0.0, 1.0, 1.0, 0.0, 0.0, 1.0, 0.0], "VEC3", 3);
    let jb: Vec<u8> = [0u8, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0].to_vec();
    let jv = doc.add_buffer_view(&jb, None);
    let joints = doc.add_accessor(json!({"bufferView": jv, "componentType": 5121, "count": 3, "type": "VEC4"}));
    // Normalised UNSIGNED_BYTE weights: vertex 2 is half/half.
    let wv = doc.add_buffer_view(&[255, 0, 0, 0, 255, 0, 0, 0, 128, 127, 0, 0], None);
    let weights = doc.add_accessor(json!({"bufferView": wv, "componentType": 5121, "normalized": true, "count": 3, "type": "VEC4"}));
    let idx = u16_indices(&mut doc, &[0, 1, 2]);
    let t_in = float_acc(&mut doc, &[0.0, 1.0], "SCALAR", 1);
    let s = std::f32::consts::FRAC_1_SQRT_2;
    let r_out = float_acc(&mut doc, &[0.0, 0.0, 0.0, 1.0, 0.0, 0.0, s, s], "VEC4", 4);
    let j = &mut doc.json;
    j["meshes"] = json!([{"primitives": [{"attributes": {"POSITION": pos, "JOINTS_0": joints, "WEIGHTS_0": weights}, "indices": idx}]}]);
    j["nodes"] = json!([
        {"name": "top", "scale": [2.0, 2.0, 2.0], "children": [1, 2]},
        {"name": "skinned", "mesh": 0, "skin": 0, "translation": [5.0, 0.0, 0.0]},
        {"name": "j0", "children": [3]},
        {"name": "j1", "translation": [0.0, 1.0, 0.0]}
    ]);
    j["skins"] = json!([{"joints": [2, 3]}]);
    j["scenes"] = json!([{"nodes": [0]}]);
    j["animations"] = json!([{"samplers": [{"input": t_in, "output": r_out}], "channels": [{"sampler": 0, "target": {"node": 3, "path": "rotation"}}]}]);
    let opts = ReadOptions { fps: Some(2.0), animation: None };
    let refs = find_animations(&doc, &opts).unwrap();
    assert_eq!(refs.len(), 1);
    assert_eq!(refs[0].layout, Layout::Skinned);
    let a = read_animation(&doc, &refs[0], &opts).unwrap();
    assert_eq!(a.times, vec![0.0, 0.5, 1.0]);
    // World of joint j1 at angle θ: S2 · T(0,1,0) · Rz(θ); mesh node world: S2 · T(5,0,0).
    // p' = T(-5,0,0) · S2⁻¹ · Σ w · world(j) · p.
    for (f, theta) in [0.0f64, std::f64::consts::FRAC_PI_4, std::f64::consts::FRAC_PI_2].iter().enumerate() {
        let (c, s) = (theta.cos(), theta.sin());
        let j1 = |p: [f64; 3]| [2.0 * (c * p[0] - s * p[1]), 2.0 * (s * p[0] + c * p[1] + 1.0), 2.0 * p[2]];
        let j0 = |p: [f64; 3]| [2.0 * p[0], 2.0 * p[1], 2.0 * p[2]];
        let back = |w: [f64; 3]| [w[0] / 2.0 - 5.0, w[1] / 2.0, w[2] / 2.0];
        let verts = [[1.0, 0.0, 0.0], [1.0, 1.0, 0.0], [0.0, 1.0, 0.0]];
        let (w0, w1) = (128.0 / 255.0, 127.0 / 255.0);
        let expect = [
            back(j0(verts[0])),
            back(j1(verts[1])),
            {
                let (a, b) = (j0(verts[2]), j1(verts[2]));
                back([w0 * a[0] + w1 * b[0], w0 * a[1] + w1 * b[1], w0 * a[2] + w1 * b[2]])
            },
        ];
        for (v, want) in expect.iter().enumerate() {
            let got = a.position(f, v);
            for k in 0..3 {
                assert!((got[k] as f64 - want[k]).abs() < 1e-5, "frame {f} vertex {v}: {got:?} vs {want:?}");
            }
        }
    }
    // Written back: the node loses its skin, the primitive its JOINTS/WEIGHTS.
    let mut out = doc.clone();
    write_per_frame(&mut out, &[(refs[0].clone(), a.clone())]).unwrap();
    keep(&out, "synthetic-skin.glb");
    assert!(out.json["nodes"][1].get("skin").is_none());
    assert!(out.json["meshes"][0]["primitives"][0]["attributes"].get("JOINTS_0").is_none());
    let back_refs = find_animations(&out, &ReadOptions::default()).unwrap();
    assert_eq!(back_refs.len(), 1);
    let b = read_animation(&out, &back_refs[0], &ReadOptions::default()).unwrap();
    assert_eq!(frames_bits(&b), frames_bits(&a));
}

#[test]
fn flipbook_read_and_written() {
    let mut doc = Document::from_slice(br#"{"asset":{"version":"2.0"}}"#, None, "flip.gltf").unwrap();
    let idx = u16_indices(&mut doc, &[0, 1, 2]);
    let mut meshes = Vec::new();
    let mut frames = Vec::new();
    for k in 0..3 {
        let p: Vec<f32> = [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0].iter().enumerate().map(|(i, &x)| x + (k * 3 + i) as f32 * 0.01).collect();
        let a = float_acc(&mut doc, &p, "VEC3", 3);
        meshes.push(json!({"primitives": [{"attributes": {"POSITION": a}, "indices": idx}]}));
        frames.push(p);
    }
    let t_in = float_acc(&mut doc, &[0.0, 1.0, 2.0], "SCALAR", 1);
    let mut samplers = Vec::new();
    let mut channels = Vec::new();
    for k in 0..3usize {
        let s: Vec<f32> = (0..3).flat_map(|key| if key == k { [1.0; 3] } else { [0.0; 3] }).collect();
        let out = float_acc(&mut doc, &s, "VEC3", 3);
        samplers.push(json!({"input": t_in, "output": out, "interpolation": "STEP"}));
        channels.push(json!({"sampler": k, "target": {"node": k, "path": "scale"}}));
    }
    doc.json["meshes"] = json!(meshes);
    doc.json["nodes"] = json!([{"mesh": 0}, {"mesh": 1, "scale": [0.0, 0.0, 0.0]}, {"mesh": 2, "scale": [0.0, 0.0, 0.0]}]);
    doc.json["scenes"] = json!([{"nodes": [0, 1, 2]}]);
    doc.json["animations"] = json!([{"name": "flip", "samplers": samplers, "channels": channels}]);
    let opts = ReadOptions::default();
    let refs = find_animations(&doc, &opts).unwrap();
    assert_eq!(refs.len(), 1);
    assert_eq!((refs[0].layout, refs[0].frame_count), (Layout::Flipbook, 3));
    let a = read_animation(&doc, &refs[0], &opts).unwrap();
    assert_eq!(a.positions, frames.concat());
    let mut out = doc.clone();
    write_per_frame(&mut out, &[(refs[0].clone(), a.clone())]).unwrap();
    keep(&out, "synthetic-flipbook.gltf");
    assert_eq!(out.json["meshes"].as_array().unwrap().len(), 1);
    assert!(out.json["nodes"][1].get("mesh").is_none() && out.json["nodes"][2].get("mesh").is_none());
    let back = find_animations(&out, &opts).unwrap();
    assert_eq!(back.len(), 1);
    assert_eq!(back[0].layout, Layout::PerFrameMorph);
    let b = read_animation(&out, &back[0], &opts).unwrap();
    assert_eq!(frames_bits(&b), frames_bits(&a));
    // Flipbook frames with different connectivity are an error naming the mesh.
    let mut bad = doc.clone();
    let other = u16_indices(&mut bad, &[0, 2, 1]);
    bad.json["meshes"][2]["primitives"][0]["indices"] = json!(other);
    let r = find_animations(&bad, &opts).unwrap();
    let e = read_animation(&bad, &r[0], &opts).unwrap_err().to_string();
    assert!(e.contains("meshes[2].primitives[0]") && e.contains("connectivity"), "{e}");
}

#[test]
fn rest_pose_kept_as_base_when_frame_zero_cannot_reach_the_frames() {
    // Vertex 0 sits at 1000 in frame 0 and at a small, finely resolved value in frame 1:
    // 1000 + d cannot hit it in f32, the rest pose 0 + d can. The writer must keep the
    // rest pose as base and give frame 0 a target of its own.
    let mut doc = Document::from_slice(br#"{"asset":{"version":"2.0"}}"#, None, "far.gltf").unwrap();
    let pos = float_acc(&mut doc, &[0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0], "VEC3", 3);
    let t0 = float_acc(&mut doc, &[1000.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0], "VEC3", 3);
    let t1 = float_acc(&mut doc, &[0.012_345_678, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0], "VEC3", 3);
    let input = float_acc(&mut doc, &[0.0, 1.0], "SCALAR", 1);
    let output = float_acc(&mut doc, &[1.0, 0.0, 0.0, 1.0], "SCALAR", 1);
    doc.json["meshes"] = json!([{"primitives": [{"attributes": {"POSITION": pos}, "targets": [{"POSITION": t0}, {"POSITION": t1}]}]}]);
    doc.json["nodes"] = json!([{"mesh": 0}]);
    doc.json["animations"] = json!([{"samplers": [{"input": input, "output": output, "interpolation": "STEP"}], "channels": [{"sampler": 0, "target": {"node": 0, "path": "weights"}}]}]);
    let opts = ReadOptions::default();
    let refs = find_animations(&doc, &opts).unwrap();
    let a = read_animation(&doc, &refs[0], &opts).unwrap();
    assert_eq!(a.position(1, 0)[0], 0.012_345_678);
    let mut out = doc.clone();
    write_per_frame(&mut out, &[(refs[0].clone(), a.clone())]).unwrap();
    assert_eq!(out.json["meshes"][0]["weights"].as_array().unwrap().len(), 2);
    let back = find_animations(&out, &opts).unwrap();
    let b = read_animation(&out, &back[0], &opts).unwrap();
    assert_eq!(frames_bits(&b), frames_bits(&a));
}

#[test]
fn new_document_from_a_sequence() {
    let anim = coddyac::Animation {
        vertex_count: 3,
        frame_count: 3,
        positions: (0..27).map(|i| (i as f32 * 0.37).sin()).collect(),
        triangles: vec![[0, 1, 2]],
        times: vec![0.0, 0.04, 0.08],
        source: Default::default(),
    };
    let doc = document_from_animation(&anim, "seq.glb").unwrap();
    keep(&doc, "synthetic-sequence.glb");
    let back = Document::from_slice(&doc.to_glb().unwrap(), None, "seq.glb").unwrap();
    let refs = find_animations(&back, &ReadOptions::default()).unwrap();
    assert_eq!(refs.len(), 1);
    assert_eq!(refs[0].clip_name.as_deref(), Some("frames"));
    let b = read_animation(&back, &refs[0], &ReadOptions::default()).unwrap();
    assert_eq!(frames_bits(&b), frames_bits(&anim));
    assert_eq!(b.triangles, anim.triangles);
    assert_eq!(b.times, anim.times);
}

#[test]
fn flipbook_by_node_visibility() {
    // Same flipbook, shown by KHR_node_visibility animated through KHR_animation_pointer
    // (boolean outputs as UNSIGNED_BYTE 0/1).
    let mut doc = Document::from_slice(br#"{"asset":{"version":"2.0"},"extensionsUsed":["KHR_node_visibility","KHR_animation_pointer"]}"#, None, "vis.gltf").unwrap();
    let idx = u16_indices(&mut doc, &[0, 1, 2]);
    let mut meshes = Vec::new();
    let mut frames = Vec::new();
    for k in 0..2 {
        let p: Vec<f32> = (0..9).map(|i| i as f32 * 0.1 + k as f32).collect();
        let a = float_acc(&mut doc, &p, "VEC3", 3);
        meshes.push(json!({"primitives": [{"attributes": {"POSITION": a}, "indices": idx}]}));
        frames.push(p);
    }
    let t_in = float_acc(&mut doc, &[0.0, 0.5], "SCALAR", 1);
    let v0 = doc.add_buffer_view(&[1, 0, 0, 0], None);
    let v1 = doc.add_buffer_view(&[0, 1, 0, 0], None);
    let o0 = doc.add_accessor(json!({"bufferView": v0, "componentType": 5121, "count": 2, "type": "SCALAR"}));
    let o1 = doc.add_accessor(json!({"bufferView": v1, "componentType": 5121, "count": 2, "type": "SCALAR"}));
    let ptr = |n: usize| json!({"path": "pointer", "extensions": {"KHR_animation_pointer": {"pointer": format!("/nodes/{n}/extensions/KHR_node_visibility/visible")}}});
    doc.json["meshes"] = json!(meshes);
    doc.json["nodes"] = json!([{"mesh": 0}, {"mesh": 1, "extensions": {"KHR_node_visibility": {"visible": false}}}]);
    doc.json["scenes"] = json!([{"nodes": [0, 1]}]);
    doc.json["animations"] = json!([{"name": "vis", "samplers": [
        {"input": t_in, "output": o0, "interpolation": "STEP"}, {"input": t_in, "output": o1, "interpolation": "STEP"}],
        "channels": [{"sampler": 0, "target": ptr(0)}, {"sampler": 1, "target": ptr(1)}]}]);
    let opts = ReadOptions::default();
    let refs = find_animations(&doc, &opts).unwrap();
    assert_eq!(refs.len(), 1);
    assert_eq!((refs[0].layout, refs[0].flipbook_nodes.clone()), (Layout::Flipbook, vec![0, 1]));
    let a = read_animation(&doc, &refs[0], &opts).unwrap();
    assert_eq!(a.positions, frames.concat());
    let mut out = doc.clone();
    write_per_frame(&mut out, &[(refs[0].clone(), a.clone())]).unwrap();
    let chans = out.json["animations"][0]["channels"].as_array().unwrap();
    assert!(chans.iter().all(|c| c["target"]["path"] == "weights"), "{chans:?}");
    let back = find_animations(&out, &opts).unwrap();
    let b = read_animation(&out, &back[0], &opts).unwrap();
    assert_eq!(frames_bits(&b), frames_bits(&a));
}
