//! `lifelike reconstruct photo.jpg --out avatar.glb`: the body-prior avatar from any photo of a person. There is
//! no clean plate (the person segmentation alone makes the mask) and no calibration: the camera is assumed to be a
//! 60-degree lens at chest height a few metres away, level, which is how people photograph each other.

use crate::storage::write_atomically;
use glam::Vec3;
use lifelike_core::body::BodyModel;
use lifelike_core::body_prior::BodyPriorInput;
use lifelike_core::pipeline::{StageOptions, reconstruct};
use lifelike_core::camera::Camera;
use lifelike_core::person::PersonModels;
use std::path::Path;

pub fn decode_photo(path: &Path) -> Result<image::RgbImage, String> {
    let bytes = std::fs::read(path).map_err(|e| format!("cannot read {}: {e}", path.display()))?;
    if bytes.starts_with(&[0xFF, 0xD8]) && !jpeg_is_complete(&bytes) {
        // The decoder would fill the missing rows with grey and carry on: a half photo makes a wrong avatar.
        return Err(format!(
            "{} is not a readable JPEG or PNG image: the JPEG is truncated (no end-of-image marker)",
            path.display()
        ));
    }
    let decoded = image::load_from_memory(&bytes)
        .map_err(|e| format!("{} is not a readable JPEG or PNG image: {e}", path.display()))?;
    let rgb = decoded.to_rgb8();
    if rgb.width() < 64 || rgb.height() < 64 {
        return Err(format!(
            "{} is only {}x{} pixels: too small to find a person in",
            path.display(),
            rgb.width(),
            rgb.height()
        ));
    }
    Ok(rgb)
}

/// Whether a JPEG's entropy-coded data is followed by its end-of-image marker. Segments before the first scan
/// are skipped by their lengths (an EXIF thumbnail carries an end marker of its own); inside scan data a 0xFF byte
/// is always stuffed or a marker, so an 0xFFD9 there is the real end.
fn jpeg_is_complete(bytes: &[u8]) -> bool {
    let mut i = 2;
    while i + 4 <= bytes.len() {
        if bytes[i] != 0xFF {
            return false;
        }
        let marker = bytes[i + 1];
        if marker == 0xFF {
            i += 1; // fill byte
            continue;
        }
        let length = u16::from_be_bytes([bytes[i + 2], bytes[i + 3]]) as usize;
        if marker == 0xDA {
            return bytes[i + 2 + length.min(bytes.len() - i - 2)..].windows(2).any(|w| w == [0xFF, 0xD9]);
        }
        i += 2 + length;
    }
    false
}

/// The assumed camera for a photo without calibration.
pub fn assumed_camera(width: u32, height: u32) -> Camera {
    // 60 degrees across the image's width.
    let vfov = 2.0 * ((30.0f32).to_radians().tan() * height as f32 / width as f32).atan().to_degrees();
    Camera::look_at(Vec3::new(0.0, 1.0, 3.0), Vec3::new(0.0, 1.0, 0.0), Vec3::Y, width, height, vfov)
}

/// `geometry`: the geometry stage's profile (None: the body-prior avatar).
pub fn run(
    photo: &Path,
    out: &Path,
    texture_size: u32,
    geometry: Option<&lifelike_core::geometry::GeometryProfile>,
) -> Result<String, String> {
    let image = decode_photo(photo)?;
    let body = BodyModel::load_default().map_err(|e| format!("cannot load the body model: {e}"))?;
    let models = PersonModels::load_default().map_err(|e| format!("cannot load the person models: {e}"))?;
    let camera = assumed_camera(image.width(), image.height());
    let input = BodyPriorInput { photo: &image, clean_plate: None, depth: None, camera, texture_size };
    let result =
        reconstruct(&models, &body, &input, &StageOptions { geometry: geometry.cloned(), ..Default::default() })
            .map_err(|e| format!("{}: {e}", photo.display()))?;
    let glb = result.avatar.to_glb("lifelike-avatar").map_err(|e| format!("GLB export: {e}"))?;
    if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| format!("cannot create {}: {e}", dir.display()))?;
    }
    write_atomically(out, &glb).map_err(|e| format!("cannot write {}: {e}", out.display()))?;
    let total: f64 = result.timings.iter().map(|t| t.1.as_secs_f64()).sum();
    Ok(format!(
        "wrote {} ({:.2} MB) in {:.1} s: {} avatar; {:.0}% of the texture seen in the photo",
        out.display(),
        glb.len() as f64 / 1e6,
        total,
        result.kind,
        100.0 * result.prior.texture.seen_fraction
    ))
}
