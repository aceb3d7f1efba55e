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
mod encoder;
pub mod entropy;
mod error;
pub mod features;
pub mod layout;
pub mod order;
pub mod params;
pub mod pca;
pub mod rate;
pub mod signal;
pub mod stream;

pub use encoder::{encode_recorded, prepare, Analysis, EncodeReport, Encoded, Prepared, SectionRecordings};
pub use error::{CodecError, ErrorKind};
pub use params::{Params, Quality};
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

/// Writes the decoded trajectories of one segment into `out` (frame-major over coded
/// vertices): per cluster one matrix product, basis (D × N) times feature vectors (N × n).
#[allow(clippy::too_many_arguments)]
pub(crate) fn reconstruct(
    bases: &[ClusterBasis],
    members: &[Vec<usize>],
    features: &[Vec<i32>],
    steps: &[f64],
    range: Range<usize>,
    _frames: usize,
    coded: usize,
    out: &mut [f32],
) {
    use rayon::prelude::*;
    // Plain loops in a fixed order (no run-time dispatched fused multiply-add), so that
    // every machine decodes the same bits.
    let dim = 3 * range.len();
    let blocks: Vec<Vec<f64>> = bases
        .par_iter()
        .zip(members.par_iter())
        .zip(steps.par_iter())
        .map(|((b, m), &step)| {
            let n = b.basis.ncols();
            let mut t = vec![0f64; dim * m.len()];
            for (i, &v) in m.iter().enumerate() {
                let c: Vec<f64> = features[v].iter().map(|&q| q as f64 * step).collect();
                let out = &mut t[i * dim..(i + 1) * dim];
                out.copy_from_slice(&b.mean);
                for j in 0..n {
                    let col = b.basis.column(j);
                    for (x, e) in out.iter_mut().zip(col.iter()) {
                        *x += c[j] * e;
                    }
                }
            }
            t
        })
        .collect();
    for (t, m) in blocks.iter().zip(members) {
        for (i, &kk) in m.iter().enumerate() {
            for (s, fr) in range.clone().enumerate() {
                let dst = (fr * coded + kk) * 3;
                for c in 0..3 {
                    out[dst + c] = t[i * dim + 3 * s + c] as f32;
                }
            }
        }
    }
}
