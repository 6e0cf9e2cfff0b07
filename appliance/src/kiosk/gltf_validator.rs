//! The automatic guest's check of each exported GLB with the Khronos glTF-Validator: the workspace's one bridge
//! script, `tests/validator/validate.cjs`, run under node with `GLTF_VALIDATOR_MODULE` (which `cargo xtask setup`
//! prints), exactly as the tests crate runs it. The appliance does not depend on the tests crate; only the
//! counts and the first messages are read here.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

/// Messages kept per file in the summary (the counts are always complete).
const KEPT_MESSAGES: usize = 8;

/// What the validator found in one file.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Findings {
    pub errors: u64,
    pub warnings: u64,
    pub infos: u64,
    pub hints: u64,
    /// "CODE: message" of the first errors and warnings.
    pub messages: Vec<String>,
}

/// The installed validator module, when `GLTF_VALIDATOR_MODULE` names one; None: the check is off.
pub fn module_from_env() -> Option<PathBuf> {
    std::env::var_os("GLTF_VALIDATOR_MODULE").filter(|m| !m.is_empty()).map(PathBuf::from)
}

/// The bridge script: `LIFELIKE_GLTF_VALIDATOR_SCRIPT`, else the one in this source tree.
fn script() -> PathBuf {
    match std::env::var_os("LIFELIKE_GLTF_VALIDATOR_SCRIPT") {
        Some(s) if !s.is_empty() => PathBuf::from(s),
        _ => Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/validator/validate.cjs"),
    }
}

/// Validates one GLB file. `Err`: the validator could not run (node or the module missing, unreadable output),
/// which the guest counts as a failure rather than as a pass.
pub fn validate(module: &Path, glb: &Path) -> Result<Findings, String> {
    let script = script();
    let output = Command::new("node")
        .arg(&script)
        .arg(glb)
        .env("GLTF_VALIDATOR_MODULE", module)
        .stdin(Stdio::null())
        .output()
        .map_err(|e| format!("cannot start `node {}`: {e}; run `cargo xtask setup`", script.display()))?;
    if !output.status.success() {
        return Err(format!(
            "glTF-Validator could not validate {} ({}): {}",
            glb.display(),
            output.status,
            String::from_utf8_lossy(&output.stderr).trim()
        ));
    }
    let stdout = String::from_utf8_lossy(&output.stdout);
    let line = stdout.lines().find(|l| !l.trim().is_empty()).ok_or("glTF-Validator printed nothing")?;
    parse(line).map_err(|e| format!("unreadable glTF-Validator output ({e}): {line}"))
}

fn parse(line: &str) -> Result<Findings, String> {
    let json: serde_json::Value = serde_json::from_str(line).map_err(|e| e.to_string())?;
    let count = |key: &str| json.get(key).and_then(serde_json::Value::as_u64).ok_or_else(|| format!("no `{key}`"));
    let messages = json
        .get("messages")
        .and_then(serde_json::Value::as_array)
        .ok_or("no `messages`")?
        .iter()
        // Severity 0 is an error, 1 a warning; infos and hints are only counted.
        .filter(|m| m.get("severity").and_then(serde_json::Value::as_u64).is_some_and(|s| s <= 1))
        .take(KEPT_MESSAGES)
        .map(|m| {
            let text = |key: &str| m.get(key).and_then(serde_json::Value::as_str).unwrap_or("").to_owned();
            format!("{}: {}", text("code"), text("message"))
        })
        .collect();
    Ok(Findings {
        errors: count("errors")?,
        warnings: count("warnings")?,
        infos: count("infos")?,
        hints: count("hints")?,
        messages,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_bridge_line_is_read_and_only_errors_and_warnings_are_kept() {
        let line = r#"{"file":"a.glb","errors":1,"warnings":0,"infos":2,"hints":0,"truncated":false,"messages":[
            {"code":"UNUSED_OBJECT","message":"unused","severity":2,"pointer":"/x","offset":null},
            {"code":"ACCESSOR_MIN_MISMATCH","message":"min","severity":0,"pointer":"/a","offset":null}]}"#
            .replace('\n', "");
        let f = parse(&line).unwrap();
        assert_eq!((f.errors, f.warnings, f.infos, f.hints), (1, 0, 2, 0));
        assert_eq!(f.messages, vec!["ACCESSOR_MIN_MISMATCH: min".to_string()]);
        assert!(parse(r#"{"errors":0}"#).is_err());
    }
}
