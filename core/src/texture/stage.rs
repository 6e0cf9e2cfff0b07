//! TeCH's texture stage (section 3.4) on the clothed surface of the geometry stage: a UV atlas for the new
//! topology, the photo de-lit with the booth's light, Ψ_c (hash grid + MLP, in the A-pose space M_A as the paper)
//! optimised with the occlusion-aware L_recon on the input view, L_SDS through the [`Guidance`] trait on sampled
//! views of M_in and M_A, and L_CD on those views late in the schedule; then baked into the atlas.
//!
//! Without diffusion weights the unseen side needs a stand-in for L_SDS: [`l_continue`] pulls Ψ_c at unseen
//! texels towards the colour of the garment they belong to — the colour cluster ([`garment_palette`]) of the photo's
//! pixel of the same body part nearest to where the texel projects (so checks and stripes carry round, a print or
//! a fold's shading on the front does not), the face's own skin, hair on the back of the head — never one colour
//! smeared over the body.

use super::atlas::{Atlas, build_atlas};
use super::losses::{l_cd, l_recon};
use crate::body::BodyModel;
use crate::camera::Camera;
use crate::error::{Error, Result};
use crate::field::adam::Adam;
use crate::field::hash_grid::HashGridConfig;
use crate::field::mlp::{Activation, MlpConfig};
use crate::field::network::{Field, FieldConfig, Tape};
use crate::guidance::{CameraSampler, Guidance};
use crate::image::LinearImage;
use crate::matte::{PersonMask, distance_to};
use crate::render::raster::{NO_TRIANGLE, Rasterized, rasterize};
use crate::rng::SplitMix64;
use glam::{Vec2, Vec3};
use std::time::{Duration, Instant};

/// Pixels searched around an unseen texel's projection for a trusted pixel of its own part.
const CONTINUE_RADIUS: i64 = 10;
/// How squarely the surface must face the camera (the cosine of its normal with the view ray) for the photo to
/// be read there (m_occ and the seen texels). Dev webcam 4-view PSNR: 0.5 18.77, 0.3 18.85, 0.15 18.88 dB (input
/// view 26.22, 26.55, 26.64): a grazing photo sample, de-lit, is still nearer the truth than the continuation.
const FACING_MIN: f32 = 0.15;
/// Garment colour clusters per part: at most this many, a new one only this far (in √RGB) from the others, and
/// a cluster with less than this share of the part's pixels folded into the nearest other.
const MAX_GARMENT_COLOURS: usize = 3;
const GARMENT_COLOUR_SPLIT: f32 = 0.12;
const MIN_GARMENT_SHARE: f32 = 0.15;
/// The unseen head above this fraction of the seen head's height (jaw to crown) is hair.
const HAIR_FROM: f32 = 0.2;
/// Long hair is looked for this far to each side of the face (in face widths) and at most this far below the
/// chin (in face heights: about 40 cm).
const HAIR_BESIDE_FACE: f32 = 0.75;
const HAIR_BELOW_CHIN: f32 = 3.0;
/// Long hair is hair seen at least this far below the chin (in face heights: about a centimetre; the dev set's
/// long hair 0.10, a short-haired guest's hair ends at the jaw 0.02).
const HAIR_MIN_BELOW_CHIN: f32 = 0.07;
/// A pixel is hair-like within this √RGB distance of the hair's colour (two garment colours' split) and this
/// share of its distance to the face's skin.
const HAIR_LIKE: f32 = 2.0 * GARMENT_COLOUR_SPLIT;
const HAIR_NEARER_THAN_SKIN: f32 = 0.5;
/// Long hair's outermost strands below the chin span at least this many face widths (the dev set's long hair
/// 2.0; the neck's own skin, read as blond hair, 1.0).
const HAIR_WIDER_THAN_FACE: f32 = 1.5;
/// How far long hair resting on the shoulders falls behind them below where the photo last sees it (metres): the
/// shoulders' top stands about this far above the shoulder joints, which such hair reaches at least.
const HAIR_BEHIND_SHOULDERS: f32 = 0.06;
/// De-lit face skin may be this much brighter than the face's median skin: skin's own albedo varies by 10-15%
/// over a face (cheeks, nose, forehead); on the dev guests 1.1-1.3 all remove the de-lighting's rings.
const FACE_HIGHLIGHT: f32 = 1.2;
/// Chromaticity distance within which a face pixel counts as skin (skin against an eye's white: about 0.15).
const SKIN_CHROMATICITY: f32 = 0.05;

/// The booth's light as the camera saw the guest: shading = ambient + diffuse · max(0, n · direction).
/// The simulator knows its own; a real booth measures it once (see README, "Calibrating the light").
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BoothLight {
    /// Unit vector towards the light, world frame.
    pub direction: Vec3,
    pub ambient: f32,
    pub diffuse: f32,
}

impl BoothLight {
    pub fn shading(&self, normal: Vec3) -> f32 {
        self.ambient + self.diffuse * normal.dot(self.direction).max(0.0)
    }

    /// The albedo that, lit by this light on a surface of `normal`, gives `observed`.
    pub fn delight(&self, observed: Vec3, normal: Vec3) -> Vec3 {
        (observed / self.shading(normal).max(0.05)).clamp(Vec3::ZERO, Vec3::ONE)
    }
}

/// Where the de-lighting's light comes from.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Lighting {
    /// The photo's colours as they are: the booth's light stays in the albedo.
    AsIs,
    /// A light measured for the booth (the simulator knows its own).
    Known(BoothLight),
    /// Estimated from the photo on the reconstructed surface ([`estimate_light`]): no calibration needed.
    Estimated,
}

/// The light that best explains the photo's trusted pixels on the surface, with one albedo per body part:
/// luminance Y_i ≈ a_part · (ρ + (1 - ρ) · max(0, n_i · l)), searched over directions l above the horizon on the
/// camera's side (150 of 600 on the sphere) and ambient shares ρ,
/// each part's albedo a least-squares fit. Patterns add the same residual to every candidate, so they do not
/// move the optimum unless they follow the normals. The scale is fixed by ambient + diffuse = 1 (a surface facing
/// the light keeps its photo colour); the absolute brightness of the light cannot be told from the albedo's.
pub fn estimate_light(samples: &[(Vec3, Vec3, usize)]) -> Option<BoothLight> {
    if samples.len() < 200 {
        return None;
    }
    let parts = samples.iter().map(|s| s.2).max()? + 1;
    let step = (samples.len() / 20_000).max(1);
    let data: Vec<(Vec3, f32, usize)> = samples.iter().step_by(step).map(|&(c, n, p)| (n, luminance(c), p)).collect();
    let directions = 600;
    let golden = std::f32::consts::PI * (3.0 - 5f32.sqrt());
    let mut best: Option<(f64, BoothLight)> = None;
    let (mut sy, mut ss) = (vec![0.0f64; parts], vec![0.0f64; parts]);
    for k in 0..directions {
        let z = 1.0 - 2.0 * (k as f32 + 0.5) / directions as f32;
        let r = (1.0 - z * z).max(0.0).sqrt();
        let l = Vec3::new(r * (golden * k as f32).cos(), r * (golden * k as f32).sin(), z);
        // Booth and photo lights shine from above the horizon and from the camera's side of the person.
        if l.y < 0.0 || l.z < 0.0 {
            continue;
        }
        for share in 1..=16 {
            let rho = share as f32 * 0.05;
            sy.iter_mut().for_each(|v| *v = 0.0);
            ss.iter_mut().for_each(|v| *v = 0.0);
            for &(n, y, p) in &data {
                let s = (rho + (1.0 - rho) * n.dot(l).max(0.0)) as f64;
                sy[p] += y as f64 * s;
                ss[p] += s * s;
            }
            let mut residual = 0.0f64;
            for &(n, y, p) in &data {
                let s = (rho + (1.0 - rho) * n.dot(l).max(0.0)) as f64;
                let a = sy[p] / ss[p].max(1e-12);
                residual += (y as f64 - a * s).powi(2);
            }
            if best.is_none_or(|(b, _)| residual < b) {
                best = Some((residual, BoothLight { direction: l, ambient: rho, diffuse: 1.0 - rho }));
            }
        }
    }
    best.map(|(_, light)| light)
}

/// Every weight and schedule of the stage in one place.
#[derive(Clone, Debug, PartialEq)]
pub struct TextureProfile {
    pub name: &'static str,
    pub field: FieldConfig,
    /// t_texture: steps in all; L_CD is on in the last `steps_cd` of them (the paper's t_CD).
    pub steps: usize,
    pub steps_cd: usize,
    pub lambda_recon: f32,
    pub lambda_continue: f32,
    pub lambda_cd: f32,
    pub lambda_sds: f32,
    pub table_lr: f32,
    pub mlp_lr: f32,
    /// Points of each loss per step.
    pub recon_batch: usize,
    pub continue_batch: usize,
    /// Side of the sampled views (L_CD, L_SDS) and photo colours L_CD compares with.
    pub view_size: u32,
    pub cd_photo_colours: usize,
    /// Seen texels keep the de-lit photo itself (the exact per-texel minimiser of L_recon, sharper than Ψ_c at
    /// the booth's step count); Ψ_c paints the rest.
    pub keep_seen_texels: bool,
    /// Ψ_c as a residual over the direct bake (the de-lit photo where seen, the continuation elsewhere), its last
    /// layer started at zero and its output unbounded: at the booth's few hundred steps an absolute Ψ_c drifts
    /// small parts (feet, hands, the back of the head) towards the colours most pixels have.
    pub residual: bool,
    pub time_budget: Duration,
}

impl TextureProfile {
    /// The appendix: Ψ_c with 16 levels to 2048, 7000 steps, λ_recon 2e4, L_CD (λ 1e6 in the paper's units)
    /// in the last 2000, Adam at 1e-3; everything from Ψ_c.
    pub fn paper() -> Self {
        TextureProfile {
            name: "paper",
            field: FieldConfig::tech_colour(),
            steps: 7000,
            steps_cd: 2000,
            lambda_recon: 2e4,
            lambda_continue: 0.0,
            lambda_cd: 1e6,
            lambda_sds: 1.0,
            table_lr: 1e-3,
            mlp_lr: 1e-3,
            recon_batch: 1 << 16,
            continue_batch: 0,
            view_size: 512,
            cd_photo_colours: 4096,
            keep_seen_texels: false,
            residual: false,
            time_budget: Duration::from_secs(24 * 3600),
        }
    }

    /// The booth: a smaller Ψ_c, a few hundred steps at a larger learning rate, the continuation stand-in for
    /// SDS, 15 s at most.
    pub fn booth() -> Self {
        let grid = HashGridConfig {
            dims: 3,
            levels: 12,
            features_per_level: 2,
            log2_table_size: 18,
            base_resolution: 16,
            max_resolution: 512,
        };
        TextureProfile {
            name: "booth",
            field: FieldConfig {
                mlp: MlpConfig { output: Activation::None, ..MlpConfig::tech_colour(grid.output_dim() as u32) },
                grid,
            },
            steps: 160,
            steps_cd: 50,
            lambda_recon: 1.0,
            lambda_continue: 0.5,
            lambda_cd: 0.05,
            lambda_sds: 1.0,
            table_lr: 2e-2,
            mlp_lr: 5e-3,
            recon_batch: 4096,
            continue_batch: 4096,
            view_size: 96,
            cd_photo_colours: 1024,
            keep_seen_texels: true,
            residual: true,
            time_budget: Duration::from_secs(15),
        }
    }

    /// For tests: the booth's losses on a short schedule.
    pub fn ci() -> Self {
        TextureProfile {
            name: "ci",
            steps: 40,
            steps_cd: 15,
            recon_batch: 4096,
            continue_batch: 4096,
            view_size: 64,
            cd_photo_colours: 512,
            // Generous, so that a loaded test machine runs the same steps (the result is deterministic).
            time_budget: Duration::from_secs(120),
            ..Self::booth()
        }
    }

    pub fn named(name: &str) -> Option<Self> {
        match name {
            "booth" => Some(Self::booth()),
            // No Ψ_c: the de-lit photo and the continuation targets baked as they are (for comparison).
            "direct" => Some(TextureProfile { name: "direct", steps: 0, ..Self::booth() }),
            "paper" => Some(Self::paper()),
            "ci" => Some(Self::ci()),
            _ => None,
        }
    }
}

pub struct TextureInput<'a> {
    pub body: &'a BodyModel,
    /// The clothed surface as in the photo (world metres) and the same vertices in the A-pose (M_A).
    pub posed: &'a [Vec3],
    pub bind: &'a [Vec3],
    pub triangles: &'a [[u32; 3]],
    /// The body bone that moves each vertex most.
    pub part: &'a [usize],
    /// How much of each vertex is face (0..1, [`crate::geometry::prior::face_weights`] of its body vertex): the
    /// unseen side of a nose or an eye socket is skin, not the hair the rest of the unseen head takes.
    pub face: &'a [f32],
    /// Per vertex, the fitted body's normal (as posed) at the body vertex it comes from, where the stage took the
    /// face from the fitted body: de-lighting reads these on the face (blended by `face`) instead of the
    /// surface's smoothed normals, whose smoothing flattens the nose, lips and eye sockets that shade the photo.
    pub face_normals: Option<&'a [Vec3]>,
    pub camera: Camera,
    /// The photo, linear RGB, and the person mask.
    pub photo: &'a LinearImage,
    pub mask: &'a PersonMask,
    pub lighting: Lighting,
    pub size: u32,
    /// Told how far the steps are.
    pub progress: Option<crate::progress::Progress<'a>>,
}

#[derive(Clone, Debug, Default)]
pub struct TextureReport {
    pub charts: usize,
    pub texels_per_metre: f32,
    pub worst_stretch: f32,
    /// Share of the surface area within the atlas's stretch bound (1 / [`super::atlas::MIN_AXIS_COSINE`]).
    pub area_within_stretch: f32,
    /// Pixels of the input view under the occlusion mask, and those the mask excluded (covered, in the person).
    pub recon_pixels: usize,
    /// The light the photo was de-lit with (None: as it is).
    pub light: Option<BoothLight>,
    pub occluded_pixels: usize,
    /// Fraction of the surface's texels seen in the photo.
    pub seen_fraction: f32,
    pub steps: usize,
    pub l_recon: [f32; 2],
    pub l_cd: [f32; 2],
    pub timings: Vec<(&'static str, Duration)>,
}

pub struct TexturedSurface {
    pub atlas: Atlas,
    pub albedo: LinearImage,
    pub report: TextureReport,
}

/// m_occ of L_recon: the input view's pixels that may pull on Ψ_c. A pixel counts when the surface covers it,
/// the photo's mask has it at least 2 px inside the person (outline pixels mix in the backdrop), the surface
/// there faces the camera (not grazing: [`FACING_MIN`]), and it is more than 2 px from an occlusion boundary of the
/// surface — where a small misalignment of the geometry paints one part with another's colour (the paper's
/// "self-occluded areas").
pub fn occlusion_mask(camera: &Camera, posed: &[Vec3], triangles: &[[u32; 3]], mask: &PersonMask) -> Vec<bool> {
    occlusion_mask_of(&rasterize(camera, posed, triangles), camera, posed, triangles, mask)
}

/// [`occlusion_mask`] of a surface already rasterized in `camera`.
fn occlusion_mask_of(
    raster: &Rasterized,
    camera: &Camera,
    posed: &[Vec3],
    triangles: &[[u32; 3]],
    mask: &PersonMask,
) -> Vec<bool> {
    let (w, h) = (camera.width, camera.height);
    let background: Vec<bool> = mask.inside.iter().map(|&m| !m).collect();
    let inside_depth = distance_to(&background, w, h);
    // Depth jumps of more than 4 cm between neighbouring pixels mark occlusion boundaries.
    let mut boundary = vec![false; (w * h) as usize];
    for y in 0..h as i64 {
        for x in 0..w as i64 {
            let i = (y * w as i64 + x) as usize;
            if raster.triangle[i] == NO_TRIANGLE {
                continue;
            }
            for (dx, dy) in [(1, 0), (0, 1), (-1, 0), (0, -1)] {
                let (nx, ny) = (x + dx, y + dy);
                if nx < 0 || ny < 0 || nx >= w as i64 || ny >= h as i64 {
                    continue;
                }
                let j = (ny * w as i64 + nx) as usize;
                if raster.triangle[j] != NO_TRIANGLE && raster.depth[j] - raster.depth[i] > 0.04 {
                    boundary[i] = true;
                }
            }
        }
    }
    let near_boundary = distance_to(&boundary, w, h);
    let eye = camera.eye();
    let face_normal = |t: u32| {
        let [a, b, c] = triangles[t as usize].map(|v| posed[v as usize]);
        ((b - a).cross(c - a).normalize_or_zero(), (a + b + c) / 3.0)
    };
    (0..(w * h) as usize)
        .map(|i| {
            let t = raster.triangle[i];
            if t == NO_TRIANGLE || inside_depth[i] < 2.0 || near_boundary[i] <= 2.0 {
                return false;
            }
            let (n, c) = face_normal(t);
            n.dot((eye - c).normalize_or_zero()) > FACING_MIN
        })
        .collect()
}

/// The continuation stand-in for L_SDS on unseen texels: mean squared distance of Ψ_c to the garment targets.
pub fn l_continue(predicted: &[Vec3], target: &[Vec3]) -> (f32, Vec<Vec3>) {
    l_recon(predicted, target)
}

/// Points of M_A into Ψ_c's unit cube.
struct Domain {
    lo: Vec3,
    scale: Vec3,
}

impl Domain {
    fn of(points: &[Vec3]) -> Domain {
        let lo = points.iter().fold(Vec3::splat(f32::INFINITY), |a, &p| a.min(p)) - 0.02;
        let hi = points.iter().fold(Vec3::splat(f32::NEG_INFINITY), |a, &p| a.max(p)) + 0.02;
        Domain { lo, scale: (hi - lo).max(Vec3::splat(1e-3)).recip() }
    }
    fn push(&self, p: Vec3, x: &mut Vec<f32>) {
        let q = ((p - self.lo) * self.scale).clamp(Vec3::ZERO, Vec3::ONE);
        x.extend_from_slice(&q.to_array());
    }
}

/// Trains on one batch: forward, ∂L/∂colour from `loss`, backward into the accumulated gradients.
fn accumulate(
    field: &Field<f32>,
    x: &[f32],
    tape: &mut Tape<f32>,
    grads: &mut crate::field::network::FieldGrads<f32>,
    weight: f32,
    base: Option<&[Vec3]>,
    loss: impl FnOnce(&[Vec3]) -> (f32, Vec<Vec3>),
) -> f32 {
    if x.is_empty() || weight == 0.0 {
        return 0.0;
    }
    field.forward_train(x, tape);
    let colours: Vec<Vec3> = match base {
        Some(base) => tape.out.chunks(3).zip(base).map(|(o, &b)| b + Vec3::from_slice(o)).collect(),
        None => tape.out.chunks(3).map(Vec3::from_slice).collect(),
    };
    let (l, g) = loss(&colours);
    let d_out: Vec<f32> = g.iter().flat_map(|v| (*v * weight).to_array()).collect();
    field.backward(x, tape, &d_out, grads, None);
    l
}

/// The texture stage: atlas, Ψ_c optimised, baked albedo.
pub fn reconstruct_texture(
    input: &TextureInput,
    profile: &TextureProfile,
    guidance: &mut dyn Guidance,
    seed: u64,
) -> Result<TexturedSurface> {
    let started = Instant::now();
    let mut report = TextureReport::default();
    let (posed, bind, triangles) = (input.posed, input.bind, input.triangles);
    if posed.len() != bind.len()
        || input.part.len() != posed.len()
        || input.face.len() != posed.len()
        || triangles.is_empty()
    {
        return Err(Error::Invalid("texture stage: the posed, A-pose and part arrays differ in length".into()));
    }
    profile.field.validate()?;
    let camera = &input.camera;
    let (w, h) = (camera.width, camera.height);
    if (input.photo.width, input.photo.height) != (w, h) || (input.mask.width, input.mask.height) != (w, h) {
        return Err(Error::Invalid("texture stage: photo, mask and camera sizes differ".into()));
    }

    let t = Instant::now();
    let atlas = build_atlas(bind, triangles, input.size);
    report.charts = atlas.charts;
    report.texels_per_metre = atlas.texels_per_metre;
    report.worst_stretch = atlas.worst_stretch(bind, triangles);
    report.area_within_stretch = atlas.area_within_stretch(bind, triangles, 1.0 / super::atlas::MIN_AXIS_COSINE);
    report.timings.push(("atlas", t.elapsed()));

    // The input view: which pixels pull (m_occ), their points on M_A and their de-lit colours.
    let t = Instant::now();
    let raster = rasterize(camera, posed, triangles);
    let m_occ = occlusion_mask_of(&raster, camera, posed, triangles, input.mask);
    let mut normals = crate::mesh::smoothed_vertex_normals(posed, triangles, 10);
    if let Some(face_normals) = input.face_normals.filter(|n| n.len() == normals.len()) {
        for ((n, &f), &body) in normals.iter_mut().zip(input.face).zip(face_normals) {
            *n = n.lerp(body, f).normalize_or(*n);
        }
    }
    // A per-vertex value at barycentrics `b` of triangle `tri`.
    let at = |values: &[Vec3], tri: u32, b: [f32; 3]| -> Vec3 {
        (0..3).map(|k| b[k] * values[triangles[tri as usize][k] as usize]).sum()
    };
    let normal_at = |tri: u32, b: [f32; 3]| at(&normals, tri, b).normalize_or_zero();
    let trusted: Vec<usize> = (0..(w * h) as usize).filter(|&i| m_occ[i]).collect();
    report.occluded_pixels = (0..(w * h) as usize)
        .filter(|&i| raster.triangle[i] != NO_TRIANGLE && !m_occ[i] && input.mask.inside[i])
        .count();
    // The part of the corner nearest to the point, so part borders follow the mesh's edges.
    let part_of = |tri: u32, b: [f32; 3]| {
        let k = (0..3).max_by(|&x, &y| b[x].total_cmp(&b[y])).unwrap_or(0);
        input.part[triangles[tri as usize][k] as usize]
    };
    let is_face = |tri: u32, b: [f32; 3]| -> bool {
        (0..3).map(|k| b[k] * input.face[triangles[tri as usize][k] as usize]).sum::<f32>() > 0.5
    };
    let light = match input.lighting {
        Lighting::AsIs => None,
        Lighting::Known(light) => Some(light),
        Lighting::Estimated => {
            let samples: Vec<(Vec3, Vec3, usize)> = trusted
                .iter()
                .map(|&i| {
                    let (tri, b) = (raster.triangle[i], raster.barycentric[i]);
                    (input.photo.pixels[i], normal_at(tri, b), part_of(tri, b))
                })
                .collect();
            estimate_light(&samples)
        }
    };
    report.light = light;
    let delight = |c: Vec3, n: Vec3| match light {
        Some(light) => light.delight(c, n),
        None => c,
    };
    // Per channel (a mean would mix in the outliers).
    let median = |mut colours: Vec<Vec3>| -> Option<Vec3> {
        if colours.is_empty() {
            return None;
        }
        let mid = colours.len() / 2;
        let mut channel = |c: usize| {
            colours.select_nth_unstable_by(mid, |a, b| a[c].total_cmp(&b[c]));
            colours[mid][c]
        };
        Some(Vec3::new(channel(0), channel(1), channel(2)))
    };
    // The face's skin, from its de-lit pixels: the median luminance and the photo's median chromaticity (de-lighting
    // divides by one shading per pixel, so it keeps the photo's chromaticity).
    let face_pixels: Vec<usize> =
        trusted.iter().copied().filter(|&i| is_face(raster.triangle[i], raster.barycentric[i])).collect();
    let skin = light.and_then(|_| {
        if face_pixels.len() < 100 {
            return None;
        }
        let mut brightness: Vec<f32> = face_pixels
            .iter()
            .map(|&i| luminance(delight(input.photo.pixels[i], normal_at(raster.triangle[i], raster.barycentric[i]))))
            .collect();
        let mid = brightness.len() / 2;
        let brightness = *brightness.select_nth_unstable_by(mid, f32::total_cmp).1;
        let chroma = median(face_pixels.iter().map(|&i| chromaticity(input.photo.pixels[i])).collect())?;
        Some((brightness, chroma))
    });
    // Skin on the face brighter than the face's own skin by more than FACE_HIGHLIGHT is not albedo: where the
    // surface's face turns from the light more than the guest's, de-lighting over-brightens (the rings round the
    // eyes and the nose), and a sheen is no albedo either. Such a pixel keeps the photo's chromaticity at that
    // brightness (not the de-lit colour scaled down: clamped at 1 in red first, it would come out bluish). Only
    // skin-coloured pixels: the eyes' whites, a chromaticity farther from skin's, stay.
    let delight_face = |observed: Vec3, n: Vec3| -> Vec3 {
        match (skin, light) {
            (Some(skin), Some(light)) => {
                limit_skin_highlight(observed, light.shading(n), skin).unwrap_or_else(|| delight(observed, n))
            }
            _ => delight(observed, n),
        }
    };
    let mut delit = vec![None; (w * h) as usize];
    let mut pixel_part = vec![usize::MAX; (w * h) as usize];
    let (mut obs_points, mut obs_colours, mut obs_surface) = (Vec::new(), Vec::new(), Vec::new());
    for &i in &trusted {
        let (tri, b) = (raster.triangle[i], raster.barycentric[i]);
        let observed = input.photo.pixels[i];
        let n = normal_at(tri, b);
        let c = if is_face(tri, b) { delight_face(observed, n) } else { delight(observed, n) };
        delit[i] = Some(c);
        pixel_part[i] = part_of(tri, b);
        obs_points.push(at(bind, tri, b));
        obs_surface.push((tri, b));
        obs_colours.push(c);
    }
    report.recon_pixels = obs_points.len();

    // Each part's garment colours: clusters of its trusted pixels' colours, the small ones (a print, a fold's
    // shading) folded into the big ones. An unseen texel takes the cluster of the part's pixel nearest to where it
    // projects: checks and stripes carry round, a chest print or a bust's shading does not.
    let mut part_colours: Vec<Vec<Vec3>> = vec![Vec::new(); input.body.bones.len()];
    for &i in &trusted {
        if let Some(c) = delit[i] {
            part_colours[pixel_part[i]].push(c);
        }
    }
    let palettes: Vec<Vec<Vec3>> = part_colours.iter().map(|c| garment_palette(c)).collect();
    let garment_colour = |part: usize, c: Vec3| -> Vec3 { nearest_colour(&palettes[part], c).unwrap_or(c) };
    // Texels: their points in both poses, part, and whether the photo sees them.
    let texels = atlas.texels();
    let texel_bind: Vec<Vec3> = texels.iter().map(|&(_, tri, b)| at(bind, tri, b)).collect();
    let eye = camera.eye();
    #[derive(Clone, Copy)]
    enum Seen {
        Yes(Vec3),
        /// Unseen; the de-lit photo colour of the same part in front of it, if any.
        No(Option<Vec3>),
    }
    let bones = &input.body.bones;
    let trunk = |b: usize| {
        b < bones.len()
            && matches!(bones[b].name.trim_start_matches("mixamorig:"), "Hips" | "Spine" | "Spine1" | "Spine2")
    };
    // The trunk's parts are one cloth front and back; a limb's parts end at joints where a sleeve, a glove or a
    // shoe may end too (a forearm's back would take the hand's skin).
    let joined = |a: usize, b: usize| {
        a == b || (trunk(a) && trunk(b) && (bones[a].parent == Some(b) || bones[b].parent == Some(a)))
    };
    let mut texel_state = Vec::with_capacity(texels.len());
    let mut part_sum = vec![(Vec3::ZERO, 0u32); input.body.bones.len()];
    for &(_, tri, b) in &texels {
        let (p, n, part) = (at(posed, tri, b), normal_at(tri, b), part_of(tri, b));
        let (xy, z) = camera.project(p);
        let (px, py) = (xy.x.floor() as i64, xy.y.floor() as i64);
        if z <= 0.0 || px < 0 || py < 0 || px >= w as i64 || py >= h as i64 {
            texel_state.push(Seen::No(None));
            continue;
        }
        let pixel = (py as u32 * w + px as u32) as usize;
        let visible = raster.triangle[pixel] != NO_TRIANGLE && z <= raster.depth[pixel] + 0.01;
        if visible && n.dot((eye - p).normalize_or_zero()) > FACING_MIN && delit[pixel].is_some() {
            let observed = sample_trusted(input.photo, &m_occ, xy).unwrap_or(input.photo.pixels[pixel]);
            let c = if is_face(tri, b) { delight_face(observed, n) } else { delight(observed, n) };
            part_sum[part].0 += c;
            part_sum[part].1 += 1;
            texel_state.push(Seen::Yes(c));
            continue;
        }
        if is_head(input.body, part) && !is_face(tri, b) {
            texel_state.push(Seen::No(None));
            continue;
        }
        // The trusted pixel of the same part (or, on the trunk, a part joined to it) nearest to where this texel
        // projects: the part's front right there, or beside whatever hides it (the torso's back behind an arm); its
        // garment colour in its own part's palette (the face: the pixel's own). The trunk's joined parts count
        // because its parts do not end at the same height front and back: at the waist the back's texels are the
        // hips' where the front's pixels are the spine's, and the nearest hips pixel, the skirt below, painted a
        // skirt-coloured band across the shirt's back.
        // Looked up at the front of the body at the texel's own height and side, not where the camera's ray
        // through it meets the front: that ray slopes, and meets the front higher or lower by the body's depth
        // between them times the slope (2-3 cm at the waist for a camera at chest height 2.5 m away), so a
        // stripe's back took the colour of the stripe above or below it. The texel moved to the depth of the
        // front pixel it projects onto (along world z, towards the guest's front), if that pixel is of its own
        // cloth, projects onto the front pixel at its height.
        let (px, py) = {
            let (tri_front, b_front) = (raster.triangle[pixel], raster.barycentric[pixel]);
            if tri_front != NO_TRIANGLE && joined(part, part_of(tri_front, b_front)) {
                let front = at(posed, tri_front, b_front);
                let (xy, z) = camera.project(Vec3::new(p.x, p.y, front.z));
                let (qx, qy) = (xy.x.floor() as i64, xy.y.floor() as i64);
                if z > 0.0 && qx >= 0 && qy >= 0 && qx < w as i64 && qy < h as i64 { (qx, qy) } else { (px, py) }
            } else {
                (px, py)
            }
        };
        let mut best: Option<(i64, Vec3, usize)> = None;
        for dy in -CONTINUE_RADIUS..=CONTINUE_RADIUS {
            for dx in -CONTINUE_RADIUS..=CONTINUE_RADIUS {
                let (qx, qy) = (px + dx, py + dy);
                let d2 = dx * dx + dy * dy;
                if qx < 0 || qy < 0 || qx >= w as i64 || qy >= h as i64 || best.is_some_and(|(b, _, _)| b <= d2) {
                    continue;
                }
                let q = (qy as u32 * w + qx as u32) as usize;
                if let Some(c) = delit[q]
                    && joined(part, pixel_part[q])
                {
                    best = Some((d2, c, pixel_part[q]));
                }
            }
        }
        let face = is_face(tri, b);
        texel_state.push(Seen::No(best.map(|(_, c, from)| if face { c } else { garment_colour(from, c) })));
    }
    let seen = texel_state.iter().filter(|s| matches!(s, Seen::Yes(_))).count();
    report.seen_fraction = seen as f32 / texels.len().max(1) as f32;

    // (A-pose point, colour, normal as in the photo) of every seen head texel.
    let head_texels: Vec<(Vec3, Vec3, Vec3)> = texels
        .iter()
        .zip(&texel_state)
        .zip(&texel_bind)
        .filter_map(|((&(_, tri, b), s), &p)| match s {
            Seen::Yes(c) if is_head(input.body, part_of(tri, b)) => Some((p, *c, normal_at(tri, b))),
            _ => None,
        })
        .collect();
    let head_span =
        head_texels.iter().fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), (p, _, _)| (lo.min(p.y), hi.max(p.y)));
    // Hair: the median colour of the crown (the head's surface facing up), which is hair on nearly everyone; a
    // mean would mix in the forehead's skin. Without a crown in view, the top quarter of the seen head.
    let crown: Vec<Vec3> = head_texels.iter().filter(|(_, _, n)| n.y > 0.6).map(|(_, c, _)| *c).collect();
    let hair = if crown.len() >= 20 {
        median(crown)
    } else {
        median(
            head_texels
                .iter()
                .filter(|(p, _, _)| p.y > head_span.1 - 0.25 * (head_span.1 - head_span.0))
                .map(|(_, c, _)| *c)
                .collect(),
        )
    };
    let skin = median(
        texels
            .iter()
            .zip(&texel_state)
            .filter_map(|(&(_, tri, b), s)| match s {
                Seen::Yes(c) if is_face(tri, b) => Some(*c),
                _ => None,
            })
            .collect(),
    );
    let mean_colour = obs_colours.iter().sum::<Vec3>() / obs_colours.len() as f32;
    let part_mean = |mut bone: usize| loop {
        let (sum, count) = part_sum[bone];
        if count > 0 {
            break sum / count as f32;
        }
        match input.body.bones[bone].parent {
            Some(p) => bone = p,
            None => break mean_colour,
        }
    };
    // Long hair: where the photo shows hair falling beside the face below the chin, the back it hides is hair
    // too, between its outermost strands (the hair's span per row, from the chin down while a row has hair in it);
    // where the hair rests on the shoulders (the person goes on below its lowest row) it falls behind them, down
    // to HAIR_BEHIND_SHOULDERS below the height where it meets them.
    struct LongHair {
        first_row: i64,
        spans: Vec<(i64, i64)>,
        /// World height below which the hair stops, behind the shoulders.
        bottom: f32,
    }
    let long_hair: Option<LongHair> = hair.zip(skin).and_then(|(hair, skin)| {
        if face_pixels.len() < 100 {
            return None;
        }
        let (mut x0, mut x1, mut y0, mut y1) = (i64::MAX, i64::MIN, i64::MAX, i64::MIN);
        for &i in &face_pixels {
            let (x, y) = ((i as u32 % w) as i64, (i as u32 / w) as i64);
            (x0, x1, y0, y1) = (x0.min(x), x1.max(x), y0.min(y), y1.max(y));
        }
        let reach = (HAIR_BESIDE_FACE * (x1 - x0) as f32) as i64;
        let max_rows = (HAIR_BELOW_CHIN * (y1 - y0) as f32) as i64;
        // A pixel is hair-like near the hair's colour and well nearer it than the face's skin (blond hair and a
        // neck's skin lie close), in √RGB (as the garment palettes), where dark colours, hair's and a dark shirt's,
        // lie as far apart as they look.
        let root = |c: Vec3| c.max(Vec3::ZERO).powf(0.5);
        let hair_like = |c: Vec3| {
            let (d_hair, d_skin) = (root(c).distance(root(hair)), root(c).distance(root(skin)));
            d_hair < HAIR_LIKE && d_hair < HAIR_NEARER_THAN_SKIN * d_skin
        };
        let mut spans = Vec::new();
        let mut heights = Vec::new();
        for y in y1..(y1 + max_rows).min(h as i64) {
            // Every pixel of the person the surface covers, not only the trusted ones: strands a few pixels wide
            // lie within the outline's margin.
            let row: Vec<(i64, f32)> = ((x0 - reach).max(0)..(x1 + reach).min(w as i64))
                .filter_map(|x| {
                    let q = (y as u32 * w + x as u32) as usize;
                    let (tri, b) = (raster.triangle[q], raster.barycentric[q]);
                    (input.mask.inside[q]
                        && tri != NO_TRIANGLE
                        && hair_like(delight(input.photo.pixels[q], normal_at(tri, b))))
                    .then(|| (x, at(posed, tri, b).y))
                })
                .collect();
            // Hair falls beside the neck, not across it: a row hair-like over the face's middle third is a garment
            // (or a beard) of the hair's colour, and the hair's rows end there.
            let (m0, m1) = (x0 + (x1 - x0) / 3, x1 - (x1 - x0) / 3);
            let across = row.iter().filter(|(x, _)| (m0..=m1).contains(x)).count() as i64;
            if row.len() < 2 || 2 * across > m1 - m0 + 1 {
                break;
            }
            // Between the outermost strands of this row and those above it (a strand may end on a shoulder
            // before the other).
            let (l, r) = spans.last().copied().unwrap_or((i64::MAX, i64::MIN));
            spans.push((l.min(row[0].0), r.max(row[row.len() - 1].0)));
            heights = row.iter().map(|r| r.1).collect();
        }
        // Hair seen for less than about a centimetre below the chin is short hair's ends at the jaw, not hair falling.
        if (spans.len() as f32) < HAIR_MIN_BELOW_CHIN * (y1 - y0) as f32 {
            return None;
        }
        let &(l, r) = spans.last()?;
        // Hair falling beside the neck lies outside it, and the neck is narrower than the face.
        if ((r - l + 1) as f32) < HAIR_WIDER_THAN_FACE * (x1 - x0 + 1) as f32 {
            return None;
        }
        let below = (y1 + spans.len() as i64 + 1).min(h as i64 - 1);
        let person_below = (l..=r).filter(|&x| input.mask.inside[(below as u32 * w + x as u32) as usize]).count();
        let lowest = heights.iter().sum::<f32>() / heights.len() as f32;
        let bottom = if 2 * person_below as i64 > r - l + 1 { lowest - HAIR_BEHIND_SHOULDERS } else { lowest };
        Some(LongHair { first_row: y1, spans, bottom })
    });
    let behind_long_hair = |tri: u32, b: [f32; 3]| -> bool {
        let Some(hair) = &long_hair else { return false };
        let p = at(posed, tri, b);
        if normal_at(tri, b).dot(eye - p) >= 0.0 || p.y < hair.bottom {
            return false;
        }
        let (xy, _) = camera.project(p);
        let (x, y) = (xy.x.floor() as i64, xy.y.floor() as i64);
        // Above the chin's row (the neck's back) the first row's span, below the last row's the last's.
        let row = (y - hair.first_row).clamp(0, hair.spans.len() as i64 - 1) as usize;
        let (l, r) = hair.spans[row];
        x >= l && x <= r
    };
    let (mut cont_points, mut cont_colours) = (Vec::new(), Vec::new());
    // Per texel its seen colour; the unseen ones' points and targets in texel order.
    let mut targets: Vec<Option<Vec3>> = Vec::with_capacity(texels.len());
    for ((&(_, tri, b), s), &p_bind) in texels.iter().zip(&texel_state).zip(&texel_bind) {
        let part = part_of(tri, b);
        let target = match *s {
            Seen::Yes(c) => {
                targets.push(Some(c));
                continue;
            }
            Seen::No(_) if hair.is_some() && !is_face(tri, b) && behind_long_hair(tri, b) => hair.expect("checked"),
            Seen::No(Some(c)) => c,
            Seen::No(None) if skin.is_some() && is_face(tri, b) => skin.expect("checked"),
            Seen::No(None) => match hair {
                Some(hair)
                    if is_head(input.body, part)
                        && p_bind.y > head_span.0 + HAIR_FROM * (head_span.1 - head_span.0) =>
                {
                    hair
                }
                _ => garment_colour(part, part_mean(part)),
            },
        };
        targets.push(None);
        cont_points.push(p_bind);
        cont_colours.push(target);
    }
    report.timings.push(("observations", t.elapsed()));

    // The direct bake: the de-lit photo where seen, the continuation elsewhere (what a zero-step Ψ_c gives, and
    // what a residual Ψ_c adds to).
    let direct = {
        let mut unseen = cont_colours.iter();
        let colours: Vec<(u32, Vec3)> = texels
            .iter()
            .zip(&targets)
            .map(|(&(texel, _, _), seen)| (texel, seen.unwrap_or_else(|| *unseen.next().expect("one per unseen"))))
            .collect();
        atlas.bake(&colours)
    };
    let base_at = |tri: u32, b: [f32; 3]| -> Vec3 {
        let uv = atlas.corner_uv[tri as usize];
        direct.sample(b[0] * uv[0] + b[1] * uv[1] + b[2] * uv[2])
    };
    let residual = profile.residual;
    let obs_base: Vec<Vec3> =
        if residual { obs_surface.iter().map(|&(tri, b)| base_at(tri, b)).collect() } else { Vec::new() };

    // Ψ_c on M_A.
    let t = Instant::now();
    let domain = Domain::of(bind);
    let mut field = Field::<f32>::new(profile.field.clone(), seed)?;
    if residual {
        // Ψ_c = 0 at the start: the colour is the direct bake's.
        let dims = field.mlp.config.layer_dims();
        let last = *field.mlp.config.layer_offsets().last().expect("an MLP has layers");
        let (i, o) = *dims.last().expect("an MLP has layers");
        field.mlp.params[last..last + i * o + o].iter_mut().for_each(|p| *p = 0.0);
    }
    let mut adam = Adam::for_field(&field, profile.table_lr, profile.mlp_lr, 5e-4);
    let mut grads = field.zero_grads();
    let mut tape = Tape::default();
    let mut rng = SplitMix64::new(seed ^ 0x7E37);
    let centre = bind.iter().sum::<Vec3>() / bind.len() as f32;
    let height =
        bind.iter().fold(f32::NEG_INFINITY, |a, p| a.max(p.y)) - bind.iter().fold(f32::INFINITY, |a, p| a.min(p.y));
    let head = head_texels.iter().map(|(p, _, _)| *p).sum::<Vec3>() / head_texels.len().max(1) as f32;
    let mut sampler =
        CameraSampler::new(centre, if head_texels.is_empty() { centre } else { head }, height, profile.view_size, seed);
    let cd_colours: Vec<Vec3> = (0..profile.cd_photo_colours.min(obs_colours.len()))
        .map(|_| obs_colours[(rng.next_u64() % obs_colours.len() as u64) as usize])
        .collect();
    // A sampled view of M_in (`posed_view`) or M_A: its foreground pixels, their points on M_A and (residual)
    // the direct bake's colours there.
    let view_points = |posed_view: bool, camera: &Camera| -> (Vec<usize>, Vec<Vec3>, Vec<Vec3>) {
        let r = rasterize(camera, if posed_view { posed } else { bind }, triangles);
        let fg: Vec<usize> = (0..r.triangle.len()).filter(|&i| r.triangle[i] != NO_TRIANGLE).collect();
        let points = fg.iter().map(|&i| at(bind, r.triangle[i], r.barycentric[i])).collect();
        let base =
            if residual { fg.iter().map(|&i| base_at(r.triangle[i], r.barycentric[i])).collect() } else { Vec::new() };
        (fg, points, base)
    };
    let mut x = Vec::new();
    for step in 0..profile.steps {
        if started.elapsed() > profile.time_budget {
            break;
        }
        let by_time = started.elapsed().as_secs_f32() / profile.time_budget.as_secs_f32().max(1e-3);
        crate::progress::report(
            input.progress,
            crate::progress::Stage::Texture,
            (step as f32 / profile.steps as f32).max(by_time),
        );
        grads.zero();
        // L_recon on a batch of the trusted pixels.
        x.clear();
        let batch: Vec<usize> = (0..profile.recon_batch.min(obs_points.len()))
            .map(|_| (rng.next_u64() % obs_points.len() as u64) as usize)
            .collect();
        for &i in &batch {
            domain.push(obs_points[i], &mut x);
        }
        let targets_batch: Vec<Vec3> = batch.iter().map(|&i| obs_colours[i]).collect();
        let base_batch: Vec<Vec3> = if residual { batch.iter().map(|&i| obs_base[i]).collect() } else { Vec::new() };
        let base = residual.then_some(&base_batch[..]);
        let lr =
            accumulate(&field, &x, &mut tape, &mut grads, profile.lambda_recon, base, |c| l_recon(c, &targets_batch));
        if step == 0 {
            report.l_recon[0] = lr;
        }
        report.l_recon[1] = lr;
        // The continuation stand-in on unseen texels.
        if !cont_points.is_empty() && profile.lambda_continue > 0.0 {
            x.clear();
            let batch: Vec<usize> =
                (0..profile.continue_batch).map(|_| (rng.next_u64() % cont_points.len() as u64) as usize).collect();
            for &i in &batch {
                domain.push(cont_points[i], &mut x);
            }
            let tb: Vec<Vec3> = batch.iter().map(|&i| cont_colours[i]).collect();
            let base = residual.then_some(&tb[..]);
            accumulate(&field, &x, &mut tape, &mut grads, profile.lambda_continue, base, |c| l_continue(c, &tb));
        }
        // Sampled views, alternately of M_in and M_A: L_SDS when a guidance is there, L_CD late.
        let cd_on = step + profile.steps_cd >= profile.steps && profile.lambda_cd > 0.0;
        if cd_on || guidance.is_active() {
            let view = sampler.sample();
            let (fg, points, view_base) = view_points(step % 2 == 0, &view.camera);
            let base = residual.then_some(&view_base[..]);
            x.clear();
            for &p in &points {
                domain.push(p, &mut x);
            }
            if cd_on {
                let l =
                    accumulate(&field, &x, &mut tape, &mut grads, profile.lambda_cd, base, |c| l_cd(c, &cd_colours));
                if report.l_cd[0] == 0.0 {
                    report.l_cd[0] = l;
                }
                report.l_cd[1] = l;
            }
            if guidance.is_active() && profile.lambda_sds > 0.0 {
                // The guidance sees the whole view image; only the foreground's gradient reaches Ψ_c.
                field.forward_train(&x, &mut tape);
                let mut image = vec![0.0f32; (view.camera.width * view.camera.height * 3) as usize];
                for (k, &i) in fg.iter().enumerate() {
                    let mut c = Vec3::from_slice(&tape.out[3 * k..3 * k + 3]);
                    if let Some(base) = base {
                        c += base[k];
                    }
                    image[3 * i..3 * i + 3].copy_from_slice(&c.to_array());
                }
                if let Some(g) = guidance.sds_gradient(&image, &view, false, step) {
                    let d_out: Vec<f32> =
                        fg.iter().flat_map(|&i| [0, 1, 2].map(|c| profile.lambda_sds * g[3 * i + c])).collect();
                    field.backward(&x, &mut tape, &d_out, &mut grads, None);
                }
            }
        }
        adam.step_field(&mut field, &grads);
        report.steps = step + 1;
    }
    report.timings.push(("Ψ_c optimisation", t.elapsed()));

    // Bake.
    let t = Instant::now();
    let mut x = Vec::with_capacity(texels.len() * 3);
    for &p in &texel_bind {
        domain.push(p, &mut x);
    }
    let out = field.forward(&x);
    // Without a single step of Ψ_c (a zero-step profile) the unseen texels keep their continuation targets.
    let mut unseen = cont_colours.iter();
    let psi = |k: usize, direct: Vec3| {
        let o = Vec3::from_slice(&out[3 * k..3 * k + 3]);
        if residual { (direct + o).clamp(Vec3::ZERO, Vec3::ONE) } else { o }
    };
    let colours: Vec<(u32, Vec3)> = texels
        .iter()
        .enumerate()
        .map(|(k, &(texel, _, _))| match targets[k] {
            Some(seen) if profile.keep_seen_texels || report.steps == 0 => (texel, seen),
            Some(seen) => (texel, psi(k, seen)),
            None => {
                let target = *unseen.next().expect("one target per unseen texel");
                (texel, if report.steps == 0 { target } else { psi(k, target) })
            }
        })
        .collect();
    let albedo = atlas.bake(&colours);
    report.timings.push(("bake", t.elapsed()));
    Ok(TexturedSurface { atlas, albedo, report })
}

/// A part's garment colours: k-means in √RGB (closer to how different colours look than linear RGB), started
/// from the part's most frequent colours (the densest cells of a grid in √RGB, each at least
/// [`GARMENT_COLOUR_SPLIT`] from the others, at most [`MAX_GARMENT_COLOURS`]), each kept only with
/// [`MIN_GARMENT_SHARE`] of the pixels. Starting at the modes keeps a two-colour stripe two colours: a start at
/// the median and the outliers farthest from it (a collar, a shadow) took both stripes into one cluster whose
/// centre, their blend, is a colour no pixel has. Empty for no pixels.
pub fn garment_palette(colours: &[Vec3]) -> Vec<Vec3> {
    if colours.is_empty() {
        return Vec::new();
    }
    let step = (colours.len() / 4096).max(1);
    let points: Vec<Vec3> = colours.iter().step_by(step).map(|c| c.max(Vec3::ZERO).powf(0.5)).collect();
    // Density: the points in a cell half the split wide and its 26 neighbours.
    const CELL: f32 = GARMENT_COLOUR_SPLIT / 2.0;
    let cell_of = |p: Vec3| (p / CELL).floor().as_ivec3().to_array();
    let mut cells: std::collections::HashMap<[i32; 3], usize> = std::collections::HashMap::new();
    for &p in &points {
        *cells.entry(cell_of(p)).or_default() += 1;
    }
    let mut density: Vec<([i32; 3], usize)> = cells
        .keys()
        .map(|&[x, y, z]| {
            let mut n = 0;
            for d in 0..27 {
                n += cells.get(&[x + d % 3 - 1, y + (d / 3) % 3 - 1, z + d / 9 - 1]).copied().unwrap_or(0);
            }
            ([x, y, z], n)
        })
        .collect();
    density.sort_by(|a, b| b.1.cmp(&a.1).then(a.0.cmp(&b.0)));
    let mut centres: Vec<Vec3> = Vec::new();
    for (cell, _) in density {
        let c = (glam::IVec3::from_array(cell).as_vec3() + 0.5) * CELL;
        if centres.iter().all(|m| m.distance(c) >= GARMENT_COLOUR_SPLIT) {
            centres.push(c);
            if centres.len() == MAX_GARMENT_COLOURS {
                break;
            }
        }
    }
    let nearest = |centres: &[Vec3], p: Vec3| {
        (0..centres.len()).min_by(|&a, &b| centres[a].distance(p).total_cmp(&centres[b].distance(p))).unwrap_or(0)
    };
    let mut counts = vec![0usize; centres.len()];
    for _ in 0..8 {
        let mut sums = vec![Vec3::ZERO; centres.len()];
        counts.iter_mut().for_each(|c| *c = 0);
        for &p in &points {
            let k = nearest(&centres, p);
            sums[k] += p;
            counts[k] += 1;
        }
        for k in 0..centres.len() {
            if counts[k] > 0 {
                centres[k] = sums[k] / counts[k] as f32;
            }
        }
    }
    let kept: Vec<Vec3> = (0..centres.len())
        .filter(|&k| counts[k] as f32 >= MIN_GARMENT_SHARE * points.len() as f32)
        .map(|k| centres[k])
        .collect();
    // Spread so thin that no colour has the share: the most frequent one.
    let kept =
        if kept.is_empty() { vec![centres[(0..centres.len()).max_by_key(|&k| counts[k]).unwrap_or(0)]] } else { kept };
    // Each colour the mean of its own pixels only: the few of a dropped cluster (a collar, a shadow) that k-means
    // gave it would tint it.
    kept.iter()
        .enumerate()
        .map(|(k, &c)| {
            let own: Vec<Vec3> = points
                .iter()
                .copied()
                .filter(|&p| nearest(&kept, p) == k && p.distance(c) < GARMENT_COLOUR_SPLIT)
                .collect();
            let mean = if own.is_empty() { c } else { own.iter().sum::<Vec3>() / own.len() as f32 };
            mean * mean
        })
        .collect()
}

/// The photo's bilinear colour at pixel coordinates `xy` over the trusted pixels only, their weights renormalised
/// (None when none of the four is trusted): at the silhouette a plain bilinear sample mixes in the backdrop, and
/// the rim of the avatar carried that blend.
fn sample_trusted(photo: &LinearImage, trusted: &[bool], xy: Vec2) -> Option<Vec3> {
    let (w, h) = (photo.width, photo.height);
    let x = (xy.x - 0.5).clamp(0.0, (w - 1) as f32);
    let y = (xy.y - 0.5).clamp(0.0, (h - 1) as f32);
    let (x0, y0) = (x.floor() as u32, y.floor() as u32);
    let (fx, fy) = (x - x0 as f32, y - y0 as f32);
    let (mut sum, mut weight) = (Vec3::ZERO, 0.0);
    for (px, py, wgt) in [
        (x0, y0, (1.0 - fx) * (1.0 - fy)),
        ((x0 + 1).min(w - 1), y0, fx * (1.0 - fy)),
        (x0, (y0 + 1).min(h - 1), (1.0 - fx) * fy),
        ((x0 + 1).min(w - 1), (y0 + 1).min(h - 1), fx * fy),
    ] {
        let i = (py * w + px) as usize;
        if trusted[i] && wgt > 0.0 {
            sum += photo.pixels[i] * wgt;
            weight += wgt;
        }
    }
    (weight > 0.0).then(|| sum / weight)
}

/// The de-lit colour of a face pixel `observed` under `shading` when it is skin (its chromaticity within
/// [`SKIN_CHROMATICITY`] of the face's `skin.1`) brighter than [`FACE_HIGHLIGHT`] times the face's median skin
/// luminance `skin.0`: the photo's chromaticity at that brightness. None otherwise (de-light it as any pixel).
pub fn limit_skin_highlight(observed: Vec3, shading: f32, skin: (f32, Vec3)) -> Option<Vec3> {
    let (brightness, chroma) = skin;
    let limit = FACE_HIGHLIGHT * brightness;
    (luminance(observed) / shading.max(0.05) > limit && chromaticity(observed).distance(chroma) < SKIN_CHROMATICITY)
        .then(|| (observed * (limit / luminance(observed).max(1e-6))).clamp(Vec3::ZERO, Vec3::ONE))
}

fn luminance(c: Vec3) -> f32 {
    c.dot(Vec3::new(0.2126, 0.7152, 0.0722))
}

/// The colour's share of each channel (r, g, b summing to 1): what a change of brightness keeps.
fn chromaticity(c: Vec3) -> Vec3 {
    c.max(Vec3::ZERO) / c.max(Vec3::ZERO).element_sum().max(1e-6)
}

/// The palette colour nearest to `c` (√RGB), if the palette has any.
fn nearest_colour(palette: &[Vec3], c: Vec3) -> Option<Vec3> {
    let p = c.max(Vec3::ZERO).powf(0.5);
    palette.iter().copied().min_by(|a, b| a.powf(0.5).distance(p).total_cmp(&b.powf(0.5).distance(p)))
}

fn is_head(body: &BodyModel, bone: usize) -> bool {
    BodyModel::is_head_bone(&body.bones[bone].name)
}

/// What the rig gives each vertex of the clothed surface: its A-pose position, skin and the body vertex it took
/// them from (read back from the rigged avatar mesh, whose vertices repeat surface vertices along UV seams).
pub struct SurfaceRig {
    pub bind: Vec<Vec3>,
    pub joints: Vec<[u8; 4]>,
    pub weights: Vec<[f32; 4]>,
    pub source: Vec<u32>,
}

impl SurfaceRig {
    pub fn of(mesh: &crate::mesh::SkinnedMesh, surface_vertex: &[u32], surface_vertices: usize) -> Result<SurfaceRig> {
        let mut rig = SurfaceRig {
            bind: vec![Vec3::NAN; surface_vertices],
            joints: vec![[0; 4]; surface_vertices],
            weights: vec![[0.0; 4]; surface_vertices],
            source: vec![0; surface_vertices],
        };
        for (i, &v) in surface_vertex.iter().enumerate() {
            let v = v as usize;
            if v >= surface_vertices {
                return Err(Error::Invalid("texture stage: a mesh vertex maps past the surface".into()));
            }
            rig.bind[v] = mesh.positions[i];
            rig.joints[v] = mesh.joints[i];
            rig.weights[v] = mesh.weights[i];
            rig.source[v] = mesh.source_vertex[i];
        }
        if rig.bind.iter().any(|p| !p.is_finite()) {
            return Err(Error::Invalid("texture stage: a surface vertex has no rigged copy".into()));
        }
        Ok(rig)
    }

    /// The bone that moves each vertex most.
    pub fn dominant_part(&self) -> Vec<usize> {
        self.joints
            .iter()
            .zip(&self.weights)
            .map(|(j, w)| j[(0..4).max_by(|&a, &b| w[a].total_cmp(&w[b])).unwrap_or(0)] as usize)
            .collect()
    }

    /// The avatar mesh with the atlas's UVs: one mesh vertex per (surface vertex, chart), so a vertex on a chart
    /// border appears once per chart that meets there. Returns the mesh and, per mesh vertex, its surface vertex.
    pub fn mesh_with_atlas(&self, triangles: &[[u32; 3]], atlas: &Atlas) -> (crate::mesh::SkinnedMesh, Vec<u32>) {
        let mut index: std::collections::HashMap<(u32, u32), u32> = std::collections::HashMap::new();
        let mut surface_vertex = Vec::new();
        let mut uvs = Vec::new();
        let out_triangles: Vec<[u32; 3]> = triangles
            .iter()
            .enumerate()
            .map(|(t, tri)| {
                let chart = atlas.chart_of_triangle[t];
                std::array::from_fn(|k| {
                    *index.entry((tri[k], chart)).or_insert_with(|| {
                        surface_vertex.push(tri[k]);
                        uvs.push(atlas.corner_uv[t][k]);
                        surface_vertex.len() as u32 - 1
                    })
                })
            })
            .collect();
        let positions: Vec<Vec3> = surface_vertex.iter().map(|&v| self.bind[v as usize]).collect();
        let normals = crate::mesh::vertex_normals_welded(&positions, &out_triangles);
        let mesh = crate::mesh::SkinnedMesh {
            normals,
            uvs,
            triangles: out_triangles,
            joints: surface_vertex.iter().map(|&v| self.joints[v as usize]).collect(),
            weights: surface_vertex.iter().map(|&v| self.weights[v as usize]).collect(),
            source_vertex: surface_vertex.iter().map(|&v| self.source[v as usize]).collect(),
            positions,
        };
        (mesh, surface_vertex)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_rim_sample_leaves_the_backdrop_out() {
        // A 2x2 photo: three person pixels and one backdrop pixel (not trusted).
        let (person, backdrop) = (Vec3::new(0.6, 0.2, 0.1), Vec3::new(0.0, 0.0, 1.0));
        let photo = LinearImage { width: 2, height: 2, pixels: vec![person, person, person, backdrop] };
        let trusted = [true, true, true, false];
        // Half way between all four pixel centres a plain bilinear sample is a quarter backdrop.
        let centre = Vec2::new(1.0, 1.0);
        assert!((photo.sample(centre / 2.0) - (0.75 * person + 0.25 * backdrop)).abs().max_element() < 1e-6);
        assert!((sample_trusted(&photo, &trusted, centre).unwrap() - person).abs().max_element() < 1e-6);
        // Where only the backdrop pixel weighs, there is nothing to sample; away from it, plain bilinear.
        assert_eq!(sample_trusted(&photo, &trusted, Vec2::new(1.5, 1.5)), None);
        let inside = Vec2::new(0.7, 0.9);
        let plain = photo.sample(inside / 2.0);
        let two = LinearImage { pixels: vec![person, backdrop, person, person], ..photo.clone() };
        assert!((sample_trusted(&photo, &[true; 4], inside).unwrap() - plain).abs().max_element() < 1e-6);
        assert!(
            (sample_trusted(&two, &[true, false, true, true], Vec2::new(0.5, 0.5)).unwrap() - person).length() < 1e-6
        );
    }

    #[test]
    fn over_bright_skin_on_the_face_keeps_its_colour_at_the_skins_brightness_and_an_eyes_white_stays() {
        let albedo = Vec3::new(0.60, 0.40, 0.30);
        let skin = (luminance(albedo), chromaticity(albedo));
        // Lit at 0.8 but de-lit with a shading of 0.3 (the surface turned from the light): 2.7 times too bright,
        // clamped in red. The limit gives the albedo's chromaticity at 1.2 times its luminance.
        let observed = albedo * 0.8;
        let limited = limit_skin_highlight(observed, 0.3, skin).expect("over-bright skin is limited");
        assert!((luminance(limited) - FACE_HIGHLIGHT * skin.0).abs() < 1e-5, "{limited}");
        assert!(chromaticity(limited).distance(skin.1) < 1e-5, "{limited}");
        assert!((limited - FACE_HIGHLIGHT * albedo).abs().max_element() < 1e-5);
        // De-lit with the right shading (within the limit), the pixel is de-lit as any other.
        assert_eq!(limit_skin_highlight(observed, 0.8, skin), None);
        // An eye's white under the same wrong shading is not skin: it stays as de-lighting makes it.
        assert_eq!(limit_skin_highlight(Vec3::splat(0.6), 0.3, skin), None);
    }
}
