//! Neural fields on the CPU: hand-written gradients against f64 finite differences, Adam, save/load,
//! NaN/out-of-cube handling and determinism. The fits are in field_fit.rs, the wgpu backend in field_gpu.rs.

use lifelike_core::field::adam::{self, Adam, AdamConfig, ParamGroup};
use lifelike_core::field::{Activation, Field, FieldConfig, HashGrid, HashGridConfig, Mlp, MlpConfig, Tape};
use lifelike_core::rng::SplitMix64;

/// A grid small enough for finite differences over every table entry, with dense and hashed levels.
fn small_grid(dims: u32) -> HashGridConfig {
    HashGridConfig {
        dims,
        levels: 4,
        features_per_level: 2,
        log2_table_size: 8,
        base_resolution: 2,
        max_resolution: 24,
    }
}

/// Random points whose coordinates sit at least `margin` (in cells) from every cell boundary of every level,
/// where the trilinear interpolation has its kinks.
fn interior_points(cfg: &HashGridConfig, n: usize, margin: f64, rng: &mut SplitMix64) -> Vec<f64> {
    let levels = cfg.layout();
    let mut out = Vec::new();
    while out.len() < n * cfg.dims as usize {
        let p: Vec<f64> = (0..cfg.dims).map(|_| rng.range(0.02, 0.98) as f64).collect();
        let clear = p.iter().all(|&v| {
            levels.iter().all(|l| {
                let f = (v * l.resolution as f64).fract();
                f > margin && f < 1.0 - margin
            })
        });
        if clear {
            out.extend(p);
        }
    }
    out
}

fn random(n: usize, lo: f32, hi: f32, rng: &mut SplitMix64) -> Vec<f64> {
    (0..n).map(|_| rng.range(lo, hi) as f64).collect()
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// Central difference of `loss` along each coordinate of `params`, compared with `analytic`.
fn check_gradient(what: &str, params: &mut [f64], analytic: &[f64], mut loss: impl FnMut(&[f64]) -> f64) {
    const H: f64 = 1e-6;
    let mut worst = 0.0f64;
    for i in 0..params.len() {
        let keep = params[i];
        params[i] = keep + H;
        let up = loss(params);
        params[i] = keep - H;
        let down = loss(params);
        params[i] = keep;
        let fd = (up - down) / (2.0 * H);
        let err = (analytic[i] - fd).abs() / (1.0 + fd.abs());
        worst = worst.max(err);
        assert!(err < 1e-7, "{what}[{i}]: analytic {} vs finite difference {fd}", analytic[i]);
    }
    assert!(analytic.iter().any(|g| *g != 0.0), "{what}: gradient is all zero, the check would be vacuous");
    eprintln!("{what}: {} entries, worst relative error {worst:.2e}", params.len());
}

#[test]
fn tech_configs_have_the_papers_levels() {
    let g = HashGridConfig::tech_geometry();
    let levels = g.layout();
    assert_eq!(levels.len(), 16);
    assert_eq!(levels[0].resolution, 16);
    assert_eq!(levels[15].resolution, 1024);
    assert!(levels.windows(2).all(|w| w[1].resolution > w[0].resolution && w[1].offset == w[0].offset + w[0].size));
    // Dense while (R+1)^3 fits in 2^19 entries, hashed with exactly 2^19 entries above.
    for l in &levels {
        assert_eq!(l.dense, (l.resolution as u64 + 1).pow(3) <= 1 << 19, "{l:?}");
        if !l.dense {
            assert_eq!(l.size, 1 << 19);
        }
    }
    let c = HashGridConfig::tech_colour().layout();
    assert_eq!(c[15].resolution, 2048);
    let geo = FieldConfig::tech_geometry();
    assert_eq!((geo.mlp.inputs, geo.mlp.width, geo.mlp.layers, geo.mlp.outputs), (32, 32, 3, 4));
    let col = FieldConfig::tech_colour();
    assert_eq!((col.mlp.layers, col.mlp.outputs, col.mlp.output), (2, 3, Activation::Sigmoid));
    assert!(HashGridConfig { dims: 4, ..g.clone() }.validate().is_err());
    assert!(HashGridConfig { max_resolution: 8, ..g }.validate().is_err());
}

#[test]
fn encoding_gradients_match_finite_differences_in_f64() {
    for dims in [2, 3] {
        let cfg = small_grid(dims);
        let mut rng = SplitMix64::new(10 + dims as u64);
        let mut grid = HashGrid::<f64>::new(cfg.clone(), 3).unwrap();
        // Larger entries than the 1e-4 initialisation so position gradients are well above rounding.
        for v in grid.table.iter_mut() {
            *v = rng.range(-1.0, 1.0) as f64;
        }
        assert!(grid.levels.iter().any(|l| l.dense) && grid.levels.iter().any(|l| !l.dense));
        let n = 12;
        let mut x = interior_points(&cfg, n, 1e-3, &mut rng);
        let w = grid.output_dim();
        let c = random(n * w, -1.0, 1.0, &mut rng);
        let mut g_table = vec![0.0; grid.table.len()];
        let mut g_x = vec![0.0; x.len()];
        grid.backward(&x, &c, Some(&mut g_table), Some(&mut g_x));

        let loss = |grid: &HashGrid<f64>, x: &[f64]| {
            let mut enc = vec![0.0; n * w];
            grid.encode(x, &mut enc);
            dot(&enc, &c)
        };
        let mut table = grid.table.clone();
        check_gradient(&format!("encoding d{dims} table"), &mut table, &g_table, |t| {
            let g = HashGrid::from_table(cfg.clone(), t.to_vec()).unwrap();
            loss(&g, &x)
        });
        let xs = x.clone();
        check_gradient(&format!("encoding d{dims} x"), &mut x, &g_x, |p| loss(&grid, p));
        assert_eq!(xs, x);
    }
}

#[test]
fn mlp_gradients_match_finite_differences_in_f64() {
    let variants = [
        (3, Activation::Relu, Activation::None),
        (2, Activation::Softplus, Activation::Sigmoid),
        (1, Activation::Relu, Activation::Softplus),
        (4, Activation::Sigmoid, Activation::Relu),
    ];
    for (k, &(layers, hidden, output)) in variants.iter().enumerate() {
        let cfg = MlpConfig { inputs: 5, outputs: 3, width: 7, layers, hidden, output };
        let mut rng = SplitMix64::new(100 + k as u64);
        let mlp = Mlp::<f64>::new(cfg.clone(), 7 + k as u64).unwrap();
        let n = 9;
        let mut x = random(n * 5, -1.5, 1.5, &mut rng);
        let c = random(n * 3, -1.0, 1.0, &mut rng);
        let mut h = vec![0.0; n * cfg.hidden_per_point()];
        let mut y = vec![0.0; n * 3];
        mlp.forward(&x, Some(&mut h), &mut y);
        let mut g = vec![0.0; mlp.params.len()];
        let mut g_x = vec![0.0; x.len()];
        mlp.backward(&x, &h, &y, &c, &mut g, Some(&mut g_x));

        let loss = |mlp: &Mlp<f64>, x: &[f64]| {
            let mut y = vec![0.0; n * 3];
            mlp.forward(x, None, &mut y);
            dot(&y, &c)
        };
        let mut params = mlp.params.clone();
        check_gradient(&format!("mlp {k} params"), &mut params, &g, |p| {
            loss(&Mlp::from_params(cfg.clone(), p.to_vec()).unwrap(), &x)
        });
        check_gradient(&format!("mlp {k} input"), &mut x, &g_x, |p| loss(&mlp, p));
    }
}

#[test]
fn field_gradients_match_finite_differences_in_f64() {
    let grid = small_grid(3);
    let mlp = MlpConfig {
        inputs: grid.output_dim() as u32,
        outputs: 2,
        width: 6,
        layers: 2,
        hidden: Activation::Softplus,
        output: Activation::None,
    };
    let cfg = FieldConfig { grid: grid.clone(), mlp };
    let mut rng = SplitMix64::new(21);
    let mut field = Field::<f64>::new(cfg.clone(), 5).unwrap();
    for v in field.grid.table.iter_mut() {
        *v = rng.range(-1.0, 1.0) as f64;
    }
    let n = 10;
    let mut x = interior_points(&grid, n, 1e-3, &mut rng);
    let c = random(n * 2, -1.0, 1.0, &mut rng);
    let mut tape = Tape::default();
    field.forward_train(&x, &mut tape);
    assert_eq!(tape.out, field.forward(&x), "training and inference forward agree");
    let mut grads = field.zero_grads();
    let mut g_x = vec![0.0; x.len()];
    field.backward(&x, &mut tape, &c, &mut grads, Some(&mut g_x));

    let loss = |f: &Field<f64>, x: &[f64]| dot(&f.forward(x), &c);
    let mut table = field.grid.table.clone();
    check_gradient("field table", &mut table, &grads.table, |t| {
        let mut f = field.clone();
        f.grid.table.copy_from_slice(t);
        loss(&f, &x)
    });
    let mut params = field.mlp.params.clone();
    check_gradient("field mlp", &mut params, &grads.mlp, |p| {
        let mut f = field.clone();
        f.mlp.params.copy_from_slice(p);
        loss(&f, &x)
    });
    check_gradient("field x", &mut x, &g_x, |p| loss(&field, p));
}

#[test]
fn sdf_normal_is_the_spatial_gradient() {
    let grid = small_grid(3);
    let cfg = FieldConfig {
        mlp: MlpConfig { outputs: 1, ..MlpConfig::tech_geometry(grid.output_dim() as u32) },
        grid: grid.clone(),
    };
    let mut rng = SplitMix64::new(4);
    let mut field = Field::<f64>::new(cfg, 2).unwrap();
    for v in field.grid.table.iter_mut() {
        *v = rng.range(-1.0, 1.0) as f64;
    }
    let x = interior_points(&grid, 6, 1e-3, &mut rng);
    let (values, grad) = field.value_and_gradient(&x);
    assert_eq!(values, field.forward(&x));
    for p in 0..6 {
        for a in 0..3 {
            let mut up = x[p * 3..p * 3 + 3].to_vec();
            let mut down = up.clone();
            up[a] += 1e-6;
            down[a] -= 1e-6;
            let fd = (field.forward(&up)[0] - field.forward(&down)[0]) / 2e-6;
            assert!(
                (fd - grad[p * 3 + a]).abs() < 1e-7 * (1.0 + fd.abs()),
                "point {p} axis {a}: {fd} vs {}",
                grad[p * 3 + a]
            );
        }
    }
}

#[test]
fn adam_follows_the_formula_with_weight_decay_per_group_and_sparse_tables() {
    let cfg = AdamConfig { beta1: 0.9, beta2: 0.99, epsilon: 1e-8 };
    let groups = vec![
        ParamGroup { name: "a".into(), len: 3, lr: 0.1, weight_decay: 0.5, sparse: false },
        ParamGroup { name: "b".into(), len: 2, lr: 0.01, weight_decay: 0.0, sparse: true },
    ];
    let mut opt = Adam::new(cfg, groups.clone());
    let mut a = vec![1.0f32, -2.0, 0.5];
    let mut b = vec![3.0f32, 4.0];
    // f64 reference of PyTorch's Adam with L2 weight decay.
    let mut ra: Vec<f64> = a.iter().map(|&v| v as f64).collect();
    let (mut ma, mut va) = (vec![0.0f64; 3], vec![0.0f64; 3]);
    let grads_a = [[0.3f32, -0.1, 0.0], [0.2, 0.4, -0.5], [f32::NAN, 0.1, 0.2]];
    let grads_b = [[0.0f32, 1.0], [0.0, -1.0], [f32::INFINITY, 0.5]];
    for t in 0..3 {
        opt.step(&mut [&mut a, &mut b], &[&grads_a[t], &grads_b[t]]);
        for i in 0..3 {
            let g = grads_a[t][i] as f64;
            if !g.is_finite() {
                continue;
            }
            let g = g + 0.5 * ra[i];
            ma[i] = 0.9 * ma[i] + 0.1 * g;
            va[i] = 0.99 * va[i] + 0.01 * g * g;
            let step = (t + 1) as i32;
            let mhat = ma[i] / (1.0 - 0.9f64.powi(step));
            let vhat = va[i] / (1.0 - 0.99f64.powi(step));
            ra[i] -= 0.1 * mhat / (vhat.sqrt() + 1e-8);
        }
    }
    for i in 0..3 {
        assert!((a[i] as f64 - ra[i]).abs() < 1e-5, "group a[{i}]: {} vs {}", a[i], ra[i]);
    }
    // Sparse group: entry 0 never had a finite non-zero gradient, so it never moved; entry 1 moved by about lr per step.
    assert_eq!(b[0], 3.0);
    assert!((b[1] - 4.0).abs() < 0.03 && b[1] != 4.0, "{}", b[1]);
    assert_eq!(opt.skipped_nonfinite, 2);
    assert_eq!(opt.step, 3);
    assert!(a.iter().chain(&b).all(|v| v.is_finite()));

    // The TeCH preset: η everywhere, λ_WD on the MLP only.
    let field = Field::<f32>::new(
        FieldConfig { grid: small_grid(3), mlp: MlpConfig { outputs: 1, ..MlpConfig::tech_geometry(8) } },
        1,
    )
    .unwrap();
    let tech = Adam::tech(&field);
    assert_eq!(tech.groups[0].lr, adam::ETA);
    assert_eq!((tech.groups[0].weight_decay, tech.groups[1].weight_decay), (0.0, adam::LAMBDA_WD));
}

#[test]
fn save_and_load_round_trip_parameters_and_optimiser_state() {
    let cfg = FieldConfig { grid: small_grid(3), mlp: MlpConfig { outputs: 1, ..MlpConfig::tech_geometry(8) } };
    let mut field = Field::<f32>::new(cfg, 9).unwrap();
    let mut opt = Adam::tech(&field);
    let mut rng = SplitMix64::new(1);
    let x: Vec<f32> = (0..64 * 3).map(|_| rng.next_f32()).collect();
    let mut tape = Tape::default();
    let train = |field: &mut Field<f32>, opt: &mut Adam, tape: &mut Tape<f32>| {
        field.forward_train(&x, tape);
        let d: Vec<f32> = tape.out.iter().map(|y| 2.0 * (y - 0.25)).collect();
        let mut g = field.zero_grads();
        field.backward(&x, tape, &d, &mut g, None);
        opt.step_field(field, &g);
    };
    for _ in 0..3 {
        train(&mut field, &mut opt, &mut tape);
    }
    let (fb, ob) = (field.to_bytes(), opt.to_bytes());
    let mut field2 = Field::from_bytes(&fb).unwrap();
    let mut opt2 = Adam::from_bytes(&ob).unwrap();
    assert_eq!(field2.grid.table, field.grid.table);
    assert_eq!(field2.mlp.params, field.mlp.params);
    assert_eq!((opt2.step, &opt2.m, &opt2.v, &opt2.groups), (opt.step, &opt.m, &opt.v, &opt.groups));
    // Resuming from the saved state continues exactly as if never interrupted.
    train(&mut field, &mut opt, &mut tape);
    train(&mut field2, &mut opt2, &mut tape);
    assert_eq!(field2.grid.table, field.grid.table);
    assert_eq!(field2.mlp.params, field.mlp.params);

    for (bytes, what) in [(&fb[..fb.len() - 1], "truncated"), (&ob[..], "wrong magic"), (&fb[..5], "too short")] {
        let err = Field::from_bytes(bytes).unwrap_err().to_string();
        assert!(err.contains("field parameters"), "{what}: {err}");
    }
    let mut bad = ob.clone();
    bad.push(0);
    assert!(Adam::from_bytes(&bad).unwrap_err().to_string().contains("Adam state"));
}

#[test]
fn nan_inf_and_outside_points_give_defined_results_and_finite_parameters() {
    let cfg = FieldConfig { grid: small_grid(3), mlp: MlpConfig { outputs: 1, ..MlpConfig::tech_geometry(8) } };
    let mut field = Field::<f32>::new(cfg, 3).unwrap();
    let mut rng = SplitMix64::new(8);
    for v in field.grid.table.iter_mut() {
        *v = rng.range(-0.5, 0.5);
    }
    let nan = f32::NAN;
    let inf = f32::INFINITY;
    #[rustfmt::skip]
    let x = vec![
        0.3, 0.4, 0.5,      // inside
        nan, 0.4, 0.5,      // NaN: masked
        0.3, inf, 0.5,      // inf: masked
        -0.5, 0.4, 1.7,     // outside: clamped onto the cube
        0.0, 0.4, 1.0,      // the clamped point itself
        -inf, -inf, -inf,
    ];
    let out = field.forward(&x);
    assert!(out.iter().all(|v| v.is_finite()), "{out:?}");
    assert_eq!(out[3], out[4], "outside points take the value of their clamped point");
    let masked = field.mlp.clone();
    let mut zero_in = [0.0f32; 1];
    masked.forward(&[0.0; 8], None, &mut zero_in);
    assert_eq!(out[1], zero_in[0], "a masked point encodes to zeros");
    assert_eq!(out[2], zero_in[0]);

    let (_, grad) = field.value_and_gradient(&x);
    assert!(grad.iter().all(|v| v.is_finite()));
    assert_eq!(&grad[9..12], &[0.0, grad[10], 0.0], "no gradient along clamped axes");
    assert_eq!(&grad[15..18], &[0.0; 3]);
    assert!(grad[10] != 0.0);

    // Training on such a batch (with a NaN target too) keeps every parameter finite.
    let mut opt = Adam::tech(&field);
    let mut tape = Tape::default();
    for step in 0..3 {
        field.forward_train(&x, &mut tape);
        let mut d: Vec<f32> = tape.out.iter().map(|y| 2.0 * (y - 0.1)).collect();
        if step == 1 {
            d[0] = f32::NAN;
        }
        let mut g = field.zero_grads();
        let mut d_x = vec![0.0; x.len()];
        field.backward(&x, &mut tape, &d, &mut g, Some(&mut d_x));
        opt.step_field(&mut field, &g);
    }
    assert!(field.grid.table.iter().chain(&field.mlp.params).all(|v| v.is_finite()));
    assert!(opt.skipped_nonfinite > 0);
}

#[test]
fn cpu_results_are_identical_for_any_thread_count() {
    let cfg = FieldConfig {
        grid: HashGridConfig { log2_table_size: 12, max_resolution: 64, levels: 6, ..small_grid(3) },
        mlp: MlpConfig { outputs: 1, ..MlpConfig::tech_geometry(12) },
    };
    let field = Field::<f32>::new(cfg, 17).unwrap();
    let mut rng = SplitMix64::new(2);
    let n = 5000;
    let x: Vec<f32> = (0..n * 3).map(|_| rng.next_f32()).collect();
    let d: Vec<f32> = (0..n).map(|_| rng.range(-1.0, 1.0)).collect();
    let run = |threads: usize| {
        rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap().install(|| {
            let mut tape = Tape::default();
            field.forward_train(&x, &mut tape);
            let mut g = field.zero_grads();
            let mut d_x = vec![0.0; x.len()];
            field.backward(&x, &mut tape, &d, &mut g, Some(&mut d_x));
            (tape.out, g.table, g.mlp, d_x)
        })
    };
    let one = run(1);
    let three = run(3);
    assert!(one == three, "results differ between 1 and 3 threads");
}
