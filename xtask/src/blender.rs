//! `cargo xtask check-blender [GLB...]`: an optional check, not part of CI, that Debian's Blender imports the
//! booth's GLBs as a user would (File > Import > glTF 2.0): one armature with the file's joint count, one skinned
//! mesh, every animation as an action, the mesh's height within 2 cm of the file's, no NaN in the deformed mesh at
//! five frames of each action. Installs the `blender` package (apt, idempotent) first. Blender does the importing
//! and measuring (`blender/check_glb.py`); the comparison with the file's own figures is here.

use crate::Result;
use std::path::{Path, PathBuf};
use std::process::Command;

const SCRIPT: &str = include_str!("../blender/check_glb.py");
const HEIGHT_TOLERANCE_M: f64 = 0.02;

pub fn run(root: &Path, args: &[String]) -> Result<()> {
    let files: Vec<PathBuf> = if args.is_empty() {
        // What `cargo xtask demo` writes to its stick folder.
        let usb = root.join("out/demo/usb");
        let mut found: Vec<PathBuf> = std::fs::read_dir(&usb)
            .into_iter()
            .flatten()
            .flatten()
            .map(|e| e.path())
            .filter(|p| p.extension().is_some_and(|x| x == "glb"))
            .collect();
        found.sort();
        if found.is_empty() {
            return Err(format!("no GLB in {}: run `cargo xtask demo` or name the files", usb.display()));
        }
        found
    } else {
        args.iter().map(PathBuf::from).collect()
    };
    ensure_blender()?;
    let script = std::env::temp_dir().join(format!("lifelike-check-glb-{}.py", std::process::id()));
    std::fs::write(&script, SCRIPT).map_err(|e| format!("{}: {e}", script.display()))?;
    let mut failed = Vec::new();
    for file in &files {
        match check(&script, file) {
            Ok(()) => println!("{}: ok", file.display()),
            Err(e) => {
                println!("{}: FAILED: {e}", file.display());
                failed.push(file.display().to_string());
            }
        }
    }
    let _ = std::fs::remove_file(&script);
    if failed.is_empty() { Ok(()) } else { Err(format!("Blender check failed for {}", failed.join(", "))) }
}

/// Blender, and numpy for its glTF add-on (only recommended by Debian's package, so
/// `--no-install-recommends` leaves it out).
const PACKAGES: &[&str] = &["blender", "python3-numpy"];

fn ensure_blender() -> Result<()> {
    let missing = crate::setup::dpkg_missing(PACKAGES);
    if missing.is_empty() {
        return Ok(());
    }
    let list = missing.join(" ");
    if !crate::setup::is_root() {
        return Err(format!(
            "missing Debian packages ({list}); install them with\n    sudo apt-get install -y \
             --no-install-recommends {list}\nthen run `cargo xtask check-blender` again"
        ));
    }
    eprintln!("xtask check-blender: installing Debian packages: {list}");
    crate::setup::apt_get(&["update"])?;
    let mut install = vec!["install", "-y", "--no-install-recommends"];
    install.extend(missing.iter().copied());
    crate::setup::apt_get(&install)
}

/// The file's own figures: joint count, animation names, the mesh's height (POSITION's min/max in Y).
struct Expected {
    joints: usize,
    animations: Vec<String>,
    height_m: f64,
}

fn expected(glb: &[u8]) -> Result<Expected> {
    let u32_at = |o: usize| glb.get(o..o + 4).map(|b| u32::from_le_bytes(b.try_into().unwrap()) as usize);
    if glb.get(0..4) != Some(b"glTF".as_slice()) || u32_at(16) != Some(0x4E4F534A) {
        return Err("not a GLB with a JSON chunk first".into());
    }
    let len = u32_at(12).ok_or("truncated GLB")?;
    let json: serde_json::Value = serde_json::from_slice(glb.get(20..20 + len).ok_or("truncated JSON chunk")?)
        .map_err(|e| format!("JSON chunk: {e}"))?;
    let joints = json["skins"][0]["joints"].as_array().ok_or("no skin")?.len();
    let animations = json["animations"]
        .as_array()
        .ok_or("no animations")?
        .iter()
        .map(|a| a["name"].as_str().unwrap_or("").to_string())
        .collect();
    let position = json["meshes"][0]["primitives"][0]["attributes"]["POSITION"].as_u64().ok_or("no POSITION")?;
    let accessor = &json["accessors"][position as usize];
    let (min, max) = (accessor["min"][1].as_f64(), accessor["max"][1].as_f64());
    let height_m = max.zip(min).map(|(a, b)| a - b).ok_or("POSITION has no min/max")?;
    Ok(Expected { joints, animations, height_m })
}

fn check(script: &Path, file: &Path) -> Result<()> {
    let glb = std::fs::read(file).map_err(|e| e.to_string())?;
    let want = expected(&glb)?;
    let output = Command::new("blender")
        .args(["--background", "--factory-startup", "--python-exit-code", "1", "--python"])
        .arg(script)
        .arg("--")
        .arg(file)
        .output()
        .map_err(|e| format!("cannot start blender: {e}"))?;
    let stdout = String::from_utf8_lossy(&output.stdout);
    let Some(line) = stdout.lines().find_map(|l| l.strip_prefix("LIFELIKE-BLENDER ")) else {
        let tail: String = format!("{stdout}{}", String::from_utf8_lossy(&output.stderr));
        let tail = &tail[tail.len().saturating_sub(3000)..];
        return Err(format!("blender printed no report ({}):\n{tail}", output.status));
    };
    let got: serde_json::Value = serde_json::from_str(line).map_err(|e| format!("blender's report: {e}"))?;
    let mut problems = Vec::new();
    let count = |k: &str| got[k].as_u64().unwrap_or(0);
    println!(
        "{}: {} armature(s), bones {}, {} mesh(es), {} skinned; the file: {} joints, {} animations, height {:.4} m",
        file.display(),
        count("armatures"),
        got["bones"],
        count("meshes"),
        count("skinned_meshes"),
        want.joints,
        want.animations.len(),
        want.height_m
    );
    if count("armatures") != 1 || count("skinned_meshes") != 1 {
        problems.push(format!(
            "{} armatures and {} skinned meshes, expected one of each",
            count("armatures"),
            count("skinned_meshes")
        ));
    }
    if got["bones"][0].as_u64() != Some(want.joints as u64) {
        problems.push(format!("the armature has {} bones, the file {} joints", got["bones"], want.joints));
    }
    let actions: Vec<&str> = got["actions"].as_array().into_iter().flatten().filter_map(|a| a.as_str()).collect();
    // The importer names an action after its animation (with the object's name appended when it must tell
    // several objects' actions apart).
    for name in &want.animations {
        if !actions.iter().any(|a| a == name || a.starts_with(&format!("{name}_"))) {
            problems.push(format!("animation {name} is no action (actions: {actions:?})"));
        }
    }
    if let Some(h) = got["rest_height_m"].as_f64() {
        println!(
            "  {} vertices, rest height {h:.4} m (file {:.4} m, difference {:.1} mm), finite: {}",
            got["vertices"],
            want.height_m,
            (h - want.height_m).abs() * 1e3,
            got["rest_finite"]
        );
        if (h - want.height_m).abs() > HEIGHT_TOLERANCE_M || got["rest_finite"] != true {
            problems.push(format!("rest height {h:.4} m against the file's {:.4} m", want.height_m));
        }
    }
    for clip in got["clips"].as_array().into_iter().flatten() {
        println!(
            "  action {}: frames {}, finite {}, height {:.3}-{:.3} m, {} bones move (armature space), vertices travel up to {:.3} m",
            clip["action"].as_str().unwrap_or("?"),
            clip["frames"],
            clip["finite"],
            clip["min_height_m"].as_f64().unwrap_or(f64::NAN),
            clip["max_height_m"].as_f64().unwrap_or(f64::NAN),
            clip["bones_moving"],
            clip["max_vertex_travel_m"].as_f64().unwrap_or(f64::NAN)
        );
        if clip["finite"] != true {
            problems.push(format!("NaN or infinity in the mesh under action {}", clip["action"]));
        }
    }
    if problems.is_empty() { Ok(()) } else { Err(problems.join("; ")) }
}
