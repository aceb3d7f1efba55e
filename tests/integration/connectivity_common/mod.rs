//! Helpers shared by the connectivity tests: round trip and structural checks.

use std::collections::{HashMap, HashSet};

use coddyac::codec::connectivity::{decode, encode, Connectivity, Encoded, Limits, Predictor};
use coddyac::codec::entropy::{RangeDecoder, RangeEncoder};

/// Rotation-normalised triangle (smallest index first, orientation kept).
pub fn normalise(t: [u32; 3]) -> [u32; 3] {
    let i = (0..3).min_by_key(|&i| t[i]).unwrap();
    [t[i], t[(i + 1) % 3], t[(i + 2) % 3]]
}

pub fn sorted_set(tris: &[[u32; 3]]) -> Vec<[u32; 3]> {
    let mut v: Vec<[u32; 3]> = tris.iter().map(|&t| normalise(t)).collect();
    v.sort_unstable();
    v
}

pub struct RoundTrip {
    pub encoded: Encoded,
    pub decoded: Connectivity,
    pub bytes: Vec<u8>,
}

pub fn encode_bytes(v: usize, tris: &[[u32; 3]], preserve: bool) -> (Encoded, Vec<u8>) {
    let mut enc = RangeEncoder::new();
    let encoded = encode(v, tris, preserve, &mut enc).expect("encode");
    (encoded, enc.finish())
}

/// Encodes, decodes and checks everything the decoder promises.
pub fn round_trip(v: usize, tris: &[[u32; 3]], preserve: bool) -> RoundTrip {
    let (encoded, bytes) = encode_bytes(v, tris, preserve);
    let mut dec = RangeDecoder::new(&bytes);
    let decoded = decode(&mut dec, &Limits::default()).expect("decode");
    assert_eq!(decoded, encoded.connectivity, "decoder must rebuild what the encoder returned");
    check(v, tris, preserve, &encoded, &decoded);
    RoundTrip { encoded, decoded, bytes }
}

pub fn check(v: usize, tris: &[[u32; 3]], preserve: bool, encoded: &Encoded, c: &Connectivity) {
    let n = c.coded_vertex_count();
    assert_eq!(c.predictors.len(), n);
    assert_eq!(encoded.source_vertex.len(), n);
    assert_eq!(c.vertex_count, v);
    assert!(n >= v, "every input vertex is coded");
    // The triangle set over input ids is exactly the input set.
    let over_input: Vec<[u32; 3]> = c.triangles.iter().map(|t| t.map(|k| encoded.source_vertex[k as usize])).collect();
    assert_eq!(sorted_set(&over_input), sorted_set(tris), "decoded triangle set differs from the input");
    if preserve {
        assert_eq!(c.input_vertex, encoded.source_vertex);
        assert_eq!(sorted_set(&c.input_triangles()), sorted_set(tris));
    } else {
        // Ranks are a consistent relabelling of input vertices.
        let mut rank_of: HashMap<u32, u32> = HashMap::new();
        for k in 0..n {
            let r = *rank_of.entry(encoded.source_vertex[k]).or_insert(c.input_vertex[k]);
            assert_eq!(r, c.input_vertex[k]);
        }
        let ranks: HashSet<u32> = c.input_vertex.iter().copied().collect();
        assert_eq!(ranks.len(), v);
        assert!(c.input_vertex.iter().all(|&r| (r as usize) < v));
    }
    let covered: HashSet<u32> = encoded.source_vertex.iter().copied().collect();
    assert_eq!(covered.len(), v, "each input vertex appears");

    let sets: HashSet<[u32; 3]> = c
        .triangles
        .iter()
        .map(|t| {
            let mut s = *t;
            s.sort_unstable();
            s
        })
        .collect();
    let mut has_edge: HashSet<(u32, u32)> = HashSet::new();
    for t in &c.triangles {
        for i in 0..3 {
            let (a, b) = (t[i], t[(i + 1) % 3]);
            has_edge.insert((a.min(b), a.max(b)));
        }
    }
    let sorted3 = |mut s: [u32; 3]| {
        s.sort_unstable();
        s
    };
    let mut first_of: HashMap<u32, u32> = HashMap::new();
    for k in 0..n as u32 {
        let src = encoded.source_vertex[k as usize];
        let first = *first_of.entry(src).or_insert(k);
        match c.predictors[k as usize] {
            Predictor::None => assert_eq!(first, k),
            Predictor::Neighbour(j) => {
                assert!(j < k);
                assert!(has_edge.contains(&(j, k)), "Neighbour({j}) of {k} is not adjacent");
                assert_eq!(first, k);
            }
            Predictor::Parallelogram { left, right, base } => {
                assert!(left < k && right < k && base < k);
                assert!(sets.contains(&sorted3([left, right, base])), "base triangle of {k} missing");
                assert!(sets.contains(&sorted3([left, right, k])), "triangle of {k} on its gate missing");
                assert_eq!(first, k);
            }
            Predictor::CopyOf(j) => {
                assert!(j < k);
                assert_eq!(j, first, "CopyOf names the first copy");
                assert_eq!(c.input_vertex[j as usize], c.input_vertex[k as usize]);
                assert!(!matches!(c.predictors[j as usize], Predictor::CopyOf(_)));
            }
        }
    }
}

/// Deterministic pseudo-random numbers.
pub struct Lcg(pub u64);

impl Lcg {
    pub fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        self.0 >> 33
    }
    pub fn below(&mut self, n: u64) -> u64 {
        self.next() % n
    }
}

/// An `nx` × `ny` grid of quads split into triangles (vertices row-major).
pub fn grid(nx: u32, ny: u32) -> (usize, Vec<[u32; 3]>) {
    let id = |i: u32, j: u32| j * (nx + 1) + i;
    let mut tris = Vec::new();
    for j in 0..ny {
        for i in 0..nx {
            tris.push([id(i, j), id(i + 1, j), id(i + 1, j + 1)]);
            tris.push([id(i, j), id(i + 1, j + 1), id(i, j + 1)]);
        }
    }
    (((nx + 1) * (ny + 1)) as usize, tris)
}

/// A torus (genus 1) of `nu` × `nv` quads.
pub fn torus(nu: u32, nv: u32) -> (usize, Vec<[u32; 3]>) {
    let id = |i: u32, j: u32| (j % nv) * nu + (i % nu);
    let mut tris = Vec::new();
    for j in 0..nv {
        for i in 0..nu {
            tris.push([id(i, j), id(i + 1, j), id(i + 1, j + 1)]);
            tris.push([id(i, j), id(i + 1, j + 1), id(i, j + 1)]);
        }
    }
    ((nu * nv) as usize, tris)
}
