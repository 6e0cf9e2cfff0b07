//! The whole reconstruction as one call: the body-prior slice (mask, landmarks, fit, photo texture), then TeCH's
//! geometry stage for the clothed shape, rigged into the avatar. When the geometry stage fails (a degenerate
//! mask, a surface that cannot be closed) the body-prior avatar is written instead, and the result says so.

use crate::avatar::Avatar;
use crate::body::BodyModel;
use crate::body_prior::{BodyPrior, BodyPriorInput, reconstruct as reconstruct_body_prior};
use crate::error::Result;
use crate::geometry::backend::{Backend, BackendChoice};
use crate::geometry::{ClothedGeometry, GeometryInput, GeometryProfile, Signals, extract, reconstruct_geometry_on};
use crate::guidance::{Guidance, NoGuidance};
use crate::image::LinearImage;
use crate::person::PersonModels;
use crate::progress::{Progress, Stage, report};
use crate::texture::stage::{Lighting, SurfaceRig, TextureReport};
use crate::texture::{TextureInput, TextureProfile, reconstruct_texture};
use glam::Vec3;
use std::time::{Duration, Instant};

/// Which avatar a reconstruction wrote.
#[derive(Clone, Debug, PartialEq)]
pub enum AvatarKind {
    /// The geometry stage's clothed surface.
    Clothed,
    /// The fitted body with the photo painted on: the stage was off, or failed for `reason`.
    BodyPrior { reason: String },
}

impl std::fmt::Display for AvatarKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            AvatarKind::Clothed => write!(f, "clothed (TeCH geometry stage)"),
            AvatarKind::BodyPrior { reason } => write!(f, "body prior ({reason})"),
        }
    }
}

pub struct Reconstruction {
    pub prior: BodyPrior,
    pub avatar: Avatar,
    pub kind: AvatarKind,
    /// The clothed surface posed as in the photo (world metres), when the stage ran.
    pub clothed: Option<ClothedGeometry>,
    /// For each avatar mesh vertex, its vertex of `clothed` (empty for the body prior).
    pub surface_vertex: Vec<u32>,
    /// The texture stage's figures, when it ran; otherwise the avatar carries the projected body texture.
    pub texture: Option<TextureReport>,
    pub timings: Vec<(&'static str, Duration)>,
}

pub struct StageOptions {
    /// None: the body prior only.
    pub geometry: Option<GeometryProfile>,
    pub signals: Signals,
    /// TeCH's texture stage on the clothed surface (None: the body's projected texture in the body's UVs).
    pub texture: Option<TextureProfile>,
    /// Where the light to de-light the photo with comes from.
    pub lighting: Lighting,
    /// Where the geometry stage's steps run.
    pub backend: BackendChoice,
    /// Told each stage and how far through it is (the booth's progress bar).
    pub progress: Option<std::sync::Arc<dyn Fn(Stage, f32) + Send + Sync>>,
}

impl Default for StageOptions {
    fn default() -> Self {
        StageOptions {
            geometry: Some(GeometryProfile::booth()),
            signals: Signals::default(),
            texture: Some(TextureProfile::booth()),
            lighting: Lighting::Estimated,
            backend: BackendChoice::Auto,
            progress: None,
        }
    }
}

pub fn reconstruct(
    models: &PersonModels,
    body: &BodyModel,
    input: &BodyPriorInput,
    options: &StageOptions,
) -> Result<Reconstruction> {
    reconstruct_guided(models, body, input, options, &mut NoGuidance)
}

/// [`reconstruct`] with a guidance for L_SDS in both stages (TeCH's SDS from a diffusion bundle in the paper
/// profile; each stage uses it where its profile's λ_SDS is above zero).
pub fn reconstruct_guided(
    models: &PersonModels,
    body: &BodyModel,
    input: &BodyPriorInput,
    options: &StageOptions,
    guidance: &mut dyn Guidance,
) -> Result<Reconstruction> {
    let progress: Option<Progress> = options.progress.as_deref().map(|p| p as Progress);
    report(progress, Stage::BodyFit, 0.0);
    let prior = reconstruct_body_prior(models, body, input)?;
    report(progress, Stage::BodyFit, 1.0);
    let mut timings = prior.timings.clone();
    let Some(profile) = &options.geometry else {
        let avatar = prior.avatar.clone();
        let kind = AvatarKind::BodyPrior { reason: "geometry stage off".into() };
        return Ok(Reconstruction {
            prior,
            avatar,
            kind,
            clothed: None,
            surface_vertex: Vec::new(),
            texture: None,
            timings,
        });
    };
    // An asked-for device that cannot be opened is the caller's error, not a reason for the body prior.
    let backend = Backend::open(options.backend)?;
    let t = Instant::now();
    let geometry_input = GeometryInput {
        body,
        fit: &prior.fit,
        camera: input.camera,
        mask: &prior.mask,
        depth: input.depth,
        normal_cue: None,
        signals: options.signals,
        progress,
    };
    let outcome = reconstruct_geometry_on(&geometry_input, profile, &mut *guidance, &backend).and_then(|g| {
        timings.push(("geometry stage", t.elapsed()));
        let t = Instant::now();
        let avatar = extract::clothed_avatar(
            body,
            &prior.fit,
            &g.positions,
            &g.triangles,
            g.hanging.as_ref(),
            prior.texture.albedo.clone(),
        );
        timings.push(("rig clothed surface", t.elapsed()));
        avatar.map(|a| (g, a))
    });
    let outcome = outcome.and_then(|(g, mut rigged)| {
        let Some(texture) = &options.texture else { return Ok((g, rigged, None)) };
        let t = Instant::now();
        let texture_report = texture_clothed_reporting(
            body,
            input,
            &prior.mask,
            &g,
            &mut rigged,
            texture,
            options.lighting,
            profile.face_from_body.then_some(prior.fit.posed_vertices.as_slice()),
            guidance,
            progress,
        )?;
        timings.push(("texture stage", t.elapsed()));
        Ok((g, rigged, Some(texture_report)))
    });
    Ok(match outcome {
        Ok((clothed, rigged, texture)) => Reconstruction {
            prior,
            avatar: rigged.avatar,
            kind: AvatarKind::Clothed,
            clothed: Some(clothed),
            surface_vertex: rigged.surface_vertex,
            texture,
            timings,
        },
        Err(e) => {
            let avatar = prior.avatar.clone();
            let kind = AvatarKind::BodyPrior { reason: e.to_string() };
            Reconstruction { prior, avatar, kind, clothed: None, surface_vertex: Vec::new(), texture: None, timings }
        }
    })
}

/// Runs the texture stage on a rigged clothed surface and gives the avatar its atlas and albedo (also on an
/// avatar that already has them: the rig is read back through `surface_vertex`).
#[allow(clippy::too_many_arguments)]
pub fn texture_clothed(
    body: &BodyModel,
    input: &BodyPriorInput,
    mask: &crate::matte::PersonMask,
    clothed: &ClothedGeometry,
    rigged: &mut extract::ClothedAvatar,
    profile: &TextureProfile,
    lighting: Lighting,
    fitted_face: Option<&[Vec3]>,
) -> Result<TextureReport> {
    texture_clothed_reporting(body, input, mask, clothed, rigged, profile, lighting, fitted_face, &mut NoGuidance, None)
}

/// [`texture_clothed`] with a guidance for L_SDS on the texture stage's sampled views, telling `progress` how
/// far it is.
#[allow(clippy::too_many_arguments)]
pub fn texture_clothed_reporting(
    body: &BodyModel,
    input: &BodyPriorInput,
    mask: &crate::matte::PersonMask,
    clothed: &ClothedGeometry,
    rigged: &mut extract::ClothedAvatar,
    profile: &TextureProfile,
    lighting: Lighting,
    fitted_face: Option<&[Vec3]>,
    guidance: &mut dyn Guidance,
    progress: Option<Progress>,
) -> Result<TextureReport> {
    let rig = SurfaceRig::of(&rigged.avatar.mesh, &rigged.surface_vertex, clothed.positions.len())?;
    let part = rig.dominant_part();
    let face_of_body = crate::geometry::prior::face_weights(body);
    let face: Vec<f32> = rig.source.iter().map(|&v| face_of_body.get(v as usize).copied().unwrap_or(0.0)).collect();
    let face_normals: Option<Vec<Vec3>> = fitted_face.map(|posed| {
        let body_normals = crate::mesh::vertex_normals(posed, &body.triangles);
        rig.source.iter().map(|&v| body_normals.get(v as usize).copied().unwrap_or(Vec3::ZERO)).collect()
    });
    let photo = LinearImage::from_srgb8(input.photo);
    let texture_input = TextureInput {
        body,
        posed: &clothed.positions,
        bind: &rig.bind,
        triangles: &clothed.triangles,
        part: &part,
        face: &face,
        face_normals: face_normals.as_deref(),
        camera: input.camera,
        photo: &photo,
        mask,
        lighting,
        size: input.texture_size,
        progress,
    };
    let textured = reconstruct_texture(&texture_input, profile, guidance, 0x7E_C4)?;
    let (mesh, surface_vertex) = rig.mesh_with_atlas(&clothed.triangles, &textured.atlas);
    rigged.avatar.mesh = mesh;
    rigged.avatar.albedo = textured.albedo;
    rigged.surface_vertex = surface_vertex;
    Ok(textured.report)
}
