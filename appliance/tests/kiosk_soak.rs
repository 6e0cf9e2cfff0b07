//! A short soak of the real booth: `lifelike kiosk --camera sim --auto-guests 3 --profile small` (the simulator,
//! the small profile's body-prior reconstruction with the geometry stage off, the stick folder), every GLB
//! checked as glTF and by the Khronos glTF-Validator with no error and no warning, the spool empty at the end and
//! the open descriptors flat. The long run (200 guests) is the same command by hand.

#[test]
fn three_automatic_guests_export_valid_avatars_and_leave_nothing_behind() {
    assert!(
        std::env::var_os("GLTF_VALIDATOR_MODULE").is_some(),
        "GLTF_VALIDATOR_MODULE is not set: run the tests with the env `cargo xtask setup` prints"
    );
    let dir = std::env::temp_dir().join(format!("lifelike-kiosk-soak-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_lifelike"))
        .args(["kiosk", "--camera", "sim", "--auto-guests", "3", "--profile", "small", "--dir"])
        .arg(&dir)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{stdout}\n{}", String::from_utf8_lossy(&out.stderr));
    let summary: serde_json::Value = serde_json::from_slice(&std::fs::read(dir.join("summary.json")).unwrap()).unwrap();
    let guests = summary["guests"].as_array().unwrap();
    assert_eq!(guests.len(), 3);
    for g in guests {
        assert_eq!(g["outcome"], "exported", "{g}");
        assert_eq!(g["glb_valid"], true, "{g}");
        assert!(g["glb_bytes"].as_u64().unwrap() > 100_000, "{g}");
        assert_eq!(g["validator"]["errors"], 0, "{g}");
        assert_eq!(g["validator"]["warnings"], 0, "{g}");
        assert_eq!(g["avatar"], "body prior (geometry stage off)", "{g}");
    }
    assert_eq!(summary["validator"]["files"], 3);
    assert_eq!((summary["body_prior_avatars"].as_u64(), summary["clothed_avatars"].as_u64()), (Some(3), Some(0)));
    assert_eq!(summary["exports"], 3);
    assert_eq!(summary["spool_folders_left"], 0);
    assert_eq!(summary["spool_files_left"], 0);
    let (a, b) = (summary["open_fds_start"].as_u64().unwrap(), summary["open_fds_end"].as_u64().unwrap());
    assert!(b <= a + 4, "open descriptors grew from {a} to {b}");
    assert!(stdout.contains("3 automatic guests: 3 exported and validated"), "{stdout}");
    let _ = std::fs::remove_dir_all(&dir);
}
