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
    while !text.len().is_multiple_of(4) {
        text.push(b' ');
    }
    let mut bin = bin.to_vec();
    while !bin.len().is_multiple_of(4) {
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

/// A file of two materials (a textured body and a plain-coloured garment, say) is scored with each primitive's
/// own colour: both materials go into one atlas and each primitive's UVs into its material's cell.
#[test]
fn each_primitive_keeps_its_own_material() {
    let (mut json, mut bin) = fixture(QUAD, 1, 2, 4);
    // Material 0: a 2x2 texture, red on the left, green on the right; material 1: blue, no texture.
    let texture =
        image::RgbImage::from_fn(2, 2, |x, _| if x == 0 { image::Rgb([255, 0, 0]) } else { image::Rgb([0, 255, 0]) });
    let mut png = Vec::new();
    texture.write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png).unwrap();
    while bin.len() % 4 != 0 {
        bin.push(0);
    }
    let png_offset = bin.len();
    bin.extend(&png);
    json["buffers"][0]["byteLength"] = json!(bin.len());
    json["bufferViews"]
        .as_array_mut()
        .unwrap()
        .push(json!({"buffer": 0, "byteOffset": png_offset, "byteLength": png.len()}));
    json["images"] = json!([{"bufferView": 6, "mimeType": "image/png"}]);
    json["samplers"] = json!([{"magFilter": 9728, "minFilter": 9728}]);
    json["textures"] = json!([{"source": 0, "sampler": 0}]);
    json["materials"] = json!([
        {"pbrMetallicRoughness": {"baseColorTexture": {"index": 0}}},
        {"pbrMetallicRoughness": {"baseColorFactor": [0.0, 0.0, 1.0, 1.0]}}
    ]);
    let primitive = json["meshes"][0]["primitives"][0].clone();
    let mut textured = primitive.clone();
    textured["material"] = json!(0);
    let mut plain = primitive;
    plain["material"] = json!(1);
    json["meshes"][0]["primitives"] = json!([textured, plain]);
    let (mesh, albedo) = load_mesh_file(&write("two-materials.glb", &json, &bin)).unwrap();
    assert_eq!(mesh.positions.len(), 8);
    assert_eq!((albedo.width / albedo.height, albedo.width % albedo.height), (2, 0), "two cells side by side");
    let colour = |v: usize| albedo.sample(mesh.uvs[v]);
    let near = |a: glam::Vec3, b: glam::Vec3| (a - b).length() < 0.02;
    // The textured primitive: u = 0 on the red side, u = 1 on the green side; the plain one blue everywhere.
    for v in [0, 3] {
        assert!(near(colour(v), glam::Vec3::X), "vertex {v}: {}", colour(v));
    }
    for v in [1, 2] {
        assert!(near(colour(v), glam::Vec3::Y), "vertex {v}: {}", colour(v));
    }
    for v in 4..8 {
        assert!(near(colour(v), glam::Vec3::Z), "vertex {v}: {}", colour(v));
    }
    // One material: its own image and the UVs as written.
    let (one, one_albedo) =
        load_mesh_file(&write("one-material.glb", &fixture(QUAD, 1, 2, 4).0, &fixture(QUAD, 1, 2, 4).1)).unwrap();
    assert_eq!(one.uvs[2], glam::Vec2::new(1.0, 1.0));
    assert_eq!((one_albedo.width, one_albedo.height), (1, 1));
}

/// KHR_mesh_quantization (gltfpack's default output): 16-bit normalized positions placed by their node's scale
/// and translation, 16-bit texture coordinates scaled back by KHR_texture_transform; read as the float file is.
/// A WebP-only texture (EXT_texture_webp) reads as its PNG, and meshopt-compressed views (EXT_meshopt_compression)
/// as the uncompressed file; damaged compressed data is an error naming the file and the view.
#[test]
fn a_quantized_subject_reads_as_its_float_original() {
    let quantize = |v: f32| (v.clamp(0.0, 1.0) * 65535.0).round() as u16;
    // The QUAD as fractions of its box (x: -0.3..0.3, y: 0..1.7, z: 0..0.1), 8-byte stride (6 bytes + padding).
    let mut bin = Vec::new();
    for p in QUAD {
        for (v, (lo, extent)) in p.iter().zip([(-0.3f32, 0.6f32), (0.0, 1.7), (0.0, 0.1)]) {
            bin.extend(quantize((v - lo) / extent).to_le_bytes());
        }
        bin.extend([0, 0]);
    }
    let uv_offset = bin.len();
    // UVs stored at half size; the texture transform's scale 2 restores them.
    for uv in [[0.0f32, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]] {
        for v in uv {
            bin.extend(quantize(v / 2.0).to_le_bytes());
        }
    }
    let index_offset = bin.len();
    for i in [0u16, 1, 2, 0, 2, 3] {
        bin.extend(i.to_le_bytes());
    }
    let texture = image::RgbImage::from_fn(2, 2, |x, y| image::Rgb([200 - 90 * x as u8, 100 + 60 * y as u8, 50]));
    let mut png = Vec::new();
    texture.write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png).unwrap();
    let png_offset = bin.len();
    bin.extend(&png);
    let json = json!({
        "asset": {"version": "2.0"},
        "extensionsUsed": ["KHR_mesh_quantization", "KHR_texture_transform"],
        "extensionsRequired": ["KHR_mesh_quantization", "KHR_texture_transform"],
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        "nodes": [{"mesh": 0, "translation": [-0.3, 0.0, 0.0], "scale": [0.6, 1.7, 0.1]}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0, "TEXCOORD_0": 1}, "indices": 2, "material": 0}]}],
        "materials": [{"pbrMetallicRoughness": {"baseColorTexture": {"index": 0,
            "extensions": {"KHR_texture_transform": {"scale": [2.0, 2.0]}}}}}],
        "textures": [{"source": 0}],
        "images": [{"bufferView": 3, "mimeType": "image/png"}],
        "buffers": [{"byteLength": bin.len()}],
        "bufferViews": [
            {"buffer": 0, "byteOffset": 0, "byteLength": uv_offset, "byteStride": 8},
            {"buffer": 0, "byteOffset": uv_offset, "byteLength": index_offset - uv_offset},
            {"buffer": 0, "byteOffset": index_offset, "byteLength": 12},
            {"buffer": 0, "byteOffset": png_offset, "byteLength": png.len()}
        ],
        "accessors": [
            {"bufferView": 0, "componentType": 5123, "normalized": true, "count": 4, "type": "VEC3",
             "min": [0, 0, 0], "max": [65535, 65535, 65535]},
            {"bufferView": 1, "componentType": 5123, "normalized": true, "count": 4, "type": "VEC2"},
            {"bufferView": 2, "componentType": 5123, "count": 6, "type": "SCALAR"}
        ]
    });
    let (quantized, albedo) = load_mesh_file(&write("quantized.glb", &json, &bin)).unwrap();
    let (float, _) = {
        let (json, bin) = fixture(QUAD, 1, 2, 4);
        load_mesh_file(&write("float.glb", &json, &bin)).unwrap()
    };
    for (q, f) in quantized.positions.iter().zip(&float.positions) {
        assert!(q.distance(*f) < 1e-4, "{q} vs {f}");
    }
    for (q, f) in quantized.uvs.iter().zip(&float.uvs) {
        assert!(q.distance(*f) < 1e-4, "uv {q} vs {f}");
    }
    assert_eq!((albedo.width, albedo.height), (2, 2));

    // The same texture as a lossless WebP only (EXT_texture_webp, no PNG fallback): the same albedo.
    let mut webp = Vec::new();
    texture.write_with_encoder(image::codecs::webp::WebPEncoder::new_lossless(&mut webp)).unwrap();
    let mut webp_bin = bin[..png_offset].to_vec();
    webp_bin.extend(&webp);
    let mut webp_json = json.clone();
    webp_json["extensionsUsed"] = json!(["KHR_mesh_quantization", "KHR_texture_transform", "EXT_texture_webp"]);
    webp_json["extensionsRequired"] = json!(["KHR_mesh_quantization", "KHR_texture_transform", "EXT_texture_webp"]);
    webp_json["textures"] = json!([{"extensions": {"EXT_texture_webp": {"source": 0}}}]);
    webp_json["images"] = json!([{"bufferView": 3, "mimeType": "image/webp"}]);
    webp_json["bufferViews"][3]["byteLength"] = json!(webp.len());
    webp_json["buffers"][0]["byteLength"] = json!(webp_bin.len());
    let (from_webp, webp_albedo) = load_mesh_file(&write("webp.glb", &webp_json, &webp_bin)).unwrap();
    assert_eq!(from_webp.positions, quantized.positions);
    assert_eq!((webp_albedo.width, webp_albedo.height), (2, 2));
    assert_eq!(webp_albedo.pixels, albedo.pixels, "the WebP texture decodes to the PNG's colours");
    assert!(albedo.pixels[0] != albedo.pixels[3], "a texture of four colours");

    // EXT_meshopt_compression as gltfpack writes it: the three mesh views compressed by meshoptimizer's codecs
    // (attributes, triangles; index codec version 1) into the GLB's chunk, their uncompressed place in a fallback
    // buffer without data. Reads as the uncompressed file does.
    use meshopt_rs::index::IndexEncodingVersion;
    use meshopt_rs::vertex::VertexEncodingVersion;
    let positions: Vec<[u8; 8]> = bin[..uv_offset].chunks_exact(8).map(|c| c.try_into().unwrap()).collect();
    let uvs: Vec<[u8; 4]> = bin[uv_offset..index_offset].chunks_exact(4).map(|c| c.try_into().unwrap()).collect();
    let mut packed = Vec::new();
    let mut views = Vec::new();
    let add = |packed: &mut Vec<u8>, bytes: &[u8]| {
        let at = packed.len();
        packed.extend(bytes);
        while !packed.len().is_multiple_of(4) {
            packed.push(0);
        }
        (at, bytes.len())
    };
    let mut scratch = vec![0u8; 4096];
    let n =
        meshopt_rs::vertex::buffer::encode_vertex_buffer(&mut scratch, &positions, VertexEncodingVersion::V0).unwrap();
    views.push(add(&mut packed, &scratch[..n]));
    let n = meshopt_rs::vertex::buffer::encode_vertex_buffer(&mut scratch, &uvs, VertexEncodingVersion::V0).unwrap();
    views.push(add(&mut packed, &scratch[..n]));
    let n = meshopt_rs::index::buffer::encode_index_buffer(&mut scratch, &[0, 1, 2, 0, 2, 3], IndexEncodingVersion::V1)
        .unwrap();
    views.push(add(&mut packed, &scratch[..n]));
    let png_at = packed.len();
    packed.extend(&png);
    let mut meshopt = json.clone();
    meshopt["extensionsUsed"] = json!(["KHR_mesh_quantization", "KHR_texture_transform", "EXT_meshopt_compression"]);
    meshopt["extensionsRequired"] =
        json!(["KHR_mesh_quantization", "KHR_texture_transform", "EXT_meshopt_compression"]);
    meshopt["buffers"] = json!([{"byteLength": packed.len()},
        {"byteLength": 64, "extensions": {"EXT_meshopt_compression": {"fallback": true}}}]);
    let ext = |k: usize, stride: usize, count: usize, mode: &str| {
        json!({"buffer": 0, "byteOffset": views[k].0, "byteLength": views[k].1, "byteStride": stride,
            "count": count, "mode": mode})
    };
    meshopt["bufferViews"] = json!([
        {"buffer": 1, "byteOffset": 0, "byteLength": 32, "byteStride": 8,
         "extensions": {"EXT_meshopt_compression": ext(0, 8, 4, "ATTRIBUTES")}},
        {"buffer": 1, "byteOffset": 32, "byteLength": 16,
         "extensions": {"EXT_meshopt_compression": ext(1, 4, 4, "ATTRIBUTES")}},
        {"buffer": 1, "byteOffset": 48, "byteLength": 12,
         "extensions": {"EXT_meshopt_compression": ext(2, 2, 6, "TRIANGLES")}},
        {"buffer": 0, "byteOffset": png_at, "byteLength": png.len()}
    ]);
    let (decoded, meshopt_albedo) = load_mesh_file(&write("meshopt.glb", &meshopt, &packed)).unwrap();
    assert_eq!(decoded.positions, quantized.positions);
    assert_eq!(decoded.uvs, quantized.uvs);
    assert_eq!(decoded.triangles, quantized.triangles);
    assert_eq!(meshopt_albedo.pixels, albedo.pixels);

    // A compressed view whose bytes are damaged: an error naming the file, the view and the extension.
    let mut damaged = packed.clone();
    damaged[views[0].0] ^= 0xff;
    let path = write("meshopt-damaged.glb", &meshopt, &damaged);
    let err = load_err(&path);
    assert!(err.starts_with(&format!("{}: not a readable glTF file", path.display())), "{err}");
    assert!(err.contains("bufferView 0 (EXT_meshopt_compression)"), "{err}");
}

/// A real gltfpack file: the project's own avatar export (a checked texture on the default body) through
/// meshoptimizer's gltfpack 0.24 (`-c`: meshopt compression and quantization; `-cc`: the higher compression
/// level), read back as the original within the quantization (16-bit positions over 1.7 m: 0.03 mm; 1 mm allowed),
/// with the same vertices, triangles and texture.
#[test]
fn a_gltfpack_compressed_avatar_reads_as_the_original() {
    use glam::Vec3;
    let tools = std::env::var_os("LIFELIKE_TOOLS_DIR")
        .expect("LIFELIKE_TOOLS_DIR is not set: run the tests with the env `cargo xtask setup` prints");
    let gltfpack = PathBuf::from(tools).join("gltfpack/node_modules/.bin/gltfpack");
    let body = lifelike_core::body::BodyModel::load_default().unwrap();
    let avatar = lifelike_core::avatar::Avatar::from_shape(&body, &Default::default(), |_| {
        let mut t = lifelike_core::image::LinearImage::new(64, 64, Vec3::splat(0.1));
        for y in 0..64 {
            for x in 0..64 {
                if (x / 8 + y / 8) % 2 == 0 {
                    t.set(x, y, Vec3::new(0.8, 0.3, 0.1));
                }
            }
        }
        t
    });
    let original = scratch("gltfpack-in.glb");
    std::fs::write(&original, avatar.to_glb("gltfpack").unwrap()).unwrap();
    let (mesh, albedo) = load_mesh_file(&original).unwrap();
    let bounds = |m: &lifelike_core::mesh::SkinnedMesh| {
        m.positions.iter().fold((Vec3::INFINITY, Vec3::NEG_INFINITY), |(l, h), p| (l.min(*p), h.max(*p)))
    };
    for level in ["-c", "-cc"] {
        let packed = scratch(&format!("gltfpack{level}.glb"));
        let out = std::process::Command::new(&gltfpack)
            .arg("-i")
            .arg(&original)
            .arg("-o")
            .arg(&packed)
            .arg(level)
            .output()
            .unwrap_or_else(|e| panic!("{}: {e}", gltfpack.display()));
        assert!(out.status.success(), "gltfpack {level}: {}", String::from_utf8_lossy(&out.stderr));
        let json = String::from_utf8_lossy(&std::fs::read(&packed).unwrap()[..2000]).into_owned();
        assert!(json.contains("EXT_meshopt_compression") && json.contains("KHR_mesh_quantization"), "{json}");
        let (read, read_albedo) = load_mesh_file(&packed).unwrap_or_else(|e| panic!("gltfpack {level}: {e}"));
        assert_eq!((read.positions.len(), read.triangles.len()), (mesh.positions.len(), mesh.triangles.len()));
        let ((a0, a1), (b0, b1)) = (bounds(&mesh), bounds(&read));
        assert!(a0.distance(b0) < 1e-3 && a1.distance(b1) < 1e-3, "{level}: bounds {a0} {a1} vs {b0} {b1}");
        assert_eq!(read_albedo.pixels, albedo.pixels, "{level}: the texture");
    }
}
