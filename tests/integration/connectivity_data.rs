//! Connectivity round trips on the real meshes of `../shared/data`, with the bit rates
//! (run with `--nocapture` to see them; `--release` for meaningful times).

use crate::connectivity_common;

use std::path::Path;
use std::time::Instant;

use coddyac::codec::connectivity::{decode, Limits};
use coddyac::codec::entropy::RangeDecoder;
use connectivity_common::*;

const DATA: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../shared/data");

/// Vertex count and triangle list of mesh 0, primitive 0 (nothing welded).
fn load(path: &Path) -> (usize, Vec<[u32; 3]>) {
    let (doc, buffers, _) = gltf::import(path).expect("read glTF");
    let prim = doc.meshes().next().expect("mesh 0").primitives().next().expect("primitive 0");
    let reader = prim.reader(|b| Some(&buffers[b.index()].0[..]));
    let v = reader.read_positions().expect("positions").count();
    let idx: Vec<u32> = reader.read_indices().expect("indices").into_u32().collect();
    (v, idx.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect())
}

#[test]
fn real_meshes_round_trip() {
    if !Path::new(DATA).is_dir() {
        eprintln!("data absent: {DATA} not found, skipping real-mesh connectivity tests");
        return;
    }
    for name in ["horse-gallop", "samba", "crane", "pcow"] {
        let path = Path::new(DATA).join(name).join(format!("{name}.glb"));
        if !path.is_file() {
            eprintln!("data absent: {} not found, skipping", path.display());
            continue;
        }
        let (v, tris) = load(&path);
        let t = Instant::now();
        let plain = round_trip(v, &tris, false);
        let ordered = round_trip(v, &tris, true);
        let check_time = t.elapsed();

        // Timing of the bare encode and decode (preserve_order on).
        let reps = 5;
        let t = Instant::now();
        for _ in 0..reps {
            encode_bytes(v, &tris, true);
        }
        let enc_ms = t.elapsed().as_secs_f64() * 1e3 / reps as f64;
        let t = Instant::now();
        for _ in 0..reps {
            let mut dec = RangeDecoder::new(&ordered.bytes);
            decode(&mut dec, &Limits::default()).unwrap();
        }
        let dec_ms = t.elapsed().as_secs_f64() * 1e3 / reps as f64;

        let c = &plain.decoded;
        let bpt = plain.bytes.len() as f64 * 8.0 / tris.len() as f64;
        let map_bpv = (ordered.bytes.len() as f64 - plain.bytes.len() as f64) * 8.0 / v as f64;
        println!(
            "{name}: V={v} T={} coded vertices={} extras={} | connectivity {} B = {bpt:.3} bits/triangle | \
             order map {:.3} bits/vertex (total {} B) | CLERSM {:?} | encode {enc_ms:.1} ms, decode {dec_ms:.1} ms \
             (checks {:.0} ms)",
            tris.len(),
            c.coded_vertex_count(),
            c.triangles.len() - c.manifold_triangle_count,
            plain.bytes.len(),
            map_bpv,
            ordered.bytes.len(),
            plain.encoded.symbol_counts,
            check_time.as_secs_f64() * 1e3,
        );
        // Edgebreaker bound: well under 4 bits per triangle on real meshes.
        assert!(bpt < 3.0, "{name}: {bpt} bits/triangle");
    }
}
