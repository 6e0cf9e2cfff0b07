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
use crate::mesh::{bounds_of, vertex_normals};
use crate::render::raster::{NO_TRIANGLE, rasterize, rasterize_parallel};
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
    /// A skirt, dress or long coat the mask shows round both legs; united with `positions`' solid.
    pub hanging: Option<HangingGarment>,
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
        return ClothedPrior { positions: posed.to_vec(), thickness: vec![0.0; n], measured: 0, hanging: None };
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
    // The face and the throat are skin: what the head's and the neck's outlines measured is hair (or a hood),
    // which hangs at the sides and behind, not in front.
    for ((t, f), n) in thickness.iter_mut().zip(face_weights(body)).zip(throat_weights(body)) {
        *t *= 1.0 - f.max(n);
    }
    let hanging = HangingGarment::find(body, fit, camera, mask, &|x, y| covered(x as i32, y as i32));
    if let Some(garment) = &hanging {
        // Under a hanging garment the legs are skin: the thickness their outer sides measured is the garment's,
        // which the garment's solid carries round both legs; thickened legs would bulge through its back.
        for v in 0..n {
            if is_leg(&body.bones[body.dominant_bone(v)].name) && garment.signed_distance(posed[v]) < 0.0 {
                thickness[v] = 0.0;
            }
        }
    }
    let positions = (0..n).map(|v| posed[v] + normals[v] * thickness[v]).collect();
    ClothedPrior { positions, thickness, measured, hanging }
}

/// The face's bounds on the rest body: below the brow (eye level + this), in front of the ears (ear plane + this),
/// each blended over `FACE_BLEND` so the restored face meets the stage's head without a step.
const FACE_BROW_ABOVE_EYES: f32 = 0.035;
const FACE_FRONT_OF_EARS: f32 = 0.025;
const FACE_BLEND: f32 = 0.015;

/// How much of each body vertex is face (0..1): head vertices below the brow and in front of the ears, on the
/// rest body (facing +z, keypoints COCO: 0 nose, 1-2 eyes, 3-4 ears).
pub fn face_weights(body: &BodyModel) -> Vec<f32> {
    let n = body.body_vertex_count;
    let rest = &body.template[..n];
    let k = body.keypoints(&body.template);
    let eyes_y = 0.5 * (k[1].y + k[2].y);
    let ears_z = 0.5 * (k[3].z + k[4].z);
    let ramp = |x: f32| (x / FACE_BLEND).clamp(0.0, 1.0);
    (0..n)
        .map(|v| {
            if !BodyModel::is_head_bone(&body.bones[body.dominant_bone(v)].name) {
                return 0.0;
            }
            let p = rest[v];
            ramp(eyes_y + FACE_BROW_ABOVE_EYES - p.y) * ramp(p.z - ears_z - FACE_FRONT_OF_EARS)
        })
        .collect()
}

/// How much of each body vertex is throat (0..1): the front half of the neck on the rest body, blended as the
/// face.
pub fn throat_weights(body: &BodyModel) -> Vec<f32> {
    let n = body.body_vertex_count;
    let is_neck = |v: usize| body.bones[body.dominant_bone(v)].name.trim_start_matches("mixamorig:") == "Neck";
    let (sum, count) =
        (0..n).filter(|&v| is_neck(v)).fold((0.0f32, 0usize), |(s, c), v| (s + body.template[v].z, c + 1));
    let centre_z = sum / count.max(1) as f32;
    (0..n)
        .map(|v| if is_neck(v) { ((body.template[v].z - centre_z) / FACE_BLEND).clamp(0.0, 1.0) } else { 0.0 })
        .collect()
}

/// Directions the rest body's face is looked at from, to tell its outer skin from the mouth's inside: (yaw, pitch)
/// in degrees, from the front round to each ear and from below the chin and above the brow.
const FACE_VIEWS: [(f32, f32); 11] = [
    (0.0, 0.0),
    (-40.0, 0.0),
    (40.0, 0.0),
    (-80.0, 0.0),
    (80.0, 0.0),
    (0.0, -45.0),
    (-45.0, -35.0),
    (45.0, -35.0),
    (0.0, -75.0),
    (0.0, 40.0),
    (0.0, 75.0),
];
/// Pixels across the head in those views: a face triangle is a few millimetres, a pixel about half of one.
const FACE_VIEW_PIXELS: u32 = 768;

/// The body's outer skin (indices into `body.triangles`): every triangle off the face, and those of the face seen
/// from outside the rest body from some direction ([`FACE_VIEWS`]). That leaves out the mouth's inside behind the
/// lips (and the eye sockets' behind the eyes): as part of the body's surface, the mouth is a pocket 6 cm deep that
/// reads as outside, so the prior's SDF dipped into it and the grid's surface sank in at the mouth and the chin,
/// too far (7 cm) for the face restoration to pull it back; and a surface vertex just inside the lips is nearer
/// their inside than their front.
pub fn outer_skin_triangles(body: &BodyModel, face: &[f32]) -> Vec<usize> {
    let rest = &body.template;
    let on_face = |t: &[u32; 3]| t.iter().any(|&v| face.get(v as usize).is_some_and(|&w| w > 0.0));
    let face_vertices: Vec<Vec3> =
        (0..face.len().min(body.body_vertex_count)).filter(|&v| face[v] > 0.0).map(|v| rest[v]).collect();
    if face_vertices.is_empty() {
        return (0..body.triangles.len()).collect();
    }
    let (lo, hi) = bounds_of(&face_vertices);
    let (centre, radius) = (0.5 * (lo + hi), 0.5 * (hi - lo).length());
    let mut seen = vec![false; body.triangles.len()];
    for (yaw, pitch) in FACE_VIEWS {
        let (yaw, pitch) = (yaw.to_radians(), pitch.to_radians());
        // Rest body faces +z; the camera a metre out along the view direction.
        let direction = Vec3::new(yaw.sin() * pitch.cos(), pitch.sin(), yaw.cos() * pitch.cos());
        let up = if pitch.abs() > 1.2 { Vec3::Z } else { Vec3::Y };
        let fov = 2.0 * (1.1 * radius).atan().to_degrees();
        let camera = Camera::look_at(centre + direction, centre, up, FACE_VIEW_PIXELS, FACE_VIEW_PIXELS, fov);
        let raster = rasterize(&camera, rest, &body.triangles);
        for &t in &raster.triangle {
            if t != NO_TRIANGLE {
                seen[t as usize] = true;
            }
        }
    }
    (0..body.triangles.len()).filter(|&t| seen[t] || !on_face(&body.triangles[t])).collect()
}

/// The world point at pixel (u, v) and camera depth `depth`.
fn unproject(camera: &Camera, u: f32, v: f32, depth: f32) -> Vec3 {
    let in_camera = Vec3::new((u - camera.cx) * depth / camera.fx, (v - camera.cy) * depth / camera.fy, depth);
    camera.world_to_camera.inverse().transform_point3(in_camera)
}

fn is_leg(bone: &str) -> bool {
    bone.contains("UpLeg") || bone.ends_with("Leg")
}

/// Shortest drop below the crotch that counts as a garment hanging round both legs (metres): a mask joined
/// between the thighs just below the crotch is the thighs touching.
const MIN_SHORT_DROP: f32 = 0.05;
/// A hanging garment's widest half-width stands at least this far beyond the legs' outer edges a little
/// ([`HEM_STEP_BELOW`]) below its hem (metres). Simulated skirts, dresses and coats to mid-thigh: 3.7-6.9 cm; loose
/// trousers, whose mask joins 10-15 cm below the crotch as a skirt's does: -1.7 to 0.9 cm.
const MIN_HEM_STEP: f32 = 0.025;
const HEM_STEP_BELOW: f32 = 0.04;
/// Where the legs below the hem cannot be measured (a dress to the floor), the drop alone decides, from this
/// length (metres).
const MIN_HANGING_DROP: f32 = 0.10;

/// A skirt, a dress or a long coat: where the person mask joins the legs below the crotch while the fitted legs
/// leave a gap, and its hem steps out from the legs below it, the garment hangs from the hips round both legs, not
/// round each. Its solid is stacked horizontal
/// ellipses, one per image row from the crotch to the hem: the mask's width across, and in depth the pelvis's own
/// (seat to belly) grown by the garment's ease at the crotch (the mask's width there less the body's) and by as much
/// as it has flared sideways since (a hanging garment stands off and flares all round, and the camera sees only its
/// sides). The centre stays under the hips: it hangs, it does not follow
/// the legs.
#[derive(Clone, Debug)]
pub struct HangingGarment {
    /// Per image row, crotch first: the cross-section's world height, centre and half-extents (metres).
    sections: Vec<Section>,
    /// World height of the hem (the garment's bottom edge).
    hem: f32,
    /// Horizontal unit axes of the cross-sections: across the image, and away from the camera.
    across: Vec3,
    away: Vec3,
}

#[derive(Clone, Copy, Debug)]
struct Section {
    height: f32,
    centre: Vec3,
    half_width: f32,
    half_depth: f32,
}

impl HangingGarment {
    fn find(
        body: &BodyModel,
        fit: &FitResult,
        camera: &Camera,
        mask: &PersonMask,
        body_covers: &dyn Fn(u32, u32) -> bool,
    ) -> Option<HangingGarment> {
        let joints = fit.joints();
        let joint = |name: &str| body.bone_index(name).map(|i| joints[i]);
        let (hip_l, knee_l, ankle_l) = (joint("LeftUpLeg")?, joint("LeftLeg")?, joint("LeftFoot")?);
        let (hip_r, knee_r, ankle_r) = (joint("RightUpLeg")?, joint("RightLeg")?, joint("RightFoot")?);
        let camera_to_world = camera.world_to_camera.inverse();
        let horizontal = |v: Vec3| Vec3::new(v.x, 0.0, v.z).try_normalize();
        let away = horizontal(camera_to_world.transform_vector3(Vec3::Z))?;
        let across = horizontal(camera_to_world.transform_vector3(Vec3::X))?;
        let (w, h) = (mask.width, mask.height);
        let in_mask = |x: i32, y: i32| {
            x >= 0 && y >= 0 && (x as u32) < w && (y as u32) < h && mask.inside[(y as u32 * w + x as u32) as usize]
        };

        // The hips' cross-section: depth extent of the pelvis and thighs' tops (arms hang at this height too).
        let crotch_height =
            0.5 * (hip_l.y + hip_r.y) - 0.25 * ((hip_l - knee_l).length() + (hip_r - knee_r).length()) * 0.5;
        let posed = &fit.posed_vertices[..body.body_vertex_count];
        let (mut near, mut far) = (f32::INFINITY, f32::NEG_INFINITY);
        let (mut left_most, mut right_most) = (f32::INFINITY, f32::NEG_INFINITY);
        for (v, p) in posed.iter().enumerate() {
            let bone = &body.bones[body.dominant_bone(v)].name;
            if (bone == "Hips" || bone.contains("UpLeg")) && p.y > crotch_height - 0.04 {
                // It hangs from the seat and the belly, the pelvis's deepest points, wherever they are above the
                // crotch; the ease is what the mask adds to the body's own width at the crotch.
                let d = p.dot(away);
                near = near.min(d);
                far = far.max(d);
                if (p.y - crotch_height).abs() < 0.04 {
                    let x = p.dot(across);
                    left_most = left_most.min(x);
                    right_most = right_most.max(x);
                }
            }
        }
        if !near.is_finite() || far <= near {
            return None;
        }
        let (hip_centre_depth, hip_half_depth) = (0.5 * (near + far), 0.5 * (far - near));
        let hip_half_width = 0.5 * (right_most - left_most);

        // Down the legs' midline, a point per few millimetres; each new image row it meets is one section.
        let along = |a: Vec3, b: Vec3, c: Vec3, y: f32| -> Vec3 {
            if y >= b.y {
                a.lerp(b, ((a.y - y) / (a.y - b.y).max(1e-4)).clamp(0.0, 1.0))
            } else {
                b.lerp(c, ((b.y - y) / (b.y - c.y).max(1e-4)).clamp(0.0, 1.0))
            }
        };
        let bottom = ankle_l.y.max(ankle_r.y);
        let mut sections: Vec<Section> = Vec::new();
        let mut last_row = i32::MIN;
        let mut uncovered_rows = 0;
        let mut hem_row = 0;
        let mut y = crotch_height;
        while y > bottom {
            let mid = 0.5 * (along(hip_l, knee_l, ankle_l, y) + along(hip_r, knee_r, ankle_r, y));
            y -= 0.003;
            let (px, z) = camera.project(mid);
            let (x, row) = (px.x.floor() as i32, px.y.floor() as i32);
            if z <= 0.0 || row == last_row {
                continue;
            }
            last_row = row;
            if !in_mask(x, row) {
                break; // the hem (or no garment at all)
            }
            if !body_covers(x as u32, row as u32) {
                uncovered_rows += 1;
            }
            let (mut left, mut right) = (x, x);
            while in_mask(left - 1, row) {
                left -= 1;
            }
            while in_mask(right + 1, row) {
                right += 1;
            }
            // Both mask edges at the hips' depth: the garment's sides are where it is widest.
            let under_hips = mid + away * (hip_centre_depth - mid.dot(away));
            let depth = camera.project(under_hips).1;
            let v = row as f32 + 0.5;
            let (l, r) = (unproject(camera, left as f32, v, depth), unproject(camera, right as f32 + 1.0, v, depth));
            hem_row = row;
            let centre = 0.5 * (l + r);
            let centre = centre + away * (hip_centre_depth - centre.dot(away));
            sections.push(Section {
                height: centre.y,
                centre,
                half_width: 0.5 * (r - l).dot(across).abs(),
                half_depth: 0.0,
            });
        }
        let drop = sections.first().zip(sections.last()).map_or(0.0, |(a, b)| a.height - b.height);
        // The fitted legs must leave a real gap the mask fills (else the body already explains the mask).
        if drop < MIN_SHORT_DROP || (uncovered_rows as f32) < 0.5 * sections.len() as f32 {
            return None;
        }
        // A hanging garment's hem steps out from the legs below it; loose trousers' outline runs on past where
        // their legs part. Where the legs below cannot be measured (a dress to the floor) a long drop decides.
        let hem_step = {
            // The legs' outer edges a little below the hem, each from its own leg's midline, at the hips' depth.
            let widest = sections.iter().map(|s| s.half_width).fold(0.0f32, f32::max);
            let y = sections[sections.len() - 1].height - HEM_STEP_BELOW;
            let (l, r) = (along(hip_l, knee_l, ankle_l, y), along(hip_r, knee_r, ankle_r, y));
            let ((pl, zl), (pr, zr)) = (camera.project(l), camera.project(r));
            let row = (0.5 * (pl.y + pr.y)).floor() as i32;
            let (a, b) = (pl.x.min(pr.x).floor() as i32, pl.x.max(pr.x).floor() as i32);
            (zl > 0.0 && zr > 0.0 && in_mask(a, row) && in_mask(b, row)).then(|| {
                let (mut a, mut b) = (a, b);
                while in_mask(a - 1, row) {
                    a -= 1;
                }
                while in_mask(b + 1, row) {
                    b += 1;
                }
                let mid = 0.5 * (l + r);
                let depth = camera.project(mid + away * (hip_centre_depth - mid.dot(away))).1;
                let v = row as f32 + 0.5;
                let (el, er) = (unproject(camera, a as f32, v, depth), unproject(camera, b as f32 + 1.0, v, depth));
                widest - 0.5 * (er - el).dot(across).abs()
            })
        };
        match hem_step {
            Some(step) if step < MIN_HEM_STEP => return None,
            None if drop < MIN_HANGING_DROP => return None,
            _ => {}
        }
        // The garment stands off the hips all round by what the mask shows at their sides (its ease), and flares
        // all round by what it has gained sideways since the crotch.
        let top_half_width = sections[0].half_width;
        let ease = (top_half_width - hip_half_width).clamp(0.0, MAX_THICKNESS);
        for s in &mut sections {
            s.half_depth = hip_half_depth + ease + (s.half_width - top_half_width).max(0.0);
        }
        // The lowest row shows the hem's front, nearer the camera than the sides: seen from above the hem, taken
        // at the sides' depth it would read a few centimetres low.
        let last = sections[sections.len() - 1];
        let (front, front_depth) = camera.project(last.centre - away * last.half_depth);
        let hem = unproject(camera, front.x, (hem_row + 1) as f32, front_depth).y;
        Some(HangingGarment { sections, hem, across, away })
    }

    /// Whether `y` lies between the crotch and the hem.
    pub fn covers_height(&self, y: f32) -> bool {
        y <= self.sections[0].height && y >= self.hem
    }

    /// World height of the garment's top cross-section (at the crotch).
    pub fn top_height(&self) -> f32 {
        self.sections[0].height
    }

    /// World height of the hem.
    pub fn hem_height(&self) -> f32 {
        self.hem
    }

    /// The cross-section at height `y` (between the crotch and the hem): its half-extents across the image and away
    /// from the camera, metres.
    pub fn half_extents_at(&self, y: f32) -> Option<(f32, f32)> {
        let k = self.sections.partition_point(|s| s.height > y);
        self.covers_height(y)
            .then(|| self.sections[k.min(self.sections.len() - 1)])
            .map(|s| (s.half_width, s.half_depth))
    }

    /// The horizontal unit axis away from the camera the cross-sections' depth is measured along.
    pub fn away(&self) -> Vec3 {
        self.away
    }

    /// Approximate signed distance (metres) to the garment's solid: negative inside.
    pub fn signed_distance(&self, p: Vec3) -> f32 {
        let vertical = (p.y - self.sections[0].height).max(self.hem - p.y);
        // Sections run downwards; the one nearest in height holds the ellipse.
        let k = self.sections.partition_point(|s| s.height > p.y).min(self.sections.len() - 1);
        let s = self.sections[k];
        let d = p - s.centre;
        let (u, v) = (d.dot(self.across), d.dot(self.away));
        let (a, b) = (s.half_width.max(1e-3), s.half_depth.max(1e-3));
        // First-order distance to the ellipse from its implicit form f = (u/a)^2 + (v/b)^2 - 1.
        let f = (u / a).powi(2) + (v / b).powi(2) - 1.0;
        let grad = 2.0 * Vec2::new(u / (a * a), v / (b * b)).length();
        let lateral = if grad > 1e-6 { f / grad } else { -a.min(b) };
        lateral.max(vertical)
    }

    /// Points on the garment's surface (for the shell's reach), `per_section` round each cross-section.
    pub fn surface_points(&self, per_section: usize) -> Vec<Vec3> {
        let mut points = Vec::with_capacity(self.sections.len() * per_section);
        for s in &self.sections {
            for k in 0..per_section {
                let t = std::f32::consts::TAU * k as f32 / per_section as f32;
                points.push(s.centre + self.across * (s.half_width * t.cos()) + self.away * (s.half_depth * t.sin()));
            }
        }
        points
    }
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
                if let (Some(l), Some(r)) = (left, right)
                    && front[row + l].is_finite()
                    && front[row + r].is_finite()
                {
                    let f = front[row + l].min(front[row + r]);
                    let b = back[row + l].max(back[row + r]);
                    for i in start..x {
                        range[row + i] = (f, b);
                        gap[row + i] = true;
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
