//! Differentiable rendering in nvdiffrast's split (Laine et al. 2020, "Modular Primitives for High-Performance
//! Differentiable Rendering"): **rasterize** (forward only: triangle id per pixel, the project's one rasterizer),
//! **interpolate** (vertex attributes at pixels; gradients w.r.t. the attributes and, through the barycentrics,
//! w.r.t. vertex positions) and **antialias** (analytic blending across silhouette edges; the only source of
//! visibility gradients w.r.t. vertex positions).
//!
//! Positions are world space and the camera is fixed; where nvdiffrast differentiates through clip space, the
//! chain here goes world -> camera space (rotation) -> pixel (pinhole projection), which is the same map.
//! Perspective-correct barycentrics are written in camera space with the pixel's viewing ray `d`:
//! `e_i = d · (P_j × P_k)` for the cyclic triple (i, j, k), `b_i = e_i / Σ e` (the ray's intersection with the
//! triangle's plane; equal to the rasterizer's screen weights divided by depth and renormalised), which is smooth
//! in the vertices and needs no division by a projected depth.
//!
//! The math is generic over [`Float`] (f32 for work, f64 for the finite-difference checks); triangle ids come
//! from the f32 rasterizer and are held fixed, as visibility is piecewise constant. Per-pixel work runs on rayon;
//! gradients are scattered to vertices in pixel order on one thread, so results do not depend on the thread count.
//!
//! Antialiasing follows nvdiffrast's silhouette definition (an edge of one triangle, or between two triangles
//! facing opposite ways on screen); intersections of triangles are not antialiased. To find the silhouette when
//! triangles are smaller than pixels, it walks from the foreground pixel's triangle across interior edges along
//! the segment between the two pixel centres (at most [`MAX_WALK`] triangles).
//!
//! Degenerate input: triangles behind the camera, crossing the near plane, of zero screen area or with a
//! non-finite vertex are never rasterized (they get no pixels and no gradient); a ray parallel to its triangle's
//! plane gives that pixel no gradient; non-finite per-pixel contributions are dropped; indices out of range and
//! mismatched sizes are an [`Error`].

use super::raster::{NO_TRIANGLE, Rasterized, rasterize_parallel};
use crate::camera::Camera;
use crate::{Error, Result};
use glam::Vec3;
use rayon::prelude::*;

/// The scalar of the differentiable ops: the project's one scalar trait (f32 for work, f64 for the checks).
pub use crate::field::Real as Float;

pub type V3<T> = [T; 3];

#[inline(always)]
fn sub<T: Float>(a: V3<T>, b: V3<T>) -> V3<T> {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
#[inline(always)]
fn add_to<T: Float>(a: &mut V3<T>, b: V3<T>) {
    a[0] += b[0];
    a[1] += b[1];
    a[2] += b[2];
}
#[inline(always)]
fn scale<T: Float>(a: V3<T>, s: T) -> V3<T> {
    [a[0] * s, a[1] * s, a[2] * s]
}
#[inline(always)]
fn dot<T: Float>(a: V3<T>, b: V3<T>) -> T {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
#[inline(always)]
fn cross<T: Float>(a: V3<T>, b: V3<T>) -> V3<T> {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}
fn finite3<T: Float>(a: V3<T>) -> bool {
    a[0].is_finite() && a[1].is_finite() && a[2].is_finite()
}

/// Positions as arrays of any [`Float`].
pub fn to_arrays<T: Float>(positions: &[Vec3]) -> Vec<V3<T>> {
    positions.iter().map(|p| [T::from_f64(p.x as f64), T::from_f64(p.y as f64), T::from_f64(p.z as f64)]).collect()
}

/// The pinhole [`Camera`] in the ops' scalar: world-to-camera rotation (rows) and translation, intrinsics.
#[derive(Clone, Copy, Debug)]
pub struct DiffCamera<T> {
    pub width: u32,
    pub height: u32,
    pub fx: T,
    pub fy: T,
    pub cx: T,
    pub cy: T,
    pub rotation: [V3<T>; 3],
    pub translation: V3<T>,
}

impl<T: Float> DiffCamera<T> {
    pub fn new(c: &Camera) -> Self {
        let cols = c.world_to_camera.matrix3.to_cols_array_2d();
        let f = |v: f32| T::from_f64(v as f64);
        let t = c.world_to_camera.translation;
        DiffCamera {
            width: c.width,
            height: c.height,
            fx: f(c.fx),
            fy: f(c.fy),
            cx: f(c.cx),
            cy: f(c.cy),
            rotation: [0, 1, 2].map(|r| [f(cols[0][r]), f(cols[1][r]), f(cols[2][r])]),
            translation: [f(t.x), f(t.y), f(t.z)],
        }
    }

    pub fn to_camera(&self, p: V3<T>) -> V3<T> {
        let r = &self.rotation;
        [dot(r[0], p) + self.translation[0], dot(r[1], p) + self.translation[1], dot(r[2], p) + self.translation[2]]
    }

    /// A camera-space gradient as a world-space one (Rᵀ g).
    pub fn to_world_gradient(&self, g: V3<T>) -> V3<T> {
        let r = &self.rotation;
        let mut out = scale(r[0], g[0]);
        add_to(&mut out, scale(r[1], g[1]));
        add_to(&mut out, scale(r[2], g[2]));
        out
    }

    /// The viewing ray through the centre of pixel (x, y), camera space, with unit z.
    pub fn ray(&self, x: u32, y: u32) -> V3<T> {
        let half = T::from_f64(0.5);
        [(T::from_u32(x) + half - self.cx) / self.fx, (T::from_u32(y) + half - self.cy) / self.fy, T::ONE]
    }

    /// Pixel coordinates of a camera-space point.
    pub fn project(&self, p: V3<T>) -> [T; 2] {
        [self.fx * p[0] / p[2] + self.cx, self.fy * p[1] / p[2] + self.cy]
    }

    /// ∂L/∂(camera-space point) from ∂L/∂(pixel coordinates): the pinhole Jacobian transposed.
    pub fn project_backward(&self, p: V3<T>, g: [T; 2]) -> V3<T> {
        let inv_z = T::ONE / p[2];
        let (gx, gy) = (g[0] * self.fx * inv_z, g[1] * self.fy * inv_z);
        [gx, gy, -(gx * p[0] + gy * p[1]) * inv_z]
    }
}

/// Checks that every index is in range (the rasterizer would panic otherwise).
pub fn check_mesh(vertex_count: usize, triangles: &[[u32; 3]]) -> Result<()> {
    if let Some((t, tri)) =
        triangles.iter().enumerate().find(|(_, tri)| tri.iter().any(|&i| i as usize >= vertex_count))
    {
        return Err(Error::Invalid(format!(
            "differentiable rasterizer: triangle {t} {tri:?} indexes past the {vertex_count} vertices"
        )));
    }
    Ok(())
}

/// nvdiffrast's `rasterize`: the project's rasterizer (rows on rayon's threads), after checking the indices.
pub fn rasterize(camera: &Camera, positions: &[Vec3], triangles: &[[u32; 3]]) -> Result<Rasterized> {
    check_mesh(positions.len(), triangles)?;
    Ok(rasterize_parallel(camera, positions, triangles))
}

/// Edge adjacency for the silhouette test of [`Frame::antialias`] (nvdiffrast's topology hash): the triangle
/// across edge k = (v_k, v_{k+1}) of each triangle, or [`NO_TRIANGLE`] on a boundary or non-manifold edge.
#[derive(Clone, Debug)]
pub struct Topology {
    pub neighbours: Vec<[u32; 3]>,
}

impl Topology {
    pub fn new(triangles: &[[u32; 3]]) -> Topology {
        Topology { neighbours: crate::topology::EdgeTable::of(triangles).neighbours() }
    }
}

/// One view of a mesh, ready for the differentiable ops: the camera, camera-space vertices, their pixel
/// coordinates, the rasterization (held fixed) and the perspective-correct barycentrics recomputed in `T`.
pub struct Frame<'a, T> {
    pub camera: DiffCamera<T>,
    pub triangles: &'a [[u32; 3]],
    pub raster: &'a Rasterized,
    pub camera_positions: Vec<V3<T>>,
    pub screen: Vec<[T; 2]>,
    /// Per pixel; zero where no triangle covers it.
    pub barycentric: Vec<V3<T>>,
}

impl<'a, T: Float> Frame<'a, T> {
    /// `raster` must come from [`rasterize`] (or the project's rasterizer) with this camera and mesh.
    pub fn new(
        camera: &Camera,
        positions: &[V3<T>],
        triangles: &'a [[u32; 3]],
        raster: &'a Rasterized,
    ) -> Result<Self> {
        check_mesh(positions.len(), triangles)?;
        let n = (camera.width * camera.height) as usize;
        if raster.width != camera.width || raster.height != camera.height || raster.triangle.len() != n {
            return Err(Error::Invalid(format!(
                "differentiable rasterizer: a {}x{} rasterization for a {}x{} camera",
                raster.width, raster.height, camera.width, camera.height
            )));
        }
        if raster.triangle.iter().any(|&t| t != NO_TRIANGLE && t as usize >= triangles.len()) {
            return Err(Error::Invalid("differentiable rasterizer: rasterization of another mesh".into()));
        }
        let cam = DiffCamera::<T>::new(camera);
        let camera_positions: Vec<V3<T>> = positions.par_iter().map(|&p| cam.to_camera(p)).collect();
        let screen = camera_positions.par_iter().map(|&p| cam.project(p)).collect();
        let mut barycentric = vec![[T::ZERO; 3]; n];
        let w = camera.width as usize;
        barycentric.par_chunks_mut(w.max(1)).enumerate().for_each(|(y, row)| {
            for (x, out) in row.iter_mut().enumerate() {
                let t = raster.triangle[y * w + x];
                if t != NO_TRIANGLE {
                    let p = triangles[t as usize].map(|i| camera_positions[i as usize]);
                    if let Some((b, _)) = ray_barycentrics(cam.ray(x as u32, y as u32), p) {
                        *out = b;
                    }
                }
            }
        });
        Ok(Frame { camera: cam, triangles, raster, camera_positions, screen, barycentric })
    }

    pub fn pixels(&self) -> usize {
        self.raster.triangle.len()
    }

    /// nvdiffrast's `interpolate`: `channels` values per vertex in `attributes`, `channels` per pixel out (zero
    /// where empty).
    pub fn interpolate(&self, attributes: &[T], channels: usize) -> Result<Vec<T>> {
        self.check_attributes(attributes, channels)?;
        let mut out = vec![T::ZERO; self.pixels() * channels];
        if channels == 0 {
            return Ok(out);
        }
        out.par_chunks_mut(channels).enumerate().for_each(|(i, px)| {
            let t = self.raster.triangle[i];
            if t != NO_TRIANGLE {
                let tri = self.triangles[t as usize];
                let b = self.barycentric[i];
                for (c, o) in px.iter_mut().enumerate() {
                    *o = (0..3).fold(T::ZERO, |s, k| s + b[k] * attributes[tri[k] as usize * channels + c]);
                }
            }
        });
        Ok(out)
    }

    /// Backward of [`interpolate`](Self::interpolate): ∂L/∂attributes and ∂L/∂barycentrics (per pixel; feed them
    /// to [`barycentric_backward`](Self::barycentric_backward) for the position gradient).
    pub fn interpolate_backward(
        &self,
        attributes: &[T],
        channels: usize,
        grad_out: &[T],
    ) -> Result<(Vec<T>, Vec<V3<T>>)> {
        self.check_attributes(attributes, channels)?;
        self.check_image(grad_out, channels, "∂L/∂interpolated")?;
        let mut grad_bary = vec![[T::ZERO; 3]; self.pixels()];
        let mut grad_attr = vec![T::ZERO; attributes.len()];
        if channels == 0 {
            return Ok((grad_attr, grad_bary));
        }
        grad_bary.par_iter_mut().enumerate().for_each(|(i, gb)| {
            let t = self.raster.triangle[i];
            if t != NO_TRIANGLE {
                let tri = self.triangles[t as usize];
                let g = &grad_out[i * channels..(i + 1) * channels];
                let v = [0, 1, 2]
                    .map(|k| (0..channels).fold(T::ZERO, |s, c| s + g[c] * attributes[tri[k] as usize * channels + c]));
                if finite3(v) {
                    *gb = v;
                }
            }
        });
        // Scatter in pixel order on one thread: deterministic for any thread count.
        for (i, &t) in self.raster.triangle.iter().enumerate() {
            if t == NO_TRIANGLE {
                continue;
            }
            let tri = self.triangles[t as usize];
            let b = self.barycentric[i];
            let g = &grad_out[i * channels..(i + 1) * channels];
            if !g.iter().all(|v| v.is_finite()) {
                continue;
            }
            for k in 0..3 {
                let base = tri[k] as usize * channels;
                for c in 0..channels {
                    grad_attr[base + c] += b[k] * g[c];
                }
            }
        }
        Ok((grad_attr, grad_bary))
    }

    /// ∂L/∂(world positions) from ∂L/∂(perspective-correct barycentrics) per pixel: through `b_i = e_i / Σe`,
    /// `e_i = d · (P_j × P_k)` and the world-to-camera rotation.
    pub fn barycentric_backward(&self, grad_bary: &[V3<T>]) -> Result<Vec<V3<T>>> {
        if grad_bary.len() != self.pixels() {
            return Err(Error::Invalid(format!(
                "∂L/∂barycentrics has {} pixels, the frame {}",
                grad_bary.len(),
                self.pixels()
            )));
        }
        let w = self.camera.width as usize;
        let per_pixel: Vec<[V3<T>; 3]> = (0..self.pixels())
            .into_par_iter()
            .map(|i| {
                let t = self.raster.triangle[i];
                let g = grad_bary[i];
                if t == NO_TRIANGLE || (g[0] == T::ZERO && g[1] == T::ZERO && g[2] == T::ZERO) {
                    return [[T::ZERO; 3]; 3];
                }
                let p = self.triangles[t as usize].map(|v| self.camera_positions[v as usize]);
                let d = self.camera.ray((i % w) as u32, (i / w) as u32);
                let Some((b, sum)) = ray_barycentrics(d, p) else { return [[T::ZERO; 3]; 3] };
                // ∂L/∂e_i = (g_i − Σ_j b_j g_j) / Σe
                let mean = b[0] * g[0] + b[1] * g[1] + b[2] * g[2];
                let ge = [0, 1, 2].map(|k| (g[k] - mean) / sum);
                // e_0 = d·(P1×P2): ∂/∂P1 = P2×d, ∂/∂P2 = d×P1 (and cyclically).
                let mut gp = [[T::ZERO; 3]; 3];
                for i0 in 0..3 {
                    let (j, k) = ((i0 + 1) % 3, (i0 + 2) % 3);
                    add_to(&mut gp[j], scale(cross(p[k], d), ge[i0]));
                    add_to(&mut gp[k], scale(cross(d, p[j]), ge[i0]));
                }
                if gp.iter().all(|g| finite3(*g)) { gp } else { [[T::ZERO; 3]; 3] }
            })
            .collect();
        let mut grad = vec![[T::ZERO; 3]; self.camera_positions.len()];
        for (i, &t) in self.raster.triangle.iter().enumerate() {
            if t != NO_TRIANGLE {
                for (k, &v) in self.triangles[t as usize].iter().enumerate() {
                    add_to(&mut grad[v as usize], per_pixel[i][k]);
                }
            }
        }
        Ok(grad.into_iter().map(|g| self.camera.to_world_gradient(g)).collect())
    }

    /// Camera-space depth per pixel (zero where empty; the rasterizer's `depth` has +inf there).
    pub fn depth(&self) -> Vec<T> {
        let z: Vec<T> = self.camera_positions.iter().map(|p| p[2]).collect();
        self.interpolate(&z, 1).expect("one channel per vertex")
    }

    /// Backward of [`depth`](Self::depth): ∂L/∂(world positions), through the barycentrics and the vertices' z.
    pub fn depth_backward(&self, grad_depth: &[T]) -> Result<Vec<V3<T>>> {
        let z: Vec<T> = self.camera_positions.iter().map(|p| p[2]).collect();
        let (gz, gb) = self.interpolate_backward(&z, 1, grad_depth)?;
        let mut grad = self.barycentric_backward(&gb)?;
        for (g, gz) in grad.iter_mut().zip(gz) {
            add_to(g, self.camera.to_world_gradient([T::ZERO, T::ZERO, gz]));
        }
        Ok(grad)
    }

    /// A per-triangle value (flat shading, e.g. face normals) at each pixel, `channels` per pixel.
    pub fn face_values(&self, values: &[T], channels: usize) -> Result<Vec<T>> {
        if values.len() != self.triangles.len() * channels {
            return Err(Error::Invalid(format!(
                "{} face values for {} triangles of {channels} channels",
                values.len(),
                self.triangles.len()
            )));
        }
        let mut out = vec![T::ZERO; self.pixels() * channels];
        if channels > 0 {
            out.par_chunks_mut(channels).enumerate().for_each(|(i, px)| {
                let t = self.raster.triangle[i];
                if t != NO_TRIANGLE {
                    px.copy_from_slice(&values[t as usize * channels..(t as usize + 1) * channels]);
                }
            });
        }
        Ok(out)
    }

    /// Backward of [`face_values`](Self::face_values): ∂L/∂values.
    pub fn face_values_backward(&self, channels: usize, grad_out: &[T]) -> Result<Vec<T>> {
        self.check_image(grad_out, channels, "∂L/∂face values")?;
        let mut grad = vec![T::ZERO; self.triangles.len() * channels];
        for (i, &t) in self.raster.triangle.iter().enumerate() {
            if t != NO_TRIANGLE {
                for c in 0..channels {
                    let g = grad_out[i * channels + c];
                    if g.is_finite() {
                        grad[t as usize * channels + c] += g;
                    }
                }
            }
        }
        Ok(grad)
    }

    /// 1 where a triangle covers the pixel centre, else 0; [`antialias`](Self::antialias) it for the mask whose
    /// gradient moves silhouettes.
    pub fn coverage(&self) -> Vec<T> {
        self.raster.triangle.iter().map(|&t| if t == NO_TRIANGLE { T::ZERO } else { T::ONE }).collect()
    }

    /// nvdiffrast's `antialias`: for each horizontally or vertically neighbouring pixel pair with different
    /// triangles, the nearer triangle's silhouette edge (boundary edge, or one whose neighbour faces the other
    /// way on screen) that crosses the segment between the two centres blends the colour of the pixel whose box it
    /// enters by the box fraction it covers: with the crossing at α from the foreground centre, the background
    /// pixel takes (α − ½) of the foreground colour when α > ½, else the foreground pixel takes (½ − α) of the
    /// background's. An edge is measured only along the axis it is more perpendicular to (horizontal pairs for
    /// steep edges, vertical pairs for flat ones), so no pixel is blended twice by one edge. Returns the image and the pairs for [`antialias_backward`](Self::antialias_backward).
    pub fn antialias(&self, topology: &Topology, color: &[T], channels: usize) -> Result<(Vec<T>, Vec<EdgePair<T>>)> {
        self.check_image(color, channels, "colour")?;
        if topology.neighbours.len() != self.triangles.len() {
            return Err(Error::Invalid("antialias: topology of another mesh".into()));
        }
        let (w, h) = (self.camera.width as usize, self.camera.height as usize);
        let pairs: Vec<EdgePair<T>> = (0..h)
            .into_par_iter()
            .flat_map_iter(|y| {
                let mut row = Vec::new();
                for x in 0..w {
                    if x + 1 < w {
                        row.extend(self.edge_pair(topology, x, y, 0));
                    }
                    if y + 1 < h {
                        row.extend(self.edge_pair(topology, x, y, 1));
                    }
                }
                row
            })
            .collect();
        let mut out = color.to_vec();
        for p in &pairs {
            let (d, s) = (p.dst as usize * channels, p.src as usize * channels);
            for c in 0..channels {
                out[d + c] += p.weight * (color[s + c] - color[d + c]);
            }
        }
        Ok((out, pairs))
    }

    /// Backward of [`antialias`](Self::antialias): ∂L/∂colour and ∂L/∂(world positions) (from the crossings).
    pub fn antialias_backward(
        &self,
        pairs: &[EdgePair<T>],
        color: &[T],
        channels: usize,
        grad_out: &[T],
    ) -> Result<(Vec<T>, Vec<V3<T>>)> {
        self.check_image(color, channels, "colour")?;
        self.check_image(grad_out, channels, "∂L/∂antialiased")?;
        let mut grad_color = grad_out.to_vec();
        let mut grad_screen = vec![[T::ZERO; 2]; self.camera_positions.len()];
        for p in pairs {
            let (d, s) = (p.dst as usize * channels, p.src as usize * channels);
            let mut grad_weight = T::ZERO;
            for c in 0..channels {
                let g = grad_out[d + c];
                grad_color[s + c] += p.weight * g;
                grad_color[d + c] -= p.weight * g;
                grad_weight += g * (color[s + c] - color[d + c]);
            }
            if !grad_weight.is_finite() || grad_weight == T::ZERO {
                continue;
            }
            // crossing = a_u + t (b_u − a_u), t = (c_v − a_v) / (b_v − a_v)
            let g = grad_weight * p.weight_per_crossing;
            let (u, v) = (p.axis as usize, 1 - p.axis as usize);
            let (a, b) = (self.screen[p.edge[0] as usize], self.screen[p.edge[1] as usize]);
            let dv = b[v] - a[v];
            let t = (p.centre_v - a[v]) / dv;
            let du = b[u] - a[u];
            let ga_u = g * (T::ONE - t);
            let gb_u = g * t;
            let ga_v = g * du * (t - T::ONE) / dv;
            let gb_v = -(g * du * t) / dv;
            if [ga_u, gb_u, ga_v, gb_v].iter().all(|x| x.is_finite()) {
                grad_screen[p.edge[0] as usize][u] += ga_u;
                grad_screen[p.edge[0] as usize][v] += ga_v;
                grad_screen[p.edge[1] as usize][u] += gb_u;
                grad_screen[p.edge[1] as usize][v] += gb_v;
            }
        }
        let grad_pos = grad_screen
            .par_iter()
            .zip(self.camera_positions.par_iter())
            .map(|(g, &p)| {
                if g[0] == T::ZERO && g[1] == T::ZERO {
                    return [T::ZERO; 3];
                }
                self.camera.to_world_gradient(self.camera.project_backward(p, *g))
            })
            .collect();
        Ok((grad_color, grad_pos))
    }

    /// The silhouette crossing between pixel (x, y) and its neighbour along `axis` (0: right, 1: down).
    fn edge_pair(&self, topology: &Topology, x: usize, y: usize, axis: u8) -> Option<EdgePair<T>> {
        let w = self.camera.width as usize;
        let i0 = y * w + x;
        let i1 = if axis == 0 { i0 + 1 } else { i0 + w };
        let (t0, t1) = (self.raster.triangle[i0], self.raster.triangle[i1]);
        if t0 == t1 {
            return None;
        }
        let fg_first = t1 == NO_TRIANGLE || (t0 != NO_TRIANGLE && self.raster.depth[i0] <= self.raster.depth[i1]);
        let (f, fg, bg) = if fg_first { (t0, i0, i1) } else { (t1, i1, i0) };
        let facing = self.facing(f)?;
        let half = T::from_f64(0.5);
        let (u, v) = (axis as usize, 1 - axis as usize);
        let centre = [T::from_u32(x as u32) + half, T::from_u32(y as u32) + half];
        let (c_u, c_v) = (centre[u], centre[v]);
        // Walk from the foreground centre towards the background one through the triangles the segment crosses
        // (across interior edges), until it leaves the surface through a silhouette edge. With triangles smaller
        // than pixels the silhouette often belongs to a sliver next to the one under the pixel centre.
        let (mut tri_id, mut prev, mut at) = (f, NO_TRIANGLE, if fg_first { T::ZERO } else { T::ONE });
        for _ in 0..MAX_WALK {
            let tri = self.triangles[tri_id as usize];
            // The exit: the edge crossed nearest ahead of `at` (not the one we came in through).
            let mut exit: Option<(usize, T)> = None;
            for k in 0..3 {
                let n = topology.neighbours[tri_id as usize][k];
                if n == prev && n != NO_TRIANGLE {
                    continue;
                }
                let (a, b) = (self.screen[tri[k] as usize], self.screen[tri[(k + 1) % 3] as usize]);
                if !((a[v] - c_v) * (b[v] - c_v) < T::ZERO) {
                    continue;
                }
                let t = (c_v - a[v]) / (b[v] - a[v]);
                let alpha = a[u] + t * (b[u] - a[u]) - c_u;
                let ahead = if fg_first { alpha >= at } else { alpha <= at };
                let nearer = exit.is_none_or(|(_, e)| if fg_first { alpha < e } else { alpha > e });
                if ahead && nearer {
                    exit = Some((k, alpha));
                }
            }
            let (k, alpha) = exit?;
            if !(alpha >= T::ZERO && alpha <= T::ONE) {
                return None;
            }
            let n = topology.neighbours[tri_id as usize][k];
            if n != NO_TRIANGLE && self.facing(n) == Some(facing) {
                // An interior edge: no visibility change across it; continue in the neighbour.
                (prev, tri_id, at) = (tri_id, n, alpha);
                continue;
            }
            let (va, vb) = (tri[k], tri[(k + 1) % 3]);
            let (a, b) = (self.screen[va as usize], self.screen[vb as usize]);
            // Each edge is measured along one axis only, the one it is more perpendicular to (so a diagonal edge
            // does not blend its pixels twice).
            if (b[v] - a[v]).abs() < (b[u] - a[u]).abs() {
                return None;
            }
            // s: how far the edge reaches past the midpoint into the background pixel's box.
            let dir = if fg_first { T::ONE } else { -T::ONE };
            let s = dir * (alpha - half);
            let (dst, src, weight, sign) = if s > T::ZERO { (bg, fg, s, T::ONE) } else { (fg, bg, -s, -T::ONE) };
            return Some(EdgePair {
                dst: dst as u32,
                src: src as u32,
                weight,
                weight_per_crossing: sign * dir,
                edge: [va, vb],
                axis,
                centre_v: c_v,
            });
        }
        None
    }

    /// Sign of the triangle's screen-space area, None if it cannot be projected.
    fn facing(&self, t: u32) -> Option<bool> {
        let tri = self.triangles[t as usize];
        if tri.iter().any(|&v| !(self.camera_positions[v as usize][2] > T::from_f64(super::raster::NEAR as f64))) {
            return None;
        }
        let [a, b, c] = tri.map(|v| self.screen[v as usize]);
        let area = (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]);
        area.is_finite().then_some(area > T::ZERO)
    }

    fn check_attributes(&self, attributes: &[T], channels: usize) -> Result<()> {
        if attributes.len() != self.camera_positions.len() * channels {
            return Err(Error::Invalid(format!(
                "interpolate: {} attribute values for {} vertices of {channels} channels",
                attributes.len(),
                self.camera_positions.len()
            )));
        }
        Ok(())
    }

    fn check_image(&self, image: &[T], channels: usize, what: &str) -> Result<()> {
        if image.len() != self.pixels() * channels {
            return Err(Error::Invalid(format!(
                "{what}: {} values for {} pixels of {channels} channels",
                image.len(),
                self.pixels()
            )));
        }
        Ok(())
    }
}

/// Triangles [`Frame::antialias`] walks through between two pixel centres looking for the silhouette edge.
pub const MAX_WALK: usize = 32;

/// A pixel pair blended across a silhouette edge by [`Frame::antialias`].
#[derive(Clone, Copy, Debug)]
pub struct EdgePair<T> {
    /// The pixel that changes, and the pixel whose colour it takes in.
    pub dst: u32,
    pub src: u32,
    /// Fraction of `src`'s colour blended into `dst`, in [0, ½].
    pub weight: T,
    /// ∂weight/∂crossing (±1).
    pub weight_per_crossing: T,
    /// The silhouette edge's vertices.
    pub edge: [u32; 2],
    /// 0: horizontal pair (the crossing is an x), 1: vertical.
    pub axis: u8,
    /// The pixel centres' coordinate across the axis (y for a horizontal pair).
    pub centre_v: T,
}

/// Perspective-correct barycentrics of ray `d` in camera-space triangle `p`, and Σe (None if the ray is parallel
/// to the plane or the triangle is degenerate).
#[inline]
fn ray_barycentrics<T: Float>(d: V3<T>, p: [V3<T>; 3]) -> Option<(V3<T>, T)> {
    let e = [dot(d, cross(p[1], p[2])), dot(d, cross(p[2], p[0])), dot(d, cross(p[0], p[1]))];
    let sum = e[0] + e[1] + e[2];
    let scale_ref = dot(p[0], p[0]).max(dot(p[1], p[1])).max(dot(p[2], p[2]));
    if !(sum.abs() > T::from_f64(1e-20) * scale_ref) || !sum.is_finite() {
        return None;
    }
    Some((e.map(|e| e / sum), sum))
}

/// Area-weighted vertex normals (unit; zero for a vertex without a finite, non-degenerate face).
pub fn vertex_normals<T: Float>(positions: &[V3<T>], triangles: &[[u32; 3]]) -> Vec<V3<T>> {
    let mut sum = vec![[T::ZERO; 3]; positions.len()];
    for tri in triangles {
        let n = face_cross(positions, tri);
        if finite3(n) {
            for &v in tri {
                add_to(&mut sum[v as usize], n);
            }
        }
    }
    sum.into_iter().map(|s| normalize(s).0).collect()
}

/// Backward of [`vertex_normals`]: ∂L/∂positions from ∂L/∂normals.
pub fn vertex_normals_backward<T: Float>(
    positions: &[V3<T>],
    triangles: &[[u32; 3]],
    grad_normals: &[V3<T>],
) -> Vec<V3<T>> {
    let mut sum = vec![[T::ZERO; 3]; positions.len()];
    for tri in triangles {
        let n = face_cross(positions, tri);
        if finite3(n) {
            for &v in tri {
                add_to(&mut sum[v as usize], n);
            }
        }
    }
    let grad_sum: Vec<V3<T>> = sum.iter().zip(grad_normals).map(|(s, g)| normalize_backward(*s, *g)).collect();
    let mut grad = vec![[T::ZERO; 3]; positions.len()];
    for tri in triangles {
        let n = face_cross(positions, tri);
        if !finite3(n) {
            continue;
        }
        let mut g = [T::ZERO; 3];
        for &v in tri {
            add_to(&mut g, grad_sum[v as usize]);
        }
        face_cross_backward(positions, tri, g, &mut grad);
    }
    grad
}

/// Unit face normals, `3 · triangles` values (zero for degenerate or non-finite faces).
pub fn face_normals<T: Float>(positions: &[V3<T>], triangles: &[[u32; 3]]) -> Vec<T> {
    triangles.iter().flat_map(|tri| normalize(face_cross(positions, tri)).0).collect()
}

/// Backward of [`face_normals`].
pub fn face_normals_backward<T: Float>(positions: &[V3<T>], triangles: &[[u32; 3]], grad: &[T]) -> Vec<V3<T>> {
    let mut out = vec![[T::ZERO; 3]; positions.len()];
    for (t, tri) in triangles.iter().enumerate() {
        let g = [grad[3 * t], grad[3 * t + 1], grad[3 * t + 2]];
        let gc = normalize_backward(face_cross(positions, tri), g);
        face_cross_backward(positions, tri, gc, &mut out);
    }
    out
}

/// Direction vectors rotated into camera space (camera-space normals), 3 values each.
pub fn rotate_to_camera<T: Float>(camera: &DiffCamera<T>, world: &[T]) -> Vec<T> {
    world.chunks_exact(3).flat_map(|v| camera.rotation.map(|r| dot(r, [v[0], v[1], v[2]]))).collect()
}

/// Backward of [`rotate_to_camera`].
pub fn rotate_to_camera_backward<T: Float>(camera: &DiffCamera<T>, grad: &[T]) -> Vec<T> {
    grad.chunks_exact(3).flat_map(|g| camera.to_world_gradient([g[0], g[1], g[2]])).collect()
}

fn face_cross<T: Float>(positions: &[V3<T>], tri: &[u32; 3]) -> V3<T> {
    let [a, b, c] = tri.map(|v| positions[v as usize]);
    cross(sub(b, a), sub(c, a))
}

fn face_cross_backward<T: Float>(positions: &[V3<T>], tri: &[u32; 3], g: V3<T>, out: &mut [V3<T>]) {
    if !finite3(g) {
        return;
    }
    let [a, b, c] = tri.map(|v| positions[v as usize]);
    let (e1, e2) = (sub(b, a), sub(c, a));
    // n = e1 × e2: ∂L/∂e1 = e2 × g, ∂L/∂e2 = g × e1.
    let g1 = cross(e2, g);
    let g2 = cross(g, e1);
    if !(finite3(g1) && finite3(g2)) {
        return;
    }
    add_to(&mut out[tri[1] as usize], g1);
    add_to(&mut out[tri[2] as usize], g2);
    add_to(&mut out[tri[0] as usize], [-(g1[0] + g2[0]), -(g1[1] + g2[1]), -(g1[2] + g2[2])]);
}

/// Unit vector and length (zero vector for a degenerate or non-finite input).
fn normalize<T: Float>(v: V3<T>) -> (V3<T>, T) {
    let len = dot(v, v).sqrt();
    if !(len > T::from_f64(1e-30)) || !len.is_finite() {
        return ([T::ZERO; 3], T::ZERO);
    }
    (scale(v, T::ONE / len), len)
}

/// ∂L/∂v of n = v / |v|: (g − n (n·g)) / |v|.
fn normalize_backward<T: Float>(v: V3<T>, g: V3<T>) -> V3<T> {
    let (n, len) = normalize(v);
    if len == T::ZERO || !finite3(g) {
        return [T::ZERO; 3];
    }
    let ng = dot(n, g);
    scale(sub(g, scale(n, ng)), T::ONE / len)
}
