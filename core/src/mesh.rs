//! Triangle meshes for rendering and export: the body split along its UV seams, with vertex normals and skin.

use crate::body::BodyModel;
use glam::{Vec2, Vec3};
use std::collections::HashMap;

/// A mesh whose vertices each carry one UV: body vertices on a UV seam appear once per UV.
#[derive(Clone, Debug)]
pub struct SkinnedMesh {
    pub positions: Vec<Vec3>,
    pub normals: Vec<Vec3>,
    pub uvs: Vec<Vec2>,
    pub triangles: Vec<[u32; 3]>,
    pub joints: Vec<[u8; 4]>,
    pub weights: Vec<[f32; 4]>,
    /// Body vertex each mesh vertex was split from.
    pub source_vertex: Vec<u32>,
}

/// How the body's (vertex, uv) corners map to seam-split mesh vertices. Depends only on the topology.
#[derive(Clone, Debug)]
pub struct SeamSplit {
    pub source_vertex: Vec<u32>,
    pub source_uv: Vec<u32>,
    pub triangles: Vec<[u32; 3]>,
}

impl SeamSplit {
    pub fn of(model: &BodyModel) -> SeamSplit {
        let mut index: HashMap<(u32, u32), u32> = HashMap::new();
        let (mut source_vertex, mut source_uv) = (Vec::new(), Vec::new());
        let triangles = model
            .triangles
            .iter()
            .zip(&model.triangle_uvs)
            .map(|(tri, uvs)| {
                std::array::from_fn(|k| {
                    *index.entry((tri[k], uvs[k])).or_insert_with(|| {
                        source_vertex.push(tri[k]);
                        source_uv.push(uvs[k]);
                        (source_vertex.len() - 1) as u32
                    })
                })
            })
            .collect();
        SeamSplit { source_vertex, source_uv, triangles }
    }
}

/// Axis-aligned bounds (lowest and highest corner) of `points`.
pub fn bounds_of(points: &[Vec3]) -> (Vec3, Vec3) {
    points.iter().fold((Vec3::splat(f32::MAX), Vec3::splat(f32::MIN)), |(lo, hi), &p| (lo.min(p), hi.max(p)))
}

/// Area-weighted vertex normals; a vertex with no area around it gets +Y rather than NaN.
pub fn vertex_normals(positions: &[Vec3], triangles: &[[u32; 3]]) -> Vec<Vec3> {
    let mut normals = vec![Vec3::ZERO; positions.len()];
    for t in triangles {
        let [a, b, c] = t.map(|i| positions[i as usize]);
        let n = (b - a).cross(c - a); // length = twice the area
        for &i in t {
            normals[i as usize] += n;
        }
    }
    normals.into_iter().map(|n| n.try_normalize().unwrap_or(Vec3::Y)).collect()
}

/// Vertex normals averaged with their edge neighbours' `passes` times: what the normal of a bumpy reconstructed
/// surface is at the scale of a few edges (shading and chart labels would otherwise follow every bump).
pub fn smoothed_vertex_normals(positions: &[Vec3], triangles: &[[u32; 3]], passes: usize) -> Vec<Vec3> {
    let mut n = vertex_normals(positions, triangles);
    let edges = crate::topology::EdgeTable::of(triangles).edges;
    for _ in 0..passes {
        let mut sum = n.clone();
        for &[a, b] in &edges {
            sum[a as usize] += n[b as usize];
            sum[b as usize] += n[a as usize];
        }
        n = sum.iter().map(|s| s.normalize_or_zero()).collect();
    }
    n
}

/// Vertex normals of a seam-split mesh: vertices at the same position share one normal, so seams do not show.
pub fn vertex_normals_welded(positions: &[Vec3], triangles: &[[u32; 3]]) -> Vec<Vec3> {
    let mut order: Vec<u32> = (0..positions.len() as u32).collect();
    let key = |p: Vec3| p.to_array().map(f32::to_bits);
    order.sort_unstable_by_key(|&v| key(positions[v as usize]));
    let mut weld = vec![0u32; positions.len()];
    let mut i = 0;
    while i < order.len() {
        let mut j = i;
        while j < order.len() && key(positions[order[j] as usize]) == key(positions[order[i] as usize]) {
            weld[order[j] as usize] = order[i];
            j += 1;
        }
        i = j;
    }
    let welded: Vec<[u32; 3]> = triangles.iter().map(|t| t.map(|v| weld[v as usize])).collect();
    let normals = vertex_normals(positions, &welded);
    (0..positions.len()).map(|v| normals[weld[v] as usize]).collect()
}

impl SkinnedMesh {
    /// The body mesh from model vertices (shaped, posed or not), with normals computed across seams so that
    /// split vertices share one normal and the seams do not show.
    pub fn from_body(model: &BodyModel, split: &SeamSplit, vertices: &[Vec3]) -> SkinnedMesh {
        let body = &vertices[..model.body_vertex_count];
        let body_normals = vertex_normals(body, &model.triangles);
        let gather = |f: &dyn Fn(usize) -> Vec3| split.source_vertex.iter().map(|&v| f(v as usize)).collect::<Vec<_>>();
        SkinnedMesh {
            positions: gather(&|v| body[v]),
            normals: gather(&|v| body_normals[v]),
            uvs: split.source_uv.iter().map(|&t| model.uvs[t as usize]).collect(),
            triangles: split.triangles.clone(),
            joints: split.source_vertex.iter().map(|&v| model.skin_joints[v as usize]).collect(),
            weights: split.source_vertex.iter().map(|&v| model.skin_weights[v as usize]).collect(),
            source_vertex: split.source_vertex.clone(),
        }
    }

    /// Axis-aligned bounds of the positions.
    pub fn bounds(&self) -> (Vec3, Vec3) {
        bounds_of(&self.positions)
    }

    /// The same mesh with new positions for its body vertices (a posed body), normals recomputed.
    pub fn with_body_positions(&self, model: &BodyModel, vertices: &[Vec3]) -> SkinnedMesh {
        let body = &vertices[..model.body_vertex_count];
        let body_normals = vertex_normals(body, &model.triangles);
        SkinnedMesh {
            positions: self.source_vertex.iter().map(|&v| body[v as usize]).collect(),
            normals: self.source_vertex.iter().map(|&v| body_normals[v as usize]).collect(),
            ..self.clone()
        }
    }
}

/// Signed volume enclosed by a closed triangle mesh (positive when triangles wind counter-clockwise outward).
pub fn signed_volume(positions: &[Vec3], triangles: &[[u32; 3]]) -> f32 {
    triangles
        .iter()
        .map(|t| {
            let [a, b, c] = t.map(|i| positions[i as usize]);
            a.dot(b.cross(c)) / 6.0
        })
        .sum()
}

/// A geodesic unit sphere: the icosahedron subdivided `subdivisions` times (each triangle into 4, new vertices
/// pushed onto the sphere), counter-clockwise outward. 20 * 4^n triangles.
pub fn icosphere(subdivisions: u32) -> (Vec<Vec3>, Vec<[u32; 3]>) {
    let t = (1.0 + 5f32.sqrt()) / 2.0;
    let mut positions: Vec<Vec3> = [
        [-1.0, t, 0.0],
        [1.0, t, 0.0],
        [-1.0, -t, 0.0],
        [1.0, -t, 0.0],
        [0.0, -1.0, t],
        [0.0, 1.0, t],
        [0.0, -1.0, -t],
        [0.0, 1.0, -t],
        [t, 0.0, -1.0],
        [t, 0.0, 1.0],
        [-t, 0.0, -1.0],
        [-t, 0.0, 1.0],
    ]
    .iter()
    .map(|p| Vec3::from_array(*p).normalize())
    .collect();
    let mut triangles: Vec<[u32; 3]> = vec![
        [0, 11, 5],
        [0, 5, 1],
        [0, 1, 7],
        [0, 7, 10],
        [0, 10, 11],
        [1, 5, 9],
        [5, 11, 4],
        [11, 10, 2],
        [10, 7, 6],
        [7, 1, 8],
        [3, 9, 4],
        [3, 4, 2],
        [3, 2, 6],
        [3, 6, 8],
        [3, 8, 9],
        [4, 9, 5],
        [2, 4, 11],
        [6, 2, 10],
        [8, 6, 7],
        [9, 8, 1],
    ];
    for _ in 0..subdivisions {
        let mut midpoints: HashMap<(u32, u32), u32> = HashMap::new();
        let mut midpoint = |a: u32, b: u32, positions: &mut Vec<Vec3>| {
            *midpoints.entry((a.min(b), a.max(b))).or_insert_with(|| {
                positions.push(((positions[a as usize] + positions[b as usize]) * 0.5).normalize());
                positions.len() as u32 - 1
            })
        };
        triangles = triangles
            .iter()
            .flat_map(|&[a, b, c]| {
                let (ab, bc, ca) =
                    (midpoint(a, b, &mut positions), midpoint(b, c, &mut positions), midpoint(c, a, &mut positions));
                [[a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca]]
            })
            .collect();
    }
    (positions, triangles)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn icosphere_is_a_closed_outward_unit_sphere() {
        let (v, f) = icosphere(3);
        assert_eq!((v.len(), f.len()), (642, 1280));
        assert!(v.iter().all(|p| (p.length() - 1.0).abs() < 1e-6));
        // Euler characteristic of a sphere, and a volume just under the ball's.
        let mut edges = std::collections::HashSet::new();
        for t in &f {
            for k in 0..3 {
                edges.insert((t[k].min(t[(k + 1) % 3]), t[k].max(t[(k + 1) % 3])));
            }
        }
        assert_eq!(v.len() as i64 - edges.len() as i64 + f.len() as i64, 2);
        let volume = signed_volume(&v, &f);
        let ball = 4.0 / 3.0 * std::f32::consts::PI;
        assert!(volume > 0.97 * ball && volume < ball, "{volume}");
    }
}
