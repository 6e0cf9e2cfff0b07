//! Animation clips for the avatar, authored procedurally on the body's own skeleton so that they fit every shape:
//! idle (breathing and sway), wave, an in-place walk cycle and the same walk moving forward. Each clip loops: its
//! last frame equals its first (the forward walk's except for the distance it has walked, as root-motion clips do).
//! Periods are whole multiples of 1/6 s, so every clip has a whole number of frames at 24 and at 30 frames/s.

use crate::body::{Pose, Skeleton};
use glam::{Quat, Vec3};
use std::f32::consts::TAU;

#[derive(Clone, Debug)]
pub struct Clip {
    pub name: String,
    /// Seconds, strictly increasing, from 0 to the loop period.
    pub times: Vec<f32>,
    pub poses: Vec<Pose>,
}

pub const FRAMES_PER_SECOND: f32 = 30.0;

impl Clip {
    /// Samples `pose_at(phase)` (phase in [0, 1)) over one period at [`FRAMES_PER_SECOND`].
    pub fn sample(name: &str, period_s: f32, pose_at: impl Fn(f32) -> Pose) -> Clip {
        // Players step at 24 or 30 frames/s: a period of whole sixths of a second ends on a frame in both.
        debug_assert!(((period_s * 6.0) - (period_s * 6.0).round()).abs() < 1e-4, "{name}: period {period_s} s");
        let frames = (period_s * FRAMES_PER_SECOND).round().max(2.0) as usize;
        let times: Vec<f32> = (0..=frames).map(|f| f as f32 * period_s / frames as f32).collect();
        let poses = (0..=frames).map(|f| pose_at((f % frames) as f32 / frames as f32)).collect();
        Clip { name: name.to_string(), times, poses }
    }

    pub fn duration(&self) -> f32 {
        self.times.last().copied().unwrap_or(0.0)
    }
}

/// The names of the clips every avatar carries, in their order in the file.
pub const STANDARD_CLIPS: [&str; 4] = ["idle", "wave", "walk", "walk_forward"];

/// The clips every avatar carries (see [`STANDARD_CLIPS`]).
pub fn standard_clips(skeleton: &Skeleton) -> Vec<Clip> {
    let walk = walk(skeleton);
    let forward = walk_forward(skeleton, &walk);
    vec![idle(skeleton), wave(skeleton), walk, forward]
}

/// Helper binding bone names once; missing bones (another rig) are skipped rather than panicking.
struct Rig<'a> {
    skeleton: &'a Skeleton,
}

impl Rig<'_> {
    fn bone(&self, name: &str) -> Option<usize> {
        crate::body::bone_named(self.skeleton, name)
    }

    fn turn(&self, pose: &mut Pose, name: &str, rotation: Quat) {
        if let Some(b) = self.bone(name) {
            self.skeleton.rotate_in_world(pose, b, rotation);
        }
    }

    fn aim(&self, pose: &mut Pose, name: &str, direction: Vec3) {
        if let Some(b) = self.bone(name) {
            self.skeleton.aim(pose, b, direction);
        }
    }

    /// Bends every finger of one hand by `angle` at each of its three joints (the thumb by half). Each finger
    /// bends about the axis of its own slight bend in the bind pose (MakeHuman's hands rest a little curled), so
    /// the fingers close towards the palm whatever the bone rolls are.
    fn curl_fingers(&self, pose: &mut Pose, side: &str, angle: f32) {
        for (finger, share) in [("Thumb", 0.5f32), ("Index", 1.0), ("Middle", 1.0), ("Ring", 1.0), ("Pinky", 1.0)] {
            let Some(chain) = finger_chain(self.skeleton, side, finger) else { continue };
            let Some(axis) = finger_curl_axis(self.skeleton, chain) else { continue };
            for b in chain {
                let rest = Quat::from_mat3a(&self.skeleton.bones[b].rest_world.matrix3).normalize();
                let local_axis = rest.inverse() * axis;
                pose.rotations[b] = (pose.rotations[b] * Quat::from_axis_angle(local_axis, angle * share)).normalize();
            }
        }
    }

    /// Arms hanging relaxed at the sides, elbows slightly bent: the base of idle and walk.
    fn relaxed_arms(&self, pose: &mut Pose) {
        for (side, sign) in [("Left", 1.0f32), ("Right", -1.0)] {
            self.aim(pose, &format!("{side}Arm"), Vec3::new(sign * 0.22, -1.0, 0.0));
            self.aim(pose, &format!("{side}ForeArm"), Vec3::new(sign * 0.14, -1.0, 0.18));
            self.aim(pose, &format!("{side}Hand"), Vec3::new(sign * 0.10, -1.0, 0.15));
        }
    }
}

fn deg(d: f32) -> f32 {
    d.to_radians()
}

/// The three bones of one finger (`side` "Left" or "Right", `finger` "Thumb", "Index", "Middle", "Ring", "Pinky").
pub fn finger_chain(skeleton: &Skeleton, side: &str, finger: &str) -> Option<[usize; 3]> {
    let bone = |k: usize| crate::body::bone_named(skeleton, &format!("{side}Hand{finger}{k}"));
    Some([bone(1)?, bone(2)?, bone(3)?])
}

/// The world axis about which a finger closes: the normal of the plane its first and last bone span in the bind
/// pose, oriented so that a positive rotation bends it further. None for a finger straight in the bind pose.
pub fn finger_curl_axis(skeleton: &Skeleton, chain: [usize; 3]) -> Option<Vec3> {
    let dir = |b: usize| skeleton.bones[b].tail - skeleton.bones[b].head;
    let (first, last) = (dir(chain[0]), dir(chain[2]));
    let normal = first.cross(last);
    // Below about 3 degrees of bend the plane is noise.
    (normal.length() > 0.05 * first.length() * last.length()).then(|| normal.normalize())
}

/// Standing still: chest rising with the breath, weight shifting gently from foot to foot, head looking around.
pub fn idle(skeleton: &Skeleton) -> Clip {
    let rig = Rig { skeleton };
    Clip::sample("idle", 4.0, |phase| {
        let a = phase * TAU;
        let mut pose = Pose::rest(skeleton.len());
        pose.root_offset = Vec3::new(0.012 * a.sin(), 0.0, 0.0);
        rig.turn(&mut pose, "Hips", Quat::from_rotation_z(deg(1.2) * a.sin()));
        rig.turn(&mut pose, "Spine", Quat::from_rotation_z(deg(-1.6) * a.sin()));
        // Two breaths per loop.
        let breath = (2.0 * a).sin();
        rig.turn(&mut pose, "Spine1", Quat::from_rotation_x(deg(-1.2) * breath));
        rig.turn(&mut pose, "Spine2", Quat::from_rotation_x(deg(-1.0) * breath));
        rig.relaxed_arms(&mut pose);
        rig.turn(&mut pose, "LeftShoulder", Quat::from_rotation_z(deg(1.0) * breath));
        rig.turn(&mut pose, "RightShoulder", Quat::from_rotation_z(deg(-1.0) * breath));
        rig.turn(&mut pose, "Neck", Quat::from_rotation_x(deg(1.0) * breath));
        // Relaxed hands: fingers loosely curled, opening and closing a little with the breath.
        rig.curl_fingers(&mut pose, "Left", deg(14.0) + deg(4.0) * breath);
        rig.curl_fingers(&mut pose, "Right", deg(14.0) - deg(4.0) * breath);
        rig.turn(
            &mut pose,
            "Head",
            Quat::from_rotation_y(deg(6.0) * (a + 0.7).sin()) * Quat::from_rotation_x(deg(2.0) * (2.0 * a).cos()),
        );
        pose
    })
}

/// Right hand raised beside the head, forearm swinging side to side.
pub fn wave(skeleton: &Skeleton) -> Clip {
    let rig = Rig { skeleton };
    Clip::sample("wave", 1.5, |phase| {
        let a = phase * TAU;
        let mut pose = Pose::rest(skeleton.len());
        rig.relaxed_arms(&mut pose);
        // The body leans away from the raised arm and sways a little with the wave.
        rig.turn(&mut pose, "Spine1", Quat::from_rotation_z(deg(2.0) + deg(1.0) * a.sin()));
        rig.aim(&mut pose, "RightArm", Vec3::new(-0.85, 0.45, 0.2));
        let swing = deg(18.0) + deg(24.0) * a.sin();
        let forearm = Vec3::new(-swing.sin(), swing.cos(), 0.2);
        rig.aim(&mut pose, "RightForeArm", forearm);
        rig.aim(&mut pose, "RightHand", forearm + Vec3::new(0.0, 0.0, -0.1));
        // The waving hand open (a touch behind straight), the other relaxed.
        rig.curl_fingers(&mut pose, "Right", deg(-4.0) + deg(3.0) * a.sin());
        rig.curl_fingers(&mut pose, "Left", deg(14.0));
        rig.turn(&mut pose, "Spine2", Quat::from_rotation_z(deg(1.5) * a.sin()));
        rig.turn(&mut pose, "Head", Quat::from_rotation_z(deg(3.0) * a.sin()) * Quat::from_rotation_y(deg(-8.0)));
        pose
    })
}

/// A walk cycle in place: hips flex and extend in opposition, knees bend in swing, feet stay level, arms swing
/// against the legs, pelvis bobs twice per cycle and turns with the stride.
pub fn walk(skeleton: &Skeleton) -> Clip {
    let rig = Rig { skeleton };
    Clip::sample("walk", 1.0, |phase| {
        let a = phase * TAU;
        let mut pose = Pose::rest(skeleton.len());
        // Lowest at double support (twice per cycle), sway over the standing foot.
        pose.root_offset = Vec3::new(0.018 * a.sin(), -0.012 + 0.012 * (2.0 * a).cos(), 0.0);
        rig.turn(&mut pose, "Hips", Quat::from_rotation_y(deg(5.0) * a.sin()));
        rig.turn(&mut pose, "Spine1", Quat::from_rotation_y(deg(-7.0) * a.sin()) * Quat::from_rotation_x(deg(3.0)));
        for (side, offset) in [("Left", 0.0f32), ("Right", std::f32::consts::PI)] {
            let s = a + offset;
            let hip_flexion = deg(24.0) * s.sin() + deg(4.0);
            // The knee bends most in early swing, while the thigh travels forward.
            let knee = deg(6.0) + deg(50.0) * (0.5 + 0.5 * (s - 0.9).cos()).powi(3);
            rig.turn(&mut pose, &format!("{side}UpLeg"), Quat::from_rotation_x(-hip_flexion));
            rig.turn(&mut pose, &format!("{side}Leg"), Quat::from_rotation_x(knee));
            // Ankle keeps the foot roughly level, toes lifting a little in swing.
            rig.turn(&mut pose, &format!("{side}Foot"), Quat::from_rotation_x(0.8 * (hip_flexion - knee)));
        }
        rig.relaxed_arms(&mut pose);
        for (side, offset) in [("Left", std::f32::consts::PI), ("Right", 0.0f32)] {
            let s = a + offset;
            rig.turn(&mut pose, &format!("{side}Arm"), Quat::from_rotation_x(deg(-20.0) * s.sin()));
            rig.turn(
                &mut pose,
                &format!("{side}ForeArm"),
                Quat::from_rotation_x(deg(-12.0) - deg(10.0) * s.sin().max(0.0)),
            );
        }
        // The chest counter-rotates against the pelvis, the neck keeps the head on the path.
        rig.turn(&mut pose, "Spine2", Quat::from_rotation_y(deg(-3.0) * a.sin()));
        rig.turn(&mut pose, "Neck", Quat::from_rotation_y(deg(3.0) * a.sin()));
        rig.turn(&mut pose, "Head", Quat::from_rotation_y(deg(4.0) * a.sin()));
        rig.curl_fingers(&mut pose, "Left", deg(18.0) + deg(6.0) * a.sin());
        rig.curl_fingers(&mut pose, "Right", deg(18.0) - deg(6.0) * a.sin());
        pose
    })
}

/// The walk moving forward (+Z) so that the foot on the ground stays put while the body passes over it: between
/// two frames the root advances by as much as the foot moving backwards (relative to the hips) moves, the stance
/// foot. The in-place walk's poses with the root advancing; the last frame is the first one cycle further on
/// (root motion).
pub fn walk_forward(skeleton: &Skeleton, walk: &Clip) -> Clip {
    let advance = stance_advance(skeleton, walk);
    let poses = walk
        .poses
        .iter()
        .zip(&advance)
        .map(|(p, &z)| {
            let mut p = p.clone();
            p.root_offset.z += z;
            p
        })
        .collect();
    Clip { name: "walk_forward".into(), times: walk.times.clone(), poses }
}

/// How far the root must have moved forward at each frame of an in-place walk for the stance foot to stay put.
fn stance_advance(skeleton: &Skeleton, walk: &Clip) -> Vec<f32> {
    let feet = [crate::body::bone_named(skeleton, "LeftFoot"), crate::body::bone_named(skeleton, "RightFoot")];
    let [Some(left), Some(right)] = feet else {
        return vec![0.0; walk.poses.len()];
    };
    let z: Vec<[f32; 2]> = walk
        .poses
        .iter()
        .map(|p| {
            let w = skeleton.world_transforms(p);
            [w[left].translation.z, w[right].translation.z]
        })
        .collect();
    let mut advance = vec![0.0f32];
    for f in 1..z.len() {
        let backwards = (z[f - 1][0] - z[f][0]).max(z[f - 1][1] - z[f][1]).max(0.0);
        advance.push(advance[f - 1] + backwards);
    }
    advance
}

/// Metres per second the forward walk covers (one cycle's advance over its period).
pub fn walking_speed(skeleton: &Skeleton, walk: &Clip) -> f32 {
    stance_advance(skeleton, walk).last().copied().unwrap_or(0.0) / walk.duration().max(1e-6)
}
