//! The VRM 1.0 file in pixiv's three-vrm (tests/browser/vrm.mjs, Debian's Chromium): it loads as VRM 1.0 with
//! every required humanoid bone, the guest as author and the booth's licence, its eyes follow a look-at target,
//! and a VRM Animation the page writes (VRMC_vrm_animation) bends its knee, lowers its arm and lifts its hips.
//! The Khronos validator accepts the file: no errors or warnings (VRMC_vrm is reported as an unknown extension,
//! an info).

use lifelike_core::avatar::Avatar;
use lifelike_core::body::{BodyModel, ShapeParams};
use lifelike_core::export::glb::Rights;
use lifelike_core::export::vrm::{REQUIRED_BONES, VrmLicence};
use lifelike_core::rng::SplitMix64;
use lifelike_core::texture::procedural_albedo;
use lifelike_tests::{SEVERITY_INFO, run_browser_check, validate_glb, workspace_root};
use serde_json::Value;

fn v3(v: &Value) -> [f64; 3] {
    [0, 1, 2].map(|k| v[k].as_f64().unwrap_or(f64::NAN))
}

#[test]
fn the_vrm_loads_in_three_vrm_with_its_humanoid_meta_and_look_at_and_plays_a_vrm_animation() {
    let model = BodyModel::load_default().unwrap();
    let params = ShapeParams::sample_guest(&mut SplitMix64::new(12));
    let avatar = Avatar::from_shape(&model, &params, |v| procedural_albedo(&model, v, 12, 64));
    let rights = Rights { likeness_owner: "Ada Guest".into(), made_by: Some("Lifelike test booth".into()) };
    // Not the defaults, so the test sees the licence travel into the file.
    let licence = VrmLicence {
        avatar_permission: "everyone".into(),
        commercial_usage: "personalProfit".into(),
        credit_notation: "unnecessary".into(),
        allow_redistribution: true,
        modification: "allowModification".into(),
    };
    let out = workspace_root().join("target/test-out/vrm");
    std::fs::create_dir_all(&out).unwrap();
    let path = out.join("avatar.vrm");
    std::fs::write(&path, avatar.to_vrm_with("vrm-test", &rights, &licence).unwrap()).unwrap();

    let validated = validate_glb(&path).unwrap();
    eprintln!("{validated}");
    assert!(validated.errors == 0 && validated.warnings == 0, "{validated}");
    assert!(validated.with_severity(SEVERITY_INFO).all(|m| m.code == "UNSUPPORTED_EXTENSION"), "{validated}");

    let seen = run_browser_check("vrm.mjs", &[&path, &out]).unwrap();
    assert_eq!(seen["ok"], true, "{}", seen["error"]);
    assert!(seen["consoleErrors"].as_array().unwrap().is_empty(), "{}", seen["consoleErrors"]);
    assert!(seen["warnings"].as_array().unwrap().is_empty(), "three-vrm warned: {}", seen["warnings"]);
    assert_eq!(seen["metaVersion"], "1");
    let meta = &seen["meta"];
    assert_eq!(meta["authors"], serde_json::json!(["Ada Guest"]));
    assert!(meta["copyrightInformation"].as_str().unwrap().contains("Lifelike test booth"), "{meta}");
    assert_eq!(meta["licenseUrl"], "https://vrm.dev/licenses/1.0/");
    for (key, value) in [
        ("avatarPermission", "everyone"),
        ("commercialUsage", "personalProfit"),
        ("creditNotation", "unnecessary"),
        ("modification", "allowModification"),
    ] {
        assert_eq!(meta[key], value, "{meta}");
    }
    assert_eq!(meta["allowRedistribution"], true);
    assert_eq!(meta["allowExcessivelySexualUsage"], false);

    let bones: Vec<&str> = seen["bones"].as_array().unwrap().iter().map(|b| b.as_str().unwrap()).collect();
    for required in REQUIRED_BONES {
        assert!(bones.contains(&required), "{required} missing from {bones:?}");
    }
    // Beyond the required: chest, upperChest, neck, shoulders, toes, eyes and 30 finger bones.
    assert_eq!(bones.len(), 15 + 9 + 30, "{bones:?}");
    assert_eq!(seen["boneNodes"]["leftUpperLeg"], "mixamorigLeftUpLeg");
    assert!(
        seen["eyeTurn"].as_f64().unwrap() > 0.05,
        "the eyes did not follow the look-at target: {}",
        seen["eyeTurn"]
    );

    // The animation: the knee bent 90 degrees puts the ankle level with the knee, behind it; the right arm
    // hangs; the hips rise 5 cm scaled from the animation's 1 m hips to the avatar's.
    let (rest, posed) = (&seen["rest"], &seen["posed"]);
    let (knee, ankle) = (v3(&posed["leftLowerLeg"]), v3(&posed["leftFoot"]));
    let shin = (0..3).map(|k| (v3(&rest["leftFoot"])[k] - v3(&rest["leftLowerLeg"])[k]).powi(2)).sum::<f64>().sqrt();
    assert!((ankle[1] - knee[1]).abs() < 0.03 && knee[2] - ankle[2] > 0.9 * shin, "knee {knee:?} ankle {ankle:?}");
    let (shoulder, hand) = (v3(&posed["rightUpperArm"]), v3(&posed["rightHand"]));
    assert!(shoulder[1] - hand[1] > 0.4 && (shoulder[0] - hand[0]).abs() < 0.1, "shoulder {shoulder:?} hand {hand:?}");
    let hips_rest = v3(&rest["hips"])[1];
    let lift = v3(&posed["hips"])[1] - hips_rest;
    assert!((lift - 0.05 * hips_rest).abs() < 0.003, "hips lifted {lift} m, expected {}", 0.05 * hips_rest);
    eprintln!(
        "three-vrm: {} humanoid bones; knee {knee:?} ankle {ankle:?}; hand {:.3} m below the shoulder; hips +{lift:.4} m",
        bones.len(),
        shoulder[1] - hand[1]
    );
}
