//! Frame times of the preview screens (prints figures, asserts nothing): `cargo bench -p lifelike-ui`.
//!
//! - the live preview (camera frame upload + pose guide) and the 3D preview (the avatar drawn by the CPU
//!   rasterizer each frame, its clip playing) at 1080x1920 and 1920x1080: the egui frame on the CPU
//!   (layout, our drawing, the avatar render) and the whole frame through wgpu on this machine's adapter
//!   (lavapipe here: a software renderer; the readback of each frame is included, so it is an upper bound);
//! - the avatar render alone at the preview's render scales, on the CPU and through the wgpu preview (with its
//!   readback, which the screen does not need);
//! - the 3D preview screen through the wgpu paint callback.

use eframe::egui;
use egui_kittest::Harness;
use lifelike_api::{Distance, PoseGuide, SKELETON_POINTS, State};
use lifelike_ui::app::BoothUi;
use lifelike_ui::avatar::{AvatarModel, View, render};
use lifelike_ui::avatar_gpu::{GpuAvatar, install};
use lifelike_ui::client::Frame;
use lifelike_ui::config::UiConfig;
use std::sync::Arc;
use std::time::Instant;

fn frame(w: u32, h: u32, k: u32) -> Frame {
    let rgb = (0..w * h).flat_map(|i| [((i + k) % 251) as u8, ((i / w) % 256) as u8, 128]).collect();
    Frame { width: w, height: h, rgb }
}

fn stats(mut ms: Vec<f64>) -> String {
    ms.sort_by(|a, b| a.partial_cmp(b).unwrap());
    let mean = ms.iter().sum::<f64>() / ms.len() as f64;
    let p95 = ms[((ms.len() as f64 * 0.95) as usize).min(ms.len() - 1)];
    format!("mean {mean:6.1} ms  p95 {p95:6.1} ms  ({:5.1} fps)", 1e3 / mean)
}

fn main() {
    let glb = lifelike_ui::avatar::sample_glb().expect("the body model's GLB");
    let model = Arc::new(AvatarModel::from_glb(&glb).expect("read back"));
    println!(
        "avatar: {} vertices, {} triangles, {} clips, {} kB GLB",
        model.positions.len(),
        model.triangles.len(),
        model.clips.len(),
        glb.len() / 1000
    );
    let wave = model.clip_index("wave");
    for (w, h) in [(486u32, 556u32), (972, 1112), (1920, 1080)] {
        let mut ms = Vec::new();
        for k in 0..20 {
            let t = Instant::now();
            let _ = render(&model, &View { yaw: k as f32 * 0.1, clip: wave, time: k as f32 * 0.033 }, w, h, [0, 0, 0]);
            ms.push(t.elapsed().as_secs_f64() * 1e3);
        }
        println!("avatar render alone {w:4}x{h:4}: {}", stats(ms));
    }
    let rs = egui_kittest::wgpu::create_render_state(
        egui_kittest::wgpu::default_wgpu_setup(),
        eframe::egui_wgpu::RendererOptions::PREDICTABLE,
    );
    println!("wgpu adapter: {:?}", rs.adapter.get_info().name);
    let mut gpu = GpuAvatar::new(&rs.device, &rs.queue, rs.target_format);
    for (w, h) in [(486u32, 556u32), (972, 1112), (1920, 1080)] {
        let mut ms = Vec::new();
        for k in 0..20 {
            let t = Instant::now();
            let view = View { yaw: k as f32 * 0.1, clip: wave, time: k as f32 * 0.033 };
            let _ = gpu.render_rgba(&rs.device, &rs.queue, &model, &view, w, h, [0, 0, 0]);
            ms.push(t.elapsed().as_secs_f64() * 1e3);
        }
        println!("avatar on wgpu + readback {w:4}x{h:4}: {}", stats(ms));
    }
    for (name, size) in [("portrait 1080x1920", (1080.0, 1920.0)), ("landscape 1920x1080", (1920.0, 1080.0))] {
        for scale in [0.5f32, 1.0] {
            let cfg = UiConfig { render_scale: scale, ..UiConfig::default() };
            let mut b = BoothUi::new(cfg, None);
            b.set_state(Some(1), State::Preview { glb_bytes: glb.len() as u64 }, None);
            b.set_guest_model(model.clone());
            b.clip = Some("wave");
            bench_screen(&format!("3D preview, render scale {scale}, {name}"), size, b, false, None);
        }
        let mut b = BoothUi::new(UiConfig { render_scale: 1.0, ..UiConfig::default() }, None);
        b.set_state(Some(1), State::Preview { glb_bytes: glb.len() as u64 }, None);
        b.set_guest_model(model.clone());
        b.clip = Some("wave");
        b.gpu_preview = true;
        let rs = egui_kittest::wgpu::create_render_state(
            egui_kittest::wgpu::default_wgpu_setup(),
            eframe::egui_wgpu::RendererOptions::PREDICTABLE,
        );
        install(&rs);
        bench_screen(&format!("3D preview on the wgpu paint callback, full scale, {name}"), size, b, false, Some(rs));
        // The fixed cost of a frame through kittest's wgpu path: the "one moment" screen (a spinner, two lines).
        let moment = BoothUi::new(UiConfig::default(), None);
        bench_screen(&format!("one moment (baseline), {name}"), size, moment, true, None);
        let mut b = BoothUi::new(UiConfig::default(), None);
        let g = PoseGuide {
            person_found: true,
            feet_in_frame: false,
            arms_in_a_pose: true,
            distance: Distance::Good,
            skeleton: Some([[0.5, 0.5, 1.0]; SKELETON_POINTS.len()]),
        };
        b.set_state(Some(1), State::LivePreview { guide: Some(g) }, None);
        bench_screen(&format!("live preview (480x270 frames), {name}"), size, b, true, None);
    }
}

fn bench_screen(
    name: &str,
    size: (f32, f32),
    booth: BoothUi,
    frames: bool,
    render_state: Option<eframe::egui_wgpu::RenderState>,
) {
    let builder = Harness::builder().with_size(egui::vec2(size.0, size.1)).with_step_dt(1.0 / 30.0);
    let builder = match render_state {
        Some(rs) => builder.renderer(egui_kittest::wgpu::WgpuTestRenderer::from_render_state(rs)),
        None => builder.wgpu(),
    };
    let mut h = builder.build_ui_state(|ui, b: &mut BoothUi| b.ui(ui), booth);
    h.step();
    let mut cpu = Vec::new();
    let mut avatar = Vec::new();
    for k in 0..30 {
        if frames {
            h.state_mut().set_frame(frame(480, 270, k));
        }
        let t = Instant::now();
        h.step();
        cpu.push(t.elapsed().as_secs_f64() * 1e3);
        avatar.push(h.state().last_render_ms);
    }
    let mut full = Vec::new();
    for k in 0..10 {
        if frames {
            h.state_mut().set_frame(frame(480, 270, k));
        }
        let t = Instant::now();
        h.step();
        let _ = h.render().expect("render");
        full.push(t.elapsed().as_secs_f64() * 1e3);
    }
    println!("{name}:");
    println!("  egui frame on the CPU:            {}", stats(cpu));
    if !frames {
        println!("    of which the avatar render:     {}", stats(avatar));
    }
    println!("  whole frame on wgpu + readback:   {}", stats(full));
}
