//! The booth's real cameras as `FrameSource`s: USB webcams through V4L2 ([`v4l2`]) and the OAK (colour + depth)
//! through the DepthAI sidecar ([`depthai`], wire format in [`framing`]). The conversions ([`convert`]) and the
//! framing are pure and tested against known data; the device calls are a thin layer below the same code paths,
//! which recordings (V4L2) and the sidecar's `--simulate` mode (DepthAI) drive in the tests.

pub mod convert;
pub mod depthai;
pub mod framing;
pub mod v4l2;
