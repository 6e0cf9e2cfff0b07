//! The avatar preview: a GLB read back from a file (the spool's copy while the guest decides, the stick's copy
//! once written), posed by its own animation clips (linear blend skinning of the file's joints and weights,
//! sampled from the file's channels) and drawn by the project's CPU rasterizer (`lifelike_core::render::raster`)
//! into an RGBA image that the UI shows as a texture.

use glam::{Affine3A, Mat4, Quat, Vec2, Vec3};
use lifelike_core::camera::Camera;
use lifelike_core::render::raster::{NO_TRIANGLE, rasterize_parallel};

/// One animation channel of a node.
#[derive(Clone, Debug)]
enum Values {
    Translation(Vec<Vec3>),
    Rotation(Vec<Quat>),
    Scale(Vec<Vec3>),
}

#[derive(Clone, Debug)]
struct Channel {
    node: usize,
    times: Vec<f32>,
    values: Values,
    step: bool,
}

#[derive(Clone, Debug)]
pub struct Clip {
    pub name: String,
    pub duration: f32,
    channels: Vec<Channel>,
}

#[derive(Clone, Copy, Debug, PartialEq)]
struct Trs {
    t: Vec3,
    r: Quat,
    s: Vec3,
}

impl Trs {
    fn matrix(&self) -> Affine3A {
        Affine3A::from_scale_rotation_translation(self.s, self.r, self.t)
    }
}

/// A skinned, textured mesh read from a GLB, ready to pose and draw.
#[derive(Clone)]
pub struct AvatarModel {
    pub positions: Vec<Vec3>,
    pub normals: Vec<Vec3>,
    pub uvs: Vec<Vec2>,
    pub triangles: Vec<[u32; 3]>,
    joints: Vec<[u16; 4]>,
    weights: Vec<[f32; 4]>,
    /// Skin joint -> node index, and its inverse bind matrix.
    skin_nodes: Vec<usize>,
    inverse_bind: Vec<Affine3A>,
    /// Nodes parents first, with their parent and rest transform.
    order: Vec<usize>,
    parent: Vec<Option<usize>>,
    rest: Vec<Trs>,
    pub clips: Vec<Clip>,
    /// Base colour texture, sRGB RGB8, and its size; 1x1 grey when the file has none.
    texture: Vec<u8>,
    tex_size: (u32, u32),
    /// Bounds of the bind pose, for framing.
    pub bounds: (Vec3, Vec3),
    pub file_bytes: usize,
}

impl AvatarModel {
    /// Reads a GLB (the first skinned mesh primitive, its skin, clips and base colour texture).
    pub fn from_glb(bytes: &[u8]) -> Result<AvatarModel, String> {
        let (doc, buffers, images) = gltf::import_slice(bytes).map_err(|e| format!("not a readable GLB: {e}"))?;
        let node_count = doc.nodes().count();
        let mut parent = vec![None; node_count];
        for n in doc.nodes() {
            for c in n.children() {
                parent[c.index()] = Some(n.index());
            }
        }
        let mut order = Vec::with_capacity(node_count);
        let mut stack: Vec<usize> = (0..node_count).filter(|&i| parent[i].is_none()).collect();
        stack.reverse();
        while let Some(i) = stack.pop() {
            order.push(i);
            let node = doc.nodes().nth(i).ok_or("node index out of range")?;
            for c in node.children() {
                stack.push(c.index());
            }
        }
        if order.len() != node_count {
            return Err("the node hierarchy has a cycle".into());
        }
        let rest: Vec<Trs> = doc
            .nodes()
            .map(|n| {
                let (t, r, s) = n.transform().decomposed();
                Trs { t: Vec3::from(t), r: Quat::from_array(r), s: Vec3::from(s) }
            })
            .collect();
        let node =
            doc.nodes().find(|n| n.mesh().is_some() && n.skin().is_some()).ok_or("the file has no skinned mesh")?;
        let skin = node.skin().expect("checked");
        let mesh = node.mesh().expect("checked");
        let primitive = mesh.primitives().next().ok_or("the mesh has no primitive")?;
        if primitive.mode() != gltf::mesh::Mode::Triangles {
            return Err("the mesh is not made of triangles".into());
        }
        let reader = primitive.reader(|b| buffers.get(b.index()).map(|d| &d.0[..]));
        let positions: Vec<Vec3> =
            reader.read_positions().ok_or("the mesh has no positions")?.map(Vec3::from).collect();
        let n = positions.len();
        let normals: Vec<Vec3> = match reader.read_normals() {
            Some(it) => it.map(Vec3::from).collect(),
            None => vec![Vec3::Y; n],
        };
        let uvs: Vec<Vec2> = match reader.read_tex_coords(0) {
            Some(it) => it.into_f32().map(Vec2::from).collect(),
            None => vec![Vec2::ZERO; n],
        };
        let joints: Vec<[u16; 4]> = reader.read_joints(0).ok_or("the mesh has no joints")?.into_u16().collect();
        let weights: Vec<[f32; 4]> = reader.read_weights(0).ok_or("the mesh has no weights")?.into_f32().collect();
        let indices: Vec<u32> = match reader.read_indices() {
            Some(it) => it.into_u32().collect(),
            None => (0..n as u32).collect(),
        };
        if normals.len() != n || uvs.len() != n || joints.len() != n || weights.len() != n {
            return Err("the mesh's attributes have different lengths".into());
        }
        if !indices.len().is_multiple_of(3) || indices.iter().any(|&i| i as usize >= n) {
            return Err("the mesh's indices are not triangles of its vertices".into());
        }
        let triangles: Vec<[u32; 3]> = indices.chunks(3).map(|c| [c[0], c[1], c[2]]).collect();
        let skin_nodes: Vec<usize> = skin.joints().map(|j| j.index()).collect();
        let skin_reader = skin.reader(|b| buffers.get(b.index()).map(|d| &d.0[..]));
        let inverse_bind: Vec<Affine3A> = match skin_reader.read_inverse_bind_matrices() {
            Some(it) => it.map(|m| Affine3A::from_mat4(Mat4::from_cols_array_2d(&m))).collect(),
            None => vec![Affine3A::IDENTITY; skin_nodes.len()],
        };
        if inverse_bind.len() != skin_nodes.len() {
            return Err("the skin's inverse bind matrices do not match its joints".into());
        }
        if joints.iter().flatten().any(|&j| j as usize >= skin_nodes.len()) {
            return Err("a vertex names a joint the skin does not have".into());
        }
        let mut clips = Vec::new();
        for a in doc.animations() {
            let mut channels = Vec::new();
            let mut duration = 0.0f32;
            for c in a.channels() {
                let r = c.reader(|b| buffers.get(b.index()).map(|d| &d.0[..]));
                let Some(times) = r.read_inputs() else { continue };
                let times: Vec<f32> = times.collect();
                let Some(outputs) = r.read_outputs() else { continue };
                use gltf::animation::util::ReadOutputs;
                let values = match outputs {
                    ReadOutputs::Translations(it) => Values::Translation(it.map(Vec3::from).collect()),
                    ReadOutputs::Rotations(it) => Values::Rotation(it.into_f32().map(Quat::from_array).collect()),
                    ReadOutputs::Scales(it) => Values::Scale(it.map(Vec3::from).collect()),
                    ReadOutputs::MorphTargetWeights(_) => continue,
                };
                let len = match &values {
                    Values::Translation(v) | Values::Scale(v) => v.len(),
                    Values::Rotation(v) => v.len(),
                };
                let interpolation = c.sampler().interpolation();
                if len != times.len()
                    || times.is_empty()
                    || interpolation == gltf::animation::Interpolation::CubicSpline
                {
                    continue;
                }
                duration = duration.max(*times.last().expect("not empty"));
                let step = interpolation == gltf::animation::Interpolation::Step;
                channels.push(Channel { node: c.target().node().index(), times, values, step });
            }
            let name = a.name().unwrap_or("clip").to_string();
            clips.push(Clip { name, duration, channels });
        }
        let (texture, tex_size) = primitive
            .material()
            .pbr_metallic_roughness()
            .base_color_texture()
            .and_then(|t| images.get(t.texture().source().index()))
            .and_then(|img| {
                let (w, h) = (img.width, img.height);
                let rgb: Vec<u8> = match img.format {
                    gltf::image::Format::R8G8B8 => img.pixels.clone(),
                    gltf::image::Format::R8G8B8A8 => img.pixels.chunks(4).flat_map(|p| [p[0], p[1], p[2]]).collect(),
                    _ => return None,
                };
                Some((rgb, (w, h)))
            })
            .unwrap_or_else(|| (vec![180, 180, 180], (1, 1)));
        let lo = positions.iter().fold(Vec3::splat(f32::MAX), |a, &p| a.min(p));
        let hi = positions.iter().fold(Vec3::splat(f32::MIN), |a, &p| a.max(p));
        Ok(AvatarModel {
            positions,
            normals,
            uvs,
            triangles,
            joints,
            weights,
            skin_nodes,
            inverse_bind,
            order,
            parent,
            rest,
            clips,
            texture,
            tex_size,
            bounds: (lo, hi),
            file_bytes: bytes.len(),
        })
    }

    pub fn clip_index(&self, name: &str) -> Option<usize> {
        self.clips.iter().position(|c| c.name == name)
    }

    /// The skinning matrix of each skin joint with clip `clip` at time `t` (looped); None: the bind pose, the
    /// vertices as stored (the booth's files rest in a T-pose for retargeting, but bind in the relaxed A-pose the
    /// guest is shown in).
    pub fn joint_matrices(&self, clip: Option<usize>, t: f32) -> Vec<Affine3A> {
        if clip.and_then(|c| self.clips.get(c)).is_none() {
            return vec![Affine3A::IDENTITY; self.skin_nodes.len()];
        }
        let mut local = self.rest.clone();
        if let Some(c) = clip.and_then(|c| self.clips.get(c)) {
            let t = if c.duration > 0.0 { t.rem_euclid(c.duration) } else { 0.0 };
            for ch in &c.channels {
                let (k, f) = locate(&ch.times, t);
                let f = if ch.step { 0.0 } else { f };
                let k1 = (k + 1).min(ch.times.len() - 1);
                let trs = &mut local[ch.node];
                match &ch.values {
                    Values::Translation(v) => trs.t = v[k].lerp(v[k1], f),
                    Values::Scale(v) => trs.s = v[k].lerp(v[k1], f),
                    Values::Rotation(v) => trs.r = v[k].slerp(v[k1], f).normalize(),
                }
            }
        }
        let mut global = vec![Affine3A::IDENTITY; local.len()];
        for &i in &self.order {
            let m = local[i].matrix();
            global[i] = match self.parent[i] {
                Some(p) => global[p] * m,
                None => m,
            };
        }
        self.skin_nodes.iter().zip(&self.inverse_bind).map(|(&n, ib)| global[n] * *ib).collect()
    }

    /// Positions and normals posed by `joint_matrices`.
    pub fn skin(&self, matrices: &[Affine3A]) -> (Vec<Vec3>, Vec<Vec3>) {
        let mut p = Vec::with_capacity(self.positions.len());
        let mut n = Vec::with_capacity(self.positions.len());
        for i in 0..self.positions.len() {
            let (j, w) = (self.joints[i], self.weights[i]);
            let (mut pp, mut nn) = (Vec3::ZERO, Vec3::ZERO);
            for k in 0..4 {
                if w[k] != 0.0 {
                    let m = &matrices[j[k] as usize];
                    pp += w[k] * m.transform_point3(self.positions[i]);
                    nn += w[k] * m.transform_vector3(self.normals[i]);
                }
            }
            p.push(pp);
            n.push(nn.normalize_or_zero());
        }
        (p, n)
    }

    /// The base colour texture, sRGB RGB8, and its size.
    pub fn texture(&self) -> (&[u8], (u32, u32)) {
        (&self.texture, self.tex_size)
    }

    fn albedo(&self, uv: Vec2) -> [f32; 3] {
        let (w, h) = self.tex_size;
        let x = ((uv.x.fract() + 1.0).fract() * w as f32) as u32;
        let y = ((uv.y.fract() + 1.0).fract() * h as f32) as u32;
        let i = 3 * (y.min(h - 1) * w + x.min(w - 1)) as usize;
        [self.texture[i] as f32, self.texture[i + 1] as f32, self.texture[i + 2] as f32]
    }
}

/// Index of the key at or before `t`, and the fraction towards the next one.
fn locate(times: &[f32], t: f32) -> (usize, f32) {
    if t <= times[0] {
        return (0, 0.0);
    }
    let k = times.partition_point(|&x| x <= t).saturating_sub(1);
    if k + 1 >= times.len() {
        return (times.len() - 1, 0.0);
    }
    let span = times[k + 1] - times[k];
    (k, if span > 0.0 { ((t - times[k]) / span).clamp(0.0, 1.0) } else { 0.0 })
}

/// How the preview looks at the avatar.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct View {
    /// Turn about the vertical axis, radians (0: the avatar faces the viewer; pi: its back).
    pub yaw: f32,
    pub clip: Option<usize>,
    pub time: f32,
}

/// The preview's camera for a `width` x `height` picture of the avatar, and its light (a unit vector towards it):
/// the same for the CPU and the wgpu preview.
pub fn framing(model: &AvatarModel, view: &View, width: u32, height: u32) -> (Camera, Vec3) {
    let (lo, hi) = model.bounds;
    let centre = 0.5 * (lo + hi);
    // Frame the bind pose's height (clips stay near it) with some room, whatever the aspect.
    let fov_y = 30.0f32;
    let half = 0.5 * (hi.y - lo.y).max(0.1) * 1.12;
    let aspect = width as f32 / height.max(1) as f32;
    let half_w = 0.5 * (hi.x - lo.x).max(0.1) * 1.3;
    let needed = half.max(half_w / aspect);
    let distance = needed / (0.5 * fov_y.to_radians()).tan() + 0.5 * (hi.z - lo.z);
    let eye = centre + distance * Vec3::new(view.yaw.sin(), 0.0, view.yaw.cos());
    let camera = Camera::look_at(eye, centre, Vec3::Y, width, height, fov_y);
    // A light over the viewer's right shoulder, turning with the camera.
    let to_eye = (eye - centre).normalize();
    let right = Vec3::Y.cross(to_eye).normalize();
    (camera, (to_eye + 0.4 * right + 0.6 * Vec3::Y).normalize())
}

/// Draws the avatar into `width` x `height` RGBA8 pixels on `background` (sRGB; alpha is 255 everywhere).
pub fn render(model: &AvatarModel, view: &View, width: u32, height: u32, background: [u8; 3]) -> Vec<u8> {
    let m = model.joint_matrices(view.clip, view.time);
    let (positions, normals) = model.skin(&m);
    let (camera, light) = framing(model, view, width, height);
    let r = rasterize_parallel(&camera, &positions, &model.triangles);
    let mut out = vec![0u8; (width * height * 4) as usize];
    for (i, px) in out.chunks_exact_mut(4).enumerate() {
        let t = r.triangle[i];
        if t == NO_TRIANGLE {
            px.copy_from_slice(&[background[0], background[1], background[2], 255]);
            continue;
        }
        let tri = model.triangles[t as usize];
        let b = r.barycentric[i];
        let n = (b[0] * normals[tri[0] as usize] + b[1] * normals[tri[1] as usize] + b[2] * normals[tri[2] as usize])
            .normalize_or_zero();
        let uv =
            b[0] * model.uvs[tri[0] as usize] + b[1] * model.uvs[tri[1] as usize] + b[2] * model.uvs[tri[2] as usize];
        let lit = 0.45 + 0.65 * n.dot(light).max(0.0);
        let a = model.albedo(uv);
        px.copy_from_slice(&[
            (a[0] * lit).min(255.0) as u8,
            (a[1] * lit).min(255.0) as u8,
            (a[2] * lit).min(255.0) as u8,
            255,
        ]);
    }
    out
}

/// A small avatar made from the project's body model, for the attract loop and the tests: the average body
/// in one plain colour, exported to GLB by the core's exporter and read back like a guest's file.
pub fn sample_glb() -> Result<Vec<u8>, String> {
    use lifelike_core::avatar::Avatar;
    use lifelike_core::body::{BodyModel, ShapeParams};
    use lifelike_core::image::LinearImage;
    let model = BodyModel::load_default().map_err(|e| e.to_string())?;
    let avatar = Avatar::from_shape(&model, &ShapeParams::default(), |_| {
        // A plain mannequin grey-blue: the attract figure is nobody in particular.
        LinearImage::new(8, 8, Vec3::new(0.30, 0.36, 0.48))
    });
    avatar.to_glb("lifelike attract").map_err(|e| e.to_string())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn locate_finds_keys_and_fractions() {
        let t = [0.0, 1.0, 3.0];
        assert_eq!(locate(&t, -1.0), (0, 0.0));
        assert_eq!(locate(&t, 0.5), (0, 0.5));
        assert_eq!(locate(&t, 2.0), (1, 0.5));
        assert_eq!(locate(&t, 5.0), (2, 0.0));
    }
}
