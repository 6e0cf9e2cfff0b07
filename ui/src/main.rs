//! `lifelike-ui`: the touchscreen front end in a window (full screen on the booth, under cage).
//!
//! `lifelike-ui [--kiosk-config KIOSK.toml] [--dir DIR] [--ui-config UI.toml] [--size WxH] [--windowed]`:
//! the daemon's socket, spool and stick come from the kiosk's config (`--dir` sandboxes them as
//! `lifelike kiosk --dir` does); the UI's own keys from `--ui-config` (`--print-ui-config` shows them).

use lifelike_ui::app::{App, BoothUi, start_client};
use lifelike_ui::config::{UI_KEYS, UiConfig};
use std::path::PathBuf;
use std::sync::Arc;

const USAGE: &str = "usage: lifelike-ui [--kiosk-config FILE] [--dir DIR] [--ui-config FILE] [--size WxH] [--windowed] \
                     [--print-ui-config]";

fn main() -> std::process::ExitCode {
    match run() {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("lifelike-ui: {e}");
            std::process::ExitCode::FAILURE
        }
    }
}

fn run() -> Result<(), String> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let (mut kiosk, mut dir, mut ui_file, mut size, mut windowed) = (None, None, None, None, false);
    let mut it = args.iter();
    while let Some(a) = it.next() {
        let mut value = || it.next().cloned().ok_or_else(|| format!("{a} needs a value\n{USAGE}"));
        match a.as_str() {
            "--kiosk-config" => kiosk = Some(PathBuf::from(value()?)),
            "--dir" => dir = Some(PathBuf::from(value()?)),
            "--ui-config" => ui_file = Some(PathBuf::from(value()?)),
            "--size" => {
                let v = value()?;
                let (w, h) = v.split_once('x').ok_or(format!("--size {v}: expected WxH"))?;
                let w: f32 = w.parse().map_err(|_| format!("--size {v}: expected WxH"))?;
                let h: f32 = h.parse().map_err(|_| format!("--size {v}: expected WxH"))?;
                size = Some([w, h]);
            }
            "--windowed" => windowed = true,
            "--print-ui-config" => {
                print!("{UI_KEYS}");
                return Ok(());
            }
            "--help" | "-h" => {
                println!("{USAGE}");
                return Ok(());
            }
            other => return Err(format!("unknown option {other}\n{USAGE}")),
        }
    }
    let mut cfg = UiConfig::default().with_kiosk(kiosk.as_deref(), dir.as_deref())?;
    if let Some(f) = &ui_file {
        cfg = cfg.with_ui_file(f)?;
    }
    let mut viewport = eframe::egui::ViewportBuilder::default().with_title("Lifelike");
    viewport = match size {
        Some(s) => viewport.with_inner_size(s),
        None if windowed => viewport.with_inner_size([540.0, 960.0]),
        None => viewport.with_fullscreen(true),
    };
    let options = eframe::NativeOptions { viewport, ..Default::default() };
    eframe::run_native(
        "lifelike-ui",
        options,
        Box::new(move |cc| {
            let client = start_client(&cfg, &cc.egui_ctx);
            let mut booth = BoothUi::new(cfg, Some(client));
            // The 3D preview on the GPU where eframe runs on wgpu; the CPU renderer otherwise.
            if let Some(render_state) = &cc.wgpu_render_state {
                lifelike_ui::avatar_gpu::install(render_state);
                booth.gpu_preview = true;
            }
            // The attract loop's figure: the body model exported and read back like a guest's avatar.
            match lifelike_ui::avatar::sample_glb().and_then(|b| lifelike_ui::avatar::AvatarModel::from_glb(&b)) {
                Ok(m) => booth.set_attract_model(Arc::new(m)),
                Err(e) => eprintln!("lifelike-ui: no attract figure: {e}"),
            }
            Ok(Box::new(App { booth }))
        }),
    )
    .map_err(|e| format!("cannot open the window: {e}"))
}
