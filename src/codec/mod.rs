//! The clustered Coddyac codec (section 2 of the paper). Works on
//! [`crate::animation::Animation`] and on bytes; knows nothing of glTF or files.
//!
//! Stages, each with its mirrored decoder: [`layout`] (welding and corner map),
//! [`connectivity`] (Edgebreaker), [`cluster`] (L1 k-means of trajectories, labels),
//! [`pca`] (per-cluster basis, N by equation 3), [`basis`] (COBRA-style basis coding),
//! [`features`] (parallelogram-predicted feature vectors), [`entropy`] (adaptive range
//! coding), inside the container of [`stream`].

pub mod basis;
pub mod cluster;
pub mod connectivity;
mod decoder;
mod eigen;
mod encoder;
pub mod entropy;
mod error;
pub mod features;
pub mod fit;
pub mod layout;
pub mod order;
pub mod params;
pub mod pca;
pub mod rate;
pub mod signal;
pub mod stream;

pub use encoder::{encode_recorded, prepare, Analysis, EncodeReport, Encoded, Prepared, SectionRecordings};
pub use error::{CodecError, ErrorKind};
pub use params::{BasisSize, Params, Quality, DEFAULT_EDGE_FIT, DEFAULT_EDGE_METRIC, MAX_EDGE_FIT, MAX_EDGE_METRIC};
pub use signal::{DeblockMode, Signalling};

use crate::animation::Animation;
use basis::ClusterBasis;
use serde::Serialize;
use std::ops::Range;
use stream::ByteReader;

/// Hard limits of the format (a stream above them is refused).
pub const MAX_VERTICES: u32 = 1 << 24;
pub const MAX_FRAMES: u32 = 1 << 20;
pub const MAX_CLUSTERS: u32 = 1024;
pub const MAX_SEGMENT_FRAMES: u32 = 4096;
pub const MAX_BASIS: usize = 3 * MAX_SEGMENT_FRAMES as usize;

/// Limits a decoder applies to what a stream may ask for.
#[derive(Clone, Debug)]
pub struct Limits {
    pub max_vertices: u32,
    pub max_triangles: u32,
    pub max_frames: u32,
    /// Bounds the decoded output: vertices × frames.
    pub max_vertex_frames: u64,
    /// Bounds vertices × frames by the stream's size: a few bytes cannot ask for gigabytes.
    /// 1024 vertex-frames per byte is 0.008 bits per vertex and frame, far below what any
    /// real stream reaches (connectivity alone costs more).
    pub max_vertex_frames_per_byte: u64,
}

impl Default for Limits {
    fn default() -> Self {
        Limits { max_vertices: MAX_VERTICES, max_triangles: 1 << 26, max_frames: MAX_FRAMES, max_vertex_frames: 1 << 28, max_vertex_frames_per_byte: 1024 }
    }
}

/// A decoded stream.
#[derive(Clone, Debug)]
pub struct Decoded {
    /// Frames and triangles in the input's vertex layout.
    pub animation: Animation,
    /// Cluster of each vertex (input layout).
    pub labels: Vec<u32>,
    /// Input vertex → welded vertex (vertices with identical trajectories share one).
    pub welded_of: Vec<u32>,
    /// The triangles over welded vertices: the mesh that geometry work (deblocking) uses.
    pub welded_triangles: Vec<[u32; 3]>,
    /// The deblocking the encoder signalled (parameters and one flag per frame), if any.
    pub signalling: Option<Signalling>,
}

impl Decoded {
    /// Deblocks the frames in place (see [`DeblockMode`]).
    pub fn deblock(&mut self, mode: DeblockMode, paper: &crate::deblock::DeblockParams) -> Result<(), crate::deblock::DeblockError> {
        signal::deblock_decoded(self, mode, paper)
    }
}

/// Wall-clock seconds of each decoding stage (see [`decode_timed`]).
#[derive(Clone, Debug, Default, Serialize, PartialEq)]
pub struct DecodeTimes {
    /// Container, header, times, welding map, Edgebreaker connectivity and corners.
    pub connectivity: f64,
    /// Cluster labels, step exponents, members and the parallelogram lists.
    pub labels: f64,
    /// Range decoding of the bases and feature vectors (with their prediction).
    pub entropy: f64,
    /// Feature vectors × basis, per cluster and segment.
    pub reconstruction: f64,
    /// DBLK section and the copy back to the input's vertex layout.
    pub layout: f64,
}

impl DecodeTimes {
    pub fn total(&self) -> f64 {
        self.connectivity + self.labels + self.entropy + self.reconstruction + self.layout
    }
}

/// Bytes of each section of a stream.
#[derive(Clone, Debug, Default, Serialize, PartialEq)]
pub struct SectionSizes {
    pub header: usize,
    pub times: usize,
    pub connectivity: usize,
    pub labels: usize,
    pub basis: usize,
    pub features: usize,
    pub deblock: usize,
}

/// Encodes an animation into a stream.
pub fn encode(anim: &Animation, params: &Params) -> Result<Vec<u8>, CodecError> {
    encoder::encode(anim, params).map(|e| e.bytes)
}

/// Encodes an animation and reports what went where.
pub fn encode_with_report(anim: &Animation, params: &Params) -> Result<Encoded, CodecError> {
    encoder::encode(anim, params)
}

/// Decodes a stream with the default limits.
pub fn decode(bytes: &[u8]) -> Result<Decoded, CodecError> {
    decoder::decode(bytes, &Limits::default())
}

/// Decodes everything of a stream but its frames, which [`Parts::for_each_window`] then makes
/// a window at a time (default limits): for callers that need not hold all decoded frames.
pub(crate) fn decode_parts(bytes: &[u8]) -> Result<Parts, CodecError> {
    decoder::decode_parts(bytes, &Limits::default()).map(|(p, _)| p)
}

pub(crate) use decoder::Parts;

/// Decodes a stream with the default limits and reports the time of each stage.
pub fn decode_timed(bytes: &[u8]) -> Result<(Decoded, DecodeTimes), CodecError> {
    decoder::decode_timed(bytes, &Limits::default())
}

/// Decodes a stream with explicit limits.
pub fn decode_with_limits(bytes: &[u8], limits: &Limits) -> Result<Decoded, CodecError> {
    decoder::decode(bytes, limits)
}

/// The fixed fields of the HEAD section.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct Header {
    pub vertices: u32,
    pub frames: u32,
    pub clusters: u32,
    pub segment_frames: u32,
    pub feature_step: f32,
}

impl Header {
    fn write(&self, out: &mut Vec<u8>) {
        for v in [self.vertices, self.frames, self.clusters, self.segment_frames] {
            stream::put_u32(out, v);
        }
        stream::put_f32(out, self.feature_step);
    }

    fn read(r: &mut ByteReader) -> Result<Header, CodecError> {
        Ok(Header { vertices: r.u32()?, frames: r.u32()?, clusters: r.u32()?, segment_frames: r.u32()?, feature_step: r.f32()? })
    }
}

/// δ_c = δ · 2^(e_c / 4).
pub(crate) fn cluster_steps(step: f64, exponents: &[i32]) -> Vec<f64> {
    exponents.iter().map(|&e| step * (e as f64 / 4.0).exp2()).collect()
}

/// The frame ranges of the segments.
pub(crate) fn segments(frames: usize, segment_frames: usize) -> impl Iterator<Item = Range<usize>> {
    let s = segment_frames.max(1);
    (0..frames.div_ceil(s)).map(move |i| i * s..((i + 1) * s).min(frames))
}

/// Where each coded vertex's trajectory goes in the input layout: input vertices `list[offsets[k]..offsets[k + 1]]`.
pub(crate) struct Targets {
    pub offsets: Vec<u32>,
    pub list: Vec<u32>,
}

/// Vertices of one cluster handled together by the kernel: each basis column is loaded once
/// for all of them (4 × 3F f64 outputs stay in L1 for segments up to a few hundred frames).
const VERTEX_BLOCK: usize = 4;
/// Frames scattered per parallel task into the input layout.
const FRAME_TILE: usize = 8;
/// Frames reconstructed at a time (a multiple of [`FRAME_TILE`]).
const RECONSTRUCT_WINDOW: usize = 32;

/// Writes the decoded trajectories of one segment into `out`, the frames in the input's
/// vertex layout (`v` vertices per frame): per cluster one matrix product, basis (D × N) times
/// feature vectors (N × n), then a scatter of each trajectory to its input vertices.
///
/// Bit-identical to the plain loop `x = mean; for j in 0..N { x += (q_j·δ)·E_j }` of the first
/// release (kept as `reconstruct_reference` in the tests): every output element is summed in
/// the same order with the same operations (no fused multiply-add, which Rust never makes on
/// its own), so every machine decodes the same bits. The speed comes from the loop nest:
/// blocks of vertices share each column load, the inner loop over the column is contiguous and
/// vectorises, and results go straight to the output as f32 (no f64 copy of the segment).
/// (The segment's parts come apart, as [`reconstruct_window`] takes them: the decoder's
/// segments and the tests' hold them in different structures.)
#[allow(clippy::too_many_arguments)]
pub(crate) fn reconstruct(
    bases: &[ClusterBasis],
    members: &[Vec<usize>],
    features: &[Vec<i32>],
    steps: &[f64],
    range: Range<usize>,
    v: usize,
    targets: &Targets,
    out: &mut [f32],
    scratch: &mut Vec<Vec<f32>>,
) {
    let frame_len = 3 * v;
    // A window of frames at a time, so that the per-cluster blocks hold a window of every
    // trajectory rather than all of it (memory: the output plus a window). Each output
    // value is still mean + Σ_j c_j e_j summed over j in order: the same bits.
    for window in windows(range.clone(), RECONSTRUCT_WINDOW) {
        let dst = &mut out[window.start * frame_len..window.end * frame_len];
        reconstruct_window(bases, members, features, steps, range.clone(), window, v, targets, dst, scratch);
    }
}

/// `range` cut into consecutive windows of `frames` (at least 1), the last one shorter.
pub(crate) fn windows(range: Range<usize>, frames: usize) -> impl Iterator<Item = Range<usize>> {
    let (end, frames) = (range.end, frames.max(1));
    range.step_by(frames).map(move |w| w..(w + frames).min(end))
}

/// [`reconstruct`] of the frames `window` (within the segment's `range`) into `out`, which
/// holds just those frames.
#[allow(clippy::too_many_arguments)]
pub(crate) fn reconstruct_window(
    bases: &[ClusterBasis],
    members: &[Vec<usize>],
    features: &[Vec<i32>],
    steps: &[f64],
    range: Range<usize>,
    window: Range<usize>,
    v: usize,
    targets: &Targets,
    out: &mut [f32],
    scratch: &mut Vec<Vec<f32>>,
) {
    use rayon::prelude::*;
    // The per-cluster blocks are kept from window to window and segment to segment (the
    // caller's `scratch`): freed and allocated anew, each block was mapped and page-faulted
    // again every window (as much fresh memory in all as the output).
    scratch.resize_with(bases.len(), Vec::new);
    let dim = 3 * range.len();
    let frame_len = 3 * v;
    let o = 3 * (window.start - range.start);
    let dl = 3 * window.len();
    // Per cluster the members' trajectories over the window, vertex-major, as f32.
    scratch
        .par_iter_mut()
        .zip(bases.par_iter())
        .zip(members.par_iter())
        .zip(steps.par_iter())
        .for_each(|(((t, b), m), &step)| {
            let n = b.basis.ncols();
            let basis = b.basis.as_slice();
            // Every element is written below (each vertex's window), so no zeroing.
            t.resize(dl * m.len(), 0.0);
            let mut acc = vec![0f64; dl * VERTEX_BLOCK];
            let mut coef = vec![0f64; n * VERTEX_BLOCK];
            for (chunk, dst) in m.chunks(VERTEX_BLOCK).zip(t.chunks_mut(dl * VERTEX_BLOCK)) {
                let w = chunk.len();
                for (a, &vtx) in chunk.iter().enumerate() {
                    acc[a * dl..(a + 1) * dl].copy_from_slice(&b.mean[o..o + dl]);
                    for j in 0..n {
                        coef[a * n + j] = features[vtx].get(j).map_or(0.0, |&q| q as f64 * step);
                    }
                }
                for j in 0..n {
                    let col = &basis[j * dim + o..j * dim + o + dl];
                    if w == VERTEX_BLOCK {
                        let (c0, c1, c2, c3) = (coef[j], coef[n + j], coef[2 * n + j], coef[3 * n + j]);
                        let (a0, rest) = acc.split_at_mut(dl);
                        let (a1, rest) = rest.split_at_mut(dl);
                        let (a2, a3) = rest.split_at_mut(dl);
                        for ((((e, x0), x1), x2), x3) in col.iter().zip(a0.iter_mut()).zip(a1.iter_mut()).zip(a2.iter_mut()).zip(a3.iter_mut()) {
                            *x0 += c0 * e;
                            *x1 += c1 * e;
                            *x2 += c2 * e;
                            *x3 += c3 * e;
                        }
                    } else {
                        for a in 0..w {
                            let c = coef[a * n + j];
                            for (x, e) in acc[a * dl..(a + 1) * dl].iter_mut().zip(col) {
                                *x += c * e;
                            }
                        }
                    }
                }
                for (d, x) in dst.iter_mut().zip(&acc[..w * dl]) {
                    *d = *x as f32;
                }
            }
        });
    let blocks = &*scratch;
    // Scatter to the input layout, a tile of frames per task (each task reads a short
    // contiguous run of every trajectory and writes whole frames).
    out[..window.len() * frame_len].par_chunks_mut(FRAME_TILE * frame_len).enumerate().for_each(|(tile, dst)| {
        let s0 = tile * FRAME_TILE;
        let frames = dst.len() / frame_len;
        for (t, m) in blocks.iter().zip(members) {
            for (i, &kk) in m.iter().enumerate() {
                let src = &t[i * dl + 3 * s0..i * dl + 3 * (s0 + frames)];
                let (a, b) = (targets.offsets[kk] as usize, targets.offsets[kk + 1] as usize);
                for &inp in &targets.list[a..b] {
                    let o = 3 * inp as usize;
                    for s in 0..frames {
                        dst[s * frame_len + o..s * frame_len + o + 3].copy_from_slice(&src[3 * s..3 * s + 3]);
                    }
                }
            }
        }
    });
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::DMatrix;

    /// The first release's reconstruction (plain loops, coded layout), the reference for bits.
    fn reconstruct_reference(bases: &[ClusterBasis], members: &[Vec<usize>], features: &[Vec<i32>], steps: &[f64], range: Range<usize>, coded: usize, out: &mut [f32]) {
        let _dim = 3 * range.len();
        for ((b, m), &step) in bases.iter().zip(members).zip(steps) {
            let n = b.basis.ncols();
            for &kk in m {
                let c: Vec<f64> = features[kk].iter().map(|&q| q as f64 * step).collect();
                let mut t = b.mean.clone();
                for (j, &cj) in c.iter().enumerate().take(n) {
                    for (x, e) in t.iter_mut().zip(b.basis.column(j).iter()) {
                        *x += cj * e;
                    }
                }
                for (s, fr) in range.clone().enumerate() {
                    for c in 0..3 {
                        out[(fr * coded + kk) * 3 + c] = t[3 * s + c] as f32;
                    }
                }
            }
        }
    }

    struct Lcg(u64);
    impl Lcg {
        fn next(&mut self) -> f64 {
            self.0 = self.0.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (self.0 >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        }
    }

    #[test]
    fn blocked_reconstruction_is_bit_identical_to_the_plain_loops() {
        let mut r = Lcg(7);
        // Cluster sizes with remainders modulo the vertex block; segments with remainders modulo the frame tile.
        let sizes = [1usize, 3, 4, 9, 14];
        let coded: usize = sizes.iter().sum();
        let frames = 29;
        let mut members = Vec::new();
        let mut next = 0;
        for &sz in &sizes {
            members.push((next..next + sz).collect::<Vec<usize>>());
            next += sz;
        }
        let steps: Vec<f64> = sizes.iter().map(|_| 1e-3 * (1.0 + r.next())).collect();
        // Coded vertex k goes to input vertex coded - 1 - k (and vertex 0 also to one extra copy).
        let v = coded + 1;
        let mut offsets = vec![0u32];
        let mut list = Vec::new();
        for k in 0..coded {
            list.push((coded - 1 - k) as u32);
            if k == 0 {
                list.push(coded as u32);
            }
            offsets.push(list.len() as u32);
        }
        let targets = Targets { offsets, list };
        for segment in [0..11, 11..29, 0..29] {
            let dim = 3 * segment.len();
            let bases: Vec<ClusterBasis> = sizes
                .iter()
                .enumerate()
                .map(|(c, _)| {
                    let n = 1 + (c * 3) % 7;
                    ClusterBasis {
                        mean: (0..dim).map(|_| 10.0 * r.next()).collect(),
                        basis: DMatrix::from_fn(dim, n, |_, _| r.next()),
                        projector: DMatrix::zeros(n, dim),
                    }
                })
                .collect();
            let features: Vec<Vec<i32>> = (0..coded)
                .map(|k| {
                    let c = members.iter().position(|m| m.contains(&k)).unwrap();
                    (0..bases[c].basis.ncols()).map(|_| (r.next() * 20000.0) as i32).collect()
                })
                .collect();
            let mut reference = vec![0f32; coded * frames * 3];
            reconstruct_reference(&bases, &members, &features, &steps, segment.clone(), coded, &mut reference);
            let mut out = vec![f32::NAN; v * frames * 3];
            reconstruct(&bases, &members, &features, &steps, segment.clone(), v, &targets, &mut out, &mut Vec::new());
            for fr in segment.clone() {
                for k in 0..coded {
                    let want = &reference[(fr * coded + k) * 3..(fr * coded + k) * 3 + 3];
                    for inp in [coded - 1 - k].into_iter().chain((k == 0).then_some(coded)) {
                        let got = &out[(fr * v + inp) * 3..(fr * v + inp) * 3 + 3];
                        assert_eq!(got.iter().map(|x| x.to_bits()).collect::<Vec<_>>(), want.iter().map(|x| x.to_bits()).collect::<Vec<_>>(), "frame {fr} coded vertex {k}");
                    }
                }
            }
        }
    }
}
