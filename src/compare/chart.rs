//! Rate–distortion charts (bpfv against STED or KG, log axes, one line per codec) as SVG and
//! PNG with plotters. Text needs a font: plotters' `ab_glyph` renderer with DejaVu Sans from
//! Debian's `fonts-dejavu-core` (installed by setup.sh), or the file named by `CODDYAC_FONT`,
//! so that no system font library is linked.

use super::{CompareError, Point};
use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

const FONT_PATHS: [&str; 2] = ["/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf", "/usr/share/fonts/TTF/DejaVuSans.ttf"];

/// Registers the chart font once; the error says which files were tried.
fn font() -> Result<(), String> {
    static DONE: OnceLock<Result<(), String>> = OnceLock::new();
    DONE.get_or_init(|| {
        let mut tried: Vec<PathBuf> = std::env::var_os("CODDYAC_FONT").map(PathBuf::from).into_iter().collect();
        tried.extend(FONT_PATHS.iter().map(PathBuf::from));
        for p in &tried {
            if let Ok(bytes) = std::fs::read(p) {
                // plotters keeps fonts for the life of the program.
                let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
                if plotters::style::register_font("sans-serif", FontStyle::Normal, bytes).is_ok() {
                    return Ok(());
                }
            }
        }
        Err(format!(
            "no usable font for chart labels (tried {}; install Debian's fonts-dejavu-core or set CODDYAC_FONT)",
            tried.iter().map(|p| p.display().to_string()).collect::<Vec<_>>().join(", ")
        ))
    })
    .clone()
}

/// Colours per codec, fixed so that charts of different files read alike.
fn colour(codec: &str) -> RGBColor {
    match codec {
        super::OURS => RGBColor(31, 119, 180),
        super::OURS_DEBLOCKED => RGBColor(44, 160, 44),
        super::OURS_TARGETED => RGBColor(23, 190, 207),
        super::DRACO => RGBColor(214, 39, 40),
        super::GLTFPACK => RGBColor(255, 127, 14),
        super::GLTF_TRANSFORM => RGBColor(148, 103, 189),
        _ => RGBColor(90, 90, 90),
    }
}

/// The codecs in order of first appearance, with their points sorted by bpfv.
fn series<'a>(points: &'a [Point], y: &dyn Fn(&Point) -> f64) -> Vec<(&'a str, Vec<(f64, f64)>)> {
    let mut out: Vec<(&str, Vec<(f64, f64)>)> = Vec::new();
    for p in points {
        let v = (p.bpfv, y(p));
        if !(v.0 > 0.0 && v.1 > 0.0 && v.0.is_finite() && v.1.is_finite()) {
            continue; // a log axis cannot show zero (a lossless point)
        }
        match out.iter_mut().find(|(c, _)| *c == p.codec) {
            Some((_, s)) => s.push(v),
            None => out.push((&p.codec, vec![v])),
        }
    }
    for (_, s) in &mut out {
        s.sort_by(|a, b| a.0.total_cmp(&b.0));
    }
    out
}

fn range(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in values {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() {
        return (0.1, 1.0);
    }
    // A margin of a fifth of a decade either side.
    (lo / 1.6, hi * 1.6)
}

fn draw<DB: DrawingBackend>(root: DrawingArea<DB, Shift>, title: &str, y_desc: &str, data: &[(&str, Vec<(f64, f64)>)]) -> Result<(), String>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE).map_err(|e| e.to_string())?;
    let (x0, x1) = range(data.iter().flat_map(|(_, s)| s.iter().map(|p| p.0)));
    let (y0, y1) = range(data.iter().flat_map(|(_, s)| s.iter().map(|p| p.1)));
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 22))
        .margin(16)
        .x_label_area_size(50)
        .y_label_area_size(80)
        .build_cartesian_2d((x0..x1).log_scale(), (y0..y1).log_scale())
        .map_err(|e| e.to_string())?;
    chart
        .configure_mesh()
        .x_desc("bits per frame and vertex (bpfv, log)")
        .y_desc(format!("{y_desc} (log)"))
        .label_style(("sans-serif", 14))
        .axis_desc_style(("sans-serif", 16))
        .x_label_formatter(&|v| format!("{v:.3}"))
        .y_label_formatter(&|v| format!("{v:.4}"))
        .draw()
        .map_err(|e| e.to_string())?;
    for (codec, s) in data {
        let c = colour(codec);
        chart
            .draw_series(LineSeries::new(s.iter().copied(), c.stroke_width(2)))
            .map_err(|e| e.to_string())?
            .label(*codec)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2)));
        chart.draw_series(s.iter().map(|&p| Circle::new(p, 4, c.filled()))).map_err(|e| e.to_string())?;
    }
    chart
        .configure_series_labels()
        .label_font(("sans-serif", 14))
        .position(SeriesLabelPosition::UpperRight)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()
        .map_err(|e| e.to_string())?;
    root.present().map_err(|e| e.to_string())?;
    Ok(())
}

/// Writes `stem.svg` and `stem.png` into `dir`.
pub(crate) fn write(dir: &Path, stem: &str, title: &str, y_desc: &str, points: &[Point], y: &dyn Fn(&Point) -> f64) -> Result<Vec<PathBuf>, CompareError> {
    let svg = dir.join(format!("{stem}.svg"));
    let png = dir.join(format!("{stem}.png"));
    let err = |p: &Path| {
        let p = p.display().to_string();
        move |msg: String| CompareError::Chart { path: p.clone(), msg }
    };
    font().map_err(err(&svg))?;
    let data = series(points, y);
    let size = (1000, 700);
    // Drawn to temporary names (keeping the extension, which picks the encoder), then renamed.
    let (svg_tmp, png_tmp) = (dir.join(format!(".{stem}.tmp.svg")), dir.join(format!(".{stem}.tmp.png")));
    draw(SVGBackend::new(&svg_tmp, size).into_drawing_area(), title, y_desc, &data).map_err(err(&svg))?;
    draw(BitMapBackend::new(&png_tmp, size).into_drawing_area(), title, y_desc, &data).map_err(err(&png))?;
    for (t, p) in [(&svg_tmp, &svg), (&png_tmp, &png)] {
        std::fs::rename(t, p).map_err(super::io_err(p))?;
    }
    Ok(vec![svg, png])
}
