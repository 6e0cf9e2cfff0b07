//! The avatar in the viewers a guest opens it in: three.js (GLTFLoader, AnimationMixer) and Google's
//! `<model-viewer>`, in Debian's Chromium, headless with software WebGL (tests/browser/viewers.mjs). Every clip
//! plays, bones move, nothing turns NaN, the avatar stands on the floor facing +Z, and three.js draws the same
//! picture as the project's own renderer in the rest (T-) pose and at clip key frames.

use glam::Vec3;
use lifelike_core::anim::STANDARD_CLIPS;
use lifelike_core::avatar::Avatar;
use lifelike_core::body::{BodyModel, Pose, ShapeParams, StandardPose};
use lifelike_core::camera::Camera;
use lifelike_core::image::LinearImage;
use lifelike_core::render::shade::{Light, shade_textured};
use lifelike_core::rng::SplitMix64;
use lifelike_core::texture::procedural_albedo;
use lifelike_tests::{open_in_viewers, validate_glb, workspace_root};
use serde_json::{Value, json};

const SIZE: u32 = 320;
const EYE: Vec3 = Vec3::new(0.0, 0.9, 3.8);
const TARGET: Vec3 = Vec3::new(0.0, 0.9, 0.0);
const FOV_Y: f32 = 30.0;

fn f(v: &Value) -> f64 {
    v.as_f64().unwrap_or(f64::NAN)
}

/// The project's own picture of the same view: unlit albedo on black, as sRGB bytes.
fn own_render(mesh: &lifelike_core::mesh::SkinnedMesh, albedo: &LinearImage) -> image::RgbImage {
    let camera = Camera::look_at(EYE, TARGET, Vec3::Y, SIZE, SIZE, FOV_Y);
    let unlit = Light { direction: Vec3::Z, ambient: 1.0, diffuse: 0.0, background: Vec3::ZERO };
    shade_textured(mesh, albedo, &camera, &unlit).to_srgb8()
}

/// Silhouette agreement and the mean colour difference inside both silhouettes, away from their edges.
fn compare(own: &image::RgbImage, theirs: &image::RgbImage) -> (f64, f64) {
    let inside = |img: &image::RgbImage, x: u32, y: u32| img.get_pixel(x, y).0.iter().any(|&c| c > 0);
    let (mut both, mut either, mut diff, mut counted) = (0u64, 0u64, 0f64, 0u64);
    for y in 1..SIZE - 1 {
        for x in 1..SIZE - 1 {
            let (a, b) = (inside(own, x, y), inside(theirs, x, y));
            both += (a && b) as u64;
            either += (a || b) as u64;
            let interior = [(0i32, 0i32), (1, 0), (-1, 0), (0, 1), (0, -1)].iter().all(|&(dx, dy)| {
                let (px, py) = ((x as i32 + dx) as u32, (y as i32 + dy) as u32);
                inside(own, px, py) && inside(theirs, px, py)
            });
            if interior {
                let (p, q) = (own.get_pixel(x, y).0, theirs.get_pixel(x, y).0);
                diff += (0..3).map(|k| (p[k] as f64 - q[k] as f64).abs()).sum::<f64>() / 3.0;
                counted += 1;
            }
        }
    }
    (both as f64 / either.max(1) as f64, diff / counted.max(1) as f64)
}

#[test]
fn the_avatar_loads_plays_and_looks_the_same_in_three_js_and_model_viewer() {
    let model = BodyModel::load_default().unwrap();
    let params = ShapeParams::sample_guest(&mut SplitMix64::new(21));
    let avatar = Avatar::from_shape(&model, &params, |v| procedural_albedo(&model, v, 21, 256));
    let out = workspace_root().join("target/test-out/viewers");
    std::fs::create_dir_all(&out).unwrap();
    let glb = out.join("avatar.glb");
    std::fs::write(&glb, avatar.to_glb("viewer-test").unwrap()).unwrap();
    let report = validate_glb(&glb).unwrap();
    assert!(report.errors == 0 && report.warnings == 0, "{report}");

    // Key frames (exact keys, so no player interpolates) of two clips beside the rest.
    let key = |clip: usize, share: f32| {
        let c = &avatar.clips[clip];
        let frame = ((c.poses.len() - 1) as f32 * share).round() as usize;
        (clip, frame, c.times[frame])
    };
    let keys = [("walk", key(2, 0.25)), ("wave", key(1, 0.5))];
    // Unanimated, the viewers show the node tree's rest: the T-pose (the skin is bound in the A-pose).
    let mut shots = vec![json!({"name": "rest", "clip": null, "time": 0.0})];
    for (name, (clip, _, time)) in keys {
        shots.push(json!({"name": name, "clip": avatar.clips[clip].name, "time": time}));
    }
    let spec = json!({"size": SIZE, "camera": {"eye": EYE.to_array(), "target": TARGET.to_array(), "fovY": FOV_Y}, "shots": shots});
    let seen = open_in_viewers(&glb, &spec, &out).unwrap();
    assert!(seen.get("error").is_none(), "{}", seen["error"]);

    // three.js
    let three = &seen["three"];
    assert_eq!(three["ok"], true, "three.js: {}", three["error"]);
    assert_eq!(three["skinnedMeshes"], 1);
    let leaves = lifelike_core::export::glb::leaf_joints(&avatar.skeleton).len();
    assert_eq!(three["bones"], avatar.skeleton.len() + leaves);
    let names = three["boneNames"].as_array().unwrap();
    assert!(names.iter().any(|n| n == "mixamorigHeadTop_End"), "three.js names the leaf joints: {names:?}");
    assert!(three["warnings"].as_array().unwrap().is_empty(), "three.js warned: {}", three["warnings"]);
    assert!(three["consoleErrors"].as_array().unwrap().is_empty(), "{}", three["consoleErrors"]);
    assert!(three["asset"]["copyright"].as_str().is_some_and(|c| c.contains("CC0")), "{}", three["asset"]);
    let rest = &three["rest"];
    assert_eq!(rest["finite"], true);
    assert!(f(&rest["min"][1]).abs() < 0.01, "the feet are {} m off the floor", rest["min"][1]);
    let height = avatar.bind_vertices[..model.body_vertex_count].iter().map(|v| v.y).fold(0.0, f32::max) as f64;
    assert!((f(&rest["max"][1]) - height).abs() < 0.02, "three.js height {} vs {height}", rest["max"][1]);
    // Facing +Z: the avatar's left hand is on +X, and its face (the head) is in front of the head's joint line.
    assert!(f(&three["restLeftHand"][0]) > 0.2 && f(&three["restRightHand"][0]) < -0.2, "{three}");
    assert!(f(&three["restHead"][1]) > f(&three["restHips"][1]) + 0.4);

    let clips = three["clips"].as_array().unwrap();
    let names: Vec<&str> = clips.iter().map(|c| c["name"].as_str().unwrap()).collect();
    assert_eq!(names, STANDARD_CLIPS);
    for clip in clips {
        let name = clip["name"].as_str().unwrap();
        let frames = f(&clip["duration"]) * 30.0;
        assert!((frames - frames.round()).abs() < 1e-3, "{name}: {frames} frames at 30 frames/s");
        let samples = clip["samples"].as_array().unwrap();
        for s in samples {
            assert_eq!(s["finite"], true, "{name} at {}: NaN or infinite vertices", s["phase"]);
            assert!(
                f(&s["min"][1]) > -0.05 && f(&s["min"][1]) < 0.1,
                "{name} at {}: lowest point {}",
                s["phase"],
                s["min"][1]
            );
            let extent = (0..3).map(|k| f(&s["max"][k]) - f(&s["min"][k])).fold(0.0, f64::max);
            assert!(extent < 2.5, "{name} at {}: vertices spread over {extent} m", s["phase"]);
        }
        let turned = samples.iter().map(|s| s["bonesTurned"].as_u64().unwrap()).max().unwrap();
        assert!(turned >= 20, "{name}: {turned} bones turned");
        let hips = |k: usize| f(&samples[k]["hips"][2]);
        if name == "walk_forward" {
            assert!(hips(3) > hips(1) + 0.3, "walk_forward moves forward: hips z {} -> {}", hips(1), hips(3));
        } else {
            assert!((hips(3) - hips(1)).abs() < 0.05, "{name} stays in place");
        }
    }

    // model-viewer
    let mv = &seen["modelViewer"];
    assert_eq!(mv["loaded"], true, "{mv}");
    assert!(mv["pageErrors"].as_array().unwrap().is_empty(), "{}", mv["pageErrors"]);
    let names: Vec<&str> = mv["animations"].as_array().unwrap().iter().map(|a| a.as_str().unwrap()).collect();
    assert_eq!(names, STANDARD_CLIPS);
    assert!((f(&mv["dimensions"][1]) - height).abs() < 0.03, "model-viewer height {}", mv["dimensions"][1]);
    for played in mv["played"].as_array().unwrap() {
        assert!(f(&played["currentTime"]) > 0.05, "model-viewer did not play {}", played);
    }

    // The same pictures: the rest (T-pose) and the two key frames.
    let t_pose = Pose::standard(&avatar.skeleton, StandardPose::TPose);
    let mut posed = vec![("rest", avatar.posed_mesh(&model, &t_pose))];
    for (name, (clip, frame, _)) in keys {
        posed.push((name, avatar.posed_mesh(&model, &avatar.clips[clip].poses[frame])));
    }
    let mut figures = Vec::new();
    for (name, mesh) in posed {
        let own = own_render(&mesh, &avatar.albedo);
        own.save(out.join(format!("own-{name}.png"))).unwrap();
        let theirs = image::open(out.join(format!("three-{name}.png"))).unwrap().to_rgb8();
        let (iou, diff) = compare(&own, &theirs);
        figures.push(format!("{name}: IoU {iou:.4}, mean difference {diff:.2}/255"));
        // Edges differ by rasterization rules (a pixel either side); colours by 8-bit storage and filtering.
        assert!(iou > 0.97 && diff < 6.0, "{name}: silhouette IoU {iou:.4}, colour difference {diff:.2}/255");
    }
    eprintln!("three.js against the project's render: {}", figures.join("; "));
}
