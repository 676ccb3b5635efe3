//! End to end: `livehps replay` of a simulated capture in one process while a Rust subscriber
//! (`livehps echo`), a Python subscriber (clients/python) and a C++ one (clients/c's example
//! over the C client library) in three others receive every frame; what they receive equals
//! results.jsonl; another subscriber killed mid-stream changes nothing for the others. The
//! ctypes layout of the Python client and the C header's layout equal the Rust layout.
#![cfg(all(feature = "ipc", feature = "inference"))]

use serde_json::Value;
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::time::Duration;

#[path = "support/mount.rs"]
mod mount;
#[path = "support/reference.rs"]
mod reference;
use reference::model;

fn python() -> Option<PathBuf> {
    reference::python_with("iceoryx2")
}

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The C++ example (clients/c/examples/echo.cpp) built against the C client library, which
/// the README's test command builds first (`cargo build -p livehps-c`) beside this build's
/// binary.
fn cpp_echo() -> Option<PathBuf> {
    let dir = PathBuf::from(env!("CARGO_BIN_EXE_livehps"))
        .parent()
        .map(PathBuf::from)
        .unwrap_or_default();
    if !dir.join("liblivehps_c.so").exists() {
        if std::env::var_os("LIVEHPS_REQUIRE_REFERENCE").is_some() {
            panic!(
                "{}: missing (cargo build -p livehps-c)",
                dir.join("liblivehps_c.so").display()
            );
        }
        eprintln!(
            "skipping the C++ client: no liblivehps_c.so in {}",
            dir.display()
        );
        return None;
    }
    let exe = dir.join(format!("livehps-echo-cpp-{}", std::process::id()));
    let out = Command::new("g++")
        .args(["-std=c++17", "-O1", "-Wall", "-Wextra", "-Werror", "-I"])
        .arg(root().join("clients/c/include"))
        .arg(root().join("clients/c/examples/echo.cpp"))
        .arg("-L")
        .arg(&dir)
        .arg("-llivehps_c")
        .arg(format!("-Wl,-rpath,{}", dir.display()))
        .arg("-o")
        .arg(&exe)
        .output()
        .expect("g++ (the C++ compiler) must be installed");
    assert!(
        out.status.success(),
        "g++ echo.cpp: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    Some(exe)
}

fn lines(text: &str) -> Vec<Value> {
    text.lines()
        .filter(|l| !l.trim().is_empty())
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("{e}: {l}")))
        .collect()
}

/// Numeric JSON equality up to f32 printing differences.
fn same(a: &Value, b: &Value) -> bool {
    match (a, b) {
        (Value::Number(x), Value::Number(y)) => {
            let (x, y) = (
                x.as_f64().unwrap_or(f64::NAN),
                y.as_f64().unwrap_or(f64::NAN),
            );
            x == y || (x - y).abs() <= 1e-6 * x.abs().max(1.0)
        }
        (Value::Array(x), Value::Array(y)) => {
            x.len() == y.len() && x.iter().zip(y).all(|(a, b)| same(a, b))
        }
        (Value::Object(x), Value::Object(y)) => {
            x.len() == y.len() && x.iter().all(|(k, v)| y.get(k).is_some_and(|w| same(v, w)))
        }
        _ => a == b,
    }
}

#[test]
fn rust_and_python_subscribers_receive_every_frame() {
    let (Some(py), Some(model)) = (python(), model()) else {
        return;
    };
    let sensor = format!("e2e-{}", std::process::id());
    let bin = env!("CARGO_BIN_EXE_livehps");
    let echo = |idle: &str| {
        Command::new(bin)
            .args([
                "echo",
                "--sensor",
                &sensor,
                "--json",
                "--idle-timeout",
                idle,
            ])
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap()
    };
    let rust_sub = echo("4");
    let mut doomed = echo("30");
    let py_sub = Command::new(&py)
        .arg(root().join("clients/python/livehps_client.py"))
        .args(["--sensor", &sensor, "--json", "--idle-timeout", "4"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Read the subscribers' output as it comes: a full pipe would stall them, and a stalled
    // subscriber loses frames by design.
    let drain = |c: std::process::Child| std::thread::spawn(move || c.wait_with_output().unwrap());
    let cpp = cpp_echo();
    let cpp_sub = cpp.as_ref().map(|exe| {
        Command::new(exe)
            .args(["--sensor", &sensor, "--idle-timeout", "4"])
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap()
    });
    let (rust_out, py_out) = (drain(rust_sub), drain(py_sub));
    let cpp_out = cpp_sub.map(drain);
    // Let the subscribers connect before the first frame.
    std::thread::sleep(Duration::from_millis(2500));
    let results = root().join(format!("target/e2e-results-{}.jsonl", std::process::id()));
    let replay = Command::new(bin)
        .args([
            "replay",
            "data/demo/walkway/capture.pcap",
            "--speed",
            "2",
            "--sensor",
            &sensor,
        ])
        .arg("--model")
        .arg(&model)
        .arg("--out")
        .arg(&results)
        .current_dir(root())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_millis(800));
    doomed.kill().unwrap();
    let _ = doomed.wait();
    let r = replay.wait_with_output().unwrap();
    assert!(
        r.status.success(),
        "replay failed: {}",
        String::from_utf8_lossy(&r.stderr)
    );
    let want = lines(&std::fs::read_to_string(&results).unwrap());
    assert!(
        want.len() >= 40,
        "the demo has 42 scans, results has {}",
        want.len()
    );
    assert!(
        want.iter()
            .any(|f| !f["persons"].as_array().unwrap().is_empty()),
        "people must be estimated"
    );
    let mut subscribers = vec![("rust", rust_out), ("python", py_out)];
    subscribers.extend(cpp_out.map(|o| ("c++", o)));
    for (name, out) in subscribers {
        let out = out.join().unwrap();
        assert!(
            out.status.success(),
            "{name} subscriber: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        let got = lines(&String::from_utf8_lossy(&out.stdout));
        let ids = |v: &[Value]| {
            v.iter()
                .map(|f| f["frame_id"].as_u64().unwrap_or(0))
                .collect::<Vec<_>>()
        };
        assert_eq!(
            ids(&got),
            ids(&want),
            "{name} subscriber got {} of {} frames",
            got.len(),
            want.len()
        );
        for (g, w) in got.iter().zip(&want) {
            assert!(
                same(g, w),
                "{name} subscriber frame {} differs:\n{g}\n{w}",
                w["frame_id"]
            );
        }
    }
    let _ = std::fs::remove_file(results);
    if let Some(exe) = cpp {
        let _ = std::fs::remove_file(exe);
    }
}

/// `livehps echo --layout`: the Rust sizes and offsets that every foreign client must match.
fn rust_layout() -> Value {
    let out = Command::new(env!("CARGO_BIN_EXE_livehps"))
        .args(["echo", "--layout"])
        .output()
        .unwrap();
    serde_json::from_slice(&out.stdout).unwrap()
}

/// The foreign client's `layout` has the Rust version, and the Rust size and offsets for each
/// of `types`.
fn assert_same_layout(client: &str, layout: &Value, types: &[&str]) {
    let rust = rust_layout();
    assert_eq!(rust["layout_version"], layout["layout_version"], "{client}");
    for t in types {
        assert_eq!(rust[t]["size"], layout[t]["size"], "{client}: {t} size");
        for (field, off) in rust[t]["offsets"].as_object().unwrap() {
            assert_eq!(
                &layout[t]["offsets"][field], off,
                "{client}: {t}.{field} offset"
            );
        }
    }
}

/// The C header's structs, as a C++ compiler lays them out, equal the Rust types; the header
/// also compiles as strict C99.
#[test]
fn c_header_layout_equals_the_rust_layout() {
    let Some(exe) = cpp_echo() else { return };
    let out = Command::new(&exe).arg("--layout").output().unwrap();
    let _ = std::fs::remove_file(&exe);
    assert!(out.status.success());
    let c: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_same_layout("C header", &c, &["Person", "HumanFrame"]);
    for t in ["Person", "HumanFrame"] {
        let n = |l: &Value| l[t]["offsets"].as_object().map(|o| o.len());
        assert_eq!(n(&c), n(&rust_layout()), "C header: {t} has every field");
    }
    let cc = Command::new("cc")
        .args([
            "-x",
            "c",
            "-std=c99",
            "-pedantic",
            "-Wall",
            "-Wextra",
            "-Werror",
        ])
        .args(["-fsyntax-only", "-I"])
        .arg(root().join("clients/c/include"))
        .arg(root().join("clients/c/include/livehps.h"))
        .output()
        .expect("cc");
    assert!(
        cc.status.success(),
        "livehps.h as C99: {}",
        String::from_utf8_lossy(&cc.stderr)
    );
}

#[test]
fn python_ctypes_layout_equals_the_rust_layout() {
    let Some(py) = python() else { return };
    let out = Command::new(&py)
        .arg(root().join("clients/python/livehps_client.py"))
        .arg("--layout")
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let pyl: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(rust_layout()["type_names"], pyl["type_names"]);
    assert_same_layout(
        "Python client",
        &pyl,
        &["Person", "HumanFrame", "TrackPoint", "Stats"],
    );
}

/// The Python client reads what the Rust side publishes for a tilted sensor: the frame code,
/// the transform (and with `--sensor-frame`, the joints back in the sensor frame), and the
/// stats' mount with its confidence numbers.
#[test]
fn python_client_reads_the_world_frame_transform_and_the_mount() {
    use livehps::ipc::types::FRAME_WORLD;
    use livehps::ipc::{HumanFrame, HumanPublisher, Person, Stats};
    let Some(py) = python() else { return };
    let sensor = format!("e2e-mount-{}", std::process::id());
    let m = mount::tilted();
    let pose = m.pose();
    let (pelvis, head) = ([6.0f32, 0.5, -3.1], [6.1f32, 0.45, -2.5]);
    let mut f = HumanFrame::EMPTY;
    f.sensor_id = 992;
    f.n_persons = 1;
    f.set_mount(&m);
    let mut p = Person::ZERO;
    p.track_id = 5;
    p.translation = pose.apply(pelvis);
    p.joints[0] = pose.apply(pelvis);
    p.joints[15] = pose.apply(head);
    f.persons[0] = p;
    assert_eq!(f.frame, FRAME_WORLD);
    let mut stats = Stats::default();
    stats.layout_version = livehps::ipc::LAYOUT_VERSION;
    stats.set_mount(&m);
    let mut publisher = HumanPublisher::new(&sensor, false).unwrap();
    let client = root().join("clients/python/livehps_client.py");
    let spawn = |args: &[&str]| {
        Command::new(&py)
            .arg(&client)
            .args(["--sensor", &sensor])
            .args(args)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap()
    };
    let mut frames = spawn(&["--json", "--count", "1"]);
    let mut sensor_frames = spawn(&["--json", "--sensor-frame", "--count", "1"]);
    let mut st = spawn(&["--stats", "--timeout", "20"]);
    // Publish until every client has what it waits for (they connect at their own pace).
    let deadline = std::time::Instant::now() + Duration::from_secs(25);
    let mut i = 0u64;
    loop {
        let done = [&mut frames, &mut sensor_frames, &mut st]
            .iter_mut()
            .all(|c| c.try_wait().ok().flatten().is_some());
        if done || std::time::Instant::now() > deadline {
            break;
        }
        f.frame_id = i;
        i += 1;
        assert!(publisher.publish_humans(&f));
        assert!(publisher.publish_stats(&stats));
        std::thread::sleep(Duration::from_millis(50));
    }
    let mut outs = Vec::new();
    for c in [frames, sensor_frames, st] {
        let mut c = c;
        let _ = c.kill();
        let o = c.wait_with_output().unwrap();
        assert!(
            o.status.success(),
            "python client: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        let l = lines(&String::from_utf8_lossy(&o.stdout));
        assert_eq!(l.len(), 1, "{l:?}");
        outs.push(l[0].clone());
    }
    let (world, back, s) = (&outs[0], &outs[1], &outs[2]);
    assert_eq!(world["frame"], "world");
    assert_eq!(world["mount_source"], "imu+ground");
    let want: Vec<Value> = m.sensor_to_world.iter().map(|v| Value::from(*v)).collect();
    assert!(same(&world["sensor_to_world"], &Value::from(want.clone())));
    assert!(same(
        &world["persons"][0]["joints"][15],
        &serde_json::json!(pose.apply(head))
    ));
    assert_eq!(back["frame"], "sensor");
    let near = |v: &Value, want: [f32; 3]| {
        (0..3).all(|k| (v[k].as_f64().unwrap_or(f64::NAN) - want[k] as f64).abs() < 1e-5)
    };
    let q = &back["persons"][0];
    assert!(near(&q["joints"][15], head), "{q}");
    assert!(near(&q["joints"][0], pelvis), "{q}");
    assert!(near(&q["translation"], pelvis), "{q}");
    let mount = &s["mount"];
    assert_eq!(mount["source"], "imu+ground", "{s}");
    assert_eq!(mount["confident"], true);
    assert_eq!(mount["height_m"], 4.0);
    assert_eq!(mount["ground_inliers"], 1234);
    assert_eq!(mount["ground_candidates"], 1500);
    assert_eq!(mount["imu_samples"], 400);
    assert!(same(&mount["imu_ground_deg"], &Value::from(0.25)));
    assert!(same(&mount["sensor_to_world"], &Value::from(want)));
}
