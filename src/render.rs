//! A small software rasteriser for looking at one frame: z-buffered, flat-shaded triangles
//! seen from the front (orthographic, looking down −z with +y up), coloured per vertex by
//! cluster or by error against a reference, with the borders between clusters drawn dark.
//!
//! Everything is sequential and in a fixed order, so the same input gives the same bytes.
//! The drawing ([`Camera`], [`draw`]) works on plain arrays; [`render_file`] is the CLI's
//! job on files (decode, deblock, compare).

use crate::codec::{self, DeblockMode};
use crate::deblock::DeblockParams;
use crate::gltf::{extension, Document};
use crate::pipeline;
use image::{Rgb, RgbImage};
use std::path::{Path, PathBuf};

/// Background colour.
pub const BACKGROUND: Rgb<u8> = Rgb([250, 250, 250]);
const BORDER: [u8; 3] = [25, 25, 25];
const PLAIN: [f64; 3] = [200.0, 200.0, 200.0];
/// Largest image side (the buffers take about 15 bytes per pixel).
pub const MAX_SIDE: u32 = 4096;
/// Fraction of the panel left free around the mesh.
const MARGIN: f64 = 0.05;

/// Errors of rendering, naming the file concerned.
#[derive(Debug, thiserror::Error)]
pub enum RenderError {
    #[error(transparent)]
    Pipeline(#[from] pipeline::Error),
    #[error("{file}: frame {frame} requested, but the animation has {frames} frames (0 … {})", frames.saturating_sub(1))]
    Frame { file: String, frame: usize, frames: usize },
    #[error("image size {width}×{height} is out of range (1 … {MAX_SIDE} each{})", if *compare { ", at least 3 wide for --compare" } else { "" })]
    Size { width: u32, height: u32, compare: bool },
    #[error("{file}: {found} vertices, but {reference} has {expected}")]
    VertexCount { file: String, found: usize, reference: String, expected: usize },
    #[error("{file}: {what}")]
    Input { file: String, what: String },
    #[error("{path}: {what}")]
    Write { path: String, what: String },
    #[error("{found} {what} given, expected {expected}")]
    Shape { what: &'static str, found: usize, expected: usize },
}

/// How vertices are coloured.
#[derive(Clone, Copy, Debug)]
pub enum Coloring<'a> {
    /// One grey.
    Plain,
    /// A palette colour per cluster label; borders between clusters dark.
    Clusters(&'a [u32]),
    /// Per-vertex error, mapped from 0 (blue) to `scale` and above (red).
    Error { errors: &'a [f64], scale: f64 },
}

/// An orthographic front camera: x to the right, y up, looking down −z.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Camera {
    center: [f64; 2],
    /// Pixels per model unit.
    scale: f64,
    width: u32,
    height: u32,
}

impl Camera {
    /// Fits the x/y bounding box of `frame` (V × 3 floats; non-finite values skipped) into a
    /// `width` × `height` panel with a small margin.
    pub fn fit(frame: &[f32], width: u32, height: u32) -> Camera {
        let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
        for p in frame.chunks_exact(3) {
            if p.iter().all(|x| x.is_finite()) {
                for c in 0..2 {
                    lo[c] = lo[c].min(p[c] as f64);
                    hi[c] = hi[c].max(p[c] as f64);
                }
            }
        }
        if !(lo[0] <= hi[0] && lo[1] <= hi[1]) {
            (lo, hi) = ([-1.0; 2], [1.0; 2]);
        }
        let ext = [(hi[0] - lo[0]).max(1e-12), (hi[1] - lo[1]).max(1e-12)];
        let usable = 1.0 - 2.0 * MARGIN;
        let scale = (width as f64 * usable / ext[0]).min(height as f64 * usable / ext[1]);
        Camera { center: [(lo[0] + hi[0]) / 2.0, (lo[1] + hi[1]) / 2.0], scale, width, height }
    }

    fn project(&self, p: [f64; 3]) -> [f64; 3] {
        [
            self.width as f64 / 2.0 + (p[0] - self.center[0]) * self.scale,
            self.height as f64 / 2.0 - (p[1] - self.center[1]) * self.scale,
            p[2],
        ]
    }
}

/// A colour of the cluster palette: golden-angle hues, so that neighbouring labels differ.
pub fn palette(label: u32) -> [f64; 3] {
    let h = (label as f64 * 137.507_764) % 360.0;
    let s = if label % 2 == 0 { 0.55 } else { 0.75 };
    hsv(h, s, 0.95)
}

fn hsv(h: f64, s: f64, v: f64) -> [f64; 3] {
    let c = v * s;
    let x = c * (1.0 - ((h / 60.0) % 2.0 - 1.0).abs());
    let m = v - c;
    let (r, g, b) = match (h / 60.0) as u32 {
        0 => (c, x, 0.0),
        1 => (x, c, 0.0),
        2 => (0.0, c, x),
        3 => (0.0, x, c),
        4 => (x, 0.0, c),
        _ => (c, 0.0, x),
    };
    [255.0 * (r + m), 255.0 * (g + m), 255.0 * (b + m)]
}

/// Heat map: 0 blue, 0.5 green-yellow, 1 red.
pub fn heat(t: f64) -> [f64; 3] {
    let t = if t.is_finite() { t.clamp(0.0, 1.0) } else { 1.0 };
    hsv(240.0 * (1.0 - t), 0.85, 0.95)
}

/// Draws one frame into the panel of `img` starting at column `x0` (the camera's size is the
/// panel's). `frame` is V × 3 floats, `triangles` index it. Triangles with a non-finite or
/// out-of-range vertex are skipped; coloring arrays must have one entry per vertex.
pub fn draw(img: &mut RgbImage, x0: u32, cam: &Camera, frame: &[f32], triangles: &[[u32; 3]], coloring: &Coloring) -> Result<(), RenderError> {
    let v = frame.len() / 3;
    match coloring {
        Coloring::Clusters(l) if l.len() != v => return Err(RenderError::Shape { what: "cluster labels", found: l.len(), expected: v }),
        Coloring::Error { errors, .. } if errors.len() != v => return Err(RenderError::Shape { what: "vertex errors", found: errors.len(), expected: v }),
        _ => {}
    }
    if x0 as u64 + cam.width as u64 > img.width() as u64 || cam.height > img.height() {
        return Err(RenderError::Shape { what: "image columns for the panel", found: img.width() as usize, expected: x0 as usize + cam.width as usize });
    }
    let (w, h) = (cam.width as usize, cam.height as usize);
    let mut depth = vec![f64::NEG_INFINITY; w * h];
    // Per pixel: the label of the nearest vertex of the visible triangle (for the borders).
    let mut label = vec![u32::MAX; w * h];
    let mut color = vec![[0u8; 3]; w * h];
    let colour_of = |i: usize| -> [f64; 3] {
        match coloring {
            Coloring::Plain => PLAIN,
            Coloring::Clusters(l) => palette(l[i]),
            Coloring::Error { errors, scale } => heat(if *scale > 0.0 { errors[i] / scale } else { 0.0 }),
        }
    };
    // Light from the viewer, a little from the upper left; two-sided.
    let light = normalise([-0.35, 0.45, 1.0]);
    for t in triangles {
        if t.iter().any(|&i| i as usize >= v) {
            continue;
        }
        let p: Vec<[f64; 3]> = t.iter().map(|&i| {
            let i = i as usize * 3;
            [frame[i] as f64, frame[i + 1] as f64, frame[i + 2] as f64]
        }).collect();
        if p.iter().flatten().any(|x| !x.is_finite()) {
            continue;
        }
        let n = normalise(cross(sub(p[1], p[0]), sub(p[2], p[0])));
        let shade = 0.25 + 0.75 * dot(n, light).abs();
        let s: Vec<[f64; 3]> = p.iter().map(|&q| cam.project(q)).collect();
        let cols: Vec<[f64; 3]> = t.iter().map(|&i| colour_of(i as usize)).collect();
        let labels: Vec<u32> = match coloring {
            Coloring::Clusters(l) => t.iter().map(|&i| l[i as usize]).collect(),
            _ => vec![0; 3],
        };
        let area = edge(s[0], s[1], s[2]);
        if area.abs() < 1e-12 {
            continue;
        }
        let xmin = s.iter().map(|q| q[0]).fold(f64::INFINITY, f64::min).floor().max(0.0) as usize;
        let xmax = (s.iter().map(|q| q[0]).fold(f64::NEG_INFINITY, f64::max).ceil() as i64).min(w as i64 - 1);
        let ymin = s.iter().map(|q| q[1]).fold(f64::INFINITY, f64::min).floor().max(0.0) as usize;
        let ymax = (s.iter().map(|q| q[1]).fold(f64::NEG_INFINITY, f64::max).ceil() as i64).min(h as i64 - 1);
        if xmax < 0 || ymax < 0 {
            continue;
        }
        for y in ymin..=ymax as usize {
            for x in xmin..=xmax as usize {
                let q = [x as f64 + 0.5, y as f64 + 0.5, 0.0];
                let b = [edge(s[1], s[2], q) / area, edge(s[2], s[0], q) / area, edge(s[0], s[1], q) / area];
                if b.iter().any(|&c| c < 0.0) {
                    continue;
                }
                let z = b[0] * s[0][2] + b[1] * s[1][2] + b[2] * s[2][2];
                let k = y * w + x;
                if z <= depth[k] {
                    continue;
                }
                depth[k] = z;
                let nearest = if b[0] >= b[1] && b[0] >= b[2] { 0 } else if b[1] >= b[2] { 1 } else { 2 };
                label[k] = labels[nearest];
                color[k] = [0, 1, 2].map(|c| (shade * (b[0] * cols[0][c] + b[1] * cols[1][c] + b[2] * cols[2][c])).round().clamp(0.0, 255.0) as u8);
            }
        }
    }
    for y in 0..h {
        for x in 0..w {
            let k = y * w + x;
            if label[k] == u32::MAX {
                img.put_pixel(x0 + x as u32, y as u32, BACKGROUND);
                continue;
            }
            // A pixel is on a cluster border when a right or lower neighbour on the mesh
            // shows another cluster.
            let differs = |kk: usize| label[kk] != u32::MAX && label[kk] != label[k];
            let border = matches!(coloring, Coloring::Clusters(_)) && ((x + 1 < w && differs(k + 1)) || (y + 1 < h && differs(k + w)));
            img.put_pixel(x0 + x as u32, y as u32, Rgb(if border { BORDER } else { color[k] }));
        }
    }
    Ok(())
}

fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}
fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
fn normalise(a: [f64; 3]) -> [f64; 3] {
    let l = dot(a, a).sqrt();
    if l > 0.0 {
        a.map(|x| x / l)
    } else {
        [0.0, 0.0, 1.0]
    }
}
/// Twice the signed area of (a, b, c) in screen space.
fn edge(a: [f64; 3], b: [f64; 3], c: [f64; 3]) -> f64 {
    (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])
}

/// What to colour by in [`render_file`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ColorBy {
    /// Cluster labels of the stream (plain grey for an uncompressed input).
    Clusters,
    /// Per-vertex distance to the reference's vertex.
    Error,
}

/// A rendering job of the CLI.
#[derive(Clone, Debug)]
pub struct RenderRequest {
    pub input: PathBuf,
    pub frame: usize,
    pub color: ColorBy,
    pub reference: Option<PathBuf>,
    pub width: u32,
    pub height: u32,
    /// Three panels: decoded without deblocking | with deblocking | the reference.
    pub compare: bool,
    /// Deblocking of a compressed input (`None`: signalled where flagged, else the paper's).
    /// With `compare`, the middle panel's (`Off` there means the default); the first is always off.
    pub deblock: Option<DeblockMode>,
}

/// One frame's positions, triangles and, for a compressed input, labels.
struct Frame {
    positions: Vec<f32>,
    triangles: Vec<[u32; 3]>,
    labels: Option<Vec<u32>>,
}

fn name(p: &Path) -> String {
    p.display().to_string()
}

fn check_frame(file: &str, frame: usize, frames: usize) -> Result<(), RenderError> {
    if frame >= frames {
        return Err(RenderError::Frame { file: file.to_string(), frame, frames });
    }
    Ok(())
}

/// Loads frame `frame` of `path`: decoded and deblocked as each of `modes` says (`None`:
/// signalled where the stream has flags, else the paper's) when it holds a Coddyac stream,
/// else as read (the modes then only set how many copies).
fn load_frames(path: &Path, frame: usize, modes: &[Option<DeblockMode>]) -> Result<Vec<Frame>, RenderError> {
    let file = name(path);
    let doc = Document::load(path).map_err(pipeline::Error::from)?;
    let streams = extension::streams(&doc).map_err(pipeline::Error::from)?;
    if let Some(s) = streams.first() {
        let at = format!("{file}: meshes[{}].primitives[{}]", s.slots.mesh, s.slots.primitive);
        let d = codec::decode(&s.bytes).map_err(|source| pipeline::Error::Codec { file: at.clone(), source })?;
        check_frame(&file, frame, d.animation.frame_count)?;
        let mut out = Vec::new();
        for &m in modes {
            let mut d = d.clone();
            pipeline::deblock_decoded(&mut d, m, &DeblockParams::default(), &at)?;
            out.push(Frame { positions: d.animation.frame(frame).to_vec(), triangles: d.animation.triangles, labels: Some(d.labels) });
        }
        return Ok(out);
    }
    let l = pipeline::load(path, &Default::default())?;
    let a = &l.items.first().ok_or_else(|| RenderError::Input { file: file.clone(), what: "no animation".into() })?.1;
    check_frame(&file, frame, a.frame_count)?;
    Ok(modes.iter().map(|_| Frame { positions: a.frame(frame).to_vec(), triangles: a.triangles.clone(), labels: None }).collect())
}

fn vertex_errors(positions: &[f32], reference: &[f32]) -> Vec<f64> {
    positions
        .chunks_exact(3)
        .zip(reference.chunks_exact(3))
        .map(|(a, b)| (0..3).map(|c| (a[c] as f64 - b[c] as f64).powi(2)).sum::<f64>().sqrt())
        .collect()
}

/// Renders as the request says.
pub fn render_file(req: &RenderRequest) -> Result<RgbImage, RenderError> {
    let panels = if req.compare { 3 } else { 1 };
    if req.width < panels || req.height == 0 || req.width > MAX_SIDE || req.height > MAX_SIDE {
        return Err(RenderError::Size { width: req.width, height: req.height, compare: req.compare });
    }
    let input = name(&req.input);
    if req.color == ColorBy::Error && req.reference.is_none() {
        return Err(RenderError::Input { file: input, what: "--color error needs --reference ORIGINAL".into() });
    }
    if req.compare && req.reference.is_none() {
        return Err(RenderError::Input { file: input, what: "--compare needs --reference ORIGINAL".into() });
    }
    let modes: Vec<Option<DeblockMode>> = if req.compare {
        let on = if req.deblock == Some(DeblockMode::Off) { None } else { req.deblock };
        vec![Some(DeblockMode::Off), on]
    } else {
        vec![req.deblock]
    };
    let mut frames = load_frames(&req.input, req.frame, &modes)?;
    let reference = match &req.reference {
        Some(r) => {
            let f = load_frames(r, req.frame, &[Some(DeblockMode::Off)])?.remove(0);
            if f.positions.len() != frames[0].positions.len() {
                return Err(RenderError::VertexCount { file: input, found: frames[0].positions.len() / 3, reference: name(r), expected: f.positions.len() / 3 });
            }
            Some(f)
        }
        None => None,
    };
    let errors: Vec<Vec<f64>> = match (&reference, req.color) {
        (Some(r), ColorBy::Error) => frames.iter().map(|f| vertex_errors(&f.positions, &r.positions)).collect(),
        _ => Vec::new(),
    };
    // One error scale for all panels: the largest error of the first (undeblocked) panel.
    let scale = errors.first().map_or(0.0, |e| e.iter().copied().filter(|x| x.is_finite()).fold(0.0, f64::max));
    let stream_labels = frames[0].labels.clone();
    if req.compare {
        frames.extend(reference);
    }
    let pw = req.width / panels;
    let mut img = RgbImage::from_pixel(req.width, req.height, BACKGROUND);
    // One camera for all panels (fitted to the first), so that they line up.
    let cam = Camera::fit(&frames[0].positions, pw, req.height);
    for (i, f) in frames.iter().enumerate() {
        let coloring = match req.color {
            ColorBy::Error => errors.get(i).map_or(Coloring::Plain, |e| Coloring::Error { errors: e, scale }),
            // The reference panel takes the stream's labels (same vertex layout).
            ColorBy::Clusters => match f.labels.as_ref().or(stream_labels.as_ref()) {
                Some(l) if l.len() * 3 == f.positions.len() => Coloring::Clusters(l),
                _ => Coloring::Plain,
            },
        };
        draw(&mut img, i as u32 * pw, &cam, &f.positions, &f.triangles, &coloring)?;
    }
    Ok(img)
}

/// Encodes an image as PNG bytes.
pub fn png_bytes(img: &RgbImage) -> Result<Vec<u8>, String> {
    let mut out = std::io::Cursor::new(Vec::new());
    img.write_to(&mut out, image::ImageFormat::Png).map_err(|e| e.to_string())?;
    Ok(out.into_inner())
}

/// Writes the PNG to a temporary file beside `path`, then renames it into place.
pub fn write_png(img: &RgbImage, path: &Path) -> Result<(), RenderError> {
    let err = |what: String| RenderError::Write { path: name(path), what };
    let bytes = png_bytes(img).map_err(err)?;
    let tmp = path.with_extension("png.tmp");
    std::fs::write(&tmp, &bytes).map_err(|e| err(e.to_string()))?;
    std::fs::rename(&tmp, path).map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        err(e.to_string())
    })
}
