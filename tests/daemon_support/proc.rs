//! The daemon (or the emulator) as a child process: its stderr collected line by line so a
//! test can wait for what the operator would read in the journal.

use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

pub struct Proc {
    pub child: Child,
    pub log: Arc<Mutex<Vec<String>>>,
    name: &'static str,
}

impl Proc {
    pub fn spawn(name: &'static str, args: &[&str]) -> Proc {
        Proc::spawn_env(name, args, &[])
    }

    /// [`Proc::spawn`] with extra environment variables (NOTIFY_SOCKET, as systemd sets).
    pub fn spawn_env(name: &'static str, args: &[&str], env: &[(&str, &str)]) -> Proc {
        let mut child = Command::new(env!("CARGO_BIN_EXE_livehps"))
            .args(args)
            .envs(env.iter().copied())
            .current_dir(super::root())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("start livehps");
        let log = Arc::new(Mutex::new(Vec::new()));
        for stream in [
            child
                .stderr
                .take()
                .map(|s| Box::new(s) as Box<dyn std::io::Read + Send>),
            child
                .stdout
                .take()
                .map(|s| Box::new(s) as Box<dyn std::io::Read + Send>),
        ]
        .into_iter()
        .flatten()
        {
            let l = log.clone();
            std::thread::spawn(move || {
                for line in BufReader::new(stream).lines().map_while(Result::ok) {
                    if std::env::var_os("LIVEHPS_TEST_ECHO").is_some() {
                        eprintln!("[{name}] {line}");
                    }
                    l.lock().unwrap().push(line);
                }
            });
        }
        Proc { child, log, name }
    }

    pub fn daemon(config: &Path) -> Proc {
        Proc::daemon_env(config, &[])
    }

    pub fn daemon_env(config: &Path, env: &[(&str, &str)]) -> Proc {
        Proc::spawn_env(
            "daemon",
            &["run", "--config", config.to_str().expect("utf-8 path")],
            env,
        )
    }

    pub fn pid(&self) -> i32 {
        self.child.id() as i32
    }

    pub fn lines(&self) -> Vec<String> {
        self.log.lock().unwrap().clone()
    }

    /// Lines containing `pat`.
    pub fn count(&self, pat: &str) -> usize {
        self.log
            .lock()
            .unwrap()
            .iter()
            .filter(|l| l.contains(pat))
            .count()
    }

    /// Waits until at least `n` lines contain `pat`; panics with the log on timeout.
    pub fn wait_for(&mut self, pat: &str, n: usize, timeout: Duration) {
        let t0 = Instant::now();
        while t0.elapsed() < timeout {
            if self.count(pat) >= n {
                return;
            }
            if let Ok(Some(st)) = self.child.try_wait() {
                std::thread::sleep(Duration::from_millis(100));
                panic!(
                    "{} exited ({st}) while waiting for {pat:?}:\n{}",
                    self.name,
                    self.lines().join("\n")
                );
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        panic!(
            "{}: no {pat:?} (x{n}) within {timeout:?}:\n{}",
            self.name,
            self.lines().join("\n")
        );
    }

    pub fn signal(&self, sig: i32) {
        // SAFETY: kill(2) on our own child's pid.
        let r = unsafe { libc::kill(self.pid(), sig) };
        assert_eq!(r, 0, "kill {sig}");
    }

    /// Waits for exit; returns the status and how long it took.
    pub fn wait_exit(&mut self, timeout: Duration) -> (Option<ExitStatus>, Duration) {
        let t0 = Instant::now();
        while t0.elapsed() < timeout {
            if let Ok(Some(st)) = self.child.try_wait() {
                return (Some(st), t0.elapsed());
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        (None, t0.elapsed())
    }

    /// VmRSS of the child in KiB.
    pub fn rss_kib(&self) -> Option<u64> {
        let s = std::fs::read_to_string(format!("/proc/{}/status", self.pid())).ok()?;
        s.lines()
            .find(|l| l.starts_with("VmRSS:"))?
            .split_whitespace()
            .nth(1)?
            .parse()
            .ok()
    }

    /// key=value pairs of the last line containing `pat` (the daemon's counter lines).
    pub fn counters(&self, pat: &str) -> std::collections::HashMap<String, u64> {
        let lines = self.lines();
        let line = lines
            .iter()
            .rev()
            .find(|l| l.contains(pat))
            .cloned()
            .unwrap_or_default();
        line.split_whitespace()
            .filter_map(|w| w.split_once('='))
            .filter_map(|(k, v)| {
                v.trim_end_matches(|c: char| !c.is_ascii_digit())
                    .parse()
                    .ok()
                    .map(|v| (k.to_string(), v))
            })
            .collect()
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        if let Ok(None) = self.child.try_wait() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}
