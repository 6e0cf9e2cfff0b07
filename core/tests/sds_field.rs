//! Score distillation alone drives a neural colour field towards the analytic denoiser's target, on the CPU
//! backend and on the wgpu backend (lavapipe in CI): TeCH's L_SDS through the fixture diffusion bundle, the
//! field a hash grid + MLP like Ψ_c, rendered at every pixel of a 64 x 64 view. Budgets are steps, never time.

use std::path::Path;

use glam::Vec3;
use lifelike_core::camera::Camera;
use lifelike_core::field::gpu::{GpuContext, GpuField};
use lifelike_core::field::{Activation, Adam, Field, FieldConfig, HashGridConfig, MlpConfig, Tape};
use lifelike_core::guidance::bundle::DiffusionBundle;
use lifelike_core::guidance::sds::{Sds, SdsConfig, srgb_encode};
use lifelike_core::guidance::{Guidance, SampledView};

const SIZE: usize = 64;
const STEPS: usize = 200;

fn fixtures() -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/fixtures")
}

fn target() -> Vec<f32> {
    let bytes = std::fs::read(fixtures().join("analytic_target_64.f32")).unwrap();
    bytes.chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect()
}

fn psnr(image_linear: &[f32], target: &[f32]) -> f64 {
    let n = image_linear.len() as f64;
    let mse: f64 =
        image_linear.iter().zip(target).map(|(x, t)| ((srgb_encode(*x) - t) as f64).powi(2)).sum::<f64>() / n;
    -10.0 * mse.max(1e-12).log10()
}

/// PSNR of the 8 x 8 block means: what the fixture's VAE (8 x 8 pooling, like SD's) lets the model see. Inside
/// a block the latent is blind, so the per-pixel PSNR of a smooth field stops where its blur of the block edges is.
fn block_psnr(image_linear: &[f32], target: &[f32]) -> f64 {
    let mean = |img: &[f32], bx: usize, by: usize, c: usize, encode: bool| -> f64 {
        let mut s = 0.0;
        for y in by * 8..by * 8 + 8 {
            for x in bx * 8..bx * 8 + 8 {
                let v = img[(y * SIZE + x) * 3 + c];
                s += if encode { srgb_encode(v) } else { v } as f64;
            }
        }
        s / 64.0
    };
    let mut mse = 0.0;
    let n = SIZE / 8;
    for by in 0..n {
        for bx in 0..n {
            for c in 0..3 {
                mse += (mean(image_linear, bx, by, c, true) - mean(target, bx, by, c, false)).powi(2);
            }
        }
    }
    -10.0 * (mse / (3 * n * n) as f64).max(1e-12).log10()
}

fn field() -> Field<f32> {
    let grid = HashGridConfig {
        dims: 2,
        levels: 8,
        features_per_level: 2,
        log2_table_size: 12,
        base_resolution: 4,
        max_resolution: 64,
    };
    let mlp = MlpConfig {
        inputs: 16,
        outputs: 3,
        width: 16,
        layers: 1,
        hidden: Activation::Relu,
        output: Activation::Sigmoid,
    };
    Field::<f32>::new(FieldConfig { grid, mlp }, 7).unwrap()
}

fn pixels() -> Vec<f32> {
    (0..SIZE * SIZE)
        .flat_map(|i| [((i % SIZE) as f32 + 0.5) / SIZE as f32, ((i / SIZE) as f32 + 0.5) / SIZE as f32])
        .collect()
}

fn sds() -> (Sds, SampledView) {
    let bundle = DiffusionBundle::load(&fixtures().join("diffusion")).unwrap();
    let sds = Sds::new(bundle, SdsConfig::paper("a sks woman, brown long hair".into()));
    let camera =
        Camera::look_at(Vec3::new(0.0, 1.0, 2.0), Vec3::new(0.0, 1.0, 0.0), Vec3::Y, SIZE as u32, SIZE as u32, 60.0);
    (sds, SampledView { camera, azimuth_deg: 0.0, face: false })
}

/// λ_SDS for this field: the fixture's gradient is about (x - target) in size.
const LAMBDA_SDS: f32 = 1.0;

#[test]
fn sds_alone_drives_a_colour_field_to_the_target_on_the_cpu() {
    let (mut sds, view) = sds();
    let target = target();
    let mut field = field();
    let mut adam = Adam::for_field(&field, 2e-2, 2e-2, 0.0);
    let x = pixels();
    let mut tape = Tape::default();
    let start = psnr(&field.forward(&x), &target);
    for step in 0..STEPS {
        field.forward_train(&x, &mut tape);
        let g = sds.sds_gradient(&tape.out, &view, false, step).expect("a gradient");
        let d: Vec<f32> = g.iter().map(|v| LAMBDA_SDS * v).collect();
        let mut grads = field.zero_grads();
        field.backward(&x, &mut tape, &d, &mut grads, None);
        adam.step_field(&mut field, &grads);
    }
    let out = field.forward(&x);
    let (end, blocks) = (psnr(&out, &target), block_psnr(&out, &target));
    eprintln!(
        "CPU field: PSNR {start:.2} dB -> {end:.2} dB in {STEPS} SDS steps ({blocks:.2} dB on 8 x 8 block means)"
    );
    assert!(end > start + 10.0 && blocks > 30.0, "PSNR {start:.2} -> {end:.2} dB, blocks {blocks:.2} dB");
}

#[test]
fn sds_alone_drives_a_colour_field_to_the_target_on_wgpu() {
    let ctx = GpuContext::new().unwrap_or_else(|e| panic!("the wgpu SDS test needs a GPU adapter: {e}"));
    let (mut sds, view) = sds();
    let target = target();
    let cpu = field();
    let mut adam = Adam::for_field(&cpu, 2e-2, 2e-2, 0.0);
    let x = pixels();
    let mut g = GpuField::new(&ctx, &cpu, SIZE * SIZE).unwrap();
    g.upload_points(&x);
    g.forward();
    let start = psnr(&g.read_outputs(), &target);
    for step in 0..STEPS {
        g.forward();
        let image = g.read_outputs();
        let grad = sds.sds_gradient(&image, &view, false, step).expect("a gradient");
        let d: Vec<f32> = grad.iter().map(|v| LAMBDA_SDS * v).collect();
        g.zero_grads();
        g.upload_d_out(&d);
        g.backward(false);
        g.adam_step(&mut adam);
    }
    g.forward();
    let out = g.read_outputs();
    let (end, blocks) = (psnr(&out, &target), block_psnr(&out, &target));
    eprintln!(
        "wgpu field ({}): PSNR {start:.2} dB -> {end:.2} dB in {STEPS} SDS steps ({blocks:.2} dB on 8 x 8 block means)",
        ctx.adapter_name()
    );
    assert!(end > start + 10.0 && blocks > 30.0, "PSNR {start:.2} -> {end:.2} dB, blocks {blocks:.2} dB");
}
