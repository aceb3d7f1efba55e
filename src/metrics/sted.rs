//! STED, the spatio-temporal edge difference of Váša and Skala (2011).
//!
//! What depends on the original's topology only (welding, edges, neighbourhoods N(v), the
//! normalisation D) is computed once in [`StedContext::new`]; the original's per-frame terms
//! (edge lengths, their neighbourhood sums, temporal terms and their local means) are
//! computed from the original's frames as each frame is scored, in the same order and so to
//! the same f64 values as a cache of them would hold. Caching them took four times the
//! original's float32 frames (F×E and 3 × F×V f64), the largest part of the encoder's peak
//! memory; the context borrows the original's frames instead (or keeps one f32 copy,
//! [`StedContext::new_owned`]).
//!
//! Vertices are the welded vertices of the original (those with identical trajectories
//! are one vertex, see [`Animation::weld`]): the averages over V use the welded count,
//! and a decoded welded vertex takes the position of its representative original vertex.

use rayon::prelude::*;
use std::borrow::Cow;

use super::{check_pair, diameter, dist2, MetricsError};
use crate::animation::Animation;

/// Parameters of STED; the defaults are those of the authors' own tool.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StedParams {
    /// Neighbourhood width in rings: N(v) holds every edge touching a vertex within
    /// `width` rings of v (1: v and its neighbours).
    pub width: usize,
    /// Speed window: s̄_v(f) averages the original t_v(g) over g in (f − window, f + window].
    pub window: usize,
    /// Time step added to the temporal edge length (normalised units).
    pub dt: f64,
    /// Weight of the temporal part in STED = sqrt(STED_s² + c²·STED_t²).
    pub c: f64,
}

impl Default for StedParams {
    fn default() -> Self {
        StedParams { width: 1, window: 5, dt: 0.0003, c: 9.144e-05 }
    }
}

/// STED and its two parts.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sted {
    /// sqrt(spatial² + c²·temporal²).
    pub sted: f64,
    /// STED_s.
    pub spatial: f64,
    /// STED_t.
    pub temporal: f64,
}

/// What STED needs from the original, computed once, to score many decoded versions.
#[derive(Clone, Debug)]
pub struct StedContext<'a> {
    params: StedParams,
    /// V of the original (unwelded) layout that decoded positions use.
    vertex_count: usize,
    frame_count: usize,
    /// Welded vertex → the original vertex whose decoded position it takes.
    representative: Vec<u32>,
    /// Unique undirected edges between welded vertices.
    edges: Vec<[u32; 2]>,
    /// N(v) as compressed rows: edges `nbr_edges[nbr_start[v]..nbr_start[v + 1]]`.
    nbr_start: Vec<usize>,
    nbr_edges: Vec<u32>,
    /// The original's positions (`[(f * V + v) * 3 + c]`), borrowed or copied.
    original: Cow<'a, [f32]>,
    /// D: the largest distance between two vertices of frame 0 of the original.
    diameter: f64,
}

impl StedContext<'static> {
    /// [`StedContext::new`] keeping its own f32 copy of the original's frames, for holders
    /// that keep the context beside (not borrowing from) the original.
    pub fn new_owned(original: &Animation, params: &StedParams) -> Result<Self, MetricsError> {
        let c = StedContext::new(original, params)?;
        Ok(StedContext { original: Cow::Owned(c.original.into_owned()), ..c })
    }
}

impl<'a> StedContext<'a> {
    /// Precomputes the original's topological part of STED; borrows its frames.
    pub fn new(original: &'a Animation, params: &StedParams) -> Result<Self, MetricsError> {
        original.validate().map_err(|source| MetricsError::Invalid { which: "original", source })?;
        check_params(params)?;
        if original.vertex_count == 0 {
            return Err(MetricsError::NoVertices);
        }
        let (v_count, f_count) = (original.vertex_count, original.frame_count);
        let welding = original.weld();
        let w_count = welding.welded_count();
        let representative = welding.representative.clone();
        let diameter = diameter(original.frame(0));
        if diameter == 0.0 {
            return Err(MetricsError::ZeroDiameter);
        }

        let edges = unique_edges(&welding.triangles(&original.triangles));
        let (nbr_start, nbr_edges) = neighbourhoods(w_count, &edges, params.width);

        Ok(StedContext {
            params: *params,
            vertex_count: v_count,
            frame_count: f_count,
            representative,
            edges,
            nbr_start,
            nbr_edges,
            original: Cow::Borrowed(&original.positions),
            diameter,
        })
    }

    /// STED of a whole decoded animation, positions in the original's layout
    /// (`[(f * V + v) * 3 + c]`, V and F of the original).
    pub fn sted(&self, decoded_positions: &[f32]) -> Result<Sted, MetricsError> {
        let n = self.vertex_count * 3;
        let expected = n * self.frame_count;
        if decoded_positions.len() != expected {
            return Err(MetricsError::PositionCount { found: decoded_positions.len(), expected });
        }
        if let Some(index) = decoded_positions.iter().position(|x| !x.is_finite()) {
            return Err(MetricsError::NotFinite { index });
        }
        let frame = |f: usize| &decoded_positions[f * n..(f + 1) * n];
        let per_frame: Vec<(f64, f64)> = (0..self.frame_count)
            .into_par_iter()
            .map(|f| {
                let s = self.spatial_sum(f, frame(f));
                let t = if f > 0 { self.temporal_sum(f, frame(f - 1), frame(f)) } else { 0.0 };
                (s, t)
            })
            .collect();
        // Sequential reduction in frame order: deterministic.
        let (s, t) = per_frame.iter().fold((0.0, 0.0), |(a, b), &(s, t)| (a + s, b + t));
        Ok(self.combine(s, t))
    }

    /// Σ_v σ_v(f) for one frame f of a candidate decoded frame (V × 3 floats, the
    /// original's layout). NaN when `frame` is out of range or the length is wrong
    /// ([`Self::try_spatial_frame_sum`] says which).
    pub fn spatial_frame_sum(&self, frame: usize, decoded_frame: &[f32]) -> f64 {
        self.try_spatial_frame_sum(frame, decoded_frame).unwrap_or(f64::NAN)
    }

    /// [`Self::spatial_frame_sum`] with a typed error for bad input.
    pub fn try_spatial_frame_sum(&self, frame: usize, decoded_frame: &[f32]) -> Result<f64, MetricsError> {
        if frame >= self.frame_count {
            return Err(MetricsError::FrameOutOfRange { frame, frames: self.frame_count });
        }
        self.check_frame_len(decoded_frame)?;
        Ok(self.spatial_sum(frame, decoded_frame))
    }

    /// The temporal terms Σ_v |t̃_v(f) − t_v(f)| / s̄_v(f) for frame f ≥ 1, given decoded
    /// frames f − 1 and f (V × 3 floats each). NaN on bad input
    /// ([`Self::try_temporal_frame_sum`] says which).
    pub fn temporal_frame_sum(&self, frame: usize, prev_decoded: &[f32], decoded: &[f32]) -> f64 {
        self.try_temporal_frame_sum(frame, prev_decoded, decoded).unwrap_or(f64::NAN)
    }

    /// [`Self::temporal_frame_sum`] with a typed error for bad input.
    pub fn try_temporal_frame_sum(
        &self,
        frame: usize,
        prev_decoded: &[f32],
        decoded: &[f32],
    ) -> Result<f64, MetricsError> {
        if frame == 0 || frame >= self.frame_count {
            return Err(MetricsError::FrameOutOfRange { frame, frames: self.frame_count });
        }
        self.check_frame_len(prev_decoded)?;
        self.check_frame_len(decoded)?;
        Ok(self.temporal_sum(frame, prev_decoded, decoded))
    }

    /// Turns totals of [`Self::spatial_frame_sum`] over all frames and of
    /// [`Self::temporal_frame_sum`] over frames 1..F into STED.
    pub fn combine(&self, spatial_sum: f64, temporal_sum: f64) -> Sted {
        let w = self.welded_vertex_count() as f64;
        let spatial = spatial_sum / (w * self.frame_count as f64);
        let temporal = if self.frame_count > 1 { temporal_sum / (w * (self.frame_count - 1) as f64) } else { 0.0 };
        let sted = (spatial * spatial + self.params.c * self.params.c * temporal * temporal).sqrt();
        Sted { sted, spatial, temporal }
    }

    /// D, the normalisation: the largest distance between two vertices of frame 0.
    pub fn diameter(&self) -> f64 {
        self.diameter
    }

    /// Number of welded vertices (the V of the STED averages).
    pub fn welded_vertex_count(&self) -> usize {
        self.representative.len()
    }

    /// Number of unique undirected edges of the welded mesh.
    pub fn edge_count(&self) -> usize {
        self.edges.len()
    }

    /// Number of frames F.
    pub fn frame_count(&self) -> usize {
        self.frame_count
    }

    /// The parameters the context was built with.
    pub fn params(&self) -> &StedParams {
        &self.params
    }

    fn check_frame_len(&self, frame: &[f32]) -> Result<(), MetricsError> {
        if frame.len() != self.vertex_count * 3 {
            return Err(MetricsError::PositionCount { found: frame.len(), expected: self.vertex_count * 3 });
        }
        Ok(())
    }

    fn original_frame(&self, f: usize) -> &[f32] {
        let n = self.vertex_count * 3;
        &self.original[f * n..(f + 1) * n]
    }

    fn spatial_sum(&self, f: usize, decoded: &[f32]) -> f64 {
        let orig = self.original_frame(f);
        // Original edge lengths l_e(f) and, per edge, ed_e = (l_e − l̃_e) / l_e (0 where l_e = 0).
        // (l_e, ed_e) side by side: each neighbourhood reads both of an edge at once.
        let len_ed: Vec<[f64; 2]> = self
            .edges
            .iter()
            .map(|e| {
                let l = edge_length(orig, &self.representative, e);
                [l, if l > 0.0 { (l - edge_length(decoded, &self.representative, e)) / l } else { 0.0 }]
            })
            .collect();
        let mut total = 0.0;
        for v in 0..self.representative.len() {
            let nbr = &self.nbr_edges[self.nbr_start[v]..self.nbr_start[v + 1]];
            // Σ l_e and Σ l_e·ed_e in one pass, each in edge order: the bits of the `sum()`s
            // these loops replace (whose start, −0 rather than +0, could only change the sign of
            // a zero sum, which the result never sees).
            let (mut l_sum, mut led_sum) = (0.0f64, 0.0f64);
            for &e in nbr {
                let [l, d] = len_ed[e as usize];
                l_sum += l;
                led_sum += l * d;
            }
            if l_sum == 0.0 {
                continue; // no edge of positive length: no spread
            }
            let mu = led_sum / l_sum;
            // Edges with l_e = 0 have weight 0, which is the l_e > 0 restriction.
            let mut var = 0.0f64;
            for &e in nbr {
                let [l, d] = len_ed[e as usize];
                var += l * (d - mu).powi(2);
            }
            total += (var / l_sum).sqrt();
        }
        total
    }

    /// t_v(g) of the original for every welded vertex v, in normalised coordinates (g ≥ 1).
    fn original_t(&self, g: usize, out: &mut [f64]) {
        let inv_d2 = 1.0 / (self.diameter * self.diameter);
        let dt2 = self.params.dt * self.params.dt;
        let (prev, cur) = (self.original_frame(g - 1), self.original_frame(g));
        for (t, &r) in out.iter_mut().zip(&self.representative) {
            let i = r as usize * 3;
            *t = (dist2(&cur[i..i + 3], &prev[i..i + 3]) * inv_d2 + dt2).sqrt();
        }
    }

    fn temporal_sum(&self, f: usize, prev: &[f32], cur: &[f32]) -> f64 {
        let w_count = self.representative.len();
        let inv_d2 = 1.0 / (self.diameter * self.diameter);
        let dt2 = self.params.dt * self.params.dt;
        // s̄_v(f) averages t_v(g) over g in (f − window, f + window], clipped to 1 ..= F − 1,
        // summed in g order (as a sum over g per v would).
        let first = (f + 1).saturating_sub(self.params.window).max(1);
        let last = (f + self.params.window).min(self.frame_count - 1);
        let n = (last + 1 - first) as f64;
        let (mut s_sum, mut t, mut tg) = (vec![0.0f64; w_count], vec![0.0f64; w_count], vec![0.0f64; w_count]);
        for g in first..=last {
            self.original_t(g, &mut tg);
            for (s, &x) in s_sum.iter_mut().zip(&tg) {
                *s += x;
            }
            if g == f {
                t.copy_from_slice(&tg);
            }
        }
        self.representative
            .iter()
            .zip(t.iter().zip(&s_sum))
            .map(|(&r, (&t, &s))| {
                let i = r as usize * 3;
                let t_dec = (dist2(&cur[i..i + 3], &prev[i..i + 3]) * inv_d2 + dt2).sqrt();
                // s̄ ≥ dt > 0, so the inverse is finite.
                let inv_s = n / s;
                (t_dec - t).abs() * inv_s
            })
            .sum()
    }
}

/// STED of `decoded` against `original` (same V, F and triangle list).
pub fn sted(original: &Animation, decoded: &Animation, params: &StedParams) -> Result<Sted, MetricsError> {
    check_pair(original, decoded)?;
    StedContext::new(original, params)?.sted(&decoded.positions)
}

fn check_params(p: &StedParams) -> Result<(), MetricsError> {
    if p.window == 0 {
        return Err(MetricsError::InvalidParams("window must be at least 1 frame".into()));
    }
    if !(p.dt.is_finite() && p.dt > 0.0) {
        return Err(MetricsError::InvalidParams(format!("dt must be finite and positive, got {}", p.dt)));
    }
    if !(p.c.is_finite() && p.c >= 0.0) {
        return Err(MetricsError::InvalidParams(format!("c must be finite and non-negative, got {}", p.c)));
    }
    Ok(())
}

fn edge_length(frame: &[f32], representative: &[u32], e: &[u32; 2]) -> f64 {
    let a = representative[e[0] as usize] as usize * 3;
    let b = representative[e[1] as usize] as usize * 3;
    dist2(&frame[a..a + 3], &frame[b..b + 3]).sqrt()
}

/// The unique undirected edges of a triangle list (edges of a repeated vertex skipped).
fn unique_edges(triangles: &[[u32; 3]]) -> Vec<[u32; 2]> {
    // Sized for every corner's edge up front (a growing Vec doubles past it), and shrunk to the
    // unique ones after: the context holds this list for as long as it scores.
    let mut edges: Vec<[u32; 2]> = Vec::with_capacity(3 * triangles.len());
    edges.extend(
        triangles
            .iter()
            .flat_map(|t| [[t[0], t[1]], [t[1], t[2]], [t[2], t[0]]])
            .filter(|e| e[0] != e[1])
            .map(|e| [e[0].min(e[1]), e[0].max(e[1])]),
    );
    edges.sort_unstable();
    edges.dedup();
    edges.shrink_to_fit();
    edges
}

/// N(v) for every vertex: the edges touching any vertex within `width` rings of v.
fn neighbourhoods(vertices: usize, edges: &[[u32; 2]], width: usize) -> (Vec<usize>, Vec<u32>) {
    // Incident edges per vertex, as compressed rows.
    let mut inc_start = vec![0usize; vertices + 1];
    for e in edges {
        inc_start[e[0] as usize + 1] += 1;
        inc_start[e[1] as usize + 1] += 1;
    }
    for v in 0..vertices {
        inc_start[v + 1] += inc_start[v];
    }
    let mut fill = inc_start.clone();
    let mut inc = vec![0u32; inc_start[vertices]];
    for (k, e) in edges.iter().enumerate() {
        for &x in e {
            inc[fill[x as usize]] = k as u32;
            fill[x as usize] += 1;
        }
    }

    let mut nbr_start = Vec::with_capacity(vertices + 1);
    nbr_start.push(0);
    let mut nbr_edges = Vec::new();
    // Breadth-first rings with a stamp per vertex instead of clearing a set each time.
    let mut stamp = vec![usize::MAX; vertices];
    let mut ring: Vec<u32> = Vec::new();
    let mut next: Vec<u32> = Vec::new();
    let mut local: Vec<u32> = Vec::new();
    for v in 0..vertices {
        stamp[v] = v;
        ring.clear();
        ring.push(v as u32);
        local.clear();
        for depth in 0..=width {
            next.clear();
            for &x in &ring {
                for &e in &inc[inc_start[x as usize]..inc_start[x as usize + 1]] {
                    local.push(e);
                    if depth < width {
                        let [a, b] = edges[e as usize];
                        let y = if a == x { b } else { a };
                        if stamp[y as usize] != v {
                            stamp[y as usize] = v;
                            next.push(y);
                        }
                    }
                }
            }
            std::mem::swap(&mut ring, &mut next);
        }
        local.sort_unstable();
        local.dedup();
        nbr_edges.extend_from_slice(&local);
        nbr_start.push(nbr_edges.len());
    }
    // Grown by doubling, up to twice its length: held as long as the context.
    nbr_edges.shrink_to_fit();
    (nbr_start, nbr_edges)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::animation::Source;

    /// A 5 × 4 grid of vertices waving over 6 frames.
    fn grid() -> Animation {
        let (nx, ny, frames) = (5usize, 4usize, 6usize);
        let mut positions = Vec::new();
        for f in 0..frames {
            for j in 0..ny {
                for i in 0..nx {
                    let (x, y) = (i as f32, j as f32);
                    let z = 0.3 * (x * 0.9 + f as f32 * 0.5).sin() * (1.0 + 0.1 * y);
                    positions.extend([x + 0.05 * f as f32 * y, y, z]);
                }
            }
        }
        let triangles = crate::samples::grid_triangles(nx, ny);
        Animation {
            vertex_count: nx * ny,
            frame_count: frames,
            positions,
            triangles,
            times: (0..frames).map(|f| f as f32 / 30.0).collect(),
            source: Source::default(),
        }
    }

    #[test]
    fn identical_gives_zero() {
        let a = grid();
        let s = sted(&a, &a, &StedParams::default()).unwrap();
        assert_eq!(s, Sted { sted: 0.0, spatial: 0.0, temporal: 0.0 });
    }

    #[test]
    fn uniform_scaling_of_a_frame_has_no_spatial_error() {
        let a = grid();
        let mut b = a.clone();
        // Powers of two scale f32 coordinates exactly, so only the metric's own rounding is left.
        b.frame_mut(3).iter_mut().for_each(|x| *x *= 2.0);
        b.frame_mut(5).iter_mut().for_each(|x| *x *= 0.25);
        let s = sted(&a, &b, &StedParams::default()).unwrap();
        assert!(s.spatial.abs() < 1e-12, "{s:?}");
        // The scaled frame moves, which the temporal part sees.
        assert!(s.temporal > 0.0);
    }

    #[test]
    fn neighbourhoods_of_a_path() {
        // Path 0-1-2-3-4: width 1 around vertex 0 covers edges (0,1), (1,2).
        let edges = vec![[0, 1], [1, 2], [2, 3], [3, 4]];
        let (start, nbr) = neighbourhoods(5, &edges, 1);
        assert_eq!(&nbr[start[0]..start[1]], &[0, 1]);
        assert_eq!(&nbr[start[2]..start[3]], &[0, 1, 2, 3]);
        let (start, nbr) = neighbourhoods(5, &edges, 0);
        assert_eq!(&nbr[start[2]..start[3]], &[1, 2]);
        assert_eq!(
            unique_edges(&[[0, 1, 2], [2, 1, 3], [4, 4, 1]]),
            vec![[0, 1], [0, 2], [1, 2], [1, 3], [1, 4], [2, 3]]
        );
    }

    #[test]
    fn frame_sums_add_up_to_sted() {
        let a = grid();
        let mut b = a.clone();
        for (i, x) in b.positions.iter_mut().enumerate() {
            *x += 0.01 * ((i * 7919 % 101) as f32 / 101.0 - 0.5);
        }
        let ctx = StedContext::new(&a, &StedParams::default()).unwrap();
        let whole = ctx.sted(&b.positions).unwrap();
        let s: f64 = (0..a.frame_count).map(|f| ctx.spatial_frame_sum(f, b.frame(f))).sum();
        let t: f64 = (1..a.frame_count).map(|f| ctx.temporal_frame_sum(f, b.frame(f - 1), b.frame(f))).sum();
        let parts = ctx.combine(s, t);
        assert!((parts.sted - whole.sted).abs() <= 1e-12 * whole.sted);
        assert!(whole.spatial > 0.0 && whole.temporal > 0.0);
        // Deterministic across calls.
        assert_eq!(ctx.sted(&b.positions).unwrap(), whole);
    }

    #[test]
    fn bad_inputs_are_errors() {
        let a = grid();
        let ctx = StedContext::new(&a, &StedParams::default()).unwrap();
        assert!(matches!(ctx.sted(&a.positions[3..]), Err(MetricsError::PositionCount { .. })));
        assert!(ctx.spatial_frame_sum(99, a.frame(0)).is_nan());
        assert!(matches!(
            ctx.try_temporal_frame_sum(0, a.frame(0), a.frame(0)),
            Err(MetricsError::FrameOutOfRange { .. })
        ));
        assert!(matches!(ctx.try_spatial_frame_sum(0, &[0.0; 6]), Err(MetricsError::PositionCount { .. })));
        let mut nan = a.positions.clone();
        nan[5] = f32::NAN;
        assert_eq!(ctx.sted(&nan), Err(MetricsError::NotFinite { index: 5 }));
        let bad = StedParams { window: 0, ..StedParams::default() };
        assert!(matches!(StedContext::new(&a, &bad), Err(MetricsError::InvalidParams(_))));
        let mut point = a.clone();
        point.positions.iter_mut().for_each(|x| *x = 1.0);
        assert_eq!(StedContext::new(&point, &StedParams::default()).unwrap_err(), MetricsError::ZeroDiameter);
        let mut other = a.clone();
        other.triangles.swap(0, 1);
        // Order does not matter (codecs reorder triangles); orientation does.
        assert!(sted(&a, &other, &StedParams::default()).is_ok());
        let t = other.triangles[0];
        other.triangles[0] = [t[0], t[2], t[1]];
        assert!(matches!(sted(&a, &other, &StedParams::default()), Err(MetricsError::TriangleMismatch { .. })));
    }
}
