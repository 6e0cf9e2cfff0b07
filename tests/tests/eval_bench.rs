//! The evaluation bench runs the `ci` set end to end with the small profile, plus one subject given as a GLB
//! file, and writes its JSON, Markdown and images.

use lifelike_appliance::eval::{EvalOptions, Profile, SubjectSpec, run, subject_set};
use lifelike_core::body::BodyModel;
use lifelike_sim::{BoothConfig, CameraModel, SimulatedBooth};

/// What these tests start from: the small profile, the webcam, the known light, the CPU, no bundle, one booth.
fn small_options(subjects: Vec<SubjectSpec>, out_dir: std::path::PathBuf, label: &str, stages: bool) -> EvalOptions {
    EvalOptions {
        subjects,
        profile: Profile::Small,
        camera: CameraModel::Webcam720p,
        out_dir,
        label: label.into(),
        geometry: if stages { lifelike_core::geometry::GeometryProfile::named("ci") } else { None },
        signals: lifelike_core::geometry::Signals::default(),
        texture: if stages { lifelike_core::texture::TextureProfile::named("ci") } else { None },
        lighting: lifelike_appliance::eval::LightingChoice::Known,
        diffusion: None,
        backend: lifelike_core::geometry::backend::BackendChoice::Cpu,
        seeds: 1,
    }
}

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
    let options = small_options(subjects, out.join("run"), "ci", true);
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
        diffusion: Some(std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/fixtures/diffusion")),
        ..small_options(vec![SubjectSpec::Sim(101)], out.clone(), "sds", true)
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

/// `seeds: 2` photographs a subject in two booths (the guest the same, the booth not) and the table adds means
/// and standard deviations; a subject file that cannot be read is a row with its error, and the run goes on;
/// both protocols' columns are there.
#[test]
fn several_booths_per_subject_give_a_spread_and_an_unreadable_subject_is_a_row() {
    use lifelike_appliance::eval::{across_booths, mean_and_sd};
    let out = std::env::temp_dir().join(format!("lifelike-eval-booths-{}", std::process::id()));
    std::fs::create_dir_all(&out).unwrap();
    let broken = out.join("broken.glb");
    std::fs::write(&broken, b"glTF\x02\x00\x00\x00 not really").unwrap();
    let options = EvalOptions {
        seeds: 2,
        ..small_options(
            vec![SubjectSpec::File(broken.clone()), SubjectSpec::Sim(101)],
            out.join("run"),
            "booths",
            false,
        )
    };
    let run = run(&options).expect("an unreadable subject does not stop the run");
    println!("{}", run.table);
    let rows: Vec<(&str, usize, bool)> =
        run.subjects.iter().map(|r| (r.name.as_str(), r.booth, r.error.is_some())).collect();
    assert_eq!(rows, [("broken", 0, true), ("broken", 1, true), ("sim-101", 0, false), ("sim-101", 1, false)]);
    let error = run.subjects[0].error.as_deref().unwrap();
    assert!(error.contains("broken.glb") && error.contains("not a readable glTF file"), "{error}");
    assert!(run.table.contains("| broken | not scored: "), "{}", run.table);

    // Two booths, one guest: the photographs differ, so the scores do, and the spread is theirs.
    let (a, b) = (&run.subjects[2], &run.subjects[3]);
    let chamfer = |r: &lifelike_appliance::eval::SubjectResult| r.methods[0].1.chamfer_cm;
    assert_ne!(chamfer(a), chamfer(b));
    let (mean, sd) = mean_and_sd(&[chamfer(a), chamfer(b)]);
    assert!((mean - 0.5 * (chamfer(a) + chamfer(b))).abs() < 1e-6);
    assert!((sd - (chamfer(a) - chamfer(b)).abs() / 2f32.sqrt()).abs() < 1e-5, "sample sd of two values");
    let set = across_booths(&run.subjects, None);
    assert_eq!(set[0].0, "pipeline");
    assert!((set[0].1[0].0 - mean).abs() < 1e-5 && (set[0].1[0].1 - sd).abs() < 1e-5, "{:?}", set[0].1[0]);
    assert!(options.out_dir.join("sim-101").join("input.png").exists());
    assert!(options.out_dir.join("sim-101-booth1").join("input.png").exists());
    assert!(run.table.contains("sim-101 (booth 1)") && run.table.contains("### Across 2 booths per subject"));

    // The paper's protocol beside ours: orthographic normals and whole-image PSNR/SSIM, in range.
    assert!(run.table.contains("### The paper's protocol (ICON's evaluator"));
    for r in &run.subjects[2..] {
        for (method, s) in &r.methods {
            assert!((0.0..=4.0).contains(&s.normal_orthographic) && s.normal_orthographic > 0.0, "{method}: {s:?}");
            assert!(s.psnr_whole_db.is_finite() && (0.0..=1.0).contains(&s.ssim_whole), "{method}: {s:?}");
            // The whole image adds background that both renders leave black: more pixels agree than over the
            // person alone.
            assert!(s.psnr_whole_db > s.psnr_db && s.ssim_whole > s.ssim, "{method}: {s:?}");
        }
    }
    let json: serde_json::Value = serde_json::from_slice(&std::fs::read(&run.json).unwrap()).unwrap();
    assert_eq!(json["booths_per_subject"], 2);
    assert!(json["subjects"][0]["error"].as_str().is_some());
    assert!(json["across_booths"]["set"][0]["sd"]["chamfer_cm"].as_f64().unwrap() > 0.0);
}

/// A GLB with its JSON chunk edited by `edit` (the binary chunk as it was).
fn with_edited_json(glb: &[u8], edit: impl FnOnce(&mut serde_json::Value)) -> Vec<u8> {
    let json_len = u32::from_le_bytes(glb[12..16].try_into().unwrap()) as usize;
    let mut json: serde_json::Value = serde_json::from_slice(&glb[20..20 + json_len]).unwrap();
    edit(&mut json);
    let mut text = serde_json::to_vec(&json).unwrap();
    while !text.len().is_multiple_of(4) {
        text.push(b' ');
    }
    let rest = &glb[20 + json_len..];
    let mut out = Vec::new();
    out.extend(b"glTF");
    out.extend(2u32.to_le_bytes());
    out.extend(((12 + 8 + text.len() + rest.len()) as u32).to_le_bytes());
    out.extend((text.len() as u32).to_le_bytes());
    out.extend(b"JSON");
    out.extend(&text);
    out.extend(rest);
    out
}

/// A GLB with its scene's roots put under one new root node turned `degrees` about the vertical.
fn turned_glb(glb: &[u8], degrees: f32) -> Vec<u8> {
    with_edited_json(glb, |json| {
        let scene = json["scene"].as_u64().unwrap_or(0) as usize;
        let roots = json["scenes"][scene]["nodes"].clone();
        let nodes = json["nodes"].as_array_mut().unwrap();
        let half = 0.5 * degrees.to_radians();
        nodes.push(
            serde_json::json!({"name": "turn", "rotation": [0.0, half.sin(), 0.0, half.cos()], "children": roots}),
        );
        let turn = nodes.len() - 1;
        json["scenes"][scene]["nodes"] = serde_json::json!([turn]);
    })
}

/// A Mixamo-named rig resting in the T-pose (our own export) that faces -Z in its file is turned to face the
/// camera before its arms go into the A-pose, its joints come with it by name, and the fit to its photograph is
/// scored against them: the fit's turn within 5 degrees of the rig's.
#[test]
fn a_rig_facing_away_is_turned_to_the_camera_and_the_fit_is_scored_against_its_joints() {
    use lifelike_appliance::eval::load_subject_file;
    use lifelike_core::avatar::Avatar;
    use lifelike_core::body::ShapeParams;
    let body = BodyModel::load_default().unwrap();
    let avatar = Avatar::from_shape(&body, &ShapeParams::default(), |_| {
        lifelike_core::image::LinearImage::new(4, 4, glam::Vec3::new(0.6, 0.45, 0.35))
    });
    let dir = std::env::temp_dir().join(format!("lifelike-facing-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let glb = avatar.to_glb("rigged").unwrap();
    let (facing, away, askew) = (dir.join("facing.glb"), dir.join("away.glb"), dir.join("askew.glb"));
    std::fs::write(&facing, &glb).unwrap();
    std::fs::write(&away, turned_glb(&glb, 180.0)).unwrap();
    std::fs::write(&askew, turned_glb(&glb, 70.0)).unwrap();
    let reference = load_subject_file(&facing).unwrap();
    assert!(reference.turned_deg.abs() < 0.01, "our export faces +Z: {}", reference.turned_deg);
    for (path, turn) in [(&away, 180.0f32), (&askew, 70.0)] {
        let loaded = load_subject_file(path).unwrap();
        // Turned back by what the file turned it (180 either way round).
        let back = (loaded.turned_deg + turn).rem_euclid(360.0);
        assert!(
            !(0.05..=359.95).contains(&back),
            "{}: turned {} for a {turn} degree file",
            path.display(),
            loaded.turned_deg
        );
        let worst = loaded
            .mesh
            .positions
            .iter()
            .zip(&reference.mesh.positions)
            .map(|(a, b)| a.distance(*b))
            .fold(0.0f32, f32::max);
        assert!(worst < 1e-3, "{}: {worst} m from the file that faces the camera", path.display());
        let joint = |name: &str| loaded.joints.iter().find(|(n, _)| n == name).map(|(_, p)| *p).unwrap();
        assert!(joint("LeftHand").x > 0.3 && joint("RightHand").x < -0.3, "the left hand on the camera's right");
        assert!(joint("Head").y > 1.4 && joint("LeftFoot").y < 0.2);
    }
    let options = small_options(vec![SubjectSpec::File(away.clone())], dir.join("run"), "facing", false);
    let run = run(&options).unwrap();
    println!("{}", run.table);
    let fit = run.subjects[0].fit.as_ref().expect("the rig's joints score the fit");
    println!("fit against the rig: {fit:?}");
    assert!(fit.joints >= 20, "{} joints matched by name", fit.joints);
    assert!(fit.turn_error_deg.abs() <= 5.0, "turn error {} degrees", fit.turn_error_deg);
    // MakeHuman's and the rig's joint rules agree here (the rig is the body's own), so the error is the fit's.
    assert!(fit.joint_error_cm < 8.0, "joint error {} cm", fit.joint_error_cm);
    assert!(run.table.contains("### The fit against the subject's own skeleton"));
    // Per joint: one entry per matched joint, by the rig's names, whose mean is the headline figure.
    assert_eq!(fit.per_joint_cm.len(), fit.joints);
    let mean = fit.per_joint_cm.iter().map(|(_, e)| e).sum::<f32>() / fit.joints as f32;
    assert!((mean - fit.joint_error_cm).abs() < 1e-4, "per-joint mean {mean} against {}", fit.joint_error_cm);
    for name in ["Hips", "Head", "LeftLeg", "RightForeArm"] {
        assert!(fit.per_joint_cm.iter().any(|(n, _)| n == name), "{name} is scored");
    }
    assert!(run.table.contains("#### Per joint") && run.table.contains("| LeftLeg | 1 |"), "{}", run.table);
}

/// A rig whose arms rest folded forward (not the T-pose or A-pose a loader might expect) is still put into the
/// booth's A-pose: the loader aims each arm bone in the camera's frame, whatever its rest. Checked on the posed
/// mesh as the camera sees it: the hands out to the sides, 45 degrees down, level with the body in depth.
#[test]
fn a_rig_with_its_arms_folded_forward_is_put_into_the_a_pose() {
    use lifelike_appliance::eval::load_subject_file;
    use lifelike_core::avatar::Avatar;
    use lifelike_core::body::ShapeParams;
    let body = BodyModel::load_default().unwrap();
    let avatar = Avatar::from_shape(&body, &ShapeParams::default(), |_| {
        lifelike_core::image::LinearImage::new(4, 4, glam::Vec3::ONE)
    });
    let glb = avatar.to_glb("rigged").unwrap();
    // Both upper arms turned 80 degrees about their parent's vertical-ish axis: the arms reach forward.
    let folded = with_edited_json(&glb, |json| {
        for node in json["nodes"].as_array_mut().unwrap() {
            let name = node["name"].as_str().unwrap_or("").to_string();
            if name.ends_with("LeftArm") || name.ends_with("RightArm") {
                let r: Vec<f32> =
                    node["rotation"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap() as f32).collect();
                let fold = glam::Quat::from_rotation_y(if name.ends_with("LeftArm") { -1.4 } else { 1.4 });
                let q = fold * glam::Quat::from_xyzw(r[0], r[1], r[2], r[3]);
                node["rotation"] = serde_json::json!([q.x, q.y, q.z, q.w]);
            }
        }
    });
    let dir = std::env::temp_dir().join(format!("lifelike-folded-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let (plain_path, folded_path) = (dir.join("plain.glb"), dir.join("folded.glb"));
    std::fs::write(&plain_path, &glb).unwrap();
    std::fs::write(&folded_path, &folded).unwrap();
    let (plain, folded) = (load_subject_file(&plain_path).unwrap(), load_subject_file(&folded_path).unwrap());
    let joint = |s: &lifelike_appliance::eval::FileSubject, name: &str| {
        s.joints.iter().find(|(n, _)| n == name).map(|(_, p)| *p).unwrap()
    };
    for side in ["Left", "Right"] {
        let (shoulder, hand) = (joint(&folded, &format!("{side}Arm")), joint(&folded, &format!("{side}Hand")));
        let arm = hand - shoulder;
        let down = (-arm.y / arm.length()).asin().to_degrees();
        assert!((down - 45.0).abs() < 3.0, "{side} arm {down} degrees below horizontal");
        assert!(arm.z.abs() < 0.03, "{side} hand {} m in front of its shoulder", arm.z);
        assert!(hand.distance(joint(&plain, &format!("{side}Hand"))) < 0.01, "{side} hand as the unfolded rig's");
    }
    // As the camera sees it: arms out to the sides, not reaching at it. The arms' twist about their own axis is
    // the rig's (an A-pose does not fix it), so the hands may turn; the extents only bound that.
    let extent = |s: &lifelike_appliance::eval::FileSubject| {
        let (lo, hi) = s.mesh.bounds();
        hi - lo
    };
    let (f, p) = (extent(&folded), extent(&plain));
    println!("extent folded {f}, unfolded {p}");
    assert!(f.x > p.x - 0.02, "narrower: {} vs {}", f.x, p.x);
    assert!(f.z < p.z + 0.05, "deeper: {} vs {}", f.z, p.z);
}
