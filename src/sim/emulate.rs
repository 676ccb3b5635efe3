//! The sensor emulator: sends a scene's (simulated live) or a capture's packets over UDP at
//! the sensor's real rate, IMU packets on their own port, and serves the HTTP API, so that
//! the live path and `livehps sensor` can be tested with no hardware. Config POSTs take
//! effect at the next frame: destination and ports, STANDBY/NORMAL, and for a scene also
//! `lidar_mode` and `udp_profile_lidar` (the scene is rebuilt with the new sensor). What a
//! misbehaving network or sensor adds (an init_id, loss, a foreign flood, a frame limit) is
//! in [`StreamOptions`], applied by [`outlet`].

mod outlet;

use super::frame::SceneSim;
use super::http::{ApiState, serve};
use super::packets::{PacketGen, Port};
use super::scene::SceneSpec;
use crate::capture::pcap::PcapReader;
use crate::capture::{DatagramSource, Next};
use crate::ouster::metadata::SensorInfo;
pub use outlet::StreamOptions;
use outlet::{Flow, Outlet};
use serde_json::{Value, json};
use std::net::{IpAddr, SocketAddr, TcpListener, UdpSocket};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

pub enum EmuSource {
    Scene {
        spec: SceneSpec,
        default_body: PathBuf,
    },
    Pcap {
        path: PathBuf,
        info: SensorInfo,
    },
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
    /// Datagrams that left the socket (send errors are counted apart).
    pub lidar_packets: AtomicU64,
    pub imu_packets: AtomicU64,
    /// Lidar packets held back by `StreamOptions::drop_rate`.
    pub lidar_dropped: AtomicU64,
    /// Garbage datagrams sent from `StreamOptions::foreign_src`.
    pub foreign_packets: AtomicU64,
    /// Frames begun (first lidar packet sent or dropped), across passes.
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

fn config_for(
    info: &SensorInfo,
    dest: IpAddr,
    lidar: u16,
    imu: u16,
) -> serde_json::Map<String, Value> {
    let w = info.columns_per_frame as u64;
    let (a, b) = info.column_window;
    let window = if (a, b) == (0, info.columns_per_frame - 1) {
        json!([0, 360000])
    } else {
        json!([a as u64 * 360000 / w, (b as u64 + 1) * 360000 / w])
    };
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

fn metadata_json(info: &SensorInfo, lidar: u16, imu: u16, init_id: Option<u32>) -> Value {
    let mut i = info.clone();
    i.udp_port_lidar = lidar;
    i.udp_port_imu = imu;
    if let Some(id) = init_id {
        i.init_id = id;
    }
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
    let ip = cfg
        .get("udp_dest")
        .and_then(|v| v.as_str())
        .and_then(|s| s.parse().ok())
        .unwrap_or(fallback);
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
    pub fn start(
        source: EmuSource,
        opts: EmuOptions,
        http: Option<SocketAddr>,
    ) -> Result<Emulator, String> {
        Emulator::start_with(source, opts, StreamOptions::default(), http)
    }

    /// [`Emulator::start`] with an init_id, loss, a foreign flood or a frame limit.
    pub fn start_with(
        source: EmuSource,
        opts: EmuOptions,
        stream: StreamOptions,
        http: Option<SocketAddr>,
    ) -> Result<Emulator, String> {
        if !(0.0..=1.0).contains(&stream.drop_rate) {
            return Err(format!("drop rate {}: must be in [0, 1]", stream.drop_rate));
        }
        let (info, rebuildable) = match &source {
            EmuSource::Scene { spec, .. } => (
                super::frame::scene_sensor(spec).map_err(|e| e.to_string())?,
                true,
            ),
            EmuSource::Pcap { info, .. } => (info.clone(), false),
        };
        let state = Arc::new(Mutex::new(ApiState {
            metadata: metadata_json(&info, opts.dest.port(), opts.imu_port, stream.init_id),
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
                (
                    Some(addr),
                    Some(serve(l, state.clone(), stop.clone()).map_err(|e| e.to_string())?),
                )
            }
            None => (None, None),
        };
        let sock = UdpSocket::bind(if opts.dest.is_ipv4() {
            "0.0.0.0:0"
        } else {
            "[::]:0"
        })
        .map_err(|e| e.to_string())?;
        // Built here so that a bad --foreign-src fails the start, not the sender thread.
        let outlet = Outlet::new(sock, stats.clone(), info.packet_format(), info.fps, &stream)?;
        let (st, sp, ss) = (state.clone(), stop.clone(), stats.clone());
        let init_id = stream.init_id;
        let sender = std::thread::spawn(move || match source {
            EmuSource::Scene { spec, default_body } => {
                send_scene(spec, &default_body, &opts, init_id, outlet, &st, &sp, &ss)
            }
            EmuSource::Pcap { path, info } => send_pcap(&path, &info, &opts, outlet, &st, &sp, &ss),
        });
        Ok(Emulator {
            http_addr,
            state,
            stats,
            stop,
            sender: Some(sender),
            http: http_thread,
        })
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

fn lock(state: &Mutex<ApiState>) -> std::sync::MutexGuard<'_, ApiState> {
    state.lock().unwrap_or_else(|p| p.into_inner())
}

#[allow(clippy::too_many_arguments)]
fn send_scene(
    mut spec: SceneSpec,
    default_body: &std::path::Path,
    opts: &EmuOptions,
    init_id: Option<u32>,
    mut outlet: Outlet,
    state: &Mutex<ApiState>,
    stop: &AtomicBool,
    stats: &EmuStats,
) -> Result<(), String> {
    let mut sim = SceneSim::new(&spec, default_body).map_err(|e| e.to_string())?;
    let mut packets = PacketGen::new(&sim, spec.sensor.imu);
    let mut seen_gen = 0u64;
    let mut route = route_of(&lock(state).config, opts.dest.ip());
    let mut start = Instant::now();
    // Sensor time at which the current pass began (the simulated clock restarts each pass).
    let mut pass_start_ns = 0u64;
    let mut k = 0usize;
    while !stop.load(Ordering::Relaxed) && !outlet.limit_reached() {
        if k >= sim.frames {
            if !opts.repeat {
                break;
            }
            pass_start_ns += (sim.frames as f64 * 1e9 / sim.info.fps.max(1) as f64) as u64;
            k = 0;
            packets = PacketGen::new(&sim, spec.sensor.imu);
            // The scene's own frame count sets the pass length; the outlet's agrees.
            let _ = outlet.next_pass();
        }
        // Apply config changes at frame boundaries.
        let cfg = {
            let st = lock(state);
            (st.generation != seen_gen).then(|| (st.generation, st.config.clone()))
        };
        if let Some((g, cfg)) = cfg {
            seen_gen = g;
            route = route_of(&cfg, opts.dest.ip());
            let mode = cfg
                .get("lidar_mode")
                .and_then(|v| v.as_str())
                .unwrap_or(&spec.sensor.mode)
                .to_string();
            let profile = cfg
                .get("udp_profile_lidar")
                .and_then(|v| v.as_str())
                .unwrap_or(&spec.sensor.profile)
                .to_string();
            if mode != spec.sensor.mode || profile != spec.sensor.profile {
                spec.sensor.mode = mode;
                spec.sensor.profile = profile;
                sim = SceneSim::new(&spec, default_body).map_err(|e| e.to_string())?;
                packets = PacketGen::new(&sim, spec.sensor.imu);
                outlet.reinit(sim.info.packet_format(), sim.info.fps);
                let mut st = lock(state);
                st.metadata =
                    metadata_json(&sim.info, route.lidar.port(), route.imu.port(), init_id);
                pass_start_ns = (start.elapsed().as_nanos() as f64 * opts.speed) as u64;
                k = 0;
            }
        }
        let period = Duration::from_secs_f64(1.0 / sim.info.fps.max(1) as f64 / opts.speed);
        if route.standby {
            // Sensor time stands still in standby (no frames): shift the schedule so that
            // NORMAL resumes at the sensor's rate instead of catching up in a burst.
            std::thread::sleep(period);
            start += period;
            continue;
        }
        let t0 = super::frame::T0_NS;
        let mut done = false;
        packets.frame(&mut sim, k, |ts, port, bytes| {
            if done {
                return;
            }
            let sensor_ns = pass_start_ns + ts.saturating_sub(t0);
            pace(
                start + Duration::from_nanos((sensor_ns as f64 / opts.speed) as u64),
                stats,
            );
            match port {
                Port::Lidar => done = outlet.lidar(sensor_ns, route.lidar, bytes) == Flow::Done,
                Port::Imu => outlet.imu(sensor_ns, route.imu, route.lidar, bytes),
            }
        });
        if done {
            break;
        }
        k += 1;
    }
    Ok(())
}

#[allow(clippy::too_many_arguments)]
fn send_pcap(
    path: &std::path::Path,
    info: &SensorInfo,
    opts: &EmuOptions,
    mut outlet: Outlet,
    state: &Mutex<ApiState>,
    stop: &AtomicBool,
    stats: &EmuStats,
) -> Result<(), String> {
    let start = Instant::now();
    let period_ns = 1_000_000_000 / info.fps.max(1) as u64;
    // Sensor time at which the current pass began: passes follow one another as if the
    // capture went on.
    let mut pass_start_ns = 0u64;
    let mut route = route_of(&lock(state).config, opts.dest.ip());
    let mut seen_gen = 0;
    loop {
        let mut reader = PcapReader::open(path).map_err(|e| e.to_string())?;
        let (mut first_ts, mut last_rel) = (None, 0u64);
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
            last_rel = d.timestamp_ns.saturating_sub(t0);
            let sensor_ns = pass_start_ns + last_rel;
            pace(
                start + Duration::from_nanos((sensor_ns as f64 / opts.speed) as u64),
                stats,
            );
            if route.standby {
                // The capture's time goes on unsent; the flood is not the sensor's and
                // goes on too.
                outlet.foreign_until(sensor_ns, route.lidar);
                continue;
            }
            if d.dst.port() == info.udp_port_lidar {
                if outlet.lidar(sensor_ns, route.lidar, d.payload) == Flow::Done {
                    return Ok(());
                }
            } else if d.dst.port() == info.udp_port_imu {
                outlet.imu(sensor_ns, route.imu, route.lidar, d.payload);
            }
        }
        if !opts.repeat {
            return Ok(());
        }
        if first_ts.is_none() {
            return Err(format!("{}: no datagrams to loop over", path.display()));
        }
        // The next pass starts where the capture's next frame would have: the pass's length
        // in frames (the record times end a frame early, at the last frame's last packet).
        pass_start_ns += outlet.next_pass().unwrap_or(last_rel + period_ns);
    }
}
