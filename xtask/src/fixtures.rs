//! `cargo xtask bundle-fixtures [--check]`: the guidance fixture bundles under `models/fixtures/` are what
//! `models/fixtures/make_bundles.py` writes (run in the pinned onnx venv that `setup` installs). `--check` writes
//! them into a scratch folder and compares every file with the committed one instead.

use std::fs;
use std::path::{Path, PathBuf};
use std::process::Command;

use crate::setup::Tools;

type Result<T> = std::result::Result<T, String>;

const SCRIPT: &str = "make_bundles.py";

pub fn run(root: &Path, tools: &Tools, check: bool) -> Result<()> {
    let committed = root.join("models").join("fixtures");
    let out =
        if check { tools.tools_dir.join(format!("fixtures-check-{}", std::process::id())) } else { committed.clone() };
    if check {
        let _ = fs::remove_dir_all(&out);
        fs::create_dir_all(&out).map_err(|e| format!("cannot create {}: {e}", out.display()))?;
    }
    let status = Command::new(&tools.onnx_python)
        .arg(committed.join(SCRIPT))
        .arg("fixtures")
        .arg(&out)
        .status()
        .map_err(|e| format!("cannot run {}: {e}", tools.onnx_python.display()))?;
    if !status.success() {
        return Err(format!("{SCRIPT} fixtures failed ({status})"));
    }
    if !check {
        println!("bundle-fixtures: wrote {}", committed.display());
        return Ok(());
    }
    let made = files(&out)?;
    let mut have = files(&committed)?;
    have.retain(|p| p != Path::new(SCRIPT));
    let mut problems = Vec::new();
    for p in &made {
        match (fs::read(out.join(p)), fs::read(committed.join(p))) {
            (Ok(a), Ok(b)) if a == b => {}
            (Ok(_), Ok(_)) => problems.push(format!("{} differs", p.display())),
            _ => problems.push(format!("{} is not committed", p.display())),
        }
    }
    for p in have.iter().filter(|p| !made.contains(p)) {
        problems.push(format!("{} is committed but not made by {SCRIPT}", p.display()));
    }
    let _ = fs::remove_dir_all(&out);
    if problems.is_empty() {
        println!("bundle-fixtures: the committed fixture bundles are what {SCRIPT} makes ({} files)", made.len());
        Ok(())
    } else {
        Err(format!(
            "models/fixtures/ is not what {SCRIPT} makes: {}; run `cargo xtask bundle-fixtures`",
            problems.join(", ")
        ))
    }
}

/// Every file under `dir`, relative to it, sorted.
fn files(dir: &Path) -> Result<Vec<PathBuf>> {
    fn walk(base: &Path, dir: &Path, out: &mut Vec<PathBuf>) -> std::io::Result<()> {
        for e in fs::read_dir(dir)? {
            let e = e?;
            if e.file_type()?.is_dir() {
                if e.file_name() != "__pycache__" {
                    walk(base, &e.path(), out)?;
                }
            } else {
                out.push(e.path().strip_prefix(base).expect("inside").to_path_buf());
            }
        }
        Ok(())
    }
    let mut out = Vec::new();
    walk(dir, dir, &mut out).map_err(|e| format!("cannot list {}: {e}", dir.display()))?;
    out.sort();
    Ok(out)
}
