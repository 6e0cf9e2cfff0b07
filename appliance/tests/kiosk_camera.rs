//! The daemon on the DepthAI path end to end: `lifelike kiosk` with `camera.source = "depthai"` in `simulate`
//! mode starts the real sidecar script (the venv's Python), which sends the simulator's OAK frames (colour and
//! aligned depth) through the socket framing; an automatic guest's visit is captured from them, reconstructed
//! with the depth, exported and validated like the in-process simulator's.

#[test]
fn an_automatic_guest_is_served_through_the_depthai_sidecar() {
    let python = std::env::var("LIFELIKE_DEPTHAI_PYTHON")
        .expect("LIFELIKE_DEPTHAI_PYTHON is not set: run the tests with the env `cargo xtask setup` prints");
    assert!(std::env::var_os("GLTF_VALIDATOR_MODULE").is_some(), "GLTF_VALIDATOR_MODULE is not set");
    let dir = std::env::temp_dir().join(format!("lifelike-kiosk-depthai-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let config = dir.join("kiosk.toml");
    std::fs::write(
        &config,
        format!(
            "[camera]\nsource = \"depthai\"\nmodel = \"oak\"\nsimulate = true\nseed = 5\nsidecar_python = \"{python}\"\n"
        ),
    )
    .unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_lifelike"))
        .args(["kiosk", "--config"])
        .arg(&config)
        .args(["--auto-guests", "1", "--profile", "small", "--dir"])
        .arg(&dir)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stdout}\n{stderr}");
    let summary: serde_json::Value = serde_json::from_slice(&std::fs::read(dir.join("summary.json")).unwrap()).unwrap();
    let g = &summary["guests"][0];
    assert_eq!(g["outcome"], "exported", "{g}");
    assert_eq!(g["glb_valid"], true, "{g}");
    assert_eq!(g["validator"]["errors"], 0, "{g}");
    // The frames the sidecar sent: the simulation it was given, at the small profile's OAK size.
    let meta: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("depthai-simulation/meta.json")).unwrap()).unwrap();
    assert_eq!((meta["width"].as_u64(), meta["height"].as_u64()), (Some(960), Some(540)));
    assert!(!stderr.contains("DepthAI sidecar:"), "the sidecar failed during the visit:\n{stderr}");
    let _ = std::fs::remove_dir_all(&dir);
}
