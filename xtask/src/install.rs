//! `cargo xtask install --root DIR`: lays out the booth under a root folder as a Debian package would (binaries,
//! units, udev rules, sysusers/tmpfiles, the default configuration, models, body asset, ONNX Runtime, the DepthAI
//! sidecar), so `DIR` can be copied onto a booth box or packaged. Nothing is enabled or started here.

use std::fs;
use std::path::{Path, PathBuf};

type Result<T> = std::result::Result<T, String>;

/// What goes into the root besides the repository's own files.
pub struct Inputs {
    /// The built `lifelike` binary.
    pub lifelike: PathBuf,
    /// The built `lifelike-camera` tool (list, record and replay cameras), when built.
    pub camera_tool: Option<PathBuf>,
    /// The built UI binary, when there is one.
    pub ui: Option<PathBuf>,
    /// `libonnxruntime.so.*` (from `cargo xtask setup`).
    pub onnxruntime: Option<PathBuf>,
    /// The text of `/etc/lifelike/kiosk.toml` (`lifelike config --defaults`); an existing file is kept.
    pub config: String,
}

/// (source relative to the workspace, destination relative to the root, mode)
const FILES: &[(&str, &str, u32)] = &[
    ("systemd/lifelike-kiosk.service", "usr/lib/systemd/system/lifelike-kiosk.service", 0o644),
    ("systemd/lifelike-ui.service", "usr/lib/systemd/system/lifelike-ui.service", 0o644),
    ("systemd/lifelike-stick@.service", "usr/lib/systemd/system/lifelike-stick@.service", 0o644),
    ("systemd/70-lifelike.rules", "usr/lib/udev/rules.d/70-lifelike.rules", 0o644),
    ("systemd/lifelike.sysusers", "usr/lib/sysusers.d/lifelike.conf", 0o644),
    ("systemd/lifelike.tmpfiles", "usr/lib/tmpfiles.d/lifelike.conf", 0o644),
    ("systemd/50-lifelike-poweroff.rules", "usr/share/polkit-1/rules.d/50-lifelike-poweroff.rules", 0o644),
    ("systemd/README.md", "usr/share/doc/lifelike/README.md", 0o644),
    ("appliance/sidecar/lifelike_depthai.py", "usr/lib/lifelike/sidecar/lifelike_depthai.py", 0o755),
];

/// Folders copied whole: (source, destination).
const TREES: &[(&str, &str)] = &[("models", "usr/share/lifelike/models"), ("assets", "usr/share/lifelike/assets")];

fn copy(from: &Path, to: &Path, mode: u32) -> Result<()> {
    use std::os::unix::fs::PermissionsExt;
    if let Some(parent) = to.parent() {
        fs::create_dir_all(parent).map_err(|e| format!("cannot create {}: {e}", parent.display()))?;
    }
    // Through a temporary: a reinstall over a running booth never leaves a half-copied binary.
    let tmp = to.with_file_name(format!(".{}.xtask-install", to.file_name().unwrap_or_default().to_string_lossy()));
    fs::copy(from, &tmp)
        .and_then(|_| fs::set_permissions(&tmp, fs::Permissions::from_mode(mode)))
        .and_then(|_| fs::rename(&tmp, to))
        .map_err(|e| {
            let _ = fs::remove_file(&tmp);
            format!("cannot install {} as {}: {e}", from.display(), to.display())
        })
}

fn copy_tree(from: &Path, to: &Path, installed: &mut Vec<PathBuf>) -> Result<()> {
    let entries = fs::read_dir(from).map_err(|e| format!("cannot read {}: {e}", from.display()))?;
    for entry in entries {
        let entry = entry.map_err(|e| format!("cannot read {}: {e}", from.display()))?;
        let (src, dst) = (entry.path(), to.join(entry.file_name()));
        if src.is_dir() {
            copy_tree(&src, &dst, installed)?;
        } else {
            copy(&src, &dst, 0o644)?;
            installed.push(dst);
        }
    }
    Ok(())
}

/// Lays everything out under `root`; returns the files written.
pub fn lay_out(workspace: &Path, root: &Path, inputs: &Inputs) -> Result<Vec<PathBuf>> {
    let mut installed = Vec::new();
    let bin = root.join("usr/bin/lifelike");
    copy(&inputs.lifelike, &bin, 0o755)?;
    installed.push(bin);
    for (binary, name) in [(&inputs.camera_tool, "lifelike-camera"), (&inputs.ui, "lifelike-ui")] {
        if let Some(b) = binary {
            let dst = root.join("usr/bin").join(name);
            copy(b, &dst, 0o755)?;
            installed.push(dst);
        }
    }
    if let Some(ort) = &inputs.onnxruntime {
        // The unit's ORT_DYLIB_PATH names it without the version.
        let dst = root.join("usr/lib/lifelike/libonnxruntime.so");
        copy(ort, &dst, 0o644)?;
        installed.push(dst);
    }
    for (from, to, mode) in FILES {
        let dst = root.join(to);
        copy(&workspace.join(from), &dst, *mode)?;
        installed.push(dst);
    }
    for (from, to) in TREES {
        copy_tree(&workspace.join(from), &root.join(to), &mut installed)?;
    }
    // The configuration is the operator's: installed once, never overwritten (a package's conffile).
    let config = root.join("etc/lifelike/kiosk.toml");
    if !config.exists() {
        fs::create_dir_all(config.parent().expect("has a parent")).map_err(|e| format!("{}: {e}", config.display()))?;
        fs::write(&config, &inputs.config).map_err(|e| format!("cannot write {}: {e}", config.display()))?;
        installed.push(config);
    }
    Ok(installed)
}

#[cfg(test)]
mod tests {
    //! The shipped units, rules, sysusers and tmpfiles checked with systemd's own tools (Debian's systemd 252,
    //! installed by `cargo xtask setup`) on a root laid out by [`lay_out`].
    use super::*;
    use std::process::Command;

    fn workspace() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).parent().expect("xtask lives in the workspace").to_path_buf()
    }

    fn run(command: &mut Command) -> (bool, String) {
        let out = command.output().unwrap_or_else(|e| panic!("cannot run {command:?}: {e} (run `cargo xtask setup`)"));
        let mut text = String::from_utf8_lossy(&out.stdout).into_owned();
        text.push_str(&String::from_utf8_lossy(&out.stderr));
        (out.status.success(), text)
    }

    /// A laid-out booth root that systemd-analyze can verify against: our files, plus the host's unit files
    /// (verify builds the start transaction: sysinit.target and friends) and the host's binaries our units run.
    fn booth_root(dir: &Path) -> Vec<PathBuf> {
        let inputs = Inputs {
            lifelike: std::env::current_exe().expect("the test binary"),
            camera_tool: None,
            ui: None,
            // Any file stands in for the library: the layout is checked, not the library.
            onnxruntime: Some(workspace().join("systemd/README.md")),
            config: "# test\n".into(),
        };
        let installed = lay_out(&workspace(), dir, &inputs).expect("lay out");
        let units = dir.join("usr/lib/systemd/system");
        for entry in fs::read_dir("/usr/lib/systemd/system").expect("the host has systemd units") {
            let entry = entry.expect("entry");
            let dst = units.join(entry.file_name());
            if !dst.exists() && entry.file_type().is_ok_and(|t| t.is_file()) {
                fs::copy(entry.path(), dst).expect("copy a host unit");
            }
        }
        for b in ["mkdir", "mount", "umount", "rmdir", "cage"] {
            let host = Path::new("/usr/bin").join(b);
            assert!(host.is_file(), "{} is missing: run `cargo xtask setup`", host.display());
            fs::copy(&host, dir.join("usr/bin").join(b)).expect("copy a host binary");
        }
        installed
    }

    fn tempdir(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("lifelike-xtask-{name}-{}", std::process::id()));
        let _ = fs::remove_dir_all(&d);
        fs::create_dir_all(&d).expect("temp dir");
        d
    }

    #[test]
    fn install_lays_out_everything_and_keeps_a_changed_config() {
        let dir = tempdir("layout");
        let installed = booth_root(&dir);
        for f in [
            "usr/bin/lifelike",
            "usr/lib/systemd/system/lifelike-kiosk.service",
            "usr/lib/udev/rules.d/70-lifelike.rules",
            "usr/lib/sysusers.d/lifelike.conf",
            "usr/lib/tmpfiles.d/lifelike.conf",
            "usr/share/polkit-1/rules.d/50-lifelike-poweroff.rules",
            "usr/lib/lifelike/sidecar/lifelike_depthai.py",
            "usr/share/lifelike/models/manifest.json",
            "usr/share/lifelike/assets/body/hm08.json",
            "etc/lifelike/kiosk.toml",
        ] {
            assert!(installed.contains(&dir.join(f)), "{f} not installed");
        }
        // Every path the daemon's unit hands the daemon is one the install lays out (the venv is made on the box).
        let unit = fs::read_to_string(dir.join("usr/lib/systemd/system/lifelike-kiosk.service")).unwrap();
        let ort = dir.join("usr/lib/lifelike/libonnxruntime.so");
        assert!(installed.contains(&ort), "the ONNX Runtime library is installed where ORT_DYLIB_PATH says");
        for line in unit.lines().filter_map(|l| l.strip_prefix("Environment=")) {
            let (key, path) = line.split_once('=').expect("KEY=VALUE");
            if key != "LIFELIKE_DEPTHAI_PYTHON" {
                assert!(dir.join(path.trim_start_matches('/')).exists(), "{key}={path} is not installed");
            }
        }
        let exec = unit.lines().find_map(|l| l.strip_prefix("ExecStart=")).unwrap();
        assert!(exec.starts_with("/usr/bin/lifelike kiosk --config /etc/lifelike/kiosk.toml"), "{exec}");
        use std::os::unix::fs::PermissionsExt;
        let mode = fs::metadata(dir.join("usr/bin/lifelike")).unwrap().permissions().mode();
        assert_eq!(mode & 0o777, 0o755);
        fs::write(dir.join("etc/lifelike/kiosk.toml"), "# changed by the operator\n").unwrap();
        let again = Inputs {
            lifelike: std::env::current_exe().unwrap(),
            camera_tool: None,
            ui: None,
            onnxruntime: None,
            config: "# new defaults\n".into(),
        };
        lay_out(&workspace(), &dir, &again).unwrap();
        assert_eq!(fs::read_to_string(dir.join("etc/lifelike/kiosk.toml")).unwrap(), "# changed by the operator\n");
        fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn systemd_analyze_verify_is_clean_on_every_unit_and_catches_a_broken_one() {
        let dir = tempdir("verify");
        booth_root(&dir);
        for unit in ["lifelike-kiosk.service", "lifelike-ui.service", "lifelike-stick@sdb1.service"] {
            let (ok, text) = run(Command::new("systemd-analyze")
                .args(["verify", "--man=no"])
                .arg(format!("--root={}", dir.display()))
                .arg(unit));
            assert!(ok && text.trim().is_empty(), "systemd-analyze verify {unit}:\n{text}");
        }
        // The check is real: a typo in a directive and a missing binary are reported.
        let unit = dir.join("usr/lib/systemd/system/lifelike-kiosk.service");
        let text = fs::read_to_string(&unit).unwrap().replace("NoNewPrivileges=yes", "NoNewPrivilege=yes");
        fs::write(&unit, text).unwrap();
        fs::remove_file(dir.join("usr/bin/lifelike")).unwrap();
        let (ok, text) = run(Command::new("systemd-analyze")
            .args(["verify", "--man=no"])
            .arg(format!("--root={}", dir.display()))
            .arg("lifelike-kiosk.service"));
        assert!(!ok, "verify passed a broken unit:\n{text}");
        assert!(text.contains("NoNewPrivilege") && text.contains("/usr/bin/lifelike"), "{text}");
        fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn the_daemon_unit_scores_ok_or_better_in_systemd_analyze_security() {
        let unit = workspace().join("systemd/lifelike-kiosk.service");
        let (ok, text) = run(Command::new("systemd-analyze")
            .args(["security", "--offline=yes", "--no-pager", "--threshold=49"])
            .arg(&unit));
        let line = text.lines().find(|l| l.contains("Overall exposure level")).unwrap_or("");
        println!("systemd-analyze security --offline=yes lifelike-kiosk.service: {}", line.trim());
        assert!(ok, "exposure above 4.9:\n{text}");
        let score: f64 = line
            .split(':')
            .nth(1)
            .and_then(|s| s.split_whitespace().next())
            .and_then(|s| s.parse().ok())
            .unwrap_or_else(|| panic!("no score in:\n{text}"));
        // systemd's levels: SAFE below 2, OK below 5 (then MEDIUM, EXPOSED, UNSAFE).
        assert!(score < 5.0 && (line.contains("OK") || line.contains("SAFE")), "{line}");
        // The same tool on a unit without hardening does not score OK: the threshold really is checked.
        let bare = std::env::temp_dir().join(format!("lifelike-bare-{}.service", std::process::id()));
        fs::write(&bare, "[Service]\nExecStart=/usr/bin/true\n").unwrap();
        let (ok, text) =
            run(Command::new("systemd-analyze").args(["security", "--offline=yes", "--threshold=49"]).arg(&bare));
        fs::remove_file(&bare).unwrap();
        assert!(!ok, "an unhardened unit passed the threshold:\n{text}");
    }

    #[test]
    fn sysusers_and_tmpfiles_create_the_users_and_the_spool_in_a_root() {
        let dir = tempdir("users");
        booth_root(&dir);
        let root = format!("--root={}", dir.display());
        let (ok, text) = run(Command::new("systemd-sysusers").arg(&root));
        assert!(ok, "systemd-sysusers:\n{text}");
        let passwd = fs::read_to_string(dir.join("etc/passwd")).unwrap();
        let group = fs::read_to_string(dir.join("etc/group")).unwrap();
        assert!(passwd.lines().any(|l| l.starts_with("lifelike:")), "{passwd}");
        assert!(passwd.lines().any(|l| l.starts_with("lifelike-ui:")), "{passwd}");
        let lifelike = group.lines().find(|l| l.starts_with("lifelike:")).unwrap_or("");
        assert!(lifelike.ends_with(":lifelike-ui"), "the UI must be in the daemon's group: {group}");
        let (ok, text) = run(Command::new("systemd-tmpfiles").args(["--create"]).arg(&root));
        assert!(ok, "systemd-tmpfiles:\n{text}");
        use std::os::unix::fs::{MetadataExt, PermissionsExt};
        let spool = fs::metadata(dir.join("var/lib/lifelike/spool")).expect("the spool was made");
        assert_eq!(spool.permissions().mode() & 0o777, 0o750);
        let uid: u32 =
            passwd.lines().find(|l| l.starts_with("lifelike:")).unwrap().split(':').nth(2).unwrap().parse().unwrap();
        assert_eq!(spool.uid(), uid, "the spool belongs to the daemon's user");
        assert!(dir.join("media/lifelike").is_dir());
        fs::remove_dir_all(&dir).unwrap();
    }

    /// udevadm in systemd 252 has no `verify` (it came in 253): the rules are parsed here by udev's grammar
    /// (comma-separated KEY{attr}OP"value" pairs, match or assign operators), with the key names udev knows.
    #[test]
    fn the_udev_rules_parse_and_give_the_booth_group_its_devices() {
        let text = fs::read_to_string(workspace().join("systemd/70-lifelike.rules")).unwrap();
        let rules = parse_udev_rules(&text).unwrap_or_else(|e| panic!("70-lifelike.rules: {e}"));
        let find = |subsystem: &str| {
            rules
                .iter()
                .find(|r| r.iter().any(|(k, op, v)| k == "SUBSYSTEM" && op == "==" && v == subsystem))
                .unwrap_or_else(|| panic!("no rule for {subsystem}"))
        };
        for subsystem in ["video4linux", "usb", "hidraw", "block"] {
            let rule = find(subsystem);
            assert!(rule.iter().any(|(k, op, v)| k == "GROUP" && op == "=" && v == "lifelike"), "{subsystem}");
            assert!(rule.iter().any(|(k, op, v)| k == "MODE" && op == "=" && v == "0660"), "{subsystem}");
        }
        let hid = find("hidraw");
        assert!(hid.iter().any(|(k, _, v)| k == "ATTRS{idVendor}" && v == "1209"));
        let block = find("block");
        assert!(
            block.iter().any(|(k, op, v)| k == "ENV{SYSTEMD_WANTS}" && op == "+=" && v.starts_with("lifelike-stick@"))
        );
        // The parser refuses what udev would: an unknown key, a bad operator, an unterminated value.
        assert!(parse_udev_rules("SUBSYSTEMS==\"x\", GROUP=\"y\"\n").is_ok());
        assert!(parse_udev_rules("SUBSYSTM==\"x\"\n").is_err());
        assert!(parse_udev_rules("SUBSYSTEM=~\"x\"\n").is_err());
        assert!(parse_udev_rules("SUBSYSTEM==\"x\n").is_err());
        assert!(parse_udev_rules("GROUP==\"x\"\n").is_err(), "GROUP is assign-only");
    }

    type Rule = Vec<(String, String, String)>;

    fn parse_udev_rules(text: &str) -> std::result::Result<Vec<Rule>, String> {
        // Keys that only match, only assign, or both (udev(7)); attribute keys take {name}.
        const MATCH: &[&str] = &[
            "ACTION",
            "DEVPATH",
            "KERNEL",
            "KERNELS",
            "NAME",
            "SYMLINK",
            "SUBSYSTEM",
            "SUBSYSTEMS",
            "DRIVER",
            "DRIVERS",
            "ATTR",
            "ATTRS",
            "SYSCTL",
            "ENV",
            "CONST",
            "TAG",
            "TAGS",
            "TEST",
            "PROGRAM",
            "RESULT",
        ];
        const ASSIGN: &[&str] = &[
            "NAME", "SYMLINK", "OWNER", "GROUP", "MODE", "SECLABEL", "ATTR", "SYSCTL", "ENV", "TAG", "RUN", "LABEL",
            "GOTO", "IMPORT", "OPTIONS",
        ];
        let mut rules = Vec::new();
        for (n, line) in text.lines().enumerate() {
            let line = line.trim();
            if line.is_empty() || line.starts_with('#') {
                continue;
            }
            let err = |m: &str| format!("line {}: {m}: {line}", n + 1);
            let mut rule = Vec::new();
            let mut rest = line;
            while !rest.is_empty() {
                let key_end = rest.find(['=', '!', '+', '-', ':']).ok_or_else(|| err("no operator"))?;
                let key = rest[..key_end].trim();
                let after = &rest[key_end..];
                let op = ["==", "!=", "+=", "-=", ":=", "="]
                    .into_iter()
                    .find(|op| after.starts_with(op))
                    .ok_or_else(|| err("bad operator"))?;
                let value_part = after[op.len()..].trim_start();
                let value_part = value_part.strip_prefix('"').ok_or_else(|| err("value not quoted"))?;
                let close = value_part.find('"').ok_or_else(|| err("unterminated value"))?;
                let value = &value_part[..close];
                let base = key.split('{').next().unwrap_or("");
                if key.contains('{') && !key.ends_with('}') {
                    return Err(err("unterminated {attribute}"));
                }
                let is_match = op == "==" || op == "!=";
                let known = if is_match { MATCH.contains(&base) } else { ASSIGN.contains(&base) };
                if !known {
                    return Err(err(&format!("`{key}` cannot be used with `{op}`")));
                }
                rule.push((key.to_string(), op.to_string(), value.to_string()));
                rest = value_part[close + 1..].trim_start();
                if let Some(r) = rest.strip_prefix(',') {
                    rest = r.trim_start();
                } else if !rest.is_empty() {
                    return Err(err("pairs must be separated by commas"));
                }
            }
            rules.push(rule);
        }
        Ok(rules)
    }
}
