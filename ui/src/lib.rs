//! The booth's touchscreen front end: a separate process from the kiosk daemon, talking to it over the daemon's
//! local API (the `lifelike-api` crate; everything, the avatar file included, comes over its socket), so a UI
//! crash never loses a capture. One screen per daemon state ([`app`]), the daemon's client with reconnection and
//! the avatar's fetch ([`client`]), the avatar preview drawn on wgpu in a paint callback ([`avatar_gpu`]) or by the
//! project's CPU rasterizer ([`avatar`]), every string in one table ([`strings`]), settings ([`config`]).

pub mod app;
pub mod avatar;
pub mod avatar_gpu;
pub mod client;
pub mod config;
pub mod strings;

pub use app::{App, BoothUi};
pub use config::UiConfig;
