//! The booth program. Today: the simulated booth session (`lifelike demo`) and reconstruction from any photo
//! (`lifelike reconstruct`). Later: the kiosk daemon that owns the camera,
//! USB export and state, and the local API the touchscreen UI talks to.

pub mod camera;
pub mod controller;
pub mod demo;
pub mod eval;
pub mod kiosk;
pub mod reconstruct;
pub mod session;
pub mod storage;
