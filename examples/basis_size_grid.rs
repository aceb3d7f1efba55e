//! Scratch: bytes at a target STED for basis-size rules, at one shape (K and bits).
//! `basis_size_grid FILE STED K FB FQ BB BQ RD RULE…` (RULE: eq3, or lag:ρ for equal-slope sizes; the scaled-threshold rule it once had did not pay and is gone)
use coddyac::codec::rate;
use coddyac::codec::{self, BasisSize, Params};
use coddyac::metrics::StedContext;
use std::path::Path;

fn main() {
    let a: Vec<String> = std::env::args().skip(1).collect();
    let (file, target) = (&a[0], a[1].parse::<f64>().unwrap());
    let n = |i: usize| a[i].parse::<i64>().unwrap();
    let loaded = coddyac::pipeline::load(Path::new(file), &Default::default()).unwrap();
    let loaded = coddyac::pipeline::reorder_vertices(&loaded, file).unwrap();
    let index = (0..loaded.items.len()).max_by_key(|&i| loaded.items[i].1.vertex_count * loaded.items[i].1.frame_count).unwrap();
    let anim = &loaded.items[index].1;
    let base = Params {
        clusters: n(2) as usize,
        feature_bits: n(3) as u8,
        feature_quarters: n(4) as i8,
        basis_bits: n(5) as u8,
        basis_quarters: n(6) as i8,
        rd_basis_steps: n(7) != 0,
        pca_error: 0.002,
        reorder_vertices: true,
        ..Params::default()
    };
    let prepared = codec::prepare(anim).unwrap();
    let ctx = StedContext::new(anim, &Default::default()).unwrap();
    let analysis = prepared.analyse(&base);
    for rule in &a[8..] {
        let basis_size = match rule.split_once(':') {
            None => BasisSize::Equation3,
            Some(("lag", r)) => BasisSize::Lagrangian(r.parse().unwrap()),
            _ => panic!("rule {rule}"),
        };
        let eval = |t: f64| {
            let p = Params { pca_error: t, basis_size, ..base.clone() };
            let (e, m) = rate::evaluate(&analysis, anim, &ctx, &p).unwrap();
            let nsum: usize = e.report.basis_sizes.iter().flatten().sum();
            eprintln!("  {rule} t {t:.6} bytes {} sted {:.6} kg {:.3} N {nsum} basis {} feat {}", e.bytes.len(), m.sted, m.kg, e.report.sections.basis, e.report.sections.features);
            (e.bytes.len() as f64, m.sted)
        };
        // Bracket the target in ln t, then bisect; keep every point.
        let mut pts: Vec<(f64, f64, f64)> = Vec::new();
        let (mut lo, mut hi) = (None::<f64>, None::<f64>);
        let mut t = 0.0012;
        for _ in 0..14 {
            let (b, s) = eval(t);
            pts.push((t, b, s));
            if s <= target { lo = Some(lo.map_or(t, |l: f64| l.max(t))) } else { hi = Some(hi.map_or(t, |h: f64| h.min(t))) }
            t = match (lo, hi) {
                (Some(l), Some(h)) => {
                    if (h / l).ln() < 0.03 { break; }
                    (l * h).sqrt()
                }
                (Some(l), None) => l * 1.6,
                (None, Some(h)) => h / 1.6,
                _ => unreachable!(),
            };
        }
        // Log-interpolate bytes at the target between the feasible point of the largest STED
        // and the infeasible one of the smallest.
        let f = pts.iter().filter(|p| p.2 <= target).max_by(|x, y| x.2.total_cmp(&y.2));
        let g = pts.iter().filter(|p| p.2 > target).min_by(|x, y| x.2.total_cmp(&y.2));
        let at = match (f, g) {
            (Some(f), Some(g)) => {
                let w = (target.ln() - f.2.ln()) / (g.2.ln() - f.2.ln());
                (f.1.ln() + w * (g.1.ln() - f.1.ln())).exp()
            }
            _ => f64::NAN,
        };
        println!("{file} K {} {}/{} {}/{} rd {} rule {rule}: {:.0} B at STED {target} (feasible {:?})", base.clusters, base.feature_bits, base.feature_quarters, base.basis_bits, base.basis_quarters, base.rd_basis_steps, at, f.map(|f| f.1));
    }
}
