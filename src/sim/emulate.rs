//! The sensor emulator: sends a scene's (simulated live) or a capture's packets over UDP at
//! the sensor's real rate, IMU packets on their own port, and serves the HTTP API, so that
//! the live path and `livehps sensor` can be tested with no hardware. Config POSTs take
//! effect at the next frame: destination and ports, STANDBY/NORMAL, and for a scene also
//! `lidar_mode` and `udp_profile_lidar` (the scene is rebuilt with the new sensor).

use super::frame::SceneSim;
use super::http::{ApiState, serve};
use super::packets::{PacketGen, Port};
use super::scene::SceneSpec;
use crate::capture::pcap::PcapReader;
use crate::capture::{DatagramSource, Next};
use crate::ouster::metadata::SensorInfo;
use serde_json::{Value, json};
use std::net::{IpAddr, SocketAddr, TcpListener, UdpSocket};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

pub enum EmuSource {
    Scene { spec: SceneSpec, default_body: PathBuf },
    Pcap { path: PathBuf, info: SensorInfo },
}

#[derive(Debug, Clone)]
pub struct EmuOptions {
    /// Where lidar packets go; IMU packets go to the same host on `imu_port`.
    pub dest: SocketAddr,
    pub imu_port: u16,
    /// Replay speed (1 = the sensor's rate).
    pub speed: f64,
    /// Start over at the end (a scene from frame 0, a pcap from its start).
    pub repeat: bool,
}

/// Counters the sender keeps (read while it runs).
#[derive(Debug, Default)]
pub struct EmuStats {
    pub lidar_packets: AtomicU64,
    pub imu_packets: AtomicU64,
    pub frames: AtomicU64,
    /// Datagrams sent later than their due time by more than 5 ms (the source could not keep
    /// up with real time).
    pub late: AtomicU64,
    pub send_errors: AtomicU64,
}

pub struct Emulator {
    pub http_addr: Option<SocketAddr>,
    pub state: Arc<Mutex<ApiState>>,
    pub stats: Arc<EmuStats>,
    stop: Arc<AtomicBool>,
    sender: Option<std::thread::JoinHandle<Result<(), String>>>,
    http: Option<std::thread::JoinHandle<()>>,
}

fn config_for(info: &SensorInfo, dest: IpAddr, lidar: u16, imu: u16) -> serde_json::Map<String, Value> {
    let w = info.columns_per_frame as u64;
    let (a, b) = info.column_window;
    let window = if (a, b) == (0, info.columns_per_frame - 1) { json!([0, 360000]) } else { json!([a as u64 * 360000 / w, (b as u64 + 1) * 360000 / w]) };
    let v = json!({
        "udp_dest": dest.to_string(),
        "udp_port_lidar": lidar,
        "udp_port_imu": imu,
        "lidar_mode": info.lidar_mode,
        "udp_profile_lidar": info.profile.name(),
        "udp_profile_imu": "LEGACY",
        "columns_per_packet": info.columns_per_packet,
        "azimuth_window": window,
        "operating_mode": "NORMAL",
        "signal_multiplier": 1,
        "timestamp_mode": "TIME_FROM_INTERNAL_OSC",
        "multipurpose_io_mode": "OFF",
        "phase_lock_enable": false,
    });
    match v {
        Value::Object(m) => m,
        _ => serde_json::Map::new(),
    }
}

fn metadata_json(info: &SensorInfo, lidar: u16, imu: u16) -> Value {
    let mut i = info.clone();
    i.udp_port_lidar = lidar;
    i.udp_port_imu = imu;
    serde_json::from_str(&i.to_json()).unwrap_or(Value::Null)
}

/// Where packets go now, from the config.
#[derive(Debug, Clone, Copy)]
struct Route {
    lidar: SocketAddr,
    imu: SocketAddr,
    standby: bool,
}

fn route_of(cfg: &serde_json::Map<String, Value>, fallback: IpAddr) -> Route {
    let ip = cfg.get("udp_dest").and_then(|v| v.as_str()).and_then(|s| s.parse().ok()).unwrap_or(fallback);
    let port = |k: &str| cfg.get(k).and_then(|v| v.as_u64()).unwrap_or(0) as u16;
    Route {
        lidar: SocketAddr::new(ip, port("udp_port_lidar")),
        imu: SocketAddr::new(ip, port("udp_port_imu")),
        standby: cfg.get("operating_mode").and_then(|v| v.as_str()) == Some("STANDBY"),
    }
}

/// Sleeps until `due` unless stopped; counts datagrams that are late.
fn pace(due: Instant, stats: &EmuStats) {
    let now = Instant::now();
    if due > now {
        std::thread::sleep(due - now);
    } else if now - due > Duration::from_millis(5) {
        stats.late.fetch_add(1, Ordering::Relaxed);
    }
}

impl Emulator {
    /// Starts sending (and serving HTTP on `http`, if given) in background threads.
    pub fn start(source: EmuSource, opts: EmuOptions, http: Option<SocketAddr>) -> Result<Emulator, String> {
        let (info, rebuildable) = match &source {
            EmuSource::Scene { spec, .. } => (super::frame::scene_sensor(spec).map_err(|e| e.to_string())?, true),
            EmuSource::Pcap { info, .. } => (info.clone(), false),
        };
        let state = Arc::new(Mutex::new(ApiState {
            metadata: metadata_json(&info, opts.dest.port(), opts.imu_port),
            config: config_for(&info, opts.dest.ip(), opts.dest.port(), opts.imu_port),
            rebuildable,
            generation: 0,
        }));
        let stop = Arc::new(AtomicBool::new(false));
        let stats = Arc::new(EmuStats::default());
        let (http_addr, http_thread) = match http {
            Some(a) => {
                let l = TcpListener::bind(a).map_err(|e| format!("--http {a}: {e}"))?;
                let addr = l.local_addr().map_err(|e| e.to_string())?;
                (Some(addr), Some(serve(l, state.clone(), stop.clone()).map_err(|e| e.to_string())?))
            }
            None => (None, None),
        };
        let sock = UdpSocket::bind(if opts.dest.is_ipv4() { "0.0.0.0:0" } else { "[::]:0" }).map_err(|e| e.to_string())?;
        let (st, sp, ss) = (state.clone(), stop.clone(), stats.clone());
        let sender = std::thread::spawn(move || match source {
            EmuSource::Scene { spec, default_body } => send_scene(spec, &default_body, &opts, &sock, &st, &sp, &ss),
            EmuSource::Pcap { path, info } => send_pcap(&path, &info, &opts, &sock, &st, &sp, &ss),
        });
        Ok(Emulator { http_addr, state, stats, stop, sender: Some(sender), http: http_thread })
    }

    /// Whether the sender has finished (the source ended and `repeat` is off, or it failed).
    pub fn finished(&self) -> bool {
        self.sender.as_ref().is_none_or(|h| h.is_finished())
    }

    /// Stops both threads and returns the sender's result.
    pub fn stop(mut self) -> Result<(), String> {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(h) = self.http.take() {
            let _ = h.join();
        }
        match self.sender.take().map(|h| h.join()) {
            Some(Ok(r)) => r,
            Some(Err(_)) => Err("emulator sender thread panicked".into()),
            None => Ok(()),
        }
    }
}

fn send(sock: &UdpSocket, to: SocketAddr, bytes: &[u8], stats: &EmuStats) {
    if sock.send_to(bytes, to).is_err() {
        stats.send_errors.fetch_add(1, Ordering::Relaxed);
    }
}

fn lock(state: &Mutex<ApiState>) -> std::sync::MutexGuard<'_, ApiState> {
    state.lock().unwrap_or_else(|p| p.into_inner())
}

fn send_scene(
    mut spec: SceneSpec,
    default_body: &std::path::Path,
    opts: &EmuOptions,
    sock: &UdpSocket,
    state: &Mutex<ApiState>,
    stop: &AtomicBool,
    stats: &EmuStats,
) -> Result<(), String> {
    let mut sim = SceneSim::new(&spec, default_body).map_err(|e| e.to_string())?;
    let mut packets = PacketGen::new(&sim, spec.sensor.imu);
    let mut seen_gen = 0u64;
    let mut route = route_of(&lock(state).config, opts.dest.ip());
    let start = Instant::now();
    // Wall-clock offset of the current pass (the simulated clock restarts each pass).
    let mut pass_start_ns = 0u64;
    let mut k = 0usize;
    while !stop.load(Ordering::Relaxed) {
        if k >= sim.frames {
            if !opts.repeat {
                break;
            }
            pass_start_ns += (sim.frames as f64 * 1e9 / sim.info.fps.max(1) as f64) as u64;
            k = 0;
            packets = PacketGen::new(&sim, spec.sensor.imu);
        }
        // Apply config changes at frame boundaries.
        let cfg = {
            let st = lock(state);
            (st.generation != seen_gen).then(|| (st.generation, st.config.clone()))
        };
        if let Some((g, cfg)) = cfg {
            seen_gen = g;
            route = route_of(&cfg, opts.dest.ip());
            let mode = cfg.get("lidar_mode").and_then(|v| v.as_str()).unwrap_or(&spec.sensor.mode).to_string();
            let profile = cfg.get("udp_profile_lidar").and_then(|v| v.as_str()).unwrap_or(&spec.sensor.profile).to_string();
            if mode != spec.sensor.mode || profile != spec.sensor.profile {
                spec.sensor.mode = mode;
                spec.sensor.profile = profile;
                sim = SceneSim::new(&spec, default_body).map_err(|e| e.to_string())?;
                packets = PacketGen::new(&sim, spec.sensor.imu);
                let mut st = lock(state);
                st.metadata = metadata_json(&sim.info, route.lidar.port(), route.imu.port());
                pass_start_ns = (start.elapsed().as_nanos() as f64 * opts.speed) as u64;
                k = 0;
            }
        }
        let period = Duration::from_secs_f64(1.0 / sim.info.fps.max(1) as f64 / opts.speed);
        if route.standby {
            std::thread::sleep(period);
            continue;
        }
        let t0 = super::frame::T0_NS;
        packets.frame(&mut sim, k, |ts, port, bytes| {
            let due = start + Duration::from_nanos(((pass_start_ns + ts.saturating_sub(t0)) as f64 / opts.speed) as u64);
            pace(due, stats);
            match port {
                Port::Lidar => {
                    send(sock, route.lidar, bytes, stats);
                    stats.lidar_packets.fetch_add(1, Ordering::Relaxed);
                }
                Port::Imu => {
                    send(sock, route.imu, bytes, stats);
                    stats.imu_packets.fetch_add(1, Ordering::Relaxed);
                }
            }
        });
        stats.frames.fetch_add(1, Ordering::Relaxed);
        k += 1;
    }
    Ok(())
}

fn send_pcap(
    path: &std::path::Path,
    info: &SensorInfo,
    opts: &EmuOptions,
    sock: &UdpSocket,
    state: &Mutex<ApiState>,
    stop: &AtomicBool,
    stats: &EmuStats,
) -> Result<(), String> {
    loop {
        let mut reader = PcapReader::open(path).map_err(|e| e.to_string())?;
        let start = Instant::now();
        let mut first_ts = None;
        let mut route = route_of(&lock(state).config, opts.dest.ip());
        let mut seen_gen = 0;
        loop {
            if stop.load(Ordering::Relaxed) {
                return Ok(());
            }
            let d = match reader.next().map_err(|e| e.to_string())? {
                Next::Datagram(d) => d,
                Next::Idle => continue,
                Next::End => break,
            };
            {
                let st = lock(state);
                if st.generation != seen_gen {
                    seen_gen = st.generation;
                    route = route_of(&st.config, opts.dest.ip());
                }
            }
            let t0 = *first_ts.get_or_insert(d.timestamp_ns);
            pace(start + Duration::from_nanos((d.timestamp_ns.saturating_sub(t0) as f64 / opts.speed) as u64), stats);
            if route.standby {
                continue;
            }
            if d.dst.port() == info.udp_port_lidar {
                send(sock, route.lidar, d.payload, stats);
                stats.lidar_packets.fetch_add(1, Ordering::Relaxed);
            } else if d.dst.port() == info.udp_port_imu {
                send(sock, route.imu, d.payload, stats);
                stats.imu_packets.fetch_add(1, Ordering::Relaxed);
            }
        }
        if !opts.repeat {
            return Ok(());
        }
    }
}
