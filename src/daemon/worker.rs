//! The pipeline thread: takes packets off the reader's queue, decodes, runs the pipeline,
//! publishes; between packets it watches for silence, resyncs, signals, stats and the
//! systemd watchdog. It is the daemon's main thread.

use super::config::Config;
use super::health::{Snapshot, vm_rss_kib};
use super::link::{Fatal, Link};
use super::output::Output;
use super::source::{ReaderHandle, Stream};
use crossbeam::channel::RecvTimeoutError;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering::SeqCst};
use std::time::{Duration, Instant};

/// Longest wait for a packet before the loop looks at its timers and flags: bounds how late
/// a SIGTERM, a stats tick or a watchdog ping can be.
const TICK: Duration = Duration::from_millis(20);

/// Longest time spent on queued packets at shutdown (the whole exit must stay under 2 s).
const DRAIN_LIMIT: Duration = Duration::from_millis(800);

/// Applies a new log filter (the subscriber's reload handle).
pub type SetLogLevel = Box<dyn Fn(&str) -> Result<(), String>>;

pub struct Flags {
    pub stop: Arc<AtomicBool>,
    pub reload: Arc<AtomicBool>,
}

pub struct Worker {
    pub cfg: Config,
    pub config_path: PathBuf,
    pub link: Link,
    pub out: Output,
    pub reader: ReaderHandle,
    pub flags: Flags,
    pub set_log_level: SetLogLevel,
    started: Instant,
    last_packet: Instant,
    silent: bool,
    /// Any datagram from the sensor since start.
    heard: bool,
    next_stats: Instant,
    next_log: Instant,
    watchdog: Option<(Duration, Instant)>,
}

impl Worker {
    pub fn new(
        cfg: Config,
        config_path: PathBuf,
        link: Link,
        out: Output,
        reader: ReaderHandle,
        flags: Flags,
        set_log_level: SetLogLevel,
    ) -> Worker {
        let now = Instant::now();
        // Ping at half the period systemd allows, as sd_watchdog_enabled(3) advises.
        let watchdog = sd_notify::watchdog_enabled().map(|d| (d / 2, now));
        if let Some((d, _)) = watchdog {
            tracing::info!("systemd watchdog: pinging every {:.1} s", d.as_secs_f64());
        }
        Worker {
            next_stats: now,
            next_log: now + Duration::from_secs_f64(cfg.health.log_interval_s),
            cfg,
            config_path,
            link,
            out,
            reader,
            flags,
            set_log_level,
            started: now,
            last_packet: now,
            silent: false,
            heard: false,
            watchdog,
        }
    }

    /// Runs until SIGTERM/SIGINT. Only a pipeline that cannot be built at all is fatal.
    pub fn run(&mut self) -> Result<(), Fatal> {
        loop {
            if self.flags.stop.load(SeqCst) {
                break;
            }
            if self.flags.reload.swap(false, SeqCst) {
                self.reload();
            }
            let got = self.reader.packets.recv_timeout(TICK);
            let now = Instant::now();
            match got {
                Ok(p) => {
                    self.last_packet = now;
                    self.heard = true;
                    if self.silent {
                        self.silent = false;
                        tracing::info!("sensor data again");
                        let _ = sd_notify::notify(&[sd_notify::NotifyState::Status(
                            "sensor data again",
                        )]);
                    }
                    self.packet(&p.buf, p.stream, now, p.timestamp_ns);
                    self.reader.recycle(p.buf);
                }
                Err(RecvTimeoutError::Timeout) => {}
                Err(RecvTimeoutError::Disconnected) => {
                    tracing::error!("the UDP reader stopped; shutting down");
                    break;
                }
            }
            self.timers(now)?;
        }
        self.shutdown();
        Ok(())
    }

    fn packet(&mut self, bytes: &[u8], stream: Stream, now: Instant, received_ns: u64) {
        if !self.link.has_decoder() {
            self.out.counters.dropped_resync += 1;
            return;
        }
        let out = &mut self.out;
        match stream {
            Stream::Lidar => {
                self.link.lidar(bytes, now, |pipe, scan| {
                    out.scan(pipe, scan, now, received_ns)
                });
            }
            Stream::Imu => {
                self.link.imu(bytes);
            }
        }
    }

    fn timers(&mut self, now: Instant) -> Result<(), Fatal> {
        let silence = Duration::from_secs_f64(self.cfg.input.silence_timeout_s);
        if !self.silent && now - self.last_packet >= silence {
            self.silent = true;
            self.out.counters.silences += 1;
            if self.heard {
                tracing::warn!(
                    "no data from the sensor for {:.1} s; releasing the scan in progress",
                    silence.as_secs_f64()
                );
            } else {
                tracing::warn!(
                    "no data from the sensor for {:.1} s (nothing received yet)",
                    silence.as_secs_f64()
                );
            }
            let _ = sd_notify::notify(&[sd_notify::NotifyState::Status("sensor silent")]);
            let out = &mut self.out;
            let t = crate::daemon::output::realtime_ns();
            self.link.silence(|pipe, scan| out.scan(pipe, scan, now, t));
        }
        self.link.maintain(now)?;
        if now >= self.next_stats {
            self.next_stats = now + Duration::from_secs_f64(self.cfg.health.stats_interval_s);
            let snap = self.snapshot();
            let stats = snap.to_stats(
                self.link.info.as_ref(),
                self.started,
                self.link.pipeline.as_ref().map(|p| &p.latency),
                self.link.pipeline.as_ref().map(|p| p.perception().mount()),
            );
            if !self.out.publisher.publish_stats(&stats) {
                self.out.counters.publish_failures += 1;
            }
        }
        let log_every = self.cfg.health.log_interval_s;
        if log_every > 0.0 && now >= self.next_log {
            self.next_log = now + Duration::from_secs_f64(log_every);
            let rss = vm_rss_kib().map_or(String::new(), |k| format!(" | rss={k} KiB"));
            tracing::info!("{}{rss}", self.snapshot().log_line());
        }
        if let Some((period, last)) = self.watchdog {
            if now - last >= period {
                // The pipeline thread pings: a wedged scan stops the pings and systemd restarts us.
                let _ = sd_notify::notify(&[sd_notify::NotifyState::Watchdog]);
                self.watchdog = Some((period, now));
            }
        }
        Ok(())
    }

    pub fn snapshot(&self) -> Snapshot {
        let mut c = self.out.counters;
        c.resyncs = self.link.installs.saturating_sub(1);
        let l = self.link.counters;
        c.mode_changes = l.mode_changes;
        c.metadata_reloads = l.metadata_reloads;
        c.metadata_failures = l.metadata_failures;
        Snapshot::take(&self.reader.counters, self.link.stats(), c)
    }

    /// SIGHUP: re-read the config; apply what can change live, keep everything if it is bad.
    fn reload(&mut self) {
        // RELOADING/READY bracket a reload once the daemon is up; before its first scan it is
        // still starting, and READY must wait for that scan.
        if self.out.ready_sent() {
            let _ = sd_notify::notify(&[sd_notify::NotifyState::Reloading]);
        }
        let path = self.config_path.display().to_string();
        match super::config::Config::load(&self.config_path) {
            Err(e) => tracing::error!("SIGHUP: config rejected, keeping the running one: {e}"),
            Ok(new) => {
                let fixed = self.cfg.restart_only_changes(&new);
                if !fixed.is_empty() {
                    tracing::warn!(
                        "SIGHUP: {path}: changes to {} need a restart; not applied",
                        fixed.join(", ")
                    );
                }
                let mut applied = Vec::new();
                if new.log.level != self.cfg.log.level {
                    match (self.set_log_level)(&new.log.level) {
                        Ok(()) => {
                            applied.push(format!("log.level = {:?}", new.log.level));
                            self.cfg.log = new.log.clone();
                        }
                        Err(e) => tracing::error!("SIGHUP: log.level {:?}: {e}", new.log.level),
                    }
                }
                if new.pipeline.perception != self.cfg.pipeline.perception {
                    let mut p = self.cfg.pipeline.clone();
                    p.perception = new.pipeline.perception.clone();
                    match self.link.set_pipeline_config(p.clone()) {
                        Ok(true) => {
                            applied.push(
                                "pipeline.perception (in place: background and tracks kept)".into(),
                            );
                            self.cfg.pipeline = p;
                        }
                        Ok(false) => {
                            applied.push("pipeline.perception (capacities changed: new pipeline, background relearnt)".into());
                            self.cfg.pipeline = p;
                        }
                        Err(e) => tracing::error!(
                            "SIGHUP: pipeline.perception rejected, keeping the running one: {e}"
                        ),
                    }
                }
                if new.health != self.cfg.health {
                    self.cfg.health = new.health.clone();
                    applied.push("health".into());
                }
                if applied.is_empty() {
                    tracing::info!("SIGHUP: {path} reloaded; nothing live changed");
                } else {
                    tracing::info!("SIGHUP: {path} reloaded; applied {}", applied.join(", "));
                }
            }
        }
        if self.out.ready_sent() {
            let _ = sd_notify::notify(&[sd_notify::NotifyState::Ready]);
        }
    }

    /// Stop reading, finish the scan in flight (what is queued, then the partial scan),
    /// publish it and the final stats.
    fn shutdown(&mut self) {
        let _ = sd_notify::notify(&[sd_notify::NotifyState::Stopping]);
        let t0 = Instant::now();
        self.flags.stop.store(true, SeqCst);
        self.reader.join();
        // Bounded, so that a backlog cannot push the exit past systemd's stop timeout.
        let deadline = t0 + DRAIN_LIMIT;
        while let Ok(p) = self.reader.packets.try_recv() {
            if Instant::now() >= deadline {
                break;
            }
            self.packet(&p.buf, p.stream, Instant::now(), p.timestamp_ns);
        }
        let out = &mut self.out;
        let t = crate::daemon::output::realtime_ns();
        self.link
            .flush(|pipe, scan| out.scan(pipe, scan, Instant::now(), t));
        let snap = self.snapshot();
        let stats = snap.to_stats(
            self.link.info.as_ref(),
            self.started,
            self.link.pipeline.as_ref().map(|p| &p.latency),
            self.link.pipeline.as_ref().map(|p| p.perception().mount()),
        );
        self.out.publisher.publish_stats(&stats);
        tracing::info!(
            "stopping after {:.0} ms of draining: {}",
            (Instant::now() - t0).as_secs_f64() * 1e3,
            snap.log_line()
        );
    }
}
