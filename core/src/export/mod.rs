//! Export of avatars to files guests take home.

pub mod glb;
pub mod vrm;

/// Which files an avatar is written as.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Format {
    Glb,
    Vrm,
    /// The GLB and, beside it, the VRM.
    Both,
}

impl Format {
    pub const NAMES: [&str; 3] = ["glb", "vrm", "both"];

    pub fn parse(name: &str) -> Option<Format> {
        match name {
            "glb" => Some(Format::Glb),
            "vrm" => Some(Format::Vrm),
            "both" => Some(Format::Both),
            _ => None,
        }
    }

    /// The file extensions written, in order.
    pub fn extensions(self) -> &'static [&'static str] {
        match self {
            Format::Glb => &["glb"],
            Format::Vrm => &["vrm"],
            Format::Both => &["glb", "vrm"],
        }
    }
}
