//! The demo: one simulated booth session on embedded defaults. A seeded guest steps into the simulated booth;
//! the booth takes the clean plate and the photo, reconstructs the body-prior avatar, writes the animated GLB to
//! the (simulated) USB stick and turntable renders beside the input photo, and, because the simulator knows the
//! truth, scores the result.

use crate::session::{Session, SessionOptions, SessionReport};
use lifelike_core::body::BodyModel;
use lifelike_core::person::PersonModels;
use lifelike_sim::{BoothConfig, CameraModel, SimulatedBooth};
use std::path::PathBuf;
use std::time::Instant;

#[derive(Clone, Debug)]
pub struct DemoOptions {
    pub seed: u64,
    pub out_dir: PathBuf,
    pub camera: CameraModel,
    pub texture_size: u32,
    pub render_size: u32,
    /// Render the booth at this resolution instead of the camera's own (tests use small frames).
    pub resolution: Option<(u32, u32)>,
    /// The geometry stage's profile; None writes the body-prior avatar.
    pub geometry: Option<lifelike_core::geometry::GeometryProfile>,
    /// Where the geometry stage's steps run.
    pub backend: lifelike_core::geometry::backend::BackendChoice,
}

impl Default for DemoOptions {
    fn default() -> Self {
        DemoOptions {
            seed: 7,
            out_dir: PathBuf::from("out/demo"),
            camera: CameraModel::Webcam720p,
            texture_size: 1024,
            render_size: 512,
            resolution: None,
            geometry: Some(lifelike_core::geometry::GeometryProfile::booth()),
            backend: Default::default(),
        }
    }
}

/// How the avatar compares with the simulated guest.
#[derive(Clone, Debug)]
pub struct DemoScore {
    /// Mean distance between fitted and true joints (the 22 joints outside the fingers), centimetres.
    pub joint_error_cm: f32,
    /// The booth's person mask against the true one.
    pub mask_iou: f32,
    /// The fitted body's silhouette against the true person mask (the guest is dressed, the body is not).
    pub fitted_body_iou: f32,
}

pub struct DemoReport {
    pub session: SessionReport,
    pub score: DemoScore,
    pub booth: String,
}

impl std::fmt::Display for DemoReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(f, "{}", self.booth)?;
        write!(f, "{}", self.session)?;
        let s = &self.score;
        writeln!(
            f,
            "score against the simulator's truth: mean joint error {:.2} cm, person mask IoU {:.4}, fitted body IoU {:.4}",
            s.joint_error_cm, s.mask_iou, s.fitted_body_iou
        )
    }
}

pub fn run(options: &DemoOptions) -> Result<DemoReport, String> {
    let t = Instant::now();
    let body = BodyModel::load_default().map_err(|e| format!("cannot load the body model: {e}"))?;
    let models = PersonModels::load_default().map_err(|e| format!("cannot load the person models: {e}"))?;
    let load_time = t.elapsed();

    let t = Instant::now();
    let mut config = BoothConfig::new(options.seed, options.camera);
    config.resolution = options.resolution;
    let mut booth = SimulatedBooth::new(&body, config);
    let booth_time = t.elapsed();
    let describe = lifelike_core::frame::FrameSource::describe(&booth);
    // A booth is calibrated once: the camera's pose relative to the floor is known.
    let calibration = booth.camera().world_to_camera;

    let session_options = SessionOptions {
        out_dir: options.out_dir.clone(),
        usb_dir: options.out_dir.join("usb"),
        avatar_name: format!("lifelike-avatar-{}", options.seed),
        texture_size: options.texture_size,
        render_size: options.render_size,
        stages: lifelike_core::pipeline::StageOptions {
            geometry: options.geometry.clone(),
            backend: options.backend,
            ..Default::default()
        },
    };
    let mut session = Session { body: &body, models: &models, options: &session_options };
    let mut report = session.run(&mut booth, calibration)?;
    report.steps.insert(0, ("load body + person models", load_time));
    report.steps.insert(1, ("simulate booth scene", booth_time));

    let truth = booth.ground_truth();
    let result = &report.result.as_ref().expect("a finished session keeps its result").prior;
    let subject = truth.subject.expect("a simulated guest has a true body");
    let joint_error_cm = joint_error_cm(&body, &subject.joints(), &result.fit.joints());
    let fitted = lifelike_core::body_prior::fitted_silhouette(&body, &result.fit, truth.camera);
    let score =
        DemoScore { joint_error_cm, mask_iou: result.mask.iou(truth.mask), fitted_body_iou: fitted.iou(truth.mask) };
    Ok(DemoReport { session: report, score, booth: describe })
}

/// The joints the fit is scored on: all but the fingers' (one photo hardly shows them).
pub fn scored_joints(body: &BodyModel) -> Vec<usize> {
    let fingers = ["Thumb", "Index", "Middle", "Ring", "Pinky"];
    (0..body.bones.len()).filter(|&b| !fingers.iter().any(|f| body.bones[b].name.contains(f))).collect()
}

/// Mean distance between true and fitted joints over [`scored_joints`], centimetres.
pub fn joint_error_cm(body: &BodyModel, truth: &[glam::Vec3], fitted: &[glam::Vec3]) -> f32 {
    let joints = scored_joints(body);
    100.0 * joints.iter().map(|&b| truth[b].distance(fitted[b])).sum::<f32>() / joints.len() as f32
}
