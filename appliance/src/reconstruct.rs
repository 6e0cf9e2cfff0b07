//! `lifelike reconstruct photo.jpg --out avatar.glb`: the avatar from any photo of a person. There is no clean
//! plate (the person segmentation alone makes the mask) and no calibration: the camera is assumed to be a 60-degree
//! lens at chest height a few metres away, level, which is how people photograph each other.
//!
//! Intake refuses, early and with what to do, what the reconstruction cannot turn into a good avatar: an output
//! that would overwrite the photo or cannot be written, a damaged or oversize file, a photo on its side, a person
//! cut off by the frame or too small in it, and (after the fit) a body of implausible height.

use crate::storage::write_atomically;
use glam::{Vec2, Vec3};
use lifelike_core::body::BodyModel;
use lifelike_core::body_prior::BodyPriorInput;
use lifelike_core::camera::Camera;
use lifelike_core::export::Format;
use lifelike_core::export::glb::Rights;
use lifelike_core::export::vrm::VrmLicence;
use lifelike_core::geometry::GeometryProfile;
use lifelike_core::geometry::backend::BackendChoice;
use lifelike_core::guidance::bundle::{DiffusionBundle, ParserBundle, VqaBundle, describe_image};
use lifelike_core::guidance::prompt::SUBJECT_TOKEN;
use lifelike_core::guidance::sds::{Sds, SdsConfig};
use lifelike_core::person::PersonModels;
use lifelike_core::person::pose::{self, PersonDetection, PoseLandmarks, Roi};
use lifelike_core::pipeline::{StageOptions, reconstruct, reconstruct_guided};
use lifelike_core::progress::Stage;
use lifelike_core::texture::TextureProfile;
use std::ffi::{OsStr, OsString};
use std::io::Cursor;
use std::ops::RangeInclusive;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// The texture sizes the avatar can carry (square, pixels).
pub const TEXTURE_SIZE_RANGE: RangeInclusive<u32> = 16..=8192;
/// Fitted heights a booth accepts by default, metres: outside it the fit has gone wrong (or it is not a standing adult
/// or child), and an avatar of that size would be a surprise to its guest.
pub const DEFAULT_HEIGHT_RANGE_M: (f32, f32) = (1.2, 2.1);
/// The limits `--min-height` / `--max-height` may be set within.
pub const HEIGHT_LIMIT_RANGE_M: RangeInclusive<f32> = 0.3..=3.0;

/// Intake limits; [`IntakeConfig::default`] is the booth's.
#[derive(Clone, Debug, PartialEq)]
pub struct IntakeConfig {
    /// The decoded photo is scaled down so its long side is at most this: the person models see 224-256 px crops
    /// and a 1024^2 texture needs about 1500 px of person, so more pixels only cost time and memory.
    pub max_long_side: u32,
    /// Photos with more pixels than this (read from the header, before decoding) are refused.
    pub max_decoded_pixels: u64,
    /// Fitted heights outside this range (metres) are refused.
    pub height_range_m: (f32, f32),
    /// A person shorter than this in the (scaled) photo is refused as too small to reconstruct.
    pub min_person_px: f32,
}

impl Default for IntakeConfig {
    fn default() -> Self {
        IntakeConfig {
            max_long_side: 2048,
            // 64 MP: every phone's full-resolution photo; a 12000x12000 file (144 MP, 432 MB of pixels) is not.
            max_decoded_pixels: 64_000_000,
            height_range_m: DEFAULT_HEIGHT_RANGE_M,
            min_person_px: 200.0,
        }
    }
}

#[derive(Clone, Debug)]
pub struct ReconstructOptions {
    pub texture_size: u32,
    /// The geometry stage's profile (None: the body-prior avatar).
    pub geometry: Option<GeometryProfile>,
    /// The texture stage's profile on the clothed surface (None: the body's projected texture).
    pub texture: Option<TextureProfile>,
    pub intake: IntakeConfig,
    /// GLB, VRM 1.0 or both (the VRM beside `--out`, with the other extension).
    pub format: Format,
    /// Model bundles for TeCH's text guidance and score distillation (none by default).
    pub guidance: GuidanceBundles,
    /// Where the geometry stage's steps run.
    pub backend: BackendChoice,
    /// Each stage's progress on stderr (the command line: the paper profile runs for hours).
    pub show_progress: bool,
}

/// Bundle folders (see `lifelike_core::guidance::bundle`): a diffusion model switches L_SDS on in the stages whose
/// profile weights it; a parser and a VQA model together describe the guest for its prompt (without them the
/// prompt is "a sks person").
#[derive(Clone, Debug, Default, PartialEq)]
pub struct GuidanceBundles {
    pub diffusion: Option<PathBuf>,
    pub parser: Option<PathBuf>,
    pub vqa: Option<PathBuf>,
}

/// The files `--out` and `--format` ask for: `out` itself and, for both formats, `out` with the other extension.
pub fn output_files(out: &Path, format: Format) -> Vec<(PathBuf, Format)> {
    match format {
        Format::Glb | Format::Vrm => vec![(out.to_path_buf(), format)],
        Format::Both => {
            let is_vrm = out.extension().is_some_and(|e| e.eq_ignore_ascii_case("vrm"));
            let other = out.with_extension(if is_vrm { "glb" } else { "vrm" });
            let (glb, vrm) = if is_vrm { (other, out.to_path_buf()) } else { (out.to_path_buf(), other) };
            vec![(glb, Format::Glb), (vrm, Format::Vrm)]
        }
    }
}

/// A decoded photo and what intake did to it.
pub struct Photo {
    pub image: image::RgbImage,
    /// Size in the file, before orientation and scaling.
    pub file_size: (u32, u32),
    /// The EXIF orientation that was applied (None: the file had none or it was "normal").
    pub orientation: Option<image::metadata::Orientation>,
}

pub fn decode_photo(path: &Path) -> Result<image::RgbImage, String> {
    decode_photo_with(path, &IntakeConfig::default()).map(|p| p.image)
}

/// Reads, checks and decodes a JPEG or PNG: size refused from the header before any pixel is decoded, a JPEG whose
/// data stops early refused (not grey rows), EXIF orientation applied, then scaled to the pixel cap.
pub fn decode_photo_with(path: &Path, config: &IntakeConfig) -> Result<Photo, String> {
    let bytes = std::fs::read(path).map_err(|e| format!("cannot read {}: {e}", path.display()))?;
    let unreadable = |why: String| format!("{} is not a readable JPEG or PNG image: {why}", path.display());
    let reader = image::ImageReader::new(Cursor::new(&bytes[..]))
        .with_guessed_format()
        .map_err(|e| unreadable(e.to_string()))?;
    let format = reader.format();
    if !matches!(format, Some(image::ImageFormat::Jpeg | image::ImageFormat::Png)) {
        return Err(unreadable(format.map_or("unknown format".into(), |f| format!("{f:?} files are not accepted"))));
    }
    let (w, h) = reader.into_dimensions().map_err(|e| unreadable(e.to_string()))?;
    if w as u64 * h as u64 > config.max_decoded_pixels {
        return Err(format!(
            "{} is {w}x{h} pixels ({:.0} MP), more than the {:.0} MP this booth decodes: scale it down (a long side \
             of {} px is all the reconstruction uses)",
            path.display(),
            w as f64 * h as f64 / 1e6,
            config.max_decoded_pixels as f64 / 1e6,
            config.max_long_side
        ));
    }
    if format == Some(image::ImageFormat::Jpeg) && !jpeg_is_complete(&bytes) {
        // The decoder would fill the missing rows with grey and carry on: a half photo makes a wrong avatar.
        return Err(unreadable("the JPEG is truncated (no end-of-image marker)".into()));
    }
    let mut decoder = image::ImageReader::new(Cursor::new(&bytes[..]))
        .with_guessed_format()
        .map_err(|e| unreadable(e.to_string()))?
        .into_decoder()
        .map_err(|e| unreadable(e.to_string()))?;
    use image::ImageDecoder;
    let orientation = decoder.orientation().map_err(|e| unreadable(e.to_string()))?;
    let mut decoded = image::DynamicImage::from_decoder(decoder).map_err(|e| unreadable(e.to_string()))?;
    if format == Some(image::ImageFormat::Jpeg) && flat_filled_tail(&decoded.to_rgb8()) {
        // An end marker appended to a truncated file passes the marker check, and a damaged scan ends early: the
        // decoder then carries on decoding padding bits and repeats one block to the end.
        return Err(unreadable(
            "the JPEG data ends before its last rows (the file is truncated or damaged: they decode as one block repeated)"
                .into(),
        ));
    }
    decoded.apply_orientation(orientation);
    let mut rgb = decoded.to_rgb8();
    let long = rgb.width().max(rgb.height());
    if long > config.max_long_side {
        let s = config.max_long_side as f64 / long as f64;
        let (nw, nh) =
            (((rgb.width() as f64 * s).round() as u32).max(1), ((rgb.height() as f64 * s).round() as u32).max(1));
        rgb = image::imageops::resize(&rgb, nw, nh, image::imageops::FilterType::Triangle);
    }
    if rgb.width() < 64 || rgb.height() < 64 {
        return Err(format!(
            "{} is only {}x{} pixels: too small to find a person in",
            path.display(),
            rgb.width(),
            rgb.height()
        ));
    }
    let orientation = (orientation != image::metadata::Orientation::NoTransforms).then_some(orientation);
    Ok(Photo { image: rgb, file_size: (w, h), orientation })
}

/// Whether the bottom rows of a decoded JPEG repeat exactly every 16 pixels across the width (one MCU, or two
/// 8-px blocks), for at least 8 rows and 1/16 of the height: what the decoder makes of data that stops early (it
/// carries on decoding padding bits, and every block comes out the same). Camera noise never repeats exactly; flat
/// black or white rows (padding bars) are left out.
fn flat_filled_tail(rgb: &image::RgbImage) -> bool {
    let (w, h) = (rgb.width() as usize, rgb.height());
    if w < 64 {
        return false;
    }
    let rows = (h / 16).max(8).min(h);
    (h - rows..h).all(|y| {
        let row = &rgb.as_raw()[y as usize * w * 3..][..w * 3];
        // Away from the edges, where chroma upsampling sees the border.
        let inner = &row[16 * 3..(w - 16) * 3];
        let bar = inner.iter().all(|&v| v == 0) || inner.iter().all(|&v| v == 255);
        !bar && inner.len() > 16 * 3 && inner[..inner.len() - 16 * 3].iter().zip(&inner[16 * 3..]).all(|(a, b)| a == b)
    })
}

/// Whether a JPEG's entropy-coded data is followed by its end-of-image marker. Segments before the first scan
/// are skipped by their lengths (an EXIF thumbnail carries an end marker of its own); inside scan data a 0xFF byte
/// is always stuffed or a marker, so an 0xFFD9 there is the real end.
fn jpeg_is_complete(bytes: &[u8]) -> bool {
    let mut i = 2;
    while i + 4 <= bytes.len() {
        if bytes[i] != 0xFF {
            return false;
        }
        let marker = bytes[i + 1];
        if marker == 0xFF {
            i += 1; // fill byte
            continue;
        }
        let length = u16::from_be_bytes([bytes[i + 2], bytes[i + 3]]) as usize;
        if marker == 0xDA {
            return bytes[i + 2 + length.min(bytes.len() - i - 2)..].windows(2).any(|w| w == [0xFF, 0xD9]);
        }
        i += 2 + length;
    }
    false
}

/// The assumed camera for a photo without calibration.
pub fn assumed_camera(width: u32, height: u32) -> Camera {
    // 60 degrees across the image's width.
    let vfov = 2.0 * ((30.0f32).to_radians().tan() * height as f32 / width as f32).atan().to_degrees();
    Camera::look_at(Vec3::new(0.0, 1.0, 3.0), Vec3::new(0.0, 1.0, 0.0), Vec3::Y, width, height, vfov)
}

/// Checks the output path before any work: not the photo itself (also through links or `..`), not a folder, and
/// writable (a temporary file is made in its folder and removed). Creates the folder if needed and removes the
/// temporary files that killed earlier writes left there.
pub fn check_output(photo: &Path, out: &Path) -> Result<(), String> {
    let photo_real = std::fs::canonicalize(photo).map_err(|e| format!("cannot read {}: {e}", photo.display()))?;
    let name = out
        .file_name()
        .ok_or_else(|| format!("--out {}: give a file name for the avatar, such as avatar.glb", out.display()))?;
    let dir = out.parent().filter(|d| !d.as_os_str().is_empty()).unwrap_or(Path::new("."));
    if out.is_dir() {
        return Err(format!(
            "--out {} is a folder: give a file name for the avatar, such as avatar.glb",
            out.display()
        ));
    }
    std::fs::create_dir_all(dir)
        .map_err(|e| format!("--out {}: cannot create the folder {}: {e}", out.display(), dir.display()))?;
    let dir_real = std::fs::canonicalize(dir).map_err(|e| format!("--out {}: {e}", out.display()))?;
    let out_real = std::fs::canonicalize(out).unwrap_or_else(|_| dir_real.join(name));
    let same_file = || {
        use std::os::unix::fs::MetadataExt;
        match (std::fs::metadata(photo), std::fs::metadata(out)) {
            (Ok(a), Ok(b)) => a.dev() == b.dev() && a.ino() == b.ino(),
            _ => false,
        }
    };
    if out_real == photo_real || same_file() {
        return Err(format!(
            "--out {} is the photo itself: writing the avatar there would replace the photo; choose another name, \
             such as avatar.glb",
            out.display()
        ));
    }
    let probe = dir_real.join(format!(".{}.probe-{}", name.to_string_lossy(), std::process::id()));
    std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .open(&probe)
        .map_err(|e| format!("--out {}: cannot write in {}: {e}", out.display(), dir.display()))?;
    let _ = std::fs::remove_file(&probe);
    remove_stale_partials(&dir_real);
    Ok(())
}

/// Removes `.NAME.partial-PID` files (see `storage::write_atomically`) whose writing process is gone: a crash or
/// `kill -9` during a write leaves them, and nothing else ever would. Returns the removed paths.
pub fn remove_stale_partials(dir: &Path) -> Vec<PathBuf> {
    let Ok(entries) = std::fs::read_dir(dir) else { return Vec::new() };
    let mut removed = Vec::new();
    for entry in entries.flatten() {
        let name = entry.file_name();
        let Some(pid) = partial_pid(&name) else { continue };
        // A live process (this one included) may still be writing it: leave those.
        if pid == std::process::id() || Path::new(&format!("/proc/{pid}")).exists() {
            continue;
        }
        if entry.file_type().is_ok_and(|t| t.is_file()) && std::fs::remove_file(entry.path()).is_ok() {
            removed.push(entry.path());
        }
    }
    removed
}

/// The writer's PID of a `.NAME.partial-PID` file name.
fn partial_pid(name: &OsStr) -> Option<u32> {
    let name = name.to_str()?;
    let (stem, pid) = name.strip_prefix('.')?.rsplit_once(".partial-")?;
    (!stem.is_empty() && !pid.is_empty() && pid.bytes().all(|b| b.is_ascii_digit())).then(|| pid.parse().ok())?
}

/// `geometry`: the geometry stage's profile (None: the body-prior avatar).
pub fn run(photo: &Path, out: &Path, texture_size: u32, geometry: Option<&GeometryProfile>) -> Result<String, String> {
    run_with(
        photo,
        out,
        &ReconstructOptions {
            texture_size,
            geometry: geometry.cloned(),
            texture: Some(TextureProfile::booth()),
            intake: IntakeConfig::default(),
            format: Format::Glb,
            guidance: GuidanceBundles::default(),
            backend: BackendChoice::Auto,
            show_progress: false,
        },
    )
}

/// A diffusion bundle, and a parser and a VQA bundle to describe the guest with.
pub type LoadedBundles = (DiffusionBundle, Option<(ParserBundle, VqaBundle)>);

/// The bundles of `bundles`, loaded and verified (all or none), before any photo work; errors name the option.
pub fn load_bundles(bundles: &GuidanceBundles) -> Result<Option<LoadedBundles>, String> {
    load_bundles_named(bundles, ["--diffusion", "--parser", "--vqa"])
}

/// [`load_bundles`] with the names the errors give each bundle (options, config keys).
pub fn load_bundles_named(bundles: &GuidanceBundles, names: [&str; 3]) -> Result<Option<LoadedBundles>, String> {
    let Some(dir) = &bundles.diffusion else { return Ok(None) };
    let diffusion = DiffusionBundle::load(dir).map_err(|e| format!("{}: {e}", names[0]))?;
    let describe = match (&bundles.parser, &bundles.vqa) {
        (Some(p), Some(v)) => Some((
            ParserBundle::load(p).map_err(|e| format!("{}: {e}", names[1]))?,
            VqaBundle::load(v).map_err(|e| format!("{}: {e}", names[2]))?,
        )),
        _ => None,
    };
    Ok(Some((diffusion, describe)))
}

/// TeCH's prompt for the person in `photo` (section 3.1): the parser's garments and the VQA's answers, or
/// "a sks person" without them.
pub fn prompt_for(describe: Option<&(ParserBundle, VqaBundle)>, photo: &image::RgbImage) -> Result<String, String> {
    match describe {
        Some((parser, vqa)) => {
            let rgb: Vec<f32> = photo.as_raw().iter().map(|&b| b as f32 / 255.0).collect();
            let (w, h) = (photo.width() as usize, photo.height() as usize);
            Ok(describe_image(parser, vqa, &rgb, w, h, None, SUBJECT_TOKEN)
                .map_err(|e| format!("describing the person: {e}"))?
                .prompt)
        }
        None => Ok(format!("a {SUBJECT_TOKEN} person")),
    }
}

pub fn run_with(photo: &Path, out: &Path, options: &ReconstructOptions) -> Result<String, String> {
    let started = Instant::now();
    check_options(options)?;
    let outputs = output_files(out, options.format);
    for (file, _) in &outputs {
        check_output(photo, file)?;
    }
    let bundles = load_bundles(&options.guidance)?;
    let decoded = decode_photo_with(photo, &options.intake)?;
    let body = BodyModel::load_default().map_err(|e| format!("cannot load the body model: {e}"))?;
    let models = PersonModels::load_default().map_err(|e| format!("cannot load the person models: {e}"))?;
    let made = avatar_from_photo(&models, &body, photo, &decoded, options, bundles)?;
    let mut written = Vec::new();
    for (file, format) in &outputs {
        let rights = Rights::default();
        let bytes = match format {
            Format::Vrm => made.result.avatar.to_vrm_with("lifelike-avatar", &rights, &VrmLicence::default()),
            _ => made.result.avatar.to_glb_with("lifelike-avatar", &rights),
        }
        .map_err(|e| format!("{} export: {e}", if *format == Format::Vrm { "VRM" } else { "GLB" }))?;
        write_atomically(file, &bytes).map_err(|e| format!("cannot write {}: {e}", file.display()))?;
        written.push(format!("{} ({:.2} MB)", file.display(), bytes.len() as f64 / 1e6));
    }
    Ok(format!(
        "wrote {} in {:.1} s: {} avatar, {:.2} m tall; {:.0}% of the texture seen in the photo{}",
        written.join(" and "),
        started.elapsed().as_secs_f64(),
        made.result.kind,
        made.height_m,
        100.0 * made.result.prior.texture.seen_fraction,
        made.notes.iter().map(|n| format!("; {n}")).collect::<String>()
    ))
}

/// The avatar of one photo, and what intake saw on the way.
pub struct PhotoAvatar {
    pub result: lifelike_core::pipeline::Reconstruction,
    /// The image the reconstruction read: the decoded photo, or the crop around the person (the mask and the
    /// landmarks of `result.prior` are in its pixels).
    pub input_image: image::RgbImage,
    /// The fitted body's height, metres.
    pub height_m: f32,
    /// What intake did or saw (orientation applied, scaled, cropped, others in the photo, guidance used).
    pub notes: Vec<String>,
}

/// Intake's person checks, the reconstruction and the height gate on a decoded photo (`photo` names it in
/// messages); `bundles` as [`load_bundles`] gives them.
pub fn avatar_from_photo(
    models: &PersonModels,
    body: &BodyModel,
    photo: &Path,
    decoded: &Photo,
    options: &ReconstructOptions,
    bundles: Option<(DiffusionBundle, Option<(ParserBundle, VqaBundle)>)>,
) -> Result<PhotoAvatar, String> {
    let image = &decoded.image;
    let person = find_person(models, image, &options.intake).map_err(|e| format!("{}: {e}", photo.display()))?;
    check_framing(&person.landmarks, image.width(), image.height(), &options.intake)
        .map_err(|e| format!("{}: {e}", photo.display()))?;

    // With other people about, or a person found only in a part of the frame, the reconstruction reads a crop
    // around the chosen one (see [`Crop`] for its camera).
    let full_camera = assumed_camera(image.width(), image.height());
    let (input_image, camera, offset) = match person.crop {
        None => (image.clone(), full_camera, Vec2::ZERO),
        Some(Crop { rect: [x0, y0, w, h], own_camera }) => {
            let crop = image::imageops::crop_imm(image, x0, y0, w, h).to_image();
            let camera = if own_camera {
                assumed_camera(w, h)
            } else {
                Camera {
                    width: w,
                    height: h,
                    cx: full_camera.cx - x0 as f32,
                    cy: full_camera.cy - y0 as f32,
                    ..full_camera
                }
            };
            (crop, camera, Vec2::new(x0 as f32, y0 as f32))
        }
    };
    let input = BodyPriorInput {
        photo: &input_image,
        clean_plate: None,
        depth: None,
        camera,
        texture_size: options.texture_size,
    };
    // TeCH's prompt for the chosen person (section 3.1), then SDS with it in both stages.
    let mut sds = match bundles {
        None => None,
        Some((diffusion, describe)) => {
            let prompt =
                prompt_for(describe.as_ref(), &input_image).map_err(|e| format!("{}: {e}", photo.display()))?;
            Some(Sds::new(diffusion, SdsConfig::paper(prompt)))
        }
    };
    let stages = StageOptions {
        geometry: options.geometry.clone(),
        texture: options.texture.clone(),
        backend: options.backend,
        progress: options.show_progress.then(progress_on_stderr),
        ..Default::default()
    };
    let result = match sds.as_mut() {
        Some(sds) => reconstruct_guided(models, body, &input, &stages, sds),
        None => reconstruct(models, body, &input, &stages),
    }
    .map_err(|e| format!("{}: {e}", photo.display()))?;
    if person.crop.is_some() {
        // The crop's own detection must be the person chosen, not a neighbour reaching into it.
        let found = hip_centre(&result.prior.landmarks) + offset;
        let chosen = hip_centre(&person.landmarks);
        if found.distance(chosen) > 0.15 * person.height_px {
            return Err(format!(
                "{}: could not single out the person in the middle of the photo from the others: take it with \
                 one person alone in the picture",
                photo.display()
            ));
        }
    }
    let height = result.prior.fit.bind_vertices[..body.body_vertex_count].iter().fold(0.0f32, |m, v| m.max(v.y));
    let (lo, hi) = options.intake.height_range_m;
    if !(lo..=hi).contains(&height) {
        return Err(format!(
            "{}: the fitted body is {height:.2} m tall, outside the {lo:.2}-{hi:.2} m this booth accepts: take the \
             photo straight on, level, from 2-4 m, with the whole person standing upright and filling most of its height \
             (or set --min-height/--max-height)",
            photo.display()
        ));
    }
    let mut notes = Vec::new();
    if let Some(o) = decoded.orientation {
        notes.push(format!("EXIF orientation {o:?} applied"));
    }
    let (w, h) = decoded.file_size;
    if (image.width(), image.height()) != (w, h) && (image.width(), image.height()) != (h, w) {
        notes.push(format!("photo scaled from {w}x{h} to {}x{}", image.width(), image.height()));
    }
    if let Some(Crop { rect: [_, _, cw, ch], .. }) = person.crop {
        notes.push(format!("reconstructed from a {cw}x{ch} crop around the person"));
    }
    if let Some(sds) = &sds {
        let steps = sds.step_times.len();
        let mean_ms = sds.step_times.iter().map(|d| d.as_secs_f64()).sum::<f64>() * 1e3 / steps.max(1) as f64;
        notes.push(format!(
            "guidance {} with \"{}\": {steps} SDS steps, {mean_ms:.1} ms each{}",
            lifelike_core::guidance::Guidance::name(sds),
            sds.config.prompt,
            sds.last_error.as_ref().map(|e| format!(" (a step failed: {e})")).unwrap_or_default()
        ));
    }
    match person.others {
        0 => {}
        1 => notes.push("1 other person was seen in the photo and left out".into()),
        n => notes.push(format!("{n} other people were seen in the photo and left out")),
    }
    Ok(PhotoAvatar { result, input_image, height_m: height, notes })
}

/// How often a stage's progress is printed at most (a stage's start and end are always printed).
const PROGRESS_INTERVAL: Duration = Duration::from_secs(20);

/// A reporter printing `geometry stage: 23% after 4 min 10 s, about 14 min left` lines to stderr: on each
/// stage's start and end and at most every [`PROGRESS_INTERVAL`] between. The time left is the rate since the
/// stage's first report carried on (a stage may start at a setup share above 0).
fn progress_on_stderr() -> Arc<dyn Fn(Stage, f32) + Send + Sync> {
    struct Shown {
        stage: Option<Stage>,
        first: f32,
        started: Instant,
        printed: Instant,
        done: bool,
    }
    let now = Instant::now();
    let shown = Mutex::new(Shown { stage: None, first: 0.0, started: now, printed: now, done: false });
    Arc::new(move |stage, fraction| {
        let Ok(mut s) = shown.lock() else { return };
        let now = Instant::now();
        if s.stage != Some(stage) {
            *s = Shown { stage: Some(stage), first: fraction, started: now, printed: now, done: false };
        } else if s.done || (fraction < 1.0 && now - s.printed < PROGRESS_INTERVAL) {
            return;
        }
        s.printed = now;
        s.done = fraction >= 1.0;
        let elapsed = (now - s.started).as_secs_f64();
        let gained = (fraction - s.first) as f64;
        let left = if gained > 0.0 && fraction < 1.0 {
            format!(", about {} left", minutes_seconds(elapsed * (1.0 - fraction as f64) / gained))
        } else {
            String::new()
        };
        let name = match stage {
            Stage::BodyFit => "body fit",
            Stage::Geometry => "geometry stage",
            Stage::Texture => "texture stage",
        };
        eprintln!("{name}: {:.1}% after {}{left}", 100.0 * fraction, minutes_seconds(elapsed));
    })
}

/// `4 min 10 s`, `12 s`.
fn minutes_seconds(seconds: f64) -> String {
    let s = seconds.round() as u64;
    if s < 60 { format!("{s} s") } else { format!("{} min {} s", s / 60, s % 60) }
}

/// Options a library caller may have filled in by hand get the command line's checks.
pub fn check_options(options: &ReconstructOptions) -> Result<(), String> {
    if !TEXTURE_SIZE_RANGE.contains(&options.texture_size) {
        return Err(format!(
            "--texture-size {}: must be between {} and {}",
            options.texture_size,
            TEXTURE_SIZE_RANGE.start(),
            TEXTURE_SIZE_RANGE.end()
        ));
    }
    let g = &options.guidance;
    if g.parser.is_some() != g.vqa.is_some() {
        return Err("--parser and --vqa describe the person together: give both or neither".into());
    }
    if g.parser.is_some() && g.diffusion.is_none() {
        return Err("--parser and --vqa make the prompt for --diffusion: give a diffusion bundle too".into());
    }
    let (lo, hi) = options.intake.height_range_m;
    if !(HEIGHT_LIMIT_RANGE_M.contains(&lo) && HEIGHT_LIMIT_RANGE_M.contains(&hi) && lo < hi) {
        return Err(format!(
            "--min-height {lo} / --max-height {hi}: each must be between {} and {} m, the minimum below the maximum",
            HEIGHT_LIMIT_RANGE_M.start(),
            HEIGHT_LIMIT_RANGE_M.end()
        ));
    }
    Ok(())
}

/// The person to reconstruct and what else was seen.
pub struct FoundPerson {
    /// Their landmarks in the photo's pixels.
    pub landmarks: PoseLandmarks,
    /// Other people the detector found (with a pose of their own).
    pub others: usize,
    /// The crop to reconstruct from, when the whole photo would not do.
    pub crop: Option<Crop>,
    /// Their height in the photo, pixels (nose to ankles, plus the head above the nose).
    pub height_px: f32,
}

/// A part of the photo to reconstruct from.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Crop {
    /// `[x, y, width, height]` in the photo's pixels.
    pub rect: [u32; 4],
    /// Take the crop as a photo of its own (the assumed lens across it), as if the guest had cropped it: for a
    /// person too small in the frame, whom the assumed lens at 3 m would make a child-sized body. Otherwise
    /// (others beside the person) the crop keeps the photo's lens, its centre shifted.
    pub own_camera: bool,
}

/// Every person the detector sees in `image`, best first (the core's `detect_pose` keeps only the first).
fn detect_all(models: &PersonModels, image: &image::RgbImage) -> Result<Vec<PersonDetection>, String> {
    let (input, letterbox) = pose::detector_input(image).map_err(|e| e.to_string())?;
    let out = models.detector_model().run(&[input.view().into_dyn()]).map_err(|e| e.to_string())?;
    let flat = |name: &str| out.get(name).map(|a| a.iter().copied().collect::<Vec<f32>>()).map_err(|e| e.to_string());
    let (boxes, scores) = (flat(pose::DETECTOR_BOXES)?, flat(pose::DETECTOR_SCORES)?);
    Ok(pose::decode_detections(&boxes, &scores, &pose::anchors(), letterbox, image.width(), image.height()))
}

/// Detections in overlapping windows of the photo, for a person too small in the frame for the detector's 224 px
/// view of all of it; mapped back to the photo's pixels.
fn detect_in_windows(models: &PersonModels, image: &image::RgbImage) -> Result<Vec<PersonDetection>, String> {
    let (w, h) = image.dimensions();
    let mut found: Vec<PersonDetection> = Vec::new();
    for fraction in [0.5f32, 0.25] {
        let side = ((w.min(h) as f32 * fraction) as u32).max(64);
        let step = (side / 2).max(1);
        let starts = |len: u32| {
            let mut s: Vec<u32> = (0..=len.saturating_sub(side)).step_by(step as usize).collect();
            s.push(len.saturating_sub(side));
            s.dedup();
            s
        };
        for y0 in starts(h) {
            for x0 in starts(w) {
                let window = image::imageops::crop_imm(image, x0, y0, side.min(w), side.min(h)).to_image();
                for mut d in detect_all(models, &window)? {
                    let shift = |p: [f32; 2]| [p[0] + x0 as f32, p[1] + y0 as f32];
                    d.keypoints = d.keypoints.map(shift);
                    d.bbox.x_min += x0 as f32;
                    d.bbox.y_min += y0 as f32;
                    d.roi = Roi::from_alignment_points(d.keypoints[0], d.keypoints[1]);
                    let centre = Vec2::from(d.keypoints[0]);
                    if !found.iter().any(|f| Vec2::from(f.keypoints[0]).distance(centre) < 0.25 * f.roi.size) {
                        found.push(d);
                    }
                }
            }
        }
        if !found.is_empty() {
            break;
        }
    }
    found.sort_by(|a, b| b.score.total_cmp(&a.score));
    Ok(found)
}

fn point(l: &PoseLandmarks, name: &str) -> Vec2 {
    let p = l.get(name).expect("a BlazePose landmark name");
    Vec2::new(p.x, p.y)
}

fn hip_centre(l: &PoseLandmarks) -> Vec2 {
    (point(l, "left_hip") + point(l, "right_hip")) / 2.0
}

/// Nose to the ankles' midpoint, plus the head above the nose (a tenth of a standing person).
fn person_height_px(l: &PoseLandmarks) -> f32 {
    let ankles = (point(l, "left_ankle") + point(l, "right_ankle")) / 2.0;
    point(l, "nose").distance(ankles) / 0.9
}

/// The most central person whose framing passes, or the best detection's error; crops when others are in view or
/// the person was found in a window only.
pub fn find_person(
    models: &PersonModels,
    image: &image::RgbImage,
    config: &IntakeConfig,
) -> Result<FoundPerson, String> {
    let (w, h) = image.dimensions();
    let mut windowed = false;
    let mut detections = detect_all(models, image)?;
    if detections.is_empty() {
        detections = detect_in_windows(models, image)?;
        windowed = true;
    }
    let mut people = Vec::new();
    for d in detections.iter().take(6) {
        if let Some(l) = models.landmarks_in_roi(image, &d.roi).map_err(|e| e.to_string())? {
            // Two detections of one person (windows, loose boxes) land on the same hips.
            let c = hip_centre(&l);
            if !people.iter().any(|(p, _): &(PoseLandmarks, f32)| hip_centre(p).distance(c) < 0.2 * person_height_px(p))
            {
                people.push((l, d.roi.size));
            }
        }
    }
    if people.is_empty() {
        return Err("no person found in the photo: take it with the whole person, head to feet, in the picture".into());
    }
    let centre = Vec2::new(w as f32, h as f32) / 2.0;
    let passes = |l: &PoseLandmarks| check_framing(l, w, h, config).is_ok();
    let chosen = people
        .iter()
        .enumerate()
        .filter(|(_, (l, _))| passes(l))
        .min_by(|a, b| hip_centre(&a.1.0).distance(centre).total_cmp(&hip_centre(&b.1.0).distance(centre)))
        .map_or(0, |(i, _)| i);
    let others = people.len() - 1;
    let (landmarks, roi_size) = people.swap_remove(chosen);
    let height_px = person_height_px(&landmarks);
    let c = hip_centre(&landmarks);
    let clamp_rect = |cw: f32, ch: f32| {
        let (cw, ch) = (cw.clamp(64.0, w as f32), ch.clamp(64.0, h as f32));
        let x0 = (c.x - cw / 2.0).clamp(0.0, w as f32 - cw);
        let y0 = (c.y - ch / 2.0).clamp(0.0, h as f32 - ch);
        [x0 as u32, y0 as u32, cw as u32, ch as u32]
    };
    let crop = if windowed {
        // The photo's shape, the person filling 3/4 of its height (hips near the middle), as the booth frames.
        let ch = height_px / 0.75;
        Some(Crop { rect: clamp_rect(ch * w as f32 / h as f32, ch), own_camera: true })
    } else if others > 0 {
        // The ROI square (the whole body and a margin) around the hips, and a little more.
        let side = 1.2 * roi_size.max(height_px);
        Some(Crop { rect: clamp_rect(side, side), own_camera: false })
    } else {
        None
    };
    Ok(FoundPerson { landmarks, others, crop, height_px })
}

/// The gates that run on the landmarks before the fit: the person upright, big enough, head and both feet in the
/// frame. Each message says what to do.
pub fn check_framing(l: &PoseLandmarks, width: u32, height: u32, config: &IntakeConfig) -> Result<(), String> {
    let shoulders = (point(l, "left_shoulder") + point(l, "right_shoulder")) / 2.0;
    let up = shoulders - hip_centre(l);
    // Image y points down: an upright person's shoulders are above the hips, at angle 0.
    let angle = up.x.atan2(-up.y).to_degrees();
    if angle.abs() >= 135.0 {
        return Err("the person is upside down in the photo: turn the photo the right way up".into());
    }
    if angle.abs() > 45.0 {
        let (turn, side) = if angle > 0.0 { ("anticlockwise", "right") } else { ("clockwise", "left") };
        return Err(format!(
            "the person lies on their side in the photo (head to the {side}): rotate the photo a quarter turn \
             {turn} so they stand upright, or take it with the camera held upright"
        ));
    }
    let inside = |name: &str, margin: f32| {
        let p = l.get(name).expect("a BlazePose landmark name");
        p.presence >= 0.5
            && p.x >= margin
            && p.y >= margin
            && p.x < width as f32 - margin
            && p.y < height as f32 - margin
    };
    let person_px = person_height_px(l);
    if !(inside("nose", 0.0) && inside("left_eye", 0.0) && inside("right_eye", 0.0))
        || point(l, "nose").y - 0.06 * person_px < 0.0
    {
        return Err(
            "the head is not in the picture: step back, or aim the camera higher, so the whole head is in it".into()
        );
    }
    if !["left_ankle", "right_ankle", "left_heel", "right_heel"].iter().all(|n| inside(n, 0.0)) {
        return Err("the feet are not in the picture: step back so your feet are in the picture".into());
    }
    if person_px < config.min_person_px {
        return Err(format!(
            "the person is only {person_px:.0} px tall in the photo (at least {:.0} px are needed): step closer, or \
             crop the photo around them",
            config.min_person_px
        ));
    }
    Ok(())
}

/// What `lifelike reconstruct ARGS` asks for.
#[derive(Debug)]
pub enum Invocation {
    Help(String),
    Run { photo: PathBuf, out: PathBuf, options: Box<ReconstructOptions> },
}

/// The `reconstruct --help` text, with the limits [`parse_args`] enforces.
pub fn help() -> String {
    let intake = IntakeConfig::default();
    format!(
        "lifelike reconstruct PHOTO --out AVATAR.glb: the animated avatar from one photo of a person (JPEG or PNG)

  --out AVATAR.glb                where the avatar goes (not the photo itself; its folder must be writable)
  --texture-size N                avatar texture size, {}-{} pixels (default 1024)
  --profile booth|paper|ci        both stages' profile (default booth; paper: the appendix's schedules, hours
                                  on a CPU, with their progress on stderr)
  --geometry booth|paper|ci|off   the geometry stage's profile (off: the fitted body, its projected texture)
  --texture booth|paper|ci|direct|off   the texture stage's profile (direct: no Ψ_c, the de-lit photo and
                                  its continuation baked as they are; off: the body's projected texture)
  --backend auto|cpu|wgpu         where the geometry stage's steps run (default auto: a hardware GPU, else cpu)
  --format glb|vrm|both           glTF binary (default), VRM 1.0, or both (the VRM beside --out, as .vrm)
  --min-height M, --max-height M  fitted heights accepted, metres, each within {}-{} (default {}-{})
  --diffusion DIR                 a diffusion model bundle: TeCH's score distillation in the stages that weight it
                                  (--geometry paper; the texture stage's booth, ci and paper)
  --parser DIR --vqa DIR          a human parser and a VQA bundle: TeCH's prompt for the person (default \"a sks person\")

The photo: the whole person standing upright, head to feet, in it; at most {} MP (it is scaled to a long side
of {} px); EXIF orientation is applied. With several people in it, the most central complete one is used.",
        TEXTURE_SIZE_RANGE.start(),
        TEXTURE_SIZE_RANGE.end(),
        HEIGHT_LIMIT_RANGE_M.start(),
        HEIGHT_LIMIT_RANGE_M.end(),
        DEFAULT_HEIGHT_RANGE_M.0,
        DEFAULT_HEIGHT_RANGE_M.1,
        intake.max_decoded_pixels / 1_000_000,
        intake.max_long_side
    )
}

/// A flag's value as text (numbers, names), saying which flag lacks one.
fn text_value<'a>(flag: &str, value: Option<&'a OsString>) -> Result<&'a str, String> {
    let v = value.ok_or_else(|| format!("{flag} needs a value (see lifelike reconstruct --help)"))?;
    v.to_str().ok_or_else(|| format!("{flag} {}: not valid text", v.to_string_lossy()))
}

/// Parses `reconstruct`'s arguments (after the command's name). Paths stay `OsString`s; numbers outside their
/// limits are refused with the limits, never clamped.
pub fn parse_args(args: &[OsString]) -> Result<Invocation, String> {
    let (mut photo, mut out): (Option<&OsStr>, Option<&OsStr>) = (None, None);
    let mut options = ReconstructOptions {
        texture_size: 1024,
        geometry: GeometryProfile::named("booth"),
        texture: TextureProfile::named("booth"),
        intake: IntakeConfig::default(),
        format: Format::Glb,
        guidance: GuidanceBundles::default(),
        backend: BackendChoice::Auto,
        show_progress: true,
    };
    let mut it = args.iter();
    while let Some(arg) = it.next() {
        match arg.to_str() {
            Some("--help" | "-h") => return Ok(Invocation::Help(help())),
            Some("--out") => {
                out = Some(it.next().ok_or("--out needs a value (see lifelike reconstruct --help)")?.as_os_str())
            }
            Some(flag @ "--texture-size") => {
                let v = text_value(flag, it.next())?;
                let (lo, hi) = (TEXTURE_SIZE_RANGE.start(), TEXTURE_SIZE_RANGE.end());
                options.texture_size = v
                    .parse::<u32>()
                    .ok()
                    .filter(|n| TEXTURE_SIZE_RANGE.contains(n))
                    .ok_or_else(|| format!("--texture-size {v}: must be a whole number from {lo} to {hi}"))?;
            }
            Some(flag @ ("--min-height" | "--max-height")) => {
                let v = text_value(flag, it.next())?;
                let (lo, hi) = (HEIGHT_LIMIT_RANGE_M.start(), HEIGHT_LIMIT_RANGE_M.end());
                let m = v
                    .parse::<f32>()
                    .ok()
                    .filter(|m| HEIGHT_LIMIT_RANGE_M.contains(m))
                    .ok_or_else(|| format!("{flag} {v}: must be a height in metres from {lo} to {hi}"))?;
                let range = &mut options.intake.height_range_m;
                if flag == "--min-height" { range.0 = m } else { range.1 = m }
            }
            Some(flag @ "--format") => {
                let v = text_value(flag, it.next())?;
                options.format = Format::parse(v).ok_or_else(|| format!("--format {v}: expected glb, vrm or both"))?;
            }
            Some(flag @ "--geometry") => {
                options.geometry = match text_value(flag, it.next())? {
                    "off" => None,
                    name => Some(
                        GeometryProfile::named(name)
                            .ok_or_else(|| format!("--geometry {name}: expected booth, paper, ci or off"))?,
                    ),
                }
            }
            Some(flag @ "--texture") => {
                options.texture = match text_value(flag, it.next())? {
                    "off" => None,
                    name => Some(
                        TextureProfile::named(name)
                            .ok_or_else(|| format!("--texture {name}: expected booth, paper, ci, direct or off"))?,
                    ),
                }
            }
            Some(flag @ "--profile") => {
                let name = text_value(flag, it.next())?;
                match (GeometryProfile::named(name), TextureProfile::named(name)) {
                    (Some(g), Some(t)) if name != "direct" => (options.geometry, options.texture) = (Some(g), Some(t)),
                    _ => return Err(format!("--profile {name}: expected booth, paper or ci")),
                }
            }
            Some(flag @ "--backend") => {
                let v = text_value(flag, it.next())?;
                options.backend =
                    BackendChoice::named(v).ok_or_else(|| format!("--backend {v}: expected auto, cpu or wgpu"))?;
            }
            Some(flag @ ("--diffusion" | "--parser" | "--vqa")) => {
                let dir = PathBuf::from(it.next().ok_or_else(|| format!("{flag} needs a bundle folder"))?);
                let g = &mut options.guidance;
                *match flag {
                    "--diffusion" => &mut g.diffusion,
                    "--parser" => &mut g.parser,
                    _ => &mut g.vqa,
                } = Some(dir);
            }
            Some(flag) if flag.starts_with("--") => {
                return Err(format!("unknown option {flag} (see lifelike reconstruct --help)"));
            }
            _ => {
                if let Some(first) = photo {
                    return Err(format!(
                        "reconstruct takes one photo, got {} and {} (see lifelike reconstruct --help)",
                        Path::new(first).display(),
                        Path::new(arg).display()
                    ));
                }
                photo = Some(arg);
            }
        }
    }
    let (lo, hi) = options.intake.height_range_m;
    if lo >= hi {
        return Err(format!("--min-height {lo} must be below --max-height {hi}"));
    }
    match (photo, out) {
        (Some(p), Some(o)) => Ok(Invocation::Run { photo: p.into(), out: o.into(), options: Box::new(options) }),
        (None, _) => Err("reconstruct needs a photo (see lifelike reconstruct --help)".into()),
        (_, None) => Err("reconstruct needs --out AVATAR.glb (see lifelike reconstruct --help)".into()),
    }
}
