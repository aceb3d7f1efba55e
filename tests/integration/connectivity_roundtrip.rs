//! Round trips of Edgebreaker connectivity coding on synthetic meshes, truncation and
//! corruption robustness.

use crate::connectivity_common;

use coddyac::codec::connectivity::{decode, ConnectivityError, Limits, Predictor};
use coddyac::codec::entropy::{IntModel, RangeDecoder, RangeEncoder};
use connectivity_common::*;

fn both(v: usize, tris: &[[u32; 3]]) -> RoundTrip {
    round_trip(v, tris, false);
    round_trip(v, tris, true)
}

#[test]
fn tetrahedron() {
    let tris = [[0, 2, 1], [0, 1, 3], [1, 2, 3], [2, 0, 3]];
    let r = both(4, &tris);
    let c = &r.decoded;
    assert_eq!(c.coded_vertex_count(), 4);
    assert_eq!(c.manifold_triangle_count, 4, "a closed manifold needs no extras");
    assert_eq!(c.predictors[0], Predictor::None);
    assert!(matches!(c.predictors[3], Predictor::Parallelogram { .. }));
}

#[test]
fn grid_with_boundary() {
    let (v, tris) = grid(12, 9);
    let r = both(v, &tris);
    assert_eq!(r.decoded.manifold_triangle_count, tris.len());
    assert_eq!(r.decoded.coded_vertex_count(), v, "no splits on a grid");
    let parallelograms = r.decoded.predictors.iter().filter(|p| matches!(p, Predictor::Parallelogram { .. })).count();
    // Only vertices entered over a boundary edge lack a parallelogram.
    assert!(parallelograms > v / 2, "{parallelograms} of {v}");
}

#[test]
fn grid_with_holes() {
    let (v, all) = grid(14, 14);
    // Remove three separate interior 2×2 blocks of quads (triangle t is in quad t/2).
    let holes = [(3u32, 3u32), (9, 4), (5, 10)];
    let tris: Vec<[u32; 3]> = all
        .iter()
        .enumerate()
        .filter(|(t, _)| {
            let (i, j) = ((*t as u32 / 2) % 14, (*t as u32 / 2) / 14);
            !holes.iter().any(|&(hi, hj)| (hi..hi + 2).contains(&i) && (hj..hj + 2).contains(&j))
        })
        .map(|(_, t)| *t)
        .collect();
    assert_eq!(tris.len(), all.len() - 24);
    let r = both(v, &tris);
    assert_eq!(r.decoded.manifold_triangle_count, tris.len());
}

#[test]
fn torus_has_handles() {
    for (nu, nv) in [(3, 3), (8, 5), (20, 13)] {
        let (v, tris) = torus(nu, nv);
        let r = both(v, &tris);
        assert_eq!(r.decoded.manifold_triangle_count, tris.len());
        assert_eq!(r.decoded.coded_vertex_count(), v);
        assert!(r.encoded.symbol_counts[5] >= 1, "a handle needs an M: {:?}", r.encoded.symbol_counts);
    }
}

#[test]
fn two_components_and_isolated_vertices() {
    let (v1, t1) = grid(5, 4);
    let (v2, t2) = torus(6, 5);
    // Interleave: isolated vertices at the start, between and after the two parts.
    let off1 = 3u32;
    let off2 = off1 + v1 as u32 + 2;
    let mut tris: Vec<[u32; 3]> = t1.iter().map(|t| t.map(|i| i + off1)).collect();
    tris.extend(t2.iter().map(|t| t.map(|i| i + off2)));
    let v = off2 as usize + v2 + 4;
    let r = both(v, &tris);
    let c = &r.decoded;
    let nones = c.predictors.iter().filter(|p| **p == Predictor::None).count();
    assert_eq!(nones, 2 + 3 + 2 + 4, "one per component plus one per isolated vertex");
    // Isolated vertices come last.
    assert!(c.predictors[c.coded_vertex_count() - 9..].iter().all(|p| *p == Predictor::None));
}

#[test]
fn non_manifold_fan_and_bow_tie() {
    // Four triangles on edge (0,1), both orientations.
    let fan = [[0, 1, 2], [1, 0, 3], [0, 1, 4], [1, 0, 5], [0, 6, 1]];
    let r = both(7, &fan);
    assert!(r.decoded.manifold_triangle_count >= 2);
    // Bow-tie: two triangles touching at vertex 0, plus a fan of three touching at 0.
    let bow = [[0, 1, 2], [0, 3, 4], [0, 5, 6], [0, 6, 7], [0, 7, 5]];
    let r = both(8, &bow);
    let copies = r.decoded.predictors.iter().filter(|p| matches!(p, Predictor::CopyOf(_))).count();
    assert_eq!(copies, 2, "vertex 0 split into three fans");
    assert_eq!(r.decoded.manifold_triangle_count, 5);
}

#[test]
fn degenerate_duplicate_and_flipped_triangles() {
    let (v, mut tris) = grid(6, 6);
    let base = tris.clone();
    tris.push([3, 3, 4]); // degenerate
    tris.push([5, 9, 5]);
    tris.push(base[7]); // exact duplicate
    tris.push([base[10][1], base[10][2], base[10][0]]); // duplicate, rotated
    tris.push([base[12][0], base[12][2], base[12][1]]); // duplicate, opposite orientation
                                                        // Inconsistent orientation: flip a few triangles in place.
    for i in [20, 21, 40, 55] {
        let t = tris[i];
        tris[i] = [t[0], t[2], t[1]];
    }
    let r = both(v, &tris);
    assert_eq!(r.decoded.triangles.len(), tris.len());
    assert_eq!(r.decoded.triangles.len() - r.decoded.manifold_triangle_count, 5, "5 extras");
}

#[test]
fn moebius_strip() {
    // Non-orientable: one triangle has to become an extra or be flipped apart.
    let n = 8u32;
    let mut tris = Vec::new();
    for i in 0..n {
        let (a, b) = (i, i + n);
        let (c, d) = if i + 1 == n { (n, 0) } else { (i + 1, i + 1 + n) };
        tris.push([a, c, b]);
        tris.push([b, c, d]);
    }
    both(2 * n as usize, &tris);
}

#[test]
fn random_soups() {
    let mut rng = Lcg(12345);
    let (mut symbols, mut copies, mut extras) = ([0usize; 6], 0, 0);
    for round in 0..60 {
        let v = 3 + rng.below(60) as usize;
        let n = rng.below(250) as usize;
        let tris: Vec<[u32; 3]> = (0..n).map(|_| [0, 1, 2].map(|_| rng.below(v as u64) as u32)).collect();
        let r = round_trip(v, &tris, round % 2 == 0);
        assert_eq!(r.decoded.triangles.len(), n);
        for (s, c) in symbols.iter_mut().zip(r.encoded.symbol_counts) {
            *s += c;
        }
        copies += r.decoded.predictors.iter().filter(|p| matches!(p, Predictor::CopyOf(_))).count();
        extras += r.decoded.triangles.len() - r.decoded.manifold_triangle_count;
    }
    // The soups exercise every symbol, splits and extras.
    assert!(symbols.iter().all(|&c| c > 0), "{symbols:?}");
    assert!(copies > 0 && extras > 0);
}

#[test]
fn permuted_grid_and_empty_inputs() {
    let (v, tris) = grid(10, 10);
    let mut rng = Lcg(99);
    let mut perm: Vec<u32> = (0..v as u32).collect();
    for i in (1..v).rev() {
        perm.swap(i, rng.below(i as u64 + 1) as usize);
    }
    let permuted: Vec<[u32; 3]> = tris.iter().map(|t| t.map(|i| perm[i as usize])).collect();
    both(v, &permuted);
    both(0, &[]);
    both(5, &[]);
    both(3, &[[0, 0, 0]]);
}

#[test]
fn out_of_range_index_is_an_error() {
    let mut enc = RangeEncoder::new();
    let e = coddyac::codec::connectivity::encode(3, &[[0, 1, 3]], true, &mut enc).unwrap_err();
    assert_eq!(e, ConnectivityError::IndexOutOfRange { triangle: 0, vertex: 3, vertices: 3 });
}

#[test]
fn order_map_is_cheap_on_coherent_orders() {
    let (v, tris) = grid(40, 40);
    let (_, plain) = encode_bytes(v, &tris, false);
    let (_, ordered) = encode_bytes(v, &tris, true);
    let map_bits = (ordered.len() as f64 - plain.len() as f64) * 8.0 / v as f64;
    // A random order would cost about log2(V!)/V ≈ 9.5 bits per vertex here.
    assert!(map_bits < 4.0, "{map_bits} bits/vertex");
    let bits_per_triangle = plain.len() as f64 * 8.0 / tris.len() as f64;
    assert!(bits_per_triangle < 2.5, "{bits_per_triangle} bits/triangle");
}

#[test]
fn damaged_torus_and_large_soup() {
    // A torus with random holes and locally flipped orientation, and a large soup.
    let (v, tris) = torus(30, 24);
    let mut rng = Lcg(2024);
    let mut damaged = Vec::new();
    for &t in &tris {
        match rng.below(20) {
            0 => {}
            1 | 2 => damaged.push([t[0], t[2], t[1]]),
            _ => damaged.push(t),
        }
    }
    both(v, &damaged);
    let soup: Vec<[u32; 3]> = (0..6000).map(|_| [0, 1, 2].map(|_| rng.below(2000) as u32)).collect();
    let r = both(2000, &soup);
    assert_eq!(r.decoded.triangles.len(), soup.len());
}

fn sample_stream() -> (Vec<u8>, coddyac::codec::connectivity::Connectivity) {
    sample_stream_with(true)
}

fn sample_stream_with(preserve: bool) -> (Vec<u8>, coddyac::codec::connectivity::Connectivity) {
    let (v, mut tris) = torus(6, 5);
    let (v2, t2) = grid(4, 3);
    tris.extend(t2.iter().map(|t| t.map(|i| i + v as u32)));
    tris.push([0, 0, 1]);
    tris.push([0, 1, 2]);
    tris.push([v as u32 + 1, 0, v as u32 + 2]);
    let r = round_trip(v + v2 + 3, &tris, preserve);
    (r.bytes, r.decoded)
}

#[test]
fn truncated_streams_fail_or_match() {
    for preserve in [true, false] {
        truncated_prefixes(preserve);
    }
}

fn truncated_prefixes(preserve: bool) {
    let (bytes, full) = sample_stream_with(preserve);
    let mut identical = 0;
    for cut in 0..bytes.len() {
        let mut dec = RangeDecoder::new(&bytes[..cut]);
        if let Ok(c) = decode(&mut dec, &Limits::default()) {
            assert_eq!(c, full, "a prefix of {cut} bytes decoded to something else");
            identical += 1;
        }
    }
    // Only the flush bytes at the very end may be unnecessary.
    assert!(identical <= 5, "{identical} prefixes decode");
    let mut dec = RangeDecoder::new(&bytes);
    assert_eq!(decode(&mut dec, &Limits::default()).unwrap(), full);
}

#[test]
fn corrupt_streams_never_panic() {
    let (bytes, _) = sample_stream_with(false);
    let mut rng = Lcg(8);
    for _ in 0..1000 {
        let mut b = bytes.clone();
        let i = rng.below(b.len() as u64) as usize;
        b[i] ^= 1 << rng.below(8);
        let mut dec = RangeDecoder::new(&b);
        let _ = decode(&mut dec, &Limits::default());
    }
    let (bytes, _) = sample_stream();
    let limits = Limits { max_vertices: 10_000, max_triangles: 20_000 };
    let mut rng = Lcg(7);
    let mut errors = 0;
    for _ in 0..3000 {
        let mut b = bytes.clone();
        for _ in 0..1 + rng.below(3) {
            let i = rng.below(b.len() as u64) as usize;
            b[i] ^= 1 << rng.below(8);
        }
        let mut dec = RangeDecoder::new(&b);
        if decode(&mut dec, &limits).is_err() {
            errors += 1;
        }
    }
    assert!(errors > 1000, "most corruptions are detected ({errors})");
    for len in [0usize, 1, 7, 40, 300] {
        for _ in 0..200 {
            let b: Vec<u8> = (0..len).map(|_| rng.below(256) as u8).collect();
            let mut dec = RangeDecoder::new(&b);
            let _ = decode(&mut dec, &limits);
        }
    }
}

#[test]
fn header_counts_are_checked_against_limits() {
    let mut enc = RangeEncoder::new();
    IntModel::new().encode_unsigned(&mut enc, 5_000_000);
    let bytes = enc.finish();
    let mut dec = RangeDecoder::new(&bytes);
    let e = decode(&mut dec, &Limits { max_vertices: 1000, max_triangles: 1000 }).unwrap_err();
    assert!(matches!(e, ConnectivityError::LimitExceeded { what: "vertex count", .. }), "{e}");
}
