//! L_init (TeCH eq. 3): fit Ψ_g to a pre-computed signed distance, L_init = Σ_p (s(p; ψ_g) − SDF(p))², over points
//! sampled near the target surface (fresh points every step, so the hashed levels generalise rather than
//! memorise) and a share uniform in the grid's box.
//!
//! TeCH fits the SDF of M_shell. The target here is any [`MeshSdf`]: passing the body itself starts the geometry
//! stage from the fitted body (what the acceptance measures: MT within 3 mm of the body); passing the shell is the
//! paper's choice.
//!
//! Field coordinates: unit-normalised positions u (body in [-0.5, 0.5], shell out to about ±0.6) map to the
//! field's unit cube by x = u / FIELD_EXTENT + ½, so the whole shell is inside it (points outside are clamped).

use super::sdf::MeshSdf;
use crate::eval::surface::{Surface, sample_points};
use crate::field::{Adam, Field, Tape};
use crate::rng::SplitMix64;
use crate::{Error, Result};
use glam::Vec3;

/// Side of the unit-normalised cube the field sees.
pub const FIELD_EXTENT: f32 = 1.5;

pub fn field_input(points: &[Vec3]) -> Vec<f32> {
    points.iter().flat_map(|p| (*p / FIELD_EXTENT + 0.5).to_array()).collect()
}

/// s(p; ψ_g) at unit-normalised points: the field's first output (Ψ_g's others are DMTet offsets).
pub fn field_sdf(field: &Field<f32>, points: &[Vec3]) -> Vec<f32> {
    field.forward(&field_input(points)).into_iter().step_by(field.outputs()).collect()
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct InitConfig {
    pub steps: usize,
    pub batch: usize,
    /// Spread of the near-surface samples along random directions (unit-normalised).
    pub sigma: f32,
    /// Share of each batch uniform in the box.
    pub uniform_share: f32,
    pub seed: u64,
}

impl Default for InitConfig {
    fn default() -> Self {
        InitConfig { steps: 400, batch: 4096, sigma: 0.01, uniform_share: 0.1, seed: 1 }
    }
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct InitReport {
    /// Mean L_init per point and mean |error| of the last batch, unit-normalised.
    pub last_mse: f32,
    pub last_mae: f32,
}

/// What L_init fits: a target mesh (unit-normalised), its SDF, and the box of the uniform samples (the grid's).
#[derive(Clone, Copy, Debug)]
pub struct InitTarget<'a> {
    pub sdf: &'a MeshSdf,
    pub positions: &'a [Vec3],
    pub triangles: &'a [[u32; 3]],
    pub lo: Vec3,
    pub hi: Vec3,
}

/// Runs `config.steps` Adam steps of L_init on `field`.
pub fn fit_init(
    field: &mut Field<f32>,
    opt: &mut Adam,
    target: &InitTarget,
    config: &InitConfig,
) -> Result<InitReport> {
    fit_init_with(field, opt, target, config, field_input)
}

/// As [`fit_init`], with the field's input for unit-normalised points given by `input` (3 values a point).
pub fn fit_init_with(
    field: &mut Field<f32>,
    opt: &mut Adam,
    target: &InitTarget,
    config: &InitConfig,
    input: impl Fn(&[Vec3]) -> Vec<f32>,
) -> Result<InitReport> {
    let InitTarget { sdf: target, positions, triangles, lo, hi } = *target;
    if field.dims() != 3 || field.outputs() == 0 {
        return Err(Error::Invalid("L_init needs a 3D field whose first output is an SDF".into()));
    }
    let outputs = field.outputs();
    if config.batch == 0 || config.sigma.is_nan() || config.sigma < 0.0 || !(0.0..=1.0).contains(&config.uniform_share)
    {
        return Err(Error::Invalid(format!("L_init: bad config {config:?}")));
    }
    let surface = Surface::new("L_init target", positions, triangles)?;
    let mut rng = SplitMix64::new(config.seed);
    let mut tape = Tape::default();
    let mut grads = field.zero_grads();
    let mut report = InitReport { last_mse: f32::NAN, last_mae: f32::NAN };
    let uniform = (config.batch as f32 * config.uniform_share).round() as usize;
    for step in 0..config.steps {
        let mut points =
            sample_points(&surface, config.batch - uniform, config.seed ^ (step as u64).wrapping_mul(0x9E37_79B9));
        for p in &mut points {
            // Gaussian-ish offset (sum of three uniforms) along a random direction.
            let dir = Vec3::new(rng.range(-1.0, 1.0), rng.range(-1.0, 1.0), rng.range(-1.0, 1.0)).normalize_or_zero();
            let r = (rng.range(-1.0, 1.0) + rng.range(-1.0, 1.0) + rng.range(-1.0, 1.0)) * config.sigma;
            *p += dir * r;
        }
        points.extend(
            (0..uniform).map(|_| Vec3::new(rng.range(lo.x, hi.x), rng.range(lo.y, hi.y), rng.range(lo.z, hi.z))),
        );
        let t = target.signed_distances(&points);
        let x = input(&points);
        field.forward_train(&x, &mut tape);
        let n = points.len() as f32;
        // Only the SDF channel is fitted; the offset channels get no gradient from L_init.
        let sdf: Vec<f32> = tape.out.iter().step_by(outputs).copied().collect();
        let mut d = vec![0.0; tape.out.len()];
        for (i, (y, t)) in sdf.iter().zip(&t).enumerate() {
            d[i * outputs] = 2.0 * (y - t) / n;
        }
        report.last_mse = sdf.iter().zip(&t).map(|(y, t)| ((y - t) as f64).powi(2)).sum::<f64>() as f32 / n;
        report.last_mae = sdf.iter().zip(&t).map(|(y, t)| (y - t).abs() as f64).sum::<f64>() as f32 / n;
        grads.zero();
        field.backward(&x, &mut tape, &d, &mut grads, None);
        opt.step_field(field, &grads);
    }
    Ok(report)
}
