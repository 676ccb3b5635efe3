//! The daemon's configuration: one TOML file, one serde tree, loaded once at start and again on
//! SIGHUP. Unknown keys are errors (a typo must not silently fall back to a default), and every
//! value is validated so that an error names the key and what is allowed.
//! `config/livehps.example.toml` documents every key.

use crate::pipeline::PipelineConfig;
use serde::Deserialize;
use std::net::IpAddr;
use std::path::{Path, PathBuf};
use std::time::Duration;

/// Where the daemon looks when `--config` is not given.
pub const DEFAULT_PATH: &str = "/etc/livehps/livehps.toml";

// No PartialEq: PipelineConfig has none; restart_only_changes compares table by table.
#[derive(Debug, Clone, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Config {
    pub sensor: SensorConfig,
    pub input: InputConfig,
    pub pipeline: PipelineConfig,
    pub ipc: IpcConfig,
    pub health: HealthConfig,
    pub log: LogConfig,
}

/// Where the sensor's metadata (intrinsics, mode, packet profile) comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum MetadataSource {
    /// GET http://<sensor.host>/api/v1/sensor/metadata at start and whenever the sensor
    /// restarts or changes mode.
    Http,
    /// `sensor.metadata_file`, re-read on the same occasions.
    File,
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SensorConfig {
    /// Host name or address of the sensor's HTTP API ("name", "name:port", "10.0.0.2").
    pub host: String,
    pub metadata: MetadataSource,
    pub metadata_file: Option<PathBuf>,
    /// Per HTTP request.
    pub http_timeout_s: f64,
    /// Drop datagrams whose source address is not the sensor's (`host` resolved at start).
    pub source_filter: bool,
    /// The sensor's pose against the ground where the site measured it:
    /// `{ height_m, pitch_deg, roll_deg }` or `{ sensor_to_world = [16 numbers] }`
    /// (docs/frames.md). Without it the perception stage estimates it (ground plane and IMU).
    pub mount: Option<crate::perception::MountSpec>,
}

impl Default for SensorConfig {
    fn default() -> Self {
        SensorConfig {
            host: String::new(),
            metadata: MetadataSource::Http,
            metadata_file: None,
            http_timeout_s: 2.0,
            source_filter: false,
            mount: None,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct InputConfig {
    pub bind: IpAddr,
    pub lidar_port: u16,
    pub imu_port: u16,
    /// Multicast group the sensor sends to (empty: unicast).
    pub multicast_group: Option<IpAddr>,
    /// Requested SO_RCVBUF; the kernel caps it at net.core.rmem_max (see systemd/).
    pub recv_buffer_bytes: usize,
    /// Datagrams buffered between the socket reader and the pipeline; beyond this they are
    /// dropped and counted as queue overflows.
    pub queue_packets: usize,
    /// No datagram at all for this long: the sensor is "silent" (logged once, scan flushed).
    pub silence_timeout_s: f64,
    /// Datagrams keep arriving but none is accepted for this long (new init_id, new mode):
    /// re-read the metadata.
    pub resync_after_s: f64,
    /// While the metadata cannot be had (sensor rebooting), retry this often.
    pub metadata_retry_s: f64,
}

impl Default for InputConfig {
    fn default() -> Self {
        InputConfig {
            bind: IpAddr::from([0, 0, 0, 0]),
            lidar_port: 7502,
            imu_port: 7503,
            multicast_group: None,
            recv_buffer_bytes: 8 << 20,
            queue_packets: 1024,
            silence_timeout_s: 2.0,
            resync_after_s: 1.0,
            metadata_retry_s: 2.0,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct IpcConfig {
    /// Services are `livehps/<sensor_name>/{humans,points,stats,events}`.
    pub sensor_name: String,
    /// Also publish foreground points with track ids on `.../points`.
    pub points: bool,
}

impl Default for IpcConfig {
    fn default() -> Self {
        IpcConfig {
            sensor_name: "default".into(),
            points: false,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct HealthConfig {
    /// How often counters and latencies go out on `livehps/<sensor>/stats`.
    pub stats_interval_s: f64,
    /// How often they are written to the log (0: never).
    pub log_interval_s: f64,
}

impl Default for HealthConfig {
    fn default() -> Self {
        HealthConfig {
            stats_interval_s: 1.0,
            log_interval_s: 30.0,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LogConfig {
    /// error, warn, info, debug, trace, or a tracing filter directive ("livehps=debug,warn").
    pub level: String,
}

impl Default for LogConfig {
    fn default() -> Self {
        LogConfig {
            level: "info".into(),
        }
    }
}

impl Default for Config {
    fn default() -> Self {
        Config {
            sensor: SensorConfig::default(),
            input: InputConfig::default(),
            pipeline: PipelineConfig::default(),
            ipc: IpcConfig::default(),
            health: HealthConfig::default(),
            log: LogConfig::default(),
        }
    }
}

/// A config that could not be read, parsed or validated: one line naming the file and key.
#[derive(Debug, thiserror::Error)]
#[error("{path}: {detail}")]
pub struct ConfigError {
    pub path: String,
    pub detail: String,
}

fn positive_secs(key: &str, v: f64) -> Result<(), String> {
    if v.is_finite() && v > 0.0 && v <= 3600.0 {
        Ok(())
    } else {
        Err(format!(
            "{key} = {v}: allowed a number of seconds in (0, 3600]"
        ))
    }
}

impl Config {
    /// Reads, parses and validates `path`. Relative paths inside are taken relative to the
    /// config file's folder, so a config and its model can move together.
    pub fn load(path: &Path) -> Result<Config, ConfigError> {
        let name = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| ConfigError {
            path: name.clone(),
            detail: e.to_string(),
        })?;
        let mut cfg = Config::parse(&text).map_err(|detail| ConfigError {
            path: name.clone(),
            detail,
        })?;
        let base = path.parent().unwrap_or(Path::new("."));
        cfg.resolve_paths(base);
        cfg.validate_files()
            .map_err(|detail| ConfigError { path: name, detail })?;
        Ok(cfg)
    }

    /// Parses and validates config text (no file checks).
    pub fn parse(text: &str) -> Result<Config, String> {
        // toml's message names the key, the line and, for enums, the allowed variants.
        let mut cfg: Config =
            toml::from_str(text).map_err(|e| e.to_string().trim().replace('\n', " "))?;
        // The perception stage takes the mount with its tunables.
        cfg.pipeline.perception.mount = cfg.sensor.mount.clone();
        cfg.validate()?;
        Ok(cfg)
    }

    fn resolve_paths(&mut self, base: &Path) {
        let fix = |p: &mut PathBuf| {
            if p.is_relative() {
                *p = base.join(&*p);
            }
        };
        fix(&mut self.pipeline.model);
        fix(&mut self.pipeline.body_model);
        if let Some(m) = self.sensor.metadata_file.as_mut() {
            fix(m);
        }
    }

    /// Checks values that need no file system.
    pub fn validate(&self) -> Result<(), String> {
        let s = &self.sensor;
        match s.metadata {
            MetadataSource::Http if s.host.trim().is_empty() => {
                return Err("sensor.host: required when sensor.metadata = \"http\" (allowed: a host name or address)".into());
            }
            MetadataSource::File if s.metadata_file.is_none() => {
                return Err("sensor.metadata_file: required when sensor.metadata = \"file\" (allowed: a path to the sensor's metadata JSON)".into());
            }
            _ => {}
        }
        if s.source_filter && s.host.trim().is_empty() {
            return Err(
                "sensor.source_filter: needs sensor.host (allowed: true with a host, or false)"
                    .into(),
            );
        }
        positive_secs("sensor.http_timeout_s", s.http_timeout_s)?;
        if let Some(m) = &s.mount {
            m.validate()?;
        }
        let i = &self.input;
        for (key, port) in [
            ("input.lidar_port", i.lidar_port),
            ("input.imu_port", i.imu_port),
        ] {
            if port == 0 {
                return Err(format!("{key} = 0: allowed 1..=65535"));
            }
        }
        if i.lidar_port == i.imu_port {
            return Err(format!(
                "input.imu_port = {}: must differ from input.lidar_port",
                i.imu_port
            ));
        }
        if let Some(g) = i.multicast_group {
            if !g.is_multicast() {
                return Err(format!(
                    "input.multicast_group = \"{g}\": not a multicast address (allowed 224.0.0.0/4 or ff00::/8)"
                ));
            }
            if g.is_ipv4() != i.bind.is_ipv4() {
                return Err(format!(
                    "input.multicast_group = \"{g}\": not of input.bind's IP version ({})",
                    i.bind
                ));
            }
        }
        if i.recv_buffer_bytes > 1 << 30 {
            return Err(format!(
                "input.recv_buffer_bytes = {}: allowed 0..=1073741824",
                i.recv_buffer_bytes
            ));
        }
        if !(8..=65536).contains(&i.queue_packets) {
            return Err(format!(
                "input.queue_packets = {}: allowed 8..=65536",
                i.queue_packets
            ));
        }
        positive_secs("input.silence_timeout_s", i.silence_timeout_s)?;
        positive_secs("input.resync_after_s", i.resync_after_s)?;
        positive_secs("input.metadata_retry_s", i.metadata_retry_s)?;
        let p = &self.pipeline;
        if p.max_people == 0 || p.max_people > crate::pipeline::config::MAX_PEOPLE {
            return Err(format!(
                "pipeline.max_people = {}: allowed 1..={}",
                p.max_people,
                crate::pipeline::config::MAX_PEOPLE
            ));
        }
        if !(0.0..=90.0).contains(&p.heading_tolerance_deg) {
            return Err(format!(
                "pipeline.heading_tolerance_deg = {}: allowed 0..=90",
                p.heading_tolerance_deg
            ));
        }
        if p.betas_every == 0 {
            return Err("pipeline.betas_every = 0: allowed 1 or more".into());
        }
        if p.max_batch == 0 || p.max_batch > p.max_people {
            return Err(format!(
                "pipeline.max_batch = {}: allowed 1..=pipeline.max_people ({})",
                p.max_batch, p.max_people
            ));
        }
        if p.window_points == 0 {
            return Err("pipeline.window_points = 0: allowed 1 or more".into());
        }
        p.perception
            .validate()
            .map_err(|e| format!("pipeline.perception: {e}"))?;
        let n = &self.ipc.sensor_name;
        let name_ok = !n.is_empty()
            && n.len() <= 64
            && n.chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_');
        if !name_ok {
            return Err(format!(
                "ipc.sensor_name = {n:?}: allowed 1-64 characters of A-Z a-z 0-9 - _"
            ));
        }
        positive_secs("health.stats_interval_s", self.health.stats_interval_s)?;
        let l = self.health.log_interval_s;
        if !(l.is_finite() && (0.0..=86400.0).contains(&l)) {
            return Err(format!(
                "health.log_interval_s = {l}: allowed 0 (never) or seconds up to 86400"
            ));
        }
        if tracing_subscriber::EnvFilter::try_new(&self.log.level).is_err() {
            return Err(format!(
                "log.level = {:?}: allowed error, warn, info, debug, trace or a tracing filter directive",
                self.log.level
            ));
        }
        Ok(())
    }

    /// Checks the files the config names exist (model, body model, metadata file).
    fn validate_files(&self) -> Result<(), String> {
        let mut files = vec![
            ("pipeline.model", &self.pipeline.model),
            ("pipeline.body_model", &self.pipeline.body_model),
        ];
        if let (MetadataSource::File, Some(m)) = (self.sensor.metadata, &self.sensor.metadata_file)
        {
            files.push(("sensor.metadata_file", m));
        }
        for (key, p) in files {
            if !p.is_file() {
                return Err(format!(
                    "{key} = {:?}: no such file",
                    p.display().to_string()
                ));
            }
        }
        Ok(())
    }

    pub fn http_timeout(&self) -> Duration {
        Duration::from_secs_f64(self.sensor.http_timeout_s)
    }

    /// Keys that a running daemon cannot change: what differs is named, so SIGHUP can say
    /// that a restart is needed for them.
    pub fn restart_only_changes(&self, new: &Config) -> Vec<&'static str> {
        let mut out = Vec::new();
        if self.sensor != new.sensor {
            out.push("sensor");
        }
        if self.input != new.input {
            out.push("input");
        }
        if self.ipc != new.ipc {
            out.push("ipc");
        }
        let (a, b) = (&self.pipeline, &new.pipeline);
        if a.model != b.model
            || a.body_model != b.body_model
            || a.max_people != b.max_people
            || a.max_batch != b.max_batch
            || a.window_points != b.window_points
            || a.streaming != b.streaming
            || a.heading_tolerance_deg != b.heading_tolerance_deg
            || a.betas_every != b.betas_every
        {
            out.push(
                "pipeline (model, body_model, max_people, max_batch, window_points, streaming, \
                 heading_tolerance_deg, betas_every)",
            );
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn base() -> &'static str {
        "[sensor]\nmetadata = \"file\"\nmetadata_file = \"m.json\"\n"
    }

    #[test]
    fn sensor_mount_reaches_perception_and_is_validated() {
        let c = Config::parse(&format!(
            "{}mount = {{ height_m = 4.0, pitch_deg = 6.0, roll_deg = -1.5 }}\n",
            base()
        ))
        .unwrap();
        let m = c.pipeline.perception.mount.as_ref().unwrap().to_mount();
        assert_eq!((m.height_m, m.pitch_deg, m.roll_deg), (4.0, 6.0, -1.5));
        let full =
            "mount = { sensor_to_world = [1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 3.5, 0, 0, 0, 1] }\n";
        let c = Config::parse(&format!("{}{full}", base())).unwrap();
        let m = c.pipeline.perception.mount.as_ref().unwrap().to_mount();
        assert_eq!((m.height_m, m.pitch_deg), (3.5, 0.0));
        for (bad, want) in [
            ("mount = { pitch_deg = 6.0 }", "needs height_m"),
            (
                "mount = { height_m = 4.0, pitch_deg = 95.0 }",
                "sensor.mount.pitch_deg = 95",
            ),
            ("mount = { height_m = 4.0, yaw_deg = 5.0 }", "yaw_deg"),
            (
                "mount = { sensor_to_world = [2, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 3.5, 0, 0, 0, 1] }",
                "not a rotation",
            ),
        ] {
            let e = Config::parse(&format!("{}{bad}\n", base())).unwrap_err();
            assert!(e.contains(want), "{bad}: {e}");
        }
    }

    #[test]
    fn unknown_keys_and_bad_values_name_the_key_and_what_is_allowed() {
        let e = Config::parse(&format!("{}[input]\nlidar_prot = 7502\n", base())).unwrap_err();
        assert!(e.contains("lidar_prot"), "{e}");
        let e = Config::parse("[sensor]\nmetadata = \"ftp\"\n").unwrap_err();
        assert!(e.contains("http") && e.contains("file"), "{e}");
        let e = Config::parse(&format!("{}[input]\nimu_port = 0\n", base())).unwrap_err();
        assert!(
            e.contains("input.imu_port") && e.contains("1..=65535"),
            "{e}"
        );
        let e = Config::parse(&format!("{}[pipeline]\nmax_people = 99\n", base())).unwrap_err();
        assert!(
            e.contains("pipeline.max_people") && e.contains("1..=32"),
            "{e}"
        );
        let e =
            Config::parse(&format!("{}[log]\nlevel = \"lots=of=noise\"\n", base())).unwrap_err();
        assert!(e.contains("log.level"), "{e}");
        let e = Config::parse("[sensor]\nmetadata = \"http\"\n").unwrap_err();
        assert!(e.contains("sensor.host"), "{e}");
        let e =
            Config::parse(&format!("{}[pipeline.perception]\ngate_mm = 1\n", base())).unwrap_err();
        assert!(e.contains("gate_mm"), "{e}");
        let e = Config::parse(&format!(
            "{}[input]\nmulticast_group = \"10.0.0.1\"\n",
            base()
        ))
        .unwrap_err();
        assert!(e.contains("input.multicast_group"), "{e}");
    }

    #[test]
    fn restart_only_keys_are_told_apart_from_live_ones() {
        let a = Config::parse(base()).unwrap();
        let mut b = a.clone();
        b.log.level = "debug".into();
        b.pipeline.perception.gate_m += 0.5;
        assert!(a.restart_only_changes(&b).is_empty());
        b.input.lidar_port = 9000;
        assert_eq!(a.restart_only_changes(&b), vec!["input"]);
    }
}
