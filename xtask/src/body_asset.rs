//! `cargo xtask body-asset`: converts the MakeHuman/MPFB2 data inside the `anny==0.6.2` wheel (CC0) into the
//! committed asset `assets/body/` that `lifelike_core::body` loads. Reading straight from the wheel (no unpacking)
//! and writing with fixed ordering and quantisation makes the output reproducible byte for byte.
//!
//! Output, read by `core/src/body/asset.rs` (keep both in step):
//! - `hm08.json`: header: counts, sections of `hm08.bin` (name, dtype, shape, byte offset), bones, targets,
//!   keypoint names, and the sha256 of every source file.
//! - `hm08.bin`: little-endian arrays, each section 8-byte aligned.
//! - `NOTICE`: provenance and the CC0 dedication of the data.

use flate2::read::GzDecoder;
use serde_json::{Map, Value, json};
use sha2::{Digest, Sha256};
use std::collections::{BTreeMap, BTreeSet};
use std::io::{Cursor, Read};
use std::path::{Path, PathBuf};
use std::process::Command;

type Result<T> = std::result::Result<T, String>;

const WHEEL_NAME: &str = "anny-0.6.2-py3-none-any.whl";
const WHEEL_SHA256: &str = "bad70bdc2be0dfa9880d60129c3a1339678f08f493184f637dc2825c3e27b8d2";
const MPFB2: &str = "anny/data/mpfb2/";
/// Vertices 0..BODY_VERTICES of base.obj are the body; the rest is helper geometry (BODY.md).
const BODY_VERTICES: usize = 13_380;
const BODY_QUADS: usize = 13_378;
/// MakeHuman data is in decimetres.
const METRES_PER_SOURCE_UNIT: f64 = 0.1;
const KEYPOINT_NAMES: [&str; 23] = [
    "nose",
    "left_eye",
    "right_eye",
    "left_ear",
    "right_ear",
    "left_shoulder",
    "right_shoulder",
    "left_elbow",
    "right_elbow",
    "left_wrist",
    "right_wrist",
    "left_hip",
    "right_hip",
    "left_knee",
    "right_knee",
    "left_ankle",
    "right_ankle",
    "left_big_toe",
    "right_big_toe",
    "left_small_toe",
    "right_small_toe",
    "left_heel",
    "right_heel",
];
/// Macro targets kept: the factor lists of anny's macrodetails (newborn is derived from baby by anny, not stored).
const MACRO_TARGET_DIRS: [&str; 3] =
    ["targets/macrodetails/", "targets/macrodetails/height/", "targets/macrodetails/proportions/"];
const OUTPUT_FILES: [&str; 3] = ["hm08.json", "hm08.bin", "NOTICE"];

pub fn run(root: &Path, check: bool) -> Result<()> {
    let wheel_path = fetch_wheel(root)?;
    let started = std::time::Instant::now();
    let outputs = convert(&wheel_path)?;
    let committed = root.join("assets/body");
    if check {
        for (name, bytes) in OUTPUT_FILES.iter().zip(&outputs) {
            let path = committed.join(name);
            let existing =
                std::fs::read(&path).map_err(|e| format!("cannot read committed {}: {e}", path.display()))?;
            if &existing != bytes {
                return Err(format!(
                    "{} differs from what the converter makes from {WHEEL_NAME} (committed {} bytes sha256 {}, converted {} bytes sha256 {}); \
                     run `cargo xtask body-asset` and commit, or fix the converter",
                    path.display(),
                    existing.len(),
                    hex_sha256(&existing),
                    bytes.len(),
                    hex_sha256(bytes)
                ));
            }
        }
        println!(
            "body asset: reproduced byte for byte from {WHEEL_NAME} in {:.1} s (hm08.bin sha256 {})",
            started.elapsed().as_secs_f64(),
            hex_sha256(&outputs[1])
        );
    } else {
        std::fs::create_dir_all(&committed).map_err(|e| format!("cannot create {}: {e}", committed.display()))?;
        for (name, bytes) in OUTPUT_FILES.iter().zip(&outputs) {
            let path = committed.join(name);
            std::fs::write(&path, bytes).map_err(|e| format!("cannot write {}: {e}", path.display()))?;
            println!("wrote {} ({} bytes)", path.display(), bytes.len());
        }
    }
    Ok(())
}

/// Downloads the wheel once into target/tools/wheels and checks its digest.
fn fetch_wheel(root: &Path) -> Result<PathBuf> {
    let dir = root.join("target/tools/wheels");
    let path = dir.join(WHEEL_NAME);
    if !path.exists() {
        println!("downloading anny==0.6.2 from PyPI (47.7 MB, once)");
        let status = Command::new("python3")
            .args(["-m", "pip", "download", "--no-deps", "--quiet", "anny==0.6.2", "-d"])
            .arg(&dir)
            .status()
            .map_err(|e| format!("cannot run python3 -m pip: {e}"))?;
        if !status.success() {
            return Err(format!("`python3 -m pip download --no-deps anny==0.6.2 -d {}` failed", dir.display()));
        }
    }
    let bytes = std::fs::read(&path).map_err(|e| format!("cannot read {}: {e}", path.display()))?;
    let digest = hex_sha256(&bytes);
    if digest != WHEEL_SHA256 {
        return Err(format!("{} has sha256 {digest}, expected {WHEEL_SHA256}; delete it and retry", path.display()));
    }
    Ok(path)
}

fn hex_sha256(bytes: &[u8]) -> String {
    Sha256::digest(bytes).iter().map(|b| format!("{b:02x}")).collect()
}

/// Files read from the wheel, with their digests recorded for the header.
struct Wheel {
    archive: zip::ZipArchive<std::fs::File>,
    sources: BTreeMap<String, String>,
}

impl Wheel {
    fn read(&mut self, name: &str) -> Result<Vec<u8>> {
        let mut entry = self.archive.by_name(name).map_err(|e| format!("{name} not in {WHEEL_NAME}: {e}"))?;
        let mut bytes = Vec::with_capacity(entry.size() as usize);
        entry.read_to_end(&mut bytes).map_err(|e| format!("cannot read {name}: {e}"))?;
        self.sources.insert(name.to_string(), hex_sha256(&bytes));
        Ok(bytes)
    }

    fn read_text(&mut self, name: &str) -> Result<String> {
        String::from_utf8(self.read(name)?).map_err(|_| format!("{name} is not UTF-8"))
    }

    fn read_json(&mut self, name: &str) -> Result<Value> {
        serde_json::from_slice(&self.read(name)?).map_err(|e| format!("{name}: {e}"))
    }

    fn names_under(&self, dir: &str) -> Vec<String> {
        let mut names: Vec<String> = self
            .archive
            .file_names()
            .filter(|n| n.starts_with(dir) && n.ends_with(".target.gz") && !n[dir.len()..].contains('/'))
            .map(str::to_string)
            .collect();
        names.sort();
        names
    }
}

struct Obj {
    positions: Vec<[f64; 3]>,
    uvs: Vec<[f64; 2]>,
    /// Per face: (vertex, uv) corners, 0-based.
    faces: Vec<Vec<(usize, usize)>>,
}

fn parse_obj(text: &str) -> Result<Obj> {
    let mut obj = Obj { positions: Vec::new(), uvs: Vec::new(), faces: Vec::new() };
    for (line_no, line) in text.lines().enumerate() {
        let mut parts = line.split_whitespace();
        let bad = |what: &str| format!("base.obj line {}: {what}", line_no + 1);
        match parts.next() {
            Some("v") => {
                let v: Vec<f64> =
                    parts.take(3).map(|s| s.parse().map_err(|_| bad("bad vertex"))).collect::<Result<_>>()?;
                obj.positions.push(v.try_into().map_err(|_| bad("vertex needs 3 numbers"))?);
            }
            Some("vt") => {
                let t: Vec<f64> = parts.take(2).map(|s| s.parse().map_err(|_| bad("bad uv"))).collect::<Result<_>>()?;
                obj.uvs.push(t.try_into().map_err(|_| bad("uv needs 2 numbers"))?);
            }
            Some("f") => {
                let corners = parts
                    .map(|c| {
                        let mut it = c.split('/');
                        let v: usize = it.next().and_then(|s| s.parse().ok()).ok_or_else(|| bad("bad face vertex"))?;
                        let t: usize =
                            it.next().and_then(|s| s.parse().ok()).ok_or_else(|| bad("face corner without uv"))?;
                        Ok((v - 1, t - 1))
                    })
                    .collect::<Result<Vec<_>>>()?;
                obj.faces.push(corners);
            }
            _ => {}
        }
    }
    Ok(obj)
}

fn parse_target(bytes: &[u8], name: &str) -> Result<Vec<(usize, [f64; 3])>> {
    let mut text = String::new();
    GzDecoder::new(bytes).read_to_string(&mut text).map_err(|e| format!("{name}: not gzip text: {e}"))?;
    let mut entries = Vec::new();
    for line in text.lines() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let p: Vec<&str> = line.split_whitespace().collect();
        let parse = |s: &str| s.parse::<f64>().map_err(|_| format!("{name}: bad line `{line}`"));
        if p.len() != 4 {
            return Err(format!("{name}: bad line `{line}`"));
        }
        let index = p[0].parse::<usize>().map_err(|_| format!("{name}: bad index in `{line}`"))?;
        entries.push((index, [parse(p[1])?, parse(p[2])?, parse(p[3])?]));
    }
    Ok(entries)
}

/// Little-endian sections, 8-byte aligned, described in the header.
#[derive(Default)]
struct Blob {
    bytes: Vec<u8>,
    sections: Map<String, Value>,
}

impl Blob {
    fn add(&mut self, name: &str, dtype: &str, shape: &[usize], data: Vec<u8>) {
        while !self.bytes.len().is_multiple_of(8) {
            self.bytes.push(0);
        }
        let expected: usize = shape.iter().product::<usize>() * dtype_size(dtype);
        assert_eq!(expected, data.len(), "section {name}: shape does not match data");
        self.sections.insert(
            name.to_string(),
            json!({"dtype": dtype, "shape": shape, "offset": self.bytes.len(), "bytes": data.len()}),
        );
        self.bytes.extend_from_slice(&data);
    }
}

fn dtype_size(dtype: &str) -> usize {
    match dtype {
        "u8" => 1,
        "u16" | "i16" => 2,
        "u32" | "f32" => 4,
        _ => panic!("unknown dtype {dtype}"),
    }
}

fn f32_bytes(values: impl IntoIterator<Item = f64>) -> Vec<u8> {
    values.into_iter().flat_map(|v| (v as f32).to_le_bytes()).collect()
}

fn u32_bytes(values: impl IntoIterator<Item = usize>) -> Vec<u8> {
    values.into_iter().flat_map(|v| u32::try_from(v).expect("index fits u32").to_le_bytes()).collect()
}

fn convert(wheel_path: &Path) -> Result<[Vec<u8>; 3]> {
    let file = std::fs::File::open(wheel_path).map_err(|e| format!("cannot open {}: {e}", wheel_path.display()))?;
    let archive = zip::ZipArchive::new(file).map_err(|e| format!("{}: not a zip: {e}", wheel_path.display()))?;
    let mut wheel = Wheel { archive, sources: BTreeMap::new() };
    let p = |rel: &str| format!("{MPFB2}{rel}");

    let obj = parse_obj(&wheel.read_text(&p("3dobjs/base.obj"))?)?;
    let groups = wheel.read_json(&p("mesh_metadata/basemesh_vertex_groups.json"))?;
    let rig = wheel.read_json(&p("rigs/standard/rig.mixamo.json"))?;
    let weights_json = wheel.read_json(&p("rigs/standard/weights.mixamo.json"))?;
    let mirror_text = wheel.read_text(&p("mesh_metadata/hm08.mirror"))?;
    let licence = wheel.read_text(&p("LICENSE.md"))?;
    let coco = wheel.read("anny/data/keypoints/coco.pth")?;
    if obj.positions.len() != 19_158 || obj.faces.len() < BODY_QUADS {
        return Err(format!(
            "base.obj: {} vertices, {} faces; expected the hm08 base mesh",
            obj.positions.len(),
            obj.faces.len()
        ));
    }

    // Bones in parent-first order: depth first from the root, children by name.
    let bones_json = rig["bones"].as_object().ok_or("rig.mixamo.json: no bones")?;
    let mut children: BTreeMap<&str, Vec<&str>> = BTreeMap::new();
    let mut roots = Vec::new();
    for (name, bone) in bones_json {
        match bone["parent"].as_str().unwrap_or("") {
            "" => roots.push(name.as_str()),
            parent => children.entry(parent).or_default().push(name.as_str()),
        }
    }
    if roots.len() != 1 {
        return Err(format!("rig.mixamo.json: expected one root bone, found {roots:?}"));
    }
    let mut bone_order = Vec::new();
    let mut stack = vec![roots[0]];
    while let Some(name) = stack.pop() {
        bone_order.push(name);
        if let Some(kids) = children.get(name) {
            stack.extend(kids.iter().rev());
        }
    }
    let bone_index: BTreeMap<&str, usize> = bone_order.iter().enumerate().map(|(i, n)| (*n, i)).collect();

    // Source vertices each bone end is the mean of.
    let group_vertices = |name: &str| -> Result<Vec<usize>> {
        let ranges = groups[name].as_array().ok_or_else(|| format!("vertex group {name} missing"))?;
        let mut out = Vec::new();
        for r in ranges {
            let (a, b) = (r[0].as_u64().ok_or("bad range")?, r[1].as_u64().ok_or("bad range")?);
            out.extend(a as usize..=b as usize);
        }
        Ok(out)
    };
    let mut bone_ends: Vec<[(String, Vec<usize>); 2]> = Vec::new();
    for name in &bone_order {
        let bone = &bones_json[*name];
        let end = |key: &str| -> Result<(String, Vec<usize>)> {
            let e = &bone[key];
            let strategy = e["strategy"].as_str().unwrap_or("");
            let vertices = match strategy {
                "CUBE" => group_vertices(e["cube_name"].as_str().ok_or("CUBE without cube_name")?)?,
                "MEAN" => e["vertex_indices"]
                    .as_array()
                    .ok_or("MEAN without vertex_indices")?
                    .iter()
                    .map(|v| v.as_u64().unwrap_or(u64::MAX) as usize)
                    .collect(),
                "VERTEX" => vec![e["vertex_index"].as_u64().ok_or("VERTEX without vertex_index")? as usize],
                other => return Err(format!("bone {name}: unknown strategy {other:?}")),
            };
            if vertices.is_empty() || vertices.iter().any(|&v| v >= obj.positions.len()) {
                return Err(format!("bone {name} {key}: bad vertex list"));
            }
            Ok((strategy.to_string(), vertices))
        };
        bone_ends.push([end("head")?, end("tail")?]);
    }

    // Keypoint regressors: raw float32 arrays inside the torch zip (BODY.md).
    let mut coco_zip = zip::ZipArchive::new(Cursor::new(coco)).map_err(|e| format!("coco.pth: not a zip: {e}"))?;
    let coco_names: Vec<String> = coco_zip.file_names().map(str::to_string).collect();
    let mut keypoints: Vec<Vec<(usize, f32)>> = Vec::new();
    for k in 0..KEYPOINT_NAMES.len() {
        let suffix = format!("/data/{k}");
        let name =
            coco_names.iter().find(|n| n.ends_with(&suffix)).ok_or_else(|| format!("coco.pth: no entry data/{k}"))?;
        let mut raw = Vec::new();
        coco_zip.by_name(name).map_err(|e| e.to_string())?.read_to_end(&mut raw).map_err(|e| e.to_string())?;
        if raw.len() != obj.positions.len() * 4 {
            return Err(format!("coco.pth data/{k}: {} bytes, expected {}", raw.len(), obj.positions.len() * 4));
        }
        let sparse = raw
            .chunks_exact(4)
            .enumerate()
            .map(|(v, b)| (v, f32::from_le_bytes([b[0], b[1], b[2], b[3]])))
            .filter(|&(_, w)| w != 0.0)
            .collect();
        keypoints.push(sparse);
    }

    // The model's vertices: the body, then the helper vertices that joints and keypoints are computed from.
    let mut helpers = BTreeSet::new();
    for ends in &bone_ends {
        for (_, vs) in ends {
            helpers.extend(vs.iter().copied().filter(|&v| v >= BODY_VERTICES));
        }
    }
    for kp in &keypoints {
        helpers.extend(kp.iter().map(|&(v, _)| v).filter(|&v| v >= BODY_VERTICES));
    }
    let source_of: Vec<usize> = (0..BODY_VERTICES).chain(helpers.iter().copied()).collect();
    let mut model_index = vec![usize::MAX; obj.positions.len()];
    for (m, &s) in source_of.iter().enumerate() {
        model_index[s] = m;
    }
    let n_model = source_of.len();

    let mut blob = Blob::default();
    blob.add(
        "template_positions",
        "f32",
        &[n_model, 3],
        f32_bytes(source_of.iter().flat_map(|&s| obj.positions[s].map(|c| c * METRES_PER_SOURCE_UNIT))),
    );
    blob.add("helper_source_vertices", "u32", &[n_model - BODY_VERTICES], u32_bytes(helpers.iter().copied()));

    // Body triangles (quads split along their first diagonal) with their UV corners; glTF's v runs downwards.
    let mut tri_vertices = Vec::new();
    let mut tri_uvs = Vec::new();
    let mut max_uv = 0;
    for face in &obj.faces[..BODY_QUADS] {
        if face.iter().any(|&(v, _)| v >= BODY_VERTICES) {
            return Err("base.obj: a body face uses a helper vertex".into());
        }
        for k in 1..face.len() - 1 {
            for &(v, t) in [face[0], face[k], face[k + 1]].iter() {
                tri_vertices.push(v);
                tri_uvs.push(t);
                max_uv = max_uv.max(t);
            }
        }
    }
    let n_tris = tri_vertices.len() / 3;
    blob.add("triangle_vertices", "u32", &[n_tris, 3], u32_bytes(tri_vertices));
    blob.add("triangle_uvs", "u32", &[n_tris, 3], u32_bytes(tri_uvs));
    blob.add("uvs", "f32", &[max_uv + 1, 2], f32_bytes(obj.uvs[..=max_uv].iter().flat_map(|t| [t[0], 1.0 - t[1]])));

    // Mirror twins of the body vertices.
    let mut mirror = vec![usize::MAX; BODY_VERTICES];
    for line in mirror_text.lines() {
        let p: Vec<&str> = line.split_whitespace().collect();
        if p.len() < 2 {
            continue;
        }
        let (a, b): (usize, usize) =
            (p[0].parse().map_err(|_| "hm08.mirror: bad line")?, p[1].parse().map_err(|_| "hm08.mirror: bad line")?);
        if a < BODY_VERTICES {
            if b >= BODY_VERTICES {
                return Err(format!("hm08.mirror: body vertex {a} mirrors helper vertex {b}"));
            }
            mirror[a] = b;
        }
    }
    if mirror.contains(&usize::MAX) {
        return Err("hm08.mirror does not cover every body vertex".into());
    }
    blob.add("mirror", "u32", &[BODY_VERTICES], u32_bytes(mirror));

    // Skin: the four largest influences per vertex, renormalised (the source sums are 0.2..1.5).
    let weights = weights_json["weights"].as_object().ok_or("weights.mixamo.json: no weights")?;
    let mut influences: Vec<Vec<(usize, f64)>> = vec![Vec::new(); n_model];
    for (bone, list) in weights {
        let b = *bone_index.get(bone.as_str()).ok_or_else(|| format!("weights for unknown bone {bone}"))?;
        for pair in list.as_array().ok_or("bad weight list")? {
            let v = pair[0].as_u64().ok_or("bad weight vertex")? as usize;
            let w = pair[1].as_f64().ok_or("bad weight")?;
            if v < model_index.len() && model_index[v] != usize::MAX && w > 0.0 {
                influences[model_index[v]].push((b, w));
            }
        }
    }
    let mut skin_joints = Vec::with_capacity(n_model * 4);
    let mut skin_weights = Vec::with_capacity(n_model * 4);
    for (m, list) in influences.iter_mut().enumerate() {
        if list.is_empty() {
            return Err(format!("source vertex {} has no skin weight", source_of[m]));
        }
        list.sort_by(|a, b| b.1.total_cmp(&a.1).then(a.0.cmp(&b.0)));
        list.truncate(4);
        let sum: f64 = list.iter().map(|x| x.1).sum();
        for k in 0..4 {
            let (b, w) = list.get(k).copied().unwrap_or((0, 0.0));
            skin_joints.push(b as u8);
            skin_weights.push(w / sum);
        }
    }
    blob.add("skin_joints", "u8", &[n_model, 4], skin_joints);
    blob.add("skin_weights", "f32", &[n_model, 4], f32_bytes(skin_weights));

    // Keypoint regressors, sparse over model vertices.
    let mut kp_index = Vec::new();
    let mut kp_weight = Vec::new();
    let mut kp_header = Vec::new();
    for (name, sparse) in KEYPOINT_NAMES.iter().zip(&keypoints) {
        kp_header.push(json!({"name": name, "start": kp_index.len(), "count": sparse.len()}));
        for &(v, w) in sparse {
            kp_index.push(model_index[v]);
            kp_weight.push(f64::from(w));
        }
    }
    blob.add("keypoint_vertices", "u32", &[kp_index.len()], u32_bytes(kp_index));
    blob.add("keypoint_weights", "f32", &[kp_weight.len()], f32_bytes(kp_weight));

    // Macro shape targets: sparse offsets over model vertices, quantised to i16 with a per-target step
    // (step = max |offset| / 32767, at most 33 µm for the largest baby target).
    let mut target_names = Vec::new();
    for dir in MACRO_TARGET_DIRS {
        target_names.extend(wheel.names_under(&p(dir)));
    }
    let mut t_index: Vec<u8> = Vec::new();
    let mut t_offset: Vec<u8> = Vec::new();
    let mut t_header = Vec::new();
    let mut entries_total = 0;
    for name in &target_names {
        let file = name.rsplit('/').next().unwrap().trim_end_matches(".target.gz").to_string();
        let factors: Vec<&str> = file.split('-').filter(|f| *f != "universal").collect();
        let entries = parse_target(&wheel.read(name)?, name)?;
        let kept: Vec<(usize, [f64; 3])> = entries
            .into_iter()
            .filter(|&(v, _)| v < model_index.len() && model_index[v] != usize::MAX)
            .map(|(v, d)| (model_index[v], d.map(|c| c * METRES_PER_SOURCE_UNIT)))
            .collect();
        let max_abs = kept.iter().flat_map(|(_, d)| d.iter().map(|c| c.abs())).fold(0.0f64, f64::max);
        let step = if max_abs > 0.0 { max_abs / 32767.0 } else { 1.0 };
        t_header.push(
            json!({"name": file, "factors": factors, "start": entries_total, "count": kept.len(), "step": step as f32}),
        );
        let step32 = f64::from(step as f32);
        for (v, d) in &kept {
            t_index.extend_from_slice(&(*v as u16).to_le_bytes());
            for c in d {
                let q = (c / step32).round().clamp(-32767.0, 32767.0) as i16;
                t_offset.extend_from_slice(&q.to_le_bytes());
            }
        }
        entries_total += kept.len();
    }
    assert!(n_model <= u16::MAX as usize, "model vertex indices must fit u16");
    blob.add("target_vertices", "u16", &[entries_total], t_index);
    blob.add("target_offsets", "i16", &[entries_total, 3], t_offset);

    let bones: Vec<Value> = bone_order
        .iter()
        .zip(&bone_ends)
        .map(|(name, ends)| {
            let bone = &bones_json[*name];
            let parent = bone["parent"].as_str().filter(|s| !s.is_empty()).map(|p| bone_index[p]);
            let end = |(strategy, vs): &(String, Vec<usize>)| json!({"strategy": strategy, "vertices": vs.iter().map(|&v| model_index[v]).collect::<Vec<_>>()});
            json!({"name": name, "parent": parent, "roll": bone["roll"].as_f64().unwrap_or(0.0), "head": end(&ends[0]), "tail": end(&ends[1])})
        })
        .collect();

    let wheel_bytes = std::fs::read(wheel_path).map_err(|e| e.to_string())?;
    let header = json!({
        "format": "lifelike-body/1",
        "description": "MakeHuman hm08 base body (MPFB2, CC0): body mesh, macro targets, Mixamo rig and skin, COCO keypoint regressor",
        "units": "metres, Y up, facing +Z",
        "source_wheel": {"name": WHEEL_NAME, "sha256": hex_sha256(&wheel_bytes)},
        "sources_sha256": wheel.sources,
        "body_vertices": BODY_VERTICES,
        "model_vertices": n_model,
        "sections": blob.sections,
        "bones": bones,
        "targets": t_header,
        "keypoints": kp_header,
    });
    let mut header_bytes = serde_json::to_vec_pretty(&header).map_err(|e| e.to_string())?;
    header_bytes.push(b'\n');

    let notice = format!(
        "The files in this folder are derived from the MakeHuman / MPFB2 base body assets shipped in the PyPI wheel\n\
         {WHEEL_NAME} (sha256 {WHEEL_SHA256}), folder anny/data/mpfb2/ and anny/data/keypoints/coco.pth.\n\
         They were converted by `cargo xtask body-asset` (xtask/src/body_asset.rs); hm08.json lists the sha256 of every source file.\n\
         The data is dedicated to the public domain under CC0 1.0 Universal by its authors (MakeHuman / MPFB2 contributors);\n\
         the converted form is released under the same terms. The dedication text as shipped with the data follows.\n\n{licence}"
    );
    Ok([header_bytes, blob.bytes, notice.into_bytes()])
}
