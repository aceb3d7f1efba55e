//! The comparison's outputs: `points.csv`, `points.json`, the charts and `report.md` (the table,
//! and for each STED level the winner and the ratio of sizes).

#[cfg(feature = "tool")]
use super::chart;
use super::{io_err, CompareError, Options, Point, Subject, DRACO, GLTFPACK, OURS, OURS_DEBLOCKED, OURS_TARGETED};
use serde_json::json;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

fn write_atomic(path: &Path, text: &str) -> Result<(), CompareError> {
    let tmp = path.with_extension("tmp");
    std::fs::write(&tmp, text).map_err(io_err(&tmp))?;
    std::fs::rename(&tmp, path).map_err(io_err(path))
}

fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

pub(crate) fn csv(points: &[Point]) -> String {
    let mut out = String::from("codec,setting,bytes,file_bytes,bpfv,kg,sted,sted_spatial,sted_temporal,encode_seconds,decode_seconds,accounting,note\n");
    for p in points {
        let _ = writeln!(
            out,
            "{},{},{},{},{:.6},{:.6},{:.7},{:.7},{:.7},{:.3},{:.3},{},{}",
            csv_field(&p.codec),
            csv_field(&p.setting),
            p.bytes,
            p.file_bytes.map(|b| b.to_string()).unwrap_or_default(),
            p.bpfv,
            p.kg,
            p.sted,
            p.sted_spatial,
            p.sted_temporal,
            p.encode_seconds,
            p.decode_seconds,
            csv_field(&p.accounting),
            csv_field(&p.note)
        );
    }
    out
}

/// The smallest point of `codec` with STED at most `level` (and KG at most `kg_max`).
pub fn smallest_within<'a>(points: &'a [Point], codec: &str, level: f64, kg_max: f64) -> Option<&'a Point> {
    points.iter().filter(|p| p.codec == codec && p.sted <= level && p.kg <= kg_max).min_by_key(|p| p.bytes)
}

/// STED levels for the winners' table: 1-2-5 steps across the measured STEDs.
fn levels(points: &[Point]) -> Vec<f64> {
    let (lo, hi) = points.iter().filter(|p| p.sted > 0.0).fold((f64::INFINITY, 0.0f64), |(l, h), p| (l.min(p.sted), h.max(p.sted)));
    let mut out = Vec::new();
    if !lo.is_finite() {
        return out;
    }
    let mut decade = 10f64.powf(lo.log10().floor());
    while decade <= hi * 10.0 && out.len() < 40 {
        for m in [1.0, 2.0, 5.0] {
            let l = m * decade;
            if l >= lo && l <= hi * 2.0 {
                out.push(l);
            }
        }
        decade *= 10.0;
    }
    out
}

fn codecs(points: &[Point]) -> Vec<&str> {
    let mut out: Vec<&str> = Vec::new();
    for p in points {
        if !out.contains(&p.codec.as_str()) {
            out.push(&p.codec);
        }
    }
    out
}

pub(crate) fn markdown(subject: &Subject, points: &[Point], missing: &[String]) -> String {
    let a = &subject.world;
    let mut md = String::new();
    let _ = writeln!(md, "# Rate–distortion: {}\n", subject.name);
    let _ = writeln!(
        md,
        "`{}`: {} vertices, {} triangles, {} frames. bpfv = bytes × 8 / (V · F). Errors in world space against the original: KG (Karni–Gotsman) and STED (width 1, window 5), see `shared/docs/metrics.md`.\n",
        subject.input.display(), a.vertex_count, a.triangles.len(), a.frame_count
    );
    let _ = writeln!(md, "Accounting: **coddyac** = bytes of the Coddyac stream (connectivity, first frame, all frames; the whole .glb is in `file_bytes`); **draco** = sum of the per-frame .drc files (no container, no animation); **gltfpack** and **gltf-transform** = the whole .glb file.\n");
    if !missing.is_empty() {
        let _ = writeln!(md, "## Not in this comparison\n");
        for m in missing {
            let _ = writeln!(md, "- {m}");
        }
        md.push('\n');
    }
    let _ = writeln!(md, "## Points\n");
    let _ = writeln!(md, "| codec | setting | bytes | bpfv | KG | STED | STED_s | STED_t | encode s | decode s |");
    let _ = writeln!(md, "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|");
    for p in points {
        let _ = writeln!(
            md,
            "| {} | {} | {} | {:.4} | {:.4} | {:.5} | {:.5} | {:.4} | {:.2} | {:.2} |",
            p.codec, p.setting, p.bytes, p.bpfv, p.kg, p.sted, p.sted_spatial, p.sted_temporal, p.encode_seconds, p.decode_seconds
        );
    }
    let names = codecs(points);
    let lv = levels(points);
    if !lv.is_empty() && !names.is_empty() {
        let _ = writeln!(md, "\n## Winner at each error level\n");
        let _ = writeln!(md, "For each STED level, each codec's smallest setting with STED at most the level **and KG at most 1** (a setting with KG above 1 is not counted, as `metrics.md` asks: STED barely sees a drift of whole clusters). Bytes, then the winner and how many times smaller it is than the next best. — means no setting of that codec qualifies.\n");
        let _ = write!(md, "| STED ≤ |");
        for n in &names {
            let _ = write!(md, " {n} |");
        }
        let _ = writeln!(md, " winner | next best / winner |");
        let _ = writeln!(md, "|---:|{}---|---:|", "---:|".repeat(names.len()));
        for &l in &lv {
            let best: Vec<Option<&Point>> = names.iter().map(|n| smallest_within(points, n, l, 1.0)).collect();
            let _ = write!(md, "| {l} |");
            for b in &best {
                match b {
                    Some(p) => {
                        let _ = write!(md, " {} ({}) |", p.bytes, p.setting);
                    }
                    None => md.push_str(" — |"),
                }
            }
            let mut ranked: Vec<(&str, u64)> = names.iter().zip(&best).filter_map(|(n, b)| b.map(|p| (*n, p.bytes))).collect();
            ranked.sort_by_key(|r| r.1);
            // Our plain and deblocked figures share one stream: the next best is another codec.
            let family = |c: &str| if c == OURS_DEBLOCKED || c == OURS_TARGETED { OURS.to_string() } else { c.to_string() };
            if let Some(&(w, _)) = ranked.first() {
                let fw = family(w);
                let mut seen = false;
                ranked.retain(|(c, _)| if family(c) != fw { true } else if !seen { seen = true; true } else { false });
            }
            match ranked.as_slice() {
                [] => {
                    let _ = writeln!(md, " none | |");
                }
                [(w, _)] => {
                    let _ = writeln!(md, " {w} | only one |");
                }
                [(w, wb), (_, nb), ..] => {
                    let _ = writeln!(md, " {w} | {:.2}× |", *nb as f64 / (*wb).max(1) as f64);
                }
            }
        }
    }
    // The claim of issue 6, on STED alone (what the test asserts).
    if let Some(d12) = points.iter().find(|p| p.codec == DRACO && p.setting == "-qp 12") {
        let ours = points.iter().filter(|p| (p.codec == OURS || p.codec == OURS_DEBLOCKED) && p.sted <= d12.sted).min_by_key(|p| p.bytes);
        let _ = writeln!(md, "\n## Against Draco at -qp 12\n");
        match ours {
            None => {
                let _ = writeln!(md, "No setting of ours reaches Draco's STED at -qp 12 ({:.5}).", d12.sted);
            }
            Some(o) => {
                let _ = write!(
                    md,
                    "Draco -qp 12: {} B, STED {:.5}, KG {:.4}. Our smallest stream with STED no worse: {} `{}`, {} B (STED {:.5}, KG {:.4}) = **{:.1}× smaller than Draco**",
                    d12.bytes, d12.sted, d12.kg, o.codec, o.setting, o.bytes, o.sted, o.kg, d12.bytes as f64 / o.bytes.max(1) as f64
                );
                let gp = smallest_within(points, GLTFPACK, d12.sted, f64::INFINITY)
                    .or_else(|| points.iter().filter(|p| p.codec == GLTFPACK).max_by_key(|p| p.bytes));
                if let Some(g) = gp {
                    let _ = write!(md, " and **{:.1}× smaller than gltfpack -cc `{}`** ({} B, STED {:.5})", g.bytes as f64 / o.bytes.max(1) as f64, g.setting, g.bytes, g.sted);
                }
                md.push_str(".\n");
            }
        }
        if let Some(t) = points.iter().find(|p| p.codec == OURS_TARGETED && p.setting == "STED of Draco -qp 12") {
            let _ = writeln!(
                md,
                "\nBy rate control at that STED (`coddyac encode --target-sted {:.5} --reorder`): {} B (STED {:.5}, KG {:.4}, {:.4} bpfv) = **{:.1}× smaller than Draco -qp 12** ({:.3} bpfv), search {:.1} s.",
                d12.sted, t.bytes, t.sted, t.kg, t.bpfv, d12.bytes as f64 / t.bytes.max(1) as f64, d12.bpfv, t.encode_seconds
            );
        }
    }
    #[cfg(feature = "tool")]
    let _ = writeln!(md, "\nCharts: `rd_sted.svg` / `rd_sted.png` (bpfv against STED), `rd_kg.svg` / `rd_kg.png` (bpfv against KG).");
    md
}

pub(crate) fn write_all(subject: &Subject, points: &[Point], missing: &[String], opts: &Options) -> Result<Vec<PathBuf>, CompareError> {
    let dir = &opts.out;
    let mut outputs = Vec::new();
    let p = dir.join("points.csv");
    write_atomic(&p, &csv(points))?;
    outputs.push(p);
    let p = dir.join("points.json");
    let value = json!({
        "input": subject.input, "vertices": subject.world.vertex_count, "frames": subject.world.frame_count,
        "triangles": subject.world.triangles.len(), "tools": opts.tools, "missing": missing, "points": points,
    });
    write_atomic(&p, &(serde_json::to_string_pretty(&value).unwrap_or_default() + "\n"))?;
    outputs.push(p);
    #[cfg(feature = "tool")]
    outputs.extend(chart::write(dir, "rd_sted", &format!("{}: rate against STED", subject.name), "STED", points, &|p| p.sted)?);
    #[cfg(feature = "tool")]
    outputs.extend(chart::write(dir, "rd_kg", &format!("{}: rate against KG", subject.name), "KG error", points, &|p| p.kg)?);
    let p = dir.join("report.md");
    write_atomic(&p, &markdown(subject, points, missing))?;
    outputs.push(p);
    Ok(outputs)
}
