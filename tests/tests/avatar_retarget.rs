//! A Mixamo-convention walk on the avatar: tests/browser/retarget.mjs builds a Mixamo-style character of its own
//! (1.83 m, T-pose, Mixamo names and bone frames), walks it with the standing foot flat on the floor, and retargets
//! the walk onto the avatar with three.js's `SkeletonUtils.retargetClip` (options `hip`, `scale`, `fps`, as
//! documented), in Debian's Chromium. The avatar must keep its hips at the walk's height scaled to its own and
//! both feet on the floor whenever the walk plants them.

use lifelike_core::avatar::Avatar;
use lifelike_core::body::{BodyModel, ShapeParams};
use lifelike_core::rng::SplitMix64;
use lifelike_core::texture::procedural_albedo;
use lifelike_tests::{run_browser_check, validate_glb, workspace_root};
use serde_json::Value;

fn f(v: &Value) -> f64 {
    v.as_f64().unwrap_or(f64::NAN)
}

#[test]
fn a_mixamo_convention_walk_retargeted_in_three_js_keeps_the_hips_at_height_and_the_feet_on_the_floor() {
    let model = BodyModel::load_default().unwrap();
    let out = workspace_root().join("target/test-out/retarget");
    std::fs::create_dir_all(&out).unwrap();
    let mut figures = Vec::new();
    // Two guests: a short and a tall one, so the retarget scales both ways from the 1.83 m character.
    for seed in [21, 4] {
        let params = ShapeParams::sample_guest(&mut SplitMix64::new(seed));
        let avatar = Avatar::from_shape(&model, &params, |v| procedural_albedo(&model, v, seed, 64));
        let glb = out.join(format!("avatar-{seed}.glb"));
        std::fs::write(&glb, avatar.to_glb("retarget-test").unwrap()).unwrap();
        let validated = validate_glb(&glb).unwrap();
        assert!(validated.errors == 0 && validated.warnings == 0, "{validated}");

        let seen = run_browser_check("retarget.mjs", &[&glb, &out]).unwrap();
        assert_eq!(seen["ok"], true, "seed {seed}: {}", seen["error"]);
        assert!(seen["consoleErrors"].as_array().unwrap().is_empty(), "{}", seen["consoleErrors"]);
        assert!(seen["warnings"].as_array().unwrap().is_empty(), "three.js warned: {}", seen["warnings"]);
        // Every joint of the avatar but its eyes has its namesake in the Mixamo character.
        let unmatched: Vec<&str> = seen["unmatched"].as_array().unwrap().iter().map(|n| n.as_str().unwrap()).collect();
        assert_eq!(unmatched, ["mixamorigLeftEye", "mixamorigRightEye"], "seed {seed}");
        assert_eq!(seen["finite"], true);
        // Each bone's rest frame agrees with its namesake's about the bone (retargeting copies world rotations;
        // a twisted frame wrings the limb: the body's own frames differ by up to 177 degrees at the toes).
        let twists = seen["twists"].as_object().unwrap();
        assert_eq!(twists.len(), 65);
        let (worst_bone, worst_twist) =
            twists.iter().map(|(b, t)| (b.as_str(), f(t))).max_by(|a, b| a.1.total_cmp(&b.1)).unwrap();
        assert!(
            worst_twist < 10.0,
            "seed {seed}: {worst_bone}'s frame is twisted {worst_twist:.1} degrees from Mixamo's"
        );
        let rest_feet = &seen["restFeet"];
        assert!(f(&rest_feet[0]).abs() < 0.005 && f(&rest_feet[1]).abs() < 0.005, "standing: {rest_feet}");

        let frames = seen["frames"].as_array().unwrap();
        assert!(frames.len() >= 28, "{} frames", frames.len());
        let (mut hips_worst, mut feet_worst, mut contacts) = (0.0f64, 0.0f64, [0usize; 2]);
        for frame in frames {
            let t = f(&frame["time"]);
            let hips = f(&frame["hips"][1]);
            let expected = f(&frame["expectedHipsY"]);
            hips_worst = hips_worst.max((hips - expected).abs());
            assert!(
                (hips - expected).abs() < 0.02,
                "seed {seed} t {t:.3}: hips at {hips:.4} m, expected {expected:.4}"
            );
            // Not turned round, not torn: the left leg on +X, the toes ahead of the ankle.
            assert!(
                f(&frame["leftUpLegX"]) > 0.03 && f(&frame["leftToesAhead"]) > 0.08,
                "seed {seed} t {t:.3}: {frame}"
            );
            for side in 0..2 {
                let foot = f(&frame["feet"][side]);
                assert!(foot > -0.02, "seed {seed} t {t:.3}: foot {side} {foot:.4} m under the floor");
                // The character's ankle at its standing height: that foot is planted in this frame.
                if f(&frame["sourceAnkles"][side]).abs() < 0.002 {
                    contacts[side] += 1;
                    feet_worst = feet_worst.max(foot.abs());
                    assert!(foot.abs() < 0.02, "seed {seed} t {t:.3}: planted foot {side} at {foot:.4} m");
                }
            }
        }
        assert!(contacts[0] >= 8 && contacts[1] >= 8, "seed {seed}: contact frames {contacts:?}");
        figures.push(format!(
            "seed {seed} (hips {:.3} m): frames within {worst_twist:.1} degrees ({worst_bone}), hips within {:.1} mm, \
             planted feet within {:.1} mm over {contacts:?} contact frames",
            f(&seen["targetHipsRest"]),
            hips_worst * 1000.0,
            feet_worst * 1000.0
        ));
    }
    eprintln!("retargeted Mixamo walk: {}", figures.join("; "));
}
