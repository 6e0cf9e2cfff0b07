//! The file's node tree against the skeleton: a T-pose rest in Mixamo's bone frames over an A-pose binding.

use glam::{Affine3A, Quat, Vec3};
use lifelike_core::body::{BodyModel, Pose, ShapeParams, Skeleton, StandardPose, mixamo_frame};
use lifelike_core::export::glb::{ExportRig, leaf_joints};
use lifelike_core::rng::SplitMix64;

fn skeleton(seed: u64) -> Skeleton {
    let model = BodyModel::load_default().unwrap();
    let params = ShapeParams::sample_guest(&mut SplitMix64::new(seed));
    Skeleton::from_vertices(&model, &model.shape(&params))
}

/// Node world transforms in the file from node locals (parents first, as the skeleton stores them).
fn file_world(skeleton: &Skeleton, rig: &ExportRig, pose: &Pose) -> Vec<Affine3A> {
    let locals = skeleton.local_transforms(pose);
    let mut world: Vec<Affine3A> = Vec::new();
    for (i, bone) in skeleton.bones.iter().enumerate() {
        let local = rig.node_local(skeleton, &locals, i);
        world.push(bone.parent.map_or(local, |p| world[p] * local));
    }
    world
}

#[test]
fn the_node_tree_rests_in_the_t_pose_with_mixamo_frames_and_skins_like_the_skeleton() {
    for seed in [3, 8] {
        let skeleton = skeleton(seed);
        let rig = ExportRig::new(&skeleton);
        let t_pose = Pose::standard(&skeleton, StandardPose::TPose);
        let rest = file_world(&skeleton, &rig, &rig.rest);
        let inner = skeleton.world_transforms(&t_pose);
        let mut worst = Vec::new();
        for (i, bone) in skeleton.bones.iter().enumerate() {
            let frame = Quat::from_mat3a(&rest[i].matrix3);
            let direction = inner[i].transform_vector3(Vec3::Y);
            let expected = mixamo_frame(&bone.name, direction, bone.parent.is_none());
            assert!(frame.angle_between(expected) < 1e-3, "{}: {frame} vs {expected}", bone.name);
            assert!((Vec3::from(rest[i].translation) - Vec3::from(inner[i].translation)).length() < 1e-5);
            worst.push((rig.correction[i].angle_between(Quat::IDENTITY).to_degrees(), bone.name.clone()));
        }
        // Arms horizontal, hips world-aligned.
        let named = |n: &str| skeleton.bones.iter().position(|b| b.name == format!("mixamorig:{n}")).unwrap();
        let arm = rest[named("LeftForeArm")].translation - rest[named("LeftArm")].translation;
        assert!(arm.y.abs() < 1e-4 * arm.length() && arm.x > 0.2, "{arm}");
        assert!(Quat::from_mat3a(&rest[named("Hips")].matrix3).angle_between(Quat::IDENTITY) < 1e-5);
        // Skinning through the file's frames (posed world times inverse bind) is the skeleton's own.
        for pose in [rig.rest.clone(), Pose::standard(&skeleton, StandardPose::APose)] {
            let file = file_world(&skeleton, &rig, &pose);
            let own = skeleton.skinning_matrices(&pose);
            for i in 0..skeleton.len() {
                let skin = file[i] * rig.bind_world(&skeleton, i).inverse();
                for p in [Vec3::ZERO, Vec3::new(0.3, 1.0, -0.2), Vec3::new(-0.5, 1.5, 0.4)] {
                    assert!(
                        (skin.transform_point3(p) - own[i].transform_point3(p)).length() < 1e-5,
                        "{}",
                        skeleton.bones[i].name
                    );
                }
            }
        }
        worst.sort_by(|a, b| b.0.total_cmp(&a.0));
        eprintln!("seed {seed}: the body's T-pose frames differ from Mixamo's by (degrees) {:?}", &worst[..8]);
    }
}

#[test]
fn eyes_are_weightless_joints_under_the_head_in_front_of_it() {
    let skeleton = skeleton(5);
    let leaves = leaf_joints(&skeleton);
    assert_eq!(leaves.len(), 15, "13 Mixamo leaves and two eyes");
    let head = skeleton.bones.iter().position(|b| b.name == "mixamorig:Head").unwrap();
    let eye = |side: &str| leaves.iter().find(|l| l.name == format!("mixamorig:{side}Eye")).unwrap();
    let (left, right) = (eye("Left"), eye("Right"));
    assert_eq!((left.parent, right.parent), (head, head));
    let world = |l: &lifelike_core::export::glb::LeafJoint| skeleton.bones[head].rest_world.transform_point3(l.offset);
    let (l, r, h) = (world(left), world(right), skeleton.bones[head].head);
    // The guest's left eye on +X, both in front of the head joint, above it, about 6 cm apart.
    assert!(l.x > 0.015 && r.x < -0.015 && (l.x - r.x - 0.062).abs() < 0.02, "{l} {r}");
    assert!(l.z > h.z + 0.03 && l.y > h.y && (l.y - r.y).abs() < 0.005, "{l} {r} head {h}");
}
