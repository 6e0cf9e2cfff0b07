//! The kiosk's configuration: one TOML file. [`DEFAULTS`] is the documented default file (`lifelike config
//! --defaults` prints it); a file overrides any of its keys. Every value is checked, and a bad one is reported with
//! the file, the line and the key.

use super::machine::Timeouts;
use lifelike_core::anim::STANDARD_CLIPS;
use lifelike_core::export::Format;
use lifelike_core::export::vrm::VrmLicence;
use std::path::{Path, PathBuf};
use std::time::Duration;
use toml::{Table, Value};

pub const DEFAULTS: &str = r#"# Lifelike kiosk configuration. Every key is optional; these are the defaults.

[camera]
# Where frames come from: "sim" (the simulated booth, in process), "v4l2" (a USB webcam) or "depthai" (an OAK
# camera, colour + depth, through the DepthAI sidecar process).
source = "sim"
# The simulated camera: "webcam" (1280x720) or "oak" (1920x1080 with depth).
model = "webcam"
# Frame size [width, height]; [0, 0] means the camera's own (the "small" profile picks quarter-size frames; V4L2:
# the largest size offered; DepthAI: 1920x1080).
resolution = [0, 0]
# Seed of the first simulated guest; each visit takes the next one.
seed = 1
# V4L2: the device node (a stable /dev/v4l/by-id/... name survives replugging into another port).
device = "/dev/video0"
# V4L2: "auto" (MJPEG where the camera offers the size in it, else YUYV), "mjpeg" or "yuyv".
format = "auto"
# V4L2: the lens's horizontal field of view in degrees (a webcam reports no calibration).
hfov = 60.0
# Where the camera stands (V4L2 and DepthAI): metres above the floor and in front of the guest's spot, looking
# straight ahead.
height = 1.0
distance = 3.0
# DepthAI: the Python with depthai==3.12.0 ("": $LIFELIKE_DEPTHAI_PYTHON, else /usr/lib/lifelike/venv/bin/python)
# and the sidecar script ("": the shipped one).
sidecar_python = ""
sidecar_script = ""
# DepthAI: the sidecar sends the simulator's OAK frames (seed above) instead of a device's, through the same
# socket and framing (demos and tests on machines without an OAK).
simulate = false

[reconstruction]
# "booth" (the camera's full resolution, 1024^2 texture) or "small" (quarter-size frames, 256^2 texture).
profile = "booth"
# Avatar texture size in pixels (16-8192); 0 means the profile's.
texture_size = 0
# TeCH's geometry stage (the clothed surface): "booth", "ci" (coarser and shorter, for tests) or "off" (the fitted
# body with the photo painted on). Unless a file sets it, profile "small" runs "off": the stage takes about 30 s per
# guest in a release build (minutes in a debug one), too long for the tests and the 200-guest soak.
geometry = "booth"
# TeCH's text guidance (README, "Text guidance"): model bundle folders an operator brought. A diffusion bundle turns
# on score distillation (L_SDS) in the stages whose profile weights it; a parser and a VQA bundle together write
# the guest's prompt (without them it is "a sks person"). Each is verified against its manifest when the daemon
# starts, and a bundle that does not match stops the start with the reason. Empty: none.
diffusion = ""
parser = ""
vqa = ""

[controller]
# The button-and-light controller: "none", "hid" (USB HID by vendor and product id; a missing one is only a
# warning, the touchscreen works alone) or "simulated" (the firmware's logic inside the daemon: demos, tests).
kind = "none"
# How often the daemon polls it, in milliseconds (10-50): fast enough that a press feels immediate.
poll_ms = 20

[timeouts]
# Seconds each state waits before it gives up: a guest who stops answering has walked away.
consent = 60.0
live_preview = 120.0
# The countdown: this many steps of countdown_step seconds.
countdown_seconds = 3
countdown_step = 1.0
capture = 15.0
processing = 300.0
preview = 120.0
export = 60.0
done = 20.0
error = 60.0
# How often attract purges expired spool folders and a lost camera is probed.
housekeeping = 5.0

[spool]
# Photos and intermediate files of visits in progress. Nothing in it leaves the box.
path = "/var/lib/lifelike/spool"
# Seconds a finished visit's files stay (0: purged at once after export, delete or timeout).
retention = 0.0

[journal]
path = "/var/lib/lifelike/journal.sqlite"

[usb]
# A folder that stands in for the stick (tests, demos). Empty: find a mounted removable stick.
folder = ""
# Unmount a real stick after the export so the guest can pull it.
unmount = true

[export]
# Who made the avatar, written into each file's copyright line beside "the person pictured" (who owns their
# likeness) and the body model's CC0 licence: the booth's or the event's name. Empty: not written.
made_by = ""
# The file each guest takes home: "glb" (glTF binary, for viewers, Blender, game engines), "vrm" (VRM 1.0,
# for avatar apps: VRChat, VTuber tools, three-vrm) or "both" (the GLB and the VRM beside it, same name; the
# export counts as done only once both are on the stick and read back).
format = "glb"
# The file's name on the stick, without its extension (.glb or .vrm follows the format). {session} is the
# visit's number, six digits (it keeps the names apart, so it must be there); letters, digits, '-', '_' and '.'
# otherwise.
file_name = "lifelike-avatar-{session}"
# The animations each file carries, in this order (any of "idle", "wave", "walk", "walk_forward": the walk with
# root motion); [] for a rigged avatar without clips.
clips = ["idle", "wave", "walk", "walk_forward"]
# The VRM's licence (VRM 1.0: https://vrm.dev/licenses/1.0/), given by the booth on the guest's behalf; the guest
# is the file's author. Who may perform as the avatar: "onlyAuthor", "onlySeparatelyLicensedPerson", "everyone".
vrm_avatar_permission = "onlyAuthor"
# "personalNonProfit", "personalProfit" or "corporation".
vrm_commercial_usage = "personalNonProfit"
# "required" or "unnecessary".
vrm_credit_notation = "required"
vrm_allow_redistribution = false
# "prohibited", "allowModification" or "allowModificationRedistribution".
vrm_modification = "prohibited"

[api]
# The local API's Unix socket; only the owner and `group` may connect (mode 0660).
socket = "/run/lifelike/kiosk.sock"
# The booth's group (the UI runs in it). Empty: the daemon's own group.
group = ""
# What the operator page's "Power off" runs once the daemon has stopped, e.g. "systemctl poweroff" (with a
# polkit rule that lets the lifelike user power off, systemd/README.md). Empty: the page can only stop the daemon.
power_off_command = ""
"#;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CameraSource {
    Sim,
    V4l2,
    DepthAi,
}

/// `camera.format`: which V4L2 pixel format to ask for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CameraFormat {
    Auto,
    Mjpeg,
    Yuyv,
}

/// The real cameras' settings (`[camera]` beyond the simulator's keys).
#[derive(Clone, Debug, PartialEq)]
pub struct RealCamera {
    pub device: PathBuf,
    pub format: CameraFormat,
    pub hfov_degrees: f32,
    pub height: f32,
    pub distance: f32,
    pub sidecar_python: Option<PathBuf>,
    pub sidecar_script: Option<PathBuf>,
    pub simulate: bool,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Profile {
    Booth,
    Small,
}

/// The geometry stage's setting (`reconstruction.geometry`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Geometry {
    Booth,
    Ci,
    Off,
}

impl Geometry {
    pub fn name(self) -> &'static str {
        match self {
            Geometry::Booth => "booth",
            Geometry::Ci => "ci",
            Geometry::Off => "off",
        }
    }

    pub fn parse(name: &str) -> Option<Geometry> {
        [Geometry::Booth, Geometry::Ci, Geometry::Off].into_iter().find(|g| g.name() == name)
    }

    /// The core's profile; None: the body prior only.
    pub fn profile(self) -> Option<lifelike_core::geometry::GeometryProfile> {
        match self {
            Geometry::Off => None,
            g => lifelike_core::geometry::GeometryProfile::named(g.name()),
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ControllerKind {
    None,
    Hid,
    Simulated,
}

#[derive(Clone, Debug, PartialEq)]
pub struct Config {
    pub camera: CameraSource,
    pub real_camera: RealCamera,
    pub oak: bool,
    pub resolution: Option<(u32, u32)>,
    pub seed: u64,
    pub profile: Profile,
    pub texture_size: u32,
    /// The geometry stage as the file set it; None: the profile's (see [`Config::geometry`]).
    pub geometry_setting: Option<Geometry>,
    /// TeCH's guidance bundles (`[reconstruction] diffusion`, `parser`, `vqa`).
    pub guidance: crate::reconstruct::GuidanceBundles,
    pub controller: ControllerKind,
    pub controller_poll: Duration,
    pub timeouts: Timeouts,
    pub countdown_seconds: u32,
    pub spool: PathBuf,
    pub retention: Duration,
    pub journal: PathBuf,
    pub usb_folder: Option<PathBuf>,
    pub unmount: bool,
    pub socket: PathBuf,
    pub group: Option<String>,
    /// The program and its arguments (split at spaces); empty: no power off.
    pub power_off_command: Vec<String>,
    /// `export.made_by`: written into every avatar's copyright metadata.
    pub made_by: Option<String>,
    /// `export.format`: GLB, VRM, or both (the pair exported together).
    pub export_format: Format,
    /// `export.file_name`: the name on the stick without extension, `{session}` in it.
    pub file_name: String,
    /// `export.clips`: the animations each file carries, in order (names from `anim::STANDARD_CLIPS`).
    pub clips: Vec<String>,
    /// `export.vrm_*`: the VRM's licence.
    pub vrm_licence: VrmLicence,
}

impl Default for Config {
    fn default() -> Self {
        // An empty file: every value is the default, and none counts as set (the profile picks the geometry).
        Config::parse("", Path::new("<defaults>")).expect("the default configuration is valid")
    }
}

/// The line (1-based) where `section.key` is set, for messages; 0 when it cannot be found.
fn line_of(source: &str, section: &str, key: &str) -> usize {
    let mut current = String::new();
    for (n, line) in source.lines().enumerate() {
        let t = line.trim();
        if let Some(rest) = t.strip_prefix('[') {
            current = rest.trim_end_matches(']').trim().to_string();
        } else if current == section
            && t.strip_prefix(key).is_some_and(|r| r.trim_start().starts_with('=') || r.is_empty())
        {
            return n + 1;
        }
    }
    0
}

struct Reader<'a> {
    source: &'a str,
    file: &'a Path,
    table: Table,
    defaults: Table,
}

impl Reader<'_> {
    fn err(&self, section: &str, key: &str, message: &str) -> String {
        format!("{}:{}: `{section}.{key}`: {message}", self.file.display(), line_of(self.source, section, key))
    }

    fn value(&self, section: &str, key: &str) -> (Value, bool) {
        let given = self.table.get(section).and_then(|s| s.get(key));
        match given {
            Some(v) => (v.clone(), true),
            None => (self.defaults[section][key].clone(), false),
        }
    }

    fn string(&self, section: &str, key: &str) -> Result<String, String> {
        match self.value(section, key).0 {
            Value::String(s) => Ok(s),
            other => Err(self.err(section, key, &format!("expected a string, found {}", other.type_str()))),
        }
    }

    fn boolean(&self, section: &str, key: &str) -> Result<bool, String> {
        match self.value(section, key).0 {
            Value::Boolean(b) => Ok(b),
            other => Err(self.err(section, key, &format!("expected true or false, found {}", other.type_str()))),
        }
    }

    fn integer(&self, section: &str, key: &str, min: i64, max: i64) -> Result<i64, String> {
        match self.value(section, key).0 {
            Value::Integer(i) if (min..=max).contains(&i) => Ok(i),
            Value::Integer(i) => Err(self.err(section, key, &format!("{i} is outside {min}..={max}"))),
            other => Err(self.err(section, key, &format!("expected an integer, found {}", other.type_str()))),
        }
    }

    fn seconds(&self, section: &str, key: &str, min: f64, max: f64) -> Result<Duration, String> {
        let s = match self.value(section, key).0 {
            Value::Float(f) => f,
            Value::Integer(i) => i as f64,
            other => return Err(self.err(section, key, &format!("expected seconds, found {}", other.type_str()))),
        };
        if !(min..=max).contains(&s) {
            return Err(self.err(section, key, &format!("{s} s is outside {min}..={max} s")));
        }
        Ok(Duration::from_secs_f64(s))
    }

    fn path(&self, section: &str, key: &str, may_be_empty: bool) -> Result<Option<PathBuf>, String> {
        let s = self.string(section, key)?;
        if s.is_empty() {
            return if may_be_empty { Ok(None) } else { Err(self.err(section, key, "must not be empty")) };
        }
        let p = PathBuf::from(s);
        // Relative paths would depend on where systemd happens to start us.
        if p.is_relative() && self.value(section, key).1 && !self.file.as_os_str().is_empty() {
            let base = self.file.parent().unwrap_or(Path::new("."));
            return Ok(Some(base.join(p)));
        }
        Ok(Some(p))
    }
}

impl Config {
    pub fn load(path: &Path) -> Result<Config, String> {
        let text = std::fs::read_to_string(path).map_err(|e| format!("cannot read {}: {e}", path.display()))?;
        Config::parse(&text, path)
    }

    /// Reads a configuration file's text; `file` names it in messages and anchors relative paths.
    pub fn parse(source: &str, file: &Path) -> Result<Config, String> {
        let table: Table = source.parse().map_err(|e: toml::de::Error| format!("{}: {e}", file.display()))?;
        let defaults: Table = DEFAULTS.parse().expect("the defaults are TOML");
        // Unknown sections and keys are errors: a typo must not silently fall back to a default.
        for (section, value) in &table {
            let Some(known) = defaults.get(section).and_then(Value::as_table) else {
                return Err(format!(
                    "{}:{}: unknown section `[{section}]` (expected one of {})",
                    file.display(),
                    header_line(source, section),
                    defaults.keys().cloned().collect::<Vec<_>>().join(", ")
                ));
            };
            let Some(keys) = value.as_table() else {
                return Err(format!("{}: `{section}` must be a table", file.display()));
            };
            for key in keys.keys() {
                if !known.contains_key(key) {
                    return Err(format!(
                        "{}:{}: unknown key `{section}.{key}` (expected one of {})",
                        file.display(),
                        line_of(source, section, key),
                        known.keys().cloned().collect::<Vec<_>>().join(", ")
                    ));
                }
            }
        }
        let r = Reader { source, file, table, defaults };
        let camera = match r.string("camera", "source")?.as_str() {
            "sim" => CameraSource::Sim,
            "v4l2" => CameraSource::V4l2,
            "depthai" => CameraSource::DepthAi,
            other => {
                return Err(r.err(
                    "camera",
                    "source",
                    &format!("\"{other}\": expected \"sim\", \"v4l2\" or \"depthai\""),
                ));
            }
        };
        let format = match r.string("camera", "format")?.as_str() {
            "auto" => CameraFormat::Auto,
            "mjpeg" => CameraFormat::Mjpeg,
            "yuyv" => CameraFormat::Yuyv,
            other => {
                return Err(r.err(
                    "camera",
                    "format",
                    &format!("\"{other}\": expected \"auto\", \"mjpeg\" or \"yuyv\""),
                ));
            }
        };
        let metres = |key: &str, min: f64, max: f64| -> Result<f32, String> {
            match r.value("camera", key).0 {
                Value::Float(f) if (min..=max).contains(&f) => Ok(f as f32),
                Value::Integer(i) if (min..=max).contains(&(i as f64)) => Ok(i as f32),
                Value::Float(_) | Value::Integer(_) => Err(r.err("camera", key, &format!("expected {min}..={max}"))),
                other => Err(r.err("camera", key, &format!("expected a number, found {}", other.type_str()))),
            }
        };
        let real_camera = RealCamera {
            device: r.path("camera", "device", false)?.expect("not empty"),
            format,
            hfov_degrees: metres("hfov", 20.0, 170.0)?,
            height: metres("height", 0.2, 3.0)?,
            distance: metres("distance", 0.5, 10.0)?,
            sidecar_python: r.path("camera", "sidecar_python", true)?,
            sidecar_script: r.path("camera", "sidecar_script", true)?,
            simulate: r.boolean("camera", "simulate")?,
        };
        let oak = match r.string("camera", "model")?.as_str() {
            "webcam" => false,
            "oak" => true,
            other => return Err(r.err("camera", "model", &format!("\"{other}\": expected \"webcam\" or \"oak\""))),
        };
        let resolution = match r.value("camera", "resolution").0 {
            Value::Array(a) if a.len() == 2 => {
                let wh: Vec<i64> = a.iter().filter_map(Value::as_integer).collect();
                match wh.as_slice() {
                    [0, 0] => None,
                    [w, h] if (16..=8192).contains(w) && (16..=8192).contains(h) => Some((*w as u32, *h as u32)),
                    _ => return Err(r.err("camera", "resolution", "expected [0, 0] or two sizes in 16..=8192")),
                }
            }
            _ => return Err(r.err("camera", "resolution", "expected [width, height]")),
        };
        let seed = r.integer("camera", "seed", 0, i64::MAX)? as u64;
        let profile = match r.string("reconstruction", "profile")?.as_str() {
            "booth" => Profile::Booth,
            "small" => Profile::Small,
            other => {
                return Err(r.err(
                    "reconstruction",
                    "profile",
                    &format!("\"{other}\": expected \"booth\" or \"small\""),
                ));
            }
        };
        let texture_size = match r.integer("reconstruction", "texture_size", 0, 8192)? {
            0 => None,
            t if t < 16 => return Err(r.err("reconstruction", "texture_size", "expected 0 or 16..=8192")),
            t => Some(t as u32),
        };
        let geometry_setting = match r.value("reconstruction", "geometry") {
            (Value::String(s), given) => match Geometry::parse(&s) {
                Some(g) => given.then_some(g),
                None => {
                    return Err(r.err(
                        "reconstruction",
                        "geometry",
                        &format!("\"{s}\": expected \"booth\", \"ci\" or \"off\""),
                    ));
                }
            },
            (other, _) => {
                return Err(r.err(
                    "reconstruction",
                    "geometry",
                    &format!("expected a string, found {}", other.type_str()),
                ));
            }
        };
        let controller = match r.string("controller", "kind")?.as_str() {
            "none" => ControllerKind::None,
            "hid" => ControllerKind::Hid,
            "simulated" => ControllerKind::Simulated,
            other => {
                return Err(r.err(
                    "controller",
                    "kind",
                    &format!("\"{other}\": expected \"none\", \"hid\" or \"simulated\""),
                ));
            }
        };
        let controller_poll = Duration::from_millis(r.integer("controller", "poll_ms", 10, 50)? as u64);
        let t = |key| r.seconds("timeouts", key, 0.01, 86_400.0);
        let timeouts = Timeouts {
            consent: t("consent")?,
            live_preview: t("live_preview")?,
            countdown_step: t("countdown_step")?,
            capture: t("capture")?,
            processing: t("processing")?,
            preview: t("preview")?,
            export: t("export")?,
            done: t("done")?,
            error: t("error")?,
            housekeeping: t("housekeeping")?,
        };
        let countdown_seconds = r.integer("timeouts", "countdown_seconds", 1, 60)? as u32;
        let (default_resolution, default_texture) = match (profile, oak) {
            (Profile::Booth, _) => (None, 1024),
            (Profile::Small, false) => (Some((640, 360)), 256),
            (Profile::Small, true) => (Some((960, 540)), 256),
        };
        let group = r.string("api", "group")?;
        let made_by = r.string("export", "made_by")?;
        if made_by.len() > 200 || made_by.chars().any(char::is_control) {
            return Err(r.err("export", "made_by", "expected one line of at most 200 bytes"));
        }
        let export_format = match r.string("export", "format")?.as_str() {
            "glb" => Format::Glb,
            "vrm" => Format::Vrm,
            "both" => Format::Both,
            other => {
                return Err(r.err("export", "format", &format!("\"{other}\": expected \"glb\", \"vrm\" or \"both\"")));
            }
        };
        let file_name = r.string("export", "file_name")?;
        let plain = file_name.replace("{session}", "");
        if !file_name.contains("{session}")
            || file_name.len() > 100
            || plain.starts_with('.')
            || !plain.chars().all(|c| c.is_ascii_alphanumeric() || "-_.".contains(c))
        {
            return Err(r.err(
                "export",
                "file_name",
                "expected at most 100 characters with {session} in them, otherwise letters, digits, '-', '_' and '.' \
                 (not first)",
            ));
        }
        let clips = match r.value("export", "clips").0 {
            Value::Array(a) => {
                let names: Vec<String> = a.iter().filter_map(|v| v.as_str().map(str::to_string)).collect();
                let known = |n: &String| STANDARD_CLIPS.contains(&n.as_str());
                let unique = names.iter().enumerate().all(|(i, n)| !names[..i].contains(n));
                if names.len() != a.len() || !names.iter().all(known) || !unique {
                    return Err(r.err(
                        "export",
                        "clips",
                        &format!("expected a list of distinct names from {}", STANDARD_CLIPS.join(", ")),
                    ));
                }
                names
            }
            other => return Err(r.err("export", "clips", &format!("expected a list, found {}", other.type_str()))),
        };
        let vrm_licence = VrmLicence {
            avatar_permission: r.string("export", "vrm_avatar_permission")?,
            commercial_usage: r.string("export", "vrm_commercial_usage")?,
            credit_notation: r.string("export", "vrm_credit_notation")?,
            allow_redistribution: r.boolean("export", "vrm_allow_redistribution")?,
            modification: r.string("export", "vrm_modification")?,
        };
        if let Err(e) = vrm_licence.check() {
            let (field, message) = e.split_once(": ").unwrap_or(("", &e));
            return Err(r.err("export", &format!("vrm_{field}"), message));
        }
        let guidance = crate::reconstruct::GuidanceBundles {
            diffusion: r.path("reconstruction", "diffusion", true)?,
            parser: r.path("reconstruction", "parser", true)?,
            vqa: r.path("reconstruction", "vqa", true)?,
        };
        if guidance.parser.is_some() != guidance.vqa.is_some() {
            let key = if guidance.parser.is_some() { "vqa" } else { "parser" };
            let why = "the parser and the VQA model describe the guest together: give both or neither";
            return Err(r.err("reconstruction", key, why));
        }
        if guidance.parser.is_some() && guidance.diffusion.is_none() {
            let why = "the parser and the VQA model write the prompt for a diffusion bundle: give one";
            return Err(r.err("reconstruction", "diffusion", why));
        }
        Ok(Config {
            camera,
            real_camera,
            oak,
            resolution: resolution.or(default_resolution),
            seed,
            profile,
            texture_size: texture_size.unwrap_or(default_texture),
            geometry_setting,
            guidance,
            controller,
            controller_poll,
            timeouts,
            countdown_seconds,
            spool: r.path("spool", "path", false)?.expect("not empty"),
            retention: r.seconds("spool", "retention", 0.0, 30.0 * 86_400.0)?,
            journal: r.path("journal", "path", false)?.expect("not empty"),
            usb_folder: r.path("usb", "folder", true)?,
            unmount: r.boolean("usb", "unmount")?,
            socket: r.path("api", "socket", false)?.expect("not empty"),
            group: (!group.is_empty()).then_some(group),
            power_off_command: r.string("api", "power_off_command")?.split_whitespace().map(String::from).collect(),
            made_by: (!made_by.trim().is_empty()).then(|| made_by.trim().to_string()),
            export_format,
            file_name,
            clips,
            vrm_licence,
        })
    }

    /// The profile's frame size and texture (what `profile = ...` in the file would give).
    pub fn with_profile(mut self, profile: Profile) -> Config {
        self.profile = profile;
        (self.resolution, self.texture_size) = match (profile, self.oak) {
            (Profile::Booth, _) => (None, 1024),
            (Profile::Small, false) => (Some((640, 360)), 256),
            (Profile::Small, true) => (Some((960, 540)), 256),
        };
        self
    }

    /// The geometry stage this booth runs: the file's setting, else "booth" for the booth profile and "off" for
    /// the small one (the stage's ~30 s per guest would dominate the tests and the soak).
    pub fn geometry(&self) -> Geometry {
        self.geometry_setting.unwrap_or(match self.profile {
            Profile::Booth => Geometry::Booth,
            Profile::Small => Geometry::Off,
        })
    }

    /// A configuration with every path under one folder (the automatic guest's sandbox, tests).
    pub fn sandboxed(mut self, dir: &Path) -> Config {
        self.spool = dir.join("spool");
        self.journal = dir.join("journal.sqlite");
        self.usb_folder = Some(dir.join("stick"));
        self.socket = dir.join(super::api::SANDBOX_SOCKET);
        self
    }
}

fn header_line(source: &str, section: &str) -> usize {
    source
        .lines()
        .position(|l| l.trim().trim_start_matches('[').trim_end_matches(']').trim() == section)
        .map_or(0, |n| n + 1)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_parse_and_bad_values_name_key_and_line() {
        let c = Config::default();
        assert_eq!(c.timeouts.consent, Duration::from_secs(60));
        assert_eq!((c.texture_size, c.resolution), (1024, None));
        let small = Config::parse("[reconstruction]\nprofile = \"small\"\n", Path::new("k.toml")).unwrap();
        assert_eq!((small.texture_size, small.resolution), (256, Some((640, 360))));
        let e = Config::parse("[timeouts]\n\nconsent = -1\n", Path::new("k.toml")).unwrap_err();
        assert!(e.starts_with("k.toml:3: `timeouts.consent`"), "{e}");
        let e = Config::parse("[usb]\nfolde = \"/x\"\n", Path::new("k.toml")).unwrap_err();
        assert!(e.contains("k.toml:2: unknown key `usb.folde`"), "{e}");
        let e = Config::parse("[camera]\nmodel = 3\n", Path::new("k.toml")).unwrap_err();
        assert!(e.contains("k.toml:2: `camera.model`: expected a string, found integer"), "{e}");
        let e = Config::parse("[camera\n", Path::new("k.toml")).unwrap_err();
        assert!(e.starts_with("k.toml: "), "{e}");
        let e = Config::parse("[cameras]\nx = 1\n", Path::new("k.toml")).unwrap_err();
        assert!(e.contains("k.toml:1: unknown section `[cameras]`"), "{e}");
    }

    #[test]
    fn the_socket_is_where_the_api_crate_says_front_ends_look_and_power_off_is_off_by_default() {
        let c = Config::default();
        assert_eq!(c.socket, Path::new(super::super::api::DEFAULT_SOCKET));
        assert_eq!(
            c.sandboxed(Path::new("/tmp/x")).socket,
            Path::new("/tmp/x").join(super::super::api::SANDBOX_SOCKET)
        );
        assert!(Config::default().power_off_command.is_empty());
        let c = Config::parse("[api]\npower_off_command = \"systemctl  poweroff\"\n", Path::new("k.toml")).unwrap();
        assert_eq!(c.power_off_command, ["systemctl", "poweroff"]);
    }

    #[test]
    fn guidance_bundles_are_paths_beside_the_config_and_the_parser_comes_with_the_vqa_and_a_diffusion_bundle() {
        assert_eq!(Config::default().guidance, crate::reconstruct::GuidanceBundles::default());
        let c = Config::parse("[reconstruction]\ndiffusion = \"sd\"\n", Path::new("/etc/lifelike/k.toml")).unwrap();
        assert_eq!(c.guidance.diffusion.as_deref(), Some(Path::new("/etc/lifelike/sd")));
        let e =
            Config::parse("[reconstruction]\ndiffusion = \"sd\"\n\nparser = \"p\"\n", Path::new("k.toml")).unwrap_err();
        assert!(e.contains("`reconstruction.vqa`") && e.contains("both or neither"), "{e}");
        let e = Config::parse("[reconstruction]\nparser = \"p\"\nvqa = \"v\"\n", Path::new("k.toml")).unwrap_err();
        assert!(e.contains("`reconstruction.diffusion`"), "{e}");
    }

    #[test]
    fn export_clips_default_to_every_standard_clip_and_unknown_or_repeated_names_name_key_and_line() {
        assert_eq!(Config::default().clips, STANDARD_CLIPS.map(String::from));
        let c = Config::parse("[export]\nclips = [\"wave\", \"idle\"]\n", Path::new("k.toml")).unwrap();
        assert_eq!(c.clips, ["wave", "idle"]);
        assert!(Config::parse("[export]\nclips = []\n", Path::new("k.toml")).unwrap().clips.is_empty());
        for bad in ["[\"dance\"]", "[\"wave\", \"wave\"]", "[1]", "\"wave\""] {
            let e = Config::parse(&format!("[export]\n\nclips = {bad}\n"), Path::new("k.toml")).unwrap_err();
            assert!(e.starts_with("k.toml:3: `export.clips`"), "{bad}: {e}");
        }
    }

    #[test]
    fn export_options_have_documented_defaults_and_bad_values_name_key_and_line() {
        let c = Config::default();
        assert_eq!((c.export_format, c.file_name.as_str()), (Format::Glb, "lifelike-avatar-{session}"));
        assert_eq!(c.vrm_licence, VrmLicence::default());
        let c = Config::parse(
            "[reconstruction]\ntexture_size = 2048\n[export]\nformat = \"vrm\"\nfile_name = \"party.{session}\"\n\
             vrm_avatar_permission = \"everyone\"\nvrm_allow_redistribution = true\n",
            Path::new("k.toml"),
        )
        .unwrap();
        assert_eq!((c.texture_size, c.export_format, c.file_name.as_str()), (2048, Format::Vrm, "party.{session}"));
        assert_eq!((c.vrm_licence.avatar_permission.as_str(), c.vrm_licence.allow_redistribution), ("everyone", true));
        assert_eq!(
            Config::parse("[export]\nformat = \"both\"\n", Path::new("k.toml")).unwrap().export_format,
            Format::Both
        );
        let e = Config::parse("[export]\nformat = \"fbx\"\n", Path::new("k.toml")).unwrap_err();
        assert!(e.starts_with("k.toml:2: `export.format`: \"fbx\""), "{e}");
        for bad in ["avatar", "../{session}", "a b {session}", ".{session}"] {
            let e = Config::parse(&format!("[export]\nfile_name = \"{bad}\"\n"), Path::new("k.toml")).unwrap_err();
            assert!(e.starts_with("k.toml:2: `export.file_name`"), "{bad}: {e}");
        }
        let e = Config::parse("[export]\nvrm_modification = \"sure\"\n", Path::new("k.toml")).unwrap_err();
        assert!(e.starts_with("k.toml:2: `export.vrm_modification`: \"sure\" is not one of prohibited"), "{e}");
        let e = Config::parse("[export]\nvrm_commercial_usage = 3\n", Path::new("k.toml")).unwrap_err();
        assert!(e.contains("k.toml:2: `export.vrm_commercial_usage`: expected a string"), "{e}");
    }

    #[test]
    fn real_cameras_are_configured_and_checked() {
        let c = Config::default();
        assert_eq!((c.camera, c.real_camera.device.clone()), (CameraSource::Sim, PathBuf::from("/dev/video0")));
        let text = "[camera]\nsource = \"v4l2\"\ndevice = \"/dev/v4l/by-id/usb-cam\"\nformat = \"yuyv\"\nhfov = 78\n";
        let c = Config::parse(text, Path::new("/etc/k.toml")).unwrap();
        assert_eq!(
            (c.camera, c.real_camera.format, c.real_camera.hfov_degrees),
            (CameraSource::V4l2, CameraFormat::Yuyv, 78.0)
        );
        assert_eq!(c.real_camera.device, PathBuf::from("/dev/v4l/by-id/usb-cam"));
        let c = Config::parse("[camera]\nsource = \"depthai\"\nsimulate = true\n", Path::new("k.toml")).unwrap();
        assert!(c.camera == CameraSource::DepthAi && c.real_camera.simulate && c.real_camera.sidecar_python.is_none());
        let e = Config::parse("[camera]\nsource = \"gige\"\n", Path::new("k.toml")).unwrap_err();
        assert!(e.starts_with("k.toml:2: `camera.source`: \"gige\""), "{e}");
        let e = Config::parse("[camera]\nformat = \"h264\"\n", Path::new("k.toml")).unwrap_err();
        assert!(e.starts_with("k.toml:2: `camera.format`"), "{e}");
        let e = Config::parse("[camera]\n\nheight = 12.0\n", Path::new("k.toml")).unwrap_err();
        assert!(e.starts_with("k.toml:3: `camera.height`: expected 0.2..=3"), "{e}");
    }

    #[test]
    fn geometry_follows_the_profile_unless_set_and_the_controller_is_checked() {
        assert_eq!(Config::default().geometry(), Geometry::Booth);
        assert_eq!(Config::default().with_profile(Profile::Small).geometry(), Geometry::Off);
        let small = Config::parse("[reconstruction]\nprofile = \"small\"\n", Path::new("k.toml")).unwrap();
        assert_eq!(small.geometry(), Geometry::Off);
        let set = Config::parse("[reconstruction]\ngeometry = \"ci\"\n", Path::new("k.toml")).unwrap();
        assert_eq!(set.clone().with_profile(Profile::Small).geometry(), Geometry::Ci);
        // The printed defaults set every key, geometry included: a copy of them keeps "booth" on any profile.
        let copied = Config::parse(DEFAULTS, Path::new("k.toml")).unwrap().with_profile(Profile::Small);
        assert_eq!(copied.geometry(), Geometry::Booth);
        let e = Config::parse("[reconstruction]\ngeometry = \"paper2\"\n", Path::new("k.toml")).unwrap_err();
        assert!(e.starts_with("k.toml:2: `reconstruction.geometry`: \"paper2\""), "{e}");
        assert_eq!(Config::default().controller, ControllerKind::None);
        let c = Config::parse("[controller]\nkind = \"simulated\"\npoll_ms = 10\n", Path::new("k.toml")).unwrap();
        assert_eq!((c.controller, c.controller_poll), (ControllerKind::Simulated, Duration::from_millis(10)));
        let e = Config::parse("[controller]\nkind = \"usb\"\n", Path::new("k.toml")).unwrap_err();
        assert!(e.starts_with("k.toml:2: `controller.kind`"), "{e}");
        let e = Config::parse("[controller]\n\npoll_ms = 100\n", Path::new("k.toml")).unwrap_err();
        assert!(e.starts_with("k.toml:3: `controller.poll_ms`: 100 is outside 10..=50"), "{e}");
    }
}
