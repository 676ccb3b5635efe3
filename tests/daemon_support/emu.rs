//! The sensor emulator (`livehps emulate`) as the daemon tests' sensor: the test capture
//! replayed to a lidar/IMU port pair, with whatever misbehaviour a test asks for, and its
//! exit summary read back as numbers.

use super::proc::Proc;
use std::collections::HashMap;
use std::path::Path;
use std::time::{Duration, Instant};

pub struct Emulator {
    pub proc: Proc,
    /// The HTTP API's bound address, when `--http` was given.
    pub http: Option<String>,
}

impl Emulator {
    /// Starts `livehps emulate --pcap CAPTURE` to 127.0.0.1:`lidar` (IMU on `imu`), serving
    /// HTTP on `http` (port 0 for any) when given, plus `extra` options; returns once it sends.
    pub fn start(
        pcap: &Path,
        meta: &Path,
        lidar: u16,
        imu: u16,
        http: Option<&str>,
        extra: &[&str],
    ) -> Emulator {
        let (dest, imu) = (format!("127.0.0.1:{lidar}"), imu.to_string());
        let mut args = vec![
            "emulate",
            "--pcap",
            pcap.to_str().expect("utf-8 path"),
            "--meta",
            meta.to_str().expect("utf-8 path"),
            "--dest",
            &dest,
            "--imu-port",
            &imu,
        ];
        if let Some(h) = http {
            args.extend(["--http", h]);
        }
        args.extend_from_slice(extra);
        let mut proc = Proc::spawn("emulator", &args);
        proc.wait_for("emulate: sending lidar to", 1, Duration::from_secs(30));
        let http = http.map(|_| {
            // stdout and stderr are read by separate threads: the address line may come later.
            proc.wait_for("http: ", 1, Duration::from_secs(5));
            let line = proc
                .lines()
                .into_iter()
                .find(|l| l.starts_with("http: "))
                .unwrap_or_default();
            line["http: ".len()..].trim().to_string()
        });
        Emulator { proc, http }
    }

    /// SIGTERM, as an operator or systemd stops it; returns its summary.
    pub fn stop(&mut self) -> HashMap<String, u64> {
        self.proc.signal(libc::SIGTERM);
        self.wait_summary(Duration::from_secs(5))
    }

    /// Waits for it to exit (0) and returns the counts of its summary line.
    pub fn wait_summary(&mut self, timeout: Duration) -> HashMap<String, u64> {
        let (st, _) = self.proc.wait_exit(timeout);
        let st = st.unwrap_or_else(|| {
            panic!(
                "emulator still running after {timeout:?}:\n{}",
                self.proc.lines().join("\n")
            )
        });
        assert!(
            st.success(),
            "emulator exit {st}:\n{}",
            self.proc.lines().join("\n")
        );
        // The summary is its last stdout line; the reader thread may still be on its way.
        let t0 = Instant::now();
        while self.proc.count("emulate: frames=") == 0 && t0.elapsed() < Duration::from_secs(2) {
            std::thread::sleep(Duration::from_millis(20));
        }
        let c = self.proc.counters("emulate: frames=");
        for k in [
            "frames",
            "lidar_sent",
            "imu_sent",
            "dropped",
            "foreign_sent",
            "send_errors",
        ] {
            assert!(
                c.contains_key(k),
                "no {k} in the emulator's summary:\n{}",
                self.proc.lines().join("\n")
            );
        }
        c
    }
}
