//! TeCH's geometry stage (section 3.3 and the appendix): the clothed shape as DMTet on a tet grid inside the
//! outer shell of the fitted body, its SDF and vertex offsets predicted by the hash-grid field Ψ_g, optimised
//! through marching tetrahedra and the differentiable rasterizer: coarse for t_coarse steps, then the surface
//! tets subdivided and optimised for t_fine more, then the surface extracted ([`extract`]).
//!
//! Losses ([`losses`]): `l_sil` (mask + edge term), `l_depth` (OAK-D depth), `l_norm` (a pluggable normal-map
//! source, none shipped), `l_lap`, and `l_sds` through [`Guidance`] ("none" in the booth).
//!
//! Where the paper and the authors' code differ, this follows:
//! - Ψ_g's layers as the authors' code (3 linear layers, 4 outputs: SDF + offset), the offsets bounded as theirs
//!   (tanh, half the tet edge), the field's input the tet grid's bounding box normalised per axis (theirs).
//! - Adam as the paper says (the authors' code uses Adan with lr decay and gradient clipping; not measured).
//! - The booth profile writes Ψ_g as a residual over the clothed prior's exact SDF ([`prior`]): s = SDF_prior +
//!   Ψ_g, with Ψ_g's last layer started at zero, so L_init is exactly zero at step 0 instead of costing hundreds of
//!   steps, and where no signal reaches (the back, between the legs) the prior holds. The `paper` profile fits
//!   Ψ_g itself with L_init (to the prior rather than to M_shell: without SDS nothing would carve the shell).

pub mod backend;
pub mod extract;
pub mod losses;
pub mod prior;

use crate::body::BodyModel;
use crate::camera::Camera;
use crate::dmtet::init::{InitConfig, InitTarget, fit_init_with};
use crate::dmtet::shell::{SHELL_DECIMATE, SHELL_OFFSET, tech_spacing};
use crate::dmtet::{
    MeshSdf, MtGrads, MtWorkspace, TetMesh, UnitFrame, close_at_boundary, marching_tets_backward, marching_tets_with,
    outer_shell, shell_grid, subdivide_surface_tets,
};
use crate::error::{Error, Result};
use crate::field::{Adam, Field, FieldConfig, HashGridConfig, MlpConfig};
use crate::fit::FitResult;
use crate::frame::DepthImage;
use crate::guidance::{CameraSampler, Guidance, NoGuidance};
use crate::matte::{PersonMask, distance_to};
use crate::render::diff::{self, Frame, Topology, V3};
use crate::render::diff_gpu::GpuRasterizer;
use crate::render::raster::NO_TRIANGLE;
use crate::topology::EdgeTable;
use backend::{Backend, Psi};
use glam::Vec3;
use losses::{l_depth, l_lap, l_norm, l_sil, lambda_norm};
use rayon::prelude::*;
use std::time::{Duration, Instant};

/// How the SDF is written.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SdfForm {
    /// s = SDF_prior + Ψ_g (booth).
    Residual,
    /// s = Ψ_g, fitted to SDF_prior by L_init first (paper).
    Absolute,
}

/// Every weight and schedule of the stage, in one table: [`GeometryProfile::booth`] ships,
/// [`GeometryProfile::paper`] carries the appendix's numbers (slow), [`GeometryProfile::ci`] is for tests.
#[derive(Clone, Debug)]
pub struct GeometryProfile {
    pub name: &'static str,
    /// BCC cube edge of the coarse grid, unit-normalised (the paper's 5e-8 tet volume: [`tech_spacing`]).
    pub grid_spacing: f32,
    pub field: FieldConfig,
    pub sdf_form: SdfForm,
    pub init_steps: usize,
    pub t_coarse: usize,
    pub t_fine: usize,
    pub lambda_sil: f32,
    /// Weight of the edge term inside L_sil.
    pub lambda_edge: f32,
    pub lambda_depth: f32,
    pub lambda_norm_base: f32,
    pub lambda_lap: f32,
    pub lambda_sds: f32,
    /// L_prior: Ψ_g's residual at the surface vertices, squared (booth only: keeps what no signal sees at the
    /// clothed prior against the hash collisions of the silhouette's updates).
    pub lambda_prior: f32,
    pub table_lr: f32,
    pub mlp_lr: f32,
    pub weight_decay: f32,
    /// Height in pixels of the input-view render (a crop around the person).
    pub render_height: u32,
    /// Grid vertices deeper inside the prior than this (unit-normalised) are taken as inside without asking Ψ_g.
    pub band_inside: f32,
    pub max_triangles: usize,
    /// Taubin smoothing passes on the extracted surface (marching tetrahedra leaves facets the size of the grid's
    /// cells, which only the normal images see).
    pub surface_smoothing: usize,
    /// The face taken from the fitted body after extraction ([`extract::face_from_body`]).
    pub face_from_body: bool,
    /// The optimisation stops here and extracts what it has.
    pub time_budget: Duration,
}

/// Taubin passes in the booth: enough to take out the cells' facets (a few millimetres), too few to move the
/// outline (each pass pair is volume-preserving to first order).
const SURFACE_SMOOTHING: usize = 10;

impl GeometryProfile {
    /// What the booth runs: 10-20 s on two cores.
    pub fn booth() -> Self {
        let grid = HashGridConfig {
            dims: 3,
            levels: 8,
            features_per_level: 2,
            log2_table_size: 18,
            base_resolution: 8,
            max_resolution: 128,
        };
        let mlp = MlpConfig::tech_geometry(grid.output_dim() as u32);
        GeometryProfile {
            name: "booth",
            grid_spacing: 2.0 * tech_spacing(),
            field: FieldConfig { grid, mlp },
            sdf_form: SdfForm::Residual,
            init_steps: 0,
            // Measured on the dev set (webcam, alone): 80 + 30 steps give 160 + 60's figures (Chamfer 1.19 against
            // 1.20 cm, 4-view PSNR 18.86 against 18.80 dB, input view 26.55 against 26.38) in about 6 s less;
            // 80 + 90 no better (18.85); coarse alone 0.5 dB worse in the 4 views and 1.1 in the input view.
            t_coarse: 80,
            t_fine: 30,
            lambda_sil: 1.0,
            lambda_edge: 0.5,
            lambda_depth: 2.0,
            lambda_norm_base: 0.5,
            lambda_lap: 8.0,
            lambda_sds: 0.0,
            lambda_prior: 2.0,
            table_lr: 4e-3,
            mlp_lr: 2e-3,
            weight_decay: 5e-4,
            render_height: 320,
            band_inside: 0.03,
            max_triangles: 60_000,
            surface_smoothing: SURFACE_SMOOTHING,
            face_from_body: true,
            time_budget: Duration::from_secs(30),
        }
    }

    /// The appendix: t_coarse = t_fine = 5000, λ_sil = 1e4, λ_lap = 1e4, λ_norm^base = 1e4, λ_SDS = 1, Adam at
    /// 1e-3 with weight decay 5e-4, the paper's grid and field. Hours on a CPU.
    pub fn paper() -> Self {
        GeometryProfile {
            name: "paper",
            grid_spacing: tech_spacing(),
            field: FieldConfig::tech_geometry(),
            sdf_form: SdfForm::Absolute,
            init_steps: 300,
            t_coarse: 5000,
            t_fine: 5000,
            lambda_sil: 1e4,
            lambda_edge: 0.5,
            lambda_depth: 2e4,
            lambda_norm_base: 1e4,
            lambda_lap: 1e4,
            lambda_sds: 1.0,
            lambda_prior: 0.0,
            table_lr: 1e-3,
            mlp_lr: 1e-3,
            weight_decay: 5e-4,
            render_height: 512,
            band_inside: f32::INFINITY,
            max_triangles: 60_000,
            // The paper extracts the surface as it is.
            surface_smoothing: 0,
            face_from_body: false,
            time_budget: Duration::from_secs(6 * 3600),
        }
    }

    /// A small, fast setting for tests.
    pub fn ci() -> Self {
        GeometryProfile {
            name: "ci",
            grid_spacing: 3.0 * tech_spacing(),
            t_coarse: 60,
            t_fine: 30,
            render_height: 200,
            time_budget: Duration::from_secs(120),
            ..Self::booth()
        }
    }

    pub fn named(name: &str) -> Option<Self> {
        match name {
            "booth" => Some(Self::booth()),
            "paper" => Some(Self::paper()),
            "ci" => Some(Self::ci()),
            _ => None,
        }
    }
}

/// Which of the booth's signals the stage uses (all on by default; the bench switches them).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Signals {
    pub mask: bool,
    pub depth: bool,
    /// The prior's garment thickness measured at the silhouette.
    pub prior_thickness: bool,
    /// The prior's gap hull (mask pixels between two body parts filled). Off by default: on the dev skirts and
    /// dresses the thickened legs already cover most of the gap (40-480 px of it left) and the hull's depth range
    /// cost 0.1-0.5 cm Chamfer (`lifelike eval --gap`).
    pub gap_hull: bool,
    /// The prior's hanging garment (a skirt, dress or long coat the mask joins round both legs: one solid from
    /// the hips, [`prior::HangingGarment`]), in place of two thickened legs.
    pub hanging_garment: bool,
}

impl Default for Signals {
    fn default() -> Self {
        Signals { mask: true, depth: true, prior_thickness: true, gap_hull: false, hanging_garment: true }
    }
}

/// A source of estimated normal maps for L_norm (TeCH uses ICON's front/back estimates). None ships today.
pub trait NormalCue {
    /// Estimated camera-space normals for `camera`, 3 values per pixel, zero where it has none.
    fn normals(&self, camera: &Camera) -> Option<Vec<f32>>;
}

pub struct GeometryInput<'a> {
    pub body: &'a BodyModel,
    pub fit: &'a FitResult,
    /// The input view: intrinsics and the booth's world-to-camera transform.
    pub camera: Camera,
    pub mask: &'a PersonMask,
    pub depth: Option<&'a DepthImage>,
    pub normal_cue: Option<&'a dyn NormalCue>,
    pub signals: Signals,
    /// Told how far the stage is (setup, then the steps).
    pub progress: Option<crate::progress::Progress<'a>>,
}

/// Loss values at one step (unweighted).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct LossTerms {
    pub l_sil: f32,
    pub l_depth: f32,
    pub l_norm: f32,
    pub l_lap: f32,
    /// Input-view mask IoU of the extracted mesh's render.
    pub mask_iou: f32,
}

#[derive(Clone, Debug, Default)]
pub struct GeometryReport {
    pub profile: String,
    pub guidance: String,
    /// Where the steps ran ([`Backend::name`]).
    pub backend: String,
    pub grid_vertices: usize,
    pub grid_tets: usize,
    pub fine_grid_tets: usize,
    pub steps_coarse: usize,
    pub steps_fine: usize,
    pub start: LossTerms,
    pub end: LossTerms,
    pub l_init: f32,
    pub triangles: usize,
    /// Surface vertices moved onto the fitted body's face.
    pub face_vertices: usize,
    pub prior_measurements: usize,
    /// Seconds spent per part of the steps: Ψ_g forward, marching tets, render + losses, backward + Adam.
    pub step_seconds: [f64; 4],
    /// Points Ψ_g evaluated (forward only) and trained (forward + backward) over all steps.
    pub field_points: [u64; 2],
    /// Mask pixels (render resolution) filled by the gap hull of the prior.
    pub gap_pixels: usize,
    /// Height of the prior's hanging garment's hem (world metres), when the photo shows one.
    pub hanging_hem: Option<f32>,
    pub stopped_by_time: bool,
    pub timings: Vec<(&'static str, Duration)>,
}

impl GeometryReport {
    pub fn steps_per_second(&self) -> f64 {
        let optimise: f64 =
            self.timings.iter().filter(|(n, _)| n.starts_with("optimise")).map(|(_, d)| d.as_secs_f64()).sum();
        (self.steps_coarse + self.steps_fine) as f64 / optimise.max(1e-9)
    }
}

/// The extracted clothed surface, posed as in the photo, world metres; closed and 2-manifold.
#[derive(Clone, Debug)]
pub struct ClothedGeometry {
    pub positions: Vec<Vec3>,
    pub triangles: Vec<[u32; 3]>,
    /// The prior's hanging garment, when the photo showed one (the rig lets the hips carry part of it).
    pub hanging: Option<prior::HangingGarment>,
    pub report: GeometryReport,
}

/// The input view cropped around the person at the profile's render height, with the stage's targets.
struct View {
    camera: Camera,
    mask: Vec<f32>,
    mask_bool: Vec<bool>,
    d_out: Vec<f32>,
    d_in: Vec<f32>,
    depth: Option<Vec<f32>>,
    normals: Option<Vec<f32>>,
}

fn input_view(input: &GeometryInput, height: u32) -> Result<View> {
    let mask = input.mask;
    let (w, h) = (mask.width as usize, mask.height as usize);
    let (mut x0, mut y0, mut x1, mut y1) = (usize::MAX, usize::MAX, 0usize, 0usize);
    for y in 0..h {
        for x in 0..w {
            if mask.inside[y * w + x] {
                (x0, y0, x1, y1) = (x0.min(x), y0.min(y), x1.max(x), y1.max(y));
            }
        }
    }
    if x0 == usize::MAX || y1 - y0 < 16 || x1 - x0 < 4 {
        return Err(Error::Invalid("geometry stage: the person mask is empty or degenerate".into()));
    }
    let margin = 0.08 * (y1 - y0) as f32;
    let (fx0, fy0) = (x0 as f32 - margin, y0 as f32 - margin);
    let (cw, ch) = ((x1 - x0) as f32 + 2.0 * margin, (y1 - y0) as f32 + 2.0 * margin);
    let s = height as f32 / ch;
    let rw = (cw * s).ceil().max(8.0) as u32;
    let c = input.camera;
    let camera = Camera {
        width: rw,
        height,
        fx: c.fx * s,
        fy: c.fy * s,
        cx: (c.cx - fx0) * s,
        cy: (c.cy - fy0) * s,
        world_to_camera: c.world_to_camera,
    };
    // Area average of the full-resolution mask over each render pixel (a soft target at the outline).
    let n = (rw * height) as usize;
    let mut soft = vec![0.0f32; n];
    let step = (1.0 / s).max(1.0);
    let k = step.ceil() as usize;
    for j in 0..height as usize {
        for i in 0..rw as usize {
            let (sx, sy) = (fx0 + i as f32 / s, fy0 + j as f32 / s);
            let (mut inside, mut total) = (0u32, 0u32);
            for dy in 0..k {
                for dx in 0..k {
                    let (x, y) = (
                        (sx + (dx as f32 + 0.5) * step / k as f32) as i64,
                        (sy + (dy as f32 + 0.5) * step / k as f32) as i64,
                    );
                    total += 1;
                    if x >= 0
                        && y >= 0
                        && (x as usize) < w
                        && (y as usize) < h
                        && mask.inside[y as usize * w + x as usize]
                    {
                        inside += 1;
                    }
                }
            }
            soft[j * rw as usize + i] = inside as f32 / total as f32;
        }
    }
    let mask_bool: Vec<bool> = soft.iter().map(|&m| m >= 0.5).collect();
    let outside: Vec<bool> = mask_bool.iter().map(|&m| !m).collect();
    let norm = 1.0 / height as f32;
    let d_out = distance_to(&mask_bool, rw, height).into_iter().map(|d| d * norm).collect();
    let d_in = distance_to(&outside, rw, height).into_iter().map(|d| d * norm).collect();
    let depth = input.depth.filter(|_| input.signals.depth).map(|d| {
        (0..n)
            .map(|p| {
                let (i, j) = ((p % rw as usize) as f32, (p / rw as usize) as f32);
                let (x, y) = ((fx0 + (i + 0.5) / s) as i64, (fy0 + (j + 0.5) / s) as i64);
                if x < 0 || y < 0 || x >= d.width as i64 || y >= d.height as i64 {
                    return 0.0;
                }
                d.metres(x as u32, y as u32).unwrap_or(0.0)
            })
            .collect()
    });
    let normals = input.normal_cue.and_then(|cue| cue.normals(&camera)).filter(|v| v.len() == 3 * n);
    Ok(View { camera, mask: soft, mask_bool, d_out, d_in, depth, normals })
}

/// Ψ_g's reading of the grid: which vertices ask the field, and their inputs.
struct GridState {
    grid: TetMesh,
    s_prior: Vec<f32>,
    boundary: Vec<u32>,
    /// Grid vertices that ask Ψ_g (the band); the others keep the prior.
    active: Vec<u32>,
    /// Per grid vertex, its index in `active` (usize::MAX when it keeps the prior).
    active_index: Vec<usize>,
    x_active: Vec<f32>,
    /// Half the tet edge: the bound of the offsets.
    offset_bound: f32,
}

/// The field's input domain: the coarse grid's box, normalised per axis (as the authors do).
#[derive(Clone, Copy)]
struct Domain {
    lo: Vec3,
    inv: Vec3,
}

impl Domain {
    fn x(&self, u: Vec3) -> [f32; 3] {
        ((u - self.lo) * self.inv).clamp(Vec3::ZERO, Vec3::ONE).to_array()
    }
}

fn grid_state(grid: TetMesh, s_prior: Vec<f32>, domain: Domain, band_inside: f32, offset_bound: f32) -> GridState {
    let boundary = grid.boundary_vertices();
    let active: Vec<u32> = (0..grid.vertices.len() as u32).filter(|&v| s_prior[v as usize] > -band_inside).collect();
    let x_active = active.iter().flat_map(|&v| domain.x(grid.vertices[v as usize])).collect();
    let mut active_index = vec![usize::MAX; grid.vertices.len()];
    for (k, &v) in active.iter().enumerate() {
        active_index[v as usize] = k;
    }
    GridState { grid, s_prior, boundary, active, active_index, x_active, offset_bound }
}

/// Everything one step computes from the field.
struct Evaluated {
    sdf: Vec<f32>,
    offsets: Vec<Vec3>,
    /// Raw field outputs of the active vertices (4 each).
    raw: Vec<f32>,
}

fn evaluate(field: &mut Psi, state: &GridState, form: SdfForm) -> Evaluated {
    let n = state.grid.vertices.len();
    let raw = field.forward(&state.x_active);
    let no = field.outputs();
    let mut sdf = state.s_prior.clone();
    let mut offsets = vec![Vec3::ZERO; n];
    for (k, &v) in state.active.iter().enumerate() {
        let o = &raw[k * no..(k + 1) * no];
        sdf[v as usize] = match form {
            SdfForm::Residual => state.s_prior[v as usize] + o[0],
            SdfForm::Absolute => o[0],
        };
        if no >= 4 {
            offsets[v as usize] = Vec3::new(o[1].tanh(), o[2].tanh(), o[3].tanh()) * state.offset_bound;
        }
    }
    // The grid's outer boundary is always outside, so the surface closes inside the grid.
    close_at_boundary(&mut sdf, &state.boundary, 1e-4);
    Evaluated { sdf, offsets, raw }
}

/// Re-evaluates Ψ_g only at the band vertices (indices into `state.active`), keeping `ev` elsewhere: between full
/// evaluations the surface moves far less than the band, so vertices outside it keep their sign.
fn evaluate_band(field: &mut Psi, state: &GridState, form: SdfForm, ev: &mut Evaluated, band: &[u32], x_band: &[f32]) {
    let raw = field.forward(x_band);
    let no = field.outputs();
    for (j, &k) in band.iter().enumerate() {
        let k = k as usize;
        let v = state.active[k] as usize;
        let o = &raw[j * no..(j + 1) * no];
        ev.raw[k * no..(k + 1) * no].copy_from_slice(o);
        ev.sdf[v] = match form {
            SdfForm::Residual => state.s_prior[v] + o[0],
            SdfForm::Absolute => o[0],
        };
        if no >= 4 {
            ev.offsets[v] = Vec3::new(o[1].tanh(), o[2].tanh(), o[3].tanh()) * state.offset_bound;
        }
    }
    close_at_boundary(&mut ev.sdf, &state.boundary, 1e-4);
}

/// Steps between full evaluations of Ψ_g on the grid.
const FULL_EVALUATION_EVERY: usize = 8;
/// Half-width of the band (in tet-edge bounds, i.e. half edges) re-evaluated between full evaluations.
const BAND_HALF_EDGES: f32 = 6.0;

struct StepLosses {
    terms: LossTerms,
    /// ∂L/∂(mesh vertex positions), unit-normalised space.
    d_positions: Vec<Vec3>,
}

/// All image and mesh losses of one step on the extracted mesh `positions_u` (unit space).
#[allow(clippy::too_many_arguments)]
fn step_losses(
    profile: &GeometryProfile,
    view: &View,
    frame_unit: &UnitFrame,
    positions_u: &[Vec3],
    triangles: &[[u32; 3]],
    t: usize,
    signals: Signals,
    want_grad: bool,
    sds: Option<(&mut dyn Guidance, &mut CameraSampler)>,
    gpu: Option<&GpuRasterizer>,
) -> Result<StepLosses> {
    let metres: Vec<Vec3> = positions_u.iter().map(|&u| frame_unit.to_metres(u)).collect();
    let gpu_frame = gpu.map(|r| r.rasterize(&view.camera, &metres, triangles)).transpose()?;
    let raster = match &gpu_frame {
        Some(f) => f.read(),
        None => diff::rasterize(&view.camera, &metres, triangles)?,
    };
    let arrays: Vec<V3<f32>> = diff::to_arrays(&metres);
    let frame = Frame::new(&view.camera, &arrays, triangles, &raster)?;
    let table = EdgeTable::of(triangles);
    let topology = Topology { neighbours: table.neighbours() };
    let mut d_metres = vec![[0.0f32; 3]; metres.len()];
    let mut terms = LossTerms::default();
    let add = |acc: &mut Vec<V3<f32>>, g: &[V3<f32>], w: f32| {
        for (a, g) in acc.iter_mut().zip(g) {
            for c in 0..3 {
                a[c] += w * g[c];
            }
        }
    };
    let coverage = frame.coverage();
    let covered: Vec<bool> = raster.triangle.iter().map(|&t| t != NO_TRIANGLE).collect();
    let (inter, union) = covered
        .iter()
        .zip(&view.mask_bool)
        .fold((0u32, 0u32), |(i, u), (&a, &b)| (i + (a && b) as u32, u + (a || b) as u32));
    terms.mask_iou = inter as f32 / union.max(1) as f32;
    if signals.mask {
        let scaled = |d_aa: Vec<f32>| -> Vec<f32> { d_aa.iter().map(|g| g * profile.lambda_sil).collect() };
        if let (Some(r), Some(gf)) = (gpu, &gpu_frame) {
            let topology = r.topology(&topology);
            let aa = gf.antialias(&topology, &coverage, 1)?;
            let (value, d_aa) = l_sil(&aa.read(), &view.mask, &view.d_out, &view.d_in, profile.lambda_edge);
            terms.l_sil = value;
            if want_grad {
                let (_, g) = aa.backward(&scaled(d_aa))?;
                add(&mut d_metres, &g, 1.0);
            }
        } else {
            let (aa, pairs) = frame.antialias(&topology, &coverage, 1)?;
            let (value, d_aa) = l_sil(&aa, &view.mask, &view.d_out, &view.d_in, profile.lambda_edge);
            terms.l_sil = value;
            if want_grad {
                let (_, g) = frame.antialias_backward(&pairs, &coverage, 1, &scaled(d_aa))?;
                add(&mut d_metres, &g, 1.0);
            }
        }
    }
    if let Some(sensor) = &view.depth {
        let rendered = frame.depth();
        let (value, g) = l_depth(&rendered, &covered, sensor, &view.mask_bool, 0.02, 0.15);
        terms.l_depth = value;
        if want_grad && value > 0.0 {
            let g: Vec<f32> = g.iter().map(|x| x * profile.lambda_depth).collect();
            add(&mut d_metres, &frame.depth_backward(&g)?, 1.0);
        }
    }
    let lambda_n = lambda_norm(profile.lambda_norm_base, t, profile.t_coarse, profile.t_fine);
    if let Some(estimated) = &view.normals {
        let vn = diff::vertex_normals(&arrays, triangles);
        let flat: Vec<f32> = vn.iter().flatten().copied().collect();
        let world = frame.interpolate(&flat, 3)?;
        let cam = diff::rotate_to_camera(&frame.camera, &world);
        let valid: Vec<bool> =
            (0..covered.len()).map(|i| covered[i] && estimated[3 * i..3 * i + 3].iter().any(|&v| v != 0.0)).collect();
        let (value, g) = l_norm(&cam, estimated, &valid);
        terms.l_norm = value;
        if want_grad && lambda_n > 0.0 {
            let g: Vec<f32> = g.iter().map(|x| x * lambda_n).collect();
            let g_world = diff::rotate_to_camera_backward(&frame.camera, &g);
            let (g_attr, _) = frame.interpolate_backward(&flat, 3, &g_world)?;
            let g_vn: Vec<V3<f32>> = g_attr.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect();
            add(&mut d_metres, &diff::vertex_normals_backward(&arrays, triangles, &g_vn), 1.0);
        }
    }
    // L_SDS on a normal render of a sampled view (TeCH eq. 7); the guidance gives ∂L/∂image.
    if let Some((guidance, sampler)) = sds.filter(|(g, _)| want_grad && g.is_active() && profile.lambda_sds > 0.0) {
        let sampled = sampler.sample();
        let raster_s = diff::rasterize(&sampled.camera, &metres, triangles)?;
        let frame_s = Frame::new(&sampled.camera, &arrays, triangles, &raster_s)?;
        let vn = diff::vertex_normals(&arrays, triangles);
        let flat: Vec<f32> = vn.iter().flatten().copied().collect();
        let world = frame_s.interpolate(&flat, 3)?;
        let cam = diff::rotate_to_camera(&frame_s.camera, &world);
        // The normal image as a diffusion model takes it: n/2 + 1/2 (background stays 0).
        let image: Vec<f32> =
            cam.chunks_exact(3)
                .zip(&raster_s.triangle)
                .flat_map(|(n, &t)| {
                    if t == NO_TRIANGLE { [0.0; 3] } else { [0.5 * n[0] + 0.5, 0.5 * n[1] + 0.5, 0.5 * n[2] + 0.5] }
                })
                .collect();
        if let Some(g) = guidance.sds_gradient(&image, &sampled, true, t).filter(|g| g.len() == image.len()) {
            let g: Vec<f32> = g.iter().map(|x| 0.5 * x * profile.lambda_sds).collect();
            let g_world = diff::rotate_to_camera_backward(&frame_s.camera, &g);
            let (g_attr, _) = frame_s.interpolate_backward(&flat, 3, &g_world)?;
            let g_vn: Vec<V3<f32>> = g_attr.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect();
            add(&mut d_metres, &diff::vertex_normals_backward(&arrays, triangles, &g_vn), 1.0);
        }
    }
    let unit_arrays: Vec<V3<f32>> = diff::to_arrays(positions_u);
    let (lap, g_lap) = l_lap(&unit_arrays, &table.edges);
    terms.l_lap = lap;
    let inv_scale = 1.0 / frame_unit.scale;
    let d_positions = if want_grad {
        d_metres
            .iter()
            .zip(&g_lap)
            .map(|(m, l)| Vec3::from_array(*m) * inv_scale + Vec3::from_array(*l) * profile.lambda_lap)
            .collect()
    } else {
        Vec::new()
    };
    Ok(StepLosses { terms, d_positions })
}

/// Runs the geometry stage from the fitted body and the photo's signals to the clothed surface.
pub fn reconstruct_geometry(input: &GeometryInput, profile: &GeometryProfile) -> Result<ClothedGeometry> {
    reconstruct_geometry_guided(input, profile, &mut NoGuidance)
}

/// [`reconstruct_geometry`] with a guidance for L_SDS, on the CPU.
pub fn reconstruct_geometry_guided(
    input: &GeometryInput,
    profile: &GeometryProfile,
    guidance: &mut dyn Guidance,
) -> Result<ClothedGeometry> {
    reconstruct_geometry_on(input, profile, guidance, &Backend::Cpu)
}

/// The stage on `backend` ([`backend`]: Ψ_g and the rasterizer on the device, the rest on the CPU).
pub fn reconstruct_geometry_on(
    input: &GeometryInput,
    profile: &GeometryProfile,
    guidance: &mut dyn Guidance,
    backend: &Backend,
) -> Result<ClothedGeometry> {
    let started = Instant::now();
    let mut report = GeometryReport {
        profile: profile.name.into(),
        guidance: guidance.name().into(),
        backend: backend.name(),
        ..Default::default()
    };
    let rasterizer = backend.gpu().map(GpuRasterizer::new);
    let gpu = rasterizer.as_ref();
    let body = input.body;
    let nb = body.body_vertex_count;
    if input.fit.posed_vertices.len() < nb || input.fit.posed_vertices[..nb].iter().any(|p| !p.is_finite()) {
        return Err(Error::Invalid("geometry stage: the body fit has no finite posed body".into()));
    }
    let view = input_view(input, profile.render_height)?;

    // The clothed prior, the unit frame, the shell and the grid.
    let t = Instant::now();
    let mut prior = prior::clothed_prior(body, input.fit, &input.camera, input.mask, input.signals.prior_thickness);
    if !input.signals.hanging_garment {
        prior.hanging = None;
    }
    report.prior_measurements = prior.measured;
    report.hanging_hem = prior.hanging.as_ref().map(|g| g.hem_height());
    let frame_unit = UnitFrame::of(&input.fit.posed_vertices[..nb])?;
    let body_unit: Vec<Vec3> = input.fit.posed_vertices[..nb].iter().map(|&p| frame_unit.to_unit(p)).collect();
    let prior_unit: Vec<Vec3> = prior.positions.iter().map(|&p| frame_unit.to_unit(p)).collect();
    let body_sdf = MeshSdf::new(&body_unit, &body.triangles)?;
    let prior_sdf = MeshSdf::new(&prior_unit, &body.triangles)?;
    // The body's mouth is a pocket of outside 6 cm deep behind the lips (and the eye sockets behind the eyes):
    // the prior's SDF dipped into it and the grid's surface sank in at the mouth and the chin, too far (7 cm) for
    // the face restoration to pull it back. Points the outer skin alone calls inside fill those pockets
    // (prior::outer_skin_triangles); elsewhere the closed body's SDF stands (the open skin's own, used throughout,
    // left a void in one guest's chest).
    let face = prior::face_weights(body);
    let skin: Vec<[u32; 3]> = prior::outer_skin_triangles(body, &face).into_iter().map(|t| body.triangles[t]).collect();
    let prior_skin_sdf = MeshSdf::new(&prior_unit, &skin)?;
    // The pockets lie among the face's own vertices (the mouth's and the eyes' insides carry face weight); only
    // points in their box, a few centimetres grown, need the second SDF.
    let (pocket_lo, pocket_hi) = prior_unit
        .iter()
        .zip(&face)
        .filter(|(_, w)| **w > 0.0)
        .fold((Vec3::INFINITY, Vec3::NEG_INFINITY), |(l, h), (p, _)| (l.min(*p), h.max(*p)));
    let pocket_margin = Vec3::splat(0.02 * frame_unit.scale);
    let (pocket_lo, pocket_hi) = (pocket_lo - pocket_margin, pocket_hi + pocket_margin);
    let gap = input
        .signals
        .gap_hull
        .then(|| prior::GapHull::new(&view.camera, &view.mask_bool, &prior.positions, &body.triangles));
    report.gap_pixels = gap.as_ref().map_or(0, |g| g.gap_pixels);
    // The prior's SDF (unit space): the thickened body united with the gap hull and the hanging garment.
    let prior_at = |points: &[Vec3]| -> Vec<f32> {
        let mut s = prior_sdf.signed_distances(points);
        let in_pockets_box = |u: Vec3| u.cmpge(pocket_lo).all() && u.cmple(pocket_hi).all();
        s.par_iter_mut().zip(points).filter(|(s, u)| **s > 0.0 && in_pockets_box(**u)).for_each(|(s, &u)| {
            *s = s.min(prior_skin_sdf.signed_distance(u));
        });
        if let Some(g) = &gap {
            for (s, &u) in s.iter_mut().zip(points) {
                *s = s.min(g.signed_distance(frame_unit.to_metres(u)) * frame_unit.scale);
            }
        }
        if let Some(g) = &prior.hanging {
            for (s, &u) in s.iter_mut().zip(points) {
                *s = s.min(g.signed_distance(frame_unit.to_metres(u)) * frame_unit.scale);
            }
        }
        s
    };
    let (lo, hi) = body_unit.iter().fold((Vec3::INFINITY, Vec3::NEG_INFINITY), |(l, h), p| (l.min(*p), h.max(*p)));
    let mut max_thickness = prior.thickness.iter().copied().fold(0.0f32, f32::max) * frame_unit.scale;
    if let Some(g) = &prior.hanging {
        // The shell must hold the garment's solid, which stands further off the legs than any thickness.
        let points: Vec<Vec3> = g.surface_points(24).into_iter().map(|p| frame_unit.to_unit(p)).collect();
        let reach = body_sdf.signed_distances(&points).into_iter().fold(0.0f32, f32::max);
        max_thickness = max_thickness.max(reach.min(2.0 * prior::MAX_THICKNESS * frame_unit.scale));
    }
    let h = profile.grid_spacing;
    let shell = outer_shell(&body_sdf, lo, hi, SHELL_OFFSET + max_thickness, (1.5 * h).max(0.02), SHELL_DECIMATE)?;
    let shell_sdf = MeshSdf::new(&shell.mesh.positions, &shell.mesh.triangles)?;
    let grid = shell_grid(&shell_sdf, &shell.mesh.positions, h)?;
    report.timings.push(("prior + shell + grid", t.elapsed()));

    let t = Instant::now();
    let (glo, ghi) =
        grid.vertices.iter().fold((Vec3::INFINITY, Vec3::NEG_INFINITY), |(l, u), p| (l.min(*p), u.max(*p)));
    let domain = Domain { lo: glo - Vec3::splat(h), inv: (ghi - glo + Vec3::splat(2.0 * h)).recip() };
    let s_prior = prior_at(&grid.vertices);
    report.grid_vertices = grid.vertices.len();
    report.grid_tets = grid.tets.len();
    let mut state = grid_state(grid, s_prior, domain, profile.band_inside, 0.5 * h);
    let mut field = Field::<f32>::new(profile.field.clone(), 0x7ec4)?;
    match profile.sdf_form {
        SdfForm::Residual => {
            // Ψ_g = 0 at the start: the surface is the prior's, L_init = 0.
            let dims = field.mlp.config.layer_dims();
            let last = *field.mlp.config.layer_offsets().last().expect("an MLP has layers");
            let (i, o) = *dims.last().expect("an MLP has layers");
            field.mlp.params[last..last + i * o + o].iter_mut().for_each(|p| *p = 0.0);
            report.l_init = 0.0;
        }
        SdfForm::Absolute => {
            let init = InitConfig { steps: profile.init_steps, ..Default::default() };
            let target =
                InitTarget { sdf: &prior_sdf, positions: &prior_unit, triangles: &body.triangles, lo: glo, hi: ghi };
            let map = |points: &[Vec3]| points.iter().flat_map(|&p| domain.x(p)).collect();
            // L_init's own optimiser at the rates the L_init bench converges with in a few hundred steps (the
            // paper's 1e-3 needs thousands); the stage's Adam starts fresh after it.
            let mut init_opt = Adam::for_field(&field, 2e-2, 2e-3, 0.0);
            report.l_init = fit_init_with(&mut field, &mut init_opt, &target, &init, map)?.last_mse;
        }
    }
    let opt = Adam::for_field(&field, profile.table_lr, profile.mlp_lr, profile.weight_decay);
    let mut field = Psi::new(field, opt, backend)?;
    field.reserve(state.active.len())?;
    report.timings.push(("L_init", t.elapsed()));

    let deadline = started + profile.time_budget;
    // TeCH's virtual cameras for L_SDS, in the body's unit space.
    let (blo, bhi) = input.fit.posed_vertices[..nb]
        .iter()
        .fold((Vec3::INFINITY, Vec3::NEG_INFINITY), |(l, h), p| (l.min(*p), h.max(*p)));
    let head = body.bone_index("Head").map_or(bhi - Vec3::Y * 0.1, |b| input.fit.joints()[b]);
    let mut sampler = CameraSampler::new(0.5 * (blo + bhi), head, 1.0 / frame_unit.scale, profile.render_height, 0x5d5);
    let mut ws = MtWorkspace::default();
    let mut mt_grads = MtGrads::default();
    let mut mark = vec![u32::MAX; state.grid.vertices.len()];
    let total = profile.t_coarse + profile.t_fine;
    let mut phase_start = Instant::now();
    let steps_started = Instant::now();
    // The setup before the steps takes about a tenth of the stage at the booth profile.
    const SETUP_SHARE: f32 = 0.1;
    crate::progress::report(input.progress, crate::progress::Stage::Geometry, SETUP_SHARE);
    let mut step = 0;
    let mut cache: Option<Evaluated> = None;
    let (mut band, mut x_band): (Vec<u32>, Vec<f32>) = (Vec::new(), Vec::new());
    while step < total {
        if step == profile.t_coarse {
            report.timings.push(("optimise coarse", phase_start.elapsed()));
            let t = Instant::now();
            // Subdivide the surface tets; new vertices ask the field (and the prior) like the old ones.
            let ev = evaluate(&mut field, &state, profile.sdf_form);
            let sub = subdivide_surface_tets(&state.grid, &ev.sdf, |points| {
                // New midpoints: the field's value on top of the prior, as for every other vertex.
                let base = prior_at(points);
                let x: Vec<f32> = points.iter().flat_map(|&p| domain.x(p)).collect();
                let raw = field.forward(&x);
                let no = field.outputs();
                base.iter()
                    .enumerate()
                    .map(|(i, &b)| match profile.sdf_form {
                        SdfForm::Residual => b + raw[i * no],
                        SdfForm::Absolute => raw[i * no],
                    })
                    .collect()
            })?;
            let s_prior = prior_at(&sub.grid.vertices);
            report.fine_grid_tets = sub.grid.tets.len();
            state = grid_state(sub.grid, s_prior, domain, profile.band_inside, 0.25 * h);
            field.reserve(state.active.len())?;
            mark = vec![u32::MAX; state.grid.vertices.len()];
            report.timings.push(("subdivide", t.elapsed()));
            phase_start = Instant::now();
        }
        if Instant::now() > deadline {
            report.stopped_by_time = true;
            break;
        }
        let by_steps = step as f32 / total as f32;
        let by_time = steps_started.elapsed().as_secs_f32()
            / deadline.saturating_duration_since(steps_started).as_secs_f32().max(1e-3);
        crate::progress::report(
            input.progress,
            crate::progress::Stage::Geometry,
            SETUP_SHARE + (1.0 - SETUP_SHARE) * by_steps.max(by_time),
        );
        let clock = Instant::now();
        let refresh = cache.is_none() || step % FULL_EVALUATION_EVERY == 0 || step == profile.t_coarse;
        if refresh {
            let full = evaluate(&mut field, &state, profile.sdf_form);
            report.field_points[0] += state.active.len() as u64;
            let width = BAND_HALF_EDGES * state.offset_bound;
            band = (0..state.active.len() as u32)
                .filter(|&k| full.sdf[state.active[k as usize] as usize].abs() < width)
                .collect();
            x_band = band.iter().flat_map(|&k| state.x_active[3 * k as usize..3 * k as usize + 3].to_vec()).collect();
            cache = Some(full);
        } else if let Some(ev) = cache.as_mut() {
            evaluate_band(&mut field, &state, profile.sdf_form, ev, &band, &x_band);
            report.field_points[0] += band.len() as u64;
        }
        let ev = cache.as_ref().expect("evaluated above");
        report.step_seconds[0] += clock.elapsed().as_secs_f64();
        let clock = Instant::now();
        let mesh = marching_tets_with(&state.grid, &ev.sdf, Some(&ev.offsets), &mut ws)?;
        report.step_seconds[1] += clock.elapsed().as_secs_f64();
        if mesh.is_empty() {
            return Err(Error::Invalid(format!("geometry stage: the surface vanished at step {step}")));
        }
        let clock = Instant::now();
        let losses = step_losses(
            profile,
            &view,
            &frame_unit,
            &mesh.positions,
            &mesh.triangles,
            step,
            input.signals,
            true,
            Some((&mut *guidance, &mut sampler)),
            gpu,
        )?;
        report.step_seconds[2] += clock.elapsed().as_secs_f64();
        let clock = Instant::now();
        if step == 0 {
            report.start = losses.terms;
        }
        report.end = losses.terms;
        marching_tets_backward(&state.grid, &ev.sdf, Some(&ev.offsets), &mesh, &losses.d_positions, &mut mt_grads)?;
        let d_sdf = &mut mt_grads.d_sdf;
        for &b in &state.boundary {
            d_sdf[b as usize] = 0.0;
        }
        // Only the vertices of crossing edges have a gradient: run Ψ_g's backward on those alone.
        let no = field.outputs();
        let position_of = &state.active_index;
        let mut subset: Vec<u32> = Vec::new();
        for &[a, b] in &mesh.vertex_edges {
            for v in [a, b] {
                if mark[v as usize] != step as u32 && position_of[v as usize] != usize::MAX {
                    mark[v as usize] = step as u32;
                    subset.push(v);
                }
            }
        }
        let x_sub: Vec<f32> = subset
            .iter()
            .flat_map(|&v| state.x_active[3 * position_of[v as usize]..3 * position_of[v as usize] + 3].to_vec())
            .collect();
        let d_off = mt_grads.d_offsets.as_ref();
        let mut d_out = vec![0.0f32; subset.len() * no];
        for (k, &v) in subset.iter().enumerate() {
            let v = v as usize;
            let raw = &ev.raw[position_of[v] * no..(position_of[v] + 1) * no];
            d_out[k * no] = mt_grads.d_sdf[v];
            if profile.sdf_form == SdfForm::Residual {
                d_out[k * no] += 2.0 * profile.lambda_prior * raw[0] / subset.len() as f32;
            }
            if no >= 4 {
                let g = d_off.map_or(Vec3::ZERO, |d| d[v]);
                for c in 0..3 {
                    let th = raw[1 + c].tanh();
                    d_out[k * no + 1 + c] = g[c] * state.offset_bound * (1.0 - th * th);
                }
            }
        }
        // Reset the MT gradients (only the crossing edges' vertices were written) for the next step.
        for &[a, b] in &mesh.vertex_edges {
            mt_grads.d_sdf[a as usize] = 0.0;
            mt_grads.d_sdf[b as usize] = 0.0;
            if let Some(d) = mt_grads.d_offsets.as_mut() {
                d[a as usize] = Vec3::ZERO;
                d[b as usize] = Vec3::ZERO;
            }
        }
        report.field_points[1] += subset.len() as u64;
        if !subset.is_empty() {
            field.train(&x_sub, &d_out)?;
        }
        report.step_seconds[3] += clock.elapsed().as_secs_f64();
        step += 1;
        if step <= profile.t_coarse {
            report.steps_coarse = step;
        } else {
            report.steps_fine = step - profile.t_coarse;
        }
    }
    report
        .timings
        .push((if step > profile.t_coarse { "optimise fine" } else { "optimise coarse" }, phase_start.elapsed()));

    // Extraction.
    let t = Instant::now();
    let ev = evaluate(&mut field, &state, profile.sdf_form);
    let mesh = marching_tets_with(&state.grid, &ev.sdf, Some(&ev.offsets), &mut ws)?;
    let final_terms = step_losses(
        profile,
        &view,
        &frame_unit,
        &mesh.positions,
        &mesh.triangles,
        step,
        input.signals,
        false,
        None,
        gpu,
    )?;
    report.end = final_terms.terms;
    let metres: Vec<Vec3> = mesh.positions.iter().map(|&u| frame_unit.to_metres(u)).collect();
    let (mut positions, triangles) =
        extract::clean_surface(&metres, &mesh.triangles, profile.max_triangles, profile.surface_smoothing)?;
    if profile.face_from_body {
        report.face_vertices =
            extract::face_from_body(&mut positions, &triangles, &input.fit.posed_vertices[..nb], &skin, &face)?;
    }
    report.triangles = triangles.len();
    report.timings.push(("extract", t.elapsed()));
    Ok(ClothedGeometry { positions, triangles, hanging: prior.hanging, report })
}
