//! An avatar: a shaped body standing on the ground (y = 0), its skeleton, seam-split skinned mesh, albedo and
//! animation clips; everything the GLB export needs.

use crate::anim::{Clip, standard_clips};
use crate::body::{BodyModel, Pose, ShapeParams, Skeleton};
use crate::error::Result;
use crate::export::glb::{AvatarGlb, Rights};
use crate::export::vrm::VrmLicence;
use crate::image::LinearImage;
use crate::mesh::{SeamSplit, SkinnedMesh};
use glam::Vec3;

#[derive(Clone)]
pub struct Avatar {
    /// Shaped model vertices (body + helpers) in the bind pose, feet on y = 0.
    pub bind_vertices: Vec<Vec3>,
    pub skeleton: Skeleton,
    pub mesh: SkinnedMesh,
    pub albedo: LinearImage,
    pub clips: Vec<Clip>,
}

impl Avatar {
    /// Shapes the body, stands it on the ground, rigs it and gives it the standard clips. `albedo` receives the
    /// bind vertices (to lay out patterns or project photos) and returns the texture.
    pub fn from_shape(model: &BodyModel, params: &ShapeParams, albedo: impl FnOnce(&[Vec3]) -> LinearImage) -> Avatar {
        let mut vertices = model.shape(params);
        stand_on_ground(&mut vertices, model.body_vertex_count);
        Self::from_bind_vertices(model, vertices, albedo)
    }

    pub fn from_bind_vertices(
        model: &BodyModel,
        bind_vertices: Vec<Vec3>,
        albedo: impl FnOnce(&[Vec3]) -> LinearImage,
    ) -> Avatar {
        let skeleton = Skeleton::from_vertices(model, &bind_vertices);
        let mesh = SkinnedMesh::from_body(model, &SeamSplit::of(model), &bind_vertices);
        let albedo = albedo(&bind_vertices);
        let clips = standard_clips(&skeleton);
        Avatar { bind_vertices, skeleton, mesh, albedo, clips }
    }

    /// The mesh in a pose: linear blend skinning of the bind mesh with its own joints and weights (the body's,
    /// or those a clothed surface took over from it), normals recomputed.
    pub fn posed_mesh(&self, _model: &BodyModel, pose: &Pose) -> SkinnedMesh {
        let skinning = self.skeleton.skinning_matrices(pose);
        let positions: Vec<Vec3> = self
            .mesh
            .positions
            .iter()
            .zip(self.mesh.joints.iter().zip(&self.mesh.weights))
            .map(|(&v, (j, w))| {
                (0..4).filter(|&k| w[k] != 0.0).map(|k| w[k] * skinning[j[k] as usize].transform_point3(v)).sum()
            })
            .collect();
        let normals = crate::mesh::vertex_normals_welded(&positions, &self.mesh.triangles);
        SkinnedMesh { positions, normals, ..self.mesh.clone() }
    }

    pub fn to_glb(&self, name: &str) -> Result<Vec<u8>> {
        self.to_glb_with(name, &Rights::default())
    }

    /// The GLB with the file's rights metadata (who owns the likeness, who made it).
    pub fn to_glb_with(&self, name: &str, rights: &Rights) -> Result<Vec<u8>> {
        self.export(name, rights, None)
    }

    /// The VRM 1.0 file: the GLB plus `VRMC_vrm` (humanoid, the guest as author under `licence`, look-at).
    pub fn to_vrm_with(&self, name: &str, rights: &Rights, licence: &VrmLicence) -> Result<Vec<u8>> {
        self.export(name, rights, Some(licence))
    }

    fn export(&self, name: &str, rights: &Rights, vrm: Option<&VrmLicence>) -> Result<Vec<u8>> {
        let png = self.albedo.encode_png()?;
        AvatarGlb {
            name,
            mesh: &self.mesh,
            skeleton: Some(&self.skeleton),
            albedo_png: &png,
            clips: &self.clips,
            rights,
            vrm,
        }
        .to_bytes()
    }
}

/// Moves the vertices up or down so that the lowest body vertex is at y = 0.
pub fn stand_on_ground(vertices: &mut [Vec3], body_vertex_count: usize) {
    let floor = vertices[..body_vertex_count].iter().map(|v| v.y).fold(f32::INFINITY, f32::min);
    for v in vertices.iter_mut() {
        v.y -= floor;
    }
}
