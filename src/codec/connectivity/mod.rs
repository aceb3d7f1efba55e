//! TEMPORARY stand-in until the Edgebreaker module lands (same API): BFS traversal,
//! triangles coded plainly. Replaced by the connectivity branch.
use crate::codec::entropy::{IntModel, RangeDecoder, RangeEncoder};
use std::collections::{HashMap, VecDeque};

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Predictor { None, Neighbour(u32), Parallelogram { left: u32, right: u32, base: u32 }, CopyOf(u32) }

#[derive(Clone, Debug, PartialEq)]
pub struct Connectivity { pub input_vertex: Vec<u32>, pub predictors: Vec<Predictor>, pub triangles: Vec<[u32; 3]> }

impl Connectivity {
    pub fn input_triangles(&self) -> Vec<[u32; 3]> { self.triangles.iter().map(|t| t.map(|i| self.input_vertex[i as usize])).collect() }
    pub fn coded_vertex_count(&self) -> usize { self.input_vertex.len() }
}
#[derive(Debug, thiserror::Error)]
pub enum ConnectivityError { #[error("corrupt connectivity: {0}")] Corrupt(String) }
pub struct Limits { pub max_vertices: u32, pub max_triangles: u32 }

fn traverse(v: usize, tris: &[[u32; 3]]) -> Connectivity {
    let mut edge_tris: HashMap<(u32, u32), Vec<usize>> = HashMap::new();
    for (t, tri) in tris.iter().enumerate() { for e in 0..3 { let (a, b) = (tri[e], tri[(e + 1) % 3]); edge_tris.entry((a.min(b), a.max(b))).or_default().push(t); } }
    let mut coded: Vec<Option<u32>> = vec![None; v];
    let mut input_vertex = Vec::new(); let mut predictors = Vec::new();
    let mut done = vec![false; tris.len()];
    let mut add = |x: u32, p: Predictor, coded: &mut Vec<Option<u32>>, iv: &mut Vec<u32>, pr: &mut Vec<Predictor>| { if coded[x as usize].is_none() { coded[x as usize] = Some(iv.len() as u32); iv.push(x); pr.push(p); } };
    for start in 0..tris.len() {
        if done[start] { continue; }
        done[start] = true; let mut q = VecDeque::from([start]);
        let t0 = tris[start];
        add(t0[0], Predictor::None, &mut coded, &mut input_vertex, &mut predictors);
        let c0 = coded[t0[0] as usize].unwrap();
        add(t0[1], Predictor::Neighbour(c0), &mut coded, &mut input_vertex, &mut predictors);
        add(t0[2], Predictor::Neighbour(c0), &mut coded, &mut input_vertex, &mut predictors);
        while let Some(t) = q.pop_front() {
            let tri = tris[t];
            for e in 0..3 {
                let (a, b, c) = (tri[e], tri[(e + 1) % 3], tri[(e + 2) % 3]);
                for &n in &edge_tris[&(a.min(b), a.max(b))] {
                    if done[n] { continue; } done[n] = true; q.push_back(n);
                    let d = *tris[n].iter().find(|&&x| x != a && x != b).unwrap_or(&a);
                    let p = match (coded[a as usize], coded[b as usize], coded[c as usize]) { (Some(l), Some(r), Some(bb)) => Predictor::Parallelogram { left: l, right: r, base: bb }, _ => Predictor::None };
                    add(d, p, &mut coded, &mut input_vertex, &mut predictors);
                }
            }
        }
    }
    for x in 0..v as u32 { add(x, Predictor::None, &mut coded, &mut input_vertex, &mut predictors); }
    let triangles = tris.iter().map(|t| t.map(|i| coded[i as usize].unwrap())).collect();
    Connectivity { input_vertex, predictors, triangles }
}

pub fn encode(vertex_count: usize, triangles: &[[u32; 3]], _preserve_order: bool, enc: &mut RangeEncoder) -> Result<Connectivity, ConnectivityError> {
    let mut m = IntModel::new();
    m.encode_unsigned(enc, vertex_count as u32); m.encode_unsigned(enc, triangles.len() as u32);
    for t in triangles { for &i in t { m.encode_unsigned(enc, i); } }
    Ok(traverse(vertex_count, triangles))
}

pub fn decode(dec: &mut RangeDecoder, limits: &Limits) -> Result<Connectivity, ConnectivityError> {
    let mut m = IntModel::new();
    let bad = || ConnectivityError::Corrupt("bad count".into());
    let v = m.decode_unsigned(dec).ok_or_else(bad)?; let t = m.decode_unsigned(dec).ok_or_else(bad)?;
    if v > limits.max_vertices || t > limits.max_triangles || dec.overrun() { return Err(bad()); }
    let mut tris = Vec::new();
    for _ in 0..t { let mut tri = [0u32; 3]; for x in &mut tri { *x = m.decode_unsigned(dec).ok_or_else(bad)?; if *x >= v { return Err(bad()); } } if dec.overrun() { return Err(bad()); } tris.push(tri); }
    Ok(traverse(v as usize, &tris))
}
