//! The one edge table of a triangle mesh: unique undirected edges, how often each is used in each direction,
//! and the triangle across each triangle edge. Built by sorting the 3·T directed half-edges (no hash map), so it
//! is cheap enough to rebuild every iteration for meshes whose connectivity changes (marching tetrahedra).
//! Edge statistics (`dmtet::Topology`), antialiasing adjacency (`render::diff::Topology`) and the Laplacian
//! of the geometry stage all read it.

use crate::render::raster::NO_TRIANGLE;

#[derive(Clone, Debug, Default)]
pub struct EdgeTable {
    /// Unique edges (low, high), sorted.
    pub edges: Vec<[u32; 2]>,
    /// Per edge: (uses low -> high, uses high -> low).
    pub uses: Vec<(u32, u32)>,
    /// Per triangle, the edge index of its edge k = (v_k, v_{k+1}).
    pub triangle_edges: Vec<[u32; 3]>,
}

impl EdgeTable {
    pub fn of(triangles: &[[u32; 3]]) -> EdgeTable {
        // Key: (low << 32 | high), value: triangle * 3 + k; sorting the keys groups the uses of each edge.
        let mut half: Vec<(u64, u32)> = Vec::with_capacity(triangles.len() * 3);
        for (t, tri) in triangles.iter().enumerate() {
            for k in 0..3 {
                let (a, b) = (tri[k], tri[(k + 1) % 3]);
                half.push((((a.min(b) as u64) << 32) | a.max(b) as u64, (t * 3 + k) as u32));
            }
        }
        half.sort_unstable();
        let mut table = EdgeTable {
            edges: Vec::with_capacity(half.len() / 2 + 1),
            uses: Vec::with_capacity(half.len() / 2 + 1),
            triangle_edges: vec![[0; 3]; triangles.len()],
        };
        let mut i = 0;
        while i < half.len() {
            let key = half[i].0;
            let (lo, hi) = ((key >> 32) as u32, key as u32);
            let e = table.edges.len() as u32;
            let mut uses = (0, 0);
            while i < half.len() && half[i].0 == key {
                let slot = half[i].1 as usize;
                let (t, k) = (slot / 3, slot % 3);
                table.triangle_edges[t][k] = e;
                if triangles[t][k] == lo {
                    uses.0 += 1
                } else {
                    uses.1 += 1
                }
                i += 1;
            }
            table.edges.push([lo, hi]);
            table.uses.push(uses);
        }
        table
    }

    /// The triangle across edge k of each triangle, or [`NO_TRIANGLE`] on a boundary or non-manifold edge.
    pub fn neighbours(&self) -> Vec<[u32; 3]> {
        // First and second user of each edge.
        let mut users = vec![[NO_TRIANGLE; 2]; self.edges.len()];
        let mut count = vec![0u8; self.edges.len()];
        for (t, es) in self.triangle_edges.iter().enumerate() {
            for &e in es {
                let c = &mut count[e as usize];
                if (*c as usize) < 2 {
                    users[e as usize][*c as usize] = t as u32;
                }
                *c = c.saturating_add(1);
            }
        }
        self.triangle_edges
            .iter()
            .enumerate()
            .map(|(t, es)| {
                es.map(|e| {
                    let e = e as usize;
                    if count[e] != 2 {
                        NO_TRIANGLE
                    } else if users[e][0] == t as u32 {
                        users[e][1]
                    } else {
                        users[e][0]
                    }
                })
            })
            .collect()
    }
}
