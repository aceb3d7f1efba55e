//! Degenerate geometry: each case either round-trips through the codec and the glTF
//! pipeline or gives a clear error, never a panic.

use coddyac::animation::Source;
use coddyac::codec::{self, Params};
use coddyac::{pipeline, Animation};

fn grid(n: usize, frames: usize) -> Animation {
    let v = n * n;
    let mut positions = Vec::new();
    for f in 0..frames {
        for i in 0..v {
            let (x, y) = ((i % n) as f32, (i / n) as f32);
            positions.extend_from_slice(&[x, y, (x * 0.7 + f as f32 * 0.3).sin() * 0.5]);
        }
    }
    let mut triangles = Vec::new();
    for y in 0..n - 1 {
        for x in 0..n - 1 {
            let i = (y * n + x) as u32;
            let n = n as u32;
            triangles.push([i, i + 1, i + n]);
            triangles.push([i + 1, i + n + 1, i + n]);
        }
    }
    Animation { vertex_count: v, frame_count: frames, positions, triangles, times: (0..frames).map(|f| f as f32 / 30.0).collect(), source: Source::default() }
}

fn canonical(t: &[[u32; 3]]) -> Vec<[u32; 3]> {
    let mut v: Vec<[u32; 3]> = t
        .iter()
        .map(|t| {
            let r = (0..3).min_by_key(|&r| (t[r], t[(r + 1) % 3])).unwrap();
            [t[r], t[(r + 1) % 3], t[(r + 2) % 3]]
        })
        .collect();
    v.sort_unstable();
    v
}

/// Encodes and decodes with the codec and with the glTF pipeline (through a file in memory);
/// asserts exact connectivity and a bounded error.
fn round_trip(name: &str, a: &Animation, p: &Params) {
    let bytes = codec::encode(a, p).unwrap_or_else(|e| panic!("{name}: {e}"));
    let d = codec::decode(&bytes).unwrap_or_else(|e| panic!("{name}: {e}"));
    assert_eq!(canonical(&d.animation.triangles), canonical(&a.triangles), "{name}: connectivity");
    let max = a.positions.iter().zip(&d.animation.positions).map(|(x, y)| (x - y).abs()).fold(0f32, f32::max);
    assert!(max < 0.2, "{name}: max coordinate error {max}");
    let doc = coddyac::gltf::document_from_animation(a, name);
    if let Ok(doc) = doc {
        let glb = doc.to_glb().unwrap();
        let doc = coddyac::gltf::Document::from_slice(&glb, None, name).unwrap();
        let refs = coddyac::gltf::find_animations(&doc, &Default::default()).unwrap();
        let items = refs.into_iter().map(|r| { let x = coddyac::gltf::read_animation(&doc, &r, &Default::default()).unwrap(); (r, x) }).collect();
        let loaded = pipeline::Loaded { doc, items, input_bytes: glb.len() as u64 };
        let (compressed, _) = pipeline::encode(&loaded, p, name).unwrap_or_else(|e| panic!("{name}: {e}"));
        let (decoded, _) = pipeline::decode(&compressed, None, &Default::default()).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert!(decoded.to_glb().is_ok(), "{name}");
    }
}

#[test]
fn zero_area_duplicated_and_unreferenced() {
    let mut a = grid(6, 5);
    a.triangles.push([0, 0, 1]); // repeated vertex
    a.triangles.push([0, 1, 2]); // collinear: zero area
    let t = a.triangles[3];
    a.triangles.push(t); // duplicate
    a.triangles.push([t[0], t[2], t[1]]); // duplicate, opposite orientation
    // Two vertices in no triangle.
    let (v, f) = (a.vertex_count, a.frame_count);
    let mut positions = Vec::new();
    for fr in 0..f {
        positions.extend_from_slice(a.frame(fr));
        positions.extend_from_slice(&[9.0, 9.0, fr as f32 * 0.1, -3.0, 4.0, 0.0]);
    }
    a.positions = positions;
    a.vertex_count = v + 2;
    round_trip("degenerate", &a, &Params { clusters: 3, ..Params::default() });
}

#[test]
fn a_single_triangle() {
    let a = Animation {
        vertex_count: 3,
        frame_count: 3,
        positions: (0..3).flat_map(|f| [0.0, 0.0, 0.0, 1.0, 0.0, f as f32 * 0.1, 0.0, 1.0, 0.0]).collect(),
        triangles: vec![[0, 1, 2]],
        times: vec![0.0, 0.1, 0.2],
        source: Source::default(),
    };
    round_trip("one triangle", &a, &Params::default());
}

#[test]
fn one_frame_and_two_frames() {
    for frames in [1, 2] {
        let a = grid(5, frames);
        round_trip(&format!("{frames} frames"), &a, &Params::default());
    }
}

#[test]
fn all_vertices_in_one_cluster_and_one_vertex_per_cluster() {
    let a = grid(5, 6);
    round_trip("one cluster", &a, &Params { clusters: 1, ..Params::default() });
    round_trip("a cluster per vertex", &a, &Params { clusters: a.vertex_count, ..Params::default() });
}

#[test]
fn a_static_point_is_refused_or_kept() {
    // Every vertex at one point in every frame: the diagonal is zero.
    let a = Animation {
        vertex_count: 3,
        frame_count: 2,
        positions: vec![1.0; 18],
        triangles: vec![[0, 1, 2]],
        times: vec![0.0, 1.0],
        source: Source::default(),
    };
    match codec::encode(&a, &Params::default()) {
        Ok(bytes) => {
            let d = codec::decode(&bytes).unwrap();
            assert_eq!(d.animation.positions, a.positions);
        }
        Err(e) => assert!(!e.to_string().is_empty()),
    }
}
