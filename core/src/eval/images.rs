//! Image metrics of the protocol (issue 6): normal images and their error, PSNR and SSIM on sRGB values, an error
//! heat-map ramp, and the LPIPS plug point. FLIP lives in [`super::flip`].

use crate::camera::Camera;
use crate::error::{Error, Result};
use crate::image::{LinearImage, linear_to_srgb, srgb_to_linear};
use crate::mesh::vertex_normals;
use crate::render::raster::{NO_TRIANGLE, Rasterized, rasterize};
use glam::Vec3;
use std::path::Path;

/// Side of the square evaluation renders (the paper's 512^2).
pub const EVAL_IMAGE_SIZE: u32 = 512;
/// The four view angles of the protocol, degrees around the vertical axis (0 = the subject's front).
pub const VIEW_ANGLES_DEG: [f32; 4] = [0.0, 90.0, 180.0, 270.0];

/// The four cameras of the protocol: on a circle of radius `distance` in the horizontal plane through `centre`,
/// looking at `centre`, world +Y up. 0 degrees is on +Z (in front of a guest facing +Z), 90 on +X (the guest's
/// left), the same order as `render::turntable`. Use the same cameras for ground truth and prediction.
pub fn orbit_cameras(centre: Vec3, distance: f32, size: u32, fov_y_deg: f32) -> [Camera; 4] {
    VIEW_ANGLES_DEG.map(|deg| {
        let a = deg.to_radians();
        let eye = centre + distance * Vec3::new(a.sin(), 0.0, a.cos());
        Camera::look_at(eye, centre, Vec3::Y, size, size, fov_y_deg)
    })
}

/// [`orbit_cameras`] framing an axis-aligned box (e.g. the ground truth's bounds): centred on it, at the distance
/// where its bounding sphere fits a 30-degree field of view with 5% margin, whatever the view angle.
pub fn orbit_cameras_framing(lo: Vec3, hi: Vec3, size: u32) -> Result<[Camera; 4]> {
    if !(lo.is_finite() && hi.is_finite()) || (hi - lo).max_element() <= 0.0 {
        return Err(Error::Invalid(format!("cannot frame the bounds {lo}..{hi}")));
    }
    let fov_y_deg = 30.0f32;
    let radius = 0.5 * (hi - lo).length() * 1.05;
    let distance = radius / (0.5 * fov_y_deg.to_radians()).sin();
    Ok(orbit_cameras(0.5 * (lo + hi), distance, size, fov_y_deg))
}

/// Distance of [`orbit_cameras_orthographic`]'s cameras: far enough that a person's depth (under a metre) changes
/// the image scale by less than 0.1%, near enough for f32 depths (1 km: 0.06 mm steps).
pub const ORTHOGRAPHIC_DISTANCE: f32 = 1000.0;

/// The four views as ICON's evaluator (TeCH's Table 1) renders them: orthographic, around the vertical, the
/// image's half-height the box's bounding-sphere radius with 5% margin. An orthographic view is the limit of a
/// pinhole far away with the field of view that frames the same size, which is how it is built here, so that
/// every renderer of the project serves both protocols unchanged.
pub fn orbit_cameras_orthographic(lo: Vec3, hi: Vec3, size: u32) -> Result<[Camera; 4]> {
    if !(lo.is_finite() && hi.is_finite()) || (hi - lo).max_element() <= 0.0 {
        return Err(Error::Invalid(format!("cannot frame the bounds {lo}..{hi}")));
    }
    let radius = 0.5 * (hi - lo).length() * 1.05;
    let fov_y_deg = 2.0 * (radius / ORTHOGRAPHIC_DISTANCE).atan().to_degrees();
    Ok(orbit_cameras(0.5 * (lo + hi), ORTHOGRAPHIC_DISTANCE, size, fov_y_deg))
}

/// A normal image: camera-space normals with x right, y up, z towards the viewer, mapped from [-1, 1] to [0, 1],
/// black where no triangle covers the pixel. Normals are the mesh's area-weighted vertex normals interpolated with
/// the rasterizer's perspective-correct barycentrics and renormalised (smooth shading, as the reference renders
/// of the paper's evaluator). The pixel values are the mapped normals themselves, not light: see
/// [`values_for_png`] to write them as they are.
pub fn render_normals(camera: &Camera, positions: &[Vec3], triangles: &[[u32; 3]]) -> Result<LinearImage> {
    check_mesh(positions, triangles)?;
    let normals = vertex_normals(positions, triangles);
    let raster = rasterize(camera, positions, triangles);
    let mut out = LinearImage::new(camera.width, camera.height, Vec3::ZERO);
    for (i, &t) in raster.triangle.iter().enumerate() {
        if t == NO_TRIANGLE {
            continue;
        }
        let tri = triangles[t as usize];
        let w = raster.barycentric[i];
        let world: Vec3 = (0..3).map(|k| w[k] * normals[tri[k] as usize]).sum();
        let cam = camera.world_to_camera.transform_vector3(world.normalize_or_zero());
        // OpenCV camera space has y down and z away from the viewer; the normal-map convention flips both.
        let view = Vec3::new(cam.x, -cam.y, -cam.z);
        out.pixels[i] = (view * 0.5 + Vec3::splat(0.5)).clamp(Vec3::ZERO, Vec3::ONE);
    }
    Ok(out)
}

/// The four protocol normal images of a mesh.
pub fn render_normal_views(
    cameras: &[Camera; 4],
    positions: &[Vec3],
    triangles: &[[u32; 3]],
) -> Result<Vec<LinearImage>> {
    cameras.iter().map(|c| render_normals(c, positions, triangles)).collect()
}

fn check_mesh(positions: &[Vec3], triangles: &[[u32; 3]]) -> Result<()> {
    if triangles.iter().flatten().any(|&i| i as usize >= positions.len()) {
        return Err(Error::Invalid(format!("a triangle indexes past the mesh's {} vertices", positions.len())));
    }
    if let Some(v) = positions.iter().position(|p| !p.is_finite()) {
        return Err(Error::Invalid(format!("mesh vertex {v} is not finite")));
    }
    Ok(())
}

/// An image whose stored values are `image`'s values run through the inverse sRGB curve, so that
/// `LinearImage::encode_png` writes the values themselves as 8-bit codes (normal maps, heat maps defined in sRGB).
pub fn values_for_png(image: &LinearImage) -> LinearImage {
    LinearImage {
        width: image.width,
        height: image.height,
        pixels: image.pixels.iter().map(|c| Vec3::from_array(c.to_array().map(srgb_to_linear))).collect(),
    }
}

fn check_same_size(a: &LinearImage, b: &LinearImage) -> Result<()> {
    if a.width != b.width || a.height != b.height || a.pixels.len() != (a.width * a.height) as usize {
        return Err(Error::Invalid(format!(
            "images differ in size: {}x{} vs {}x{}",
            a.width, a.height, b.width, b.height
        )));
    }
    if b.pixels.len() != a.pixels.len() {
        return Err(Error::Invalid("image pixel buffer does not match its size".into()));
    }
    if a.pixels.is_empty() {
        return Err(Error::Invalid("empty image".into()));
    }
    Ok(())
}

/// Normal error of one view (issue 6, as ICON's evaluator): 4 x the mean over all pixels of the squared
/// difference summed over the three channels, on normal images from [`render_normals`]. 0 for identical images,
/// 4 where unit normals are opposite (the mapped difference is n itself), at most 12 (every channel 0 vs 1).
pub fn normal_error(a: &LinearImage, b: &LinearImage) -> Result<f32> {
    check_same_size(a, b)?;
    let sum: f64 = a.pixels.iter().zip(&b.pixels).map(|(x, y)| (*x - *y).length_squared() as f64).sum();
    Ok((4.0 * sum / a.pixels.len() as f64) as f32)
}

/// Normal error over the four views: the mean of the per-view errors (equal to the error over all their pixels
/// together, the views being the same size).
pub fn normal_error_views(gt: &[LinearImage], pred: &[LinearImage]) -> Result<f32> {
    if gt.len() != pred.len() || gt.is_empty() {
        return Err(Error::Invalid(format!("normal views: {} ground-truth vs {} predicted", gt.len(), pred.len())));
    }
    let errors = gt.iter().zip(pred).map(|(a, b)| normal_error(a, b)).collect::<Result<Vec<_>>>()?;
    Ok(errors.iter().sum::<f32>() / errors.len() as f32)
}

/// The covered pixels of a rasterization (the ground truth's foreground in its renders).
pub fn coverage_mask(raster: &Rasterized) -> Vec<bool> {
    raster.triangle.iter().map(|&t| t != NO_TRIANGLE).collect()
}

/// A pixel rectangle: columns `x0..x1`, rows `y0..y1` (ends exclusive).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PixelBox {
    pub x0: u32,
    pub y0: u32,
    pub x1: u32,
    pub y1: u32,
}

impl PixelBox {
    pub fn width(&self) -> u32 {
        self.x1.saturating_sub(self.x0)
    }
    pub fn height(&self) -> u32 {
        self.y1.saturating_sub(self.y0)
    }
    pub fn whole(image: &LinearImage) -> PixelBox {
        PixelBox { x0: 0, y0: 0, x1: image.width, y1: image.height }
    }
}

/// The bounding box of the set pixels of a row-major mask, or `None` if none is set.
pub fn mask_bounding_box(mask: &[bool], width: u32) -> Option<PixelBox> {
    let mut bbox: Option<PixelBox> = None;
    for (i, _) in mask.iter().enumerate().filter(|(_, m)| **m) {
        let (x, y) = ((i as u32) % width, (i as u32) / width);
        let b = bbox.get_or_insert(PixelBox { x0: x, y0: y, x1: x + 1, y1: y + 1 });
        b.x0 = b.x0.min(x);
        b.y0 = b.y0.min(y);
        b.x1 = b.x1.max(x + 1);
        b.y1 = b.y1.max(y + 1);
    }
    bbox
}

fn srgb(c: Vec3) -> [f32; 3] {
    c.to_array().map(linear_to_srgb)
}

/// PSNR in dB over the pixels where `mask` is set (the ground truth's foreground), on sRGB values in [0, 1]
/// (linear values are clamped and encoded first); MSE over those pixels and the three channels, peak 1.
/// Identical images give `f32::INFINITY` (no cap: JSON writers should print it as such or as null).
pub fn psnr(gt: &LinearImage, pred: &LinearImage, mask: &[bool]) -> Result<f32> {
    check_same_size(gt, pred)?;
    if mask.len() != gt.pixels.len() {
        return Err(Error::Invalid(format!("PSNR mask has {} entries for {} pixels", mask.len(), gt.pixels.len())));
    }
    let (mut sum, mut n) = (0.0f64, 0usize);
    for ((a, b), _) in gt.pixels.iter().zip(&pred.pixels).zip(mask).filter(|(_, m)| **m) {
        let (a, b) = (srgb(*a), srgb(*b));
        sum += (0..3).map(|k| ((a[k] - b[k]) as f64).powi(2)).sum::<f64>();
        n += 3;
    }
    if n == 0 {
        return Err(Error::Invalid("PSNR mask selects no pixel".into()));
    }
    let mse = sum / n as f64;
    Ok(if mse == 0.0 { f32::INFINITY } else { (-10.0 * mse.log10()) as f32 })
}

/// Side of the SSIM window (Wang et al. 2004).
pub const SSIM_WINDOW: usize = 11;
const SSIM_SIGMA: f32 = 1.5;
const SSIM_C1: f32 = 0.01 * 0.01;
const SSIM_C2: f32 = 0.03 * 0.03;

/// SSIM on the pixels of `bbox` (the ground truth's foreground bounding box), on sRGB values in [0, 1]: an 11-tap
/// Gaussian window (sigma 1.5, normalised), C1 = 0.01^2, C2 = 0.03^2, the mean over every window position that
/// lies wholly inside the box (Wang et al.'s "valid" filtering), then the mean over the three channels; moments
/// in f64. Identical images give exactly 1. The box must be at least 11 x 11 pixels.
pub fn ssim(gt: &LinearImage, pred: &LinearImage, bbox: PixelBox) -> Result<f32> {
    check_same_size(gt, pred)?;
    if bbox.x1 > gt.width || bbox.y1 > gt.height {
        return Err(Error::Invalid(format!("SSIM box {bbox:?} exceeds the {}x{} image", gt.width, gt.height)));
    }
    let (w, h) = (bbox.width() as usize, bbox.height() as usize);
    if w < SSIM_WINDOW || h < SSIM_WINDOW {
        return Err(Error::Invalid(format!("SSIM box {w}x{h} is smaller than the {SSIM_WINDOW}x{SSIM_WINDOW} window")));
    }
    let window = gaussian_window();
    let mut total = 0.0f64;
    for channel in 0..3 {
        // f64: the variances are differences of nearly equal moments, and f32 rounding there (~1e-7) would show
        // against C2 = 9e-4.
        let crop = |img: &LinearImage| -> Vec<f64> {
            let mut v = Vec::with_capacity(w * h);
            for y in bbox.y0..bbox.y1 {
                for x in bbox.x0..bbox.x1 {
                    v.push(linear_to_srgb(img.get(x, y)[channel]) as f64);
                }
            }
            v
        };
        let (x, y) = (crop(gt), crop(pred));
        let product = |p: &[f64], q: &[f64]| p.iter().zip(q).map(|(a, b)| a * b).collect::<Vec<f64>>();
        let mu_x = filter_valid(&x, w, h, &window);
        let mu_y = filter_valid(&y, w, h, &window);
        let xx = filter_valid(&product(&x, &x), w, h, &window);
        let yy = filter_valid(&product(&y, &y), w, h, &window);
        let xy = filter_valid(&product(&x, &y), w, h, &window);
        let (c1, c2) = (SSIM_C1 as f64, SSIM_C2 as f64);
        let sum: f64 = (0..mu_x.len())
            .map(|i| {
                let (mx, my) = (mu_x[i], mu_y[i]);
                let (vx, vy, cxy) = (xx[i] - mx * mx, yy[i] - my * my, xy[i] - mx * my);
                (2.0 * mx * my + c1) * (2.0 * cxy + c2) / ((mx * mx + my * my + c1) * (vx + vy + c2))
            })
            .sum();
        total += sum / mu_x.len() as f64;
    }
    Ok((total / 3.0) as f32)
}

fn gaussian_window() -> [f64; SSIM_WINDOW] {
    let r = (SSIM_WINDOW / 2) as f64;
    let sigma = SSIM_SIGMA as f64;
    let mut k = [0.0f64; SSIM_WINDOW];
    for (i, v) in k.iter_mut().enumerate() {
        let x = i as f64 - r;
        *v = (-x * x / (2.0 * sigma * sigma)).exp();
    }
    let sum: f64 = k.iter().sum();
    k.map(|v| v / sum)
}

/// Separable filtering keeping only the positions where the whole window fits ("valid"): (w-10) x (h-10) values.
fn filter_valid(img: &[f64], w: usize, h: usize, k: &[f64; SSIM_WINDOW]) -> Vec<f64> {
    let (ow, oh) = (w + 1 - SSIM_WINDOW, h + 1 - SSIM_WINDOW);
    let mut rows = vec![0.0f64; ow * h];
    for y in 0..h {
        for x in 0..ow {
            rows[y * ow + x] = (0..SSIM_WINDOW).map(|j| k[j] * img[y * w + x + j]).sum();
        }
    }
    let mut out = vec![0.0f64; ow * oh];
    for y in 0..oh {
        for x in 0..ow {
            out[y * ow + x] = (0..SSIM_WINDOW).map(|j| k[j] * rows[(y + j) * ow + x]).sum();
        }
    }
    out
}

/// Turns a per-pixel error into a heat map: black -> red -> yellow -> white, piecewise linear in sRGB with lightness
/// increasing monotonically, so brighter always means larger. Errors are divided by `max` (1 for FLIP, e.g. 0.02 m
/// for distances) and clamped to [0, 1]; non-finite errors show as the top of the ramp.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ErrorHeatmap {
    pub max: f32,
}

impl ErrorHeatmap {
    /// For errors already in [0, 1] (FLIP).
    pub const UNIT: ErrorHeatmap = ErrorHeatmap { max: 1.0 };

    pub fn new(max: f32) -> Result<ErrorHeatmap> {
        if !(max > 0.0 && max.is_finite()) {
            return Err(Error::Invalid(format!("heat-map maximum must be positive and finite, got {max}")));
        }
        Ok(ErrorHeatmap { max })
    }

    /// The ramp's sRGB colour at `t` in [0, 1].
    pub fn srgb_colour(t: f32) -> Vec3 {
        let t = if t.is_finite() { t.clamp(0.0, 1.0) } else { 1.0 };
        let stops = [Vec3::ZERO, Vec3::new(1.0, 0.0, 0.0), Vec3::new(1.0, 1.0, 0.0), Vec3::ONE];
        let s = t * 3.0;
        let i = (s.floor() as usize).min(2);
        stops[i].lerp(stops[i + 1], s - i as f32)
    }

    /// The linear colour of an error (what a `LinearImage` stores, so its PNG shows the sRGB ramp).
    pub fn colour(&self, error: f32) -> Vec3 {
        let c = Self::srgb_colour(error / self.max);
        Vec3::from_array(c.to_array().map(srgb_to_linear))
    }

    pub fn image(&self, errors: &[f32], width: u32, height: u32) -> Result<LinearImage> {
        if errors.len() != (width * height) as usize {
            return Err(Error::Invalid(format!("heat map of {width}x{height} given {} errors", errors.len())));
        }
        Ok(LinearImage { width, height, pixels: errors.iter().map(|&e| self.colour(e)).collect() })
    }
}

/// A learned perceptual distance (LPIPS, Zhang et al. 2018), pluggable because no registry ships its weights.
///
/// The file an implementation expects: an ONNX export of LPIPS v0.1 (VGG-16 trunk with the learned linear heads),
/// two inputs `in0`, `in1` of shape [1, 3, H, W], float32, sRGB values scaled to [-1, 1], and one output of shape
/// [1, 1, 1, 1] (or [1]): the distance, 0 for identical images. Such a file would be registered in
/// `models/manifest.json` like the person models and checked against its sha256 before use.
pub trait LpipsModel: Send + Sync {
    /// LPIPS distance between two same-sized renders.
    fn distance(&self, gt: &LinearImage, pred: &LinearImage) -> Result<f32>;
}

/// The stand-in while no LPIPS model is installed: every call says so.
#[derive(Clone, Copy, Debug, Default)]
pub struct NoLpipsModel;

impl LpipsModel for NoLpipsModel {
    fn distance(&self, _gt: &LinearImage, _pred: &LinearImage) -> Result<f32> {
        Err(no_lpips_error())
    }
}

fn no_lpips_error() -> Error {
    Error::Runtime(
        "no LPIPS model installed (LPIPS needs VGG weights that no registry ships; FLIP is reported instead)".into(),
    )
}

/// The LPIPS model at `path`: no ONNX implementation exists yet, so this reads nothing and always returns the
/// "no LPIPS model installed" error, naming the path.
pub fn load_lpips_model(path: &Path) -> Result<Box<dyn LpipsModel>> {
    Err(Error::Runtime(format!("{}: {}", path.display(), no_lpips_error())))
}
