//! Round trips of every file in `../shared/data`: read every animation, write the
//! per-frame layout, read back. Morph and per-frame inputs must come back bit for bit;
//! baked skinning is checked against an independent skin evaluation written here with
//! the `gltf` crate's readers.

use coddyac::gltf::{find_animations, read_animation, write_per_frame, AnimationRef, Document, Layout, ReadOptions};
use coddyac::Animation;
use nalgebra::{Matrix4, Quaternion, UnitQuaternion, Vector3, Vector4};
use std::path::{Path, PathBuf};

const DATA: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../shared/data");

const FILES: &[&str] = &[
    "horse-gallop/horse-gallop.glb",
    "samba/samba.glb",
    "crane/crane.glb",
    "pcow/pcow.glb",
    "MorphStressTest/MorphStressTest.gltf",
    "RobotExpressive/RobotExpressive.glb",
    "CesiumMan/CesiumMan.glb",
    "Fox/Fox.glb",
];

fn data_file(rel: &str) -> Option<PathBuf> {
    let p = Path::new(DATA).join(rel);
    if p.exists() {
        Some(p)
    } else {
        println!("data absent: {} not found, test skipped", p.display());
        None
    }
}

fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("coddyac-gltf-data-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

// ---- independent skin evaluation (gltf crate readers, own sampling) ----

struct Track {
    times: Vec<f32>,
    values: Vec<Vec<f32>>,
    step: bool,
}

fn sample(tr: &Track, t: f32, rotation: bool) -> Vec<f64> {
    let n = tr.times.len();
    let last = n - 1;
    let v = |k: usize| tr.values[k].iter().map(|&x| x as f64).collect::<Vec<f64>>();
    if t <= tr.times[0] {
        return v(0);
    }
    if t >= tr.times[last] {
        return v(last);
    }
    let mut k = 0;
    while tr.times[k + 1] <= t {
        k += 1;
    }
    if tr.step {
        return v(k);
    }
    let u = ((t - tr.times[k]) as f64) / ((tr.times[k + 1] - tr.times[k]) as f64);
    let (a, b) = (v(k), v(k + 1));
    if rotation {
        let qa = UnitQuaternion::from_quaternion(Quaternion::new(a[3], a[0], a[1], a[2]));
        let mut qb = UnitQuaternion::from_quaternion(Quaternion::new(b[3], b[0], b[1], b[2]));
        if qa.coords.dot(&qb.coords) < 0.0 {
            qb = UnitQuaternion::new_unchecked(-qb.into_inner());
        }
        let q = qa.try_slerp(&qb, u, 1e-9).unwrap_or(qa);
        return vec![q.i, q.j, q.k, q.w];
    }
    a.iter().zip(&b).map(|(x, y)| x + (y - x) * u).collect()
}

/// Skinned positions of `mesh_node`'s primitive `prim` in the mesh node's space at `t`.
fn skin_reference(path: &Path, clip: usize, mesh_node: usize, prim: usize, times: &[f32]) -> Vec<f32> {
    let g = gltf::Gltf::open(path).unwrap();
    let buffers = gltf::import_buffers(&g.document, path.parent(), g.blob.clone()).unwrap();
    let doc = &g.document;
    let anim = doc.animations().nth(clip).unwrap();
    let mut tracks: std::collections::HashMap<(usize, &'static str), Track> = Default::default();
    for ch in anim.channels() {
        let r = ch.reader(|b| Some(&buffers[b.index()]));
        let times: Vec<f32> = r.read_inputs().unwrap().collect();
        let step = ch.sampler().interpolation() == gltf::animation::Interpolation::Step;
        assert_ne!(ch.sampler().interpolation(), gltf::animation::Interpolation::CubicSpline, "reference handles STEP/LINEAR");
        let (key, values): (&'static str, Vec<Vec<f32>>) = match r.read_outputs().unwrap() {
            gltf::animation::util::ReadOutputs::Translations(it) => ("t", it.map(|x| x.to_vec()).collect()),
            gltf::animation::util::ReadOutputs::Rotations(it) => ("r", it.into_f32().map(|x| x.to_vec()).collect()),
            gltf::animation::util::ReadOutputs::Scales(it) => ("s", it.map(|x| x.to_vec()).collect()),
            gltf::animation::util::ReadOutputs::MorphTargetWeights(_) => continue,
        };
        tracks.insert((ch.target().node().index(), key), Track { times, values, step });
    }
    let mut parent = vec![None; doc.nodes().len()];
    for n in doc.nodes() {
        for c in n.children() {
            parent[c.index()] = Some(n.index());
        }
    }
    let node = doc.nodes().nth(mesh_node).unwrap();
    let skin = node.skin().unwrap();
    let sr = skin.reader(|b| Some(&buffers[b.index()]));
    let ibm: Vec<Matrix4<f64>> = sr
        .read_inverse_bind_matrices()
        .unwrap()
        .map(|m| Matrix4::from_fn(|r, c| m[c][r] as f64))
        .collect();
    let joints: Vec<usize> = skin.joints().map(|j| j.index()).collect();
    let primitive = node.mesh().unwrap().primitives().nth(prim).unwrap();
    let pr = primitive.reader(|b| Some(&buffers[b.index()]));
    let pos: Vec<[f32; 3]> = pr.read_positions().unwrap().collect();
    let js: Vec<[u16; 4]> = pr.read_joints(0).unwrap().into_u16().collect();
    let ws: Vec<[f32; 4]> = pr.read_weights(0).unwrap().into_f32().collect();
    assert!(pr.read_joints(1).is_none(), "reference handles one joint set");
    let nodes: Vec<gltf::Node> = doc.nodes().collect();
    let mut out = Vec::new();
    for &t in times {
        let local = |i: usize| -> Matrix4<f64> {
            let (t0, r0, s0) = nodes[i].transform().decomposed();
            let tr = tracks.get(&(i, "t")).map(|k| sample(k, t, false)).unwrap_or(t0.iter().map(|&x| x as f64).collect());
            let ro = tracks.get(&(i, "r")).map(|k| sample(k, t, true)).unwrap_or(r0.iter().map(|&x| x as f64).collect());
            let sc = tracks.get(&(i, "s")).map(|k| sample(k, t, false)).unwrap_or(s0.iter().map(|&x| x as f64).collect());
            let q = UnitQuaternion::from_quaternion(Quaternion::new(ro[3], ro[0], ro[1], ro[2]));
            Matrix4::new_translation(&Vector3::new(tr[0], tr[1], tr[2]))
                * q.to_homogeneous()
                * Matrix4::new_nonuniform_scaling(&Vector3::new(sc[0], sc[1], sc[2]))
        };
        let global = |mut i: usize| -> Matrix4<f64> {
            let mut m = local(i);
            while let Some(p) = parent[i] {
                m = local(p) * m;
                i = p;
            }
            m
        };
        let inv = global(mesh_node).try_inverse().unwrap();
        let jm: Vec<Matrix4<f64>> = joints.iter().zip(&ibm).map(|(&j, b)| inv * global(j) * b).collect();
        for (v, p) in pos.iter().enumerate() {
            let skin: Matrix4<f64> = (0..4).map(|k| jm[js[v][k] as usize] * ws[v][k] as f64).sum();
            let q = skin * Vector4::new(p[0] as f64, p[1] as f64, p[2] as f64, 1.0);
            out.extend([q.x as f32, q.y as f32, q.z as f32]);
        }
    }
    out
}

fn bbox_diagonal(p: &[f32]) -> f64 {
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for c in p.chunks_exact(3) {
        for i in 0..3 {
            lo[i] = lo[i].min(c[i] as f64);
            hi[i] = hi[i].max(c[i] as f64);
        }
    }
    (0..3).map(|i| (hi[i] - lo[i]).powi(2)).sum::<f64>().sqrt()
}

fn same_bits(a: &[f32], b: &[f32]) -> bool {
    a.len() == b.len() && a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits())
}

fn roundtrip(rel: &str, ext: &str) {
    let Some(path) = data_file(rel) else { return };
    let opts = ReadOptions::default();
    let t0 = std::time::Instant::now();
    let doc = Document::load(&path).unwrap();
    let refs = find_animations(&doc, &opts).unwrap();
    assert!(!refs.is_empty(), "{rel}: no animation found");
    let items: Vec<(AnimationRef, Animation)> = refs.iter().map(|r| (r.clone(), read_animation(&doc, r, &opts).unwrap())).collect();
    let t_read = t0.elapsed();
    for (r, a) in &items {
        assert_eq!((a.vertex_count, a.frame_count, a.triangles.len()), (r.vertex_count, r.frame_count, r.triangle_count), "{rel}: {r:?}");
    }
    let t1 = std::time::Instant::now();
    let mut out = doc.clone();
    write_per_frame(&mut out, &items).unwrap();
    let dir = temp_dir(&rel.replace('/', "_"));
    let out_path = dir.join(format!("out.{ext}"));
    out.save(&out_path).unwrap();
    let t_write = t1.elapsed();
    println!("{rel}: {} animations, read {:.3} s, write {:.3} s", items.len(), t_read.as_secs_f64(), t_write.as_secs_f64());

    let back = Document::load(&out_path).unwrap();
    let back_refs = find_animations(&back, &opts).unwrap();
    assert_eq!(back_refs.len(), items.len(), "{rel}: animations found after writing");
    for (r, a) in &items {
        let br = back_refs
            .iter()
            .find(|b| b.mesh == r.mesh && b.primitive == r.primitive && b.clip_name == r.clip_name)
            .unwrap_or_else(|| panic!("{rel}: {r:?} not found after writing"));
        assert_eq!(br.layout, Layout::PerFrameMorph, "{rel}");
        let b = read_animation(&back, br, &opts).unwrap();
        assert_eq!(b.triangles, a.triangles, "{rel}");
        assert!(same_bits(&b.times, &a.times), "{rel}: times");
        // The writer stores every frame exactly, whatever the input layout.
        assert!(same_bits(&b.positions, &a.positions), "{rel}: {r:?}: frames differ after writing");
        match r.layout {
            Layout::PerFrameMorph | Layout::MorphWeights | Layout::Flipbook => {
                assert!(same_bits(&b.positions, &a.positions), "{rel}: {r:?}: frames differ after writing");
            }
            Layout::Skinned | Layout::SkinnedMorph => {
                let reference = skin_reference(&path, r.clip.unwrap(), r.node.unwrap(), r.primitive, &b.times);
                let tol = 1e-5 * bbox_diagonal(&reference);
                let worst = reference.iter().zip(&b.positions).map(|(x, y)| (x - y).abs() as f64).fold(0.0, f64::max);
                assert!(worst <= tol, "{rel}: {r:?}: skinning off by {worst} (tolerance {tol})");
                // The baked frames are not all the rest pose: the motion is really there.
                let moved = (0..b.frame_count).any(|f| b.frame(f) != b.frame(0));
                assert!(moved, "{rel}: {r:?}: baked frames do not move");
            }
        }
    }
    // For checking outputs by hand (e.g. with the Khronos validator).
    if let Ok(keep) = std::env::var("CODDYAC_KEEP_OUTPUT") {
        let name = Path::new(rel).file_stem().unwrap().to_string_lossy().into_owned();
        std::fs::copy(&out_path, Path::new(&keep).join(format!("{name}.{ext}"))).unwrap();
    }
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn horse_gallop_roundtrip() {
    roundtrip(FILES[0], "glb");
}
#[test]
fn samba_roundtrip() {
    roundtrip(FILES[1], "glb");
}
#[test]
fn crane_roundtrip() {
    roundtrip(FILES[2], "gltf");
}
#[test]
fn pcow_roundtrip() {
    roundtrip(FILES[3], "glb");
}
#[test]
fn morph_stress_test_roundtrip() {
    roundtrip(FILES[4], "gltf");
}
#[test]
fn robot_expressive_roundtrip() {
    roundtrip(FILES[5], "glb");
}
#[test]
fn cesium_man_roundtrip() {
    roundtrip(FILES[6], "glb");
}
#[test]
fn fox_roundtrip() {
    roundtrip(FILES[7], "glb");
}

#[test]
fn samba_counts() {
    let Some(path) = data_file("samba/samba.glb") else { return };
    let doc = Document::load(&path).unwrap();
    let refs = find_animations(&doc, &ReadOptions::default()).unwrap();
    assert_eq!(refs.len(), 1);
    let r = &refs[0];
    assert_eq!((r.vertex_count, r.triangle_count, r.frame_count, r.layout), (9_971, 19_938, 175, Layout::PerFrameMorph));
    let a = read_animation(&doc, r, &ReadOptions::default()).unwrap();
    assert_eq!((a.vertex_count, a.triangles.len(), a.frame_count), (9_971, 19_938, 175));
    // 30 fps STEP keys, as the data README says.
    assert!((a.times[1] - a.times[0] - 1.0 / 30.0).abs() < 1e-6);
}

#[test]
fn counts_of_all_files() {
    // Layouts and clip counts as the data README lists them.
    let expect: &[(&str, usize, Layout)] = &[
        ("MorphStressTest/MorphStressTest.gltf", 3, Layout::MorphWeights),
        ("CesiumMan/CesiumMan.glb", 1, Layout::Skinned),
        ("Fox/Fox.glb", 3, Layout::Skinned),
    ];
    for &(rel, clips, layout) in expect {
        let Some(path) = data_file(rel) else { return };
        let doc = Document::load(&path).unwrap();
        let refs = find_animations(&doc, &ReadOptions::default()).unwrap();
        let mut seen: Vec<Option<usize>> = refs.iter().map(|r| r.clip).collect();
        seen.dedup();
        assert_eq!(seen.len(), clips, "{rel}");
        assert!(refs.iter().all(|r| r.layout == layout), "{rel}: {refs:?}");
    }
    let Some(path) = data_file("RobotExpressive/RobotExpressive.glb") else { return };
    let doc = Document::load(&path).unwrap();
    let refs = find_animations(&doc, &ReadOptions::default()).unwrap();
    let clips: std::collections::BTreeSet<_> = refs.iter().map(|r| r.clip).collect();
    assert_eq!(clips.len(), 14);
    let one = find_animations(&doc, &ReadOptions { animation: Some("Wave".into()), ..Default::default() }).unwrap();
    assert!(!one.is_empty() && one.iter().all(|r| r.clip_name.as_deref() == Some("Wave")));
    let err = find_animations(&doc, &ReadOptions { animation: Some("Moonwalk".into()), ..Default::default() }).unwrap_err();
    assert!(err.to_string().contains("Moonwalk"), "{err}");
}
