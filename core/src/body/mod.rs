//! The open parametric body: MakeHuman's hm08 base mesh (CC0) with its macro shape targets, the Mixamo-named
//! skeleton and skin weights of MPFB2, and the COCO-17 + 6 foot keypoint regressor.
//!
//! Pipeline: [`ShapeParams`] -> [`BodyModel::shape`] (template + weighted targets) -> [`Skeleton::from_vertices`]
//! (joints from the shaped vertices) -> [`Pose`] -> [`Skeleton::skinning_matrices`] -> [`skin_vertices`] (LBS).

mod phenotype;
mod pose;
mod skeleton;

pub use phenotype::ShapeParams;
pub use pose::{Pose, StandardPose, bone_named};
pub use skeleton::{Bone, Skeleton, mixamo_frame, skin_vertices};

use crate::asset::SectionFile;
use crate::error::Result;
use glam::{Vec2, Vec3};
use std::path::Path;

pub const KEYPOINT_COUNT: usize = 23;

/// How one end (head or tail) of a bone is placed: the mean of these model vertices (CUBE and MEAN strategies
/// both reduce to that; a CUBE is the 8 corners of a joint helper cube).
#[derive(Clone, Debug)]
pub struct JointRule {
    pub strategy: String,
    pub vertices: Vec<u32>,
}

#[derive(Clone, Debug)]
pub struct BoneDef {
    /// Mixamo name with its `mixamorig:` prefix, as Mixamo's own exports spell it.
    pub name: String,
    /// Parents come before their children in [`BodyModel::bones`].
    pub parent: Option<usize>,
    /// Blender bone roll in radians (twist about the bone axis, in Blender's Z-up frame).
    pub roll: f32,
    pub head: JointRule,
    pub tail: JointRule,
}

struct MacroTarget {
    factors: Vec<String>,
    /// Entries [start, start + count) of the shared vertex/offset arrays.
    start: usize,
    count: usize,
    /// Metres per quantisation unit.
    step: f32,
}

/// A keypoint as a convex combination of model vertices.
#[derive(Clone, Debug)]
pub struct KeypointRegressor {
    pub name: String,
    pub vertices: Vec<u32>,
    pub weights: Vec<f32>,
}

/// The body model as loaded from `assets/body/hm08.*`. Model vertices are the 13,380 body vertices followed by
/// the helper vertices (joint cubes, eyes, ...) that joints and keypoints are computed from.
pub struct BodyModel {
    pub body_vertex_count: usize,
    pub template: Vec<Vec3>,
    /// Body triangles (indices into the body vertices), outward facing counter-clockwise.
    pub triangles: Vec<[u32; 3]>,
    /// UV index of each triangle corner; a vertex on a UV seam has several UVs.
    pub triangle_uvs: Vec<[u32; 3]>,
    /// glTF convention: origin top-left, v down.
    pub uvs: Vec<Vec2>,
    /// Mirror twin of each body vertex (x -> -x).
    pub mirror: Vec<u32>,
    pub skin_joints: Vec<[u8; 4]>,
    /// Normalised: each row sums to 1.
    pub skin_weights: Vec<[f32; 4]>,
    pub bones: Vec<BoneDef>,
    pub keypoints: Vec<KeypointRegressor>,
    targets: Vec<MacroTarget>,
    target_vertices: Vec<u16>,
    target_offsets: Vec<[i16; 3]>,
}

impl BodyModel {
    /// Loads the shipped body asset from [`crate::asset::assets_dir`].
    pub fn load_default() -> Result<Self> {
        Self::load(&crate::asset::assets_dir().join("body"))
    }

    /// Loads `hm08.json` + `hm08.bin` from `dir`, checking every index against the arrays it points into.
    pub fn load(dir: &Path) -> Result<Self> {
        let file = SectionFile::open(dir, "hm08")?;
        let h = &file.header;
        if h["format"] != "lifelike-body/1" {
            return Err(file.error(format!("unknown body asset format {}", h["format"])));
        }
        let n_body = h["body_vertices"].as_u64().unwrap_or(0) as usize;
        let template: Vec<Vec3> = file.f32s::<3>("template_positions")?.into_iter().map(Vec3::from).collect();
        let n_model = template.len();
        if n_body == 0 || n_body > n_model {
            return Err(file.error("body_vertices is inconsistent with template_positions"));
        }
        let triangles = file.u32s::<3>("triangle_vertices")?;
        let triangle_uvs = file.u32s::<3>("triangle_uvs")?;
        let uvs: Vec<Vec2> = file.f32s::<2>("uvs")?.into_iter().map(Vec2::from).collect();
        let mirror: Vec<u32> = file.u32s::<1>("mirror")?.into_iter().map(|[m]| m).collect();
        let skin_joints = file.u8s::<4>("skin_joints")?;
        let skin_weights = file.f32s::<4>("skin_weights")?;
        let target_vertices = file.u16s("target_vertices")?;
        let target_offsets = file.i16s::<3>("target_offsets")?;
        let kp_vertices: Vec<u32> = file.u32s::<1>("keypoint_vertices")?.into_iter().map(|[v]| v).collect();
        let kp_weights: Vec<f32> = file.f32s::<1>("keypoint_weights")?.into_iter().map(|[w]| w).collect();

        let bad_index = |what: &str| file.error(format!("{what}: index out of range"));
        if triangles.len() != triangle_uvs.len() || triangles.iter().flatten().any(|&v| v as usize >= n_body) {
            return Err(bad_index("triangle_vertices"));
        }
        if triangle_uvs.iter().flatten().any(|&t| t as usize >= uvs.len()) {
            return Err(bad_index("triangle_uvs"));
        }
        if mirror.len() != n_body || mirror.iter().any(|&m| m as usize >= n_body) {
            return Err(bad_index("mirror"));
        }
        if skin_joints.len() != n_model || skin_weights.len() != n_model {
            return Err(file.error("skin arrays do not cover every model vertex"));
        }
        if target_vertices.len() != target_offsets.len() || target_vertices.iter().any(|&v| v as usize >= n_model) {
            return Err(bad_index("target_vertices"));
        }

        let mut bones = Vec::new();
        for (i, b) in h["bones"].as_array().into_iter().flatten().enumerate() {
            let rule = |e: &serde_json::Value| -> Result<JointRule> {
                let vertices: Vec<u32> = e["vertices"]
                    .as_array()
                    .into_iter()
                    .flatten()
                    .filter_map(|v| v.as_u64())
                    .map(|v| v as u32)
                    .collect();
                if vertices.is_empty() || vertices.iter().any(|&v| v as usize >= n_model) {
                    return Err(file.error(format!("bone {i}: bad joint vertex list")));
                }
                Ok(JointRule { strategy: e["strategy"].as_str().unwrap_or("").to_string(), vertices })
            };
            let parent = b["parent"].as_u64().map(|p| p as usize);
            if parent.is_some_and(|p| p >= i) {
                return Err(file.error(format!("bone {i}: parent must come before its child")));
            }
            bones.push(BoneDef {
                name: b["name"].as_str().unwrap_or("").to_string(),
                parent,
                roll: b["roll"].as_f64().unwrap_or(0.0) as f32,
                head: rule(&b["head"])?,
                tail: rule(&b["tail"])?,
            });
        }
        if bones.is_empty() || bones.len() > 256 || bones.iter().skip(1).any(|b| b.parent.is_none()) {
            return Err(file.error("the skeleton needs one root and at most 256 bones"));
        }
        if skin_joints.iter().flatten().any(|&j| j as usize >= bones.len()) {
            return Err(bad_index("skin_joints"));
        }

        let mut targets = Vec::new();
        for t in h["targets"].as_array().into_iter().flatten() {
            let start = t["start"].as_u64().unwrap_or(u64::MAX) as usize;
            let count = t["count"].as_u64().unwrap_or(u64::MAX) as usize;
            if start.checked_add(count).is_none_or(|e| e > target_vertices.len()) {
                return Err(file.error(format!("target {}: entries out of range", t["name"])));
            }
            let factors =
                t["factors"].as_array().into_iter().flatten().filter_map(|f| f.as_str()).map(str::to_string).collect();
            targets.push(MacroTarget { factors, start, count, step: t["step"].as_f64().unwrap_or(0.0) as f32 });
        }

        let mut keypoints = Vec::new();
        for k in h["keypoints"].as_array().into_iter().flatten() {
            let start = k["start"].as_u64().unwrap_or(u64::MAX) as usize;
            let count = k["count"].as_u64().unwrap_or(u64::MAX) as usize;
            let end = start.checked_add(count).filter(|&e| e <= kp_vertices.len() && e <= kp_weights.len());
            let Some(end) = end else { return Err(bad_index("keypoints")) };
            if kp_vertices[start..end].iter().any(|&v| v as usize >= n_model) {
                return Err(bad_index("keypoint_vertices"));
            }
            keypoints.push(KeypointRegressor {
                name: k["name"].as_str().unwrap_or("").to_string(),
                vertices: kp_vertices[start..end].to_vec(),
                weights: kp_weights[start..end].to_vec(),
            });
        }
        if keypoints.len() != KEYPOINT_COUNT {
            return Err(file.error(format!("{} keypoints, expected {KEYPOINT_COUNT}", keypoints.len())));
        }

        Ok(BodyModel {
            body_vertex_count: n_body,
            template,
            triangles,
            triangle_uvs,
            uvs,
            mirror,
            skin_joints,
            skin_weights,
            bones,
            keypoints,
            targets,
            target_vertices,
            target_offsets,
        })
    }

    /// Shaped model vertices (body + helpers) at rest: template + sum over macro targets of weight * offsets.
    pub fn shape(&self, params: &ShapeParams) -> Vec<Vec3> {
        let mut vertices = self.template.clone();
        for t in &self.targets {
            let w = params.target_weight(t.factors.iter().map(String::as_str));
            if w == 0.0 {
                continue;
            }
            let scale = w * t.step;
            let range = t.start..t.start + t.count;
            for (&v, d) in self.target_vertices[range.clone()].iter().zip(&self.target_offsets[range]) {
                vertices[v as usize] += scale * Vec3::new(d[0] as f32, d[1] as f32, d[2] as f32);
            }
        }
        vertices
    }

    /// Number of macro targets with non-zero weight for these parameters.
    pub fn active_target_count(&self, params: &ShapeParams) -> usize {
        self.targets.iter().filter(|t| params.target_weight(t.factors.iter().map(String::as_str)) != 0.0).count()
    }

    /// Keypoints (COCO-17 then 6 foot points) of a set of model vertices, posed or not.
    pub fn keypoints(&self, vertices: &[Vec3]) -> Vec<Vec3> {
        self.keypoints
            .iter()
            .map(|k| k.vertices.iter().zip(&k.weights).map(|(&v, &w)| w * vertices[v as usize]).sum())
            .collect()
    }

    /// Whether a bone moves the head (the head itself, its top and the eyes), by its Mixamo name.
    pub fn is_head_bone(name: &str) -> bool {
        let name = name.trim_start_matches("mixamorig:");
        name == "Head" || name.starts_with("HeadTop") || name.contains("Eye")
    }

    /// The bone that moves a model vertex most (its largest skin weight): how body parts are told apart.
    pub fn dominant_bone(&self, vertex: usize) -> usize {
        let (joints, weights) = (self.skin_joints[vertex], self.skin_weights[vertex]);
        let k = (0..4).max_by(|&a, &b| weights[a].total_cmp(&weights[b])).unwrap_or(0);
        joints[k] as usize
    }

    pub fn bone_index(&self, name: &str) -> Option<usize> {
        self.bones.iter().position(|b| b.name == name || b.name.strip_prefix("mixamorig:") == Some(name))
    }
}
