//! The golden stream of each format version decodes, forever, to the same frames.

use coddyac::codec;

#[path = "../golden/checksum.rs"]
mod golden_checksum;
use golden_checksum::checksum;

fn decode_golden(name: &str) -> codec::Decoded {
    let bytes = std::fs::read(format!("{}/tests/golden/{name}", env!("CARGO_MANIFEST_DIR"))).unwrap();
    codec::decode(&bytes).unwrap()
}

#[test]
fn version_1_0_golden_stream_decodes_to_its_checksum() {
    let d = decode_golden("v1.0.cdyc");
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

/// A later minor version's golden stream: its preamble says so, and it decodes to `expected`.
fn later_golden(minor: u8, expected: u64) {
    let name = format!("v1.{minor}.cdyc");
    let bytes = std::fs::read(format!("{}/tests/golden/{name}", env!("CARGO_MANIFEST_DIR"))).unwrap();
    assert_eq!(bytes[4..6], [1, minor], "a 1.{minor} stream");
    let d = decode_golden(&name);
    assert_eq!(d.animation.frame_count, 40);
    assert!(d.signalling.is_some());
    assert_eq!(checksum(&d), expected);
}

#[test]
fn version_1_1_golden_stream_decodes_to_its_checksum() {
    later_golden(1, GOLDEN_1_1);
}

/// Written by `cargo run --release --example make_golden` when version 1.1 was frozen. The
/// same as 1.0's: 1.1 changes only how the basis is predicted (losslessly), and the sample and
/// parameters are the same.
const GOLDEN_1_1: u64 = 0xcacb_ba9e_436c_542f;

#[test]
fn version_1_2_golden_stream_decodes_to_its_checksum() {
    later_golden(2, GOLDEN_1_2);
}

/// Written by `cargo run --release --example make_golden` when version 1.2 was frozen. The
/// same again: 1.2 changes only how the feature vectors are predicted (losslessly).
const GOLDEN_1_2: u64 = 0xcacb_ba9e_436c_542f;

#[test]
fn a_later_minor_version_is_refused() {
    let mut bytes = std::fs::read(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/golden/v1.2.cdyc")).unwrap();
    bytes[5] = 3;
    let e = codec::decode(&bytes).unwrap_err().to_string();
    assert!(e.contains("version 1.3 is not supported") && e.contains("1.0 to 1.2"), "{e}");
}

/// Every truncated prefix of `bytes` is refused, and 500 single flipped bits (drawn from `seed`)
/// decode to an error or to `values` coordinates, never a panic.
fn fails_cleanly(bytes: &[u8], values: usize, mut seed: u64) {
    for len in 0..bytes.len() {
        assert!(codec::decode(&bytes[..len]).is_err(), "a prefix of {len} bytes decoded");
    }
    for _ in 0..500 {
        seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        let mut b = bytes.to_vec();
        let at = (seed >> 33) as usize % b.len();
        b[at] ^= 1 << ((seed >> 20) % 8);
        if let Ok(d) = codec::decode(&b) {
            assert_eq!(d.animation.positions.len(), values);
        }
    }
}

/// A stream whose bases use lag prediction (the sample's 40 frames made two copies of its
/// first 20): every truncated prefix is refused, and no flipped bit panics.
#[test]
fn lagged_streams_fail_cleanly_when_cut_or_flipped() {
    let mut a = coddyac::samples::generate("bending_tube").unwrap();
    let n = 3 * a.vertex_count;
    let half = a.frame_count / 2;
    let (first, second) = a.positions.split_at_mut(half * n);
    second[..half * n].copy_from_slice(first);
    let p = codec::Params { clusters: 6, ..codec::Params::default() };
    let bytes = codec::encode(&a, &p).unwrap();
    let plain = codec::encode(&coddyac::samples::generate("bending_tube").unwrap(), &p).unwrap();
    assert!(bytes.len() < plain.len(), "the periodic copy codes smaller: {} against {}", bytes.len(), plain.len());
    let d = codec::decode(&bytes).unwrap();
    assert!(d.animation.positions[..half * n] == d.animation.positions[half * n..2 * half * n], "lossless lag: the copies decode alike");
    fails_cleanly(&bytes, a.positions.len(), 7);
}

/// A 1.2 stream whose three clusters all mix their prediction (a static roughness added to
/// the cloth sample's first 6 frames; `peek.py` lists the clusters): it decodes, every truncated
/// prefix is refused, and no flipped bit panics.
#[test]
fn mixed_streams_fail_cleanly_when_cut_or_flipped() {
    let bytes = std::fs::read(concat!(env!("CARGO_MANIFEST_DIR"), "/fuzz/corpus/stream_decode/rough_cloth_mixed_v1_2.cdy")).unwrap();
    assert_eq!(bytes[4..6], [1, 2]);
    let d = codec::decode(&bytes).unwrap();
    assert_eq!((d.animation.vertex_count, d.animation.frame_count), (1200, 6));
    fails_cleanly(&bytes, 1200 * 6 * 3, 11);
}
