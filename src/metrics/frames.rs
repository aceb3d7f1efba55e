//! KG, STED and vertex errors of a decoded animation that is given one frame at a time, for
//! callers that make each decoded frame and drop it (the encoder's report measures several
//! deblocking variants without holding a copy of all frames for each). The per-frame terms
//! and their reduction in frame order are those of [`super::kg`], [`super::StedContext::sted`]
//! and [`super::vertex_error`], so the figures are the same bits.

use super::{check_shape, kg, vertex_error, MetricsError, Sted, StedContext, VertexError};
use crate::animation::Animation;

/// What one decoded frame adds to the measures (computed in any order or in parallel).
#[derive(Clone, Copy, Debug, Default)]
struct FrameTerms {
    kg: (f64, f64),
    sted: (f64, f64),
    vertex: (f64, f64),
}

/// The measures of a whole animation.
#[derive(Clone, Copy, Debug)]
pub struct Measures {
    pub kg: f64,
    pub sted: Sted,
    pub vertex: VertexError,
}

/// Accumulates the measures of decoded frames given in frame order, a window at a time.
pub struct FrameByFrame<'c, 'a> {
    original: &'a Animation,
    ctx: &'c StedContext<'a>,
    next: usize,
    kg: (f64, f64),
    sted: (f64, f64),
    vertex: (f64, f64),
    /// The last frame [`FrameByFrame::add_window`] was given (the temporal terms need it).
    last: Option<Vec<f32>>,
}

impl<'c, 'a> FrameByFrame<'c, 'a> {
    /// Measures against `original` (whose STED context `ctx` is) a decoded animation with
    /// `decoded`'s vertex count, frame count and triangles (its positions are not read).
    pub fn new(original: &'a Animation, ctx: &'c StedContext<'a>, decoded: &Animation) -> Result<Self, MetricsError> {
        original.validate().map_err(|source| MetricsError::Invalid { which: "original", source })?;
        check_shape(original, decoded)?;
        if original.vertex_count == 0 {
            return Err(MetricsError::NoVertices);
        }
        Ok(FrameByFrame { original, ctx, next: 0, kg: (0.0, 0.0), sted: (0.0, 0.0), vertex: (0.0, 0.0), last: None })
    }

    /// The terms of decoded frame `f`, with decoded frame `f − 1` for `f ≥ 1`.
    fn terms(&self, f: usize, prev: Option<&[f32]>, frame: &[f32]) -> Result<FrameTerms, MetricsError> {
        let n = 3 * self.original.vertex_count;
        if let Some(i) = frame.iter().position(|x| !x.is_finite()) {
            return Err(MetricsError::NotFinite { index: f * n + i });
        }
        let spatial = self.ctx.try_spatial_frame_sum(f, frame)?;
        let temporal = match (f, prev) {
            (0, _) => 0.0,
            (_, Some(p)) => self.ctx.try_temporal_frame_sum(f, p, frame)?,
            (_, None) => return Err(MetricsError::FrameOutOfRange { frame: f, frames: self.original.frame_count }),
        };
        let original = self.original.frame(f);
        Ok(FrameTerms { kg: kg::frame_terms(original, frame), sted: (spatial, temporal), vertex: vertex_error::frame_terms(original, frame) })
    }

    /// Adds the terms of the next frame (frames must come in order 0, 1, 2, …).
    fn add(&mut self, t: FrameTerms) {
        self.next += 1;
        self.kg = (self.kg.0 + t.kg.0, self.kg.1 + t.kg.1);
        self.sted = (self.sted.0 + t.sted.0, self.sted.1 + t.sted.1);
        self.vertex = (self.vertex.0.max(t.vertex.0), self.vertex.1 + t.vertex.1);
    }

    /// Adds the next frames, `window` (V × 3 floats each), their terms computed in parallel
    /// and added in order.
    pub fn add_window(&mut self, window: &[f32]) -> Result<(), MetricsError> {
        use rayon::prelude::*;
        let n = (3 * self.original.vertex_count).max(1);
        let count = window.len() / n;
        let frame = |j: usize| &window[j * n..(j + 1) * n];
        let (this, start) = (&*self, self.next);
        let terms: Vec<FrameTerms> = (0..count)
            .into_par_iter()
            .map(|j| this.terms(start + j, if j == 0 { this.last.as_deref() } else { Some(frame(j - 1)) }, frame(j)))
            .collect::<Result<_, _>>()?;
        terms.into_iter().for_each(|t| self.add(t));
        if count > 0 {
            self.last = Some(frame(count - 1).to_vec());
        }
        Ok(())
    }

    /// The measures, once every frame is added.
    pub fn finish(self) -> Result<Measures, MetricsError> {
        let frames = self.original.frame_count;
        if self.next != frames {
            return Err(MetricsError::FrameCountMismatch { original: frames, decoded: self.next });
        }
        Ok(Measures {
            kg: kg::from_sums(self.kg.0, self.kg.1)?,
            sted: self.ctx.combine(self.sted.0, self.sted.1),
            vertex: vertex_error::from_sums(self.vertex.0, self.vertex.1, self.original.vertex_count * frames),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::metrics::{kg, vertex_error, StedParams};

    #[test]
    fn frame_by_frame_gives_the_whole_measures_bits() {
        let original = crate::samples::generate("waving_cloth").unwrap();
        // A decoded stand-in: the original with a small per-vertex, per-frame wobble.
        let mut decoded = original.clone();
        for (i, x) in decoded.positions.iter_mut().enumerate() {
            *x += 1e-3 * ((i * 7919) % 13) as f32;
        }
        let ctx = StedContext::new(&original, &StedParams::default()).unwrap();
        let mut sums = FrameByFrame::new(&original, &ctx, &decoded).unwrap();
        for f in 0..decoded.frame_count {
            let prev = (f > 0).then(|| decoded.frame(f - 1));
            sums.add(sums.terms(f, prev, decoded.frame(f)).unwrap());
        }
        let m = sums.finish().unwrap();
        // The same in windows of 3 frames.
        let mut windows = FrameByFrame::new(&original, &ctx, &decoded).unwrap();
        for w in decoded.positions.chunks(9 * original.vertex_count) {
            windows.add_window(w).unwrap();
        }
        let w = windows.finish().unwrap();
        assert_eq!((w.kg.to_bits(), w.sted.sted.to_bits(), w.vertex), (m.kg.to_bits(), m.sted.sted.to_bits(), m.vertex));
        let whole = ctx.sted(&decoded.positions).unwrap();
        assert_eq!(m.kg.to_bits(), kg(&original, &decoded).unwrap().to_bits());
        assert_eq!(m.sted.sted.to_bits(), whole.sted.to_bits());
        assert_eq!(m.sted.temporal.to_bits(), whole.temporal.to_bits());
        assert_eq!(m.vertex, vertex_error(&original, &decoded).unwrap());
        assert!(m.kg > 0.0 && m.sted.sted > 0.0);
    }

    #[test]
    fn frame_by_frame_refuses_missing_frames_and_non_finite_values() {
        let original = crate::samples::generate("twisting_bar").unwrap();
        let ctx = StedContext::new(&original, &StedParams::default()).unwrap();
        let mut sums = FrameByFrame::new(&original, &ctx, &original).unwrap();
        sums.add(sums.terms(0, None, original.frame(0)).unwrap());
        assert!(matches!(sums.terms(1, None, original.frame(1)), Err(MetricsError::FrameOutOfRange { .. })));
        let mut bad = original.frame(1).to_vec();
        bad[4] = f32::NAN;
        let n = 3 * original.vertex_count;
        assert_eq!(sums.terms(1, Some(original.frame(0)), &bad).unwrap_err(), MetricsError::NotFinite { index: n + 4 });
        assert!(matches!(sums.finish(), Err(MetricsError::FrameCountMismatch { .. })));
    }
}
