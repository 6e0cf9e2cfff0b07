//! The simulated booth is deterministic, its frames agree with its ground truth, and its depth behaves like a
//! stereo camera's.

use glam::Vec3;
use lifelike_core::body::BodyModel;
use lifelike_core::frame::FrameSource;
use lifelike_sim::{BoothConfig, CameraModel, SimulatedBooth};
use std::sync::OnceLock;

fn model() -> &'static BodyModel {
    static MODEL: OnceLock<BodyModel> = OnceLock::new();
    MODEL.get_or_init(|| BodyModel::load_default().unwrap())
}

fn small(seed: u64, camera: CameraModel) -> SimulatedBooth {
    let mut config = BoothConfig::new(seed, camera);
    config.resolution = Some((480, 270));
    config.texture_size = 256;
    SimulatedBooth::new(model(), config)
}

#[test]
fn the_same_seed_gives_the_same_frames_and_another_seed_another_scene() {
    let (mut a, mut b, mut c) =
        (small(5, CameraModel::Webcam720p), small(5, CameraModel::Webcam720p), small(6, CameraModel::Webcam720p));
    let (fa, fb, fc) = (a.grab().unwrap(), b.grab().unwrap(), c.grab().unwrap());
    assert_eq!(fa.rgb, fb.rgb);
    assert_ne!(fa.rgb, fc.rgb);
    // Consecutive frames carry fresh sensor noise, and time moves on.
    let next = a.grab().unwrap();
    assert_ne!(next.rgb, fa.rgb);
    assert!(next.timestamp_us > fa.timestamp_us);
}

#[test]
fn a_booth_seed_keeps_the_guest_and_changes_the_booth() {
    let plain = small(5, CameraModel::Webcam720p);
    let mut config = BoothConfig::new(5, CameraModel::Webcam720p);
    config.resolution = Some((480, 270));
    config.texture_size = 256;
    // No booth seed and the guest's own seed as the booth seed are the same booth.
    config.booth_seed = Some(5);
    let same = SimulatedBooth::new(model(), config.clone());
    config.booth_seed = Some(77);
    let other = SimulatedBooth::new(model(), config);
    let (p, o) = (plain.ground_truth(), other.ground_truth());
    assert_eq!(p.mesh.positions, o.mesh.positions, "the guest is the seed's");
    assert_eq!(p.albedo.pixels, o.albedo.pixels);
    assert_eq!(plain.camera(), same.camera());
    assert_ne!(plain.camera(), other.camera(), "the camera is the booth seed's");
    assert_ne!(plain.light().direction, other.light().direction);
}

#[test]
fn the_ground_truth_mask_is_where_the_photo_differs_from_the_clean_plate() {
    for seed in [1, 2, 3] {
        let mut booth = small(seed, CameraModel::Webcam720p);
        let plate = booth.clean_plate().unwrap();
        let frame = booth.grab().unwrap();
        let mask = booth.ground_truth().mask.to_vec();
        let people = mask.iter().filter(|&&m| m).count();
        assert!(people > 2000, "seed {seed}: the subject covers {people} px");
        let differs = |i: usize| {
            let (p, q) = (plate.rgb.as_raw(), frame.rgb.as_raw());
            (0..3).map(|k| (p[3 * i + k] as i32 - q[3 * i + k] as i32).abs()).max().unwrap() > 12
        };
        let background_differs = (0..mask.len()).filter(|&i| !mask[i] && differs(i)).count();
        assert!(background_differs * 1000 < mask.len(), "seed {seed}: {background_differs} background pixels changed");
        // The subject's pixels are those of the rendered person: the keypoints project inside the mask.
        let truth = booth.ground_truth();
        let keypoints = model().keypoints(&truth.subject.unwrap().posed_vertices);
        for (k, p) in keypoints.iter().enumerate().take(17) {
            let (xy, depth) = truth.camera.project(*p);
            let (x, y) = (xy.x as i32, xy.y as i32);
            let near = (-3..=3).any(|dy| {
                (-3..=3).any(|dx| {
                    let (u, v) = (x + dx, y + dy);
                    u >= 0 && v >= 0 && u < 480 && v < 270 && mask[(v * 480 + u) as usize]
                })
            });
            assert!(depth > 2.0 && near, "seed {seed}: keypoint {k} at {xy} not on the subject");
        }
    }
}

#[test]
fn oak_depth_is_aligned_metric_noisy_like_stereo_and_has_holes() {
    let mut booth = small(4, CameraModel::OakD1080p);
    let frame = booth.grab().unwrap();
    let depth = frame.depth.as_ref().expect("the OAK-like camera delivers depth");
    assert_eq!((depth.width, depth.height), (frame.intrinsics.width, frame.intrinsics.height));
    let truth = booth.ground_truth();
    let eye = truth.camera.eye();
    // Subject pixels measure the subject: within a few centimetres of the distance to the body's centre line.
    let mut errors = Vec::new();
    let mut holes = 0;
    for (i, &m) in truth.mask.iter().enumerate() {
        if !m {
            continue;
        }
        match depth.metres(i as u32 % depth.width, i as u32 / depth.width) {
            Some(z) => errors.push(z - truth.camera.world_to_camera.transform_point3(Vec3::new(0.0, 1.0, 0.0)).z),
            None => holes += 1,
        }
    }
    let n = truth.mask.iter().filter(|&&m| m).count();
    let hole_fraction = holes as f32 / n as f32;
    assert!((0.02..0.4).contains(&hole_fraction), "hole fraction on the subject {hole_fraction}");
    errors.sort_by(f32::total_cmp);
    let median = errors[errors.len() / 2];
    assert!(median.abs() < 0.2, "median subject depth off the body axis by {median} m (eye {eye})");
    // Without a subject the plate shows the wall, further away than the person.
    let plate = booth.clean_plate().unwrap();
    let pd = plate.depth.unwrap();
    let centre = pd.metres(depth.width / 2, depth.height / 3).or(pd.metres(depth.width / 2 + 7, depth.height / 3 + 5));
    assert!(centre.is_some_and(|z| z > 3.5), "{centre:?}");
}

#[test]
fn webcam_frames_have_no_depth_and_the_ground_truth_glb_is_a_static_mesh() {
    let mut booth = small(2, CameraModel::Webcam720p);
    assert!(booth.grab().unwrap().depth.is_none());
    let glb = booth.ground_truth_glb().unwrap();
    let (doc, _, _) = gltf::import_slice(&glb).unwrap();
    assert_eq!((doc.skins().count(), doc.animations().count(), doc.meshes().count()), (0, 0, 1));
}

#[test]
fn the_lens_and_resolution_are_configurable_and_the_intrinsics_follow() {
    let mut config = BoothConfig::new(3, CameraModel::Webcam720p);
    config.resolution = Some((320, 180));
    config.texture_size = 64;
    config.hfov_deg = Some(50.0);
    let mut booth = SimulatedBooth::new(model(), config);
    let frame = booth.grab().unwrap();
    let k = frame.intrinsics;
    assert_eq!((k.width, k.height, frame.rgb.width(), frame.rgb.height()), (320, 180, 320, 180));
    let expected_fx = 160.0 / 25f32.to_radians().tan();
    assert!((k.fx - expected_fx).abs() < 0.01 * expected_fx && (k.fy - k.fx).abs() < 1e-3, "{k:?}");
    assert!((k.cx - 160.0).abs() < 1e-3 && (k.cy - 90.0).abs() < 1e-3);
}

/// Both elbows flex forwards by the stance's bend (an elbow does not bend backwards): the forearm's direction,
/// less its part along the upper arm, points to the body's front, at the sampled angle, on the left as on the right.
#[test]
fn both_elbows_bend_forwards_by_the_stances_angle() {
    use lifelike_sim::Subject;
    let model = model();
    let named = |name: &str| model.bone_index(name).unwrap();
    for seed in [3u64, 203, 777] {
        let subject = Subject::sample(model, seed, 64);
        let joints = subject.joints();
        let across = joints[named("mixamorig:LeftUpLeg")] - joints[named("mixamorig:RightUpLeg")];
        let forward = across.cross(Vec3::Y).normalize();
        for side in ["Left", "Right"] {
            let at = |part: &str| joints[named(&format!("mixamorig:{side}{part}"))];
            let upper = (at("ForeArm") - at("Arm")).normalize();
            let fore = (at("Hand") - at("ForeArm")).normalize();
            let bend = (fore - fore.dot(upper) * upper).dot(forward).clamp(-1.0, 1.0).asin().to_degrees();
            assert!(
                (bend - subject.stance.elbow_deg).abs() < 1.0,
                "seed {seed}, {side} elbow: bent {bend:.1} degrees forwards, the stance says {:.1}",
                subject.stance.elbow_deg
            );
        }
    }
}
