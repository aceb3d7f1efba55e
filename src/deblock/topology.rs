//! Everything the deblocking needs that depends only on triangles and cluster labels,
//! computed once per animation: border triangles β, per cluster its wedges, boundary
//! vertices and vertex list. Per frame only arithmetic remains.

use super::DeblockError;

/// One wedge W: a β triangle of the processed cluster and a Σ triangle sharing its edge
/// `(a, b)`. The parallelogram rule predicts the β triangle's tip (a boundary vertex of the
/// cluster) as `a + b − c`, where `c` is the Σ triangle's vertex opposite the shared edge.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct Wedge {
    pub a: u32,
    pub b: u32,
    pub c: u32,
}

/// The precomputed neighbourhood of one cluster.
#[derive(Clone, Debug, Default)]
pub(crate) struct ClusterTopology {
    /// All vertices of the cluster (ascending); the rigid move is applied to them.
    pub vertices: Vec<u32>,
    /// Boundary vertices: tips of the cluster's wedges (ascending, distinct).
    pub boundary: Vec<u32>,
    /// Wedges of `boundary[i]` are `wedges[wedge_start[i]..wedge_start[i + 1]]`.
    pub wedge_start: Vec<u32>,
    pub wedges: Vec<Wedge>,
}

/// Topology of the deblocking: see [`DeblockTopology::new`].
#[derive(Clone, Debug)]
pub struct DeblockTopology {
    pub(crate) vertex_count: usize,
    /// Distinct labels, ascending; the dense cluster index `k` stands for `labels[k]`.
    pub(crate) labels: Vec<u32>,
    /// Dense cluster index of each vertex.
    pub(crate) vertex_cluster: Vec<u32>,
    pub(crate) border_triangles: Vec<u32>,
    /// Edges of the border triangles (each once), for the scale of the per-frame floor.
    pub(crate) border_edges: Vec<[u32; 2]>,
    pub(crate) clusters: Vec<ClusterTopology>,
}

impl DeblockTopology {
    /// Builds the topology from the mesh connectivity and one cluster label per vertex.
    ///
    /// Definitions (section 3.1 of the paper, made exact here):
    /// - **Border triangles β**: triangles whose three vertices do not all carry the same label.
    /// - A **β triangle of cluster C** is a border triangle with exactly one vertex in C, its
    ///   *tip*; the edge opposite the tip then lies wholly outside C.
    /// - A **Σ triangle of cluster C** is a triangle with *no* vertex in C that shares that
    ///   outside edge. The paper says Σ lies "out of the processed candidate cluster", "from
    ///   adjacent clusters"; we read "out of" strictly (no vertex in C), so a prediction never
    ///   depends on the positions of the cluster it is meant to move. A useful consequence:
    ///   moving C does not change its own predictions, so choosing C twice in a row is a no-op.
    ///   (β triangles with two vertices in C have no edge wholly outside C, so they form no wedge.)
    /// - A **wedge** is one (β, Σ) pair; an edge shared by more than two triangles (non-manifold)
    ///   gives one wedge per Σ triangle on it. The **boundary vertices** of C are the tips of its
    ///   wedges; each has at least one force.
    ///
    /// Degenerate triangles (a repeated vertex index) are ignored. Labels need not be dense;
    /// clusters are indexed by the ascending order of their distinct labels.
    pub fn new(vertex_count: usize, triangles: &[[u32; 3]], labels: &[u32]) -> Result<Self, DeblockError> {
        if labels.len() != vertex_count {
            return Err(DeblockError::LabelCount { found: labels.len(), expected: vertex_count });
        }
        for (t, tri) in triangles.iter().enumerate() {
            for &v in tri {
                if v as usize >= vertex_count {
                    return Err(DeblockError::IndexOutOfRange { triangle: t, vertex: v, vertices: vertex_count });
                }
            }
        }
        let mut distinct = labels.to_vec();
        distinct.sort_unstable();
        distinct.dedup();
        // (`distinct` is sorted and holds every label, so the search always finds it.)
        let vertex_cluster: Vec<u32> = labels.iter().map(|l| distinct.partition_point(|d| d < l) as u32).collect();

        let mut clusters = vec![ClusterTopology::default(); distinct.len()];
        for (v, &k) in vertex_cluster.iter().enumerate() {
            clusters[k as usize].vertices.push(v as u32);
        }

        let cl = |v: u32| vertex_cluster[v as usize];

        let edge_triangles = EdgeTriangles::new(vertex_count, triangles);

        let mut border_triangles = Vec::new();
        let mut border_edges = Vec::new();
        // (cluster, tip, wedge) triples, gathered then grouped.
        let mut found: Vec<(u32, u32, Wedge)> = Vec::new();
        for (t, tri) in triangles.iter().enumerate() {
            if !proper(tri) || (cl(tri[0]) == cl(tri[1]) && cl(tri[1]) == cl(tri[2])) {
                continue;
            }
            border_triangles.push(t as u32);
            for k in 0..3 {
                border_edges.push(key(tri[k], tri[(k + 1) % 3]));
                let (tip, a, b) = (tri[k], tri[(k + 1) % 3], tri[(k + 2) % 3]);
                let c_tip = cl(tip);
                if cl(a) == c_tip || cl(b) == c_tip {
                    continue;
                }
                for s in edge_triangles.on(key(a, b)) {
                    if s as usize == t {
                        continue;
                    }
                    let sigma = triangles[s as usize];
                    if sigma.iter().any(|&v| cl(v) == c_tip) {
                        continue;
                    }
                    // The Σ vertex opposite the shared edge.
                    if let Some(&c) = sigma.iter().find(|&&v| v != a && v != b) {
                        found.push((c_tip, tip, Wedge { a, b, c }));
                    }
                }
            }
        }
        border_edges.sort_unstable();
        border_edges.dedup();
        // Stable sort: within one tip, wedges stay in triangle order.
        found.sort_by_key(|&(k, tip, _)| (k, tip));
        for (k, tip, w) in found {
            let ct = &mut clusters[k as usize];
            if ct.boundary.last() != Some(&tip) {
                ct.boundary.push(tip);
                ct.wedge_start.push(ct.wedges.len() as u32);
            }
            ct.wedges.push(w);
        }
        for ct in &mut clusters {
            ct.wedge_start.push(ct.wedges.len() as u32);
        }
        Ok(Self {
            vertex_count,
            labels: distinct,
            vertex_cluster,
            border_triangles,
            border_edges: border_edges.into_iter().map(|(a, b)| [a, b]).collect(),
            clusters,
        })
    }

    /// Indices (into the triangle list) of the border triangles β.
    pub fn border_triangles(&self) -> &[u32] {
        &self.border_triangles
    }

    /// Number of distinct cluster labels.
    pub fn cluster_count(&self) -> usize {
        self.labels.len()
    }

    /// Number of vertices V the topology was built for.
    pub fn vertex_count(&self) -> usize {
        self.vertex_count
    }

    /// The distinct labels in ascending order: cluster index `k` (as used by per-cluster
    /// flags and transforms) stands for label `labels()[k]`.
    pub fn labels(&self) -> &[u32] {
        &self.labels
    }

    /// Cluster index of vertex `v` (`None` when out of range).
    pub fn cluster_index(&self, v: usize) -> Option<usize> {
        self.vertex_cluster.get(v).map(|&k| k as usize)
    }

    /// Boundary vertices of cluster index `k` (tips of its wedges), ascending.
    pub fn boundary_vertices(&self, k: usize) -> &[u32] {
        self.clusters.get(k).map_or(&[], |c| &c.boundary)
    }

    /// Number of wedges of cluster index `k`.
    pub fn wedge_count(&self, k: usize) -> usize {
        self.clusters.get(k).map_or(0, |c| c.wedges.len())
    }
}

/// A triangle with three distinct corners (degenerate ones have no wedges).
fn proper(tri: &[u32; 3]) -> bool {
    tri[0] != tri[1] && tri[1] != tri[2] && tri[0] != tri[2]
}

/// An undirected edge, smaller vertex first.
fn key(a: u32, b: u32) -> (u32, u32) {
    if a < b { (a, b) } else { (b, a) }
}

/// Edge → the proper triangles on it, bucketed by the edge's smaller vertex (counted, then
/// filled in triangle order: no sort and no map of small vectors, which was most of
/// [`DeblockTopology::new`]'s time). Each bucket holds (other vertex, triangle) pairs.
struct EdgeTriangles {
    start: Vec<u32>,
    entries: Vec<(u32, u32)>,
}

impl EdgeTriangles {
    /// `triangles` index vertices below `vertex_count` (checked by the caller).
    fn new(vertex_count: usize, triangles: &[[u32; 3]]) -> Self {
        let edges = || {
            triangles.iter().enumerate().filter(|(_, tri)| proper(tri)).flat_map(|(t, tri)| (0..3).map(move |k| (key(tri[k], tri[(k + 1) % 3]), t as u32)))
        };
        let mut start = vec![0u32; vertex_count + 1];
        for ((a, _), _) in edges() {
            start[a as usize + 1] += 1;
        }
        for v in 0..vertex_count {
            start[v + 1] += start[v];
        }
        let mut next = start.clone();
        let mut entries = vec![(0, 0); start[vertex_count] as usize];
        for ((a, b), t) in edges() {
            entries[next[a as usize] as usize] = (b, t);
            next[a as usize] += 1;
        }
        EdgeTriangles { start, entries }
    }

    /// The triangles on edge `e` (a key), ascending.
    fn on(&self, (a, b): (u32, u32)) -> impl Iterator<Item = u32> + '_ {
        let bucket = &self.entries[self.start[a as usize] as usize..self.start[a as usize + 1] as usize];
        bucket.iter().filter(move |&&(o, _)| o == b).map(|&(_, t)| t)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn edge_triangles_match_a_map_of_lists() {
        // Random soups with repeated, non-manifold and degenerate triangles.
        let mut next = crate::samples::soup_draws(11);
        for _ in 0..20 {
            let v = 4 + next(30);
            let tris: Vec<[u32; 3]> = (0..next(150)).map(|_| [next(v), next(v), next(v)]).collect();
            let mut map: std::collections::HashMap<(u32, u32), Vec<u32>> = Default::default();
            for (t, tri) in tris.iter().enumerate().filter(|(_, tri)| proper(tri)) {
                for k in 0..3 {
                    map.entry(key(tri[k], tri[(k + 1) % 3])).or_default().push(t as u32);
                }
            }
            let edges = EdgeTriangles::new(v as usize, &tris);
            for a in 0..v {
                for b in 0..v {
                    let want = map.get(&key(a, b)).cloned().unwrap_or_default();
                    assert_eq!(edges.on(key(a, b)).collect::<Vec<_>>(), want, "edge ({a}, {b})");
                }
            }
        }
    }
}
