//! Installs the tools the project needs outside Cargo, idempotently:
//!
//! * Debian packages: `node`, `npm`, `python3` with pip, and the Vulkan software driver (Mesa lavapipe);
//! * the ONNX Runtime library, unpacked from the PyPI wheel `onnxruntime==1.31.1` into `target/tools/`;
//! * the Khronos glTF-Validator, the npm package `gltf-validator`, into `target/tools/`;
//! * the web viewers the avatar is tested in, three.js (with puppeteer-core to drive Debian's Chromium, and
//!   pixiv's three-vrm and three-vrm-animation) and Google's `<model-viewer>`, from npm into `target/tools/browser/`;
//! * a Python virtual environment with the DepthAI SDK (`depthai==3.12.0`) for the OAK camera's sidecar, in
//!   `target/tools/depthai-venv-3.12.0/`;
//! * a Python virtual environment with `onnx==1.23.2` (numpy and protobuf pinned beside it) for the script that
//!   builds the guidance fixture bundles, `models/fixtures/make_bundles.py`, in `target/tools/onnx-venv-1.23.2/`.
//!
//! A second run only looks at files and prints nothing. Everything under `target/tools/` is written so that an
//! interrupted run never leaves something that a later run takes for installed: single files are written under a
//! temporary name and renamed, and the npm install is only trusted once its marker file exists.

use std::fs;
use std::io::{self, Write};
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};

type Result<T> = std::result::Result<T, String>;

pub const ORT_VERSION: &str = "1.31.1";
pub const VALIDATOR_VERSION: &str = "2.0.0-dev.3.10";
pub const DEPTHAI_VERSION: &str = "3.12.0";
pub const ONNX_VERSION: &str = "1.23.2";
/// What the fixture script imports, pinned so that it writes the same bytes everywhere.
const ONNX_PACKAGES: &[&str] = &["onnx==1.23.2", "numpy==2.4.6", "protobuf==7.37.0", "ml_dtypes==0.7.0"];
/// three.js r187 and the puppeteer-core that drives Chromium (no browser download: it uses /usr/bin/chromium), and
/// pixiv's VRM loader and VRM Animation loader for three.js, which use that three.
const THREE_PACKAGES: &[(&str, &str)] = &[
    ("three", "0.187.0"),
    ("puppeteer-core", "25.16.0"),
    ("@pixiv/three-vrm", "3.5.5"),
    ("@pixiv/three-vrm-animation", "3.5.5"),
];
/// model-viewer in its own folder: it wants three ^0.183 beside it (its bundle carries its own copy).
const MODEL_VIEWER_PACKAGES: &[(&str, &str)] = &[("@google/model-viewer", "4.4.0")];
/// meshoptimizer's gltfpack (its WebAssembly build): the tool that writes the meshopt-compressed, quantized files the
/// eval must read (`target/tools/gltfpack/node_modules/.bin/gltfpack`).
const GLTFPACK_PACKAGES: &[(&str, &str)] = &[("gltfpack", "0.24.0")];

/// Debian packages needed whatever is on PATH: the Vulkan software driver (the wgpu tests); libclang for the
/// `v4l` crate's bindgen; systemd and udev for `systemd-analyze` and `udevadm verify` on the units and rules;
/// python3-venv for the DepthAI sidecar's environment; cage, the kiosk compositor the UI unit starts (so
/// `systemd-analyze verify` checks that unit against the real binary, and the UI is tested under it) with xwayland,
/// without which Debian's cage 0.1.4 refuses to start at all; chromium, where the avatar is opened in three.js and
/// model-viewer.
const DEBIAN_PACKAGES: &[&str] = &[
    "mesa-vulkan-drivers",
    "libvulkan1",
    "libclang-dev",
    "systemd",
    "udev",
    "python3-venv",
    "cage",
    "xwayland",
    "chromium",
];

/// Commands needed on PATH, with the Debian package that provides each.
const COMMANDS: &[(&str, &str)] = &[("node", "nodejs"), ("npm", "npm"), ("python3", "python3")];

const RETRY: &str = "retry with `cargo xtask setup`";

/// Where the installed tools are; hand them to child processes with [`Tools::child_env`].
#[derive(Debug, Clone)]
pub struct Tools {
    /// `libonnxruntime.so.1.31.1`, for `ORT_DYLIB_PATH`.
    pub ort_dylib: PathBuf,
    /// The installed `node_modules/gltf-validator` directory.
    pub validator_module: PathBuf,
    /// `<workspace>/target/tools`.
    pub tools_dir: PathBuf,
    /// The Python of the DepthAI sidecar's virtual environment.
    pub depthai_python: PathBuf,
    /// `target/tools/browser`, with `three/` and `model-viewer/` npm folders.
    pub browser_dir: PathBuf,
    /// The Python of the venv with `onnx`, for `models/fixtures/make_bundles.py`.
    pub onnx_python: PathBuf,
}

impl Tools {
    /// The environment variables that tell the project's programs and tests where the tools are.
    pub fn child_env(&self) -> Vec<(String, String)> {
        vec![
            ("ORT_DYLIB_PATH".into(), self.ort_dylib.to_string_lossy().into_owned()),
            ("LIFELIKE_TOOLS_DIR".into(), self.tools_dir.to_string_lossy().into_owned()),
            ("GLTF_VALIDATOR_MODULE".into(), self.validator_module.to_string_lossy().into_owned()),
            ("LIFELIKE_DEPTHAI_PYTHON".into(), self.depthai_python.to_string_lossy().into_owned()),
            ("LIFELIKE_BROWSER_TOOLS".into(), self.browser_dir.to_string_lossy().into_owned()),
            ("LIFELIKE_ONNX_PYTHON".into(), self.onnx_python.to_string_lossy().into_owned()),
        ]
    }
}

/// Makes sure every tool is installed (installing what is missing) and says where they are.
pub fn ensure_tools(root: &Path) -> Result<Tools> {
    let root = if root.is_absolute() {
        root.to_path_buf()
    } else {
        std::env::current_dir().map_err(|e| format!("cannot read the current directory: {e}"))?.join(root)
    };
    let tools_dir = root.join("target").join("tools");
    ensure_debian_packages()?;
    fs::create_dir_all(&tools_dir).map_err(|e| format!("cannot create {}: {e}", tools_dir.display()))?;
    let ort_dylib = ensure_onnxruntime(&tools_dir)?;
    let validator_module = ensure_validator(&tools_dir)?;
    let depthai_python = ensure_depthai_venv(&tools_dir)?;
    let browser_dir = tools_dir.join("browser");
    ensure_npm(&browser_dir.join("three"), THREE_PACKAGES)?;
    ensure_npm(&browser_dir.join("model-viewer"), MODEL_VIEWER_PACKAGES)?;
    ensure_npm(&tools_dir.join("gltfpack"), GLTFPACK_PACKAGES)?;
    let onnx_python = ensure_onnx_venv(&tools_dir)?;
    Ok(Tools { ort_dylib, validator_module, tools_dir, depthai_python, browser_dir, onnx_python })
}

// ---------------------------------------------------------------------------------------------------------------
// Debian packages

fn ensure_debian_packages() -> Result<()> {
    let mut missing: Vec<&str> = Vec::new();
    for &(command, package) in COMMANDS {
        if find_on_path(command).is_none() {
            missing.push(package);
        }
    }
    // `python3 -m pip` needs both; pip can only be asked once python3 is there.
    if missing.contains(&"python3") || !has_pip() {
        missing.push("python3-pip");
    }
    for package in dpkg_missing(DEBIAN_PACKAGES) {
        missing.push(package);
    }
    if missing.is_empty() {
        return Ok(());
    }

    let list = missing.join(" ");
    if !is_root() {
        return Err(format!(
            "missing Debian packages ({list}); install them with\n    sudo apt-get install -y --no-install-recommends {list}\nthen run `cargo xtask setup` again"
        ));
    }
    eprintln!("xtask setup: installing Debian packages: {list}");
    apt_get(&["update"])?;
    let mut install = vec!["install", "-y", "--no-install-recommends"];
    install.extend(missing.iter().copied());
    apt_get(&install)?;

    // Check again: a package can install without providing the command (e.g. a PATH that misses /usr/bin).
    let mut still: Vec<String> = COMMANDS
        .iter()
        .filter(|(command, _)| find_on_path(command).is_none())
        .map(|(command, _)| format!("command `{command}`"))
        .collect();
    if find_on_path("python3").is_some() && !has_pip() {
        still.push("`python3 -m pip`".into());
    }
    still.extend(dpkg_missing(DEBIAN_PACKAGES).into_iter().map(|p| format!("package {p}")));
    if still.is_empty() {
        Ok(())
    } else {
        Err(format!("after `apt-get install -y --no-install-recommends {list}` still missing: {}", still.join(", ")))
    }
}

/// The first executable file called `name` in the directories of PATH.
fn find_on_path(name: &str) -> Option<PathBuf> {
    use std::os::unix::fs::PermissionsExt;
    let path = std::env::var_os("PATH")?;
    std::env::split_paths(&path).map(|dir| dir.join(name)).find(|candidate| {
        fs::metadata(candidate).map(|m| m.is_file() && m.permissions().mode() & 0o111 != 0).unwrap_or(false)
    })
}

fn has_pip() -> bool {
    Command::new("python3")
        .args(["-c", "import pip"])
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .map(|s| s.success())
        .unwrap_or(false)
}

/// The packages of `packages` that dpkg does not report as installed (all of them when dpkg-query cannot run).
pub(crate) fn dpkg_missing<'a>(packages: &[&'a str]) -> Vec<&'a str> {
    let output = Command::new("dpkg-query")
        .arg("-W")
        .arg("-f=${Package} ${Status}\n")
        .args(packages)
        .stdin(Stdio::null())
        .output();
    let Ok(output) = output else { return packages.to_vec() };
    // Missing packages make dpkg-query exit non-zero but still print the found ones; read stdout either way.
    let stdout = String::from_utf8_lossy(&output.stdout);
    packages
        .iter()
        .copied()
        .filter(|package| {
            !stdout.lines().any(|line| {
                let mut parts = line.splitn(2, ' ');
                let name = parts.next().unwrap_or("");
                let status = parts.next().unwrap_or("");
                // A multi-arch package may be listed as NAME:ARCH.
                (name == *package || name.split(':').next() == Some(package)) && status.contains("install ok installed")
            })
        })
        .collect()
}

/// Whether this process runs as root, from the effective uid in /proc/self/status (falling back to `id -u`).
pub(crate) fn is_root() -> bool {
    if let Ok(status) = fs::read_to_string("/proc/self/status")
        && let Some(line) = status.lines().find(|l| l.starts_with("Uid:"))
    {
        // Uid: real effective saved filesystem
        return line.split_whitespace().nth(2) == Some("0");
    }
    Command::new("id").arg("-u").output().map(|o| String::from_utf8_lossy(&o.stdout).trim() == "0").unwrap_or(false)
}

pub(crate) fn apt_get(args: &[&str]) -> Result<()> {
    let mut command = Command::new("apt-get");
    command.args(args).env("DEBIAN_FRONTEND", "noninteractive");
    run_quiet(command, &format!("apt-get {}", args.join(" "))).map(drop)
}

// ---------------------------------------------------------------------------------------------------------------
// ONNX Runtime

fn ensure_onnxruntime(tools_dir: &Path) -> Result<PathBuf> {
    let lib_name = format!("libonnxruntime.so.{ORT_VERSION}");
    let install_dir = tools_dir.join(format!("onnxruntime-{ORT_VERSION}"));
    let lib = install_dir.join(&lib_name);
    if lib.is_file() {
        return Ok(lib);
    }
    eprintln!(
        "xtask setup: installing onnxruntime {ORT_VERSION} (the PyPI wheel's {lib_name}) into {}",
        install_dir.display()
    );

    let wheels = tools_dir.join("wheels");
    fs::create_dir_all(&wheels).map_err(|e| format!("cannot create {}: {e}", wheels.display()))?;
    let mut wheel = find_wheel(&wheels);
    if wheel.is_none() {
        download_wheel(&wheels)?;
        wheel = find_wheel(&wheels);
    }
    let wheel = wheel.ok_or_else(|| {
        format!(
            "pip downloaded no onnxruntime-{ORT_VERSION} wheel for this machine ({}) into {}; {RETRY}",
            std::env::consts::ARCH,
            wheels.display()
        )
    })?;

    let member = format!("onnxruntime/capi/{lib_name}");
    fs::create_dir_all(&install_dir).map_err(|e| format!("cannot create {}: {e}", install_dir.display()))?;
    if let Err(first) = extract_member(&wheel, &member, &lib) {
        // A wheel left half-written by an interrupted download: fetch it again, once.
        fs::remove_file(&wheel).map_err(|e| format!("{first}; and cannot remove {}: {e}", wheel.display()))?;
        download_wheel(&wheels)?;
        let wheel =
            find_wheel(&wheels).ok_or_else(|| format!("{first}; and pip downloaded no wheel again; {RETRY}"))?;
        extract_member(&wheel, &member, &lib).map_err(|e| format!("{e}; {RETRY}"))?;
    }
    Ok(lib)
}

/// The onnxruntime wheel in `wheels` that fits this machine's architecture, if one was downloaded.
fn find_wheel(wheels: &Path) -> Option<PathBuf> {
    let prefix = format!("onnxruntime-{ORT_VERSION}-");
    let arch = std::env::consts::ARCH; // "x86_64", "aarch64": the same words as in the wheels' platform tags
    let mut found: Vec<PathBuf> = fs::read_dir(wheels)
        .ok()?
        .filter_map(|entry| entry.ok())
        .map(|entry| entry.path())
        .filter(|path| {
            let name = path.file_name().and_then(|n| n.to_str()).unwrap_or("");
            name.starts_with(&prefix) && name.ends_with(".whl") && name.contains("linux") && name.contains(arch)
        })
        .collect();
    found.sort();
    found.pop()
}

fn download_wheel(wheels: &Path) -> Result<()> {
    let spec = format!("onnxruntime=={ORT_VERSION}");
    let mut command = Command::new("python3");
    command.args([
        "-m",
        "pip",
        "download",
        "--disable-pip-version-check",
        "--no-deps",
        "--only-binary=:all:",
        &spec,
        "-d",
    ]);
    command.arg(wheels);
    run_quiet(command, &format!("python3 -m pip download --no-deps --only-binary=:all: {spec} -d {}", wheels.display()))
        .map(drop)
}

/// Copies one member of a zip file to `dest`, through a temporary file renamed at the end.
fn extract_member(zip_path: &Path, member: &str, dest: &Path) -> Result<()> {
    use std::os::unix::fs::PermissionsExt;
    let file = fs::File::open(zip_path).map_err(|e| format!("cannot open {}: {e}", zip_path.display()))?;
    let mut archive = zip::ZipArchive::new(io::BufReader::new(file))
        .map_err(|e| format!("{} is not a readable wheel: {e}", zip_path.display()))?;
    let mut entry = archive.by_name(member).map_err(|e| format!("{} has no {member}: {e}", zip_path.display()))?;

    let tmp = temp_name(dest);
    let result = (|| -> io::Result<()> {
        let mut out = fs::File::create(&tmp)?;
        // io::copy reads the entry to its end, where the zip crate checks the CRC.
        io::copy(&mut entry, &mut out)?;
        out.flush()?;
        out.sync_all()?;
        fs::set_permissions(&tmp, fs::Permissions::from_mode(0o755))?;
        fs::rename(&tmp, dest)
    })();
    if let Err(e) = result {
        let _ = fs::remove_file(&tmp);
        return Err(format!("cannot extract {member} from {} to {}: {e}", zip_path.display(), dest.display()));
    }
    Ok(())
}

/// `DIR/.NAME.tmp-PID`, beside `path`, so that the rename stays on one file system.
fn temp_name(path: &Path) -> PathBuf {
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    path.with_file_name(format!(".{name}.tmp-{}", std::process::id()))
}

// ---------------------------------------------------------------------------------------------------------------
// glTF-Validator

fn ensure_validator(tools_dir: &Path) -> Result<PathBuf> {
    let prefix = tools_dir.join("gltf-validator");
    ensure_npm(&prefix, &[("gltf-validator", VALIDATOR_VERSION)])?;
    Ok(prefix.join("node_modules").join("gltf-validator"))
}

/// npm packages at exact versions in their own folder, trusted once the marker naming them all exists.
fn ensure_npm(prefix: &Path, packages: &[(&str, &str)]) -> Result<()> {
    let specs: Vec<String> = packages.iter().map(|(name, version)| format!("{name}@{version}")).collect();
    let marker = prefix.join(".installed");
    let module = |name: &str| prefix.join("node_modules").join(name);
    let wanted = specs.join("\n") + "\n";
    if fs::read_to_string(&marker).is_ok_and(|m| m == wanted)
        && packages.iter().all(|(name, version)| installed_version(&module(name)).as_deref() == Some(*version))
    {
        return Ok(());
    }
    let list = specs.join(" ");
    eprintln!("xtask setup: installing {list} from npm into {}", prefix.display());
    fs::create_dir_all(prefix).map_err(|e| format!("cannot create {}: {e}", prefix.display()))?;
    let _ = fs::remove_file(&marker);
    let mut command = Command::new("npm");
    command.args(["install", "--no-audit", "--no-fund", "--prefix"]).arg(prefix).args(&specs);
    run_quiet(command, &format!("npm install --no-audit --no-fund --prefix {} {list}", prefix.display()))?;
    for (name, version) in packages {
        match installed_version(&module(name)) {
            Some(v) if v == *version => {}
            other => {
                return Err(format!(
                    "after `npm install {list}`, {} has version {}; {RETRY}",
                    module(name).join("package.json").display(),
                    other.as_deref().unwrap_or("(none)")
                ));
            }
        }
    }
    // Written only once npm has finished: an interrupted install is redone.
    write_atomic(&marker, wanted.as_bytes())
}

// ---------------------------------------------------------------------------------------------------------------
// DepthAI (the OAK sidecar's Python environment)

/// A virtual environment with `depthai==3.12.0` (and numpy, its one dependency); trusted once its marker exists,
/// so an interrupted pip run is redone.
fn ensure_depthai_venv(tools_dir: &Path) -> Result<PathBuf> {
    let venv = tools_dir.join(format!("depthai-venv-{DEPTHAI_VERSION}"));
    let python = venv.join("bin").join("python");
    let marker = venv.join(".installed");
    if marker.is_file() && python.is_file() {
        return Ok(python);
    }
    eprintln!("xtask setup: creating {} with depthai=={DEPTHAI_VERSION}", venv.display());
    let _ = fs::remove_file(&marker);
    if !python.is_file() {
        let mut command = Command::new("python3");
        command.args(["-m", "venv"]).arg(&venv);
        run_quiet(command, &format!("python3 -m venv {}", venv.display()))?;
    }
    let spec = format!("depthai=={DEPTHAI_VERSION}");
    let mut command = Command::new(&python);
    command.args(["-m", "pip", "install", "--disable-pip-version-check", "--only-binary=:all:", &spec]);
    run_quiet(command, &format!("{} -m pip install --only-binary=:all: {spec}", python.display()))?;
    let mut command = Command::new(&python);
    command.args(["-c", "import depthai, numpy; print(depthai.__version__)"]);
    let output = run_quiet(command, "import depthai")?;
    // depthai logs a warning on stdout when there is no USB (containers, CI): the version is the last line.
    let stdout = String::from_utf8_lossy(&output.stdout);
    let version = stdout.lines().last().unwrap_or("").trim().to_string();
    if version != DEPTHAI_VERSION {
        return Err(format!("the venv's depthai is {version}, expected {DEPTHAI_VERSION}; {RETRY}"));
    }
    write_atomic(&marker, format!("{spec}\n").as_bytes())?;
    Ok(python)
}

/// A virtual environment with the pinned `onnx` (for the fixture bundles' script); trusted once its marker names
/// exactly the pinned packages, so an interrupted pip run or a changed pin is redone.
fn ensure_onnx_venv(tools_dir: &Path) -> Result<PathBuf> {
    let venv = tools_dir.join(format!("onnx-venv-{ONNX_VERSION}"));
    let python = venv.join("bin").join("python");
    let marker = venv.join(".installed");
    let wanted = ONNX_PACKAGES.join("\n") + "\n";
    if python.is_file() && fs::read_to_string(&marker).is_ok_and(|m| m == wanted) {
        return Ok(python);
    }
    eprintln!("xtask setup: creating {} with {}", venv.display(), ONNX_PACKAGES.join(" "));
    let _ = fs::remove_file(&marker);
    if !python.is_file() {
        let mut command = Command::new("python3");
        command.args(["-m", "venv"]).arg(&venv);
        run_quiet(command, &format!("python3 -m venv {}", venv.display()))?;
    }
    let mut command = Command::new(&python);
    command.args(["-m", "pip", "install", "--disable-pip-version-check", "--only-binary=:all:"]).args(ONNX_PACKAGES);
    run_quiet(command, &format!("{} -m pip install {}", python.display(), ONNX_PACKAGES.join(" ")))?;
    let mut command = Command::new(&python);
    command.args(["-c", "import onnx; print(onnx.__version__)"]);
    let output = run_quiet(command, "import onnx")?;
    let version = String::from_utf8_lossy(&output.stdout).trim().to_string();
    if version != ONNX_VERSION {
        return Err(format!("the venv's onnx is {version}, expected {ONNX_VERSION}; {RETRY}"));
    }
    write_atomic(&marker, wanted.as_bytes())?;
    Ok(python)
}

fn installed_version(module: &Path) -> Option<String> {
    let text = fs::read_to_string(module.join("package.json")).ok()?;
    let json: serde_json::Value = serde_json::from_str(&text).ok()?;
    json.get("version")?.as_str().map(str::to_owned)
}

fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let tmp = temp_name(path);
    fs::write(&tmp, bytes).and_then(|()| fs::rename(&tmp, path)).map_err(|e| {
        let _ = fs::remove_file(&tmp);
        format!("cannot write {}: {e}", path.display())
    })
}

// ---------------------------------------------------------------------------------------------------------------

/// Runs a command with its output captured; on failure the error names the command and shows the end of its output.
fn run_quiet(mut command: Command, shown: &str) -> Result<Output> {
    let program = command.get_program().to_string_lossy().into_owned();
    let output = command
        .stdin(Stdio::null())
        .output()
        .map_err(|e| format!("cannot start `{program}` for `{shown}`: {e}; {RETRY}"))?;
    if output.status.success() {
        return Ok(output);
    }
    let mut text = String::from_utf8_lossy(&output.stdout).into_owned();
    text.push_str(&String::from_utf8_lossy(&output.stderr));
    let lines: Vec<&str> = text.lines().filter(|l| !l.trim().is_empty()).collect();
    let tail = lines[lines.len().saturating_sub(15)..].join("\n    ");
    Err(format!("`{shown}` failed ({}):\n    {tail}\n{RETRY}", output.status))
}
