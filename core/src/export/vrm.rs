//! VRM 1.0 (`VRMC_vrm`): what avatar apps need beyond the GLB. The humanoid bone map from the Mixamo names, the
//! meta with the guest as author and the booth's usage permissions, look-at from the eye joints. The file is the
//! same GLB otherwise: its node tree already rests in the T-pose VRM asks for, facing +Z (VRM 1.0's front).

use super::glb::LeafJoint;
use crate::body::Skeleton;
use serde_json::{Value, json};

/// VRM 1.0's licence: https://vrm.dev/licenses/1.0/ with the choices the booth's operator sets
/// (`[export]` in the kiosk config). The four content permissions (violence, sexual, political or religious,
/// antisocial or hateful use) are always refused: it is a real person's likeness.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct VrmLicence {
    /// `onlyAuthor`, `onlySeparatelyLicensedPerson` or `everyone`: who may perform as the avatar.
    pub avatar_permission: String,
    /// `personalNonProfit`, `personalProfit` or `corporation`.
    pub commercial_usage: String,
    /// `required` or `unnecessary`.
    pub credit_notation: String,
    pub allow_redistribution: bool,
    /// `prohibited`, `allowModification` or `allowModificationRedistribution`.
    pub modification: String,
}

pub const AVATAR_PERMISSIONS: [&str; 3] = ["onlyAuthor", "onlySeparatelyLicensedPerson", "everyone"];
pub const COMMERCIAL_USAGES: [&str; 3] = ["personalNonProfit", "personalProfit", "corporation"];
pub const CREDIT_NOTATIONS: [&str; 2] = ["required", "unnecessary"];
pub const MODIFICATIONS: [&str; 3] = ["prohibited", "allowModification", "allowModificationRedistribution"];
pub const LICENSE_URL: &str = "https://vrm.dev/licenses/1.0/";

impl Default for VrmLicence {
    /// The narrowest: the guest alone, non-profit, credited, not redistributed, not modified.
    fn default() -> Self {
        VrmLicence {
            avatar_permission: "onlyAuthor".into(),
            commercial_usage: "personalNonProfit".into(),
            credit_notation: "required".into(),
            allow_redistribution: false,
            modification: "prohibited".into(),
        }
    }
}

impl VrmLicence {
    /// Each field against VRM 1.0's values: Err names the field and the values it may take.
    pub fn check(&self) -> Result<(), String> {
        let fields: [(&str, &str, &[&str]); 4] = [
            ("avatar_permission", &self.avatar_permission, &AVATAR_PERMISSIONS),
            ("commercial_usage", &self.commercial_usage, &COMMERCIAL_USAGES),
            ("credit_notation", &self.credit_notation, &CREDIT_NOTATIONS),
            ("modification", &self.modification, &MODIFICATIONS),
        ];
        for (field, value, allowed) in fields {
            if !allowed.contains(&value) {
                return Err(format!("{field}: \"{value}\" is not one of {}", allowed.join(", ")));
            }
        }
        Ok(())
    }
}

/// VRM's humanoid bone for a Mixamo joint name (without the `mixamorig:` prefix).
pub fn vrm_bone(mixamo: &str) -> Option<String> {
    let fixed = match mixamo {
        "Hips" => "hips",
        "Spine" => "spine",
        "Spine1" => "chest",
        "Spine2" => "upperChest",
        "Neck" => "neck",
        "Head" => "head",
        _ => "",
    };
    if !fixed.is_empty() {
        return Some(fixed.into());
    }
    let (side, part) =
        if let Some(p) = mixamo.strip_prefix("Left") { ("left", p) } else { ("right", mixamo.strip_prefix("Right")?) };
    let limb = match part {
        "Eye" => "Eye",
        "Shoulder" => "Shoulder",
        "Arm" => "UpperArm",
        "ForeArm" => "LowerArm",
        "Hand" => "Hand",
        "UpLeg" => "UpperLeg",
        "Leg" => "LowerLeg",
        "Foot" => "Foot",
        "ToeBase" => "Toes",
        _ => "",
    };
    if !limb.is_empty() {
        return Some(format!("{side}{limb}"));
    }
    // Fingers: Mixamo's 1..3 are VRM's metacarpal/proximal/distal for the thumb and proximal/intermediate/distal
    // for the others (Mixamo's 4 is the tip, which VRM has no bone for).
    let finger = part.strip_prefix("Hand")?;
    let (name, k) = finger.split_at(finger.len().checked_sub(1)?);
    let joint = match (name, k) {
        ("Thumb", "1") => "ThumbMetacarpal",
        ("Thumb", "2") => "ThumbProximal",
        ("Thumb", "3") => "ThumbDistal",
        (_, "1") => "Proximal",
        (_, "2") => "Intermediate",
        (_, "3") => "Distal",
        _ => return None,
    };
    let finger = match name {
        "Thumb" => "",
        "Index" => "Index",
        "Middle" => "Middle",
        "Ring" => "Ring",
        "Pinky" => "Little",
        _ => return None,
    };
    Some(format!("{side}{finger}{joint}"))
}

/// The 15 bones VRM 1.0 requires.
pub const REQUIRED_BONES: [&str; 15] = [
    "hips",
    "spine",
    "head",
    "leftUpperLeg",
    "leftLowerLeg",
    "leftFoot",
    "rightUpperLeg",
    "rightLowerLeg",
    "rightFoot",
    "leftUpperArm",
    "leftLowerArm",
    "leftHand",
    "rightUpperArm",
    "rightLowerArm",
    "rightHand",
];

/// Who the VRM says made it and may use it.
pub struct VrmMeta<'a> {
    pub name: &'a str,
    /// The guest (the likeness owner): VRM's author, whose permission the licence gives.
    pub author: &'a str,
    pub copyright: &'a str,
    pub licence: &'a VrmLicence,
}

/// The `VRMC_vrm` extension object for a file laid out as `glb.rs` writes it (node = 1 + bone index, then the
/// leaves in order). Err when a required humanoid bone is missing.
pub fn vrm_extension(skeleton: &Skeleton, leaves: &[LeafJoint], meta: &VrmMeta) -> Result<Value, String> {
    meta.licence.check()?;
    let short = |name: &str| name.rsplit(':').next().unwrap_or(name).to_string();
    let mut bones = serde_json::Map::new();
    let names = skeleton.bones.iter().map(|b| short(&b.name)).chain(leaves.iter().map(|l| short(&l.name)));
    for (i, name) in names.enumerate() {
        if let Some(bone) = vrm_bone(&name) {
            bones.insert(bone, json!({"node": i + 1}));
        }
    }
    if let Some(missing) = REQUIRED_BONES.iter().find(|b| !bones.contains_key(**b)) {
        return Err(format!("VRM needs the humanoid bone {missing}, which the skeleton lacks"));
    }
    let l = meta.licence;
    let mut vrm = json!({
        "specVersion": "1.0",
        "meta": {
            "name": meta.name,
            "version": env!("CARGO_PKG_VERSION"),
            "authors": [meta.author],
            "copyrightInformation": meta.copyright,
            "licenseUrl": LICENSE_URL,
            "thirdPartyLicenses": format!("Body model: MakeHuman / MPFB2 assets, {}.", super::glb::BODY_MODEL_LICENCE),
            "avatarPermission": l.avatar_permission,
            "allowExcessivelyViolentUsage": false,
            "allowExcessivelySexualUsage": false,
            "commercialUsage": l.commercial_usage,
            "allowPoliticalOrReligiousUsage": false,
            "allowAntisocialOrHateUsage": false,
            "creditNotation": l.credit_notation,
            "allowRedistribution": l.allow_redistribution,
            "modification": l.modification,
        },
        "humanoid": {"humanBones": bones},
        // The mesh is one surface, head included: apps decide what a first-person camera hides.
        "firstPerson": {"meshAnnotations": [{"node": 0, "type": "auto"}]},
        // No expressions yet (the mesh has no morph targets for blinks or visemes); the empty sets say so, and
        // three-vrm sets up look-at only beside an expression manager.
        "expressions": {"preset": {}, "custom": {}},
    });
    // Look-at turns the eye joints; they sit at the eyes, so the offset is their midpoint from the head's joint
    // (in the T-pose the head's frame is the world's axes as VRM normalises it).
    let head = skeleton.bones.iter().find(|b| short(&b.name) == "Head");
    if let (Some(head), Some([left, right])) = (head, skeleton.eyes) {
        let range = json!({"inputMaxValue": 90.0, "outputScale": 10.0});
        vrm["lookAt"] = json!({
            "type": "bone",
            "offsetFromHeadBone": (0.5 * (left + right) - head.head).to_array(),
            "rangeMapHorizontalInner": range, "rangeMapHorizontalOuter": range,
            "rangeMapVerticalDown": range, "rangeMapVerticalUp": range,
        });
    }
    Ok(vrm)
}
