//! What a camera delivers, whatever the camera is: frames with timestamp, intrinsics and optional aligned depth.
//! Devices (V4L2, DepthAI) and the simulator implement [`FrameSource`]; the core only sees frames.

use crate::camera::Camera;
use crate::error::Result;
use glam::Affine3A;

/// Pinhole intrinsics in pixels, image origin top-left.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Intrinsics {
    pub width: u32,
    pub height: u32,
    pub fx: f32,
    pub fy: f32,
    pub cx: f32,
    pub cy: f32,
}

impl Intrinsics {
    /// A camera with these intrinsics and the given world-to-camera transform.
    pub fn camera(&self, world_to_camera: Affine3A) -> Camera {
        Camera {
            width: self.width,
            height: self.height,
            fx: self.fx,
            fy: self.fy,
            cx: self.cx,
            cy: self.cy,
            world_to_camera,
        }
    }
}

/// Depth aligned to the colour image: millimetres along the optical axis, 0 where there is no measurement.
#[derive(Clone, Debug, PartialEq)]
pub struct DepthImage {
    pub width: u32,
    pub height: u32,
    pub millimetres: Vec<u16>,
}

impl DepthImage {
    /// Depth in metres at a pixel, None where there is no measurement.
    pub fn metres(&self, x: u32, y: u32) -> Option<f32> {
        let d = self.millimetres[(y * self.width + x) as usize];
        (d != 0).then_some(d as f32 * 1e-3)
    }
}

#[derive(Clone, Debug)]
pub struct Frame {
    /// Microseconds since the source started.
    pub timestamp_us: u64,
    /// 8-bit sRGB colour.
    pub rgb: image::RgbImage,
    pub depth: Option<DepthImage>,
    pub intrinsics: Intrinsics,
}

pub trait FrameSource {
    /// What this source is ("simulated booth, seed 3, 1280x720 webcam"), for logs.
    fn describe(&self) -> String;
    /// The next frame with whoever stands in the booth.
    fn grab(&mut self) -> Result<Frame>;
    /// A frame of the empty booth (the clean plate), taken before the guest steps in.
    fn clean_plate(&mut self) -> Result<Frame>;
}
