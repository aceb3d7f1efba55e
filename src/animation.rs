//! The animation model: F frames of V vertex positions sharing one triangle list.
//!
//! Knows nothing of glTF or files. The glTF layer maps documents to and from it;
//! the codec, the metrics and the deblocking work on it.

use std::collections::HashMap;

/// Where an animation came from in its source document (for reports and for writing back).
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct Source {
    /// Index of the glTF mesh, if any.
    pub mesh: Option<usize>,
    /// Index of the primitive inside the mesh.
    pub primitive: Option<usize>,
    /// Index of the node that instances the mesh (the one the clip drives).
    pub node: Option<usize>,
    /// Index of the animation clip, if any.
    pub clip: Option<usize>,
    /// Human-readable name of the clip (or of the frame sequence).
    pub clip_name: Option<String>,
    /// How the frames were stored in the source (e.g. "per-frame morph targets").
    pub layout: String,
}

/// F frames × V vertices of f32 positions, one triangle list for all frames.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Animation {
    /// Number of vertices V.
    pub vertex_count: usize,
    /// Number of frames F.
    pub frame_count: usize,
    /// Positions, frame-major: `positions[(f * V + v) * 3 + c]`.
    pub positions: Vec<f32>,
    /// Triangles as vertex indices into `0..V`, shared by all frames.
    pub triangles: Vec<[u32; 3]>,
    /// Time of each frame in seconds (length F).
    pub times: Vec<f32>,
    /// Provenance.
    pub source: Source,
}

/// An error in the shape of an animation (counts that do not fit together, bad values).
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum ModelError {
    #[error("positions hold {found} floats, expected {expected} (F={frames} × V={vertices} × 3)")]
    PositionCount { found: usize, expected: usize, frames: usize, vertices: usize },
    #[error("times hold {found} values, expected F={expected}")]
    TimeCount { found: usize, expected: usize },
    #[error("triangle {triangle} refers to vertex {vertex}, but there are only {vertices} vertices")]
    IndexOutOfRange { triangle: usize, vertex: u32, vertices: usize },
    #[error("frame {frame}, vertex {vertex}: position is not finite")]
    NotFinite { frame: usize, vertex: usize },
    #[error("the animation has no frames")]
    NoFrames,
}

impl Animation {
    /// Checks that counts agree, indices are in range and values are finite.
    pub fn validate(&self) -> Result<(), ModelError> {
        let (v, f) = (self.vertex_count, self.frame_count);
        if f == 0 {
            return Err(ModelError::NoFrames);
        }
        let expected = v.checked_mul(f).and_then(|n| n.checked_mul(3)).unwrap_or(usize::MAX);
        if self.positions.len() != expected {
            return Err(ModelError::PositionCount { found: self.positions.len(), expected, frames: f, vertices: v });
        }
        if self.times.len() != f {
            return Err(ModelError::TimeCount { found: self.times.len(), expected: f });
        }
        for (t, tri) in self.triangles.iter().enumerate() {
            for &i in tri {
                if i as usize >= v {
                    return Err(ModelError::IndexOutOfRange { triangle: t, vertex: i, vertices: v });
                }
            }
        }
        if let Some(i) = self.positions.iter().position(|x| !x.is_finite()) {
            return Err(ModelError::NotFinite { frame: i / 3 / v.max(1), vertex: (i / 3) % v.max(1) });
        }
        Ok(())
    }

    /// The positions of frame `f` (V × 3 floats).
    pub fn frame(&self, f: usize) -> &[f32] {
        let n = self.vertex_count * 3;
        &self.positions[f * n..(f + 1) * n]
    }

    /// Mutable positions of frame `f`.
    pub fn frame_mut(&mut self, f: usize) -> &mut [f32] {
        let n = self.vertex_count * 3;
        &mut self.positions[f * n..(f + 1) * n]
    }

    /// Position of vertex `v` in frame `f`.
    pub fn position(&self, f: usize, v: usize) -> [f32; 3] {
        let i = (f * self.vertex_count + v) * 3;
        [self.positions[i], self.positions[i + 1], self.positions[i + 2]]
    }

    /// The trajectory of vertex `v`: its 3F coordinates, frame by frame.
    pub fn trajectory(&self, v: usize) -> Vec<f32> {
        (0..self.frame_count).flat_map(|f| self.position(f, v)).collect()
    }

    /// Welds vertices whose positions are equal (bitwise) in every frame.
    pub fn weld(&self) -> Welding {
        Welding::new(self)
    }
}

/// A map from the vertices of an animation to welded vertices: those whose
/// positions are bitwise equal in every frame share one welded vertex.
///
/// Geometry work (connectivity, neighbourhoods, STED edges) uses the welded mesh;
/// the glTF vertex layout of the output stays as it was through this map.
#[derive(Clone, Debug, PartialEq)]
pub struct Welding {
    /// For each original vertex, its welded vertex.
    pub welded_of: Vec<u32>,
    /// For each welded vertex, the first original vertex that maps to it.
    pub representative: Vec<u32>,
}

impl Welding {
    fn new(anim: &Animation) -> Self {
        let (v, f) = (anim.vertex_count, anim.frame_count);
        // Hash each trajectory's bits; compare exactly on collision.
        let key = |i: usize| -> u64 {
            let mut h: u64 = 0xcbf2_9ce4_8422_2325;
            for fr in 0..f {
                for c in anim.position(fr, i) {
                    h ^= c.to_bits() as u64;
                    h = h.wrapping_mul(0x0100_0000_01b3);
                }
            }
            h
        };
        let same = |a: usize, b: usize| (0..f).all(|fr| {
            let (p, q) = (anim.position(fr, a), anim.position(fr, b));
            (0..3).all(|c| p[c].to_bits() == q[c].to_bits())
        });
        let mut buckets: HashMap<u64, Vec<u32>> = HashMap::new();
        let mut welded_of = Vec::with_capacity(v);
        let mut representative = Vec::new();
        for i in 0..v {
            let bucket = buckets.entry(key(i)).or_default();
            let found = bucket.iter().copied().find(|&w| same(representative[w as usize] as usize, i));
            match found {
                Some(w) => welded_of.push(w),
                None => {
                    let w = representative.len() as u32;
                    representative.push(i as u32);
                    bucket.push(w);
                    welded_of.push(w);
                }
            }
        }
        Welding { welded_of, representative }
    }

    /// Number of welded vertices.
    pub fn welded_count(&self) -> usize {
        self.representative.len()
    }

    /// True when no two vertices were welded.
    pub fn is_identity(&self) -> bool {
        self.representative.len() == self.welded_of.len()
    }

    /// The triangles mapped to welded vertices (degenerate ones, with a repeated
    /// welded vertex, are kept: callers decide).
    pub fn triangles(&self, triangles: &[[u32; 3]]) -> Vec<[u32; 3]> {
        triangles.iter().map(|t| t.map(|i| self.welded_of[i as usize])).collect()
    }

    /// The animation restricted to welded vertices (positions of representatives).
    pub fn welded_animation(&self, anim: &Animation) -> Animation {
        let w = self.welded_count();
        let mut positions = Vec::with_capacity(w * anim.frame_count * 3);
        for f in 0..anim.frame_count {
            for &r in &self.representative {
                positions.extend_from_slice(&anim.position(f, r as usize));
            }
        }
        Animation {
            vertex_count: w,
            frame_count: anim.frame_count,
            positions,
            triangles: self.triangles(&anim.triangles),
            times: anim.times.clone(),
            source: anim.source.clone(),
        }
    }

    /// Expands per-welded-vertex frames back to the original layout.
    pub fn unweld_positions(&self, welded_positions: &[f32], frames: usize) -> Vec<f32> {
        let w = self.welded_count();
        let v = self.welded_of.len();
        let mut out = Vec::with_capacity(v * frames * 3);
        for f in 0..frames {
            for &wi in &self.welded_of {
                let i = (f * w + wi as usize) * 3;
                out.extend_from_slice(&welded_positions[i..i + 3]);
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn soup() -> Animation {
        // Two triangles sharing an edge, stored as a soup of 6 vertices; 2 frames.
        let f0 = [0., 0., 0., 1., 0., 0., 0., 1., 0., 1., 0., 0., 1., 1., 0., 0., 1., 0.];
        let mut positions = f0.to_vec();
        positions.extend(f0.iter().map(|x| x * 2.0));
        Animation {
            vertex_count: 6,
            frame_count: 2,
            positions,
            triangles: vec![[0, 1, 2], [3, 4, 5]],
            times: vec![0.0, 1.0],
            source: Source::default(),
        }
    }

    #[test]
    fn welds_equal_trajectories() {
        let a = soup();
        a.validate().unwrap();
        let w = a.weld();
        assert_eq!(w.welded_count(), 4);
        assert_eq!(w.welded_of, vec![0, 1, 2, 1, 3, 2]);
        assert_eq!(w.triangles(&a.triangles), vec![[0, 1, 2], [1, 3, 2]]);
        let wa = w.welded_animation(&a);
        assert_eq!(w.unweld_positions(&wa.positions, 2), a.positions);
    }

    #[test]
    fn does_not_weld_vertices_that_part_later() {
        let mut a = soup();
        a.frame_mut(1)[3 * 3] = 7.0; // vertex 3 leaves vertex 1 in frame 1
        assert_eq!(a.weld().welded_count(), 5);
    }

    #[test]
    fn validate_reports_bad_shapes() {
        let mut a = soup();
        a.triangles.push([0, 1, 9]);
        assert!(matches!(a.validate(), Err(ModelError::IndexOutOfRange { vertex: 9, .. })));
        let mut b = soup();
        b.positions[4] = f32::NAN;
        assert_eq!(b.validate(), Err(ModelError::NotFinite { frame: 0, vertex: 1 }));
    }
}
