//! Poses: per-bone rotations relative to the bind pose, plus a root offset.

use super::Skeleton;
use glam::{Quat, Vec3};

#[derive(Clone, Debug, PartialEq)]
pub struct Pose {
    /// Rotation of each bone about its joint, in the bone's own rest frame (identity = bind pose).
    pub rotations: Vec<Quat>,
    /// Translation of the root joint in world metres.
    pub root_offset: Vec3,
}

/// The poses a body can be put into without any other input.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StandardPose {
    /// The bind pose of the MakeHuman mesh (arms about 50 degrees below horizontal).
    Rest,
    /// Arms straight, 45 degrees below horizontal, in the body's frontal plane (TeCH's canonical A-pose).
    APose,
    /// Arms straight and horizontal, legs straight down under the hip joints, feet as level as in the bind pose
    /// and lifted so that the ankles stand as high as they do there: the rest of Mixamo and VRM characters.
    TPose,
}

impl Pose {
    pub fn rest(bone_count: usize) -> Pose {
        Pose { rotations: vec![Quat::IDENTITY; bone_count], root_offset: Vec3::ZERO }
    }

    pub fn standard(skeleton: &Skeleton, which: StandardPose) -> Pose {
        let mut pose = Pose::rest(skeleton.len());
        let degrees_below_horizontal: f32 = match which {
            StandardPose::Rest => return pose,
            StandardPose::APose => 45.0,
            StandardPose::TPose => 0.0,
        };
        let (s, c) = degrees_below_horizontal.to_radians().sin_cos();
        for (side, sign) in [("Left", 1.0f32), ("Right", -1.0)] {
            let direction = Vec3::new(sign * c, -s, 0.0);
            for part in ["Arm", "ForeArm", "Hand"] {
                if let Some(b) = bone_named(skeleton, &format!("{side}{part}")) {
                    skeleton.aim(&mut pose, b, direction);
                }
            }
        }
        if which == StandardPose::TPose {
            let ankles = |pose: &Pose| -> Vec<f32> {
                let world = skeleton.world_transforms(pose);
                ["Left", "Right"]
                    .iter()
                    .filter_map(|side| bone_named(skeleton, &format!("{side}Foot")))
                    .map(|f| world[f].translation.y)
                    .collect()
            };
            let before = ankles(&pose);
            for side in ["Left", "Right"] {
                let (Some(foot), Some(up), Some(low)) = (
                    bone_named(skeleton, &format!("{side}Foot")),
                    bone_named(skeleton, &format!("{side}UpLeg")),
                    bone_named(skeleton, &format!("{side}Leg")),
                ) else {
                    continue;
                };
                let level = Quat::from_mat3a(&skeleton.world_transforms(&pose)[foot].matrix3).normalize();
                skeleton.aim(&mut pose, up, -Vec3::Y);
                skeleton.aim(&mut pose, low, -Vec3::Y);
                let now = Quat::from_mat3a(&skeleton.world_transforms(&pose)[foot].matrix3).normalize();
                skeleton.rotate_in_world(&mut pose, foot, level * now.inverse());
            }
            // Straight legs reach lower than the bind pose's splayed ones: lift the body by the difference.
            let after = ankles(&pose);
            if !after.is_empty() {
                let drop = before.iter().zip(&after).map(|(b, a)| b - a).sum::<f32>() / after.len() as f32;
                pose.root_offset.y += drop;
            }
        }
        pose
    }
}

/// Index of a bone by Mixamo name, with or without the `mixamorig:` prefix.
pub fn bone_named(skeleton: &Skeleton, name: &str) -> Option<usize> {
    skeleton.bones.iter().position(|b| b.name == name || b.name.strip_prefix("mixamorig:") == Some(name))
}
