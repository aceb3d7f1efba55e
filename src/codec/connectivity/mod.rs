//! Edgebreaker (CLERS) connectivity coding.
//!
//! The encoder first makes the input manifold (`prepare`): degenerate and duplicated
//! triangles, and triangles that would make an edge non-manifold, go to an explicit
//! list of extra triangles; neighbours are flipped to a consistent orientation (one
//! flip bit per triangle keeps the input orientation); non-manifold vertices are split
//! into one copy per fan; every boundary loop is closed by a fan around a dummy vertex.
//! The closed manifold is then traversed by Edgebreaker (Rossignac 1999): one CLERS
//! symbol per triangle, plus `M` (merge with a stacked loop) for handles.
//!
//! The decoder runs forward and mirrors the encoder's active loops exactly (doubly
//! linked lists of vertex occurrences). Where the tip of an `S` lies on the current
//! loop is coded explicitly (direction and distance from the gate, usually short), and
//! so is the stacked loop and position of an `M`; this keeps the decoder single-pass,
//! valid for any genus, and cheap to check on corrupt input.
//!
//! Stream layout (all through the adaptive range coder): V, the `preserve_order` flag;
//! per component a flag, its first triangle's three vertices, then one symbol per
//! triangle (with the dummy flag of a C, the distance of an S, the loop and offset of
//! an M, the new vertex's order-map entry or copy flag, and the flip bit of each real
//! triangle); a closing flag; the count and indices of the extra triangles. Vertices in
//! no manifold triangle are implied (appended in increasing input order).
//!
//! The traversal fixes the vertex order of the stream: coded vertex `k` is the `k`-th
//! vertex the decoder meets (dummy vertices are not coded vertices); for each one the
//! decoder knows a geometry [`Predictor`].

mod decoder;
mod encoder;
mod models;
mod prepare;
mod shared;

pub use decoder::decode;
pub use encoder::{encode, Encoded};

/// Sentinel for "no vertex / not yet met".
pub(crate) const NONE: u32 = u32::MAX;

/// Largest vertex count the stream can describe (order-map residuals are `i32`).
pub const MAX_VERTEX_COUNT: usize = i32::MAX as usize;

/// How the geometry coder predicts a coded vertex from already decoded ones.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Predictor {
    /// Nothing decoded to predict from (first vertex of a component, isolated vertex).
    None,
    /// An already decoded neighbour (2nd and 3rd vertex of a component's first triangle,
    /// or a vertex whose gate touches a boundary).
    Neighbour(u32),
    /// Parallelogram rule (equation 2 of the paper): `c_pred = c_left + c_right - c_base`,
    /// `left, right` the gate edge and `base` the opposite vertex of the decoded triangle
    /// across the gate.
    Parallelogram { left: u32, right: u32, base: u32 },
    /// A split copy of an already decoded vertex (same input vertex): no geometry coded.
    CopyOf(u32),
}

/// The connectivity as the decoder reconstructs it (and the encoder returns).
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Connectivity {
    /// Vertex count V of the input mesh (coded vertices map onto `0..V`).
    pub vertex_count: usize,
    /// Whether the stream stores the input vertex order.
    pub preserve_order: bool,
    /// For each coded vertex (stream order), the input vertex it stands for. Without
    /// `preserve_order` these are the vertices' ranks in first-met order instead.
    /// Length = coded count ≥ V when non-manifold vertices were split.
    pub input_vertex: Vec<u32>,
    /// Predictors in stream order (same length as `input_vertex`).
    pub predictors: Vec<Predictor>,
    /// Triangles over coded vertex ids, in decoded order (manifold ones then extras).
    pub triangles: Vec<[u32; 3]>,
    /// How many leading entries of `triangles` came from the Edgebreaker traversal.
    pub manifold_triangle_count: usize,
}

impl Connectivity {
    /// Triangles over input vertex ids (through `input_vertex`).
    pub fn input_triangles(&self) -> Vec<[u32; 3]> {
        self.triangles.iter().map(|t| t.map(|c| self.input_vertex[c as usize])).collect()
    }

    /// Number of coded vertices (≥ V when vertices were split).
    pub fn coded_vertex_count(&self) -> usize {
        self.input_vertex.len()
    }
}

/// Caps the decoder checks before it allocates or loops.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Limits {
    pub max_vertices: u32,
    pub max_triangles: u32,
}

impl Default for Limits {
    fn default() -> Self {
        Limits { max_vertices: 1 << 24, max_triangles: 1 << 25 }
    }
}

/// What went wrong while coding connectivity.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum ConnectivityError {
    #[error("triangle {triangle} refers to vertex {vertex}, but there are only {vertices} vertices")]
    IndexOutOfRange { triangle: usize, vertex: u32, vertices: usize },
    #[error("{what} is {value}, above the limit of {limit}")]
    LimitExceeded { what: &'static str, value: u64, limit: u64 },
    #[error("connectivity stream ends early (while reading {0})")]
    Truncated(&'static str),
    #[error("corrupt connectivity stream: {0}")]
    Corrupt(String),
    #[error("internal error of the connectivity encoder: {0}")]
    Internal(String),
}

pub(crate) fn corrupt(msg: impl Into<String>) -> ConnectivityError {
    ConnectivityError::Corrupt(msg.into())
}
