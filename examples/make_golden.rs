//! Writes the golden stream of the current format version (run once per version, when it is
//! frozen: 1.0 at fc38bb4, 1.1 with lag prediction of the basis, 1.2 with the mixed feature
//! prediction):
//! `cargo run --release --example make_golden`. The test `golden` decodes each version's.
use coddyac::codec::{self, stream, Params};

fn main() {
    let a = coddyac::samples::generate("bending_tube").expect("sample");
    let p = Params { clusters: 6, ..Params::default() };
    let bytes = codec::encode(&a, &p).expect("encode");
    let d = codec::decode(&bytes).expect("decode");
    let name = format!("tests/golden/v{}.{}.cdyc", stream::VERSION_MAJOR, stream::VERSION_MINOR);
    std::fs::write(&name, &bytes).expect("write");
    println!("{name}: {} bytes, decoded checksum {:016x}", bytes.len(), checksum(&d));
}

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
