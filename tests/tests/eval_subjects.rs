//! Evaluation subjects from files: every fault a subject file can carry is an error naming the file (no panic),
//! and a file subject's booth seed comes from its name, not its place in the list. The GLB fixtures are written
//! here: one skinned triangle pair (a 1.7 m tall quad, two joints), then broken one fault at a time.

use lifelike_appliance::eval::subjects::file_seed;
use lifelike_appliance::eval::{SubjectSpec, load_mesh_file};
use serde_json::{Value, json};
use std::path::{Path, PathBuf};

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("lifelike-eval-subjects-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

/// A GLB container of `json` and one binary chunk.
fn glb(json: &Value, bin: &[u8]) -> Vec<u8> {
    let mut text = serde_json::to_vec(json).unwrap();
    while text.len() % 4 != 0 {
        text.push(b' ');
    }
    let mut bin = bin.to_vec();
    while bin.len() % 4 != 0 {
        bin.push(0);
    }
    let mut out = Vec::new();
    out.extend(b"glTF");
    out.extend(2u32.to_le_bytes());
    out.extend(((12 + 8 + text.len() + 8 + bin.len()) as u32).to_le_bytes());
    out.extend((text.len() as u32).to_le_bytes());
    out.extend(b"JSON");
    out.extend(&text);
    out.extend((bin.len() as u32).to_le_bytes());
    out.extend(b"BIN\0");
    out.extend(&bin);
    out
}

/// Binary data of the fixture: 4 positions, 4 UVs (only `uv_count` of them are listed), 4 JOINTS_0 (u8), 4
/// WEIGHTS_0, 2 inverse-bind matrices, 6 indices; and the glTF JSON describing them.
fn fixture(positions: [[f32; 3]; 4], joint_of_vertex_3: u8, ibm_count: usize, uv_count: usize) -> (Value, Vec<u8>) {
    let mut bin = Vec::new();
    let f32s = |bin: &mut Vec<u8>, v: &[f32]| v.iter().for_each(|x| bin.extend(x.to_le_bytes()));
    for p in positions {
        f32s(&mut bin, &p);
    }
    let uv_offset = bin.len();
    f32s(&mut bin, &[0.0, 0.0, 1.0, 0.0, 1.0, 1.0, 0.0, 1.0]);
    let joints_offset = bin.len();
    for j in [0, 0, 1, joint_of_vertex_3] {
        bin.extend([j, 0, 0, 0]);
    }
    let weights_offset = bin.len();
    for _ in 0..4 {
        f32s(&mut bin, &[1.0, 0.0, 0.0, 0.0]);
    }
    let ibm_offset = bin.len();
    for joint in 0..2 {
        // Joint 1 sits 1 m up: its inverse bind moves down by 1 m.
        let y = if joint == 1 { -1.0 } else { 0.0 };
        f32s(&mut bin, &[1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, y, 0.0, 1.0]);
    }
    let index_offset = bin.len();
    for i in [0u16, 1, 2, 0, 2, 3] {
        bin.extend(i.to_le_bytes());
    }
    let (lo, hi) = positions.iter().fold(([f32::MAX; 3], [f32::MIN; 3]), |(mut lo, mut hi), p| {
        for a in 0..3 {
            lo[a] = lo[a].min(p[a]);
            hi[a] = hi[a].max(p[a]);
        }
        (lo, hi)
    });
    let json = json!({
        "asset": {"version": "2.0"},
        "scene": 0,
        "scenes": [{"nodes": [0, 1]}],
        "nodes": [
            {"mesh": 0, "skin": 0},
            {"name": "Hips", "children": [2]},
            {"name": "Spine", "translation": [0.0, 1.0, 0.0]}
        ],
        "skins": [{"joints": [1, 2], "inverseBindMatrices": 4}],
        "meshes": [{"primitives": [{
            "attributes": {"POSITION": 0, "TEXCOORD_0": 1, "JOINTS_0": 2, "WEIGHTS_0": 3},
            "indices": 5
        }]}],
        "buffers": [{"byteLength": bin.len()}],
        "bufferViews": [
            {"buffer": 0, "byteOffset": 0, "byteLength": uv_offset},
            {"buffer": 0, "byteOffset": uv_offset, "byteLength": joints_offset - uv_offset},
            {"buffer": 0, "byteOffset": joints_offset, "byteLength": weights_offset - joints_offset},
            {"buffer": 0, "byteOffset": weights_offset, "byteLength": ibm_offset - weights_offset},
            {"buffer": 0, "byteOffset": ibm_offset, "byteLength": index_offset - ibm_offset},
            {"buffer": 0, "byteOffset": index_offset, "byteLength": 12}
        ],
        "accessors": [
            {"bufferView": 0, "componentType": 5126, "count": 4, "type": "VEC3", "min": lo, "max": hi},
            {"bufferView": 1, "componentType": 5126, "count": uv_count, "type": "VEC2"},
            {"bufferView": 2, "componentType": 5121, "count": 4, "type": "VEC4"},
            {"bufferView": 3, "componentType": 5126, "count": 4, "type": "VEC4"},
            {"bufferView": 4, "componentType": 5126, "count": ibm_count, "type": "MAT4"},
            {"bufferView": 5, "componentType": 5123, "count": 6, "type": "SCALAR"}
        ]
    });
    (json, bin)
}

const QUAD: [[f32; 3]; 4] = [[-0.3, 0.0, 0.0], [0.3, 0.0, 0.0], [0.3, 1.7, 0.1], [-0.3, 1.7, 0.1]];

fn write(name: &str, json: &Value, bin: &[u8]) -> PathBuf {
    let path = scratch(name);
    std::fs::write(&path, glb(json, bin)).unwrap();
    path
}

fn load_err(path: &Path) -> String {
    match load_mesh_file(path) {
        Ok(_) => panic!("{} loads, but it is broken", path.display()),
        Err(e) => e,
    }
}

#[test]
fn the_sound_fixture_loads_skinned_and_stood_on_the_floor() {
    let (json, bin) = fixture(QUAD, 1, 2, 4);
    let (mesh, _) = load_mesh_file(&write("sound.glb", &json, &bin)).unwrap();
    assert_eq!((mesh.positions.len(), mesh.triangles.len()), (4, 2));
    let lo = mesh.positions.iter().map(|p| p.y).fold(f32::MAX, f32::min);
    let hi = mesh.positions.iter().map(|p| p.y).fold(f32::MIN, f32::max);
    // Skinned by the rest pose (joint world times inverse bind = identity here): the quad as written, on y = 0.
    assert!(lo.abs() < 1e-6 && (hi - 1.7).abs() < 1e-5, "{lo} {hi}");
}

#[test]
fn a_joints_index_past_the_skin_is_an_error_naming_the_file() {
    let (json, bin) = fixture(QUAD, 7, 2, 4);
    let path = write("bad-joint.glb", &json, &bin);
    assert_eq!(
        load_err(&path),
        format!("{}: mesh 0 primitive 0: JOINTS_0 names joint 7, but its skin has 2 joints", path.display())
    );
}

#[test]
fn fewer_inverse_bind_matrices_than_joints_is_an_error_naming_the_file() {
    let (json, bin) = fixture(QUAD, 1, 1, 4);
    let path = write("short-ibm.glb", &json, &bin);
    assert_eq!(load_err(&path), format!("{}: skin 0 has 1 inverse-bind matrices for 2 joints", path.display()));
}

#[test]
fn a_node_cycle_is_an_error_naming_the_file() {
    let (mut json, bin) = fixture(QUAD, 1, 2, 4);
    // Spine lists Hips as its child: Hips -> Spine -> Hips.
    json["nodes"][2]["children"] = json!([1]);
    let path = write("cycle.glb", &json, &bin);
    let err = load_err(&path);
    assert_eq!(
        err,
        format!(
            "{}: node 1 is reached twice in the scene's node tree (a cycle, or a node with two parents)",
            path.display()
        )
    );
}

#[test]
fn a_zero_extent_mesh_is_an_error_naming_the_file() {
    let (json, bin) = fixture([[0.2, 0.5, 0.0]; 4], 1, 2, 4);
    let path = write("point.glb", &json, &bin);
    assert_eq!(
        load_err(&path),
        format!("{}: the mesh spans 0.000 x 0.000 x 0.000 m (x, y, z): not a person in metres, Y up", path.display())
    );
}

#[test]
fn a_uv_count_unlike_the_position_count_is_an_error_naming_the_file() {
    let (json, bin) = fixture(QUAD, 1, 2, 3);
    let path = write("short-uv.glb", &json, &bin);
    assert_eq!(load_err(&path), format!("{}: mesh 0 primitive 0: 3 TEXCOORD_0 values for 4 positions", path.display()));
}

#[test]
fn a_file_subjects_seed_comes_from_its_name_not_its_place() {
    let a = SubjectSpec::File("subjects/alice.glb".into());
    let b = SubjectSpec::File("elsewhere/bob.glb".into());
    // The same name in another folder is the same subject; different names get different booths.
    assert_eq!(file_seed(Path::new("subjects/alice.glb")), file_seed(Path::new("/tmp/alice.glb")));
    assert_ne!(file_seed(Path::new("alice.glb")), file_seed(Path::new("bob.glb")));
    let seeds = |list: &[&SubjectSpec]| -> Vec<u64> {
        list.iter()
            .map(|s| match s {
                SubjectSpec::File(p) => file_seed(p),
                _ => unreachable!(),
            })
            .collect()
    };
    let (forward, backward) = (seeds(&[&a, &b]), seeds(&[&b, &a]));
    assert_eq!((forward[0], forward[1]), (backward[1], backward[0]));
    // Clear of the simulated guests' seeds (sets use 101-210).
    assert!(forward.iter().all(|&s| s >= 1_000_000));
}
