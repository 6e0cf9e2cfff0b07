//! glTF 2.0 binary (GLB) writer for a skinned, textured, animated avatar.
//!
//! Layout: node 0 is the mesh (a scene root without transform, as the spec asks of skinned meshes); with a
//! skeleton, nodes 1.. are the bones in skeleton order (node = 1 + bone index), bone 0 a second scene root, then
//! the leaf joints Mixamo characters end their chains with ([`leaf_joints`]: `HeadTop_End`, finger tips `*4`,
//! `*Toe_End`), which carry no weight but let clips and retargeting tools that name them find them.
//! Without one (a static mesh, e.g. a simulator's ground truth) there is no skin and no animation. All data is in
//! one binary buffer; every accessor carries min and max. Metres, Y up, facing +Z.

use crate::anim::Clip;
use crate::body::Skeleton;
use crate::error::{Error, Result};
use crate::mesh::SkinnedMesh;
use glam::Quat;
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
    fn asset(&self) -> Value {
        let made = self.made_by.as_deref().map(|m| format!(", made at {m}")).unwrap_or_default();
        let mut asset = json!({
            "version": "2.0",
            "generator": concat!("lifelike ", env!("CARGO_PKG_VERSION")),
            "copyright": format!(
                "Likeness: {}, all rights reserved{made}. Body model: MakeHuman/MPFB2, {BODY_MODEL_LICENCE}.",
                self.likeness_owner
            ),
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
    /// The leaf's place in its parent's bone frame (along the parent's +Y: the frame is the parent's).
    pub offset: glam::Vec3,
}

/// Mixamo's leaf joints for a skeleton with Mixamo names: `HeadTop_End` on the head, `*Hand<Finger>4` on each
/// third finger bone, `*Toe_End` on each toe; each at its parent's tail, in its parent's orientation.
pub fn leaf_joints(skeleton: &Skeleton) -> Vec<LeafJoint> {
    let mut leaves = Vec::new();
    for (i, bone) in skeleton.bones.iter().enumerate() {
        let (prefix, short) = match bone.name.split_once(':') {
            Some((p, s)) => (format!("{p}:"), s),
            None => (String::new(), bone.name.as_str()),
        };
        let leaf = if short == "Head" {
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
    leaves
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
        while self.bin.len() % 4 != 0 {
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
            let mut ibm: Vec<[f32; 16]> =
                skeleton.inverse_bind_matrices().iter().map(|m| glam::Mat4::from(*m).to_cols_array()).collect();
            for leaf in &leaves {
                let world = skeleton.bones[leaf.parent].rest_world * glam::Affine3A::from_translation(leaf.offset);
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
            let (scale, rotation, translation) = bone.rest_local.to_scale_rotation_translation();
            let _ = scale; // rigid bones: the rest frames are orthonormal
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
            nodes.push(json!({"name": leaf.name, "translation": leaf.offset.to_array()}));
        }
        let root = bones.iter().position(|bone| bone.parent.is_none()).unwrap_or(0);

        let mut animations = Vec::new();
        if let Some(skeleton) = self.skeleton {
            for clip in self.clips {
                animations.push(animation(&mut b, skeleton, clip)?);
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
        doc["accessors"] = json!(b.accessors);
        doc["bufferViews"] = json!(b.buffer_views);
        while b.bin.len() % 4 != 0 {
            b.bin.push(0);
        }
        doc["buffers"] = json!([{"byteLength": b.bin.len()}]);
        Ok(pack_glb(&serde_json::to_vec(&doc).expect("JSON of plain values"), &b.bin))
    }
}

/// Rotation channels for every bone the clip moves, a translation channel for the root if it moves.
fn animation(b: &mut Builder, skeleton: &Skeleton, clip: &Clip) -> Result<Value> {
    if clip.times.len() < 2 || clip.times.len() != clip.poses.len() || clip.times.windows(2).any(|w| !(w[1] > w[0])) {
        return Err(Error::Invalid(format!("clip {}: times must increase and match the poses", clip.name)));
    }
    let locals: Vec<Vec<glam::Affine3A>> = clip.poses.iter().map(|p| skeleton.local_transforms(p)).collect();
    let times: Vec<[f32; 1]> = clip.times.iter().map(|&t| [t]).collect();
    let input = b.floats(&times, "SCALAR", None);
    let (mut samplers, mut channels) = (Vec::new(), Vec::new());
    for (i, bone) in skeleton.bones.iter().enumerate() {
        let moves = clip.poses.iter().any(|p| p.rotations[i].angle_between(Quat::IDENTITY) > 1e-5);
        if moves {
            let mut previous = Quat::IDENTITY;
            let rotations: Vec<[f32; 4]> = locals
                .iter()
                .map(|l| {
                    let mut q = Quat::from_mat3a(&l[i].matrix3).normalize();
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
        if bone.parent.is_none() && clip.poses.iter().any(|p| p.root_offset.length() > 1e-7) {
            let translations: Vec<[f32; 3]> =
                locals.iter().map(|l| glam::Vec3::from(l[i].translation).to_array()).collect();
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
