//! The evaluation bench runs the `ci` set end to end with the small profile, plus one subject given as a GLB
//! file, and writes its JSON, Markdown and images.

use lifelike_appliance::eval::{EvalOptions, Profile, SubjectSpec, run, subject_set};
use lifelike_core::body::BodyModel;
use lifelike_sim::{BoothConfig, CameraModel, SimulatedBooth};

#[test]
fn the_ci_set_and_a_glb_subject_are_scored_with_the_papers_metrics() {
    let out = std::env::temp_dir().join(format!("lifelike-eval-{}", std::process::id()));
    // A subject from a file: the simulator's own ground truth exported as GLB (a static textured mesh).
    let body = BodyModel::load_default().unwrap();
    let mut config = BoothConfig::new(301, CameraModel::Webcam720p);
    config.texture_size = 256;
    let glb = out.join("file-subject.glb");
    std::fs::create_dir_all(&out).unwrap();
    std::fs::write(&glb, SimulatedBooth::new(&body, config).ground_truth_glb().unwrap()).unwrap();

    let mut subjects = subject_set("ci").unwrap();
    assert_eq!(subjects.len(), 2);
    subjects.push(SubjectSpec::File(glb));
    let options = EvalOptions {
        subjects,
        profile: Profile::Small,
        camera: CameraModel::Webcam720p,
        out_dir: out.join("run"),
        label: "ci".into(),
        geometry: lifelike_core::geometry::GeometryProfile::named("ci"),
        signals: lifelike_core::geometry::Signals::default(),
        texture: lifelike_core::texture::TextureProfile::named("ci"),
        lighting: lifelike_appliance::eval::LightingChoice::Known,
        diffusion: None,
        backend: lifelike_core::geometry::backend::BackendChoice::Cpu,
    };
    let run = run(&options).expect("the bench runs");
    println!("{}", run.table);
    assert_eq!(run.subjects.len(), 3);
    for subject in &run.subjects {
        let methods: Vec<&str> = subject.methods.iter().map(|m| m.0.as_str()).collect();
        // The lit-albedo row is the same clothed surface textured without de-lighting: there when the stage ran.
        assert!(
            methods == ["pipeline", "pipeline, lit albedo", "body prior", "visual hull"]
                || methods == ["pipeline", "body prior", "visual hull"],
            "{methods:?}"
        );
        for (method, s) in &subject.methods {
            for v in [s.chamfer_cm, s.p2s_cm, s.normal, s.psnr_db, s.ssim, s.flip] {
                assert!(v.is_finite(), "{} {method}: {s:?}", subject.name);
            }
            // A fitted guest wears 0.5-2 cm of clothes and up to 3 cm of hair over the body the fit recovers, and
            // the fit's joints are within a few cm: a method more than 4 cm off on average has gone wrong. The
            // skirt adds 5-9 cm of flare and 1-2 cm of ease round the thighs that the naked body misses: 6 cm.
            let limit = if subject.kind == "fitted" { 4.0 } else { 6.0 };
            assert!(s.chamfer_cm < limit, "{} {method}: Chamfer {} cm", subject.name, s.chamfer_cm);
            assert!((0.0..=12.0).contains(&s.normal) && (0.0..=1.0).contains(&s.ssim) && (0.0..=1.0).contains(&s.flip));
        }
        assert!(subject.stages_ms.iter().any(|(stage, _)| stage == "body fit"));
        // The bar: the geometry stage never scores worse than the body it started from.
        let chamfer = |m: &str| subject.methods.iter().find(|x| x.0 == m).unwrap().1.chamfer_cm;
        if subject.name.starts_with("sim-") {
            assert!(
                chamfer("pipeline") < chamfer("body prior"),
                "{}: pipeline {} cm vs body prior {} cm",
                subject.name,
                chamfer("pipeline"),
                chamfer("body prior")
            );
            // The texture stage's bar: the de-lit albedo on the clothed surface beats the visual hull's projected
            // photo in the 4 views and in the input view, and de-lighting helps in the input view.
            let score = |m: &str| subject.methods.iter().find(|x| x.0 == m).unwrap().1.clone();
            let (ours, lit, hull) = (score("pipeline"), score("pipeline, lit albedo"), score("visual hull"));
            println!(
                "{}: PSNR {:.2} (lit {:.2}, hull {:.2}), input PSNR {:.2} (lit {:.2}, hull {:.2})",
                subject.name,
                ours.psnr_db,
                lit.psnr_db,
                hull.psnr_db,
                ours.input_psnr_db,
                lit.input_psnr_db,
                hull.input_psnr_db
            );
            assert!(ours.psnr_db > hull.psnr_db && ours.input_psnr_db > hull.input_psnr_db, "{}", subject.name);
            assert!(ours.input_psnr_db > lit.input_psnr_db, "{}: de-lighting does not help", subject.name);
        }
        for image in [
            "input.png",
            "gt_colour.png",
            "gt_normals.png",
            "pipeline_colour.png",
            "pipeline_normals.png",
            "pipeline_normal_error.png",
            "pipeline_flip.png",
            "visual_hull_colour.png",
        ] {
            assert!(options.out_dir.join(&subject.name).join(image).exists(), "{} missing {image}", subject.name);
        }
    }
    let json: serde_json::Value = serde_json::from_slice(&std::fs::read(&run.json).unwrap()).unwrap();
    assert_eq!(json["subjects"].as_array().unwrap().len(), 3);
    assert!((3..=4).contains(&json["mean"].as_array().unwrap().len()));
    assert!(json["peak_rss_mb"].as_f64().unwrap() > 0.0);
    let markdown = std::fs::read_to_string(&run.markdown).unwrap();
    assert!(markdown.contains("| **mean** | visual hull |"));
}

/// With a diffusion bundle (the project's analytic-denoiser fixture) the bench runs TeCH's score distillation
/// where the profiles weight it (the ci texture stage) and reports its steps and time per step per subject; it
/// also scores the intake's person mask against the truth.
#[test]
fn with_a_diffusion_bundle_the_bench_reports_its_sds_steps_and_the_person_mask() {
    let out = std::env::temp_dir().join(format!("lifelike-eval-sds-{}", std::process::id()));
    let options = EvalOptions {
        subjects: vec![SubjectSpec::Sim(101)],
        profile: Profile::Small,
        camera: CameraModel::Webcam720p,
        out_dir: out.clone(),
        label: "sds".into(),
        geometry: lifelike_core::geometry::GeometryProfile::named("ci"),
        signals: lifelike_core::geometry::Signals::default(),
        texture: lifelike_core::texture::TextureProfile::named("ci"),
        lighting: lifelike_appliance::eval::LightingChoice::Known,
        diffusion: Some(std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/fixtures/diffusion")),
        backend: lifelike_core::geometry::backend::BackendChoice::Cpu,
    };
    let run = run(&options).expect("the bench runs with the bundle");
    let subject = &run.subjects[0];
    println!("SDS: {} steps, {:.2} ms each; mask IoU {:.4}", subject.sds_steps, subject.sds_step_ms, subject.mask_iou);
    assert!(subject.sds_steps > 0, "no SDS step with a bundle and a texture profile that weights it");
    assert!(subject.sds_step_ms > 0.0 && subject.sds_step_ms.is_finite());
    // The fused mask's bar (as the booth slice's): a fitted guest in front of the clean plate.
    assert!(subject.mask_iou >= 0.97, "mask IoU {}", subject.mask_iou);
    assert!(subject.methods.iter().all(|(_, s)| s.chamfer_cm.is_finite() && s.psnr_db.is_finite()));
    let json: serde_json::Value = serde_json::from_slice(&std::fs::read(&run.json).unwrap()).unwrap();
    assert_eq!(json["subjects"][0]["sds"]["steps"].as_u64(), Some(subject.sds_steps as u64));
    assert!(json["subjects"][0]["person_mask"]["iou"].as_f64().unwrap() >= 0.97);
    assert!(out.join("sim-101").join("mask.png").exists());
    // A folder that is no diffusion bundle is refused before any subject is photographed.
    let refused = lifelike_appliance::eval::run(&EvalOptions {
        diffusion: Some(out.join("sim-101")),
        out_dir: out.join("refused"),
        ..options
    });
    assert!(refused.as_ref().is_err_and(|e| e.starts_with("--diffusion: ")), "{:?}", refused.err());
    assert!(!out.join("refused").join("sim-101").exists());
}

#[test]
fn a_rigged_glb_subject_is_put_into_the_booths_a_pose() {
    use lifelike_core::avatar::Avatar;
    use lifelike_core::body::{Pose, ShapeParams, StandardPose};
    let body = BodyModel::load_default().unwrap();
    let avatar = Avatar::from_shape(&body, &ShapeParams::default(), |_| {
        lifelike_core::image::LinearImage::new(4, 4, glam::Vec3::ONE)
    });
    let path = std::env::temp_dir().join(format!("lifelike-rigged-{}.glb", std::process::id()));
    std::fs::write(&path, avatar.to_glb("rigged").unwrap()).unwrap();
    let (loaded, _) = lifelike_appliance::eval::load_mesh_file(&path).unwrap();
    // Our own A-pose of the same avatar aims the hands too; the loader turns arms and forearms only, so the
    // arm span agrees to the hand's length times the sine of the hand's small residual angle (a few cm).
    let a_pose = avatar.posed_mesh(&body, &Pose::standard(&avatar.skeleton, StandardPose::APose));
    let (lo, hi) = loaded.bounds();
    let (alo, ahi) = a_pose.bounds();
    let (span, expected) = (hi.x - lo.x, ahi.x - alo.x);
    let (bind_lo, bind_hi) = avatar.mesh.bounds();
    assert!(
        (span - expected).abs() < 0.04,
        "arm span {span} vs A-pose {expected} (bind pose {})",
        bind_hi.x - bind_lo.x
    );
    assert!(lo.y.abs() < 1e-6, "stood on the floor");
}
