//! Photo intake of `lifelike reconstruct`: every photo a guest or an operator might hand it gets a clear refusal
//! that says what to do, or a correct result. The photos are made here from simulated booth frames (rotated,
//! EXIF-tagged, oversize, cropped at the knees, two people, a small person, truncated with an end marker).

use image::RgbImage;
use image::imageops::{FilterType, crop_imm, replace, resize, rotate90, rotate180, rotate270};
use lifelike_appliance::reconstruct::{
    IntakeConfig, Invocation, ReconstructOptions, decode_photo_with, parse_args, remove_stale_partials, run_with,
};
use lifelike_core::body::BodyModel;
use lifelike_core::frame::FrameSource;
use lifelike_sim::{BoothConfig, CameraModel, SimulatedBooth};
use std::ffi::OsString;
use std::os::unix::ffi::OsStringExt;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("lifelike-intake-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

/// A simulated guest's photo (1280x720 webcam), the empty booth, and the guest's coverage mask.
struct Shot {
    photo: RgbImage,
    plate: RgbImage,
    mask: Vec<bool>,
    /// The first and last rows the guest covers.
    rows: (u32, u32),
}

fn shot(seed: u64) -> Shot {
    let body = BodyModel::load_default().unwrap();
    let mut booth = SimulatedBooth::new(&body, BoothConfig::new(seed, CameraModel::Webcam720p));
    let (plate, frame) = (booth.clean_plate().unwrap(), booth.grab().unwrap());
    let width = frame.rgb.width() as usize;
    let mask = booth.ground_truth().mask.to_vec();
    let rows: Vec<u32> =
        (0..frame.rgb.height()).filter(|&y| mask[y as usize * width..][..width].contains(&true)).collect();
    Shot { photo: frame.rgb, plate: plate.rgb, mask, rows: (rows[0], *rows.last().unwrap()) }
}

/// Seed 22: a guest standing whole in the frame, head to feet (rows 151-635).
fn guest() -> &'static Shot {
    static SHOT: OnceLock<Shot> = OnceLock::new();
    SHOT.get_or_init(|| shot(22))
}

fn save(image: &RgbImage, name: &str) -> PathBuf {
    let path = scratch(name);
    image.save(&path).unwrap();
    path
}

fn jpeg(image: &RgbImage) -> Vec<u8> {
    let mut bytes = Vec::new();
    image::codecs::jpeg::JpegEncoder::new_with_quality(&mut bytes, 92).encode_image(image).unwrap();
    bytes
}

fn options() -> ReconstructOptions {
    // The geometry stage has its own tests; intake is about what happens before and around it.
    ReconstructOptions {
        texture_size: 256,
        geometry: None,
        texture: Some(lifelike_core::texture::TextureProfile::booth()),
        intake: IntakeConfig::default(),
        format: lifelike_core::export::Format::Glb,
        guidance: Default::default(),
        backend: lifelike_core::geometry::backend::BackendChoice::Cpu,
        show_progress: false,
    }
}

fn reconstruct(photo: &Path, out_name: &str) -> Result<String, String> {
    run_with(photo, &scratch(out_name), &options())
}

/// The refusal, without the photo's path in front.
fn refusal(photo: &Path, out_name: &str) -> String {
    let err = reconstruct(photo, out_name).expect_err("the photo is refused");
    assert!(!scratch(out_name).exists(), "no avatar is written for a refused photo");
    err.strip_prefix(&format!("{}: ", photo.display())).unwrap_or_else(|| panic!("names the photo first: {err}")).into()
}

#[test]
fn an_upright_whole_person_reconstructs() {
    let photo = save(&guest().photo, "upright.png");
    let report = reconstruct(&photo, "upright.glb").unwrap();
    assert!(report.starts_with(&format!("wrote {}", scratch("upright.glb").display())), "{report}");
    assert!(!report.contains("other person") && !report.contains("crop"), "{report}");
    let glb = std::fs::read(scratch("upright.glb")).unwrap();
    assert_eq!(&glb[..4], b"glTF");
}

#[test]
fn a_photo_on_its_side_or_upside_down_is_refused_with_the_turn_to_make() {
    let g = &guest().photo;
    assert_eq!(
        refusal(&save(&rotate90(g), "side-right.png"), "side-right.glb"),
        "the person lies on their side in the photo (head to the right): rotate the photo a quarter turn \
         anticlockwise so they stand upright, or take it with the camera held upright"
    );
    assert_eq!(
        refusal(&save(&rotate270(g), "side-left.png"), "side-left.glb"),
        "the person lies on their side in the photo (head to the left): rotate the photo a quarter turn \
         clockwise so they stand upright, or take it with the camera held upright"
    );
    assert_eq!(
        refusal(&save(&rotate180(g), "upside-down.png"), "upside-down.glb"),
        "the person is upside down in the photo: turn the photo the right way up"
    );
}

/// JPEG with an APP1 EXIF segment whose only tag is Orientation (0x0112) = `value`.
fn with_exif_orientation(jpeg: &[u8], value: u16) -> Vec<u8> {
    let mut tiff = b"MM\x00\x2a\x00\x00\x00\x08".to_vec();
    tiff.extend(1u16.to_be_bytes()); // one IFD entry
    tiff.extend([0x01, 0x12, 0x00, 0x03, 0x00, 0x00, 0x00, 0x01]); // Orientation, SHORT, count 1
    tiff.extend(value.to_be_bytes());
    tiff.extend([0, 0, 0, 0, 0, 0]); // value padding, no next IFD
    let mut app1 = b"Exif\x00\x00".to_vec();
    app1.extend(tiff);
    let mut out = jpeg[..2].to_vec();
    out.extend([0xFF, 0xE1]);
    out.extend(((app1.len() + 2) as u16).to_be_bytes());
    out.extend(app1);
    out.extend(&jpeg[2..]);
    out
}

#[test]
fn exif_orientation_is_applied() {
    let g = &guest().photo;
    // A phone held upright stores the sensor's landscape pixels and says "rotate 90 degrees clockwise" (tag 6).
    let stored = rotate270(g);
    let path = scratch("portrait-exif.jpg");
    std::fs::write(&path, with_exif_orientation(&jpeg(&stored), 6)).unwrap();
    let decoded = decode_photo_with(&path, &IntakeConfig::default()).unwrap();
    assert_eq!(decoded.image.dimensions(), g.dimensions(), "turned back upright");
    assert_eq!(decoded.orientation, Some(image::metadata::Orientation::Rotate90));
    let diff: f64 =
        decoded.image.as_raw().iter().zip(g.as_raw()).map(|(&a, &b)| (a as f64 - b as f64).abs()).sum::<f64>()
            / g.as_raw().len() as f64;
    assert!(diff < 3.0, "mean difference to the upright photo {diff} (JPEG loss only)");
    let report = reconstruct(&path, "portrait-exif.glb").unwrap();
    assert!(report.contains("; EXIF orientation Rotate90 applied"), "{report}");
    // Without the tag the same pixels are a person on their side.
    let plain = scratch("portrait-plain.jpg");
    std::fs::write(&plain, jpeg(&stored)).unwrap();
    assert!(refusal(&plain, "portrait-plain.glb").starts_with("the person lies on their side"));
}

#[test]
fn an_oversize_photo_is_refused_from_its_header_and_a_large_one_is_scaled_on_decode() {
    // A 12000x12000 JPEG header on a small file: refused before a pixel is decoded.
    let mut bytes = jpeg(&resize(&guest().photo, 64, 64, FilterType::Triangle));
    let sof = bytes.windows(2).position(|w| w == [0xFF, 0xC0]).expect("a baseline JPEG");
    bytes[sof + 5..sof + 9].copy_from_slice(&[0x2E, 0xE0, 0x2E, 0xE0]);
    let huge = scratch("huge.jpg");
    std::fs::write(&huge, &bytes).unwrap();
    let err = reconstruct(&huge, "huge.glb").unwrap_err();
    assert_eq!(
        err,
        format!(
            "{} is 12000x12000 pixels (144 MP), more than the 64 MP this booth decodes: scale it down (a long side \
             of 2048 px is all the reconstruction uses)",
            huge.display()
        )
    );
    let large = save(&resize(&guest().photo, 3840, 2160, FilterType::Triangle), "large.png");
    let decoded = decode_photo_with(&large, &IntakeConfig::default()).unwrap();
    assert_eq!((decoded.file_size, decoded.image.dimensions()), ((3840, 2160), (2048, 1152)));
    let report = reconstruct(&large, "large.glb").unwrap();
    assert!(report.contains("; photo scaled from 3840x2160 to 2048x1152"), "{report}");
}

#[test]
fn a_person_cut_off_at_the_knees_is_refused_before_the_fit() {
    let g = guest();
    let knees = g.rows.0 + (0.72 * (g.rows.1 - g.rows.0) as f32) as u32;
    let photo = save(&crop_imm(&g.photo, 0, 0, g.photo.width(), knees).to_image(), "knees.png");
    let started = std::time::Instant::now();
    let message = refusal(&photo, "knees.glb");
    // The bar is 5 s (it took 30-48 s through the fit and the geometry stage); printed, not asserted.
    println!("knee-cropped refusal in {:.2} s", started.elapsed().as_secs_f64());
    assert_eq!(message, "the feet are not in the picture: step back so your feet are in the picture");
    // The head cut off at the top, the same way.
    let top = g.rows.0 + (0.08 * (g.rows.1 - g.rows.0) as f32) as u32;
    let photo = save(&crop_imm(&g.photo, 0, top, g.photo.width(), g.photo.height() - top).to_image(), "head.png");
    assert_eq!(
        refusal(&photo, "head.glb"),
        "the head is not in the picture: step back, or aim the camera higher, so the whole head is in it"
    );
}

#[test]
fn of_two_people_the_central_one_is_reconstructed_and_the_other_reported() {
    let (a, b) = (guest(), shot(23));
    // Guest 23 pasted, by their own mask, 430 px to the right of guest 22 in the same booth frame.
    let mut two = a.photo.clone();
    let (w, h) = two.dimensions();
    for y in 0..h {
        for x in 0..w - 430 {
            if b.mask[(y * w + x) as usize] {
                two.put_pixel(x + 430, y, *b.photo.get_pixel(x, y));
            }
        }
    }
    let photo = save(&two, "two.png");
    let report = reconstruct(&photo, "two.glb").unwrap();
    assert!(report.contains("; 1 other person was seen in the photo and left out"), "{report}");
    assert!(report.contains("crop around the person"), "{report}");
}

#[test]
fn a_small_person_in_a_large_frame_is_found_and_a_tiny_one_refused_with_what_to_do() {
    let g = guest();
    let framed = |factor: u32| {
        let mut canvas = resize(&g.plate, 2048, 1152, FilterType::Triangle);
        let small = resize(&g.photo, 1280 / factor, 720 / factor, FilterType::Triangle);
        replace(&mut canvas, &small, 900, 600);
        canvas
    };
    // About 250 px tall in 2048x1152: too small for the detector's view of the whole frame.
    let report = reconstruct(&save(&framed(2), "small.png"), "small.glb").unwrap();
    assert!(report.contains("crop around the person"), "{report}");
    // About 125 px tall: found, and refused.
    let message = refusal(&save(&framed(4), "tiny.png"), "tiny.glb");
    assert!(
        message.starts_with("the person is only ")
            && message.ends_with(
                " px tall in the photo (at least 200 px are needed): step closer, or crop the photo around them"
            ),
        "{message}"
    );
}

#[test]
fn a_fitted_height_outside_the_configured_range_is_refused() {
    let photo = save(&guest().photo, "height.png");
    let mut options = options();
    options.intake.height_range_m = (1.2, 1.3);
    let err = run_with(&photo, &scratch("height.glb"), &options).unwrap_err();
    let rest = err.strip_prefix(&format!("{}: the fitted body is ", photo.display())).expect(&err);
    assert!(
        rest.ends_with(
            " m tall, outside the 1.20-1.30 m this booth accepts: take the photo straight on, level, from 2-4 m, \
             with the whole person standing upright and filling most of its height (or set \
             --min-height/--max-height)"
        ),
        "{err}"
    );
    assert!(!scratch("height.glb").exists());
}

#[test]
fn a_truncated_jpeg_with_an_end_marker_appended_is_refused() {
    let bytes = jpeg(&guest().photo);
    let mut cut = bytes[..bytes.len() / 2].to_vec();
    cut.extend([0xFF, 0xD9]);
    let path = scratch("truncated-marker.jpg");
    std::fs::write(&path, &cut).unwrap();
    let err = reconstruct(&path, "truncated-marker.glb").unwrap_err();
    assert_eq!(
        err,
        (format!(
            "{} is not a readable JPEG or PNG image: the JPEG data ends before its last rows (the file is truncated \
             or damaged: they decode as one block repeated)",
            path.display()
        ))
    );
    // The whole file is fine.
    std::fs::write(scratch("whole.jpg"), &bytes).unwrap();
    assert!(decode_photo_with(&scratch("whole.jpg"), &IntakeConfig::default()).is_ok());
}

#[test]
fn an_out_path_that_is_the_photo_or_not_writable_is_refused_before_any_work() {
    let photo = save(&guest().photo, "keep-me.png");
    let original = std::fs::read(&photo).unwrap();
    let dir = photo.parent().unwrap();
    std::fs::create_dir_all(dir.join("sub")).unwrap();
    let link = dir.join("keep-me-link.png");
    let _ = std::fs::remove_file(&link);
    std::os::unix::fs::symlink(&photo, &link).unwrap();
    for out in [photo.clone(), dir.join("sub/../keep-me.png"), link.clone()] {
        let err = run_with(&photo, &out, &options()).unwrap_err();
        assert_eq!(
            err,
            format!(
                "--out {} is the photo itself: writing the avatar there would replace the photo; choose another \
                 name, such as avatar.glb",
                out.display()
            )
        );
    }
    assert_eq!(std::fs::read(&photo).unwrap(), original, "the photo is untouched");
    let err = run_with(&photo, dir, &options()).unwrap_err();
    assert_eq!(
        err,
        format!("--out {} is a folder: give a file name for the avatar, such as avatar.glb", dir.display())
    );
    // A plain file where the folder should be: found before the photo is even read (this one is damaged).
    let blocker = scratch("not-a-folder");
    std::fs::write(&blocker, b"").unwrap();
    let damaged = scratch("damaged.jpg");
    std::fs::write(&damaged, &jpeg(&guest().photo)[..1000]).unwrap();
    let out = blocker.join("avatar.glb");
    let err = run_with(&damaged, &out, &options()).unwrap_err();
    assert!(
        err.starts_with(&format!("--out {}: cannot create the folder {}: ", out.display(), blocker.display())),
        "{err}"
    );
}

#[test]
fn stale_temporary_files_of_dead_writers_are_removed() {
    let dir = scratch("stale");
    std::fs::create_dir_all(&dir).unwrap();
    // PIDs above the kernel's largest possible pid_max (2^22) belong to no process.
    let dead = dir.join(".avatar.glb.partial-4194305");
    let live = dir.join(".avatar.glb.partial-1"); // init: always alive
    let other = dir.join(".notes.partial-draft");
    for path in [&dead, &live, &other] {
        std::fs::write(path, b"half").unwrap();
    }
    assert_eq!(remove_stale_partials(&dir), vec![dead.clone()]);
    assert!(live.exists() && other.exists(), "a live writer's file and other names are left alone");
    // The command does it in the folder it writes to.
    std::fs::write(&dead, b"half").unwrap();
    let out = dir.join("avatar.glb");
    run_with(&save(&guest().photo, "stale.png"), &out, &options()).unwrap();
    assert!(!dead.exists() && live.exists() && out.exists());
}

fn os(args: &[&str]) -> Vec<OsString> {
    args.iter().map(OsString::from).collect()
}

#[test]
fn arguments_outside_their_limits_are_refused_with_the_limits() {
    let err = |args: &[&str]| parse_args(&os(args)).unwrap_err();
    assert_eq!(
        err(&["p.jpg", "--out", "a.glb", "--texture-size", "0"]),
        "--texture-size 0: must be a whole number from 16 to 8192"
    );
    assert_eq!(
        err(&["p.jpg", "--out", "a.glb", "--texture-size", "100000"]),
        "--texture-size 100000: must be a whole number from 16 to 8192"
    );
    assert_eq!(
        err(&["p.jpg", "--out", "a.glb", "--texture-size", "big"]),
        "--texture-size big: must be a whole number from 16 to 8192"
    );
    assert_eq!(
        err(&["p.jpg", "--out", "a.glb", "--texture-size"]),
        "--texture-size needs a value (see lifelike reconstruct --help)"
    );
    assert_eq!(
        err(&["p.jpg", "--out", "a.glb", "--max-height", "5"]),
        "--max-height 5: must be a height in metres from 0.3 to 3"
    );
    assert_eq!(
        err(&["p.jpg", "--out", "a.glb", "--min-height", "2.2"]),
        "--min-height 2.2 must be below --max-height 2.1"
    );
    assert_eq!(
        err(&["p.jpg", "--out", "a.glb", "--geometry", "fast"]),
        "--geometry fast: expected booth, paper, ci or off"
    );
    assert_eq!(err(&["p.jpg"]), "reconstruct needs --out AVATAR.glb (see lifelike reconstruct --help)");
    assert_eq!(err(&["--out", "a.glb"]), "reconstruct needs a photo (see lifelike reconstruct --help)");
    assert_eq!(
        err(&["p.jpg", "q.jpg", "--out", "a.glb"]),
        "reconstruct takes one photo, got p.jpg and q.jpg (see lifelike reconstruct --help)"
    );
    assert_eq!(err(&["p.jpg", "--out", "a.glb", "--fast"]), "unknown option --fast (see lifelike reconstruct --help)");
    // A library caller that skips the parser gets the same check.
    let mut o = options();
    o.texture_size = 0;
    assert_eq!(
        run_with(Path::new("p.jpg"), Path::new("a.glb"), &o).unwrap_err(),
        "--texture-size 0: must be between 16 and 8192"
    );
    match parse_args(&os(&[
        "p.jpg",
        "--out",
        "a.glb",
        "--texture-size",
        "512",
        "--geometry",
        "off",
        "--max-height",
        "2.3",
    ])) {
        Ok(Invocation::Run { photo, out, options }) => {
            assert_eq!((photo, out), (PathBuf::from("p.jpg"), PathBuf::from("a.glb")));
            assert_eq!((options.texture_size, options.geometry.is_none()), (512, true));
            assert_eq!(options.intake.height_range_m, (1.2, 2.3));
        }
        other => panic!("{other:?}"),
    }
    assert_eq!(
        err(&["p.jpg", "--out", "a.glb", "--texture", "fast"]),
        "--texture fast: expected booth, paper, ci, direct or off"
    );
    assert_eq!(
        err(&["p.jpg", "--out", "a.glb", "--profile", "direct"]),
        "--profile direct: expected booth, paper or ci"
    );
    // --profile names both stages' schedules; a later --geometry or --texture overrides one of them. The command
    // line shows progress (the paper profile's hours), a library caller's options do not unless asked.
    let profiles = |args: &[&str]| match parse_args(&os(&[&["p.jpg", "--out", "a.glb"], args].concat())) {
        Ok(Invocation::Run { options, .. }) => {
            assert!(options.show_progress);
            (options.geometry.map(|g| g.name), options.texture.map(|t| t.name))
        }
        other => panic!("{other:?}"),
    };
    assert_eq!(profiles(&[]), (Some("booth"), Some("booth")));
    assert_eq!(profiles(&["--profile", "paper"]), (Some("paper"), Some("paper")));
    assert_eq!(profiles(&["--profile", "paper", "--texture", "direct"]), (Some("paper"), Some("direct")));
    assert_eq!(profiles(&["--texture", "off", "--geometry", "ci"]), (Some("ci"), None));
    assert!(!options().show_progress);
    match parse_args(&os(&["--help"])) {
        Ok(Invocation::Help(text)) => {
            assert!(text.starts_with("lifelike reconstruct PHOTO --out AVATAR.glb"), "{text}");
            assert!(text.contains("--texture-size N                avatar texture size, 16-8192 pixels"), "{text}");
        }
        other => panic!("{other:?}"),
    }
}

#[test]
fn a_non_utf8_file_name_is_carried_through_without_a_panic() {
    let dir = scratch("bytes");
    std::fs::create_dir_all(&dir).unwrap();
    let name = |bytes: &[u8]| dir.join(OsString::from_vec(bytes.to_vec()));
    let photo = name(b"g\xe4st.png"); // Latin-1 "gäst": not UTF-8
    guest().photo.save_with_format(&photo, image::ImageFormat::Png).unwrap();
    let out = name(b"avatar-\xff.glb");
    let args = vec![
        photo.clone().into_os_string(),
        "--out".into(),
        out.clone().into_os_string(),
        "--geometry".into(),
        "off".into(),
    ];
    let Ok(Invocation::Run { photo: p, out: o, mut options }) = parse_args(&args) else { panic!("parses") };
    assert_eq!((&p, &o), (&photo, &out), "the bytes of both paths are kept");
    options.texture_size = 256;
    let report = run_with(&p, &o, &options).unwrap();
    assert!(report.contains("avatar-\u{FFFD}.glb"), "{report}");
    assert!(out.exists());
    let missing = name(b"missing-\xff.jpg");
    let err = run_with(&missing, &dir.join("m.glb"), &options).unwrap_err();
    assert!(err.starts_with("cannot read ") && err.contains("missing-\u{FFFD}.jpg"), "{err}");
}

#[test]
fn format_both_writes_a_glb_and_a_vrm_beside_it_that_validate() {
    use lifelike_core::export::Format;
    let photo = save(&guest().photo, "formats.png");
    let out = scratch("formats.glb");
    let mut o = options();
    o.format = Format::Both;
    let said = run_with(&photo, &out, &o).unwrap();
    let vrm = out.with_extension("vrm");
    assert!(said.contains("formats.glb") && said.contains("formats.vrm"), "{said}");
    for file in [&out, &vrm] {
        let report = lifelike_tests::validate_glb(file).unwrap();
        assert!(report.errors == 0 && report.warnings == 0, "{}: {report}", file.display());
    }
    let json = |bytes: &[u8]| -> serde_json::Value {
        let len = u32::from_le_bytes(bytes[12..16].try_into().unwrap()) as usize;
        serde_json::from_slice(&bytes[20..20 + len]).unwrap()
    };
    assert!(json(&std::fs::read(&out).unwrap()).get("extensions").is_none(), "the GLB is plain glTF");
    let vrm_json = json(&std::fs::read(&vrm).unwrap());
    assert_eq!(vrm_json["extensions"]["VRMC_vrm"]["meta"]["avatarPermission"], "onlyAuthor");
    match parse_args(&os(&["p.jpg", "--out", "a.vrm", "--format", "vrm"])) {
        Ok(Invocation::Run { options, .. }) => assert_eq!(options.format, Format::Vrm),
        other => panic!("{other:?}"),
    }
    assert_eq!(
        parse_args(&os(&["p.jpg", "--out", "a.glb", "--format", "fbx"])).unwrap_err(),
        "--format fbx: expected glb, vrm or both"
    );
}

fn fixture_bundle(kind: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/fixtures").join(kind)
}

#[test]
fn with_the_fixture_bundles_sds_runs_in_both_stages_and_the_report_says_so() {
    let photo = save(&guest().photo, "guided.png");
    let out = scratch("guided.glb");
    // The ci geometry profile with the paper's λ_SDS, so that L_SDS is on in both stages.
    let geometry =
        lifelike_core::geometry::GeometryProfile { lambda_sds: 1.0, ..lifelike_core::geometry::GeometryProfile::ci() };
    let guided = ReconstructOptions {
        geometry: Some(geometry),
        guidance: lifelike_appliance::reconstruct::GuidanceBundles {
            diffusion: Some(fixture_bundle("diffusion")),
            parser: Some(fixture_bundle("parser")),
            vqa: Some(fixture_bundle("vqa")),
        },
        ..options()
    };
    let summary = run_with(&photo, &out, &guided).unwrap();
    println!("{summary}");
    assert!(out.is_file());
    assert!(summary.contains("guidance sds:fixture-analytic-denoiser with \"a sks person"), "{summary}");
    let steps: usize = summary.split(" SDS steps").next().unwrap().rsplit(' ').next().unwrap().parse().unwrap();
    let ci = lifelike_core::geometry::GeometryProfile::ci();
    assert!(steps > ci.t_coarse + ci.t_fine, "geometry steps and texture views: {steps}");
    assert!(!summary.contains("a step failed"), "{summary}");
}

#[test]
fn a_broken_bundle_is_refused_before_any_work_and_named() {
    let photo = save(&guest().photo, "broken-bundle.png");
    let out = scratch("broken-bundle.glb");
    let wrong_kind = ReconstructOptions {
        guidance: lifelike_appliance::reconstruct::GuidanceBundles {
            diffusion: Some(fixture_bundle("parser")),
            ..Default::default()
        },
        ..options()
    };
    let err = run_with(&photo, &out, &wrong_kind).unwrap_err();
    assert!(err.starts_with("--diffusion: ") && err.contains("a diffusion bundle is needed here"), "{err}");
    assert!(!out.exists());
    let lone = ReconstructOptions {
        guidance: lifelike_appliance::reconstruct::GuidanceBundles {
            diffusion: Some(fixture_bundle("diffusion")),
            parser: Some(fixture_bundle("parser")),
            vqa: None,
        },
        ..options()
    };
    assert!(run_with(&photo, &out, &lone).unwrap_err().contains("give both or neither"));
    match parse_args(&os(&["p.jpg", "--out", "a.glb", "--diffusion", "d", "--parser", "p", "--vqa", "v"])).unwrap() {
        Invocation::Run { options, .. } => {
            let g = &options.guidance;
            assert_eq!(
                (g.diffusion.as_deref(), g.parser.as_deref(), g.vqa.as_deref()),
                (Some(Path::new("d")), Some(Path::new("p")), Some(Path::new("v")))
            );
        }
        other => panic!("{other:?}"),
    }
}

/// `lifelike eval --photos DIR`: every photo of a folder through intake and the reconstruction, what intake saw
/// and the avatar's turntable per photo, one contact sheet and an HTML index; a refused photo is a row with its
/// message and the run goes on; files that are not photos are left alone.
#[test]
fn a_folder_of_photos_gives_a_contact_sheet_and_an_index() {
    use lifelike_appliance::eval::photos::{SHEET_ROW_PX, run_photos};
    let dir = scratch("photo-folder");
    std::fs::create_dir_all(&dir).unwrap();
    guest().photo.save(dir.join("a-guest.png")).unwrap();
    let bytes = jpeg(&guest().photo);
    let mut cut = bytes[..bytes.len() / 2].to_vec();
    cut.extend([0xFF, 0xD9]);
    std::fs::write(dir.join("b-truncated.jpg"), &cut).unwrap();
    std::fs::write(dir.join("notes.txt"), b"not a photo").unwrap();
    let out = scratch("photo-run");
    let sheet = run_photos(&dir, &out, &options()).unwrap();
    assert_eq!(sheet.rows.len(), 2, "the two photos, not the text file");
    let (height, notes) = match &sheet.rows[0].outcome {
        Ok((kind, height, notes)) => {
            assert!(kind.starts_with("body prior"), "{kind}");
            (*height, notes)
        }
        Err(e) => panic!("the whole guest is refused: {e}"),
    };
    assert!((1.2..=2.1).contains(&height), "{height} m");
    let refused = sheet.rows[1].outcome.as_ref().unwrap_err();
    assert!(refused.contains("the JPEG data ends before its last rows"), "{refused}");

    // What intake saw: the guest's pixels tinted, the backdrop's left alone (but for the landmarks' marks).
    let overlay = image::open(sheet.rows[0].dir.join("input_overlay.png")).unwrap().to_rgb8();
    assert_eq!(overlay.dimensions(), guest().photo.dimensions());
    let (mut person, mut person_changed, mut backdrop, mut backdrop_changed) = (0, 0, 0, 0);
    for (i, (a, b)) in overlay.pixels().zip(guest().photo.pixels()).enumerate() {
        let changed = a != b;
        if guest().mask[i] {
            person += 1;
            person_changed += changed as usize;
        } else {
            backdrop += 1;
            backdrop_changed += changed as usize;
        }
    }
    assert!(person_changed as f64 > 0.95 * person as f64, "{person_changed} of {person} person pixels tinted");
    assert!((backdrop_changed as f64) < 0.01 * backdrop as f64, "{backdrop_changed} of {backdrop} backdrop pixels");
    let turntable = image::open(sheet.rows[0].dir.join("turntable.png")).unwrap();
    assert_eq!((turntable.width(), turntable.height()), (4 * SHEET_ROW_PX, SHEET_ROW_PX));

    // One sheet: a row per photo; an index naming each with its result.
    let png = image::open(&sheet.sheet).unwrap();
    assert_eq!(png.height(), 2 * (SHEET_ROW_PX + 4));
    let scaled_width = (1280.0 * SHEET_ROW_PX as f64 / 720.0).round() as u32;
    assert_eq!(png.width(), scaled_width + 4 * SHEET_ROW_PX);
    let html = std::fs::read_to_string(&sheet.index).unwrap();
    assert!(html.contains("a-guest.png") && html.contains("b-truncated.jpg") && !html.contains("notes.txt"));
    assert!(html.contains(&format!("{height:.2} m tall")) && html.contains("001-a-guest/turntable.png"), "{html}");
    assert!(html.contains("the JPEG data ends before its last rows"));
    assert!(notes.is_empty(), "{notes:?}");
    // An empty folder is an error that says so.
    let empty = scratch("photo-folder-empty");
    std::fs::create_dir_all(&empty).unwrap();
    let err = run_photos(&empty, &scratch("photo-run-empty"), &options()).err().unwrap();
    assert!(err.contains("no photos there"), "{err}");
}
