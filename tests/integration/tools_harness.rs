//! Tests of the external-tools harness itself: the Khronos validator and the tinygltf checker
//! must judge real files correctly before other tests rely on their verdicts.
use crate::support;

use base64::Engine as _;
use serde_json::json;
use std::path::Path;
use support::{TinyError, TinyPrimitive};

// ---------------------------------------------------------------------------------------------
// A small glTF written here, so these tests run without the shared data.
// ---------------------------------------------------------------------------------------------

/// Accumulates a binary buffer and its bufferViews (4-byte aligned, as accessors need).
#[derive(Default)]
struct BufferBuilder {
    bytes: Vec<u8>,
    views: Vec<serde_json::Value>,
}

impl BufferBuilder {
    fn view(&mut self, data: &[u8]) -> usize {
        while self.bytes.len() % 4 != 0 {
            self.bytes.push(0);
        }
        self.views
            .push(json!({"buffer": 0, "byteOffset": self.bytes.len(), "byteLength": data.len()}));
        self.bytes.extend_from_slice(data);
        self.views.len() - 1
    }
}

fn f32_bytes(v: &[f32]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

const BASE: [[f32; 3]; 4] = [
    [0.0, 0.0, 0.0],
    [1.0, 0.0, 0.0],
    [1.0, 1.0, 0.0],
    [0.0, 1.0, 0.0],
];
const TARGET0: [[f32; 3]; 4] = [
    [0.5, 0.0, 0.0],
    [0.0, 0.25, 0.0],
    [0.0, 0.0, 1.0],
    [-1.0, -1.0, -1.0],
];
/// Target 1 is sparse (no bufferView): only vertices 1 and 3 move.
const TARGET1_SPARSE: [(usize, [f32; 3]); 2] = [(1, [0.0, 0.0, 2.0]), (3, [3.0, 0.0, 0.0])];
/// Animation 0 (CUBICSPLINE): per key [in-tangents, values, out-tangents] for 2 targets. The
/// tangents are large so that reading the wrong element is obvious.
const CUBIC_TIMES: [f32; 2] = [0.0, 1.0];
const CUBIC_OUT: [f32; 12] = [9.0, 9.0, 0.5, 0.25, 7.0, 7.0, 8.0, 8.0, 1.0, 0.0, 6.0, 6.0];
const CUBIC_VALUES: [[f32; 2]; 2] = [[0.5, 0.25], [1.0, 0.0]];
/// Animation 1 (LINEAR) with normalised unsigned-byte weights.
const LINEAR_TIMES: [f32; 3] = [0.0, 0.5, 1.0];
const LINEAR_OUT_U8: [u8; 6] = [255, 0, 0, 255, 51, 102];
/// Mesh 1 shares the geometry and is not animated: its default weights apply.
const STATIC_WEIGHTS: [f32; 2] = [0.5, 0.5];

fn target1() -> [[f32; 3]; 4] {
    let mut t = [[0.0; 3]; 4];
    for (v, d) in TARGET1_SPARSE {
        t[v] = d;
    }
    t
}

/// A valid glTF exercising what the checker must handle: a dense and a sparse morph target,
/// CUBICSPLINE and LINEAR samplers, normalised integer weights, default weights.
fn morph_gltf() -> serde_json::Value {
    let mut b = BufferBuilder::default();
    let pos = b.view(&f32_bytes(&BASE.concat()));
    let t0 = b.view(&f32_bytes(&TARGET0.concat()));
    let sparse_values: Vec<f32> = TARGET1_SPARSE.iter().flat_map(|(_, d)| *d).collect();
    let t1_values = b.view(&f32_bytes(&sparse_values));
    let t1_indices = b.view(&TARGET1_SPARSE.map(|(v, _)| v as u8));
    let indices: Vec<u8> = [0u16, 1, 2, 0, 2, 3]
        .iter()
        .flat_map(|i| i.to_le_bytes())
        .collect();
    let idx = b.view(&indices);
    let cubic_in = b.view(&f32_bytes(&CUBIC_TIMES));
    let cubic_out = b.view(&f32_bytes(&CUBIC_OUT));
    let lin_in = b.view(&f32_bytes(&LINEAR_TIMES));
    let lin_out = b.view(&LINEAR_OUT_U8);
    let uri = format!(
        "data:application/octet-stream;base64,{}",
        base64::engine::general_purpose::STANDARD.encode(&b.bytes)
    );
    let prim = json!({
        "attributes": {"POSITION": 0}, "indices": 3, "mode": 4,
        "targets": [{"POSITION": 1}, {"POSITION": 2}]
    });
    json!({
        "asset": {"version": "2.0"},
        "scene": 0,
        "scenes": [{"nodes": [0, 1]}],
        "nodes": [{"mesh": 0}, {"mesh": 1, "translation": [3.0, 0.0, 0.0]}],
        "meshes": [{"primitives": [prim]}, {"primitives": [prim], "weights": STATIC_WEIGHTS}],
        "buffers": [{"byteLength": b.bytes.len(), "uri": uri}],
        "bufferViews": b.views,
        "accessors": [
            {"bufferView": pos, "componentType": 5126, "count": 4, "type": "VEC3",
             "min": [0.0, 0.0, 0.0], "max": [1.0, 1.0, 0.0]},
            {"bufferView": t0, "componentType": 5126, "count": 4, "type": "VEC3",
             "min": [-1.0, -1.0, -1.0], "max": [0.5, 0.25, 1.0]},
            {"componentType": 5126, "count": 4, "type": "VEC3",
             "min": [0.0, 0.0, 0.0], "max": [3.0, 0.0, 2.0],
             "sparse": {"count": 2,
                        "indices": {"bufferView": t1_indices, "componentType": 5121},
                        "values": {"bufferView": t1_values}}},
            {"bufferView": idx, "componentType": 5123, "count": 6, "type": "SCALAR"},
            {"bufferView": cubic_in, "componentType": 5126, "count": 2, "type": "SCALAR",
             "min": [0.0], "max": [1.0]},
            {"bufferView": cubic_out, "componentType": 5126, "count": 12, "type": "SCALAR"},
            {"bufferView": lin_in, "componentType": 5126, "count": 3, "type": "SCALAR",
             "min": [0.0], "max": [1.0]},
            {"bufferView": lin_out, "componentType": 5121, "normalized": true, "count": 6, "type": "SCALAR"}
        ],
        "animations": [
            {"samplers": [{"input": 4, "output": 5, "interpolation": "CUBICSPLINE"}],
             "channels": [{"sampler": 0, "target": {"node": 0, "path": "weights"}}]},
            {"samplers": [{"input": 6, "output": 7, "interpolation": "LINEAR"}],
             "channels": [{"sampler": 0, "target": {"node": 0, "path": "weights"}}]}
        ]
    })
}

fn write_json(dir: &Path, name: &str, doc: &serde_json::Value) -> std::path::PathBuf {
    let path = dir.join(name);
    std::fs::write(&path, serde_json::to_vec_pretty(doc).unwrap()).unwrap();
    path
}

/// base + Σ w_i · target_i in f64, the reference for the checker's f32 sums.
fn expected_positions(weights: &[f32]) -> Vec<f64> {
    let targets = [TARGET0, target1()];
    let mut out = Vec::new();
    for v in 0..4 {
        for c in 0..3 {
            let mut p = f64::from(BASE[v][c]);
            for (w, t) in weights.iter().zip(&targets) {
                p += f64::from(*w) * f64::from(t[v][c]);
            }
            out.push(p);
        }
    }
    out
}

fn assert_close(got: &[f32], want: &[f64], tol: f64, what: &str) {
    assert_eq!(got.len(), want.len(), "{what}: length");
    for (i, (g, w)) in got.iter().zip(want).enumerate() {
        assert!(
            (f64::from(*g) - w).abs() <= tol,
            "{what}: component {i} is {g}, expected {w} (tolerance {tol})"
        );
    }
}

#[test]
fn validator_accepts_generated_morph_file() {
    let dir = support::tempdir();
    let path = write_json(dir.path(), "morph.gltf", &morph_gltf());
    let report = support::validator(&path);
    assert_eq!(
        report.errors,
        0,
        "generated file should be valid:\n{}",
        report.error_summary()
    );
    assert_eq!(
        report.warnings, 0,
        "unexpected warnings: {:?}",
        report.issues
    );
}

#[test]
fn validator_reports_accessor_past_its_buffer() {
    let dir = support::tempdir();
    let mut doc = morph_gltf();
    // Accessor 1 (target 0) claims 40 vertices in a 48-byte bufferView.
    doc["accessors"][1]["count"] = json!(40);
    let path = write_json(dir.path(), "broken.gltf", &doc);
    let report = support::validator(&path);
    assert!(
        report.errors >= 1,
        "broken file passed the validator: {report:?}"
    );
    assert!(
        report.issues_of(0).any(|i| i
            .pointer
            .as_deref()
            .is_some_and(|p| p.starts_with("/accessors/1"))),
        "no error points at accessor 1:\n{}",
        report.error_summary()
    );
}

#[test]
fn validator_reports_unreadable_file_as_fatal() {
    let dir = support::tempdir();
    let path = dir.path().join("not-gltf.glb");
    std::fs::write(&path, b"this is not glTF").unwrap();
    let missing = dir.path().join("missing.glb");
    let reports = support::validator_many(&[&path, &missing]);
    assert!(reports[0].errors >= 1, "garbage accepted: {:?}", reports[0]);
    assert!(
        reports[1].fatal.is_some(),
        "missing file not fatal: {:?}",
        reports[1]
    );
}

#[test]
fn tinygltf_reads_generated_morph_file() {
    let dir = support::tempdir();
    let path = write_json(dir.path(), "morph.gltf", &morph_gltf());
    let records = support::tinygltf_frames(&path);
    // Mesh 0 is driven by two animations; mesh 1 is static.
    assert_eq!(
        records.len(),
        3,
        "records: {:?}",
        records
            .iter()
            .map(|r| (r.mesh, r.animation))
            .collect::<Vec<_>>()
    );
    for r in &records {
        assert_eq!((r.vertex_count, r.target_count, r.mode), (4, 2, 4));
        assert_eq!(r.triangles, vec![[0, 1, 2], [0, 2, 3]]);
    }

    let cubic = records
        .iter()
        .find(|r| r.mesh == 0 && r.animation == Some(0))
        .expect("cubic record");
    assert_eq!(cubic.interpolation, "CUBICSPLINE");
    assert_eq!(cubic.times, CUBIC_TIMES);
    for (k, w) in CUBIC_VALUES.iter().enumerate() {
        assert_close(
            cubic.frame(k),
            &expected_positions(w),
            1e-6,
            &format!("cubic frame {k}"),
        );
    }

    let linear = records
        .iter()
        .find(|r| r.mesh == 0 && r.animation == Some(1))
        .expect("linear record");
    assert_eq!(linear.interpolation, "LINEAR");
    assert_eq!(linear.times, LINEAR_TIMES);
    for k in 0..3 {
        let w = [
            f32::from(LINEAR_OUT_U8[2 * k]) / 255.0,
            f32::from(LINEAR_OUT_U8[2 * k + 1]) / 255.0,
        ];
        assert_close(
            linear.frame(k),
            &expected_positions(&w),
            1e-6,
            &format!("linear frame {k}"),
        );
    }

    let fixed = records.iter().find(|r| r.mesh == 1).expect("static record");
    assert_eq!(
        (fixed.animation, fixed.node, fixed.frame_count),
        (None, Some(1), 1)
    );
    assert_eq!(fixed.interpolation, "NONE");
    assert_close(
        fixed.frame(0),
        &expected_positions(&STATIC_WEIGHTS),
        1e-6,
        "static frame",
    );
}

/// A GLB whose JSON chunk is `doc` and whose binary chunk holds `bin`.
fn glb(doc: &serde_json::Value, bin: &[u8]) -> Vec<u8> {
    let mut json = serde_json::to_vec(doc).unwrap();
    while json.len() % 4 != 0 {
        json.push(b' ');
    }
    let mut bin = bin.to_vec();
    while bin.len() % 4 != 0 {
        bin.push(0);
    }
    let total = 12 + 8 + json.len() + 8 + bin.len();
    let mut out = Vec::with_capacity(total);
    out.extend_from_slice(b"glTF");
    out.extend_from_slice(&2u32.to_le_bytes());
    out.extend_from_slice(&(total as u32).to_le_bytes());
    out.extend_from_slice(&(json.len() as u32).to_le_bytes());
    out.extend_from_slice(b"JSON");
    out.extend_from_slice(&json);
    out.extend_from_slice(&(bin.len() as u32).to_le_bytes());
    out.extend_from_slice(b"BIN\0");
    out.extend_from_slice(&bin);
    out
}

#[test]
fn tinygltf_refuses_data_past_binary_chunk() {
    let dir = support::tempdir();
    let bin = f32_bytes(&BASE.concat());
    let doc = |buffer_len: usize, view_len: usize| {
        json!({
            "asset": {"version": "2.0"},
            "nodes": [{"mesh": 0}],
            "meshes": [{"primitives": [{"attributes": {"POSITION": 0}}]}],
            "buffers": [{"byteLength": buffer_len}],
            "bufferViews": [{"buffer": 0, "byteLength": view_len}],
            "accessors": [{"bufferView": 0, "componentType": 5126, "count": view_len / 12,
                           "type": "VEC3", "min": [0.0, 0.0, 0.0], "max": [1.0, 1.0, 0.0]}]
        })
    };
    // Control: honest lengths load and read back the positions.
    let good = dir.path().join("good.glb");
    std::fs::write(&good, glb(&doc(bin.len(), bin.len()), &bin)).unwrap();
    let records = support::tinygltf_frames(&good);
    assert_eq!(records.len(), 1);
    assert_eq!(records[0].positions, BASE.concat());

    // A buffer longer than the binary chunk: tinygltf itself refuses to load.
    let long_buffer = dir.path().join("long-buffer.glb");
    std::fs::write(
        &long_buffer,
        glb(&doc(bin.len() * 10, bin.len() * 10), &bin),
    )
    .unwrap();
    match support::try_tinygltf_frames(&long_buffer) {
        Err(TinyError::Load(msg)) => assert!(msg.contains("byteLength"), "message: {msg}"),
        other => panic!("expected tinygltf to refuse the buffer, got {other:?}"),
    }

    // A bufferView past an honest buffer: tinygltf 2.7 loads it; the checker's bounds check
    // must catch it instead of reading past the data.
    let long_view = dir.path().join("long-view.glb");
    std::fs::write(&long_view, glb(&doc(bin.len(), bin.len() * 10), &bin)).unwrap();
    match support::try_tinygltf_frames(&long_view) {
        Err(TinyError::Data(msg)) => assert!(msg.contains("runs past"), "message: {msg}"),
        other => panic!("expected a bounds error, got {other:?}"),
    }
}

#[test]
fn tinygltf_load_failure_is_an_error_with_message() {
    let dir = support::tempdir();
    let path = write_json(
        dir.path(),
        "dangling.gltf",
        &json!({"asset": {"version": "2.0"}, "buffers": [{"uri": "absent.bin", "byteLength": 4}]}),
    );
    match support::try_tinygltf_frames(&path) {
        Err(TinyError::Load(msg)) => assert!(msg.contains("absent.bin"), "message: {msg}"),
        other => panic!("expected a load error, got {other:?}"),
    }
}

// ---------------------------------------------------------------------------------------------
// Real data
// ---------------------------------------------------------------------------------------------

#[test]
fn validator_accepts_samba() {
    let Some(path) = support::shared_file("samba/samba.glb") else {
        return;
    };
    let report = support::validator(&path);
    assert_eq!(report.errors, 0, "samba.glb:\n{}", report.error_summary());
}

/// Base positions, morph target positions and triangles of one primitive, read with the `gltf`
/// crate (independent of tinygltf).
struct PrimData {
    base: Vec<f32>,
    targets: Vec<Vec<f32>>,
    triangles: Vec<[u32; 3]>,
}

fn read_prim(prim: &gltf::Primitive<'_>, buffers: &[gltf::buffer::Data]) -> PrimData {
    let reader = prim.reader(|b| Some(&buffers[b.index()].0[..]));
    let base = reader
        .read_positions()
        .expect("POSITION")
        .flatten()
        .collect();
    let targets = reader
        .read_morph_targets()
        .map(|(p, _, _)| p.expect("target POSITION").flatten().collect())
        .collect();
    let idx: Vec<u32> = reader.read_indices().expect("indices").into_u32().collect();
    let triangles = idx.chunks_exact(3).map(|t| [t[0], t[1], t[2]]).collect();
    PrimData {
        base,
        targets,
        triangles,
    }
}

#[test]
fn tinygltf_samba_frames_equal_base_plus_target() {
    let Some(path) = support::shared_file("samba/samba.glb") else {
        return;
    };
    let (doc, buffers, _) = gltf::import(&path).expect("gltf crate imports samba.glb");
    let mesh = doc.meshes().next().expect("a mesh");
    let prim = mesh.primitives().next().expect("a primitive");
    let PrimData {
        base,
        targets,
        triangles,
    } = read_prim(&prim, &buffers);
    let anim = doc.animations().next().expect("an animation");
    let channel = anim.channels().next().expect("a channel");
    let times: Vec<f32> = channel
        .reader(|b| Some(&buffers[b.index()].0[..]))
        .read_inputs()
        .unwrap()
        .collect();

    let records = support::tinygltf_frames(&path);
    let rec: &TinyPrimitive = records
        .iter()
        .find(|r| r.mesh == 0 && r.primitive == 0 && r.animation == Some(0))
        .expect("tinygltf record for the samba animation");
    assert_eq!(
        rec.frame_count,
        targets.len() + 1,
        "one frame per target plus the base"
    );
    assert_eq!(rec.vertex_count * 3, base.len());
    assert_eq!(rec.times, times);
    assert_eq!(rec.triangles, triangles);

    for k in 0..rec.frame_count {
        let got = rec.frame(k);
        for (j, g) in got.iter().enumerate() {
            // Frame 0 is the base; frame k is base + target k-1, one f32 add.
            let want = if k == 0 {
                base[j]
            } else {
                base[j] + targets[k - 1][j]
            };
            assert_eq!(
                g.to_bits(),
                want.to_bits(),
                "frame {k} component {j}: {g} vs {want}"
            );
        }
    }
}

#[test]
fn tinygltf_morph_stress_test_matches_independent_sum() {
    let Some(path) = support::shared_file("MorphStressTest/MorphStressTest.gltf") else {
        return;
    };
    // Only buffers: image decoding is not compiled into our gltf features and not needed.
    let gltf::Gltf {
        document: doc,
        blob,
    } = gltf::Gltf::open(&path).expect("gltf crate opens MorphStressTest");
    let buffers = gltf::import_buffers(&doc, path.parent(), blob).expect("buffers");
    let records = support::tinygltf_frames(&path);

    let mut checked = 0;
    for node in doc.nodes() {
        let Some(mesh) = node.mesh() else { continue };
        for anim in doc.animations() {
            for channel in anim.channels() {
                if channel.target().node().index() != node.index()
                    || channel.target().property() != gltf::animation::Property::MorphTargetWeights
                {
                    continue;
                }
                let cr = channel.reader(|b| Some(&buffers[b.index()].0[..]));
                let times: Vec<f32> = cr.read_inputs().unwrap().collect();
                let out: Vec<f32> = match cr.read_outputs().unwrap() {
                    gltf::animation::util::ReadOutputs::MorphTargetWeights(w) => {
                        w.into_f32().collect()
                    }
                    _ => unreachable!("weights channel"),
                };
                let cubic = channel.sampler().interpolation()
                    == gltf::animation::Interpolation::CubicSpline;
                for prim in mesh.primitives() {
                    let PrimData {
                        base,
                        targets,
                        triangles,
                    } = read_prim(&prim, &buffers);
                    let n = targets.len();
                    let rec = records
                        .iter()
                        .find(|r| {
                            r.mesh == mesh.index()
                                && r.primitive == prim.index()
                                && r.animation == Some(anim.index())
                                && r.channel == Some(channel.index())
                        })
                        .unwrap_or_else(|| {
                            panic!(
                                "no record for mesh {} prim {} anim {}",
                                mesh.index(),
                                prim.index(),
                                anim.index()
                            )
                        });
                    assert_eq!(rec.times, times);
                    assert_eq!(rec.triangles, triangles);
                    let per_key = if cubic { 3 * n } else { n };
                    assert_eq!(out.len(), times.len() * per_key);
                    let mut non_one_hot = 0;
                    for k in 0..times.len() {
                        let w = &out[k * per_key + if cubic { n } else { 0 }..][..n];
                        if w.iter().filter(|x| **x != 0.0).count() > 1
                            || w.iter().any(|x| *x != 0.0 && *x != 1.0)
                        {
                            non_one_hot += 1;
                        }
                        let want: Vec<f64> = (0..base.len())
                            .map(|j| {
                                f64::from(base[j])
                                    + (0..n)
                                        .map(|t| f64::from(w[t]) * f64::from(targets[t][j]))
                                        .sum::<f64>()
                            })
                            .collect();
                        assert_close(
                            rec.frame(k),
                            &want,
                            1e-6,
                            &format!("anim {} prim {} key {k}", anim.index(), prim.index()),
                        );
                    }
                    assert!(
                        non_one_hot > 0,
                        "anim {} has only one-hot weights: not the stress test",
                        anim.index()
                    );
                    checked += 1;
                }
            }
        }
    }
    // Three clips drive the weights of a two-primitive mesh.
    assert_eq!(checked, 6, "records checked");
    assert_eq!(
        records.len(),
        checked,
        "tinygltf emitted records that no channel explains"
    );
}
