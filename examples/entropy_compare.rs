//! Our adaptive binary range coder against zstd and constriction on the same symbols.
//!
//! For each animation (default: horse-gallop, samba, crane, pcow from `../shared/data`, or the
//! files given), at the medium preset, this encodes with recording range encoders
//! (`codec::encode_recorded`), so that every value a model codes is listed with its
//! context (one per model instance), section by section: connectivity (welding, CLERS
//! symbols and their flags, order map, corner choices), labels (cluster labels and step
//! exponents), basis (mean and basis-vector residuals), features (feature residuals). It
//! checks that the recorded sections have exactly the bytes of `codec::encode`, then codes
//! the same values with
//! 1. our coder: the section's bytes;
//! 2. zstd level 19 of the values as little-endian i32, and as zigzag LEB128 varints;
//! 3. constriction's range coder with one static categorical model per context (two passes:
//!    counts, then code); the payload, and the cost of sending the tables (per context the
//!    number of distinct values, then each value's gap from the previous and its count, in
//!    Elias-gamma codes) apart. constriction has no adaptive model of its own; an adaptive
//!    variant would rebuild a categorical model per symbol, so none is shown.
//!
//! Run: `cargo run --release --example entropy_compare [FILE.glb ...]`

use coddyac::codec::entropy::Recording;
use coddyac::codec::{self, Params, Quality};
use coddyac::gltf::ReadOptions;
use coddyac::pipeline;
use constriction::stream::model::DefaultNonContiguousCategoricalEncoderModel;
use constriction::stream::queue::DefaultRangeEncoder;
use constriction::stream::Encode;
use std::collections::BTreeMap;
use std::path::PathBuf;

struct Section {
    name: &'static str,
    bytes: usize,
    recording: Recording,
}

fn zigzag(v: i64) -> u64 {
    ((v << 1) ^ (v >> 63)) as u64
}

fn zstd19(bytes: &[u8]) -> usize {
    zstd::bulk::compress(bytes, 19).expect("zstd").len()
}

fn zstd_i32(r: &Recording) -> usize {
    let b: Vec<u8> = r.symbols.iter().flat_map(|&(_, v)| (v as i32).to_le_bytes()).collect();
    zstd19(&b)
}

fn zstd_varint(r: &Recording) -> usize {
    let mut b = Vec::with_capacity(r.symbols.len() * 2);
    for &(_, v) in &r.symbols {
        let mut z = zigzag(v);
        loop {
            let byte = (z & 0x7f) as u8;
            z >>= 7;
            if z == 0 {
                b.push(byte);
                break;
            }
            b.push(byte | 0x80);
        }
    }
    zstd19(&b)
}

fn gamma_bits(n: u64) -> u64 {
    // Elias gamma of n ≥ 1.
    2 * (63 - n.max(1).leading_zeros() as u64) + 1
}

/// constriction's range coder, one static categorical model per context: (payload bytes,
/// table bytes).
fn constriction_static(r: &Recording) -> (usize, usize) {
    let mut counts: Vec<BTreeMap<i64, u64>> = vec![BTreeMap::new(); r.contexts.len()];
    for &(c, v) in &r.symbols {
        *counts[c as usize].entry(v).or_default() += 1;
    }
    let mut table_bits = 0u64;
    let mut models = Vec::with_capacity(counts.len());
    for c in &counts {
        table_bits += gamma_bits(c.len() as u64);
        let mut prev: Option<i64> = None;
        for (&v, &n) in c {
            table_bits += gamma_bits(match prev {
                None => zigzag(v) + 1,
                Some(p) => (v - p) as u64,
            });
            table_bits += gamma_bits(n);
            prev = Some(v);
        }
        // A context with one value costs nothing to code.
        models.push((c.len() > 1).then(|| {
            let symbols: Vec<i64> = c.keys().copied().collect();
            let total: u64 = c.values().sum();
            let probs: Vec<f64> = c.values().map(|&n| n as f64 / total as f64).collect();
            DefaultNonContiguousCategoricalEncoderModel::from_symbols_and_floating_point_probabilities_fast(symbols, &probs, None)
                .expect("a categorical model")
        }));
    }
    let mut enc = DefaultRangeEncoder::new();
    for &(c, v) in &r.symbols {
        if let Some(m) = &models[c as usize] {
            enc.encode_symbol(v, m).expect("constriction encodes a symbol of its model");
        }
    }
    let words = enc.into_compressed().expect("constriction flushes");
    (words.len() * 4, table_bits.div_ceil(8) as usize)
}

fn main() {
    let args: Vec<PathBuf> = std::env::args().skip(1).map(PathBuf::from).collect();
    let data = PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../shared/data"));
    let files = if args.is_empty() {
        ["horse-gallop", "samba", "crane", "pcow"].iter().map(|n| data.join(n).join(format!("{n}.glb"))).collect()
    } else {
        args
    };
    let params = Params::preset(Quality::Medium);
    println!("| file | section | values | contexts | ours (B) | zstd-19 i32 (B) | zstd-19 varint (B) | constriction static (B) | + tables (B) |");
    println!("|---|---|---:|---:|---:|---:|---:|---:|---:|");
    let mut totals = [0usize; 5];
    let mut failed = false;
    for file in &files {
        let name = file.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
        let loaded = match pipeline::load(file, &ReadOptions::default()) {
            Ok(l) => l,
            Err(e) => {
                eprintln!("{}: {e}", file.display());
                failed = true;
                continue;
            }
        };
        let anim = &loaded.items[0].1;
        let real = codec::encode_with_report(anim, &params).expect("encode");
        let (recorded, recordings) = codec::encode_recorded(anim, &params).expect("encode");
        let r = &recorded.report.sections;
        let sizes = [r.connectivity, r.labels, r.basis, r.features];
        let sections: Vec<Section> =
            recordings.into_iter().zip(sizes).map(|((name, recording), bytes)| Section { name, bytes, recording }).collect();
        let s = &real.report.sections;
        let expected = [s.connectivity, s.labels, s.basis, s.features];
        let mut sum = [0usize; 5];
        for (sec, &want) in sections.iter().zip(&expected) {
            if sec.bytes != want {
                // The stages here must be the encoder's: otherwise the symbols are not its symbols.
                eprintln!("{name}: {}: recorded {} B but the encoder writes {want} B; this example no longer follows src/codec/encoder.rs", sec.name, sec.bytes);
                failed = true;
            }
            let r = &sec.recording;
            let (zi, zv) = (zstd_i32(r), zstd_varint(r));
            let (cp, ct) = constriction_static(r);
            println!("| {name} | {} | {} | {} | {} | {zi} | {zv} | {cp} | {} |", sec.name, r.symbols.len(), r.contexts.len(), sec.bytes, cp + ct);
            for (t, x) in sum.iter_mut().zip([sec.bytes, zi, zv, cp, cp + ct]) {
                *t += x;
            }
        }
        println!("| {name} | **all four** | | | **{}** | **{}** | **{}** | **{}** | **{}** |", sum[0], sum[1], sum[2], sum[3], sum[4]);
        for (t, x) in totals.iter_mut().zip(sum) {
            *t += x;
        }
    }
    println!("| **all files** | | | | **{}** | **{}** | **{}** | **{}** | **{}** |", totals[0], totals[1], totals[2], totals[3], totals[4]);
    if failed {
        std::process::exit(1);
    }
}
