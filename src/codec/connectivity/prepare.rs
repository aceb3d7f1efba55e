//! Encoder side: turns an arbitrary triangle list into a closed, oriented 2-manifold
//! that Edgebreaker can traverse, plus the extra triangles that did not fit.

use std::collections::{HashMap, HashSet, VecDeque};

use super::{ConnectivityError, NONE};

/// A closed oriented manifold: every half-edge has exactly one twin.
pub(crate) struct Closed {
    /// Triangles over closed-mesh vertex ids; the first `real_count` are input
    /// triangles (possibly flipped), the rest close boundary loops around dummy vertices.
    pub tris: Vec<[u32; 3]>,
    pub real_count: usize,
    /// Whether real triangle `t` is the input triangle reversed.
    pub flipped: Vec<bool>,
    /// Input vertex of each closed-mesh vertex (`NONE` for a dummy vertex).
    pub vertex_input: Vec<u32>,
    /// Corner `c = 3t + i` stands for the half-edge `tris[t][i] -> tris[t][i+1]`;
    /// `twin[c]` is the corner of the opposite half-edge.
    pub twin: Vec<u32>,
    /// Triangles left out of the manifold, over input ids, in input order.
    pub extras: Vec<[u32; 3]>,
}

fn key(a: u32, b: u32) -> u64 {
    (u64::from(a) << 32) | u64::from(b)
}

fn undirected(a: u32, b: u32) -> u64 {
    key(a.min(b), a.max(b))
}

#[derive(Clone, Copy, PartialEq, Eq)]
enum Status {
    Pending,
    Accepted,
    Extra,
}

/// Grows the oriented manifold: a triangle is accepted when none of its directed
/// half-edges is used yet (so every edge keeps at most two triangles, oppositely oriented).
struct Acceptor<'a> {
    input: &'a [[u32; 3]],
    status: Vec<Status>,
    oriented: Vec<[u32; 3]>,
    flipped: Vec<bool>,
    half: HashMap<u64, u32>,
}

impl Acceptor<'_> {
    fn accept(&mut self, t: usize, flip: bool) -> bool {
        let [a, b, c] = self.input[t];
        let o = if flip { [a, c, b] } else { [a, b, c] };
        if (0..3).any(|i| self.half.contains_key(&key(o[i], o[(i + 1) % 3]))) {
            return false;
        }
        for i in 0..3 {
            self.half.insert(key(o[i], o[(i + 1) % 3]), t as u32);
        }
        self.status[t] = Status::Accepted;
        self.oriented[t] = o;
        self.flipped[t] = flip;
        true
    }
}

fn find(parent: &mut [u32], mut x: u32) -> u32 {
    while parent[x as usize] != x {
        let p = parent[x as usize];
        parent[x as usize] = parent[p as usize];
        x = p;
    }
    x
}

pub(crate) fn prepare(vertex_count: usize, triangles: &[[u32; 3]]) -> Result<Closed, ConnectivityError> {
    let n = triangles.len();
    let mut status = vec![Status::Pending; n];
    let mut seen: HashSet<[u32; 3]> = HashSet::with_capacity(n);
    for (t, tri) in triangles.iter().enumerate() {
        for &v in tri {
            if v as usize >= vertex_count {
                return Err(ConnectivityError::IndexOutOfRange { triangle: t, vertex: v, vertices: vertex_count });
            }
        }
        let [a, b, c] = *tri;
        let mut sorted = *tri;
        sorted.sort_unstable();
        // Degenerate triangles and repeats (in either orientation) cannot be manifold.
        if a == b || b == c || a == c || !seen.insert(sorted) {
            status[t] = Status::Extra;
        }
    }
    // Each map goes as soon as its step is done: together they were the encoder's largest
    // allocation at this stage (4.8 MB on horse-gallop's 16,843 triangles).
    drop(seen);

    let mut edge_tris: HashMap<u64, Vec<u32>> = HashMap::with_capacity(n * 2);
    for (t, tri) in triangles.iter().enumerate() {
        if status[t] == Status::Pending {
            for i in 0..3 {
                edge_tris.entry(undirected(tri[i], tri[(i + 1) % 3])).or_default().push(t as u32);
            }
        }
    }

    let mut acc = Acceptor {
        input: triangles,
        status,
        oriented: vec![[0; 3]; n],
        flipped: vec![false; n],
        half: HashMap::with_capacity(n * 3),
    };
    // Breadth-first growth from seeds in input order; a neighbour's orientation is
    // forced by the accepted triangle it is reached from.
    let mut queue = VecDeque::new();
    for s in 0..n {
        if acc.status[s] != Status::Pending {
            continue;
        }
        if !(acc.accept(s, false) || acc.accept(s, true)) {
            acc.status[s] = Status::Extra;
            continue;
        }
        queue.push_back(s);
        while let Some(u) = queue.pop_front() {
            let o = acc.oriented[u];
            for i in 0..3 {
                let (p, q) = (o[i], o[(i + 1) % 3]);
                let Some(list) = edge_tris.get(&undirected(p, q)) else { continue };
                for &t2 in list {
                    let t2 = t2 as usize;
                    if acc.status[t2] != Status::Pending {
                        continue;
                    }
                    let orig = triangles[t2];
                    let has_qp = (0..3).any(|j| orig[j] == q && orig[(j + 1) % 3] == p);
                    if acc.accept(t2, !has_qp) {
                        queue.push_back(t2);
                    }
                }
            }
        }
    }

    drop(edge_tris);

    let accepted: Vec<usize> = (0..n).filter(|&t| acc.status[t] == Status::Accepted).collect();
    let extras: Vec<[u32; 3]> = (0..n).filter(|&t| acc.status[t] == Status::Extra).map(|t| triangles[t]).collect();
    let mut acc_index = vec![NONE; n];
    for (i, &t) in accepted.iter().enumerate() {
        acc_index[t] = i as u32;
    }

    // Split non-manifold vertices: corners around a vertex that share an accepted edge
    // belong to one fan; each fan becomes its own vertex.
    let na = accepted.len();
    let mut parent: Vec<u32> = (0..(3 * na) as u32).collect();
    for (ai, &t) in accepted.iter().enumerate() {
        let o = acc.oriented[t];
        for i in 0..3 {
            let (v, w) = (o[i], o[(i + 1) % 3]);
            if let Some(&t2) = acc.half.get(&key(w, v)) {
                let a2 = acc_index[t2 as usize];
                let o2 = acc.oriented[t2 as usize];
                let Some(j) = (0..3).find(|&j| o2[j] == v) else {
                    return Err(ConnectivityError::Internal("twin triangle lacks the shared vertex".into()));
                };
                let (r1, r2) = (find(&mut parent, (3 * ai + i) as u32), find(&mut parent, 3 * a2 + j as u32));
                if r1 != r2 {
                    parent[r1 as usize] = r2;
                }
            }
        }
    }
    let mut fan_vertex = vec![NONE; 3 * na];
    let mut vertex_input: Vec<u32> = Vec::new();
    let mut tris: Vec<[u32; 3]> = Vec::with_capacity(na * 2);
    for (ai, &t) in accepted.iter().enumerate() {
        let o = acc.oriented[t];
        let mut m = [0u32; 3];
        for i in 0..3 {
            let r = find(&mut parent, (3 * ai + i) as u32) as usize;
            if fan_vertex[r] == NONE {
                fan_vertex[r] = vertex_input.len() as u32;
                vertex_input.push(o[i]);
            }
            m[i] = fan_vertex[r];
        }
        tris.push(m);
    }
    let flipped: Vec<bool> = accepted.iter().map(|&t| acc.flipped[t]).collect();
    drop(acc);
    let real_count = tris.len();

    // Close each boundary loop with a fan around one dummy vertex.
    let mut half: HashMap<u64, u32> = HashMap::with_capacity(real_count * 3);
    for (t, tri) in tris.iter().enumerate() {
        for i in 0..3 {
            half.insert(key(tri[i], tri[(i + 1) % 3]), (3 * t + i) as u32);
        }
    }
    let manifold_vertices = vertex_input.len();
    let mut next_boundary = vec![NONE; manifold_vertices];
    for tri in &tris {
        for i in 0..3 {
            let (u, v) = (tri[i], tri[(i + 1) % 3]);
            if !half.contains_key(&key(v, u)) {
                // The missing half-edge v -> u lies on a boundary loop.
                if next_boundary[v as usize] != NONE {
                    return Err(ConnectivityError::Internal(format!("vertex {v} has two boundary fans")));
                }
                next_boundary[v as usize] = u;
            }
        }
    }
    let mut on_loop = vec![false; manifold_vertices];
    for start in 0..manifold_vertices {
        if next_boundary[start] == NONE || on_loop[start] {
            continue;
        }
        let dummy = vertex_input.len() as u32;
        vertex_input.push(NONE);
        let mut cur = start;
        loop {
            on_loop[cur] = true;
            let next = next_boundary[cur];
            if next == NONE {
                return Err(ConnectivityError::Internal("boundary loop does not close".into()));
            }
            tris.push([cur as u32, next, dummy]);
            cur = next as usize;
            if cur == start {
                break;
            }
            if on_loop[cur] {
                return Err(ConnectivityError::Internal("boundary loops intersect".into()));
            }
        }
    }

    for (t, tri) in tris.iter().enumerate().skip(real_count) {
        for i in 0..3 {
            half.insert(key(tri[i], tri[(i + 1) % 3]), (3 * t + i) as u32);
        }
    }
    let mut twin = vec![NONE; tris.len() * 3];
    for (t, tri) in tris.iter().enumerate() {
        for i in 0..3 {
            let Some(&c) = half.get(&key(tri[(i + 1) % 3], tri[i])) else {
                return Err(ConnectivityError::Internal("closed mesh has an unmatched half-edge".into()));
            };
            twin[3 * t + i] = c;
        }
    }
    Ok(Closed { tris, real_count, flipped, vertex_input, twin, extras })
}
