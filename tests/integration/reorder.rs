//! `encode --reorder`: the vertices of each animated primitive are renumbered into the order
//! the stream codes them. The renumbered file must be the same mesh with every vertex keeping
//! all its data, decode to the plain encoding's frames moved by the same permutation, and
//! cost less (the order map becomes the identity). External tools judge the files.

use crate::support;

use coddyac::codec::order::{coding_order, inverse, permute};
use coddyac::codec::{Params, Quality};
use coddyac::deblock::DeblockParams;
use coddyac::gltf::{find_animations, read_accessor_f32, read_animation, AnimationRef, Document, ReadOptions};
use coddyac::pipeline::{self, DeblockMode, ItemReport, Loaded};
use coddyac::Animation;
use serde_json::{json, Value};
use std::path::Path;

fn read_all(path: &Path) -> Vec<(AnimationRef, Animation)> {
    let doc = Document::load(path).unwrap_or_else(|e| panic!("reload {}: {e}", path.display()));
    let opts = ReadOptions::default();
    find_animations(&doc, &opts)
        .unwrap()
        .into_iter()
        .map(|r| {
            let a = read_animation(&doc, &r, &opts).unwrap();
            (r, a)
        })
        .collect()
}

fn bits(p: &[f32]) -> Vec<u32> {
    p.iter().map(|x| x.to_bits()).collect()
}

/// The triangles as a sorted list of position triples (frame `f`, bitwise, each rotated so its
/// smallest corner comes first, orientation kept): equal lists mean the same mesh whatever the
/// vertex numbering and triangle order.
fn triangle_set(a: &Animation, f: usize) -> Vec<[[u32; 3]; 3]> {
    let p = |i: u32| {
        let q = a.position(f, i as usize);
        [q[0].to_bits(), q[1].to_bits(), q[2].to_bits()]
    };
    let mut out: Vec<[[u32; 3]; 3]> = a
        .triangles
        .iter()
        .map(|t| {
            let c = t.map(p);
            let r = (0..3).min_by_key(|&r| c[r]).unwrap();
            [c[r], c[(r + 1) % 3], c[(r + 2) % 3]]
        })
        .collect();
    out.sort_unstable();
    out
}

/// Encodes, saves, reloads, decodes with `mode`, saves the decoded file; returns the reports,
/// the compressed and the decoded paths.
fn encode_decode(loaded: &Loaded, params: &Params, dir: &Path, tag: &str, mode: DeblockMode) -> (Vec<ItemReport>, std::path::PathBuf, std::path::PathBuf) {
    let (doc, reports) = pipeline::encode(loaded, params, tag).unwrap_or_else(|e| panic!("{tag}: encode: {e}"));
    let cpath = dir.join(format!("{tag}.cdy.glb"));
    doc.save(&cpath).unwrap();
    let compressed = Document::load(&cpath).unwrap();
    let (decoded, _) = pipeline::decode(&compressed, Some(mode), &DeblockParams::default()).unwrap();
    let dpath = dir.join(format!("{tag}.glb"));
    decoded.save(&dpath).unwrap();
    (reports, cpath, dpath)
}

fn check_valid(path: &Path, what: &str) {
    let r = support::validator(path);
    assert!(r.fatal.is_none(), "{what}: validator: {:?}", r.fatal);
    assert_eq!(r.errors, 0, "{what}: validator errors:\n{}", r.error_summary());
}

// ---------------------------------------------------------------------------------------------
// Real data
// ---------------------------------------------------------------------------------------------

#[test]
fn horse_gallop_reordered_is_the_same_animation_and_smaller() {
    let Some(input) = support::shared_file("horse-gallop/horse-gallop.glb") else { return };
    let dir = support::tempdir();
    let loaded = pipeline::load(&input, &ReadOptions::default()).unwrap();
    assert_eq!(loaded.items.len(), 1);
    let original = &loaded.items[0].1;
    let order = coding_order(original).unwrap();
    let inv = inverse(&order).expect("a permutation");
    assert_ne!(order, (0..original.vertex_count as u32).collect::<Vec<_>>(), "the input is not in coding order already");

    // The renumbered input: the document reads back as the permuted animation, the same mesh.
    let reordered = pipeline::reorder_vertices(&loaded, "horse").unwrap();
    let r = &reordered.items[0].1;
    assert_eq!(r, &permute(original, &order).unwrap());
    let reread = read_animation(&reordered.doc, &reordered.items[0].0, &ReadOptions::default()).unwrap();
    assert_eq!(bits(&reread.positions), bits(&r.positions), "the reordered document holds the reordered frames");
    assert_eq!(reread.triangles, r.triangles);
    for f in [0, original.frame_count - 1] {
        assert_eq!(triangle_set(&reread, f), triangle_set(original, f), "frame {f}: not the same mesh");
    }
    // Renumbering is idempotent: the reordered input is in coding order.
    assert_eq!(coding_order(r).unwrap(), (0..r.vertex_count as u32).collect::<Vec<_>>());

    let plain_params = Params::preset(Quality::Medium);
    let reorder_params = Params { reorder_vertices: true, ..plain_params.clone() };
    let (plain, _, plain_dec) = encode_decode(&loaded, &plain_params, dir.path(), "plain", DeblockMode::Off);
    let (reo, reo_c, reo_dec) = encode_decode(&loaded, &reorder_params, dir.path(), "reordered", DeblockMode::Off);
    check_valid(&reo_c, "compressed, reordered");
    check_valid(&reo_dec, "decoded, reordered");
    if let Err(e) = support::try_tinygltf_frames(&reo_c) {
        panic!("tinygltf refuses the reordered compressed file: {e}");
    }

    // Decoded frames: the plain encoding's, moved by the permutation, bit for bit (the traversal,
    // hence the coded geometry, is the same).
    let (a, b) = (&read_all(&plain_dec)[0].1, &read_all(&reo_dec)[0].1);
    assert_eq!(a.frame_count, b.frame_count);
    for f in 0..a.frame_count {
        for (new, &old) in order.iter().enumerate() {
            assert_eq!(bits(&b.position(f, new)), bits(&a.position(f, old as usize)), "frame {f}, vertex {new} (was {old})");
        }
    }
    let moved: Vec<[u32; 3]> = a.triangles.iter().map(|t| t.map(|i| inv[i as usize])).collect();
    let (mut x, mut y) = (moved.clone(), b.triangles.clone());
    x.sort_unstable();
    y.sort_unstable();
    assert_eq!(x, y, "the decoded triangles are the plain ones renumbered");
    assert_eq!(triangle_set(b, 7), triangle_set(a, 7));

    // tinygltf reads the decoded file: the same frames as ours.
    let tiny = support::tinygltf_frames(&reo_dec);
    let t = tiny.iter().find(|t| t.mesh == 0 && t.primitive == 0).expect("tinygltf record");
    assert_eq!(bits(&t.positions), bits(&b.positions), "tinygltf frames");

    // The order map is the identity: connectivity falls to what the triangles cost (under
    // 2 bits per triangle; Edgebreaker's bound is about 3.7), every other section is unchanged.
    let (p, q) = (&plain[0].sections, &reo[0].sections);
    println!("horse-gallop stream bytes: plain {} (connectivity {}), reordered {} (connectivity {})", plain[0].stream_bytes, p.connectivity, reo[0].stream_bytes, q.connectivity);
    assert!(q.connectivity * 8 < 2 * original.triangles.len(), "{} B for {} triangles", q.connectivity, original.triangles.len());
    assert!(q.connectivity < p.connectivity);
    assert_eq!((q.labels, q.basis, q.features, q.deblock), (p.labels, p.basis, p.features, p.deblock));
    let (s0, s1) = (plain[0].plain.sted, reo[0].plain.sted);
    assert!((s0 - s1).abs() <= 1e-12 * s0, "the same error: STED {s0} and {s1}");
}

// ---------------------------------------------------------------------------------------------
// A synthetic document: every kind of vertex attribute stays with its vertex
// ---------------------------------------------------------------------------------------------

const FRAMES: usize = 6;
const NX: usize = 8;
const NY: usize = 6;
const V: usize = NX * NY;

/// Grid vertex g is stored at slot(g): a scramble, so that the coding order differs.
fn slot(g: usize) -> usize {
    (g * 11 + 5) % V
}

/// Per slot (stored vertex): frames of positions, and its normal, uv, colour and custom value.
struct Grid {
    pos: Vec<f32>,
    normal: Vec<f32>,
    uv: Vec<f32>,
    color: Vec<u8>,
    custom: Vec<u16>,
    indices: Vec<u16>,
}

fn grid() -> Grid {
    let mut g = Grid { pos: vec![0.0; FRAMES * V * 3], normal: vec![0.0; V * 3], uv: vec![0.0; V * 2], color: vec![0; V * 3], custom: vec![0; V], indices: Vec::new() };
    for f in 0..FRAMES {
        for k in 0..V {
            let (x, y) = ((k % NX) as f32 / (NX - 1) as f32, (k / NX) as f32 / (NY - 1) as f32);
            let z = 0.2 * (5.0 * x + f as f32 * 0.7).sin() * (1.0 + y);
            g.pos[(f * V + slot(k)) * 3..][..3].copy_from_slice(&[x, y, z]);
        }
    }
    for k in 0..V {
        let s = slot(k);
        let (x, y) = ((k % NX) as f32, (k / NX) as f32);
        let n = [x * 0.1, 1.0, y * -0.1];
        let l = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
        g.normal[s * 3..][..3].copy_from_slice(&n.map(|c| c / l));
        g.uv[s * 2..][..2].copy_from_slice(&[x / 8.0, 1.0 - y / 8.0]);
        g.color[s * 3..][..3].copy_from_slice(&[(k * 5) as u8, (255 - k) as u8, (k * 3 % 256) as u8]);
        g.custom[s] = 1000 + 7 * k as u16;
    }
    for j in 0..NY - 1 {
        for i in 0..NX - 1 {
            let a = j * NX + i;
            let q = [a, a + 1, a + NX + 1, a + NX].map(|k| slot(k) as u16);
            g.indices.extend_from_slice(&[q[0], q[1], q[2], q[0], q[2], q[3]]);
        }
    }
    g
}

/// One animated, textured primitive (per-frame morph targets with POSITION and NORMAL deltas;
/// NORMAL, TEXCOORD_0, COLOR_0 as normalised u8 with a stride, a custom u16 `_ID`), and a
/// static mesh with its own accessors, or sharing the UVs when `share_uvs`.
fn synthetic(share_uvs: bool) -> Document {
    let g = grid();
    let mut b = support::GlbBuilder::default();
    let base = &g.pos[..V * 3];
    let p = b.floats(base, "VEC3", 3, Some(34962), true);
    let n = b.floats(&g.normal, "VEC3", 3, Some(34962), true);
    let uv = b.floats(&g.uv, "VEC2", 2, Some(34962), true);
    let padded: Vec<u8> = g.color.chunks(3).flat_map(|c| [c[0], c[1], c[2], 0]).collect();
    let cv = b.view(&padded, Some(34962), Some(4));
    let color = b.accessor(json!({"bufferView": cv, "componentType": 5121, "normalized": true, "count": V, "type": "VEC3"}));
    let ids: Vec<u8> = g.custom.iter().flat_map(|c| [c.to_le_bytes()[0], c.to_le_bytes()[1], 0, 0]).collect();
    let iv = b.view(&ids, Some(34962), Some(4));
    let id = b.accessor(json!({"bufferView": iv, "componentType": 5123, "count": V, "type": "SCALAR"}));
    let ib: Vec<u8> = g.indices.iter().flat_map(|x| x.to_le_bytes()).collect();
    let ivw = b.view(&ib, Some(34963), None);
    let idx = b.accessor(json!({"bufferView": ivw, "componentType": 5123, "count": g.indices.len(), "type": "SCALAR"}));
    let targets: Vec<Value> = (1..FRAMES)
        .map(|f| {
            let d: Vec<f32> = g.pos[f * V * 3..(f + 1) * V * 3].iter().zip(base).map(|(x, b)| x - b).collect();
            let dn: Vec<f32> = g.normal.iter().map(|x| x * 0.01 * f as f32).collect();
            json!({"POSITION": b.floats(&d, "VEC3", 3, Some(34962), true), "NORMAL": b.floats(&dn, "VEC3", 3, Some(34962), true)})
        })
        .collect();
    let still_pos = b.floats(&[0.0, 0.0, 5.0, 1.0, 0.0, 5.0, 0.0, 1.0, 5.0], "VEC3", 3, Some(34962), true);
    let still_uv = b.floats(&[0.0, 0.0, 1.0, 0.0, 0.0, 1.0], "VEC2", 2, Some(34962), true);
    let times: Vec<f32> = (0..FRAMES).map(|f| f as f32 / 24.0).collect();
    let time_acc = b.floats(&times, "SCALAR", 1, None, true);
    let mut w = vec![0f32; FRAMES * (FRAMES - 1)];
    for f in 1..FRAMES {
        w[f * (FRAMES - 1) + f - 1] = 1.0;
    }
    let w_acc = b.floats(&w, "SCALAR", 1, None, true);
    let img = b.view(&support::png_2x2(), None, None);
    let still_prim = if share_uvs {
        // Shares the animated primitive's UV accessor: a soup of V vertices of its own.
        let soup: Vec<f32> = base.chunks(3).flat_map(|q| [q[0], q[1], q[2] + 5.0]).collect();
        json!({"attributes": {"POSITION": b.floats(&soup, "VEC3", 3, Some(34962), true), "TEXCOORD_0": uv}, "material": 0})
    } else {
        json!({"attributes": {"POSITION": still_pos, "TEXCOORD_0": still_uv}, "material": 0})
    };
    let json = json!({
        "asset": {"version": "2.0", "generator": "coddyac reorder test"},
        "scene": 0,
        "scenes": [{"nodes": [0, 1]}],
        "nodes": [{"name": "wave", "mesh": 0}, {"name": "still", "mesh": 1}],
        "meshes": [
            {"name": "wave", "weights": vec![0.0; FRAMES - 1], "primitives": [
                {"attributes": {"POSITION": p, "NORMAL": n, "TEXCOORD_0": uv, "COLOR_0": color, "_ID": id}, "indices": idx,
                 "material": 0, "mode": 4, "targets": targets, "extras": {"kept": true}}]},
            {"name": "still", "primitives": [still_prim]}
        ],
        "materials": [{"name": "textured", "pbrMetallicRoughness": {"baseColorTexture": {"index": 0}}}],
        "textures": [{"source": 0}],
        "images": [{"mimeType": "image/png", "bufferView": img}],
        "animations": [{"name": "wave", "channels": [{"sampler": 0, "target": {"node": 0, "path": "weights"}}],
                        "samplers": [{"input": time_acc, "output": w_acc, "interpolation": "STEP"}]}],
        "accessors": b.accessors,
        "bufferViews": b.views,
        "buffers": [{"byteLength": b.bin.len()}],
    });
    Document::new(json, vec![b.bin], "synthetic.glb", true)
}

fn attribute(doc: &Document, name: &str) -> Vec<f32> {
    let i = doc.json["meshes"][0]["primitives"][0]["attributes"][name].as_u64().unwrap_or_else(|| panic!("{name} missing")) as usize;
    read_accessor_f32(doc, i).unwrap().values
}

/// (position of `frame`, normal, uv, colour, id) of each vertex, as bits.
fn tuples(doc: &Document, positions: &[f32]) -> Vec<Vec<u32>> {
    let (n, uv, c, id) = (attribute(doc, "NORMAL"), attribute(doc, "TEXCOORD_0"), attribute(doc, "COLOR_0"), attribute(doc, "_ID"));
    (0..V)
        .map(|i| {
            [&positions[i * 3..i * 3 + 3], &n[i * 3..i * 3 + 3], &uv[i * 2..i * 2 + 2], &c[i * 3..i * 3 + 3], &id[i..i + 1]]
                .concat()
                .iter()
                .map(|x| x.to_bits())
                .collect()
        })
        .collect()
}

fn small_params(reorder: bool) -> Params {
    Params { clusters: 3, reorder_vertices: reorder, ..Params::preset(Quality::High) }
}

#[test]
fn synthetic_attributes_stay_with_their_vertices() {
    let dir = support::tempdir();
    let input = dir.path().join("synthetic.glb");
    synthetic(false).save(&input).unwrap();
    check_valid(&input, "the test's own input");
    let src = Document::load(&input).unwrap();
    let loaded = pipeline::load(&input, &ReadOptions::default()).unwrap();
    assert_eq!(loaded.items.len(), 1);
    let order = coding_order(&loaded.items[0].1).unwrap();
    assert_ne!(order, (0..V as u32).collect::<Vec<_>>());

    // The renumbered input: every vertex keeps its whole tuple, and the tuples are the same
    // multiset; the morph targets moved with them; the mesh is the same.
    let reordered = pipeline::reorder_vertices(&loaded, "synthetic.glb").unwrap();
    let rd = &reordered.doc;
    // The CLI's path, which renumbers the input in its place, gives the same input.
    let again = pipeline::load(&input, &ReadOptions::default()).unwrap();
    let in_place = pipeline::into_coding_order(again, "synthetic.glb").unwrap();
    assert!(in_place.doc == reordered.doc && in_place.items == reordered.items, "renumbered in place differs");
    let (t_src, t_new) = (tuples(&src, &attribute(&src, "POSITION")), tuples(rd, &attribute(rd, "POSITION")));
    for (new, &old) in order.iter().enumerate() {
        assert_eq!(t_new[new], t_src[old as usize], "vertex {new} (was {old})");
    }
    let (mut a, mut b) = (t_src.clone(), t_new.clone());
    a.sort();
    b.sort();
    assert_eq!(a, b);
    let target = |doc: &Document, t: usize, k: &str| {
        let i = doc.json["meshes"][0]["primitives"][0]["targets"][t][k].as_u64().unwrap() as usize;
        read_accessor_f32(doc, i).unwrap().values
    };
    for t in 0..FRAMES - 1 {
        for k in ["POSITION", "NORMAL"] {
            let (s, r) = (target(&src, t, k), target(rd, t, k));
            for (new, &old) in order.iter().enumerate() {
                assert_eq!(bits(&r[new * 3..new * 3 + 3]), bits(&s[old as usize * 3..old as usize * 3 + 3]), "target {t} {k} vertex {new}");
            }
        }
    }
    let reread = read_animation(rd, &reordered.items[0].0, &ReadOptions::default()).unwrap();
    for f in 0..FRAMES {
        assert_eq!(triangle_set(&reread, f), triangle_set(&loaded.items[0].1, f), "frame {f}");
    }
    // Nothing else changed: the static mesh, materials, images, animations, the primitive's extras.
    for key in ["materials", "textures", "images", "animations", "nodes", "scenes"] {
        assert_eq!(rd.json[key], src.json[key], "{key}");
    }
    assert_eq!(rd.json["meshes"][1], src.json["meshes"][1]);
    assert_eq!(rd.json["meshes"][0]["primitives"][0]["extras"], json!({"kept": true}));
    assert_eq!(rd.json["meshes"][0]["primitives"][0]["material"], json!(0));

    // Encoded with --reorder, decoded: the attributes are those of the renumbered input, the
    // frames those of the plain encoding moved by the permutation.
    let (_, plain_c, plain_d) = encode_decode(&loaded, &small_params(false), dir.path(), "plain", DeblockMode::Off);
    let (reports, reo_c, reo_d) = encode_decode(&loaded, &small_params(true), dir.path(), "reordered", DeblockMode::Off);
    let _ = plain_c;
    check_valid(&reo_c, "compressed, reordered");
    check_valid(&reo_d, "decoded, reordered");
    let (dp, dr) = (Document::load(&plain_d).unwrap(), Document::load(&reo_d).unwrap());
    let (fp, fr) = (&read_all(&plain_d)[0].1, &read_all(&reo_d)[0].1);
    let (tp, tr) = (tuples(&dp, fp.frame(3)), tuples(&dr, fr.frame(3)));
    for (new, &old) in order.iter().enumerate() {
        assert_eq!(tr[new], tp[old as usize], "decoded vertex {new} (was {old}): position of frame 3, normal, uv, colour, id");
        assert_eq!(tr[new][3..], t_src[old as usize][3..], "decoded vertex {new}: attributes of the input vertex {old}");
    }
    let image = |d: &Document| d.buffer_view_bytes(d.json["images"][0]["bufferView"].as_u64().unwrap() as usize).unwrap().to_vec();
    assert_eq!(image(&dr), support::png_2x2(), "the texture stays");
    assert_eq!(image(&src), support::png_2x2());
    assert_eq!(dr.json["meshes"][0]["primitives"][0]["material"], json!(0));
    let tiny = support::tinygltf_frames(&reo_d);
    let t = tiny.iter().find(|t| t.mesh == 0 && t.primitive == 0).expect("tinygltf record");
    assert_eq!(bits(&t.positions), bits(&fr.positions), "tinygltf frames of the decoded file");

    // The CLI flag does the same (same stream bytes as the library call).
    let out = dir.path().join("cli.cdy.glb");
    let st = std::process::Command::new(env!("CARGO_BIN_EXE_coddyac"))
        .args(["encode", input.to_str().unwrap(), "-o", out.to_str().unwrap(), "--quality", "high", "--clusters", "3", "--reorder", "--json"])
        .output()
        .unwrap();
    assert!(st.status.success(), "{}", String::from_utf8_lossy(&st.stderr));
    let report: Value = serde_json::from_slice(&st.stdout).unwrap();
    assert_eq!(report["files"][0]["items"][0]["stream_bytes"], json!(reports[0].stream_bytes));
    assert_eq!(report["files"][0]["params"]["reorder_vertices"], json!(true));
}

#[test]
fn shared_accessors_and_unindexed_strips_are_refused() {
    let dir = support::tempdir();
    let input = dir.path().join("shared.glb");
    synthetic(true).save(&input).unwrap();
    let loaded = pipeline::load(&input, &ReadOptions::default()).unwrap();
    let e = pipeline::reorder_vertices(&loaded, "shared.glb").err().expect("a shared accessor must be refused").to_string();
    assert!(e.contains("meshes[0].primitives[0]") && e.contains("also used by meshes[1].primitives[0]"), "{e}");
    // The encode path refuses too, and plain encoding still works.
    assert!(pipeline::encode(&loaded, &small_params(true), "shared.glb").is_err());
    assert!(pipeline::encode(&loaded, &small_params(false), "shared.glb").is_ok());

    let mut doc = synthetic(false);
    doc.json["meshes"][1]["primitives"][0]["mode"] = json!(5);
    let before = doc.clone();
    let e = coddyac::gltf::reorder::reorder_primitive(&mut doc, 1, 0, &[2, 0, 1]).unwrap_err().to_string();
    assert!(e.contains("meshes[1].primitives[0]") && e.contains("without indices"), "{e}");
    assert_eq!(doc, before, "a refusal changes nothing");
    let e = coddyac::gltf::reorder::reorder_primitive(&mut doc, 1, 0, &[0, 0, 1]).unwrap_err().to_string();
    assert!(e.contains("not a permutation"), "{e}");
}

#[test]
fn unindexed_triangles_get_indices() {
    let mut doc = synthetic(false);
    // meshes[1] is one non-indexed triangle with its own POSITION and TEXCOORD_0.
    let pos_before = read_accessor_f32(&doc, doc.json["meshes"][1]["primitives"][0]["attributes"]["POSITION"].as_u64().unwrap() as usize).unwrap().values;
    coddyac::gltf::reorder::reorder_primitive(&mut doc, 1, 0, &[2, 0, 1]).unwrap();
    let prim = doc.json["meshes"][1]["primitives"][0].clone();
    let pos = read_accessor_f32(&doc, prim["attributes"]["POSITION"].as_u64().unwrap() as usize).unwrap().values;
    let idx = coddyac::gltf::read_accessor_u32(&doc, prim["indices"].as_u64().expect("indices added") as usize).unwrap().values;
    let corner = |p: &[f32], i: u32| bits(&p[i as usize * 3..i as usize * 3 + 3]);
    // The triangle's corners, in order, are the same positions as before.
    for (k, &i) in idx.iter().enumerate() {
        assert_eq!(corner(&pos, i), corner(&pos_before, k as u32), "corner {k}");
    }
    let dir = support::tempdir();
    let path = dir.path().join("indexed.glb");
    doc.compact().unwrap();
    doc.save(&path).unwrap();
    check_valid(&path, "after adding indices");
}
