//! The bodies of livehps's fuzz targets, one public function per parser of outside data.
//!
//! `fuzz_targets/*.rs` wrap each in libFuzzer's `fuzz_target!` (run them with `cargo fuzz`, see
//! `run.sh`); `tests/corpus.rs` runs each over its committed corpus (`corpus/<target>/`) as a
//! plain test, without libFuzzer, sanitizers or nightly Rust. A target must never panic, hang
//! or grow memory without bound on any input: every input is either parsed or rejected with an
//! error (or, on the packet path, counted and dropped).
//!
//! Inputs that need a sensor configuration (lidar, IMU, router) start with a few bytes that pick
//! it ([`LidarConfig`]), so that one target covers every profile, header type and packet shape
//! the metadata parser accepts; `examples/make_seeds.rs` writes real packets in that form.

use std::io::Cursor;
use std::net::{IpAddr, Ipv4Addr, SocketAddr};
use std::path::Path;

use livehps::capture::ipv4::{FragmentKey, Ipv4Packet, Outcome, Reassembler};
use livehps::capture::pcap::{PcapOptions, PcapReader};
use livehps::capture::wire::{EthernetFrame, Ipv6Packet, Ipv6Upper, UdpPacket, ethertype};
use livehps::capture::{Datagram, DatagramSource, Next};
use livehps::ouster::decoder::{DecodeOptions, SensorDecoder};
use livehps::ouster::lut::XyzLut;
use livehps::ouster::metadata::{SensorInfo, synthetic_sensor};
use livehps::ouster::packet::imu::{ImuPacket, ImuRepr};
use livehps::ouster::packet::lidar::{ColumnRepr, LidarHeaderRepr, PixelRepr};
use livehps::ouster::packet::{HeaderType, ImuFormat, ImuProfile, LidarProfile};
use livehps::ouster::scan::{Fields, LidarScan, ScanAssembler};
use livehps::ouster::sensors::{SensorEvent, SensorSet};

/// Reads the fuzzer's bytes front to back; past the end it yields zeros.
pub struct Bytes<'a> {
    data: &'a [u8],
}

impl<'a> Bytes<'a> {
    pub fn new(data: &'a [u8]) -> Self {
        Bytes { data }
    }
    pub fn u8(&mut self) -> u8 {
        match self.data.split_first() {
            Some((&b, rest)) => {
                self.data = rest;
                b
            }
            None => 0,
        }
    }
    pub fn u16(&mut self) -> u16 {
        u16::from_le_bytes([self.u8(), self.u8()])
    }
    pub fn take(&mut self, n: usize) -> &'a [u8] {
        let n = n.min(self.data.len());
        let (a, b) = self.data.split_at(n);
        self.data = b;
        a
    }
    pub fn rest(&mut self) -> &'a [u8] {
        self.take(self.data.len())
    }
    pub fn is_empty(&self) -> bool {
        self.data.is_empty()
    }
}

/// Packets after the configuration bytes: either length-prefixed records (`u16` LE length,
/// then that many bytes; length 0 means "exactly the expected size") or, when `chunked`, the
/// rest cut into pieces of the expected size (a stream of well-sized packets, like a capture).
pub fn packets<'a>(b: &mut Bytes<'a>, chunked: bool, expected: usize) -> Vec<&'a [u8]> {
    let mut out = Vec::new();
    // Bounds the work per input: a long input is many packets, not an endless loop.
    while !b.is_empty() && out.len() < 4096 {
        let n = if chunked {
            expected.max(1)
        } else {
            match b.u16() as usize {
                0 => expected,
                n => n,
            }
        };
        out.push(b.take(n));
    }
    out
}

/// A sensor configuration within what the metadata parser accepts (`SensorInfo::from_json`):
/// any profile and header type, 1..=256 beams, 1..=64 columns per packet, 16..=8192 columns
/// per frame, any column window, any pixel shifts; which checks the decoder applies.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LidarConfig {
    pub profile: LidarProfile,
    pub fusa_header: bool,
    pub check_crc: bool,
    pub check_serial: bool,
    pub check_init_id: bool,
    pub range_only: bool,
    /// Input after the config: chunks of one packet size rather than length-prefixed records.
    pub chunked: bool,
    pub pixels_per_column: usize,
    pub columns_per_packet: usize,
    pub columns_per_frame: usize,
    pub column_window: (usize, usize),
    /// Per-row shift: `shift_base * (row % 4) + shift_step * row` (metadata allows any i32).
    pub shift_base: i32,
    pub shift_step: i32,
}

/// Bytes of an encoded [`LidarConfig`].
pub const LIDAR_CONFIG_LEN: usize = 15;

const PIXEL_CHOICES: [usize; 16] = [16, 32, 64, 128, 8, 4, 2, 1, 3, 256, 24, 48, 5, 7, 100, 255];

impl LidarConfig {
    pub fn read(b: &mut Bytes<'_>) -> LidarConfig {
        let profile = LidarProfile::ALL[b.u8() as usize % LidarProfile::ALL.len()];
        let flags = b.u8();
        let pixels_per_column = PIXEL_CHOICES[b.u8() as usize % PIXEL_CHOICES.len()];
        let columns_per_packet = 1 + b.u8() as usize % 64;
        // Widths up to 1024 unless the top bit of the second flags byte asks for the whole
        // range the metadata allows (16..=8192): big frames cost milliseconds per input.
        let wide = b.u8() & 0x80 != 0;
        let w = b.u16() as usize;
        let columns_per_frame = if wide {
            16 + w % (8192 - 16 + 1)
        } else {
            16 + w % (1024 - 16 + 1)
        };
        let column_window = (
            b.u16() as usize % columns_per_frame,
            b.u16() as usize % columns_per_frame,
        );
        let shift_base = b.u16() as i16 as i32 * if flags & 0x80 != 0 { 65536 } else { 1 };
        let shift_step = b.u16() as i16 as i32;
        LidarConfig {
            profile,
            fusa_header: flags & 1 != 0,
            check_crc: flags & 2 != 0,
            check_serial: flags & 4 != 0,
            check_init_id: flags & 8 != 0,
            range_only: flags & 16 != 0,
            chunked: flags & 32 != 0,
            pixels_per_column,
            columns_per_packet,
            columns_per_frame,
            column_window,
            shift_base,
            shift_step,
        }
    }

    /// The bytes [`LidarConfig::read`] turns back into this config (for seeds). Pixel counts
    /// other than [`PIXEL_CHOICES`] are not representable.
    pub fn encode(&self) -> Option<Vec<u8>> {
        let profile = LidarProfile::ALL.iter().position(|p| *p == self.profile)? as u8;
        let pixels = PIXEL_CHOICES
            .iter()
            .position(|p| *p == self.pixels_per_column)? as u8;
        let flags = self.fusa_header as u8
            | (self.check_crc as u8) << 1
            | (self.check_serial as u8) << 2
            | (self.check_init_id as u8) << 3
            | (self.range_only as u8) << 4
            | (self.chunked as u8) << 5;
        if !(1..=64).contains(&self.columns_per_packet)
            || !(16..=8192).contains(&self.columns_per_frame)
            || self.shift_base.abs() > 32767
            || self.shift_step.abs() > 32767
        {
            return None;
        }
        let mut out = vec![profile, flags, pixels, (self.columns_per_packet - 1) as u8];
        let wide = self.columns_per_frame > 1024;
        out.push(if wide { 0x80 } else { 0 });
        out.extend(((self.columns_per_frame - 16) as u16).to_le_bytes());
        out.extend((self.column_window.0 as u16).to_le_bytes());
        out.extend((self.column_window.1 as u16).to_le_bytes());
        out.extend((self.shift_base as i16).to_le_bytes());
        out.extend((self.shift_step as i16).to_le_bytes());
        debug_assert_eq!(out.len(), LIDAR_CONFIG_LEN);
        Some(out)
    }

    /// The config of a real sensor's metadata (seeds), if representable.
    pub fn of_info(info: &SensorInfo, chunked: bool) -> Option<LidarConfig> {
        let s = &info.pixel_shift_by_row;
        let (shift_base, shift_step) = if s.len() >= 2
            && s.iter()
                .enumerate()
                .all(|(r, v)| *v == s[1] * (r as i32 % 4))
        {
            (s[1], 0)
        } else {
            (0, 0)
        };
        Some(LidarConfig {
            profile: info.profile,
            fusa_header: info.header_type == HeaderType::Fusa,
            check_crc: true,
            check_serial: true,
            check_init_id: true,
            range_only: false,
            chunked,
            pixels_per_column: info.pixels_per_column,
            columns_per_packet: info.columns_per_packet,
            columns_per_frame: info.columns_per_frame,
            column_window: info.column_window,
            shift_base,
            shift_step,
        })
    }

    /// The sensor this config describes (prod_sn and init_id as in `synthetic_sensor`).
    pub fn info(&self) -> SensorInfo {
        // Any valid mode: the width is overridden below, as a metadata file may.
        let mut info = synthetic_sensor("OS-1-128", 128, "1024x10", self.profile)
            .expect("a fixed valid synthetic sensor");
        let (w, h) = (self.columns_per_frame, self.pixels_per_column);
        info.columns_per_frame = w;
        info.columns_per_packet = self.columns_per_packet;
        info.pixels_per_column = h;
        info.column_window = self.column_window;
        info.header_type = if self.fusa_header {
            HeaderType::Fusa
        } else {
            HeaderType::Standard
        };
        info.beam_altitude_angles = (0..h).map(|r| 20.0 - r as f64 * 0.3).collect();
        info.beam_azimuth_angles = (0..h).map(|r| [4.2, 1.4, -1.4, -4.2][r % 4]).collect();
        info.pixel_shift_by_row = (0..h as i32)
            .map(|r| {
                self.shift_base
                    .wrapping_mul(r % 4)
                    .wrapping_add(self.shift_step.wrapping_mul(r))
            })
            .collect();
        info
    }

    pub fn options(&self) -> DecodeOptions {
        DecodeOptions {
            check_crc: self.check_crc,
            check_serial: self.check_serial,
            check_init_id: self.check_init_id,
            fields: if self.range_only {
                Fields::Range
            } else {
                Fields::All
            },
        }
    }
}

/// What the daemon and `decode` do with a released scan that could fail on odd metadata:
/// destagger every channel with the metadata's shifts.
fn use_scan(scan: &LidarScan, shift: &[i32], scratch: &mut Vec<u32>) {
    let n = scan.w * scan.h;
    scratch.clear();
    scratch.resize(n, 0);
    scan.destagger(shift, &scan.range[..n], scratch);
    let mut s16 = vec![0u16; n];
    scan.destagger(shift, &scan.near_ir[..n], &mut s16);
    assert!(scan.valid_columns <= scan.window_columns);
}

/// Lidar packets of every profile: `new_checked` (size, packet type, CRC, serial, init_id),
/// `LidarHeaderRepr` / `ColumnRepr` / `PixelRepr::parse` of every accepted packet, the scan
/// assembler (frame ids, wrap, late packets, windows), flush, destagger.
pub fn lidar(data: &[u8]) {
    let mut b = Bytes::new(data);
    let cfg = LidarConfig::read(&mut b);
    let info = cfg.info();
    let shift = info.pixel_shift_by_row.clone();
    let mut dec = SensorDecoder::new(info, cfg.options());
    let format = dec.format().clone();
    let mut scratch = Vec::new();
    let mut scans = 0u64;
    for p in packets(&mut b, cfg.chunked, format.packet_size) {
        if let Ok(view) = dec.check_lidar(p) {
            let h = LidarHeaderRepr::parse(&view);
            std::hint::black_box(&h);
            for c in view.columns() {
                let cr = ColumnRepr::parse(&c);
                std::hint::black_box(&cr);
                for beam in 0..format.pixels_per_column {
                    std::hint::black_box(PixelRepr::parse(format.profile, c.pixel(beam)));
                }
            }
        }
        let _ = dec.lidar(p, |s| {
            scans += 1;
            use_scan(s, &shift, &mut scratch);
        });
    }
    dec.flush(|s| use_scan(s, &shift, &mut scratch));
    let st = dec.stats();
    assert_eq!(st.lidar_packets, st.accepted_lidar + st.dropped());
}

/// IMU packets, legacy and ACCEL32_GYRO32_NMEA with 1..=64 measurements per packet: through the
/// decoder, then every accessor of the view.
pub fn imu(data: &[u8]) {
    let mut b = Bytes::new(data);
    let sel = b.u8();
    let profile = if sel & 1 == 0 {
        ImuProfile::Legacy
    } else {
        ImuProfile::Accel32Gyro32Nmea
    };
    let chunked = sel & 2 != 0;
    let measurements = 1 + b.u8() as usize % 64;
    let format = ImuFormat {
        profile,
        measurements_per_packet: if profile == ImuProfile::Legacy {
            1
        } else {
            measurements
        },
    };
    let mut info = synthetic_sensor(
        "OS-1-16",
        16,
        "512x10",
        LidarProfile::RNG19_RFL8_SIG16_NIR16,
    )
    .expect("a fixed valid synthetic sensor");
    info.imu_profile = profile;
    info.imu_measurements_per_packet = format.measurements_per_packet;
    let mut dec = SensorDecoder::new(info, DecodeOptions::default());
    let size = livehps::ouster::packet::imu::packet_size(format);
    for p in packets(&mut b, chunked, size) {
        let mut n = 0;
        let _ = dec.imu(p, |s| {
            std::hint::black_box(s);
            n += 1;
        });
        if let Ok(view) = ImuPacket::new_checked(p, format) {
            assert_eq!(n, view.measurements());
            std::hint::black_box(view.nmea());
            for i in 0..=view.measurements() {
                std::hint::black_box(view.sample_ids(i));
            }
            for i in 0..view.measurements() {
                std::hint::black_box(ImuRepr::parse(&view, i));
            }
            std::hint::black_box(ImuRepr::legacy_sys_ts(&view));
        }
    }
}

/// Several sensors on shared ports (`SensorSet`: the router, serial learning, one decoder per
/// sensor): 1..=4 sensors, then datagrams from one of 4 source addresses to one of 4 ports.
pub fn router(data: &[u8]) {
    const PORTS: [u16; 4] = [7502, 7503, 7504, 7505];
    const SERIALS: [u64; 4] = [0, 992_000_000_001, 992_000_000_002, 122_201_000_998];
    let mut b = Bytes::new(data);
    let n = 1 + b.u8() as usize % 4;
    let mut infos = Vec::new();
    for _ in 0..n {
        let (a, c) = (b.u8(), b.u8());
        let profile = LidarProfile::ALL[(a >> 4) as usize % LidarProfile::ALL.len()];
        let beams = [16, 32, 64, 128][(c >> 6) as usize];
        let Ok(mut info) = synthetic_sensor("OS-1", beams, "512x10", profile) else {
            return;
        };
        info.udp_port_lidar = PORTS[a as usize % 4];
        info.udp_port_imu = PORTS[(a >> 2) as usize % 4];
        info.prod_sn = SERIALS[c as usize % 4];
        info.columns_per_packet = 1 + ((c >> 2) as usize % 16);
        if c & 0x20 != 0 {
            info.imu_profile = ImuProfile::Accel32Gyro32Nmea;
            info.imu_measurements_per_packet = 8;
        }
        infos.push(info);
    }
    let Ok(mut set) = SensorSet::new(infos, DecodeOptions::default()) else {
        return;
    };
    let mut events = 0u64;
    let mut pushed = 0;
    while !b.is_empty() && pushed < 4096 {
        let sel = b.u8();
        let len = b.u16() as usize;
        let payload = b.take(len);
        let src = SocketAddr::new(IpAddr::V4(Ipv4Addr::new(10, 0, 0, 1 + sel % 4)), 7502);
        let dst = SocketAddr::new(
            IpAddr::V4(Ipv4Addr::new(10, 0, 0, 100)),
            PORTS[(sel >> 2) as usize % 4],
        );
        let d = Datagram {
            timestamp_ns: pushed as u64 * 1_000_000,
            src,
            dst,
            payload,
        };
        set.push(&d, |_, e| {
            match e {
                SensorEvent::Scan(s) => assert!(s.valid_columns <= s.window_columns),
                SensorEvent::Imu(r) => {
                    std::hint::black_box(r);
                }
            }
            events += 1;
        });
        pushed += 1;
    }
    let routed: u64 = (0..set.len())
        .map(|i| {
            let s = set.stats(i);
            s.lidar_packets + s.imu_packets
        })
        .sum();
    let r = set.route_stats();
    assert_eq!(routed + r.foreign + r.ambiguous, pushed as u64);
}

/// A pcap or pcapng capture held in memory, read to its end (or first error) as the replay
/// commands do: file header, records, interfaces, timestamps, link types, VLAN tags, IPv4
/// fragment reassembly, IPv6, UDP.
pub fn pcap(data: &[u8]) {
    let options = PcapOptions {
        // Few slots, so that floods and evictions happen within a short input.
        reassembly_slots: 2,
        ..PcapOptions::default()
    };
    let Ok(mut r) = PcapReader::from_reader_with("fuzz.pcap", Cursor::new(data), options) else {
        return;
    };
    // Every call consumes input or ends it; the bound is only a guard.
    for _ in 0..1_000_000 {
        match r.next() {
            Ok(Next::Datagram(d)) => {
                std::hint::black_box(d.payload.len());
            }
            Ok(Next::Idle) => panic!("a capture file is never idle"),
            Ok(Next::End) | Err(_) => break,
        }
    }
    let s = r.stats();
    assert!(s.datagrams <= s.frames + s.fragments_dropped + 1_000_000);
}

/// One Ethernet frame through the framing views: Ethernet and VLAN tags, IPv4 (header checks,
/// checksum), IPv6 (extension headers), UDP.
pub fn wire(data: &[u8]) {
    let Ok(eth) = EthernetFrame::new_checked(data) else {
        return;
    };
    std::hint::black_box((eth.dst_addr(), eth.src_addr()));
    let Ok((et, off)) = eth.network() else {
        return;
    };
    let Some(net) = data.get(off..) else {
        panic!("network offset {off} past a {}-byte frame", data.len());
    };
    match et {
        ethertype::IPV4 => {
            let Ok(ip) = Ipv4Packet::new_checked(net) else {
                return;
            };
            std::hint::black_box((
                ip.version(),
                ip.total_len(),
                ip.ident(),
                ip.dont_frag(),
                ip.ttl(),
                ip.checksum(),
                ip.verify_checksum(),
                FragmentKey::of(&ip),
            ));
            assert!(ip.header_len() <= net.len());
            if !ip.is_fragment()
                && let Ok(udp) = UdpPacket::new_checked(ip.payload())
            {
                std::hint::black_box((udp.src_port(), udp.dst_port(), udp.len(), udp.checksum()));
                std::hint::black_box(udp.payload());
            }
        }
        ethertype::IPV6 => {
            let Ok(ip) = Ipv6Packet::new_checked(net) else {
                return;
            };
            std::hint::black_box((
                ip.payload_len(),
                ip.hop_limit(),
                ip.src_addr(),
                ip.dst_addr(),
            ));
            assert!(ip.total_len() <= net.len());
            if let Ok(Ipv6Upper::Protocol(_, r)) = ip.upper_layer() {
                let Some(upper) = net.get(r.clone()) else {
                    panic!("IPv6 upper layer {r:?} past a {}-byte packet", net.len());
                };
                if let Ok(udp) = UdpPacket::new_checked(upper) {
                    std::hint::black_box(udp.payload());
                }
            }
        }
        _ => {}
    }
}

/// IPv4 fragment reassembly with fragments the input describes (so that overlaps, duplicates,
/// floods, evictions, timeouts and teardrop-style fragments are a few bytes each): a slot
/// count and timeout, then records of `key, time step, offset, flags, length, fill`.
pub fn ipv4_reassembly(data: &[u8]) {
    let mut b = Bytes::new(data);
    let slots = 1 + b.u8() as usize % 8;
    let timeout_ns = (1 + b.u8() as u64) * 1_000_000;
    let mut r = Reassembler::new(slots, timeout_ns);
    let mut ts = 0u64;
    let mut buf = vec![0u8; 70_000];
    let mut n = 0;
    while !b.is_empty() && n < 4096 {
        n += 1;
        let key_sel = b.u8();
        ts += b.u8() as u64 * 250_000;
        let off_blocks = b.u16() as usize;
        let flags = b.u8();
        let len = b.u16() as usize;
        let fill = b.u8();
        // Offsets up to 8 * 65535: past the 65535-byte limit too; flag bits 1-3 unalign it.
        let offset = off_blocks * 8 + ((flags >> 1) & 7) as usize;
        let more = flags & 1 != 0;
        let len = len.min(buf.len());
        // The fill depends on the offset so that overlaps agree unless `fill` differs.
        for (i, x) in buf[..len].iter_mut().enumerate() {
            *x = fill ^ ((offset + i) as u8);
        }
        let key = FragmentKey {
            src: Ipv4Addr::new(10, 0, 0, 1 + (key_sel >> 6)),
            dst: Ipv4Addr::new(10, 0, 0, 100),
            protocol: if key_sel & 0x20 != 0 { 6 } else { 17 },
            ident: (key_sel & 0x1f) as u16,
        };
        match r.push(ts, key, offset, more, &buf[..len]) {
            Outcome::Complete(c) => {
                let d = r.datagram(&c);
                assert_eq!(d.len(), c.len());
                assert!(c.len() <= Reassembler::MAX_DATAGRAM);
                std::hint::black_box(UdpPacket::new_checked(d).is_ok());
            }
            Outcome::Pending | Outcome::Conflict | Outcome::Malformed => {}
        }
        assert!(r.pending() <= slots);
        if flags & 0x80 != 0 && flags & 0x40 != 0 {
            r.flush();
            assert_eq!(r.pending(), 0);
        }
    }
    r.flush();
    assert_eq!(r.pending(), 0);
}

/// Sensor metadata JSON, current (nested) and legacy (flat) forms, then what the daemon builds
/// from it: the packet format, the scan assembler and the XYZ lookup table, and its own JSON
/// written back (which must parse again to the same sensor).
pub fn metadata(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let Ok(info) = SensorInfo::from_json(text, "fuzz.json") else {
        return;
    };
    let format = info.packet_format();
    std::hint::black_box((
        format.packet_size,
        info.crc_mode(),
        info.imu_format(),
        info.firmware_version(),
        info.window_columns(),
    ));
    if info.lidar_enabled {
        let a = ScanAssembler::new(&info);
        std::hint::black_box(a.format());
        let lut = XyzLut::new(&info, true);
        let (w, h) = (info.columns_per_frame, info.pixels_per_column);
        std::hint::black_box(lut.point(h - 1, w - 1, 1000));
    }
    let again = SensorInfo::from_json(&info.to_json(), "fuzz.json")
        .unwrap_or_else(|e| panic!("our own metadata JSON does not parse: {e}"));
    assert_eq!(again.packet_format(), format);
}

/// The sensor HTTP client's response parser (status line, headers, Content-Length, chunked).
pub fn http_response(data: &[u8]) {
    if let Ok(r) = livehps::ouster::http::parse_response(data) {
        assert!(r.body.len() <= data.len());
    }
}

/// The daemon's TOML config (`Config::parse`: serde tree plus every validation).
pub fn daemon_config(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    if let Ok(c) = livehps::daemon::config::Config::parse(text) {
        std::hint::black_box(c);
    }
}

/// A simulator scene (`SceneSpec::parse`).
pub fn scene(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    if let Ok(s) = livehps::sim::scene::SceneSpec::parse(text, Path::new("fuzz/scene.toml")) {
        std::hint::black_box(s);
    }
}

/// Motion capture BVH (`Bvh::parse`), then what the mocap tools do with a parsed file: a pose
/// of the first and last frames, end sites, trimming blank frames, repairing glitches.
pub fn bvh(data: &[u8]) {
    use livehps::mocap::bvh::{Bvh, BvhPose};
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let Ok(mut bvh) = Bvh::parse(text, Path::new("fuzz.bvh")) else {
        return;
    };
    let mut pose = BvhPose::default();
    let frames = bvh.num_frames();
    for f in [None, Some(0), frames.checked_sub(1)] {
        if f.is_some_and(|f| f >= frames) {
            continue;
        }
        bvh.pose(f, &mut pose);
        for j in 0..bvh.joints.len() {
            std::hint::black_box(bvh.end_site(j, &pose));
        }
    }
    if frames > 0 {
        std::hint::black_box(bvh.blank_root(0));
        let (a, z) = bvh.trim_blank(0);
        std::hint::black_box((a, z));
        std::hint::black_box(bvh.repair_glitches(0, 720.0, 0.2));
    }
}

/// A NumPy `.npy` file (`NpyArray::parse`), then each conversion.
pub fn npy(data: &[u8]) {
    let Ok(a) = livehps::npy::NpyArray::parse(data) else {
        return;
    };
    assert_eq!(a.len(), a.shape.iter().product::<usize>());
    std::hint::black_box(a.to_f64());
    std::hint::black_box(a.to_f32());
    std::hint::black_box(a.to_i64().ok());
}

/// A NumPy `.npz` archive (`Npz::from_reader`): every member's array.
pub fn npz(data: &[u8]) {
    let Ok(mut z) = livehps::body::npz::Npz::from_reader(Cursor::new(data)) else {
        return;
    };
    for key in z.keys().into_iter().take(64) {
        if let Ok(a) = z.array(&key) {
            std::hint::black_box(a.len());
        }
    }
}

/// Every target by name (the regression test and `run.sh` walk this list).
pub const TARGETS: &[(&str, fn(&[u8]))] = &[
    ("lidar", lidar),
    ("imu", imu),
    ("router", router),
    ("pcap", pcap),
    ("wire", wire),
    ("ipv4_reassembly", ipv4_reassembly),
    ("metadata", metadata),
    ("http_response", http_response),
    ("daemon_config", daemon_config),
    ("scene", scene),
    ("bvh", bvh),
    ("npy", npy),
    ("npz", npz),
];
