//! The standard clips do what their names say, on bodies of different shapes, and loop seamlessly.

use glam::Vec3;
use lifelike_core::anim::{STANDARD_CLIPS, finger_chain, finger_curl_axis, standard_clips, walking_speed};
use lifelike_core::avatar::stand_on_ground;
use lifelike_core::body::{BodyModel, ShapeParams, Skeleton, skin_vertices};
use lifelike_core::rng::SplitMix64;

const NOSE: usize = 0;
const LEFT_WRIST: usize = 9;
const RIGHT_WRIST: usize = 10;
const LEFT_ANKLE: usize = 15;
const RIGHT_ANKLE: usize = 16;

#[test]
fn idle_wave_and_walk_move_the_body_as_named_and_loop() {
    let model = BodyModel::load_default().unwrap();
    let mut rng = SplitMix64::new(11);
    for _ in 0..3 {
        let mut vertices = model.shape(&ShapeParams::sample_guest(&mut rng));
        stand_on_ground(&mut vertices, model.body_vertex_count);
        let skeleton = Skeleton::from_vertices(&model, &vertices);
        let clips = standard_clips(&skeleton);
        let keypoints_at = |clip: usize, frame: usize| {
            let posed = skin_vertices(&model, &vertices, &skeleton.skinning_matrices(&clips[clip].poses[frame]));
            (model.keypoints(&posed), posed)
        };
        let names: Vec<&str> = clips.iter().map(|c| c.name.as_str()).collect();
        assert_eq!(names, STANDARD_CLIPS);
        for clip in &clips {
            assert!(clip.times.windows(2).all(|w| w[1] > w[0]) && clip.times[0] == 0.0);
            // A whole number of frames at the two rates players use, so the loop ends on a frame.
            for fps in [24.0f32, 30.0] {
                let frames = clip.duration() * fps;
                assert!((frames - frames.round()).abs() < 1e-3, "{}: {frames} frames at {fps} frames/s", clip.name);
            }
            let (first, last) = (clip.poses.first().unwrap(), clip.poses.last().unwrap());
            assert_eq!(first.rotations, last.rotations, "{} loops", clip.name);
            if clip.name != "walk_forward" {
                assert_eq!(first.root_offset, last.root_offset, "{} loops in place", clip.name);
            }
            // Fingers and the spine take part in every clip.
            let moving = |prefix: &str| {
                (0..skeleton.len())
                    .filter(|&b| skeleton.bones[b].name.contains(prefix))
                    .filter(|&b| {
                        clip.poses.iter().any(|p| p.rotations[b].angle_between(clip.poses[0].rotations[b]) > 0.01)
                    })
                    .count()
            };
            let bent = |prefix: &str| {
                (0..skeleton.len())
                    .filter(|&b| skeleton.bones[b].name.contains(prefix))
                    .filter(|&b| clip.poses.iter().any(|p| p.rotations[b].angle_between(glam::Quat::IDENTITY) > 0.05))
                    .count()
            };
            assert!(bent("Hand") >= 30, "{}: {} finger and hand bones bent", clip.name, bent("Hand"));
            assert!(moving("Hand") >= 15, "{}: {} finger and hand bones move", clip.name, moving("Hand"));
            assert!(moving("Spine") + moving("Neck") >= 2, "{}: the spine moves", clip.name);
        }

        // Each hand's four fingers close about axes within 60 degrees of each other: they fan out, so their
        // hinges differ (about 45 degrees from index to pinky on these bodies), but a finger whose bind-pose bend
        // were noise, or bent the other way, would have its axis pointing away from the index finger's.
        for side in ["Left", "Right"] {
            let axes: Vec<Vec3> = ["Index", "Middle", "Ring", "Pinky"]
                .iter()
                .map(|f| finger_curl_axis(&skeleton, finger_chain(&skeleton, side, f).unwrap()).expect("a bent finger"))
                .collect();
            for a in &axes[1..] {
                assert!(a.dot(axes[0]) > 0.5, "{side}: finger axes {axes:?}");
            }
        }

        // The forward walk covers the ground the stride does: the foot in mid-stance stays put.
        let forward = &clips[3];
        let speed = walking_speed(&skeleton, &clips[2]);
        assert!((0.6..1.8).contains(&speed), "walking at {speed} m/s");
        let travelled = forward.poses.last().unwrap().root_offset.z - forward.poses[0].root_offset.z;
        assert!((travelled - speed * forward.duration()).abs() < 1e-4 && travelled > 0.5);
        let left_foot = lifelike_core::body::bone_named(&skeleton, "LeftFoot").unwrap();
        let right_foot = lifelike_core::body::bone_named(&skeleton, "RightFoot").unwrap();
        let foot_z = |frame: usize, bone: usize| skeleton.world_transforms(&forward.poses[frame])[bone].translation.z;
        let n = forward.poses.len() - 1;
        // The left foot is forward at a quarter cycle and back at three quarters: on the ground in between,
        // and the right foot on the ground the half cycle after.
        for (foot, from, to) in [(left_foot, n * 3 / 8, n * 5 / 8), (right_foot, n * 7 / 8, n + n / 8)] {
            // Frames past the end are the next cycle's, one cycle's distance further on.
            let zs: Vec<f32> =
                (from..=to).map(|f| if f > n { foot_z(f - n, foot) + travelled } else { foot_z(f, foot) }).collect();
            let slide = zs.iter().copied().fold(f32::MIN, f32::max) - zs.iter().copied().fold(f32::MAX, f32::min);
            assert!(slide < 0.06, "the planted foot slides {slide} m in mid-stance");
        }

        // Idle: small motion only; the wrists hang below the hips' height.
        for frame in (0..clips[0].poses.len()).step_by(10) {
            let (k, _) = keypoints_at(0, frame);
            assert!(k[LEFT_WRIST].y < k[11].y + 0.05 && k[RIGHT_WRIST].y < k[12].y + 0.05, "idle frame {frame}");
        }

        // Wave: the right hand is above the head for the whole clip and travels side to side.
        let xs: Vec<f32> = (0..clips[1].poses.len())
            .map(|f| {
                let (k, _) = keypoints_at(1, f);
                assert!(k[RIGHT_WRIST].y > k[NOSE].y, "wave frame {f}: right wrist below the head");
                k[RIGHT_WRIST].x
            })
            .collect();
        let travel = xs.iter().cloned().fold(f32::MIN, f32::max) - xs.iter().cloned().fold(f32::MAX, f32::min);
        assert!(travel > 0.1, "the waving hand travels {travel} m");

        // Walk: the feet take turns in front, the body stays above the ground and in place.
        let frames = clips[2].poses.len() - 1;
        let (quarter, _) = keypoints_at(2, frames / 4);
        let (three_quarters, _) = keypoints_at(2, 3 * frames / 4);
        let stride = |k: &[Vec3]| k[LEFT_ANKLE].z - k[RIGHT_ANKLE].z;
        assert!(
            stride(&quarter) > 0.15 && stride(&three_quarters) < -0.15,
            "stride {} / {}",
            stride(&quarter),
            stride(&three_quarters)
        );
        // Arms swing against the legs.
        assert!(
            quarter[RIGHT_WRIST].z > quarter[LEFT_WRIST].z
                && three_quarters[LEFT_WRIST].z > three_quarters[RIGHT_WRIST].z
        );
        for frame in 0..frames {
            let (_, posed) = keypoints_at(2, frame);
            let lowest = posed[..model.body_vertex_count].iter().map(|v| v.y).fold(f32::MAX, f32::min);
            assert!(lowest > -0.04, "walk frame {frame}: a foot sinks {lowest} m into the floor");
        }
    }
}
