//! The 3D preview on wgpu (the paint callback of `avatar_gpu`) draws what the CPU preview draws: the same framing,
//! posing and shading, pixel for pixel up to the two rasterizers' edge rules; and the preview screen through the
//! callback inside egui, as a snapshot (lavapipe here).

use eframe::egui;
use egui_kittest::wgpu::{WgpuTestRenderer, create_render_state, default_wgpu_setup};
use egui_kittest::{Harness, SnapshotOptions};
use glam::Vec3;
use lifelike_api::State;
use lifelike_ui::app::BoothUi;
use lifelike_ui::avatar::{AvatarModel, View, render};
use lifelike_ui::avatar_gpu::{GpuAvatar, install};
use lifelike_ui::config::UiConfig;
use std::sync::Arc;

/// The default body with a checked texture (so UVs and sampling are compared too), as a GLB read back.
fn checked_model() -> Arc<AvatarModel> {
    use lifelike_core::avatar::Avatar;
    use lifelike_core::body::{BodyModel, ShapeParams};
    use lifelike_core::image::LinearImage;
    let body = BodyModel::load_default().unwrap();
    let avatar = Avatar::from_shape(&body, &ShapeParams::default(), |_| {
        let mut t = LinearImage::new(64, 64, Vec3::splat(0.1));
        for y in 0..64 {
            for x in 0..64 {
                if (x / 8 + y / 8) % 2 == 0 {
                    t.set(x, y, Vec3::new(0.8, 0.3, 0.1));
                }
            }
        }
        t
    });
    Arc::new(AvatarModel::from_glb(&avatar.to_glb("checked").unwrap()).unwrap())
}

#[test]
fn the_gpu_preview_draws_the_cpu_previews_picture() {
    let rs = create_render_state(default_wgpu_setup(), egui_wgpu_options());
    let mut gpu = GpuAvatar::new(&rs.device, &rs.queue, rs.target_format);
    let model = checked_model();
    let (w, h) = (300u32, 480u32);
    let bg = [34u8, 40, 51];
    let wave = model.clip_index("wave");
    for view in [
        View { yaw: 0.0, clip: None, time: 0.0 },
        View { yaw: 2.2, clip: None, time: 0.0 },
        View { yaw: 0.6, clip: wave, time: 0.7 },
    ] {
        let cpu = render(&model, &view, w, h, bg);
        let on_gpu = gpu.render_rgba(&rs.device, &rs.queue, &model, &view, w, h, bg);
        assert_eq!(on_gpu.len(), cpu.len());
        let px = |img: &[u8], i: usize| [img[4 * i], img[4 * i + 1], img[4 * i + 2]];
        let n = (w * h) as usize;
        let covered = |img: &[u8]| (0..n).filter(|&i| px(img, i) != bg).count();
        let (c_cpu, c_gpu) = (covered(&cpu), covered(&on_gpu));
        // Pixels that differ by more than a rounding: only where the two rasterizers' edge rules disagree, a
        // share of the one-pixel rim round the figure and along the checks (both sample at pixel centres; measured
        // 2-4 pixels of about 19,400).
        let differing = (0..n)
            .filter(|&i| px(&cpu, i).iter().zip(px(&on_gpu, i)).any(|(a, b)| (*a as i32 - b as i32).abs() > 3))
            .count();
        let mean: f64 =
            cpu.iter().zip(&on_gpu).map(|(a, b)| (*a as f64 - *b as f64).abs()).sum::<f64>() / cpu.len() as f64;
        println!("{view:?}: covered {c_cpu} / {c_gpu} px, {differing} differ, mean |diff| {mean:.2}");
        assert!(c_cpu > n / 10, "the avatar fills the picture ({c_cpu} of {n} pixels)");
        assert!((c_cpu as f64 - c_gpu as f64).abs() <= 0.005 * c_cpu as f64, "coverage {c_cpu} vs {c_gpu}");
        assert!(differing <= c_cpu / 100, "{differing} of {c_cpu} avatar pixels differ");
        assert!(mean < 0.5, "mean difference {mean:.2} levels");
    }
}

fn egui_wgpu_options() -> eframe::egui_wgpu::RendererOptions {
    eframe::egui_wgpu::RendererOptions::PREDICTABLE
}

#[test]
fn the_preview_screen_through_the_paint_callback() {
    let rs = create_render_state(default_wgpu_setup(), egui_wgpu_options());
    install(&rs);
    let mut b = BoothUi::new(UiConfig { dpi: 51.0, ..UiConfig::default() }, None);
    b.gpu_preview = true;
    b.frozen_time = Some(1.5);
    b.set_state(Some(7), State::Preview { glb_bytes: 1 }, Some(60_000));
    b.set_guest_model(checked_model());
    b.clip = None;
    let mut h = Harness::builder()
        .with_size(egui::vec2(1080.0, 1920.0))
        .with_pixels_per_point(0.5)
        .renderer(WgpuTestRenderer::from_render_state(rs))
        .build_ui_state(|ui, b: &mut BoothUi| b.ui(ui), b);
    h.run_steps(2);
    h.snapshot_options("preview_gpu_portrait", &SnapshotOptions::new().threshold(1.0).max_failed_pixels(40));
}
