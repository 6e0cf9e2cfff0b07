//! The booth simulator: it stands in for the camera in tests and demos.
//!
//! A seeded [`SimulatedBooth`] holds a backdrop (textured wall and floor with the booth light's gradient), a
//! dressed subject (a sampled MakeHuman body with garment layers displaced off the skin, a procedural outfit, and
//! a standing, roughly A-pose stance) and a camera model (1280x720 webcam, or a 1920x1080 OAK-D-like camera with
//! aligned 16-bit depth in millimetres, stereo-like noise and holes). Frames come through
//! [`lifelike_core::frame::FrameSource`]; the ground truth (mask, posed mesh, joints, GLB) comes with them.

mod backdrop;
mod booth;
mod subject;
mod wardrobe;

pub use backdrop::Backdrop;
pub use booth::{BoothConfig, CameraModel, GroundTruth, SimulatedBooth};
pub use subject::{Stance, Subject};
pub use wardrobe::{Garment, Wardrobe};
