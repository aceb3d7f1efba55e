//! The codec on the project's own samples: exact connectivity, determinism, error
//! falling with bits, safety on truncated and corrupted streams.

use coddyac::codec::{self, CodecError, Params};
use coddyac::{metrics, samples, Animation};

fn sample(name: &str) -> Animation {
    samples::generate(name).expect("known sample")
}

fn normalised(tris: &[[u32; 3]]) -> Vec<[u32; 3]> {
    let mut v: Vec<[u32; 3]> = tris
        .iter()
        .map(|t| {
            let r = (0..3).min_by_key(|&r| t[r]).unwrap();
            [t[r], t[(r + 1) % 3], t[(r + 2) % 3]]
        })
        .collect();
    v.sort_unstable();
    v
}

#[test]
fn round_trip_keeps_connectivity_and_bounds_error() {
    for name in samples::NAMES {
        let a = sample(name);
        let bytes = codec::encode(&a, &Params::default()).unwrap();
        let d = codec::decode(&bytes).unwrap();
        assert_eq!(d.animation.vertex_count, a.vertex_count);
        assert_eq!(d.animation.frame_count, a.frame_count);
        assert_eq!(normalised(&d.animation.triangles), normalised(&a.triangles), "{name}");
        assert_eq!(d.animation.times, a.times);
        assert_eq!(d.labels.len(), a.vertex_count);
        let kg = metrics::kg(&a, &d.animation).unwrap();
        assert!(kg < 5.0, "{name}: KG {kg}");
        // Decoding twice gives the same frames.
        let again = codec::decode(&bytes).unwrap();
        assert_eq!(again.animation.positions, d.animation.positions);
    }
}

#[test]
fn error_falls_as_bits_rise() {
    let a = sample("waving_cloth");
    let mut last = f64::INFINITY;
    for (pca, bits) in [(0.2, 6u8), (0.05, 9), (0.01, 12), (0.002, 15)] {
        let p = Params { pca_error: pca, feature_bits: bits, basis_bits: bits, ..Params::default() };
        let e = codec::encode_with_report(&a, &p).unwrap();
        let d = codec::decode(&e.bytes).unwrap();
        let kg = metrics::kg(&a, &d.animation).unwrap();
        assert!(kg < last, "KG {kg} did not fall below {last} at {bits} bits");
        last = kg;
    }
    assert!(last < 0.05, "finest setting still has KG {last}");
}

#[test]
fn same_bytes_for_one_and_two_threads() {
    let a = sample("twisting_bar");
    let run = |n| {
        rayon::ThreadPoolBuilder::new().num_threads(n).build().unwrap().install(|| codec::encode(&a, &Params::default()).unwrap())
    };
    assert_eq!(run(1), run(2));
    // The feature fit solves each cluster on its own, in a fixed order.
    let fitted = Params { edge_fit_weight: 10.0, edge_metric_weight: 4.0, ..Params::default() };
    let run = |n| rayon::ThreadPoolBuilder::new().num_threads(n).build().unwrap().install(|| codec::encode(&a, &fitted).unwrap());
    assert_eq!(run(1), run(2));
}

#[test]
fn the_edge_fit_lowers_sted_at_the_same_basis() {
    // Encoder only: the same basis and the same section layout; the feature vectors move
    // within the basis, which lowers STED (what the fit aims at) for a little more KG.
    for name in samples::NAMES {
        let a = sample(name);
        let p = Params { pca_error: 0.05, feature_bits: 12, basis_bits: 12, signal_deblocking: false, ..Params::default() };
        let plain = codec::encode_with_report(&a, &p).unwrap();
        let fitted = codec::encode_with_report(&a, &Params { edge_fit_weight: 10.0, ..p.clone() }).unwrap();
        assert_eq!(plain.report.sections.basis, fitted.report.sections.basis, "{name}: the fit moved the basis");
        let sted = |bytes: &[u8]| metrics::sted(&a, &codec::decode(bytes).unwrap().animation, &Default::default()).unwrap().sted;
        let (s0, s1) = (sted(&plain.bytes), sted(&fitted.bytes));
        assert!(s1 < s0, "{name}: STED {s1} with the fit, {s0} without");
    }
}

#[test]
fn segments_cover_long_clips() {
    let a = sample("bending_tube");
    let p = Params { segment_frames: 16, ..Params::default() };
    let e = codec::encode_with_report(&a, &p).unwrap();
    assert_eq!(e.report.basis_sizes.len(), a.frame_count.div_ceil(16));
    let d = codec::decode(&e.bytes).unwrap();
    assert!(metrics::kg(&a, &d.animation).unwrap() < 5.0);
}

#[test]
fn every_truncated_prefix_fails() {
    let a = sample("bending_tube");
    let p = Params { clusters: 4, ..Params::default() };
    let bytes = codec::encode(&a, &p).unwrap();
    for n in 0..bytes.len() {
        assert!(codec::decode(&bytes[..n]).is_err(), "prefix of {n} bytes decoded");
    }
    let mut longer = bytes.clone();
    longer.push(0);
    assert!(codec::decode(&longer).is_err(), "trailing byte accepted");
}

#[test]
fn random_byte_flips_never_panic() {
    let a = sample("bending_tube");
    let bytes = codec::encode(&a, &Params { clusters: 4, ..Params::default() }).unwrap();
    let mut seed = 0x1234_5678u64;
    let mut errors = 0;
    for _ in 0..2000 {
        seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        let mut b = bytes.clone();
        let at = (seed >> 33) as usize % b.len();
        b[at] ^= 1 << ((seed >> 20) % 8);
        match codec::decode(&b) {
            Ok(d) => assert_eq!(d.animation.positions.len(), a.positions.len()),
            Err(_) => errors += 1,
        }
    }
    assert!(errors > 0, "no flip was detected at all");
}

#[test]
fn version_and_magic_are_checked() {
    let a = sample("bending_tube");
    let mut bytes = codec::encode(&a, &Params::default()).unwrap();
    bytes[4] += 1;
    let e: CodecError = codec::decode(&bytes).unwrap_err();
    assert!(e.to_string().contains(&format!("version 2.{} is not supported", codec::stream::VERSION_MINOR)), "{e}");
    bytes[4] -= 1;
    bytes[0] = b'X';
    assert!(codec::decode(&bytes).unwrap_err().to_string().contains("bad magic"));
}

#[test]
fn bad_parameters_are_refused() {
    let a = sample("bending_tube");
    for p in [
        Params { clusters: 0, ..Params::default() },
        Params { feature_bits: 0, ..Params::default() },
        Params { pca_error: f64::NAN, ..Params::default() },
        Params { segment_frames: 0, ..Params::default() },
        Params { edge_fit_weight: f64::NAN, ..Params::default() },
        Params { edge_fit_weight: -1.0, ..Params::default() },
        Params { edge_fit_weight: 1e9, ..Params::default() },
    ] {
        assert!(codec::encode(&a, &p).is_err());
    }
}

#[test]
fn signalled_deblocking_never_makes_a_frame_worse() {
    use coddyac::codec::DeblockMode;
    use coddyac::deblock::DeblockParams;
    for name in samples::NAMES {
        let a = sample(name);
        // A coarse setting, where clusters leave steps at their borders.
        let p = Params { pca_error: 0.1, feature_bits: 8, basis_bits: 7, clusters: 8, ..Params::default() };
        let bytes = codec::encode(&a, &p).unwrap();
        let plain = codec::decode(&bytes).unwrap();
        let s = plain.signalling.clone().expect("the encoder signals deblocking by default");
        assert_eq!(s.flags.len(), a.frame_count);
        let mut signalled = plain.clone();
        signalled.deblock(DeblockMode::Signalled, &DeblockParams::default()).unwrap();
        let ctx = metrics::StedContext::new(&a, &Default::default()).unwrap();
        for f in 0..a.frame_count {
            let (x, y) = (ctx.spatial_frame_sum(f, plain.animation.frame(f)), ctx.spatial_frame_sum(f, signalled.animation.frame(f)));
            if s.flags[f] {
                assert!(y < x, "{name} frame {f}: flagged but STED_s {y} not below {x}");
            } else {
                assert_eq!(plain.animation.frame(f), signalled.animation.frame(f), "{name} frame {f} changed without a flag");
            }
        }
        // Without signalling there is no DBLK section, and `Signalled` then changes nothing.
        let quiet = codec::decode(&codec::encode(&a, &Params { signal_deblocking: false, ..p.clone() }).unwrap()).unwrap();
        assert!(quiet.signalling.is_none());
    }
}

#[test]
fn deblocking_is_independent_of_thread_count() {
    use coddyac::codec::DeblockMode;
    use coddyac::deblock::DeblockParams;
    let a = sample("waving_cloth");
    let d = codec::decode(&codec::encode(&a, &Params { clusters: 8, ..Params::default() }).unwrap()).unwrap();
    let run = |n, mode| {
        rayon::ThreadPoolBuilder::new().num_threads(n).build().unwrap().install(|| {
            let mut x = d.clone();
            x.deblock(mode, &DeblockParams::default()).unwrap();
            x.animation.positions
        })
    };
    for mode in [DeblockMode::Paper, DeblockMode::Signalled, DeblockMode::Smoothed] {
        assert_eq!(run(1, mode), run(2, mode));
    }
}
