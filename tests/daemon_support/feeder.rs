//! A stand-in sensor for the loopback tests: a short simulated capture replayed over UDP in a
//! loop, with frame ids and timestamps continuing across loops and the CRC refilled, so the
//! daemon sees one long stream. Knobs: the init_id written into packets (a "restarted"
//! sensor), a fraction of lidar packets dropped, a flood of garbage from another loopback
//! address, and a speed factor. Also a minimal HTTP server for the metadata endpoint.

use livehps::capture::pcap::PcapReader;
use livehps::capture::{DatagramSource, Next};
use livehps::ouster::metadata::SensorInfo;
use livehps::ouster::packet::lidar::{ColumnRepr, LidarHeaderRepr, LidarPacket};
use std::io::{Read, Write};
use std::net::{TcpListener, UdpSocket};
use std::path::Path;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering::Relaxed};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

#[derive(Clone)]
pub struct FeedOptions {
    pub lidar_port: u16,
    pub imu_port: u16,
    pub init_id: u32,
    /// Lidar packets dropped before sending (seeded, so reproducible).
    pub drop_rate: f64,
    /// Garbage datagrams per lidar packet, from 127.0.0.2 to the lidar port.
    pub flood_per_packet: u32,
    /// 1.0 = the sensor's rate.
    pub speed: f64,
    /// Frames to send (the capture is looped); None = until stopped.
    pub frames: Option<u64>,
    /// First frame id (a restarted sensor starts again at 0).
    pub first_frame: u64,
}

#[derive(Default, Debug)]
pub struct FeedCounts {
    pub frames: AtomicU64,
    pub lidar_sent: AtomicU64,
    pub imu_sent: AtomicU64,
    pub lidar_dropped: AtomicU64,
    pub foreign_sent: AtomicU64,
}

pub struct Feeder {
    pub counts: Arc<FeedCounts>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

struct Recorded {
    info: SensorInfo,
    /// Per frame: (is_lidar, bytes).
    frames: Vec<Vec<(bool, Vec<u8>)>>,
}

fn load(pcap: &Path, meta: &Path) -> Recorded {
    let info = SensorInfo::from_file(meta).expect("metadata");
    let format = info.packet_format();
    let mut r = PcapReader::open(pcap).expect("pcap");
    let mut frames: Vec<Vec<(bool, Vec<u8>)>> = Vec::new();
    let mut current: Option<u32> = None;
    loop {
        let d = match r.next().expect("read pcap") {
            Next::Datagram(d) => d,
            Next::Idle => continue,
            Next::End => break,
        };
        let lidar = d.dst.port() == info.udp_port_lidar;
        if lidar {
            let f = LidarPacket::new_unchecked(d.payload, &format).frame_id();
            if current != Some(f) {
                current = Some(f);
                frames.push(Vec::new());
            }
        }
        if let Some(last) = frames.last_mut() {
            last.push((lidar, d.payload.to_vec()));
        }
    }
    assert!(!frames.is_empty(), "no lidar frames in {}", pcap.display());
    Recorded { info, frames }
}

impl Feeder {
    pub fn start(pcap: &Path, meta: &Path, o: FeedOptions) -> Feeder {
        let rec = load(pcap, meta);
        let counts = Arc::new(FeedCounts::default());
        let stop = Arc::new(AtomicBool::new(false));
        let (c, s) = (counts.clone(), stop.clone());
        let thread = std::thread::spawn(move || send(rec, o, &c, &s));
        Feeder { counts, stop, thread: Some(thread) }
    }

    pub fn stop(&mut self) {
        self.stop.store(true, Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }

    pub fn finished(&self) -> bool {
        self.thread.as_ref().is_none_or(|t| t.is_finished())
    }
}

impl Drop for Feeder {
    fn drop(&mut self) {
        self.stop();
    }
}

fn send(rec: Recorded, o: FeedOptions, c: &FeedCounts, stop: &AtomicBool) {
    let format = rec.info.packet_format();
    let sock = UdpSocket::bind("127.0.0.1:0").expect("bind sender");
    let flood = UdpSocket::bind("127.0.0.2:0").expect("bind 127.0.0.2 (loopback /8)");
    let lidar = ("127.0.0.1", o.lidar_port);
    let imu = ("127.0.0.1", o.imu_port);
    let period = Duration::from_secs_f64(1.0 / rec.info.fps.max(1) as f64 / o.speed);
    let period_ns = 1_000_000_000u64 / rec.info.fps.max(1) as u64;
    let n = rec.frames.len() as u64;
    let mut rng = 0x9e3779b97f4a7c15u64;
    let mut next_rand = move || {
        rng ^= rng << 13;
        rng ^= rng >> 7;
        rng ^= rng << 17;
        rng
    };
    let mut garbage = vec![0u8; 2048];
    let t0 = Instant::now();
    let mut k = 0u64;
    while !stop.load(Relaxed) && o.frames.is_none_or(|f| k < f) {
        let due = t0 + period.mul_f64(k as f64);
        if let Some(w) = due.checked_duration_since(Instant::now()) {
            std::thread::sleep(w);
        }
        let frame_id = (o.first_frame + k) % format.frame_id_modulus();
        let loop_offset = (k / n) * n * period_ns;
        for (is_lidar, bytes) in &rec.frames[(k % n) as usize] {
            if !is_lidar {
                // IMU packets carry their own timestamps; the daemon only counts them.
                let _ = sock.send_to(bytes, imu);
                c.imu_sent.fetch_add(1, Relaxed);
                continue;
            }
            let mut b = bytes.clone();
            let mut p = LidarPacket::new_unchecked(&mut b[..], &format);
            let mut h = LidarHeaderRepr::parse(&p);
            h.frame_id = frame_id as u32;
            h.init_id = o.init_id;
            h.emit(&mut p);
            for i in 0..format.columns_per_packet {
                let mut col = ColumnRepr::parse(&p.column(i));
                col.timestamp = col.timestamp.wrapping_add(loop_offset);
                col.frame_id = frame_id as u16;
                col.emit(&mut p.column_mut(i));
            }
            p.fill_crc();
            if (next_rand() % 1_000_000) as f64 / 1e6 < o.drop_rate {
                c.lidar_dropped.fetch_add(1, Relaxed);
            } else {
                let _ = sock.send_to(&b, lidar);
                c.lidar_sent.fetch_add(1, Relaxed);
            }
            for _ in 0..o.flood_per_packet {
                let len = 1 + (next_rand() % garbage.len() as u64) as usize;
                let v = next_rand();
                garbage[..8].copy_from_slice(&v.to_le_bytes());
                let _ = flood.send_to(&garbage[..len], lidar);
                c.foreign_sent.fetch_add(1, Relaxed);
            }
        }
        k += 1;
        c.frames.store(k, Relaxed);
    }
}

/// Serves `body` for GET /api/v1/sensor/metadata (404 elsewhere) until dropped.
pub struct MetaServer {
    pub addr: String,
    pub body: Arc<Mutex<String>>,
    stop: Arc<AtomicBool>,
}

impl MetaServer {
    pub fn start(body: String) -> MetaServer {
        let l = TcpListener::bind("127.0.0.1:0").expect("bind http");
        let addr = l.local_addr().expect("addr").to_string();
        l.set_nonblocking(true).expect("nonblocking");
        let body = Arc::new(Mutex::new(body));
        let stop = Arc::new(AtomicBool::new(false));
        let (b, s) = (body.clone(), stop.clone());
        std::thread::spawn(move || {
            while !s.load(Relaxed) {
                let Ok((mut c, _)) = l.accept() else {
                    std::thread::sleep(Duration::from_millis(10));
                    continue;
                };
                let _ = c.set_nonblocking(false);
                let _ = c.set_read_timeout(Some(Duration::from_secs(2)));
                let mut req = [0u8; 4096];
                let n = c.read(&mut req).unwrap_or(0);
                let ok = std::str::from_utf8(&req[..n]).is_ok_and(|r| r.starts_with("GET /api/v1/sensor/metadata "));
                let text = if ok { b.lock().unwrap().clone() } else { "\"no such endpoint\"".to_string() };
                let status = if ok { "200 OK" } else { "404 Not Found" };
                let _ = write!(c, "HTTP/1.1 {status}\r\nContent-Length: {}\r\nConnection: close\r\n\r\n{text}", text.len());
            }
        });
        MetaServer { addr, body, stop }
    }
}

impl Drop for MetaServer {
    fn drop(&mut self) {
        self.stop.store(true, Relaxed);
    }
}
