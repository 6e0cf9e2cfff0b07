//! The body fit against the simulator's truth, guest by guest, and where its joint error comes from: the whole
//! error, the part one rigid shift of the body explains (placement: mostly depth along the camera's ray), what is
//! left (pose and shape), how far the feet and the head stand off in depth, the root turn's error, the detector's
//! 2D keypoint error and the fitted height's error; then the mean, the worst guest and the error per joint.
//!
//! `cargo run --release -p lifelike-appliance --example fit_bench -- [FIRST LAST] [--dev] [--oak]`
//! (seeds FIRST..=LAST, default 201 210; `--dev` dresses them as the dev set does; `--oak` the depth camera).

use glam::Vec3;
use lifelike_core::body::BodyModel;
use lifelike_core::body_prior::{BodyPriorInput, keypoints_from_landmarks, reconstruct};
use lifelike_core::fit::elbow_bend;
use lifelike_core::frame::FrameSource;
use lifelike_core::person::PersonModels;
use lifelike_sim::{BoothConfig, CameraModel, SimulatedBooth, Wardrobe};

/// The dev set's wardrobe by seed (appliance/src/eval/subjects.rs: seeds 201-210 in this order).
const DEV_KINDS: [Wardrobe; 10] = [
    Wardrobe::Fitted,
    Wardrobe::Skirt,
    Wardrobe::Dress,
    Wardrobe::Coat,
    Wardrobe::LooseTrousers,
    Wardrobe::Hair,
    Wardrobe::Fitted,
    Wardrobe::Skirt,
    Wardrobe::Coat,
    Wardrobe::Dress,
];

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let dev = args.iter().any(|a| a == "--dev");
    let camera_model = if args.iter().any(|a| a == "--oak") { CameraModel::OakD1080p } else { CameraModel::Webcam720p };
    let numbers: Vec<u64> = args.iter().filter_map(|a| a.parse().ok()).collect();
    let (first, last) = match numbers[..] {
        [a, b] if a <= b => (a, b),
        [] => (201, 210),
        _ => {
            eprintln!("usage: fit_bench [FIRST LAST] [--dev] [--oak]");
            std::process::exit(2);
        }
    };
    let body = BodyModel::load_default().expect("body model");
    let models = PersonModels::load_default().expect("person models");
    let keep = lifelike_appliance::demo::scored_joints(&body);
    let named = |name: &str| body.bone_index(name).expect("a Mixamo-named bone");
    let turn = |j: &[Vec3]| {
        let across = j[named("LeftUpLeg")] - j[named("RightUpLeg")];
        (-across.z).atan2(across.x).to_degrees()
    };

    let mut rows = Vec::new();
    let mut per_joint = vec![0.0f32; body.bones.len()];
    println!(
        "{:<5} {:<15} {:>7} {:>8} {:>7} {:>13} {:>8} {:>8} {:>8} {:>7}",
        "seed", "wardrobe", "err cm", "shift z", "rest", "feet dz cm", "head dz", "turn deg", "kp px", "height"
    );
    for seed in first..=last {
        let mut config = BoothConfig::new(seed, camera_model);
        let kind = if dev { DEV_KINDS[((seed + 9) % 10) as usize] } else { Wardrobe::Fitted };
        config.wardrobe = Some(kind);
        let mut booth = SimulatedBooth::new(&body, config);
        let calibration = booth.camera().world_to_camera;
        let (plate, frame) = (booth.clean_plate().expect("plate"), booth.grab().expect("photo"));
        let camera = frame.intrinsics.camera(calibration);
        let input = BodyPriorInput {
            photo: &frame.rgb,
            clean_plate: Some(&plate.rgb),
            depth: frame.depth.as_ref(),
            camera,
            texture_size: 256,
        };
        let prior = match reconstruct(&models, &body, &input) {
            Ok(p) => p,
            Err(e) => {
                println!("{seed:<5} {:<15} failed: {e}", kind.name());
                continue;
            }
        };
        let subject = booth.subject().expect("a sampled guest");
        let (truth, fitted) = (subject.joints(), prior.fit.joints());
        let error =
            |a: &[Vec3], b: &[Vec3]| 100.0 * keep.iter().map(|&j| a[j].distance(b[j])).sum::<f32>() / keep.len() as f32;
        let whole = error(&truth, &fitted);
        let shift: Vec3 = keep.iter().map(|&j| fitted[j] - truth[j]).sum::<Vec3>() / keep.len() as f32;
        let shifted: Vec<Vec3> = fitted.iter().map(|p| *p - shift).collect();
        let rest = error(&truth, &shifted);
        for &j in &keep {
            per_joint[j] += truth[j].distance(fitted[j]);
        }
        let dz = |name: &str| 100.0 * (fitted[named(name)].z - truth[named(name)].z);
        let true_keypoints = body.keypoints(&subject.posed_vertices);
        let detected = keypoints_from_landmarks(&body, &prior.landmarks);
        let misses: Vec<f32> = detected
            .iter()
            .zip(&true_keypoints)
            .filter_map(|(d, t)| d.map(|d| d.pixel.distance(camera.project(*t).0)))
            .collect();
        let keypoint_px = misses.iter().sum::<f32>() / misses.len().max(1) as f32;
        if first == last {
            // One guest: which keypoints the detector misplaced (pixels, with its confidence), and which fitted
            // joints are off (cm).
            let named_misses: Vec<String> = detected
                .iter()
                .zip(&true_keypoints)
                .enumerate()
                .filter_map(|(k, (d, t))| {
                    d.map(|d| format!("{k}:{:.0}px@{:.2}", d.pixel.distance(camera.project(*t).0), d.confidence))
                })
                .collect();
            println!("keypoints (COCO-17 then feet): {}", named_misses.join(" "));
            let joints: Vec<String> = keep
                .iter()
                .map(|&j| {
                    let d = 100.0 * (fitted[j] - truth[j]);
                    let name = body.bones[j].name.trim_start_matches("mixamorig:");
                    format!("{name} {:.1} ({:+.1} {:+.1} {:+.1})", d.length(), d.x, d.y, d.z)
                })
                .collect();
            // The elbows' bend towards the body's front (negative: bent backwards, which no elbow does), in
            // degrees, as the fit's limit measures it.
            let degrees = |sine: f32| sine.clamp(-1.0, 1.0).asin().to_degrees();
            let bend = |j: &[Vec3], side: &str| {
                let at = |part: &str| j[named(&format!("{side}{part}"))];
                degrees(elbow_bend(
                    [at("Arm"), at("ForeArm"), at("Hand")],
                    [j[named("LeftUpLeg")], j[named("RightUpLeg")]],
                ))
            };
            // The same bend in the landmark model's world landmarks (x right, y down, z away from the camera),
            // turned 180 degrees about x into the booth's axes (y up, z towards the camera).
            let world_bend = |side: &str| {
                let at = |name: &str| {
                    let i = lifelike_core::person::pose::landmark_index(name).expect("a landmark");
                    Vec3::from(prior.landmarks.world[i])
                };
                let arm = ["shoulder", "elbow", "wrist"].map(|part| at(&format!("{side}_{part}")));
                let booth = |p: Vec3| p * Vec3::new(1.0, -1.0, -1.0);
                degrees(elbow_bend(arm.map(booth), [at("left_hip"), at("right_hip")].map(booth)))
            };
            println!(
                "elbow bend forwards, degrees: fitted left {:+.0} right {:+.0}, true left {:+.0} right {:+.0}, world landmarks left {:+.0} right {:+.0}",
                bend(&fitted, "Left"),
                bend(&fitted, "Right"),
                bend(&truth, "Left"),
                bend(&truth, "Right"),
                world_bend("left"),
                world_bend("right")
            );
            println!("joints, fitted less true (cm: distance, x y z): {}", joints.join(", "));
        }
        let top = |v: &[Vec3]| v[..body.body_vertex_count].iter().map(|p| p.y).fold(f32::MIN, f32::max);
        let height_cm = 100.0 * (top(&prior.fit.bind_vertices) - top(&subject.bind_vertices));
        println!(
            "{seed:<5} {:<15} {whole:>7.2} {:>8.1} {rest:>7.2} {:>6.1} {:>6.1} {:>8.1} {:>8.1} {keypoint_px:>8.2} {height_cm:>7.2}",
            kind.name(),
            100.0 * shift.z,
            dz("LeftFoot"),
            dz("RightFoot"),
            dz("Head"),
            turn(&fitted) - turn(&truth),
        );
        rows.push((whole, rest, keypoint_px));
    }
    let n = rows.len().max(1) as f32;
    let mean = |f: fn(&(f32, f32, f32)) -> f32| rows.iter().map(f).sum::<f32>() / n;
    let worst = rows.iter().map(|r| r.0).fold(0.0, f32::max);
    println!(
        "mean joint error {:.2} cm (worst guest {worst:.2}), after the best rigid shift {:.2} cm, detector keypoints {:.2} px",
        mean(|r| r.0),
        mean(|r| r.1),
        mean(|r| r.2)
    );
    let mut joints: Vec<(f32, &str)> =
        keep.iter().map(|&j| (100.0 * per_joint[j] / n, body.bones[j].name.trim_start_matches("mixamorig:"))).collect();
    joints.sort_by(|a, b| b.0.total_cmp(&a.0));
    println!(
        "per joint (cm): {}",
        joints.iter().map(|(e, name)| format!("{name} {e:.1}")).collect::<Vec<_>>().join(", ")
    );
}
