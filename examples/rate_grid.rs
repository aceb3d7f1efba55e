//! Rate control against an exhaustive grid (issue 9's measurement; a benchmark, not a test).
//!
//! `cargo run --release --example rate_grid -- FILE… > docs/rate-control.md`
//!
//! For each file: every point of a grid over the space the search moves in (clusters
//! 12/24/48, feature bits 7–15, basis bits = feature bits −1/0/+1, PCA error ×0.5/1/2 of
//! the error the presets pair with those feature bits), measured as the search measures (`rate::evaluate`: decoded with the
//! decoder's default deblocking). Then three targets per file, taken from the grid's own
//! frontier (its median STED, median bpfv and median KG), each searched by `rate::search`
//! and set against the grid's best point for that target, and against the grid's smallest
//! stream at no worse STED than the search's choice. Times: the search, one plain encode
//! with the default settings (`codec::encode_with_report`), and the whole `pipeline::encode`
//! of the file (what `coddyac encode` does: the encode plus its report's decoding and
//! measuring, for every animated primitive of the file; the search and the plain encode
//! take the largest).

use coddyac::codec::rate::{self, RateOptions, Target};
use coddyac::codec::{self, Params};
use coddyac::metrics::StedContext;
use std::path::Path;
use std::time::Instant;

struct Point {
    params: Params,
    bytes: usize,
    m: rate::Measured,
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    // `--reuse`: read the grid from target/rate_grid/NAME.csv of an earlier run (the grid
    // does not depend on the search), and only rerun the searches.
    let reuse = args.iter().any(|a| a == "--reuse");
    let files: Vec<String> = args.into_iter().filter(|a| a != "--reuse").collect();
    if files.is_empty() {
        eprintln!("usage: rate_grid [--reuse] FILE…");
        std::process::exit(2);
    }
    println!("# Rate control against an exhaustive grid\n");
    println!("Command: `cargo run --release --example rate_grid -- {}`\n", files.join(" "));
    println!("Machine: 2 cores (shared while this ran). Grid: clusters 12/24/48 × feature bits 7–15 × basis bits −1/0/+1 × PCA error ×0.5/1/2 = 243 points per file, each measured after the decoder's default deblocking. Targets come from the grid's frontier (median STED, bpfv and KG of its points). “same-STED ratio” = the search's stream over the grid's smallest stream whose STED is no worse (KG ≤ 1 for STED and bpfv targets).\n");
    let mut summary = Vec::new();
    for f in &files {
        summary.extend(run(f, reuse));
    }
    println!("## Summary\n");
    println!("| file | target | search: bpfv / STED / KG | grid best: bpfv / STED / KG | same-error ratio | trials | search s | plain encode s | `coddyac encode` s | search / plain | search / `encode` |");
    println!("|---|---|---|---|---|---|---|---|---|---|---|");
    for row in summary {
        println!("{row}");
    }
}

fn run(file: &str, reuse: bool) -> Vec<String> {
    let loaded = coddyac::pipeline::load(Path::new(file), &Default::default()).expect("readable input");
    // The file's largest animated primitive (MorphStressTest has small ones too).
    let index = (0..loaded.items.len()).max_by_key(|&i| (loaded.items[i].1.vertex_count * loaded.items[i].1.frame_count, std::cmp::Reverse(i))).unwrap_or(0);
    let a = &loaded.items[index].1;
    let name = Path::new(file).file_stem().unwrap().to_string_lossy().to_string();
    let base = Params::default();
    // Plain encode and the whole command's work, for the time ratios.
    let t = Instant::now();
    codec::encode_with_report(a, &base).expect("encode");
    let plain = t.elapsed().as_secs_f64();
    // (the whole file: a document's animated primitives are encoded together)
    let t = Instant::now();
    coddyac::pipeline::encode(&loaded, &base, file).expect("pipeline encode");
    let command = t.elapsed().as_secs_f64();

    let t = Instant::now();
    let dir = Path::new("target/rate_grid");
    let path = dir.join(if index == 0 { format!("{name}.csv") } else { format!("{name}-item{index}.csv") });
    let mut grid = Vec::new();
    if reuse {
        grid = read_grid(&path, &base);
    }
    let computed = grid.is_empty();
    let prepared = codec::prepare(a).expect("prepare");
    let ctx = StedContext::new(a, &Default::default()).expect("STED context");
    for k in [12usize, 24, 48].into_iter().filter(|_| computed) {
        let analysis = prepared.analyse(&Params { clusters: k, ..base.clone() });
        for fb in 7i32..=15 {
            for delta in [-1, 0, 1] {
                for c in [0.5, 1.0, 2.0] {
                    let p = Params {
                        clusters: k,
                        feature_bits: fb as u8,
                        basis_bits: (fb + delta) as u8,
                        pca_error: c * rate::paired_error(fb as u8),
                        ..base.clone()
                    };
                    let (e, m) = rate::evaluate(&analysis, a, &ctx, &p).expect("grid point");
                    grid.push(Point { params: p, bytes: e.bytes.len(), m });
                }
            }
        }
    }
    let grid_seconds = t.elapsed().as_secs_f64();
    // Every point, for plots and checks: target/rate_grid/NAME.csv.
    let _ = std::fs::create_dir_all(dir);
    let csv: String = std::iter::once("clusters,feature_bits,basis_bits,pca_error,bytes,bpfv,sted,kg\n".to_string())
        .chain(grid.iter().map(|p| {
            format!("{},{},{},{},{},{},{},{}\n", p.params.clusters, p.params.feature_bits, p.params.basis_bits, p.params.pca_error, p.bytes, p.m.bpfv, p.m.sted, p.m.kg)
        }))
        .collect();
    if computed {
        let _ = std::fs::write(&path, csv);
    }
    println!("## {name} (item {index}: {} vertices, {} frames): {} grid points in {grid_seconds:.0} s{}\n", a.vertex_count, a.frame_count, grid.len(), if computed { "" } else { " (read from an earlier run)" });

    // The grid's frontier (KG ≤ 1): by size, each point lowering STED.
    let mut order: Vec<usize> = (0..grid.len()).filter(|&i| grid[i].m.kg <= 1.0).collect();
    order.sort_by_key(|&i| grid[i].bytes);
    let mut frontier = Vec::new();
    let mut lowest = f64::INFINITY;
    for i in order {
        if grid[i].m.sted < lowest {
            lowest = grid[i].m.sted;
            frontier.push(i);
        }
    }
    println!("Grid frontier (KG ≤ 1):\n\n| K | feature bits | basis bits | PCA error | bytes | bpfv | STED | KG |\n|---|---|---|---|---|---|---|---|");
    for &i in &frontier {
        let (p, m) = (&grid[i].params, &grid[i].m);
        println!("| {} | {} | {} | {:.4} | {} | {:.4} | {:.5} | {:.4} |", p.clusters, p.feature_bits, p.basis_bits, p.pca_error, grid[i].bytes, m.bpfv, m.sted, m.kg);
    }
    println!();
    let median = |mut v: Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    // Two significant digits, printed without binary noise.
    let round = |x: f64| {
        let digits = (1.0 - x.log10().floor()).max(0.0) as usize;
        format!("{x:.digits$}").parse::<f64>().unwrap_or(x)
    };
    let targets = [
        Target::Sted(round(median(frontier.iter().map(|&i| grid[i].m.sted).collect()))),
        Target::Bpfv(round(median(frontier.iter().map(|&i| grid[i].m.bpfv).collect()))),
        Target::Kg(round(median(frontier.iter().map(|&i| grid[i].m.kg).collect()))),
    ];
    let mut rows = Vec::new();
    for target in targets {
        let t = Instant::now();
        let outcome = rate::search(a, &RateOptions::new(target));
        let seconds = t.elapsed().as_secs_f64();
        let o = match outcome {
            Ok(o) => o,
            Err(e) => {
                rows.push(format!("| {name} | {target:?} | {e} | | | | {seconds:.1} | {plain:.2} | {command:.2} | | |"));
                continue;
            }
        };
        let c = &o.trials[o.chosen];
        let kg_ok = |p: &Point| matches!(target, Target::Kg(_)) || p.m.kg <= 1.0;
        let meets = |p: &Point| match target {
            Target::Sted(s) => p.m.sted <= s && kg_ok(p),
            Target::Bpfv(b) => p.m.bpfv <= b && kg_ok(p),
            Target::Kg(g) => p.m.kg <= g,
        };
        let objective = |p: &Point| match target {
            Target::Bpfv(_) => p.m.sted,
            _ => p.bytes as f64,
        };
        let best = grid.iter().filter(|p| meets(p)).min_by(|x, y| objective(x).total_cmp(&objective(y)));
        // At the same error: STED for the STED and bpfv targets, KG for the KG target.
        let same = match target {
            Target::Kg(_) => grid.iter().filter(|p| p.m.kg <= c.kg).map(|p| p.bytes).min(),
            _ => grid.iter().filter(|p| p.m.sted <= c.sted && kg_ok(p)).map(|p| p.bytes).min(),
        };
        let best_text = best.map_or("none".to_string(), |p| format!("{:.4} / {:.5} / {:.4}", p.m.bpfv, p.m.sted, p.m.kg));
        let ratio = same.map_or("—".to_string(), |b| format!("{:.3}", c.bytes as f64 / b as f64));
        rows.push(format!(
            "| {name} | {} {} | {:.4} / {:.5} / {:.4} | {best_text} | {ratio} | {} | {seconds:.1} | {plain:.2} | {command:.2} | {:.1}× | {:.1}× |",
            match target {
                Target::Sted(_) => "STED ≤",
                Target::Bpfv(_) => "bpfv ≤",
                Target::Kg(_) => "KG ≤",
            },
            match target {
                Target::Sted(x) | Target::Bpfv(x) | Target::Kg(x) => x,
            },
            c.bpfv,
            c.sted,
            c.kg,
            o.trials.len(),
            seconds / plain,
            seconds / command
        ));
        println!("- {target:?}: {}", o.reason);
    }
    println!();
    rows
}

fn read_grid(path: &Path, base: &Params) -> Vec<Point> {
    let Ok(text) = std::fs::read_to_string(path) else { return Vec::new() };
    text.lines()
        .skip(1)
        .filter_map(|line| {
            let f: Vec<&str> = line.split(',').collect();
            let num = |i: usize| f.get(i)?.parse::<f64>().ok();
            Some(Point {
                params: Params {
                    clusters: num(0)? as usize,
                    feature_bits: num(1)? as u8,
                    basis_bits: num(2)? as u8,
                    pca_error: num(3)?,
                    ..base.clone()
                },
                bytes: num(4)? as usize,
                m: rate::Measured { bpfv: num(5)?, sted: num(6)?, kg: num(7)? },
            })
        })
        .collect()
}
