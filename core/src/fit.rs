//! Body fit: MakeHuman shape + pose + placement fitted to 2D keypoints, the person mask and, when present, depth,
//! as SMPLify-style fitting does (keypoint reprojection + silhouette + depth + pose and shape priors), solved by
//! Levenberg-Marquardt with a forward-difference Jacobian (few parameters, cheap residuals).
//!
//! Parameters: 6 macro shape values, root translation (3) and rotation (3, about the hips, world axes), and
//! rotation vectors of the limb and spine bones relative to the booth's A-pose stance. The booth's calibration
//! gives the camera relative to the floor, which fixes the scale that one photo alone cannot.

use crate::avatar::stand_on_ground;
use crate::body::{BodyModel, KEYPOINT_COUNT, Pose, ShapeParams, Skeleton, StandardPose, skin_vertices};
use crate::camera::Camera;
use crate::error::{Error, Result};
use crate::frame::DepthImage;
use crate::matte::PersonMask;
use glam::{Quat, Vec2, Vec3};

/// A 2D keypoint in pixels with the detector's confidence in [0, 1].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Keypoint2d {
    pub pixel: Vec2,
    pub confidence: f32,
}

pub struct FitObservation<'a> {
    /// Intrinsics of the photo and the booth's world-to-camera calibration (world: floor y = 0, guest facing +Z).
    pub camera: Camera,
    /// In the body model's keypoint order (COCO-17 then 6 foot points); None where not detected.
    pub keypoints: [Option<Keypoint2d>; KEYPOINT_COUNT],
    pub mask: &'a PersonMask,
    pub depth: Option<&'a DepthImage>,
}

#[derive(Clone, Debug)]
pub struct FitOptions {
    pub iterations: usize,
    /// Keypoint reprojection noise, as a fraction of the image height.
    pub keypoint_sigma: f32,
    /// Silhouette distance noise, pixels.
    pub silhouette_sigma_px: f32,
    /// Depth noise, metres.
    pub depth_sigma_m: f32,
    /// Use the mask (silhouette terms).
    pub use_silhouette: bool,
    /// Use depth when the frame has it.
    pub use_depth: bool,
    /// How far clothes may stand off the body before the outline pulls the body outwards, metres.
    pub garment_thickness_m: f32,
    /// Beyond this much more (metres) an outline pixel is a hanging garment (a skirt's flare, a coat's hem), not
    /// the body: its pull fades (a soft cap), so the fit does not inflate the body to fill a dress.
    pub garment_reach_cap_m: f32,
    /// Where each sole meets the floor, the lowest row of the mask under that foot, pixels. With the floor known
    /// this row is the guest's distance (about a centimetre a pixel at 3 m), which keypoints alone leave loose
    /// by several centimetres.
    pub contact_sigma_px: f32,
}

impl Default for FitOptions {
    fn default() -> Self {
        FitOptions {
            iterations: 30,
            keypoint_sigma: 0.008,
            silhouette_sigma_px: 2.0,
            depth_sigma_m: 0.03,
            use_silhouette: true,
            use_depth: true,
            garment_thickness_m: 0.015,
            garment_reach_cap_m: 0.04,
            contact_sigma_px: 1.0,
        }
    }
}

pub struct FitResult {
    pub params: ShapeParams,
    pub pose: Pose,
    /// Shaped model vertices in the bind pose, feet on y = 0.
    pub bind_vertices: Vec<Vec3>,
    pub skeleton: Skeleton,
    /// Posed model vertices in the booth's world frame.
    pub posed_vertices: Vec<Vec3>,
    pub initial_cost: f64,
    pub final_cost: f64,
    pub iterations: usize,
}

impl FitResult {
    /// Joint positions (bone heads) of the fitted body in the world frame.
    pub fn joints(&self) -> Vec<Vec3> {
        self.skeleton.world_transforms(&self.pose).iter().map(|m| Vec3::from(m.translation)).collect()
    }
}

/// Bones whose rotation is fitted (relative to the A-pose stance), with the prior's standard deviation (radians).
const POSED_BONES: [(&str, f32); 11] = [
    ("Spine1", 0.15),
    ("Neck", 0.3),
    ("LeftArm", 0.6),
    ("LeftForeArm", 0.6),
    ("RightArm", 0.6),
    ("RightForeArm", 0.6),
    ("LeftUpLeg", 0.4),
    ("LeftLeg", 0.15),
    ("RightUpLeg", 0.4),
    ("RightLeg", 0.15),
    ("Head", 0.4),
];
const SHAPE: usize = 6;
/// How far a guest's hips, neck or head stand off the stance's line over the feet, metres.
const UPRIGHT_SIGMA_M: f32 = 0.03;
/// A foot's sole in the image: its projected points this close to its lowest, pixels.
const SOLE_BAND_PX: f32 = 4.0;
/// How far a foot's lowest point may float off the floor, metres: tight, because a foot raised a little and
/// moved towards the camera meets the same mask row (the contact term alone cannot tell them apart).
const FLOOR_SIGMA_M: f64 = 0.004;
/// Beyond about this many pixels the foot-contact residual stops growing.
const CONTACT_CAP_PX: f32 = 40.0;
/// Left/right keypoint pairs across the torso (COCO: shoulders, hips) whose measured depth difference gives the
/// guest's turn about the vertical, which a frontal photo alone hardly shows.
const TORSO_PAIRS: [(usize, usize); 2] = [(5, 6), (11, 12)];
/// How far in from each keypoint of a pair (towards the pair's midpoint) the depth is read: a shoulder's own
/// pixel lies near the outline, where the sensor sees the body's side or the backdrop.
const TORSO_INSET: f32 = 0.25;
/// Noise of a measured left/right depth difference, metres (the sensor's few millimetres, clothes, the body's
/// own asymmetry).
const TORSO_DEPTH_SIGMA_M: f64 = 0.02;
/// How far an elbow may bend backwards past straight (sine of the angle; about 5 degrees, what many people's
/// elbows allow), and how hard the limit holds beyond it. A frontal photo shows a forearm bent forwards and one
/// bent backwards alike; only the forwards bend is a human elbow.
const ELBOW_HYPEREXTENSION_SIN: f32 = 0.087;
const ELBOW_LIMIT_SIGMA: f64 = 0.03;
/// How far the upper arms stand out of the body's coronal plane in the booth's A-pose (sine: about 10 degrees).
const ARM_SWING_SIGMA_SIN: f32 = 0.17;
/// A relaxed elbow's flexion and its spread (sines: about 10 degrees, give or take 10).
const ELBOW_REST_FLEX_SIN: f32 = 0.17;
const ELBOW_FLEX_SIGMA_SIN: f32 = 0.17;
const ROOT: usize = 6;
const PARAMS: usize = SHAPE + ROOT + 3 * POSED_BONES.len();
/// Keypoints on the face and hips are placed differently by detectors and by the mesh regressor: trust them less.
const KEYPOINT_WEIGHT: [f32; KEYPOINT_COUNT] =
    [0.5, 0.3, 0.3, 0.3, 0.3, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 0.5, 0.5, 1.0, 1.0, 1.0, 1.0, 0.6, 0.6, 0.6, 0.6, 0.6, 0.6];

fn shape_of(theta: &[f64]) -> ShapeParams {
    let c = |v: f64| v.clamp(0.0, 1.0) as f32;
    ShapeParams {
        gender: c(theta[0]),
        age: c(theta[1]),
        muscle: c(theta[2]),
        weight: c(theta[3]),
        height: c(theta[4]),
        proportions: c(theta[5]),
        ..ShapeParams::default()
    }
}

/// The shaped body for a shape, cached across Jacobian columns that only move the pose.
struct Shaped {
    key: [f64; SHAPE],
    vertices: Vec<Vec3>,
    skeleton: Skeleton,
    stance: Pose,
    /// In the stance, how far in front of the feet (world z) the hips, neck and head are, metres.
    upright: [f32; 3],
}

struct Problem<'a> {
    model: &'a BodyModel,
    obs: &'a FitObservation<'a>,
    options: &'a FitOptions,
    bones: Vec<usize>,
    /// Body vertices sampled for the silhouette and depth terms.
    samples: Vec<u32>,
    /// Mask boundary pixels the body's outline should reach.
    boundary: Vec<Vec2>,
    /// Distance (pixels) from each pixel to the nearest mask pixel (0 inside).
    outside_distance: Vec<f32>,
    /// A typical garment thickness seen from the camera, pixels.
    garment_px: f32,
    /// [`FitOptions::garment_reach_cap_m`] in pixels.
    reach_cap_px: f32,
    /// Body vertices of the left and the right foot (moved most by the foot and toe bones).
    feet: [Foot; 2],
    /// LeftFoot, RightFoot, Hips, Neck, Head.
    upright_bones: [usize; 5],
    /// Per side, the Arm, ForeArm and Hand bones (their heads: shoulder, elbow, wrist); then LeftUpLeg, RightUpLeg.
    elbow_bones: [[usize; 3]; 2],
    hip_bones: [usize; 2],
    /// Per image column, the bottom edge of its lowest mask pixel (None: an empty column).
    column_bottom: Vec<Option<f32>>,
    /// Per torso pair the sensor measured: the pair, and the measured depth of its left point less its right.
    torso_depth: Vec<((usize, usize), f32)>,
    cache: std::cell::RefCell<Option<Shaped>>,
}

impl Problem<'_> {
    fn shaped(&self, theta: &[f64]) -> std::cell::Ref<'_, Shaped> {
        let key: [f64; SHAPE] = theta[..SHAPE].try_into().unwrap();
        let stale = self.cache.borrow().as_ref().is_none_or(|c| c.key != key);
        if stale {
            let mut vertices = self.model.shape(&shape_of(theta));
            stand_on_ground(&mut vertices, self.model.body_vertex_count);
            let skeleton = Skeleton::from_vertices(self.model, &vertices);
            let stance = Pose::standard(&skeleton, StandardPose::APose);
            let upright = self.upright_offsets(&skeleton, &stance);
            *self.cache.borrow_mut() = Some(Shaped { key, vertices, skeleton, stance, upright });
        }
        std::cell::Ref::map(self.cache.borrow(), |c| c.as_ref().unwrap())
    }

    /// How far in front of the feet' midpoint (world z) the hips, neck and head stand in `pose`.
    fn upright_offsets(&self, skeleton: &Skeleton, pose: &Pose) -> [f32; 3] {
        self.upright_offsets_of(&skeleton.world_transforms(pose))
    }

    /// [`Self::upright_offsets`] from the pose's world transforms.
    fn upright_offsets_of(&self, world: &[glam::Affine3A]) -> [f32; 3] {
        let [left, right, hips, neck, head] = self.upright_bones.map(|b| world[b].translation.z);
        let feet = 0.5 * (left + right);
        [hips - feet, neck - feet, head - feet]
    }

    fn pose(&self, shaped: &Shaped, theta: &[f64]) -> Pose {
        let mut pose = shaped.stance.clone();
        for (k, &b) in self.bones.iter().enumerate() {
            let w = &theta[SHAPE + ROOT + 3 * k..SHAPE + ROOT + 3 * k + 3];
            pose.rotations[b] = (pose.rotations[b]
                * Quat::from_scaled_axis(Vec3::new(w[0] as f32, w[1] as f32, w[2] as f32)))
            .normalize();
        }
        let r = &theta[SHAPE + 3..SHAPE + 6];
        let root_rotation = Quat::from_scaled_axis(Vec3::new(r[0] as f32, r[1] as f32, r[2] as f32));
        shaped.skeleton.rotate_in_world(&mut pose, 0, root_rotation);
        let t = &theta[SHAPE..SHAPE + 3];
        pose.root_offset = Vec3::new(t[0] as f32, t[1] as f32, t[2] as f32);
        pose
    }

    fn residuals(&self, theta: &[f64]) -> Vec<f64> {
        let shaped = self.shaped(theta);
        let pose = self.pose(&shaped, theta);
        let posed = skin_vertices(self.model, &shaped.vertices, &shaped.skeleton.skinning_matrices(&pose));
        let cam = &self.obs.camera;
        let (w, h) = (cam.width as f32, cam.height as f32);
        let mut r = Vec::with_capacity(256);

        // Keypoint reprojection.
        let keypoints = self.model.keypoints(&posed);
        let sigma = (self.options.keypoint_sigma * h) as f64;
        for (k, p) in keypoints.iter().enumerate() {
            match self.obs.keypoints[k] {
                Some(kp) => {
                    let (xy, _) = cam.project(*p);
                    let weight = ((kp.confidence * KEYPOINT_WEIGHT[k]) as f64).sqrt() / sigma;
                    r.push(weight * (xy.x - kp.pixel.x) as f64);
                    r.push(weight * (xy.y - kp.pixel.y) as f64);
                }
                None => r.extend([0.0, 0.0]),
            }
        }

        // Silhouette: sampled body points stay inside the mask, and the mask's outline is reached by the body.
        let s_sigma = self.options.silhouette_sigma_px as f64;
        let projected: Vec<Vec2> = self.samples.iter().map(|&v| cam.project(posed[v as usize]).0).collect();
        let s_sigma = if self.options.use_silhouette { s_sigma } else { f64::INFINITY };
        let inside_weight = 1.0 / (s_sigma * (projected.len() as f64 / 100.0).sqrt());
        for xy in projected.iter().filter(|_| self.options.use_silhouette) {
            let d = if xy.x >= 0.0 && xy.y >= 0.0 && xy.x < w && xy.y < h {
                self.outside_distance[(xy.y as u32 * cam.width + xy.x as u32) as usize]
            } else {
                self.outside_distance.iter().cloned().fold(0.0, f32::max)
            };
            r.push(inside_weight * d as f64);
        }
        // Distance from each outline pixel to the nearest projected body vertex (all of them, binned on a grid:
        // sparse samples would leave gaps that read as "not reached" and inflate the body).
        let reach_weight = 1.0 / (s_sigma * (self.boundary.len().max(1) as f64 / 100.0).sqrt());
        // Clothes lie outside the body: an outline within a garment's thickness of the body counts as reached.
        let grid = PointGrid::new(posed[..self.model.body_vertex_count].iter().map(|p| cam.project(*p).0), 8.0);
        for b in self.boundary.iter().filter(|_| self.options.use_silhouette) {
            let gap = (grid.nearest_distance(*b, 40.0) - self.garment_px).max(0.0);
            // Soft cap: linear for small gaps, flat far beyond the cap.
            let gap = self.reach_cap_px * (gap / self.reach_cap_px).tanh();
            r.push(reach_weight * gap as f64);
        }

        // Foot contact: each foot's lowest point in the image lies on the mask's bottom under that foot. The
        // columns compared are those of the foot's sole (its points within a few pixels of its lowest), so the
        // hem of a dress between the feet does not count.
        for foot in &self.feet {
            let points: Vec<Vec2> =
                foot.heel.iter().chain(&foot.toes).map(|&v| cam.project(posed[v as usize]).0).collect();
            let lowest = points.iter().map(|p| p.y).fold(f32::NEG_INFINITY, f32::max);
            let sole = points.iter().filter(|p| p.y > lowest - SOLE_BAND_PX);
            let (x0, x1) = sole.fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), p| (a.min(p.x), b.max(p.x)));
            let columns = (x0.floor().max(0.0) as usize)..=(x1.ceil().min(w - 1.0).max(0.0) as usize);
            let bottom = self.column_bottom.get(columns).into_iter().flatten().flatten().cloned().reduce(f32::max);
            // Soft cap: a detector that put the ankles 40 px off (grey legs on a grey floor) is overruled, while a
            // mask bottom far off pulls no harder than the cap.
            let residual = bottom.map_or(0.0, |b| {
                CONTACT_CAP_PX * ((lowest - b) / CONTACT_CAP_PX).tanh() / self.options.contact_sigma_px
            });
            r.push(residual as f64);
        }

        // Depth of the sampled points facing the camera, where measured; points far off (the far side of the
        // body, other objects) are ignored rather than fought.
        if let Some(depth) = self.obs.depth.filter(|_| self.options.use_depth) {
            let z_sigma = self.options.depth_sigma_m as f64;
            let weight = 1.0 / (z_sigma * (projected.len() as f64 / 100.0).sqrt());
            for (xy, &v) in projected.iter().zip(&self.samples) {
                let z = cam.world_to_camera.transform_point3(posed[v as usize]).z;
                let measured = (xy.x >= 0.0 && xy.y >= 0.0 && xy.x < w && xy.y < h)
                    .then(|| depth.metres(xy.x as u32, xy.y as u32))
                    .flatten();
                let residual = match measured {
                    Some(m) if (z - m).abs() < 0.12 => (z - m) as f64,
                    _ => 0.0,
                };
                r.push(weight * residual);
            }
        }

        // The turn from depth: across the shoulders and the hips, the body's left-less-right depth as the sensor
        // measured it. Used in both stages: keypoints and contact alone chose a 28-degree turn for a guest turned
        // 12 (the far side 23 cm off), beyond the per-point depth term's gate that would have pulled it back.
        let inset = |a: Vec3, b: Vec3| a + TORSO_INSET * (0.5 * (a + b) - a);
        let depth_of = |p: Vec3| cam.world_to_camera.transform_point3(p).z;
        for &((left, right), measured) in &self.torso_depth {
            let (a, b) = (keypoints[left], keypoints[right]);
            let fitted = depth_of(inset(a, b)) - depth_of(inset(b, a));
            r.push((fitted - measured) as f64 / TORSO_DEPTH_SIGMA_M);
        }

        // Priors: the average guest, the booth's stance, feet on the floor.
        for k in 0..SHAPE {
            r.push((theta[k] - 0.5) / 0.35);
        }
        // Guests stand upright: leaning towards the camera is nearly invisible in a frontal photo, so it is held
        // by the prior; turning about the vertical is free.
        for (c, sigma) in [0.08, 1.0, 0.08].iter().enumerate() {
            r.push(theta[SHAPE + 3 + c] / sigma);
        }
        for (k, (_, sigma)) in POSED_BONES.iter().enumerate() {
            for c in 0..3 {
                r.push(theta[SHAPE + ROOT + 3 * k + c] / *sigma as f64);
            }
        }
        // Guests stand upright over their feet. A lean towards the camera (from the ankles, the hips or the legs'
        // swing) hardly changes a frontal photo but moves the whole upper body in depth; measured, the fit leaned
        // the dev guests 5-19 cm towards the camera at the head, so the hips, neck and head keep the stance's
        // place in front of the feet within a few centimetres.
        let world = shaped.skeleton.world_transforms(&pose);
        let leaned = self.upright_offsets_of(&world);
        for (now, stance) in leaned.iter().zip(&shaped.upright) {
            r.push(((now - stance) / UPRIGHT_SIGMA_M) as f64);
        }
        // Elbows flex forwards only. Without this the fit chose either bend with equal ease and bent the
        // forearms of three dev guests up to 7 degrees backwards.
        let head = |b: usize| Vec3::from(world[b].translation);
        let hips = self.hip_bones.map(head);
        let bends = self.elbow_bones.map(|bones| elbow_bend(bones.map(head), hips));
        for bend in bends {
            r.push(((-bend - ELBOW_HYPEREXTENSION_SIN).max(0.0) as f64) / ELBOW_LIMIT_SIGMA);
        }
        // The booth's pose guide asks for the arms out to the sides. A frontal photo hardly shows an upper arm
        // swung forwards or back, and the fit used that freedom to fix a small bone-length mismatch: measured,
        // it swung dev guests' arms back until their hands were 10-23 cm behind where they were.
        for bones in self.elbow_bones {
            let swing = arm_swing([head(bones[0]), head(bones[1])], hips);
            r.push((swing / ARM_SWING_SIGMA_SIN) as f64);
        }
        // A relaxed arm's elbow rests a little flexed; the photo shows the flexion's sideways part only, so its
        // depth part leans on this.
        for bend in bends {
            r.push(((bend - ELBOW_REST_FLEX_SIN) / ELBOW_FLEX_SIGMA_SIN) as f64);
        }
        // Guests stand on both feet, flat: a leg swung towards the camera looks much like a straight one from the
        // front, so each foot's heel and toes are held on the floor, not just the body's lowest point (with only
        // its lowest point held, a fitted foot tipped its toes 4.5 cm up and met the mask's bottom 10 cm in front
        // of where the guest stood).
        for part in self.feet.iter().flat_map(|foot| [&foot.heel, &foot.toes]) {
            let lowest = part.iter().map(|&v| posed[v as usize].y).fold(f32::INFINITY, f32::min);
            r.push(lowest as f64 / FLOOR_SIGMA_M);
        }
        r
    }
}

/// How far the forearm bends towards the body's front, as the sine of the angle: the forearm's direction, less its
/// part along the upper arm, along the body's forward direction (from the hips, left to right, and the vertical).
/// `arm` is the shoulder, elbow and wrist; `hips` the left and right hip joints.
pub fn elbow_bend([shoulder, elbow, wrist]: [Vec3; 3], hips: [Vec3; 2]) -> f32 {
    let upper = (elbow - shoulder).normalize_or_zero();
    let fore = (wrist - elbow).normalize_or_zero();
    (fore - fore.dot(upper) * upper).dot(body_forward(hips))
}

/// How far the upper arm swings towards the body's front, as the sine of the angle out of the body's coronal plane.
pub fn arm_swing([shoulder, elbow]: [Vec3; 2], hips: [Vec3; 2]) -> f32 {
    (elbow - shoulder).normalize_or_zero().dot(body_forward(hips))
}

/// The body's forward direction from its left and right hip joints and the vertical.
fn body_forward([left_hip, right_hip]: [Vec3; 2]) -> Vec3 {
    (left_hip - right_hip).cross(Vec3::Y).normalize_or_zero()
}

/// For each torso pair both of whose keypoints were detected: the sensor's depth at each point moved
/// [`TORSO_INSET`] towards the other (median of the measured person pixels in a small window), left less right.
fn torso_depth_differences(obs: &FitObservation, depth: &DepthImage) -> Vec<((usize, usize), f32)> {
    let read = |p: Vec2| -> Option<f32> {
        let radius = 3i64;
        let mut values: Vec<f32> = Vec::new();
        for dy in -radius..=radius {
            for dx in -radius..=radius {
                let (x, y) = (p.x as i64 + dx, p.y as i64 + dy);
                if x < 0 || y < 0 || x >= depth.width as i64 || y >= depth.height as i64 {
                    continue;
                }
                let (x, y) = (x as u32, y as u32);
                let on_person =
                    x < obs.mask.width && y < obs.mask.height && obs.mask.inside[(y * obs.mask.width + x) as usize];
                if let Some(m) = depth.metres(x, y).filter(|_| on_person) {
                    values.push(m);
                }
            }
        }
        (values.len() >= 5).then(|| {
            values.sort_by(f32::total_cmp);
            values[values.len() / 2]
        })
    };
    TORSO_PAIRS
        .iter()
        .filter_map(|&(left, right)| {
            let (a, b) = (obs.keypoints[left]?.pixel, obs.keypoints[right]?.pixel);
            let inset = |p: Vec2, q: Vec2| p + TORSO_INSET * (0.5 * (p + q) - p);
            let measured = read(inset(a, b))? - read(inset(b, a))?;
            // More than half a metre across a torso is not the torso (an arm in front, a flying pixel).
            (measured.abs() < 0.5).then_some(((left, right), measured))
        })
        .collect()
}

/// One foot's body vertices: those moved most by the foot bone (heel and arch) and by the toe bones.
#[derive(Clone)]
struct Foot {
    heel: Vec<u32>,
    toes: Vec<u32>,
}

/// 2D points binned into square cells, for nearest-point queries within a radius.
struct PointGrid {
    cell: f32,
    cells: std::collections::HashMap<(i32, i32), Vec<Vec2>>,
}

impl PointGrid {
    fn new(points: impl Iterator<Item = Vec2>, cell: f32) -> PointGrid {
        let mut cells: std::collections::HashMap<(i32, i32), Vec<Vec2>> = std::collections::HashMap::new();
        for p in points.filter(|p| p.is_finite()) {
            cells.entry(((p.x / cell).floor() as i32, (p.y / cell).floor() as i32)).or_default().push(p);
        }
        PointGrid { cell, cells }
    }

    /// Distance to the nearest point, or `limit` if none is within it.
    fn nearest_distance(&self, q: Vec2, limit: f32) -> f32 {
        let reach = (limit / self.cell).ceil() as i32;
        let (cx, cy) = ((q.x / self.cell).floor() as i32, (q.y / self.cell).floor() as i32);
        let mut best = limit * limit;
        for dy in -reach..=reach {
            for dx in -reach..=reach {
                if let Some(points) = self.cells.get(&(cx + dx, cy + dy)) {
                    for p in points {
                        best = best.min(p.distance_squared(q));
                    }
                }
            }
        }
        best.sqrt()
    }
}

/// Fits the body to the observation. Errors when there is nothing to fit (no keypoints and an empty mask).
pub fn fit_body(model: &BodyModel, obs: &FitObservation, options: &FitOptions) -> Result<FitResult> {
    let detected = obs.keypoints.iter().filter(|k| k.is_some()).count();
    if obs.mask.area() == 0 || detected < 4 {
        return Err(Error::Invalid(format!("no person to fit: {} mask pixels, {detected} keypoints", obs.mask.area())));
    }
    let bones: Vec<usize> = POSED_BONES.iter().filter_map(|(name, _)| model.bone_index(name)).collect();
    let upright: Vec<usize> =
        ["LeftFoot", "RightFoot", "Hips", "Neck", "Head"].iter().filter_map(|name| model.bone_index(name)).collect();
    if bones.len() != POSED_BONES.len() || upright.len() != 5 {
        return Err(Error::Invalid("the body model lacks a bone the fit poses".into()));
    }
    let upright_bones: [usize; 5] = upright.try_into().unwrap();
    let bone =
        |name: &str| model.bone_index(name).ok_or_else(|| Error::Invalid(format!("the body model lacks {name}")));
    let arm = |side: &str| -> Result<[usize; 3]> {
        Ok([bone(&format!("{side}Arm"))?, bone(&format!("{side}ForeArm"))?, bone(&format!("{side}Hand"))?])
    };
    let elbow_bones = [arm("Left")?, arm("Right")?];
    let hip_bones = [bone("LeftUpLeg")?, bone("RightUpLeg")?];
    let samples: Vec<u32> = (0..model.body_vertex_count as u32).step_by(4).collect();
    let (w, h) = (obs.mask.width as usize, obs.mask.height as usize);
    let mut boundary: Vec<Vec2> = (0..w * h)
        .filter(|&i| {
            let (x, y) = (i % w, i / w);
            obs.mask.inside[i]
                && (x == 0
                    || y == 0
                    || x == w - 1
                    || y == h - 1
                    || !obs.mask.inside[i - 1]
                    || !obs.mask.inside[i + 1]
                    || !obs.mask.inside[i - w]
                    || !obs.mask.inside[i + w])
        })
        .map(|i| Vec2::new((i % w) as f32 + 0.5, (i / w) as f32 + 0.5))
        .collect();
    let stride = boundary.len().div_ceil(300).max(1);
    boundary = boundary.into_iter().step_by(stride).collect();
    let distance = obs.camera.world_to_camera.transform_point3(Vec3::new(0.0, 1.0, 0.0)).z.max(0.5);
    let garment_px = options.garment_thickness_m * obs.camera.fy / distance;
    let reach_cap_px = (options.garment_reach_cap_m * obs.camera.fy / distance).max(1.0);
    let outside_distance = crate::matte::distance_to(&obs.mask.inside, obs.mask.width, obs.mask.height);
    let column_bottom: Vec<Option<f32>> =
        (0..w).map(|x| (0..h).rev().find(|&y| obs.mask.inside[y * w + x]).map(|y| y as f32 + 1.0)).collect();
    // Measured once; used in both stages (stage 1 leaves out only the per-point depth term).
    let torso_depth = match obs.depth {
        Some(depth) if options.use_depth => torso_depth_differences(obs, depth),
        _ => Vec::new(),
    };
    let feet = ["Left", "Right"].map(|side| {
        let moved_by = |part: &str| {
            (0..model.body_vertex_count as u32)
                .filter(|&v| model.bones[model.dominant_bone(v as usize)].name.contains(&format!("{side}{part}")))
                .collect::<Vec<u32>>()
        };
        Foot { heel: moved_by("Foot"), toes: moved_by("Toe") }
    });

    // Stage 1, keypoints, the feet's contact with the mask and the priors: gets the limbs and the guest's distance
    // roughly right, where the silhouette terms alone would settle in a poor local minimum (and a guest whose
    // ankles the detector put 40 px up the shins would stand 20 cm too far back). Stage 2 adds the silhouette
    // (and depth).
    let mut theta = vec![0.0f64; PARAMS];
    theta[..SHAPE].fill(0.5);
    let keypoints_only = FitOptions { use_silhouette: false, use_depth: false, ..options.clone() };
    let stage1 = Problem {
        model,
        obs,
        options: &keypoints_only,
        bones: bones.clone(),
        samples: samples.clone(),
        boundary: Vec::new(),
        outside_distance: Vec::new(),
        garment_px,
        reach_cap_px,
        feet: feet.clone(),
        upright_bones,
        elbow_bones,
        hip_bones,
        column_bottom: column_bottom.clone(),
        torso_depth: torso_depth.clone(),
        cache: Default::default(),
    };
    let (theta, initial_cost, _, iterations1) = levenberg_marquardt(&stage1, theta, options.iterations);
    let problem = Problem {
        model,
        obs,
        options,
        bones,
        samples,
        boundary,
        outside_distance,
        garment_px,
        reach_cap_px,
        feet,
        upright_bones,
        elbow_bones,
        hip_bones,
        column_bottom,
        torso_depth,
        cache: Default::default(),
    };
    let (theta, _, final_cost, iterations2) = if options.use_silhouette || (options.use_depth && obs.depth.is_some()) {
        levenberg_marquardt(&problem, theta, options.iterations)
    } else {
        (theta, 0.0, 0.0, 0)
    };
    let final_cost = if iterations2 == 0 { cost(&problem.residuals(&theta)) } else { final_cost };
    let iterations = iterations1 + iterations2;

    let shaped = problem.shaped(&theta);
    let pose = problem.pose(&shaped, &theta);
    let posed_vertices = skin_vertices(model, &shaped.vertices, &shaped.skeleton.skinning_matrices(&pose));
    Ok(FitResult {
        params: shape_of(&theta),
        pose,
        bind_vertices: shaped.vertices.clone(),
        skeleton: shaped.skeleton.clone(),
        posed_vertices,
        initial_cost,
        final_cost,
        iterations,
    })
}

fn cost(r: &[f64]) -> f64 {
    0.5 * r.iter().map(|v| v * v).sum::<f64>()
}

/// Levenberg-Marquardt on the problem's residuals. Returns the parameters, initial and final cost, iterations.
fn levenberg_marquardt(problem: &Problem, mut theta: Vec<f64>, max_iterations: usize) -> (Vec<f64>, f64, f64, usize) {
    let n = theta.len();
    let mut r = problem.residuals(&theta);
    let initial = cost(&r);
    let mut current = initial;
    let mut lambda = 1e-2;
    let mut iterations = 0;
    for _ in 0..max_iterations {
        iterations += 1;
        // Forward-difference Jacobian; shape columns first so the shaped-body cache is reused by the rest.
        let m = r.len();
        let mut jac = vec![0.0f64; m * n];
        for j in 0..n {
            let step = if j < SHAPE { 1e-3 } else { 1e-4 };
            let mut t = theta.clone();
            t[j] += step;
            let rj = problem.residuals(&t);
            for i in 0..m {
                jac[i * n + j] = (rj[i] - r[i]) / step;
            }
        }
        let mut jtj = vec![0.0f64; n * n];
        let mut jtr = vec![0.0f64; n];
        for i in 0..m {
            let row = &jac[i * n..(i + 1) * n];
            for a in 0..n {
                if row[a] == 0.0 {
                    continue;
                }
                jtr[a] += row[a] * r[i];
                for b in a..n {
                    jtj[a * n + b] += row[a] * row[b];
                }
            }
        }
        for a in 0..n {
            for b in 0..a {
                jtj[a * n + b] = jtj[b * n + a];
            }
        }
        let mut improved = false;
        for _ in 0..8 {
            let mut damped = jtj.clone();
            for a in 0..n {
                damped[a * n + a] += lambda * (jtj[a * n + a] + 1e-6);
            }
            let Some(delta) = solve_spd(&damped, &jtr.iter().map(|v| -v).collect::<Vec<_>>()) else {
                lambda *= 10.0;
                continue;
            };
            let candidate: Vec<f64> = theta
                .iter()
                .zip(&delta)
                .enumerate()
                .map(|(k, (t, d))| if k < SHAPE { (t + d).clamp(0.0, 1.0) } else { t + d })
                .collect();
            let rc = problem.residuals(&candidate);
            let c = cost(&rc);
            if c < current {
                theta = candidate;
                r = rc;
                let relative = (current - c) / current.max(1e-12);
                current = c;
                lambda = (lambda * 0.3).max(1e-7);
                improved = relative > 1e-5;
                break;
            }
            lambda *= 10.0;
        }
        if !improved {
            break;
        }
    }
    (theta, initial, current, iterations)
}

/// Cholesky solve of a symmetric positive definite system; None if it is not.
fn solve_spd(a: &[f64], b: &[f64]) -> Option<Vec<f64>> {
    let n = b.len();
    let mut l = vec![0.0f64; n * n];
    for i in 0..n {
        for j in 0..=i {
            let mut s = a[i * n + j];
            for k in 0..j {
                s -= l[i * n + k] * l[j * n + k];
            }
            if i == j {
                if s <= 0.0 {
                    return None;
                }
                l[i * n + i] = s.sqrt();
            } else {
                l[i * n + j] = s / l[j * n + j];
            }
        }
    }
    let mut y = vec![0.0f64; n];
    for i in 0..n {
        let s: f64 = (0..i).map(|k| l[i * n + k] * y[k]).sum();
        y[i] = (b[i] - s) / l[i * n + i];
    }
    let mut x = vec![0.0f64; n];
    for i in (0..n).rev() {
        let s: f64 = (i + 1..n).map(|k| l[k * n + i] * x[k]).sum();
        x[i] = (y[i] - s) / l[i * n + i];
    }
    Some(x)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cholesky_solves_a_small_system() {
        let a = [4.0, 1.0, 0.0, 1.0, 3.0, 1.0, 0.0, 1.0, 2.0];
        let x = solve_spd(&a, &[1.0, 2.0, 3.0]).unwrap();
        for i in 0..3 {
            let ax: f64 = (0..3).map(|j| a[i * 3 + j] * x[j]).sum();
            assert!((ax - [1.0, 2.0, 3.0][i]).abs() < 1e-12);
        }
    }

    /// The bend is the sine of the forearm's angle towards the body's front: +sin for a forward flexion, -sin for
    /// a backward one, 0 for a straight arm or one bent sideways, whichever way the body is turned.
    #[test]
    fn the_elbow_bend_is_the_sine_of_the_forearms_angle_to_the_front() {
        for turn_deg in [0.0f32, 35.0, -120.0] {
            let turn = Quat::from_rotation_y(turn_deg.to_radians());
            let hips = [turn * Vec3::new(0.1, 1.0, 0.0), turn * Vec3::new(-0.1, 1.0, 0.0)];
            let (shoulder, elbow) = (turn * Vec3::new(0.2, 1.4, 0.0), turn * Vec3::new(0.4, 1.2, 0.0));
            let along = (elbow - shoulder).normalize();
            let front = turn * Vec3::Z;
            let sideways = along.cross(front);
            for (angle_deg, towards, expected_sign) in
                [(20.0f32, front, 1.0f32), (20.0, -front, -1.0), (0.0, front, 0.0), (30.0, sideways, 0.0)]
            {
                let a = angle_deg.to_radians();
                let wrist = elbow + 0.25 * (along * a.cos() + towards * a.sin());
                let bend = elbow_bend([shoulder, elbow, wrist], hips);
                assert!(
                    (bend - expected_sign * a.sin()).abs() < 1e-5,
                    "turn {turn_deg}, {angle_deg} degrees: bend {bend}"
                );
            }
        }
    }

    /// The swing is the sine of the upper arm's angle out of the body's coronal plane: positive forwards,
    /// negative back, 0 for an arm raised sideways at any angle, whichever way the body is turned.
    #[test]
    fn the_arm_swing_is_the_sine_of_the_upper_arms_angle_out_of_the_coronal_plane() {
        for turn_deg in [0.0f32, 35.0, -120.0] {
            let turn = Quat::from_rotation_y(turn_deg.to_radians());
            let hips = [turn * Vec3::new(0.1, 1.0, 0.0), turn * Vec3::new(-0.1, 1.0, 0.0)];
            let shoulder = turn * Vec3::new(0.2, 1.4, 0.0);
            for (side_deg, swing_deg) in [(45.0f32, 0.0f32), (90.0, 0.0), (45.0, 15.0), (30.0, -25.0)] {
                let (side, swing) = (side_deg.to_radians(), swing_deg.to_radians());
                // Lowered `side` from horizontal in the coronal plane, then swung `swing` towards the front.
                let coronal = Vec3::new(side.cos(), -side.sin(), 0.0);
                let arm = coronal * swing.cos() + Vec3::Z * swing.sin();
                let elbow = shoulder + 0.3 * (turn * arm);
                let measured = arm_swing([shoulder, elbow], hips);
                assert!((measured - swing.sin()).abs() < 1e-5, "turn {turn_deg}, {side_deg}/{swing_deg}: {measured}");
            }
        }
    }
}
