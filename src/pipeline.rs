//! The main jobs as library calls: load any supported input, convert to per-frame glTF,
//! encode into the extension, decode back (with deblocking), and measure. The CLI is a
//! thin shell over these.

use crate::animation::Animation;
use crate::codec::{self, rate, CodecError, Params, SectionSizes};
use crate::deblock::{DeblockError, DeblockParams};
use crate::gltf::{self, extension, AnimationRef, Document, GltfError, Layout, ReadOptions};
use crate::metrics::{self, MetricsError, StedContext, StedParams};
use crate::seq::{self, SeqError};
use serde::{Deserialize, Serialize};
use serde_json::{json, Value};
use std::path::Path;
use std::time::Instant;

/// Any failure of a main job, naming the file it concerns.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    #[error(transparent)]
    Gltf(#[from] GltfError),
    #[error(transparent)]
    Sequence(#[from] SeqError),
    #[error("{file}: {source}")]
    Codec { file: String, source: CodecError },
    #[error("{file}: {source}")]
    Metrics { file: String, source: MetricsError },
    #[error("{file}: deblocking: {source}")]
    Deblock { file: String, source: DeblockError },
    #[error("{file}: rate control: {source}")]
    Rate { file: String, source: rate::RateError },
    #[error("{0}")]
    Input(String),
}

/// An input document with the animations found in it.
pub struct Loaded {
    pub doc: Document,
    pub items: Vec<(AnimationRef, Animation)>,
    /// Size of the input file(s) in bytes.
    pub input_bytes: u64,
}

/// True for inputs read as OBJ/PLY frame sequences (a folder, a glob, or one such file).
pub fn is_sequence(path: &Path) -> bool {
    let s = path.to_string_lossy();
    path.is_dir()
        || s.contains('*')
        || s.contains('?')
        || matches!(path.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase).as_deref(), Some("obj" | "ply"))
}

/// Loads a glTF file or an OBJ/PLY frame sequence.
pub fn load(path: &Path, opts: &ReadOptions) -> Result<Loaded, Error> {
    load_with(path, opts, false)
}

/// [`load`], then [`Loaded::drop_replaced_data`], as encoding loads its input: the same
/// result, but a GLB's binary chunk stays in the file while the frames are read out of it
/// (a range at a time), so that the morph targets' bytes and the frames, each the size of
/// the frames, are never in memory together.
pub fn load_replacing(path: &Path, opts: &ReadOptions) -> Result<Loaded, Error> {
    let mut loaded = load_with(path, opts, true)?;
    loaded.drop_replaced_data()?;
    // Nothing was dropped (so nothing compacted): the chunk is read in whole, as `load` holds it.
    loaded.doc.read_deferred()?;
    Ok(loaded)
}

fn load_with(path: &Path, opts: &ReadOptions, deferred: bool) -> Result<Loaded, Error> {
    if is_sequence(path) {
        let fps = opts.fps.unwrap_or(30.0);
        let files = seq::list_frames(path)?;
        let input_bytes = files.iter().filter_map(|f| std::fs::metadata(f).ok()).map(|m| m.len()).sum();
        let anim = seq::read_sequence(path, fps)?;
        let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_else(|| "frames".into());
        let (doc, r) = document_for(&anim, &name);
        return Ok(Loaded { doc, items: vec![(r, anim)], input_bytes });
    }
    let doc = if deferred { Document::load_deferred(path)? } else { Document::load(path)? };
    // A compressed file's positions are not stored (they read as zeros): decode it first.
    if doc.list("extensionsUsed").iter().any(|e| e.as_str() == Some(extension::EXTENSION)) {
        return Err(Error::Input(format!("{}: already compressed ({}); decode it first", path.display(), extension::EXTENSION)));
    }
    let input_bytes = std::fs::metadata(path).map(|m| m.len()).unwrap_or(0);
    let refs = gltf::find_animations(&doc, opts)?;
    if refs.is_empty() {
        return Err(Error::Input(format!("{}: no animated triangle mesh found", path.display())));
    }
    let items = refs
        .into_iter()
        .map(|r| {
            let a = gltf::read_animation(&doc, &r, opts)?;
            Ok((r, a))
        })
        .collect::<Result<Vec<_>, GltfError>>()?;
    Ok(Loaded { doc, items, input_bytes })
}

/// A minimal document holding one static mesh (frame 0) that the writer then animates.
fn document_for(anim: &Animation, name: &str) -> (Document, AnimationRef) {
    let mut doc = Document::new(
        json!({
            "asset": {"version": "2.0", "generator": concat!("coddyac ", env!("CARGO_PKG_VERSION"))},
            "scene": 0,
            "scenes": [{"nodes": [0]}],
            "nodes": [{"name": name, "mesh": 0}],
            "meshes": [{"name": name, "primitives": [{"attributes": {"POSITION": 0}, "indices": 1, "mode": 4}]}],
        }),
        Vec::new(),
        name,
        true,
    );
    let base: Vec<u8> = anim.frame(0).iter().flat_map(|x| x.to_le_bytes()).collect();
    let view = doc.add_buffer_view(&base, Some(34962));
    doc.add_accessor(json!({"bufferView": view, "componentType": 5126, "count": anim.vertex_count, "type": "VEC3"}));
    let idx: Vec<u8> = anim.triangles.iter().flatten().flat_map(|i| i.to_le_bytes()).collect();
    let view = doc.add_buffer_view(&idx, Some(34963));
    doc.add_accessor(json!({"bufferView": view, "componentType": 5125, "count": anim.triangles.len() * 3, "type": "SCALAR"}));
    let r = AnimationRef {
        mesh: 0,
        primitive: 0,
        node: Some(0),
        clip: None,
        clip_name: Some(name.to_string()),
        layout: Layout::PerFrameMorph,
        vertex_count: anim.vertex_count,
        triangle_count: anim.triangles.len(),
        frame_count: anim.frame_count,
        flipbook_nodes: Vec::new(),
    };
    (doc, r)
}

/// Of the accessors in `counted` (each with the references to it the caller counted), those
/// that nothing else in `doc` references.
fn referenced_only_by(doc: &mut Document, counted: std::collections::BTreeMap<usize, usize>) -> Vec<usize> {
    let all = doc.accessor_ref_counts();
    counted.into_iter().filter(|(i, n)| all.get(i) == Some(n)).map(|(i, _)| i).collect()
}

/// The input in the standard per-frame layout: the document without the frames' data, then
/// that data at the end of buffer 0 ([`extension::write_frames_data`]).
pub fn to_per_frame(loaded: &Loaded) -> Result<Document, Error> {
    Ok(per_frame_into(loaded, None)?.0)
}

/// [`to_per_frame`] with the frames' data in `tail` if given; its length beside the document.
fn per_frame_into(loaded: &Loaded, tail: Option<&std::fs::File>) -> Result<(Document, u64), Error> {
    let (mut doc, bases) = per_frame_shell(loaded)?;
    let slots = extension::locate(&doc, &loaded.items)?;
    let len = extension::write_frames_data(&mut doc, &loaded.items, &slots, &bases, tail)?;
    Ok((doc, len))
}

/// `coddyac convert`: [`to_per_frame`] saved to `path` (`.glb` or `.gltf`), atomically, with
/// the frames' data written to a file beside `path` as it is made rather than into memory
/// beside the frames (as [`decode_to_file`] does). The same file as `to_per_frame`'s saved.
pub fn convert_to_file(loaded: &Loaded, path: &Path) -> Result<(), Error> {
    loaded.doc.output_kind(path)?;
    save_made(path, |tail| per_frame_into(loaded, tail).map(|(doc, len)| (doc, (), len)))
}

/// The input in the per-frame layout without the frames' data (the accessors' count, type
/// and bounds only), and the bases that data is written from (see
/// [`gltf::write_per_frame_without_data`]).
fn per_frame_shell(loaded: &Loaded) -> Result<(Document, gltf::Bases), Error> {
    let mut doc = loaded.doc.clone_with_room(gltf::per_frame_room(&loaded.items));
    let bases = gltf::write_per_frame_without_data(&mut doc, &loaded.items)?;
    Ok((doc, bases))
}

impl Loaded {
    /// Drops from the input document the data of the accessors that encoding replaces and
    /// nothing else uses: the morph targets of the animated primitives (every primitive of
    /// a mesh with targets is among the items, or `write_per_frame` refuses it). They were
    /// read into `items` already and would otherwise stay in memory (their size is that of
    /// the frames) through the whole encode. The encoded file is the same.
    pub fn drop_replaced_data(&mut self) -> Result<(), Error> {
        let mut from_targets: std::collections::BTreeMap<usize, usize> = Default::default();
        let mut seen = std::collections::BTreeSet::new();
        for (r, _) in &self.items {
            if !seen.insert((r.mesh, r.primitive)) {
                continue;
            }
            let targets = self.doc.json.pointer(&format!("/meshes/{}/primitives/{}/targets", r.mesh, r.primitive)).and_then(Value::as_array);
            for t in targets.into_iter().flatten() {
                for v in t.as_object().into_iter().flat_map(|o| o.values()) {
                    if let Some(i) = v.as_u64() {
                        *from_targets.entry(i as usize).or_default() += 1;
                    }
                }
            }
        }
        let mut dropped = false;
        // Used elsewhere too (another primitive, a sampler…): kept.
        for i in referenced_only_by(&mut self.doc, from_targets) {
            if let Some(a) = self.doc.list_mut("accessors").get_mut(i).and_then(Value::as_object_mut) {
                // A sparse accessor's views are kept (they are few bytes); its base is dropped.
                dropped |= a.remove("bufferView").is_some();
                a.remove("byteOffset");
            }
        }
        if dropped {
            self.doc.compact()?;
        }
        Ok(())
    }
}

pub use crate::codec::DeblockMode;

/// Deblocks decoded frames in place as `mode` says; `None` picks the signalled
/// deblocking where the stream has flags and the paper's otherwise.
pub fn deblock_decoded(d: &mut codec::Decoded, mode: Option<DeblockMode>, params: &DeblockParams, file: &str) -> Result<DeblockMode, Error> {
    let mode = mode.unwrap_or_else(|| codec::signal::default_mode(d));
    d.deblock(mode, params).map_err(|source| Error::Deblock { file: file.to_string(), source })?;
    Ok(mode)
}

/// Errors of decoded against original, for reports.
#[derive(Clone, Debug, Serialize)]
pub struct Quality {
    pub kg: f64,
    pub sted: f64,
    pub sted_spatial: f64,
    pub sted_temporal: f64,
    pub max_error: f64,
    pub rms_error: f64,
}

pub fn measure(original: &Animation, decoded: &Animation, ctx: &StedContext, file: &str) -> Result<Quality, Error> {
    let err = |source| Error::Metrics { file: file.to_string(), source };
    let s = ctx.sted(&decoded.positions).map_err(err)?;
    let ve = metrics::vertex_error(original, decoded).map_err(err)?;
    Ok(Quality {
        kg: metrics::kg(original, decoded).map_err(err)?,
        sted: s.sted,
        sted_spatial: s.spatial,
        sted_temporal: s.temporal,
        max_error: ve.max,
        rms_error: ve.rms,
    })
}

/// Where a variant's frame comes from: its own frame 0, another stream's, or nowhere.
enum FrameSource {
    Own,
    Given(Vec<f32>),
    Absent,
}

/// What the encode report needs of one deblocking variant of a decoded stream.
struct Variant {
    /// Frame 0 as deblocked.
    frame0: Vec<f32>,
    /// The bounds of the target deltas against the POSITION, when that was given.
    bounds: Option<Vec<extension::Bounds>>,
    /// The errors of the frames as the file stores them against the base, when that was given.
    quality: Option<Quality>,
}

/// Deblocks the decoded `frames` (of `d`, whose own positions are not read) in `mode` a
/// window at a time and measures them as [`measure`] would the whole variant turned into its
/// stored form (`extension::to_stored` against `base`), with the bounds of its targets against
/// `position` (`extension::target_bounds`): the same figures, holding a window of frames rather
/// than all of them.
#[allow(clippy::too_many_arguments)]
fn measure_variant(
    original: &Animation,
    ctx: &StedContext,
    d: &codec::Decoded,
    frames: &impl codec::signal::DecodedFrames,
    mode: DeblockMode,
    slots: &extension::FrameSlots,
    position: FrameSource,
    base: FrameSource,
    file: &str,
) -> Result<Variant, Error> {
    use rayon::prelude::*;
    let derr = |source| Error::Deblock { file: file.to_string(), source };
    let merr = |source| Error::Metrics { file: file.to_string(), source };
    let deblocker = codec::signal::FrameDeblocker::new(d, frames, mode, &DeblockParams::default()).map_err(derr)?;
    let n = (3 * d.animation.vertex_count).max(1);
    let mut sums = match base {
        FrameSource::Absent => None,
        _ => Some(metrics::FrameByFrame::new(original, ctx, &d.animation).map_err(merr)?),
    };
    fn resolve<'x>(s: &'x FrameSource, frame0: &'x [f32]) -> Option<&'x [f32]> {
        match s {
            FrameSource::Own => Some(frame0),
            FrameSource::Given(x) => Some(x),
            FrameSource::Absent => None,
        }
    }
    let mut frame0 = Vec::new();
    let mut bounds = Vec::new();
    frames.for_each_window(|range, window| {
        deblocker.apply_window(range.start, window).map_err(derr)?;
        if range.start == 0 {
            frame0 = window[..n.min(window.len())].to_vec();
        }
        if let Some(p) = resolve(&position, &frame0) {
            let b: Vec<Option<extension::Bounds>> = window.par_chunks(n).zip(range.clone()).map(|(x, k)| extension::frame_target_bounds(slots, k, x, p)).collect();
            bounds.extend(b.into_iter().flatten());
        }
        if let (Some(b), Some(sums)) = (resolve(&base, &frame0), sums.as_mut()) {
            window.par_chunks_mut(n).zip(range.clone()).for_each(|(x, k)| extension::frame_to_stored(slots, k, x, b));
            sums.add_window(window).map_err(merr)?;
        }
        Ok::<(), Error>(())
    })?;
    let quality = match sums {
        None => None,
        Some(s) => {
            let m = s.finish().map_err(merr)?;
            Some(Quality {
                kg: m.kg,
                sted: m.sted.sted,
                sted_spatial: m.sted.spatial,
                sted_temporal: m.sted.temporal,
                max_error: m.vertex.max,
                rms_error: m.vertex.rms,
            })
        }
    };
    Ok(Variant { frame0, bounds: (!matches!(position, FrameSource::Absent)).then_some(bounds), quality })
}

/// What encoding did to one clip of one primitive.
#[derive(Clone, Debug, Serialize)]
pub struct ItemReport {
    pub mesh: usize,
    pub primitive: usize,
    pub clip: Option<String>,
    pub layout: String,
    pub vertices: usize,
    pub triangles: usize,
    pub frames: usize,
    pub clusters: usize,
    pub basis_sizes: Vec<Vec<usize>>,
    pub sections: SectionSizes,
    pub stream_bytes: usize,
    pub stream_bpfv: f64,
    /// Decoded without deblocking.
    pub plain: Quality,
    /// Decoded with the paper's deblocking on every frame.
    pub deblocked: Quality,
    /// Decoded with the deblocking the stream signals (only where it lowers STED).
    pub signalled: Option<Quality>,
    /// Frames flagged for deblocking, of `frames`.
    pub flagged_frames: Option<usize>,
    /// Decoded with deblocking and temporal smoothing of the cluster transforms.
    pub smoothed: Quality,
    pub encode_seconds: f64,
    pub decode_seconds: f64,
    /// The encoder settings of this item's stream.
    pub params: Params,
    /// How rate control chose them, when it did.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rate: Option<RateReport>,
}

/// What rate control tried for one item and why it chose what it chose.
#[derive(Clone, Debug, Serialize)]
pub struct RateReport {
    pub target: rate::Target,
    pub max_kg: Option<f64>,
    pub trials: Vec<rate::Trial>,
    /// Index into `trials`.
    pub chosen: usize,
    /// Indices into `trials`, by size.
    pub frontier: Vec<usize>,
    pub reason: String,
    pub seconds: f64,
}

/// How to pick the encoder settings of each item.
#[derive(Clone, Debug)]
pub enum Settings {
    /// These, for every item.
    Fixed(Params),
    /// Rate control, item by item.
    Target(rate::RateOptions),
}

impl Settings {
    /// Whether the vertices are renumbered into the coding order before encoding.
    pub fn reorder_vertices(&self) -> bool {
        match self {
            Settings::Fixed(p) => p.reorder_vertices,
            Settings::Target(o) => o.base.reorder_vertices,
        }
    }
}

/// Encodes every item of `loaded` into a compressed document.
pub fn encode(loaded: &Loaded, params: &Params, file: &str) -> Result<(Document, Vec<ItemReport>), Error> {
    encode_with(loaded, params, file, false)
}

/// [`encode`]; with `fallback` the uncompressed per-frame data stays in the file beside the
/// streams, and the extension is optional (`extensionsUsed` only).
pub fn encode_with(loaded: &Loaded, params: &Params, file: &str, fallback: bool) -> Result<(Document, Vec<ItemReport>), Error> {
    encode_settings(loaded, &Settings::Fixed(params.clone()), file, fallback)
}

/// [`encode_with`] with the settings fixed or found by rate control.
pub fn encode_settings(loaded: &Loaded, settings: &Settings, file: &str, fallback: bool) -> Result<(Document, Vec<ItemReport>), Error> {
    let (doc, reports, _) = if settings.reorder_vertices() {
        encode_in_order(&reorder_vertices(loaded, file)?, settings, file, fallback, None)?
    } else {
        encode_in_order(loaded, settings, file, fallback, None)?
    };
    Ok((doc, reports))
}

/// [`encode_settings`] taking the input, which is then renumbered in place (no second copy
/// of the frames).
pub fn encode_owned(loaded: Loaded, settings: &Settings, file: &str, fallback: bool) -> Result<(Document, Vec<ItemReport>), Error> {
    let loaded = if settings.reorder_vertices() { into_coding_order(loaded, file)? } else { loaded };
    let (doc, reports, _) = encode_in_order(&loaded, settings, file, fallback, None)?;
    Ok((doc, reports))
}

/// `coddyac encode`: [`encode_owned`] saved to `path` (`.glb` or `.gltf`), atomically; with
/// `fallback`, the frames' data goes to a file beside `path` as it is made (as
/// [`decode_to_file`]'s does) rather than into memory beside the frames. The same file as
/// [`encode_owned`]'s document saved.
pub fn encode_to_file(loaded: Loaded, settings: &Settings, file: &str, fallback: bool, path: &Path) -> Result<Vec<ItemReport>, Error> {
    loaded.doc.output_kind(path)?;
    let loaded = if settings.reorder_vertices() { into_coding_order(loaded, file)? } else { loaded };
    let encode = move |tail: Option<&std::fs::File>| {
        let done = encode_in_order(&loaded, settings, file, fallback, tail);
        drop(loaded);
        done
    };
    if !fallback {
        // Nothing large to write beside the output.
        let (doc, reports, _) = encode(None)?;
        doc.save(path)?;
        return Ok(reports);
    }
    save_made(path, encode)
}

/// [`encode_settings`] of an input already in the order asked (renumbered or not); with
/// `fallback` and `tail`, the frames' data goes to `tail` (see
/// [`extension::write_frames_data`]), whose length is returned beside the document.
fn encode_in_order(loaded: &Loaded, settings: &Settings, file: &str, fallback: bool, tail: Option<&std::fs::File>) -> Result<(Document, Vec<ItemReport>, u64), Error> {
    // The per-frame document without the frames' data (what `attach` leaves of them): the slots
    // come from it and the streams go into it at the end. With `fallback` the file keeps the
    // frames, whose data is written into it after the streams (holding it through the coding
    // and the report's decodes would cost the frames' size again at the peak).
    let (shell, bases) = per_frame_shell(loaded)?;
    let slots = extension::locate(&shell, &loaded.items)?;
    let cerr = |source| Error::Codec { file: file.to_string(), source };
    let merr = |source| Error::Metrics { file: file.to_string(), source };
    /// One item's stream and what its report needs, without keeping a copy of the frames
    /// per deblocking mode (they are measured as they are made).
    struct Coded {
        encoded: codec::Encoded,
        params: Params,
        rate: Option<RateReport>,
        /// The deblocking a decoder applies by default: the accessors' min/max describe its frames.
        default_mode: DeblockMode,
        /// The bounds of those frames' target deltas against the primitive's POSITION (what
        /// `attach` needs of them; the frames themselves are not kept).
        target_bounds: Option<Vec<extension::Bounds>>,
        /// Frame 0 under each reported mode: the base that `as_stored` takes from the
        /// primitive's filling stream.
        first_frames: Vec<(DeblockMode, Vec<f32>)>,
        qualities: Vec<(DeblockMode, Quality)>,
        /// Kept only when the filling stream comes later, for the second pass.
        decoded: Option<codec::Parts>,
        flagged_frames: Option<usize>,
        encode_seconds: f64,
        decode_seconds: f64,
    }
    let reported = [DeblockMode::Off, DeblockMode::Paper, DeblockMode::Smoothed, DeblockMode::Signalled];
    // The figures are those of the decoded file: frames as its accessors hold them, against the
    // POSITION that the primitive's filling stream gives (as `extension::attach` picks it).
    let filler = |i: usize| extension::position_filler(&slots, i);
    let first_of = |c: &Coded, mode: DeblockMode| c.first_frames.iter().find(|x| x.0 == mode).map(|x| x.1.clone());
    // The POSITION of the decoded file: the filling stream's frame 0 as decoded by default.
    fn position_of(c: &Coded) -> Option<&Vec<f32>> {
        c.first_frames.iter().find(|x| x.0 == c.default_mode).map(|x| &x.1)
    }
    let mut coded: Vec<Coded> = Vec::with_capacity(loaded.items.len());
    for (i, (_, a)) in loaded.items.iter().enumerate() {
        let t = Instant::now();
        let (e, params, rate) = match settings {
            Settings::Fixed(p) => (codec::encode_with_report(a, p).map_err(cerr)?, p.clone(), None),
            Settings::Target(options) => {
                let o = rate::search(a, options).map_err(|source| Error::Rate { file: file.to_string(), source })?;
                let report = RateReport {
                    target: options.target,
                    max_kg: if matches!(options.target, rate::Target::Kg(_)) { None } else { options.max_kg },
                    trials: o.trials,
                    chosen: o.chosen,
                    frontier: o.frontier,
                    reason: o.reason,
                    seconds: t.elapsed().as_secs_f64(),
                };
                (o.encoded, o.params, Some(report))
            }
        };
        let encode_seconds = t.elapsed().as_secs_f64();
        let t = Instant::now();
        // Decoded without making the frames, which each variant below makes a window at a
        // time (all of them beside the input were the report's peak); the decode time counts
        // one pass that makes them.
        let parts = codec::decode_parts(&e.bytes).map_err(cerr)?;
        codec::signal::DecodedFrames::for_each_window(&parts, |_, _| Ok::<(), Error>(()))?;
        let decode_seconds = t.elapsed().as_secs_f64();
        let d = &parts.decoded;
        let flagged_frames = d.signalling.as_ref().map(|s| s.flags.iter().filter(|&&f| f).count());
        let default_mode = codec::signal::default_mode(d);
        let f = filler(i);
        let ctx = StedContext::new(a, &StedParams::default()).map_err(merr)?;
        let mut first_frames = Vec::new();
        let mut qualities = Vec::new();
        let mut target_bounds = None;
        let modes: Vec<DeblockMode> = reported.into_iter().filter(|&m| m != DeblockMode::Signalled || d.signalling.is_some()).collect();
        // One variant at a time, each made and measured frame by frame from the decoded stream.
        // Modes that change no frame give the plain frames: against this item's own frame 0,
        // one of them is measured (the default mode first where it is one, for the bounds) and
        // the others take its figures (two of the four passes on a stream with no frame flagged).
        let plain = |m: DeblockMode| f == i && codec::signal::changes_no_frame(d, m);
        let mut order = modes.clone();
        if plain(default_mode) {
            order.sort_by_key(|&m| m != default_mode);
        }
        let mut shared: Option<(Option<Quality>, Vec<f32>)> = None;
        for &mode in &order {
            if let (true, Some((quality, frame0))) = (plain(mode), &shared) {
                qualities.extend(quality.clone().map(|q| (mode, q)));
                first_frames.push((mode, frame0.clone()));
                continue;
            }
            let own = |x: Option<&Vec<f32>>| if f == i { FrameSource::Own } else { x.map_or(FrameSource::Absent, |p| FrameSource::Given(p.clone())) };
            let position = if mode == default_mode { own(if f < i { position_of(&coded[f]) } else { None }) } else { FrameSource::Absent };
            let theirs = if f < i { first_of(&coded[f], mode) } else { None };
            let base = own(theirs.as_ref());
            let v = measure_variant(a, &ctx, d, &parts, mode, &slots[i], position, base, file)?;
            if mode == default_mode && v.bounds.is_some() {
                target_bounds = v.bounds;
            }
            if plain(mode) {
                shared = Some((v.quality.clone(), v.frame0.clone()));
            }
            qualities.extend(v.quality.map(|q| (mode, q)));
            first_frames.push((mode, v.frame0));
        }
        let decoded = if f > i { Some(parts) } else { None };
        coded.push(Coded { encoded: e, params, rate, default_mode, target_bounds, first_frames, qualities, decoded, flagged_frames, encode_seconds, decode_seconds });
    }
    // Second pass for items whose filling stream came after them.
    for i in 0..coded.len() {
        let Some(d) = coded[i].decoded.take() else { continue };
        let (f, a) = (filler(i), &loaded.items[i].1);
        let ctx = StedContext::new(a, &StedParams::default()).map_err(merr)?;
        let modes: Vec<DeblockMode> = coded[i].first_frames.iter().map(|x| x.0).collect();
        for mode in modes {
            let given = |x: Option<Vec<f32>>| x.map_or(FrameSource::Absent, FrameSource::Given);
            let position = if mode == coded[i].default_mode { given(position_of(&coded[f]).cloned()) } else { FrameSource::Absent };
            let v = measure_variant(a, &ctx, &d.decoded, &d, mode, &slots[i], position, given(first_of(&coded[f], mode)), file)?;
            if mode == coded[i].default_mode {
                coded[i].target_bounds = v.bounds;
            }
            coded[i].qualities.extend(v.quality.map(|q| (mode, q)));
        }
    }
    let mut reports = Vec::new();
    for ((r, a), c) in loaded.items.iter().zip(&coded) {
        let quality = |mode: DeblockMode| c.qualities.iter().find(|q| q.0 == mode).map(|q| q.1.clone());
        let missing = || Error::Input(format!("{file}: internal: a deblocking variant is missing"));
        let e = &c.encoded;
        reports.push(ItemReport {
            mesh: r.mesh,
            primitive: r.primitive,
            clip: r.clip_name.clone(),
            layout: r.layout.describe().to_string(),
            vertices: a.vertex_count,
            triangles: a.triangles.len(),
            frames: a.frame_count,
            clusters: e.report.clusters,
            basis_sizes: e.report.basis_sizes.clone(),
            sections: e.report.sections.clone(),
            stream_bytes: e.bytes.len(),
            stream_bpfv: metrics::bpfv(e.bytes.len(), a.vertex_count, a.frame_count),
            plain: quality(DeblockMode::Off).ok_or_else(missing)?,
            deblocked: quality(DeblockMode::Paper).ok_or_else(missing)?,
            signalled: quality(DeblockMode::Signalled),
            flagged_frames: c.flagged_frames,
            smoothed: quality(DeblockMode::Smoothed).ok_or_else(missing)?,
            encode_seconds: c.encode_seconds,
            decode_seconds: c.decode_seconds,
            params: c.params.clone(),
            rate: c.rate.clone(),
        });
    }
    // The accessors' min/max describe what a decoder gives by default.
    let mut doc = shell;
    let mut attachments = Vec::with_capacity(coded.len());
    for (slots, c) in slots.iter().cloned().zip(coded) {
        let internal = |what: &str| Error::Input(format!("{file}: internal: {what} of meshes[{}].primitives[{}] missing", slots.mesh, slots.primitive));
        let frame0 = position_of(&c).cloned().ok_or_else(|| internal("the default frame 0"))?;
        let target_bounds = c.target_bounds.ok_or_else(|| internal("the target bounds"))?;
        attachments.push(extension::BoundedAttachment { slots, stream: c.encoded.bytes, frame0, target_bounds });
    }
    extension::attach_bounded(&mut doc, &attachments, fallback)?;
    drop(attachments);
    let tail_len = if fallback { extension::write_frames_data(&mut doc, &loaded.items, &slots, &bases, tail)? } else { 0 };
    Ok((doc, reports, tail_len))
}

/// The input with the vertices of every animated primitive renumbered into the order the
/// encoder codes them (see `codec::order`), in the document (every attribute, morph target
/// and the indices, `gltf::reorder`) and in the items alike; the stream's order map is then
/// the identity and costs next to nothing. Every clip of a primitive takes the order of its
/// first clip (the connectivity is the primitive's; only the welding of equal trajectories
/// can differ between clips). Refused, naming the primitive, where a primitive cannot be
/// renumbered on its own (shared accessors, flipbooks, …): encode without reordering then.
pub fn reorder_vertices(loaded: &Loaded, file: &str) -> Result<Loaded, Error> {
    let mut doc = loaded.doc.clone();
    let orders = renumber(&mut doc, &loaded.items, file)?;
    let mut items = Vec::with_capacity(loaded.items.len());
    for ((r, a), order) in loaded.items.iter().zip(&orders) {
        items.push((r.clone(), permute(a, order, file)?));
    }
    Ok(Loaded { doc, items, input_bytes: loaded.input_bytes })
}

/// [`reorder_vertices`] taking the input: each item is renumbered in its place, so the
/// frames are not held twice through the encode (the CLI's path; `--reorder` held a second
/// copy of them, and made a third while renumbering).
pub fn into_coding_order(mut loaded: Loaded, file: &str) -> Result<Loaded, Error> {
    let orders = renumber(&mut loaded.doc, &loaded.items, file)?;
    for ((_, a), order) in loaded.items.iter_mut().zip(&orders) {
        *a = permute(a, order, file)?;
    }
    Ok(loaded)
}

/// Renumbers the vertices of every item's primitive in `doc` into the coding order of its
/// first clip; returns each item's order.
fn renumber(doc: &mut Document, items: &[(AnimationRef, Animation)], file: &str) -> Result<Vec<Vec<u32>>, Error> {
    let mut done: Vec<((usize, usize), Vec<u32>)> = Vec::new();
    let mut orders = Vec::with_capacity(items.len());
    for (r, a) in items {
        let key = (r.mesh, r.primitive);
        if r.layout == Layout::Flipbook {
            return Err(Error::Input(format!(
                "{file}: meshes[{}].primitives[{}]: cannot renumber the vertices of a flipbook (one mesh per frame); encode without reordering",
                r.mesh, r.primitive
            )));
        }
        let order = match done.iter().find(|d| d.0 == key) {
            Some(d) => d.1.clone(),
            None => {
                let order = codec::order::coding_order(a).map_err(|source| Error::Codec { file: file.to_string(), source })?;
                gltf::reorder::reorder_primitive(doc, r.mesh, r.primitive, &order)?;
                done.push((key, order.clone()));
                order
            }
        };
        orders.push(order);
    }
    Ok(orders)
}

fn permute(a: &Animation, order: &[u32], file: &str) -> Result<Animation, Error> {
    codec::order::permute(a, order).map_err(|source| Error::Codec { file: file.to_string(), source })
}

/// The streams of a compressed document, each with where it sits (`FILE: meshes[m].primitives[p]`,
/// for errors): what every decode starts from. A document without any is an error.
pub fn streams_to_decode(doc: &Document) -> Result<Vec<(String, extension::StreamRef)>, Error> {
    let streams = extension::streams(doc)?;
    if streams.is_empty() {
        return Err(Error::Input(format!("{}: no {} streams in this file", doc.name, extension::EXTENSION)));
    }
    Ok(streams.into_iter().map(|s| (format!("{}: meshes[{}].primitives[{}]", doc.name, s.slots.mesh, s.slots.primitive), s)).collect())
}

/// Decodes every stream of a compressed document into standard glTF.
pub fn decode(doc: &Document, mode: Option<DeblockMode>, params: &DeblockParams) -> Result<(Document, Vec<(extension::StreamRef, Animation)>), Error> {
    let streams = streams_to_decode(doc)?;
    let mut decoded = Vec::with_capacity(streams.len());
    for (at, s) in streams {
        let mut d = codec::decode(&s.bytes).map_err(|source| Error::Codec { file: at.clone(), source })?;
        deblock_decoded(&mut d, mode, params, &at)?;
        decoded.push((s, d.animation));
    }
    let mut out = doc.clone();
    extension::fill(&mut out, &decoded)?;
    Ok((out, decoded))
}

/// [`decode`] without the decoded animations: each stream's frames are made, deblocked and
/// written into the document's morph-target deltas a window of frames at a time, so they are
/// never all held beside the document (the same document as [`decode`]'s).
pub fn decode_document(doc: &Document, mode: Option<DeblockMode>, params: &DeblockParams) -> Result<(Document, Vec<DecodedStream>), Error> {
    let mut out = doc.clone();
    let (summary, _) = decode_into(&mut out, mode, params, None)?;
    Ok((out, summary))
}

/// `coddyac decode`: [`decode_document`] saved to `path` (`.glb` or `.gltf`), atomically,
/// without holding the frames' deltas in memory at all: each window's go to a file beside
/// `path` as they are made, which is then copied behind the JSON (GLB, by the kernel) or
/// base64-encoded into it (glTF). The same file as [`decode_document`]'s document saved.
/// Takes the document, which it fills in place: a copy would hold a `--fallback` file's
/// uncompressed frames twice until they are dropped.
pub fn decode_to_file(doc: Document, mode: Option<DeblockMode>, params: &DeblockParams, path: &Path) -> Result<Vec<DecodedStream>, Error> {
    doc.output_kind(path)?;
    let mut out = doc;
    save_made(path, |tail| decode_into(&mut out, mode, params, tail).map(|(summary, len)| (out, summary, len)))
}

/// Saves to `path`, atomically, the document that `make` makes, whose large views `make`
/// writes into the file it is given (beside `path`, removed afterwards) rather than into
/// memory; where the platform has no positional writes (`extension::write_at`), `make` is
/// given none and the document holds them. The same file either way.
fn save_made<T>(path: &Path, make: impl FnOnce(Option<&std::fs::File>) -> Result<(Document, T, u64), Error>) -> Result<T, Error> {
    if !cfg!(any(unix, windows)) {
        let (doc, made, _) = make(None)?;
        doc.save(path)?;
        return Ok(made);
    }
    let mut tail = ViewsFile::create(path)?;
    let (doc, made, len) = make(Some(&tail.file))?;
    doc.save_with_tail(path, &mut tail.file, len)?;
    Ok(made)
}

/// `coddyac decode`'s input: [`Document::load`] but for the data of the accessors that the
/// streams fill, which decoding replaces (a `--fallback` file's uncompressed frames, the size
/// of the frames): the GLB's binary chunk stays in the file while those accessors lose it
/// (`bufferView` set to `null` in its place, which decoding fills), and the rest is read in as
/// `compact` repacks it. Decoding the result ([`decode_to_file`]) gives the file that decoding
/// the loaded document gives; it is not meant to be saved as it is. Accessors that something
/// else uses too keep their data.
pub fn load_for_decoding(path: &Path) -> Result<Document, Error> {
    let mut doc = Document::load_deferred(path)?;
    // Streams or primitives that decoding refuses: read whole, so that it names what is wrong as it did.
    let Ok(filled) = extension::streams(&doc).and_then(|s| extension::filled_accessors(&doc, &s)) else {
        doc.read_deferred()?;
        return Ok(doc);
    };
    let mut dropped = false;
    // Only where nothing else (another primitive, a sampler…) uses the accessor.
    for i in referenced_only_by(&mut doc, filled) {
        if let Some(view) = doc.list_mut("accessors").get_mut(i).and_then(|a| a.get_mut("bufferView")) {
            // In place, where decoding puts the new one (the keys keep their order).
            dropped |= !view.is_null();
            *view = Value::Null;
        }
    }
    if dropped {
        doc.compact()?;
    } else {
        doc.read_deferred()?;
    }
    Ok(doc)
}

/// The file beside an output being written that holds its large views until they are copied
/// (or base64-encoded) into it; removed when dropped, whatever happened.
struct ViewsFile {
    file: std::fs::File,
    path: std::path::PathBuf,
}

impl ViewsFile {
    fn create(output: &Path) -> Result<ViewsFile, Error> {
        let path = gltf::temporary_beside(output, "views.tmp");
        let file = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .create_new(true)
            .open(&path)
            .map_err(|e| Error::Input(format!("{}: cannot write: {e}", path.display())))?;
        Ok(ViewsFile { file, path })
    }
}

impl Drop for ViewsFile {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.path);
    }
}

/// Decodes the streams of `out` (a copy of the compressed document) into it, with the new
/// views past buffer 0's bytes in `tail` if given (see [`extension::fill_windows_to`]);
/// returns what was decoded and how many bytes went to `tail`.
fn decode_into(out: &mut Document, mode: Option<DeblockMode>, params: &DeblockParams, tail: Option<&std::fs::File>) -> Result<(Vec<DecodedStream>, u64), Error> {
    let streams = streams_to_decode(out)?;
    let mut windowed = Vec::with_capacity(streams.len());
    let mut summary = Vec::with_capacity(streams.len());
    for (at, s) in &streams {
        let parts = codec::decode_parts(&s.bytes).map_err(|source| Error::Codec { file: at.clone(), source })?;
        let d = &parts.decoded;
        let mode = mode.unwrap_or_else(|| codec::signal::default_mode(d));
        let deblocker = codec::signal::FrameDeblocker::new(d, &parts, mode, params).map_err(|source| Error::Deblock { file: at.clone(), source })?;
        let a = &d.animation;
        summary.push(DecodedStream { mesh: s.slots.mesh, primitive: s.slots.primitive, vertices: a.vertex_count, frames: a.frame_count, stream_bytes: s.bytes.len(), deblock: mode });
        windowed.push(Windowed { parts, deblocker });
    }
    let sources: Vec<(&extension::StreamRef, &dyn extension::FrameWindows)> =
        streams.iter().zip(&windowed).map(|((_, s), w)| (s, w as &dyn extension::FrameWindows)).collect();
    let len = extension::fill_windows_to(out, &sources, tail)?;
    Ok((summary, len))
}

/// One stream [`decode_document`] decoded: where it was, its size, and the deblocking applied.
#[derive(Clone, Debug, Serialize)]
pub struct DecodedStream {
    pub mesh: usize,
    pub primitive: usize,
    pub vertices: usize,
    pub frames: usize,
    pub stream_bytes: usize,
    pub deblock: DeblockMode,
}

/// A stream decoded but for its frames, which are made and deblocked a window at a time as
/// [`extension::fill_windows`] asks for them.
struct Windowed {
    parts: codec::Parts,
    deblocker: codec::signal::FrameDeblocker,
}

impl extension::FrameWindows for Windowed {
    fn vertex_count(&self) -> usize {
        self.parts.decoded.animation.vertex_count
    }
    fn frame_count(&self) -> usize {
        self.parts.decoded.animation.frame_count
    }
    fn triangles(&self) -> &[[u32; 3]] {
        &self.parts.decoded.animation.triangles
    }
    fn first_frame(&self) -> Result<Vec<f32>, String> {
        let mut first = Vec::new();
        // Frame 0 alone, a window of one (the same bits whatever the window), and `Err(None)`
        // stops after it: the windows that follow make it again with the rest.
        let stopped = self.parts.for_each_window(1, |range, frame| {
            self.deblocker.apply_window(range.start, frame).map_err(|e| Some(format!("deblocking: {e}")))?;
            first = frame.to_vec();
            Err::<(), Option<String>>(None)
        });
        match stopped {
            Err(Some(e)) => Err(e),
            _ => Ok(first),
        }
    }
    fn for_each_window(&self, visit: &mut dyn FnMut(std::ops::Range<usize>, &[f32])) -> Result<(), String> {
        use codec::signal::DecodedFrames;
        DecodedFrames::for_each_window(&self.parts, |range, window| {
            self.deblocker.apply_window(range.start, window).map_err(|e| format!("deblocking: {e}"))?;
            visit(range, window);
            Ok(())
        })
    }
}

/// Encoder settings from JSON text: either a [`Params`] object, or a report of `encode --json`
/// or `--report` whose items all have the same `params` (e.g. the settings rate control chose,
/// to encode other files with them without a search). `file` names the text in errors.
pub fn params_from_json(text: &str, file: &str) -> Result<Params, Error> {
    let bad = |msg: String| Error::Input(format!("{file}: {msg}"));
    let value: serde_json::Value = serde_json::from_str(text).map_err(|e| bad(format!("not JSON: {e}")))?;
    let parse = |v: &serde_json::Value, at: &str| {
        Params::deserialize(v).map_err(|e| bad(format!("{at}: not encoder settings: {e}")))
    };
    let Some(files) = value.get("files") else { return parse(&value, "$") };
    let mut found: Option<(String, Params)> = None;
    for (i, f) in files.as_array().map(Vec::as_slice).unwrap_or_default().iter().enumerate() {
        for (j, item) in f.get("items").and_then(|x| x.as_array()).map(Vec::as_slice).unwrap_or_default().iter().enumerate() {
            let at = format!("$.files[{i}].items[{j}].params");
            let Some(p) = item.get("params") else { return Err(bad(format!("{at}: missing"))) };
            let p = parse(p, &at)?;
            match &found {
                None => found = Some((at, p)),
                Some((first, q)) if *q != p => return Err(bad(format!("{at} differs from {first}: one setting per run"))),
                Some(_) => {}
            }
        }
    }
    found.map(|(_, p)| p).ok_or_else(|| bad("$.files: a report without items".to_string()))
}
