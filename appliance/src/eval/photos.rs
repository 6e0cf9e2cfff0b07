//! `lifelike eval --photos DIR`: real photos have no ground truth, so they are looked at. Each photo goes through
//! `lifelike reconstruct`'s intake and reconstruction; per photo the run writes what intake saw (the photo with
//! the person mask tinted and the pose landmarks marked) and the avatar's 4-view turntable in the A-pose, with its
//! height; then one contact sheet PNG of all of them and an HTML index, to look at many photos at once.

use crate::reconstruct::{ReconstructOptions, avatar_from_photo, check_options, decode_photo_with};
use lifelike_core::body::{BodyModel, Pose, StandardPose};
use lifelike_core::image::LinearImage;
use lifelike_core::person::PersonModels;
use lifelike_core::render::turntable;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Height of each picture in the contact sheet, pixels.
pub const SHEET_ROW_PX: u32 = 256;
/// The file extensions read as photos (case-insensitive).
const PHOTO_EXTENSIONS: [&str; 5] = ["jpg", "jpeg", "png", "webp", "bmp"];

/// One photo's row.
pub struct PhotoRow {
    pub photo: PathBuf,
    /// The folder of its pictures in the run.
    pub dir: PathBuf,
    pub seconds: f64,
    /// The avatar kind ("clothed", "body prior"), its height and intake's notes; or why there is no avatar.
    pub outcome: Result<(String, f32, Vec<String>), String>,
}

pub struct PhotoSheet {
    pub rows: Vec<PhotoRow>,
    pub sheet: PathBuf,
    pub index: PathBuf,
}

/// The photos of `dir`, by name.
pub fn photos_in(dir: &Path) -> Result<Vec<PathBuf>, String> {
    let entries = std::fs::read_dir(dir).map_err(|e| format!("--photos {}: {e}", dir.display()))?;
    let mut photos: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.is_file()
                && p.extension()
                    .and_then(|e| e.to_str())
                    .is_some_and(|e| PHOTO_EXTENSIONS.iter().any(|x| x.eq_ignore_ascii_case(e)))
        })
        .collect();
    photos.sort();
    if photos.is_empty() {
        return Err(format!("--photos {}: no photos there ({})", dir.display(), PHOTO_EXTENSIONS.join(", ")));
    }
    Ok(photos)
}

/// Reconstructs every photo of `dir` and writes the pictures, `sheet.png` and `index.html` into `out_dir`. A photo
/// that intake refuses or that fails is a row with its message; the run goes on.
pub fn run_photos(dir: &Path, out_dir: &Path, options: &ReconstructOptions) -> Result<PhotoSheet, String> {
    check_options(options)?;
    let photos = photos_in(dir)?;
    std::fs::create_dir_all(out_dir).map_err(|e| format!("cannot create {}: {e}", out_dir.display()))?;
    let body = BodyModel::load_default().map_err(|e| format!("cannot load the body model: {e}"))?;
    let models = PersonModels::load_default().map_err(|e| format!("cannot load the person models: {e}"))?;
    let mut rows = Vec::new();
    let mut tiles = Vec::new();
    for (k, photo) in photos.iter().enumerate() {
        let stem = photo.file_stem().map_or("photo".into(), |s| s.to_string_lossy().into_owned());
        // Numbered, so two photos with the same stem (a.jpg, a.png) do not share a folder.
        let photo_dir = out_dir.join(format!("{:03}-{}", k + 1, sanitise(&stem)));
        std::fs::create_dir_all(&photo_dir).map_err(|e| format!("cannot create {}: {e}", photo_dir.display()))?;
        let started = Instant::now();
        let made = decode_photo_with(photo, &options.intake).and_then(|decoded| {
            avatar_from_photo(&models, &body, photo, &decoded, options, None).map(|m| (decoded, m))
        });
        let seconds = started.elapsed().as_secs_f64();
        let (outcome, tile) = match made {
            Ok((_, made)) => {
                let overlay = overlay(&made.input_image, &made.result.prior);
                let avatar = &made.result.avatar;
                let a_pose = avatar.posed_mesh(&body, &Pose::standard(&avatar.skeleton, StandardPose::APose));
                let views = LinearImage::hstack(&turntable(&a_pose, &avatar.albedo, 4, SHEET_ROW_PX, SHEET_ROW_PX));
                let views = views.to_srgb8();
                save(&photo_dir.join("input_overlay.png"), &overlay)?;
                save(&photo_dir.join("turntable.png"), &views)?;
                let tile = side_by_side(&[fit_height(&overlay, SHEET_ROW_PX), views]);
                eprintln!("{}: {} avatar, {:.2} m, {seconds:.1} s", photo.display(), made.result.kind, made.height_m);
                (Ok((made.result.kind.to_string(), made.height_m, made.notes)), tile)
            }
            Err(e) => {
                eprintln!("{}: {e}", photo.display());
                // The photo itself (when it decodes) beside a red panel: refused or failed.
                let thumb = thumbnail(photo, options.intake.max_decoded_pixels);
                let refused = image::RgbImage::from_pixel(SHEET_ROW_PX, SHEET_ROW_PX, image::Rgb([150, 20, 20]));
                (Err(e), side_by_side(&thumb.into_iter().chain([refused]).collect::<Vec<_>>()))
            }
        };
        tiles.push(tile);
        rows.push(PhotoRow { photo: photo.clone(), dir: photo_dir, seconds, outcome });
    }
    let sheet = out_dir.join("sheet.png");
    save(&sheet, &stacked(&tiles))?;
    let index = out_dir.join("index.html");
    crate::storage::write_atomically(&index, html_index(out_dir, &rows).as_bytes())
        .map_err(|e| format!("cannot write {}: {e}", index.display()))?;
    Ok(PhotoSheet { rows, sheet, index })
}

/// File-name-safe: letters, digits, `-` and `_` kept, the rest `_`.
fn sanitise(name: &str) -> String {
    name.chars().map(|c| if c.is_ascii_alphanumeric() || c == '-' || c == '_' { c } else { '_' }).collect()
}

fn save(path: &Path, image: &image::RgbImage) -> Result<(), String> {
    let mut png = Vec::new();
    image
        .write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
        .map_err(|e| format!("{}: {e}", path.display()))?;
    crate::storage::write_atomically(path, &png).map_err(|e| format!("cannot write {}: {e}", path.display()))
}

/// The photo as intake saw it: the person mask tinted green, its outline white, the landmarks the fit used
/// (visibility over 0.3) as red squares, the others as grey ones.
pub fn overlay(photo: &image::RgbImage, prior: &lifelike_core::body_prior::BodyPrior) -> image::RgbImage {
    let mask = &prior.mask;
    let mut out = photo.clone();
    let (w, h) = (photo.width().min(mask.width), photo.height().min(mask.height));
    let inside = |x: u32, y: u32| mask.inside[(y * mask.width + x) as usize];
    for y in 0..h {
        for x in 0..w {
            if !inside(x, y) {
                continue;
            }
            let edge = x == 0 || y == 0 || x + 1 == w || y + 1 == h || {
                !(inside(x - 1, y) && inside(x + 1, y) && inside(x, y - 1) && inside(x, y + 1))
            };
            let p = out.get_pixel_mut(x, y);
            *p = if edge {
                image::Rgb([255, 255, 255])
            } else {
                image::Rgb([p[0] - p[0] / 3, p[1] - p[1] / 3 + 85, p[2] - p[2] / 3])
            };
        }
    }
    let half = (photo.height() / 150).max(2) as i64;
    for l in &prior.landmarks.landmarks {
        let colour = if l.visibility > 0.3 { image::Rgb([255, 30, 30]) } else { image::Rgb([160, 160, 160]) };
        let (cx, cy) = (l.x.round() as i64, l.y.round() as i64);
        for y in cy - half..=cy + half {
            for x in cx - half..=cx + half {
                if (0..photo.width() as i64).contains(&x) && (0..photo.height() as i64).contains(&y) {
                    out.put_pixel(x as u32, y as u32, colour);
                }
            }
        }
    }
    out
}

/// The photo scaled to the sheet's row height, when it decodes and is not over intake's pixel limit (a refused
/// 144 MP photo is not decoded here either).
fn thumbnail(photo: &Path, max_pixels: u64) -> Option<image::RgbImage> {
    let reader = image::ImageReader::open(photo).ok()?.with_guessed_format().ok()?;
    let (w, h) = reader.into_dimensions().ok()?;
    if w as u64 * h as u64 > max_pixels {
        return None;
    }
    Some(fit_height(&image::open(photo).ok()?.to_rgb8(), SHEET_ROW_PX))
}

fn fit_height(image: &image::RgbImage, height: u32) -> image::RgbImage {
    let width = ((image.width() as f64 * height as f64 / image.height().max(1) as f64).round() as u32).max(1);
    image::imageops::resize(image, width, height, image::imageops::FilterType::Triangle)
}

fn side_by_side(images: &[image::RgbImage]) -> image::RgbImage {
    let width = images.iter().map(|i| i.width()).sum::<u32>().max(1);
    let height = images.iter().map(|i| i.height()).max().unwrap_or(1).max(1);
    let mut out = image::RgbImage::new(width, height);
    let mut x = 0;
    for i in images {
        image::imageops::replace(&mut out, i, x as i64, 0);
        x += i.width();
    }
    out
}

/// Rows one under the other, a 4-pixel grey gap between them, left-aligned on a dark ground.
fn stacked(rows: &[image::RgbImage]) -> image::RgbImage {
    const GAP: u32 = 4;
    let width = rows.iter().map(|i| i.width()).max().unwrap_or(1).max(1);
    let height = rows.iter().map(|i| i.height() + GAP).sum::<u32>().max(1);
    let mut out = image::RgbImage::from_pixel(width, height, image::Rgb([40, 40, 40]));
    let mut y = 0;
    for r in rows {
        image::imageops::replace(&mut out, r, 0, y as i64);
        y += r.height() + GAP;
    }
    out
}

fn escape(text: &str) -> String {
    text.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;").replace('"', "&quot;")
}

fn html_index(out_dir: &Path, rows: &[PhotoRow]) -> String {
    let relative = |p: &Path| escape(&p.strip_prefix(out_dir).unwrap_or(p).to_string_lossy());
    let mut html = String::from(
        "<!doctype html>\n<html><head><meta charset=\"utf-8\"><title>Lifelike: photos</title>\n<style>body{font-family:sans-serif;background:#222;color:#eee}\
         td{vertical-align:top;padding:4px}img{height:256px}.refused{color:#f88}</style></head><body>\n\
         <h1>Photos through <code>lifelike reconstruct</code></h1>\n<p><a href=\"sheet.png\">contact sheet</a></p>\n<table>\n\
         <tr><th>photo</th><th>what intake saw</th><th>avatar (front, left, back, right)</th><th>result</th></tr>\n",
    );
    for r in rows {
        let name = escape(&r.photo.file_name().unwrap_or_default().to_string_lossy());
        let (pictures, result) = match &r.outcome {
            Ok((kind, height, notes)) => (
                format!(
                    "<td><img src=\"{0}/input_overlay.png\"></td><td><img src=\"{0}/turntable.png\"></td>",
                    relative(&r.dir)
                ),
                format!(
                    "{} avatar, {height:.2} m tall, {:.1} s{}",
                    escape(kind),
                    r.seconds,
                    notes.iter().map(|n| format!("<br>{}", escape(n))).collect::<String>()
                ),
            ),
            Err(e) => ("<td></td><td></td>".to_string(), format!("<span class=\"refused\">{}</span>", escape(e))),
        };
        html.push_str(&format!("<tr><td>{name}</td>{pictures}<td>{result}</td></tr>\n"));
    }
    html.push_str("</table></body></html>\n");
    html
}
