//! The acceptance fits of the neural fields on the CPU backend: a 512² photo-like image to PSNR >= 30 dB, and the
//! SDF of an analytic mannequin to a mean |SDF error| <= 2 mm near its surface. Budgets are steps, never time.

use lifelike_core::field::{Activation, Adam, Field, FieldConfig, HashGridConfig, MlpConfig, Tape};
use lifelike_core::rng::SplitMix64;

// ---------------------------------------------------------------------------------------------------------------
// A photo-like test image: sky and ground, lit spheres with highlights, a poster with fine print, grain.

const SIZE: usize = 512;

fn smoothstep(e0: f32, e1: f32, x: f32) -> f32 {
    let t = ((x - e0) / (e1 - e0)).clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

/// Hash-based value noise in [0, 1) on an integer lattice, smoothly interpolated.
fn value_noise(x: f32, y: f32, seed: u32) -> f32 {
    let lattice = |i: i32, j: i32| {
        let mut h = (i as u32).wrapping_mul(0x8da6_b343)
            ^ (j as u32).wrapping_mul(0xd816_3841)
            ^ seed.wrapping_mul(0xcb1a_b31f);
        h ^= h >> 13;
        h = h.wrapping_mul(0x5bd1_e995);
        h ^= h >> 15;
        (h & 0xffff) as f32 / 65536.0
    };
    let (i, j) = (x.floor() as i32, y.floor() as i32);
    let (fx, fy) = (smoothstep(0.0, 1.0, x.fract()), smoothstep(0.0, 1.0, y.fract()));
    let a = lattice(i, j) * (1.0 - fx) + lattice(i + 1, j) * fx;
    let b = lattice(i, j + 1) * (1.0 - fx) + lattice(i + 1, j + 1) * fx;
    a * (1.0 - fy) + b * fy
}

fn photo_like_image() -> Vec<[f32; 3]> {
    let mut img = vec![[0.0f32; 3]; SIZE * SIZE];
    let spheres = [
        ([150.0f32, 330.0], 80.0f32, [0.8f32, 0.25, 0.2]),
        ([330.0, 360.0], 55.0, [0.2, 0.5, 0.8]),
        ([420.0, 250.0], 35.0, [0.9, 0.8, 0.3]),
    ];
    let light = {
        let l = [-0.5f32, -0.6, 0.62];
        let n = (l[0] * l[0] + l[1] * l[1] + l[2] * l[2]).sqrt();
        [l[0] / n, l[1] / n, l[2] / n]
    };
    for y in 0..SIZE {
        for x in 0..SIZE {
            let (fx, fy) = (x as f32 + 0.5, y as f32 + 0.5);
            // Sky above the horizon (y = 200), textured ground below with a soft band of clouds.
            let mut c = if fy < 200.0 {
                let t = fy / 200.0;
                let cloud = smoothstep(
                    0.55,
                    0.8,
                    0.6 * value_noise(fx / 40.0, fy / 18.0, 1) + 0.4 * value_noise(fx / 12.0, fy / 7.0, 2),
                );
                let sky = [0.35 + 0.3 * t, 0.55 + 0.25 * t, 0.9 - 0.1 * t];
                [sky[0] + (0.95 - sky[0]) * cloud, sky[1] + (0.95 - sky[1]) * cloud, sky[2] + (0.97 - sky[2]) * cloud]
            } else {
                let depth = (fy - 200.0) / 312.0;
                let grain = 0.5 * value_noise(fx / 6.0, fy / 3.0, 3) + 0.5 * value_noise(fx / 2.0, fy / 1.5, 4);
                let g = 0.25 + 0.2 * depth + 0.12 * grain;
                [g * 1.1, g * 0.95, g * 0.7]
            };
            // A poster with stripes and lines of "print".
            if (40.0..200.0).contains(&fx) && (60.0..170.0).contains(&fy) {
                let stripe = if ((fx / 5.0) as i32) % 2 == 0 { 0.85 } else { 0.7 };
                c = [stripe, stripe * 0.95, 0.6];
                let line = ((fy - 60.0) / 9.0) as i32;
                let word = value_noise(fx / 7.0, line as f32 * 3.0, 5) > 0.45;
                if (fy - 60.0) % 9.0 < 4.0 && word && fx > 50.0 && fx < 190.0 && line > 1 {
                    c = [0.1, 0.1, 0.15];
                }
            }
            // Lit spheres with a shadow on the ground.
            for (centre, r, albedo) in &spheres {
                let shadow = ((fx - centre[0] - 0.4 * r) / (1.2 * r)).powi(2)
                    + ((fy - centre[1] - 0.9 * r) / (0.25 * r)).powi(2);
                if shadow < 1.0 && fy > 200.0 {
                    let s = 1.0 - 0.5 * smoothstep(1.0, 0.3, shadow);
                    c = [c[0] * s, c[1] * s, c[2] * s];
                }
                let (dx, dy) = ((fx - centre[0]) / r, (fy - centre[1]) / r);
                let d2 = dx * dx + dy * dy;
                if d2 < 1.0 {
                    let n = [dx, dy, (1.0 - d2).sqrt()];
                    let lambert = (n[0] * light[0] + n[1] * light[1] + n[2] * light[2]).max(0.0);
                    let h = [light[0], light[1], light[2] + 1.0];
                    let hn = (h[0] * h[0] + h[1] * h[1] + h[2] * h[2]).sqrt();
                    let spec = ((n[0] * h[0] + n[1] * h[1] + n[2] * h[2]) / hn).max(0.0).powi(40);
                    c = [0, 1, 2].map(|k| albedo[k] * (0.15 + 0.85 * lambert) + 0.6 * spec);
                }
            }
            img[y * SIZE + x] = c.map(|v| v.clamp(0.0, 1.0));
        }
    }
    img
}

fn psnr(mse: f64) -> f64 {
    -10.0 * mse.log10()
}

#[test]
fn image_fit_reaches_30_db_psnr() {
    const STEPS: usize = 40;
    let img = photo_like_image();
    let grid = HashGridConfig {
        dims: 2,
        levels: 16,
        features_per_level: 2,
        log2_table_size: 18,
        base_resolution: 16,
        max_resolution: 512,
    };
    let mlp = MlpConfig {
        inputs: 32,
        outputs: 3,
        width: 32,
        layers: 1,
        hidden: Activation::Relu,
        output: Activation::Sigmoid,
    };
    let mut field = Field::<f32>::new(FieldConfig { grid, mlp }, 1).unwrap();
    let mut opt = Adam::for_field(&field, 3e-2, 3e-2, 0.0);
    let x: Vec<f32> = (0..SIZE * SIZE)
        .flat_map(|i| [((i % SIZE) as f32 + 0.5) / SIZE as f32, ((i / SIZE) as f32 + 0.5) / SIZE as f32])
        .collect();
    let target: Vec<f32> = img.iter().flatten().copied().collect();
    let mut tape = Tape::default();
    let mut grads = field.zero_grads();
    let n = target.len() as f32;
    let mut last = 0.0;
    // Full-batch steps: every pixel every step.
    for step in 0..STEPS {
        field.forward_train(&x, &mut tape);
        let d: Vec<f32> = tape.out.iter().zip(&target).map(|(y, t)| 2.0 * (y - t) / n).collect();
        let mse = tape.out.iter().zip(&target).map(|(y, t)| ((y - t) as f64).powi(2)).sum::<f64>() / n as f64;
        last = psnr(mse);
        if step % 10 == 0 {
            eprintln!("image step {step}: PSNR {last:.2} dB");
        }
        grads.zero();
        field.backward(&x, &mut tape, &d, &mut grads, None);
        opt.step_field(&mut field, &grads);
    }
    let out = field.forward(&x);
    let mse = out.iter().zip(&target).map(|(y, t)| ((y - t) as f64).powi(2)).sum::<f64>() / n as f64;
    eprintln!(
        "image fit: {STEPS} full-batch steps of {} pixels: PSNR {:.2} dB (step before: {last:.2})",
        SIZE * SIZE,
        psnr(mse)
    );
    assert!(psnr(mse) >= 30.0, "PSNR {:.2} dB after {STEPS} steps", psnr(mse));
}

// ---------------------------------------------------------------------------------------------------------------
// The SDF of an analytic mannequin (smooth union of capsules, metres), standing in the cube [-1, 1]³ m, which the
// field sees as the unit cube.

fn capsule(p: [f32; 3], a: [f32; 3], b: [f32; 3], r: f32) -> f32 {
    let pa = [p[0] - a[0], p[1] - a[1], p[2] - a[2]];
    let ba = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
    let h = ((pa[0] * ba[0] + pa[1] * ba[1] + pa[2] * ba[2]) / (ba[0] * ba[0] + ba[1] * ba[1] + ba[2] * ba[2]))
        .clamp(0.0, 1.0);
    let d = [pa[0] - ba[0] * h, pa[1] - ba[1] * h, pa[2] - ba[2] * h];
    (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt() - r
}

/// Polynomial smooth minimum (blend radius k).
fn smin(a: f32, b: f32, k: f32) -> f32 {
    let h = (0.5 + 0.5 * (b - a) / k).clamp(0.0, 1.0);
    b + (a - b) * h - k * h * (1.0 - h)
}

fn mannequin_sdf(p: [f32; 3]) -> f32 {
    let mut d = ((p[0]).powi(2) + (p[1] - 0.72).powi(2) + (p[2] - 0.01).powi(2)).sqrt() - 0.105;
    let mut add = |e: f32| d = smin(d, e, 0.04);
    add(capsule(p, [0.0, 0.54, 0.0], [0.0, 0.64, 0.0], 0.05));
    for s in [-1.0f32, 1.0] {
        add(capsule(p, [0.075 * s, 0.08, 0.0], [0.08 * s, 0.42, 0.0], 0.12));
        add(capsule(p, [0.2 * s, 0.45, 0.0], [0.36 * s, 0.2, 0.02], 0.048));
        add(capsule(p, [0.36 * s, 0.2, 0.02], [0.48 * s, -0.02, 0.06], 0.04));
        add(capsule(p, [0.1 * s, 0.0, 0.0], [0.12 * s, -0.42, 0.01], 0.075));
        add(capsule(p, [0.12 * s, -0.42, 0.01], [0.12 * s, -0.82, -0.02], 0.052));
        add(capsule(p, [0.12 * s, -0.86, -0.02], [0.13 * s, -0.88, 0.12], 0.035));
    }
    d
}

/// Unit-cube coordinates of a world point and back.
fn to_unit(p: [f32; 3]) -> [f32; 3] {
    p.map(|v| 0.5 * v + 0.5)
}

/// Points near the surface (|sdf| < band) and a share anywhere in the cube, as unit-cube coordinates with the SDF.
fn sample(n: usize, band: f32, uniform_share: f32, rng: &mut SplitMix64) -> (Vec<f32>, Vec<f32>) {
    let (mut x, mut sdf) = (Vec::with_capacity(n * 3), Vec::with_capacity(n));
    while sdf.len() < n {
        let anywhere = rng.next_f32() < uniform_share;
        let p = if anywhere {
            [rng.range(-1.0, 1.0), rng.range(-1.0, 1.0), rng.range(-1.0, 1.0)]
        } else {
            [rng.range(-0.6, 0.6), rng.range(-0.95, 0.85), rng.range(-0.22, 0.22)]
        };
        let d = mannequin_sdf(p);
        if anywhere || d.abs() < band {
            x.extend(to_unit(p));
            sdf.push(d);
        }
    }
    (x, sdf)
}

#[test]
fn sdf_fit_of_a_mannequin_is_within_2_mm_near_the_surface() {
    const STEPS: usize = 300;
    const BATCH: usize = 1 << 11;
    let grid = HashGridConfig {
        dims: 3,
        levels: 12,
        features_per_level: 2,
        log2_table_size: 16,
        base_resolution: 16,
        max_resolution: 128,
    };
    let mut field = Field::<f32>::new(
        FieldConfig { mlp: MlpConfig { outputs: 1, ..MlpConfig::tech_geometry(grid.output_dim() as u32) }, grid },
        2,
    )
    .unwrap();
    let mut opt = Adam::for_field(&field, 2e-2, 2e-3, 0.0);
    let mut rng = SplitMix64::new(5);
    let mut tape = Tape::default();
    let mut grads = field.zero_grads();
    for step in 0..STEPS {
        // Fresh points every step (as the tet vertices move in the geometry stage): a fixed pool would be memorised
        // by the fine hashed levels instead of generalising.
        let (x, t) = sample(BATCH, 0.05, 0.2, &mut rng);
        let (x, t) = (&x[..], &t[..]);
        field.forward_train(x, &mut tape);
        let d: Vec<f32> = tape.out.iter().zip(t).map(|(y, t)| 2.0 * (y - t) / BATCH as f32).collect();
        if step % 50 == 0 {
            let mae = tape.out.iter().zip(t).map(|(y, t)| (y - t).abs() as f64).sum::<f64>() / BATCH as f64;
            eprintln!("sdf step {step}: batch mean |error| {:.2} mm", mae * 1e3);
        }
        grads.zero();
        field.backward(x, &mut tape, &d, &mut grads, None);
        opt.step_field(&mut field, &grads);
    }
    // Fresh points in the band |sdf| <= 2 cm (a 4 cm shell, wider than the 2 cm asked).
    let (x, sdf) = sample(20_000, 0.02, 0.0, &mut SplitMix64::new(99));
    let pred = field.forward(&x);
    let mae = pred.iter().zip(&sdf).map(|(y, t)| (y - t).abs() as f64).sum::<f64>() / sdf.len() as f64;
    eprintln!(
        "sdf fit: {STEPS} steps of {BATCH} points: mean |SDF error| {:.3} mm within 2 cm of the surface",
        mae * 1e3
    );
    assert!(mae <= 2e-3, "mean |SDF error| {:.3} mm", mae * 1e3);
}
