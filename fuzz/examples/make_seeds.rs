//! Writes the seed corpora (`corpus/<target>/seed-*`) from real captures and the repository's
//! own files:
//!
//!     cargo run --no-default-features --example make_seeds -- ../../shared/captures/ouster-sdk
//!
//! Real packets are cut from the shared Ouster captures (their metadata says the format); the
//! profiles no capture has (FUSA, dual return, legacy at some shapes) come from the packet
//! emitter, which writes what the decoder reads. Seeds are small: a few packets each.

use std::collections::BTreeMap;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};

use livehps::capture::pcap::PcapReader;
use livehps::capture::pcap_write::{PcapWriter, WriterOptions};
use livehps::capture::{DatagramSource, Next};
use livehps::ouster::emit::PacketEmitter;
use livehps::ouster::metadata::{SensorInfo, synthetic_sensor};
use livehps::ouster::packet::{LidarProfile, PixelRepr};
use livehps_fuzz::LidarConfig;

struct Out {
    root: PathBuf,
    written: BTreeMap<String, usize>,
}

impl Out {
    fn put(&mut self, target: &str, name: &str, bytes: &[u8]) {
        let dir = self.root.join(target);
        std::fs::create_dir_all(&dir).expect("corpus folder");
        std::fs::write(dir.join(format!("seed-{name}")), bytes).expect("seed file");
        *self.written.entry(target.to_string()).or_default() += bytes.len();
    }
}

/// The capture's datagrams (port, payload, src, dst), at most `max` of each port.
fn datagrams(pcap: &Path, max: usize) -> Vec<(u16, Vec<u8>)> {
    let mut r = PcapReader::open(pcap).expect("readable capture");
    let mut per_port: BTreeMap<u16, usize> = BTreeMap::new();
    let mut out = Vec::new();
    while let Ok(Next::Datagram(d)) = r.next() {
        let n = per_port.entry(d.dst.port()).or_default();
        if *n < max {
            *n += 1;
            out.push((d.dst.port(), d.payload.to_vec()));
        }
        if per_port.values().all(|n| *n >= max) && per_port.len() >= 2 {
            break;
        }
    }
    out
}

/// The first `max` raw records (link-layer frames) of a classic pcap.
fn frames(pcap: &Path, max: usize) -> Vec<Vec<u8>> {
    let b = std::fs::read(pcap).expect("capture");
    let mut at = 24;
    let mut out = Vec::new();
    while at + 16 <= b.len() && out.len() < max {
        let len = u32::from_le_bytes(b[at + 8..at + 12].try_into().expect("4 bytes")) as usize;
        let end = (at + 16 + len).min(b.len());
        out.push(b[at + 16..end].to_vec());
        at = end;
    }
    out
}

fn lidar_seed(info: &SensorInfo, packets: &[&[u8]], chunked: bool) -> Option<Vec<u8>> {
    let cfg = LidarConfig::of_info(info, chunked)?;
    let mut b = cfg.encode()?;
    for p in packets {
        if !chunked {
            b.extend((p.len() as u16).to_le_bytes());
        }
        b.extend_from_slice(p);
    }
    Some(b)
}

fn emitted(info: &SensorInfo, frames: u32, max_packets: usize) -> Vec<Vec<u8>> {
    let mut e = PacketEmitter::new(info);
    let mut out = Vec::new();
    for f in 0..frames {
        e.emit_frame(
            f,
            |m| 1_000_000_000 + m as u64 * 50_000,
            |m, beam| PixelRepr {
                range: 1000 + (m * 7 + beam * 13) as u32 % 20000,
                range2: 3000,
                signal: 100,
                signal2: 50,
                reflectivity: (beam % 255) as u32,
                reflectivity2: 3,
                near_ir: 400,
            },
            |p| {
                if out.len() < max_packets {
                    out.push(p.to_vec())
                }
            },
        );
    }
    out
}

fn main() {
    let captures = PathBuf::from(
        std::env::args()
            .nth(1)
            .unwrap_or_else(|| "../../shared/captures/ouster-sdk".into()),
    );
    let repo = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let mut out = Out {
        root: Path::new(env!("CARGO_MANIFEST_DIR")).join("corpus"),
        written: BTreeMap::new(),
    };

    // Real captures with their metadata: lidar, IMU, router, pcap, wire seeds.
    let pairs = [
        (
            "OS-0-32-U1_v2.2.0_1024x10.pcap",
            "OS-0-32-U1_v2.2.0_1024x10.json",
        ),
        (
            "OS-1-128_v2.3.0_1024x10_lb_n3.pcap",
            "OS-1-128_v2.3.0_1024x10.json",
        ),
        (
            "OS-1-32-G_v2.1.1_1024x10.pcap",
            "OS-1-32-G_v2.1.1_1024x10.json",
        ),
        (
            "OS-1-64_1024x10_fw20.pcap",
            "OS-1-64_sensor_config_reduced.json",
        ),
        (
            "OS-2-128-U1_v2.3.0_1024x10.pcap",
            "OS-2-128-U1_v2.3.0_1024x10.json",
        ),
        ("crc_test.pcap", "crc_test.json"),
        ("imu_zm_no_lidar.pcap", "imu_zm_no_lidar_0.json"),
        ("shot_limiting_test.pcap", "shot_limiting_test.json"),
        ("windowed_frame1.pcap", "windowed_frame1_0.json"),
    ];
    for (pcap, json) in pairs {
        let stem = pcap.trim_end_matches(".pcap");
        let info = SensorInfo::from_file(&captures.join(json)).expect("shared metadata");
        out.put(
            "metadata",
            stem,
            &std::fs::read(captures.join(json)).expect("json"),
        );
        let dg = datagrams(&captures.join(pcap), 3);
        let lidar: Vec<&[u8]> = dg
            .iter()
            .filter(|(p, _)| *p == info.udp_port_lidar)
            .map(|(_, b)| b.as_slice())
            .collect();
        let imu: Vec<&[u8]> = dg
            .iter()
            .filter(|(p, _)| *p == info.udp_port_imu)
            .map(|(_, b)| b.as_slice())
            .collect();
        if !lidar.is_empty() {
            let n = if lidar[0].len() > 10_000 { 1 } else { 2 };
            if let Some(s) = lidar_seed(&info, &lidar[..n.min(lidar.len())], true) {
                out.put("lidar", stem, &s);
            }
            if let Some(s) = lidar_seed(&info, &lidar[..1], false) {
                out.put("lidar", &format!("{stem}-records"), &s);
            }
            // The router: one sensor whose shape matches the capture's (beams, columns).
            let beams_sel = [16, 32, 64, 128]
                .iter()
                .position(|b| *b == info.pixels_per_column);
            let profile_sel = LidarProfile::ALL.iter().position(|p| *p == info.profile);
            if let (Some(bs), Some(ps), true) =
                (beams_sel, profile_sel, info.columns_per_packet <= 16)
            {
                // Sensor: lidar port 7502 (0), IMU port 7503 (1 << 2), serial 0.
                let a = (ps as u8) << 4 | 1 << 2;
                let c = (bs as u8) << 6 | ((info.columns_per_packet - 1) as u8) << 2;
                let mut s = vec![0u8, a, c];
                for (i, p) in lidar.iter().take(1).chain(imu.iter().take(1)).enumerate() {
                    let port_sel = if i == 0 { 0 } else { 1 };
                    s.push(port_sel << 2);
                    s.extend((p.len() as u16).to_le_bytes());
                    s.extend_from_slice(p);
                }
                out.put("router", stem, &s);
            }
        }
        if let Some(p) = imu.first() {
            let nmea = info.imu_profile != livehps::ouster::packet::ImuProfile::Legacy;
            let m = info.imu_measurements_per_packet;
            let mut s = vec![nmea as u8 | 2, (m - 1) as u8];
            s.extend_from_slice(p);
            out.put("imu", stem, &s);
        }
        // pcap: the file header and the first few records, cut where a record ends.
        let bytes = std::fs::read(captures.join(pcap)).expect("capture");
        let mut at = 24;
        let mut records = 0;
        while at + 16 <= bytes.len() && records < 12 && at < 40_000 {
            let len = u32::from_le_bytes(bytes[at + 8..at + 12].try_into().expect("4")) as usize;
            at = (at + 16 + len).min(bytes.len());
            records += 1;
        }
        out.put("pcap", stem, &bytes[..at]);
        for (i, f) in frames(&captures.join(pcap), 3).iter().enumerate() {
            out.put("wire", &format!("{stem}-{i}"), &f[..f.len().min(600)]);
        }
    }

    // Profiles and shapes no shared capture has, from the emitter.
    for profile in LidarProfile::ALL {
        for (beams, mode, cpp) in [(16, "512x10", 16), (32, "1024x20", 4), (64, "2048x10", 1)] {
            let mut info = synthetic_sensor("OS-1", beams, mode, profile).expect("synthetic");
            info.columns_per_packet = cpp;
            let w = info.columns_per_frame;
            if beams == 32 {
                info.column_window = (w - 100, 200); // a window that wraps
            }
            let p = emitted(&info, 2, 6);
            let refs: Vec<&[u8]> = p.iter().map(|v| v.as_slice()).collect();
            let name = format!("emit-{}-{beams}x{mode}-{cpp}", profile.name());
            if let Some(s) = lidar_seed(&info, &refs, true) {
                out.put("lidar", &name, &s);
            }
        }
    }
    // IMU, NMEA profile with 8 and 1 measurements, from a hand-made packet.
    for m in [1usize, 8] {
        let size = livehps::ouster::packet::imu::packet_size(livehps::ouster::packet::ImuFormat {
            profile: livehps::ouster::packet::ImuProfile::Accel32Gyro32Nmea,
            measurements_per_packet: m,
        });
        let mut p = vec![0u8; size];
        livehps::ouster::packet::imu::emit_nmea_header(7, 0x51_4d50, 992_000_000_001, &mut p);
        let sentence = b"$GPRMC,123519,A,4807.038,N,01131.000,E,022.4,084.4,230394,003.1,W*6A";
        p[40..40 + sentence.len()].copy_from_slice(sentence);
        livehps::ouster::packet::imu::fill_nmea_crc(&mut p);
        let mut s = vec![1u8 | 2, (m - 1) as u8];
        s.extend_from_slice(&p);
        out.put("imu", &format!("nmea-{m}"), &s);
    }

    // A pcapng and a fragmented, nanosecond pcap written by our own writer.
    {
        let info = synthetic_sensor("OS-1", 16, "512x10", LidarProfile::RNG19_RFL8_SIG16_NIR16)
            .expect("synthetic");
        let p = emitted(&info, 1, 3);
        let mut w = PcapWriter::new(
            "seed",
            Vec::new(),
            WriterOptions {
                mtu: 576,
                ..WriterOptions::default()
            },
        )
        .expect("writer");
        let src: SocketAddr = "10.5.5.87:7502".parse().expect("addr");
        let dst: SocketAddr = "10.5.5.1:7502".parse().expect("addr");
        for (i, b) in p.iter().enumerate() {
            w.write_udp(1_700_000_000_000_000_000 + i as u64 * 100_000, src, dst, b)
                .expect("write");
        }
        let v6src: SocketAddr = "[fe80::1]:7503".parse().expect("addr");
        let v6dst: SocketAddr = "[fe80::2]:7503".parse().expect("addr");
        w.write_udp(1_700_000_000_100_000_000, v6src, v6dst, &[0u8; 48])
            .expect("write");
        let bytes = w.finish().expect("finish");
        out.put("pcap", "fragmented-mtu576", &bytes);
        for (i, f) in parse_classic(&bytes).iter().take(4).enumerate() {
            out.put("wire", &format!("fragmented-{i}"), f);
        }
        out.put("pcap", "pcapng-le", &pcapng(false, &parse_classic(&bytes)));
        out.put("pcap", "pcapng-be", &pcapng(true, &parse_classic(&bytes)));
    }

    // IPv4 reassembly records: key, time step, offset (8-byte blocks), flags, length, fill.
    {
        let rec = |key: u8, dt: u8, off: u16, flags: u8, len: u16, fill: u8| {
            let mut r = vec![key, dt];
            r.extend(off.to_le_bytes());
            r.push(flags);
            r.extend(len.to_le_bytes());
            r.push(fill);
            r
        };
        // A 4000-byte datagram in 1480-byte fragments, in order.
        let mut s = vec![7u8, 200];
        s.extend(rec(1, 0, 0, 1, 1480, 0));
        s.extend(rec(1, 0, 185, 1, 1480, 0));
        s.extend(rec(1, 0, 370, 0, 1040, 0));
        out.put("ipv4_reassembly", "in-order", &s);
        // Reversed, with an exact duplicate and an agreeing overlap.
        let mut s = vec![3u8, 200];
        s.extend(rec(2, 1, 370, 0, 1040, 0));
        s.extend(rec(2, 1, 185, 1, 1480, 0));
        s.extend(rec(2, 1, 185, 1, 1480, 0));
        s.extend(rec(2, 1, 100, 1, 1480, 0));
        s.extend(rec(2, 1, 0, 1, 1480, 0));
        out.put("ipv4_reassembly", "reversed-overlap", &s);
        // Teardrop: the second fragment starts inside the first and ends before it.
        let mut s = vec![1u8, 10];
        s.extend(rec(3, 0, 0, 1, 64, 0));
        s.extend(rec(3, 0, 3, 0 | 2 << 1, 8, 9));
        s.extend(rec(3, 0, 0, 0, 16, 0));
        out.put("ipv4_reassembly", "teardrop", &s);
        // A flood of first fragments with distinct keys evicting each other, then a timeout.
        let mut s = vec![1u8, 1];
        for k in 0..40u8 {
            s.extend(rec(k, 0, 0, 1, 8, k));
        }
        s.extend(rec(0, 255, 1, 0, 8, 0));
        s.extend(rec(0, 0, 8191, 0, 0xffff, 0)); // past 65535
        out.put("ipv4_reassembly", "flood", &s);
    }

    // Metadata: the repository's own files (both forms), and the firmware presets.
    for f in [
        "data/demo/os1-128_rng15_1024x10.json",
        "data/demo/walkway/metadata.json",
    ] {
        let name = f.replace('/', "_");
        out.put(
            "metadata",
            &name,
            &std::fs::read(repo.join(f)).expect("metadata"),
        );
    }
    let legacy = synthetic_sensor("OS-1-64", 64, "2048x10", LidarProfile::Legacy)
        .expect("synthetic")
        .to_json();
    out.put("metadata", "ours-legacy", legacy.as_bytes());
    for e in std::fs::read_dir(repo.join("firmware-config")).expect("firmware-config") {
        let p = e.expect("entry").path();
        if p.extension().is_none_or(|x| x != "json") {
            continue;
        }
        let name = p.file_name().expect("name").to_string_lossy().to_string();
        let text = std::fs::read(&p).expect("preset");
        // Presets are config bodies, not metadata; they seed the HTTP client's bodies too.
        out.put("metadata", &name, &text);
        let mut r = format!(
            "HTTP/1.1 200 OK\r\nContent-Type: application/json\r\nContent-Length: {}\r\n\r\n",
            text.len()
        )
        .into_bytes();
        r.extend_from_slice(&text);
        out.put("http_response", &name, &r);
    }
    for (name, r) in [
        ("chunked", &b"HTTP/1.1 200 OK\r\nTransfer-Encoding: chunked\r\n\r\n3\r\nabc\r\n2;ext=1\r\nde\r\n0\r\n\r\n"[..]),
        ("404", b"HTTP/1.1 404 Not Found\r\nContent-Length: 9\r\n\r\nnot found"),
        ("no-length", b"HTTP/1.0 200 OK\r\nServer: x\r\n\r\n{\"a\": 1}"),
        ("short-body", b"HTTP/1.1 200 OK\r\nContent-Length: 100\r\n\r\nshort"),
    ] {
        out.put("http_response", name, r);
    }

    // TOML: the daemon's example config and a few variants, the scenes.
    let example = std::fs::read_to_string(repo.join("config/livehps.example.toml")).expect("cfg");
    out.put("daemon_config", "example", example.as_bytes());
    for (name, t) in [
        (
            "file",
            "[sensor]\nmetadata = \"file\"\nmetadata_file = \"m.json\"\n",
        ),
        (
            "mount",
            "[sensor]\nmetadata = \"file\"\nmetadata_file = \"m.json\"\nmount = { height_m = 4.0, pitch_deg = 6.0, roll_deg = -1.5 }\n",
        ),
        (
            "http",
            "[sensor]\nhost = \"10.0.0.2\"\nsource_filter = true\n[input]\nlidar_port = 7502\nimu_port = 7503\nmulticast_group = \"239.1.1.1\"\nbind = \"0.0.0.0\"\n[pipeline]\nmax_people = 4\nmax_batch = 2\n[ipc]\nsensor_name = \"front-1\"\n",
        ),
    ] {
        out.put("daemon_config", name, t.as_bytes());
    }
    for e in std::fs::read_dir(repo.join("scenes")).expect("scenes") {
        let p = e.expect("entry").path();
        if p.extension().is_some_and(|x| x == "toml") {
            let name = p.file_name().expect("name").to_string_lossy().to_string();
            out.put("scene", &name, &std::fs::read(&p).expect("scene"));
        }
    }

    // BVH: the start of the shared fixture (hierarchy and a few frames).
    let bvh_path = captures.join("../../data/bvh-fixtures/Male1_B3_Walk.bvh");
    if let Ok(text) = std::fs::read_to_string(&bvh_path) {
        let motion = text.find("MOTION").expect("a BVH has MOTION");
        let lines: Vec<&str> = text[motion..].lines().collect();
        // MOTION, Frames:, Frame Time:, then 3 frames.
        let head = &text[..motion];
        let frames = lines[3..6].join("\n");
        let t = format!("{head}MOTION\nFrames: 3\n{}\n{frames}\n", lines[2]);
        out.put("bvh", "male1-walk-3-frames", t.as_bytes());
    }
    out.put(
        "bvh",
        "tiny",
        b"HIERARCHY\nROOT Hips\n{\n OFFSET 0 0 0\n CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\n JOINT Leg\n {\n  OFFSET 0 -10 0\n  CHANNELS 3 Zrotation Xrotation Yrotation\n  End Site\n  {\n   OFFSET 0 -10 0\n  }\n }\n}\nMOTION\nFrames: 2\nFrame Time: 0.0333333\n0 90 0 0 0 0 10 0 0\n0 91 0 0 5 0 12 0 0\n",
    );

    // npy / npz, written by our writers (every dtype), and a member of the shipped body model.
    {
        use livehps::npy::write_array;
        let mut v = Vec::new();
        write_array(&mut v, &[2, 3], &[1.0f32, 2., 3., 4., 5., 6.]).expect("npy");
        out.put("npy", "f32-2x3", &v);
        let mut v = Vec::new();
        write_array(&mut v, &[4], &[1.0f64, -2., 3.5, 1e300]).expect("npy");
        out.put("npy", "f64-4", &v);
        let mut v = Vec::new();
        write_array(&mut v, &[2, 2], &[1i64, -2, 3, i64::MAX]).expect("npy");
        out.put("npy", "i64-2x2", &v);
        let mut v = Vec::new();
        write_array(&mut v, &[3], &[1u8, 2, 3]).expect("npy");
        out.put("npy", "u8-3", &v);
        let mut v = Vec::new();
        write_array::<_, f32>(&mut v, &[0], &[]).expect("npy");
        out.put("npy", "empty", &v);
        let mut w = livehps::body::npz::NpzWriter::new(std::io::Cursor::new(Vec::new()));
        w.add("kintree_table", &[2, 3], &[0i64, 0, 1, -1, 1, 2])
            .expect("npz");
        w.add("v_template", &[2, 3], &[0.0f32, 1., 2., 3., 4., 5.])
            .expect("npz");
        let z = w.finish().expect("npz").into_inner();
        out.put("npz", "small-deflated", &z);
    }

    for (t, n) in &out.written {
        println!("{t}: {n} bytes");
    }
}

/// The records of a classic little-endian pcap.
fn parse_classic(b: &[u8]) -> Vec<Vec<u8>> {
    let mut at = 24;
    let mut out = Vec::new();
    while at + 16 <= b.len() {
        let len = u32::from_le_bytes(b[at + 8..at + 12].try_into().expect("4")) as usize;
        out.push(b[at + 16..at + 16 + len].to_vec());
        at += 16 + len;
    }
    out
}

/// A pcapng of `frames`: a section header, an interface (nanosecond resolution), an enhanced
/// packet block per frame but the last, which is a simple packet block.
fn pcapng(big: bool, frames: &[Vec<u8>]) -> Vec<u8> {
    let u16b = |v: u16| {
        if big {
            v.to_be_bytes()
        } else {
            v.to_le_bytes()
        }
    };
    let u32b = |v: u32| {
        if big {
            v.to_be_bytes()
        } else {
            v.to_le_bytes()
        }
    };
    let mut out = Vec::new();
    let mut block = |kind: u32, body: &[u8]| {
        let len = 12 + body.len().div_ceil(4) * 4;
        out.extend_from_slice(&u32b(kind));
        out.extend_from_slice(&u32b(len as u32));
        out.extend_from_slice(body);
        out.resize(out.len() + (len - 12 - body.len()), 0);
        out.extend_from_slice(&u32b(len as u32));
    };
    let mut shb = u32b(0x1a2b_3c4d).to_vec();
    shb.extend(u16b(1));
    shb.extend(u16b(0));
    shb.extend(u64::MAX.to_le_bytes());
    block(0x0a0d_0d0a, &shb);
    let mut idb = [u16b(1), u16b(0)].concat();
    idb.extend(u32b(262_144));
    idb.extend([u16b(9), u16b(1)].concat()); // if_tsresol
    idb.extend([9u8, 0, 0, 0]);
    idb.extend([0u8; 4]);
    block(1, &idb);
    for (i, f) in frames.iter().enumerate() {
        if i + 1 == frames.len() {
            let mut spb = u32b(f.len() as u32).to_vec();
            spb.extend_from_slice(f);
            block(3, &spb);
        } else {
            let ticks = 1_700_000_000_000_000_000u64 + i as u64 * 1000;
            let mut epb = u32b(0).to_vec();
            epb.extend(u32b((ticks >> 32) as u32));
            epb.extend(u32b(ticks as u32));
            epb.extend(u32b(f.len() as u32));
            epb.extend(u32b(f.len() as u32));
            epb.extend_from_slice(f);
            epb.resize(epb.len().div_ceil(4) * 4, 0);
            epb.extend([0u8; 4]);
            block(6, &epb);
        }
    }
    out
}
