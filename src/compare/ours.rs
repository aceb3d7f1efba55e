//! Our codec at a ladder of settings, each measured as decoded (`coddyac`) and deblocked
//! with the paper's algorithm (`coddyac+deblock`), through the compressed glTF file.

use super::{transformed, CompareError, Point, Subject, OURS, OURS_DEBLOCKED, OURS_TARGETED};
use crate::codec::rate::{RateOptions, Target};
use crate::codec::Params;
use crate::deblock::DeblockParams;
use crate::pipeline::{self, DeblockMode};
use serde::Serialize;
use std::time::Instant;

/// One rung of the ladder.
#[derive(Clone, Debug, Serialize)]
pub struct Setting {
    pub label: String,
    pub params: Params,
}

fn rung(label: &str, pca_error: f64, clusters: usize, feature_bits: u8, basis_bits: u8) -> Setting {
    Setting { label: label.into(), params: Params { pca_error, clusters, feature_bits, basis_bits, ..Params::default() } }
}

/// The ladder of settings (nine rungs), coarse to fine. Chosen by trial runs on the per-frame files of
/// `../shared/data` (horse-gallop, samba, crane, pcow) so that together they span about 0.1 to
/// 2 bpfv of stream: the PCA error (equation 3) sets the basis sizes and so most of the rate,
/// feature and basis bits follow it so that quantisation stays below the PCA error, and more
/// clusters pay off only at the finer end. Figures move as the codec improves; the ladder is
/// a spread of settings, not a promise of rates.
pub fn ladder() -> Vec<Setting> {
    vec![
        rung("e0.50 k6 f6 b6", 0.50, 6, 6, 6),
        rung("e0.30 k8 f7 b7", 0.30, 8, 7, 7),
        rung("e0.15 k10 f8 b8", 0.15, 10, 8, 8),
        rung("e0.08 k12 f9 b8", 0.08, 12, 9, 8),
        rung("e0.04 k16 f10 b9", 0.04, 16, 10, 9),
        rung("e0.02 k16 f11 b10", 0.02, 16, 11, 10),
        rung("e0.01 k20 f12 b11", 0.01, 20, 12, 11),
        rung("e0.005 k20 f13 b12", 0.005, 20, 13, 12),
        rung("e0.0025 k24 f14 b13", 0.0025, 24, 14, 13),
    ]
}

/// Two rungs of the ladder, for quick runs.
pub fn quick_ladder() -> Vec<Setting> {
    let l = ladder();
    vec![l[2].clone(), l[5].clone()]
}

pub(crate) fn run(subject: &Subject, settings: &[Setting]) -> Result<Vec<Point>, CompareError> {
    let file = subject.input.display().to_string();
    let mut points = Vec::new();
    for s in settings {
        let t = Instant::now();
        let (doc, reports) = pipeline::encode(&subject.loaded, &s.params, &file)?;
        // pipeline::encode also decodes and measures for its report; our own timing of the
        // encoder alone is the report's.
        let encode_seconds = reports.first().map(|r| r.encode_seconds).unwrap_or_else(|| t.elapsed().as_secs_f64());
        let glb = doc.to_glb().map_err(pipeline::Error::from)?;
        let file_bytes = glb.len() as u64;
        let stream_bytes: usize = reports.iter().map(|r| r.stream_bytes).sum();
        // Decode the file as a user would: parse it, decode its stream, fill standard glTF.
        let reread = crate::gltf::Document::from_slice(&glb, None, &subject.name).map_err(pipeline::Error::from)?;
        for (mode, codec) in [(DeblockMode::Off, OURS), (DeblockMode::Signalled, OURS_DEBLOCKED)] {
            let t = Instant::now();
            let (_, decoded) = pipeline::decode(&reread, Some(mode), &DeblockParams::default())?;
            let decode_seconds = t.elapsed().as_secs_f64();
            let a = decoded.into_iter().next().map(|(_, a)| a).ok_or_else(|| CompareError::Input { file: file.clone(), msg: "the compressed file decoded to no animation".into() })?;
            let q = subject.measure(&transformed(&a, &subject.transform))?;
            let mut p = subject.point(codec, s.label.clone(), stream_bytes as u64, "stream bytes (connectivity, first frame, all frames)", &q);
            p.file_bytes = Some(file_bytes);
            p.encode_seconds = encode_seconds;
            p.decode_seconds = decode_seconds;
            p.note = "same vertex layout as the input".into();
            points.push(p);
        }
    }
    Ok(points)
}

/// Our stream by rate control at each `(Draco setting, its STED)`: `--target-sted` with the
/// vertices renumbered (`--reorder`: Draco's decoder renumbers them too), or in the input's
/// layout where renumbering is refused; decoded the default way, measured in world space.
pub(crate) fn targeted(subject: &Subject, targets: &[(String, f64)]) -> Result<Vec<Point>, CompareError> {
    let file = subject.input.display().to_string();
    let mut points = Vec::new();
    // Renumbered where the document allows it, else in the input's layout (shared
    // accessors, a flipbook): once for all targets.
    let renumbered = pipeline::reorder_vertices(&subject.loaded, &file).ok();
    let reordered = renumbered.is_some();
    let input = renumbered.as_ref().unwrap_or(&subject.loaded);
    for (setting, sted) in targets {
        let settings = pipeline::Settings::Target(RateOptions::new(Target::Sted(*sted)));
        let t = Instant::now();
        let (doc, reports) = pipeline::encode_settings(input, &settings, &file, false)?;
        let encode_seconds = reports.first().map(|r| r.encode_seconds).unwrap_or_else(|| t.elapsed().as_secs_f64());
        let glb = doc.to_glb().map_err(pipeline::Error::from)?;
        let stream_bytes: usize = reports.iter().map(|r| r.stream_bytes).sum();
        let reread = crate::gltf::Document::from_slice(&glb, None, &subject.name).map_err(pipeline::Error::from)?;
        let t = Instant::now();
        let (_, decoded) = pipeline::decode(&reread, None, &DeblockParams::default())?;
        let decode_seconds = t.elapsed().as_secs_f64();
        let a = decoded.into_iter().next().map(|(_, a)| a).ok_or_else(|| CompareError::Input { file: file.clone(), msg: "the compressed file decoded to no animation".into() })?;
        let a = if reordered { unpermuted(&subject.mesh_space, &a, &file)? } else { a };
        let q = subject.measure(&transformed(&a, &subject.transform))?;
        let mut p = subject.point(OURS_TARGETED, format!("STED of Draco {setting}"), stream_bytes as u64, "stream bytes (connectivity, first frame, all frames)", &q);
        p.file_bytes = Some(glb.len() as u64);
        p.encode_seconds = encode_seconds;
        p.decode_seconds = decode_seconds;
        p.note = if reordered { "vertices renumbered (--reorder), matched back by the coding order".into() } else { "same vertex layout as the input".into() };
        points.push(p);
    }
    Ok(points)
}

/// Decoded frames of a `--reorder` stream back in the input's vertex layout: the renumbering
/// is the coding order of the input animation (`codec::order`), which is deterministic.
fn unpermuted(original: &crate::Animation, decoded: &crate::Animation, file: &str) -> Result<crate::Animation, CompareError> {
    let order = crate::codec::order::coding_order(original).map_err(|source| pipeline::Error::Codec { file: file.to_string(), source })?;
    // `permute(decoded, inverse)`: vertex j of the result is decoded vertex inverse[j], the new number of input vertex j.
    let codec_err = |source| CompareError::from(pipeline::Error::Codec { file: file.to_string(), source });
    let inverse = crate::codec::order::inverse(&order).ok_or_else(|| codec_err(crate::codec::CodecError::invalid_input("the coding order is not a permutation")))?;
    crate::codec::order::permute(decoded, &inverse).map_err(codec_err)
}
