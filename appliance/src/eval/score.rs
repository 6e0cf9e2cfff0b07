//! Scoring one method against the ground truth with the core's metrics: the protocol's 4 views, renders, and
//! the numbers plus per-view error maps.

use super::Scores;
use glam::Vec3;
use lifelike_core::camera::Camera;
use lifelike_core::eval::{
    DEFAULT_PIXELS_PER_DEGREE, EVAL_IMAGE_SIZE, ErrorHeatmap, MIN_SAMPLES, PixelBox, Surface, flip, mask_bounding_box,
    normal_error, orbit_cameras_framing, orbit_cameras_orthographic, psnr, render_normals, ssim, surface_distances,
    values_for_png,
};
use lifelike_core::image::LinearImage;
use lifelike_core::mesh::SkinnedMesh;
use lifelike_core::render::{Light, raster::NO_TRIANGLE, rasterize, shade_textured};

pub struct Scored {
    pub scores: Scores,
    pub normal_error_maps: Vec<LinearImage>,
    pub flip_maps: Vec<LinearImage>,
}

fn err(e: lifelike_core::Error) -> String {
    e.to_string()
}

/// The 4 cameras at 0, 90, 180 and 270 degrees around the ground truth, 512x512.
pub fn views(gt: &SkinnedMesh) -> [Camera; 4] {
    let (lo, hi) = gt.bounds();
    orbit_cameras_framing(lo, hi, EVAL_IMAGE_SIZE).expect("a ground-truth mesh has extent")
}

/// The same 4 views as ICON's evaluator renders them (orthographic), for the paper's normal error.
pub fn views_orthographic(gt: &SkinnedMesh) -> [Camera; 4] {
    let (lo, hi) = gt.bounds();
    orbit_cameras_orthographic(lo, hi, EVAL_IMAGE_SIZE).expect("a ground-truth mesh has extent")
}

/// Unlit albedo renders on black: colour metrics compare texture, not lighting.
pub fn colour_views(mesh: &SkinnedMesh, albedo: &LinearImage, views: &[Camera]) -> Vec<LinearImage> {
    let unlit = Light { direction: Vec3::Z, ambient: 1.0, diffuse: 0.0, background: Vec3::ZERO };
    views.iter().map(|c| shade_textured(mesh, albedo, c, &unlit)).collect()
}

/// Normal images of the protocol, stored so that their PNGs show the mapped normals. A mesh that cannot be
/// rendered is an error (scored as black it would read as a bad normal error, not as a broken mesh).
pub fn normal_views(mesh: &SkinnedMesh, views: &[Camera; 4]) -> Result<Vec<LinearImage>, String> {
    views
        .iter()
        .map(|c| render_normals(c, &mesh.positions, &mesh.triangles).map(|n| values_for_png(&n)).map_err(err))
        .collect()
}

/// The paper's normal error: the mean over the 4 orthographic views (ICON's evaluator).
pub fn normal_error_orthographic(gt: &SkinnedMesh, pred: &SkinnedMesh, views: &[Camera; 4]) -> Result<f32, String> {
    let mut sum = 0.0;
    for c in views {
        let a = render_normals(c, &gt.positions, &gt.triangles).map_err(err)?;
        let b = render_normals(c, &pred.positions, &pred.triangles).map_err(err)?;
        sum += normal_error(&a, &b).map_err(err)? / 4.0;
    }
    Ok(sum)
}

/// Undoes [`values_for_png`]: the mapped normals themselves.
fn mapped_normals(stored: &LinearImage) -> LinearImage {
    LinearImage {
        width: stored.width,
        height: stored.height,
        pixels: stored
            .pixels
            .iter()
            .map(|c| Vec3::from_array(c.to_array().map(lifelike_core::image::linear_to_srgb)))
            .collect(),
    }
}

pub fn score(
    gt: &SkinnedMesh,
    pred: &SkinnedMesh,
    views: &[Camera; 4],
    gt_colour: &[LinearImage],
    pred_colour: &[LinearImage],
    gt_normals: &[LinearImage],
    pred_normals: &[LinearImage],
) -> Result<Scored, String> {
    let gt_surface = Surface::new("ground truth", &gt.positions, &gt.triangles).map_err(err)?;
    let pred_surface = Surface::new("prediction", &pred.positions, &pred.triangles).map_err(err)?;
    let d = surface_distances(&gt_surface, &pred_surface, MIN_SAMPLES, 1).map_err(err)?;

    let (mut normal, mut psnr_sum, mut ssim_sum, mut flip_sum) = (0.0, 0.0, 0.0, 0.0);
    let (mut psnr_whole, mut ssim_whole) = (0.0, 0.0);
    let (mut normal_maps, mut flip_maps) = (Vec::new(), Vec::new());
    for k in 0..4 {
        let (a, b) = (mapped_normals(&gt_normals[k]), mapped_normals(&pred_normals[k]));
        normal += normal_error(&a, &b).map_err(err)? / 4.0;
        let per_pixel: Vec<f32> =
            a.pixels.iter().zip(&b.pixels).map(|(p, q)| (*p - *q).length_squared() / 3.0).collect();
        normal_maps.push(ErrorHeatmap::UNIT.image(&per_pixel, a.width, a.height).map_err(err)?);

        let foreground: Vec<bool> =
            rasterize(&views[k], &gt.positions, &gt.triangles).triangle.iter().map(|&t| t != NO_TRIANGLE).collect();
        psnr_sum += psnr(&gt_colour[k], &pred_colour[k], &foreground).map_err(err)?.min(100.0) / 4.0;
        let bbox = mask_bounding_box(&foreground, views[k].width).ok_or("the ground truth is not in view")?;
        ssim_sum += ssim(&gt_colour[k], &pred_colour[k], bbox).map_err(err)? / 4.0;
        // The paper's protocol: over the whole image, the black background included.
        let everywhere = vec![true; foreground.len()];
        psnr_whole += psnr(&gt_colour[k], &pred_colour[k], &everywhere).map_err(err)?.min(100.0) / 4.0;
        ssim_whole += ssim(&gt_colour[k], &pred_colour[k], PixelBox::whole(&gt_colour[k])).map_err(err)? / 4.0;
        let f = flip(&gt_colour[k], &pred_colour[k], DEFAULT_PIXELS_PER_DEGREE).map_err(err)?;
        flip_sum += f.mean / 4.0;
        flip_maps.push(ErrorHeatmap::UNIT.image(&f.error_map, f.width, f.height).map_err(err)?);
    }
    Ok(Scored {
        scores: Scores {
            chamfer_cm: 100.0 * d.chamfer,
            p2s_cm: 100.0 * d.p2s,
            normal,
            psnr_db: psnr_sum,
            ssim: ssim_sum,
            flip: flip_sum,
            input_psnr_db: 0.0,
            normal_orthographic: 0.0,
            psnr_whole_db: psnr_whole,
            ssim_whole,
        },
        normal_error_maps: normal_maps,
        flip_maps,
    })
}

/// PSNR of a method's unlit render in the input camera against the truth's, over the truth's pixels.
pub fn input_view_psnr(
    gt: &SkinnedMesh,
    camera: &Camera,
    gt_colour: &LinearImage,
    colour: &LinearImage,
) -> Result<f32, String> {
    let foreground: Vec<bool> =
        rasterize(camera, &gt.positions, &gt.triangles).triangle.iter().map(|&t| t != NO_TRIANGLE).collect();
    Ok(psnr(gt_colour, colour, &foreground).map_err(err)?.min(100.0))
}

/// Lit close-ups of the face and both hands from the front, 256x256, for looking at detail and seams.
pub fn closeups(mesh: &SkinnedMesh, albedo: &LinearImage) -> Vec<LinearImage> {
    let (lo, hi) = mesh.bounds();
    let centre_x = 0.5 * (lo.x + hi.x);
    let head =
        mesh.positions.iter().filter(|p| p.y > hi.y - 0.15).fold((Vec3::ZERO, 0.0), |(s, n), p| (s + *p, n + 1.0));
    let head = if head.1 > 0.0 { head.0 / head.1 - Vec3::Y * 0.02 } else { Vec3::new(centre_x, hi.y - 0.1, 0.0) };
    // The hands: the points furthest to each side below the shoulders.
    let below = |p: &&Vec3| p.y < hi.y - 0.35;
    let left =
        mesh.positions.iter().filter(below).fold(Vec3::splat(f32::INFINITY), |a, p| if p.x < a.x { *p } else { a });
    let right =
        mesh.positions.iter().filter(below).fold(Vec3::splat(f32::NEG_INFINITY), |a, p| if p.x > a.x { *p } else { a });
    let mut out = Vec::new();
    for (target, distance) in [(head, 0.55), (left, 0.45), (right, 0.45)] {
        if !target.is_finite() {
            continue;
        }
        let camera = Camera::look_at(target + Vec3::Z * distance, target, Vec3::Y, 256, 256, 30.0);
        out.push(shade_textured(mesh, albedo, &camera, &Light::default()));
    }
    out
}
