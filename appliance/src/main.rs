//! `lifelike`: the booth's command.
//! - `lifelike demo`: a simulated booth session on embedded defaults.
//! - `lifelike reconstruct PHOTO --out AVATAR.glb`: the avatar from any photo of a person.
//! - `lifelike check-bundle DIR...`: verify and load model bundles as a booth would.
//!
//! `lifelike COMMAND --help` describes each command.

use lifelike_appliance::demo::{DemoOptions, run};
use lifelike_core::texture::TextureProfile;
use lifelike_sim::CameraModel;
use std::ffi::OsString;
use std::process::ExitCode;

const USAGE: &str = "usage:
  lifelike demo [--seed N] [--out DIR] [--camera webcam|oak] [--texture-size N] [--render-size N]
                [--geometry booth|paper|ci|off]
  lifelike reconstruct PHOTO --out AVATAR.glb [--texture-size N] [--profile booth|paper|ci]
                [--geometry booth|paper|ci|off] [--texture booth|paper|ci|direct|off]
                [--min-height M] [--max-height M] [--diffusion DIR [--parser DIR --vqa DIR]]
  lifelike check-bundle DIR...   verify and load model bundles (diffusion, parser, VQA) as a booth would
  lifelike eval [--set ci|dev] [--subject FILE.glb|sim:SEED[:GARMENT]]... [--profile booth|small] [--camera webcam|oak]
                [--out DIR] [--geometry booth|paper|ci|off] [--no-depth] [--no-thickness] [--gap] [--no-hanging] [--no-face]
                [--texture booth|direct|paper|ci|off] [--light known|estimated|none] [--diffusion DIR] [--seeds N]
  lifelike eval --photos DIR [--out DIR] [--geometry booth|paper|ci|off] [--backend auto|cpu|wgpu]
  lifelike kiosk [--config FILE] [--camera sim|v4l2|depthai] [--profile booth|small] [--auto-guests N] [--dir DIR]
                [--summary FILE] [--geometry booth|ci|off] [--controller none|hid|simulated]
  lifelike status [--config FILE | --socket PATH]
  lifelike config --defaults | --check FILE";

fn main() -> ExitCode {
    // Paths stay OsStrings (a file name need not be UTF-8); the other commands read their flags as text.
    let raw: Vec<OsString> = std::env::args_os().skip(1).collect();
    let args: Vec<String> = raw.iter().map(|a| a.to_string_lossy().into_owned()).collect();
    if let Some(help) = help_text(&args) {
        println!("{help}");
        return ExitCode::SUCCESS;
    }
    let result = match args.first().map(String::as_str) {
        Some("demo") => parse_demo(&args[1..]).and_then(|o| run(&o)).map(|report| report.to_string()),
        Some("eval") if args.iter().any(|a| a == "--photos") => {
            parse_photos(&raw[1..]).and_then(|(dir, out, options)| {
                let sheet = lifelike_appliance::eval::photos::run_photos(&dir, &out, &options)?;
                let refused = sheet.rows.iter().filter(|r| r.outcome.is_err()).count();
                Ok(format!(
                    "{} photos, {} avatars, {refused} refused or failed; contact sheet {}, index {}",
                    sheet.rows.len(),
                    sheet.rows.len() - refused,
                    sheet.sheet.display(),
                    sheet.index.display()
                ))
            })
        }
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
        Some("reconstruct") => match lifelike_appliance::reconstruct::parse_args(&raw[1..]) {
            Ok(lifelike_appliance::reconstruct::Invocation::Help(text)) => Ok(text),
            Ok(lifelike_appliance::reconstruct::Invocation::Run { photo, out, options }) => {
                lifelike_appliance::reconstruct::run_with(&photo, &out, &options)
            }
            Err(e) => Err(e),
        },
        Some("check-bundle") if args.len() > 1 => raw[1..]
            .iter()
            .map(|dir| {
                let dir = std::path::Path::new(dir);
                lifelike_core::guidance::bundle::check(dir)
                    .map(|c| format!("{}: {c}", dir.display()))
                    .map_err(|e| e.to_string())
            })
            .collect::<Result<Vec<_>, _>>()
            .map(|lines| lines.join("\n")),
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
            "--backend" => options.backend = backend_choice(it.next())?,
            other => return Err(format!("unknown option {other}\n{USAGE}")),
        }
    }
    Ok(options)
}

fn backend_choice(value: Option<&String>) -> Result<lifelike_core::geometry::backend::BackendChoice, String> {
    let v = value.ok_or_else(|| format!("--backend needs a value\n{USAGE}"))?;
    lifelike_core::geometry::backend::BackendChoice::named(v)
        .ok_or_else(|| format!("--backend {v}: expected auto, cpu or wgpu"))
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

const DEMO_HELP: &str = "lifelike demo: a simulated booth session on embedded defaults, scored against the truth

  --seed N                  the guest's seed (default 7)
  --out DIR                 where the session's files go (default out/demo)
  --camera webcam|oak       1280x720 webcam or 1920x1080 OAK-D-like camera with depth (default webcam)
  --texture-size N          avatar texture size in pixels
  --render-size N           turntable render size in pixels
  --geometry booth|paper|ci|off   the geometry stage's profile (off: the fitted body)
  --backend auto|cpu|wgpu   where the geometry stage's steps run (auto: a hardware GPU if present, never a
                            software adapter; default auto)";

const EVAL_HELP: &str = "lifelike eval: the evaluation bench (subjects photographed in the simulated booth, scored)

  --photos DIR              real photos instead (no ground truth, so no scores): each through `lifelike
                            reconstruct`, with what intake saw (mask, landmarks), the avatar's turntable and its
                            height, on one contact sheet (sheet.png) and an HTML index (default out: out/eval/photos);
                            takes --out, --geometry and --backend
  --set ci|dev              a seeded set of guests (default dev)
  --subject FILE.glb|sim:SEED[:GARMENT]   a glTF/GLB file or a simulated guest (repeatable)
  --profile booth|small     full-resolution frames or quarter-size ones (default booth)
  --camera webcam|oak       the booth camera (default webcam)
  --out DIR                 the run folder (default out/eval/SET-PROFILE)
  --seeds N                 photograph every subject in N booths (backdrop, camera placement, light, noise; the
                            first is the subject's own), with means and standard deviations (1-20, default 1)
  --geometry booth|paper|ci|off   the geometry stage's profile
  --backend auto|cpu|wgpu         where the geometry stage's steps run (default auto: a hardware GPU, else cpu)
  --no-depth, --no-thickness      switch a signal of the geometry stage off
  --gap                           switch the prior's gap hull on
  --no-hanging                    switch the prior's hanging garment (skirt, dress, long coat) off
  --no-face                       keep the stage's own face (not the fitted body's)
  --texture booth|direct|paper|ci|off   the texture stage's profile (off: the body's projected texture;
                                  direct: no Ψ_c, the de-lit photo and the continuation baked as they are)
  --light known|estimated|none    de-light with the simulated booth's light (default), one estimated from the
                                  photo, or not at all
  --diffusion DIR                 a diffusion model bundle: TeCH's score distillation (\"a sks person\") in the
                                  stages whose profile weights it (texture: booth, ci, paper; geometry: paper);
                                  SDS steps and time per step per subject";

/// `--help` / `-h` for `demo` and `eval` (`reconstruct` parses its own), `lifelike help` and `lifelike --help`.
fn help_text(args: &[String]) -> Option<String> {
    let wants = |rest: &[String]| rest.iter().any(|a| a == "--help" || a == "-h");
    match args.first().map(String::as_str) {
        Some("--help" | "-h" | "help") => Some(USAGE.to_string()),
        Some("demo") if wants(&args[1..]) => Some(DEMO_HELP.to_string()),
        Some("eval") if wants(&args[1..]) => Some(EVAL_HELP.to_string()),
        _ => None,
    }
}

/// `lifelike eval --photos DIR [--out DIR] [--geometry P] [--backend B]` (paths kept as OsStrings).
fn parse_photos(
    args: &[OsString],
) -> Result<(std::path::PathBuf, std::path::PathBuf, lifelike_appliance::reconstruct::ReconstructOptions), String> {
    use lifelike_appliance::reconstruct::{GuidanceBundles, IntakeConfig, ReconstructOptions};
    let (mut dir, mut out) = (None, None);
    let mut options = ReconstructOptions {
        texture_size: 1024,
        geometry: lifelike_core::geometry::GeometryProfile::named("booth"),
        texture: lifelike_core::texture::TextureProfile::named("booth"),
        intake: IntakeConfig::default(),
        format: lifelike_core::export::Format::Glb,
        guidance: GuidanceBundles::default(),
        backend: Default::default(),
        show_progress: false,
    };
    let mut it = args.iter();
    while let Some(flag) = it.next() {
        let flag = flag.to_string_lossy();
        let mut value = || it.next().cloned().ok_or_else(|| format!("{flag} needs a value\n{USAGE}"));
        match flag.as_ref() {
            "--photos" => dir = Some(std::path::PathBuf::from(value()?)),
            "--out" => out = Some(std::path::PathBuf::from(value()?)),
            "--geometry" => {
                let name = value()?.to_string_lossy().into_owned();
                options.geometry = match name.as_str() {
                    "off" => None,
                    _ => Some(
                        lifelike_core::geometry::GeometryProfile::named(&name)
                            .ok_or_else(|| format!("--geometry {name}: expected booth, paper, ci or off"))?,
                    ),
                }
            }
            "--backend" => options.backend = backend_choice(Some(&value()?.to_string_lossy().into_owned()))?,
            other => {
                return Err(format!("eval --photos: unknown option {other} (it takes --out, --geometry, --backend)"));
            }
        }
    }
    let dir = dir.ok_or("--photos needs a folder")?;
    Ok((dir, out.unwrap_or_else(|| "out/eval/photos".into()), options))
}

fn parse_eval(args: &[String]) -> Result<lifelike_appliance::eval::EvalOptions, String> {
    use lifelike_appliance::eval::{EvalOptions, LightingChoice, Profile, SubjectSpec, subject_set};
    let (mut set, mut files) = (None, Vec::new());
    let mut options = EvalOptions {
        subjects: Vec::new(),
        profile: Profile::Booth,
        camera: CameraModel::Webcam720p,
        out_dir: "out/eval".into(),
        label: String::new(),
        geometry: None,
        signals: lifelike_core::geometry::Signals::default(),
        texture: None,
        lighting: LightingChoice::Known,
        diffusion: None,
        backend: Default::default(),
        seeds: 1,
    };
    let mut geometry: Option<String> = None;
    let mut no_face = false;
    let mut texture: Option<String> = None;
    let mut out = None;
    let mut it = args.iter();
    while let Some(flag) = it.next() {
        let mut value = || it.next().cloned().ok_or_else(|| format!("{flag} needs a value\n{USAGE}"));
        match flag.as_str() {
            "--set" => set = Some(value()?),
            "--subject" => {
                let v = value()?;
                files.push(match v.strip_prefix("sim:") {
                    Some(rest) => {
                        let (seed, kind) = rest.split_once(':').map_or((rest, None), |(s, k)| (s, Some(k)));
                        let bad = || format!("--subject {v}: expected sim:SEED[:GARMENT] or a glTF file");
                        let seed = seed.parse::<u64>().map_err(|_| bad())?;
                        match kind.map(lifelike_sim::Wardrobe::from_name) {
                            None => SubjectSpec::Sim(seed),
                            Some(Some(w)) => SubjectSpec::SimWearing(seed, w),
                            Some(None) => return Err(bad()),
                        }
                    }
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
            "--seeds" => {
                let v = value()?;
                options.seeds = v
                    .parse::<usize>()
                    .ok()
                    .filter(|n| (1..=20).contains(n))
                    .ok_or_else(|| format!("--seeds {v}: expected a number of booths from 1 to 20"))?;
            }
            "--geometry" => geometry = Some(value()?),
            "--no-depth" => options.signals.depth = false,
            "--no-thickness" => options.signals.prior_thickness = false,
            "--gap" => options.signals.gap_hull = true,
            "--no-hanging" => options.signals.hanging_garment = false,
            "--no-face" => no_face = true,
            "--texture" => texture = Some(value()?),
            "--diffusion" => options.diffusion = Some(value()?.into()),
            "--backend" => options.backend = backend_choice(Some(&value()?))?,
            "--light" => {
                options.lighting = match value()?.as_str() {
                    "known" => LightingChoice::Known,
                    "estimated" => LightingChoice::Estimated,
                    "none" => LightingChoice::AsIs,
                    other => return Err(format!("--light {other}: expected known, estimated or none")),
                }
            }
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
    if no_face && let Some(g) = options.geometry.as_mut() {
        g.face_from_body = false;
    }
    options.texture = match texture.as_deref() {
        None if options.profile == Profile::Small => TextureProfile::named("ci"),
        None => TextureProfile::named("booth"),
        Some("off") => None,
        Some(name) => Some(
            TextureProfile::named(name).ok_or_else(|| format!("--texture {name}: expected booth, paper, ci or off"))?,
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
