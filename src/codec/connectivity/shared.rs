//! State that encoder and decoder build identically: the output [`Connectivity`], the
//! predictors, and the coding of each met vertex's input index (order map) or copy link.

use super::{corrupt, Connectivity, ConnectivityError, Predictor, NONE};
use crate::codec::entropy::{BitModel, IntModel, RangeDecoder, RangeEncoder, SymbolModel};

/// Builds the [`Connectivity`] over "traversal vertices" (every vertex met, dummies
/// included, numbered in meeting order) and maps them to coded vertex ids.
pub(crate) struct Builder {
    pub conn: Connectivity,
    /// Traversal vertex -> coded id (`NONE` for a dummy vertex).
    coded_of: Vec<u32>,
}

impl Builder {
    pub fn new(vertex_count: usize, preserve_order: bool) -> Self {
        Builder { conn: Connectivity { vertex_count, preserve_order, ..Default::default() }, coded_of: Vec::new() }
    }

    pub fn traversal_count(&self) -> usize {
        self.coded_of.len()
    }

    pub fn coded(&self, tv: u32) -> u32 {
        self.coded_of[tv as usize]
    }

    pub fn is_dummy(&self, tv: u32) -> bool {
        self.coded_of[tv as usize] == NONE
    }

    pub fn meet_dummy(&mut self) -> u32 {
        self.coded_of.push(NONE);
        (self.coded_of.len() - 1) as u32
    }

    /// A real vertex: `input` is what `input_vertex` records for it.
    pub fn meet_real(&mut self, input: u32, predictor: Predictor) -> u32 {
        let k = self.conn.input_vertex.len() as u32;
        self.conn.input_vertex.push(input);
        self.conn.predictors.push(predictor);
        self.coded_of.push(k);
        (self.coded_of.len() - 1) as u32
    }

    /// Predictor of a C tip entered through gate `a -> b` whose decoded triangle across
    /// the gate has opposite vertex `base` (all traversal vertices).
    pub fn tip_predictor(&self, a: u32, b: u32, base: u32) -> Predictor {
        let (ca, cb, cbase) = (self.coded(a), self.coded(b), self.coded(base));
        match (ca != NONE, cb != NONE) {
            (true, true) if cbase != NONE => Predictor::Parallelogram { left: ca, right: cb, base: cbase },
            (true, _) => Predictor::Neighbour(ca),
            (false, true) => Predictor::Neighbour(cb),
            (false, false) => Predictor::None,
        }
    }

    /// Records traversal triangle `(a, b, x)` unless it closes a boundary (has a dummy).
    /// Returns whether it is real.
    pub fn is_real(&self, a: u32, b: u32, x: u32) -> bool {
        !(self.is_dummy(a) || self.is_dummy(b) || self.is_dummy(x))
    }

    pub fn push_triangle(&mut self, a: u32, b: u32, x: u32, flipped: bool) {
        let (ca, cb, cx) = (self.coded(a), self.coded(b), self.coded(x));
        self.conn.triangles.push(if flipped { [ca, cx, cb] } else { [ca, cb, cx] });
    }
}

/// Codes, for each met real vertex, its input index (with `preserve_order`) or
/// whether it is a split copy of an earlier coded vertex (without).
pub(crate) struct VertexInfo {
    preserve: bool,
    vertex_count: u32,
    /// preserve: input vertex -> first coded id; otherwise rank -> first coded id.
    first_coded: Vec<u32>,
    /// Encoder without preserve: input vertex -> first coded id.
    encoder_first: Vec<u32>,
    next_unused: u32,
    prev_mode: usize,
    mode: Vec<SymbolModel>,
    delta: Vec<IntModel>,
    copy_flag: BitModel,
    copy_dist: IntModel,
}

/// Order-map modes: exactly the smallest unused index, or a residual from one of the
/// references of [`VertexInfo::references`].
const MODE_NEXT: u32 = 0;
const MODE_BITS: u32 = 2;
const MODES: usize = 1 << MODE_BITS;

impl VertexInfo {
    pub fn new(vertex_count: u32, preserve: bool, encoder: bool) -> Self {
        VertexInfo {
            preserve,
            vertex_count,
            first_coded: if preserve { vec![NONE; vertex_count as usize] } else { Vec::new() },
            encoder_first: if encoder && !preserve { vec![NONE; vertex_count as usize] } else { Vec::new() },
            next_unused: 0,
            prev_mode: 0,
            mode: vec![SymbolModel::new(MODE_BITS); MODES],
            delta: vec![IntModel::new(); MODES],
            copy_flag: BitModel::default(),
            copy_dist: IntModel::new(),
        }
    }

    /// Where a vertex's input index is likely near: the smallest unused index (sequential
    /// orders) and the two gate neighbours' (spatially coherent orders). Tried and not
    /// kept: one past the previous vertex's, one past the largest (no gain on the data).
    fn references(&self, conn: &Connectivity, refs: [u32; 2]) -> [Option<i64>; MODES] {
        let r = |c: u32| (c != NONE).then(|| i64::from(conn.input_vertex[c as usize]));
        [None, Some(i64::from(self.next_unused)), r(refs[0]), r(refs[1])]
    }

    fn mark_used(&mut self, u: u32, k: u32) {
        self.first_coded[u as usize] = k;
        while self.next_unused < self.vertex_count && self.first_coded[self.next_unused as usize] != NONE {
            self.next_unused += 1;
        }
    }

    /// Codes the vertex of input index `input` about to become coded vertex `k`;
    /// `refs` are coded ids of decoded neighbours (or `NONE`). Returns the value for
    /// `input_vertex` and the coded id it copies, if it is a split copy.
    pub fn encode(
        &mut self,
        enc: &mut RangeEncoder,
        conn: &Connectivity,
        input: u32,
        k: u32,
        refs: [u32; 2],
    ) -> (u32, Option<u32>) {
        if self.preserve {
            let first = self.first_coded[input as usize];
            let mut best = (MODE_NEXT, 0i64);
            if !(first == NONE && input == self.next_unused) {
                let references = self.references(conn, refs);
                best = (1, i64::MAX);
                for (m, r) in references.iter().enumerate().skip(1) {
                    if let Some(r) = r {
                        let d = i64::from(input) - r;
                        if d.abs() < best.1.abs() {
                            best = (m as u32, d);
                        }
                    }
                }
            }
            self.mode[self.prev_mode].encode(enc, best.0);
            self.prev_mode = best.0 as usize;
            if best.0 != MODE_NEXT {
                // |d| < V <= i32::MAX, checked by the encoder's entry point.
                self.delta[best.0 as usize].encode_signed(enc, best.1 as i32);
            }
            if first == NONE {
                self.mark_used(input, k);
                (input, None)
            } else {
                (input, Some(first))
            }
        } else {
            let first = self.encoder_first[input as usize];
            enc.encode_bit(&mut self.copy_flag, first != NONE);
            if first != NONE {
                self.copy_dist.encode_unsigned(enc, k - 1 - first);
                (conn.input_vertex[first as usize], Some(first))
            } else {
                self.encoder_first[input as usize] = k;
                let rank = self.first_coded.len() as u32;
                self.first_coded.push(k);
                (rank, None)
            }
        }
    }

    /// Mirror of [`VertexInfo::encode`].
    pub fn decode(
        &mut self,
        dec: &mut RangeDecoder,
        conn: &Connectivity,
        k: u32,
        refs: [u32; 2],
    ) -> Result<(u32, Option<u32>), ConnectivityError> {
        if self.preserve {
            let mode = self.mode[self.prev_mode].decode(dec);
            self.prev_mode = mode as usize;
            let u = if mode == MODE_NEXT {
                i64::from(self.next_unused)
            } else {
                let d = self.delta[mode as usize]
                    .decode_signed(dec)
                    .ok_or_else(|| corrupt("order-map residual out of range"))?;
                let r = self.references(conn, refs)[mode as usize]
                    .ok_or_else(|| corrupt("order-map residual refers to a missing neighbour"))?;
                r + i64::from(d)
            };
            if u < 0 || u >= i64::from(self.vertex_count) {
                return Err(corrupt(format!("input vertex {u} out of range 0..{}", self.vertex_count)));
            }
            let u = u as u32;
            let first = self.first_coded[u as usize];
            if first == NONE {
                self.mark_used(u, k);
                Ok((u, None))
            } else {
                Ok((u, Some(first)))
            }
        } else if dec.decode_bit(&mut self.copy_flag) {
            let dist = self.copy_dist.decode_unsigned(dec).ok_or_else(|| corrupt("copy distance out of range"))?;
            if dist >= k {
                return Err(corrupt(format!("vertex {k} copies vertex {k}-1-{dist}, before the first")));
            }
            let rank = conn.input_vertex[(k - 1 - dist) as usize];
            Ok((rank, Some(self.first_coded[rank as usize])))
        } else {
            let rank = self.first_coded.len() as u32;
            if rank >= self.vertex_count {
                return Err(corrupt(format!("more than V = {} distinct vertices", self.vertex_count)));
            }
            self.first_coded.push(k);
            Ok((rank, None))
        }
    }

    /// Input values of the vertices no triangle reached (appended in increasing order).
    /// With `preserve_order` these are the unused input indices; otherwise fresh ranks.
    pub fn unmet(&self) -> Vec<u32> {
        if self.preserve {
            (self.next_unused..self.vertex_count).filter(|&u| self.first_coded[u as usize] == NONE).collect()
        } else {
            (self.first_coded.len() as u32..self.vertex_count).collect()
        }
    }

    /// Encoder without preserve: input vertices no triangle reached, increasing.
    pub fn unmet_inputs(&self) -> Vec<u32> {
        (0..self.vertex_count).filter(|&u| self.encoder_first[u as usize] == NONE).collect()
    }
}
