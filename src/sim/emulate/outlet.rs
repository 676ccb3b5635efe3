//! The emulator's last stage before the wire, shared by the scene and pcap senders: rewrites
//! lidar packets so a looped source reads as one long stream (frame ids and timestamps carry
//! on across passes) with the configured init_id, drops a seeded fraction of lidar packets,
//! interleaves a flood of garbage from another source address, and counts all of it.
//!
//! Packets are only rewritten when something changes, so a single pass with no `--init-id`
//! leaves the source's bytes (and any deliberately bad CRC in them) untouched.

use super::EmuStats;
use crate::ouster::packet::{ColumnRepr, LidarHeaderRepr, LidarPacket, PacketFormat};
use crate::sim::rng::Rng;
use std::net::{SocketAddr, UdpSocket};
use std::sync::Arc;
use std::sync::atomic::Ordering::Relaxed;

/// Legacy IMU packets: 48 bytes whose first three u64s are the sys/accel/gyro timestamps, on
/// the same clock as the lidar columns (so they shift with them across passes).
const LEGACY_IMU_SIZE: usize = 48;
const LEGACY_IMU_TS: [usize; 3] = [0, 8, 16];

/// Foreign datagrams are 1..=this many bytes: shorter and longer than any lidar packet, so
/// a receiver cannot tell them apart by size alone.
const FOREIGN_MAX_LEN: usize = 4096;

/// What the outlet does besides sending the source as it is (all off by default).
#[derive(Debug, Clone, Default)]
pub struct StreamOptions {
    /// Written into every lidar packet header (profiles that have one) and the metadata.
    pub init_id: Option<u32>,
    /// Fraction of lidar packets not sent, in [0, 1].
    pub drop_rate: f64,
    /// Seeds the drop decisions and the flood, so a run is reproducible.
    pub seed: u64,
    /// Garbage datagrams per second of sensor time to the lidar port (they speed up with
    /// `--speed`, keeping the same share of the traffic), and the address they come from.
    pub foreign_rate: f64,
    pub foreign_src: Option<std::net::IpAddr>,
    /// Stop after this many frames (counted across passes)...
    pub frames: Option<u64>,
    /// ...or this many seconds of sensor time, whichever comes first (rounded to frames).
    pub duration_s: Option<f64>,
}

struct Flood {
    sock: UdpSocket,
    per_ns: f64,
    rng: Rng,
    buf: Vec<u8>,
    sent: u64,
}

/// Frame ids and column timestamps seen in the current pass, to continue from them.
#[derive(Default)]
struct Pass {
    first: Option<(u64, u64)>,
    /// (frame id, first column timestamp) of the latest frame.
    last: (u64, u64),
}

pub struct Outlet {
    sock: UdpSocket,
    stats: Arc<EmuStats>,
    format: PacketFormat,
    period_ns: u64,
    init_id: Option<u32>,
    drop_rate: f64,
    drop_rng: Rng,
    flood: Option<Flood>,
    frames_limit: Option<u64>,
    frames: u64,
    /// The source's frame id of the frame being sent (None at the start of a pass).
    current: Option<u64>,
    pass: Pass,
    frame_offset: u64,
    ts_offset: u64,
    buf: Vec<u8>,
}

/// Whether to go on after a datagram.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Flow {
    Go,
    /// The frame limit is reached; this datagram was not sent.
    Done,
}

impl Outlet {
    pub fn new(
        sock: UdpSocket,
        stats: Arc<EmuStats>,
        format: PacketFormat,
        fps: u32,
        o: &StreamOptions,
    ) -> Result<Outlet, String> {
        let flood = match (o.foreign_rate > 0.0, o.foreign_src) {
            (false, _) => None,
            (true, None) => return Err("--foreign-flood needs --foreign-src".into()),
            (true, Some(ip)) => Some(Flood {
                sock: UdpSocket::bind((ip, 0)).map_err(|e| format!("--foreign-src {ip}: {e}"))?,
                per_ns: o.foreign_rate / 1e9,
                rng: Rng::derive(o.seed, 2),
                buf: vec![0; FOREIGN_MAX_LEN],
                sent: 0,
            }),
        };
        Ok(Outlet {
            sock,
            stats,
            format,
            period_ns: 1_000_000_000 / fps.max(1) as u64,
            init_id: o.init_id,
            drop_rate: o.drop_rate,
            drop_rng: Rng::derive(o.seed, 1),
            flood,
            frames_limit: frames_limit(o, fps),
            frames: 0,
            current: None,
            pass: Pass::default(),
            frame_offset: 0,
            ts_offset: 0,
            buf: Vec::new(),
        })
    }

    pub fn limit_reached(&self) -> bool {
        self.frames_limit.is_some_and(|n| self.frames >= n)
    }

    /// The source starts over: what follows continues this pass's frame ids and timestamps.
    /// Returns the pass's length in sensor time (first frame's start to one period after the
    /// last frame's), `None` if it had no lidar packets.
    pub fn next_pass(&mut self) -> Option<u64> {
        let mut length = None;
        if let Some((first_id, first_ts)) = self.pass.first {
            let m = self.format.frame_id_modulus();
            let (last_id, last_ts) = self.pass.last;
            let frames = (last_id + m - first_id) % m + 1;
            self.frame_offset = (self.frame_offset + frames) % m;
            let len = last_ts.wrapping_sub(first_ts).wrapping_add(self.period_ns);
            self.ts_offset = self.ts_offset.wrapping_add(len);
            length = Some(len);
        }
        self.pass = Pass::default();
        self.current = None;
        length
    }

    /// The sensor reinitialised (a scene rebuilt for a new mode or profile): frame ids and
    /// timestamps start over, as a real sensor's do.
    pub fn reinit(&mut self, format: PacketFormat, fps: u32) {
        self.format = format;
        self.period_ns = 1_000_000_000 / fps.max(1) as u64;
        self.pass = Pass::default();
        self.current = None;
        self.frame_offset = 0;
        self.ts_offset = 0;
    }

    /// Sends one IMU datagram due at `sensor_ns` (nanoseconds of sensor time since the start).
    pub fn imu(&mut self, sensor_ns: u64, to: SocketAddr, flood_to: SocketAddr, bytes: &[u8]) {
        self.foreign_until(sensor_ns, flood_to);
        let out = if self.ts_offset != 0 && bytes.len() == LEGACY_IMU_SIZE {
            self.buf.clear();
            self.buf.extend_from_slice(bytes);
            for at in LEGACY_IMU_TS {
                let mut t = [0u8; 8];
                t.copy_from_slice(&self.buf[at..at + 8]);
                let t = u64::from_le_bytes(t).wrapping_add(self.ts_offset);
                self.buf[at..at + 8].copy_from_slice(&t.to_le_bytes());
            }
            &self.buf[..]
        } else {
            bytes
        };
        if send(&self.sock, to, out, &self.stats) {
            self.stats.imu_packets.fetch_add(1, Relaxed);
        }
    }

    /// Sends (or drops) one lidar datagram due at `sensor_ns`.
    pub fn lidar(&mut self, sensor_ns: u64, to: SocketAddr, bytes: &[u8]) -> Flow {
        if bytes.len() != self.format.packet_size {
            // Not this sensor's packet layout: pass it on as it is (the receiver's problem).
            self.foreign_until(sensor_ns, to);
            if send(&self.sock, to, bytes, &self.stats) {
                self.stats.lidar_packets.fetch_add(1, Relaxed);
            }
            return Flow::Go;
        }
        let (id, ts) = {
            let p = LidarPacket::new_unchecked(bytes, &self.format);
            (p.frame_id() as u64, p.column(0).timestamp())
        };
        if self.current != Some(id) {
            if self.limit_reached() {
                return Flow::Done;
            }
            self.pass.first.get_or_insert((id, ts));
            self.pass.last = (id, ts);
            self.current = Some(id);
            self.frames += 1;
            self.stats.frames.store(self.frames, Relaxed);
        }
        self.foreign_until(sensor_ns, to);
        // Drawn for every packet so that the same seed drops the same packets whatever else
        // (flood, init_id) is configured.
        if self.drop_rate > 0.0 && self.drop_rng.f64() < self.drop_rate {
            self.stats.lidar_dropped.fetch_add(1, Relaxed);
            return Flow::Go;
        }
        let f = &self.format;
        let p = LidarPacket::new_unchecked(bytes, f);
        let init_id = self.init_id.filter(|_| f.header.is_some());
        let patch = self.frame_offset != 0
            || self.ts_offset != 0
            || init_id.is_some_and(|i| p.init_id() != Some(i));
        let out = if patch {
            // A CRC that was wrong in the source stays wrong: only a valid one is refilled.
            let crc_ok = p.crc_ok();
            self.buf.clear();
            self.buf.extend_from_slice(bytes);
            let mut q = LidarPacket::new_unchecked(&mut self.buf[..], f);
            let mut h = LidarHeaderRepr::parse(&q);
            let frame_id = (id + self.frame_offset) % f.frame_id_modulus();
            h.frame_id = frame_id as u32;
            if let Some(i) = init_id {
                h.init_id = i;
            }
            h.emit(&mut q);
            for i in 0..f.columns_per_packet {
                let mut c = ColumnRepr::parse(&q.column(i));
                c.timestamp = c.timestamp.wrapping_add(self.ts_offset);
                // Legacy packets carry the frame id in every column (ignored otherwise).
                c.frame_id = frame_id as u16;
                c.emit(&mut q.column_mut(i));
            }
            if crc_ok {
                q.fill_crc();
            }
            &self.buf[..]
        } else {
            bytes
        };
        if send(&self.sock, to, out, &self.stats) {
            self.stats.lidar_packets.fetch_add(1, Relaxed);
        }
        Flow::Go
    }

    /// Sends the foreign datagrams due by `sensor_ns`, from the flood's own address.
    pub fn foreign_until(&mut self, sensor_ns: u64, to: SocketAddr) {
        let Some(fl) = self.flood.as_mut() else {
            return;
        };
        let due = (sensor_ns as f64 * fl.per_ns) as u64;
        while fl.sent < due {
            let len = 1 + fl.rng.below(FOREIGN_MAX_LEN);
            for chunk in fl.buf[..len].chunks_mut(8) {
                let r = fl.rng.next_u64().to_le_bytes();
                chunk.copy_from_slice(&r[..chunk.len()]);
            }
            // Due datagrams are drawn whether or not the send works, so the stream stays
            // reproducible; only those that left are counted as sent.
            fl.sent += 1;
            if send(&fl.sock, to, &fl.buf[..len], &self.stats) {
                self.stats.foreign_packets.fetch_add(1, Relaxed);
            }
        }
    }
}

/// The lesser of `--frames` and `--duration` in frames (at least one, if either is given).
fn frames_limit(o: &StreamOptions, fps: u32) -> Option<u64> {
    let by_time = o
        .duration_s
        .map(|s| ((s * fps.max(1) as f64).round() as u64).max(1));
    match (o.frames, by_time) {
        (Some(a), Some(b)) => Some(a.min(b)),
        (a, b) => a.or(b),
    }
}

/// Whether the datagram left; a failure is counted, never fatal (a sensor keeps sending).
fn send(sock: &UdpSocket, to: SocketAddr, bytes: &[u8], stats: &EmuStats) -> bool {
    let ok = sock.send_to(bytes, to).is_ok();
    if !ok {
        stats.send_errors.fetch_add(1, Relaxed);
    }
    ok
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ouster::emit::PacketEmitter;
    use crate::ouster::metadata::synthetic_sensor;
    use crate::ouster::packet::{LidarProfile, PixelRepr};

    /// What a receiver saw: (frame id, init_id, first column timestamp, CRC ok) per lidar
    /// packet, and the number of foreign datagrams.
    #[derive(Default)]
    struct Seen {
        lidar: Vec<(u32, u32, u64, bool)>,
        foreign: u64,
    }

    /// Three frames of a synthetic OS-1-32 sent twice (a looped source) through an outlet.
    fn run(o: &StreamOptions) -> (Seen, Arc<EmuStats>) {
        let info = synthetic_sensor(
            "OS-1-32",
            32,
            "512x10",
            LidarProfile::RNG19_RFL8_SIG16_NIR16,
        )
        .unwrap();
        let format = info.packet_format();
        let rx = UdpSocket::bind("127.0.0.1:0").unwrap();
        rx.set_nonblocking(true).unwrap();
        let to = rx.local_addr().unwrap();
        let stats = Arc::new(EmuStats::default());
        let mut out = Outlet::new(
            UdpSocket::bind("127.0.0.1:0").unwrap(),
            stats.clone(),
            format.clone(),
            10,
            o,
        )
        .unwrap();
        let mut packets = Vec::new();
        let mut em = PacketEmitter::new(&info);
        for k in 0..3u64 {
            let t = 1_000_000_000 + k * 100_000_000;
            // Due times spread over the frame, as the sensor sends them.
            let mut j = 0;
            em.emit_frame(
                k as u32,
                |m| t + m as u64 * 100_000_000 / 512,
                |_, _| PixelRepr {
                    range: 5000,
                    ..Default::default()
                },
                |b| {
                    packets.push((t + j * 100_000_000 / 32, b.to_vec()));
                    j += 1;
                },
            );
        }
        let mut seen = Seen::default();
        let mut buf = vec![0u8; 65536];
        let mut drain = |seen: &mut Seen| {
            while let Ok((n, from)) = rx.recv_from(&mut buf) {
                if from.ip() != std::net::IpAddr::from([127, 0, 0, 1]) {
                    seen.foreign += 1;
                    continue;
                }
                let p = LidarPacket::new_unchecked(&buf[..n], &format);
                seen.lidar.push((
                    p.frame_id(),
                    p.init_id().unwrap_or(0),
                    p.column(0).timestamp(),
                    p.crc_ok(),
                ));
            }
        };
        'passes: for pass in 0..2u64 {
            for (t, b) in &packets {
                let sensor_ns = pass * 300_000_000 + t - 1_000_000_000;
                if out.lidar(sensor_ns, to, b) == Flow::Done {
                    break 'passes;
                }
                drain(&mut seen);
            }
            out.next_pass();
        }
        std::thread::sleep(std::time::Duration::from_millis(20));
        drain(&mut seen);
        (seen, stats)
    }

    #[test]
    fn a_looped_source_reads_as_one_stream_with_the_new_init_id() {
        let (seen, stats) = run(&StreamOptions {
            init_id: Some(222),
            ..Default::default()
        });
        assert_eq!(
            seen.lidar.len(),
            6 * 32,
            "every packet of both passes arrives"
        );
        assert_eq!(stats.frames.load(Relaxed), 6);
        let ids: Vec<u32> = seen.lidar.iter().step_by(32).map(|p| p.0).collect();
        assert_eq!(
            ids,
            [0, 1, 2, 3, 4, 5],
            "frame ids carry on across the loop"
        );
        assert!(
            seen.lidar.iter().all(|p| p.1 == 222 && p.3),
            "init_id written, CRC refilled"
        );
        assert!(
            seen.lidar.windows(2).all(|w| w[1].2 > w[0].2),
            "timestamps keep increasing"
        );
        // The second pass starts one frame period after the first pass's last frame.
        assert_eq!(seen.lidar[3 * 32].2 - seen.lidar[2 * 32].2, 100_000_000);
    }

    #[test]
    fn loss_and_flood_are_seeded_and_counted() {
        let o = StreamOptions {
            drop_rate: 0.25,
            seed: 7,
            foreign_rate: 1000.0,
            foreign_src: Some([127, 0, 0, 2].into()),
            ..Default::default()
        };
        let (seen, stats) = run(&o);
        let (sent, dropped) = (
            stats.lidar_packets.load(Relaxed),
            stats.lidar_dropped.load(Relaxed),
        );
        assert_eq!(sent + dropped, 6 * 32);
        assert_eq!(
            seen.lidar.len() as u64,
            sent,
            "what was not dropped arrived"
        );
        assert!(
            (25..=75).contains(&dropped),
            "about a quarter of 192 dropped: {dropped}"
        );
        // 1000/s over the ~0.6 s of sensor time up to the last packet's due time.
        let foreign = stats.foreign_packets.load(Relaxed);
        assert_eq!(seen.foreign, foreign);
        assert!(
            (580..=600).contains(&foreign),
            "{foreign} foreign datagrams"
        );
        let (again, _) = run(&o);
        let frames = |s: &Seen| s.lidar.iter().map(|p| (p.0, p.2)).collect::<Vec<_>>();
        assert_eq!(
            frames(&again),
            frames(&seen),
            "the same seed drops the same packets"
        );
    }

    #[test]
    fn a_frame_limit_stops_at_a_frame_boundary() {
        let (seen, stats) = run(&StreamOptions {
            frames: Some(4),
            ..Default::default()
        });
        assert_eq!(seen.lidar.len(), 4 * 32);
        assert_eq!(stats.frames.load(Relaxed), 4);
        let (seen, _) = run(&StreamOptions {
            frames: Some(100),
            duration_s: Some(0.25),
            ..Default::default()
        });
        assert_eq!(
            seen.lidar.len(),
            3 * 32,
            "0.25 s at 10 Hz rounds to 3 frames"
        );
    }
}
