//! The golden streams' checksum, one definition for the test that checks it
//! (`tests/integration/golden.rs`) and the example that prints it (`examples/make_golden.rs`).
use coddyac::codec;

/// FNV-1a over the bits of the decoded positions, the triangles and the labels.
pub fn checksum(d: &codec::Decoded) -> u64 {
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
