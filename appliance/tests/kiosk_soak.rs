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

/// `export.format = "both"`: one real visit ends with the GLB and the VRM on the stick, each read there by the
/// automatic guest, parsed as glTF and passed by the Khronos validator (0 errors, 0 warnings; the VRM's
/// `VRMC_vrm` is an extension the validator only notes as an info), and the journal lists both with their
/// hashes. The guest takes both home (removes them), as in the soak.
#[test]
fn a_visit_with_format_both_exports_a_valid_glb_and_vrm_and_journals_both() {
    assert!(
        std::env::var_os("GLTF_VALIDATOR_MODULE").is_some(),
        "GLTF_VALIDATOR_MODULE is not set: run the tests with the env `cargo xtask setup` prints"
    );
    let dir = std::env::temp_dir().join(format!("lifelike-kiosk-both-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let config = dir.join("kiosk.toml");
    std::fs::write(&config, "[export]\nformat = \"both\"\n").unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_lifelike"))
        .args(["kiosk", "--camera", "sim", "--auto-guests", "1", "--profile", "small", "--config"])
        .arg(&config)
        .arg("--dir")
        .arg(&dir)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{stdout}\n{}", String::from_utf8_lossy(&out.stderr));
    let summary: serde_json::Value = serde_json::from_slice(&std::fs::read(dir.join("summary.json")).unwrap()).unwrap();
    let guest = &summary["guests"][0];
    assert_eq!(guest["outcome"], "exported", "{guest}");
    assert_eq!(guest["glb_valid"], true, "{guest}");
    let files = guest["files"].as_array().unwrap();
    let names: Vec<&str> = files.iter().map(|f| f["file"].as_str().unwrap()).collect();
    assert_eq!(names, ["lifelike-avatar-000001.glb", "lifelike-avatar-000001.vrm"], "{guest}");
    for f in files {
        assert_eq!(
            (f["valid"].as_bool(), &f["validator"]["errors"], &f["validator"]["warnings"]),
            (Some(true), &0.into(), &0.into()),
            "{f}"
        );
    }
    assert!(files[1]["validator"]["infos"].as_u64().unwrap() >= 1, "VRMC_vrm noted: {}", files[1]);
    assert_eq!(summary["validator"]["files"], 2);
    assert_eq!(summary["exports"], 1);
    assert_eq!(summary["spool_folders_left"], 0);
    let journal = lifelike_appliance::kiosk::journal::Journal::open(&dir.join("journal.sqlite")).unwrap();
    let session = journal.session(1).unwrap().unwrap();
    assert_eq!(session.outcome.as_deref(), Some("exported"));
    assert_eq!(session.export_vrm_file.as_deref(), Some("lifelike-avatar-000001.vrm"));
    let stick = journal.live_files("stick").unwrap();
    let mut listed: Vec<(String, &str)> = stick
        .iter()
        .map(|r| (std::path::Path::new(&r.path).file_name().unwrap().to_string_lossy().into_owned(), r.sha256.as_str()))
        .collect();
    listed.sort();
    assert_eq!(listed.len(), 2, "{stick:?}");
    assert_eq!(listed[0], ("lifelike-avatar-000001.glb".into(), session.glb_sha256.as_deref().unwrap()));
    assert_eq!(listed[1], ("lifelike-avatar-000001.vrm".into(), session.vrm_sha256.as_deref().unwrap()));
    assert_ne!(listed[0].1, listed[1].1, "two different files");
    let _ = std::fs::remove_dir_all(&dir);
}

/// An operator's guidance bundles in the kiosk's config (`[reconstruction] diffusion`, `parser`, `vqa`; the
/// project's fixture bundles here, with the `ci` geometry stage so the texture stage's SDS runs): the guest's
/// prompt is written from their photo and the stages take SDS steps, as the status says. A bundle that does not
/// match its manifest stops the daemon's start, naming the key and the file.
#[test]
fn a_visit_with_guidance_bundles_takes_sds_steps_and_a_broken_bundle_stops_the_start() {
    let fixtures = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/fixtures");
    let dir = std::env::temp_dir().join(format!("lifelike-kiosk-guided-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let config_with = |diffusion: &std::path::Path| {
        let config = format!(
            "[reconstruction]\ngeometry = \"ci\"\ndiffusion = \"{}\"\nparser = \"{}\"\nvqa = \"{}\"\n",
            diffusion.display(),
            fixtures.join("parser").display(),
            fixtures.join("vqa").display()
        );
        let path = dir.join("kiosk.toml");
        std::fs::write(&path, config).unwrap();
        path
    };
    let kiosk = |config: &std::path::Path| {
        std::process::Command::new(env!("CARGO_BIN_EXE_lifelike"))
            .args(["kiosk", "--camera", "sim", "--auto-guests", "1", "--profile", "small", "--config"])
            .arg(config)
            .arg("--dir")
            .arg(&dir)
            .output()
            .unwrap()
    };
    let out = kiosk(&config_with(&fixtures.join("diffusion")));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{stdout}\n{}", String::from_utf8_lossy(&out.stderr));
    let summary: serde_json::Value = serde_json::from_slice(&std::fs::read(dir.join("summary.json")).unwrap()).unwrap();
    let guest = &summary["guests"][0];
    assert_eq!(guest["outcome"], "exported", "{guest}");
    let avatar = guest["avatar"].as_str().unwrap();
    println!("guided visit: {avatar}");
    assert!(avatar.starts_with("clothed"), "{avatar}");
    // "...; SDS with "<prompt>": N steps, M ms each"
    let (_, sds) = avatar.split_once("SDS with \"").unwrap_or_else(|| panic!("no SDS in {avatar}"));
    let (prompt, rest) = sds.split_once("\": ").unwrap();
    assert!(prompt.contains("sks"), "TeCH's subject token in the prompt: {prompt}");
    let steps: u64 = rest.split_whitespace().next().unwrap().parse().unwrap();
    assert!(steps > 0, "{avatar}");
    assert!(!rest.contains("failed"), "{avatar}");

    // The same bundle with one byte of its UNet changed: refused before any guest.
    let broken = dir.join("broken-diffusion");
    copy_dir(&fixtures.join("diffusion"), &broken);
    let unet = std::fs::read_dir(broken.join("unet")).unwrap().next().unwrap().unwrap().path();
    let mut bytes = std::fs::read(&unet).unwrap();
    let last = bytes.len() - 1;
    bytes[last] ^= 1;
    std::fs::write(&unet, bytes).unwrap();
    let _ = std::fs::remove_file(dir.join("summary.json"));
    let out = kiosk(&config_with(&broken));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "a broken bundle must stop the start");
    assert!(stderr.contains("reconstruction.diffusion") && stderr.contains("unet"), "{stderr}");
    let _ = std::fs::remove_dir_all(&dir);
}

fn copy_dir(from: &std::path::Path, to: &std::path::Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        if e.file_type().unwrap().is_dir() {
            copy_dir(&e.path(), &to.join(e.file_name()));
        } else {
            std::fs::copy(e.path(), to.join(e.file_name())).unwrap();
        }
    }
}
