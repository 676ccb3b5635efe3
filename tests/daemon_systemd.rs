//! systemd/livehps.service passes `systemd-analyze verify` (skipped where systemd-analyze is
//! not installed) and keeps the properties the daemon relies on; the daemon speaks systemd's
//! notify protocol (READY only after the first processed scan, WATCHDOG from the pipeline
//! thread, also while the sensor is silent, STOPPING on SIGTERM), tested without systemd on
//! a datagram socket of our own, and rides out a silent sensor.

mod daemon_support;

use std::path::PathBuf;
use std::process::Command;

fn unit() -> String {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("systemd/livehps.service");
    std::fs::read_to_string(&p).expect("systemd/livehps.service")
}

#[test]
fn unit_has_notify_watchdog_restart_and_hardening() {
    let u = unit();
    for line in [
        "Type=notify",
        "WatchdogSec=",
        "Restart=on-failure",
        "ExecReload=/bin/kill -HUP $MAINPID",
        "NoNewPrivileges=yes",
        "ProtectSystem=strict",
        "RestrictAddressFamilies=AF_INET AF_INET6 AF_UNIX AF_NETLINK",
        "CapabilityBoundingSet=",
        "User=livehps",
        "ReadWritePaths=/dev/shm /tmp",
    ] {
        assert!(
            u.lines().any(|l| l.starts_with(line)),
            "livehps.service lacks {line:?}"
        );
    }
    let sysctl = std::fs::read_to_string(
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("systemd/99-livehps.conf"),
    )
    .expect("sysctl drop-in");
    let max: u64 = sysctl
        .lines()
        .find_map(|l| l.strip_prefix("net.core.rmem_max = "))
        .and_then(|v| v.trim().parse().ok())
        .expect("net.core.rmem_max in 99-livehps.conf");
    // The example config asks for 8 MiB; the cap must allow it.
    assert!(
        max >= 8 << 20,
        "rmem_max {max} below the default recv_buffer_bytes"
    );
}

#[test]
fn unit_passes_systemd_analyze_verify() {
    if Command::new("systemd-analyze")
        .arg("--version")
        .output()
        .is_err()
    {
        eprintln!("skipped: systemd-analyze not installed");
        return;
    }
    // verify checks that ExecStart's binary exists: point it at the one cargo built.
    let dir = std::env::temp_dir().join(format!("livehps-unit-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("livehps.service");
    std::fs::write(
        &path,
        unit().replace("/usr/local/bin/livehps", env!("CARGO_BIN_EXE_livehps")),
    )
    .unwrap();
    let out = Command::new("systemd-analyze")
        .arg("verify")
        .arg(&path)
        .output()
        .expect("run systemd-analyze");
    let _ = std::fs::remove_dir_all(&dir);
    let text =
        String::from_utf8_lossy(&out.stderr).to_string() + &String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "systemd-analyze verify failed:\n{text}"
    );
    // verify reports unknown keys and bad values as warnings with exit 0 on some versions.
    let ours: Vec<&str> = text
        .lines()
        .filter(|l| l.contains("livehps.service"))
        .collect();
    assert!(
        ours.is_empty(),
        "systemd-analyze verify complained:\n{}",
        ours.join("\n")
    );
}

/// What the daemon sent to NOTIFY_SOCKET, each datagram with when it came.
#[cfg(all(feature = "ipc", feature = "inference"))]
struct NotifyLog {
    got: std::sync::Arc<std::sync::Mutex<Vec<(std::time::Instant, String)>>>,
    path: PathBuf,
}

#[cfg(all(feature = "ipc", feature = "inference"))]
impl NotifyLog {
    /// Binds a Unix datagram socket at `path`, as systemd's notify socket, and collects.
    fn bind(path: PathBuf) -> NotifyLog {
        let _ = std::fs::remove_file(&path);
        let sock = std::os::unix::net::UnixDatagram::bind(&path).expect("bind the notify socket");
        sock.set_read_timeout(Some(std::time::Duration::from_millis(200)))
            .unwrap();
        let got = std::sync::Arc::new(std::sync::Mutex::new(Vec::new()));
        let g = got.clone();
        std::thread::spawn(move || {
            let mut buf = [0u8; 4096];
            // Ends with the test process; a read timeout only loops.
            loop {
                if let Ok(n) = sock.recv(&mut buf) {
                    let text = String::from_utf8_lossy(&buf[..n]).to_string();
                    g.lock().unwrap().push((std::time::Instant::now(), text));
                }
            }
        });
        NotifyLog { got, path }
    }

    fn all(&self) -> Vec<(std::time::Instant, String)> {
        self.got.lock().unwrap().clone()
    }

    /// Datagrams with this line (e.g. "READY=1").
    fn count(&self, line: &str) -> usize {
        self.all()
            .iter()
            .filter(|(_, m)| m.lines().any(|l| l == line))
            .count()
    }

    fn wait(&self, line: &str, n: usize, timeout: std::time::Duration) {
        let t0 = std::time::Instant::now();
        while self.count(line) < n {
            assert!(
                t0.elapsed() < timeout,
                "no {line} (x{n}) on the notify socket within {timeout:?}: {:?}",
                self.all()
            );
            std::thread::sleep(std::time::Duration::from_millis(20));
        }
    }
}

#[cfg(all(feature = "ipc", feature = "inference"))]
fn post_config(http: &str, body: &str) {
    livehps::ouster::http::request(
        "POST",
        http,
        "/api/v1/sensor/config",
        Some(body.as_bytes()),
        std::time::Duration::from_secs(2),
    )
    .unwrap_or_else(|e| panic!("POST {body} to the emulator: {e}"));
}

#[test]
#[cfg(all(feature = "ipc", feature = "inference"))]
fn notify_ready_after_first_scan_watchdog_through_silence_and_stopping() {
    use daemon_support::emu::Emulator;
    use daemon_support::proc::Proc;
    use daemon_support::*;
    use std::time::Duration;
    let model = model();
    let (pcap, meta) = capture();
    let (lp, ip) = free_port_pair();
    let name = unique_name("notify");
    let dir = work_dir().join(&name);
    std::fs::create_dir_all(&dir).unwrap();
    let notify = NotifyLog::bind(dir.join("notify.sock"));
    let q = |s: &str| format!("{s:?}");
    let mut edits = base_edits(lp, ip, &model, &name);
    // Metadata from a file: the pipeline is built before the sensor sends anything.
    edits.push(("sensor.metadata", q("file")));
    edits.push(("sensor.metadata_file", q(meta.to_str().unwrap())));
    let cfg = config_from_example(&dir, "livehps.toml", &edits);
    // As systemd sets them for Type=notify with WatchdogSec=1: ping every 0.5 s.
    let sock = notify.path.to_str().unwrap().to_string();
    let mut d = Proc::daemon_env(
        &cfg,
        &[("NOTIFY_SOCKET", &sock), ("WATCHDOG_USEC", "1000000")],
    );

    // Up, pipeline built, no sensor yet: the watchdog is fed, but the daemon is not ready.
    d.wait_for("pipeline ready for", 1, Duration::from_secs(180));
    let w0 = notify.count("WATCHDOG=1");
    notify.wait("WATCHDOG=1", w0 + 3, Duration::from_secs(5));
    assert_eq!(
        notify.count("READY=1"),
        0,
        "READY before any scan: {:?}",
        notify.all()
    );

    let mut emu = Emulator::start(&pcap, &meta, lp, ip, Some("127.0.0.1:0"), &["--loop"]);
    let http = emu
        .http
        .clone()
        .expect("the emulator printed its HTTP address");
    notify.wait("READY=1", 1, Duration::from_secs(60));
    // The daemon logs the first scan before it notifies; our log reader may lag a little.
    d.wait_for("first scan processed", 1, Duration::from_secs(2));
    let ready = notify
        .all()
        .into_iter()
        .find(|(_, m)| m.lines().any(|l| l == "READY=1"))
        .unwrap();
    assert!(
        ready.1.contains("STATUS=publishing frames of 32x512"),
        "{:?}",
        ready.1
    );
    wait_counter(&d, "published", 5, Duration::from_secs(30));

    // The sensor goes silent (STANDBY): logged after input.silence_timeout_s (2 s), counted,
    // the daemon stays up and keeps feeding the watchdog.
    // (It said so once already, while it waited for the emulator to start.)
    let (silences0, logged0, again0) = (
        d.counters("published=")["silences"],
        d.count("no data from the sensor for 2.0 s"),
        d.count("sensor data again"),
    );
    let status0 = notify.count("STATUS=sensor silent");
    post_config(&http, r#"{"operating_mode": "STANDBY"}"#);
    let silent_at = std::time::Instant::now();
    d.wait_for(
        "no data from the sensor for 2.0 s",
        logged0 + 1,
        Duration::from_secs(10),
    );
    let noticed = silent_at.elapsed();
    assert!(
        noticed >= Duration::from_millis(1900),
        "silence noticed after {noticed:?}"
    );
    let w1 = notify.count("WATCHDOG=1");
    notify.wait("WATCHDOG=1", w1 + 3, Duration::from_secs(5));
    assert_eq!(
        notify.count("STATUS=sensor silent"),
        status0 + 1,
        "{:?}",
        notify.all()
    );
    wait_counter(&d, "silences", silences0 + 1, Duration::from_secs(5));
    let published_silent = d.counters("published=")["published"];
    std::thread::sleep(Duration::from_secs(2));
    assert!(matches!(d.child.try_wait(), Ok(None)), "the daemon exited");

    // Packets again: the same stream resumes, no resync, publishing goes on.
    post_config(&http, r#"{"operating_mode": "NORMAL"}"#);
    d.wait_for("sensor data again", again0 + 1, Duration::from_secs(10));
    wait_counter(
        &d,
        "published",
        published_silent + 10,
        Duration::from_secs(30),
    );
    let c = d.counters("published=");
    assert_eq!(
        (c["silences"], c["resyncs"], c["mode_changes"]),
        (silences0 + 1, 0, 0),
        "{c:?}"
    );
    // `livehps status` reports the silence too.
    let o = Command::new(env!("CARGO_BIN_EXE_livehps"))
        .args(["status", "--json", "--sensor", &name])
        .output()
        .unwrap();
    let v: serde_json::Value = serde_json::from_slice(&o.stdout)
        .unwrap_or_else(|e| panic!("{e}: {}", String::from_utf8_lossy(&o.stdout)));
    assert_eq!(v["events"]["silences"], silences0 + 1, "{v}");
    assert_eq!(v["mode"]["columns_per_frame"], 512, "{v}");
    assert_eq!(notify.count("READY=1"), 1, "one READY: {:?}", notify.all());

    // SIGTERM: STOPPING=1, then exit 0.
    let before = notify.all().len();
    d.signal(libc::SIGTERM);
    let (st, _) = d.wait_exit(Duration::from_secs(5));
    assert!(st.is_some_and(|s| s.success()), "{}", d.lines().join("\n"));
    std::thread::sleep(Duration::from_millis(100));
    let after = notify.all();
    assert!(
        after[before..]
            .iter()
            .any(|(_, m)| m.lines().any(|l| l == "STOPPING=1")),
        "no STOPPING=1 after SIGTERM: {:?}",
        &after[before..]
    );
    let watchdogs = notify.count("WATCHDOG=1");
    eprintln!("notify: {} datagrams, {watchdogs} WATCHDOG=1", after.len());
    emu.stop();
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
#[cfg(all(feature = "ipc", feature = "inference"))]
fn watchdog_is_fed_while_the_sensor_http_api_hangs() {
    use daemon_support::proc::Proc;
    use daemon_support::*;
    use std::time::{Duration, Instant};
    let model = model();
    // A "sensor" whose HTTP API accepts connections and never answers: each metadata read
    // takes the full sensor.http_timeout_s (5 s), longer than the watchdog period (2 s).
    let api = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let host = api.local_addr().unwrap().to_string();
    std::thread::spawn(move || {
        let mut held = Vec::new();
        for c in api.incoming().flatten() {
            held.push(c);
        }
    });
    let (lp, ip) = free_port_pair();
    let name = unique_name("hang");
    let dir = work_dir().join(&name);
    std::fs::create_dir_all(&dir).unwrap();
    let notify = NotifyLog::bind(dir.join("notify.sock"));
    let q = |s: &str| format!("{s:?}");
    let mut edits = base_edits(lp, ip, &model, &name);
    edits.push(("sensor.host", q(&host)));
    edits.push(("sensor.metadata", q("http")));
    edits.push(("sensor.http_timeout_s", "5.0".into()));
    let cfg = config_from_example(&dir, "livehps.toml", &edits);
    let sock = notify.path.to_str().unwrap().to_string();
    let t0 = Instant::now();
    let mut d = Proc::daemon_env(
        &cfg,
        &[("NOTIFY_SOCKET", &sock), ("WATCHDOG_USEC", "2000000")],
    );
    d.wait_for("sensor metadata unavailable", 1, Duration::from_secs(30));
    assert!(
        t0.elapsed() >= Duration::from_secs(5),
        "the read did not wait for its timeout"
    );
    // The next read is under way (retries every 2 s): let it hang a while too.
    std::thread::sleep(Duration::from_secs(3));
    let pings: Vec<Instant> = notify
        .all()
        .into_iter()
        .filter(|(_, m)| m.lines().any(|l| l == "WATCHDOG=1"))
        .map(|(t, _)| t)
        .collect();
    let gaps: Vec<f64> = pings
        .windows(2)
        .map(|w| (w[1] - w[0]).as_secs_f64())
        .collect();
    eprintln!("watchdog pings: {}, gaps (s): {gaps:.2?}", pings.len());
    assert!(
        pings.len() >= 5,
        "{} pings in {:?}",
        pings.len(),
        t0.elapsed()
    );
    // systemd would kill the daemon after 2 s without one.
    let worst = gaps.iter().cloned().fold(0.0, f64::max);
    assert!(worst < 2.0, "a {worst:.2} s gap between watchdog pings");
    assert_eq!(
        notify.count("READY=1"),
        0,
        "READY without a sensor: {:?}",
        notify.all()
    );
    // SIGTERM with a read in flight: still exit 0 within 2 s.
    d.signal(libc::SIGTERM);
    let (st, took) = d.wait_exit(Duration::from_secs(10));
    assert!(st.is_some_and(|s| s.success()), "{}", d.lines().join("\n"));
    assert!(took < Duration::from_secs(2), "exit took {took:?}");
    let _ = std::fs::remove_dir_all(&dir);
}
