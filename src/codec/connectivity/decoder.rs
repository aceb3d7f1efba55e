//! Edgebreaker decoder: replays the encoder's active loops symbol by symbol.

use super::models::{Models, SYM_C, SYM_E, SYM_L, SYM_M, SYM_R, SYM_S};
use super::shared::{Builder, VertexInfo};
use super::{corrupt, Connectivity, ConnectivityError, Limits, Predictor, MAX_VERTEX_COUNT, NONE};
use crate::codec::entropy::RangeDecoder;

#[derive(Clone, Copy)]
struct Node {
    v: u32,
    base: u32,
    next: u32,
    prev: u32,
}

#[derive(Clone, Copy)]
struct LoopRef {
    gate: u32,
    len: u32,
}

struct Decoder<'a, 'b> {
    dec: &'a mut RangeDecoder<'b>,
    models: Models,
    builder: Builder,
    info: VertexInfo,
    nodes: Vec<Node>,
    /// Caps derived from [`Limits`].
    max_real_triangles: u64,
    max_traversal_triangles: u64,
    max_coded_vertices: u64,
    traversal_triangles: u64,
}

fn limit(what: &'static str, value: u64, limit: u64) -> Result<(), ConnectivityError> {
    if value > limit {
        Err(ConnectivityError::LimitExceeded { what, value, limit })
    } else {
        Ok(())
    }
}

/// Decodes a connectivity block written by [`super::encode`].
///
/// Safe on arbitrary bytes: counts are checked against `limits`, every symbol against
/// the loop it acts on, and reading past the end of the input is an error. So a
/// truncated stream either fails or, when only unread flush bytes were cut, decodes to
/// exactly the full result.
pub fn decode(dec: &mut RangeDecoder, limits: &Limits) -> Result<Connectivity, ConnectivityError> {
    let mut models = Models::new();
    let v = models.header.decode_unsigned(dec).ok_or_else(|| corrupt("vertex count out of range"))?;
    if dec.overrun() {
        return Err(ConnectivityError::Truncated("header"));
    }
    limit("vertex count", u64::from(v), u64::from(limits.max_vertices).min(MAX_VERTEX_COUNT as u64))?;
    let preserve = dec.decode_bit(&mut models.preserve);
    let max_t = u64::from(limits.max_triangles);
    let mut d = Decoder {
        dec,
        models,
        builder: Builder::new(v as usize, preserve),
        info: VertexInfo::new(v, preserve, false),
        nodes: Vec::new(),
        max_real_triangles: max_t,
        // Boundary fans add at most one triangle per real triangle edge.
        max_traversal_triangles: 4 * max_t,
        // Split copies: at most one extra vertex per triangle corner.
        max_coded_vertices: u64::from(v) + 3 * max_t,
        traversal_triangles: 0,
    };
    loop {
        let more = d.dec.decode_bit(&mut d.models.component);
        if d.dec.overrun() {
            return Err(ConnectivityError::Truncated("component flag"));
        }
        if !more {
            break;
        }
        d.component()?;
    }
    d.builder.conn.manifold_triangle_count = d.builder.conn.triangles.len();
    for value in d.info.unmet() {
        d.builder.meet_real(value, Predictor::None);
    }

    let count =
        d.models.extra_count.decode_unsigned(d.dec).ok_or_else(|| corrupt("extra triangle count out of range"))?;
    if d.dec.overrun() {
        return Err(ConnectivityError::Truncated("extra triangle count"));
    }
    let total = d.builder.conn.triangles.len() as u64 + u64::from(count);
    limit("triangle count", total, d.max_real_triangles)?;
    let coded = d.builder.conn.coded_vertex_count() as i64;
    let mut prev0 = 0i64;
    for _ in 0..count {
        let mut delta = [0i64; 3];
        for (i, di) in delta.iter_mut().enumerate() {
            *di = i64::from(
                d.models.extra[i].decode_signed(d.dec).ok_or_else(|| corrupt("extra triangle index out of range"))?,
            );
        }
        // The first index is relative to the previous triangle's, the others to the first.
        let first = prev0 + delta[0];
        let c = [first, first + delta[1], first + delta[2]];
        if d.dec.overrun() {
            return Err(ConnectivityError::Truncated("extra triangles"));
        }
        if c.iter().any(|&x| x < 0 || x >= coded) {
            return Err(corrupt(format!("extra triangle {c:?} refers past the {coded} coded vertices")));
        }
        prev0 = c[0];
        d.builder.conn.triangles.push(c.map(|x| x as u32));
    }
    if d.dec.overrun() {
        return Err(ConnectivityError::Truncated("end of connectivity"));
    }
    Ok(d.builder.conn)
}

impl Decoder<'_, '_> {
    fn meet(&mut self, predictor: Predictor, refs: [u32; 2]) -> Result<u32, ConnectivityError> {
        let k = self.builder.conn.input_vertex.len() as u32;
        limit("coded vertex count", u64::from(k) + 1, self.max_coded_vertices)?;
        let (value, copy) = self.info.decode(self.dec, &self.builder.conn, k, refs)?;
        Ok(self.builder.meet_real(value, copy.map_or(predictor, Predictor::CopyOf)))
    }

    fn push_node(&mut self, node: Node) -> u32 {
        self.nodes.push(node);
        (self.nodes.len() - 1) as u32
    }

    fn walk(&self, mut n: u32, steps: u32, forward: bool) -> u32 {
        for _ in 0..steps {
            let node = self.nodes[n as usize];
            n = if forward { node.next } else { node.prev };
        }
        n
    }

    fn component(&mut self) -> Result<(), ConnectivityError> {
        let prev = (self.builder.conn.input_vertex.len() as u32).wrapping_sub(1);
        let d0 = self.meet(Predictor::None, [prev, NONE])?;
        let c0 = self.builder.coded(d0);
        let d1 = self.meet(Predictor::Neighbour(c0), [c0, NONE])?;
        let c1 = self.builder.coded(d1);
        let d2 = self.meet(Predictor::Neighbour(c1), [c0, c1])?;
        if d0 == d1 || d1 == d2 || d0 == d2 {
            return Err(corrupt("first triangle of a component is degenerate"));
        }
        let flipped = self.models.decode_flip(self.dec);
        self.add_triangle(d0, d1, d2, Some(flipped))?;

        let n1 = self.nodes.len() as u32;
        let (n0, n2) = (n1 + 1, n1 + 2);
        self.push_node(Node { v: d1, base: d2, next: n0, prev: n2 });
        self.push_node(Node { v: d0, base: d1, next: n2, prev: n1 });
        self.push_node(Node { v: d2, base: d0, next: n1, prev: n0 });
        let mut gate = n1;
        let mut len: u32 = 3;
        let mut stack: Vec<LoopRef> = Vec::new();
        loop {
            if self.dec.overrun() {
                return Err(ConnectivityError::Truncated("CLERS symbols"));
            }
            let g = gate;
            let nb = self.nodes[g as usize].next;
            let a = self.nodes[g as usize].v;
            let b = self.nodes[nb as usize].v;
            let base = self.nodes[g as usize].base;
            let symbol = self.models.decode_symbol(self.dec);
            let mut finished = false;
            let x = match symbol {
                SYM_C => {
                    let is_dummy = if !self.builder.is_dummy(a) && !self.builder.is_dummy(b) {
                        self.dec.decode_bit(&mut self.models.dummy)
                    } else {
                        false
                    };
                    let x = if is_dummy {
                        limit(
                            "dummy vertex count",
                            self.builder.traversal_count() as u64,
                            self.max_traversal_triangles,
                        )?;
                        self.builder.meet_dummy()
                    } else {
                        let predictor = self.builder.tip_predictor(a, b, base);
                        let refs = [self.builder.coded(a), self.builder.coded(b)];
                        self.meet(predictor, refs)?
                    };
                    let nx = self.push_node(Node { v: x, base: a, next: nb, prev: g });
                    self.nodes[g as usize].next = nx;
                    self.nodes[nb as usize].prev = nx;
                    self.nodes[g as usize].base = b;
                    len = len.checked_add(1).ok_or_else(|| corrupt("loop too long"))?;
                    gate = nx;
                    x
                }
                SYM_E => {
                    if len != 3 {
                        return Err(corrupt(format!("E on a loop of {len} edges")));
                    }
                    let x = self.nodes[self.nodes[nb as usize].next as usize].v;
                    match stack.pop() {
                        Some(l) => {
                            gate = l.gate;
                            len = l.len;
                        }
                        None => finished = true,
                    }
                    x
                }
                SYM_R => {
                    if len < 4 {
                        return Err(corrupt(format!("R on a loop of {len} edges")));
                    }
                    let nn = self.nodes[nb as usize].next;
                    self.nodes[g as usize].next = nn;
                    self.nodes[nn as usize].prev = g;
                    self.nodes[g as usize].base = b;
                    len -= 1;
                    self.nodes[nn as usize].v
                }
                SYM_L => {
                    if len < 4 {
                        return Err(corrupt(format!("L on a loop of {len} edges")));
                    }
                    let pg = self.nodes[g as usize].prev;
                    self.nodes[pg as usize].next = nb;
                    self.nodes[nb as usize].prev = pg;
                    self.nodes[pg as usize].base = a;
                    len -= 1;
                    gate = pg;
                    self.nodes[pg as usize].v
                }
                SYM_S => {
                    let backward_from_a = self.dec.decode_bit(&mut self.models.s_dir);
                    let steps = self
                        .models
                        .s_dist
                        .decode_unsigned(self.dec)
                        .and_then(|s| s.checked_add(2))
                        .ok_or_else(|| corrupt("S distance out of range"))?;
                    if len < 5 || steps > len - 3 {
                        return Err(corrupt(format!("S at distance {steps} on a loop of {len} edges")));
                    }
                    let k = if backward_from_a { len - 1 - steps } else { steps };
                    let nx = if backward_from_a { self.walk(g, steps, false) } else { self.walk(nb, steps, true) };
                    let x = self.nodes[nx as usize].v;
                    let (l1, l2) = (k + 1, len - k);
                    let m1 = self.nodes[nx as usize].next;
                    let old = self.nodes[nx as usize];
                    let nx2 = self.push_node(Node { v: x, base: old.base, next: m1, prev: g });
                    self.nodes[m1 as usize].prev = nx2;
                    self.nodes[g as usize].next = nx2;
                    self.nodes[g as usize].base = b;
                    self.nodes[nx as usize].next = nb;
                    self.nodes[nb as usize].prev = nx;
                    self.nodes[nx as usize].base = a;
                    stack.push(LoopRef { gate: g, len: l2 });
                    gate = nx;
                    len = l1;
                    x
                }
                SYM_M => {
                    let depth =
                        self.models.m_depth.decode_unsigned(self.dec).ok_or_else(|| corrupt("M loop out of range"))?;
                    let offset = self
                        .models
                        .m_offset
                        .decode_unsigned(self.dec)
                        .ok_or_else(|| corrupt("M offset out of range"))?;
                    if depth as usize >= stack.len() {
                        return Err(corrupt(format!("M names loop {depth} of {} stacked", stack.len())));
                    }
                    let s = stack.len() - 1 - depth as usize;
                    let other = stack[s];
                    if offset >= other.len {
                        return Err(corrupt(format!("M offset {offset} on a loop of {} edges", other.len)));
                    }
                    stack.remove(s);
                    let nx = self.walk(other.gate, offset, true);
                    let x = self.nodes[nx as usize].v;
                    let p = self.nodes[nx as usize].prev;
                    let nx2 = self.push_node(Node { v: x, base: a, next: nb, prev: p });
                    self.nodes[p as usize].next = nx2;
                    self.nodes[nb as usize].prev = nx2;
                    self.nodes[g as usize].next = nx;
                    self.nodes[nx as usize].prev = g;
                    self.nodes[g as usize].base = b;
                    len = len
                        .checked_add(other.len)
                        .and_then(|l| l.checked_add(1))
                        .ok_or_else(|| corrupt("merged loop too long"))?;
                    gate = nx2;
                    x
                }
                other => return Err(corrupt(format!("unknown CLERS symbol {other}"))),
            };
            if x == a || x == b {
                return Err(corrupt("traversal triangle repeats a vertex"));
            }
            self.add_triangle(a, b, x, None)?;
            if finished {
                return Ok(());
            }
        }
    }

    /// Counts a traversal triangle and records it if real (reading its flip bit).
    fn add_triangle(&mut self, a: u32, b: u32, x: u32, flipped: Option<bool>) -> Result<(), ConnectivityError> {
        self.traversal_triangles += 1;
        limit("traversal triangle count", self.traversal_triangles, self.max_traversal_triangles)?;
        if self.builder.is_real(a, b, x) {
            let f = match flipped {
                Some(f) => f,
                None => self.models.decode_flip(self.dec),
            };
            limit("triangle count", self.builder.conn.triangles.len() as u64 + 1, self.max_real_triangles)?;
            self.builder.push_triangle(a, b, x, f);
        }
        Ok(())
    }
}
