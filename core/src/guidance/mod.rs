//! Text guidance and score distillation (TeCH sections 3.1, 3.3, 3.4): the [`Guidance`] trait both stages call
//! for L_SDS, and the paper's camera sampler for the views it is applied in.
//!
//! No registry ships diffusion weights, so the booth profile runs with [`NoGuidance`]: L_SDS is off and the
//! weight-free priors (body prior, silhouette, depth) carry the unseen side. A model bundle that a user brings
//! plugs in here; the stages do not change.
//!
//! * [`prompt`]: the paper's prompt construction (parser garments + VQA answers -> P, P_norm, view and face words).
//! * [`bundle`]: model bundles a user brings (parser, VQA, diffusion in Optimum's layout), verified against
//!   their manifest before anything is loaded; [`tokenize`]: CLIP's BPE for the diffusion text encoder;
//!   [`wordpiece`]: BERT's WordPiece for the VQA model's questions; [`resize`]: bilinear resize and its adjoint.
//! * [`sds`]: score distillation over a diffusion bundle, the [`Guidance`] of the paper profile.

pub mod bundle;
pub mod prompt;
pub mod resize;
pub mod sds;
pub mod tokenize;
pub mod wordpiece;

use crate::camera::Camera;
use crate::rng::SplitMix64;
use glam::Vec3;

/// A view the guidance is asked about, with the view word TeCH adds to the prompt.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SampledView {
    pub camera: Camera,
    /// Azimuth in degrees, 0 = in front of the person.
    pub azimuth_deg: f32,
    /// True for the zoomed face cameras K_face ("face of" in the prompt).
    pub face: bool,
}

impl SampledView {
    /// TeCH's view-dependent prompt words ("front view", ...); the paper's cameras have elevation 0.
    pub fn view_word(&self) -> &'static str {
        self.direction().words()
    }

    /// The view class, with the released code's boundaries (see [`prompt::ViewDirection::of`]).
    pub fn direction(&self) -> prompt::ViewDirection {
        prompt::ViewDirection::of(self.azimuth_deg, 0.0)
    }

    /// The prompt the guidance conditions on for this view: P with the view words, "the face of" for a face
    /// camera and "a detailed sculpture of" for a normal render.
    pub fn prompt(&self, p: &str, render: prompt::Render) -> String {
        prompt::view_prompt(p, self.direction(), self.face, render, "")
    }
}

/// Score distillation: the gradient of L_SDS with respect to a rendered image (3 values per pixel, linear),
/// or None when this guidance has nothing to say.
pub trait Guidance {
    fn name(&self) -> &str;
    /// Whether the stages should render views for it at all.
    fn is_active(&self) -> bool;
    /// ∂L_SDS/∂image for a normal render (`normals`: true, prompt P_norm) or an albedo render.
    fn sds_gradient(&mut self, image: &[f32], view: &SampledView, normals: bool, step: usize) -> Option<Vec<f32>>;
}

/// The booth's guidance: none (no diffusion weights on the box).
#[derive(Clone, Copy, Debug, Default)]
pub struct NoGuidance;

impl Guidance for NoGuidance {
    fn name(&self) -> &str {
        "none"
    }
    fn is_active(&self) -> bool {
        false
    }
    fn sds_gradient(&mut self, _: &[f32], _: &SampledView, _: bool, _: usize) -> Option<Vec<f32>> {
        None
    }
}

/// TeCH's camera sampling (appendix "Camera sampling"), in the body's unit-normalised space (body scaled into
/// [-0.5, 0.5]): with P_body = 0.7 a body camera (height h ∈ (-0.4, 0.4), radius r ∈ (0.7, 1.3), azimuth
/// θ ∈ [-180°, 180°), elevation 0), else a face camera aimed at the head keypoint (r ∈ [0.3, 0.4],
/// θ ∈ [-90°, 90°]). `centre` and `metres_per_unit` place the unit space in the world; the person faces +Z.
pub struct CameraSampler {
    pub centre: Vec3,
    pub head: Vec3,
    pub metres_per_unit: f32,
    pub size: u32,
    pub fov_y_deg: f32,
    rng: SplitMix64,
}

pub const P_BODY: f32 = 0.7;
pub const H_BODY: (f32, f32) = (-0.4, 0.4);
pub const R_BODY: (f32, f32) = (0.7, 1.3);
pub const R_FACE: (f32, f32) = (0.3, 0.4);
pub const THETA_FACE_DEG: f32 = 90.0;

impl CameraSampler {
    pub fn new(centre: Vec3, head: Vec3, metres_per_unit: f32, size: u32, seed: u64) -> Self {
        CameraSampler { centre, head, metres_per_unit, size, fov_y_deg: 60.0, rng: SplitMix64::new(seed) }
    }

    pub fn sample(&mut self) -> SampledView {
        let face = self.rng.next_f32() >= P_BODY;
        let (target, radius, azimuth) = if face {
            (self.head, self.rng.range(R_FACE.0, R_FACE.1), self.rng.range(-THETA_FACE_DEG, THETA_FACE_DEG))
        } else {
            let h = self.rng.range(H_BODY.0, H_BODY.1);
            (
                self.centre + Vec3::Y * h * self.metres_per_unit,
                self.rng.range(R_BODY.0, R_BODY.1),
                self.rng.range(-180.0, 180.0),
            )
        };
        let a = azimuth.to_radians();
        let eye = target + Vec3::new(a.sin(), 0.0, a.cos()) * radius * self.metres_per_unit;
        let camera = Camera::look_at(eye, target, Vec3::Y, self.size, self.size, self.fov_y_deg);
        SampledView { camera, azimuth_deg: azimuth, face }
    }
}
