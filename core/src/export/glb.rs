//! glTF 2.0 binary (GLB) writer for a skinned, textured, animated avatar.
//!
//! Layout: node 0 is the mesh (a scene root without transform, as the spec asks of skinned meshes); with a
//! skeleton, nodes 1.. are the bones in skeleton order (node = 1 + bone index), bone 0 a second scene root, then
//! the leaf joints Mixamo characters end their chains with ([`leaf_joints`]: `HeadTop_End`, finger tips `*4`,
//! `*Toe_End`, and the eyes), which carry no weight but let clips and retargeting tools that name them find them.
//! The skin is bound in the A-pose; the node tree rests in the T-pose with Mixamo's bone frames ([`ExportRig`]).
//! Without one (a static mesh, e.g. a simulator's ground truth) there is no skin and no animation. All data is in
//! one binary buffer; every accessor carries min and max. Metres, Y up, facing +Z.

use crate::anim::Clip;
use crate::body::{Pose, Skeleton, StandardPose, mixamo_frame};
use crate::error::{Error, Result};
use crate::export::vrm::{VrmLicence, VrmMeta, vrm_extension};
use crate::mesh::SkinnedMesh;
use glam::{Affine3A, Quat, Vec3};
use serde_json::{Value, json};

const FLOAT: u32 = 5126;
const UNSIGNED_BYTE: u32 = 5121;
const UNSIGNED_INT: u32 = 5125;
const ARRAY_BUFFER: u32 = 34962;
const ELEMENT_ARRAY_BUFFER: u32 = 34963;

pub struct AvatarGlb<'a> {
    pub name: &'a str,
    /// In the bind pose of `skeleton`.
    pub mesh: &'a SkinnedMesh,
    /// None writes a static mesh (joints and weights of `mesh` are ignored; `clips` must be empty).
    pub skeleton: Option<&'a Skeleton>,
    /// sRGB PNG bytes of the base colour texture.
    pub albedo_png: &'a [u8],
    pub clips: &'a [Clip],
    pub rights: &'a Rights,
    /// Some: a VRM 1.0 file (`VRMC_vrm`, needs the skeleton) under this licence; None: a plain GLB.
    pub vrm: Option<&'a VrmLicence>,
}

/// Who owns what in the file, written to `asset.copyright` and `asset.extras` so that a viewer, an avatar
/// platform or a person reading the JSON sees it: the guest owns their likeness; the body model it was built on
/// is CC0.
#[derive(Clone, Debug, PartialEq)]
pub struct Rights {
    /// Whose likeness this is: "the guest" unless the booth knows a name the guest gave.
    pub likeness_owner: String,
    /// The booth or event that made it, if the operator configured one.
    pub made_by: Option<String>,
}

impl Default for Rights {
    fn default() -> Self {
        Rights { likeness_owner: "the person pictured".into(), made_by: None }
    }
}

/// The body model's licence, carried into every file built on it (assets/body/NOTICE).
pub const BODY_MODEL_LICENCE: &str = "CC0-1.0";

impl Rights {
    fn copyright(&self) -> String {
        let made = self.made_by.as_deref().map(|m| format!(", made at {m}")).unwrap_or_default();
        format!(
            "Likeness: {}, all rights reserved{made}. Body model: MakeHuman/MPFB2, {BODY_MODEL_LICENCE}.",
            self.likeness_owner
        )
    }

    fn asset(&self) -> Value {
        let mut asset = json!({
            "version": "2.0",
            "generator": concat!("lifelike ", env!("CARGO_PKG_VERSION")),
            "copyright": self.copyright(),
            "extras": {
                "likeness": {"owner": self.likeness_owner, "licence": "all rights reserved by the owner"},
                "bodyModel": {"name": "MakeHuman / MPFB2 assets", "licence": BODY_MODEL_LICENCE},
            }
        });
        if let Some(m) = &self.made_by {
            asset["extras"]["madeBy"] = json!(m);
        }
        asset
    }
}

/// A joint at the end of a chain: no bone of its own in the skeleton, placed at its parent's tail.
pub struct LeafJoint {
    pub name: String,
    pub parent: usize,
    /// The leaf's place in its parent's bone frame (the skeleton's frame, not the file's).
    pub offset: glam::Vec3,
}

/// Mixamo's leaf joints for a skeleton with Mixamo names: `HeadTop_End` on the head, `*Hand<Finger>4` on each
/// third finger bone, `*Toe_End` on each toe; each at its parent's tail, in its parent's orientation. Then
/// `LeftEye` and `RightEye` under the head at the eyes, as Ready Player Me and VRM rigs have them (weightless:
/// the eyes are part of the head's surface, so turning them shows nothing).
pub fn leaf_joints(skeleton: &Skeleton) -> Vec<LeafJoint> {
    let mut leaves = Vec::new();
    let mut head = None;
    for (i, bone) in skeleton.bones.iter().enumerate() {
        let (prefix, short) = match bone.name.split_once(':') {
            Some((p, s)) => (format!("{p}:"), s),
            None => (String::new(), bone.name.as_str()),
        };
        let leaf = if short == "Head" {
            head = Some((i, prefix.clone()));
            Some("HeadTop_End".to_string())
        } else if let Some(side) = short.strip_suffix("ToeBase") {
            Some(format!("{side}Toe_End"))
        } else if short.contains("Hand") && short.ends_with('3') {
            Some(format!("{}4", &short[..short.len() - 1]))
        } else {
            None
        };
        if let Some(name) = leaf {
            let offset = bone.rest_world.inverse().transform_point3(bone.tail);
            leaves.push(LeafJoint { name: format!("{prefix}{name}"), parent: i, offset });
        }
    }
    if let (Some((h, prefix)), Some(eyes)) = (head, skeleton.eyes) {
        for (side, eye) in ["Left", "Right"].into_iter().zip(eyes) {
            let offset = skeleton.bones[h].rest_world.inverse().transform_point3(eye);
            leaves.push(LeafJoint { name: format!("{prefix}{side}Eye"), parent: h, offset });
        }
    }
    leaves
}

/// How the file's node tree stands to the skeleton. The skin is bound in the skeleton's own bind pose (the
/// A-pose the body was shaped, fitted and textured in: skinning from it to the clips' arms-down poses deforms the
/// shoulders less than from a T-pose, and the mesh keeps the exact vertices the reconstruction made), while the
/// node tree rests in the T-pose with every bone in the frame Mixamo-convention rigs have there
/// ([`mixamo_frame`]). Retargeting tools (three.js `SkeletonUtils.retargetClip`, which copies each bone's world
/// rotation from a Mixamo character) and VRM (whose rest is a T-pose) need exactly that rest; the inverse bind
/// matrices keep the A-pose binding.
pub struct ExportRig {
    /// Per bone: its frame in the file is its skeleton frame turned by this (about the joint, in the bone's frame).
    pub correction: Vec<Quat>,
    /// The node tree's rest, as a pose of the skeleton.
    pub rest: Pose,
}

impl ExportRig {
    pub fn new(skeleton: &Skeleton) -> ExportRig {
        let rest = Pose::standard(skeleton, StandardPose::TPose);
        let world = skeleton.world_transforms(&rest);
        let correction = skeleton
            .bones
            .iter()
            .zip(&world)
            .map(|(bone, w)| {
                let frame = mixamo_frame(&bone.name, w.transform_vector3(Vec3::Y), bone.parent.is_none());
                (Quat::from_mat3a(&w.matrix3).normalize().inverse() * frame).normalize()
            })
            .collect();
        ExportRig { correction, rest }
    }

    /// A bone's node transform in the file from the skeleton's local transforms of some pose.
    pub fn node_local(&self, skeleton: &Skeleton, locals: &[Affine3A], bone: usize) -> Affine3A {
        let parent = skeleton.bones[bone].parent.map_or(Quat::IDENTITY, |p| self.correction[p].inverse());
        Affine3A::from_quat(parent) * locals[bone] * Affine3A::from_quat(self.correction[bone])
    }

    /// A bone's frame in the file in the bind pose (the inverse of its inverse bind matrix).
    pub fn bind_world(&self, skeleton: &Skeleton, bone: usize) -> Affine3A {
        skeleton.bones[bone].rest_world * Affine3A::from_quat(self.correction[bone])
    }

    /// A leaf's offset from its parent's joint in the parent's frame in the file.
    pub fn leaf_offset(&self, leaf: &LeafJoint) -> Vec3 {
        self.correction[leaf.parent].inverse() * leaf.offset
    }
}

/// One binary buffer and the accessors into it.
#[derive(Default)]
struct Builder {
    bin: Vec<u8>,
    buffer_views: Vec<Value>,
    accessors: Vec<Value>,
}

impl Builder {
    fn view(&mut self, bytes: &[u8], target: Option<u32>) -> usize {
        while !self.bin.len().is_multiple_of(4) {
            self.bin.push(0);
        }
        let mut view = json!({"buffer": 0, "byteOffset": self.bin.len(), "byteLength": bytes.len()});
        if let Some(t) = target {
            view["target"] = json!(t);
        }
        self.bin.extend_from_slice(bytes);
        self.buffer_views.push(view);
        self.buffer_views.len() - 1
    }

    /// Float accessor of `rows` with `W` components each; min/max are the exact f32 values stored.
    fn floats<const W: usize>(&mut self, rows: &[[f32; W]], kind: &str, target: Option<u32>) -> usize {
        let bytes: Vec<u8> = rows.iter().flatten().flat_map(|v| v.to_le_bytes()).collect();
        let mut min = [f32::INFINITY; W];
        let mut max = [f32::NEG_INFINITY; W];
        for row in rows {
            for k in 0..W {
                min[k] = min[k].min(row[k]);
                max[k] = max[k].max(row[k]);
            }
        }
        let view = self.view(&bytes, target);
        self.accessor(view, FLOAT, rows.len(), kind, min.map(f64::from).to_vec(), max.map(f64::from).to_vec())
    }

    fn bytes4(&mut self, rows: &[[u8; 4]]) -> usize {
        let bytes: Vec<u8> = rows.iter().flatten().copied().collect();
        let min = (0..4).map(|k| rows.iter().map(|r| r[k]).min().unwrap_or(0) as f64).collect();
        let max = (0..4).map(|k| rows.iter().map(|r| r[k]).max().unwrap_or(0) as f64).collect();
        let view = self.view(&bytes, Some(ARRAY_BUFFER));
        self.accessor(view, UNSIGNED_BYTE, rows.len(), "VEC4", min, max)
    }

    fn indices(&mut self, triangles: &[[u32; 3]]) -> usize {
        let flat: Vec<u32> = triangles.iter().flatten().copied().collect();
        let bytes: Vec<u8> = flat.iter().flat_map(|v| v.to_le_bytes()).collect();
        let (min, max) = (flat.iter().min().copied().unwrap_or(0), flat.iter().max().copied().unwrap_or(0));
        let view = self.view(&bytes, Some(ELEMENT_ARRAY_BUFFER));
        self.accessor(view, UNSIGNED_INT, flat.len(), "SCALAR", vec![min as f64], vec![max as f64])
    }

    fn accessor(
        &mut self,
        view: usize,
        component: u32,
        count: usize,
        kind: &str,
        min: Vec<f64>,
        max: Vec<f64>,
    ) -> usize {
        self.accessors.push(json!({"bufferView": view, "componentType": component, "count": count, "type": kind, "min": min, "max": max}));
        self.accessors.len() - 1
    }
}

/// Weights as the validator wants them: non-negative, summing to 1 within float precision, unused slots zero.
fn exact_weights(w: [f32; 4]) -> [f32; 4] {
    let sum: f32 = w.iter().sum();
    let mut out = w.map(|x| x / sum);
    let largest = (0..4).max_by(|&a, &b| out[a].total_cmp(&out[b])).unwrap();
    out[largest] = 0.0;
    out[largest] = 1.0 - out.iter().sum::<f32>();
    out
}

/// A static textured mesh as GLB (no skeleton, no clips, default rights): ground truths and scored meshes, for
/// looking at and re-scoring with other tools.
pub fn static_mesh_glb(name: &str, mesh: &SkinnedMesh, albedo: &crate::image::LinearImage) -> Result<Vec<u8>> {
    let png = albedo.encode_png()?;
    AvatarGlb { name, mesh, skeleton: None, albedo_png: &png, clips: &[], rights: &Rights::default(), vrm: None }
        .to_bytes()
}

impl AvatarGlb<'_> {
    pub fn to_bytes(&self) -> Result<Vec<u8>> {
        let mesh = self.mesh;
        let n = mesh.positions.len();
        if n == 0 || mesh.triangles.is_empty() {
            return Err(Error::Invalid("cannot export an empty mesh".into()));
        }
        if [mesh.normals.len(), mesh.uvs.len(), mesh.joints.len(), mesh.weights.len()].iter().any(|&l| l != n) {
            return Err(Error::Invalid("mesh attributes have different lengths".into()));
        }
        if mesh.triangles.iter().flatten().any(|&i| i as usize >= n) {
            return Err(Error::Invalid("triangle index out of range".into()));
        }
        let bones = self.skeleton.map(|s| s.bones.as_slice()).unwrap_or(&[]);
        let leaves = self.skeleton.map(leaf_joints).unwrap_or_default();
        let rig = self.skeleton.map(ExportRig::new);
        let rest_locals = match (self.skeleton, &rig) {
            (Some(s), Some(r)) => s.local_transforms(&r.rest),
            _ => Vec::new(),
        };
        if self.skeleton.is_some() && mesh.joints.iter().flatten().any(|&j| j as usize >= bones.len()) {
            return Err(Error::Invalid("joint index out of range".into()));
        }
        if self.skeleton.is_none() && !self.clips.is_empty() {
            return Err(Error::Invalid("animation clips need a skeleton".into()));
        }
        let finite =
            mesh.positions.iter().chain(&mesh.normals).all(|v| v.is_finite()) && mesh.uvs.iter().all(|v| v.is_finite());
        if !finite {
            return Err(Error::Invalid("mesh has NaN or infinite values".into()));
        }

        let mut b = Builder::default();
        let positions: Vec<[f32; 3]> = mesh.positions.iter().map(|p| p.to_array()).collect();
        let normals: Vec<[f32; 3]> = mesh.normals.iter().map(|p| p.normalize().to_array()).collect();
        let uvs: Vec<[f32; 2]> = mesh.uvs.iter().map(|p| p.to_array()).collect();
        let a_pos = b.floats(&positions, "VEC3", Some(ARRAY_BUFFER));
        let a_nrm = b.floats(&normals, "VEC3", Some(ARRAY_BUFFER));
        let a_uv = b.floats(&uvs, "VEC2", Some(ARRAY_BUFFER));
        let mut attributes = json!({"POSITION": a_pos, "NORMAL": a_nrm, "TEXCOORD_0": a_uv});
        let mut skin = None;
        if let Some(skeleton) = self.skeleton {
            // Unused influence slots point at the slot-0 joint with weight 0 so no joint appears twice with weight.
            let (joints, weights): (Vec<[u8; 4]>, Vec<[f32; 4]>) = mesh
                .joints
                .iter()
                .zip(&mesh.weights)
                .map(|(j, w)| {
                    let w = exact_weights(*w);
                    let mut j = *j;
                    for k in 0..4 {
                        if w[k] == 0.0 {
                            j[k] = 0;
                        }
                    }
                    (j, w)
                })
                .unzip();
            attributes["JOINTS_0"] = json!(b.bytes4(&joints));
            attributes["WEIGHTS_0"] = json!(b.floats(&weights, "VEC4", Some(ARRAY_BUFFER)));
            let rig = rig.as_ref().expect("a rig with the skeleton");
            let mut ibm: Vec<[f32; 16]> = (0..bones.len())
                .map(|i| glam::Mat4::from(rig.bind_world(skeleton, i).inverse()).to_cols_array())
                .collect();
            for leaf in &leaves {
                let world = rig.bind_world(skeleton, leaf.parent) * Affine3A::from_translation(rig.leaf_offset(leaf));
                ibm.push(glam::Mat4::from(world.inverse()).to_cols_array());
            }
            skin = Some(b.floats(&ibm, "MAT4", None));
        }
        let a_idx = b.indices(&mesh.triangles);
        let image_view = b.view(self.albedo_png, None);

        let mut nodes = vec![json!({"name": self.name, "mesh": 0})];
        if skin.is_some() {
            nodes[0]["skin"] = json!(0);
        }
        for (i, bone) in bones.iter().enumerate() {
            let local =
                rig.as_ref().expect("bones come with a rig").node_local(self.skeleton.unwrap(), &rest_locals, i);
            let (_, rotation, translation) = local.to_scale_rotation_translation(); // rigid: no scale
            let mut node = json!({"name": bone.name, "rotation": rotation.normalize().to_array(), "translation": translation.to_array()});
            let children: Vec<usize> = bones
                .iter()
                .enumerate()
                .filter(|(_, c)| c.parent == Some(i))
                .map(|(c, _)| c + 1)
                .chain(leaves.iter().enumerate().filter(|(_, l)| l.parent == i).map(|(k, _)| 1 + bones.len() + k))
                .collect();
            if !children.is_empty() {
                node["children"] = json!(children);
            }
            nodes.push(node);
        }
        for leaf in &leaves {
            let offset = rig.as_ref().expect("leaves come with a rig").leaf_offset(leaf);
            nodes.push(json!({"name": leaf.name, "translation": offset.to_array()}));
        }
        let root = bones.iter().position(|bone| bone.parent.is_none()).unwrap_or(0);

        let mut animations = Vec::new();
        if let (Some(skeleton), Some(rig)) = (self.skeleton, &rig) {
            for clip in self.clips {
                animations.push(animation(&mut b, skeleton, rig, &rest_locals, clip)?);
            }
        }

        let mut doc = json!({
            "asset": self.rights.asset(),
            "scene": 0,
            "scenes": [{"name": self.name, "nodes": if skin.is_some() { vec![0, root + 1] } else { vec![0] }}],
            "nodes": nodes,
            "meshes": [{"name": self.name, "primitives": [{
                "attributes": attributes, "indices": a_idx, "material": 0, "mode": 4
            }]}],
            "materials": [{"name": "albedo", "pbrMetallicRoughness": {"baseColorTexture": {"index": 0}, "metallicFactor": 0.0, "roughnessFactor": 0.85}}],
            "textures": [{"sampler": 0, "source": 0}],
            "samplers": [{"magFilter": 9729, "minFilter": 9987, "wrapS": 33071, "wrapT": 33071}],
            "images": [{"name": "albedo", "bufferView": image_view, "mimeType": "image/png"}],
        });
        if let Some(ibm) = skin {
            doc["skins"] = json!([{"name": "mixamorig", "inverseBindMatrices": ibm, "joints": (1..=bones.len() + leaves.len()).collect::<Vec<_>>(), "skeleton": root + 1}]);
        }
        if !animations.is_empty() {
            doc["animations"] = json!(animations);
        }
        if let Some(licence) = self.vrm {
            let skeleton = self.skeleton.ok_or_else(|| Error::Invalid("a VRM needs a skeleton".into()))?;
            let copyright = self.rights.copyright();
            let meta = VrmMeta { name: self.name, author: &self.rights.likeness_owner, copyright: &copyright, licence };
            doc["extensionsUsed"] = json!(["VRMC_vrm"]);
            doc["extensions"] = json!({"VRMC_vrm": vrm_extension(skeleton, &leaves, &meta).map_err(Error::Invalid)?});
        }
        doc["accessors"] = json!(b.accessors);
        doc["bufferViews"] = json!(b.buffer_views);
        while b.bin.len() % 4 != 0 {
            b.bin.push(0);
        }
        doc["buffers"] = json!([{"byteLength": b.bin.len()}]);
        Ok(pack_glb(&serde_json::to_vec(&doc).expect("JSON of plain values"), &b.bin))
    }
}

/// Rotation channels for every bone whose node the clip turns away from the file's rest (the T-pose), a
/// translation channel for the root where it leaves the rest's place.
fn animation(b: &mut Builder, skeleton: &Skeleton, rig: &ExportRig, rest: &[Affine3A], clip: &Clip) -> Result<Value> {
    if clip.times.len() < 2 || clip.times.len() != clip.poses.len() || clip.times.windows(2).any(|w| !(w[1] > w[0])) {
        return Err(Error::Invalid(format!("clip {}: times must increase and match the poses", clip.name)));
    }
    let locals: Vec<Vec<Affine3A>> = clip.poses.iter().map(|p| skeleton.local_transforms(p)).collect();
    let times: Vec<[f32; 1]> = clip.times.iter().map(|&t| [t]).collect();
    let input = b.floats(&times, "SCALAR", None);
    let (mut samplers, mut channels) = (Vec::new(), Vec::new());
    for (i, bone) in skeleton.bones.iter().enumerate() {
        let rest_node = rig.node_local(skeleton, rest, i);
        let rest_rotation = Quat::from_mat3a(&rest_node.matrix3).normalize();
        let nodes: Vec<Affine3A> = locals.iter().map(|l| rig.node_local(skeleton, l, i)).collect();
        let rotations: Vec<Quat> = nodes.iter().map(|n| Quat::from_mat3a(&n.matrix3).normalize()).collect();
        if rotations.iter().any(|q| q.angle_between(rest_rotation) > 1e-5) {
            let mut previous = Quat::IDENTITY;
            let rotations: Vec<[f32; 4]> = rotations
                .into_iter()
                .map(|mut q| {
                    // Keep consecutive keys in one hemisphere so linear interpolation takes the short way.
                    if q.dot(previous) < 0.0 {
                        q = -q;
                    }
                    previous = q;
                    q.to_array()
                })
                .collect();
            let output = b.floats(&rotations, "VEC4", None);
            samplers.push(json!({"input": input, "output": output, "interpolation": "LINEAR"}));
            channels.push(json!({"sampler": samplers.len() - 1, "target": {"node": i + 1, "path": "rotation"}}));
        }
        // The root moves in the clip, or stands lower than the rest lifts it (the rest's legs hang straight).
        if bone.parent.is_none() && nodes.iter().any(|n| (n.translation - rest_node.translation).length() > 1e-7) {
            let translations: Vec<[f32; 3]> = nodes.iter().map(|n| Vec3::from(n.translation).to_array()).collect();
            let output = b.floats(&translations, "VEC3", None);
            samplers.push(json!({"input": input, "output": output, "interpolation": "LINEAR"}));
            channels.push(json!({"sampler": samplers.len() - 1, "target": {"node": i + 1, "path": "translation"}}));
        }
    }
    if channels.is_empty() {
        return Err(Error::Invalid(format!("clip {} moves nothing", clip.name)));
    }
    Ok(json!({"name": clip.name, "samplers": samplers, "channels": channels}))
}

/// GLB container: 12-byte header, JSON chunk padded with spaces, BIN chunk padded with zeros.
fn pack_glb(json: &[u8], bin: &[u8]) -> Vec<u8> {
    let pad = |len: usize| (4 - len % 4) % 4;
    let json_len = json.len() + pad(json.len());
    let bin_len = bin.len() + pad(bin.len());
    let total = 12 + 8 + json_len + 8 + bin_len;
    let mut out = Vec::with_capacity(total);
    out.extend_from_slice(b"glTF");
    out.extend_from_slice(&2u32.to_le_bytes());
    out.extend_from_slice(&(total as u32).to_le_bytes());
    out.extend_from_slice(&(json_len as u32).to_le_bytes());
    out.extend_from_slice(b"JSON");
    out.extend_from_slice(json);
    out.extend(std::iter::repeat_n(b' ', pad(json.len())));
    out.extend_from_slice(&(bin_len as u32).to_le_bytes());
    out.extend_from_slice(b"BIN\0");
    out.extend_from_slice(bin);
    out.extend(std::iter::repeat_n(0u8, pad(bin.len())));
    out
}
