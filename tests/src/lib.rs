//! Helpers for the cross-crate acceptance tests, above all the bridge to the Khronos glTF-Validator.
//!
//! [`validate_glb`] runs `tests/validator/validate.cjs` under node with the npm package `gltf-validator` that
//! `cargo xtask setup` installs into `target/tools/`. It never skips: without the validator it is an error.

use std::fmt;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use serde_json::Value;

/// The workspace root (the parent of this crate's directory).
pub fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().expect("the tests crate lives inside the workspace").to_path_buf()
}

/// Severity numbers as the validator reports them.
pub const SEVERITY_ERROR: u64 = 0;
pub const SEVERITY_WARNING: u64 = 1;
pub const SEVERITY_INFO: u64 = 2;
pub const SEVERITY_HINT: u64 = 3;

/// One issue found by the validator.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ValidatorMessage {
    /// The validator's issue code, e.g. `ACCESSOR_MIN_MISMATCH`.
    pub code: String,
    pub message: String,
    /// 0 error, 1 warning, 2 info, 3 hint.
    pub severity: u64,
    /// JSON pointer of the offending object; empty for issues in the binary layout (see `offset`).
    pub pointer: String,
    /// Byte offset, for issues in the binary layout.
    pub offset: Option<u64>,
}

/// What the validator found in one file.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ValidationReport {
    pub errors: u64,
    pub warnings: u64,
    pub infos: u64,
    pub hints: u64,
    pub messages: Vec<ValidatorMessage>,
}

impl ValidationReport {
    /// The messages of one severity (see the `SEVERITY_*` constants).
    pub fn with_severity(&self, severity: u64) -> impl Iterator<Item = &ValidatorMessage> {
        self.messages.iter().filter(move |m| m.severity == severity)
    }

    /// Whether some message has this issue code.
    pub fn has_code(&self, code: &str) -> bool {
        self.messages.iter().any(|m| m.code == code)
    }
}

fn severity_name(severity: u64) -> &'static str {
    match severity {
        SEVERITY_ERROR => "error",
        SEVERITY_WARNING => "warning",
        SEVERITY_INFO => "info",
        SEVERITY_HINT => "hint",
        _ => "unknown",
    }
}

impl fmt::Display for ValidatorMessage {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{} {}: {}", severity_name(self.severity), self.code, self.message)?;
        if !self.pointer.is_empty() {
            write!(f, " (at {})", self.pointer)?;
        } else if let Some(offset) = self.offset {
            write!(f, " (at byte {offset})")?;
        }
        Ok(())
    }
}

impl fmt::Display for ValidationReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "glTF-Validator: {} errors, {} warnings, {} infos, {} hints",
            self.errors, self.warnings, self.infos, self.hints
        )?;
        for message in &self.messages {
            write!(f, "\n  {message}")?;
        }
        Ok(())
    }
}

const NOT_INSTALLED: &str = "glTF-Validator not installed: run `cargo xtask test` (or `cargo xtask setup`)";

/// The installed `node_modules/gltf-validator` directory: `GLTF_VALIDATOR_MODULE`, or where `cargo xtask setup`
/// puts it.
fn validator_module() -> Result<PathBuf, String> {
    let module = match std::env::var_os("GLTF_VALIDATOR_MODULE") {
        Some(dir) if !dir.is_empty() => PathBuf::from(dir),
        _ => workspace_root().join("target/tools/gltf-validator/node_modules/gltf-validator"),
    };
    if module.join("package.json").is_file() {
        Ok(module)
    } else {
        Err(format!("{NOT_INSTALLED} (looked in {})", module.display()))
    }
}

/// Runs the Khronos glTF-Validator on a GLB file.
///
/// `Ok` whenever the validator ran, whatever it found: look at `errors` and `warnings`. `Err` when it could not
/// run (not installed, node missing, the file unreadable).
pub fn validate_glb(path: &Path) -> Result<ValidationReport, String> {
    let module = validator_module()?;
    let script = workspace_root().join("tests/validator/validate.cjs");
    let output = Command::new("node")
        .arg(&script)
        .arg(path)
        .env("GLTF_VALIDATOR_MODULE", &module)
        .stdin(Stdio::null())
        .output()
        .map_err(|e| format!("cannot start `node` for {}: {e}; run `cargo xtask setup`", script.display()))?;
    let stdout = String::from_utf8_lossy(&output.stdout);
    let stderr = String::from_utf8_lossy(&output.stderr);
    if !output.status.success() {
        return Err(format!(
            "glTF-Validator could not validate {} ({}): {}",
            path.display(),
            output.status,
            stderr.trim()
        ));
    }
    let line = stdout
        .lines()
        .find(|l| !l.trim().is_empty())
        .ok_or_else(|| format!("glTF-Validator printed nothing for {}; stderr: {}", path.display(), stderr.trim()))?;
    parse_report(line).map_err(|e| format!("unreadable glTF-Validator output for {} ({e}): {line}", path.display()))
}

fn parse_report(line: &str) -> Result<ValidationReport, String> {
    let json: Value = serde_json::from_str(line).map_err(|e| e.to_string())?;
    let count = |key: &str| json.get(key).and_then(Value::as_u64).ok_or_else(|| format!("no count `{key}`"));
    let messages = json
        .get("messages")
        .and_then(Value::as_array)
        .ok_or("no `messages` array")?
        .iter()
        .map(|m| {
            let text = |key: &str| m.get(key).and_then(Value::as_str).unwrap_or("").to_owned();
            Ok(ValidatorMessage {
                code: text("code"),
                message: text("message"),
                severity: m.get("severity").and_then(Value::as_u64).ok_or("a message without severity")?,
                pointer: text("pointer"),
                offset: m.get("offset").and_then(Value::as_u64),
            })
        })
        .collect::<Result<Vec<_>, String>>()?;
    Ok(ValidationReport {
        errors: count("errors")?,
        warnings: count("warnings")?,
        infos: count("infos")?,
        hints: count("hints")?,
        messages,
    })
}

/// The folder with the browser test's npm packages (`three/`, `model-viewer/`), installed by `cargo xtask setup`.
fn browser_tools() -> Result<PathBuf, String> {
    let dir = match std::env::var_os("LIFELIKE_BROWSER_TOOLS") {
        Some(dir) if !dir.is_empty() => PathBuf::from(dir),
        _ => workspace_root().join("target/tools/browser"),
    };
    if dir.join("three/node_modules/three/package.json").is_file()
        && dir.join("model-viewer/node_modules/@google/model-viewer/package.json").is_file()
    {
        Ok(dir)
    } else {
        Err(format!("three.js and model-viewer not installed in {}: run `cargo xtask setup`", dir.display()))
    }
}

/// Opens a GLB in three.js and in `<model-viewer>` in headless Chromium (tests/browser/viewers.mjs) and returns
/// what they reported; the pictures the spec asks for are written into `out_dir`.
pub fn open_in_viewers(glb: &Path, spec: &Value, out_dir: &Path) -> Result<Value, String> {
    std::fs::create_dir_all(out_dir).map_err(|e| format!("{}: {e}", out_dir.display()))?;
    let spec_path = out_dir.join("spec.json");
    std::fs::write(&spec_path, spec.to_string()).map_err(|e| format!("{}: {e}", spec_path.display()))?;
    run_browser_check("viewers.mjs", &[glb, &spec_path, out_dir])
}

/// Runs one of the browser checks in tests/browser/ under node with the installed browser tools and returns the
/// JSON report it prints last. `Err` when it could not run, never because of what it found.
pub fn run_browser_check(script: &str, args: &[&Path]) -> Result<Value, String> {
    let tools = browser_tools()?;
    let script = workspace_root().join("tests/browser").join(script);
    let output = Command::new("node")
        .arg(&script)
        .args(args)
        .env("LIFELIKE_BROWSER_TOOLS", &tools)
        .stdin(Stdio::null())
        .output()
        .map_err(|e| format!("cannot start `node` for {}: {e}; run `cargo xtask setup`", script.display()))?;
    let stdout = String::from_utf8_lossy(&output.stdout);
    if !output.status.success() {
        return Err(format!(
            "the browser check {} could not run ({}): {}",
            script.display(),
            output.status,
            String::from_utf8_lossy(&output.stderr).trim()
        ));
    }
    let line = stdout.lines().rev().find(|l| l.starts_with('{')).ok_or("the browser check printed no report")?;
    serde_json::from_str(line).map_err(|e| format!("unreadable browser report ({e}): {line}"))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A GLB container around a JSON chunk and a BIN chunk, each padded as the spec asks.
    fn glb(json: &str, bin: &[u8]) -> Vec<u8> {
        let mut json = json.as_bytes().to_vec();
        while !json.len().is_multiple_of(4) {
            json.push(b' ');
        }
        let mut bin = bin.to_vec();
        while !bin.len().is_multiple_of(4) {
            bin.push(0);
        }
        let total = 12 + 8 + json.len() + 8 + bin.len();
        let mut out = Vec::with_capacity(total);
        out.extend_from_slice(b"glTF");
        out.extend_from_slice(&2u32.to_le_bytes());
        out.extend_from_slice(&(total as u32).to_le_bytes());
        out.extend_from_slice(&(json.len() as u32).to_le_bytes());
        out.extend_from_slice(b"JSON");
        out.extend_from_slice(&json);
        out.extend_from_slice(&(bin.len() as u32).to_le_bytes());
        out.extend_from_slice(b"BIN\0");
        out.extend_from_slice(&bin);
        out
    }

    /// One triangle in the XY plane; `count` is the POSITION accessor's count (3 for a valid file).
    fn triangle(count: u32) -> Vec<u8> {
        let positions: [f32; 9] = [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0];
        let bin: Vec<u8> = positions.iter().flat_map(|v| v.to_le_bytes()).collect();
        let json = format!(
            r#"{{"asset":{{"version":"2.0","generator":"lifelike-tests"}},
"buffers":[{{"byteLength":{len}}}],
"bufferViews":[{{"buffer":0,"byteLength":{len},"target":34962}}],
"accessors":[{{"bufferView":0,"componentType":5126,"count":{count},"type":"VEC3","min":[0,0,0],"max":[1,1,0]}}],
"meshes":[{{"primitives":[{{"attributes":{{"POSITION":0}}}}]}}],
"nodes":[{{"mesh":0}}],
"scenes":[{{"nodes":[0]}}],
"scene":0}}"#,
            len = bin.len()
        );
        glb(&json, &bin)
    }

    /// Writes `bytes` to a file of its own in the temp directory, validates it and removes it.
    fn validate_bytes(name: &str, bytes: &[u8]) -> ValidationReport {
        let path = std::env::temp_dir().join(format!("lifelike-tests-{}-{name}.glb", std::process::id()));
        std::fs::write(&path, bytes).unwrap();
        let report = validate_glb(&path);
        let _ = std::fs::remove_file(&path);
        report.unwrap_or_else(|e| panic!("{e}"))
    }

    #[test]
    fn minimal_triangle_is_valid() {
        let report = validate_bytes("valid-triangle", &triangle(3));
        assert_eq!((report.errors, report.warnings), (0, 0), "{report}");
    }

    #[test]
    fn accessor_past_its_buffer_is_an_error() {
        let report = validate_bytes("accessor-too-long", &triangle(30));
        assert!(report.errors > 0, "{report}");
        assert!(report.with_severity(SEVERITY_ERROR).count() as u64 == report.errors, "{report}");
        assert!(report.has_code("ACCESSOR_TOO_LONG"), "{report}");
    }

    #[test]
    fn wrong_header_length_is_an_error() {
        let mut bytes = Vec::new();
        bytes.extend_from_slice(b"glTF");
        bytes.extend_from_slice(&2u32.to_le_bytes());
        bytes.extend_from_slice(&100u32.to_le_bytes()); // the file is 12 bytes long
        let report = validate_bytes("bad-length", &bytes);
        assert!(report.errors > 0, "{report}");
        assert!(report.has_code("GLB_LENGTH_MISMATCH"), "{report}");
    }

    #[test]
    fn unreadable_file_is_an_error_not_a_report() {
        let missing = std::env::temp_dir().join(format!("lifelike-tests-{}-does-not-exist.glb", std::process::id()));
        assert!(validate_glb(&missing).is_err());
    }

    #[test]
    fn report_lists_its_messages() {
        let report = parse_report(
            r#"{"file":"x.glb","errors":1,"warnings":0,"infos":0,"hints":0,"messages":[{"code":"GLB_LENGTH_MISMATCH","message":"Declared length (100) does not match GLB length (12).","severity":0,"pointer":"","offset":12}]}"#,
        )
        .unwrap();
        assert_eq!(report.errors, 1);
        assert_eq!(report.messages[0].offset, Some(12));
        let text = report.to_string();
        assert!(text.contains("1 errors"), "{text}");
        assert!(text.contains("error GLB_LENGTH_MISMATCH: Declared length (100)"), "{text}");
        assert!(text.contains("(at byte 12)"), "{text}");
    }
}
