//! The software rasteriser and `coddyac render`: size, coverage, colours, determinism, errors.
#![cfg(feature = "tool")]

use crate::support;

use coddyac::codec::Params;
use coddyac::render::{self, Camera, ColorBy, Coloring, RenderError, RenderRequest, BACKGROUND};
use image::RgbImage;
use std::path::{Path, PathBuf};
use std::process::Command;

fn sample() -> PathBuf {
    support::crate_root().join("samples/waving_cloth.glb")
}

/// The cloth sample compressed at a low setting (visible cluster steps), in `dir`.
fn compressed(dir: &Path) -> PathBuf {
    let l = coddyac::pipeline::load(&sample(), &Default::default()).unwrap();
    let params = Params { pca_error: 0.1, clusters: 12, feature_bits: 8, basis_bits: 6, ..Params::default() };
    let (doc, _) = coddyac::pipeline::encode(&l, &params, "cloth").unwrap();
    let out = dir.join("cloth.cdy.glb");
    doc.save(&out).unwrap();
    out
}

fn request(input: &Path, frame: usize, w: u32, h: u32) -> RenderRequest {
    RenderRequest { input: input.to_path_buf(), frame, color: ColorBy::Clusters, reference: None, width: w, height: h, compare: false, deblock: None }
}

fn mesh_fraction(img: &RgbImage, x0: u32, x1: u32) -> f64 {
    let mut n = 0usize;
    for y in 0..img.height() {
        for x in x0..x1 {
            n += (*img.get_pixel(x, y) != BACKGROUND) as usize;
        }
    }
    n as f64 / ((x1 - x0) * img.height()) as f64
}

#[test]
fn renders_a_png_of_the_requested_size_that_shows_the_clusters() {
    let dir = support::tempdir();
    let input = compressed(dir.path());
    let out = dir.path().join("frame.png");
    let status = Command::new(env!("CARGO_BIN_EXE_coddyac"))
        .args(["render", input.to_str().unwrap(), "--frame", "17", "--size", "320x240", "-o", out.to_str().unwrap()])
        .status()
        .unwrap();
    assert!(status.success());
    let bytes = std::fs::read(&out).unwrap();
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
    let img = image::load_from_memory(&bytes).unwrap().to_rgb8();
    assert_eq!((img.width(), img.height()), (320, 240));
    let covered = mesh_fraction(&img, 0, 320);
    assert!((0.2..0.95).contains(&covered), "mesh covers {covered:.3} of the image");
    // Twelve clusters: many distinct hues, and dark border pixels between them.
    let mut colours: Vec<[u8; 3]> = img.pixels().map(|p| [p[0] / 32, p[1] / 32, p[2] / 32]).collect();
    colours.sort();
    colours.dedup();
    assert!(colours.len() >= 8, "only {} colour classes", colours.len());
    let dark = img.pixels().filter(|p| p.0.iter().all(|&c| c < 40)).count();
    assert!(dark > 100, "{dark} border pixels");
}

#[test]
fn the_same_request_gives_the_same_bytes() {
    let dir = support::tempdir();
    let input = compressed(dir.path());
    let mut req = request(&input, 30, 200, 150);
    req.reference = Some(sample());
    req.compare = true;
    let a = render::png_bytes(&render::render_file(&req).unwrap()).unwrap();
    let b = render::png_bytes(&render::render_file(&req).unwrap()).unwrap();
    assert_eq!(a, b);
    let single = request(&input, 30, 200, 150);
    let c = render::png_bytes(&render::render_file(&single).unwrap()).unwrap();
    let d = render::png_bytes(&render::render_file(&single).unwrap()).unwrap();
    assert_eq!(c, d);
    assert_ne!(a, c);
}

#[test]
fn a_frame_outside_the_animation_is_an_error() {
    let dir = support::tempdir();
    let input = compressed(dir.path());
    let frames = coddyac::pipeline::load(&sample(), &Default::default()).unwrap().items[0].1.frame_count;
    match render::render_file(&request(&input, frames, 100, 100)) {
        Err(RenderError::Frame { frame, frames: n, .. }) => assert_eq!((frame, n), (frames, frames)),
        other => panic!("expected a frame error, got {other:?}"),
    }
    assert!(render::render_file(&request(&input, frames - 1, 100, 100)).is_ok());
    // An uncompressed input too, and through the CLI: exit code 1, message naming the frame.
    assert!(matches!(render::render_file(&request(&sample(), 10_000, 100, 100)), Err(RenderError::Frame { .. })));
    let out = dir.path().join("x.png");
    let o = Command::new(env!("CARGO_BIN_EXE_coddyac"))
        .args(["render", input.to_str().unwrap(), "--frame", "999", "-o", out.to_str().unwrap()])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("frame 999") && err.contains("cloth.cdy.glb"), "{err}");
    assert!(!out.exists());
}

#[test]
fn bad_sizes_and_missing_references_are_errors() {
    let dir = support::tempdir();
    let input = compressed(dir.path());
    assert!(matches!(render::render_file(&request(&input, 0, 0, 100)), Err(RenderError::Size { .. })));
    assert!(matches!(render::render_file(&request(&input, 0, 100, render::MAX_SIDE + 1)), Err(RenderError::Size { .. })));
    let mut req = request(&input, 0, 2, 100);
    req.compare = true;
    req.reference = Some(sample());
    assert!(matches!(render::render_file(&req), Err(RenderError::Size { .. })));
    let mut req = request(&input, 0, 300, 100);
    req.compare = true;
    assert!(matches!(render::render_file(&req), Err(RenderError::Input { .. })));
    let mut req = request(&input, 0, 300, 100);
    req.color = ColorBy::Error;
    assert!(matches!(render::render_file(&req), Err(RenderError::Input { .. })));
    let o = Command::new(env!("CARGO_BIN_EXE_coddyac"))
        .args(["render", input.to_str().unwrap(), "--size", "12by3", "-o", "/dev/null"])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
}

#[test]
fn compare_draws_three_panels_and_error_colours_follow_the_error() {
    let dir = support::tempdir();
    let input = compressed(dir.path());
    let mut req = request(&input, 25, 600, 200);
    req.reference = Some(sample());
    req.compare = true;
    req.color = ColorBy::Error;
    let img = render::render_file(&req).unwrap();
    assert_eq!((img.width(), img.height()), (600, 200));
    for p in 0..3 {
        let f = mesh_fraction(&img, p * 200, (p + 1) * 200);
        assert!((0.2..0.95).contains(&f), "panel {p} covers {f:.3}");
    }
    // The decoded panel has warm (large-error) pixels; the reference panel is drawn grey.
    let warm = |x0: u32, x1: u32| (0..200).flat_map(|y| (x0..x1).map(move |x| (x, y))).filter(|&(x, y)| {
        let p = img.get_pixel(x, y);
        p[0] as i32 > p[2] as i32 + 60
    }).count();
    assert!(warm(0, 200) > 0);
    assert_eq!(warm(400, 600), 0);
    // The original against itself: no error anywhere, so no warm pixel at all.
    let mut same = request(&sample(), 25, 200, 200);
    same.reference = Some(sample());
    same.color = ColorBy::Error;
    let img = render::render_file(&same).unwrap();
    assert!(mesh_fraction(&img, 0, 200) > 0.2);
    assert!(img.pixels().all(|p| p[0] as i32 <= p[2] as i32), "a pixel shows error where there is none");
}

#[test]
fn a_triangle_fills_half_of_its_fitted_box() {
    // A right triangle whose bounding box is square: fitted into a square panel with the 5%
    // margin it covers half of the 90% × 90% box, i.e. 0.405 of the image.
    let frame = [0.0f32, 0.0, 0.0, 2.0, 0.0, 0.0, 0.0, 2.0, 0.0];
    let cam = Camera::fit(&frame, 200, 200);
    let mut img = RgbImage::from_pixel(200, 200, BACKGROUND);
    render::draw(&mut img, 0, &cam, &frame, &[[0, 1, 2]], &Coloring::Plain).unwrap();
    let f = mesh_fraction(&img, 0, 200);
    assert!((f - 0.405).abs() < 0.01, "covers {f:.4}");
    // The right angle sits at the lower left: front view, y up.
    assert_ne!(*img.get_pixel(15, 185), BACKGROUND);
    assert_eq!(*img.get_pixel(185, 15), BACKGROUND);
    // A panel wider than the image is refused, not drawn out of bounds.
    assert!(matches!(render::draw(&mut img, 50, &cam, &frame, &[[0, 1, 2]], &Coloring::Plain), Err(RenderError::Shape { .. })));
    // Labels must match the vertex count.
    assert!(matches!(render::draw(&mut img, 0, &cam, &frame, &[[0, 1, 2]], &Coloring::Clusters(&[0, 1])), Err(RenderError::Shape { .. })));
}
