//! Bad inputs give errors naming the file and the JSON path, never panics.

use coddyac::gltf::{find_animations, read_animation, write_per_frame, Document, ReadOptions};
use serde_json::json;
use std::path::PathBuf;

fn f32_bytes(v: &[f32]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

/// A small per-frame document: a triangle, 3 frames (2 one-hot STEP targets).
fn small() -> Document {
    let mut doc = Document::from_slice(br#"{"asset":{"version":"2.0"}}"#, None, "small.glb").unwrap();
    let iv = doc.add_buffer_view(&[0, 0, 1, 0, 2, 0, 0, 0], Some(34963));
    let idx = doc.add_accessor(json!({"bufferView": iv, "componentType": 5123, "count": 3, "type": "SCALAR"}));
    let pv = doc.add_buffer_view(&f32_bytes(&[0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0]), Some(34962));
    let pos = doc.add_accessor(json!({"bufferView": pv, "componentType": 5126, "count": 3, "type": "VEC3", "min": [0.0, 0.0, 0.0], "max": [1.0, 1.0, 0.0]}));
    let dv = doc.add_buffer_view(&f32_bytes(&[0.1; 18]), Some(34962));
    let t0 = doc.add_accessor(json!({"bufferView": dv, "componentType": 5126, "count": 3, "type": "VEC3"}));
    let t1 = doc.add_accessor(json!({"bufferView": dv, "byteOffset": 36, "componentType": 5126, "count": 3, "type": "VEC3"}));
    let inv = doc.add_buffer_view(&f32_bytes(&[0.0, 1.0 / 30.0, 2.0 / 30.0]), None);
    let input = doc.add_accessor(json!({"bufferView": inv, "componentType": 5126, "count": 3, "type": "SCALAR"}));
    let ov = doc.add_buffer_view(&f32_bytes(&[0.0, 0.0, 1.0, 0.0, 0.0, 1.0]), None);
    let output = doc.add_accessor(json!({"bufferView": ov, "componentType": 5126, "count": 6, "type": "SCALAR"}));
    doc.json["meshes"] = json!([{"primitives": [{"attributes": {"POSITION": pos}, "indices": idx, "targets": [{"POSITION": t0}, {"POSITION": t1}]}]}]);
    doc.json["nodes"] = json!([{"mesh": 0}]);
    doc.json["animations"] = json!([{"samplers": [{"input": input, "output": output, "interpolation": "STEP"}], "channels": [{"sampler": 0, "target": {"node": 0, "path": "weights"}}]}]);
    doc
}

/// find + read everything; the first error as text.
fn read_all(doc: &Document) -> Result<usize, String> {
    let opts = ReadOptions::default();
    let refs = find_animations(doc, &opts).map_err(|e| e.to_string())?;
    for r in &refs {
        read_animation(doc, r, &opts).map_err(|e| e.to_string())?;
    }
    Ok(refs.len())
}

fn reparse(doc: &Document) -> Document {
    Document::from_slice(&doc.to_glb().unwrap(), None, "small.glb").unwrap()
}

#[test]
fn the_small_document_is_fine() {
    let doc = reparse(&small());
    assert_eq!(read_all(&doc), Ok(1));
}

#[test]
fn lines_mode_is_refused_with_its_path() {
    let mut doc = small();
    doc.json["meshes"][0]["primitives"][0]["mode"] = json!(1);
    let e = read_all(&reparse(&doc)).unwrap_err();
    assert!(e.contains("small.glb: meshes[0].primitives[0]: mode TRIANGLES required, found LINES"), "{e}");
}

#[test]
fn accessor_out_of_range() {
    let mut doc = small();
    doc.json["accessors"][2]["bufferView"] = json!(12);
    let e = read_all(&reparse(&doc)).unwrap_err();
    assert!(e.contains("meshes[0].primitives[0].targets[0].POSITION") && e.contains("accessors[2]: bufferView 12 out of range (5 bufferViews)"), "{e}");
    let mut doc = small();
    doc.json["accessors"][2]["count"] = json!(1000);
    let e = read_all(&reparse(&doc)).unwrap_err();
    assert!(e.contains("accessors[2]: reads bytes 0..12000 past the end of bufferViews[2] (72 bytes)"), "{e}");
    let mut doc = small();
    doc.json["meshes"][0]["primitives"][0]["indices"] = json!(99);
    let e = read_all(&reparse(&doc)).unwrap_err();
    assert!(e.contains("meshes[0].primitives[0].indices") && e.contains("accessor 99 out of range"), "{e}");
}

#[test]
fn nan_in_positions() {
    let mut doc = small();
    let pv = doc.add_buffer_view(&f32_bytes(&[0.0, 0.0, 0.0, f32::NAN, 0.0, 0.0, 0.0, 1.0, 0.0]), None);
    doc.json["accessors"][1]["bufferView"] = json!(pv);
    let e = read_all(&reparse(&doc)).unwrap_err();
    assert!(e.contains("meshes[0].primitives[0].attributes.POSITION: accessors[1]: element 1 component 0 is not finite"), "{e}");
}

/// A morph target is read when a frame first needs it, and one that no frame needs after the
/// frames: a bad target is named whichever it is.
#[test]
fn bad_targets_are_named_whether_or_not_a_frame_uses_them() {
    // Target 0 used by frame 1 only (weights 0 0, 1 0, 0 1), then by no frame (0 0, 0 1, 0 1).
    let unused = |doc: &mut Document| {
        let ov = doc.add_buffer_view(&f32_bytes(&[0.0, 0.0, 0.0, 1.0, 0.0, 1.0]), None);
        doc.json["accessors"][5]["bufferView"] = json!(ov);
    };
    for target_used in [true, false] {
        let mut doc = small();
        if !target_used {
            unused(&mut doc);
        }
        let nan = doc.add_buffer_view(&f32_bytes(&[0.1, 0.1, 0.1, 0.1, f32::NAN, 0.1, 0.1, 0.1, 0.1]), None);
        doc.json["accessors"][2]["bufferView"] = json!(nan);
        let e = read_all(&reparse(&doc)).unwrap_err();
        assert!(e.contains("meshes[0].primitives[0].targets[0].POSITION: accessors[2]: element 1 component 1 is not finite"), "{e}");

        let mut doc = small();
        if !target_used {
            unused(&mut doc);
        }
        doc.json["accessors"][2]["count"] = json!(2);
        let e = read_all(&reparse(&doc)).unwrap_err();
        assert!(e.contains("meshes[0].primitives[0].targets[0]: POSITION has 2 elements, the primitive has 3 vertices"), "{e}");
    }
    let mut doc = small();
    unused(&mut doc);
    assert_eq!(read_all(&reparse(&doc)), Ok(1), "an unused target that is fine");
}

#[test]
fn truncated_glb_and_every_prefix() {
    let bytes = small().to_glb().unwrap();
    let e = Document::from_slice(&bytes[..bytes.len() - 10], None, "cut.glb").unwrap_err().to_string();
    assert!(e.contains("cut.glb") && e.contains("truncated"), "{e}");
    let mut ok = 0;
    for cut in 0..bytes.len() {
        if let Ok(doc) = Document::from_slice(&bytes[..cut], None, "cut.glb") {
            // A prefix can only parse if nothing it needs was cut; whatever it is, no panic.
            let _ = read_all(&doc);
            ok += 1;
        }
    }
    assert_eq!(ok, 0, "no strict prefix of a GLB is a complete GLB");
    // Corrupting single bytes of the JSON chunk must not panic either.
    let json_len = u32::from_le_bytes([bytes[12], bytes[13], bytes[14], bytes[15]]) as usize;
    for at in 20..20 + json_len {
        for b in [b'0', b'9', b'-', b'"'] {
            let mut m = bytes.clone();
            m[at] = b;
            if let Ok(doc) = Document::from_slice(&m, None, "mut.glb") {
                let _ = read_all(&doc);
                if let Ok(refs) = find_animations(&doc, &ReadOptions::default()) {
                    let items: Vec<_> = refs.iter().filter_map(|r| read_animation(&doc, r, &ReadOptions::default()).ok().map(|a| (r.clone(), a))).collect();
                    let mut out = doc.clone();
                    let _ = write_per_frame(&mut out, &items);
                }
            }
        }
    }
}

#[test]
fn missing_external_buffer() {
    let dir: PathBuf = std::env::temp_dir().join(format!("coddyac-gltf-err-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let mut doc = small();
    doc.json["buffers"][0]["uri"] = json!("nothere.bin");
    let path = dir.join("external.gltf");
    std::fs::write(&path, serde_json::to_vec(&doc.json).unwrap()).unwrap();
    let e = Document::load(&path).unwrap_err().to_string();
    assert!(e.contains("external.gltf: buffers[0]: missing buffer") && e.contains("nothere.bin"), "{e}");
    // Present beside the document, it loads.
    std::fs::write(dir.join("nothere.bin"), &doc.buffers[0]).unwrap();
    let loaded = Document::load(&path).unwrap();
    assert_eq!(read_all(&loaded), Ok(1));
    // Saving over the input is refused.
    let e = loaded.save(&path).unwrap_err().to_string();
    assert!(e.contains("refusing"), "{e}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn other_bad_shapes() {
    // Weights output that does not fit the target count.
    let mut doc = small();
    doc.json["meshes"][0]["primitives"][0]["targets"] = json!([{"POSITION": 2}]);
    let e = read_all(&reparse(&doc)).unwrap_err();
    assert!(e.contains("meshes[0]") && e.contains("1 morph targets"), "{e}");
    // Decreasing key times.
    let mut doc = small();
    let inv = doc.add_buffer_view(&f32_bytes(&[0.0, 2.0, 1.0]), None);
    doc.json["accessors"][4]["bufferView"] = json!(inv);
    let e = read_all(&reparse(&doc)).unwrap_err();
    assert!(e.contains("animations[0].samplers[0].input") && e.contains("strictly increase"), "{e}");
    // Index past the vertex count.
    let mut doc = small();
    let iv = doc.add_buffer_view(&[0, 0, 1, 0, 7, 0, 0, 0], None);
    doc.json["accessors"][0]["bufferView"] = json!(iv);
    let e = read_all(&reparse(&doc)).unwrap_err();
    assert!(e.contains("meshes[0].primitives[0].indices") && e.contains("index 7"), "{e}");
    // Node cycle.
    let mut doc = small();
    doc.json["nodes"] = json!([{"mesh": 0, "children": [1]}, {"children": [0]}]);
    let e = read_all(&reparse(&doc)).unwrap_err();
    assert!(e.contains("cycle") || e.contains("more than one parent"), "{e}");
    // Writer: frames whose vertex count does not match the primitive.
    let doc = small();
    let refs = find_animations(&doc, &ReadOptions::default()).unwrap();
    let mut a = read_animation(&doc, &refs[0], &ReadOptions::default()).unwrap();
    a.vertex_count = 1;
    a.positions.truncate(3 * a.frame_count);
    a.triangles.clear();
    let mut out = doc.clone();
    let e = write_per_frame(&mut out, &[(refs[0].clone(), a)]).unwrap_err().to_string();
    assert!(e.contains("meshes[0].primitives[0]") && e.contains("1 vertices"), "{e}");
}
