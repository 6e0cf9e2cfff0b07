//! The wgpu backend of the neural fields against the CPU reference, on random batches (lavapipe in CI).
//! Without a Vulkan adapter these tests fail and say to run `cargo xtask setup`; they never skip.

use lifelike_core::field::gpu::{GpuContext, GpuField};
use lifelike_core::field::{Activation, Adam, Field, FieldConfig, FieldGrads, HashGridConfig, MlpConfig, Tape};
use lifelike_core::rng::SplitMix64;
use std::sync::OnceLock;

fn gpu() -> &'static GpuContext {
    static CTX: OnceLock<GpuContext> = OnceLock::new();
    CTX.get_or_init(|| GpuContext::new().unwrap_or_else(|e| panic!("wgpu field tests need a GPU adapter: {e}")))
}

/// Element-wise |gpu - cpu| <= rel · max(|cpu|, 1e-2 · max|cpu|): relative, with a floor for entries that are
/// small next to the rest of the batch (they are sums of larger terms that cancel, where the order of float
/// additions and the GPU's exp/log rounding dominate).
fn assert_close(what: &str, gpu: &[f32], cpu: &[f32], rel: f32) {
    assert_eq!(gpu.len(), cpu.len(), "{what}: lengths");
    let scale = cpu.iter().fold(0.0f32, |m, v| m.max(v.abs()));
    assert!(scale > 0.0, "{what}: all zero, the comparison would be vacuous");
    let (mut worst, mut worst_of_max) = (0.0f32, 0.0f32);
    for (i, (g, c)) in gpu.iter().zip(cpu).enumerate() {
        let err = (g - c).abs() / c.abs().max(1e-2 * scale);
        assert!(g.is_finite() && err <= rel, "{what}[{i}]: gpu {g} vs cpu {c} (scale {scale})");
        worst = worst.max(err);
        worst_of_max = worst_of_max.max((g - c).abs() / scale);
    }
    eprintln!(
        "{what}: {} values, worst element-wise {worst:.1e}, worst relative to the largest {worst_of_max:.1e}",
        cpu.len()
    );
}

fn configs() -> Vec<(&'static str, FieldConfig)> {
    let grid3 = HashGridConfig {
        dims: 3,
        levels: 8,
        features_per_level: 2,
        log2_table_size: 12,
        base_resolution: 4,
        max_resolution: 128,
    };
    let grid2 = HashGridConfig {
        dims: 2,
        levels: 6,
        features_per_level: 4,
        log2_table_size: 10,
        base_resolution: 8,
        max_resolution: 256,
    };
    vec![
        ("geometry-like", FieldConfig { mlp: MlpConfig::tech_geometry(16), grid: grid3.clone() }),
        ("colour-like", FieldConfig { mlp: MlpConfig::tech_colour(16), grid: grid3.clone() }),
        (
            "2D softplus x3",
            FieldConfig {
                mlp: MlpConfig {
                    inputs: 24,
                    outputs: 2,
                    width: 20,
                    layers: 3,
                    hidden: Activation::Softplus,
                    output: Activation::Softplus,
                },
                grid: grid2,
            },
        ),
    ]
}

/// Random points in and around the unit cube, with a few non-finite ones.
fn batch(n: usize, dims: usize, rng: &mut SplitMix64) -> Vec<f32> {
    let mut x: Vec<f32> = (0..n * dims).map(|_| rng.range(-0.05, 1.05)).collect();
    x[dims] = f32::NAN;
    x[3 * dims + 1] = f32::INFINITY;
    x
}

#[test]
fn gpu_forward_and_backward_match_the_cpu_on_random_batches() {
    let ctx = gpu();
    eprintln!("adapter: {}", ctx.adapter_name());
    for (k, (name, cfg)) in configs().into_iter().enumerate() {
        let mut field = Field::<f32>::new(cfg.clone(), 30 + k as u64).unwrap();
        let mut rng = SplitMix64::new(40 + k as u64);
        // Table entries of a trained field's size, so the MLP sees more than the 1e-4 initialisation.
        for v in field.grid.table.iter_mut() {
            *v = rng.range(-0.5, 0.5);
        }
        let n = 3000;
        let d = cfg.grid.dims as usize;
        let x = batch(n, d, &mut rng);
        let d_out: Vec<f32> = (0..n * cfg.mlp.outputs as usize).map(|_| rng.range(-1.0, 1.0)).collect();

        let mut tape = Tape::default();
        field.forward_train(&x, &mut tape);
        let mut grads = field.zero_grads();
        let mut d_x = vec![0.0; x.len()];
        field.backward(&x, &mut tape, &d_out, &mut grads, Some(&mut d_x));

        let mut g = GpuField::new(ctx, &field, 4096).unwrap();
        g.upload_points(&x);
        g.forward();
        assert_close(&format!("{name} outputs"), &g.read_outputs(), &tape.out, 1e-4);
        g.upload_d_out(&d_out);
        g.backward(true);
        let gg = g.read_grads();
        assert_close(&format!("{name} d_x"), &g.read_d_x(), &d_x, 1e-4);
        assert_close(&format!("{name} table gradient"), &gg.table, &grads.table, 1e-4);
        assert_close(&format!("{name} MLP gradient"), &gg.mlp, &grads.mlp, 1e-4);
        // Gradients accumulate across backward passes, as on the CPU; zeroing clears them.
        g.backward(false);
        let twice: Vec<f32> = grads.mlp.iter().map(|v| 2.0 * v).collect();
        assert_close(&format!("{name} MLP gradient, accumulated twice"), &g.read_grads().mlp, &twice, 1e-4);
        g.zero_grads();
        assert!(g.read_grads().table.iter().all(|v| *v == 0.0));
    }
}

#[test]
fn gpu_adam_matches_the_cpu_and_training_follows_the_same_path() {
    let ctx = gpu();
    let (_, cfg) = configs().remove(0);
    // One output: the end-to-end fit below has one target per point (Ψ_g's offset outputs are covered above).
    let cfg = FieldConfig { mlp: MlpConfig { outputs: 1, ..cfg.mlp }, grid: cfg.grid };
    let field = Field::<f32>::new(cfg.clone(), 3).unwrap();
    let mut rng = SplitMix64::new(5);

    // Adam alone, on the same gradients (some NaN, some zero in the sparse table group).
    let mut grads = FieldGrads {
        table: field.grid.table.iter().map(|_| if rng.next_f32() < 0.3 { 0.0 } else { rng.range(-1.0, 1.0) }).collect(),
        mlp: field.mlp.params.iter().map(|_| rng.range(-1.0, 1.0)).collect(),
    };
    grads.mlp[3] = f32::NAN;
    let mut cpu_field = field.clone();
    let mut cpu_adam = Adam::for_field(&field, 1e-2, 1e-3, 5e-4);
    let mut gpu_adam = cpu_adam.clone();
    let mut g = GpuField::new(ctx, &field, 1024).unwrap();
    for _ in 0..3 {
        cpu_adam.step_field(&mut cpu_field, &grads);
        g.upload_grads(&grads);
        g.adam_step(&mut gpu_adam);
    }
    let gf = g.read_field();
    assert_close("Adam table", &gf.grid.table, &cpu_field.grid.table, 1e-4);
    assert_close("Adam MLP", &gf.mlp.params, &cpu_field.mlp.params, 1e-4);
    g.read_adam(&mut gpu_adam);
    assert_close("Adam table m", &gpu_adam.m[0], &cpu_adam.m[0], 1e-4);
    assert_close("Adam MLP v", &gpu_adam.v[1], &cpu_adam.v[1], 1e-4);
    assert_eq!(gpu_adam.step, 3);
    assert!(
        gf.mlp.params[3] == cpu_field.mlp.params[3] && gf.mlp.params[3] == field.mlp.params[3],
        "NaN gradient skipped"
    );

    // End to end: fit a few steps of a smooth target on both backends. Adam normalises each step, so entries whose
    // gradient is near zero may step differently; the losses must still agree closely.
    let n = 2048;
    let x: Vec<f32> = (0..n * 3).map(|_| rng.next_f32()).collect();
    let target: Vec<f32> = x.chunks(3).map(|p| (p[0] - 0.5).hypot(p[1] - 0.5).hypot(p[2] - 0.5) - 0.3).collect();
    let mut cpu_field = field.clone();
    let mut cpu_adam = Adam::for_field(&field, 1e-2, 1e-2, 0.0);
    let mut gpu_adam = cpu_adam.clone();
    let mut g = GpuField::new(ctx, &field, n).unwrap();
    g.upload_points(&x);
    let mut tape = Tape::default();
    let mse = |y: &[f32]| y.iter().zip(&target).map(|(y, t)| ((y - t) as f64).powi(2)).sum::<f64>() / n as f64;
    let grad = |y: &[f32]| y.iter().zip(&target).map(|(y, t)| 2.0 * (y - t) / n as f32).collect::<Vec<f32>>();
    let mut losses = Vec::new();
    for _ in 0..8 {
        cpu_field.forward_train(&x, &mut tape);
        let mut cg = cpu_field.zero_grads();
        let d = grad(&tape.out);
        cpu_field.backward(&x, &mut tape, &d, &mut cg, None);
        cpu_adam.step_field(&mut cpu_field, &cg);

        g.forward();
        let y = g.read_outputs();
        g.upload_d_out(&grad(&y));
        g.zero_grads();
        g.backward(false);
        g.adam_step(&mut gpu_adam);
        losses.push((mse(&tape.out), mse(&y)));
    }
    eprintln!("losses (cpu, gpu): {losses:?}");
    assert!(losses.last().unwrap().0 < 0.5 * losses[0].0, "the fit makes progress");
    for (c, gl) in &losses {
        assert!((c - gl).abs() <= 1e-2 * c, "loss cpu {c} vs gpu {gl}");
    }
}
