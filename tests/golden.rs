//! The golden stream of each format version decodes, forever, to the same frames.

use coddyac::codec;

/// FNV-1a over the bits of the decoded positions, the triangles and the labels
/// (the same function as `examples/make_golden.rs`).
fn checksum(d: &codec::Decoded) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    let mut eat = |x: u32| {
        for b in x.to_le_bytes() {
            h ^= b as u64;
            h = h.wrapping_mul(0x0100_0000_01b3);
        }
    };
    d.animation.positions.iter().for_each(|p| eat(p.to_bits()));
    d.animation.triangles.iter().flatten().for_each(|&i| eat(i));
    d.labels.iter().for_each(|&l| eat(l));
    h
}

#[test]
fn version_1_0_golden_stream_decodes_to_its_checksum() {
    let bytes = std::fs::read(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/golden/v1.0.cdyc")).unwrap();
    let d = codec::decode(&bytes).unwrap();
    assert_eq!(d.animation.vertex_count, 986);
    assert_eq!(d.animation.frame_count, 40);
    assert_eq!(d.animation.triangles.len(), 1968);
    assert!(d.signalling.is_some());
    assert_eq!(checksum(&d), GOLDEN_1_0);
    // The stream is close to the sample it was made from.
    let original = coddyac::samples::generate("bending_tube").unwrap();
    assert!(coddyac::metrics::kg(&original, &d.animation).unwrap() < 2.0);
}

/// Written by `cargo run --release --example make_golden` when version 1.0 was frozen.
const GOLDEN_1_0: u64 = 0xcacb_ba9e_436c_542f;
