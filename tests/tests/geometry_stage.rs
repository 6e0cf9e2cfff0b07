//! TeCH's geometry stage end to end on simulated guests (the `ci` profile): a skirt the naked body cannot explain
//! is recovered, the surface is one closed 2-manifold, the rigged avatar keeps its edges through every clip frame,
//! the GLB validates, and bad input gives a clear error or the body-prior fallback, never a torn mesh.

use lifelike_core::body::BodyModel;
use lifelike_core::body_prior::BodyPriorInput;
use lifelike_core::dmtet::Topology;
use lifelike_core::eval::{MIN_SAMPLES, Surface, surface_distances};
use lifelike_core::frame::FrameSource;
use lifelike_core::geometry::prior::clothed_prior;
use lifelike_core::geometry::{GeometryInput, GeometryProfile, Signals, reconstruct_geometry};
use lifelike_core::matte::PersonMask;
use lifelike_core::person::PersonModels;
use lifelike_core::pipeline::{AvatarKind, Reconstruction, StageOptions, reconstruct};
use lifelike_core::texture::{Lighting, TextureProfile};
use lifelike_sim::{BoothConfig, CameraModel, SimulatedBooth, Wardrobe};
use lifelike_tests::validate_glb;
use std::sync::OnceLock;

fn body() -> &'static BodyModel {
    static MODEL: OnceLock<BodyModel> = OnceLock::new();
    MODEL.get_or_init(|| BodyModel::load_default().expect("shipped body asset loads"))
}

fn models() -> &'static PersonModels {
    static MODELS: OnceLock<PersonModels> = OnceLock::new();
    MODELS.get_or_init(|| PersonModels::load_default().expect("person models load (run `cargo xtask setup`)"))
}

fn booth(seed: u64, wardrobe: Wardrobe) -> SimulatedBooth {
    let mut config = BoothConfig::new(seed, CameraModel::Webcam720p);
    config.resolution = Some((640, 360));
    config.texture_size = 256;
    config.wardrobe = Some(wardrobe);
    SimulatedBooth::new(body(), config)
}

fn run(booth: &mut SimulatedBooth, geometry: Option<GeometryProfile>) -> Reconstruction {
    run_reporting(booth, geometry, None)
}

type ProgressFn = std::sync::Arc<dyn Fn(lifelike_core::progress::Stage, f32) + Send + Sync>;

fn run_reporting(
    booth: &mut SimulatedBooth,
    geometry: Option<GeometryProfile>,
    progress: Option<ProgressFn>,
) -> Reconstruction {
    let plate = booth.clean_plate().unwrap();
    let frame = booth.grab().unwrap();
    let camera = frame.intrinsics.camera(booth.camera().world_to_camera);
    let input = BodyPriorInput {
        photo: &frame.rgb,
        clean_plate: Some(&plate.rgb),
        depth: frame.depth.as_ref(),
        camera,
        texture_size: 256,
    };
    reconstruct(
        models(),
        body(),
        &input,
        &StageOptions {
            geometry,
            signals: Signals::default(),
            texture: TextureProfile::named("ci"),
            lighting: Lighting::Estimated,
            backend: lifelike_core::geometry::backend::BackendChoice::Cpu,
            progress,
        },
    )
    .unwrap()
}

fn chamfer_cm(gt: &lifelike_core::mesh::SkinnedMesh, positions: &[glam::Vec3], triangles: &[[u32; 3]]) -> f32 {
    let g = Surface::new("truth", &gt.positions, &gt.triangles).unwrap();
    let p = Surface::new("prediction", positions, triangles).unwrap();
    100.0 * surface_distances(&g, &p, MIN_SAMPLES, 1).unwrap().chamfer
}

#[test]
fn a_skirt_the_body_cannot_explain_is_recovered_as_one_closed_surface_and_rigged_without_tearing() {
    let mut booth = booth(102, Wardrobe::Skirt);
    let told = std::sync::Arc::new(std::sync::Mutex::new(Vec::new()));
    let sink = told.clone();
    let progress: ProgressFn = std::sync::Arc::new(move |stage, f| sink.lock().unwrap().push((stage, f)));
    let run = run_reporting(&mut booth, GeometryProfile::named("ci"), Some(progress));
    assert_eq!(run.kind, AvatarKind::Clothed, "{}", run.kind);
    // Progress: the stages in their order, each one's fraction never going back, the steps reported one by one.
    {
        use lifelike_core::progress::Stage;
        let told = told.lock().unwrap();
        let order = [Stage::BodyFit, Stage::Geometry, Stage::Texture];
        let rank = |s: Stage| order.iter().position(|&o| o == s).unwrap();
        for w in told.windows(2) {
            let ((s0, f0), (s1, f1)) = (w[0], w[1]);
            assert!(rank(s0) < rank(s1) || (s0 == s1 && f1 >= f0), "{w:?}");
        }
        assert!(told.iter().all(|&(_, f)| (0.0..=1.0).contains(&f)));
        let geometry: Vec<f32> = told.iter().filter(|t| t.0 == Stage::Geometry).map(|t| t.1).collect();
        let steps = run.clothed.as_ref().map_or(0, |c| c.report.steps_coarse + c.report.steps_fine);
        assert!(geometry.len() > steps, "{} reports for {steps} steps", geometry.len());
        assert!(*geometry.last().unwrap() > 0.9, "the last step reported {:?}", geometry.last());
        assert!(told.iter().any(|t| t.0 == Stage::Texture) && told.last().unwrap().0 == Stage::Texture);
    }
    let clothed = run.clothed.as_ref().unwrap();
    let report = &clothed.report;
    println!(
        "ci skirt: {} + {} steps, {} triangles, L_sil {:.5} -> {:.5}, IoU {:.3} -> {:.3}, {:?}",
        report.steps_coarse,
        report.steps_fine,
        report.triangles,
        report.start.l_sil,
        report.end.l_sil,
        report.start.mask_iou,
        report.end.mask_iou,
        report.timings
    );
    // The optimisation did its job in the input view: the silhouette loss fell and the outline matches.
    assert!(report.end.l_sil < 0.5 * report.start.l_sil, "L_sil {} -> {}", report.start.l_sil, report.end.l_sil);
    assert!(report.end.mask_iou >= 0.95, "input-view IoU {}", report.end.mask_iou);

    // One closed, 2-manifold surface of bounded size.
    assert!(Topology::of(&clothed.triangles).is_closed_manifold());
    assert!((5_000..=60_000).contains(&clothed.triangles.len()), "{} triangles", clothed.triangles.len());

    // Closer to the truth than the naked fitted body it started from. The ci grid (4.2 cm cubes, 90 steps) and
    // the single front view bound what it reaches: measured 2.17 cm against the naked body's 4.10 cm on this
    // guest since the prior hangs the skirt from the hips round both legs (2.54 with two thickened legs, 3.85
    // before the fit stood the guest at the right distance). Since the simulator's left elbow stopped bending
    // backwards (both forearms now flex forwards, as people's do), this guest is a different pose: measured
    // 2.49 cm against the naked body's 3.88, the forearms' flexion being what one front view does not show.
    // The limit is that with a 10% margin.
    let truth = booth.ground_truth();
    let ours = chamfer_cm(truth.mesh, &clothed.positions, &clothed.triangles);
    let fitted = &run.prior.fit.posed_vertices[..body().body_vertex_count];
    let naked = chamfer_cm(truth.mesh, fitted, &body().triangles);
    println!("Chamfer: geometry stage {ours:.2} cm, fitted body {naked:.2} cm");
    assert!(ours < naked, "the clothed surface ({ours:.2} cm) must beat the naked body ({naked:.2} cm)");
    assert!(ours <= 2.75, "Chamfer {ours:.2} cm");

    // Every frame of every clip keeps the edges near their rest length: the transferred weights are smooth, so
    // nothing tears between the legs or at the armpits. Measured as the share of edges (3 mm and longer; marching
    // tets leaves sub-millimetre slivers whose ratio means nothing) stretched or squashed past 2x, against the
    // same figure of the body-prior avatar (the artist-made body's own skinning) in the same clips.
    let (ours, ours_worst) = stretch(&run.avatar);
    let (body_share, body_worst) = stretch(&run.prior.avatar);
    println!(
        "edges past 2x over all clip frames: clothed {:.4}% (worst {ours_worst:.1}x), body prior {:.4}% (worst {body_worst:.1}x)",
        100.0 * ours,
        100.0 * body_share
    );
    // Measured 0.19% against the body's 0.056% with the earlier fit, 0.22% against 0.031% with today's (the
    // procedural walk strains the crotch of both; the fitted shape moves the body's own share, the skirt's stays
    // near 0.2%); 0.28% once the skirt was one solid round both legs, 0.22% with the hips carrying half of it
    // off the legs. The bound: 8x the body's share, and never more than 0.3%.
    assert!(
        ours <= (8.0 * body_share).min(0.003),
        "{:.3}% of the clothed avatar's edge-frames stretch past 2x (body prior {:.3}%)",
        100.0 * ours,
        100.0 * body_share
    );

    // The GLB a guest takes home validates.
    let path = std::env::temp_dir().join(format!("lifelike-geometry-{}.glb", std::process::id()));
    std::fs::write(&path, run.avatar.to_glb("clothed").unwrap()).unwrap();
    let v = validate_glb(&path).unwrap();
    assert!(v.errors == 0 && v.warnings == 0, "{v}");
}

#[test]
fn a_hanging_garment_is_found_under_skirts_dresses_and_coats_with_its_hem_and_depth_and_not_under_trousers() {
    // The prior's hanging garment stands in for two thickened legs only where the mask joins the legs below
    // the crotch. Its hem is the lowest joined row taken at the garment's front; the simulator's hem is the
    // skirt tube's lowest ring. Measured 1.7-2.7 cm low (the matte's segmentation, upsampled from its model's
    // input, joins the legs for two or three rows under the hem; at 640x360 a row is about 0.8 cm at the guest).
    // Tolerance 4 cm: that bias and one more row each side.
    // Seeds 110-111's coats end 6 cm below the crotch with no step out from the legs (their hems hug the thighs):
    // nothing hangs there to find. Seeds 115-116's loose trousers join the mask 13-15 cm below the crotch, as a
    // skirt's does; their outline has no hem step.
    for (seed, wardrobe, hangs) in [
        (102, Wardrobe::Skirt, true),
        (103, Wardrobe::Dress, true),
        (311, Wardrobe::Skirt, true),
        (107, Wardrobe::Coat, true),
        (112, Wardrobe::Coat, true),
        (114, Wardrobe::Coat, true),
        (110, Wardrobe::Coat, false),
        (104, Wardrobe::LooseTrousers, false),
        (115, Wardrobe::LooseTrousers, false),
        (116, Wardrobe::LooseTrousers, false),
        (117, Wardrobe::LooseTrousers, false),
        (105, Wardrobe::Fitted, false),
    ] {
        let mut b = booth(seed, wardrobe);
        let r = run(&mut b, None);
        let prior = clothed_prior(body(), &r.prior.fit, b.camera(), &r.prior.mask, true);
        let truth = b.ground_truth();
        let subject = truth.subject.expect("a simulated guest");
        let truth_hem =
            subject.garments.iter().flat_map(|g| g.positions.iter().map(|p| p.y)).fold(f32::INFINITY, f32::min);
        let found = prior.hanging.as_ref().map(|g| g.hem_height());
        println!("seed {seed} {}: hem found {found:?}, truth {truth_hem:.3}", wardrobe.name());
        assert_eq!(found.is_some(), hangs, "seed {seed} {}: hanging garment {found:?}", wardrobe.name());
        if let Some(hem) = found {
            // A coat is open in front: the lowest joined row at the legs' midline is its back panel's hem, which
            // from a camera above the hem reads high taken at the front's depth, by the coat's depth (0.43 m)
            // times the camera's downward slope there (about 0.1): measured 3.0-4.7 cm high.
            let hem_tolerance = if wardrobe == Wardrobe::Coat { 0.06 } else { 0.04 };
            assert!((hem - truth_hem).abs() <= hem_tolerance, "seed {seed}: hem at {hem:.3} m, truth {truth_hem:.3} m");
            // The legs under it are skin: the garment's solid, not the legs, carries the thickness.
            let garment = prior.hanging.as_ref().unwrap();
            let thighs_inside = (0..body().body_vertex_count)
                .filter(|&v| body().bones[body().dominant_bone(v)].name.contains("UpLeg"))
                .filter(|&v| garment.signed_distance(r.prior.fit.posed_vertices[v]) < 0.0)
                .collect::<Vec<_>>();
            assert!(!thighs_inside.is_empty() && thighs_inside.iter().all(|&v| prior.thickness[v] == 0.0));
            // Its depth, which the camera does not see: the truth's extent away from the camera half-way down.
            let y = 0.5 * (garment.top_height() + hem);
            let away = garment.away();
            let (lo, hi) = subject
                .garments
                .iter()
                .flat_map(|g| g.positions.iter())
                .filter(|p| (p.y - y).abs() < 0.015)
                .fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), p| (lo.min(p.dot(away)), hi.max(p.dot(away))));
            let (half_width, half_depth) = garment.half_extents_at(y).unwrap();
            println!(
                "seed {seed}: half-way down, depth {:.3} m, truth {:.3} m (width {:.3} m)",
                2.0 * half_depth,
                hi - lo,
                2.0 * half_width
            );
            // Measured within 0.9 cm; before the garment hung from the pelvis's deepest points with its ease
            // all round it read 4-11 cm shallow (the side views' lost pixels). Tolerance 3 cm: the measured
            // miss, the ease's two mask rows (about 1 cm each here) and a centimetre more.
            assert!(
                (2.0 * half_depth - (hi - lo)).abs() <= 0.03,
                "seed {seed}: depth {:.3} m, truth {:.3} m",
                2.0 * half_depth,
                hi - lo
            );
        }
    }
}

#[test]
fn bad_input_gives_a_clear_error_or_the_body_prior_never_a_torn_mesh() {
    let mut b = booth(101, Wardrobe::Fitted);
    let prior_run = run(&mut b, None);
    assert!(matches!(prior_run.kind, AvatarKind::BodyPrior { .. }));
    let fit = &prior_run.prior.fit;
    let camera = *b.camera();
    let profile = GeometryProfile::ci();

    // A degenerate mask (a single row): refused before any work.
    let mut mask = PersonMask {
        width: camera.width,
        height: camera.height,
        inside: vec![false; prior_run.prior.mask.inside.len()],
    };
    for x in 100..200 {
        mask.inside[(180 * camera.width + x) as usize] = true;
    }
    let input = GeometryInput {
        body: body(),
        fit,
        camera,
        mask: &mask,
        depth: None,
        normal_cue: None,
        signals: Signals::default(),
        progress: None,
    };
    let err = reconstruct_geometry(&input, &profile).unwrap_err().to_string();
    assert!(err.contains("mask is empty or degenerate"), "{err}");

    // A fit that failed (non-finite vertices): refused.
    let mut broken = clone_fit(fit);
    broken.posed_vertices[5].x = f32::NAN;
    let input = GeometryInput { fit: &broken, mask: &prior_run.prior.mask, ..input };
    let err = reconstruct_geometry(&input, &profile).unwrap_err().to_string();
    assert!(err.contains("no finite posed body"), "{err}");

    // A guest partly outside the frame (the camera turned away so the mask touches the border): the stage runs
    // or falls back; whatever it writes is closed and validates.
    let mut cut = booth(103, Wardrobe::Fitted);
    let run = match run_with_mask_cut(&mut cut) {
        Ok(run) => run,
        Err(e) => {
            // Refusing is fine too, as long as it says why.
            assert!(!e.is_empty());
            println!("guest cut by the frame: refused ({e})");
            return;
        }
    };
    if let Some(g) = &run.clothed {
        assert!(Topology::of(&g.triangles).is_closed_manifold());
    }
    let path = std::env::temp_dir().join(format!("lifelike-geometry-cut-{}.glb", std::process::id()));
    std::fs::write(&path, run.avatar.to_glb("cut").unwrap()).unwrap();
    let v = validate_glb(&path).unwrap();
    assert!(v.errors == 0 && v.warnings == 0, "{v}");
    println!("guest cut by the frame: {}", run.kind);
}

/// Share of edge-frames (edges of 3 mm and more, every frame of every clip) past 2x or 1/2 of the rest length,
/// and the worst ratio.
fn stretch(avatar: &lifelike_core::avatar::Avatar) -> (f64, f32) {
    let rest = &avatar.mesh.positions;
    let edges: Vec<[u32; 2]> = lifelike_core::topology::EdgeTable::of(&avatar.mesh.triangles)
        .edges
        .into_iter()
        .filter(|&[a, b]| rest[a as usize].distance(rest[b as usize]) >= 0.003)
        .collect();
    let (mut past, mut total, mut worst) = (0usize, 0usize, 1.0f32);
    // walk_forward is the walk moved along the floor (the same rotations, the root translated): the same edge
    // lengths, so it is counted once, as the walk, and does not double the walk's weight in the share.
    let clip = |name: &str| avatar.clips.iter().find(|c| c.name == name).expect("the standard clips");
    let (walk, forward) = (clip("walk"), clip("walk_forward"));
    assert!(walk.poses.iter().zip(&forward.poses).all(|(a, b)| a.rotations == b.rotations));
    for clip in avatar.clips.iter().filter(|c| c.name != "walk_forward") {
        for pose in &clip.poses {
            let posed = avatar.posed_mesh(body(), pose);
            for &[a, b] in &edges {
                let r = rest[a as usize].distance(rest[b as usize]);
                let l = posed.positions[a as usize].distance(posed.positions[b as usize]);
                let ratio = (l / r).max(r / l.max(1e-9));
                worst = worst.max(ratio);
                past += (ratio > 2.0) as usize;
                total += 1;
            }
        }
    }
    (past as f64 / total.max(1) as f64, worst)
}

fn clone_fit(f: &lifelike_core::fit::FitResult) -> lifelike_core::fit::FitResult {
    lifelike_core::fit::FitResult {
        params: f.params,
        pose: f.pose.clone(),
        bind_vertices: f.bind_vertices.clone(),
        skeleton: f.skeleton.clone(),
        posed_vertices: f.posed_vertices.clone(),
        initial_cost: f.initial_cost,
        final_cost: f.final_cost,
        iterations: f.iterations,
    }
}

/// The guest's photo with the bottom quarter cropped off, so the legs leave the frame.
fn run_with_mask_cut(booth: &mut SimulatedBooth) -> Result<Reconstruction, String> {
    let plate = booth.clean_plate().unwrap();
    let frame = booth.grab().unwrap();
    let mut camera = frame.intrinsics.camera(booth.camera().world_to_camera);
    let (w, h) = frame.rgb.dimensions();
    let cut = h / 4;
    let crop = |img: &image::RgbImage| image::imageops::crop_imm(img, 0, 0, w, h - cut).to_image();
    let (photo, plate_rgb) = (crop(&frame.rgb), crop(&plate.rgb));
    camera.height = h - cut;
    let input = BodyPriorInput { photo: &photo, clean_plate: Some(&plate_rgb), depth: None, camera, texture_size: 256 };
    reconstruct(
        models(),
        body(),
        &input,
        &StageOptions {
            geometry: GeometryProfile::named("ci"),
            signals: Signals::default(),
            texture: TextureProfile::named("ci"),
            lighting: Lighting::Estimated,
            backend: lifelike_core::geometry::backend::BackendChoice::Cpu,
            progress: None,
        },
    )
    .map_err(|e| e.to_string())
}

/// A fitted guest's booth and its body-prior reconstruction.
fn fitted_guest(seed: u64) -> (SimulatedBooth, Reconstruction) {
    let mut b = booth(seed, Wardrobe::Fitted);
    let r = run(&mut b, None);
    (b, r)
}

/// The geometry stage's input from a body-prior run in that booth (mask only, no depth).
fn input_of<'a>(b: &SimulatedBooth, r: &'a Reconstruction) -> GeometryInput<'a> {
    GeometryInput {
        body: body(),
        fit: &r.prior.fit,
        camera: *b.camera(),
        mask: &r.prior.mask,
        depth: None,
        normal_cue: None,
        signals: Signals::default(),
        progress: None,
    }
}

/// A guidance that records what it is asked and answers with a fixed multiple of (image - 1/2).
struct Recording {
    calls: usize,
    words: std::collections::BTreeSet<&'static str>,
    faces: usize,
    push: f32,
}

impl lifelike_core::guidance::Guidance for Recording {
    fn name(&self) -> &str {
        "recording"
    }
    fn is_active(&self) -> bool {
        true
    }
    fn sds_gradient(
        &mut self,
        image: &[f32],
        view: &lifelike_core::guidance::SampledView,
        normals: bool,
        _step: usize,
    ) -> Option<Vec<f32>> {
        assert!(normals, "the geometry stage asks about normal renders");
        self.calls += 1;
        self.words.insert(view.view_word());
        self.faces += view.face as usize;
        Some(image.iter().map(|v| self.push * (v - 0.5)).collect())
    }
}

#[test]
fn a_guidance_is_asked_at_every_step_from_the_papers_cameras_and_its_gradient_reaches_the_surface() {
    let (b, prior_run) = fitted_guest(101);
    let input = input_of(&b, &prior_run);
    let profile = GeometryProfile { t_coarse: 12, t_fine: 0, lambda_sds: 1.0, ..GeometryProfile::ci() };
    let mut silent = Recording { calls: 0, words: Default::default(), faces: 0, push: 0.0 };
    let quiet = lifelike_core::geometry::reconstruct_geometry_guided(&input, &profile, &mut silent).unwrap();
    let none = reconstruct_geometry(&input, &profile).unwrap();
    assert_eq!(silent.calls, 12, "one L_SDS view per step");
    assert!(silent.faces > 0 && silent.faces < 12, "body and face cameras ({} face)", silent.faces);
    assert_eq!(quiet.positions, none.positions, "a zero L_SDS gradient changes nothing");
    let mut pushing = Recording { calls: 0, words: Default::default(), faces: 0, push: 50.0 };
    let pushed = lifelike_core::geometry::reconstruct_geometry_guided(&input, &profile, &mut pushing).unwrap();
    assert_ne!(pushed.positions, none.positions, "a non-zero L_SDS gradient moves the surface");
    println!("views asked: {:?}, {} face cameras", pushing.words, pushing.faces);
}

#[test]
fn the_paper_profile_runs_end_to_end_on_a_shortened_schedule() {
    let (b, prior_run) = fitted_guest(101);
    let input = input_of(&b, &prior_run);
    // The appendix's grid (5e-8 tets), field (16 levels to 1024, 2^19 entries), weights and Ψ_g fitted by L_init;
    // only the step counts are cut (5000 + 5000 take hours here).
    let profile = GeometryProfile { t_coarse: 3, t_fine: 2, init_steps: 150, ..GeometryProfile::paper() };
    let g = reconstruct_geometry(&input, &profile).unwrap();
    let r = &g.report;
    println!(
        "paper profile: grid {} tets, fine {} tets, L_init {:.2e}, {} + {} steps, {} triangles, {:?}",
        r.grid_tets, r.fine_grid_tets, r.l_init, r.steps_coarse, r.steps_fine, r.triangles, r.timings
    );
    assert!(r.grid_tets > 2_000_000, "the paper's grid: {} tets", r.grid_tets);
    assert_eq!((r.steps_coarse, r.steps_fine), (3, 2));
    // L_init brings Ψ_g to the prior's SDF: an RMS within 1 cm (6e-3 unit-normalised) after 150 steps.
    assert!(r.l_init.sqrt() < 6e-3, "L_init RMS {} unit", r.l_init.sqrt());
    assert!(Topology::of(&g.triangles).is_closed_manifold());
}

#[test]
fn the_face_is_taken_from_the_fitted_body_and_what_stands_off_it_stays() {
    use lifelike_core::geometry::extract::face_from_body;
    use lifelike_core::geometry::prior::face_weights;
    let body = body();
    let n = body.body_vertex_count;
    let rest = &body.template[..n];
    let face = face_weights(body);
    // The face is the front of the head below the brow: the nose and the eyes in it, the crown and the ears not.
    let k = body.keypoints(&body.template);
    let nearest = |p: glam::Vec3| (0..n).min_by(|&a, &b| rest[a].distance(p).total_cmp(&rest[b].distance(p))).unwrap();
    assert_eq!(face[nearest(k[0])], 1.0, "nose");
    assert_eq!(face[nearest(k[1])], 1.0, "left eye");
    assert_eq!(face[nearest(k[3])], 0.0, "left ear");
    let crown = (0..n).max_by(|&a, &b| rest[a].y.total_cmp(&rest[b].y)).unwrap();
    assert_eq!(face[crown], 0.0, "crown");
    // A stand-in for the stage's surface: the body pushed out by 2 cm with seeded ripples of up to 5 mm, and the
    // left half of the face under a hood 8 cm off it.
    let normals = lifelike_core::mesh::vertex_normals(rest, &body.triangles);
    let mut rng = lifelike_core::rng::SplitMix64::new(7);
    let hooded = |v: usize| face[v] > 0.0 && rest[v].x > 0.02;
    let surface: Vec<glam::Vec3> = (0..n)
        .map(|v| {
            let off = if hooded(v) { 0.08 } else { 0.02 + 0.005 * (2.0 * rng.next_f32() - 1.0) };
            rest[v] + normals[v] * off
        })
        .collect();
    let mut restored = surface.clone();
    // The face's outer skin: the restoration projects onto it only, so the mouth's inside (its vertices pushed
    // into the mouth here, where no stage surface ever is) is not expected back on the body.
    let outer = lifelike_core::geometry::prior::outer_skin_triangles(body, &face);
    let outer_skin: Vec<[u32; 3]> = outer.iter().map(|&t| body.triangles[t]).collect();
    let moved = face_from_body(&mut restored, &body.triangles, rest, &outer_skin, &face).unwrap();
    let index = lifelike_core::eval::SurfaceIndex::build(&Surface::new("body", rest, &body.triangles).unwrap());
    let mut inside_mouth = vec![false; n];
    for t in (0..body.triangles.len()).filter(|t| outer.binary_search(t).is_err()) {
        body.triangles[t].iter().for_each(|&v| inside_mouth[v as usize] = true);
    }
    let full: Vec<usize> =
        (0..n).filter(|&v| face[v] == 1.0 && !hooded(v) && rest[v].x < -0.01 && !inside_mouth[v]).collect();
    assert!(full.len() > 200, "{} full-face vertices", full.len());
    let worst = full.iter().map(|&v| index.closest(restored[v]).distance).fold(0.0f32, f32::max);
    // Within a millimetre: the blend weight is read where a vertex starts, 2 cm out, where near the face's border
    // it is a few percent short of 1 (the rest of the 2 cm stays).
    assert!(worst < 1e-3, "a face vertex is {worst} m off the body after the restoration");
    // Off the face nothing moves: the head's back, the hands; under the hood neither.
    let head_bone = |v: usize| body.bones[body.dominant_bone(v)].name.ends_with("Head");
    for v in 0..n {
        if (!head_bone(v) && !body.bones[body.dominant_bone(v)].name.ends_with("Neck")) || rest[v].z < k[3].z - 0.03 {
            assert_eq!(restored[v], surface[v], "vertex {v} off the face moved");
        }
        // (The hood is 8 cm off its own vertex; the nose may come nearer than the 5 cm the face reaches.)
        if hooded(v) && index.closest(surface[v]).distance > 0.05 {
            assert_eq!(restored[v], surface[v], "vertex {v} under the hood moved");
        }
    }
    // At least the full face moved, and nothing without a face weight (the hood's side and the blend included).
    let on_face = (0..n).filter(|&v| face[v] > 0.0).count();
    assert!(
        moved >= full.len() && moved <= on_face,
        "{moved} moved: {} full-face vertices, {on_face} on the face",
        full.len()
    );
}

#[test]
fn a_few_steps_on_wgpu_agree_with_the_cpu() {
    use lifelike_core::geometry::backend::{Backend, BackendChoice};
    use lifelike_core::geometry::reconstruct_geometry_on;
    use lifelike_core::guidance::NoGuidance;
    let (b, prior_run) = fitted_guest(101);
    let input = input_of(&b, &prior_run);
    // Coarse steps, the subdivision (the device's batch grows with the fine grid) and fine steps.
    let profile = GeometryProfile { t_coarse: 4, t_fine: 2, ..GeometryProfile::ci() };
    let gpu = Backend::open(BackendChoice::Wgpu)
        .unwrap_or_else(|e| panic!("the wgpu stage test needs an adapter (lavapipe: `cargo xtask setup`): {e}"));
    assert!(matches!(Backend::open(BackendChoice::Cpu), Ok(Backend::Cpu)));
    // Auto takes a hardware adapter and never a software one (lavapipe here, in CI).
    let software = gpu.gpu().is_some_and(|ctx| ctx.is_software());
    let auto = Backend::open(BackendChoice::Auto).unwrap();
    assert_eq!(matches!(auto, Backend::Cpu), software, "auto chose {} with {} present", auto.name(), gpu.name());
    let on_cpu = reconstruct_geometry_on(&input, &profile, &mut NoGuidance, &Backend::Cpu).unwrap();
    let on_gpu = reconstruct_geometry_on(&input, &profile, &mut NoGuidance, &gpu).unwrap();
    let (c, g) = (&on_cpu.report, &on_gpu.report);
    assert!(g.backend.starts_with("wgpu: "), "{}", g.backend);
    assert_eq!((g.steps_coarse, g.steps_fine), (4, 2));
    assert_eq!(g.fine_grid_tets, c.fine_grid_tets, "the same surface tets were subdivided");
    // Step 0 renders the same mesh (Ψ_g starts at zero): only the shader's rounding at pixel centres on an edge
    // differs, a few of the ~60k outline-weighted pixels.
    let rel = |a: f32, b: f32| (a - b).abs() / a.abs().max(1e-12);
    assert!(rel(c.start.l_sil, g.start.l_sil) < 1e-3, "L_sil at step 0: cpu {} wgpu {}", c.start.l_sil, g.start.l_sil);
    assert_eq!(c.start.l_lap, g.start.l_lap, "the mesh terms run on the CPU in both");
    // After six Adam steps: the device sums hash-table gradients in a varying order, and Adam's first steps move a
    // parameter by about its learning rate whatever its gradient's size, so entries whose gradient is rounding
    // noise step either way; on lavapipe the two runs end 2e-4 mm apart, 1e-6 apart in L_sil.
    assert!(rel(c.end.l_sil, g.end.l_sil) < 0.02, "L_sil at the end: cpu {} wgpu {}", c.end.l_sil, g.end.l_sil);
    let apart_mm = |a: &lifelike_core::geometry::ClothedGeometry, b: &lifelike_core::geometry::ClothedGeometry| {
        let a = Surface::new("a", &a.positions, &a.triangles).unwrap();
        let b = Surface::new("b", &b.positions, &b.triangles).unwrap();
        1000.0 * surface_distances(&a, &b, MIN_SAMPLES, 1).unwrap().chamfer
    };
    let unmoved = GeometryProfile { t_coarse: 0, t_fine: 0, ..GeometryProfile::ci() };
    let start = reconstruct_geometry_on(&input, &unmoved, &mut NoGuidance, &Backend::Cpu).unwrap();
    let (between, moved) = (apart_mm(&on_cpu, &on_gpu), apart_mm(&on_cpu, &start));
    println!(
        "cpu vs wgpu after 4 + 2 steps: L_sil {:.6e} / {:.6e}, mask IoU {:.4} / {:.4}, surfaces {between:.5} mm apart \
         (the CPU's {moved:.3} mm from the unoptimised coarse surface); {:.2} / {:.2} steps/s on {} / {}",
        c.end.l_sil,
        g.end.l_sil,
        c.end.mask_iou,
        g.end.mask_iou,
        c.steps_per_second(),
        g.steps_per_second(),
        c.backend,
        g.backend
    );
    // A tenth of a millimetre: 1/70 of the ci grid's cell, far below what the eval resolves.
    assert!(between < 0.1, "the two backends' surfaces are {between:.3} mm apart");
}

#[test]
fn the_outer_skin_closes_the_mouth_and_eye_pockets_and_keeps_every_triangle_off_the_face() {
    // The body's mesh runs on behind the lips into the mouth (and behind the eyes): as a surface it is closed, so
    // that pocket is outside, and the prior's SDF dipped into it (the stage's mouth and chin sank in by 7 cm).
    // Sampled on a 5 mm grid behind the face, the outer skin says inside at the pocket's points and wherever the
    // full body does.
    use lifelike_core::dmtet::sdf::MeshSdf;
    use lifelike_core::geometry::prior::{face_weights, outer_skin_triangles};
    let body = body();
    let face = face_weights(body);
    let outer = outer_skin_triangles(body, &face);
    let off_face = |t: usize| body.triangles[t].iter().all(|&v| face[v as usize] == 0.0);
    assert!((0..body.triangles.len()).filter(|&t| off_face(t)).all(|t| outer.binary_search(&t).is_ok()));
    let skin: Vec<[u32; 3]> = outer.iter().map(|&t| body.triangles[t]).collect();
    let full = MeshSdf::new(&body.template, &body.triangles).unwrap();
    let outer = MeshSdf::new(&body.template, &skin).unwrap();
    let nose = body.keypoints(&body.template)[0];
    let mut points = Vec::new();
    for x in -6..=6 {
        for y in -16..=8 {
            for z in 3..=20 {
                points.push(nose + 0.005 * glam::Vec3::new(x as f32, y as f32, -z as f32));
            }
        }
    }
    let (a, b) = (full.signed_distances(&points), outer.signed_distances(&points));
    let pocket = a.iter().zip(&b).filter(|(a, b)| **a > 0.0 && **b < 0.0).count();
    let opened = a.iter().zip(&b).filter(|(a, b)| **a < 0.0 && **b > 0.0).count();
    println!("{} points: pocket closed {pocket}, opened {opened}", points.len());
    assert!(pocket > 100, "the full body's mouth pocket: {pocket} points");
    assert_eq!(opened, 0);
    // Inside the mouth, 3.5 cm under the nose tip and 4.5 cm behind it, and 6 cm behind the upper lip.
    for p in [glam::Vec3::new(0.0, -0.035, -0.045), glam::Vec3::new(0.0, -0.025, -0.06)] {
        let p = nose + p;
        assert!(full.signed_distance(p) > 0.0 && outer.signed_distance(p) < 0.0, "at {p:?}");
    }
}

#[test]
fn a_surface_posed_with_an_arm_twisted_half_a_turn_unposes_near_the_body() {
    // A guest cut by the frame was fitted with both upper arms twisted about half a turn against the chest (the
    // twist leaves the silhouette as it is). At the armpit a vertex's blend of the arm's and the chest's skinning
    // matrices is then near singular (determinant 3e-5), and inverting it threw vertices 20 m away; the atlas's
    // flood fill over their triangles ran for minutes. Here the fitted body itself, so twisted, is rigged as a
    // clothed surface: every vertex un-poses to within 15 cm of the bind body's box (an arm's vertex un-posed
    // with its heaviest bone alone lands on that bone's own rest place, inside the box).
    use lifelike_core::body::skin_vertices;
    use lifelike_core::geometry::extract::clothed_avatar;
    let (_, r) = fitted_guest(101);
    let mut fit = clone_fit(&r.prior.fit);
    for arm in ["mixamorig:LeftArm", "mixamorig:RightArm"] {
        let bone = body().bone_index(arm).expect("the body's arms");
        let along = fit.skeleton.direction(&fit.pose, bone);
        fit.skeleton.rotate_in_world(
            &mut fit.pose,
            bone,
            glam::Quat::from_axis_angle(along, 0.97 * std::f32::consts::PI),
        );
    }
    fit.posed_vertices = skin_vertices(body(), &fit.bind_vertices, &fit.skeleton.skinning_matrices(&fit.pose));
    let nb = body().body_vertex_count;
    let positions = &fit.posed_vertices[..nb];
    let rigged = clothed_avatar(body(), &fit, positions, &body().triangles, None, r.prior.texture.albedo.clone())
        .expect("a twisted arm un-poses");
    let (lo, hi) = fit.bind_vertices[..nb]
        .iter()
        .fold((glam::Vec3::INFINITY, glam::Vec3::NEG_INFINITY), |(lo, hi), &p| (lo.min(p), hi.max(p)));
    let outside = rigged
        .avatar
        .mesh
        .positions
        .iter()
        .map(|&p| (lo - p).max(p - hi).max(glam::Vec3::ZERO).length())
        .fold(0.0f32, f32::max);
    println!("an arm twisted half a turn: furthest un-posed vertex {:.3} m outside the bind body", outside);
    assert!(outside < 0.15, "{outside} m");
}
