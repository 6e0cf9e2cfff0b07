//! The body-prior reconstruction, the booth's vertical slice before the TeCH stages: photo -> person mask ->
//! pose landmarks -> body fit -> photo projected onto the fitted body -> rigged, animated avatar.
//! Every later stage starts from its result and is measured against it.

use crate::avatar::Avatar;
use crate::body::{BodyModel, KEYPOINT_COUNT};
use crate::camera::Camera;
use crate::error::{Error, Result};
use crate::fit::{FitObservation, FitOptions, FitResult, Keypoint2d, fit_body};
use crate::frame::DepthImage;
use crate::image::LinearImage;
use crate::matte::{PersonMask, Segmentation, plate_difference_log_odds};
use crate::person::pose::landmark_index;
use crate::person::{PersonModels, PoseLandmarks};
use crate::texture::{ProjectedTexture, project_photo};
use glam::Vec2;
use image::RgbImage;
use std::time::{Duration, Instant};

pub struct BodyPriorInput<'a> {
    pub photo: &'a RgbImage,
    /// The empty booth, when there is one (a photo from elsewhere has none: segmentation alone then).
    pub clean_plate: Option<&'a RgbImage>,
    pub depth: Option<&'a DepthImage>,
    /// The photo's intrinsics and the booth's calibrated world-to-camera transform (floor y = 0).
    pub camera: Camera,
    pub texture_size: u32,
}

pub struct BodyPrior {
    pub mask: PersonMask,
    pub landmarks: PoseLandmarks,
    pub fit: FitResult,
    pub texture: ProjectedTexture,
    pub avatar: Avatar,
    pub timings: Vec<(&'static str, Duration)>,
}

/// The body model's keypoints (COCO-17 + feet) from BlazePose landmarks of the same name; the big toe is
/// BlazePose's foot index, the small toe has no counterpart.
pub fn keypoints_from_landmarks(model: &BodyModel, landmarks: &PoseLandmarks) -> [Option<Keypoint2d>; KEYPOINT_COUNT] {
    std::array::from_fn(|k| {
        let name = model.keypoints[k].name.replace("big_toe", "foot_index");
        let landmark = landmark_index(&name).map(|i| landmarks.landmarks[i])?;
        (landmark.visibility > 0.3 && landmark.presence > 0.3)
            .then(|| Keypoint2d { pixel: Vec2::new(landmark.x, landmark.y), confidence: landmark.visibility })
    })
}

pub fn reconstruct(models: &PersonModels, body: &BodyModel, input: &BodyPriorInput) -> Result<BodyPrior> {
    let mut timings = Vec::new();
    let (w, h) = input.photo.dimensions();
    if (w, h) != (input.camera.width, input.camera.height) {
        return Err(Error::Invalid(format!(
            "photo is {w}x{h} but the camera is {}x{}",
            input.camera.width, input.camera.height
        )));
    }

    let t = Instant::now();
    let landmarks =
        models.detect_pose(input.photo)?.ok_or_else(|| Error::Invalid("no person found in the photo".into()))?;
    timings.push(("pose landmarks", t.elapsed()));

    // With a clean plate the difference draws the outline and the whole-photo segmentation only settles what the
    // difference cannot; without one, the landmark model's mask (read from a crop around the person, so finer)
    // is the only evidence.
    let t = Instant::now();
    // With a plate two masks: the fit's reads the whole-photo segmentation; the stages' the more confident of it
    // and the landmark model's crop mask, finer (on a guest whose grey tights match the grey floor the crop's mask
    // finds 900 of the 2400 shin pixels the whole-photo model loses, and it adds under a dozen backdrop pixels on
    // 24 other guests). The fit does not take the finer one: its turn about the vertical is fragile, and with it
    // a ci guest's fit turned 13 degrees the wrong way (the fit is chaotic to small changes of its mask).
    let (fit_mask, mask) = match input.clean_plate {
        Some(plate) if plate.dimensions() == (w, h) => {
            let difference = plate_difference_log_odds(input.photo, plate);
            let segmentation = models.segment(input.photo)?;
            // The segmentation model sees the whole photo at 256x256.
            let cell_px = w.max(h) as f32 / 256.0;
            let seg = Segmentation { probability: &segmentation.values, cell_px };
            let fit_mask = PersonMask::fuse(w, h, Some(&difference), Some(&seg));
            let crop_mask = landmarks.segmentation_mask(w, h);
            let either: Vec<f32> = segmentation.values.iter().zip(&crop_mask.values).map(|(a, b)| a.max(*b)).collect();
            let seg = Segmentation { probability: &either, cell_px };
            (fit_mask, PersonMask::fuse(w, h, Some(&difference), Some(&seg)))
        }
        Some(plate) => return Err(Error::Invalid(format!("clean plate is {:?}, photo {w}x{h}", plate.dimensions()))),
        None => {
            let crop_mask = landmarks.segmentation_mask(w, h);
            let seg = Segmentation { probability: &crop_mask.values, cell_px: landmarks.roi.size / 256.0 };
            let mask = PersonMask::fuse(w, h, None, Some(&seg));
            (mask.clone(), mask)
        }
    };
    timings.push(("person mask", t.elapsed()));
    if mask.area() < 500 {
        return Err(Error::Invalid(format!("the person mask is nearly empty ({} pixels)", mask.area())));
    }

    let t = Instant::now();
    let keypoints = keypoints_from_landmarks(body, &landmarks);
    let obs = FitObservation { camera: input.camera, keypoints, mask: &fit_mask, depth: input.depth };
    let fit = fit_body(body, &obs, &FitOptions::default())?;
    timings.push(("body fit", t.elapsed()));

    let t = Instant::now();
    let photo = LinearImage::from_srgb8(input.photo);
    // The body prior's texture from the fit's mask: the baseline as it was.
    let texture = project_photo(body, &fit.posed_vertices, &input.camera, &photo, &fit_mask, input.texture_size);
    timings.push(("texture projection", t.elapsed()));

    let t = Instant::now();
    let albedo = texture.albedo.clone();
    let avatar = Avatar::from_bind_vertices(body, fit.bind_vertices.clone(), |_| albedo);
    timings.push(("rig + clips", t.elapsed()));
    Ok(BodyPrior { mask, landmarks, fit, texture, avatar, timings })
}

/// The fitted body's silhouette in the camera, for scoring against a mask.
pub fn fitted_silhouette(body: &BodyModel, fit: &FitResult, camera: &Camera) -> PersonMask {
    let raster = crate::render::rasterize(camera, &fit.posed_vertices[..body.body_vertex_count], &body.triangles);
    PersonMask {
        width: camera.width,
        height: camera.height,
        inside: raster.triangle.iter().map(|&t| t != crate::render::raster::NO_TRIANGLE).collect(),
    }
}
