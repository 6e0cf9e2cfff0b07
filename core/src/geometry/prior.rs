//! The clothed prior: the fitted body thickened by the garment thickness the photo shows at its silhouette,
//! carried round each body part. Where the camera sees nothing (the back, the sides) the geometry stage keeps
//! this shape; it replaces what SDS would say there when no diffusion model is installed.
//!
//! Thickness at a silhouette vertex: march in the input view from the vertex's projection along its normal's
//! image direction until the person mask ends; the distance (pixels, then metres at the vertex's depth) is how
//! far the clothes (or hair) reach beyond the skin there. A march that runs into another body part first
//! (an arm in front of the torso, the other leg) measures nothing. Measurements are pooled per body part and
//! per slice along its bone (median), so the back of a sleeve gets the sleeve's thickness, then smoothed over
//! the mesh.

use crate::body::{BodyModel, Skeleton};
use crate::camera::Camera;
use crate::fit::FitResult;
use crate::matte::PersonMask;
use crate::mesh::vertex_normals;
use crate::render::raster::{NO_TRIANGLE, rasterize_parallel};
use crate::topology::EdgeTable;
use glam::{Vec2, Vec3};

/// Slices along each bone that pool thickness measurements.
const SLICES: usize = 6;
/// Thickest garment layer the prior believes (a coat, big hair), metres.
pub const MAX_THICKNESS: f32 = 0.12;
const SMOOTHING_PASSES: usize = 8;

#[derive(Clone, Debug)]
pub struct ClothedPrior {
    /// Posed body vertices pushed out by their thickness, world metres.
    pub positions: Vec<Vec3>,
    /// Thickness per body vertex, metres.
    pub thickness: Vec<f32>,
    /// How many silhouette vertices measured a thickness.
    pub measured: usize,
}

/// The thickened body for the fitted pose; `thickness_from_silhouette` off gives the naked fitted body.
pub fn clothed_prior(
    body: &BodyModel,
    fit: &FitResult,
    camera: &Camera,
    mask: &PersonMask,
    thickness_from_silhouette: bool,
) -> ClothedPrior {
    let n = body.body_vertex_count;
    let posed = &fit.posed_vertices[..n];
    let normals = vertex_normals(posed, &body.triangles);
    if !thickness_from_silhouette {
        return ClothedPrior { positions: posed.to_vec(), thickness: vec![0.0; n], measured: 0 };
    }
    let raster = rasterize_parallel(camera, posed, &body.triangles);
    let (w, h) = (camera.width as i32, camera.height as i32);
    let covered = |x: i32, y: i32| raster.triangle[(y * w + x) as usize] != NO_TRIANGLE;
    let in_mask = |x: i32, y: i32| mask.inside[(y * w + x) as usize];
    let eye = camera.eye();
    let slice = slicer(body, &fit.skeleton, fit);

    let mut samples: Vec<Vec<f32>> = vec![Vec::new(); body.bones.len() * SLICES];
    for v in 0..n {
        let (p, nrm) = (posed[v], normals[v]);
        let view = (p - eye).normalize_or_zero();
        if nrm.dot(view).abs() > 0.3 {
            continue; // not on the silhouette
        }
        let (px, z) = camera.project(p);
        let (tip, _) = camera.project(p + nrm * 0.02);
        let dir = (tip - px).normalize_or_zero();
        if z <= 0.0 || dir == Vec2::ZERO {
            continue;
        }
        let metres_per_px = z / camera.fx;
        let max_steps = (MAX_THICKNESS / metres_per_px).ceil() as i32 + 3;
        let mut left_body = false;
        let mut found = None;
        for k in 0..max_steps {
            let q = px + dir * k as f32;
            let (x, y) = (q.x.floor() as i32, q.y.floor() as i32);
            if x < 0 || y < 0 || x >= w || y >= h {
                break; // the mask is cut by the frame: unknown
            }
            if !in_mask(x, y) {
                found = Some(k as f32);
                break;
            }
            if covered(x, y) {
                if left_body {
                    break; // another body part
                }
                if k > 3 {
                    break; // the vertex is not on the outline after all
                }
            } else {
                left_body = true;
            }
        }
        if let Some(steps) = found {
            let t = (steps * metres_per_px).min(MAX_THICKNESS);
            samples[slice(v)].push(t);
        }
    }
    let measured = samples.iter().map(Vec::len).sum();
    let median = |s: &mut Vec<f32>| {
        (s.len() >= 2).then(|| {
            s.sort_by(f32::total_cmp);
            s[s.len() / 2]
        })
    };
    let pooled: Vec<Option<f32>> = samples.iter_mut().map(median).collect();
    let mut thickness: Vec<f32> = (0..n)
        .map(|v| {
            let k = slice(v);
            let (bone, s) = (k / SLICES, k % SLICES);
            // Own slice, else the nearest measured slice of the same bone, else nothing.
            (0..SLICES)
                .flat_map(|d| [s.checked_sub(d), Some(s + d)])
                .flatten()
                .filter(|&j| j < SLICES)
                .find_map(|j| pooled[bone * SLICES + j])
                .unwrap_or(0.0)
        })
        .collect();
    let edges = EdgeTable::of(&body.triangles).edges;
    for _ in 0..SMOOTHING_PASSES {
        let mut sum = vec![0.0f32; n];
        let mut count = vec![0u32; n];
        for &[a, b] in &edges {
            sum[a as usize] += thickness[b as usize];
            sum[b as usize] += thickness[a as usize];
            count[a as usize] += 1;
            count[b as usize] += 1;
        }
        for v in 0..n {
            if count[v] > 0 {
                thickness[v] = 0.5 * thickness[v] + 0.5 * sum[v] / count[v] as f32;
            }
        }
    }
    let positions = (0..n).map(|v| posed[v] + normals[v] * thickness[v]).collect();
    ClothedPrior { positions, thickness, measured }
}

/// Vertex -> (dominant bone, slice along that bone in the fitted pose).
fn slicer<'a>(body: &'a BodyModel, skeleton: &Skeleton, fit: &FitResult) -> impl Fn(usize) -> usize + 'a {
    let skinning = skeleton.skinning_matrices(&fit.pose);
    let ends: Vec<(Vec3, Vec3)> = skeleton
        .bones
        .iter()
        .zip(&skinning)
        .map(|(b, s)| (s.transform_point3(b.head), s.transform_point3(b.tail)))
        .collect();
    let posed: Vec<Vec3> = fit.posed_vertices[..body.body_vertex_count].to_vec();
    move |v| {
        let bone = body.dominant_bone(v);
        let (head, tail) = ends[bone];
        let axis = tail - head;
        let s = ((posed[v] - head).dot(axis) / axis.length_squared().max(1e-8)).clamp(0.0, 0.999);
        bone * SLICES + (s * SLICES as f32) as usize
    }
}

/// Where the person mask holds but the thickened body does not reach between two of its parts on the same image
/// row (a skirt or a dress between the legs, a coat between arm and torso): a hull of those pixels between the
/// depths of the parts on either side. Its SDF is unioned with the prior's, so the garment starts filled, as a
/// visual hull would fill it, instead of as two thick legs with a gap the silhouette can only close edge by edge.
/// Off by default ([`super::Signals::gap_hull`]): measured, it did not help on the dev garments.
pub struct GapHull {
    camera: Camera,
    /// Per pixel: the depth range the gap is filled over (front, back); NaN outside the gap.
    range: Vec<(f32, f32)>,
    /// Signed distance to the gap's outline in pixels (negative inside).
    signed_px: Vec<f32>,
    pub gap_pixels: usize,
}

impl GapHull {
    /// `camera` and `mask` at the stage's render resolution; `positions` the thickened body (world metres).
    pub fn new(camera: &Camera, mask: &[bool], positions: &[Vec3], triangles: &[[u32; 3]]) -> GapHull {
        let (w, h) = (camera.width as usize, camera.height as usize);
        let mut front = vec![f32::INFINITY; w * h];
        let mut back = vec![f32::NEG_INFINITY; w * h];
        let projected: Vec<(Vec2, f32)> = positions.iter().map(|&p| camera.project(p)).collect();
        for t in triangles {
            let [a, b, c] = t.map(|v| projected[v as usize]);
            if a.1 <= 0.0 || b.1 <= 0.0 || c.1 <= 0.0 {
                continue;
            }
            crate::render::raster::for_each_covered_pixel([a.0, b.0, c.0], camera.width, camera.height, |x, y, wt| {
                // Screen-space weights interpolate 1/z.
                let inv_z = wt[0] / a.1 + wt[1] / b.1 + wt[2] / c.1;
                let z = 1.0 / inv_z;
                let i = y as usize * w + x as usize;
                front[i] = front[i].min(z);
                back[i] = back[i].max(z);
            });
        }
        let mut range = vec![(f32::NAN, f32::NAN); w * h];
        let mut gap = vec![false; w * h];
        for y in 0..h {
            let row = y * w;
            // Runs of mask pixels the body does not cover, bounded on both sides by covered pixels.
            let mut x = 0;
            while x < w {
                if !(mask[row + x] && front[row + x].is_infinite()) {
                    x += 1;
                    continue;
                }
                let start = x;
                while x < w && mask[row + x] && front[row + x].is_infinite() {
                    x += 1;
                }
                let (left, right) = (start.checked_sub(1), (x < w).then_some(x));
                if let (Some(l), Some(r)) = (left, right) {
                    if front[row + l].is_finite() && front[row + r].is_finite() {
                        let f = front[row + l].min(front[row + r]);
                        let b = back[row + l].max(back[row + r]);
                        for i in start..x {
                            range[row + i] = (f, b);
                            gap[row + i] = true;
                        }
                    }
                }
            }
        }
        let outside: Vec<bool> = gap.iter().map(|&g| !g).collect();
        let d_out = crate::matte::distance_to(&gap, camera.width, camera.height);
        let d_in = crate::matte::distance_to(&outside, camera.width, camera.height);
        let signed_px = d_out.iter().zip(&d_in).map(|(o, i)| if *o > 0.0 { *o } else { -*i }).collect();
        let gap_pixels = gap.iter().filter(|&&g| g).count();
        GapHull { camera: *camera, range, signed_px, gap_pixels }
    }

    /// Approximate signed distance (metres) of a world point to the gap hull: +inf where the gap is far.
    pub fn signed_distance(&self, p: Vec3) -> f32 {
        if self.gap_pixels == 0 {
            return f32::INFINITY;
        }
        let (q, z) = self.camera.project(p);
        let (x, y) = (q.x.floor() as i64, q.y.floor() as i64);
        if z <= 0.0 || x < 0 || y < 0 || x >= self.camera.width as i64 || y >= self.camera.height as i64 {
            return f32::INFINITY;
        }
        let i = y as usize * self.camera.width as usize + x as usize;
        let lateral = self.signed_px[i] * z / self.camera.fx;
        let (f, b) = self.range[i];
        if f.is_nan() {
            // Outside the gap: only its outline's distance counts, and only near it.
            return lateral.max(0.0);
        }
        lateral.max(f - z).max(z - b)
    }
}
