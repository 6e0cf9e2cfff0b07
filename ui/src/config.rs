//! The UI's settings: where the daemon is (the kiosk config file's `[api] socket`, so both agree), the screen's
//! DPI (touch targets are sized in millimetres), the language, the idle timeout and the operator PIN. The UI's
//! keys live in their own small TOML file, because the kiosk's config refuses keys it does not know.

use crate::strings::Lang;
use std::path::{Path, PathBuf};
use std::time::Duration;

#[derive(Clone, Debug, PartialEq)]
pub struct UiConfig {
    /// The daemon's API socket; everything else (the avatar file included) comes through it.
    pub socket: PathBuf,
    /// Dots per inch of the touchscreen: a 21.5" 1080p panel has about 102.
    pub dpi: f32,
    pub lang: Lang,
    /// No touch for this long in a screen that waits for the guest: the visit is deleted (after a warning).
    pub idle_timeout: Duration,
    pub idle_warning: Duration,
    /// The operator page: a press this long on the top-left corner, then this PIN.
    pub operator_hold: Duration,
    pub operator_pin: String,
    /// The avatar preview is drawn at this fraction of the screen's pixels and scaled up (the CPU renderer).
    pub render_scale: f32,
}

impl Default for UiConfig {
    fn default() -> Self {
        UiConfig {
            socket: PathBuf::from(lifelike_api::DEFAULT_SOCKET),
            dpi: 102.0,
            lang: Lang::En,
            idle_timeout: Duration::from_secs(60),
            idle_warning: Duration::from_secs(15),
            operator_hold: Duration::from_secs(3),
            operator_pin: "2468".into(),
            render_scale: 0.5,
        }
    }
}

pub const UI_KEYS: &str = "# lifelike-ui settings (every key optional)
dpi = 102.0            # the touchscreen's dots per inch
language = \"en\"        # \"en\" or \"de\"
idle_timeout = 60.0    # seconds without a touch before the visit is deleted
idle_warning = 15.0    # seconds of warning before that
operator_hold = 3.0    # seconds to hold the top-left corner for the operator page
operator_pin = \"2468\"  # digits
render_scale = 0.5     # fraction of the screen's pixels the 3D preview is drawn at
";

impl UiConfig {
    /// The socket of a kiosk config file (as `lifelike kiosk --config` reads it: `[api] socket`, relative to the
    /// file's folder), `sandbox`: as `--dir` puts it. The rest of the file is the daemon's business.
    pub fn with_kiosk(mut self, kiosk_config: Option<&Path>, sandbox: Option<&Path>) -> Result<UiConfig, String> {
        if let Some(p) = kiosk_config {
            let text = std::fs::read_to_string(p).map_err(|e| format!("cannot read {}: {e}", p.display()))?;
            self.socket = socket_of_kiosk_toml(&text, p)?;
        }
        if let Some(d) = sandbox {
            self.socket = d.join(lifelike_api::SANDBOX_SOCKET);
        }
        Ok(self)
    }

    /// Applies the keys of a UI settings file.
    pub fn with_ui_file(self, path: &Path) -> Result<UiConfig, String> {
        let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
        self.with_ui_toml(&text).map_err(|e| format!("{}: {e}", path.display()))
    }

    pub fn with_ui_toml(mut self, text: &str) -> Result<UiConfig, String> {
        let table: toml::Table = text.parse().map_err(|e| format!("not TOML: {e}"))?;
        let seconds = |key: &str, v: &toml::Value| -> Result<Duration, String> {
            let s = v.as_float().or_else(|| v.as_integer().map(|i| i as f64)).ok_or(format!("`{key}`: a number"))?;
            if !(0.0..=86_400.0).contains(&s) {
                return Err(format!("`{key}` = {s}: expected 0 to 86400 seconds"));
            }
            Ok(Duration::from_secs_f64(s))
        };
        for (key, v) in &table {
            match key.as_str() {
                "dpi" => {
                    let d = v.as_float().or_else(|| v.as_integer().map(|i| i as f64)).ok_or("`dpi`: a number")?;
                    if !(30.0..=1000.0).contains(&d) {
                        return Err(format!("`dpi` = {d}: expected 30 to 1000"));
                    }
                    self.dpi = d as f32;
                }
                "language" => {
                    let s = v.as_str().ok_or("`language`: a string")?;
                    self.lang = Lang::parse(s).ok_or(format!("`language` = \"{s}\": expected \"en\" or \"de\""))?;
                }
                "idle_timeout" => self.idle_timeout = seconds(key, v)?,
                "idle_warning" => self.idle_warning = seconds(key, v)?,
                "operator_hold" => self.operator_hold = seconds(key, v)?,
                "operator_pin" => {
                    let s = v.as_str().ok_or("`operator_pin`: a string of digits")?;
                    if s.is_empty() || s.len() > 12 || !s.bytes().all(|b| b.is_ascii_digit()) {
                        return Err(format!("`operator_pin`: 1 to 12 digits, not \"{s}\""));
                    }
                    self.operator_pin = s.into();
                }
                "render_scale" => {
                    let f = v.as_float().ok_or("`render_scale`: a number")?;
                    if !(0.1..=1.0).contains(&f) {
                        return Err(format!("`render_scale` = {f}: expected 0.1 to 1.0"));
                    }
                    self.render_scale = f as f32;
                }
                other => return Err(format!("unknown key `{other}`")),
            }
        }
        if self.idle_warning >= self.idle_timeout {
            return Err("`idle_warning` must be shorter than `idle_timeout`".into());
        }
        Ok(self)
    }

    /// Points per millimetre at `pixels_per_point`.
    pub fn points_per_mm(&self, pixels_per_point: f32) -> f32 {
        self.dpi / 25.4 / pixels_per_point.max(0.1)
    }
}

/// `[api] socket` of a kiosk config's text (the default when it is not given); a relative path is the file's.
pub fn socket_of_kiosk_toml(text: &str, file: &Path) -> Result<PathBuf, String> {
    let table: toml::Table = text.parse().map_err(|e| format!("{}: not TOML: {e}", file.display()))?;
    let socket = match table.get("api").and_then(|a| a.get("socket")) {
        None => return Ok(PathBuf::from(lifelike_api::DEFAULT_SOCKET)),
        Some(v) => v.as_str().ok_or(format!("{}: `api.socket`: expected a string", file.display()))?,
    };
    if socket.is_empty() {
        return Err(format!("{}: `api.socket` must not be empty", file.display()));
    }
    let p = PathBuf::from(socket);
    Ok(if p.is_relative() { file.parent().unwrap_or(Path::new(".")).join(p) } else { p })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_documented_keys_parse_and_bad_ones_are_named() {
        let c = UiConfig::default().with_ui_toml(UI_KEYS).unwrap();
        assert_eq!(c, UiConfig::default());
        let c = UiConfig::default().with_ui_toml("language = \"de\"\ndpi = 160\n").unwrap();
        assert_eq!((c.lang, c.dpi), (Lang::De, 160.0));
        assert!(UiConfig::default().with_ui_toml("langauge = \"de\"").unwrap_err().contains("langauge"));
        assert!(UiConfig::default().with_ui_toml("operator_pin = \"12a\"").unwrap_err().contains("digits"));
        assert!(UiConfig::default().with_ui_toml("idle_warning = 90").unwrap_err().contains("shorter"));
        assert!(UiConfig::default().with_ui_toml("dpi = 5").unwrap_err().contains("30 to 1000"));
    }
}
