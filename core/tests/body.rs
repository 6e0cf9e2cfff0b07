//! Body model invariants on the shipped asset: size, symmetry, skeleton, skin, poses, keypoints, bad files.

use glam::Vec3;
use lifelike_core::body::{BodyModel, Pose, ShapeParams, Skeleton, StandardPose, skin_vertices};
use std::sync::OnceLock;

fn model() -> &'static BodyModel {
    static MODEL: OnceLock<BodyModel> = OnceLock::new();
    MODEL.get_or_init(|| BodyModel::load_default().expect("shipped body asset loads"))
}

/// Deterministic parameter sets spanning the booth's guests (child to old, both genders, extremes of build).
fn shape_set() -> Vec<ShapeParams> {
    let mut state = 0x5eed_u64;
    let mut next = || {
        state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        ((state >> 40) as f32) / (1u64 << 24) as f32
    };
    let mut set = vec![ShapeParams::default()];
    for _ in 0..5 {
        set.push(ShapeParams {
            gender: next(),
            age: 0.19 + 0.8 * next(),
            muscle: next(),
            weight: next(),
            height: next(),
            proportions: next(),
            african: next(),
            asian: next(),
            caucasian: next(),
        });
    }
    set
}

fn body_bounds(vertices: &[Vec3]) -> (Vec3, Vec3) {
    let n = model().body_vertex_count;
    vertices[..n].iter().fold((Vec3::splat(f32::MAX), Vec3::splat(f32::MIN)), |(lo, hi), &v| (lo.min(v), hi.max(v)))
}

#[test]
fn asset_has_the_documented_sizes() {
    let m = model();
    assert_eq!(m.body_vertex_count, 13_380);
    assert_eq!(m.triangles.len(), 2 * 13_378);
    assert_eq!(m.bones.len(), 52);
    assert_eq!(m.keypoints.len(), 23);
    assert!(m.bones.iter().all(|b| b.name.starts_with("mixamorig:")));
}

#[test]
fn default_body_is_an_adult_of_ordinary_height_facing_plus_z() {
    let v = model().shape(&ShapeParams::default());
    let (lo, hi) = body_bounds(&v);
    let height = hi.y - lo.y;
    assert!((1.60..=1.75).contains(&height), "default height {height} m");
    let nose = model().keypoints(&v)[0];
    let centre = model().keypoints(&v)[11..13].iter().sum::<Vec3>() / 2.0;
    assert!(nose.z > centre.z, "the face looks towards +Z");
    let left_shoulder = model().keypoints(&v)[5];
    assert!(left_shoulder.x > 0.0, "the person's left is +X");
}

#[test]
fn symmetric_parameters_give_a_mirror_symmetric_body() {
    let m = model();
    for params in shape_set() {
        let v = m.shape(&params);
        let worst = (0..m.body_vertex_count)
            .map(|i| {
                let twin = v[m.mirror[i] as usize];
                (v[i] - Vec3::new(-twin.x, twin.y, twin.z)).length()
            })
            .fold(0.0f32, f32::max);
        assert!(worst <= 1e-4, "{params:?}: mirror error {worst} m");
    }
}

#[test]
fn joints_lie_inside_the_body_and_bones_have_length() {
    let m = model();
    for params in shape_set() {
        let v = m.shape(&params);
        let (lo, hi) = body_bounds(&v);
        let skeleton = Skeleton::from_vertices(m, &v);
        for b in &skeleton.bones {
            assert!(
                b.head.cmpge(lo).all() && b.head.cmple(hi).all(),
                "{params:?}: {} joint {} outside {lo}..{hi}",
                b.name,
                b.head
            );
            // A leaf bone's tail is an end marker (the Head's is the top of the hair helper), not a joint.
            let grown = Vec3::splat(0.01);
            assert!(
                b.tail.cmpge(lo - grown).all() && b.tail.cmple(hi + grown).all(),
                "{params:?}: {} tail {} outside",
                b.name,
                b.tail
            );
            assert!((b.tail - b.head).length() > 1e-3, "{}: zero-length bone", b.name);
            // The bone frame's +Y runs along the bone.
            let y = b.rest_world.transform_vector3(Vec3::Y);
            assert!((y - (b.tail - b.head).normalize()).length() < 1e-4, "{}: frame not along the bone", b.name);
        }
    }
}

#[test]
fn skin_weights_are_normalised_with_at_most_four_influences() {
    let m = model();
    for (i, w) in m.skin_weights.iter().enumerate() {
        let sum: f32 = w.iter().sum();
        assert!((sum - 1.0).abs() < 1e-6, "vertex {i}: weights sum {sum}");
        assert!(w.iter().all(|&x| (0.0..=1.0).contains(&x)));
    }
}

#[test]
fn rest_pose_skinning_reproduces_the_bind_vertices() {
    let m = model();
    let v = m.shape(&shape_set()[1]);
    let skeleton = Skeleton::from_vertices(m, &v);
    let posed = skin_vertices(m, &v, &skeleton.skinning_matrices(&Pose::rest(skeleton.len())));
    let worst = v.iter().zip(&posed).map(|(a, b)| (*a - *b).length()).fold(0.0f32, f32::max);
    assert!(worst <= 1e-5, "rest-pose skinning moved a vertex by {worst} m");
}

#[test]
fn a_pose_and_t_pose_put_the_arms_at_their_angles_and_keep_bone_lengths() {
    let m = model();
    let v = m.shape(&ShapeParams::default());
    let skeleton = Skeleton::from_vertices(m, &v);
    for (which, below_horizontal) in [(StandardPose::APose, 45.0f32), (StandardPose::TPose, 0.0)] {
        let pose = Pose::standard(&skeleton, which);
        let world = skeleton.world_transforms(&pose);
        for (name, sign) in [
            ("mixamorig:LeftArm", 1.0f32),
            ("mixamorig:RightArm", -1.0),
            ("mixamorig:LeftForeArm", 1.0),
            ("mixamorig:RightForeArm", -1.0),
        ] {
            let b = m.bone_index(name).unwrap();
            let d = skeleton.direction(&pose, b);
            let angle = (-d.y).atan2(sign * d.x).to_degrees();
            assert!(
                (angle - below_horizontal).abs() < 0.1 && d.z.abs() < 1e-3,
                "{which:?} {name}: {angle} deg, dir {d}"
            );
        }
        // Rigid bones: every child joint stays at its rest distance from its parent joint.
        for (i, b) in skeleton.bones.iter().enumerate() {
            if let Some(p) = b.parent {
                let rest = (b.head - skeleton.bones[p].head).length();
                let posed = (world[i].translation - world[p].translation).length();
                assert!((rest - posed).abs() < 1e-5, "{}: {rest} vs {posed}", b.name);
            }
        }
        // The hands move with the arms: in a T-pose the wrists are at shoulder height; the legs hang straight
        // and the ankles stand as high as in the bind pose.
        if which == StandardPose::TPose {
            for side in ["Left", "Right"] {
                for part in ["UpLeg", "Leg"] {
                    let d = skeleton.direction(&pose, m.bone_index(&format!("mixamorig:{side}{part}")).unwrap());
                    assert!(d.y < -0.9999, "{side}{part} points {d}");
                }
                let foot = m.bone_index(&format!("mixamorig:{side}Foot")).unwrap();
                let dy = world[foot].translation.y - skeleton.bones[foot].head.y;
                assert!(dy.abs() < 2e-3, "{side} ankle {dy} m above its bind height");
            }
            let posed = skin_vertices(m, &v, &skeleton.skinning_matrices(&pose));
            let k = m.keypoints(&posed);
            for (wrist, shoulder) in [(9, 5), (10, 6)] {
                assert!(
                    (k[wrist].y - k[shoulder].y).abs() < 0.08,
                    "wrist {} vs shoulder {}",
                    k[wrist].y,
                    k[shoulder].y
                );
            }
        }
    }
}

#[test]
fn keypoints_are_ordered_from_head_to_feet() {
    let m = model();
    let k = m.keypoints(&m.shape(&ShapeParams::default()));
    let (nose, shoulder, hip, knee, ankle, heel) = (k[0].y, k[5].y, k[11].y, k[13].y, k[15].y, k[21].y);
    assert!(nose > shoulder && shoulder > hip && hip > knee && knee > ankle && ankle > heel, "{k:?}");
    for (l, r) in [(1, 2), (3, 4), (5, 6), (7, 8), (9, 10), (11, 12), (13, 14), (15, 16), (17, 18), (19, 20), (21, 22)]
    {
        assert!(k[l].x > 0.0 && k[r].x < 0.0 && (k[l].x + k[r].x).abs() < 1e-3, "pair {l}/{r} not mirrored");
    }
}

#[test]
fn shape_parameters_act_in_their_direction() {
    let m = model();
    let height = |p: ShapeParams| {
        let (lo, hi) = body_bounds(&m.shape(&p));
        hi.y - lo.y
    };
    let base = ShapeParams::default();
    assert!(height(ShapeParams { height: 1.0, ..base }) > height(base) + 0.05);
    assert!(height(ShapeParams { height: 0.0, ..base }) < height(base) - 0.05);
    assert!(height(ShapeParams { age: 0.1, ..base }) < height(base) - 0.3, "a child is much smaller");
    assert!(height(ShapeParams { gender: 1.0, ..base }) > height(ShapeParams { gender: 0.0, ..base }));
    // Out-of-range and NaN parameters are clamped, never propagate.
    let wild = m.shape(&ShapeParams { weight: f32::NAN, muscle: 7.0, age: -3.0, ..base });
    assert!(wild.iter().all(|v| v.is_finite()));
}

#[test]
fn a_truncated_or_missing_asset_gives_a_clear_error() {
    let src = lifelike_core::asset::assets_dir().join("body");
    let dir = std::env::temp_dir().join(format!("lifelike-bad-asset-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::copy(src.join("hm08.json"), dir.join("hm08.json")).unwrap();
    let bin = std::fs::read(src.join("hm08.bin")).unwrap();
    std::fs::write(dir.join("hm08.bin"), &bin[..bin.len() / 2]).unwrap();
    let err = BodyModel::load(&dir).err().expect("truncated asset must not load").to_string();
    assert!(err.contains("hm08.bin") && err.contains("truncated"), "{err}");
    std::fs::remove_file(dir.join("hm08.bin")).unwrap();
    let err = BodyModel::load(&dir).err().expect("missing bin must not load").to_string();
    assert!(err.contains("hm08.bin"), "{err}");
    std::fs::write(dir.join("hm08.json"), b"{ not json").unwrap();
    let err = BodyModel::load(&dir).err().expect("bad header must not load").to_string();
    assert!(err.contains("hm08.json") && err.contains("JSON"), "{err}");
    std::fs::remove_dir_all(&dir).unwrap();
}
