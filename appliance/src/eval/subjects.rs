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
/// floor at the booth's spot (lowest point y = 0, centred in x and z). A rig with Mixamo-named legs or shoulders
/// is first turned about the vertical to face +Z (a character faces +Z with its left at +X; files that face -Z
/// would be photographed from behind), then its arms are put into the booth's A-pose. Files with several
/// materials keep the first base-colour texture for all (the others' UVs would not match it): a documented
/// simplification.
pub fn load_subject_file(path: &Path) -> Result<FileSubject, String> {
    let (doc, buffers, images) =
        gltf::import(path).map_err(|e| format!("{}: not a readable glTF file: {e}", path.display()))?;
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
    let mut albedo: Option<LinearImage> = None;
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
            let Some(p) = reader.read_positions() else { continue };
            let local: Vec<Vec3> = p.map(Vec3::from).collect();
            let what = format!("{}: mesh {} primitive {}", path.display(), mesh.index(), primitive.index());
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
            match reader.read_tex_coords(0) {
                Some(t) => {
                    let t: Vec<Vec2> = t.into_f32().map(Vec2::from).collect();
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
            if albedo.is_none() {
                albedo = Some(material_albedo(&primitive.material(), &images));
            }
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
    Ok(FileSubject {
        mesh,
        albedo: albedo.unwrap_or_else(|| LinearImage::new(1, 1, Vec3::splat(0.8))),
        turned_deg,
        joints,
    })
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
