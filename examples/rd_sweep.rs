//! Rate–distortion sweep of the codec (issue 3's measurement; a benchmark, not a test).
//!
//! `cargo run --release --example rd_sweep -- FILE.glb [FILE.glb …] > table.md`
//!
//! For each file: our stream at a ladder of settings (stream bpfv, KG, STED without and
//! with signalled deblocking, encode and decode seconds); plain PCA (one cluster, basis,
//! mean and coefficients stored as float16, our connectivity) at a ladder of basis sizes;
//! and Draco with every frame its own mesh (`draco_encoder -cl 7 -qp N`, bytes summed
//! over all frames; the STED of its quantisation grid simulated exactly on our frames,
//! since Draco's mesh decoder reorders vertices). Then the ratios the issue asks for: our
//! bpfv at the STED of Draco `-qp 12` against Draco's, and at equal STED against plain PCA.

use coddyac::codec::{self, pca, DeblockMode, Params};
use coddyac::deblock::DeblockParams;
use coddyac::metrics::{self, StedContext};
use coddyac::Animation;
use rayon::prelude::*;
use std::path::Path;
use std::process::Command;
use std::time::Instant;

/// The ladder of settings: (pca_error, clusters, feature_bits, basis_bits), coarse to fine.
const LADDER: &[(f64, usize, u8, u8)] = &[
    (0.15, 12, 8, 8),
    (0.08, 16, 9, 9),
    (0.05, 16, 10, 10),
    (0.03, 24, 10, 11),
    (0.02, 24, 11, 11),
    (0.012, 32, 12, 12),
    (0.006, 32, 13, 13),
    (0.003, 32, 14, 14),
];

struct Point {
    bpfv: f64,
    kg: f64,
    sted: f64,
}

fn main() {
    let files: Vec<String> = std::env::args().skip(1).collect();
    if files.is_empty() {
        eprintln!("usage: rd_sweep FILE.glb [FILE.glb …]");
        std::process::exit(2);
    }
    println!("# Rate–distortion sweep\n\nCommand: `cargo run --release --example rd_sweep -- {}`\n", files.join(" "));
    println!("Stream bpfv counts the whole Coddyac stream (header, frame times, connectivity with the vertex order map, labels, basis, features, deblocking flags). STED and KG against the input; `sig.` = with the signalled deblocking the decoder applies by default.\n");
    for file in &files {
        sweep(file);
    }
}

fn sweep(file: &str) {
    let loaded = coddyac::pipeline::load(Path::new(file), &Default::default()).expect("readable input");
    let a = &loaded.items[0].1;
    let (v, f) = (a.vertex_count, a.frame_count);
    let ctx = StedContext::new(a, &Default::default()).expect("STED context");
    let name = Path::new(file).file_stem().unwrap().to_string_lossy().to_string();
    println!("## {name} ({v} vertices, {f} frames)\n");
    println!("| setting (error, K, feature bits, basis bits) | bytes | bpfv | KG | STED | KG sig. | STED sig. | flagged | encode s | decode s |");
    println!("|---|---|---|---|---|---|---|---|---|---|");
    let mut ours = Vec::new();
    let mut conn_bytes = 0;
    for &(e, k, fb, bb) in LADDER {
        let p = Params { pca_error: e, clusters: k, feature_bits: fb, basis_bits: bb, ..Params::default() };
        let t = Instant::now();
        let enc = codec::encode_with_report(a, &p).expect("encode");
        let te = t.elapsed().as_secs_f64();
        let t = Instant::now();
        let d = codec::decode(&enc.bytes).expect("decode");
        let td = t.elapsed().as_secs_f64();
        conn_bytes = enc.report.sections.connectivity;
        let mut s = d.clone();
        s.deblock(DeblockMode::Signalled, &DeblockParams::default()).expect("deblock");
        let (plain, sig) = (ctx.sted(&d.animation.positions).unwrap(), ctx.sted(&s.animation.positions).unwrap());
        let (kg, kgs) = (metrics::kg(a, &d.animation).unwrap(), metrics::kg(a, &s.animation).unwrap());
        let bpfv = metrics::bpfv(enc.bytes.len(), v, f);
        let flagged = d.signalling.as_ref().map_or(0, |x| x.flags.iter().filter(|&&b| b).count());
        println!(
            "| {e}, {k}, {fb}, {bb} | {} | {bpfv:.4} | {kg:.4} | {:.5} | {kgs:.4} | {:.5} | {flagged}/{f} | {te:.2} | {td:.2} |",
            enc.bytes.len(), plain.sted, sig.sted
        );
        ours.push(Point { bpfv, kg: kgs, sted: sig.sted });
    }

    println!("\nPlain PCA (one cluster, float16 mean, basis and coefficients, our connectivity of {conn_bytes} B):\n");
    println!("| N | bytes | bpfv | KG | STED |\n|---|---|---|---|---|");
    let mut plain_pca = Vec::new();
    for n in [2usize, 4, 8, 12, 16, 24, 32, 48, 64, 96] {
        if n >= v.min(3 * f) {
            break;
        }
        let (decoded, bytes) = plain_pca_f16(a, n, conn_bytes);
        let sted = ctx.sted(&decoded.positions).unwrap().sted;
        let kg = metrics::kg(a, &decoded).unwrap();
        let bpfv = metrics::bpfv(bytes, v, f);
        println!("| {n} | {bytes} | {bpfv:.4} | {kg:.4} | {sted:.5} |");
        plain_pca.push(Point { bpfv, kg, sted });
    }

    println!("\nDraco, every frame its own mesh (`draco_encoder -cl 7 -qp N`, bytes summed over {f} frames; STED of its quantisation grid):\n");
    println!("| qp | bytes | bpfv | KG | STED |\n|---|---|---|---|---|");
    let mut draco12 = None;
    for qp in [10u32, 11, 12, 13, 14] {
        let bytes = draco_bytes(a, qp);
        let q = draco_quantise(a, qp);
        let sted = ctx.sted(&q.positions).unwrap().sted;
        let kg = metrics::kg(a, &q).unwrap();
        let bpfv = bytes.map(|b| metrics::bpfv(b, v, f));
        println!(
            "| {qp} | {} | {} | {kg:.4} | {sted:.5} |",
            bytes.map_or("draco_encoder not found".into(), |b| b.to_string()),
            bpfv.map_or("-".into(), |b| format!("{b:.3}"))
        );
        if qp == 12 {
            draco12 = bpfv.map(|b| (b, sted));
        }
    }
    println!();
    if let Some((bpfv, sted)) = draco12 {
        match bpfv_at(&ours, sted) {
            Some(x) => println!("- At Draco `-qp 12`'s STED {sted:.5}: ours {x:.4} bpfv against Draco's {bpfv:.3}: **{:.1}× smaller** (target ≥ 20×).", bpfv / x),
            None => println!("- Draco `-qp 12`'s STED {sted:.5} is outside our ladder."),
        }
    }
    for target in [0.02, 0.01] {
        if let (Some(x), Some(y)) = (bpfv_at(&ours, target), bpfv_at(&plain_pca, target)) {
            println!("- At STED {target}: ours {x:.4} bpfv, plain PCA float16 {y:.4} bpfv: **{:.1}× smaller** (target ≥ 4×).", y / x);
        }
    }
    let best_kg = ours.iter().map(|p| p.kg).fold(f64::INFINITY, f64::min);
    println!("- Lowest KG on our ladder: {best_kg:.4}.\n");
}

/// The smallest bpfv at which a curve reaches `sted` (log–log interpolation between its points).
fn bpfv_at(points: &[Point], sted: f64) -> Option<f64> {
    let mut pts: Vec<&Point> = points.iter().collect();
    pts.sort_by(|a, b| a.bpfv.total_cmp(&b.bpfv));
    // Lower envelope: STED that is at most `sted` at the lowest rate.
    let mut best: Option<f64> = None;
    for w in pts.windows(2) {
        let (p, q) = (w[0], w[1]);
        if p.sted <= sted {
            best = Some(best.map_or(p.bpfv, |b: f64| b.min(p.bpfv)));
        } else if q.sted <= sted {
            let t = (sted.ln() - p.sted.ln()) / (q.sted.ln() - p.sted.ln());
            let x = (p.bpfv.ln() + t * (q.bpfv.ln() - p.bpfv.ln())).exp();
            best = Some(best.map_or(x, |b: f64| b.min(x)));
        }
    }
    if let Some(last) = pts.last() {
        if last.sted <= sted {
            best = Some(best.map_or(last.bpfv, |b: f64| b.min(last.bpfv)));
        }
    }
    best
}

fn f16(x: f64) -> f64 {
    half::f16::from_f64(x).to_f64()
}

/// Plain PCA over all trajectories, everything stored as float16.
fn plain_pca_f16(a: &Animation, n: usize, conn_bytes: usize) -> (Animation, usize) {
    let (v, f) = (a.vertex_count, a.frame_count);
    let dim = 3 * f;
    let rows: Vec<f32> = (0..v).flat_map(|i| a.trajectory(i)).collect();
    let p = pca::cluster_pca(&rows, dim, 1.0, 0.0, n);
    let mean: Vec<f64> = p.mean.iter().map(|&m| f16(m)).collect();
    let basis: Vec<Vec<f64>> = (0..p.basis.ncols()).map(|j| p.basis.column(j).iter().map(|&x| f16(x)).collect()).collect();
    let mut out = a.clone();
    let traj: Vec<Vec<f64>> = (0..v)
        .into_par_iter()
        .map(|i| {
            let t = &rows[i * dim..(i + 1) * dim];
            let mut r = mean.clone();
            for (j, e) in basis.iter().enumerate() {
                let c: f64 = t.iter().zip(&p.mean).zip(p.basis.column(j).iter()).map(|((&x, m), b)| (x as f64 - m) * b).sum();
                let c = f16(c);
                for (x, b) in r.iter_mut().zip(e) {
                    *x += c * b;
                }
            }
            r
        })
        .collect();
    for (i, t) in traj.iter().enumerate() {
        for fr in 0..f {
            for c in 0..3 {
                out.positions[(fr * v + i) * 3 + c] = t[3 * fr + c] as f32;
            }
        }
    }
    let bytes = 2 * (dim * (basis.len() + 1) + v * basis.len()) + conn_bytes;
    (out, bytes)
}

/// Draco's position quantisation: one cube of side = the largest extent of the frame's
/// bounding box, 2^qp − 1 steps, values rounded to the nearest grid point.
fn draco_quantise(a: &Animation, qp: u32) -> Animation {
    let mut out = a.clone();
    for fr in 0..a.frame_count {
        let frame = out.frame_mut(fr);
        let mut lo = [f32::INFINITY; 3];
        let mut hi = [f32::NEG_INFINITY; 3];
        for p in frame.chunks(3) {
            for c in 0..3 {
                lo[c] = lo[c].min(p[c]);
                hi[c] = hi[c].max(p[c]);
            }
        }
        let range = (0..3).map(|c| hi[c] - lo[c]).fold(0f32, f32::max);
        let steps = ((1u32 << qp) - 1) as f32;
        for p in frame.chunks_mut(3) {
            for c in 0..3 {
                let q = ((p[c] - lo[c]) / range * steps + 0.5).floor();
                p[c] = lo[c] + q * range / steps;
            }
        }
    }
    out
}

/// Bytes of every frame encoded by `draco_encoder` (None where the tool is missing).
fn draco_bytes(a: &Animation, qp: u32) -> Option<usize> {
    let dir = std::env::temp_dir().join(format!("coddyac-rd-{}", std::process::id()));
    std::fs::create_dir_all(&dir).ok()?;
    let sizes: Vec<Option<usize>> = (0..a.frame_count)
        .into_par_iter()
        .map(|fr| {
            let obj = dir.join(format!("f{fr}.obj"));
            let drc = dir.join(format!("f{fr}-{qp}.drc"));
            let mut text = String::new();
            for p in a.frame(fr).chunks(3) {
                text.push_str(&format!("v {} {} {}\n", p[0], p[1], p[2]));
            }
            for t in &a.triangles {
                text.push_str(&format!("f {} {} {}\n", t[0] + 1, t[1] + 1, t[2] + 1));
            }
            std::fs::write(&obj, text).ok()?;
            let ok = Command::new("draco_encoder")
                .args(["-i", obj.to_str()?, "-o", drc.to_str()?, "-qp", &qp.to_string(), "-cl", "7"])
                .output()
                .ok()?
                .status
                .success();
            let size = if ok { std::fs::metadata(&drc).ok().map(|m| m.len() as usize) } else { None };
            let _ = std::fs::remove_file(&obj);
            let _ = std::fs::remove_file(&drc);
            size
        })
        .collect();
    let _ = std::fs::remove_dir(&dir);
    sizes.into_iter().sum()
}
