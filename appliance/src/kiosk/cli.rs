//! The command lines of `lifelike kiosk`, `lifelike status` and `lifelike config`.

use super::api::{Body, Command};
use super::config::{CameraSource, Config, ControllerKind, DEFAULTS, Geometry, Profile};
use super::{KioskOptions, guest::Client};
use std::path::PathBuf;
use std::time::Duration;

pub fn main(command: &str, args: &[String], usage: &str) -> Result<String, String> {
    let mut it = args.iter();
    let mut config_file = None;
    let (mut camera, mut profile, mut auto_guests, mut dir, mut summary, mut socket) =
        (None, None, None, None, None, None);
    let (mut defaults, mut check) = (false, None);
    let (mut geometry, mut controller) = (None, None);
    while let Some(flag) = it.next() {
        let mut value = || it.next().cloned().ok_or_else(|| format!("{flag} needs a value\n{usage}"));
        match (command, flag.as_str()) {
            ("kiosk" | "status", "--config") => config_file = Some(PathBuf::from(value()?)),
            ("kiosk", "--camera") => camera = Some(value()?),
            ("kiosk", "--profile") => profile = Some(value()?),
            ("kiosk", "--geometry") => geometry = Some(value()?),
            ("kiosk", "--controller") => controller = Some(value()?),
            ("kiosk", "--auto-guests") => {
                let v = value()?;
                auto_guests = Some(v.parse::<u64>().map_err(|_| format!("--auto-guests: `{v}` is not a number"))?)
            }
            ("kiosk", "--dir") => dir = Some(PathBuf::from(value()?)),
            ("kiosk", "--summary") => summary = Some(PathBuf::from(value()?)),
            ("status", "--socket") => socket = Some(PathBuf::from(value()?)),
            ("config", "--defaults") => defaults = true,
            ("config", "--check") => check = Some(PathBuf::from(value()?)),
            (_, other) => return Err(format!("unknown option {other} for `lifelike {command}`\n{usage}")),
        }
    }
    let load = |file: &Option<PathBuf>| file.as_deref().map(Config::load).unwrap_or_else(|| Ok(Config::default()));
    match command {
        "config" if defaults => Ok(DEFAULTS.to_string()),
        "config" => match check {
            Some(file) => Config::load(&file).map(|_| format!("{}: valid", file.display())),
            None => Err(format!("config needs --defaults or --check FILE\n{usage}")),
        },
        "status" => {
            let socket = match socket {
                Some(s) => s,
                None => load(&config_file)?.socket,
            };
            let mut client = Client::connect(&socket)?;
            match client.command(Command::Status, Duration::from_secs(5))? {
                Some(Body::Status { status, .. }) => Ok(serde_json::to_string_pretty(&status).expect("JSON")),
                _ => Err("the daemon sent no status".into()),
            }
        }
        _ => {
            let mut config = load(&config_file)?;
            // The flag overrides the config's `[camera] source`; the device's own keys stay in the config.
            match camera.as_deref() {
                None => {}
                Some("sim") => config.camera = CameraSource::Sim,
                Some("v4l2") => config.camera = CameraSource::V4l2,
                Some("depthai") => config.camera = CameraSource::DepthAi,
                Some(other) => return Err(format!("--camera {other}: expected sim, v4l2 or depthai")),
            }
            match profile.as_deref() {
                None => {}
                Some("small") => config = config.with_profile(Profile::Small),
                Some("booth") => config = config.with_profile(Profile::Booth),
                Some(other) => return Err(format!("--profile {other}: expected booth or small")),
            }
            if let Some(g) = geometry {
                let g = Geometry::parse(&g).ok_or_else(|| format!("--geometry {g}: expected booth, ci or off"))?;
                config.geometry_setting = Some(g);
            }
            config.controller = match controller.as_deref() {
                None => config.controller,
                Some("none") => ControllerKind::None,
                Some("hid") => ControllerKind::Hid,
                Some("simulated") => ControllerKind::Simulated,
                Some(other) => return Err(format!("--controller {other}: expected none, hid or simulated")),
            };
            // The automatic guest runs in a sandbox folder unless told otherwise: its stick and spool are scratch.
            let dir = dir.or_else(|| auto_guests.map(|_| PathBuf::from("out/kiosk")));
            if let Some(d) = &dir {
                std::fs::create_dir_all(d.join("stick")).map_err(|e| format!("{}: {e}", d.display()))?;
                config = config.sandboxed(d);
            }
            let summary =
                summary.or_else(|| dir.as_ref().filter(|_| auto_guests.is_some()).map(|d| d.join("summary.json")));
            super::run(KioskOptions { config, auto_guests, summary, controller: None })
        }
    }
}
