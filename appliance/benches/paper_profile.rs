//! The `paper` profile's cost on this machine: both stages at the appendix's grid, fields, render sizes and
//! weights, with score distillation through a diffusion bundle, on a shortened schedule; the time per step of
//! each phase, the time per SDS step, and what the full schedule (L_init 300, 5000 coarse + 5000 fine geometry
//! steps, 7000 texture steps) would take at those rates. Prints figures, asserts nothing.
//!
//! `LIFELIKE_DIFFUSION=DIR` names the bundle (default: the project's fixture, an analytic denoiser: its UNet
//! costs next to nothing, so the figures are the stages' own cost; a real export adds its SDS step time).

use lifelike_core::body::BodyModel;
use lifelike_core::body_prior::BodyPriorInput;
use lifelike_core::frame::FrameSource;
use lifelike_core::geometry::GeometryProfile;
use lifelike_core::guidance::bundle::DiffusionBundle;
use lifelike_core::guidance::sds::{Sds, SdsConfig};
use lifelike_core::person::PersonModels;
use lifelike_core::pipeline::{StageOptions, reconstruct_guided};
use lifelike_core::texture::{Lighting, TextureProfile};
use lifelike_sim::{BoothConfig, CameraModel, SimulatedBooth};
use std::path::PathBuf;
use std::time::Duration;

/// Steps run of each phase: enough for a steady rate, few enough for minutes.
const COARSE: usize = 20;
const FINE: usize = 20;
const TEXTURE: usize = 30;

fn seconds(timings: &[(&'static str, Duration)], name: &str) -> f64 {
    timings.iter().filter(|(n, _)| *n == name).map(|(_, d)| d.as_secs_f64()).sum()
}

fn main() {
    rayon::ThreadPoolBuilder::new().num_threads(2).build_global().expect("rayon pool");
    let body = BodyModel::load_default().expect("body asset");
    let models = PersonModels::load_default().expect("person models (run `cargo xtask setup`)");
    let bundle_dir = std::env::var_os("LIFELIKE_DIFFUSION")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../models/fixtures/diffusion"));
    let bundle = DiffusionBundle::load(&bundle_dir).expect("the diffusion bundle");
    let mut sds = Sds::new(bundle, SdsConfig::paper("a sks person".into()));

    let mut booth = SimulatedBooth::new(&body, BoothConfig::new(101, CameraModel::Webcam720p));
    let plate = booth.clean_plate().unwrap();
    let frame = booth.grab().unwrap();
    let input = BodyPriorInput {
        photo: &frame.rgb,
        clean_plate: Some(&plate.rgb),
        depth: frame.depth.as_ref(),
        camera: frame.intrinsics.camera(booth.camera().world_to_camera),
        texture_size: 1024,
    };
    let paper_geometry = GeometryProfile::paper();
    let paper_texture = TextureProfile::paper();
    let options = StageOptions {
        geometry: Some(GeometryProfile { t_coarse: COARSE, t_fine: FINE, ..paper_geometry.clone() }),
        texture: Some(TextureProfile { steps: TEXTURE, steps_cd: TEXTURE / 3, ..paper_texture.clone() }),
        lighting: Lighting::Known(booth.light()),
        ..StageOptions::default()
    };
    let run = reconstruct_guided(&models, &body, &input, &options, &mut sds).expect("reconstruction");
    let g = &run.clothed.as_ref().expect("the geometry stage ran").report;
    let t = run.texture.as_ref().expect("the texture stage ran");

    let setup = seconds(&g.timings, "prior + shell + grid");
    let l_init = seconds(&g.timings, "L_init");
    let coarse = seconds(&g.timings, "optimise coarse") / g.steps_coarse.max(1) as f64;
    let geometry_total = seconds(&run.timings, "geometry stage");
    let fine_total = geometry_total
        - setup
        - l_init
        - seconds(&g.timings, "optimise coarse")
        - seconds(&g.timings, "subdivide")
        - seconds(&g.timings, "extract");
    let fine = fine_total / g.steps_fine.max(1) as f64;
    let texture_opt = seconds(&t.timings, "Ψ_c optimisation");
    let texture_other = seconds(&run.timings, "texture stage") - texture_opt;
    let texture = texture_opt / t.steps.max(1) as f64;
    let sds_ms = sds.step_times.iter().map(|d| d.as_secs_f64()).sum::<f64>() * 1e3 / sds.step_times.len().max(1) as f64;
    println!(
        "paper profile, guest 101 (webcam), guidance {}: grid {} tets (fine {}), {} + {} geometry steps, {} texture steps",
        lifelike_core::guidance::Guidance::name(&sds),
        g.grid_tets,
        g.fine_grid_tets,
        g.steps_coarse,
        g.steps_fine,
        t.steps
    );
    println!("  setup (prior, shell, grid)  {setup:>8.1} s");
    println!("  L_init ({} steps)          {l_init:>8.1} s", paper_geometry.init_steps);
    println!("  coarse step                 {:>8.3} s", coarse);
    println!("  fine step                   {:>8.3} s", fine);
    println!("  texture step                {:>8.3} s (setup and bake {texture_other:.1} s)", texture);
    println!("  SDS step                    {sds_ms:>8.2} ms ({} steps)", sds.step_times.len());
    let full = setup
        + l_init
        + coarse * paper_geometry.t_coarse as f64
        + fine * paper_geometry.t_fine as f64
        + texture * paper_texture.steps as f64
        + texture_other;
    println!(
        "  the full schedule ({} + {} + {} steps) at these rates: {:.1} h on this machine",
        paper_geometry.t_coarse,
        paper_geometry.t_fine,
        paper_texture.steps,
        full / 3600.0
    );
}
