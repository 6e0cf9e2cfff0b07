//! Acceptance of the avatar GLB: the Khronos glTF-Validator reports nothing, the gltf crate re-reads the file,
//! and the skin in the file reproduces the bind vertices with the file's own bind transforms.

use glam::{Mat4, Vec3, Vec4};
use lifelike_core::avatar::Avatar;
use lifelike_core::body::{BodyModel, Pose, ShapeParams, StandardPose};
use lifelike_core::rng::SplitMix64;
use lifelike_core::texture::procedural_albedo;
use lifelike_tests::validate_glb;
use std::path::PathBuf;
use std::sync::OnceLock;

fn model() -> &'static BodyModel {
    static MODEL: OnceLock<BodyModel> = OnceLock::new();
    MODEL.get_or_init(|| BodyModel::load_default().expect("shipped body asset loads"))
}

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("lifelike-tests-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

fn avatar(seed: u64) -> Avatar {
    let params = ShapeParams::sample_guest(&mut SplitMix64::new(seed));
    Avatar::from_shape(model(), &params, |v| procedural_albedo(model(), v, seed, 256))
}

fn avatar_glb(seed: u64) -> Vec<u8> {
    avatar(seed).to_glb("test-avatar").expect("export succeeds")
}

fn assert_validates(path: &std::path::Path) {
    let report = validate_glb(path).expect("validator runs");
    assert!(report.errors == 0 && report.warnings == 0, "{}: {report}", path.display());
}

#[test]
fn avatars_of_several_random_shapes_pass_the_khronos_validator_with_no_errors_or_warnings() {
    for seed in [1, 2, 3] {
        let path = scratch(&format!("random-{seed}.glb"));
        let bytes = avatar_glb(seed);
        std::fs::write(&path, &bytes).unwrap();
        assert_validates(&path);
        let (doc, _, _) = gltf::import_slice(&bytes).expect("gltf crate re-reads the file");
        assert_eq!((doc.meshes().count(), doc.skins().count(), doc.animations().count()), (1, 1, 4));
    }
}

#[test]
fn the_file_says_who_owns_the_likeness_and_the_body_models_licence() {
    let params = ShapeParams::sample_guest(&mut SplitMix64::new(5));
    let avatar = Avatar::from_shape(model(), &params, |v| procedural_albedo(model(), v, 5, 64));
    let rights =
        lifelike_core::export::glb::Rights { made_by: Some("Test Booth, Hall 3".into()), ..Default::default() };
    let bytes = avatar.to_glb_with("test-avatar", &rights).unwrap();
    // The JSON chunk as written (the gltf crate drops extras): after the 12-byte header, length then "JSON".
    let length = u32::from_le_bytes(bytes[12..16].try_into().unwrap()) as usize;
    assert_eq!(&bytes[16..20], b"JSON");
    let json: serde_json::Value = serde_json::from_slice(&bytes[20..20 + length]).unwrap();
    let asset = &json["asset"];
    let copyright = asset["copyright"].as_str().expect("asset.copyright");
    assert!(copyright.contains("the person pictured") && copyright.contains("CC0-1.0"), "{copyright}");
    assert!(copyright.contains("Test Booth, Hall 3"), "{copyright}");
    assert!(asset["generator"].as_str().unwrap().starts_with("lifelike "));
    assert_eq!(asset["extras"]["bodyModel"]["licence"], "CC0-1.0");
    assert_eq!(asset["extras"]["likeness"]["owner"], "the person pictured");
    assert_eq!(asset["extras"]["madeBy"], "Test Booth, Hall 3");
    let path = scratch("rights.glb");
    std::fs::write(&path, &bytes).unwrap();
    assert_validates(&path);
}

#[test]
fn the_demo_booth_session_writes_an_avatar_that_passes_the_validator() {
    let options = lifelike_appliance::demo::DemoOptions {
        out_dir: scratch("demo"),
        texture_size: 256,
        render_size: 64,
        resolution: Some((640, 360)),
        geometry: lifelike_core::geometry::GeometryProfile::named("ci"),
        ..Default::default()
    };
    let report = lifelike_appliance::demo::run(&options).expect("demo runs");
    let run = report.session.result.as_ref().expect("the session keeps its result");
    assert_eq!(run.kind, lifelike_core::pipeline::AvatarKind::Clothed, "the demo writes the clothed avatar");
    assert!(report.session.glb.starts_with(options.out_dir.join("usb")), "the avatar goes to the USB stick");
    assert_validates(&report.session.glb);
    for image in &report.session.images {
        let decoded = image::open(image).unwrap_or_else(|e| panic!("{}: {e}", image.display()));
        assert!(decoded.width() >= 64 && decoded.height() >= 64);
    }
}

#[test]
fn the_file_re_reads_and_its_skin_reproduces_the_t_pose_from_the_a_pose_binding() {
    let avatar = avatar(4);
    let bytes = avatar.to_glb("test-avatar").unwrap();
    let (doc, buffers, images) = gltf::import_slice(&bytes).expect("gltf crate reads the file");
    assert_eq!(images.len(), 1, "one albedo texture");
    let names: Vec<&str> = doc.animations().filter_map(|a| a.name()).collect();
    assert_eq!(names, lifelike_core::anim::STANDARD_CLIPS);

    let skin = doc.skins().next().expect("a skin");
    let joints: Vec<gltf::Node> = skin.joints().collect();
    // The body's 52 bones, then Mixamo's 13 leaf joints and the two eyes (67, as Ready Player Me files have).
    assert_eq!(joints.len(), 67);
    for (joint, bone) in joints.iter().zip(&model().bones) {
        assert_eq!(joint.name(), Some(bone.name.as_str()));
    }
    let leaves: Vec<&str> = joints[52..].iter().filter_map(|j| j.name()).collect();
    for leaf in
        ["HeadTop_End", "LeftToe_End", "RightToe_End", "LeftHandThumb4", "RightHandPinky4", "LeftEye", "RightEye"]
    {
        assert!(leaves.contains(&format!("mixamorig:{leaf}").as_str()), "{leaf} in {leaves:?}");
    }
    // Each leaf sits at its parent bone's tail: the head's top above the head joint, toe ends in front.
    let head_top = joints.iter().find(|j| j.name() == Some("mixamorig:HeadTop_End")).unwrap();
    let t = head_top.transform().decomposed().0;
    assert!(t[1] > 0.08 && t[0].abs() < 0.01 && t[2].abs() < 0.01, "HeadTop_End at {t:?} in the head's frame");
    assert!(joints.iter().any(|j| j.name() == Some("mixamorig:Hips")));
    let ibm: Vec<Mat4> = skin
        .reader(|b| Some(&buffers[b.index()]))
        .read_inverse_bind_matrices()
        .expect("inverse bind matrices")
        .map(|m| Mat4::from_cols_array_2d(&m))
        .collect();

    // World transforms of the nodes from their rest TRS, walking down from the scene roots.
    let mut world = vec![Mat4::IDENTITY; doc.nodes().count()];
    fn walk(node: gltf::Node, parent: Mat4, world: &mut [Mat4]) {
        let m = parent * Mat4::from_cols_array_2d(&node.transform().matrix());
        world[node.index()] = m;
        for child in node.children() {
            walk(child, m, world);
        }
    }
    for root in doc.default_scene().expect("a default scene").nodes() {
        walk(root, Mat4::IDENTITY, &mut world);
    }
    let skinning: Vec<Mat4> = joints.iter().zip(&ibm).map(|(j, inv)| world[j.index()] * *inv).collect();

    let mesh_node = doc.nodes().find(|n| n.skin().is_some()).expect("a skinned node");
    assert_eq!(world[mesh_node.index()], Mat4::IDENTITY, "skinned mesh node carries no transform");
    let primitive = mesh_node.mesh().unwrap().primitives().next().unwrap();
    let reader = primitive.reader(|b| Some(&buffers[b.index()]));
    let positions: Vec<Vec3> = reader.read_positions().unwrap().map(Vec3::from).collect();
    let joint_ids: Vec<[u16; 4]> = reader.read_joints(0).unwrap().into_u16().collect();
    let weights: Vec<[f32; 4]> = reader.read_weights(0).unwrap().into_f32().collect();
    assert_eq!(positions.len(), joint_ids.len());
    // The stored vertices are the A-pose binding; the node tree's rest poses them into the project's own T-pose.
    assert_eq!(positions.len(), avatar.mesh.positions.len());
    let t_pose = avatar.posed_mesh(model(), &Pose::standard(&avatar.skeleton, StandardPose::TPose));
    let (mut worst, mut bind) = (0.0f32, 0.0f32);
    for (i, ((p, j), w)) in positions.iter().zip(&joint_ids).zip(&weights).enumerate() {
        let sum: f32 = w.iter().sum();
        assert!((sum - 1.0).abs() < 1e-6);
        bind = bind.max((*p - avatar.mesh.positions[i]).length());
        let skinned: Vec4 = (0..4).map(|k| w[k] * (skinning[j[k] as usize] * p.extend(1.0))).sum();
        worst = worst.max((skinned.truncate() - t_pose.positions[i]).length());
    }
    assert!(bind == 0.0, "the file stores the bind vertices as they are ({bind} m off)");
    assert!(worst <= 1e-5, "the T-pose reproduced within {worst} m");
    eprintln!("the file's rest skins the T-pose within {worst} m");

    // The avatar stands on the ground, Y up, at a human height.
    let (lo, hi) = positions.iter().fold((Vec3::MAX, Vec3::MIN), |(lo, hi), p| (lo.min(*p), hi.max(*p)));
    assert!(lo.y.abs() < 1e-6 && (1.3..2.1).contains(&(hi.y - lo.y)), "{lo} {hi}");
}

#[test]
fn the_simulators_ground_truth_subject_passes_the_validator() {
    let mut config = lifelike_sim::BoothConfig::new(9, lifelike_sim::CameraModel::Webcam720p);
    config.resolution = Some((64, 36));
    config.texture_size = 128;
    let booth = lifelike_sim::SimulatedBooth::new(model(), config);
    let path = scratch("ground-truth.glb");
    std::fs::write(&path, booth.ground_truth_glb().unwrap()).unwrap();
    assert_validates(&path);
}
