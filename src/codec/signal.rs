//! Deblocking of decoded frames and the encoder's signalling of where it helps.
//!
//! Deblocking runs on the welded mesh (seams and triangle soups share positions there,
//! so clusters meet across them). The encoder has the original: it deblocks every frame
//! of its own decoded stream and flags the frames whose spatial STED falls; the DBLK
//! section carries the flags and the deblocking parameters, and the decoder deblocks
//! only the flagged frames, so that no frame gets worse.

use super::entropy::{BitModel, RangeDecoder, RangeEncoder};
use super::error::CodecError;
use super::stream::{put_f32, ByteReader};
use super::Decoded;
use crate::animation::Animation;
use crate::deblock::{self, DeblockError, DeblockParams, DeblockTopology, StopRule};
use crate::metrics::StedContext;

/// How the decoder post-processes cluster borders.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum DeblockMode {
    /// Frames as decoded.
    Off,
    /// The paper's deblocking on every frame.
    Paper,
    /// Only the frames the encoder flagged (the paper's deblocking with the stream's parameters).
    Signalled,
    /// The paper's deblocking with each cluster's rigid transforms averaged over ±2 frames
    /// (on the flagged frames when the stream has flags, else on all).
    Smoothed,
}

/// Window (frames each side) of the temporal smoothing of cluster transforms.
pub const SMOOTHING_WINDOW: usize = 2;

/// The deblocking signalled in a stream: the parameters the encoder scored with, and one flag per frame.
#[derive(Clone, Debug, PartialEq)]
pub struct Signalling {
    pub params: DeblockParams,
    pub flags: Vec<bool>,
}

/// Welded view of decoded frames: the representative input vertex of each welded vertex.
struct Welded {
    representative: Vec<usize>,
    labels: Vec<u32>,
}

fn welded(d: &Decoded) -> Welded {
    let count = d.welded_of.iter().map(|&w| w as usize + 1).max().unwrap_or(0);
    let mut representative = vec![usize::MAX; count];
    for (i, &w) in d.welded_of.iter().enumerate() {
        if representative[w as usize] == usize::MAX {
            representative[w as usize] = i;
        }
    }
    let labels = representative.iter().map(|&i| d.labels[i]).collect();
    Welded { representative, labels }
}

/// One frame (input layout) on the welded mesh: the position of each welded vertex's representative.
fn weld_frame(frame: &[f32], representative: &[usize]) -> Vec<f32> {
    let mut welded = Vec::with_capacity(3 * representative.len());
    for &i in representative {
        welded.extend_from_slice(&frame[3 * i..3 * i + 3]);
    }
    welded
}

fn unweld_frame(welded_frame: &[f32], welded_of: &[u32], out: &mut [f32]) {
    for (i, &w) in welded_of.iter().enumerate() {
        out[3 * i..3 * i + 3].copy_from_slice(&welded_frame[3 * w as usize..3 * w as usize + 3]);
    }
}

/// What a decoder does by default: the signalled deblocking where the stream has flags,
/// the paper's on every frame otherwise.
pub fn default_mode(d: &Decoded) -> DeblockMode {
    if d.signalling.is_some() { DeblockMode::Signalled } else { DeblockMode::Paper }
}

/// Whether deblocking `d` in `mode` leaves every frame as decoded: `Off`, and `Signalled` or
/// `Smoothed` (which smooths the flagged frames' corrections only) where the stream flags no
/// frame, or has no flags for `Signalled`. A mode that changes no frame gives the plain frames.
pub fn changes_no_frame(d: &Decoded, mode: DeblockMode) -> bool {
    match (mode, &d.signalling) {
        (DeblockMode::Off, _) | (DeblockMode::Signalled, None) => true,
        (DeblockMode::Paper, _) | (DeblockMode::Smoothed, None) => false,
        // A wrong flag count is left to the deblocker, which refuses it.
        (DeblockMode::Signalled | DeblockMode::Smoothed, Some(s)) => s.flags.len() == d.animation.frame_count && !s.flags.contains(&true),
    }
}

/// Deblocks decoded frames in place as `mode` says. `Signalled` without flags in the
/// stream leaves the frames as they are.
pub fn deblock_decoded(d: &mut Decoded, mode: DeblockMode, paper: &DeblockParams) -> Result<(), DeblockError> {
    let deblocker = FrameDeblocker::new(d, &d.animation, mode, paper)?;
    deblocker.apply_window(0, &mut d.animation.positions)
}

/// Frames that come a window at a time, in order: the decoded frames of a stream, whole
/// ([`Animation`]) or made as they are asked for (the crate's `codec::Parts`).
pub trait DecodedFrames {
    /// Hands `visit` each window of frames (`range`, V × 3 floats per frame) in order; what
    /// `visit` changes in them is not kept.
    fn for_each_window<E>(&self, visit: impl FnMut(std::ops::Range<usize>, &mut [f32]) -> Result<(), E>) -> Result<(), E>;
}

/// Frames per window when decoded frames are made or copied a window at a time: enough for
/// both cores, few enough that a window is a small part of any clip's frames.
pub const WINDOW_FRAMES: usize = 8;

impl DecodedFrames for Animation {
    fn for_each_window<E>(&self, mut visit: impl FnMut(std::ops::Range<usize>, &mut [f32]) -> Result<(), E>) -> Result<(), E> {
        let n = 3 * self.vertex_count;
        let mut buffer = Vec::new();
        for range in super::windows(0..self.frame_count, WINDOW_FRAMES) {
            buffer.clear();
            buffer.extend_from_slice(&self.positions[range.start * n..range.end * n]);
            visit(range, &mut buffer)?;
        }
        Ok(())
    }
}

impl DecodedFrames for super::Parts {
    fn for_each_window<E>(&self, visit: impl FnMut(std::ops::Range<usize>, &mut [f32]) -> Result<(), E>) -> Result<(), E> {
        super::Parts::for_each_window(self, WINDOW_FRAMES, visit)
    }
}

/// The deblocking of one decoded stream in one mode, one frame at a time: what
/// [`deblock_decoded`] does to all frames, for callers that make one deblocked frame at a
/// time from the decoded ones (the encoder's report, which would otherwise hold a deblocked
/// copy of every frame beside the decoded ones).
pub struct FrameDeblocker {
    kind: DeblockerKind,
    /// Floats per frame (3 V of the input layout).
    frame_len: usize,
    representative: Vec<usize>,
    welded_of: Vec<u32>,
    /// Whether every vertex is its own welded vertex (frames need no welding).
    unwelded: bool,
}

enum DeblockerKind {
    Identity,
    /// The paper's deblocking of each frame whose flag is on (all without flags).
    PerFrame { topo: DeblockTopology, params: DeblockParams, flags: Option<Vec<bool>> },
    /// The smoothed cluster transforms of every frame, computed in one pass over all decoded frames.
    Smoothed { topo: DeblockTopology, nets: Vec<Vec<Option<deblock::RigidTransform>>> },
}

impl FrameDeblocker {
    /// Prepares the deblocking of `d` (whose frames `frames` gives; `d`'s own positions are
    /// not read) in `mode`; reads the frames for `Smoothed` only.
    pub fn new(d: &Decoded, frames: &impl DecodedFrames, mode: DeblockMode, paper: &DeblockParams) -> Result<FrameDeblocker, DeblockError> {
        let frame_len = 3 * d.animation.vertex_count;
        let identity = FrameDeblocker { kind: DeblockerKind::Identity, frame_len, representative: Vec::new(), welded_of: Vec::new(), unwelded: true };
        // Nothing flagged (the usual case at higher rates): nothing to do, not even the topology.
        if changes_no_frame(d, mode) {
            return Ok(identity);
        }
        let (params, flags) = match (mode, &d.signalling) {
            (DeblockMode::Off, _) | (DeblockMode::Signalled, None) => return Ok(identity),
            (DeblockMode::Paper, _) | (DeblockMode::Smoothed, None) => (*paper, None),
            (DeblockMode::Signalled | DeblockMode::Smoothed, Some(s)) => (s.params, Some(s.flags.clone())),
        };
        let fc = d.animation.frame_count;
        if let Some(f) = &flags {
            if f.len() != fc {
                return Err(DeblockError::FlagCount { found: f.len(), expected: fc });
            }
        }
        let w = welded(d);
        let vw = w.representative.len();
        let topo = DeblockTopology::new(vw, &d.welded_triangles, &w.labels)?;
        let unwelded = vw == d.animation.vertex_count && w.representative.iter().enumerate().all(|(i, &r)| r == i);
        let representative = w.representative;
        let kind = if mode != DeblockMode::Smoothed {
            DeblockerKind::PerFrame { topo, params, flags }
        } else {
            // The smoothing averages cluster transforms across frames: they are computed from
            // all frames first (each welded as it is read), then applied frame by frame.
            use rayon::prelude::*;
            let on = |f: usize| flags.as_ref().map_or(true, |e| e[f]);
            let mut per_frame = Vec::with_capacity(fc);
            frames.for_each_window(|range, window| {
                let c: Vec<deblock::FrameCorrections> = range
                    .into_par_iter()
                    .zip(window.par_chunks(frame_len.max(1)))
                    .map(|(f, frame): (usize, &[f32])| {
                        let welded = if unwelded { std::borrow::Cow::Borrowed(frame) } else { std::borrow::Cow::Owned(weld_frame(frame, &representative)) };
                        deblock::frame_corrections(&topo, &welded, &params, on(f))
                    })
                    .collect::<Result<_, _>>()?;
                per_frame.extend(c);
                Ok::<(), DeblockError>(())
            })?;
            if per_frame.len() != fc {
                return Err(DeblockError::FlagCount { found: per_frame.len(), expected: fc });
            }
            let nets = deblock::smooth_corrections(&per_frame, SMOOTHING_WINDOW, flags.as_deref());
            DeblockerKind::Smoothed { topo, nets }
        };
        Ok(FrameDeblocker { kind, frame_len, representative, welded_of: d.welded_of.clone(), unwelded })
    }

    /// Whether no frame changes.
    pub fn is_identity(&self) -> bool {
        matches!(self.kind, DeblockerKind::Identity)
    }

    /// Runs `op` on frame `frame` as the welded mesh sees it, and writes the result back.
    fn on_welded(&self, frame: &mut [f32], op: impl FnOnce(&mut [f32]) -> Result<(), DeblockError>) -> Result<(), DeblockError> {
        if self.unwelded {
            return op(frame);
        }
        let mut welded = weld_frame(frame, &self.representative);
        op(&mut welded)?;
        unweld_frame(&welded, &self.welded_of, frame);
        Ok(())
    }

    /// Deblocks frame `f`, which `frame` holds as decoded, in place. A frame left as it is
    /// is not welded and back: the decoder gives a welded vertex's copies the same position,
    /// so that would change nothing.
    pub fn apply(&self, f: usize, frame: &mut [f32]) -> Result<(), DeblockError> {
        match &self.kind {
            DeblockerKind::Identity => Ok(()),
            DeblockerKind::PerFrame { topo, params, flags } => {
                if flags.as_ref().is_some_and(|e| !e[f]) {
                    return Ok(());
                }
                self.on_welded(frame, |x| deblock::deblock_frame(topo, x, params).map(|_| ()))
            }
            DeblockerKind::Smoothed { topo, nets } => {
                let nets = nets.get(f).ok_or(DeblockError::FlagCount { found: nets.len(), expected: f + 1 })?;
                if nets.iter().all(Option::is_none) {
                    return Ok(());
                }
                self.on_welded(frame, |x| {
                    deblock::apply_smoothed(topo, x, nets);
                    Ok(())
                })
            }
        }
    }

    /// [`FrameDeblocker::apply`] to consecutive frames `first, first + 1, …` held in `frames`, in parallel.
    pub fn apply_window(&self, first: usize, frames: &mut [f32]) -> Result<(), DeblockError> {
        use rayon::prelude::*;
        if self.is_identity() {
            return Ok(());
        }
        frames.par_chunks_mut(self.frame_len.max(1)).enumerate().try_for_each(|(j, frame)| self.apply(first + j, frame))
    }
}

/// How much a deblocked frame's squared error against the original may grow and still be
/// flagged. STED barely sees a rigid drift of a whole cluster (`docs/metrics.md` of the
/// project brief), so a move that narrows a crack but shifts a cluster far would pass a
/// STED-only test; this guard keeps KG from growing with the flags.
pub const MAX_ERROR_GROWTH: f64 = 0.10;

fn squared_error(original: &[f32], frame: &[f32]) -> f64 {
    original.iter().zip(frame).map(|(&o, &x)| (o as f64 - x as f64).powi(2)).sum()
}

/// Encoder side: flags the frames of its own decoded stream (`parts`, made a window at a time)
/// whose spatial STED against `original` falls when deblocked, while their squared error grows
/// by at most [`MAX_ERROR_GROWTH`].
pub(crate) fn choose_flags(original: &Animation, parts: &super::decoder::Parts, params: &DeblockParams, ctx: &StedContext) -> Result<Vec<bool>, DeblockError> {
    use rayon::prelude::*;
    let d = &parts.decoded;
    let w = welded(d);
    let vw = w.representative.len();
    let topo = DeblockTopology::new(vw, &d.welded_triangles, &w.labels)?;
    let v = original.vertex_count;
    let mut flags = Vec::with_capacity(d.animation.frame_count);
    // A window of decoded frames at a time (not all frames beside the original: that was
    // their size again at the encoder's peak), each frame welded as it is scored.
    DecodedFrames::for_each_window(parts, |range, frames| {
        let window: Vec<bool> = range
            .into_par_iter()
            .zip(frames.par_chunks(3 * v.max(1)))
            .map(|(f, decoded): (usize, &[f32])| {
                let welded = weld_frame(decoded, &w.representative);
                let mut candidate = welded.clone();
                let report = deblock::deblock_frame(&topo, &mut candidate, params)?;
                if report.moves.is_empty() {
                    return Ok(false);
                }
                let (mut before, mut after) = (vec![0f32; v * 3], vec![0f32; v * 3]);
                unweld_frame(&welded, &d.welded_of, &mut before);
                unweld_frame(&candidate, &d.welded_of, &mut after);
                let o = original.frame(f);
                let kept = squared_error(o, &after) <= (1.0 + MAX_ERROR_GROWTH) * squared_error(o, &before);
                Ok(kept && ctx.spatial_frame_sum(f, &after) < ctx.spatial_frame_sum(f, &before))
            })
            .collect::<Result<_, DeblockError>>()?;
        flags.extend(window);
        Ok(())
    })?;
    Ok(flags)
}

const RULE_PROSE: u8 = 0;
const RULE_PSEUDOCODE: u8 = 1;

/// The DBLK section: stop rule u8, threshold f32, frame count u32, then the flags range-coded.
pub fn write_section(s: &Signalling) -> Vec<u8> {
    let mut out = vec![match s.params.stop_rule {
        StopRule::Prose => RULE_PROSE,
        StopRule::Pseudocode => RULE_PSEUDOCODE,
    }];
    put_f32(&mut out, s.params.threshold as f32);
    out.extend_from_slice(&(s.flags.len() as u32).to_le_bytes());
    let mut enc = RangeEncoder::new();
    let mut m = [BitModel::default(); 2];
    let mut previous = false;
    for &f in &s.flags {
        enc.encode_bit(&mut m[previous as usize], f);
        previous = f;
    }
    out.extend_from_slice(&enc.finish());
    out
}

pub fn read_section(r: &mut ByteReader, frames: usize) -> Result<Signalling, CodecError> {
    let stop_rule = match r.u8()? {
        RULE_PROSE => StopRule::Prose,
        RULE_PSEUDOCODE => StopRule::Pseudocode,
        other => return Err(r.error(super::ErrorKind::Corrupt(format!("unknown deblocking stop rule {other}")))),
    };
    let threshold = r.f32()?;
    if !(threshold.is_finite() && (0.0..1.0).contains(&threshold)) {
        return Err(r.error(super::ErrorKind::Corrupt(format!("deblocking threshold {threshold} out of range"))));
    }
    let count = r.u32()? as usize;
    if count != frames {
        return Err(r.error(super::ErrorKind::Corrupt(format!("{count} deblocking flags for {frames} frames"))));
    }
    let at = r.offset();
    let mut dec = RangeDecoder::new(r.rest());
    let mut m = [BitModel::default(); 2];
    let mut previous = false;
    let flags: Vec<bool> = (0..frames)
        .map(|_| {
            previous = dec.decode_bit(&mut m[previous as usize]);
            previous
        })
        .collect();
    if dec.overrun() {
        return Err(CodecError::corrupt("DBLK", at, "deblocking flags end early"));
    }
    Ok(Signalling { params: DeblockParams { threshold: threshold as f64, stop_rule, max_iterations: None }, flags })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A decoded stream of the cloth sample, coarse enough that its clusters leave cracks.
    fn cloth_stream() -> Vec<u8> {
        let anim = crate::samples::generate("waving_cloth").unwrap();
        let params = crate::codec::Params { clusters: 6, feature_bits: 7, basis_bits: 7, pca_error: 0.05, ..Default::default() };
        crate::codec::encode(&anim, &params).unwrap()
    }

    fn decoded_cloth() -> Decoded {
        crate::codec::decode(&cloth_stream()).unwrap()
    }

    #[test]
    fn frame_deblocker_makes_what_the_whole_smoothing_makes() {
        let d = decoded_cloth();
        let w = welded(&d);
        assert!(w.representative.iter().enumerate().all(|(i, &r)| r == i), "the cloth is not welded: frames are their own welded copy");
        let topo = DeblockTopology::new(w.representative.len(), &d.welded_triangles, &w.labels).unwrap();
        // With flags in the stream, the smoothing uses them and the stream's parameters.
        let (params, flags) = match &d.signalling {
            Some(s) => (s.params, Some(s.flags.as_slice())),
            None => (DeblockParams::default(), None),
        };
        let mut whole = d.animation.positions.clone();
        deblock::deblock_frames_smoothed(&topo, &mut whole, d.animation.vertex_count, &params, SMOOTHING_WINDOW, flags).unwrap();
        let deblocker = FrameDeblocker::new(&d, &d.animation, DeblockMode::Smoothed, &DeblockParams::default()).unwrap();
        // The same from frames made a window at a time.
        let parts = crate::codec::decode_parts(&cloth_stream()).unwrap();
        let from_parts = FrameDeblocker::new(&parts.decoded, &parts, DeblockMode::Smoothed, &DeblockParams::default()).unwrap();
        let mut moved = 0;
        for f in 0..d.animation.frame_count {
            let mut frame = d.animation.frame(f).to_vec();
            let mut again = frame.clone();
            deblocker.apply(f, &mut frame).unwrap();
            from_parts.apply(f, &mut again).unwrap();
            let n = frame.len();
            assert!(frame == whole[f * n..(f + 1) * n], "frame {f} differs");
            assert!(frame == again, "frame {f} differs when the frames come a window at a time");
            moved += (frame != d.animation.frame(f)) as usize;
        }
        assert!(moved > 0, "the smoothing moved nothing: the test shows nothing");
    }

    #[test]
    fn with_no_frame_flagged_the_signalled_and_smoothed_modes_change_nothing() {
        let mut d = decoded_cloth();
        let fc = d.animation.frame_count;
        let params = d.signalling.as_ref().map_or(DeblockParams::default(), |s| s.params);
        d.signalling = Some(Signalling { params, flags: vec![false; fc] });
        for mode in [DeblockMode::Off, DeblockMode::Signalled, DeblockMode::Smoothed] {
            assert!(changes_no_frame(&d, mode), "{mode:?}");
            assert!(FrameDeblocker::new(&d, &d.animation, mode, &params).unwrap().is_identity(), "{mode:?}");
        }
        assert!(!changes_no_frame(&d, DeblockMode::Paper));
        // What the whole smoothing makes without a flag: the decoded frames, unchanged.
        let w = welded(&d);
        let topo = DeblockTopology::new(w.representative.len(), &d.welded_triangles, &w.labels).unwrap();
        let mut whole = d.animation.positions.clone();
        deblock::deblock_frames_smoothed(&topo, &mut whole, d.animation.vertex_count, &params, SMOOTHING_WINDOW, Some(&vec![false; fc])).unwrap();
        assert!(whole == d.animation.positions);
        // One flag, or a wrong count (which the deblocker refuses), and they may change frames.
        let mut flags = vec![false; fc];
        flags[fc / 2] = true;
        d.signalling = Some(Signalling { params, flags });
        assert!(!changes_no_frame(&d, DeblockMode::Signalled) && !changes_no_frame(&d, DeblockMode::Smoothed));
        d.signalling = Some(Signalling { params, flags: vec![false; fc + 1] });
        assert!(!changes_no_frame(&d, DeblockMode::Smoothed));
        assert!(FrameDeblocker::new(&d, &d.animation, DeblockMode::Smoothed, &params).is_err());
    }

    #[test]
    fn frame_deblocker_per_frame_modes_match_deblock_frame() {
        let d = decoded_cloth();
        let params = DeblockParams::default();
        let w = welded(&d);
        let topo = DeblockTopology::new(w.representative.len(), &d.welded_triangles, &w.labels).unwrap();
        let paper = FrameDeblocker::new(&d, &d.animation, DeblockMode::Paper, &params).unwrap();
        let off = FrameDeblocker::new(&d, &d.animation, DeblockMode::Off, &params).unwrap();
        assert!(off.is_identity() && !paper.is_identity());
        for f in 0..d.animation.frame_count {
            let mut expected = d.animation.frame(f).to_vec();
            deblock::deblock_frame(&topo, &mut expected, &params).unwrap();
            let mut frame = d.animation.frame(f).to_vec();
            paper.apply(f, &mut frame).unwrap();
            assert!(frame == expected, "frame {f} differs");
        }
    }
}
