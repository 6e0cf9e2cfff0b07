//! The evaluation bench (`lifelike eval`, `cargo xtask eval`): subjects with ground truth are photographed in the
//! simulated booth (front camera, clean backdrop, optional depth), reconstructed with a profile, and scored the
//! way TeCH's Table 1 scores (ICON's evaluator: same camera frame, no ICP): Chamfer and P2S in cm, normal error
//! over 4 views, PSNR / SSIM / FLIP over the same 4 colour views. Baselines are scored in the same run.
//! Writes `results.json`, `results.md` and per-subject images into the run folder.

pub mod photos;
mod score;
pub mod subjects;

use lifelike_core::baseline::visual_hull;
use lifelike_core::body::BodyModel;
use lifelike_core::body_prior::BodyPriorInput;
use lifelike_core::frame::FrameSource;
use lifelike_core::geometry::backend::BackendChoice;
use lifelike_core::geometry::{GeometryProfile, Signals};
use lifelike_core::guidance::Guidance;
use lifelike_core::guidance::bundle::DiffusionBundle;
use lifelike_core::guidance::prompt::SUBJECT_TOKEN;
use lifelike_core::guidance::sds::{Sds, SdsConfig};
use lifelike_core::image::LinearImage;
use lifelike_core::mesh::{SeamSplit, SkinnedMesh};
use lifelike_core::person::PersonModels;
use lifelike_core::pipeline::{StageOptions, reconstruct, reconstruct_guided};
use lifelike_core::texture::{Lighting, TextureProfile};
use lifelike_sim::{BoothConfig, CameraModel, SimulatedBooth};
use serde_json::json;
use std::path::{Path, PathBuf};
use std::time::Instant;
pub use subjects::{FileSubject, SubjectSpec, load_mesh_file, load_subject_file, subject_set};

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LightingChoice {
    Known,
    Estimated,
    AsIs,
}

/// How hard the reconstruction works.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Profile {
    /// The booth's own settings: the camera's full resolution, 1024^2 texture.
    Booth,
    /// Quarter-size frames and a 512^2 texture: for the tests.
    Small,
}

impl Profile {
    pub fn name(self) -> &'static str {
        match self {
            Profile::Booth => "booth",
            Profile::Small => "small",
        }
    }
}

#[derive(Clone, Debug)]
pub struct EvalOptions {
    pub subjects: Vec<SubjectSpec>,
    pub profile: Profile,
    pub camera: CameraModel,
    pub out_dir: PathBuf,
    /// Label of the run in its outputs (the set's name, say).
    pub label: String,
    /// The geometry stage's profile for the pipeline row (None: the body prior).
    pub geometry: Option<GeometryProfile>,
    pub signals: Signals,
    /// The texture stage's profile on the clothed surface (None: the body's projected texture).
    pub texture: Option<TextureProfile>,
    /// The light the texture stage de-lights with: the simulated booth's own (`known`), estimated from the photo,
    /// or none.
    pub lighting: LightingChoice,
    /// A diffusion model bundle: TeCH's score distillation (prompt "a sks person") in the stages whose profile
    /// weights it; its steps and time per step are reported per subject.
    pub diffusion: Option<PathBuf>,
    /// Where the geometry stage's steps run.
    pub backend: BackendChoice,
    /// Booths per subject: the first is the subject's own seed's, each further one another backdrop, camera
    /// placement, light and sensor noise for the same guest; the table then adds means and standard deviations.
    pub seeds: usize,
}

#[derive(Clone, Debug, PartialEq)]
pub struct Scores {
    pub chamfer_cm: f32,
    pub p2s_cm: f32,
    pub normal: f32,
    pub psnr_db: f32,
    pub ssim: f32,
    pub flip: f32,
    /// PSNR of the unlit albedo render in the input camera (what the camera saw), over the person.
    pub input_psnr_db: f32,
    /// The paper's protocol (ICON's evaluator): the normal error over 4 orthographic views, and PSNR / SSIM over
    /// the whole 4 colour views, background included (ours above are over the person only).
    pub normal_orthographic: f32,
    pub psnr_whole_db: f32,
    pub ssim_whole: f32,
}

#[derive(Clone, Debug)]
pub struct SubjectResult {
    pub name: String,
    /// Which of the subject's booths (0: its own seed's; see [`EvalOptions::seeds`]).
    pub booth: usize,
    /// Why the subject could not be scored (its file unreadable, its reconstruction failed); the run goes on.
    pub error: Option<String>,
    /// The fitted body's joints against the subject's own skeleton (the simulator's, or a file's named rig).
    pub fit: Option<FitScore>,
    /// Garment kind of the subject ("fitted", "skirt", ..., "file").
    pub kind: String,
    /// (method, scores) for the pipeline and the baselines.
    pub methods: Vec<(String, Scores)>,
    /// Wall time of each reconstruction stage, milliseconds.
    pub stages_ms: Vec<(String, f64)>,
    /// Score-distillation steps taken for this subject and their mean time, milliseconds (0 without a bundle).
    pub sds_steps: usize,
    pub sds_step_ms: f64,
    /// The intake's person mask against the true coverage: IoU, person pixels lost, backdrop pixels taken.
    pub mask_iou: f32,
    pub mask_missed_px: usize,
    pub mask_extra_px: usize,
}

impl SubjectResult {
    /// The row of a subject that could not be scored.
    fn failed(spec: &SubjectSpec, booth: usize, error: String) -> SubjectResult {
        SubjectResult {
            name: spec.name(),
            booth,
            error: Some(error),
            fit: None,
            kind: spec.garment_kind().into(),
            methods: Vec::new(),
            stages_ms: Vec::new(),
            sds_steps: 0,
            sds_step_ms: 0.0,
            mask_iou: 0.0,
            mask_missed_px: 0,
            mask_extra_px: 0,
        }
    }

    /// The subject's folder in the run: its name, with the booth's number after the first.
    pub fn dir_name(&self) -> String {
        booth_dir_name(&self.name, self.booth)
    }

    /// The subject's name, with the booth's number after the first.
    pub fn label(&self) -> String {
        if self.booth == 0 { self.name.clone() } else { format!("{} (booth {})", self.name, self.booth) }
    }
}

fn booth_dir_name(name: &str, booth: usize) -> String {
    if booth == 0 { name.to_string() } else { format!("{name}-booth{booth}") }
}

/// The booth seed of a subject's `booth`-th booth: None for the first (the subject's own seed's booth, so that a
/// one-booth run scores as it always has), then fixed mixes of the subject's seed.
pub fn booth_seed(subject_seed: u64, booth: usize) -> Option<u64> {
    (booth > 0).then(|| subject_seed ^ (booth as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15))
}

/// The fit against a skeleton of the subject's own.
#[derive(Clone, Debug, PartialEq)]
pub struct FitScore {
    /// Mean distance of the fitted joints from the subject's joints of the same name (fingers left out: one photo
    /// hardly shows them), cm.
    pub joint_error_cm: f32,
    /// How many joints were matched by name.
    pub joints: usize,
    /// Each matched joint's error, by the subject's bone name (prefix dropped), cm, in the body's bone order.
    pub per_joint_cm: Vec<(String, f32)>,
    /// The fitted hips' left-to-right axis against the subject's, about the vertical, degrees (0 when the
    /// subject's skeleton names no legs).
    pub turn_error_deg: f32,
}

/// The fitted joints (`fitted`, in the body's bone order) against `rig` (joints by bone name), over the scored
/// joints both have; None when none match (a file without a Mixamo-named rig).
pub fn fit_against_rig(body: &BodyModel, fitted: &[glam::Vec3], rig: &[(String, glam::Vec3)]) -> Option<FitScore> {
    let find = |name: &str| rig.iter().find(|(n, _)| n == name).map(|(_, p)| *p);
    let per_joint_cm: Vec<(String, f32)> = crate::demo::scored_joints(body)
        .into_iter()
        .filter_map(|b| {
            let name = subjects::bare_bone_name(&body.bones[b].name);
            Some((name.to_string(), 100.0 * fitted[b].distance(find(name)?)))
        })
        .collect();
    if per_joint_cm.is_empty() {
        return None;
    }
    let joint_error_cm = per_joint_cm.iter().map(|(_, e)| e).sum::<f32>() / per_joint_cm.len() as f32;
    let bone =
        |name: &str| body.bones.iter().position(|b| subjects::bare_bone_name(&b.name) == name).map(|b| fitted[b]);
    let yaw = |v: glam::Vec3| v.z.atan2(v.x);
    let turn_error_deg = match (bone("LeftUpLeg"), bone("RightUpLeg"), find("LeftUpLeg"), find("RightUpLeg")) {
        (Some(fl), Some(fr), Some(tl), Some(tr)) => {
            let d = yaw(fl - fr) - yaw(tl - tr);
            // Wrapped to (-180, 180].
            (d.sin().atan2(d.cos())).to_degrees()
        }
        _ => 0.0,
    };
    Some(FitScore { joint_error_cm, joints: per_joint_cm.len(), per_joint_cm, turn_error_deg })
}

/// The `n` worst joints of one fit, "name cm, ...".
fn worst_joints(fit: &FitScore, n: usize) -> String {
    let mut joints: Vec<&(String, f32)> = fit.per_joint_cm.iter().collect();
    joints.sort_by(|a, b| b.1.total_cmp(&a.1));
    joints.iter().take(n).map(|(name, e)| format!("{name} {e:.1} cm")).collect::<Vec<_>>().join(", ")
}

/// The fit's error joint by joint over every scored subject: mean and worst (with whose), worst joints first, so
/// that what the fit gets wrong (shins, a turned hip, an arm's depth) reads at a glance.
fn per_joint_table(fits: &[(String, &FitScore)]) -> String {
    let mut joints: Vec<(&str, Vec<(&str, f32)>)> = Vec::new();
    for (label, fit) in fits {
        for (name, error) in &fit.per_joint_cm {
            match joints.iter_mut().find(|(n, _)| n == name) {
                Some((_, errors)) => errors.push((label, *error)),
                None => joints.push((name, vec![(label, *error)])),
            }
        }
    }
    let mean = |errors: &[(&str, f32)]| errors.iter().map(|(_, e)| e).sum::<f32>() / errors.len() as f32;
    joints.sort_by(|a, b| mean(&b.1).total_cmp(&mean(&a.1)));
    let mut md = String::from(
        "\n#### Per joint, over these subjects (worst first)\n\n| joint | subjects | mean cm | worst cm | worst subject |\n|---|---|---|---|---|\n",
    );
    for (name, errors) in &joints {
        let (worst_label, worst) =
            errors.iter().copied().max_by(|a, b| a.1.total_cmp(&b.1)).expect("a joint is listed with an error");
        md.push_str(&format!("| {name} | {} | {:.2} | {worst:.2} | {worst_label} |\n", errors.len(), mean(errors)));
    }
    md
}

/// What every subject of a run shares.
struct Shared {
    body: BodyModel,
    models: PersonModels,
    split: SeamSplit,
    sds: Option<Sds>,
}

pub struct EvalRun {
    pub subjects: Vec<SubjectResult>,
    pub peak_rss_mb: f64,
    pub total_s: f64,
    pub json: PathBuf,
    pub markdown: PathBuf,
    pub table: String,
}

/// Peak resident set size of this process so far (Linux), megabytes.
pub fn peak_rss_mb() -> f64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines().find(|l| l.starts_with("VmHWM:")).and_then(|l| l.split_whitespace().nth(1)?.parse::<f64>().ok())
        })
        .map_or(0.0, |kb| kb / 1024.0)
}

fn write(path: &Path, bytes: &[u8]) -> Result<(), String> {
    crate::storage::write_atomically(path, bytes).map_err(|e| format!("cannot write {}: {e}", path.display()))
}

fn save_png(path: &Path, image: &LinearImage) -> Result<(), String> {
    write(path, &image.encode_png().map_err(|e| e.to_string())?)
}

struct MaskScore {
    iou: f32,
    /// Pixels of the person the mask left out, and of the backdrop it took in.
    missed: usize,
    extra: usize,
    /// White: person in both; red: person lost; blue: backdrop taken; black: backdrop in both.
    map: LinearImage,
}

/// The intake's person mask against the simulator's true coverage: the silhouette every stage fits to.
fn score_person_mask(mask: &lifelike_core::matte::PersonMask, truth: &[bool]) -> MaskScore {
    use glam::Vec3;
    let mut map = LinearImage::new(mask.width, mask.height, Vec3::ZERO);
    let (mut missed, mut extra) = (0, 0);
    for (i, (&m, &t)) in mask.inside.iter().zip(truth).enumerate() {
        map.pixels[i] = match (m, t) {
            (true, true) => Vec3::ONE,
            (false, true) => {
                missed += 1;
                Vec3::new(1.0, 0.0, 0.0)
            }
            (true, false) => {
                extra += 1;
                Vec3::new(0.0, 0.2, 1.0)
            }
            (false, false) => Vec3::ZERO,
        };
    }
    MaskScore { iou: mask.iou(truth), missed, extra, map }
}

pub fn run(options: &EvalOptions) -> Result<EvalRun, String> {
    let started = Instant::now();
    // The bundle is verified before any work (a wrong one is refused with nothing written).
    let sds = match &options.diffusion {
        Some(dir) => {
            let bundle = DiffusionBundle::load(dir).map_err(|e| format!("--diffusion: {e}"))?;
            Some(Sds::new(bundle, SdsConfig::paper(format!("a {SUBJECT_TOKEN} person"))))
        }
        None => None,
    };
    let body = BodyModel::load_default().map_err(|e| format!("cannot load the body model: {e}"))?;
    let models = PersonModels::load_default().map_err(|e| format!("cannot load the person models: {e}"))?;
    std::fs::create_dir_all(&options.out_dir)
        .map_err(|e| format!("cannot create {}: {e}", options.out_dir.display()))?;
    let split = SeamSplit::of(&body);
    let mut shared = Shared { body, models, split, sds };
    let mut results = Vec::new();
    for spec in &options.subjects {
        for booth in 0..options.seeds.max(1) {
            let result = evaluate(options, spec, booth, &mut shared).unwrap_or_else(|e| {
                eprintln!("{}: not scored: {e}", booth_dir_name(&spec.name(), booth));
                SubjectResult::failed(spec, booth, e)
            });
            results.push(result);
        }
    }
    let peak = peak_rss_mb();
    let total_s = started.elapsed().as_secs_f64();
    let (json_text, table) = report(options, &results, peak, total_s);
    let (json, markdown) = (options.out_dir.join("results.json"), options.out_dir.join("results.md"));
    write(&json, json_text.as_bytes())?;
    write(&markdown, table.as_bytes())?;
    Ok(EvalRun { subjects: results, peak_rss_mb: peak, total_s, json, markdown, table })
}

/// Photographs one subject in one of its booths, reconstructs it and scores every method.
fn evaluate(
    options: &EvalOptions,
    spec: &SubjectSpec,
    booth_number: usize,
    shared: &mut Shared,
) -> Result<SubjectResult, String> {
    let Shared { body, models, split, sds } = shared;
    let (body, models, split) = (&*body, &*models, &*split);
    let name = spec.name();
    let label = booth_dir_name(&name, booth_number);
    let dir = options.out_dir.join(&label);
    std::fs::create_dir_all(&dir).map_err(|e| format!("cannot create {}: {e}", dir.display()))?;
    let subject_seed = match spec {
        SubjectSpec::Sim(seed) | SubjectSpec::SimWearing(seed, _) => *seed,
        SubjectSpec::File(path) => subjects::file_seed(path),
    };
    let mut config = BoothConfig::new(subject_seed, options.camera);
    config.booth_seed = booth_seed(subject_seed, booth_number);
    if options.profile == Profile::Small {
        let (w, h) = if options.camera == CameraModel::OakD1080p { (960, 540) } else { (640, 360) };
        config.resolution = Some((w, h));
        config.texture_size = 512;
    }
    let texture_size = config.texture_size;
    // The subject's own skeleton, by bone name: the simulator's, or a file's rig.
    let mut rig_joints: Vec<(String, glam::Vec3)> = Vec::new();
    let mut booth = match spec {
        SubjectSpec::Sim(_) => SimulatedBooth::new(body, config),
        SubjectSpec::SimWearing(_, wardrobe) => {
            config.wardrobe = Some(*wardrobe);
            SimulatedBooth::new(body, config)
        }
        SubjectSpec::File(path) => {
            let file = load_subject_file(path)?;
            if file.turned_deg != 0.0 {
                eprintln!("{label}: turned {:.0} degrees about the vertical to face the camera", file.turned_deg);
            }
            rig_joints = file.joints;
            SimulatedBooth::with_guest_mesh(config, file.mesh, file.albedo)
        }
    };
    let plate = booth.clean_plate().map_err(|e| e.to_string())?;
    let frame = booth.grab().map_err(|e| e.to_string())?;
    let camera = frame.intrinsics.camera(booth.camera().world_to_camera);
    let input = BodyPriorInput {
        photo: &frame.rgb,
        clean_plate: Some(&plate.rgb),
        depth: frame.depth.as_ref(),
        camera,
        texture_size,
    };
    let t = Instant::now();
    let stages = StageOptions {
        geometry: options.geometry.clone(),
        signals: options.signals,
        texture: options.texture.clone(),
        lighting: match options.lighting {
            LightingChoice::Known => Lighting::Known(booth.light()),
            LightingChoice::Estimated => Lighting::Estimated,
            LightingChoice::AsIs => Lighting::AsIs,
        },
        backend: options.backend,
        progress: None,
    };
    let sds_before = sds.as_ref().map_or(0, |g| g.step_times.len());
    let run = match sds.as_mut() {
        Some(g) => reconstruct_guided(models, body, &input, &stages, g),
        None => reconstruct(models, body, &input, &stages),
    }
    .map_err(|e| format!("{label}: {e}"))?;
    let (sds_steps, sds_step_ms) = sds.as_ref().map_or((0, 0.0), |g| {
        let steps = &g.step_times[sds_before..];
        (steps.len(), steps.iter().map(|d| d.as_secs_f64() * 1e3).sum::<f64>() / steps.len().max(1) as f64)
    });
    if let Some(g) = &sds {
        eprintln!(
            "  guidance {} with \"{}\": {sds_steps} SDS steps, {sds_step_ms:.1} ms each{}",
            g.name(),
            g.config.prompt,
            g.last_error.as_ref().map(|e| format!(" (a step failed: {e})")).unwrap_or_default()
        );
    }
    let total_ms = t.elapsed().as_secs_f64() * 1e3;
    let mut stages_ms: Vec<(String, f64)> =
        run.timings.iter().map(|(s, d)| (s.to_string(), d.as_secs_f64() * 1e3)).collect();
    stages_ms.push(("total".into(), total_ms));
    let prior = &run.prior;
    eprintln!("{label}: {} in {:.1} s", run.kind, total_ms / 1e3);
    let mask_score = score_person_mask(&prior.mask, booth.ground_truth().mask);
    eprintln!(
        "  person mask: IoU {:.4} against the truth, {} px of the person lost, {} px of backdrop taken",
        mask_score.iou, mask_score.missed, mask_score.extra
    );
    save_png(&dir.join("mask.png"), &mask_score.map)?;
    if let Some(g) = &run.clothed {
        let r = &g.report;
        eprintln!(
            "  {}: grid {} verts / {} tets (fine {}), steps {}+{} ({:.1}/s: field {:.1} s, MT {:.1} s, render+losses {:.1} s, backward {:.1} s), {} triangles, {} gap px; L_sil {:.4} -> {:.4}, L_depth {:.5} -> {:.5}, IoU {:.3} -> {:.3}; {:?}",
            r.backend,
            r.grid_vertices,
            r.grid_tets,
            r.fine_grid_tets,
            r.steps_coarse,
            r.steps_fine,
            r.steps_per_second(),
            r.step_seconds[0],
            r.step_seconds[1],
            r.step_seconds[2],
            r.step_seconds[3],
            r.triangles,
            r.gap_pixels,
            r.start.l_sil,
            r.end.l_sil,
            r.start.l_depth,
            r.end.l_depth,
            r.start.mask_iou,
            r.end.mask_iou,
            r.timings.iter().map(|(n, d)| format!("{n} {:.2}s", d.as_secs_f64())).collect::<Vec<_>>()
        );
    }
    if let Some(t) = &run.texture {
        if let Some(l) = t.light {
            let truth = booth.light();
            eprintln!(
                "  light: direction {:.2?} ambient {:.2} diffuse {:.2} ({:.0} degrees from the booth's, which has ambient share {:.2})",
                l.direction.to_array(),
                l.ambient,
                l.diffuse,
                l.direction.dot(truth.direction).clamp(-1.0, 1.0).acos().to_degrees(),
                truth.ambient / (truth.ambient + truth.diffuse)
            );
        }
        eprintln!(
            "  texture: {} charts, {:.0} texels/m, {:.2}% of the area within stretch 2 (worst triangle {:.0}), {} trusted px ({} excluded by m_occ), {:.0}% of texels seen, {} steps, L_recon {:.4} -> {:.4}, L_CD {:.4} -> {:.4}; {:?}",
            t.charts,
            t.texels_per_metre,
            100.0 * t.area_within_stretch,
            t.worst_stretch,
            t.recon_pixels,
            t.occluded_pixels,
            100.0 * t.seen_fraction,
            t.steps,
            t.l_recon[0],
            t.l_recon[1],
            t.l_cd[0],
            t.l_cd[1],
            t.timings.iter().map(|(n, d)| format!("{n} {:.2}s", d.as_secs_f64())).collect::<Vec<_>>()
        );
    }

    // The methods, posed as in the photo, in the booth's world frame.
    let fitted = SkinnedMesh::from_body(body, split, &prior.fit.posed_vertices);
    let pipeline = match &run.clothed {
        Some(g) => {
            // The clothed surface as posed in the photo, with the avatar's UVs (the same vertices un-posed).
            let mut posed = run.avatar.mesh.clone();
            posed.positions = run.surface_vertex.iter().map(|&v| g.positions[v as usize]).collect();
            posed.normals = lifelike_core::mesh::vertex_normals_welded(&posed.positions, &posed.triangles);
            (posed, run.avatar.albedo.clone())
        }
        None => (fitted.clone(), prior.avatar.albedo.clone()),
    };
    // The same surface textured without de-lighting, to show what the booth light costs.
    let lit = match (&run.clothed, &options.texture, options.lighting) {
        (Some(g), Some(profile), LightingChoice::Known | LightingChoice::Estimated) => {
            let mut rigged = lifelike_core::geometry::extract::ClothedAvatar {
                avatar: run.avatar.clone(),
                surface_vertex: run.surface_vertex.clone(),
            };
            lifelike_core::pipeline::texture_clothed(
                body,
                &input,
                &prior.mask,
                g,
                &mut rigged,
                profile,
                Lighting::AsIs,
                options.geometry.as_ref().filter(|g| g.face_from_body).map(|_| prior.fit.posed_vertices.as_slice()),
            )
            .map_err(|e| format!("{label}: texture stage without de-lighting: {e}"))?;
            let mut posed = rigged.avatar.mesh.clone();
            posed.positions = rigged.surface_vertex.iter().map(|&v| g.positions[v as usize]).collect();
            posed.normals = lifelike_core::mesh::vertex_normals_welded(&posed.positions, &posed.triangles);
            Some((posed, rigged.avatar.albedo))
        }
        _ => None,
    };
    let body_prior = (fitted, prior.texture.albedo.clone());
    let photo = LinearImage::from_srgb8(&frame.rgb);
    let hull =
        visual_hull(&prior.mask, &camera, &prior.fit.posed_vertices[..body.body_vertex_count], &body.triangles, 2);
    let mut methods: Vec<(&str, (SkinnedMesh, LinearImage))> = vec![("pipeline", pipeline)];
    if let Some(lit) = lit {
        methods.push(("pipeline, lit albedo", lit));
    }
    methods.push(("body prior", body_prior));
    methods.push(("visual hull", (hull, photo.clone())));

    let truth = booth.ground_truth();
    if let Some(subject) = truth.subject {
        rig_joints =
            body.bones.iter().map(|b| subjects::bare_bone_name(&b.name).to_string()).zip(subject.joints()).collect();
    }
    let fit_score = fit_against_rig(body, &prior.fit.joints(), &rig_joints);
    if let Some(f) = &fit_score {
        eprintln!(
            "  fit: mean joint error {:.2} cm over {} joints, turn error {:+.1} degrees; worst joints {}",
            f.joint_error_cm,
            f.joints,
            f.turn_error_deg,
            worst_joints(f, 3)
        );
    }
    // Both meshes in the booth frame, for re-scoring with any other tool.
    let static_glb = |mesh: &SkinnedMesh, albedo: &LinearImage, name: &str| -> Result<Vec<u8>, String> {
        lifelike_core::export::glb::static_mesh_glb(name, mesh, albedo).map_err(|e| e.to_string())
    };
    write(&dir.join("ground_truth.glb"), &static_glb(truth.mesh, truth.albedo, "ground truth")?)?;
    write(&dir.join("pipeline.glb"), &static_glb(&methods[0].1.0, &methods[0].1.1, "pipeline")?)?;
    save_png(&dir.join("input.png"), &photo)?;
    let views = score::views(truth.mesh);
    let gt_colour = score::colour_views(truth.mesh, truth.albedo, &views);
    let gt_normals = score::normal_views(truth.mesh, &views)?;
    let views_orthographic = score::views_orthographic(truth.mesh);
    save_png(&dir.join("gt_colour.png"), &LinearImage::hstack(&gt_colour))?;
    save_png(&dir.join("gt_normals.png"), &LinearImage::hstack(&gt_normals))?;
    let input_view = [camera; 1];
    let gt_input = score::colour_views(truth.mesh, truth.albedo, &input_view);
    let mut scored = Vec::new();
    for (method, (mesh, albedo)) in &methods {
        let file = method.replace(' ', "_");
        let colour = score::colour_views(mesh, albedo, &views);
        let normals = score::normal_views(mesh, &views)?;
        let mut s = score::score(truth.mesh, mesh, &views, &gt_colour, &colour, &gt_normals, &normals)?;
        s.scores.normal_orthographic = score::normal_error_orthographic(truth.mesh, mesh, &views_orthographic)?;
        let input_colour = score::colour_views(mesh, albedo, &input_view);
        s.scores.input_psnr_db = score::input_view_psnr(truth.mesh, &camera, &gt_input[0], &input_colour[0])?;
        if *method == "pipeline" {
            // What the camera saw, the truth's albedo beside the pipeline's: where the input-view PSNR is lost.
            save_png(
                &dir.join("input_view.png"),
                &LinearImage::hstack(&[gt_input[0].clone(), input_colour[0].clone()]),
            )?;
            save_png(&dir.join("pipeline_closeups.png"), &LinearImage::hstack(&score::closeups(mesh, albedo)))?;
            save_png(&dir.join("gt_closeups.png"), &LinearImage::hstack(&score::closeups(truth.mesh, truth.albedo)))?;
        }
        save_png(&dir.join(format!("{file}_colour.png")), &LinearImage::hstack(&colour))?;
        save_png(&dir.join(format!("{file}_normals.png")), &LinearImage::hstack(&normals))?;
        save_png(&dir.join(format!("{file}_normal_error.png")), &LinearImage::hstack(&s.normal_error_maps))?;
        save_png(&dir.join(format!("{file}_flip.png")), &LinearImage::hstack(&s.flip_maps))?;
        scored.push((method.to_string(), s.scores));
    }
    Ok(SubjectResult {
        name,
        booth: booth_number,
        error: None,
        fit: fit_score,
        kind: spec.garment_kind().into(),
        methods: scored,
        stages_ms,
        sds_steps,
        sds_step_ms,
        mask_iou: mask_score.iou,
        mask_missed_px: mask_score.missed,
        mask_extra_px: mask_score.extra,
    })
}

/// The scores' fields with their names, in table order: one list for the means, the JSON and the tables.
const FIELDS: [(&str, fn(&Scores) -> f32, fn(&mut Scores) -> &mut f32); 10] = [
    ("chamfer_cm", |s| s.chamfer_cm, |s| &mut s.chamfer_cm),
    ("p2s_cm", |s| s.p2s_cm, |s| &mut s.p2s_cm),
    ("normal", |s| s.normal, |s| &mut s.normal),
    ("psnr_db", |s| s.psnr_db, |s| &mut s.psnr_db),
    ("ssim", |s| s.ssim, |s| &mut s.ssim),
    ("flip", |s| s.flip, |s| &mut s.flip),
    ("input_psnr_db", |s| s.input_psnr_db, |s| &mut s.input_psnr_db),
    ("normal_orthographic", |s| s.normal_orthographic, |s| &mut s.normal_orthographic),
    ("psnr_whole_db", |s| s.psnr_whole_db, |s| &mut s.psnr_whole_db),
    ("ssim_whole", |s| s.ssim_whole, |s| &mut s.ssim_whole),
];

impl Scores {
    fn zero() -> Scores {
        Scores {
            chamfer_cm: 0.0,
            p2s_cm: 0.0,
            normal: 0.0,
            psnr_db: 0.0,
            ssim: 0.0,
            flip: 0.0,
            input_psnr_db: 0.0,
            normal_orthographic: 0.0,
            psnr_whole_db: 0.0,
            ssim_whole: 0.0,
        }
    }
}

/// Mean scores of each method over the subjects that were scored.
pub fn means(results: &[SubjectResult]) -> Vec<(String, Scores)> {
    let scored: Vec<&SubjectResult> = results.iter().filter(|r| r.error.is_none()).collect();
    let Some(first) = scored.first() else { return Vec::new() };
    first
        .methods
        .iter()
        .map(|(method, _)| {
            let all: Vec<&Scores> =
                scored.iter().filter_map(|r| r.methods.iter().find(|m| &m.0 == method).map(|m| &m.1)).collect();
            let mut mean = Scores::zero();
            for (_, get, set) in FIELDS {
                *set(&mut mean) = all.iter().map(|s| get(s)).sum::<f32>() / all.len() as f32;
            }
            (method.clone(), mean)
        })
        .collect()
}

/// Mean and sample standard deviation of a few values (the deviation 0 for one value).
pub fn mean_and_sd(values: &[f32]) -> (f32, f32) {
    let n = values.len() as f32;
    let mean = values.iter().sum::<f32>() / n;
    let var = if values.len() > 1 { values.iter().map(|v| (v - mean).powi(2)).sum::<f32>() / (n - 1.0) } else { 0.0 };
    (mean, var.sqrt())
}

/// Across a subject's booths, per method: the mean and standard deviation of each score. For the whole set
/// (`subject` None) the spread is that of the set's means, booth by booth: how far the headline figures move
/// with the booth alone.
pub fn across_booths(results: &[SubjectResult], subject: Option<&str>) -> Vec<(String, Vec<(f32, f32)>)> {
    let booths = results.iter().map(|r| r.booth).max().map_or(0, |b| b + 1);
    let per_booth: Vec<Vec<(String, Scores)>> = (0..booths)
        .map(|b| {
            let group: Vec<SubjectResult> =
                results.iter().filter(|r| r.booth == b && subject.is_none_or(|name| r.name == name)).cloned().collect();
            means(&group)
        })
        .filter(|m| !m.is_empty())
        .collect();
    let Some(first) = per_booth.first() else { return Vec::new() };
    first
        .iter()
        .map(|(method, _)| {
            let stats = FIELDS
                .iter()
                .map(|(_, get, _)| {
                    let values: Vec<f32> =
                        per_booth.iter().filter_map(|m| m.iter().find(|x| &x.0 == method).map(|x| get(&x.1))).collect();
                    mean_and_sd(&values)
                })
                .collect();
            (method.clone(), stats)
        })
        .collect()
}

fn report(options: &EvalOptions, results: &[SubjectResult], peak_rss_mb: f64, total_s: f64) -> (String, String) {
    let scores_json = |s: &Scores| {
        serde_json::Value::Object(FIELDS.iter().map(|(name, get, _)| (name.to_string(), json!(get(s)))).collect())
    };
    let stats_json = |stats: &[(String, Vec<(f32, f32)>)]| {
        stats
            .iter()
            .map(|(m, v)| {
                json!({"method": m, "mean": serde_json::Value::Object(FIELDS.iter().zip(v).map(|((n, _, _), (mean, _))| (n.to_string(), json!(mean))).collect()),
                       "sd": serde_json::Value::Object(FIELDS.iter().zip(v).map(|((n, _, _), (_, sd))| (n.to_string(), json!(sd))).collect())})
            })
            .collect::<Vec<_>>()
    };
    let mean = means(results);
    let mut names: Vec<&str> = results.iter().map(|r| r.name.as_str()).collect();
    names.dedup();
    let booths = options.seeds.max(1);
    let doc = json!({
        "label": options.label,
        "profile": options.profile.name(),
        "camera": format!("{:?}", options.camera),
        "booths_per_subject": booths,
        "peak_rss_mb": peak_rss_mb,
        "total_s": total_s,
        "subjects": results.iter().map(|r| json!({
            "name": r.name,
            "booth": r.booth,
            "error": r.error,
            "fit": r.fit.as_ref().map(|f| json!({
                "joint_error_cm": f.joint_error_cm,
                "joints": f.joints,
                "turn_error_deg": f.turn_error_deg,
                "per_joint_cm": f.per_joint_cm.iter().map(|(n, e)| (n.clone(), json!(e))).collect::<serde_json::Map<_, _>>(),
            })),
            "sds": json!({"steps": r.sds_steps, "mean_step_ms": r.sds_step_ms}),
            "person_mask": json!({"iou": r.mask_iou, "missed_px": r.mask_missed_px, "extra_px": r.mask_extra_px}),
            "stages_ms": r.stages_ms.iter().map(|(s, ms)| json!({"stage": s, "ms": ms})).collect::<Vec<_>>(),
            "methods": r.methods.iter().map(|(m, s)| json!({"method": m, "scores": scores_json(s)})).collect::<Vec<_>>(),
        })).collect::<Vec<_>>(),
        "mean": mean.iter().map(|(m, s)| json!({"method": m, "scores": scores_json(s)})).collect::<Vec<_>>(),
        "across_booths": (booths > 1).then(|| json!({
            "set": stats_json(&across_booths(results, None)),
            "subjects": names.iter().map(|n| json!({"name": n, "methods": stats_json(&across_booths(results, Some(n)))})).collect::<Vec<_>>(),
        })),
    });
    let mut md = format!(
        "# Evaluation `{}`: profile {}, {:?}\n\nChamfer and P2S in cm (ICON protocol, same camera frame, no ICP); normal error over 4 views \
         at 512x512; PSNR (dB, foreground), SSIM (foreground box) and FLIP over the same 4 colour views of the unlit albedo; \
         input PSNR: the same in the input camera. Peak RSS {:.0} MB, total {:.1} s.\n\n| subject | method | Chamfer | P2S | Normal | PSNR | SSIM | FLIP | input PSNR | reconstruct s |\n|---|---|---|---|---|---|---|---|---|---|\n",
        options.label,
        options.profile.name(),
        options.camera,
        peak_rss_mb,
        total_s
    );
    let row = |md: &mut String, subject: &str, method: &str, s: &Scores, seconds: Option<f64>| {
        md.push_str(&format!(
            "| {subject} | {method} | {:.2} | {:.2} | {:.4} | {:.2} | {:.4} | {:.4} | {:.2} | {} |\n",
            s.chamfer_cm,
            s.p2s_cm,
            s.normal,
            s.psnr_db,
            s.ssim,
            s.flip,
            s.input_psnr_db,
            seconds.map_or(String::new(), |t| format!("{t:.2}"))
        ));
    };
    for r in results {
        if let Some(e) = &r.error {
            md.push_str(&format!("| {} | not scored: {} | | | | | | | | |\n", r.label(), e.replace('|', "/")));
        }
        let total = r.stages_ms.iter().find(|s| s.0 == "total").map(|s| s.1 / 1e3);
        for (m, s) in &r.methods {
            row(&mut md, &r.label(), m, s, if m == "pipeline" { total } else { None });
        }
    }
    for (m, s) in &mean {
        row(&mut md, "**mean**", m, s, None);
    }
    // Per garment kind, when the set has more than one.
    let mut kinds: Vec<&str> = results.iter().map(|r| r.kind.as_str()).collect();
    kinds.sort_unstable();
    kinds.dedup();
    if kinds.len() > 1 {
        md.push_str("\n### Per garment kind (means)\n\n| kind | method | Chamfer | P2S | Normal | PSNR | SSIM | FLIP | input PSNR | |\n|---|---|---|---|---|---|---|---|---|---|\n");
        for kind in kinds {
            let group: Vec<SubjectResult> = results.iter().filter(|r| r.kind == kind).cloned().collect();
            for (m, s) in &means(&group) {
                row(&mut md, &format!("{kind} ({})", group.len()), m, s, None);
            }
        }
    }
    let fits: Vec<(String, &FitScore)> = results.iter().filter_map(|r| Some((r.label(), r.fit.as_ref()?))).collect();
    if !fits.is_empty() {
        md.push_str(
            "\n### The fit against the subject's own skeleton\n\nMean distance of the fitted joints from the subject's \
             of the same name (the simulator's skeleton, or a file's Mixamo-named rig; fingers left out), and the turn \
             of the fitted hips about the vertical against the subject's.\n\n| subject | joints | joint error cm | turn error degrees |\n|---|---|---|---|\n",
        );
        for (label, f) in &fits {
            md.push_str(&format!("| {label} | {} | {:.2} | {:+.1} |\n", f.joints, f.joint_error_cm, f.turn_error_deg));
        }
        let n = fits.len() as f32;
        let worst = fits.iter().map(|(_, f)| f.joint_error_cm).fold(0.0f32, f32::max);
        md.push_str(&format!(
            "| **mean** (worst {worst:.2}) | | {:.2} | {:.1} (mean absolute) |\n",
            fits.iter().map(|(_, f)| f.joint_error_cm).sum::<f32>() / n,
            fits.iter().map(|(_, f)| f.turn_error_deg.abs()).sum::<f32>() / n
        ));
        md.push_str(&per_joint_table(&fits));
    }
    md.push_str(
        "\n### The paper's protocol (ICON's evaluator, as TeCH's Table 1)\n\nChamfer and P2S as above (the protocols \
         agree there); normal error over 4 orthographic views, background in the mean; PSNR and SSIM over the whole \
         4 colour views, black background included (ours above: over the person). LPIPS: no model configured.\n\n\
         | subject | method | Chamfer | P2S | Normal (ortho) | PSNR (whole) | SSIM (whole) |\n|---|---|---|---|---|---|---|\n",
    );
    let paper_row = |md: &mut String, subject: &str, method: &str, s: &Scores| {
        md.push_str(&format!(
            "| {subject} | {method} | {:.2} | {:.2} | {:.4} | {:.2} | {:.4} |\n",
            s.chamfer_cm, s.p2s_cm, s.normal_orthographic, s.psnr_whole_db, s.ssim_whole
        ));
    };
    for r in results {
        for (m, s) in &r.methods {
            paper_row(&mut md, &r.label(), m, s);
        }
    }
    for (m, s) in &mean {
        paper_row(&mut md, "**mean**", m, s);
    }
    if booths > 1 {
        md.push_str(&format!(
            "\n### Across {booths} booths per subject (mean ± sample standard deviation)\n\nEach subject photographed in \
             {booths} booths (backdrop, camera placement, light, sensor noise); the set's row: the spread of the set's \
             means booth by booth.\n\n| subject | method | Chamfer | sd/mean | Normal | PSNR | FLIP |\n|---|---|---|---|---|---|---|\n"
        ));
        let stat_row = |md: &mut String, subject: &str, method: &str, v: &[(f32, f32)]| {
            let pm = |k: usize, digits: usize| format!("{:.*} ± {:.*}", digits, v[k].0, digits, v[k].1);
            md.push_str(&format!(
                "| {subject} | {method} | {} | {:.1}% | {} | {} | {} |\n",
                pm(0, 2),
                100.0 * v[0].1 / v[0].0.max(f32::MIN_POSITIVE),
                pm(2, 4),
                pm(3, 2),
                pm(5, 4)
            ));
        };
        for name in &names {
            for (m, v) in across_booths(results, Some(name)) {
                stat_row(&mut md, name, &m, &v);
            }
        }
        for (m, v) in across_booths(results, None) {
            stat_row(&mut md, "**set**", &m, &v);
        }
    }
    (serde_json::to_string_pretty(&doc).expect("plain JSON"), md)
}
