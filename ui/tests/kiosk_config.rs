//! The UI finds the daemon where the daemon listens: the socket it reads from a kiosk config file (and from a
//! sandbox folder) is the one `lifelike kiosk` itself takes from the same file.

use lifelike_appliance::kiosk::config::Config;
use lifelike_ui::config::UiConfig;
use std::path::Path;

#[test]
fn the_ui_and_the_daemon_agree_on_the_socket() {
    let dir = std::env::temp_dir().join(format!("lifelike-ui-kiosk-config-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    for (name, text) in [
        ("default.toml", "[usb]\nfolder = \"\"\n"),
        ("absolute.toml", "[api]\nsocket = \"/run/booth/api.sock\"\ngroup = \"\"\n"),
        ("relative.toml", "[api]\nsocket = \"run/kiosk.sock\"\n"),
    ] {
        let file = dir.join(name);
        std::fs::write(&file, text).unwrap();
        let daemon = Config::load(&file).unwrap();
        let ui = UiConfig::default().with_kiosk(Some(&file), None).unwrap();
        assert_eq!(ui.socket, daemon.socket, "{name}");
        let sandbox = Path::new("/tmp/booth");
        let ui = UiConfig::default().with_kiosk(Some(&file), Some(sandbox)).unwrap();
        assert_eq!(ui.socket, daemon.sandboxed(sandbox).socket, "{name} in a sandbox");
    }
    assert_eq!(UiConfig::default().socket, Config::default().socket);
    let bad = dir.join("bad.toml");
    std::fs::write(&bad, "[api]\nsocket = 3\n").unwrap();
    let e = UiConfig::default().with_kiosk(Some(&bad), None).unwrap_err();
    assert!(e.contains("bad.toml") && e.contains("api.socket"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}
