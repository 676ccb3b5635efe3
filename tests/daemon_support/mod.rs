//! Shared by the tests/daemon_*.rs loopback tests: the test model and capture, a config made
//! from config/livehps.example.toml, the daemon as a child process (its log collected), and
//! the sensor emulator (`livehps emulate`) as the sensor, its exit summary parsed.
//!
//! The model: tests need an ONNX file with the deploy interface, small enough for a debug
//! build. First choice: target/inference-ref/model.onnx (tiny, written by the README's test
//! command); then a tiny one exported once into target/daemon-test/tiny.onnx with the
//! training code (the venv of LIVEHPS_PYTHON, .venv or .venv-anny); last the shipped model:
//!   cd training && ../.venv-anny/bin/python -c "import torch; torch.manual_seed(0);
//!   from livehps_train.model import LiveHPS; from livehps_train.config import preset;
//!   from livehps_train.export import export_onnx;
//!   export_onnx(LiveHPS(preset('tiny')).eval(), '../target/daemon-test/tiny.onnx')"
//! Without torch the shipped model is used; the tiny model is never committed.
#![allow(dead_code)]

pub mod emu;
pub mod proc;

use std::path::{Path, PathBuf};
use std::process::Command;

pub fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

pub fn work_dir() -> PathBuf {
    let d = root().join("target/daemon-test");
    std::fs::create_dir_all(&d).expect("create target/daemon-test");
    d
}

/// The ONNX model for the tests: the reference or tiny model if there is one (fast in a debug
/// build), else the shipped model, which is in the repository. A checkout without any is
/// broken, and the daemon tests fail rather than pass without having run.
pub fn model() -> PathBuf {
    find_model().unwrap_or_else(|| {
        panic!(
            "no ONNX model for the daemon tests: models/livehps-edge-f32.onnx is missing \
             (target/inference-ref/model.onnx is made by the test command)"
        )
    })
}

fn find_model() -> Option<PathBuf> {
    let reference = root().join("target/inference-ref/model.onnx");
    if reference.is_file() {
        return Some(reference);
    }
    let tiny = work_dir().join("tiny.onnx");
    if tiny.is_file() {
        return Some(tiny);
    }
    let shipped = root().join("models/livehps-edge-f32.onnx");
    let py = std::env::var_os("LIVEHPS_PYTHON")
        .map(PathBuf::from)
        .into_iter()
        .chain([
            root().join(".venv/bin/python"),
            root().join(".venv-anny/bin/python"),
        ])
        .find(|p| p.is_file());
    let Some(py) = py else {
        return shipped.is_file().then_some(shipped);
    };
    let script = format!(
        "import torch; torch.manual_seed(0)\nfrom livehps_train.model import LiveHPS\nfrom livehps_train.config import preset\n\
         from livehps_train.export import export_onnx\nexport_onnx(LiveHPS(preset('tiny')).eval(), {:?})\n",
        tiny.display().to_string()
    );
    let ok = Command::new(py)
        .arg("-c")
        .arg(script)
        .current_dir(root().join("training"))
        .status()
        .is_ok_and(|s| s.success());
    if ok && tiny.is_file() {
        Some(tiny)
    } else {
        shipped.is_file().then_some(shipped)
    }
}

/// A short simulated capture (scenes/test-small.toml: OS1-32 512x10, two people):
/// (capture.pcap, metadata.json), made once with `livehps simulate`.
pub fn capture() -> (PathBuf, PathBuf) {
    let dir = work_dir().join("sim");
    let (pcap, meta) = (dir.join("capture.pcap"), dir.join("metadata.json"));
    if !(pcap.is_file() && meta.is_file()) {
        let st = Command::new(env!("CARGO_BIN_EXE_livehps"))
            .args(["simulate", "--scene"])
            .arg(root().join("scenes/test-small.toml"))
            .arg("--out")
            .arg(&dir)
            .status()
            .expect("run livehps simulate");
        assert!(st.success(), "livehps simulate failed");
    }
    (pcap, meta)
}

/// The same scene (scenes/test-small.toml) simulated with the sensor in another lidar mode
/// (e.g. "1024x10"): (capture.pcap, metadata.json), made once.
pub fn capture_in_mode(mode: &str) -> (PathBuf, PathBuf) {
    capture_variant(mode, "RNG19_RFL8_SIG16_NIR16")
}

/// [`capture_in_mode`] with another lidar profile too.
pub fn capture_variant(mode: &str, profile: &str) -> (PathBuf, PathBuf) {
    let dir = work_dir().join(format!("sim-{mode}-{profile}"));
    let (pcap, meta) = (dir.join("capture.pcap"), dir.join("metadata.json"));
    if !(pcap.is_file() && meta.is_file()) {
        let text = std::fs::read_to_string(root().join("scenes/test-small.toml"))
            .expect("scenes/test-small.toml");
        // Line edits (the TOML writer here has no arrays of tables): mode and profile, and the
        // body model's path made absolute for the scene's new directory.
        let body = root().join("models/body/open-body.npz");
        let mut out = String::new();
        let mut edited = 0;
        for line in text.lines() {
            let line = if line.starts_with("mode = ") {
                edited += 1;
                format!("mode = {mode:?}")
            } else if line.starts_with("profile = ") {
                edited += 1;
                format!("profile = {profile:?}")
            } else if line.starts_with("body_model = ") {
                edited += 1;
                format!("body_model = {:?}", body.to_str().expect("utf-8 path"))
            } else {
                line.to_string()
            };
            out.push_str(&line);
            out.push('\n');
        }
        assert_eq!(
            edited, 3,
            "scenes/test-small.toml: mode, profile and body_model lines"
        );
        std::fs::create_dir_all(&dir).expect("dir");
        let scene = dir.join("scene.toml");
        std::fs::write(&scene, out).expect("write scene");
        let st = Command::new(env!("CARGO_BIN_EXE_livehps"))
            .args(["simulate", "--scene"])
            .arg(&scene)
            .arg("--out")
            .arg(&dir)
            .status()
            .expect("run livehps simulate");
        assert!(st.success(), "livehps simulate {mode} failed");
    }
    (pcap, meta)
}

/// Config edits shared by the loopback tests: loopback ports, the test model, a unique
/// sensor name, a counter line every second, a short background warm-up.
pub fn base_edits(lp: u16, ip: u16, model: &Path, name: &str) -> Vec<(&'static str, String)> {
    let q = |s: &str| format!("{s:?}");
    vec![
        ("input.bind", q("127.0.0.1")),
        ("input.lidar_port", lp.to_string()),
        ("input.imu_port", ip.to_string()),
        ("pipeline.model", q(model.to_str().expect("utf-8 path"))),
        (
            "pipeline.body_model",
            q(root()
                .join("models/body/open-body.npz")
                .to_str()
                .expect("utf-8 path")),
        ),
        ("ipc.sensor_name", q(name)),
        ("health.log_interval_s", "1.0".into()),
        ("pipeline.perception.bg_learn_scans", "5".into()),
    ]
}

/// Waits until the daemon's counter line shows `key` >= `min`; returns the value.
pub fn wait_counter(d: &proc::Proc, key: &str, min: u64, timeout: std::time::Duration) -> u64 {
    let t0 = std::time::Instant::now();
    loop {
        let v = d.counters("published=").get(key).copied().unwrap_or(0);
        if v >= min {
            return v;
        }
        assert!(
            t0.elapsed() < timeout,
            "{key} stayed below {min}:\n{}",
            d.lines().join("\n")
        );
        std::thread::sleep(std::time::Duration::from_millis(200));
    }
}

/// A UDP port free right now on 127.0.0.1 (and the next one, for the IMU).
pub fn free_port_pair() -> (u16, u16) {
    for _ in 0..50 {
        let a = std::net::UdpSocket::bind("127.0.0.1:0").expect("bind");
        let p = a.local_addr().expect("addr").port();
        if p < 65535 && std::net::UdpSocket::bind(("127.0.0.1", p + 1)).is_ok() {
            return (p, p + 1);
        }
    }
    panic!("no free UDP port pair");
}

pub fn free_tcp_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .expect("bind")
        .local_addr()
        .expect("addr")
        .port()
}

/// The example config with `edits` applied: ("table.key", TOML value text).
pub fn config_from_example(dir: &Path, name: &str, edits: &[(&str, String)]) -> PathBuf {
    let text = std::fs::read_to_string(root().join("config/livehps.example.toml"))
        .expect("example config");
    let mut doc: toml::Table = toml::from_str(&text).expect("example config parses");
    for (key, value) in edits {
        let parts: Vec<&str> = key.split('.').collect();
        let (last, tables) = parts.split_last().expect("key");
        let mut t = &mut doc;
        for p in tables {
            t = t
                .entry(p.to_string())
                .or_insert_with(|| toml::Value::Table(toml::Table::new()))
                .as_table_mut()
                .expect("table");
        }
        let v: toml::Table = toml::from_str(&format!("v = {value}")).expect("edit value");
        t.insert(last.to_string(), v["v"].clone());
    }
    std::fs::create_dir_all(dir).expect("dir");
    let path = dir.join(name);
    let mut out = String::new();
    write_table(&doc, "", &mut out);
    std::fs::write(&path, out).expect("write config");
    path
}

/// TOML text of a table (the crate is built without toml's serializer).
fn write_table(t: &toml::Table, prefix: &str, out: &mut String) {
    fn value(v: &toml::Value) -> String {
        match v {
            toml::Value::String(s) => format!("{s:?}"),
            toml::Value::Integer(i) => i.to_string(),
            toml::Value::Float(f) => format!("{f:?}"),
            toml::Value::Boolean(b) => b.to_string(),
            toml::Value::Array(a) => {
                format!("[{}]", a.iter().map(value).collect::<Vec<_>>().join(", "))
            }
            other => panic!("unsupported TOML value {other:?}"),
        }
    }
    for (k, v) in t.iter().filter(|(_, v)| !v.is_table()) {
        out.push_str(&format!("{k} = {}\n", value(v)));
    }
    for (k, v) in t.iter() {
        if let toml::Value::Table(sub) = v {
            let name = if prefix.is_empty() {
                k.clone()
            } else {
                format!("{prefix}.{k}")
            };
            out.push_str(&format!("\n[{name}]\n"));
            write_table(sub, &name, out);
        }
    }
}

/// A unique sensor name per test run, so parallel tests do not share services.
pub fn unique_name(tag: &str) -> String {
    format!("{tag}{}", std::process::id())
}

/// Does an iceoryx2 publish-subscribe service of this name exist (its shared memory)?
pub fn service_exists(name: &str) -> bool {
    use iceoryx2::prelude::*;
    let Ok(n) = ServiceName::new(name) else {
        return false;
    };
    ipc::Service::does_exist(
        &n,
        Config::global_config(),
        MessagingPattern::PublishSubscribe,
    )
    .unwrap_or(false)
}
