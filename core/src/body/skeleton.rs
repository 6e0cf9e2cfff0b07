//! The skeleton of a shaped body: joints placed from its vertices, bone frames as Blender (and so Mixamo) define
//! them, forward kinematics and linear blend skinning.

use super::{BodyModel, Pose};
use glam::{Affine3A, Mat3, Quat, Vec3};

#[derive(Clone, Debug)]
pub struct Bone {
    pub name: String,
    pub parent: Option<usize>,
    /// Joint position (bone head) and bone end (tail) in the bind pose, metres.
    pub head: Vec3,
    pub tail: Vec3,
    /// Bone frame in the bind pose: origin at the head, local +Y along the bone, roll as in the rig.
    pub rest_world: Affine3A,
    /// `rest_world` relative to the parent's frame (the glTF node transform at rest).
    pub rest_local: Affine3A,
}

#[derive(Clone, Debug)]
pub struct Skeleton {
    pub bones: Vec<Bone>,
    /// The eyes' places in the bind pose (left, right): the body's eye keypoints. They have no bone of their own
    /// (no vertex follows them); the export gives them weightless `LeftEye`/`RightEye` joints under the head.
    pub eyes: Option<[Vec3; 2]>,
}

/// glTF world (Y up, facing +Z) to Blender's (Z up, facing -Y): (x, y, z) -> (x, -z, y).
const GLTF_TO_BLENDER: Mat3 =
    Mat3::from_cols(Vec3::new(1.0, 0.0, 0.0), Vec3::new(0.0, 0.0, 1.0), Vec3::new(0.0, -1.0, 0.0));

/// Blender's bone matrix from a bone direction and roll (its `vec_roll_to_mat3`): the smallest rotation taking
/// +Y to the bone direction, then the roll about the bone. In Blender's frame.
fn vec_roll_to_mat3(direction: Vec3, roll: f32) -> Mat3 {
    let n = direction.normalize();
    let min_rotation = if 1.0 + n.y > 1e-6 {
        Quat::from_rotation_arc(Vec3::Y, n)
    } else {
        // Pointing along -Y: Blender turns half-way about Z.
        Quat::from_rotation_z(std::f32::consts::PI)
    };
    Mat3::from_quat(Quat::from_axis_angle(n, roll) * min_rotation)
}

impl Skeleton {
    /// Joints as means of model vertices (CUBE/MEAN rules), bone frames from head, tail and roll.
    pub fn from_vertices(model: &BodyModel, vertices: &[Vec3]) -> Skeleton {
        let mean = |vs: &[u32]| vs.iter().map(|&v| vertices[v as usize]).sum::<Vec3>() / vs.len() as f32;
        let mut bones: Vec<Bone> = Vec::with_capacity(model.bones.len());
        for def in &model.bones {
            let head = mean(&def.head.vertices);
            let tail = mean(&def.tail.vertices);
            let b_dir = GLTF_TO_BLENDER * (tail - head);
            let rotation = GLTF_TO_BLENDER.transpose() * vec_roll_to_mat3(b_dir, def.roll);
            let rest_world =
                Affine3A::from_mat3_translation(Mat3::from_quat(Quat::from_mat3(&rotation).normalize()), head);
            let rest_local = match def.parent {
                Some(p) => bones[p].rest_world.inverse() * rest_world,
                None => rest_world,
            };
            bones.push(Bone { name: def.name.clone(), parent: def.parent, head, tail, rest_world, rest_local });
        }
        let keypoints = model.keypoints(vertices);
        // Keypoints 1 and 2 are the left and right eye (the body asset's COCO order).
        let eyes = (keypoints.len() > 2).then(|| [keypoints[1], keypoints[2]]);
        Skeleton { bones, eyes }
    }

    pub fn len(&self) -> usize {
        self.bones.len()
    }

    pub fn is_empty(&self) -> bool {
        self.bones.is_empty()
    }

    /// Local transform of each bone in a pose: rest local transform, then the pose's rotation about the joint;
    /// the root also moves by the pose's root offset (world metres).
    pub fn local_transforms(&self, pose: &Pose) -> Vec<Affine3A> {
        self.bones
            .iter()
            .enumerate()
            .map(|(i, b)| {
                let mut local = b.rest_local * Affine3A::from_quat(pose.rotations[i]);
                if b.parent.is_none() {
                    local.translation += glam::Vec3A::from(pose.root_offset);
                }
                local
            })
            .collect()
    }

    /// Forward kinematics: world transform of every bone frame.
    pub fn world_transforms(&self, pose: &Pose) -> Vec<Affine3A> {
        let locals = self.local_transforms(pose);
        let mut world: Vec<Affine3A> = Vec::with_capacity(locals.len());
        for (i, b) in self.bones.iter().enumerate() {
            let g = match b.parent {
                Some(p) => world[p] * locals[i],
                None => locals[i],
            };
            world.push(g);
        }
        world
    }

    /// Inverse bind matrices (world to bone frame in the bind pose), as glTF skins store them.
    pub fn inverse_bind_matrices(&self) -> Vec<Affine3A> {
        self.bones.iter().map(|b| b.rest_world.inverse()).collect()
    }

    /// Per-bone skinning transforms: posed world frame times inverse bind.
    pub fn skinning_matrices(&self, pose: &Pose) -> Vec<Affine3A> {
        self.world_transforms(pose).iter().zip(&self.bones).map(|(g, b)| *g * b.rest_world.inverse()).collect()
    }

    /// Turns bone `bone` of `pose` by `world_rotation` about its joint, as seen in world space with the pose's
    /// current parent transforms. This is how poses and clips are authored: "raise this arm", "aim this bone".
    pub fn rotate_in_world(&self, pose: &mut Pose, bone: usize, world_rotation: Quat) {
        let parent_world = match self.bones[bone].parent {
            Some(p) => self.world_transforms(pose)[p],
            None => Affine3A::IDENTITY,
        };
        let frame = (parent_world * self.bones[bone].rest_local).matrix3;
        let frame_rotation = Quat::from_mat3a(&frame).normalize();
        pose.rotations[bone] =
            (frame_rotation.inverse() * world_rotation * frame_rotation * pose.rotations[bone]).normalize();
    }

    /// Turns `bone` by the smallest rotation that points it (head to tail) along `direction` in world space.
    pub fn aim(&self, pose: &mut Pose, bone: usize, direction: Vec3) {
        let world = self.world_transforms(pose)[bone];
        let current = world.transform_vector3(Vec3::Y).normalize();
        self.rotate_in_world(pose, bone, Quat::from_rotation_arc(current, direction.normalize()));
    }

    /// Current world direction (unit) of a bone in a pose.
    pub fn direction(&self, pose: &Pose, bone: usize) -> Vec3 {
        self.world_transforms(pose)[bone].transform_vector3(Vec3::Y).normalize()
    }
}

/// The bone frame Mixamo-convention rigs have in the T-pose: +Y along the bone (towards the child joint) and the
/// twist fixed by a reference axis per chain, which the frame's +X follows as closely as the bone allows:
/// +X (the character's left) for the hips, spine, neck and head, -X for the legs, feet and toes, -Y for the left
/// shoulder, arm, hand and fingers, +Y for the right ones. Everywhere the bone allows it, +Z points to the
/// character's front; knees, elbows and fingers bend about +X. The root (hips) is world-aligned. No reference axis
/// lies along a bone of its chain in the T-pose, so the frame never flips between two nearby bone directions.
pub fn mixamo_frame(name: &str, direction: Vec3, is_root: bool) -> Quat {
    if is_root {
        return Quat::IDENTITY;
    }
    let short = name.rsplit(':').next().unwrap_or(name);
    let reference = if ["Leg", "Foot", "Toe"].iter().any(|p| short.contains(p)) {
        -Vec3::X
    } else if ["Shoulder", "Arm", "Hand"].iter().any(|p| short.contains(p)) {
        if short.starts_with("Left") { -Vec3::Y } else { Vec3::Y }
    } else {
        Vec3::X
    };
    let y = direction.normalize();
    let x = (reference - reference.dot(y) * y).normalize();
    Quat::from_mat3(&Mat3::from_cols(x, y, x.cross(y))).normalize()
}

/// Linear blend skinning: v' = sum_k w_k * S_{j_k} * v, for the first `vertices.len()` model vertices.
pub fn skin_vertices(model: &BodyModel, vertices: &[Vec3], skinning: &[Affine3A]) -> Vec<Vec3> {
    vertices
        .iter()
        .zip(model.skin_joints.iter().zip(&model.skin_weights))
        .map(|(&v, (joints, weights))| {
            let mut out = Vec3::ZERO;
            for k in 0..4 {
                if weights[k] != 0.0 {
                    out += weights[k] * skinning[joints[k] as usize].transform_point3(v);
                }
            }
            out
        })
        .collect()
}
