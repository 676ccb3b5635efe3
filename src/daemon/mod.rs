//! `livehps run`: the daemon next to a live sensor.
//!
//! Threads: the UDP reader ([`source`]) -> a bounded queue of pooled buffers -> the pipeline
//! thread ([`worker`]: decode, assemble, perception, network, body, publish). The reader never
//! blocks on the pipeline: a full queue drops and counts. The sensor's metadata comes from a
//! file or its HTTP API and is re-read when the sensor restarts or changes mode ([`link`]).
//! SIGTERM/SIGINT end the daemon cleanly (exit 0), SIGHUP reloads the live tunables.

pub mod config;
pub mod health;
pub mod link;
pub mod output;
pub mod source;
pub mod worker;

use crate::capture::udp::{UdpConfig, UdpSource};
use config::Config;
use std::net::{IpAddr, SocketAddr, ToSocketAddrs};
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::Duration;
use worker::{Flags, SetLogLevel, Worker};

#[derive(Debug, thiserror::Error)]
pub enum DaemonError {
    #[error("{0}")]
    Config(#[from] config::ConfigError),
    #[error("{0}")]
    Socket(#[from] crate::capture::CaptureError),
    #[error("{0}")]
    Ipc(#[from] crate::ipc::IpcError),
    #[error("{0}")]
    Pipeline(#[from] link::Fatal),
    #[error("sensor.host {host:?}: {detail}")]
    Host { host: String, detail: String },
    #[error("{0}")]
    Setup(String),
}

/// The sensor's address, for the source filter: "10.0.0.2", "name:8080", "[fe80::1]:80".
pub fn resolve_host(host: &str) -> Result<IpAddr, DaemonError> {
    let err = |detail: String| DaemonError::Host {
        host: host.to_string(),
        detail,
    };
    if let Ok(ip) = host.parse::<IpAddr>() {
        return Ok(ip);
    }
    if let Ok(sa) = host.parse::<SocketAddr>() {
        return Ok(sa.ip());
    }
    let with_port = if host.contains(':') {
        host.to_string()
    } else {
        format!("{host}:80")
    };
    with_port
        .to_socket_addrs()
        .map_err(|e| err(e.to_string()))?
        .next()
        .map(|a| a.ip())
        .ok_or_else(|| err("resolves to no address".into()))
}

/// Runs the daemon until SIGTERM/SIGINT. `set_log_level` applies `log.level` (at start and
/// on SIGHUP).
pub fn run(config_path: &Path, set_log_level: SetLogLevel) -> Result<(), DaemonError> {
    let cfg = Config::load(config_path)?;
    set_log_level(&cfg.log.level).map_err(|e| DaemonError::Setup(format!("log.level: {e}")))?;

    // Signals first: a SIGTERM during start-up must still end us cleanly. A second SIGTERM or
    // SIGINT while the first is being handled exits at once (status 1).
    let stop = crate::shutdown::stop_flag()
        .map_err(|e| DaemonError::Setup(format!("signal handler: {e}")))?;
    let reload = Arc::new(AtomicBool::new(false));
    signal_hook::flag::register(signal_hook::consts::SIGHUP, reload.clone())
        .map_err(|e| DaemonError::Setup(format!("signal handler: {e}")))?;

    let i = &cfg.input;
    let udp = UdpSource::bind(&UdpConfig {
        bind: i.bind,
        ports: vec![i.lidar_port, i.imu_port],
        recv_buffer_bytes: i.recv_buffer_bytes,
        multicast_group: i.multicast_group,
        // The reader checks the stop flag between polls: this bounds its exit time.
        poll_timeout: Duration::from_millis(50),
        ..UdpConfig::default()
    })?;
    tracing::info!(
        "listening on {} (lidar {}, imu {}), SO_RCVBUF {} bytes as the kernel reports it",
        i.bind,
        i.lidar_port,
        i.imu_port,
        udp.recv_buffer_size()
    );
    let only_from = if cfg.sensor.source_filter {
        Some(resolve_host(&cfg.sensor.host)?)
    } else {
        None
    };
    let publisher = crate::ipc::HumanPublisher::new(&cfg.ipc.sensor_name, cfg.ipc.points)?;
    tracing::info!(
        "publishing on {}, {}",
        publisher.names.humans,
        publisher.names.stats
    );
    let settings = source::ReaderSettings {
        lidar_port: i.lidar_port,
        imu_port: i.imu_port,
        only_from,
        queue_packets: i.queue_packets,
    };
    let reader = source::spawn(udp, settings, stop.clone())
        .map_err(|e| DaemonError::Setup(format!("reader thread: {e}")))?;
    let link = link::Link::new(&cfg);
    let out = output::Output::new(publisher, cfg.ipc.points);
    let mut w = Worker::new(
        cfg,
        config_path.to_path_buf(),
        link,
        out,
        reader,
        Flags { stop, reload },
        set_log_level,
    );
    let r = w.run();
    // Dropping the worker drops the publisher: iceoryx2 removes the services' shared memory.
    drop(w);
    r.map_err(DaemonError::from)
}
