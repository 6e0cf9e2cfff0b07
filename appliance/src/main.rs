//! `lifelike`: the booth's command.
//! - `lifelike demo`: a simulated booth session on embedded defaults.
//! - `lifelike reconstruct PHOTO --out AVATAR.glb`: the avatar from any photo of a person.

use lifelike_appliance::demo::{DemoOptions, run};
use lifelike_sim::CameraModel;
use std::process::ExitCode;

const USAGE: &str = "usage:
  lifelike demo [--seed N] [--out DIR] [--camera webcam|oak] [--texture-size N] [--render-size N]
                [--geometry booth|paper|ci|off]
  lifelike reconstruct PHOTO --out AVATAR.glb [--texture-size N] [--geometry booth|paper|ci|off]
  lifelike eval [--set ci|dev] [--subject FILE.glb|sim:SEED]... [--profile booth|small] [--camera webcam|oak]
                [--out DIR] [--geometry booth|paper|ci|off] [--no-depth] [--no-thickness]
  lifelike kiosk [--config FILE] [--camera sim] [--profile booth|small] [--auto-guests N] [--dir DIR] [--summary FILE]
  lifelike status [--config FILE | --socket PATH]
  lifelike config --defaults | --check FILE";

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let result = match args.first().map(String::as_str) {
        Some("demo") => parse_demo(&args[1..]).and_then(|o| run(&o)).map(|report| report.to_string()),
        Some("eval") => parse_eval(&args[1..]).and_then(|o| lifelike_appliance::eval::run(&o)).map(|run| {
            format!(
                "{}\nresults: {} and {}; peak RSS {:.0} MB, {:.1} s",
                run.table,
                run.json.display(),
                run.markdown.display(),
                run.peak_rss_mb,
                run.total_s
            )
        }),
        Some("reconstruct") => parse_reconstruct(&args[1..])
            .and_then(|(photo, out, size, geometry)| {
                lifelike_appliance::reconstruct::run(&photo, &out, size, geometry.as_ref())
            }),
        Some(cmd @ ("kiosk" | "status" | "config")) => lifelike_appliance::kiosk::cli::main(cmd, &args[1..], USAGE),
        _ => {
            eprintln!("{USAGE}");
            return ExitCode::from(2);
        }
    };
    match result {
        Ok(report) => {
            println!("{}", report.trim_end());
            ExitCode::SUCCESS
        }
        Err(message) => {
            eprintln!("lifelike: {message}");
            ExitCode::FAILURE
        }
    }
}

fn number(flag: &str, value: Option<&String>) -> Result<u64, String> {
    let v = value.ok_or_else(|| format!("{flag} needs a value\n{USAGE}"))?;
    v.parse::<u64>().map_err(|_| format!("{flag}: `{v}` is not a number"))
}

fn parse_demo(args: &[String]) -> Result<DemoOptions, String> {
    let mut options = DemoOptions::default();
    let mut it = args.iter();
    while let Some(flag) = it.next() {
        match flag.as_str() {
            "--seed" => options.seed = number(flag, it.next())?,
            "--out" => options.out_dir = it.next().ok_or_else(|| format!("--out needs a value\n{USAGE}"))?.into(),
            "--camera" => {
                options.camera = match it.next().map(String::as_str) {
                    Some("webcam") => CameraModel::Webcam720p,
                    Some("oak") => CameraModel::OakD1080p,
                    other => return Err(format!("--camera: {other:?}; expected webcam or oak")),
                }
            }
            "--texture-size" => options.texture_size = number(flag, it.next())?.clamp(16, 8192) as u32,
            "--render-size" => options.render_size = number(flag, it.next())?.clamp(16, 4096) as u32,
            "--geometry" => options.geometry = geometry_profile(it.next())?,
            other => return Err(format!("unknown option {other}\n{USAGE}")),
        }
    }
    Ok(options)
}

fn geometry_profile(value: Option<&String>) -> Result<Option<lifelike_core::geometry::GeometryProfile>, String> {
    match value.map(String::as_str) {
        Some("off") => Ok(None),
        Some(name) => lifelike_core::geometry::GeometryProfile::named(name)
            .map(Some)
            .ok_or_else(|| format!("--geometry {name}: expected booth, paper, ci or off")),
        None => Err(format!("--geometry needs a value\n{USAGE}")),
    }
}

type ReconstructArgs = (std::path::PathBuf, std::path::PathBuf, u32, Option<lifelike_core::geometry::GeometryProfile>);

fn parse_reconstruct(args: &[String]) -> Result<ReconstructArgs, String> {
    let (mut photo, mut out, mut size) = (None, None, 1024u32);
    let mut geometry = lifelike_core::geometry::GeometryProfile::named("booth");
    let mut it = args.iter();
    while let Some(arg) = it.next() {
        match arg.as_str() {
            "--out" => out = it.next().cloned(),
            "--texture-size" => size = number(arg, it.next())?.clamp(16, 8192) as u32,
            "--geometry" => geometry = geometry_profile(it.next())?,
            flag if flag.starts_with("--") => return Err(format!("unknown option {flag}\n{USAGE}")),
            path => photo = Some(path.to_string()),
        }
    }
    match (photo, out) {
        (Some(p), Some(o)) => Ok((p.into(), o.into(), size, geometry)),
        _ => Err(format!("reconstruct needs a photo and --out\n{USAGE}")),
    }
}

fn parse_eval(args: &[String]) -> Result<lifelike_appliance::eval::EvalOptions, String> {
    use lifelike_appliance::eval::{EvalOptions, Profile, SubjectSpec, subject_set};
    let (mut set, mut files) = (None, Vec::new());
    let mut options = EvalOptions {
        subjects: Vec::new(),
        profile: Profile::Booth,
        camera: CameraModel::Webcam720p,
        out_dir: "out/eval".into(),
        label: String::new(),
        geometry: None,
        signals: lifelike_core::geometry::Signals::default(),
    };
    let mut geometry: Option<String> = None;
    let mut out = None;
    let mut it = args.iter();
    while let Some(flag) = it.next() {
        let mut value = || it.next().cloned().ok_or_else(|| format!("{flag} needs a value\n{USAGE}"));
        match flag.as_str() {
            "--set" => set = Some(value()?),
            "--subject" => {
                let v = value()?;
                files.push(match v.strip_prefix("sim:").map(str::parse::<u64>) {
                    Some(Ok(seed)) => SubjectSpec::Sim(seed),
                    Some(Err(_)) => return Err(format!("--subject {v}: expected sim:SEED or a glTF file")),
                    None => SubjectSpec::File(v.into()),
                })
            }
            "--profile" => {
                options.profile = match value()?.as_str() {
                    "booth" => Profile::Booth,
                    "small" => Profile::Small,
                    other => return Err(format!("--profile {other}: expected booth or small")),
                }
            }
            "--camera" => {
                options.camera = match value()?.as_str() {
                    "webcam" => CameraModel::Webcam720p,
                    "oak" => CameraModel::OakD1080p,
                    other => return Err(format!("--camera {other}: expected webcam or oak")),
                }
            }
            "--out" => out = Some(value()?),
            "--geometry" => geometry = Some(value()?),
            "--no-depth" => options.signals.depth = false,
            "--no-thickness" => options.signals.prior_thickness = false,
            other => return Err(format!("unknown option {other}\n{USAGE}")),
        }
    }
    options.geometry = match geometry.as_deref() {
        None if options.profile == Profile::Small => lifelike_core::geometry::GeometryProfile::named("ci"),
        None => lifelike_core::geometry::GeometryProfile::named("booth"),
        Some("off") => None,
        Some(name) => Some(
            lifelike_core::geometry::GeometryProfile::named(name)
                .ok_or_else(|| format!("--geometry {name}: expected booth, paper, ci or off"))?,
        ),
    };
    let set = set.unwrap_or_else(|| if files.is_empty() { "dev".into() } else { "files".into() });
    if set != "files" {
        options.subjects = subject_set(&set).ok_or_else(|| format!("--set {set}: expected ci or dev"))?;
    }
    options.subjects.extend(files);
    options.label = set.clone();
    options.out_dir =
        out.map(Into::into).unwrap_or_else(|| format!("out/eval/{set}-{}", options.profile.name()).into());
    Ok(options)
}
