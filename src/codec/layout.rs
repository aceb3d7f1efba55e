//! The vertex layout around the connectivity: which input vertices were welded into
//! one geometry vertex, and, for each corner of each decoded triangle, which of the
//! welded input vertices it used. Together with the connectivity this gives back the
//! input's index buffer as a set of triangles over the input's vertex layout.

use super::entropy::{BitModel, IntModel, RangeDecoder, RangeEncoder};
use std::collections::HashMap;

/// Codes `welded_of` (input vertex → welded vertex, new welded ids in increasing order).
pub fn encode_welding(enc: &mut RangeEncoder, welded_of: &[u32]) {
    let mut len = IntModel::new();
    len.encode_unsigned(enc, welded_of.len() as u32);
    let identity = welded_of.iter().enumerate().all(|(i, &w)| w as usize == i);
    let mut flag = BitModel::default();
    enc.encode_bit(&mut flag, identity);
    if identity {
        return;
    }
    let mut fresh = BitModel::default();
    let mut back = IntModel::new();
    let mut next = 0u32;
    for &w in welded_of {
        let is_new = w == next;
        enc.encode_bit(&mut fresh, is_new);
        if is_new {
            next += 1;
        } else {
            back.encode_unsigned(enc, next - 1 - w);
        }
    }
}

pub fn decode_welding(dec: &mut RangeDecoder, max_vertices: u32) -> Result<Vec<u32>, String> {
    let mut len = IntModel::new();
    let n = len.decode_unsigned(dec).ok_or("bad vertex count")?;
    if n > max_vertices || dec.overrun() {
        return Err(format!("vertex count {n} exceeds the limit {max_vertices}"));
    }
    let mut flag = BitModel::default();
    if dec.decode_bit(&mut flag) {
        return Ok((0..n).collect());
    }
    let mut fresh = BitModel::default();
    let mut back = IntModel::new();
    let mut next = 0u32;
    let mut out = Vec::with_capacity((n as usize).min(1 << 20));
    for _ in 0..n {
        if dec.decode_bit(&mut fresh) {
            out.push(next);
            next += 1;
        } else {
            let d = back.decode_unsigned(dec).ok_or("bad weld reference")?;
            if d >= next {
                return Err(format!("weld reference {d} before the first vertex"));
            }
            out.push(next - 1 - d);
        }
        if dec.overrun() {
            return Err("welding map ends early".into());
        }
    }
    Ok(out)
}

/// For each welded vertex, its input vertices in increasing order.
fn classes(welded_of: &[u32], welded_count: usize) -> Vec<Vec<u32>> {
    let mut c = vec![Vec::new(); welded_count];
    for (i, &w) in welded_of.iter().enumerate() {
        c[w as usize].push(i as u32);
    }
    c
}

fn rotate_min(t: [u32; 3]) -> [u32; 3] {
    let r = (0..3).min_by_key(|&r| (t[r], t[(r + 1) % 3], t[(r + 2) % 3])).unwrap_or(0);
    [t[r], t[(r + 1) % 3], t[(r + 2) % 3]]
}

/// Codes, for each decoded triangle (over welded ids), the input vertex of each corner,
/// where the welded vertex stands for more than one. Returns the input triangles in
/// decoded order, or `None` if a decoded triangle has no input counterpart.
pub fn encode_corners(
    enc: &mut RangeEncoder,
    welded_of: &[u32],
    input_triangles: &[[u32; 3]],
    decoded: &[[u32; 3]],
) -> Option<Vec<[u32; 3]>> {
    let welded_count = welded_of.iter().map(|&w| w as usize + 1).max().unwrap_or(0);
    let cls = classes(welded_of, welded_count);
    let mut pool: HashMap<[u32; 3], Vec<usize>> = HashMap::new();
    for (t, tri) in input_triangles.iter().enumerate().rev() {
        pool.entry(rotate_min(tri.map(|i| welded_of[i as usize]))).or_default().push(t);
    }
    let mut model = IntModel::new();
    let mut out = Vec::with_capacity(decoded.len());
    for d in decoded {
        let t = pool.get_mut(&rotate_min(*d))?.pop()?;
        let tri = input_triangles[t];
        let r = (0..3).find(|&r| (0..3).all(|k| welded_of[tri[(r + k) % 3] as usize] == d[k]))?;
        let corners = [tri[r], tri[(r + 1) % 3], tri[(r + 2) % 3]];
        for (k, &i) in corners.iter().enumerate() {
            let class = &cls[d[k] as usize];
            if class.len() > 1 {
                let idx = class.binary_search(&i).ok()?;
                model.encode_unsigned(enc, idx as u32);
            }
        }
        out.push(corners);
    }
    Some(out)
}

pub fn decode_corners(dec: &mut RangeDecoder, welded_of: &[u32], decoded: &[[u32; 3]]) -> Result<Vec<[u32; 3]>, String> {
    let welded_count = welded_of.iter().map(|&w| w as usize + 1).max().unwrap_or(0);
    let cls = classes(welded_of, welded_count);
    let mut model = IntModel::new();
    let mut out = Vec::with_capacity(decoded.len());
    for (t, d) in decoded.iter().enumerate() {
        let mut corners = [0u32; 3];
        for k in 0..3 {
            let class = cls.get(d[k] as usize).ok_or_else(|| format!("triangle {t}: vertex {} has no input vertex", d[k]))?;
            corners[k] = if class.len() > 1 {
                let idx = model.decode_unsigned(dec).ok_or("bad corner")? as usize;
                *class.get(idx).ok_or_else(|| format!("triangle {t}: corner choice {idx} out of range"))?
            } else {
                class[0]
            };
        }
        if dec.overrun() {
            return Err("corner data ends early".into());
        }
        out.push(corners);
    }
    Ok(out)
}
