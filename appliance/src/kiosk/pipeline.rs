//! What the daemon needs from the booth's hardware and the reconstruction, behind two traits so tests and later
//! stages swap in without touching the daemon: [`Booth`] (a `FrameSource` and its calibration) and [`Pipeline`]
//! (the pose guide and the reconstruction). [`BoothPipeline::reconstruct`] is the one place that calls the
//! core's reconstruction (`lifelike_core::pipeline::reconstruct`: body prior, then the geometry stage, falling
//! back to the body prior with the reason).

use super::api::{Distance, PoseGuide};
use super::config::{CameraSource, Config};
use glam::Affine3A;
use lifelike_core::body::BodyModel;
use lifelike_core::body_prior::BodyPriorInput;
use lifelike_core::frame::{Frame, FrameSource};
use lifelike_core::geometry::GeometryProfile;
use lifelike_core::person::PersonModels;
use lifelike_core::person::pose::landmark_index;
use lifelike_core::pipeline::{AvatarKind, StageOptions, reconstruct};
use lifelike_sim::{BoothConfig, CameraModel, SimulatedBooth};
use std::rc::Rc;

pub trait Booth {
    fn source(&mut self) -> &mut dyn FrameSource;
    /// The camera's world-to-camera transform (floor y = 0).
    fn calibration(&self) -> Affine3A;
    /// A new visit begins (the simulator brings its next guest; a real camera does nothing).
    fn next_guest(&mut self, _visit: u64) {}
}

/// The clean plate and the photo of one capture.
pub struct Capture {
    pub plate: Frame,
    pub photo: Frame,
    pub calibration: Affine3A,
}

/// What a reconstruction wrote: the GLB and which avatar it is (the journal and the status say which).
pub struct AvatarFile {
    pub glb: Vec<u8>,
    pub kind: AvatarKind,
}

pub trait Pipeline {
    fn pose_guide(&mut self, frame: &Frame) -> Result<PoseGuide, String>;
    /// The avatar; `progress(stage, fraction)` as it goes.
    fn reconstruct(&mut self, capture: &Capture, progress: &mut dyn FnMut(&str, f32)) -> Result<AvatarFile, String>;
}

pub struct SimBooth {
    body: Rc<BodyModel>,
    config: BoothConfig,
    booth: SimulatedBooth,
}

impl SimBooth {
    pub fn new(body: Rc<BodyModel>, config: &Config) -> SimBooth {
        let camera = if config.oak { CameraModel::OakD1080p } else { CameraModel::Webcam720p };
        let mut c = BoothConfig::new(config.seed, camera);
        c.resolution = config.resolution;
        // The guest's own texture only needs to be as fine as the photo resolves.
        c.texture_size = config.texture_size.min(512);
        let booth = SimulatedBooth::new(&body, c.clone());
        SimBooth { body, config: c, booth }
    }
}

impl Booth for SimBooth {
    fn source(&mut self) -> &mut dyn FrameSource {
        &mut self.booth
    }
    fn calibration(&self) -> Affine3A {
        self.booth.camera().world_to_camera
    }
    fn next_guest(&mut self, visit: u64) {
        let mut c = self.config.clone();
        c.seed = self.config.seed + visit;
        self.booth = SimulatedBooth::new(&self.body, c);
    }
}

pub struct BoothPipeline {
    pub body: Rc<BodyModel>,
    pub models: PersonModels,
    pub texture_size: u32,
    /// None: the body prior only (`reconstruction.geometry = "off"`).
    pub geometry: Option<GeometryProfile>,
}

/// The booth and pipeline a configuration asks for.
pub fn from_config(config: &Config) -> Result<super::Parts, String> {
    let body = Rc::new(BodyModel::load_default().map_err(|e| format!("cannot load the body model: {e}"))?);
    let models = PersonModels::load_default().map_err(|e| format!("cannot load the person models: {e}"))?;
    let booth: Box<dyn Booth> = match config.camera {
        CameraSource::Sim => Box::new(SimBooth::new(body.clone(), config)),
    };
    let pipeline =
        BoothPipeline { body, models, texture_size: config.texture_size, geometry: config.geometry().profile() };
    Ok((booth, Box::new(pipeline)))
}

impl Pipeline for BoothPipeline {
    fn pose_guide(&mut self, frame: &Frame) -> Result<PoseGuide, String> {
        let landmarks = self.models.detect_pose(&frame.rgb).map_err(|e| e.to_string())?;
        let (w, h) = frame.rgb.dimensions();
        Ok(match landmarks {
            None => PoseGuide {
                person_found: false,
                feet_in_frame: false,
                arms_in_a_pose: false,
                distance: Distance::TooFar,
            },
            Some(l) => {
                let p = |name: &str| landmark_index(name).map(|i| l.landmarks[i]).unwrap_or_default();
                let seen = |name: &str| {
                    let m = p(name);
                    m.visibility > 0.5 && m.x >= 0.0 && m.y >= 0.0 && m.x < w as f32 && m.y < h as f32
                };
                let feet_in_frame = seen("left_ankle") && seen("right_ankle");
                // A-pose: each upper arm 15-70 degrees away from hanging straight down.
                let arm = |s: &str, e: &str| {
                    let (s, e) = (p(s), p(e));
                    let angle = (e.x - s.x).abs().atan2(e.y - s.y).to_degrees();
                    (15.0..=70.0).contains(&angle)
                };
                let arms_in_a_pose = arm("left_shoulder", "left_elbow") && arm("right_shoulder", "right_elbow");
                let feet_y = 0.5 * (p("left_ankle").y + p("right_ankle").y);
                let fraction = (feet_y - p("nose").y) / h as f32;
                let distance = if fraction > 0.92 {
                    Distance::TooClose
                } else if fraction < 0.35 {
                    Distance::TooFar
                } else {
                    Distance::Good
                };
                PoseGuide { person_found: true, feet_in_frame, arms_in_a_pose, distance }
            }
        })
    }

    fn reconstruct(&mut self, capture: &Capture, progress: &mut dyn FnMut(&str, f32)) -> Result<AvatarFile, String> {
        let photo = &capture.photo;
        let input = BodyPriorInput {
            photo: &photo.rgb,
            clean_plate: Some(&capture.plate.rgb),
            depth: photo.depth.as_ref(),
            camera: photo.intrinsics.camera(capture.calibration),
            texture_size: self.texture_size,
        };
        let options = StageOptions { geometry: self.geometry.clone(), ..StageOptions::default() };
        // The core reports no progress inside the call (yet): one stage name for all of it.
        progress(if options.geometry.is_some() { "body fit and clothed surface" } else { "body fit" }, 0.0);
        let result =
            reconstruct(&self.models, &self.body, &input, &options).map_err(|e| format!("reconstruction: {e}"))?;
        progress("encode GLB", 0.9);
        let glb = result.avatar.to_glb("lifelike-avatar").map_err(|e| format!("GLB export: {e}"))?;
        Ok(AvatarFile { glb, kind: result.kind })
    }
}
