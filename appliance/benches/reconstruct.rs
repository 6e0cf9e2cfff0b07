//! The whole reconstruction of a booth guest (fit + geometry stage + texture + rig + GLB export) at the booth
//! profile on simulated guests, against the issues' budgets (<= 60 s per guest, geometry <= 35 s, texture <= 15 s, peak RSS
//! <= 2 GB on 2 cores), with the geometry stage's steps/s and Ψ_g's points/s beside the field bench's roofline.
//! Prints figures, asserts nothing.

use lifelike_core::body::BodyModel;
use lifelike_core::body_prior::BodyPriorInput;
use lifelike_core::frame::FrameSource;
use lifelike_core::person::PersonModels;
use lifelike_core::pipeline::{StageOptions, reconstruct};
use lifelike_sim::{BoothConfig, CameraModel, SimulatedBooth, Wardrobe};
use std::time::Instant;

fn main() {
    rayon::ThreadPoolBuilder::new().num_threads(2).build_global().expect("rayon pool");
    let body = BodyModel::load_default().expect("body asset");
    let models = PersonModels::load_default().expect("person models (run `cargo xtask setup`)");
    for (seed, wardrobe, camera) in [
        (301, Wardrobe::Fitted, CameraModel::Webcam720p),
        (302, Wardrobe::Skirt, CameraModel::Webcam720p),
        (303, Wardrobe::Coat, CameraModel::OakD1080p),
    ] {
        let mut config = BoothConfig::new(seed, camera);
        config.wardrobe = Some(wardrobe);
        let mut booth = SimulatedBooth::new(&body, config);
        let plate = booth.clean_plate().unwrap();
        let frame = booth.grab().unwrap();
        let camera_model = frame.intrinsics.camera(booth.camera().world_to_camera);
        let input = BodyPriorInput {
            photo: &frame.rgb,
            clean_plate: Some(&plate.rgb),
            depth: frame.depth.as_ref(),
            camera: camera_model,
            texture_size: 1024,
        };
        let t = Instant::now();
        let options = StageOptions {
            lighting: lifelike_core::texture::Lighting::Known(booth.light()),
            ..StageOptions::default()
        };
        let run = reconstruct(&models, &body, &input, &options).expect("reconstruction");
        let glb = run.avatar.to_glb("bench").expect("GLB");
        let total = t.elapsed().as_secs_f64();
        println!(
            "guest {seed} ({}, {camera:?}): {} in {total:.1} s (budget 60 s), GLB {:.2} MB",
            wardrobe.name(),
            run.kind,
            glb.len() as f64 / 1e6
        );
        for (stage, d) in &run.timings {
            println!("  {stage:<24} {:>8.2} s", d.as_secs_f64());
        }
        if let Some(g) = &run.clothed {
            let r = &g.report;
            let [fwd, train] = r.field_points;
            println!(
                "  geometry ({}): {} + {} steps, {:.1} steps/s; field {:.1} s ({:.2} M points forward: {:.2} Mpt/s), MT {:.1} s, \
                 render + losses {:.1} s, backward + Adam {:.1} s ({:.2} M points trained); grid {} tets, fine {} tets; {} triangles{}",
                r.backend,
                r.steps_coarse,
                r.steps_fine,
                r.steps_per_second(),
                r.step_seconds[0],
                fwd as f64 / 1e6,
                fwd as f64 / 1e6 / r.step_seconds[0].max(1e-9),
                r.step_seconds[1],
                r.step_seconds[2],
                r.step_seconds[3],
                train as f64 / 1e6,
                r.grid_tets,
                r.fine_grid_tets,
                r.triangles,
                if r.stopped_by_time { " (stopped by the time budget)" } else { "" }
            );
        }
        if let Some(t) = &run.texture {
            let stage = run.timings.iter().find(|(s, _)| *s == "texture stage").map_or(0.0, |(_, d)| d.as_secs_f64());
            println!(
                "  texture: {stage:.1} s (budget 15 s), {} steps, {} charts at {:.0} texels/m, {:.0}% of texels seen, {} trusted pixels; {}",
                t.steps,
                t.charts,
                t.texels_per_metre,
                100.0 * t.seen_fraction,
                t.recon_pixels,
                t.timings.iter().map(|(n, d)| format!("{n} {:.2} s", d.as_secs_f64())).collect::<Vec<_>>().join(", ")
            );
        }
    }
    let peak = std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines().find(|l| l.starts_with("VmHWM:")).and_then(|l| l.split_whitespace().nth(1)?.parse::<f64>().ok())
        })
        .map_or(0.0, |kb| kb / 1024.0);
    println!(
        "peak RSS {peak:.0} MB (budget 2048 MB). Roofline for Ψ_g: see the field bench (`cargo bench -p lifelike-core --bench field`), \
         TeCH Ψ_g forward ~1.4 Mpt/s on this machine's 2 cores"
    );
}
