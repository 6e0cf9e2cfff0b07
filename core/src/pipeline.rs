//! The whole reconstruction as one call: the body-prior slice (mask, landmarks, fit, photo texture), then TeCH's
//! geometry stage for the clothed shape, rigged into the avatar. When the geometry stage fails (a degenerate
//! mask, a surface that cannot be closed) the body-prior avatar is written instead, and the result says so.

use crate::avatar::Avatar;
use crate::body::BodyModel;
use crate::body_prior::{BodyPrior, BodyPriorInput, reconstruct as reconstruct_body_prior};
use crate::error::Result;
use crate::geometry::{ClothedGeometry, GeometryInput, GeometryProfile, Signals, extract, reconstruct_geometry};
use crate::person::PersonModels;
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
    pub timings: Vec<(&'static str, Duration)>,
}

pub struct StageOptions {
    /// None: the body prior only.
    pub geometry: Option<GeometryProfile>,
    pub signals: Signals,
}

impl Default for StageOptions {
    fn default() -> Self {
        StageOptions { geometry: Some(GeometryProfile::booth()), signals: Signals::default() }
    }
}

pub fn reconstruct(
    models: &PersonModels,
    body: &BodyModel,
    input: &BodyPriorInput,
    options: &StageOptions,
) -> Result<Reconstruction> {
    let prior = reconstruct_body_prior(models, body, input)?;
    let mut timings = prior.timings.clone();
    let Some(profile) = &options.geometry else {
        let avatar = prior.avatar.clone();
        let kind = AvatarKind::BodyPrior { reason: "geometry stage off".into() };
        return Ok(Reconstruction { prior, avatar, kind, clothed: None, surface_vertex: Vec::new(), timings });
    };
    let t = Instant::now();
    let geometry_input = GeometryInput {
        body,
        fit: &prior.fit,
        camera: input.camera,
        mask: &prior.mask,
        depth: input.depth,
        normal_cue: None,
        signals: options.signals,
    };
    let outcome = reconstruct_geometry(&geometry_input, profile).and_then(|g| {
        timings.push(("geometry stage", t.elapsed()));
        let t = Instant::now();
        let avatar =
            extract::clothed_avatar(body, &prior.fit, &g.positions, &g.triangles, prior.texture.albedo.clone());
        timings.push(("rig clothed surface", t.elapsed()));
        avatar.map(|a| (g, a))
    });
    Ok(match outcome {
        Ok((clothed, rigged)) => Reconstruction {
            prior,
            avatar: rigged.avatar,
            kind: AvatarKind::Clothed,
            clothed: Some(clothed),
            surface_vertex: rigged.surface_vertex,
            timings,
        },
        Err(e) => {
            let avatar = prior.avatar.clone();
            let kind = AvatarKind::BodyPrior { reason: e.to_string() };
            Reconstruction { prior, avatar, kind, clothed: None, surface_vertex: Vec::new(), timings }
        }
    })
}
