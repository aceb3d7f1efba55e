//! Limits: streams whose counts ask for far more than their bytes can hold are refused before
//! anything large is allocated, and a ~100-byte stream cannot make the decoder use more than a
//! few MiB. Peak memory is read from /proc/self/status (VmHWM), so this binary holds one test
//! only: tests of one binary run in parallel threads and would share the figure.

use coddyac::codec::basis::{self, BasisModels, QuantisedBasis};
use coddyac::codec::entropy::{BitModel, IntModel, RangeEncoder};
use coddyac::codec::stream::{tag, StreamWriter};
use coddyac::codec::{self, connectivity, features, ErrorKind};

fn head(v: u32, f: u32, k: u32, seg: u32, step: f32) -> Vec<u8> {
    let mut h = Vec::new();
    for x in [v, f, k, seg] {
        h.extend_from_slice(&x.to_le_bytes());
    }
    h.extend_from_slice(&step.to_le_bytes());
    h
}

/// A well-formed stream of `v` isolated vertices, one frame, one cluster whose basis is empty
/// (every vertex at the cluster mean): the most output per stream byte our format allows.
fn isolated_vertices(v: u32) -> Vec<u8> {
    isolated_vertices_claiming(v, v)
}

/// The same with the header claiming `claimed` vertices.
fn isolated_vertices_claiming(v: u32, claimed: u32) -> Vec<u8> {
    let mut enc = RangeEncoder::new();
    IntModel::new().encode_unsigned(&mut enc, v); // welding map: identity
    enc.encode_bit(&mut BitModel::default(), true);
    let conn = connectivity::encode(v as usize, &[], true, &mut enc).unwrap().connectivity;
    let conn_bytes = enc.finish();
    let mut enc = RangeEncoder::new();
    features::encode_labels(&mut enc, &conn.predictors, &vec![0; conn.predictors.len()], 1);
    features::encode_step_exponents(&mut enc, &[0]);
    let labels = enc.finish();
    let mut enc = RangeEncoder::new();
    basis::encode(&mut enc, &mut BasisModels::default(), &QuantisedBasis { mean: vec![0; 3], exponents: vec![], vectors: vec![] });
    let basis_bytes = enc.finish();
    let mut w = StreamWriter::default();
    w.section(tag::HEADER, head(claimed, 1, 1, 1, 1.0));
    w.section(tag::TIMES, [1u32.to_le_bytes(), 0f32.to_le_bytes()].concat());
    w.section(tag::CONNECTIVITY, conn_bytes);
    w.section(tag::LABELS, labels);
    w.section(tag::BASIS, basis_bytes);
    w.section(tag::FEATURES, RangeEncoder::new().finish());
    w.finish()
}

/// Peak resident memory of this process so far, in KiB.
fn peak_rss_kib() -> u64 {
    let s = std::fs::read_to_string("/proc/self/status").unwrap();
    let line = s.lines().find(|l| l.starts_with("VmHWM:")).unwrap();
    line.split_whitespace().nth(1).unwrap().parse().unwrap()
}

fn limit_error(bytes: &[u8]) -> (String, String) {
    let e = match codec::decode(bytes) {
        Ok(d) => panic!("{} bytes decoded to {} vertices", bytes.len(), d.animation.vertex_count),
        Err(e) => e,
    };
    assert!(matches!(e.kind(), ErrorKind::LimitExceeded { .. }), "{e}");
    (e.section().to_string(), e.to_string())
}

#[test]
fn huge_counts_in_small_streams_are_refused_cheaply() {
    // Craft everything first, so that the peak measured afterwards is the decoder's.
    // Welding map and connectivity of 2^20 vertices, header likewise: ~1.5 KB, within the limit
    // (isolated vertices cost the connectivity coder ~0.012 bits each), but the same header
    // over the sections of 50,000 vertices (~100 bytes) is refused before decoding them.
    let big = isolated_vertices_claiming(50_000, 1 << 20);
    let mut small_ok = None;
    // The largest isolated-vertex stream the size limit lets through (its length barely moves with v).
    let mut v = 60_000u32;
    while v > 0 {
        let s = isolated_vertices(v);
        if (v as u64) <= 1024 * s.len() as u64 {
            small_ok = Some((v, s));
            break;
        }
        v -= 1_000;
    }
    let (ok_v, ok) = small_ok.unwrap();
    let mut headers = Vec::new();
    for (v, f) in [(1u32 << 24, 16u32), (1 << 24, 1), (1, 1 << 20), (1 << 16, 1 << 12)] {
        let mut w = StreamWriter::default();
        w.section(tag::HEADER, head(v, f, 1, 256, 1.0));
        w.section(tag::TIMES, [1u32.to_le_bytes(), 0f32.to_le_bytes()].concat());
        headers.push(w.finish());
    }
    let before = peak_rss_kib();

    for h in &headers {
        assert!(h.len() < 100);
        let (section, msg) = limit_error(h);
        assert_eq!(section, "HEAD", "{msg}");
    }
    let (section, msg) = limit_error(&big);
    assert_eq!(section, "HEAD");
    assert!(msg.contains("stream's size"), "{msg}");
    eprintln!("{} byte stream claiming 2^20 vertices: {msg}", big.len());

    // A valid stream that decodes; its output is what the size limit allows.
    let d = codec::decode(&ok).unwrap_or_else(|e| panic!("{} isolated vertices: {e}", ok_v));
    assert_eq!(d.animation.vertex_count, ok_v as usize);
    assert!(d.animation.positions.iter().all(|&x| x == 0.0));
    drop(d);
    let grown_kib = peak_rss_kib().saturating_sub(before);
    eprintln!("{} byte stream of {ok_v} vertices decoded; peak RSS grew by {grown_kib} KiB", ok.len());
    assert!(ok.len() < 200, "{} bytes", ok.len());
    // Few MiB: its positions alone are 12 bytes a vertex (1.4 MiB); the decoder's working set
    // (welding map, connectivity, labels, predictors) a small multiple of that.
    assert!(grown_kib < 8 * 1024, "peak RSS grew by {grown_kib} KiB for a {} byte stream", ok.len());
}
