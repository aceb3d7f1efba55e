//! Feature vectors fitted to the edges (encoder only: the decoder reconstructs A + Ê·c
//! whatever chose c).
//!
//! The paper projects each trajectory orthogonally onto its cluster's basis, which makes each
//! vertex's own error least. STED sees the change of each edge's length instead: to first
//! order, the part of its two end points' error difference along the edge, relative to the
//! edge's length. The truncation error is orthogonal to the basis, but its part along an edge
//! is not, so moving neighbouring feature vectors within the basis cancels some of it. For one
//! cluster this solves, for the moves δ_v of its feature vectors,
//!
//!   min  Σ_v |δ_v|² + (λ / w̄) Σ_e Σ_t w_et (u_et · (r_a(t) − r_b(t) − Ê_t(δ_a − δ_b)))²
//!
//! over the cluster's edges e = (a, b) and frames t, with r the orthogonal projection's
//! residual, u_et the edge's unit direction in the original, w_et = 1 / l_et (STED weighs an
//! edge's squared relative error by its length: 1 / l² gave crane −10% instead of −11%), w̄
//! the mean weight and λ [`Params::edge_fit_weight`](super::Params::edge_fit_weight). A fixed
//! number of conjugate-gradient steps from δ = 0, preconditioned by the diagonal, in a fixed
//! order: the same bits on any machine and thread count.

use super::basis::ClusterBasis;
use rayon::prelude::*;

/// Conjugate-gradient steps. On crane at its rate-controlled settings, in the edge metric: 5
/// steps took 9.9% off the stream at the same STED, 10 took 10.7%, 20 and 40 11.0%, before
/// the preconditioner. With it, on crane's plain PCA at its session-10 settings: 10 steps
/// take 7.56% off (7.41% without it; 8 steps 7.43%, 20 without it 7.70%).
pub const FIT_ITERATIONS: usize = 10;

/// Frames of trajectory space the operator holds at a time (a multiple of [`FRAMES`]).
const PASS_FRAMES: usize = 32;

/// Frames per task of Ê x.
const FRAMES: usize = 8;

/// Vertices whose Êᵀ z sums are taken together.
const GROUP: usize = 4;

/// Marks an entry of [`Operator`]'s `incident` whose vertex is the edge's second end. Edge
/// indices stay below it: a cluster's edges are at most 3 per triangle, and the connectivity
/// encoder takes at most u32::MAX / 12 triangles.
const AT_B: u32 = 1 << 31;

/// An entry of [`Operator`]'s `incident`: the edge's index, and whether the vertex is the
/// edge's second end.
#[inline]
fn incident_edge(i: u32) -> (usize, bool) {
    ((i & !AT_B) as usize, i & AT_B != 0)
}

/// A cluster's n trajectories where the animation holds them: its vertices picked out of
/// frame-major positions (frame, vertex, coordinate) by index, not copied. A cluster's copy
/// was a buffer of its trajectories' size at pcow's rate-control peak (2.4 MB).
#[derive(Clone, Copy)]
pub struct ClusterFrames<'a> {
    positions: &'a [f32],
    /// 3 × the animation's vertex count: one frame's values.
    stride: usize,
    first: usize,
    frames: usize,
    /// The animation's index of each of the cluster's vertices.
    vertices: &'a [u32],
}

impl<'a> ClusterFrames<'a> {
    /// Frames `frames` of the vertices `vertices` in `positions`, frame-major over
    /// `vertex_count` vertices. Panics where those frames are not in `positions`.
    pub fn new(positions: &'a [f32], vertex_count: usize, frames: std::ops::Range<usize>, vertices: &'a [u32]) -> Self {
        let stride = 3 * vertex_count;
        assert!(frames.end * stride <= positions.len() && frames.start <= frames.end, "frames {frames:?} of {vertex_count} vertices");
        assert!(vertices.iter().all(|&v| (v as usize) < vertex_count), "a vertex beyond {vertex_count}");
        ClusterFrames { positions, stride, first: frames.start, frames: frames.len(), vertices }
    }

    /// All vertices' values in the cluster's frame `t`.
    #[inline]
    fn frame(&self, t: usize) -> &'a [f32] {
        let start = (self.first + t) * self.stride;
        &self.positions[start..start + self.stride]
    }

    /// The offset of the cluster's vertex `v` in a frame.
    #[inline]
    fn at(&self, v: usize) -> usize {
        3 * self.vertices[v] as usize
    }
}

/// The feature vectors (unquantised, n × N row-major) of a cluster's n trajectories `frames`
/// in `basis` (of 3 × their frames' samples), fitted to `edges` (pairs of the cluster's vertex
/// indices) with weight `weight` (λ ≥ 0). Weight 0 or no edges gives the orthogonal
/// projections.
///
/// One cluster at a time, parallel inside. Frame by frame, so that each frame's edges are
/// summed on their own; no buffer of the trajectories' size (the operator holds a few frames of
/// trajectory space at a time).
pub fn fit_features(frames: ClusterFrames, edges: &[(u32, u32)], basis: &ClusterBasis, weight: f64) -> Vec<f64> {
    let dim = 3 * frames.frames;
    let n = if dim == 0 { 0 } else { frames.vertices.len() };
    let nb = basis.projector.nrows();
    let mut coefficients = vec![0f64; n * nb];
    if nb == 0 || n == 0 {
        return coefficients; // n is 0 for dim 0 too, which chunks of dim could not take
    }
    // Each coefficient summed over d in order, as the encoder's own projection sums it (the
    // same bits), but all N of a vertex side by side: the projector's columns are contiguous.
    let projector = basis.projector.as_slice();
    coefficients.par_chunks_mut(nb).enumerate().for_each(|(v, c)| {
        let at = frames.at(v);
        for (d, m) in basis.mean.iter().enumerate() {
            let centred = frames.frame(d / 3)[at + d % 3] as f64 - m;
            for (c, p) in c.iter_mut().zip(&projector[d * nb..(d + 1) * nb]) {
                *c += p * centred;
            }
        }
    });
    if weight == 0.0 || edges.is_empty() {
        return coefficients;
    }
    let op = Operator::new(frames, edges, basis);
    let mean_weight = op.mean_weight();
    if !(mean_weight > 0.0 && mean_weight.is_finite()) {
        return coefficients;
    }
    let scale = weight / mean_weight;
    // b = scale · Bᵀ W r, r the orthogonal projection's residuals; A(x) = x + scale · Bᵀ W B x,
    // in the coefficients (n × N), the edge term through trajectory space (Ê x, then back by
    // Êᵀ). The trajectory-space values are f32: with f64 buffers (and stored per-edge factors)
    // crane's rate control peaked at 70 MiB, with these at 64. Their kernels compute in f32 too
    // (twice the lanes, and the edges' 1 / l³ without f64's square root and division: crane's
    // fit 2.3–3.8 → 1.3–1.5 s); the coefficients and the conjugate gradients stay f64.
    let mut pass = Pass::new(n, nb, dim / 3);
    let mut r = vec![0f64; n * nb];
    op.apply(&coefficients, &mut r, true, &mut pass);
    r.iter_mut().for_each(|b| *b *= scale);
    // Jacobi preconditioning: A's diagonal varies with each vertex's edges (their weights
    // 1 / l and their number).
    let inverse_diagonal: Vec<f64> = op.edge_diagonal().iter().map(|&d| 1.0 / (1.0 + scale * d)).collect();
    let mut x = vec![0f64; n * nb];
    let mut s: Vec<f64> = r.iter().zip(&inverse_diagonal).map(|(r, m)| r * m).collect();
    let mut p = s.clone();
    let mut ap = vec![0f64; n * nb];
    let mut rs = dot(&r, &s);
    for _ in 0..FIT_ITERATIONS {
        if !(rs > 0.0 && rs.is_finite()) {
            break;
        }
        op.apply(&p, &mut ap, false, &mut pass);
        for (a, &q) in ap.iter_mut().zip(&p) {
            *a = q + scale * *a;
        }
        let pap = dot(&p, &ap);
        if !(pap > 0.0 && pap.is_finite()) {
            break;
        }
        let alpha = rs / pap;
        for ((x, r), (&p, &a)) in x.iter_mut().zip(r.iter_mut()).zip(p.iter().zip(&ap)) {
            *x += alpha * p;
            *r -= alpha * a;
        }
        for ((s, &r), &m) in s.iter_mut().zip(&r).zip(&inverse_diagonal) {
            *s = r * m;
        }
        let next = dot(&r, &s);
        let beta = next / rs;
        rs = next;
        for (p, &s) in p.iter_mut().zip(&s) {
            *p = s + beta * *p;
        }
    }
    for (c, d) in coefficients.iter_mut().zip(&x) {
        *c += d;
    }
    coefficients
}

/// The basis as rows (D × N row-major, f32): sample d of every vector together.
fn rows_of(basis: &ClusterBasis, dim: usize, nb: usize) -> Vec<f32> {
    let columns = basis.basis.as_slice();
    (0..dim).flat_map(|d| (0..nb).map(move |j| columns[j * dim + d] as f32)).collect()
}

/// Bᵀ W B and the projections between coefficients and trajectory space, for one cluster.
struct Operator<'a> {
    /// The original trajectories.
    frames: ClusterFrames<'a>,
    dim: usize,
    n: usize,
    nb: usize,
    edges: &'a [(u32, u32)],
    /// The edges' ends as offsets in a frame of `frames` (3 × the animation's vertex index).
    ends: Vec<(usize, usize)>,
    /// Each edge's 1 / l³ in each frame (frame-major; NaN where [`inverse_cube`] has none):
    /// computed once, not in every step (their square roots and divisions were a tenth of
    /// horse-gallop's rate control). One f32 per edge and frame: the fit's largest buffer,
    /// about the size of the cluster's trajectories.
    inverse_cubes: Vec<f32>,
    /// Each vertex's edges in edge order (`incident[starts[v]..starts[v + 1]]`), the edge's
    /// index with [`AT_B`] set where v is its second end.
    starts: Vec<usize>,
    incident: Vec<u32>,
    rows_of_basis: Vec<f32>,
    /// The basis vectors (D × N column-major, as `ClusterBasis::basis`), in f32.
    columns: Vec<f32>,
    mean: &'a [f64],
}

/// The operator's trajectory-space buffers for [`PASS_FRAMES`] frames and its sums, made once
/// per fit (fresh buffers in every step were a page fault per page).
struct Pass {
    y: Vec<f32>,
    z: Vec<f32>,
    sums: Vec<f32>,
}

impl Pass {
    fn new(n: usize, nb: usize, frames: usize) -> Self {
        let size = 3 * n * PASS_FRAMES.min(frames);
        Pass { y: vec![0.0; size], z: vec![0.0; size], sums: vec![0.0; n * nb] }
    }
}

impl<'a> Operator<'a> {
    fn new(frames: ClusterFrames<'a>, edges: &'a [(u32, u32)], basis: &'a ClusterBasis) -> Self {
        let (n, dim) = (frames.vertices.len(), 3 * frames.frames);
        let nb = basis.projector.nrows();
        let ends: Vec<(usize, usize)> = edges.iter().map(|&(a, b)| (frames.at(a as usize), frames.at(b as usize))).collect();
        let mut inverse_cubes = vec![0f32; edges.len() * (dim / 3)];
        inverse_cubes.par_chunks_mut(edges.len().max(1)).enumerate().for_each(|(t, out)| {
            let frame = frames.frame(t);
            for (f, &(a, b)) in out.iter_mut().zip(&ends) {
                let d = [frame[a] - frame[b], frame[a + 1] - frame[b + 1], frame[a + 2] - frame[b + 2]];
                *f = inverse_cube(d).unwrap_or(f32::NAN);
            }
        });
        let columns = basis.basis.iter().map(|&e| e as f32).collect();
        let mut starts = vec![0usize; n + 1];
        for &(a, b) in edges {
            starts[a as usize + 1] += 1;
            starts[b as usize + 1] += 1;
        }
        for v in 0..n {
            starts[v + 1] += starts[v];
        }
        debug_assert!(edges.len() < AT_B as usize);
        let mut fill = starts.clone();
        let mut incident = vec![0u32; starts[n]];
        for (e, &(a, b)) in edges.iter().enumerate() {
            incident[fill[a as usize]] = e as u32;
            fill[a as usize] += 1;
            incident[fill[b as usize]] = e as u32 | AT_B;
            fill[b as usize] += 1;
        }
        let rows_of_basis = rows_of(basis, dim, nb);
        Operator { frames, dim, n, nb, edges, ends, inverse_cubes, starts, incident, rows_of_basis, columns, mean: &basis.mean }
    }

    #[inline]
    fn basis_row(&self, d: usize) -> &[f32] {
        &self.rows_of_basis[d * self.nb..(d + 1) * self.nb]
    }

    /// The edge vector d = p_a(t) − p_b(t) in the original and its squared length.
    #[inline]
    fn vector(&self, a: usize, b: usize, t: usize) -> ([f64; 3], f64) {
        let frame = self.frames.frame(t);
        let (pa, pb) = (&frame[a..], &frame[b..]);
        let d = [pa[0] as f64 - pb[0] as f64, pa[1] as f64 - pb[1] as f64, pa[2] as f64 - pb[2] as f64];
        (d, d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
    }

    /// w̄: the mean of 1 / l_et over edges and frames (0 for an edge of no length).
    fn mean_weight(&self) -> f64 {
        let frames = self.dim / 3;
        let per_frame: Vec<f64> = (0..frames)
            .into_par_iter()
            .map(|t| {
                let mut sum = 0f64;
                for &(a, b) in &self.ends {
                    let (_, l2) = self.vector(a, b, t);
                    if l2 > 0.0 {
                        sum += 1.0 / l2.sqrt();
                    }
                }
                sum
            })
            .collect();
        per_frame.iter().sum::<f64>() / (self.edges.len() * frames) as f64
    }

    /// The diagonal of Bᵀ W B (n × N): for vertex v and vector j, Σ_t ê_tjᵀ M_vt ê_tj with
    /// M_vt = Σ over v's edges of d dᵀ / l³, and ê_tj vector j's 3 samples at frame t.
    fn edge_diagonal(&self) -> Vec<f64> {
        let (n, nb) = (self.n, self.nb);
        let edges = self.edges.len();
        let mut diagonal = vec![0f64; n * nb];
        diagonal.par_chunks_mut(nb).enumerate().for_each(|(v, out)| {
            let mut sums = vec![0f32; nb];
            let at = self.frames.at(v);
            for t in 0..self.dim / 3 {
                let frame = self.frames.frame(t);
                let factors = &self.inverse_cubes[t * edges..(t + 1) * edges];
                let p = &frame[at..at + 3];
                let mut m = [0f32; 6];
                for &i in &self.incident[self.starts[v]..self.starts[v + 1]] {
                    let (e, at_b) = incident_edge(i);
                    let (pa, pb) = self.ends[e];
                    let o = if at_b { pa } else { pb }; // the other end
                    let q = &frame[o..o + 3];
                    let d = [p[0] - q[0], p[1] - q[1], p[2] - q[2]];
                    // The table's 1 / l³, of ±d: the same bits (a negation is exact).
                    let f = factors[e];
                    if f.is_nan() {
                        continue;
                    }
                    let fd = [f * d[0], f * d[1], f * d[2]];
                    m[0] += fd[0] * d[0];
                    m[1] += 2.0 * fd[0] * d[1];
                    m[2] += 2.0 * fd[0] * d[2];
                    m[3] += fd[1] * d[1];
                    m[4] += 2.0 * fd[1] * d[2];
                    m[5] += fd[2] * d[2];
                }
                let (e0, e1, e2) = (self.basis_row(3 * t), self.basis_row(3 * t + 1), self.basis_row(3 * t + 2));
                for ((o, &x), (&y, &z)) in sums.iter_mut().zip(e0).zip(e1.iter().zip(e2)) {
                    *o += m[0] * x * x + m[3] * y * y + m[5] * z * z + m[1] * x * y + m[2] * x * z + m[4] * y * z;
                }
            }
            for (o, s) in out.iter_mut().zip(&sums) {
                *o = *s as f64;
            }
        });
        diagonal
    }

    /// out = Êᵀ Bᵀ W B Ê x (x, out: n × N), or with `residual` Êᵀ Bᵀ W B r with r the
    /// residual p − A − Ê x, through trajectory space [`PASS_FRAMES`] frames at a time: Ê x
    /// for those frames, the edges, then Êᵀ's terms for them added to each vertex's sums. The
    /// sums run over d in order across the passes, as one pass over all frames would: the
    /// same bits, for buffers of a few frames instead of two of the trajectories' size (pcow's
    /// largest cluster: 2 × 2.4 MB).
    fn apply(&self, x: &[f64], out: &mut [f64], residual: bool, pass: &mut Pass) {
        const BLOCK: usize = 32;
        let (n, nb, frames) = (self.n, self.nb, self.dim / 3);
        let sums = &mut pass.sums;
        sums.iter_mut().for_each(|s| *s = 0.0);
        for first in (0..frames).step_by(PASS_FRAMES) {
            let count = PASS_FRAMES.min(frames - first);
            let (y, z) = (&mut pass.y[..3 * n * count], &mut pass.z[..3 * n * count]);
            self.to_trajectories(x, y, first, residual);
            self.edges_into(y, z, first);
            // Êᵀ z: a block of vertices at a time; for each vertex its z over the pass's samples
            // side by side, then its sums a tile at a time held in registers over those samples
            // (each sum still taken over the samples in order, as one sample at a time over
            // all the sums took it), four vertices together: each sum is a chain of additions,
            // and one vertex's tile alone left the adder waiting on them.
            let d0 = 3 * first;
            sums.par_chunks_mut(BLOCK * nb).enumerate().for_each(|(block, sums)| {
                let v0 = block * BLOCK;
                for (g, c) in sums.chunks_mut(GROUP * nb).enumerate() {
                    let v = v0 + g * GROUP;
                    if c.len() == GROUP * nb {
                        self.add_group::<GROUP>(c, z, v, count, d0);
                    } else {
                        for (i, c) in c.chunks_exact_mut(nb).enumerate() {
                            self.add_group::<1>(c, z, v + i, count, d0);
                        }
                    }
                }
            });
        }
        for (o, s) in out.iter_mut().zip(sums.iter()) {
            *o = *s as f64;
        }
    }

    /// The sums of G vertices from `v` on (`c`: G × N) plus Êᵀ z over the pass's `count`
    /// frames from sample `d0`: each vertex's z over those samples gathered, then the sums
    /// 8, 4, then 1 at a time.
    #[inline]
    fn add_group<const G: usize>(&self, c: &mut [f32], z: &[f32], v: usize, count: usize, d0: usize) {
        let (n, nb) = (self.n, self.nb);
        let mut zs = [[0f32; 3 * PASS_FRAMES]; G];
        for (g, zs) in zs.iter_mut().enumerate() {
            for (t, zt) in zs[..3 * count].chunks_exact_mut(3).enumerate() {
                zt.copy_from_slice(&z[(t * n + v + g) * 3..(t * n + v + g) * 3 + 3]);
            }
        }
        let mut j0 = 0;
        while j0 + 8 <= nb {
            self.add_tile::<G, 8>(c, &zs, 3 * count, d0, j0);
            j0 += 8;
        }
        if j0 + 4 <= nb {
            self.add_tile::<G, 4>(c, &zs, 3 * count, d0, j0);
            j0 += 4;
        }
        while j0 < nb {
            self.add_tile::<G, 1>(c, &zs, 3 * count, d0, j0);
            j0 += 1;
        }
    }

    /// For each of G vertices (sums `c[g N..]`, samples `zs[g]`): c[l] += Σ_d Ê[d][j0 + l] ·
    /// zs[d − d0] over the samples d0, d0 + 1, … (`len` of them), in that order, the G × W
    /// sums in registers.
    #[inline]
    fn add_tile<const G: usize, const W: usize>(&self, c: &mut [f32], zs: &[[f32; 3 * PASS_FRAMES]; G], len: usize, d0: usize, j0: usize) {
        let nb = self.nb;
        let mut acc = [[0f32; W]; G];
        for (g, acc) in acc.iter_mut().enumerate() {
            acc.copy_from_slice(&c[g * nb + j0..g * nb + j0 + W]);
        }
        for s in 0..len {
            let e: &[f32; W] = self.basis_row(d0 + s)[j0..j0 + W].try_into().expect("a tile");
            for (acc, zs) in acc.iter_mut().zip(zs) {
                let zv = zs[s];
                for l in 0..W {
                    acc[l] += e[l] * zv;
                }
            }
        }
        for (g, acc) in acc.iter().enumerate() {
            c[g * nb + j0..g * nb + j0 + W].copy_from_slice(acc);
        }
    }

    /// z = Bᵀ W B y in trajectory space for the frames from `first` on (y, z frame-major,
    /// as many frames as they hold): for each frame and edge, the along-edge part of y_a − y_b,
    /// weighted by 1 / l, back onto both ends along the edge: (d·Δy) d / l³. Each edge's term
    /// first, then each vertex's sum over its edges in edge order: the sums a scatter over the
    /// edges would take, in the same order (the same bits), without its chains of stores and
    /// loads to the same vertex.
    fn edges_into(&self, y: &[f32], z: &mut [f32], first: usize) {
        let n = self.n;
        let edges = self.edges.len();
        z.par_chunks_mut(3 * n).zip(y.par_chunks(3 * n)).enumerate().for_each_init(
            || vec![[0f32; 3]; edges],
            |terms, (t, (zf, yf))| {
                let frame = self.frames.frame(first + t);
                let factors = &self.inverse_cubes[(first + t) * edges..(first + t + 1) * edges];
                for ((term, (&(a, b), &(pa, pb))), &f) in terms.iter_mut().zip(self.edges.iter().zip(&self.ends)).zip(factors) {
                    if f.is_nan() {
                        // Adding 0 leaves a sum as it is: no sum here is ever −0 (they start
                        // at +0, and x + (−x) is +0).
                        *term = [0.0; 3];
                        continue;
                    }
                    let (a, b) = (3 * a as usize, 3 * b as usize);
                    let d = [frame[pa] - frame[pb], frame[pa + 1] - frame[pb + 1], frame[pa + 2] - frame[pb + 2]];
                    let dy = [yf[a] - yf[b], yf[a + 1] - yf[b + 1], yf[a + 2] - yf[b + 2]];
                    let g = (d[0] * dy[0] + d[1] * dy[1] + d[2] * dy[2]) * f;
                    *term = [g * d[0], g * d[1], g * d[2]];
                }
                for (v, zv) in zf.chunks_exact_mut(3).enumerate() {
                    let mut sum = [0f32; 3];
                    for &i in &self.incident[self.starts[v]..self.starts[v + 1]] {
                        let (e, at_b) = incident_edge(i);
                        let term = &terms[e];
                        if at_b {
                            sum = [sum[0] - term[0], sum[1] - term[1], sum[2] - term[2]];
                        } else {
                            sum = [sum[0] + term[0], sum[1] + term[1], sum[2] + term[2]];
                        }
                    }
                    zv.copy_from_slice(&sum);
                }
            },
        );
    }

    /// y_v = Ê x_v for every vertex (x: n × N; y frame-major, the frames from `first` on), or
    /// with `residual` the residual p_v − A − Ê x_v. [`FRAMES`] frames per task: for each
    /// vertex, its N coefficients times the basis columns' samples of those frames
    /// (contiguous).
    fn to_trajectories(&self, x: &[f64], y: &mut [f32], first: usize, residual: bool) {
        let (n, nb, dim) = (self.n, self.nb, self.dim);
        y.par_chunks_mut(3 * n * FRAMES).enumerate().for_each(|(chunk, out)| {
            let start = 3 * (first + chunk * FRAMES);
            let dims = out.len() / n;
            let mut sums = [0f32; 3 * FRAMES];
            for v in 0..n {
                let coefficients = &x[v * nb..(v + 1) * nb];
                if dims == 3 * FRAMES {
                    // A whole task's frames: sums of a length known here, which stay in
                    // registers across the N columns (the same operations in the same order).
                    let mut s = [0f32; 3 * FRAMES];
                    for (j, &c) in coefficients.iter().enumerate() {
                        let c = c as f32;
                        let e: &[f32; 3 * FRAMES] = self.columns[j * dim + start..j * dim + start + dims].try_into().expect("a task's samples");
                        for k in 0..3 * FRAMES {
                            s[k] += c * e[k];
                        }
                    }
                    sums = s;
                } else {
                    let s = &mut sums[..dims];
                    s.iter_mut().for_each(|s| *s = 0.0);
                    for (j, &c) in coefficients.iter().enumerate() {
                        let c = c as f32;
                        for (s, e) in s.iter_mut().zip(&self.columns[j * dim + start..j * dim + start + dims]) {
                            *s += c * e;
                        }
                    }
                }
                let s = &sums[..dims];
                let at = self.frames.at(v);
                for (dd, &s) in s.iter().enumerate() {
                    let i = ((dd / 3) * n + v) * 3 + dd % 3;
                    out[i] = if residual {
                        let p = self.frames.frame(start / 3 + dd / 3)[at + dd % 3];
                        (p as f64 - self.mean[start + dd] - s as f64) as f32
                    } else {
                        s
                    };
                }
            }
        });
    }
}

/// 1 / l³ of an edge vector d, or none where that is not finite (no length, or so short
/// that l³ leaves f32's range).
#[inline]
fn inverse_cube(d: [f32; 3]) -> Option<f32> {
    let l2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
    let f = 1.0 / (l2 * l2.sqrt());
    f.is_finite().then_some(f)
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::DMatrix;

    /// An orthonormal basis (D × N) from a fixed pseudo-random matrix, with its projector.
    fn basis(dim: usize, nb: usize, seed: u64) -> ClusterBasis {
        let mut s = seed;
        let mut next = move || {
            s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            ((s >> 11) as f64 / (1u64 << 53) as f64) - 0.5
        };
        let m = DMatrix::from_fn(dim, nb, |_, _| next());
        let q = m.qr().q();
        let basis = q.columns(0, nb).into_owned();
        let projector = basis.transpose();
        ClusterBasis { mean: vec![0.0; dim], basis, projector }
    }

    /// A strip of 2 × `len` vertices (triangles between the rows) moving over `frames` frames,
    /// with a wobble that no 2-vector basis holds.
    fn strip(len: usize, frames: usize) -> (Vec<f32>, Vec<(u32, u32)>) {
        let dim = 3 * frames;
        let mut rows = vec![0f32; 2 * len * dim];
        for v in 0..2 * len {
            let (i, side) = ((v / 2) as f32, (v % 2) as f32);
            for t in 0..frames {
                let phase = t as f32 * 0.3;
                let p = [i + 0.1 * (phase + i).sin(), side + 0.05 * (2.0 * phase * (1.0 + side)).cos(), 0.2 * (i * 0.7 + phase).sin() * side];
                rows[v * dim + 3 * t..v * dim + 3 * t + 3].copy_from_slice(&p);
            }
        }
        let mut edges = Vec::new();
        for i in 0..len as u32 {
            edges.push((2 * i, 2 * i + 1));
            if i + 1 < len as u32 {
                edges.extend([(2 * i, 2 * i + 2), (2 * i + 1, 2 * i + 3), (2 * i + 1, 2 * i + 2)]);
            }
        }
        (rows, edges)
    }

    /// Vertex-major rows (n × dim) frame-major, as an animation holds them.
    fn frame_major(rows: &[f32], dim: usize) -> Vec<f32> {
        let n = rows.len() / dim;
        (0..dim / 3).flat_map(|t| (0..n).flat_map(move |v| (0..3).map(move |k| rows[v * dim + 3 * t + k]))).collect()
    }

    /// The fit of vertex-major rows as the whole of a frame-major animation.
    fn fit(rows: &[f32], dim: usize, edges: &[(u32, u32)], b: &ClusterBasis, weight: f64) -> Vec<f64> {
        let n = rows.len().checked_div(dim).unwrap_or(0);
        let positions = frame_major(rows, dim);
        let vertices: Vec<u32> = (0..n as u32).collect();
        fit_features(ClusterFrames::new(&positions, n, 0..dim / 3, &vertices), edges, b, weight)
    }

    /// Σ w (u · (error_a − error_b))² over edges and frames, and Σ |error|², of coefficients c.
    fn errors(rows: &[f32], dim: usize, edges: &[(u32, u32)], b: &ClusterBasis, c: &[f64]) -> (f64, f64) {
        let nb = b.projector.nrows();
        let n = rows.len() / dim;
        let mut err = vec![0f64; n * dim];
        for v in 0..n {
            for d in 0..dim {
                let rec: f64 = (0..nb).map(|j| c[v * nb + j] * b.basis[(d, j)]).sum::<f64>() + b.mean[d];
                err[v * dim + d] = rec - rows[v * dim + d] as f64;
            }
        }
        let mut along = 0.0;
        for &(a, bb) in edges {
            for t in 0..dim / 3 {
                let (pa, pb) = (&rows[a as usize * dim + 3 * t..], &rows[bb as usize * dim + 3 * t..]);
                let d: Vec<f64> = (0..3).map(|k| pa[k] as f64 - pb[k] as f64).collect();
                let l2: f64 = d.iter().map(|x| x * x).sum();
                let s: f64 = (0..3).map(|k| d[k] * (err[a as usize * dim + 3 * t + k] - err[bb as usize * dim + 3 * t + k])).sum();
                along += s * s / (l2 * l2.sqrt());
            }
        }
        (along, err.iter().map(|x| x * x).sum())
    }

    #[test]
    fn the_fit_lowers_the_along_edge_error_for_a_little_vertex_error() {
        let frames = 12;
        let dim = 3 * frames;
        let (rows, edges) = strip(10, frames);
        let b = basis(dim, 4, 7);
        let plain = fit(&rows, dim, &edges, &b, 0.0);
        let fitted = fit(&rows, dim, &edges, &b, 10.0);
        let (along0, vertex0) = errors(&rows, dim, &edges, &b, &plain);
        let (along1, vertex1) = errors(&rows, dim, &edges, &b, &fitted);
        assert!(along1 < 0.9 * along0, "along-edge error {along1} against {along0}");
        // The orthogonal projection is the least vertex error: the fit pays some.
        assert!(vertex1 >= vertex0 && vertex1 < 1.5 * vertex0, "vertex error {vertex1} against {vertex0}");
        // A heavier weight goes further along the edges.
        let (along2, _) = errors(&rows, dim, &edges, &b, &fit(&rows, dim, &edges, &b, 100.0));
        assert!(along2 < along1, "{along2} against {along1}");
    }

    #[test]
    fn no_weight_or_no_edges_gives_the_orthogonal_projection() {
        let frames = 8;
        let dim = 3 * frames;
        let (rows, edges) = strip(6, frames);
        let b = basis(dim, 3, 3);
        let plain = fit(&rows, dim, &edges, &b, 0.0);
        assert_eq!(fit(&rows, dim, &[], &b, 10.0), plain);
        for v in 0..rows.len() / dim {
            for j in 0..3 {
                let c: f64 = (0..dim).map(|d| b.projector[(j, d)] * rows[v * dim + d] as f64).sum();
                assert_eq!(plain[v * 3 + j].to_bits(), c.to_bits());
            }
        }
        // Degenerate input: edges of no length, an empty basis, no rows.
        let still = vec![1f32; 2 * dim];
        assert_eq!(fit(&still, dim, &[(0, 1)], &b, 10.0), fit(&still, dim, &[(0, 1)], &b, 0.0));
        let empty = ClusterBasis { mean: vec![0.0; dim], basis: DMatrix::zeros(dim, 0), projector: DMatrix::zeros(0, dim) };
        assert!(fit(&rows, dim, &edges, &empty, 10.0).is_empty());
        assert!(fit(&[], dim, &[], &b, 10.0).is_empty());
        assert!(fit_features(ClusterFrames::new(&[], 0, 0..0, &[]), &[], &b, 10.0).is_empty());
    }

    #[test]
    fn the_operator_over_several_passes_is_the_dense_product() {
        // More frames than one pass holds, the last pass partial.
        let frames = 2 * PASS_FRAMES + 5;
        let dim = 3 * frames;
        let (rows, edges) = strip(5, frames);
        let n = rows.len() / dim;
        let b = basis(dim, 3, 11);
        let positions = frame_major(&rows, dim);
        let vertices: Vec<u32> = (0..n as u32).collect();
        let op = Operator::new(ClusterFrames::new(&positions, n, 0..frames, &vertices), &edges, &b);
        let mut pass = Pass::new(n, 3, frames);
        let x: Vec<f64> = (0..n * 3).map(|i| ((i * 7919) % 13) as f64 / 13.0 - 0.5).collect();
        for residual in [false, true] {
            let mut out = vec![0f64; n * 3];
            op.apply(&x, &mut out, residual, &mut pass);
            // Dense: y = Ê x (or p − A − Ê x), z = Σ_e (d·Δy) d / l³ on both ends, out = Êᵀ z.
            let y = |v: usize, d: usize| {
                let s: f64 = (0..3).map(|j| x[v * 3 + j] * b.basis[(d, j)]).sum();
                if residual { rows[v * dim + d] as f64 - b.mean[d] - s } else { s }
            };
            let mut z = vec![0f64; n * dim];
            for &(a, c) in &edges {
                let (a, c) = (a as usize, c as usize);
                for t in 0..frames {
                    let dv: Vec<f64> = (0..3).map(|k| rows[a * dim + 3 * t + k] as f64 - rows[c * dim + 3 * t + k] as f64).collect();
                    let l2: f64 = dv.iter().map(|q| q * q).sum();
                    let g: f64 = (0..3).map(|k| dv[k] * (y(a, 3 * t + k) - y(c, 3 * t + k))).sum::<f64>() / (l2 * l2.sqrt());
                    for k in 0..3 {
                        z[a * dim + 3 * t + k] += g * dv[k];
                        z[c * dim + 3 * t + k] -= g * dv[k];
                    }
                }
            }
            for v in 0..n {
                for j in 0..3 {
                    let want: f64 = (0..dim).map(|d| b.basis[(d, j)] * z[v * dim + d]).sum();
                    let got = out[v * 3 + j];
                    assert!((got - want).abs() <= 1e-3 * (1.0 + want.abs()), "vertex {v}, vector {j}, residual {residual}: {got} against {want}");
                }
            }
        }
    }

    #[test]
    fn the_operator_gives_the_bits_of_its_plain_loops() {
        // Sizes with every tail: vertex groups and blocks cut short, each tile width of the
        // vectors (13 = 8 + 4 + 1, 29 = 3 × 8 + 4 + 1), a pass cut short.
        for (len, nb) in [(5, 3), (19, 13), (40, 29)] {
            let frames = PASS_FRAMES + 11;
            let dim = 3 * frames;
            let (rows, edges) = strip(len, frames);
            let n = rows.len() / dim;
            let b = basis(dim, nb, 5);
            let positions = frame_major(&rows, dim);
            let vertices: Vec<u32> = (0..n as u32).collect();
            let op = Operator::new(ClusterFrames::new(&positions, n, 0..frames, &vertices), &edges, &b);
            let mut pass = Pass::new(n, nb, frames);
            let x: Vec<f64> = (0..n * nb).map(|i| ((i * 7919) % 23) as f64 / 23.0 - 0.5).collect();
            for residual in [false, true] {
                let mut out = vec![0f64; n * nb];
                op.apply(&x, &mut out, residual, &mut pass);
                // The same f32 operations one at a time: Ê x over j, the edges scattered onto
                // both ends in edge order, Êᵀ z over d.
                let mut y = vec![0f32; n * dim];
                for v in 0..n {
                    for d in 0..dim {
                        let mut s = 0f32;
                        for j in 0..nb {
                            s += x[v * nb + j] as f32 * op.columns[j * dim + d];
                        }
                        y[v * dim + d] = if residual { (rows[v * dim + d] as f64 - b.mean[d] - s as f64) as f32 } else { s };
                    }
                }
                let mut z = vec![0f32; n * dim];
                for t in 0..frames {
                    for (e, &(a, c)) in edges.iter().enumerate() {
                        let f = op.inverse_cubes[t * edges.len() + e];
                        if f.is_nan() {
                            continue;
                        }
                        let (a, c) = (a as usize * dim + 3 * t, c as usize * dim + 3 * t);
                        let p = |i: usize, k: usize| rows[i + k];
                        let dv = [p(a, 0) - p(c, 0), p(a, 1) - p(c, 1), p(a, 2) - p(c, 2)];
                        let g = (dv[0] * (y[a] - y[c]) + dv[1] * (y[a + 1] - y[c + 1]) + dv[2] * (y[a + 2] - y[c + 2])) * f;
                        for k in 0..3 {
                            z[a + k] += g * dv[k];
                            z[c + k] -= g * dv[k];
                        }
                    }
                }
                for v in 0..n {
                    for j in 0..nb {
                        let mut s = 0f32;
                        for d in 0..dim {
                            s += op.basis_row(d)[j] * z[v * dim + d];
                        }
                        assert_eq!(out[v * nb + j].to_bits(), (s as f64).to_bits(), "{n} vertices, {nb} vectors, vertex {v}, vector {j}, residual {residual}");
                    }
                }
            }
        }
    }

    #[test]
    fn a_cluster_picked_out_of_a_larger_animation_fits_as_its_own_copy() {
        // The cluster's 12 vertices scattered among 31, its frames after 3 others and before 2.
        let frames = PASS_FRAMES + 3;
        let dim = 3 * frames;
        let (rows, edges) = strip(6, frames);
        let n = rows.len() / dim;
        let b = basis(dim, 4, 5);
        let (total, before, after) = (31usize, 3usize, 2usize);
        let vertices: Vec<u32> = (0..n as u32).map(|v| (v * 7 + 4) % total as u32).collect();
        let mut positions = vec![-9f32; 3 * total * (before + frames + after)];
        for (v, &g) in vertices.iter().enumerate() {
            for t in 0..frames {
                let at = 3 * (total * (before + t) + g as usize);
                positions[at..at + 3].copy_from_slice(&rows[v * dim + 3 * t..v * dim + 3 * t + 3]);
            }
        }
        let picked = ClusterFrames::new(&positions, total, before..before + frames, &vertices);
        for weight in [0.0, 10.0] {
            let want = fit(&rows, dim, &edges, &b, weight);
            let got = fit_features(picked, &edges, &b, weight);
            assert_eq!(got.iter().map(|c| c.to_bits()).collect::<Vec<_>>(), want.iter().map(|c| c.to_bits()).collect::<Vec<_>>(), "weight {weight}");
        }
    }

    /// Not a test: the time of one cluster's fit of rate control's size (samba's clusters:
    /// about 1,000 vertices, 175 frames, 30 vectors), one thread and two, the best of five.
    #[test]
    #[ignore]
    fn timing() {
        let (len, frames, nb) = (500, 175, 30);
        let dim = 3 * frames;
        let (rows, edges) = strip(len, frames);
        let b = basis(dim, nb, 7);
        for threads in [1, 2] {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            let best = (0..5)
                .map(|_| {
                    let t = std::time::Instant::now();
                    std::hint::black_box(pool.install(|| fit(&rows, dim, &edges, &b, 10.0)));
                    t.elapsed()
                })
                .min()
                .unwrap();
            eprintln!("fit, {threads} thread(s): {best:?}");
        }
    }
}
