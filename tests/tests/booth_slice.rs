//! The body-prior vertical slice on simulated booth sessions: mask quality, body fit accuracy, texture, the
//! reconstruct command on photo files, and the errors a booth must survive.

use glam::Vec3;
use lifelike_appliance::demo::{DemoOptions, run};
use lifelike_core::body::BodyModel;
use lifelike_core::frame::FrameSource;
use lifelike_sim::{BoothConfig, CameraModel, SimulatedBooth};
use lifelike_tests::validate_glb;
use std::path::PathBuf;

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("lifelike-slice-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

/// Full-resolution sessions, both cameras. Measured on seeds 11-20 (see the closing note): mask IoU
/// 0.973-0.996, fitted body IoU 0.80-0.89; joint error (webcam, `fit_bench`) 1.3-3.5 cm, mean 2.2, since the
/// fit holds the feet on the mask's bottom (4.0 before); here 2.00, 2.55, 3.36, 1.58.
#[test]
fn booth_sessions_meet_the_mask_and_fit_limits() {
    let mut errors = Vec::new();
    for (seed, camera) in [
        (11, CameraModel::Webcam720p),
        (12, CameraModel::Webcam720p),
        (13, CameraModel::OakD1080p),
        (14, CameraModel::OakD1080p),
    ] {
        let options = DemoOptions {
            seed,
            camera,
            out_dir: scratch(&format!("session-{seed}")),
            texture_size: 512,
            render_size: 64,
            resolution: None,
            // These sessions check the mask and the fit; the geometry stage has its own tests.
            geometry: None,
            backend: Default::default(),
        };
        let report = run(&options).expect("session runs");
        let s = &report.score;
        println!(
            "seed {seed} {camera:?}: joint error {:.2} cm, mask IoU {:.4}, fitted body IoU {:.4}",
            s.joint_error_cm, s.mask_iou, s.fitted_body_iou
        );
        // The bar for the fused mask.
        assert!(s.mask_iou >= 0.97, "seed {seed}: mask IoU {}", s.mask_iou);
        // The guest wears 0.5-2 cm garment layers and up to 3 cm of hair that the naked fitted body does not
        // have: at 3 m that is a 1.5-9 px band around a silhouette of about 3000 px perimeter and 45k px area,
        // i.e. 10-20% of the union, so IoU >= 0.78 is what a correct fit of the body under the clothes gives.
        assert!(s.fitted_body_iou >= 0.78, "seed {seed}: fitted body IoU {}", s.fitted_body_iou);
        // One photo leaves the distance of each joint from the camera uncertain: a keypoint off by 1 px moves a
        // joint 0.3 cm sideways but about 1 cm in depth, and detector keypoints differ from the mesh's by ~2 cm.
        // The bar for the worst guest.
        assert!(s.joint_error_cm <= 5.0, "seed {seed}: joint error {} cm", s.joint_error_cm);
        errors.push(s.joint_error_cm);
        assert!(validate_glb(&report.session.glb).map(|r| r.errors == 0 && r.warnings == 0).unwrap_or(false));
    }
    let mean = errors.iter().sum::<f32>() / errors.len() as f32;
    // The bar for the mean is 2.5 cm over ten guests; four guests carry more chance, so 3.0.
    assert!(mean <= 3.0, "mean joint error {mean} cm");
}

/// The webcam guest of `seed` photographed in the simulated booth (clean plate, then the photo), and the
/// body-prior reconstruction of that photo.
fn photographed(
    body: &BodyModel,
    seed: u64,
    texture_size: u32,
) -> (SimulatedBooth, lifelike_core::camera::Camera, lifelike_core::body_prior::BodyPrior) {
    photographed_in(body, BoothConfig::new(seed, CameraModel::Webcam720p), texture_size)
}

/// A guest photographed in a booth of any configuration (with the depth frame where the camera has one).
fn photographed_in(
    body: &BodyModel,
    config: BoothConfig,
    texture_size: u32,
) -> (SimulatedBooth, lifelike_core::camera::Camera, lifelike_core::body_prior::BodyPrior) {
    let models = lifelike_core::person::PersonModels::load_default().unwrap();
    let mut booth = SimulatedBooth::new(body, config);
    let (plate, frame) = (booth.clean_plate().unwrap(), booth.grab().unwrap());
    let camera = frame.intrinsics.camera(booth.camera().world_to_camera);
    let input = lifelike_core::body_prior::BodyPriorInput {
        photo: &frame.rgb,
        clean_plate: Some(&plate.rgb),
        depth: frame.depth.as_ref(),
        camera,
        texture_size,
    };
    let prior = lifelike_core::body_prior::reconstruct(&models, body, &input).unwrap();
    (booth, camera, prior)
}

/// Dev guest 206 (long hair) on the OAK camera stands turned about 12 degrees; from keypoints and the feet's
/// contact the fit turned them 28 degrees (the far side 23 cm off, joint error 11.7 cm), beyond the per-point
/// depth term's gate. The depth difference across shoulders and hips fixes the turn: measured 0.1 degrees off,
/// joint error 2.1 cm. Bars: 5 degrees (the fit's spread over other OAK guests is 0-4) and the 5 cm.
#[test]
fn an_oak_guest_standing_turned_is_fitted_with_the_turn_the_depth_shows() {
    let body = BodyModel::load_default().unwrap();
    let mut config = BoothConfig::new(206, CameraModel::OakD1080p);
    config.wardrobe = Some(lifelike_sim::Wardrobe::Hair);
    let (booth, _, prior) = photographed_in(&body, config, 64);
    let (truth, fitted) = (booth.subject().unwrap().joints(), prior.fit.joints());
    let named = |name: &str| body.bone_index(name).unwrap();
    let turn = |j: &[Vec3]| {
        let across = j[named("LeftUpLeg")] - j[named("RightUpLeg")];
        (-across.z).atan2(across.x).to_degrees()
    };
    let (true_turn, fitted_turn) = (turn(&truth), turn(&fitted));
    let error_cm = lifelike_appliance::demo::joint_error_cm(&body, &truth, &fitted);
    println!("turn: true {true_turn:.1} deg, fitted {fitted_turn:.1} deg; joint error {error_cm:.2} cm");
    assert!((fitted_turn - true_turn).abs() <= 5.0, "turn {fitted_turn:.1} deg, truly {true_turn:.1}");
    assert!(error_cm <= 5.0, "joint error {error_cm:.2} cm");
}

/// The detector put the ankle, heel and toe keypoints of dev guest 203 (grey trousers on a grey floor) 30-40 px up
/// the shins, and the fit stood the guest 11-23 cm too far from the camera. Here the same happens on purpose: the
/// feet's contact with the mask's bottom keeps the guest where they stand. At 3 m with the camera 1.1 m up, one
/// mask row is about 0.9 cm of depth along the floor; the contact (1 px) and the moved keypoints (about 6 px
/// each, three a foot, plus the knees) settle a few rows apart, so 5 cm (the unmoved fit: within 1 cm).
#[test]
fn foot_keypoints_moved_up_the_shins_do_not_move_the_guest_in_depth() {
    use lifelike_core::fit::{FitObservation, FitOptions, fit_body};
    let body = BodyModel::load_default().unwrap();
    let (booth, camera, prior) = photographed(&body, 11, 64);
    let mut keypoints = lifelike_core::body_prior::keypoints_from_landmarks(&body, &prior.landmarks);
    let mut moved = 0;
    for (k, keypoint) in keypoints.iter_mut().enumerate() {
        let name = &body.keypoints[k].name;
        if let Some(keypoint) = keypoint.as_mut().filter(|_| ["ankle", "heel", "toe"].iter().any(|p| name.contains(p)))
        {
            keypoint.pixel.y -= 40.0;
            moved += 1;
        }
    }
    assert!(moved >= 4, "only {moved} foot keypoints detected");
    let observation = FitObservation { camera, keypoints, mask: &prior.mask, depth: None };
    let fit = fit_body(&body, &observation, &FitOptions::default()).unwrap();
    let (truth, fitted) = (booth.subject().unwrap().joints(), fit.joints());
    let off: Vec<(&str, f32)> = ["LeftFoot", "RightFoot", "Hips"]
        .into_iter()
        .map(|joint| {
            let b = body.bone_index(joint).unwrap();
            (joint, fitted[b].z - truth[b].z)
        })
        .collect();
    println!("off in depth: {off:?}");
    for (joint, dz) in off {
        assert!(dz.abs() <= 0.05, "{joint} {:.1} cm off in depth", 100.0 * dz);
    }
}

#[test]
fn the_projected_texture_follows_the_guests_clothes() {
    let body = BodyModel::load_default().unwrap();
    let (booth, _, result) = photographed(&body, 15, 256);
    // A frontal photo sees a little under half of the body's surface.
    assert!((0.3..0.65).contains(&result.texture.seen_fraction), "seen {}", result.texture.seen_fraction);
    // Same UV layout as the simulator's albedo: the projected colours correlate with the true ones (the photo
    // adds shading, so compare by correlation, per channel, over the texels both have).
    let truth = booth.ground_truth().albedo;
    let truth = resize(truth, 256);
    let ours = &result.texture.albedo;
    for channel in 0..3 {
        let pairs: Vec<(f32, f32)> = ours
            .pixels
            .iter()
            .zip(&truth.pixels)
            .map(|(a, b)| (a[channel], b[channel]))
            .filter(|(_, b)| *b > 0.0)
            .collect();
        let r = correlation(&pairs);
        assert!(r > 0.6, "channel {channel}: correlation {r}");
    }
}

#[test]
fn without_a_clean_plate_the_landmark_models_mask_alone_is_close_to_the_truth() {
    let body = BodyModel::load_default().unwrap();
    let models = lifelike_core::person::PersonModels::load_default().unwrap();
    for seed in [18, 19] {
        let mut booth = SimulatedBooth::new(&body, BoothConfig::new(seed, CameraModel::Webcam720p));
        let frame = booth.grab().unwrap();
        let camera = frame.intrinsics.camera(booth.camera().world_to_camera);
        let input = lifelike_core::body_prior::BodyPriorInput {
            photo: &frame.rgb,
            clean_plate: None,
            depth: None,
            camera,
            texture_size: 128,
        };
        let result = lifelike_core::body_prior::reconstruct(&models, &body, &input).unwrap();
        let iou = result.mask.iou(booth.ground_truth().mask);
        // A 256x256 crop model's outline, upsampled about 2.5x: a pixel or two of outline error on a 45k-pixel
        // silhouette with a 3000-pixel perimeter costs 5-10% of IoU.
        assert!(iou >= 0.9, "seed {seed}: segmentation-only mask IoU {iou}");
        println!("seed {seed}: photo-only mask IoU {iou:.4}");
    }
}

fn resize(image: &lifelike_core::image::LinearImage, size: u32) -> lifelike_core::image::LinearImage {
    let mut out = lifelike_core::image::LinearImage::new(size, size, Vec3::ZERO);
    for y in 0..size {
        for x in 0..size {
            out.set(
                x,
                y,
                image.sample(glam::Vec2::new((x as f32 + 0.5) / size as f32, (y as f32 + 0.5) / size as f32)),
            );
        }
    }
    out
}

fn correlation(pairs: &[(f32, f32)]) -> f32 {
    let n = pairs.len() as f32;
    let (ma, mb) = (pairs.iter().map(|p| p.0).sum::<f32>() / n, pairs.iter().map(|p| p.1).sum::<f32>() / n);
    let cov: f32 = pairs.iter().map(|(a, b)| (a - ma) * (b - mb)).sum();
    let (va, vb): (f32, f32) =
        (pairs.iter().map(|p| (p.0 - ma).powi(2)).sum(), pairs.iter().map(|p| (p.1 - mb).powi(2)).sum());
    cov / (va * vb).sqrt()
}

/// A photo file of a simulated guest, and one of the empty booth.
fn photo_files() -> (PathBuf, PathBuf) {
    let body = BodyModel::load_default().unwrap();
    let mut booth = SimulatedBooth::new(&body, BoothConfig::new(16, CameraModel::Webcam720p));
    let (plate, frame) = (booth.clean_plate().unwrap(), booth.grab().unwrap());
    let (person, empty) = (scratch("guest.jpg"), scratch("empty.png"));
    frame.rgb.save(&person).unwrap();
    plate.rgb.save(&empty).unwrap();
    (person, empty)
}

#[test]
fn reconstruct_turns_a_photo_file_into_a_valid_avatar_and_refuses_bad_files_clearly() {
    use lifelike_appliance::reconstruct::run as reconstruct;
    let (person, empty) = photo_files();
    let out = scratch("from-photo.glb");
    let ci = lifelike_core::geometry::GeometryProfile::named("ci");
    let summary = reconstruct(&person, &out, 256, ci.as_ref()).expect("a photo of a person reconstructs");
    assert!(summary.contains("wrote"));
    let report = validate_glb(&out).unwrap();
    assert!(report.errors == 0 && report.warnings == 0, "{report}");

    let err = reconstruct(&empty, &scratch("none.glb"), 256, None).unwrap_err();
    assert!(err.contains("no person"), "{err}");
    assert!(!scratch("none.glb").exists(), "no file is written for a failed reconstruction");

    let bytes = std::fs::read(&person).unwrap();
    let truncated = scratch("truncated.jpg");
    std::fs::write(&truncated, &bytes[..bytes.len() / 3]).unwrap();
    let err = reconstruct(&truncated, &scratch("t.glb"), 256, None).unwrap_err();
    assert!(err.contains("truncated.jpg") && err.contains("not a readable"), "{err}");
    let garbage = scratch("garbage.png");
    std::fs::write(&garbage, b"\x89PNG\r\n\x1a\nnot really a png at all").unwrap();
    let err = reconstruct(&garbage, &scratch("g.glb"), 256, None).unwrap_err();
    assert!(err.contains("garbage.png") && err.contains("not a readable"), "{err}");
    let err = reconstruct(&scratch("missing.jpg"), &scratch("m.glb"), 256, None).unwrap_err();
    assert!(err.contains("cannot read"), "{err}");
}

#[test]
fn a_missing_model_file_is_named_in_the_error() {
    let dir = scratch("models-without-pose");
    std::fs::create_dir_all(&dir).unwrap();
    let shipped = lifelike_core::person::models_dir();
    for entry in std::fs::read_dir(&shipped).unwrap() {
        let path = entry.unwrap().path();
        if path.is_file() && !path.ends_with("pose_landmark_full.onnx") {
            std::fs::copy(&path, dir.join(path.file_name().unwrap())).unwrap();
        }
    }
    let err = lifelike_core::person::PersonModels::load(&dir).expect_err("a model is missing").to_string();
    assert!(err.contains("pose_landmark_full.onnx"), "{err}");
}

#[test]
fn a_pulled_usb_stick_fails_the_session_clearly_and_leaves_no_partial_file() {
    let body = BodyModel::load_default().unwrap();
    let models = lifelike_core::person::PersonModels::load_default().unwrap();
    let mut config = BoothConfig::new(17, CameraModel::Webcam720p);
    config.resolution = Some((640, 360));
    config.texture_size = 128;
    let mut booth = SimulatedBooth::new(&body, config);
    // The stick's mount point is gone: a plain file stands where the folder was.
    let usb = scratch("pulled-stick");
    std::fs::write(&usb, b"").unwrap();
    let options = lifelike_appliance::session::SessionOptions {
        out_dir: scratch("pulled-out"),
        usb_dir: usb.clone(),
        avatar_name: "guest".into(),
        texture_size: 128,
        render_size: 32,
        stages: lifelike_core::pipeline::StageOptions { geometry: None, ..Default::default() },
    };
    let mut session = lifelike_appliance::session::Session { body: &body, models: &models, options: &options };
    let calibration = booth.camera().world_to_camera;
    let err = session.run(&mut booth, calibration).err().expect("no stick, no export");
    assert!(err.contains("USB stick"), "{err}");
    assert_eq!(std::fs::read(&usb).unwrap(), b"", "nothing was written over it");
}
