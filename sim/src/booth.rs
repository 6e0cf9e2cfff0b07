//! The simulated booth: camera models, frame rendering (subject over backdrop, sensor noise, depth) and the
//! ground truth that comes with every frame.

use crate::backdrop::{Backdrop, value_noise};
use crate::subject::Subject;
use glam::{Vec2, Vec3};
use lifelike_core::body::BodyModel;
use lifelike_core::camera::Camera;
use lifelike_core::frame::{DepthImage, Frame, FrameSource, Intrinsics};
use lifelike_core::image::{LinearImage, linear_to_srgb};
use lifelike_core::mesh::SkinnedMesh;
use lifelike_core::render::raster::{NO_TRIANGLE, rasterize};
use lifelike_core::rng::SplitMix64;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CameraModel {
    /// 1280x720 colour, about 70 degrees horizontal field of view.
    Webcam720p,
    /// 1920x1080 colour with aligned stereo depth (75 mm baseline), about 69 degrees horizontal.
    OakD1080p,
}

impl CameraModel {
    fn size_and_hfov(self) -> (u32, u32, f32) {
        match self {
            CameraModel::Webcam720p => (1280, 720, 70.0),
            CameraModel::OakD1080p => (1920, 1080, 69.0),
        }
    }

    pub fn has_depth(self) -> bool {
        self == CameraModel::OakD1080p
    }
}

#[derive(Clone, Debug)]
pub struct BoothConfig {
    pub seed: u64,
    pub camera: CameraModel,
    /// Render at another resolution with the same field of view (tests use small frames).
    pub resolution: Option<(u32, u32)>,
    /// Another lens: horizontal field of view in degrees (the camera model's own otherwise).
    pub hfov_deg: Option<f32>,
    pub texture_size: u32,
    /// What a sampled guest wears; None: the fitted layers, as [`Subject::sample`].
    pub wardrobe: Option<crate::Wardrobe>,
    /// Another booth for the same guest: the backdrop, camera placement, light and sensor noise drawn from this
    /// seed instead of `seed` (which then only chooses the guest). None: everything from `seed`, as always.
    pub booth_seed: Option<u64>,
}

impl BoothConfig {
    pub fn new(seed: u64, camera: CameraModel) -> Self {
        BoothConfig {
            seed,
            camera,
            resolution: None,
            hfov_deg: None,
            texture_size: 1024,
            wardrobe: None,
            booth_seed: None,
        }
    }

    /// The seed of the booth's own draws (backdrop, camera, light, noise).
    pub fn booth_seed(&self) -> u64 {
        self.booth_seed.unwrap_or(self.seed)
    }
}

/// What the simulator knows and a real booth would not: for scoring.
pub struct GroundTruth<'a> {
    pub camera: &'a Camera,
    /// The sampled body behind a simulated guest (None for a guest given as a mesh).
    pub subject: Option<&'a Subject>,
    /// The guest's surface as the camera sees it (posed, dressed), world space, and its albedo.
    pub mesh: &'a SkinnedMesh,
    pub albedo: &'a LinearImage,
    /// Person coverage per pixel of the last subject frame (at least half the pixel's area).
    pub mask: &'a [bool],
}

pub struct SimulatedBooth {
    config: BoothConfig,
    camera: Camera,
    backdrop: Backdrop,
    subject: Option<Subject>,
    mesh: SkinnedMesh,
    albedo: LinearImage,
    light: Vec3,
    /// Subject colour and coverage, rendered once (the scene is static); noise is added per frame.
    frame_linear: LinearImage,
    plate_linear: LinearImage,
    mask: Vec<bool>,
    /// Camera-space depth per pixel (metres), subject over backdrop, before sensor effects.
    true_depth: Vec<f32>,
    frames_taken: u64,
}

/// Samples per pixel along each axis for antialiased edges.
const SUPERSAMPLE: u32 = 2;

impl SimulatedBooth {
    /// A booth with a sampled guest.
    pub fn new(model: &BodyModel, config: BoothConfig) -> SimulatedBooth {
        let mut rng = SplitMix64::new(config.seed);
        let mut backdrop = Backdrop::sample(&mut rng);
        let wardrobe = config.wardrobe.unwrap_or(crate::Wardrobe::Fitted);
        let subject = Subject::sample_dressed(model, rng.next_u64(), config.texture_size, wardrobe);
        if let Some(seed) = config.booth_seed {
            (rng, backdrop) = Self::booth_draws(seed);
        }
        let (mesh, albedo) = (subject.mesh.clone(), subject.albedo.clone());
        Self::build(config, rng, backdrop, Some(subject), mesh, albedo)
    }

    /// A booth whose guest is a given textured mesh (metres, Y up, facing +Z; stood on the floor at the booth's
    /// spot by the caller).
    pub fn with_guest_mesh(config: BoothConfig, mesh: SkinnedMesh, albedo: LinearImage) -> SimulatedBooth {
        let (rng, backdrop) = Self::booth_draws(config.booth_seed());
        Self::build(config, rng, backdrop, None, mesh, albedo)
    }

    /// The backdrop of a booth seed, and its generator placed where the camera's draws start (after the draw a
    /// sampled guest takes, so a booth seed gives the same booth with or without a sampled guest).
    fn booth_draws(seed: u64) -> (SplitMix64, Backdrop) {
        let mut rng = SplitMix64::new(seed);
        let backdrop = Backdrop::sample(&mut rng);
        let _ = rng.next_u64();
        (rng, backdrop)
    }

    fn build(
        config: BoothConfig,
        mut rng: SplitMix64,
        backdrop: Backdrop,
        subject: Option<Subject>,
        mesh: SkinnedMesh,
        albedo: LinearImage,
    ) -> SimulatedBooth {
        let (native_w, native_h, native_hfov) = config.camera.size_and_hfov();
        let hfov = config.hfov_deg.unwrap_or(native_hfov).clamp(10.0, 150.0);
        let (width, height) = config.resolution.unwrap_or((native_w, native_h));
        let vfov = 2.0 * ((0.5 * hfov.to_radians()).tan() * height as f32 / width as f32).atan().to_degrees();
        // Camera at chest height a few metres away, tilted a little down to frame the whole body.
        let eye = Vec3::new(rng.range(-0.05, 0.05), rng.range(1.0, 1.2), rng.range(2.8, 3.2));
        let camera = Camera::look_at(eye, Vec3::new(0.0, 0.88, 0.0), Vec3::Y, width, height, vfov);
        let light = Vec3::new(rng.range(-0.6, 0.6), rng.range(0.5, 1.0), 1.0).normalize();
        let mut booth = SimulatedBooth {
            config,
            camera,
            backdrop,
            subject,
            mesh,
            albedo,
            light,
            frame_linear: LinearImage::new(1, 1, Vec3::ZERO),
            plate_linear: LinearImage::new(1, 1, Vec3::ZERO),
            mask: Vec::new(),
            true_depth: Vec::new(),
            frames_taken: 0,
        };
        booth.render_scene();
        booth
    }

    pub fn camera(&self) -> &Camera {
        &self.camera
    }

    /// The booth's light on the guest: what a real booth's light calibration measures.
    pub fn light(&self) -> lifelike_core::texture::BoothLight {
        lifelike_core::texture::BoothLight { direction: self.light, ambient: 0.35, diffuse: 0.7 }
    }

    pub fn subject(&self) -> Option<&Subject> {
        self.subject.as_ref()
    }

    pub fn ground_truth(&self) -> GroundTruth<'_> {
        GroundTruth {
            camera: &self.camera,
            subject: self.subject.as_ref(),
            mesh: &self.mesh,
            albedo: &self.albedo,
            mask: &self.mask,
        }
    }

    /// The ground-truth subject as a static textured GLB (posed, dressed mesh in world space).
    pub fn ground_truth_glb(&self) -> lifelike_core::Result<Vec<u8>> {
        lifelike_core::export::glb::static_mesh_glb("ground-truth-subject", &self.mesh, &self.albedo)
    }

    fn ray(&self, pixel: Vec2) -> Vec3 {
        let c = &self.camera;
        let dir_cam = Vec3::new((pixel.x - c.cx) / c.fx, (pixel.y - c.cy) / c.fy, 1.0);
        // Camera-space z of the returned direction is 1, so ray parameters are optical-axis depths.
        c.world_to_camera.inverse().transform_vector3(dir_cam)
    }

    /// Renders subject and plate once at SUPERSAMPLE^2 samples per pixel, and the per-pixel truth.
    fn render_scene(&mut self) {
        let (w, h) = (self.camera.width, self.camera.height);
        let s = SUPERSAMPLE;
        let mut fine_camera = self.camera;
        fine_camera.width *= s;
        fine_camera.height *= s;
        fine_camera.fx *= s as f32;
        fine_camera.fy *= s as f32;
        fine_camera.cx *= s as f32;
        fine_camera.cy *= s as f32;
        let mesh = &self.mesh;
        let fine = rasterize(&fine_camera, &mesh.positions, &mesh.triangles);
        let eye = self.camera.eye();
        let mut frame = LinearImage::new(w, h, Vec3::ZERO);
        let mut plate = LinearImage::new(w, h, Vec3::ZERO);
        self.mask = vec![false; (w * h) as usize];
        self.true_depth = vec![f32::INFINITY; (w * h) as usize];
        for y in 0..h {
            for x in 0..w {
                let (mut colour, mut background, mut covered) = (Vec3::ZERO, Vec3::ZERO, 0);
                let mut nearest = f32::INFINITY;
                for sy in 0..s {
                    for sx in 0..s {
                        let pixel =
                            Vec2::new(x as f32 + (sx as f32 + 0.5) / s as f32, y as f32 + (sy as f32 + 0.5) / s as f32);
                        let (back, back_depth) = self.backdrop.trace(eye, self.ray(pixel));
                        background += back;
                        let i = ((y * s + sy) * w * s + x * s + sx) as usize;
                        let t = fine.triangle[i];
                        if t == NO_TRIANGLE {
                            colour += back;
                            nearest = nearest.min(back_depth);
                            continue;
                        }
                        covered += 1;
                        nearest = nearest.min(fine.depth[i]);
                        let tri = mesh.triangles[t as usize];
                        let b = fine.barycentric[i];
                        let n: Vec3 =
                            (0..3).map(|k| b[k] * mesh.normals[tri[k] as usize]).sum::<Vec3>().normalize_or_zero();
                        let uv: Vec2 = (0..3).map(|k| b[k] * mesh.uvs[tri[k] as usize]).sum();
                        colour += self.albedo.sample(uv) * self.light().shading(n);
                    }
                }
                let samples = (s * s) as f32;
                frame.set(x, y, colour / samples);
                plate.set(x, y, background / samples);
                let i = (y * w + x) as usize;
                self.mask[i] = 2 * covered >= s * s;
                self.true_depth[i] = nearest;
            }
        }
        self.frame_linear = frame;
        self.plate_linear = plate;
    }

    fn intrinsics(&self) -> Intrinsics {
        let c = &self.camera;
        Intrinsics { width: c.width, height: c.height, fx: c.fx, fy: c.fy, cx: c.cx, cy: c.cy }
    }

    /// A frame as the sensor delivers it: sRGB with per-frame noise, depth with stereo noise and holes.
    fn capture(&mut self, with_subject: bool) -> Frame {
        let index = self.frames_taken;
        self.frames_taken += 1;
        let mut rng = SplitMix64::new(self.config.booth_seed() ^ (index + 1).wrapping_mul(0xD6E8_FEB8_6659_FD93));
        let linear = if with_subject { &self.frame_linear } else { &self.plate_linear };
        let mut rgb = image::RgbImage::new(linear.width, linear.height);
        for (p, c) in rgb.pixels_mut().zip(&linear.pixels) {
            *p = image::Rgb(c.to_array().map(|v| {
                // Roughly Gaussian read noise of 1.5 levels.
                let noise = (rng.next_f32() + rng.next_f32() + rng.next_f32() - 1.5) * 2.0 * 1.5;
                (linear_to_srgb(v) * 255.0 + noise).round().clamp(0.0, 255.0) as u8
            }));
        }
        let depth = self.config.camera.has_depth().then(|| self.depth_frame(with_subject, &mut rng));
        Frame { timestamp_us: index * 33_333, rgb, depth, intrinsics: self.intrinsics() }
    }

    /// Stereo-like depth: error growing with the square of distance (75 mm baseline, 800 px stereo focal length,
    /// 0.15 px disparity noise), no measurement next to depth edges (occlusion) and in seeded low-texture blobs.
    fn depth_frame(&self, with_subject: bool, rng: &mut SplitMix64) -> DepthImage {
        let (w, h) = (self.camera.width, self.camera.height);
        let plate_depth: Vec<f32>;
        let truth: &[f32] = if with_subject {
            &self.true_depth
        } else {
            let eye = self.camera.eye();
            plate_depth = (0..h)
                .flat_map(|y| (0..w).map(move |x| (x, y)))
                .map(|(x, y)| self.backdrop.trace(eye, self.ray(Vec2::new(x as f32 + 0.5, y as f32 + 0.5))).1)
                .collect();
            &plate_depth
        };
        let (baseline, focal, disparity_sigma) = (0.075f32, 800.0f32, 0.15f32);
        let blob_seed = self.config.booth_seed() ^ 0xB10B;
        let mut mm = vec![0u16; (w * h) as usize];
        for y in 0..h {
            for x in 0..w {
                let i = (y * w + x) as usize;
                let z = truth[i];
                let edge = [(-2i32, 0i32), (2, 0), (0, -2), (0, 2)].iter().any(|&(dx, dy)| {
                    let (nx, ny) = (x as i32 + dx, y as i32 + dy);
                    nx >= 0
                        && ny >= 0
                        && (nx as u32) < w
                        && (ny as u32) < h
                        && (truth[(ny as u32 * w + nx as u32) as usize] - z).abs() > 0.1
                });
                let blob = value_noise(blob_seed, x as f32 * 24.0 / w as f32, y as f32 * 24.0 / w as f32) > 0.82;
                let speckle = rng.next_f32() < 0.01;
                if edge || blob || speckle || !z.is_finite() || z > 10.0 {
                    continue;
                }
                let sigma = z * z * disparity_sigma / (focal * baseline);
                let noise = (rng.next_f32() + rng.next_f32() + rng.next_f32() - 1.5) * 2.0 * sigma;
                mm[i] = ((z + noise) * 1000.0).round().clamp(1.0, 65535.0) as u16;
            }
        }
        DepthImage { width: w, height: h, millimetres: mm }
    }
}

impl FrameSource for SimulatedBooth {
    fn describe(&self) -> String {
        format!(
            "simulated booth (seed {}{}, {:?}, {}x{})",
            self.config.seed,
            self.config.booth_seed.map(|b| format!(", booth seed {b}")).unwrap_or_default(),
            self.config.camera,
            self.camera.width,
            self.camera.height
        )
    }

    fn grab(&mut self) -> lifelike_core::Result<Frame> {
        Ok(self.capture(true))
    }

    fn clean_plate(&mut self) -> lifelike_core::Result<Frame> {
        Ok(self.capture(false))
    }
}
