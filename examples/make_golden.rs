//! Writes the golden stream of the current format version (run once per version, when it is
//! frozen: 1.0 at fc38bb4, 1.1 with lag prediction of the basis, 1.2 with the mixed feature
//! prediction):
//! `cargo run --release --example make_golden`. `tests/integration/golden.rs` decodes each version's.
use coddyac::codec::{self, stream, Params};

#[path = "../tests/golden/checksum.rs"]
mod golden_checksum;
use golden_checksum::checksum;

fn main() {
    let a = coddyac::samples::generate("bending_tube").expect("sample");
    let p = Params { clusters: 6, ..Params::default() };
    let bytes = codec::encode(&a, &p).expect("encode");
    let d = codec::decode(&bytes).expect("decode");
    let name = format!("tests/golden/v{}.{}.cdyc", stream::VERSION_MAJOR, stream::VERSION_MINOR);
    std::fs::write(&name, &bytes).expect("write");
    println!("{name}: {} bytes, decoded checksum {:016x}", bytes.len(), checksum(&d));
}
