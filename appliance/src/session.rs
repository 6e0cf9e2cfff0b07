//! One guest's session: clean plate, photo, reconstruction (body prior, then TeCH's geometry stage), animated
//! GLB to the USB stick, and turntable renders beside the input photo.

use crate::storage::write_atomically;
use glam::Affine3A;
use lifelike_core::body::{BodyModel, Pose, StandardPose};
use lifelike_core::body_prior::BodyPriorInput;
use lifelike_core::frame::FrameSource;
use lifelike_core::image::LinearImage;
use lifelike_core::person::PersonModels;
use lifelike_core::pipeline::{Reconstruction, StageOptions, reconstruct};
use lifelike_core::render::turntable;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

pub struct SessionOptions {
    /// Where the input photo, mask and renders go.
    pub out_dir: PathBuf,
    /// The mounted USB stick (a folder).
    pub usb_dir: PathBuf,
    pub avatar_name: String,
    pub texture_size: u32,
    pub render_size: u32,
    pub stages: StageOptions,
}

pub struct Session<'a> {
    pub body: &'a BodyModel,
    pub models: &'a PersonModels,
    pub options: &'a SessionOptions,
}

pub struct SessionReport {
    pub steps: Vec<(&'static str, Duration)>,
    pub glb: PathBuf,
    pub glb_bytes: usize,
    pub images: Vec<PathBuf>,
    pub result: Option<Reconstruction>,
}

impl std::fmt::Display for SessionReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        if let Some(run) = &self.result {
            let r = &run.prior;
            let p = &r.fit.params;
            writeln!(
                f,
                "fitted body: gender {:.2} age {:.2} muscle {:.2} weight {:.2} height {:.2} proportions {:.2}; {} fit iterations; {:.0}% of the texture seen",
                p.gender,
                p.age,
                p.muscle,
                p.weight,
                p.height,
                p.proportions,
                r.fit.iterations,
                100.0 * r.texture.seen_fraction
            )?;
            writeln!(f, "avatar kind: {}", run.kind)?;
            if let Some(g) = &run.clothed {
                let r = &g.report;
                let optimise: f64 = r.timings.iter().map(|t| t.1.as_secs_f64()).sum();
                writeln!(
                    f,
                    "geometry stage ({} profile, guidance {}, on {}): {} + {} steps ({:.1}/s) on {} tets ({} after subdivision), {} triangles, {:.1} s{}",
                    r.profile,
                    r.guidance,
                    r.backend,
                    r.steps_coarse,
                    r.steps_fine,
                    r.steps_per_second(),
                    r.grid_tets,
                    r.fine_grid_tets,
                    r.triangles,
                    optimise,
                    if r.stopped_by_time { " (stopped by its time budget)" } else { "" }
                )?;
                writeln!(
                    f,
                    "  losses start -> end: L_sil {:.5} -> {:.5}, L_depth {:.5} -> {:.5}, L_lap {:.2e} -> {:.2e}; input-view IoU {:.3} -> {:.3}",
                    r.start.l_sil,
                    r.end.l_sil,
                    r.start.l_depth,
                    r.end.l_depth,
                    r.start.l_lap,
                    r.end.l_lap,
                    r.start.mask_iou,
                    r.end.mask_iou
                )?;
            }
        }
        for (step, time) in &self.steps {
            writeln!(f, "  {step:<28} {:>8.1} ms", time.as_secs_f64() * 1e3)?;
        }
        let total: Duration = self.steps.iter().map(|s| s.1).sum();
        writeln!(f, "  {:<28} {:>8.1} ms", "total", total.as_secs_f64() * 1e3)?;
        writeln!(f, "avatar: {} ({:.2} MB)", self.glb.display(), self.glb_bytes as f64 / 1e6)?;
        for image in &self.images {
            writeln!(f, "image: {}", image.display())?;
        }
        Ok(())
    }
}

fn write(path: &Path, bytes: &[u8]) -> Result<(), String> {
    write_atomically(path, bytes).map_err(|e| format!("cannot write {}: {e}", path.display()))
}

fn png(image: &LinearImage) -> Result<Vec<u8>, String> {
    image.encode_png().map_err(|e| e.to_string())
}

impl Session<'_> {
    pub fn run(&mut self, source: &mut dyn FrameSource, calibration: Affine3A) -> Result<SessionReport, String> {
        let o = self.options;
        let mut steps = Vec::new();
        let t = Instant::now();
        let plate = source.clean_plate().map_err(|e| format!("clean plate: {e}"))?;
        let frame = source.grab().map_err(|e| format!("capture: {e}"))?;
        steps.push(("capture (plate + photo)", t.elapsed()));

        let camera = frame.intrinsics.camera(calibration);
        let input = BodyPriorInput {
            photo: &frame.rgb,
            clean_plate: Some(&plate.rgb),
            depth: frame.depth.as_ref(),
            camera,
            texture_size: o.texture_size,
        };
        let result =
            reconstruct(self.models, self.body, &input, &o.stages).map_err(|e| format!("reconstruction: {e}"))?;
        steps.extend(result.timings.iter().cloned());

        let t = Instant::now();
        let glb = result.avatar.to_glb(&o.avatar_name).map_err(|e| format!("GLB export: {e}"))?;
        steps.push(("encode GLB", t.elapsed()));
        let t = Instant::now();
        std::fs::create_dir_all(&o.usb_dir).map_err(|e| format!("USB stick {}: {e}", o.usb_dir.display()))?;
        let glb_path = o.usb_dir.join(format!("{}.glb", o.avatar_name));
        write(&glb_path, &glb)?;
        steps.push(("write GLB to USB", t.elapsed()));

        let t = Instant::now();
        std::fs::create_dir_all(&o.out_dir).map_err(|e| format!("cannot create {}: {e}", o.out_dir.display()))?;
        let mut images = Vec::new();
        let mut save = |name: &str, bytes: Vec<u8>| -> Result<(), String> {
            let path = o.out_dir.join(name);
            write(&path, &bytes)?;
            images.push(path);
            Ok(())
        };
        let mut photo_png = Vec::new();
        frame
            .rgb
            .write_to(&mut std::io::Cursor::new(&mut photo_png), image::ImageFormat::Png)
            .map_err(|e| e.to_string())?;
        save("photo.png", photo_png)?;
        let person = &result.prior.mask;
        let mask = image::GrayImage::from_fn(person.width, person.height, |x, y| {
            image::Luma([255 * person.inside[(y * person.width + x) as usize] as u8])
        });
        let mut mask_png = Vec::new();
        mask.write_to(&mut std::io::Cursor::new(&mut mask_png), image::ImageFormat::Png).map_err(|e| e.to_string())?;
        save("mask.png", mask_png)?;
        let avatar = &result.avatar;
        let a_pose = avatar.posed_mesh(self.body, &Pose::standard(&avatar.skeleton, StandardPose::APose));
        let size = o.render_size;
        save("turntable.png", png(&LinearImage::hstack(&turntable(&a_pose, &avatar.albedo, 4, size, size)))?)?;
        save("albedo.png", png(&avatar.albedo)?)?;
        steps.push(("turntable renders", t.elapsed()));
        Ok(SessionReport { steps, glb: glb_path, glb_bytes: glb.len(), images, result: Some(result) })
    }
}
