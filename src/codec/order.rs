//! The order in which the encoder codes the input vertices, so that a caller free to
//! renumber its vertices (glTF gives vertex order no meaning) can store them in that order.
//!
//! The stream keeps the input's vertex order through the connectivity's order map
//! (`preserve_order`): per met vertex a mode symbol and, unless the vertex is the smallest
//! input index not met yet, a residual. After the permutation of [`coding_order`] every
//! first-met vertex *is* that smallest index, so the order map codes one well-predicted
//! mode symbol per vertex (a few hundredths of a bit once adapted) and the format needs no
//! change: the stream is an ordinary v1.0 stream that any decoder reads.
//!
//! Why the permutation is a fixed point: welding numbers welded vertices by first
//! occurrence in input order, and the connectivity preparation and traversal depend only
//! on the triangle list's order and shape, never on the vertex ids (seeds, breadth-first
//! growth, fan splitting, boundary loops and the traversal all run in triangle / corner
//! order; hash maps are only looked up). So after renumbering, the traversal meets the
//! same vertices in the same order, now numbered 0, 1, 2, …

use super::connectivity;
use super::entropy::RangeEncoder;
use super::error::CodecError;
use crate::animation::Animation;

/// `order[new] = old`: the input vertices in the order the encoder codes them.
///
/// Each welded vertex (input vertices with bitwise equal trajectories) takes the place of
/// its first coded occurrence, its input vertices together in increasing input order (so
/// the welding map codes back-distance 0 for each repeat). Split copies of non-manifold
/// vertices are coded again later but keep the first place. Vertices no manifold triangle
/// reaches (unreferenced, or only in degenerate / non-manifold triangles) come last, in
/// the increasing order in which the encoder appends them.
pub fn coding_order(anim: &Animation) -> Result<Vec<u32>, CodecError> {
    anim.validate().map_err(|e| CodecError::invalid_input(e.to_string()))?;
    let welding = anim.weld();
    let welded_triangles = welding.triangles(&anim.triangles);
    // The same call the encoder makes; its bytes are thrown away.
    let conn = connectivity::encode(welding.welded_count(), &welded_triangles, true, &mut RangeEncoder::new())
        .map_err(|e| CodecError::invalid_input(format!("connectivity: {e}")))?
        .connectivity;
    let mut members: Vec<Vec<u32>> = vec![Vec::new(); welding.welded_count()];
    for (i, &w) in welding.welded_of.iter().enumerate() {
        members[w as usize].push(i as u32);
    }
    let mut placed = vec![false; members.len()];
    let mut order = Vec::with_capacity(anim.vertex_count);
    // `input_vertex` lists every welded vertex at least once (unmet ones are appended).
    for w in conn.input_vertex.iter().map(|&w| w as usize).chain(0..members.len()) {
        if w < placed.len() && !placed[w] {
            placed[w] = true;
            order.extend_from_slice(&members[w]);
        }
    }
    debug_assert_eq!(order.len(), anim.vertex_count);
    Ok(order)
}

/// `inverse[old] = new` of a permutation `order[new] = old`, or `None` if `order` is not a
/// permutation of `0..order.len()`.
pub fn inverse(order: &[u32]) -> Option<Vec<u32>> {
    let mut inv = vec![u32::MAX; order.len()];
    for (new, &old) in order.iter().enumerate() {
        let slot = inv.get_mut(old as usize)?;
        if *slot != u32::MAX {
            return None;
        }
        *slot = new as u32;
    }
    Some(inv)
}

/// The animation with its vertices renumbered: new vertex `i` is old vertex `order[i]`
/// (positions moved, triangles remapped, triangle order kept).
pub fn permute(anim: &Animation, order: &[u32]) -> Result<Animation, CodecError> {
    anim.validate().map_err(|e| CodecError::invalid_input(e.to_string()))?;
    if order.len() != anim.vertex_count {
        return Err(CodecError::invalid_input(format!("order has {} entries for {} vertices", order.len(), anim.vertex_count)));
    }
    let inv = inverse(order).ok_or_else(|| CodecError::invalid_input("order is not a permutation of the vertices"))?;
    let mut positions = Vec::with_capacity(anim.positions.len());
    for f in 0..anim.frame_count {
        let frame = anim.frame(f);
        for &old in order {
            positions.extend_from_slice(&frame[old as usize * 3..old as usize * 3 + 3]);
        }
    }
    // Field by field: `..anim.clone()` would copy the frames once more only to drop them.
    Ok(Animation {
        vertex_count: anim.vertex_count,
        frame_count: anim.frame_count,
        positions,
        triangles: anim.triangles.iter().map(|t| t.map(|i| inv[i as usize])).collect(),
        times: anim.times.clone(),
        source: anim.source.clone(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 5×4 grid whose vertices are stored in a scrambled order, plus a welded duplicate
    /// and an unreferenced vertex.
    fn scrambled() -> Animation {
        let (nx, ny) = (5u32, 4u32);
        let n = nx * ny;
        // A fixed scramble: multiply by a unit modulo n.
        let slot = |v: u32| (v * 7 + 3) % n;
        let mut tris = Vec::new();
        for j in 0..ny - 1 {
            for i in 0..nx - 1 {
                let a = j * nx + i;
                tris.push([slot(a), slot(a + 1), slot(a + nx + 1)]);
                tris.push([slot(a), slot(a + nx + 1), slot(a + nx)]);
            }
        }
        let v = n as usize + 2;
        let frames = 3;
        let mut positions = vec![0f32; frames * v * 3];
        for f in 0..frames {
            for g in 0..n {
                let (x, y) = ((g % nx) as f32, (g / nx) as f32);
                let p = [x, y, (x + f as f32).sin()];
                positions[(f * v + slot(g) as usize) * 3..][..3].copy_from_slice(&p);
            }
            // Vertex n welds with grid vertex 0 (same trajectory); n + 1 is unreferenced.
            let p0: Vec<f32> = positions[(f * v + slot(0) as usize) * 3..][..3].to_vec();
            positions[(f * v + n as usize) * 3..][..3].copy_from_slice(&p0);
            positions[(f * v + n as usize + 1) * 3..][..3].copy_from_slice(&[9.0, 9.0, f as f32]);
        }
        // One triangle uses the welded duplicate instead of the original.
        tris[1] = tris[1].map(|i| if i == slot(0) { n } else { i });
        Animation { vertex_count: v, frame_count: frames, positions, triangles: tris, times: vec![0.0, 1.0, 2.0], ..Default::default() }
    }

    #[test]
    fn order_is_a_permutation_and_a_fixed_point() {
        let a = scrambled();
        let order = coding_order(&a).unwrap();
        assert!(inverse(&order).is_some());
        assert_ne!(order, (0..a.vertex_count as u32).collect::<Vec<_>>(), "the scramble must need a reorder");
        let p = permute(&a, &order).unwrap();
        let again = coding_order(&p).unwrap();
        assert_eq!(again, (0..a.vertex_count as u32).collect::<Vec<_>>());
        // The encoder now meets input vertices 0, 1, 2, … (welded ids = input ids here
        // except for the duplicate, which sits right after its original).
        let w = p.weld();
        let conn = connectivity::encode(w.welded_count(), &w.triangles(&p.triangles), true, &mut RangeEncoder::new()).unwrap();
        let firsts: Vec<u32> = {
            let mut seen = vec![false; w.welded_count()];
            conn.connectivity.input_vertex.iter().copied().filter(|&x| !std::mem::replace(&mut seen[x as usize], true)).collect()
        };
        assert_eq!(firsts, (0..w.welded_count() as u32).collect::<Vec<_>>());
        // The welded pair is adjacent and the unreferenced vertex is last.
        let dup = order.iter().position(|&o| o == 20).unwrap();
        assert_eq!(order[dup - 1], 3, "slot(0) = 3 is the duplicate's original");
        assert_eq!(*order.last().unwrap(), 21);
    }

    #[test]
    fn permute_moves_positions_and_remaps_triangles() {
        let a = scrambled();
        let order = coding_order(&a).unwrap();
        let p = permute(&a, &order).unwrap();
        for f in 0..a.frame_count {
            for (new, &old) in order.iter().enumerate() {
                assert_eq!(p.position(f, new), a.position(f, old as usize));
            }
        }
        for (t, u) in a.triangles.iter().zip(&p.triangles) {
            assert_eq!(t.map(|i| a.position(1, i as usize)), u.map(|i| p.position(1, i as usize)));
        }
        assert!(permute(&a, &[0, 0]).is_err());
        assert!(inverse(&[0, 2]).is_none());
        assert!(inverse(&[1, 1]).is_none());
    }
}
