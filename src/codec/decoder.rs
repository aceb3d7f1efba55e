//! The decoder: stream → frames, triangles and cluster labels. Mirrors `encoder.rs`.
//! Safe on untrusted bytes: every count is checked against limits and against the
//! bytes present before anything is allocated.

use super::basis::{self, BasisModels, ClusterBasis};
use super::connectivity::{self, Predictor};
use super::entropy::RangeDecoder;
use super::error::{CodecError, ErrorKind};
use super::features::{self, FeatureModels, SegmentGeometry};
use super::layout;
use super::stream::{self, tag, tag_name, ByteReader, Section};
use super::{segments, Decoded, Header, Limits};
use super::DecodeTimes;
use crate::animation::{Animation, Source};
use std::time::Instant;

fn expect<'a>(sections: &[Section<'a>], i: usize, t: [u8; 4]) -> Result<Section<'a>, CodecError> {
    match sections.get(i) {
        Some(s) if s.tag == t => Ok(*s),
        other => Err(CodecError::new(
            ErrorKind::MissingSection { expected: tag_name(t), found: other.map(|s| tag_name(s.tag)) },
            "stream",
            other.map(|s| s.offset.saturating_sub(8)).unwrap_or(0),
        )),
    }
}

/// Checks a count against a limit.
fn limit(section: &Section, what: &'static str, value: u64, max: u64) -> Result<(), CodecError> {
    if value > max {
        return Err(CodecError::new(ErrorKind::LimitExceeded { what, value, limit: max }, &tag_name(section.tag), section.offset));
    }
    Ok(())
}

pub fn decode(bytes: &[u8], limits: &Limits) -> Result<Decoded, CodecError> {
    decode_timed(bytes, limits).map(|(d, _)| d)
}

/// [`decode`] with the wall-clock time of each stage (for benchmarks).
pub fn decode_timed(bytes: &[u8], limits: &Limits) -> Result<(Decoded, DecodeTimes), CodecError> {
    let (parts, mut times_of) = decode_parts(bytes, limits)?;
    let clock = Instant::now();
    let decoded = parts.into_decoded();
    times_of.reconstruction += clock.elapsed().as_secs_f64();
    Ok((decoded, times_of))
}

/// One segment's decoded bases and quantised feature vectors.
struct Segment {
    range: std::ops::Range<usize>,
    bases: Vec<ClusterBasis>,
    features: Vec<Vec<i32>>,
}

/// A decoded stream whose frames are not made yet: all of [`Decoded`] but the positions, and
/// what makes them, so that a caller can have them a window of frames at a time
/// ([`Parts::for_each_window`]) instead of all at once (the encoder scores its deblocking so).
pub struct Parts {
    /// With empty `animation.positions`.
    pub decoded: Decoded,
    segments: Vec<Segment>,
    members: Vec<Vec<usize>>,
    steps: Vec<f64>,
    targets: super::Targets,
}

impl Parts {
    /// All frames at once: what [`decode`] gives.
    pub fn into_decoded(self) -> Decoded {
        let Parts { mut decoded, segments, members, steps, targets } = self;
        let v = decoded.animation.vertex_count;
        let mut positions = vec![0f32; v * decoded.animation.frame_count * 3];
        let mut scratch = Vec::new();
        for s in &segments {
            super::reconstruct(&s.bases, &members, &s.features, &steps, s.range.clone(), v, &targets, &mut positions, &mut scratch);
        }
        decoded.animation.positions = positions;
        decoded
    }

    /// Makes the frames in order, `window_frames` at a time, and hands each window (`range`,
    /// its frames V × 3 floats each, the caller's to change) to `visit`: the same values as
    /// [`decode`] gives (each value is summed alike whatever the window).
    pub fn for_each_window<E>(&self, window_frames: usize, mut visit: impl FnMut(std::ops::Range<usize>, &mut [f32]) -> Result<(), E>) -> Result<(), E> {
        let v = self.decoded.animation.vertex_count;
        let mut buffer = Vec::new();
        let mut scratch = Vec::new();
        for s in &self.segments {
            for window in super::windows(s.range.clone(), window_frames) {
                buffer.resize(window.len() * 3 * v, 0.0);
                super::reconstruct_window(&s.bases, &self.members, &s.features, &self.steps, s.range.clone(), window.clone(), v, &self.targets, &mut buffer, &mut scratch);
                visit(window, &mut buffer)?;
            }
        }
        Ok(())
    }
}

/// The decoding of everything but the frames (see [`Parts`]), with the time of each stage.
pub fn decode_parts(bytes: &[u8], limits: &Limits) -> Result<(Parts, DecodeTimes), CodecError> {
    let mut times_of = DecodeTimes::default();
    let mut clock = Instant::now();
    let mut lap = |slot: &mut f64| {
        let now = Instant::now();
        *slot += (now - clock).as_secs_f64();
        clock = now;
    };
    let (minor, sections) = stream::parse_versioned(bytes)?;
    let head = expect(&sections, 0, tag::HEADER)?;
    let mut r = ByteReader::new(&head, "HEAD");
    let header = Header::read(&mut r)?;
    r.finish()?;
    let (v, f) = (header.vertices as usize, header.frames as usize);
    limit(&head, "vertices", v as u64, limits.max_vertices as u64)?;
    limit(&head, "frames", f as u64, limits.max_frames as u64)?;
    limit(&head, "clusters", header.clusters as u64, super::MAX_CLUSTERS as u64)?;
    limit(&head, "vertex-frames", (v as u64) * (f as u64), limits.max_vertex_frames)?;
    // Checked before anything is allocated: vertex counts elsewhere (welding map, connectivity)
    // must then equal v, so this bounds every allocation by the input size.
    let by_size = (bytes.len() as u64).saturating_mul(limits.max_vertex_frames_per_byte);
    limit(&head, "vertex-frames for the stream's size", (v as u64) * (f as u64), by_size)?;
    if f == 0 || v == 0 || header.clusters == 0 || header.segment_frames == 0 {
        return Err(CodecError::corrupt("HEAD", head.offset, "zero vertices, frames, clusters or segment length"));
    }
    limit(&head, "segment frames", header.segment_frames as u64, super::MAX_SEGMENT_FRAMES as u64)?;
    if !(header.feature_step.is_finite() && header.feature_step > 0.0) {
        return Err(CodecError::corrupt("HEAD", head.offset, "feature step must be finite and positive"));
    }
    let k = header.clusters as usize;

    let times_section = expect(&sections, 1, tag::TIMES)?;
    let mut r = ByteReader::new(&times_section, "TIME");
    let count = r.u32()? as usize;
    if count != f {
        return Err(r.error(ErrorKind::Corrupt(format!("{count} frame times for {f} frames"))));
    }
    if times_section.payload.len() != 4 + 4 * f {
        return Err(r.error(ErrorKind::Truncated { needed: 4 * f, available: times_section.payload.len() - 4 }));
    }
    let times: Vec<f32> = (0..f).map(|_| r.f32()).collect::<Result<_, _>>()?;
    r.finish()?;

    // Connectivity and layout.
    let conn_section = expect(&sections, 2, tag::CONNECTIVITY)?;
    let cerr = |s: String| CodecError::corrupt("CONN", conn_section.offset, s);
    let mut dec = RangeDecoder::new(conn_section.payload);
    let welded_of = layout::decode_welding(&mut dec, header.vertices).map_err(cerr)?;
    if welded_of.len() != v {
        return Err(cerr(format!("welding map has {} vertices, header says {v}", welded_of.len())));
    }
    let welded_count = welded_of.iter().map(|&w| w as usize + 1).max().unwrap_or(0);
    let conn = connectivity::decode(
        &mut dec,
        &connectivity::Limits { max_vertices: header.vertices, max_triangles: limits.max_triangles },
    )
    .map_err(|e| cerr(e.to_string()))?;
    let coded = conn.coded_vertex_count();
    // Split copies make coded > V: bound the frames we decode into by them too.
    limit(&conn_section, "coded vertex-frames", (coded as u64) * (f as u64), limits.max_vertex_frames)?;
    if conn.input_vertex.iter().any(|&w| w as usize >= welded_count) || conn.predictors.len() != coded {
        return Err(cerr("connectivity refers to vertices beyond the welded mesh".into()));
    }
    let mut coded_of_welded = vec![u32::MAX; welded_count];
    for (kk, &w) in conn.input_vertex.iter().enumerate() {
        if coded_of_welded[w as usize] == u32::MAX {
            coded_of_welded[w as usize] = kk as u32;
        }
    }
    if coded_of_welded.contains(&u32::MAX) {
        return Err(cerr("a welded vertex is missing from the connectivity".into()));
    }
    for (kk, p) in conn.predictors.iter().enumerate() {
        let ok = match *p {
            Predictor::None => true,
            Predictor::Neighbour(j) | Predictor::CopyOf(j) => (j as usize) < kk,
            Predictor::Parallelogram { left, right, base } => [left, right, base].iter().all(|&j| (j as usize) < kk),
        };
        if !ok {
            return Err(cerr(format!("vertex {kk}: predictor refers to a later vertex")));
        }
    }
    let welded_triangles = conn.input_triangles();
    let identity = welded_of.iter().enumerate().all(|(i, &w)| w as usize == i);
    let triangles = if identity {
        welded_triangles.clone()
    } else {
        layout::decode_corners(&mut dec, &welded_of, &welded_triangles).map_err(cerr)?
    };
    if dec.overrun() {
        return Err(cerr("connectivity data ends early".into()));
    }

    lap(&mut times_of.connectivity);

    // Labels.
    let label_section = expect(&sections, 3, tag::LABELS)?;
    let mut dec = RangeDecoder::new(label_section.payload);
    let lerr = |s| CodecError::corrupt("LABL", label_section.offset, s);
    let labels = features::decode_labels(&mut dec, &conn.predictors, k).map_err(lerr)?;
    let exponents = features::decode_step_exponents(&mut dec, k).map_err(lerr)?;
    if dec.overrun() {
        return Err(lerr("labels end early".into()));
    }

    // Bases and features, segment by segment.
    let basis_section = expect(&sections, 4, tag::BASIS)?;
    let feature_section = expect(&sections, 5, tag::FEATURES)?;
    let mut basis_dec = RangeDecoder::new(basis_section.payload);
    let mut basis_models = BasisModels::for_minor(minor);
    let mut feature_dec = RangeDecoder::new(feature_section.payload);
    let mut feature_models = FeatureModels::for_minor(minor);
    let step = header.feature_step as f64;
    let steps = super::cluster_steps(step, &exponents);
    // Straight into the input layout: coded root vertex → the input vertices it stands for.
    let mut count = vec![0u32; coded + 1];
    let root_of_input: Vec<u32> =
        (0..v).map(|i| features::root(&conn.predictors, coded_of_welded[welded_of[i] as usize] as usize) as u32).collect();
    for &r in &root_of_input {
        count[r as usize + 1] += 1;
    }
    for kk in 0..coded {
        count[kk + 1] += count[kk];
    }
    let mut fill_at = count.clone();
    let mut list = vec![0u32; v];
    for (i, &r) in root_of_input.iter().enumerate() {
        list[fill_at[r as usize] as usize] = i as u32;
        fill_at[r as usize] += 1;
    }
    drop(fill_at);
    let targets = super::Targets { offsets: count, list };
    let mut members: Vec<Vec<usize>> = vec![Vec::new(); k];
    for kk in 0..coded {
        if !matches!(conn.predictors[kk], Predictor::CopyOf(_)) {
            members[labels[kk] as usize].push(kk);
        }
    }
    let segment_ranges: Vec<std::ops::Range<usize>> = segments(f, header.segment_frames as usize).collect();
    // The bases of a segment, from their own stream (independent of the features'), so that
    // decoding them overlaps other work on the second thread: the parallelograms for the
    // first segment, a segment's features for the next. Errors come out in stream order
    // (a segment's bases, then its features, then the next bases), as when decoded in turn.
    let decode_bases = |basis_dec: &mut RangeDecoder, basis_models: &mut BasisModels, range: &std::ops::Range<usize>| {
        use rayon::prelude::*;
        let dim = 3 * range.len();
        let mut quantised = Vec::with_capacity(k);
        for _ in 0..k {
            quantised.push(
                basis::decode(basis_dec, basis_models, dim, dim.min(super::MAX_BASIS))
                    .map_err(|s| CodecError::corrupt("BASE", basis_section.offset + basis_dec.position(), s))?,
            );
        }
        // Dequantising (the Gram matrix and the projector: most of the bases' time) is per
        // cluster: in parallel, in cluster order.
        // (Each quantised basis is dropped once dequantised.)
        let bases: Vec<ClusterBasis> = quantised.into_par_iter().zip(steps.par_iter()).map(|(q, &step)| q.dequantise(step / (dim as f64).sqrt())).collect();
        Ok::<_, CodecError>(bases)
    };
    let (parallelograms, first_bases) = rayon::join(
        || features::parallelograms(coded, &conn.triangles),
        || segment_ranges.first().map(|r| decode_bases(&mut basis_dec, &mut basis_models, r)),
    );
    let mut next_bases = first_bases;
    lap(&mut times_of.labels);
    let mut decoded_segments = Vec::new();
    for (si, range) in segment_ranges.iter().enumerate() {
        // Always there (decoded with the previous segment); an error rather than a panic.
        let bases = next_bases.take().ok_or_else(|| CodecError::corrupt("BASE", basis_section.offset, "bases missing"))??;
        let decode_features = || {
            let mut geometry = SegmentGeometry::new(&conn.predictors, &labels, &bases, &steps, &parallelograms);
            geometry.decode_mixing(&mut feature_dec, &mut feature_models);
            for kk in 0..coded {
                geometry.decode_vertex(&mut feature_dec, &mut feature_models, kk).ok_or_else(|| {
                    CodecError::corrupt("FEAT", feature_section.offset + feature_dec.position(), format!("vertex {kk}: bad feature residual"))
                })?;
                if feature_dec.overrun() {
                    return Err(CodecError::new(
                        ErrorKind::Truncated { needed: feature_section.payload.len() + 1, available: feature_section.payload.len() },
                        "FEAT",
                        feature_section.offset,
                    ));
                }
            }
            Ok(geometry.features)
        };
        let (features, following) =
            rayon::join(decode_features, || segment_ranges.get(si + 1).map(|r| decode_bases(&mut basis_dec, &mut basis_models, r)));
        let features = features?;
        next_bases = following;
        let mut bases = bases;
        // The projectors serve the cross-cluster predictions only, which are done.
        for b in &mut bases {
            b.projector = nalgebra::DMatrix::zeros(0, 0);
        }
        lap(&mut times_of.entropy);
        decoded_segments.push(Segment { range: range.clone(), bases, features });
    }
    if basis_dec.overrun() {
        return Err(CodecError::corrupt("BASE", basis_section.offset, "basis data ends early"));
    }
    let signalling = match sections.get(6) {
        Some(s) if s.tag == tag::DEBLOCK => {
            let mut r = ByteReader::new(s, "DBLK");
            Some(super::signal::read_section(&mut r, f)?)
        }
        Some(s) => return Err(CodecError::corrupt("stream", s.offset, format!("unexpected section {}", tag_name(s.tag)))),
        None => None,
    };
    if sections.len() > 7 {
        return Err(CodecError::corrupt("stream", sections[7].offset, format!("unexpected section {}", tag_name(sections[7].tag))));
    }

    let mut input_labels = vec![0u32; v];
    for i in 0..v {
        input_labels[i] = labels[coded_of_welded[welded_of[i] as usize] as usize];
    }
    lap(&mut times_of.layout);
    let decoded = Decoded {
        animation: Animation {
            vertex_count: v,
            frame_count: f,
            positions: Vec::new(),
            triangles,
            times,
            source: Source { layout: "coddyac stream".into(), ..Source::default() },
        },
        labels: input_labels,
        welded_of,
        welded_triangles,
        signalling,
    };
    Ok((Parts { decoded, segments: decoded_segments, members, steps, targets }, times_of))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_made_a_window_at_a_time_are_the_decoded_frames() {
        let anim = crate::samples::generate("bending_tube").unwrap();
        // Two segments, so that windows end at a segment's end as well as inside one.
        let params = crate::codec::Params { segment_frames: anim.frame_count / 2 + 3, ..Default::default() };
        let bytes = crate::codec::encode(&anim, &params).unwrap();
        let whole = decode(&bytes, &Limits::default()).unwrap();
        let (parts, _) = decode_parts(&bytes, &Limits::default()).unwrap();
        let n = 3 * anim.vertex_count;
        for window_frames in [1, 5, 8, 32, 1000] {
            let mut frames = Vec::new();
            let mut next = 0;
            parts
                .for_each_window(window_frames, |range, window| {
                    assert_eq!(range.start, next, "windows come in order");
                    assert_eq!(window.len(), range.len() * n);
                    assert!(range.len() <= window_frames);
                    next = range.end;
                    frames.extend_from_slice(window);
                    window.fill(f32::NAN); // what a visitor does to a window is not kept
                    Ok::<(), ()>(())
                })
                .unwrap();
            assert!(frames == whole.animation.positions, "windows of {window_frames} frames differ from the decode");
        }
        assert!(parts.into_decoded().animation.positions == whole.animation.positions);
    }
}
