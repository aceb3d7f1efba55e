//! Edgebreaker encoder over the closed manifold made by [`super::prepare`].

use super::models::{Models, SYM_C, SYM_E, SYM_L, SYM_M, SYM_R, SYM_S};
use super::prepare::{prepare, Closed};
use super::shared::{Builder, VertexInfo};
use super::{Connectivity, ConnectivityError, Predictor, MAX_VERTEX_COUNT, NONE};
use crate::codec::entropy::RangeEncoder;

/// What [`encode`] returns: the connectivity exactly as the decoder will rebuild it,
/// and for each coded vertex the input vertex it really stands for (equal to
/// `connectivity.input_vertex` with `preserve_order`; needed to fetch geometry without).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Encoded {
    pub connectivity: Connectivity,
    pub source_vertex: Vec<u32>,
    /// How often each traversal symbol was coded, in the order C, L, E, R, S, M
    /// (boundary-closing triangles included).
    pub symbol_counts: [usize; 6],
}

/// One occurrence of a vertex on an active loop; the loop edge runs to `next`.
#[derive(Clone, Copy)]
struct Node {
    /// Traversal vertex id.
    v: u32,
    /// Opposite vertex of the processed triangle across the edge `v -> next`.
    base: u32,
    next: u32,
    prev: u32,
    /// Corner (closed mesh) of the unprocessed triangle owning the edge `v -> next`.
    corner: u32,
    loop_id: u32,
}

#[derive(Clone, Copy)]
struct LoopRef {
    gate: u32,
    len: u32,
    id: u32,
}

fn next_corner(c: u32) -> u32 {
    if c % 3 == 2 {
        c - 2
    } else {
        c + 1
    }
}

fn prev_corner(c: u32) -> u32 {
    if c % 3 == 0 {
        c + 2
    } else {
        c - 1
    }
}

fn internal(msg: &str) -> ConnectivityError {
    ConnectivityError::Internal(msg.to_string())
}

struct Encoder<'a> {
    closed: &'a Closed,
    models: Models,
    builder: Builder,
    info: VertexInfo,
    done: Vec<bool>,
    /// Closed-mesh vertex -> traversal vertex (`NONE` until met).
    tv_of: Vec<u32>,
    node_of_corner: Vec<u32>,
    nodes: Vec<Node>,
    source_vertex: Vec<u32>,
    next_loop_id: u32,
    symbol_counts: [usize; 6],
}

/// Codes the connectivity of `triangles` over `0..vertex_count` into `enc`.
///
/// The stream is self-describing (vertex count, flags and counts are in it).
pub fn encode(
    vertex_count: usize,
    triangles: &[[u32; 3]],
    preserve_order: bool,
    enc: &mut RangeEncoder,
) -> Result<Encoded, ConnectivityError> {
    if vertex_count > MAX_VERTEX_COUNT {
        return Err(ConnectivityError::LimitExceeded {
            what: "vertex count",
            value: vertex_count as u64,
            limit: MAX_VERTEX_COUNT as u64,
        });
    }
    // Corner ids (3 per triangle, dummies included: at most 4 per input triangle) are u32.
    let max_triangles = (u32::MAX / 12) as usize;
    if triangles.len() > max_triangles {
        return Err(ConnectivityError::LimitExceeded {
            what: "triangle count",
            value: triangles.len() as u64,
            limit: max_triangles as u64,
        });
    }
    let closed = prepare(vertex_count, triangles)?;
    let nt = closed.tris.len();
    let mut e = Encoder {
        closed: &closed,
        models: Models::new(),
        builder: Builder::new(vertex_count, preserve_order),
        info: VertexInfo::new(vertex_count as u32, preserve_order, true),
        done: vec![false; nt],
        tv_of: vec![NONE; closed.vertex_input.len()],
        node_of_corner: vec![NONE; 3 * nt],
        nodes: Vec::with_capacity(nt * 2),
        source_vertex: Vec::with_capacity(vertex_count),
        next_loop_id: 0,
        symbol_counts: [0; 6],
    };
    e.models.header.encode_unsigned(enc, vertex_count as u32);
    enc.encode_bit(&mut e.models.preserve, preserve_order);
    for t0 in 0..closed.real_count {
        if !e.done[t0] {
            enc.encode_bit(&mut e.models.component, true);
            e.component(enc, t0)?;
        }
    }
    enc.encode_bit(&mut e.models.component, false);
    e.builder.conn.manifold_triangle_count = e.builder.conn.triangles.len();

    // Vertices in no manifold triangle, appended in increasing input order (implied).
    let values = e.info.unmet();
    let inputs = if preserve_order { values.clone() } else { e.info.unmet_inputs() };
    if values.len() != inputs.len() {
        return Err(internal("unmet vertex lists disagree"));
    }
    for (&v, &u) in values.iter().zip(&inputs) {
        e.builder.meet_real(v, Predictor::None);
        e.source_vertex.push(u);
    }

    if e.source_vertex.len() > MAX_VERTEX_COUNT {
        return Err(ConnectivityError::LimitExceeded {
            what: "coded vertex count",
            value: e.source_vertex.len() as u64,
            limit: MAX_VERTEX_COUNT as u64,
        });
    }
    // Extra triangles over coded ids (each input vertex's first coded copy).
    let mut first_of_input = vec![NONE; vertex_count];
    for (k, &u) in e.source_vertex.iter().enumerate().rev() {
        first_of_input[u as usize] = k as u32;
    }
    e.models.extra_count.encode_unsigned(enc, closed.extras.len() as u32);
    let mut prev0 = 0i64;
    for tri in &closed.extras {
        let c = tri.map(|u| first_of_input[u as usize]);
        if c.contains(&NONE) {
            return Err(internal("extra triangle vertex has no coded id"));
        }
        let c64 = c.map(i64::from);
        // Differences of ids below 2^31 fit i32.
        e.models.extra[0].encode_signed(enc, (c64[0] - prev0) as i32);
        e.models.extra[1].encode_signed(enc, (c64[1] - c64[0]) as i32);
        e.models.extra[2].encode_signed(enc, (c64[2] - c64[0]) as i32);
        prev0 = c64[0];
        e.builder.conn.triangles.push(c);
    }
    // Grown by doubling during the traversal; the encoder holds them to the end.
    let mut conn = e.builder.conn;
    conn.input_vertex.shrink_to_fit();
    conn.predictors.shrink_to_fit();
    conn.triangles.shrink_to_fit();
    Ok(Encoded { connectivity: conn, source_vertex: e.source_vertex, symbol_counts: e.symbol_counts })
}

impl Encoder<'_> {
    fn last_coded(&self) -> u32 {
        (self.builder.conn.input_vertex.len() as u32).wrapping_sub(1)
    }

    /// Meets closed-mesh vertex `m`; returns its traversal id.
    fn meet(&mut self, enc: &mut RangeEncoder, m: u32, predictor: Predictor, refs: [u32; 2]) -> u32 {
        let input = self.closed.vertex_input[m as usize];
        let tv = if input == NONE {
            self.builder.meet_dummy()
        } else {
            let k = self.builder.conn.input_vertex.len() as u32;
            let (value, copy) = self.info.encode(enc, &self.builder.conn, input, k, refs);
            self.source_vertex.push(input);
            self.builder.meet_real(value, copy.map_or(predictor, Predictor::CopyOf))
        };
        self.tv_of[m as usize] = tv;
        tv
    }

    fn symbol(&mut self, enc: &mut RangeEncoder, s: u32) {
        self.symbol_counts[s as usize] += 1;
        self.models.encode_symbol(enc, s);
    }

    fn push_node(&mut self, node: Node) -> u32 {
        let id = self.nodes.len() as u32;
        self.nodes.push(node);
        self.node_of_corner[node.corner as usize] = id;
        id
    }

    fn set_corner(&mut self, n: u32, corner: u32) {
        self.nodes[n as usize].corner = corner;
        self.node_of_corner[corner as usize] = n;
    }

    fn fresh_loop(&mut self) -> u32 {
        self.next_loop_id += 1;
        self.next_loop_id
    }

    fn relabel(&mut self, start: u32, id: u32) {
        let mut n = start;
        loop {
            self.nodes[n as usize].loop_id = id;
            n = self.nodes[n as usize].next;
            if n == start {
                break;
            }
        }
    }

    /// Loop node whose outgoing edge bounds the unprocessed sector around the tip that
    /// holds the current triangle: rotate from the tip's corner over unprocessed triangles.
    fn tip_node(&self, tip_corner: u32) -> Result<u32, ConnectivityError> {
        let twin = &self.closed.twin;
        let mut h = tip_corner;
        for _ in 0..self.done.len() + 1 {
            let tw = twin[h as usize];
            if self.done[(tw / 3) as usize] {
                let n = self.node_of_corner[h as usize];
                return if n == NONE { Err(internal("tip sector edge is not on a loop")) } else { Ok(n) };
            }
            h = next_corner(tw);
        }
        Err(internal("rotation around the tip does not end"))
    }

    fn component(&mut self, enc: &mut RangeEncoder, t0: usize) -> Result<(), ConnectivityError> {
        let closed = self.closed;
        let twin = &closed.twin;
        let [m0, m1, m2] = closed.tris[t0];
        let prev = self.last_coded();
        let d0 = self.meet(enc, m0, Predictor::None, [prev, NONE]);
        let c0 = self.builder.coded(d0);
        let d1 = self.meet(enc, m1, Predictor::Neighbour(c0), [c0, NONE]);
        let c1 = self.builder.coded(d1);
        let d2 = self.meet(enc, m2, Predictor::Neighbour(c1), [c0, c1]);
        self.done[t0] = true;
        self.models.encode_flip(enc, closed.flipped[t0]);
        self.builder.push_triangle(d0, d1, d2, closed.flipped[t0]);

        let id = self.fresh_loop();
        let c = 3 * t0 as u32;
        let base_node = self.nodes.len() as u32;
        let (n1, n0, n2) = (base_node, base_node + 1, base_node + 2);
        self.push_node(Node { v: d1, base: d2, next: n0, prev: n2, corner: twin[c as usize], loop_id: id });
        self.push_node(Node { v: d0, base: d1, next: n2, prev: n1, corner: twin[c as usize + 2], loop_id: id });
        self.push_node(Node { v: d2, base: d0, next: n1, prev: n0, corner: twin[c as usize + 1], loop_id: id });

        let mut gate = n1;
        let mut len: u32 = 3;
        let mut cur_id = id;
        let mut stack: Vec<LoopRef> = Vec::new();
        loop {
            let g = gate;
            let nb = self.nodes[g as usize].next;
            let c = self.nodes[g as usize].corner;
            let t = (c / 3) as usize;
            if self.done[t] {
                return Err(internal("gate triangle already processed"));
            }
            let (cn, cp) = (next_corner(c), prev_corner(c));
            let xm = closed.tris[t][(cp % 3) as usize];
            let a = self.nodes[g as usize].v;
            let b = self.nodes[nb as usize].v;
            let base = self.nodes[g as usize].base;
            let right_done = self.done[(twin[cn as usize] / 3) as usize];
            let left_done = self.done[(twin[cp as usize] / 3) as usize];
            let mut finished = false;
            let x;
            if self.tv_of[xm as usize] == NONE {
                self.symbol(enc, SYM_C);
                let is_dummy = closed.vertex_input[xm as usize] == NONE;
                if !self.builder.is_dummy(a) && !self.builder.is_dummy(b) {
                    enc.encode_bit(&mut self.models.dummy, is_dummy);
                } else if is_dummy {
                    return Err(internal("two dummy vertices share an edge"));
                }
                let predictor = self.builder.tip_predictor(a, b, base);
                let refs = [self.builder.coded(a), self.builder.coded(b)];
                x = self.meet(enc, xm, predictor, refs);
                let nx = self.push_node(Node {
                    v: x,
                    base: a,
                    next: nb,
                    prev: g,
                    corner: twin[cn as usize],
                    loop_id: cur_id,
                });
                self.nodes[g as usize].next = nx;
                self.nodes[nb as usize].prev = nx;
                self.nodes[g as usize].base = b;
                self.set_corner(g, twin[cp as usize]);
                len += 1;
                gate = nx;
            } else {
                x = self.tv_of[xm as usize];
                if right_done && left_done {
                    self.symbol(enc, SYM_E);
                    if len != 3 {
                        return Err(internal("E on a loop longer than 3"));
                    }
                    match stack.pop() {
                        Some(l) => {
                            gate = l.gate;
                            len = l.len;
                            cur_id = l.id;
                        }
                        None => finished = true,
                    }
                } else if right_done {
                    self.symbol(enc, SYM_R);
                    let nn = self.nodes[nb as usize].next;
                    if self.nodes[nn as usize].v != x || len < 4 {
                        return Err(internal("R tip is not after the gate"));
                    }
                    self.nodes[g as usize].next = nn;
                    self.nodes[nn as usize].prev = g;
                    self.nodes[g as usize].base = b;
                    self.set_corner(g, twin[cp as usize]);
                    len -= 1;
                } else if left_done {
                    self.symbol(enc, SYM_L);
                    let pg = self.nodes[g as usize].prev;
                    if self.nodes[pg as usize].v != x || len < 4 {
                        return Err(internal("L tip is not before the gate"));
                    }
                    self.nodes[pg as usize].next = nb;
                    self.nodes[nb as usize].prev = pg;
                    self.nodes[pg as usize].base = a;
                    self.set_corner(pg, twin[cn as usize]);
                    len -= 1;
                    gate = pg;
                } else {
                    let nx = self.tip_node(cp)?;
                    if self.nodes[nx as usize].v != x {
                        return Err(internal("tip node holds another vertex"));
                    }
                    if self.nodes[nx as usize].loop_id == cur_id {
                        // S: tip on the current loop, k steps after b.
                        let (mut fw, mut bw) = (nx, nx);
                        let mut steps = 0u32;
                        let backward_from_a;
                        loop {
                            steps += 1;
                            bw = self.nodes[bw as usize].prev;
                            fw = self.nodes[fw as usize].next;
                            if bw == nb {
                                backward_from_a = false;
                                break;
                            }
                            if fw == g {
                                backward_from_a = true;
                                break;
                            }
                            if steps > len {
                                return Err(internal("S tip not found on the current loop"));
                            }
                        }
                        let k = if backward_from_a { len - 1 - steps } else { steps };
                        if k < 2 || k + 3 > len {
                            return Err(internal("S tip next to the gate"));
                        }
                        self.symbol(enc, SYM_S);
                        enc.encode_bit(&mut self.models.s_dir, backward_from_a);
                        self.models.s_dist.encode_unsigned(enc, steps - 2);
                        let (l1, l2) = (k + 1, len - k);
                        let m1 = self.nodes[nx as usize].next;
                        let old = self.nodes[nx as usize];
                        let nx2 = self.push_node(Node {
                            v: x,
                            base: old.base,
                            next: m1,
                            prev: g,
                            corner: old.corner,
                            loop_id: cur_id,
                        });
                        self.nodes[m1 as usize].prev = nx2;
                        self.nodes[g as usize].next = nx2;
                        self.nodes[g as usize].base = b;
                        self.set_corner(g, twin[cp as usize]);
                        self.nodes[nx as usize].next = nb;
                        self.nodes[nb as usize].prev = nx;
                        self.nodes[nx as usize].base = a;
                        self.set_corner(nx, twin[cn as usize]);
                        // Relabel the smaller part so loop ids cost O(n log n) overall.
                        let fresh = self.fresh_loop();
                        let (id1, id2) = if l1 <= l2 {
                            self.relabel(nx, fresh);
                            (fresh, cur_id)
                        } else {
                            self.relabel(g, fresh);
                            (cur_id, fresh)
                        };
                        stack.push(LoopRef { gate: g, len: l2, id: id2 });
                        gate = nx;
                        len = l1;
                        cur_id = id1;
                    } else {
                        // M: tip on a stacked loop (a handle); merge that loop in.
                        let lid = self.nodes[nx as usize].loop_id;
                        let s = stack
                            .iter()
                            .rposition(|l| l.id == lid)
                            .ok_or_else(|| internal("tip loop not on the stack"))?;
                        let other = stack[s];
                        let mut offset = 0u32;
                        let mut n = other.gate;
                        while n != nx {
                            n = self.nodes[n as usize].next;
                            offset += 1;
                            if offset > other.len {
                                return Err(internal("M tip not on its loop"));
                            }
                        }
                        self.symbol(enc, SYM_M);
                        self.models.m_depth.encode_unsigned(enc, (stack.len() - 1 - s) as u32);
                        self.models.m_offset.encode_unsigned(enc, offset);
                        stack.remove(s);
                        let p = self.nodes[nx as usize].prev;
                        let nx2 = self.push_node(Node {
                            v: x,
                            base: a,
                            next: nb,
                            prev: p,
                            corner: twin[cn as usize],
                            loop_id: cur_id,
                        });
                        self.nodes[p as usize].next = nx2;
                        self.nodes[nb as usize].prev = nx2;
                        self.nodes[g as usize].next = nx;
                        self.nodes[nx as usize].prev = g;
                        self.nodes[g as usize].base = b;
                        self.set_corner(g, twin[cp as usize]);
                        let mut n = nx;
                        while n != nx2 {
                            self.nodes[n as usize].loop_id = cur_id;
                            n = self.nodes[n as usize].next;
                        }
                        len += other.len + 1;
                        gate = nx2;
                    }
                }
            }
            self.done[t] = true;
            let real = t < closed.real_count;
            if real != self.builder.is_real(a, b, x) {
                return Err(internal("dummy bookkeeping disagrees"));
            }
            if real {
                self.models.encode_flip(enc, closed.flipped[t]);
                self.builder.push_triangle(a, b, x, closed.flipped[t]);
            }
            if finished {
                return Ok(());
            }
        }
    }
}
