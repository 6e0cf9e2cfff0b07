//! The person in the simulated booth: a sampled body, dressed by displacing garment regions off the skin,
//! standing in a varied A-pose, feet on the floor.

use crate::wardrobe::{self, Garment, Wardrobe};
use glam::Vec2;
use glam::{Quat, Vec3};
use lifelike_core::avatar::stand_on_ground;
use lifelike_core::body::{BodyModel, Pose, ShapeParams, Skeleton, bone_named, skin_vertices};
use lifelike_core::dmtet::MeshSdf;
use lifelike_core::image::LinearImage;
use lifelike_core::mesh::{SeamSplit, SkinnedMesh, vertex_normals};
use lifelike_core::rng::SplitMix64;
use lifelike_core::texture::{Outfit, Region, bake_outfit};

/// How the subject stands.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Stance {
    /// Upper arms below horizontal, degrees.
    pub arm_angle_deg: f32,
    /// Elbow bend, degrees.
    pub elbow_deg: f32,
    /// Each leg turned outwards, degrees.
    pub leg_spread_deg: f32,
    /// Whole body turned about the vertical, degrees (positive: towards the subject's left).
    pub turn_deg: f32,
}

impl Stance {
    pub fn sample(rng: &mut SplitMix64) -> Stance {
        Stance {
            arm_angle_deg: rng.range(30.0, 60.0),
            elbow_deg: rng.range(0.0, 20.0),
            leg_spread_deg: rng.range(0.0, 7.0),
            turn_deg: rng.range(-12.0, 12.0),
        }
    }

    pub fn pose(&self, skeleton: &Skeleton) -> Pose {
        let mut pose = Pose::rest(skeleton.len());
        let bone = |name: &str| bone_named(skeleton, name);
        let (s, c) = self.arm_angle_deg.to_radians().sin_cos();
        let elbow = self.elbow_deg.to_radians();
        for (side, sign) in [("Left", 1.0f32), ("Right", -1.0)] {
            let arm = Vec3::new(sign * c, -s, 0.0);
            // The forearm bends forwards from the arm's line, in the plane of the arm and the body's front, on
            // both sides (an elbow flexes; it does not bend backwards).
            let forearm = arm * elbow.cos() + Vec3::Z * elbow.sin();
            for (part, direction) in [("Arm", arm), ("ForeArm", forearm), ("Hand", forearm)] {
                if let Some(b) = bone(&format!("{side}{part}")) {
                    skeleton.aim(&mut pose, b, direction);
                }
            }
            if let Some(b) = bone(&format!("{side}UpLeg")) {
                skeleton.rotate_in_world(&mut pose, b, Quat::from_rotation_z(sign * self.leg_spread_deg.to_radians()));
            }
            // Feet back to flat on the floor.
            if let Some(b) = bone(&format!("{side}Foot")) {
                skeleton.rotate_in_world(&mut pose, b, Quat::from_rotation_z(-sign * self.leg_spread_deg.to_radians()));
            }
        }
        if let Some(hips) = bone("Hips") {
            skeleton.rotate_in_world(&mut pose, hips, Quat::from_rotation_y(self.turn_deg.to_radians()));
        }
        pose
    }
}

pub struct Subject {
    pub params: ShapeParams,
    pub outfit: Outfit,
    pub stance: Stance,
    /// Shaped, undressed model vertices in the bind pose (what a body fit should recover).
    pub bind_vertices: Vec<Vec3>,
    pub skeleton: Skeleton,
    /// Bind-pose rotations plus the offset that puts the feet on the floor.
    pub pose: Pose,
    /// Dressed and posed model vertices, world space.
    pub posed_vertices: Vec<Vec3>,
    /// The garments with hanging geometry, posed (none for [`Wardrobe::Fitted`]).
    pub garments: Vec<Garment>,
    /// The dressed, posed outer surface with UVs (what the camera sees from any side): the body without the parts
    /// a garment hides, plus the garments.
    pub mesh: SkinnedMesh,
    pub albedo: LinearImage,
    wardrobe: Wardrobe,
}

impl Subject {
    /// A guest in the fitted layers only.
    pub fn sample(model: &BodyModel, seed: u64, texture_size: u32) -> Subject {
        Self::sample_dressed(model, seed, texture_size, Wardrobe::Fitted)
    }

    /// The guest of `seed` (the same body, stance and outfit colours for every wardrobe) wearing `wardrobe`.
    pub fn sample_dressed(model: &BodyModel, seed: u64, texture_size: u32, wardrobe: Wardrobe) -> Subject {
        let mut rng = SplitMix64::new(seed ^ 0x5u64.wrapping_mul(0x9E37_79B9_7F4A_7C15));
        let params = ShapeParams::sample_guest(&mut rng);
        let stance = Stance::sample(&mut rng);
        let outfit = Outfit::sample(rng.next_u64());
        let mut bind_vertices = model.shape(&params);
        stand_on_ground(&mut bind_vertices, model.body_vertex_count);
        let skeleton = Skeleton::from_vertices(model, &bind_vertices);
        let dressed = dress(model, &bind_vertices, &outfit);
        let albedo = bake_outfit(model, &bind_vertices, &outfit, seed, texture_size);

        let mut pose = stance.pose(&skeleton);
        let posed = skin_vertices(model, &dressed, &skeleton.skinning_matrices(&pose));
        let floor = posed[..model.body_vertex_count].iter().map(|v| v.y).fold(f32::INFINITY, f32::min);
        pose.root_offset.y -= floor;
        let skinning = skeleton.skinning_matrices(&pose);
        let posed_vertices = skin_vertices(model, &dressed, &skinning);
        let body_mesh = SkinnedMesh::from_body(model, &SeamSplit::of(model), &posed_vertices);
        let mut garments = wardrobe::build(model, &dressed, wardrobe, seed);
        wardrobe::pose_all(&mut garments, &skinning);
        let mesh = outer_surface(model, body_mesh, &garments);
        Subject {
            params,
            outfit,
            stance,
            bind_vertices,
            skeleton,
            pose,
            posed_vertices,
            garments,
            mesh,
            albedo,
            wardrobe,
        }
    }

    pub fn wardrobe(&self) -> Wardrobe {
        self.wardrobe
    }

    /// Joint positions (bone heads) of the posed subject, world space.
    pub fn joints(&self) -> Vec<Vec3> {
        self.skeleton.world_transforms(&self.pose).iter().map(|m| Vec3::from(m.translation)).collect()
    }
}

/// Garment layers: the body displaced along its normals by each region's thickness (hair only where the
/// outfit's hair grows). Helper vertices stay where they are, so joints are the undressed body's.
fn dress(model: &BodyModel, bind: &[Vec3], outfit: &Outfit) -> Vec<Vec3> {
    let n = model.body_vertex_count;
    let normals = vertex_normals(&bind[..n], &model.triangles);
    let regions = outfit.vertex_regions(model);
    let keypoints = model.keypoints(bind);
    let [top, bottom, hair] = outfit.thickness;
    let mut dressed = bind.to_vec();
    for v in 0..n {
        let offset = match regions[v] {
            Region::Top => top,
            Region::Bottom => bottom,
            Region::Shoes => 0.006,
            Region::Head if Outfit::is_hair(bind[v], &keypoints) => hair,
            Region::Head | Region::Skin => 0.0,
        };
        dressed[v] += offset * normals[v];
    }
    dressed
}

/// The surface the camera could see from any side: body and garment triangles wholly inside another garment's
/// solid are dropped, the garments added with the UV of the body vertex each of their vertices derives from.
fn outer_surface(model: &BodyModel, body: SkinnedMesh, garments: &[Garment]) -> SkinnedMesh {
    if garments.is_empty() {
        return body;
    }
    // Parts: 0 = body, 1.. = garments. A vertex is hidden when inside the cover of a garment other than its own.
    let covers: Vec<(usize, MeshSdf)> = garments
        .iter()
        .enumerate()
        .filter_map(|(g, garment)| {
            let (p, t) = garment.cover()?;
            Some((g + 1, MeshSdf::new(&p, &t).expect("a garment cover is a valid mesh")))
        })
        .collect();
    let bounds: Vec<(Vec3, Vec3)> = covers
        .iter()
        .map(|(g, _)| {
            let p = &garments[g - 1].positions;
            p.iter().fold((Vec3::MAX, Vec3::MIN), |(lo, hi), &x| (lo.min(x), hi.max(x)))
        })
        .collect();
    let hidden = |part: usize, p: Vec3| {
        covers.iter().zip(&bounds).any(|((g, sdf), (lo, hi))| {
            *g != part && p.cmpge(*lo).all() && p.cmple(*hi).all() && sdf.winding_number(p) > 0.5
        })
    };
    let mut uv_of_vertex = vec![Vec2::ZERO; model.body_vertex_count];
    for (t, uvs) in model.triangles.iter().zip(&model.triangle_uvs) {
        for k in 0..3 {
            uv_of_vertex[t[k] as usize] = model.uvs[uvs[k] as usize];
        }
    }
    let mut out = SkinnedMesh { triangles: Vec::new(), ..body.clone() };
    let body_hidden: Vec<bool> = body.positions.iter().map(|&p| hidden(0, p)).collect();
    out.triangles.extend(body.triangles.iter().filter(|t| !t.iter().all(|&v| body_hidden[v as usize])));
    for (g, garment) in garments.iter().enumerate() {
        let normals = vertex_normals(&garment.positions, &garment.triangles);
        let garment_hidden: Vec<bool> = garment.positions.iter().map(|&p| hidden(g + 1, p)).collect();
        let base = out.positions.len() as u32;
        for v in 0..garment.positions.len() {
            out.positions.push(garment.positions[v]);
            out.normals.push(normals[v]);
            out.uvs.push(uv_of_vertex[garment.source_vertex[v] as usize]);
            out.joints.push(garment.joints[v]);
            out.weights.push(garment.weights[v]);
            out.source_vertex.push(garment.source_vertex[v]);
        }
        for t in &garment.triangles {
            if t.iter().all(|&v| garment_hidden[v as usize]) {
                continue;
            }
            let uvs = t.map(|v| out.uvs[(base + v) as usize]);
            let spread = (uvs[0] - uvs[1]).length().max((uvs[1] - uvs[2]).length()).max((uvs[2] - uvs[0]).length());
            if spread < 0.04 {
                out.triangles.push(t.map(|v| base + v));
                continue;
            }
            // Corners from different UV islands: a triangle of its own vertices, all with the first corner's UV,
            // so the texture is not smeared across the atlas.
            let mut fresh = [0u32; 3];
            for k in 0..3 {
                let src = (base + t[k]) as usize;
                fresh[k] = out.positions.len() as u32;
                out.positions.push(out.positions[src]);
                out.normals.push(out.normals[src]);
                out.uvs.push(uvs[0]);
                out.joints.push(out.joints[src]);
                out.weights.push(out.weights[src]);
                out.source_vertex.push(out.source_vertex[src]);
            }
            out.triangles.push(fresh);
        }
    }
    compact(out)
}

/// Drops vertices no triangle uses.
fn compact(mesh: SkinnedMesh) -> SkinnedMesh {
    let mut map = vec![u32::MAX; mesh.positions.len()];
    let mut order = Vec::new();
    for t in &mesh.triangles {
        for &v in t {
            if map[v as usize] == u32::MAX {
                map[v as usize] = order.len() as u32;
                order.push(v as usize);
            }
        }
    }
    order.sort_unstable();
    for (i, &v) in order.iter().enumerate() {
        map[v] = i as u32;
    }
    SkinnedMesh {
        positions: order.iter().map(|&v| mesh.positions[v]).collect(),
        normals: order.iter().map(|&v| mesh.normals[v]).collect(),
        uvs: order.iter().map(|&v| mesh.uvs[v]).collect(),
        joints: order.iter().map(|&v| mesh.joints[v]).collect(),
        weights: order.iter().map(|&v| mesh.weights[v]).collect(),
        source_vertex: order.iter().map(|&v| mesh.source_vertex[v]).collect(),
        triangles: mesh.triangles.iter().map(|t| t.map(|v| map[v as usize])).collect(),
    }
}
