//! Score distillation (TeCH sections 3.3-3.4, appendix "Preliminaries") over a diffusion bundle, as the
//! [`Guidance`] both stages call for L_SDS.
//!
//! One call, for a rendered image x of a sampled view (normals n/2 + 1/2 for the geometry stage, albedo for
//! the texture stage):
//! 1. x in the model's space: albedo is linear inside the core and encoded to sRGB here (what the model was
//!    trained on; normal images are not colours and go as they are), resized bilinearly to the bundle's
//!    resolution (the code interpolates to 512 x 512), mapped to [-1, 1] and encoded: z = s_vae E(x).
//! 2. t ~ U{t_min..t_max} with t in [0.02, 0.25] of the training steps (the released configs' `step_range`; the
//!    paper does not state it), drawn afresh every step without annealing, as the code does; ε ~ N(0, I),
//!    z_t = sqrt(ᾱ_t) z + sqrt(1 - ᾱ_t) ε.
//! 3. The UNet on [z_t, z_t] with the empty negative prompt and the view's prompt (P with the view words, "the
//!    face of" for face cameras, "a detailed sculpture of" for normals); classifier-free guidance as the code
//!    does it, ε̂ = ε_c + s (ε_c - ε_u) with s = 100 (DreamFusion's ε_u + s (ε_c - ε_u) is the same with s + 1);
//!    v-prediction models are converted to ε first.
//! 4. w(t) = 1 - ᾱ_t (the code's σ_t²), and the latent SDS gradient g_z = w(t) (ε̂ - ε).
//!
//! **How the gradient reaches the pixels.** TeCH back-propagates g_z through the VAE encoder (∂z/∂x); ONNX
//! Runtime runs inference only, so that Jacobian is not available. We use the decoder as the encoder's inverse:
//! g_z is proportional to z - ẑ_0, with ẑ_0 = (z_t - sqrt(1 - ᾱ_t) ε̂) / sqrt(ᾱ_t) the one-step denoised latent
//! (ε̂ - ε = sqrt(ᾱ_t / (1 - ᾱ_t)) (z - ẑ_0)), so the pixel gradient is taken as
//! `∂L/∂x = 2 w(t) sqrt(ᾱ_t / (1 - ᾱ_t)) (D(z) - D(ẑ_0))` in [-1, 1] units (the 2 from x' = 2x - 1): the
//! pixel-space step that moves the latent along -g_z, a finite-difference product with the decoder's Jacobian
//! (J_D = J_E⁻¹ for an invertible VAE) in place of J_Eᵀ. Both decodes run as one batch of two. For a pixel-space
//! model (E and D the identity) this is exactly DreamFusion's pixel-space SDS gradient; for a linear VAE (the
//! fixture's) it is J_E⁺ g_z instead of J_Eᵀ g_z, the same descent direction up to a positive-definite colour
//! metric; for SD's VAE it keeps the gradient's direction in latent space and its
//! detail through the decoder, and D(z) - D(ẑ_0) is zero when the model predicts the noise exactly, so the VAE's
//! own reconstruction error never leaks into the gradient. Its magnitude differs from TeCH's (no s_vae and
//! 8 x 8 pooling factors), which λ_SDS absorbs. Like TeCH's own gradient it cannot see detail the VAE's 8 x 8
//! latent cells discard (the tests measure that blind spot on a neural field).
//! 5. The gradient is resized back (the bilinear resize's adjoint) and, for albedo, multiplied by the sRGB
//!    encoding's derivative.

use std::collections::HashMap;
use std::time::{Duration, Instant};

use super::bundle::{DiffusionBundle, Feed};
use super::prompt::{self, Render};
use super::resize::{resize_bilinear, resize_bilinear_adjoint};
use super::{Guidance, SampledView};
use crate::error::{Error, Result};
use crate::rng::SplitMix64;

/// The SDS settings of the paper profile, from the released configs (`tech_geometry.yaml`, `tech_texture.yaml`).
#[derive(Clone, Debug)]
pub struct SdsConfig {
    /// Classifier-free guidance scale s.
    pub guidance_scale: f32,
    /// The timestep range as fractions of the training steps.
    pub t_range: (f32, f32),
    /// P: the description from [`prompt::describe`] (with the subject token).
    pub prompt: String,
    pub negative: String,
    pub seed: u64,
}

impl SdsConfig {
    pub fn paper(prompt: String) -> Self {
        SdsConfig {
            guidance_scale: 100.0,
            t_range: (0.02, 0.25),
            prompt,
            negative: prompt::NEGATIVE_PROMPT.into(),
            seed: 0x5d5,
        }
    }
}

/// Score distillation through a [`DiffusionBundle`].
pub struct Sds {
    pub bundle: DiffusionBundle,
    pub config: SdsConfig,
    alphas: Vec<f64>,
    rng: SplitMix64,
    embeddings: HashMap<String, Vec<f32>>,
    name: String,
    /// Time of each gradient computed, for the reports (time per SDS step per model size).
    pub step_times: Vec<Duration>,
    /// The last failure, if a call returned no gradient.
    pub last_error: Option<String>,
}

impl Sds {
    pub fn new(bundle: DiffusionBundle, config: SdsConfig) -> Self {
        let alphas = bundle.scheduler.alphas_cumprod();
        let name = format!("sds:{}", bundle.name);
        let rng = SplitMix64::new(config.seed);
        Sds { bundle, config, alphas, rng, embeddings: HashMap::new(), name, step_times: Vec::new(), last_error: None }
    }

    /// The inclusive range of training timesteps sampled (the code's `int(N * lo)`, `int(N * hi)`).
    pub fn timestep_range(&self) -> (usize, usize) {
        let n = self.alphas.len() as f32;
        let lo = ((n * self.config.t_range.0) as usize).min(self.alphas.len() - 1);
        let hi = ((n * self.config.t_range.1) as usize).clamp(lo, self.alphas.len() - 1);
        (lo, hi)
    }

    /// A timestep, uniform over [`Sds::timestep_range`].
    pub fn sample_timestep(&mut self) -> usize {
        let (lo, hi) = self.timestep_range();
        lo + (self.rng.next_u64() % (hi - lo + 1) as u64) as usize
    }

    /// w(t) = 1 - ᾱ_t.
    pub fn weight(&self, t: usize) -> f64 {
        1.0 - self.alphas[t]
    }

    fn gaussian(&mut self) -> f32 {
        // Box-Muller; u1 in (0, 1].
        let u1 = 1.0 - self.rng.next_f32() as f64;
        let u2 = self.rng.next_f32() as f64;
        ((-2.0 * u1.max(1e-12).ln()).sqrt() * (std::f64::consts::TAU * u2).cos()) as f32
    }

    /// The text encoder's last hidden state for `text`, [77 x width], cached per prompt.
    pub fn embed(&mut self, text: &str) -> Result<(Vec<f32>, usize)> {
        let len = self.bundle.tokenizer.max_length;
        if let Some(e) = self.embeddings.get(text) {
            return Ok((e.clone(), e.len() / len));
        }
        let ids = self.bundle.tokenizer.encode_padded(text);
        let te = &self.bundle.text_encoder;
        let shape = vec![1, len as i64];
        let ids32: Vec<i32> = ids.iter().map(|&i| i as i32).collect();
        let feed = match te.input_dtype("input_ids") {
            Some("int32") => Feed::I32(&ids32, shape),
            _ => Feed::I64(&ids, shape),
        };
        let (s, v) = te.run(&[("input_ids", feed)], &["last_hidden_state"])?.remove(0);
        if s.len() != 3 || s[0] != 1 || s[1] != len {
            return Err(Error::Runtime(format!("{}: last_hidden_state of shape {s:?}", te.path().display())));
        }
        self.embeddings.insert(text.to_string(), v.clone());
        Ok((v, s[2]))
    }

    /// ∂L_SDS/∂image for an image of `width` x `height` (3 values per pixel, linear albedo or n/2 + 1/2), for
    /// the prompt `text`, at timestep `t` (None: sampled).
    pub fn gradient(
        &mut self,
        image: &[f32],
        width: usize,
        height: usize,
        text: &str,
        render: Render,
        t: Option<usize>,
    ) -> Result<Vec<f32>> {
        if image.len() != width * height * 3 {
            return Err(Error::Invalid(format!("image of {} values for {width} x {height} x 3", image.len())));
        }
        let r = self.bundle.resolution as usize;
        let colour = render == Render::Colour;
        let x: Vec<f32> =
            image.iter().map(|&v| if colour { srgb_encode(v.clamp(0.0, 1.0)) } else { v.clamp(0.0, 1.0) }).collect();
        let xr = resize_bilinear(&x, width, height, r, r, 3);
        let nchw = to_nchw(&xr, r, r, |v| 2.0 * v - 1.0);
        let sf = self.bundle.scaling_factor;
        let enc = &self.bundle.vae_encoder;
        let latent_name =
            if enc.outputs.iter().any(|t| t.name == "latent_sample") { "latent_sample" } else { "latent_parameters" };
        let (zs, z) =
            enc.run(&[("sample", Feed::F32(&nchw, vec![1, 3, r as i64, r as i64]))], &[latent_name])?.remove(0);
        if zs.len() != 4 || zs[1] < 4 {
            return Err(Error::Runtime(format!(
                "{}: latent of shape {zs:?}",
                self.bundle.vae_encoder.path().display()
            )));
        }
        // A latent with 8 channels is (mean, log-variance): the mean is the deterministic encoding.
        let (lh, lw) = (zs[2], zs[3]);
        let n = 4 * lh * lw;
        let z: Vec<f32> = z[..n].iter().map(|v| v * sf).collect();

        let t = t.unwrap_or_else(|| self.sample_timestep());
        let abar = self.alphas[t];
        let (sa, s1) = (abar.sqrt() as f32, (1.0 - abar).sqrt() as f32);
        let eps: Vec<f32> = (0..n).map(|_| self.gaussian()).collect();
        let zt: Vec<f32> = z.iter().zip(&eps).map(|(z, e)| sa * z + s1 * e).collect();

        let negative = self.config.negative.clone();
        let (eu, width_u) = self.embed(&negative)?;
        let (ec, width_c) = self.embed(text)?;
        if width_u != width_c {
            return Err(Error::Runtime("text embeddings of different widths".into()));
        }
        let mut ehs = eu;
        ehs.extend_from_slice(&ec);
        let len = self.bundle.tokenizer.max_length as i64;
        let mut sample = zt.clone();
        sample.extend_from_slice(&zt);
        let unet = &self.bundle.unet;
        // A scalar, a fixed vector, or one per batch row (diffusers' export names that axis "batch").
        let ts = unet.input("timestep").expect("verified");
        let count = match ts.shape.first() {
            None => 0,
            Some(super::bundle::Dim::Fixed(k)) => *k as usize,
            Some(super::bundle::Dim::Dynamic(_)) => 2,
        };
        let t_shape: Vec<i64> = if ts.shape.is_empty() { vec![] } else { vec![count as i64] };
        let (t_i, t_f) = (vec![t as i64; count.max(1)], vec![t as f32; count.max(1)]);
        let t_feed = if ts.dtype == "int64" { Feed::I64(&t_i, t_shape) } else { Feed::F32(&t_f, t_shape) };
        let (os, out) = unet
            .run(
                &[
                    ("sample", Feed::F32(&sample, vec![2, 4, lh as i64, lw as i64])),
                    ("timestep", t_feed),
                    ("encoder_hidden_states", Feed::F32(&ehs, vec![2, len, width_c as i64])),
                ],
                &["out_sample"],
            )?
            .remove(0);
        if os != [2, 4, lh, lw] {
            return Err(Error::Runtime(format!("{}: out_sample of shape {os:?}", unet.path().display())));
        }
        let v_pred = self.bundle.scheduler.prediction_type == "v_prediction";
        let to_eps = |o: f32, zt: f32| if v_pred { sa * o + s1 * zt } else { o };
        let s = self.config.guidance_scale;
        let eps_hat: Vec<f32> = (0..n)
            .map(|i| {
                let (u, c) = (to_eps(out[i], zt[i]), to_eps(out[n + i], zt[i]));
                c + s * (c - u)
            })
            .collect();
        // The one-step denoised latent; both decodes in one batch.
        let mut latents: Vec<f32> = z.iter().map(|v| v / sf).collect();
        latents.extend(zt.iter().zip(&eps_hat).map(|(zt, e)| (zt - s1 * e) / sa / sf));
        let (ds, decoded) = self
            .bundle
            .vae_decoder
            .run(&[("latent_sample", Feed::F32(&latents, vec![2, 4, lh as i64, lw as i64]))], &["sample"])?
            .remove(0);
        if ds != [2, 3, r, r] {
            return Err(Error::Runtime(format!(
                "{}: decoded of shape {ds:?}, expected [2, 3, {r}, {r}]",
                self.bundle.vae_decoder.path().display()
            )));
        }
        let k = (2.0 * self.weight(t) * (abar / (1.0 - abar)).sqrt()) as f32;
        let plane = 3 * r * r;
        let g_chw: Vec<f32> = (0..plane)
            .map(|i| {
                let g = k * (decoded[i] - decoded[plane + i]);
                if g.is_finite() { g } else { 0.0 }
            })
            .collect();
        let g_hwc = from_nchw(&g_chw, r, r);
        let mut g = resize_bilinear_adjoint(&g_hwc, width, height, r, r, 3);
        if colour {
            for (g, &v) in g.iter_mut().zip(image) {
                *g *= srgb_encode_derivative(v.clamp(0.0, 1.0));
            }
        }
        Ok(g)
    }
}

impl Guidance for Sds {
    fn name(&self) -> &str {
        &self.name
    }

    fn is_active(&self) -> bool {
        true
    }

    fn sds_gradient(&mut self, image: &[f32], view: &SampledView, normals: bool, _step: usize) -> Option<Vec<f32>> {
        let render = if normals { Render::Normals } else { Render::Colour };
        let text = view.prompt(&self.config.prompt, render);
        let (w, h) = (view.camera.width as usize, view.camera.height as usize);
        let start = Instant::now();
        match self.gradient(image, w, h, &text, render, None) {
            Ok(g) => {
                self.step_times.push(start.elapsed());
                Some(g)
            }
            Err(e) => {
                // The stages treat None as "no guidance this step"; the reason stays for the report.
                self.last_error = Some(e.to_string());
                None
            }
        }
    }
}

/// The sRGB transfer function (linear -> encoded), and its derivative.
pub fn srgb_encode(v: f32) -> f32 {
    if v <= 0.003_130_8 { 12.92 * v } else { 1.055 * v.powf(1.0 / 2.4) - 0.055 }
}

pub fn srgb_encode_derivative(v: f32) -> f32 {
    if v <= 0.003_130_8 { 12.92 } else { 1.055 / 2.4 * v.max(1e-6).powf(1.0 / 2.4 - 1.0) }
}

fn to_nchw(hwc: &[f32], w: usize, h: usize, f: impl Fn(f32) -> f32) -> Vec<f32> {
    let mut out = vec![0.0; 3 * w * h];
    for p in 0..w * h {
        for c in 0..3 {
            out[c * w * h + p] = f(hwc[3 * p + c]);
        }
    }
    out
}

fn from_nchw(chw: &[f32], w: usize, h: usize) -> Vec<f32> {
    let mut out = vec![0.0; 3 * w * h];
    for p in 0..w * h {
        for c in 0..3 {
            out[3 * p + c] = chw[c * w * h + p];
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::Camera;
    use glam::Vec3;
    use std::path::Path;

    fn fixtures() -> std::path::PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/fixtures")
    }

    fn target() -> Vec<f32> {
        let bytes = std::fs::read(fixtures().join("analytic_target_64.f32")).unwrap();
        bytes.chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect()
    }

    fn psnr(a: &[f32], b: &[f32]) -> f64 {
        let mse: f64 = a.iter().zip(b).map(|(x, y)| ((x - y) as f64).powi(2)).sum::<f64>() / a.len() as f64;
        10.0 * (1.0 / mse.max(1e-12)).log10()
    }

    fn front_view(size: u32) -> SampledView {
        let camera = Camera::look_at(Vec3::new(0.0, 1.0, 2.0), Vec3::new(0.0, 1.0, 0.0), Vec3::Y, size, size, 60.0);
        SampledView { camera, azimuth_deg: 0.0, face: false }
    }

    #[test]
    fn srgb_derivative_matches_finite_differences() {
        for v in [0.001f32, 0.01, 0.1, 0.5, 0.9] {
            let h = 1e-3 * v.max(0.01);
            let fd = (srgb_encode(v + h) - srgb_encode(v - h)) / (2.0 * h);
            assert!((fd - srgb_encode_derivative(v)).abs() < 1e-2 * fd, "{v}: {fd} vs {}", srgb_encode_derivative(v));
        }
    }

    fn load() -> Sds {
        let bundle = DiffusionBundle::load(&fixtures().join("diffusion")).unwrap();
        Sds::new(bundle, SdsConfig::paper("a sks man, black short hair".into()))
    }

    #[test]
    fn timesteps_and_weights_are_the_codes() {
        let mut sds = load();
        assert_eq!(sds.timestep_range(), (20, 250), "int(1000 * 0.02), int(1000 * 0.25)");
        let ts: Vec<usize> = (0..4000).map(|_| sds.sample_timestep()).collect();
        assert!(ts.iter().all(|t| (20..=250).contains(t)));
        assert!(ts.contains(&20) && ts.contains(&250), "both ends are drawn");
        // SD 1.5's scaled-linear schedule: ᾱ_0 = 1 - 0.00085, w(t) = 1 - ᾱ_t rising with t.
        assert!((sds.weight(0) - 0.00085).abs() < 1e-9);
        assert!(sds.weight(20) < sds.weight(250) && sds.weight(250) < 1.0);
    }

    /// A 64 x 64 colour field (the image's own pixels, linear, Adam at the texture stage's rate) optimised by SDS
    /// alone through the analytic-denoiser bundle. The field starts flat grey; the target is the fixture's.
    fn run_field(sds: &mut Sds, steps: usize) -> (f64, f64, Duration, Option<usize>) {
        let target = target();
        let view = front_view(64);
        let mut field = vec![0.214f32; 64 * 64 * 3]; // sRGB 0.5
        let encoded = |f: &[f32]| f.iter().map(|&v| srgb_encode(v)).collect::<Vec<f32>>();
        let start = psnr(&encoded(&field), &target);
        let (mut m, mut v) = (vec![0.0f32; field.len()], vec![0.0f32; field.len()]);
        let (lr, b1, b2) = (0.01f32, 0.9f32, 0.99f32);
        let t0 = Instant::now();
        let mut reached_30 = None;
        for step in 0..steps {
            let g = sds
                .sds_gradient(&field, &view, false, step)
                .unwrap_or_else(|| panic!("{}", sds.last_error.as_deref().unwrap_or("a gradient")));
            let k = step as i32 + 1;
            for i in 0..field.len() {
                m[i] = b1 * m[i] + (1.0 - b1) * g[i];
                v[i] = b2 * v[i] + (1.0 - b2) * g[i] * g[i];
                let (mh, vh) = (m[i] / (1.0 - b1.powi(k)), v[i] / (1.0 - b2.powi(k)));
                field[i] = (field[i] - lr * mh / (vh.sqrt() + 1e-8)).clamp(0.0, 1.0);
            }
            if reached_30.is_none() && psnr(&encoded(&field), &target) > 30.0 {
                reached_30 = Some(step + 1);
            }
        }
        (start, psnr(&encoded(&field), &target), t0.elapsed() / steps as u32, reached_30)
    }

    #[test]
    fn sds_alone_drives_a_colour_field_to_the_target() {
        let mut sds = load();
        let (start, end, per_step, reached) = run_field(&mut sds, 150);
        println!(
            "SDS on the analytic denoiser: PSNR {start:.2} dB -> {end:.2} dB in 150 steps (30 dB after {reached:?}), \
             {per_step:?} per step at 64 x 64"
        );
        assert!(end > start + 15.0 && end > 30.0, "PSNR {start:.2} -> {end:.2} dB");
    }

    #[test]
    fn an_fp16_export_is_fed_and_read_through_conversions_and_converges_the_same() {
        let bundle = DiffusionBundle::load(&fixtures().join("diffusion-fp16")).unwrap();
        assert_eq!(bundle.unet.input_dtype("sample"), Some("float16"));
        let mut sds = Sds::new(bundle, SdsConfig::paper("a sks man, black short hair".into()));
        let (start, end, _, reached) = run_field(&mut sds, 150);
        println!("fp16 bundle: PSNR {start:.2} dB -> {end:.2} dB in 150 steps (30 dB after {reached:?})");
        assert!(end > start + 15.0 && end > 30.0, "PSNR {start:.2} -> {end:.2} dB");
    }

    #[test]
    fn other_exporters_choices_give_the_same_result() {
        // v-prediction on a linear beta schedule, a float32 timestep per batch row, int64 token ids and a VAE
        // encoder returning mean and log-variance: each converted to what the SDS step needs.
        let bundle = DiffusionBundle::load(&fixtures().join("diffusion-variants")).unwrap();
        assert_eq!(bundle.scheduler.prediction_type, "v_prediction");
        assert_eq!(bundle.unet.input_dtype("timestep"), Some("float32"));
        assert_eq!(bundle.text_encoder.input_dtype("input_ids"), Some("int64"));
        assert!(bundle.vae_encoder.outputs.iter().any(|t| t.name == "latent_parameters"));
        let mut sds = Sds::new(bundle, SdsConfig::paper("a sks man, black short hair".into()));
        assert!((sds.weight(0) - 0.0001).abs() < 1e-9, "the linear schedule's first beta");
        let (start, end, _, reached) = run_field(&mut sds, 150);
        println!("variants bundle: PSNR {start:.2} dB -> {end:.2} dB in 150 steps (30 dB after {reached:?})");
        assert!(end > start + 15.0 && end > 30.0, "PSNR {start:.2} -> {end:.2} dB");
    }

    #[test]
    fn without_guidance_the_conditional_prediction_alone_barely_moves_it() {
        // The fixture's conditional target is 1/101 of the way from grey to the target: only TeCH's guidance
        // at s = 100 reaches it.
        let mut sds = load();
        sds.config.guidance_scale = 0.0;
        let (start, end, _, _) = run_field(&mut sds, 150);
        assert!(end < start + 1.0, "PSNR {start:.2} -> {end:.2} dB without guidance");
    }

    #[test]
    fn the_cost_outside_the_unet_at_sd_resolution_is_printed() {
        // The fixture's graphs are nearly free, so this is the rest of a step at SD 1.5's 512 x 512 (latent 64 x 64):
        // sRGB, resize and its adjoint, layouts, the batch copies and ONNX Runtime's own overhead. A figure, no assert.
        let mut sds = load();
        sds.bundle.resolution = 512;
        let view = front_view(256);
        let img = vec![0.3f32; 256 * 256 * 3];
        for step in 0..5 {
            assert!(sds.sds_gradient(&img, &view, false, step).is_some(), "{:?}", sds.last_error);
        }
        let mean = sds.step_times.iter().sum::<Duration>() / sds.step_times.len() as u32;
        println!("SDS step at 512 x 512 from a 256 x 256 render, fixture graphs: {mean:?}");
    }

    #[test]
    fn the_view_prompt_reaches_the_text_encoder() {
        let mut sds = load();
        let view = SampledView { face: true, ..front_view(32) };
        let img = vec![0.5f32; 32 * 32 * 3];
        assert!(sds.sds_gradient(&img, &view, true, 0).is_some());
        let asked: Vec<&String> = sds.embeddings.keys().collect();
        assert!(
            asked.iter().any(|k| *k == "a detailed sculpture of the face of a sks man, black short hair, front view"),
            "{asked:?}"
        );
        assert!(asked.iter().any(|k| k.is_empty()), "the negative prompt is embedded too");
        // A wrong image size is refused with a reason, not a panic.
        assert!(sds.sds_gradient(&img[..30], &view, true, 1).is_none());
        assert!(sds.last_error.as_deref().unwrap().contains("image of"));
    }
}
