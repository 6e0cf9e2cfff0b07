//! Subjects of the evaluation: seeded simulator guests, or any glTF/GLB file (textured or not, rigged or not).

use glam::{Mat4, Vec2, Vec3, Vec4};
use lifelike_core::image::LinearImage;
use lifelike_core::mesh::{SkinnedMesh, vertex_normals};
use lifelike_sim::Wardrobe;
use std::path::{Path, PathBuf};

#[derive(Clone, Debug, PartialEq)]
pub enum SubjectSpec {
    /// A simulated guest of this seed (body, outfit, stance, backdrop, camera placement) in fitted clothes.
    Sim(u64),
    /// A simulated guest of this seed wearing garments of the wardrobe (hanging geometry the body cannot explain).
    SimWearing(u64, Wardrobe),
    /// A glTF or GLB file: metres, Y up, facing +Z. A skinned mesh with Mixamo-named arms is put into the booth's
    /// A-pose (upper arms and forearms 45 degrees below horizontal); other meshes are taken as they are.
    File(PathBuf),
}

impl SubjectSpec {
    /// The garment kind the dev table groups by ("file" for file subjects).
    pub fn garment_kind(&self) -> &'static str {
        match self {
            SubjectSpec::Sim(_) => Wardrobe::Fitted.name(),
            SubjectSpec::SimWearing(_, w) => w.name(),
            SubjectSpec::File(_) => "file",
        }
    }

    pub fn name(&self) -> String {
        match self {
            SubjectSpec::Sim(seed) => format!("sim-{seed}"),
            SubjectSpec::SimWearing(seed, w) => format!("sim-{seed}-{}", w.name()),
            SubjectSpec::File(path) => {
                path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| "file".into())
            }
        }
    }
}

/// The booth seed (backdrop, camera placement, noise) of a file subject: from its file name, so a subject is
/// photographed the same way wherever it stands in the list (FNV-1a; away from the simulated guests' seeds).
pub fn file_seed(path: &Path) -> u64 {
    let name = path.file_name().map_or(Vec::new(), |n| n.as_encoded_bytes().to_vec());
    let hash = name.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, &b| (h ^ b as u64).wrapping_mul(0x0100_0000_01b3));
    1_000_000 + hash % 1_000_000_000
}

/// The seeded sets: `ci` (2 guests, run by the tests) and `dev` (10 guests).
pub fn subject_set(name: &str) -> Option<Vec<SubjectSpec>> {
    match name {
        // Small: one fitted guest and one in a skirt that the body cannot explain.
        "ci" => Some(vec![SubjectSpec::Sim(101), SubjectSpec::SimWearing(102, Wardrobe::Skirt)]),
        // Every garment kind, the fitted ones twice; seeds as before (the body, stance and colours of a seed do
        // not depend on what it wears).
        "dev" => {
            use Wardrobe::*;
            let kinds = [Fitted, Skirt, Dress, Coat, LooseTrousers, Hair, Fitted, Skirt, Coat, Dress];
            Some(
                (201..=210)
                    .zip(kinds)
                    .map(
                        |(seed, w)| if w == Fitted { SubjectSpec::Sim(seed) } else { SubjectSpec::SimWearing(seed, w) },
                    )
                    .collect(),
            )
        }
        _ => None,
    }
}

/// A subject read from a file, as the booth photographs it.
pub struct FileSubject {
    pub mesh: SkinnedMesh,
    pub albedo: LinearImage,
    /// The turn about the vertical that made a rig face the camera (+Z), degrees (0: it did already, or the file
    /// has no rig whose legs or shoulders are named as Mixamo names them).
    pub turned_deg: f32,
    /// The rig's joints (bone heads) by their names without any `prefix:`, posed, turned and placed as `mesh` is.
    pub joints: Vec<(String, Vec3)>,
}

/// The bone name without a namespace prefix (`mixamorig:LeftArm` -> `LeftArm`).
pub fn bare_bone_name(name: &str) -> &str {
    name.rsplit(':').next().unwrap_or(name)
}

/// [`load_subject_file`]'s mesh and albedo.
pub fn load_mesh_file(path: &Path) -> Result<(SkinnedMesh, LinearImage), String> {
    load_subject_file(path).map(|s| (s.mesh, s.albedo))
}

/// A textured mesh from a glTF/GLB file, all primitives of the default scene merged in world space, stood on the
/// floor at the booth's spot (lowest point y = 0, centred in x and z), coloured by [`material_atlas`]. A rig with Mixamo-named legs or shoulders
/// is first turned about the vertical to face +Z (a character faces +Z with its left at +X; files that face -Z
/// would be photographed from behind), then its arms are put into the booth's A-pose.
pub fn load_subject_file(path: &Path) -> Result<FileSubject, String> {
    let (doc, buffers, images) = import(path)?;
    let scene =
        doc.default_scene().or_else(|| doc.scenes().next()).ok_or_else(|| format!("{}: no scene", path.display()))?;
    let mut local: Vec<Mat4> = doc.nodes().map(|n| Mat4::from_cols_array_2d(&n.transform().matrix())).collect();
    let mut world = vec![Mat4::IDENTITY; local.len()];
    let mut parent = vec![None; local.len()];
    for node in doc.nodes() {
        for child in node.children() {
            parent[child.index()] = Some(node.index());
        }
    }
    // Parents before children, iteratively (a deep rig cannot overflow the stack); a node reached twice is a cycle
    // or a node with two parents, which glTF forbids and which would make its transform ambiguous.
    let mut order = Vec::new();
    let mut seen = vec![false; local.len()];
    let mut stack: Vec<gltf::Node> = scene.nodes().collect();
    stack.reverse();
    while let Some(node) = stack.pop() {
        if std::mem::replace(&mut seen[node.index()], true) {
            return Err(format!(
                "{}: node {} is reached twice in the scene's node tree (a cycle, or a node with two parents)",
                path.display(),
                node.index()
            ));
        }
        order.push(node.index());
        let children: Vec<gltf::Node> = node.children().collect();
        stack.extend(children.into_iter().rev());
    }
    let update = |local: &[Mat4], world: &mut [Mat4]| {
        for &i in &order {
            world[i] = parent[i].map_or(Mat4::IDENTITY, |p| world[p]) * local[i];
        }
    };
    update(&local, &mut world);
    let named = |suffix: &str| {
        doc.nodes()
            .find(|n| n.name().is_some_and(|name| name == suffix || name.ends_with(&format!(":{suffix}"))))
            .map(|n| n.index())
    };
    // Facing: the left-to-right axis of the legs (or the shoulders, or the upper arms) says where the rig faces;
    // the scene's roots turn about the vertical until that is +Z. Before the A-pose, whose targets are in the
    // camera's frame.
    let facing = [("LeftUpLeg", "RightUpLeg"), ("LeftShoulder", "RightShoulder"), ("LeftArm", "RightArm")]
        .iter()
        .find_map(|(l, r)| {
            let across = world[named(l)?].w_axis.truncate() - world[named(r)?].w_axis.truncate();
            // front = left x up, in the horizontal plane.
            let front = Vec3::new(-across.z, 0.0, across.x);
            (front.length() > 1e-4).then(|| front.x.atan2(front.z))
        });
    let turned_deg = match facing {
        Some(yaw) if yaw.abs() > 1e-4 => {
            let turn = Mat4::from_rotation_y(-yaw);
            for root in scene.nodes() {
                local[root.index()] = turn * local[root.index()];
            }
            update(&local, &mut world);
            -yaw.to_degrees()
        }
        _ => 0.0,
    };
    // The booth's A-pose, for rigs that name their arms as Mixamo does.
    for (side, sign) in [("Left", 1.0f32), ("Right", -1.0)] {
        let target = Vec3::new(sign * 0.5f32.sqrt(), -(0.5f32.sqrt()), 0.0);
        for (bone, next) in [("Arm", "ForeArm"), ("ForeArm", "Hand")] {
            let (Some(b), Some(n)) = (named(&format!("{side}{bone}")), named(&format!("{side}{next}"))) else {
                continue;
            };
            let (head, tail) = (world[b].w_axis.truncate(), world[n].w_axis.truncate());
            let Some(direction) = (tail - head).try_normalize() else { continue };
            let turn = Mat4::from_translation(head)
                * Mat4::from_quat(glam::Quat::from_rotation_arc(direction, target))
                * Mat4::from_translation(-head);
            let parent_world = parent[b].map_or(Mat4::IDENTITY, |p| world[p]);
            local[b] = parent_world.inverse() * turn * world[b];
            update(&local, &mut world);
        }
    }
    let (mut positions, mut uvs, mut triangles) = (Vec::new(), Vec::new(), Vec::new());
    // The materials in the order first used (by index; None: glTF's default material) with their base colour and
    // texture wrapping, and each primitive's material and the range of its vertices.
    let mut materials: Vec<(Option<usize>, BaseColour)> = Vec::new();
    let mut primitive_materials: Vec<(usize, std::ops::Range<usize>)> = Vec::new();
    for &index in &order {
        let node = doc.nodes().nth(index).unwrap();
        let Some(mesh) = node.mesh() else { continue };
        // A skinned mesh is placed by its joints (rest pose: joint world transforms times inverse bind).
        let skinning: Option<Vec<Mat4>> = match node.skin() {
            None => None,
            Some(skin) => {
                let joints = skin.joints().count();
                let ibm: Vec<Mat4> = skin
                    .reader(|b| Some(&buffers[b.index()]))
                    .read_inverse_bind_matrices()
                    .map(|it| it.map(|m| Mat4::from_cols_array_2d(&m)).collect())
                    .unwrap_or_else(|| vec![Mat4::IDENTITY; joints]);
                if ibm.len() != joints {
                    return Err(format!(
                        "{}: skin {} has {} inverse-bind matrices for {joints} joints",
                        path.display(),
                        skin.index(),
                        ibm.len()
                    ));
                }
                Some(skin.joints().zip(ibm).map(|(j, inv)| world[j.index()] * inv).collect())
            }
        };
        for primitive in mesh.primitives() {
            if primitive.mode() != gltf::mesh::Mode::Triangles {
                continue;
            }
            let reader = primitive.reader(|b| Some(&buffers[b.index()]));
            let what = format!("{}: mesh {} primitive {}", path.display(), mesh.index(), primitive.index());
            let Some(p) = primitive.get(&gltf::Semantic::Positions) else { continue };
            let local: Vec<Vec3> = accessor_f32(&p, &buffers, 3)
                .map_err(|e| format!("{what}: POSITION: {e}"))?
                .into_iter()
                .map(|v| Vec3::from_slice(&v))
                .collect();
            let placed: Vec<Vec3> = match (&skinning, reader.read_joints(0), reader.read_weights(0)) {
                (Some(matrices), Some(joints), Some(weights)) => {
                    let (joints, weights): (Vec<[u16; 4]>, Vec<[f32; 4]>) =
                        (joints.into_u16().collect(), weights.into_f32().collect());
                    if joints.len() != local.len() || weights.len() != local.len() {
                        return Err(format!(
                            "{what}: {} JOINTS_0 and {} WEIGHTS_0 values for {} positions",
                            joints.len(),
                            weights.len(),
                            local.len()
                        ));
                    }
                    if let Some(&bad) = joints.iter().flatten().find(|&&j| j as usize >= matrices.len()) {
                        return Err(format!(
                            "{what}: JOINTS_0 names joint {bad}, but its skin has {} joints",
                            matrices.len()
                        ));
                    }
                    local
                        .iter()
                        .zip(joints.iter().zip(&weights))
                        .map(|(v, (j, w))| {
                            (0..4).map(|k| w[k] * (matrices[j[k] as usize] * v.extend(1.0))).sum::<Vec4>().truncate()
                        })
                        .collect()
                }
                _ => local.iter().map(|v| world[index].transform_point3(*v)).collect(),
            };
            let base = positions.len() as u32;
            let n = placed.len();
            positions.extend(placed);
            match primitive.get(&gltf::Semantic::TexCoords(0)) {
                Some(t) => {
                    let transform = uv_transform(&primitive.material());
                    let t: Vec<Vec2> = accessor_f32(&t, &buffers, 2)
                        .map_err(|e| format!("{what}: TEXCOORD_0: {e}"))?
                        .into_iter()
                        .map(|uv| transform.transform_point2(Vec2::new(uv[0], uv[1])))
                        .collect();
                    if t.len() != n {
                        return Err(format!("{what}: {} TEXCOORD_0 values for {n} positions", t.len()));
                    }
                    uvs.extend(t);
                }
                None => uvs.extend(std::iter::repeat_n(Vec2::splat(0.5), n)),
            }
            let indices: Vec<u32> = match reader.read_indices() {
                Some(i) => i.into_u32().collect(),
                None => (0..n as u32).collect(),
            };
            triangles.extend(indices.chunks_exact(3).map(|t| [base + t[0], base + t[1], base + t[2]]));
            let material = primitive.material();
            let k = match materials.iter().position(|(m, _)| *m == material.index()) {
                Some(k) => k,
                None => {
                    materials.push((material.index(), base_colour(&material, &images)));
                    materials.len() - 1
                }
            };
            primitive_materials.push((k, base as usize..base as usize + n));
        }
    }
    if triangles.is_empty() {
        return Err(format!("{}: no triangle mesh in the default scene", path.display()));
    }
    if positions.iter().any(|p| !p.is_finite()) || triangles.iter().flatten().any(|&i| i as usize >= positions.len()) {
        return Err(format!("{}: the mesh has invalid vertices or indices", path.display()));
    }
    let (lo, hi) = positions.iter().fold((Vec3::MAX, Vec3::MIN), |(lo, hi), p| (lo.min(*p), hi.max(*p)));
    // The scoring views frame the subject by its extent; a person is metres tall, not a point or a plane.
    let extent = hi - lo;
    if extent.y < 0.1 || extent.x.max(extent.z) < 0.01 {
        return Err(format!(
            "{}: the mesh spans {:.3} x {:.3} x {:.3} m (x, y, z): not a person in metres, Y up",
            path.display(),
            extent.x,
            extent.y,
            extent.z
        ));
    }
    let offset = Vec3::new(-(lo.x + hi.x) / 2.0, -lo.y, -(lo.z + hi.z) / 2.0);
    positions.iter_mut().for_each(|p| *p += offset);
    // The joints of the skins in the scene (each node once), placed as the mesh is.
    let mut joint_nodes: Vec<usize> = doc.skins().flat_map(|skin| skin.joints().map(|j| j.index())).collect();
    joint_nodes.sort_unstable();
    joint_nodes.dedup();
    let joints = joint_nodes
        .into_iter()
        .filter(|&j| seen[j])
        .filter_map(|j| {
            let name = doc.nodes().nth(j)?.name()?;
            Some((bare_bone_name(name).to_string(), world[j].w_axis.truncate() + offset))
        })
        .collect();
    let albedo = material_atlas(&materials, &primitive_materials, &mut uvs);
    let normals = vertex_normals(&positions, &triangles);
    let n = positions.len();
    let mesh = SkinnedMesh {
        positions,
        normals,
        uvs,
        triangles,
        joints: vec![[0; 4]; n],
        weights: vec![[1.0, 0.0, 0.0, 0.0]; n],
        source_vertex: vec![0; n],
    };
    Ok(FileSubject { mesh, albedo, turned_deg, joints })
}

/// Extensions a subject file may require beyond what the glTF reader knows: KHR_mesh_quantization only widens the
/// component types of vertex attributes, which [`accessor_f32`] reads; EXT_texture_webp names a WebP image as a
/// texture's source, which [`decode_images`] decodes; EXT_meshopt_compression compresses buffer views, which
/// [`decode_meshopt_views`] decodes into their place.
const READ_HERE: [&str; 3] = ["KHR_mesh_quantization", "EXT_texture_webp", "EXT_meshopt_compression"];

/// The document, buffers and images of a glTF or GLB file; a file that requires KHR_mesh_quantization or
/// EXT_texture_webp is read too (the requirement taken off, and a WebP-only texture given its WebP image as its
/// source, before the reader validates the file).
fn import(path: &Path) -> Result<(gltf::Document, Vec<gltf::buffer::Data>, Vec<gltf::image::Data>), String> {
    let unreadable = |e: &dyn std::fmt::Display| format!("{}: not a readable glTF file: {e}", path.display());
    let bytes = std::fs::read(path).map_err(|e| unreadable(&e))?;
    let gltf = match gltf::Gltf::from_slice(&bytes) {
        Ok(gltf) => gltf,
        Err(first) => {
            let (json, blob) = split_glb(&bytes).ok_or_else(|| unreadable(&first))?;
            let mut root: serde_json::Value = serde_json::from_slice(json).map_err(|_| unreadable(&first))?;
            let mut patched = false;
            if let Some(required) = root.get_mut("extensionsRequired").and_then(|r| r.as_array_mut()) {
                let before = required.len();
                required.retain(|e| !READ_HERE.contains(&e.as_str().unwrap_or("")));
                patched |= required.len() < before;
            }
            // A texture with only a WebP image: that image is its source (with a PNG/JPEG fallback the fallback is
            // read, and the WebP left alone).
            for texture in root.get_mut("textures").and_then(|t| t.as_array_mut()).into_iter().flatten() {
                let webp = texture.pointer("/extensions/EXT_texture_webp/source").cloned();
                if let (Some(source), None) = (webp, texture.get("source"))
                    && let Some(t) = texture.as_object_mut()
                {
                    t.insert("source".into(), source);
                    patched = true;
                }
            }
            if !patched {
                return Err(unreadable(&first));
            }
            let json = serde_json::to_vec(&root).map_err(|e| unreadable(&e))?;
            let document = gltf::Gltf::from_slice(&json).map_err(|e| unreadable(&e))?.document;
            gltf::Gltf { document, blob: blob.map(<[u8]>::to_vec) }
        }
    };
    let base = path.parent();
    let json = split_glb(&bytes).map(|(json, _)| json).unwrap_or(&bytes);
    let root: serde_json::Value = serde_json::from_slice(json).unwrap_or_default();
    let meshopt = root["extensionsUsed"].as_array().is_some_and(|u| u.iter().any(|e| e == "EXT_meshopt_compression"));
    let buffers = if meshopt {
        let mut buffers = meshopt_buffers(&root, base, gltf.blob).map_err(|e| unreadable(&e))?;
        decode_meshopt_views(&root, &mut buffers).map_err(|e| unreadable(&e))?;
        buffers
    } else {
        gltf::import_buffers(&gltf.document, base, gltf.blob).map_err(|e| unreadable(&e))?
    };
    let images = decode_images(&gltf.document, base, &buffers).map_err(|e| unreadable(&e))?;
    Ok((gltf.document, buffers, images))
}

/// The buffers of a file that uses EXT_meshopt_compression: a fallback buffer (the extension's `fallback: true`,
/// no data in the file) is zeros of its length, which [`decode_meshopt_views`] fills.
fn meshopt_buffers(
    root: &serde_json::Value,
    base: Option<&Path>,
    mut blob: Option<Vec<u8>>,
) -> Result<Vec<gltf::buffer::Data>, String> {
    let mut out = Vec::new();
    for (k, b) in root["buffers"].as_array().into_iter().flatten().enumerate() {
        let length = b["byteLength"].as_u64().ok_or(format!("buffer {k}: no byteLength"))? as usize;
        let data = if b.pointer("/extensions/EXT_meshopt_compression/fallback") == Some(&serde_json::Value::Bool(true))
        {
            vec![0; length]
        } else if let Some(uri) = b["uri"].as_str() {
            read_uri(uri, base).map_err(|e| format!("buffer {k}: {e}"))?
        } else {
            blob.take().ok_or(format!("buffer {k}: no data (no uri and no GLB binary chunk)"))?
        };
        if data.len() < length {
            return Err(format!("buffer {k}: {} bytes, byteLength says {length}", data.len()));
        }
        out.push(gltf::buffer::Data(data));
    }
    Ok(out)
}

/// The bytes a glTF URI names: a base64 data URI, or a file relative to the glTF's folder.
fn read_uri(uri: &str, base: Option<&Path>) -> Result<Vec<u8>, String> {
    match uri.strip_prefix("data:") {
        Some(data) => {
            let (_, payload) = data.split_once(";base64,").ok_or("not a base64 data URI")?;
            lifelike_api::base64_decode(payload)
        }
        None => {
            let path = base.unwrap_or(Path::new(".")).join(uri);
            std::fs::read(&path).map_err(|e| format!("{}: {e}", path.display()))
        }
    }
}

/// Decodes every EXT_meshopt_compression buffer view into the bytes its (fallback) buffer view names: the
/// attribute codec (mode ATTRIBUTES, then its filter), the triangle codec (TRIANGLES) or the index sequence
/// codec (INDICES). The quaternion filter is used only by animation tracks, which the eval never reads: such a
/// view is left as zeros.
fn decode_meshopt_views(root: &serde_json::Value, buffers: &mut [gltf::buffer::Data]) -> Result<(), String> {
    use meshopt_rs::vertex::filter::{decode_filter_exp, decode_filter_oct_8, decode_filter_oct_16};
    for (k, view) in root["bufferViews"].as_array().into_iter().flatten().enumerate() {
        let Some(ext) = view.pointer("/extensions/EXT_meshopt_compression") else { continue };
        let which = format!("bufferView {k} (EXT_meshopt_compression)");
        let number = |key: &str| ext[key].as_u64().map(|v| v as usize).ok_or(format!("{which}: no {key}"));
        let (source, count, stride) = (number("buffer")?, number("count")?, number("byteStride")?);
        let offset = ext["byteOffset"].as_u64().unwrap_or(0) as usize;
        let length = number("byteLength")?;
        let compressed = buffers
            .get(source)
            .and_then(|b| b.0.get(offset..offset + length))
            .ok_or(format!("{which}: its compressed bytes are out of range"))?
            .to_vec();
        let filter = ext["filter"].as_str().unwrap_or("NONE");
        let mode = ext["mode"].as_str().unwrap_or("");
        let fail = |e: &dyn std::fmt::Debug| format!("{which}: {mode} data does not decode: {e:?}");
        let decoded: Vec<u8> = match mode {
            "ATTRIBUTES" => {
                let mut bytes = decode_attributes(&compressed, count, stride).map_err(|e| format!("{which}: {e}"))?;
                match (filter, stride) {
                    ("NONE", _) => {}
                    ("OCTAHEDRAL", 4) => {
                        let mut v: Vec<[u8; 4]> = bytes.chunks_exact(4).map(|c| c.try_into().unwrap()).collect();
                        decode_filter_oct_8(&mut v);
                        bytes = v.concat();
                    }
                    ("OCTAHEDRAL", 8) => {
                        let mut v: Vec<[u16; 4]> = bytes
                            .chunks_exact(8)
                            .map(|c| std::array::from_fn(|i| u16::from_le_bytes([c[2 * i], c[2 * i + 1]])))
                            .collect();
                        decode_filter_oct_16(&mut v);
                        bytes = v.iter().flatten().flat_map(|x| x.to_le_bytes()).collect();
                    }
                    ("EXPONENTIAL", _) => {
                        let mut v: Vec<u32> =
                            bytes.chunks_exact(4).map(|c| u32::from_le_bytes(c.try_into().unwrap())).collect();
                        decode_filter_exp(&mut v);
                        bytes = v.iter().flat_map(|x| x.to_le_bytes()).collect();
                    }
                    ("QUATERNION", _) => bytes = vec![0; count * stride],
                    (f, s) => return Err(format!("{which}: filter {f} with byteStride {s} is not in the extension")),
                }
                bytes
            }
            "TRIANGLES" | "INDICES" => {
                let mut indices = vec![0u32; count];
                if mode == "TRIANGLES" {
                    meshopt_rs::index::buffer::decode_index_buffer(&mut indices, &compressed).map_err(|e| fail(&e))?;
                } else {
                    meshopt_rs::index::sequence::decode_index_sequence(&mut indices, &compressed)
                        .map_err(|e| fail(&e))?;
                }
                match stride {
                    2 => indices.iter().flat_map(|&i| (i as u16).to_le_bytes()).collect(),
                    4 => indices.iter().flat_map(|&i| i.to_le_bytes()).collect(),
                    s => return Err(format!("{which}: indices of {s} bytes")),
                }
            }
            other => return Err(format!("{which}: mode {other:?} is not in the extension")),
        };
        let target = view["buffer"].as_u64().ok_or(format!("bufferView {k}: no buffer"))? as usize;
        let at = view["byteOffset"].as_u64().unwrap_or(0) as usize;
        let place = buffers
            .get_mut(target)
            .and_then(|b| b.0.get_mut(at..at + decoded.len()))
            .ok_or(format!("{which}: {} decoded bytes do not fit its buffer view", decoded.len()))?;
        place.copy_from_slice(&decoded);
    }
    Ok(())
}

/// meshopt's attribute codec for a stride known only at run time (a multiple of 4 up to 256, as the codec allows).
fn decode_attributes(compressed: &[u8], count: usize, stride: usize) -> Result<Vec<u8>, String> {
    fn decode<const N: usize>(compressed: &[u8], count: usize) -> Result<Vec<u8>, String> {
        let mut vertices = vec![[0u8; N]; count];
        meshopt_rs::vertex::buffer::decode_vertex_buffer(&mut vertices, compressed)
            .map_err(|e| format!("ATTRIBUTES data does not decode: {e:?}"))?;
        Ok(vertices.concat())
    }
    macro_rules! strides {
        ($($n:literal)*) => {
            match stride {
                $($n => decode::<$n>(compressed, count),)*
                s => Err(format!("a byteStride of {s} (the codec takes multiples of 4 up to 64 here)")),
            }
        };
    }
    strides!(4 8 12 16 20 24 28 32 36 40 44 48 52 56 60 64)
}

/// Every image of the document, decoded to RGBA8: PNG, JPEG or WebP (EXT_texture_webp), from a buffer view, a
/// data URI or a file beside the glTF.
fn decode_images(
    document: &gltf::Document,
    base: Option<&Path>,
    buffers: &[gltf::buffer::Data],
) -> Result<Vec<gltf::image::Data>, String> {
    document
        .images()
        .map(|image| {
            let which = format!("image {}", image.index());
            let bytes: Vec<u8> = match image.source() {
                gltf::image::Source::View { view, .. } => {
                    let buffer = buffers.get(view.buffer().index()).ok_or(format!("{which}: no buffer"))?;
                    let range = view.offset()..view.offset() + view.length();
                    buffer.get(range).ok_or(format!("{which}: its buffer view is out of range"))?.to_vec()
                }
                gltf::image::Source::Uri { uri, .. } => read_uri(uri, base).map_err(|e| format!("{which}: {e}"))?,
            };
            let decoded = image::load_from_memory(&bytes).map_err(|e| format!("{which}: {e}"))?.to_rgba8();
            let (width, height) = decoded.dimensions();
            Ok(gltf::image::Data { pixels: decoded.into_raw(), format: gltf::image::Format::R8G8B8A8, width, height })
        })
        .collect()
}

/// A GLB's JSON and binary chunks, or a glTF file's JSON alone.
fn split_glb(bytes: &[u8]) -> Option<(&[u8], Option<&[u8]>)> {
    if !bytes.starts_with(b"glTF") {
        return Some((bytes, None));
    }
    let chunk = |at: usize| -> Option<(&[u8], &[u8; 4], usize)> {
        let len = u32::from_le_bytes(bytes.get(at..at + 4)?.try_into().ok()?) as usize;
        let kind: &[u8; 4] = bytes.get(at + 4..at + 8)?.try_into().ok()?;
        Some((bytes.get(at + 8..at + 8 + len)?, kind, at + 8 + len))
    };
    let (json, kind, next) = chunk(12)?;
    if kind != b"JSON" {
        return None;
    }
    let bin = chunk(next).filter(|(_, kind, _)| *kind == b"BIN\0").map(|(data, _, _)| data);
    Some((json, bin))
}

/// An accessor's values as f32, `width` per element: any component type, normalized (KHR_mesh_quantization's
/// int8/uint8/int16/uint16 as the glTF spec maps them to [-1, 1] or [0, 1]) or not, sparse substitutions applied.
fn accessor_f32(
    accessor: &gltf::Accessor,
    buffers: &[gltf::buffer::Data],
    width: usize,
) -> Result<Vec<Vec<f32>>, String> {
    use gltf::accessor::DataType;
    let components = accessor.dimensions().multiplicity();
    if components != width {
        return Err(format!("{components} components per element where {width} are expected"));
    }
    let (kind, normalized, count) = (accessor.data_type(), accessor.normalized(), accessor.count());
    let size = kind.size();
    let value = |bytes: &[u8]| -> f32 {
        let raw = match kind {
            DataType::I8 => bytes[0] as i8 as f32,
            DataType::U8 => bytes[0] as f32,
            DataType::I16 => i16::from_le_bytes([bytes[0], bytes[1]]) as f32,
            DataType::U16 => u16::from_le_bytes([bytes[0], bytes[1]]) as f32,
            DataType::U32 => u32::from_le_bytes([bytes[0], bytes[1], bytes[2], bytes[3]]) as f32,
            DataType::F32 => return f32::from_le_bytes([bytes[0], bytes[1], bytes[2], bytes[3]]),
        };
        match (normalized, kind) {
            (true, DataType::I8) => (raw / 127.0).max(-1.0),
            (true, DataType::U8) => raw / 255.0,
            (true, DataType::I16) => (raw / 32767.0).max(-1.0),
            (true, DataType::U16) => raw / 65535.0,
            _ => raw,
        }
    };
    // One element at `at` of `data` (`stride` apart), checked against the data's end.
    let element = |data: &[u8], at: usize| -> Result<Vec<f32>, String> {
        let bytes = data.get(at..at + components * size).ok_or("the accessor runs past its buffer view")?;
        Ok(bytes.chunks_exact(size).map(value).collect())
    };
    let mut out = match accessor.view() {
        None => vec![vec![0.0; components]; count],
        Some(view) => {
            let data = &buffers[view.buffer().index()].0;
            let data =
                data.get(view.offset()..view.offset() + view.length()).ok_or("the buffer view runs past its buffer")?;
            let stride = view.stride().unwrap_or(components * size);
            (0..count).map(|i| element(data, accessor.offset() + i * stride)).collect::<Result<_, _>>()?
        }
    };
    if let Some(sparse) = accessor.sparse() {
        let indices_view = sparse.indices().view();
        let index_data = &buffers[indices_view.buffer().index()].0[indices_view.offset()..][..indices_view.length()];
        let index_size = match sparse.indices().index_type() {
            gltf::accessor::sparse::IndexType::U8 => 1,
            gltf::accessor::sparse::IndexType::U16 => 2,
            gltf::accessor::sparse::IndexType::U32 => 4,
        };
        let values_view = sparse.values().view();
        let value_data = &buffers[values_view.buffer().index()].0[values_view.offset()..][..values_view.length()];
        for k in 0..sparse.count() {
            let at = sparse.indices().offset() + k * index_size;
            let b = index_data.get(at..at + index_size).ok_or("sparse indices run past their view")?;
            let mut index = [0u8; 4];
            index[..index_size].copy_from_slice(b);
            let index = u32::from_le_bytes(index) as usize;
            let slot = out.get_mut(index).ok_or("a sparse index past the accessor's count")?;
            *slot = element(value_data, sparse.values().offset() + k * components * size)?;
        }
    }
    Ok(out)
}

/// The base colour texture's KHR_texture_transform (offset, rotation, scale), as quantized texture coordinates
/// come with; identity without one.
fn uv_transform(material: &gltf::Material) -> glam::Affine2 {
    let Some(t) = material.pbr_metallic_roughness().base_color_texture().and_then(|i| i.texture_transform()) else {
        return glam::Affine2::IDENTITY;
    };
    let (offset, rotation, scale) = (Vec2::from(t.offset()), t.rotation(), Vec2::from(t.scale()));
    // The extension's matrix: translation * rotation * scale, its rotation's columns (cos, sin), (-sin, cos).
    let (sin, cos) = rotation.sin_cos();
    let rotate = glam::Mat2::from_cols(Vec2::new(cos, sin), Vec2::new(-sin, cos));
    glam::Affine2::from_mat2_translation(rotate * glam::Mat2::from_diagonal(scale), offset)
}

/// Side of the largest atlas [`material_atlas`] builds for a file of several materials, pixels.
pub const MATERIAL_ATLAS_PX: u32 = 2048;

/// One base-colour image for the whole subject. One material: its own image, UVs as they are. Several (a body,
/// its clothes and its hair, say): each material's base colour scaled into a square cell of a grid (cells of
/// the largest texture's size, the atlas at most [`MATERIAL_ATLAS_PX`] a side) and each primitive's UVs moved
/// into its material's cell, wrapped as its sampler says (repeat, mirrored repeat or clamp) and kept half a
/// texel inside the cell so bilinear sampling never reads a neighbour. A triangle whose UVs cross a repeat
/// boundary is sampled across its cell instead of wrapping: the one approximation.
fn material_atlas(
    materials: &[(Option<usize>, BaseColour)],
    primitives: &[(usize, std::ops::Range<usize>)],
    uvs: &mut [Vec2],
) -> LinearImage {
    match materials {
        [] => return LinearImage::new(1, 1, Vec3::splat(0.8)),
        [(_, only)] => return only.albedo.clone(),
        _ => {}
    }
    let count = materials.len() as u32;
    let columns = (count as f32).sqrt().ceil() as u32;
    let rows = count.div_ceil(columns);
    let largest = materials.iter().map(|(_, c)| c.albedo.width.max(c.albedo.height)).max().unwrap_or(1);
    let cell = largest.min(MATERIAL_ATLAS_PX / columns).max(4);
    let mut atlas = LinearImage::new(columns * cell, rows * cell, Vec3::splat(0.8));
    for (k, (_, BaseColour { albedo, .. })) in materials.iter().enumerate() {
        let (cx, cy) = (k as u32 % columns * cell, k as u32 / columns * cell);
        for y in 0..cell {
            for x in 0..cell {
                let uv = Vec2::new((x as f32 + 0.5) / cell as f32, (y as f32 + 0.5) / cell as f32);
                atlas.pixels[((cy + y) * atlas.width + cx + x) as usize] = albedo.sample(uv);
            }
        }
    }
    // Coordinates in [0, 1] stay as they are (1 is the far edge, not the near one again).
    let wrap = |mode: gltf::texture::WrappingMode, t: f32| match mode {
        _ if (0.0..=1.0).contains(&t) => t,
        gltf::texture::WrappingMode::Repeat => t.rem_euclid(1.0),
        gltf::texture::WrappingMode::MirroredRepeat => {
            let t = t.rem_euclid(2.0);
            if t > 1.0 { 2.0 - t } else { t }
        }
        gltf::texture::WrappingMode::ClampToEdge => t.clamp(0.0, 1.0),
    };
    let inset = 0.5 / cell as f32;
    for (k, range) in primitives {
        let k = *k as u32;
        let (cx, cy) = ((k % columns) as f32, (k / columns) as f32);
        let (ws, wt) = materials[k as usize].1.wrap;
        for uv in &mut uvs[range.clone()] {
            let local = Vec2::new(wrap(ws, uv.x), wrap(wt, uv.y)).clamp(Vec2::splat(inset), Vec2::splat(1.0 - inset));
            *uv = Vec2::new((cx + local.x) / columns as f32, (cy + local.y) / rows as f32);
        }
    }
    atlas
}

/// A material's base colour and how its texture wraps (s, t).
struct BaseColour {
    albedo: LinearImage,
    wrap: (gltf::texture::WrappingMode, gltf::texture::WrappingMode),
}

fn base_colour(material: &gltf::Material, images: &[gltf::image::Data]) -> BaseColour {
    let wrap = material
        .pbr_metallic_roughness()
        .base_color_texture()
        .map(|t| t.texture().sampler())
        .map_or((gltf::texture::WrappingMode::Repeat, gltf::texture::WrappingMode::Repeat), |s| {
            (s.wrap_s(), s.wrap_t())
        });
    BaseColour { albedo: material_albedo(material, images), wrap }
}

/// The base colour: its texture times its factor, or the factor alone (linear).
fn material_albedo(material: &gltf::Material, images: &[gltf::image::Data]) -> LinearImage {
    let pbr = material.pbr_metallic_roughness();
    let factor = Vec3::from_slice(&pbr.base_color_factor()[..3]);
    let Some(info) = pbr.base_color_texture() else { return LinearImage::new(1, 1, factor) };
    let data = &images[info.texture().source().index()];
    let rgb: Option<image::RgbImage> = match data.format {
        gltf::image::Format::R8G8B8 => image::RgbImage::from_raw(data.width, data.height, data.pixels.clone()),
        gltf::image::Format::R8G8B8A8 => image::RgbaImage::from_raw(data.width, data.height, data.pixels.clone())
            .map(|i| image::DynamicImage::ImageRgba8(i).to_rgb8()),
        _ => None,
    };
    match rgb {
        Some(img) => {
            let mut linear = LinearImage::from_srgb8(&img);
            linear.pixels.iter_mut().for_each(|p| *p *= factor);
            linear
        }
        None => LinearImage::new(1, 1, factor),
    }
}
