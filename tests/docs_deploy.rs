//! The README's Deploy steps put the binary, the config and the models where the systemd unit
//! and the example config look for them, and name only files the repository has: an operator
//! who follows them gets a service that starts. The steps are prose, so nothing else would
//! notice when a path in the unit or the example config moves.
#![cfg(all(feature = "ipc", feature = "inference"))]

use livehps::daemon::config::DEFAULT_PATH;
use std::path::{Path, PathBuf};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn read(rel: &str) -> String {
    std::fs::read_to_string(root().join(rel)).unwrap_or_else(|e| panic!("{rel}: {e}"))
}

/// The value of `Key=` in the unit (the first one).
fn unit_value<'a>(unit: &'a str, key: &str) -> &'a str {
    unit.lines()
        .find_map(|l| l.strip_prefix(key)?.strip_prefix('='))
        .unwrap_or_else(|| panic!("systemd/livehps.service has no {key}="))
}

#[test]
fn readme_deploy_installs_what_the_unit_and_the_example_config_name() {
    let readme = read("README.md");
    let deploy = readme
        .split("\n## Deploy")
        .nth(1)
        .expect("README.md has a Deploy section");
    let unit = read("systemd/livehps.service");
    let has = |s: &str| deploy.contains(s);

    // The binary and the config the unit starts, where the steps install them.
    let exec: Vec<&str> = unit_value(&unit, "ExecStart").split_whitespace().collect();
    assert_eq!(
        exec[1..],
        ["run", "--config", DEFAULT_PATH],
        "ExecStart runs the daemon on its default config"
    );
    assert!(
        has(&format!("target/release/livehps {}", exec[0])),
        "Deploy installs the binary at {}",
        exec[0]
    );
    assert!(
        has(&format!("config/livehps.example.toml {DEFAULT_PATH}")),
        "Deploy installs the example config at {DEFAULT_PATH}"
    );
    // The user and group the unit runs as are the ones the steps create and give the config.
    let user = unit_value(&unit, "User");
    assert_eq!(unit_value(&unit, "Group"), user);
    assert!(has("useradd --system") && has(&format!("nologin {user}")));
    assert!(has(&format!("-g {user} config/livehps.example.toml")));

    // The model files the example config names are installed at those paths.
    let example: toml::Table = read("config/livehps.example.toml")
        .parse()
        .expect("the example config is TOML");
    for key in ["model", "body_model"] {
        let p = example["pipeline"][key]
            .as_str()
            .unwrap_or_else(|| panic!("pipeline.{key} is a path"));
        let p = Path::new(p);
        let (dir, file) = (p.parent().unwrap(), p.file_name().unwrap());
        let line = format!("/{} {}/", file.to_string_lossy(), dir.display());
        assert!(
            deploy
                .lines()
                .any(|l| l.contains("install") && l.contains(&line)),
            "Deploy installs pipeline.{key} = {}",
            p.display()
        );
    }

    // Every repository file the steps install or pass exists.
    let named: Vec<&str> = deploy
        .split_whitespace()
        .map(|w| w.trim_end_matches([';', ',', ')']))
        .filter(|w| {
            let in_repo = ["systemd/", "config/", "models/", "firmware-config/"]
                .iter()
                .any(|d| w.starts_with(d));
            in_repo && !w.ends_with('/')
        })
        .collect();
    assert!(named.len() >= 6, "{named:?}");
    for f in named {
        assert!(
            root().join(f).is_file(),
            "Deploy names {f}, which is not in the repository"
        );
    }
    for f in ["systemd/livehps.service", "systemd/99-livehps.conf"] {
        assert!(has(f), "Deploy installs {f}");
    }
}
