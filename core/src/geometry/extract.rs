//! After the geometry stage (TeCH "Mesh extraction"): the surface cleaned to one closed 2-manifold of bounded
//! size, then rigged like the body (ECON-style: skinning weights transferred from the registered body), so that
//! [`Avatar`] and the GLB writer take it unchanged.
//!
//! - Cleaning: the largest connected piece only (floating bits from the field go), decimated by quadric
//!   collapses when over the triangle budget; refused unless closed and 2-manifold.
//! - Skinning: each vertex takes a kernel average of the fitted, posed body's vertex weights, over a radius that
//!   grows with its distance from the body (2.5 cm on the skin, up to 15 cm), then a light smoothing over the new
//!   mesh, so a skirt that hangs between the legs moves with both thighs instead of tearing between them. The
//!   vertex is then un-posed into the bind pose by inverting its blended skinning matrix.
//! - UVs: until the texture stage bakes its own atlas, the closest body point's UV, so today's body texture
//!   applies; triangles that would straddle a UV seam take all three corners from one body triangle's UV plane.

use crate::anim::standard_clips;
use crate::avatar::Avatar;
use crate::body::BodyModel;
use crate::dmtet::{Topology, decimate};
use crate::error::{Error, Result};
use crate::eval::surface::{Surface, SurfaceIndex};
use crate::fit::FitResult;
use crate::geometry::prior::HangingGarment;
use crate::image::LinearImage;
use crate::mesh::{SkinnedMesh, bounds_of, vertex_normals};
use crate::topology::EdgeTable;
use glam::{Affine3A, Mat3A, Vec2, Vec3, Vec3A};
use rayon::prelude::*;

/// The largest connected component, smoothed by `smoothing` Taubin passes, decimated to `max_triangles`; an
/// error unless closed and 2-manifold.
pub fn clean_surface(
    positions: &[Vec3],
    triangles: &[[u32; 3]],
    max_triangles: usize,
    smoothing: usize,
) -> Result<(Vec<Vec3>, Vec<[u32; 3]>)> {
    if triangles.is_empty() {
        return Err(Error::Invalid("geometry stage: the extracted surface is empty".into()));
    }
    // Components by union-find over the triangles' vertices.
    let mut parent: Vec<u32> = (0..positions.len() as u32).collect();
    fn find(parent: &mut [u32], mut v: u32) -> u32 {
        while parent[v as usize] != v {
            parent[v as usize] = parent[parent[v as usize] as usize];
            v = parent[v as usize];
        }
        v
    }
    for t in triangles {
        let a = find(&mut parent, t[0]);
        for &v in &t[1..] {
            let b = find(&mut parent, v);
            if a != b {
                parent[b as usize] = a;
            }
        }
    }
    let mut size = vec![0usize; positions.len()];
    let roots: Vec<u32> = triangles.iter().map(|t| find(&mut parent, t[0])).collect();
    for &r in &roots {
        size[r as usize] += 1;
    }
    let keep = (0..positions.len()).max_by_key(|&r| size[r]).expect("non-empty") as u32;
    let mut remap = vec![u32::MAX; positions.len()];
    let mut kept_positions = Vec::new();
    let kept: Vec<[u32; 3]> = triangles
        .iter()
        .zip(&roots)
        .filter(|(_, r)| **r == keep)
        .map(|(t, _)| {
            t.map(|v| {
                if remap[v as usize] == u32::MAX {
                    remap[v as usize] = kept_positions.len() as u32;
                    kept_positions.push(positions[v as usize]);
                }
                remap[v as usize]
            })
        })
        .collect();
    taubin_smooth(&mut kept_positions, &kept, smoothing);
    let (positions, triangles) = if kept.len() > max_triangles {
        decimate(&kept_positions, &kept, max_triangles)?
    } else {
        (kept_positions, kept)
    };
    let topo = Topology::of(&triangles);
    if !topo.is_closed_manifold() {
        return Err(Error::Invalid(format!(
            "geometry stage: the extracted surface is not a closed 2-manifold ({topo:?})"
        )));
    }
    Ok((positions, triangles))
}

/// Taubin's lambda|mu smoothing (uniform weights): a shrinking step then an inflating one, so the surface loses
/// its high frequencies without losing volume.
fn taubin_smooth(positions: &mut [Vec3], triangles: &[[u32; 3]], passes: usize) {
    const LAMBDA: f32 = 0.5;
    const MU: f32 = -0.53;
    if passes == 0 {
        return;
    }
    let edges = EdgeTable::of(triangles).edges;
    let mut sum = vec![Vec3::ZERO; positions.len()];
    let mut count = vec![0u32; positions.len()];
    for _ in 0..passes {
        for factor in [LAMBDA, MU] {
            move_towards_neighbours(positions, &edges, &mut sum, &mut count, |_| factor);
        }
    }
}

/// One umbrella step: each vertex moves `step(v)` of the way to the mean of its edge neighbours (`sum` and
/// `count` are scratch space of the positions' length).
fn move_towards_neighbours(
    positions: &mut [Vec3],
    edges: &[[u32; 2]],
    sum: &mut [Vec3],
    count: &mut [u32],
    step: impl Fn(usize) -> f32,
) {
    sum.iter_mut().for_each(|s| *s = Vec3::ZERO);
    count.iter_mut().for_each(|c| *c = 0);
    for &[a, b] in edges {
        let (a, b) = (a as usize, b as usize);
        sum[a] += positions[b];
        sum[b] += positions[a];
        count[a] += 1;
        count[b] += 1;
    }
    for (v, p) in positions.iter_mut().enumerate() {
        if count[v] > 0 {
            *p += step(v) * (sum[v] / count[v] as f32 - *p);
        }
    }
}

/// Where the face restoration reaches (metres from the fitted body): full up to `FACE_NEAR`, none past `FACE_FAR`,
/// so hair or a hood that stands off the face keeps the stage's shape.
const FACE_NEAR: f32 = 0.03;
const FACE_FAR: f32 = 0.05;
/// The face taken from the fitted body (as ECON takes SMPL-X's face and hands): at the booth's resolution the
/// DMTet grid's cells are as large as a nose, so the stage folds the face into creases, and nothing in a photo
/// at this distance says more about the face's shape than the body model. Surface vertices near the body's face
/// move onto it, blended by the face weight and by distance (a fringe or a hood off the face stays).
/// `outer_skin` is the body's outer skin ([`crate::geometry::prior::outer_skin_triangles`], as vertex triples): its mouth's inside
/// (lips, teeth, tongue) lies a few millimetres behind the lips, nearer than their front to a surface vertex the
/// grid left just inside them, and pulled onto it the mouth and chin sank in by a centimetre or two.
/// Returns how many vertices moved.
pub fn face_from_body(
    positions: &mut [Vec3],
    triangles: &[[u32; 3]],
    posed_body: &[Vec3],
    outer_skin: &[[u32; 3]],
    face: &[f32],
) -> Result<usize> {
    let surface = Surface::new("fitted body", posed_body, outer_skin)?;
    let index = SurfaceIndex::build(&surface);
    // How much each surface vertex takes the body's face, from where it starts.
    let weight: Vec<f32> = positions
        .par_iter()
        .map(|&p| {
            let c = index.closest(p);
            if c.distance >= FACE_FAR || c.triangle as usize >= outer_skin.len() {
                return 0.0;
            }
            let corners = outer_skin[c.triangle as usize].map(|v| v as usize);
            let bary = barycentric(c.point, posed_body[corners[0]], posed_body[corners[1]], posed_body[corners[2]]);
            let on_face: f32 = (0..3).map(|i| bary[i] * face[corners[i]]).sum();
            on_face * ((FACE_FAR - c.distance) / (FACE_FAR - FACE_NEAR)).clamp(0.0, 1.0)
        })
        .collect();
    let project = |positions: &mut [Vec3]| {
        positions.par_iter_mut().zip(&weight).filter(|(_, w)| **w > 0.0).for_each(|(p, &w)| {
            let c = index.closest(*p);
            *p += w * (c.point - *p);
        });
    };
    // Projection alone keeps the extracted vertices' uneven spacing, which folds triangles over the nose and the
    // eyes; relaxing along the surface between projections spreads them out.
    let edges = EdgeTable::of(triangles).edges;
    let mut sum = vec![Vec3::ZERO; positions.len()];
    let mut count = vec![0u32; positions.len()];
    for _ in 0..FACE_RELAX_PASSES {
        project(positions);
        move_towards_neighbours(positions, &edges, &mut sum, &mut count, |v| 0.5 * weight[v]);
    }
    project(positions);
    Ok(weight.iter().filter(|&&w| w > 0.0).count())
}

/// Relax-and-project passes of the face restoration.
const FACE_RELAX_PASSES: usize = 6;

/// Smoothing passes of the transferred weights over the new mesh.
const WEIGHT_SMOOTHING: usize = 10;
/// Radius of the weight kernel on the skin, and its cap far from it (metres).
const KERNEL_MIN: f32 = 0.025;
const KERNEL_MAX: f32 = 0.15;
/// Distance from the body at which a vertex's weights are smoothed fully (metres).
const FULL_SMOOTHING_AT: f32 = 0.05;
/// Share of a hanging garment the hips carry far off the legs, and the distance from the skin over which that
/// share ramps up from nothing (metres).
const HIPS_CARRY: f32 = 0.5;
const HIPS_CARRY_FROM: f32 = 0.01;
const HIPS_CARRY_RAMP: f32 = 0.05;
/// A triangle whose transferred UVs span more than this (UV units) straddles a seam.
const SEAM_UV_SPAN: f32 = 0.05;
/// Below this determinant a vertex's blended skinning matrix is too near singular to invert, and the vertex
/// un-poses with its heaviest bone alone. Two rotations blended half and half have determinant cos(θ/2) for the
/// angle θ between them: 0.2 is about 157 degrees, far past any joint's bend, but what a fit that twisted an upper
/// arm half a turn against the chest gives at the armpit (a guest cut by the frame: det 3e-5, vertices thrown
/// 20 m away, and the atlas's flood fill ran for minutes over their triangles).
const MIN_BLEND_DETERMINANT: f32 = 0.2;
/// How far an un-posed vertex may lie outside the bind body's box (metres): a long coat's hem or a hood stays
/// well inside it; beyond it the un-posing failed, and the stage gives way to the body prior.
const MAX_BIND_OUTSIDE_BODY: f32 = 0.5;

/// A rigged clothed surface: the avatar, and for each of its mesh vertices the surface vertex it copies (seam
/// duplicates repeat one).
pub struct ClothedAvatar {
    pub avatar: Avatar,
    pub surface_vertex: Vec<u32>,
}

/// The rigged, animated avatar of a clothed surface posed as the fit (world metres), with the body's skeleton
/// and clips and `albedo` in the body's UV layout.
pub fn clothed_avatar(
    body: &BodyModel,
    fit: &FitResult,
    positions: &[Vec3],
    triangles: &[[u32; 3]],
    hanging: Option<&HangingGarment>,
    albedo: LinearImage,
) -> Result<ClothedAvatar> {
    let nb = body.body_vertex_count;
    let posed_body = &fit.posed_vertices[..nb];
    let surface = Surface::new("fitted body", posed_body, &body.triangles)?;
    let index = SurfaceIndex::build(&surface);
    let bones = fit.skeleton.len();
    // Closest body point: triangle and barycentrics.
    let closest: Vec<(u32, [f32; 3], f32)> = positions
        .par_iter()
        .map(|&p| {
            let c = index.closest(p);
            let t = c.triangle.min(body.triangles.len() as u32 - 1);
            let [a, b, cc] = body.triangles[t as usize].map(|v| posed_body[v as usize]);
            (t, barycentric(c.point, a, b, cc), c.distance)
        })
        .collect();
    // Dense weights: a smooth kernel over the body vertices within a radius that grows with the distance from
    // the body, so a vertex on the skin takes its own part's weights and one hanging between the legs averages
    // both thighs (continuous in space: no tear between neighbouring vertices that found different closest parts).
    let cell = 0.05f32;
    let key = |p: Vec3| ((p.x / cell).floor() as i32, (p.y / cell).floor() as i32, (p.z / cell).floor() as i32);
    let mut buckets: std::collections::HashMap<(i32, i32, i32), Vec<u32>> = std::collections::HashMap::new();
    for (v, &p) in posed_body.iter().enumerate() {
        buckets.entry(key(p)).or_default().push(v as u32);
    }
    let mut dense = vec![0.0f32; positions.len() * bones];
    dense.par_chunks_mut(bones).zip(positions.par_iter().zip(&closest)).for_each(|(row, (&p, &(t, bary, d)))| {
        let radius = (1.5 * d + KERNEL_MIN).min(KERNEL_MAX);
        let reach = (radius / cell).ceil() as i32;
        let (cx, cy, cz) = key(p);
        let mut total = 0.0f32;
        for i in cx - reach..=cx + reach {
            for j in cy - reach..=cy + reach {
                for k in cz - reach..=cz + reach {
                    let Some(list) = buckets.get(&(i, j, k)) else { continue };
                    for &v in list {
                        let r2 = posed_body[v as usize].distance_squared(p) / (radius * radius);
                        if r2 < 1.0 {
                            let w = (1.0 - r2) * (1.0 - r2);
                            total += w;
                            let (js, ws) = (body.skin_joints[v as usize], body.skin_weights[v as usize]);
                            for q in 0..4 {
                                row[js[q] as usize] += w * ws[q];
                            }
                        }
                    }
                }
            }
        }
        if total > 0.0 {
            row.iter_mut().for_each(|x| *x /= total);
        } else {
            // No body vertex in reach: the closest point's triangle.
            for (c, &corner) in body.triangles[t as usize].iter().enumerate() {
                let (js, ws) = (body.skin_joints[corner as usize], body.skin_weights[corner as usize]);
                for q in 0..4 {
                    row[js[q] as usize] += bary[c] * ws[q];
                }
            }
        }
    });
    // The surface cannot resolve fingers (its cells are centimetres wide: a hand is one mitten), so finger weights
    // fold into their hand: a finger bone curling inside a mitten would only stretch the webbing between fingers.
    let hand_of = finger_to_hand(&fit.skeleton);
    dense.par_chunks_mut(bones).for_each(|row| {
        for (j, &h) in hand_of.iter().enumerate() {
            if h != j {
                row[h] += row[j];
                row[j] = 0.0;
            }
        }
    });
    if let (Some(garment), Some(hips)) = (hanging, body.bone_index("Hips")) {
        // A hanging garment hangs from the hips: off the legs (between them, its flared back) the hips carry up
        // to half of it, so a stride swings it by less than the legs and the cloth between them stretches less.
        dense.par_chunks_mut(bones).zip(positions.par_iter().zip(&closest)).for_each(|(row, (&p, &(_, _, d)))| {
            if garment.covers_height(p.y) {
                let share = HIPS_CARRY * ((d - HIPS_CARRY_FROM) / HIPS_CARRY_RAMP).clamp(0.0, 1.0);
                row.iter_mut().for_each(|x| *x *= 1.0 - share);
                row[hips] += share;
            }
        });
    }
    let edges = EdgeTable::of(triangles).edges;
    let alpha: Vec<f32> =
        closest.iter().map(|&(_, _, d)| 0.5 * (0.2 + 0.8 * (d / FULL_SMOOTHING_AT).min(1.0))).collect();
    for _ in 0..WEIGHT_SMOOTHING {
        let mut sum = vec![0.0f32; dense.len()];
        let mut count = vec![0u32; positions.len()];
        for &[a, b] in &edges {
            let (a, b) = (a as usize, b as usize);
            for j in 0..bones {
                sum[a * bones + j] += dense[b * bones + j];
                sum[b * bones + j] += dense[a * bones + j];
            }
            count[a] += 1;
            count[b] += 1;
        }
        for v in 0..positions.len() {
            if count[v] > 0 {
                let a = alpha[v];
                for j in 0..bones {
                    dense[v * bones + j] = (1.0 - a) * dense[v * bones + j] + a * sum[v * bones + j] / count[v] as f32;
                }
            }
        }
    }
    let (joints, weights): (Vec<[u8; 4]>, Vec<[f32; 4]>) = (0..positions.len())
        .map(|v| {
            let row = &dense[v * bones..(v + 1) * bones];
            let mut order: Vec<usize> = (0..bones).collect();
            order.sort_by(|&a, &b| row[b].total_cmp(&row[a]));
            let top: [usize; 4] = [order[0], order[1], order[2], order[3]];
            let total: f32 = top.iter().map(|&j| row[j].max(0.0)).sum::<f32>().max(1e-12);
            (top.map(|j| j as u8), top.map(|j| row[j].max(0.0) / total))
        })
        .unzip();
    // Un-pose: v_bind = (Σ w S)⁻¹ v_posed.
    let skinning = fit.skeleton.skinning_matrices(&fit.pose);
    let bind: Vec<Vec3> = positions
        .iter()
        .zip(joints.iter().zip(&weights))
        .map(|(&p, (j, w))| {
            let mut m = Mat3A::ZERO;
            let mut t = Vec3A::ZERO;
            for k in 0..4 {
                m += skinning[j[k] as usize].matrix3 * w[k];
                t += skinning[j[k] as usize].translation * w[k];
            }
            let blended = Affine3A { matrix3: m, translation: t };
            if blended.matrix3.determinant() < MIN_BLEND_DETERMINANT {
                skinning[j[0] as usize].inverse().transform_point3(p)
            } else {
                blended.inverse().transform_point3(p)
            }
        })
        .collect();
    if bind.iter().any(|p| !p.is_finite()) {
        return Err(Error::Invalid("geometry stage: un-posing the clothed surface gave non-finite vertices".into()));
    }
    let (lo, hi) = bounds_of(&fit.bind_vertices[..nb.min(fit.bind_vertices.len())]);
    let outside = bind.iter().map(|&p| (lo - p).max(p - hi).max(Vec3::ZERO).length()).fold(0.0f32, f32::max);
    if outside > MAX_BIND_OUTSIDE_BODY {
        return Err(Error::Invalid(format!(
            "geometry stage: un-posing the clothed surface put a vertex {outside:.2} m outside the body's bind pose"
        )));
    }
    // UVs from the closest body point; seam-straddling triangles get their own corners.
    let uv_of = |t: u32, bary: [f32; 3]| -> Vec2 {
        let uvs = body.triangle_uvs[t as usize].map(|i| body.uvs[i as usize]);
        uvs[0] * bary[0] + uvs[1] * bary[1] + uvs[2] * bary[2]
    };
    let mut uvs: Vec<Vec2> = closest.iter().map(|&(t, b, _)| uv_of(t, b)).collect();
    let mut source: Vec<u32> = closest
        .iter()
        .map(|&(t, b, _)| {
            let k = (0..3).max_by(|&x, &y| b[x].total_cmp(&b[y])).unwrap_or(0);
            body.triangles[t as usize][k]
        })
        .collect();
    let mut out_positions = bind.clone();
    let (mut out_joints, mut out_weights) = (joints.clone(), weights.clone());
    let normals_bind = vertex_normals(&bind, triangles);
    let mut out_normals = normals_bind.clone();
    let mut out_triangles = Vec::with_capacity(triangles.len());
    let mut surface_vertex: Vec<u32> = (0..positions.len() as u32).collect();
    for tri in triangles {
        let corner_uv = tri.map(|v| uvs[v as usize]);
        let span = (corner_uv[0] - corner_uv[1])
            .abs()
            .max((corner_uv[1] - corner_uv[2]).abs())
            .max((corner_uv[2] - corner_uv[0]).abs());
        if span.max_element() <= SEAM_UV_SPAN {
            out_triangles.push(*tri);
            continue;
        }
        // All three corners in the UV plane of the body triangle closest to the centroid.
        let centroid = tri.iter().map(|&v| positions[v as usize]).sum::<Vec3>() / 3.0;
        let c = index.closest(centroid);
        let t = c.triangle.min(body.triangles.len() as u32 - 1);
        let [a, b, cc] = body.triangles[t as usize].map(|v| posed_body[v as usize]);
        let new = tri.map(|v| {
            let id = out_positions.len() as u32;
            out_positions.push(bind[v as usize]);
            out_normals.push(normals_bind[v as usize]);
            out_joints.push(joints[v as usize]);
            out_weights.push(weights[v as usize]);
            uvs.push(uv_of(t, barycentric_unclamped(positions[v as usize], a, b, cc)));
            source.push(source[v as usize]);
            surface_vertex.push(v);
            id
        });
        out_triangles.push(new);
    }
    let mesh = SkinnedMesh {
        positions: out_positions,
        normals: out_normals,
        uvs,
        triangles: out_triangles,
        joints: out_joints,
        weights: out_weights,
        source_vertex: source,
    };
    let skeleton = fit.skeleton.clone();
    let clips = standard_clips(&skeleton);
    let avatar = Avatar { bind_vertices: fit.bind_vertices.clone(), skeleton, mesh, albedo, clips };
    Ok(ClothedAvatar { avatar, surface_vertex })
}

/// Barycentrics of `p` (on or near the triangle) clamped into the triangle.
/// For each bone, the bone its weights go to on a reconstructed surface: a finger bone's hand (the nearest
/// ancestor named `LeftHand`/`RightHand`), every other bone itself.
fn finger_to_hand(skeleton: &crate::body::Skeleton) -> Vec<usize> {
    let short = |b: usize| {
        let name = skeleton.bones[b].name.as_str();
        name.split_once(':').map_or(name, |(_, s)| s)
    };
    (0..skeleton.len())
        .map(|j| {
            let is_hand = |b: usize| matches!(short(b), "LeftHand" | "RightHand");
            if is_hand(j) || !(short(j).starts_with("LeftHand") || short(j).starts_with("RightHand")) {
                return j;
            }
            let mut b = j;
            while let Some(p) = skeleton.bones[b].parent {
                if is_hand(p) {
                    return p;
                }
                b = p;
            }
            j
        })
        .collect()
}

fn barycentric(p: Vec3, a: Vec3, b: Vec3, c: Vec3) -> [f32; 3] {
    let w = barycentric_unclamped(p, a, b, c).map(|x| x.max(0.0));
    let s = (w[0] + w[1] + w[2]).max(1e-12);
    w.map(|x| x / s)
}

/// Barycentrics of `p` projected onto the triangle's plane (may be negative outside it).
fn barycentric_unclamped(p: Vec3, a: Vec3, b: Vec3, c: Vec3) -> [f32; 3] {
    let (v0, v1, v2) = (b - a, c - a, p - a);
    let (d00, d01, d11, d20, d21) = (v0.dot(v0), v0.dot(v1), v1.dot(v1), v2.dot(v0), v2.dot(v1));
    let denom = d00 * d11 - d01 * d01;
    if denom.abs() < 1e-20 {
        return [1.0, 0.0, 0.0];
    }
    let v = (d11 * d20 - d01 * d21) / denom;
    let w = (d00 * d21 - d01 * d20) / denom;
    [1.0 - v - w, v, w]
}
