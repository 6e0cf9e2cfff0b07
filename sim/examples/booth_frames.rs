//! Writes what the simulated booth sees, for a person to look at:
//! `cargo run --release -p lifelike-sim --example booth_frames -- SEED [webcam|oak] [OUT_DIR] [WARDROBE]`
//! -> photo.png, clean_plate.png, mask.png (ground truth), depth.png (OAK only; 0 = hole, black), subject.glb,
//! turntable.png (the ground-truth mesh from 4 sides). WARDROBE: fitted (default), skirt, dress, coat,
//! loose-trousers, hair.

use lifelike_core::body::BodyModel;
use lifelike_core::frame::FrameSource;
use lifelike_core::image::LinearImage;
use lifelike_core::render::shade::turntable;
use lifelike_sim::{BoothConfig, CameraModel, SimulatedBooth, Wardrobe};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let seed = args.first().map(|s| s.parse()).transpose()?.unwrap_or(1);
    let camera =
        if args.get(1).map(String::as_str) == Some("oak") { CameraModel::OakD1080p } else { CameraModel::Webcam720p };
    let wardrobe = match args.get(3) {
        Some(name) => Some(Wardrobe::from_name(name).ok_or_else(|| format!("unknown wardrobe {name:?}"))?),
        None => None,
    };
    let default_out = format!("out/sim/{seed}{}", wardrobe.map_or(String::new(), |w| format!("-{}", w.name())));
    let out = std::path::PathBuf::from(args.get(2).cloned().unwrap_or(default_out));
    std::fs::create_dir_all(&out)?;
    let model = BodyModel::load_default()?;
    let t = std::time::Instant::now();
    let mut config = BoothConfig::new(seed, camera);
    config.wardrobe = wardrobe;
    let mut booth = SimulatedBooth::new(&model, config);
    println!("{} set up in {:.0} ms", booth.describe(), t.elapsed().as_secs_f64() * 1e3);
    let subject = booth.subject().expect("a sampled guest");
    println!(
        "wardrobe {}: ground-truth mesh {} vertices, {} triangles",
        subject.wardrobe().name(),
        subject.mesh.positions.len(),
        subject.mesh.triangles.len()
    );
    for g in &subject.garments {
        let (lo, hi) = g.positions.iter().fold((glam::Vec3::MAX, glam::Vec3::MIN), |(l, h), &p| (l.min(p), h.max(p)));
        println!(
            "  {}: {} vertices, {} triangles, y {:.3}..{:.3} m, width {:.3} m, depth {:.3} m",
            g.name,
            g.positions.len(),
            g.triangles.len(),
            lo.y,
            hi.y,
            hi.x - lo.x,
            hi.z - lo.z
        );
    }
    let views = turntable(&subject.mesh, &subject.albedo, 4, 360, 640);
    LinearImage::hstack(&views).to_srgb8().save(out.join("turntable.png"))?;
    let plate = booth.clean_plate()?;
    let frame = booth.grab()?;
    frame.rgb.save(out.join("photo.png"))?;
    plate.rgb.save(out.join("clean_plate.png"))?;
    let truth = booth.ground_truth();
    let mask = image::GrayImage::from_fn(frame.intrinsics.width, frame.intrinsics.height, |x, y| {
        image::Luma([if truth.mask[(y * frame.intrinsics.width + x) as usize] { 255 } else { 0 }])
    });
    mask.save(out.join("mask.png"))?;
    if let Some(depth) = &frame.depth {
        // 0.5 m black .. 5 m white, holes black.
        let img = image::GrayImage::from_fn(depth.width, depth.height, |x, y| {
            image::Luma([depth.metres(x, y).map_or(0, |m| (((m - 0.5) / 4.5).clamp(0.0, 1.0) * 254.0) as u8 + 1)])
        });
        img.save(out.join("depth.png"))?;
    }
    std::fs::write(out.join("subject.glb"), booth.ground_truth_glb()?)?;
    println!("wrote {}", out.display());
    Ok(())
}
