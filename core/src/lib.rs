//! Lifelike reconstruction core: the body model, person models, fitting, neural fields, DMTet, the
//! (differentiable) rasterizer, texturing, animation, evaluation metrics and GLB export.
//!
//! `core` reads model and asset files and nothing else: no cameras, USB, HID or UI (see ARCHITECTURE.md).

pub mod anim;
pub mod asset;
pub mod avatar;
pub mod baseline;
pub mod body;
pub mod body_prior;
pub mod camera;
pub mod dmtet;
pub mod error;
pub mod eval;
pub mod export;
pub mod field;
pub mod fit;
pub mod frame;
pub mod geometry;
pub mod guidance;
pub mod image;
pub mod matte;
pub mod mesh;
pub mod person;
pub mod pipeline;
pub mod progress;
pub mod render;
pub mod rng;
pub mod texture;
pub mod topology;

pub use error::{Error, Result};
