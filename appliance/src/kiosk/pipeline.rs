//! What the daemon needs from the booth's hardware and the reconstruction, behind two traits so tests and later
//! stages swap in without touching the daemon: [`Booth`] (a `FrameSource` and its calibration) and [`Pipeline`]
//! (the pose guide and the reconstruction). [`BoothPipeline::reconstruct`] is the one place that calls the
//! core's reconstruction (`lifelike_core::pipeline::reconstruct`: body prior, then the geometry stage, falling
//! back to the body prior with the reason).

use super::api::{Distance, PoseGuide, ProcessingStage, SKELETON_POINTS};
use super::config::{CameraFormat, CameraSource, Config};
use crate::camera::depthai::{DepthAiSource, SidecarConfig};
use crate::camera::v4l2::{PixelFormat, Preference, V4l2Source};
use glam::{Affine3A, Vec3};
use lifelike_core::avatar::Avatar;
use lifelike_core::body::BodyModel;
use lifelike_core::body_prior::BodyPriorInput;
use lifelike_core::export::Format;
use lifelike_core::export::glb::Rights;
use lifelike_core::export::vrm::VrmLicence;
use lifelike_core::frame::{Frame, FrameSource};
use lifelike_core::geometry::GeometryProfile;
use lifelike_core::guidance::bundle::{ParserBundle, VqaBundle};
use lifelike_core::guidance::sds::{Sds, SdsConfig};
use lifelike_core::person::PersonModels;
use lifelike_core::person::pose::landmark_index;
use lifelike_core::pipeline::{AvatarKind, StageOptions, reconstruct, reconstruct_guided};
use lifelike_sim::{BoothConfig, CameraModel, SimulatedBooth};
use std::rc::Rc;
use std::sync::Arc;

pub trait Booth {
    fn source(&mut self) -> &mut dyn FrameSource;
    /// The camera's world-to-camera transform (floor y = 0).
    fn calibration(&self) -> Affine3A;
    /// A new visit begins (the simulator brings its next guest; a real camera does nothing).
    fn next_guest(&mut self, _visit: u64) {}
    /// The capture begins (`true`: exposure and white balance held so plate and photo match) or ends (`false`).
    fn hold_exposure(&mut self, _held: bool) -> Result<(), String> {
        Ok(())
    }
}

/// The clean plate and the photo of one capture.
pub struct Capture {
    pub plate: Frame,
    pub photo: Frame,
    pub calibration: Affine3A,
}

/// What a reconstruction wrote: the guest's file, the VRM beside it with `export.format = "both"`, and which
/// avatar it is (the journal and the status say which).
pub struct AvatarFile {
    /// The GLB, or the VRM itself with `export.format = "vrm"` (a VRM is a GLB with `VRMC_vrm`).
    pub glb: Vec<u8>,
    /// `export.format = "both"`: the VRM of the same avatar.
    pub vrm: Option<Vec<u8>>,
    pub kind: AvatarKind,
    /// With a diffusion bundle: the prompt and how many SDS steps the stages took, for the operator.
    pub guidance: Option<String>,
    /// Where the geometry stage ran ("wgpu (adapter)" or "cpu"), when it ran: the operator's GPU health.
    pub backend: Option<String>,
}

/// Told the stage running and the fraction of the whole reconstruction done (0 to 1), from the worker's thread,
/// as often as once a step.
pub type StageProgress = Arc<dyn Fn(ProcessingStage, f32) + Send + Sync>;

pub trait Pipeline {
    fn pose_guide(&mut self, frame: &Frame) -> Result<PoseGuide, String>;
    /// The avatar, telling `progress` how far it is.
    fn reconstruct(&mut self, capture: &Capture, progress: StageProgress) -> Result<AvatarFile, String>;
}

/// Each stage's share of the progress bar: its seconds at the booth profile on the 2-core reference machine
/// (body fit 3, geometry 25, texture 6, the file 1), over the stages this booth runs.
pub fn stage_shares(geometry: bool, texture: bool) -> [(ProcessingStage, f32); 4] {
    let seconds = [
        (ProcessingStage::BodyFit, 3.0),
        (ProcessingStage::Geometry, if geometry { 25.0 } else { 0.0 }),
        (ProcessingStage::Texture, if geometry && texture { 6.0 } else { 0.0 }),
        (ProcessingStage::Encode, 1.0),
    ];
    let total: f32 = seconds.iter().map(|s| s.1).sum();
    seconds.map(|(stage, s)| (stage, s / total))
}

/// The whole reconstruction's fraction when `stage` is `within` (0 to 1) done.
pub fn overall_progress(shares: &[(ProcessingStage, f32); 4], stage: ProcessingStage, within: f32) -> f32 {
    let mut before = 0.0;
    for &(s, share) in shares {
        if s == stage {
            return (before + share * within.clamp(0.0, 1.0)).min(1.0);
        }
        before += share;
    }
    before.min(1.0)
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

/// A real camera: V4L2 or the DepthAI sidecar, placed where `camera.height` and `camera.distance` say.
pub struct CameraBooth {
    camera: RealSource,
    calibration: Affine3A,
}

enum RealSource {
    V4l2(V4l2Source),
    DepthAi(DepthAiSource),
}

impl CameraBooth {
    /// The configured real camera; it is opened (the sidecar started) here, and a missing device is the daemon's
    /// camera-lost state at the first grab, not a failed start.
    pub fn from_config(config: &Config) -> Result<CameraBooth, String> {
        let rc = &config.real_camera;
        // Level, facing the guest's spot (the world-to-camera transform does not depend on the lens).
        let (eye, target) = (Vec3::new(0.0, rc.height, rc.distance), Vec3::new(0.0, rc.height, 0.0));
        let calibration = lifelike_core::camera::Camera::look_at(eye, target, Vec3::Y, 2, 2, 60.0).world_to_camera;
        let camera = match config.camera {
            CameraSource::V4l2 => {
                let preference = match rc.format {
                    CameraFormat::Auto => Preference::Auto,
                    CameraFormat::Mjpeg => Preference::Only(PixelFormat::Mjpeg),
                    CameraFormat::Yuyv => Preference::Only(PixelFormat::Yuyv),
                };
                let mut source = V4l2Source::device(&rc.device, config.resolution, preference, rc.hfov_degrees);
                // The booth is empty while the daemon starts: that frame is the clean plate.
                if let Err(e) = source.take_plate() {
                    eprintln!("lifelike kiosk: no clean plate yet: {e}");
                }
                RealSource::V4l2(source)
            }
            CameraSource::DepthAi => {
                let python = rc
                    .sidecar_python
                    .clone()
                    .or_else(|| std::env::var_os("LIFELIKE_DEPTHAI_PYTHON").map(Into::into))
                    .unwrap_or_else(|| "/usr/lib/lifelike/venv/bin/python".into());
                let script = rc.sidecar_script.clone().unwrap_or_else(crate::camera::depthai::default_script);
                let (w, h) = config.resolution.unwrap_or((1920, 1080));
                let size = [w.to_string(), h.to_string()];
                let mut args: Vec<String> = vec!["--width".into(), size[0].clone(), "--height".into(), size[1].clone()];
                if rc.simulate {
                    let dir = config.spool.with_file_name("depthai-simulation");
                    args.extend(["--simulate".into(), dir.to_string_lossy().into_owned()]);
                    let calibration = write_simulated_oak(config, &dir)?;
                    let args: Vec<&str> = args.iter().map(String::as_str).collect();
                    let source = DepthAiSource::start(SidecarConfig::new(&python, &script, &args));
                    return Ok(CameraBooth { camera: RealSource::DepthAi(source), calibration });
                }
                let args: Vec<&str> = args.iter().map(String::as_str).collect();
                RealSource::DepthAi(DepthAiSource::start(SidecarConfig::new(&python, &script, &args)))
            }
            CameraSource::Sim => return Err("the simulated booth is not a real camera".into()),
        };
        Ok(CameraBooth { camera, calibration })
    }
}

/// The simulator's OAK frames of the configured seed (empty booth, then the guest) for the sidecar's `--simulate`
/// mode; returns the simulated camera's calibration.
fn write_simulated_oak(config: &Config, dir: &std::path::Path) -> Result<Affine3A, String> {
    let body = BodyModel::load_default().map_err(|e| format!("cannot load the body model: {e}"))?;
    let mut c = BoothConfig::new(config.seed, CameraModel::OakD1080p);
    c.resolution = config.resolution;
    c.texture_size = config.texture_size.min(512);
    let mut booth = SimulatedBooth::new(&body, c);
    let plate = booth.clean_plate().map_err(|e| e.to_string())?;
    let photo = booth.grab().map_err(|e| e.to_string())?;
    crate::camera::depthai::write_simulation(dir, &[("plate", &plate, true), ("guest", &photo, false)])?;
    Ok(booth.camera().world_to_camera)
}

impl Booth for CameraBooth {
    fn source(&mut self) -> &mut dyn FrameSource {
        match &mut self.camera {
            RealSource::V4l2(s) => s,
            RealSource::DepthAi(s) => s,
        }
    }
    fn calibration(&self) -> Affine3A {
        self.calibration
    }
    fn hold_exposure(&mut self, held: bool) -> Result<(), String> {
        match &mut self.camera {
            RealSource::V4l2(s) => s.lock_exposure(held),
            RealSource::DepthAi(s) => s.hold_exposure(held),
        }
    }
}

pub struct BoothPipeline {
    pub body: Rc<BodyModel>,
    pub models: PersonModels,
    pub texture_size: u32,
    /// None: the body prior only (`reconstruction.geometry = "off"`).
    pub geometry: Option<GeometryProfile>,
    /// The copyright metadata of every file (`export.made_by`).
    pub rights: Rights,
    /// Which files to write (`export.format`); VRMs carry `licence`.
    pub format: Format,
    pub licence: VrmLicence,
    /// The animations each file carries, in order (`export.clips`).
    pub clips: Vec<String>,
    /// TeCH's score distillation from the operator's diffusion bundle, and the parser and VQA that write each
    /// guest's prompt (`[reconstruction] diffusion`, `parser`, `vqa`); None: no guidance.
    pub sds: Option<Sds>,
    pub describe: Option<(ParserBundle, VqaBundle)>,
}

/// The avatar with only the clips `names` lists, in that order.
pub fn with_clips(avatar: &Avatar, names: &[String]) -> Avatar {
    let mut chosen = avatar.clone();
    chosen.clips = names.iter().filter_map(|n| avatar.clips.iter().find(|c| &c.name == n).cloned()).collect();
    chosen
}

/// The booth and pipeline a configuration asks for.
pub fn from_config(config: &Config) -> Result<super::Parts, String> {
    let body = Rc::new(BodyModel::load_default().map_err(|e| format!("cannot load the body model: {e}"))?);
    let models = PersonModels::load_default().map_err(|e| format!("cannot load the person models: {e}"))?;
    let booth: Box<dyn Booth> = match config.camera {
        CameraSource::Sim => Box::new(SimBooth::new(body.clone(), config)),
        CameraSource::V4l2 | CameraSource::DepthAi => Box::new(CameraBooth::from_config(config)?),
    };
    // The bundles are verified before the first guest: one that does not match its manifest stops the start.
    let names = ["reconstruction.diffusion", "reconstruction.parser", "reconstruction.vqa"];
    let (sds, describe) = match crate::reconstruct::load_bundles_named(&config.guidance, names)? {
        Some((diffusion, describe)) => (Some(Sds::new(diffusion, SdsConfig::paper(String::new()))), describe),
        None => (None, None),
    };
    let pipeline = BoothPipeline {
        body,
        models,
        texture_size: config.texture_size,
        geometry: config.geometry().profile(),
        rights: Rights { made_by: config.made_by.clone(), ..Rights::default() },
        format: config.export_format,
        licence: config.vrm_licence.clone(),
        clips: config.clips.clone(),
        sds,
        describe,
    };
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
                skeleton: None,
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
                let skeleton = SKELETON_POINTS.map(|name| {
                    let m = p(name);
                    [m.x / w as f32, m.y / h as f32, m.visibility]
                });
                PoseGuide { person_found: true, feet_in_frame, arms_in_a_pose, distance, skeleton: Some(skeleton) }
            }
        })
    }

    fn reconstruct(&mut self, capture: &Capture, progress: StageProgress) -> Result<AvatarFile, String> {
        let photo = &capture.photo;
        let mut guidance = None;
        let input = BodyPriorInput {
            photo: &photo.rgb,
            clean_plate: Some(&capture.plate.rgb),
            depth: photo.depth.as_ref(),
            camera: photo.intrinsics.camera(capture.calibration),
            texture_size: self.texture_size,
        };
        let mut options = StageOptions { geometry: self.geometry.clone(), ..StageOptions::default() };
        let shares = stage_shares(options.geometry.is_some(), options.texture.is_some());
        let told = progress.clone();
        options.progress = Some(Arc::new(move |stage, within| {
            let stage = match stage {
                lifelike_core::progress::Stage::BodyFit => ProcessingStage::BodyFit,
                lifelike_core::progress::Stage::Geometry => ProcessingStage::Geometry,
                lifelike_core::progress::Stage::Texture => ProcessingStage::Texture,
            };
            told(stage, overall_progress(&shares, stage, within));
        }));
        let result = match self.sds.as_mut() {
            Some(sds) => {
                sds.config.prompt = crate::reconstruct::prompt_for(self.describe.as_ref(), &photo.rgb)?;
                let before = sds.step_times.len();
                let r = reconstruct_guided(&self.models, &self.body, &input, &options, sds);
                let steps = &sds.step_times[before..];
                let ms = steps.iter().map(|d| d.as_secs_f64()).sum::<f64>() * 1e3 / steps.len().max(1) as f64;
                let failed = sds.last_error.take().map(|e| format!(", a step failed: {e}")).unwrap_or_default();
                guidance =
                    Some(format!("SDS with \"{}\": {} steps, {ms:.1} ms each{failed}", sds.config.prompt, steps.len()));
                r
            }
            None => reconstruct(&self.models, &self.body, &input, &options),
        }
        .map_err(|e| format!("reconstruction: {e}"))?;
        progress(ProcessingStage::Encode, overall_progress(&shares, ProcessingStage::Encode, 0.0));
        let (avatar, name) = (&with_clips(&result.avatar, &self.clips), "lifelike-avatar");
        let encoded = match self.format {
            Format::Glb => avatar.to_glb_with(name, &self.rights).map(|g| (g, None)),
            Format::Vrm => avatar.to_vrm_with(name, &self.rights, &self.licence).map(|v| (v, None)),
            Format::Both => avatar
                .to_glb_with(name, &self.rights)
                .and_then(|g| Ok((g, Some(avatar.to_vrm_with(name, &self.rights, &self.licence)?)))),
        };
        let (glb, vrm) = encoded.map_err(|e| format!("avatar export: {e}"))?;
        let backend = result.clothed.as_ref().map(|c| c.report.backend.clone());
        Ok(AvatarFile { glb, vrm, kind: result.kind, guidance, backend })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use lifelike_core::body::ShapeParams;
    use lifelike_core::image::LinearImage;

    #[test]
    fn stage_shares_fill_the_bar_once_in_the_order_the_stages_run() {
        for (geometry, texture) in [(true, true), (true, false), (false, true), (false, false)] {
            let shares = stage_shares(geometry, texture);
            assert!((shares.iter().map(|s| s.1).sum::<f32>() - 1.0).abs() < 1e-6);
            let mut last = 0.0;
            for (stage, _) in shares {
                for within in [0.0, 0.5, 1.0] {
                    let f = overall_progress(&shares, stage, within);
                    assert!(f >= last && f <= 1.0, "{stage:?} {within}: {f} after {last}");
                    last = f;
                }
            }
            assert!((last - 1.0).abs() < 1e-6);
        }
        // The booth's stages: the geometry stage holds most of the bar.
        let booth = stage_shares(true, true);
        assert!((overall_progress(&booth, ProcessingStage::Texture, 0.0) - 28.0 / 35.0).abs() < 1e-6);
    }

    #[test]
    fn the_file_carries_the_configured_clips_in_their_order_and_nothing_else() {
        let body = BodyModel::load_default().unwrap();
        let avatar = Avatar::from_shape(&body, &ShapeParams::default(), |_| LinearImage::new(8, 8, Vec3::splat(0.5)));
        let names = vec!["walk_forward".to_string(), "wave".to_string()];
        let glb = with_clips(&avatar, &names).to_glb("clips").unwrap();
        let (document, _, _) = gltf::import_slice(&glb).unwrap();
        let written: Vec<String> = document.animations().map(|a| a.name().unwrap_or("").to_string()).collect();
        assert_eq!(written, names);
        let none = with_clips(&avatar, &[]).to_glb("no clips").unwrap();
        assert_eq!(gltf::import_slice(&none).unwrap().0.animations().count(), 0);
    }
}
