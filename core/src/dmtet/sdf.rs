//! Exact signed distance of a triangle mesh: the magnitude is the exact closest-point distance (the BVH of
//! [`crate::eval::surface::SurfaceIndex`]), the sign comes from the generalised winding number w(p) (Jacobson et al.
//! 2013), evaluated hierarchically (Barill et al. 2018: far clusters as dipoles, near triangles exactly).
//!
//! Convention: negative inside, positive outside; outward (counter-clockwise) triangles. A point is inside when
//! w(p) >= 0.5. For a closed, consistently oriented mesh w is 0 or 1 away from the surface, so the sign is exact.
//! For an open mesh (holes at eyes or mouth, a cut) w varies smoothly across the holes, and w >= 0.5 is the
//! robust "closed up" inside: the holes are filled by the minimal-jump surface of w, never by a flood fill leaking
//! through them. [`MeshSdf::topology`] reports boundary and non-manifold edges so callers can decide.

use crate::eval::surface::{Surface, SurfaceIndex};
use crate::{Error, Result};
use glam::{DVec3, Vec3};
use rayon::prelude::*;

/// Edge statistics of a triangle mesh.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct Topology {
    pub edges: usize,
    /// Edges used by exactly one triangle (holes).
    pub boundary_edges: usize,
    /// Edges used by three or more triangles.
    pub non_manifold_edges: usize,
    /// Edges used twice in the same direction (neighbouring triangles with opposite orientation).
    pub inconsistent_edges: usize,
}

impl Topology {
    pub fn of(triangles: &[[u32; 3]]) -> Topology {
        let table = crate::topology::EdgeTable::of(triangles);
        let mut topo = Topology { edges: table.edges.len(), ..Default::default() };
        for &(f, r) in &table.uses {
            match f + r {
                1 => topo.boundary_edges += 1,
                2 if f != 1 => topo.inconsistent_edges += 1,
                2 => {}
                _ => topo.non_manifold_edges += 1,
            }
        }
        topo
    }

    /// Closed, 2-manifold and consistently oriented: every edge used once in each direction.
    pub fn is_closed_manifold(&self) -> bool {
        self.boundary_edges == 0 && self.non_manifold_edges == 0 && self.inconsistent_edges == 0
    }
}

#[derive(Clone, Copy, Debug)]
struct WNode {
    /// Area-weighted centroid of the triangles below.
    centre: DVec3,
    /// Sum of the area vectors (½ (b−a)×(c−a)): the dipole moment of the cluster.
    area_vector: DVec3,
    /// Radius of the ball around `centre` holding the cluster.
    radius: f64,
    first: u32,
    count: u32,
}

const LEAF: usize = 4;
/// Far-field test: a cluster is a dipole when seen from farther than BETA radii (Barill et al. use 2 with second-order terms; 3 keeps first order within ~1%).
const BETA: f64 = 3.0;

/// Hierarchy for the generalised winding number.
#[derive(Clone, Debug)]
pub struct WindingTree {
    nodes: Vec<WNode>,
    corners: Vec<[DVec3; 3]>,
}

impl WindingTree {
    pub fn build(positions: &[Vec3], triangles: &[[u32; 3]]) -> WindingTree {
        let tri: Vec<[DVec3; 3]> = triangles.iter().map(|t| t.map(|i| positions[i as usize].as_dvec3())).collect();
        let cent: Vec<DVec3> = tri.iter().map(|[a, b, c]| (*a + *b + *c) / 3.0).collect();
        let mut order: Vec<u32> = (0..tri.len() as u32).collect();
        let blank = WNode { centre: DVec3::ZERO, area_vector: DVec3::ZERO, radius: 0.0, first: 0, count: 0 };
        let mut nodes = vec![blank];
        let mut work = vec![(0usize, 0usize, tri.len())];
        while let Some((node, start, end)) = work.pop() {
            let (mut lo, mut hi) = (DVec3::splat(f64::INFINITY), DVec3::splat(f64::NEG_INFINITY));
            let (mut clo, mut chi) = (lo, hi);
            let (mut wsum, mut csum, mut avec) = (0.0, DVec3::ZERO, DVec3::ZERO);
            for &t in &order[start..end] {
                let [a, b, c] = tri[t as usize];
                for v in [a, b, c] {
                    lo = lo.min(v);
                    hi = hi.max(v);
                }
                clo = clo.min(cent[t as usize]);
                chi = chi.max(cent[t as usize]);
                let n = 0.5 * (b - a).cross(c - a);
                let area = n.length();
                wsum += area;
                csum += area * cent[t as usize];
                avec += n;
            }
            let centre = if wsum > 0.0 { csum / wsum } else { 0.5 * (lo + hi) };
            let radius = (centre - lo).abs().max((hi - centre).abs()).length();
            nodes[node] = WNode { centre, area_vector: avec, radius, first: start as u32, count: (end - start) as u32 };
            let extent = chi - clo;
            if end - start <= LEAF || extent.max_element() <= 0.0 {
                continue;
            }
            let axis = if extent.x >= extent.y && extent.x >= extent.z {
                0
            } else if extent.y >= extent.z {
                1
            } else {
                2
            };
            let mid = start + (end - start) / 2;
            order[start..end].select_nth_unstable_by(mid - start, |&x, &y| {
                cent[x as usize][axis].total_cmp(&cent[y as usize][axis])
            });
            let left = nodes.len();
            nodes.push(blank);
            nodes.push(blank);
            nodes[node].first = left as u32;
            nodes[node].count = 0;
            work.push((left, start, mid));
            work.push((left + 1, mid, end));
        }
        WindingTree { nodes, corners: order.iter().map(|&t| tri[t as usize]).collect() }
    }

    /// Generalised winding number at `p`: 1 inside a closed outward mesh, 0 outside, ½ on its surface.
    pub fn winding_number(&self, p: Vec3) -> f64 {
        let p = p.as_dvec3();
        let mut omega = 0.0;
        let mut stack: Vec<u32> = Vec::with_capacity(64);
        stack.push(0);
        while let Some(i) = stack.pop() {
            let n = &self.nodes[i as usize];
            let r = n.centre - p;
            let d = r.length();
            if d > BETA * n.radius {
                // Dipole: solid angle of a small oriented area seen from afar.
                omega += n.area_vector.dot(r) / (d * d * d);
            } else if n.count > 0 {
                for [a, b, c] in &self.corners[n.first as usize..(n.first + n.count) as usize] {
                    omega += triangle_solid_angle(*a - p, *b - p, *c - p);
                }
            } else {
                stack.push(n.first);
                stack.push(n.first + 1);
            }
        }
        omega / (4.0 * std::f64::consts::PI)
    }
}

/// Signed solid angle of triangle (a, b, c) seen from the origin (Van Oosterom & Strackee 1983).
fn triangle_solid_angle(a: DVec3, b: DVec3, c: DVec3) -> f64 {
    let (la, lb, lc) = (a.length(), b.length(), c.length());
    let num = a.dot(b.cross(c));
    let den = la * lb * lc + a.dot(b) * lc + a.dot(c) * lb + b.dot(c) * la;
    2.0 * num.atan2(den)
}

/// Signed distance to a triangle mesh (see the module documentation for the sign of open meshes).
#[derive(Clone, Debug)]
pub struct MeshSdf {
    index: SurfaceIndex,
    winding: WindingTree,
    topology: Topology,
}

impl MeshSdf {
    /// Errors for an empty mesh, indices out of range, non-finite vertices or zero total area. Open and
    /// non-manifold meshes are accepted (see [`MeshSdf::topology`]).
    pub fn new(positions: &[Vec3], triangles: &[[u32; 3]]) -> Result<MeshSdf> {
        let surface = Surface::new("SDF input", positions, triangles)?;
        if let Some(t) = triangles.iter().position(|t| t[0] == t[1] || t[1] == t[2] || t[0] == t[2]) {
            return Err(Error::Invalid(format!("SDF input mesh: triangle {t} repeats a vertex ({:?})", triangles[t])));
        }
        Ok(MeshSdf {
            index: SurfaceIndex::build(&surface),
            winding: WindingTree::build(positions, triangles),
            topology: Topology::of(triangles),
        })
    }

    /// Like [`MeshSdf::new`] but refuses anything that is not a closed, consistently oriented 2-manifold.
    pub fn new_closed(positions: &[Vec3], triangles: &[[u32; 3]]) -> Result<MeshSdf> {
        let sdf = MeshSdf::new(positions, triangles)?;
        let t = sdf.topology;
        if !t.is_closed_manifold() {
            return Err(Error::Invalid(format!(
                "SDF input mesh is not a closed oriented 2-manifold: {} boundary, {} non-manifold, {} inconsistently \
                 oriented edges of {}",
                t.boundary_edges, t.non_manifold_edges, t.inconsistent_edges, t.edges
            )));
        }
        Ok(sdf)
    }

    pub fn topology(&self) -> Topology {
        self.topology
    }

    pub fn winding_number(&self, p: Vec3) -> f64 {
        self.winding.winding_number(p)
    }

    pub fn unsigned_distance(&self, p: Vec3) -> f32 {
        self.index.closest(p).distance
    }

    /// Negative inside (w >= ½), positive outside; a non-finite point gives +inf.
    pub fn signed_distance(&self, p: Vec3) -> f32 {
        let d = self.index.closest(p).distance;
        if !d.is_finite() {
            return f32::INFINITY;
        }
        if self.winding.winding_number(p) >= 0.5 { -d } else { d }
    }

    /// Many points in parallel (each query independent, so the result does not depend on the thread count).
    pub fn signed_distances(&self, points: &[Vec3]) -> Vec<f32> {
        points.par_iter().map(|&p| self.signed_distance(p)).collect()
    }
}
