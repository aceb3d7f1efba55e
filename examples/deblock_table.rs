//! Table 1 of Rus & Váša (GRAPP 2012) for our codec: STED (with KG) without deblocking, with
//! the paper's deblocking (both stop rules), with signalled deblocking and with temporal
//! smoothing, at three bitrates per per-frame file of `../shared/data`.
//!
//! `cargo run --release --example deblock_table -- [FILES]` prints markdown and writes the
//! tables into `docs/deblocking.md` (between the `table:begin`/`table:end` markers, so the
//! hand-written discussion around them stays). The last column names, per row, the frame
//! where the paper's deblocking lowers spatial STED most: the frame for `coddyac render --compare`.
//!
//! Settings are chosen without looking at the deblocking: for each target bitrate, among the
//! grid points whose stream bpfv is within ±15% of it, the one with the lowest STED without
//! deblocking (the codec's best operating point there). Where no grid point is that close
//! (a short clip's connectivity alone can exceed the target), the nearest one is taken and
//! the row says so.

use coddyac::codec::{self, DeblockMode, Decoded, Params};
use coddyac::deblock::{wobble, DeblockParams, StopRule};
use coddyac::metrics::{kg, StedContext};
use coddyac::Animation;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

const TARGETS: [f64; 3] = [0.15, 0.3, 0.5];
const TOLERANCE: f64 = 0.15;
const BEGIN: &str = "<!-- table:begin -->";
const END: &str = "<!-- table:end -->";

type Res<T> = Result<T, String>;

/// The search grid: tolerated PCA error × feature bits, basis bits one below the feature
/// bits, 12 clusters; plus a few coarser cluster counts for the lowest rates.
fn grid() -> Vec<Params> {
    let mut out = Vec::new();
    for &e in &[0.03, 0.06, 0.12, 0.25, 0.5] {
        for &fb in &[6u8, 7, 8, 9, 10] {
            out.push(Params { pca_error: e, clusters: 12, feature_bits: fb, basis_bits: fb - 1, signal_deblocking: false, ..Params::default() });
        }
    }
    for &(e, k, fb) in &[(0.5, 6, 6u8), (0.5, 6, 5), (1.0, 6, 5), (1.0, 4, 5)] {
        out.push(Params { pca_error: e, clusters: k, feature_bits: fb, basis_bits: fb - 1, signal_deblocking: false, ..Params::default() });
    }
    out
}

fn bpfv(bytes: usize, a: &Animation) -> f64 {
    bytes as f64 * 8.0 / (a.vertex_count * a.frame_count) as f64
}

struct Probe {
    params: Params,
    bpfv: f64,
    sted: f64,
}

#[derive(Clone, Copy)]
struct Score {
    sted: f64,
    sted_s: f64,
    sted_t: f64,
    kg: f64,
}

struct Row {
    file: String,
    target: f64,
    note: String,
    params: Params,
    bpfv: f64,
    off: Score,
    prose: Score,
    pseudo: Score,
    signalled: Score,
    smoothed: Score,
    smoothed_all: Score,
    flagged: usize,
    frames: usize,
    wobble_prose: f64,
    wobble_smoothed_all: f64,
    wobble_signalled: f64,
    wobble_smoothed: f64,
    ms_per_frame: f64,
    ms_per_frame_kv: f64,
    /// Frame with the largest drop of spatial STED under the paper's deblocking, and the drop in percent.
    best_frame: (usize, f64),
}

fn score(ctx: &StedContext, orig: &Animation, a: &Animation) -> Res<Score> {
    let s = ctx.sted(&a.positions).map_err(|e| e.to_string())?;
    Ok(Score { sted: s.sted, sted_s: s.spatial, sted_t: s.temporal, kg: kg(orig, a).map_err(|e| e.to_string())? })
}

fn deblocked(d: &Decoded, mode: DeblockMode, p: &DeblockParams, strip_flags: bool) -> Res<(Animation, f64)> {
    let mut d = d.clone();
    if strip_flags {
        d.signalling = None;
    }
    let t = Instant::now();
    d.deblock(mode, p).map_err(|e| e.to_string())?;
    Ok((d.animation, t.elapsed().as_secs_f64()))
}

fn gain(off: f64, on: f64) -> f64 {
    100.0 * (off - on) / off
}

fn measure_file(path: &Path) -> Res<Vec<Row>> {
    let name = path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
    let loaded = coddyac::pipeline::load(path, &Default::default()).map_err(|e| e.to_string())?;
    let orig = loaded.items.first().ok_or("no animation")?.1.clone();
    let ctx = StedContext::new(&orig, &Default::default()).map_err(|e| e.to_string())?;
    eprintln!("{name}: {} vertices, {} frames; searching {} settings", orig.vertex_count, orig.frame_count, grid().len());
    let mut probes = Vec::new();
    for p in grid() {
        let e = codec::encode_with_report(&orig, &p).map_err(|e| e.to_string())?;
        let d = codec::decode(&e.bytes).map_err(|e| e.to_string())?;
        let sted = ctx.sted(&d.animation.positions).map_err(|e| e.to_string())?.sted;
        probes.push(Probe { bpfv: bpfv(e.bytes.len(), &orig), sted, params: p });
    }
    let mut rows = Vec::new();
    for &target in &TARGETS {
        let near: Vec<&Probe> = probes.iter().filter(|p| (p.bpfv - target).abs() <= TOLERANCE * target).collect();
        let (probe, note) = if let Some(best) = near.iter().min_by(|a, b| a.sted.total_cmp(&b.sted)) {
            (*best, String::new())
        } else {
            let best = probes.iter().min_by(|a, b| (a.bpfv - target).abs().total_cmp(&(b.bpfv - target).abs())).ok_or("empty grid")?;
            let lowest = probes.iter().map(|p| p.bpfv).fold(f64::INFINITY, f64::min);
            let note = if best.bpfv > target && (best.bpfv - lowest).abs() < 1e-12 {
                format!("target {target} unreachable: lowest reachable")
            } else {
                format!("nearest to target {target}")
            };
            (best, note)
        };
        // The same rate appears once only (e.g. two targets both falling on the lowest setting).
        if rows.iter().any(|r: &Row| r.params == probe.params) {
            continue;
        }
        rows.push(measure_row(&name, target, note, &orig, &ctx, probe.params.clone())?);
    }
    // A setting with coarse basis quantisation at the lowest rate, where clusters step visibly.
    // (4 bits, or one bit below the row's own basis bits when that is already 4 or less).
    if let Some(first) = rows.first() {
        let bb = if first.params.basis_bits > 4 { 4 } else { first.params.basis_bits.saturating_sub(1).max(2) };
        let p = Params { basis_bits: bb, ..first.params.clone() };
        rows.push(measure_row(&name, first.target, format!("coarse basis ({bb} bits)"), &orig, &ctx, p)?);
    }
    Ok(rows)
}

fn measure_row(name: &str, target: f64, note: String, orig: &Animation, ctx: &StedContext, params: Params) -> Res<Row> {
    let params = Params { signal_deblocking: true, ..params };
    let e = codec::encode_with_report(orig, &params).map_err(|e| e.to_string())?;
    let d = codec::decode(&e.bytes).map_err(|e| e.to_string())?;
    let prose = DeblockParams::default();
    let pseudo = DeblockParams { stop_rule: StopRule::Pseudocode, ..prose };
    let (a_prose, t_prose) = deblocked(&d, DeblockMode::Paper, &prose, false)?;
    let (a_pseudo, _) = deblocked(&d, DeblockMode::Paper, &pseudo, false)?;
    let (a_sig, _) = deblocked(&d, DeblockMode::Signalled, &prose, false)?;
    let (a_smooth, _) = deblocked(&d, DeblockMode::Smoothed, &prose, false)?;
    let (a_smooth_all, _) = deblocked(&d, DeblockMode::Smoothed, &prose, true)?;
    // Wobble in units of 1e-4 of the frame-0 diameter, so that files compare.
    let scale = 1e4 / ctx.diameter();
    let w = |a: &Animation| wobble(&d.animation.positions, &a.positions, orig.vertex_count).map(|x| x * scale).map_err(|e| e.to_string());
    let (v, f) = (orig.vertex_count, orig.frame_count);
    let best_frame = (0..f)
        .map(|fr| {
            let off = ctx.spatial_frame_sum(fr, d.animation.frame(fr));
            let on = ctx.spatial_frame_sum(fr, a_prose.frame(fr));
            (fr, off - on, if off > 0.0 { gain(off, on) } else { 0.0 })
        })
        .max_by(|a, b| a.1.total_cmp(&b.1))
        .map(|(fr, _, g)| (fr, g))
        .unwrap_or((0, 0.0));
    let flagged = d.signalling.as_ref().map_or(0, |s| s.flags.iter().filter(|&&x| x).count());
    let ms_per_frame = 1000.0 * t_prose / f as f64;
    let row = Row {
        file: name.to_string(),
        target,
        note,
        bpfv: bpfv(e.bytes.len(), orig),
        off: score(ctx, orig, &d.animation)?,
        prose: score(ctx, orig, &a_prose)?,
        pseudo: score(ctx, orig, &a_pseudo)?,
        signalled: score(ctx, orig, &a_sig)?,
        smoothed: score(ctx, orig, &a_smooth)?,
        smoothed_all: score(ctx, orig, &a_smooth_all)?,
        flagged,
        frames: f,
        wobble_prose: w(&a_prose)?,
        wobble_smoothed_all: w(&a_smooth_all)?,
        wobble_signalled: w(&a_sig)?,
        wobble_smoothed: w(&a_smooth)?,
        ms_per_frame,
        ms_per_frame_kv: ms_per_frame / (v as f64 / 1000.0),
        best_frame,
        params,
    };
    eprintln!(
        "  {name} {:.4} bpfv: STED off {:.5} paper {:.5} ({:+.2}%) signalled {:.5} KG off {:.3} paper {:.3}",
        row.bpfv,
        row.off.sted,
        row.prose.sted,
        gain(row.off.sted, row.prose.sted),
        row.signalled.sted,
        row.off.kg,
        row.prose.kg
    );
    Ok(row)
}

fn params_text(p: &Params) -> String {
    format!("e={} K={} fb={} bb={}", p.pca_error, p.clusters, p.feature_bits, p.basis_bits)
}

fn tables(rows: &[Row], command: &str, threads: usize) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "Generated by `{command}` (release build, {threads} rayon threads on a 2-core machine).\n");
    let _ = writeln!(s, "Stream bpfv: all bytes of the Coddyac stream (header, times, connectivity, labels, bases, features and the DBLK flags) × 8 / (V·F); frame 0 and connectivity included. STED with the metrics.md defaults; KG in %. Gain = (STED off − STED deblocked) / STED off.\n");
    let _ = writeln!(s, "### STED (KG) per deblocking mode\n");
    let _ = writeln!(s, "| file | setting | bpfv | off | paper (prose stop) | gain | paper (pseudocode stop) | gain | signalled | gain | smoothed | gain |");
    let _ = writeln!(s, "|---|---|---|---|---|---|---|---|---|---|---|---|");
    for r in rows {
        let cell = |x: &Score| format!("{:.5} ({:.3})", x.sted, x.kg);
        let note = if r.note.is_empty() { String::new() } else { format!("; {}", r.note) };
        let _ = writeln!(
            s,
            "| {} | {}{} | {:.4} | {} | {} | {:+.2}% | {} | {:+.2}% | {} | {:+.2}% | {} | {:+.2}% |",
            r.file,
            params_text(&r.params),
            note,
            r.bpfv,
            cell(&r.off),
            cell(&r.prose),
            gain(r.off.sted, r.prose.sted),
            cell(&r.pseudo),
            gain(r.off.sted, r.pseudo.sted),
            cell(&r.signalled),
            gain(r.off.sted, r.signalled.sted),
            cell(&r.smoothed),
            gain(r.off.sted, r.smoothed.sted),
        );
    }
    let _ = writeln!(s, "\n### Temporal behaviour, flags and time\n");
    let _ = writeln!(s, "STED_s / STED_t per mode; wobble (mean |δ_{{f+1}} − 2δ_f + δ_{{f−1}}| of the deblocking displacement δ, in units of 10⁻⁴ of the model's frame-0 diameter). \"smoothed (all)\" is the smoothing over every frame (flags ignored); \"smoothed\" is `DeblockMode::Smoothed` as the decoder runs it on a signalled stream (flagged frames only), to be compared with \"signalled\". Time: `Decoded::deblock(Paper)` over the whole clip (welding, topology and all frames, frames in parallel), per frame and per frame and 1,000 vertices.\n");
    let _ = writeln!(s, "| file | bpfv | STED_s / STED_t off | paper | smoothed (all) | signalled | smoothed | wobble paper → smoothed (all) | wobble signalled → smoothed | flagged frames | ms / frame | ms / frame / 1k vertices | largest frame gain (paper) |");
    let _ = writeln!(s, "|---|---|---|---|---|---|---|---|---|---|---|---|---|");
    for r in rows {
        let st = |x: &Score| format!("{:.5} / {:.4}", x.sted_s, x.sted_t);
        let _ = writeln!(
            s,
            "| {} | {:.4} | {} | {} | {} | {} | {} | {:.3} → {:.3} | {:.3} → {:.3} | {} / {} | {:.2} | {:.3} | frame {}: {:+.1}% |",
            r.file,
            r.bpfv,
            st(&r.off),
            st(&r.prose),
            st(&r.smoothed_all),
            st(&r.signalled),
            st(&r.smoothed),
            r.wobble_prose,
            r.wobble_smoothed_all,
            r.wobble_signalled,
            r.wobble_smoothed,
            r.flagged,
            r.frames,
            r.ms_per_frame,
            r.ms_per_frame_kv,
            r.best_frame.0,
            r.best_frame.1,
        );
    }
    s
}

fn main() {
    if let Err(e) = run() {
        eprintln!("error: {e}");
        std::process::exit(1);
    }
}

fn run() -> Res<()> {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let args: Vec<String> = std::env::args().skip(1).collect();
    let files: Vec<PathBuf> = if args.is_empty() {
        let data = root.join("../shared/data");
        ["horse-gallop/horse-gallop.glb", "samba/samba.glb", "crane/crane.glb", "pcow/pcow.glb"].iter().map(|f| data.join(f)).collect()
    } else {
        args.iter().map(PathBuf::from).collect()
    };
    let mut rows = Vec::new();
    for f in &files {
        rows.extend(measure_file(f)?);
    }
    let command = if args.is_empty() { "cargo run --release --example deblock_table".to_string() } else { format!("cargo run --release --example deblock_table -- {}", args.join(" ")) };
    let text = tables(&rows, &command, rayon::current_num_threads());
    println!("{text}");
    let doc = root.join("docs/deblocking.md");
    let old = std::fs::read_to_string(&doc).unwrap_or_default();
    let new = match (old.find(BEGIN), old.find(END)) {
        (Some(b), Some(e)) if b < e => format!("{}{BEGIN}\n{text}{}", &old[..b], &old[e..]),
        _ => format!("# Deblocking on our codec (Table 1 of Rus & Váša)\n\n{BEGIN}\n{text}{END}\n"),
    };
    std::fs::create_dir_all(root.join("docs")).map_err(|e| e.to_string())?;
    std::fs::write(&doc, new).map_err(|e| format!("{}: {e}", doc.display()))?;
    eprintln!("wrote {}", doc.display());
    Ok(())
}
