//! Decoding under the conditions real deployments meet: wrapped column windows, frame id
//! wrap-around, lost and late packets, corrupted packets, truncated captures, foreign traffic
//! on the sensor's port, and two sensors sharing one port. Captures are built from synthetic
//! packets (emitted by the same `Repr`s the decoder parses) and written as real pcap files
//! with IPv4 fragmentation.

use livehps::capture::DatagramSource;
use livehps::capture::pcap::PcapReader;
use livehps::capture::pcap_write::{PcapWriter, WriterOptions};
use livehps::ouster::decoder::{DecodeOptions, DecodeStats};
use livehps::ouster::emit::PacketEmitter;
use livehps::ouster::metadata::{SensorInfo, synthetic_sensor};
use livehps::ouster::packet::{LidarProfile, PixelRepr};
use livehps::ouster::sensors::{SensorEvent, SensorSet};
use std::io::Cursor;
use std::net::SocketAddr;

const SENSOR_A: &str = "10.5.5.87:7502";
const SENSOR_B: &str = "10.5.5.88:7502";
const HOST: &str = "10.5.5.1:7502";

fn sensor(profile: LidarProfile) -> SensorInfo {
    synthetic_sensor("OS-1-32", 32, "512x10", profile).unwrap()
}

/// A pixel value that encodes where it is, so misplaced columns show.
fn pixel(frame: u32, m: usize, beam: usize) -> PixelRepr {
    let r = 1000 + ((frame as usize * 7 + m * 3 + beam * 11) % 20000) as u32;
    PixelRepr {
        range: r & !7, // 8 mm steps survive the low-data-rate profiles too
        range2: (r + 800) & !7,
        signal: 100 + beam as u32,
        signal2: 50,
        reflectivity: (m % 200) as u32,
        reflectivity2: 3,
        near_ir: (beam as u32 * 16) & 0xff0,
    }
}

/// Emits `frames` as packets: (frame id, packets).
fn emit_frames(info: &SensorInfo, frame_ids: &[u32]) -> Vec<(u32, Vec<Vec<u8>>)> {
    let mut em = PacketEmitter::new(info);
    frame_ids
        .iter()
        .map(|&f| {
            let mut pkts = Vec::new();
            em.emit_frame(
                f,
                |m| 1_000_000 + m as u64 * 100,
                |m, b| pixel(f, m, b),
                |p| pkts.push(p.to_vec()),
            );
            (f, pkts)
        })
        .collect()
}

struct Capture {
    bytes: Vec<u8>,
}

impl Capture {
    fn new(datagrams: &[(&str, &str, Vec<u8>)]) -> Capture {
        let mut w = PcapWriter::new("test.pcap", Vec::new(), WriterOptions::default()).unwrap();
        for (i, (src, dst, payload)) in datagrams.iter().enumerate() {
            let src: SocketAddr = src.parse().unwrap();
            let dst: SocketAddr = dst.parse().unwrap();
            w.write_udp(
                1_700_000_000_000_000_000 + i as u64 * 50_000,
                src,
                dst,
                payload,
            )
            .unwrap();
        }
        Capture {
            bytes: w.finish().unwrap(),
        }
    }
}

struct Decoded {
    scans: Vec<Vec<(u32, bool, usize, Vec<u32>)>>,
    stats: Vec<DecodeStats>,
    truncated: u64,
    foreign: u64,
}

fn decode(bytes: &[u8], infos: Vec<SensorInfo>) -> Decoded {
    let n = infos.len();
    let mut set = SensorSet::new(infos, DecodeOptions::default()).unwrap();
    let mut reader = PcapReader::from_reader("test.pcap", Cursor::new(bytes.to_vec())).unwrap();
    let mut scans = vec![Vec::new(); n];
    set.run_to_end(&mut reader, |i, ev| {
        if let SensorEvent::Scan(s) = ev {
            scans[i].push((s.frame_id, s.complete, s.valid_columns, s.range.to_vec()));
        }
    })
    .unwrap();
    Decoded {
        stats: (0..n).map(|i| set.stats(i)).collect(),
        scans,
        truncated: reader.stats().truncated,
        foreign: set.route_stats().foreign,
    }
}

fn expected_range(info: &SensorInfo, frame: u32) -> Vec<u32> {
    let (w, h) = (info.columns_per_frame, info.pixels_per_column);
    let profile = info.profile;
    let mut out = vec![0u32; w * h];
    for m in 0..w {
        if !info.in_window(m) {
            continue;
        }
        for b in 0..h {
            let mut px = vec![0u8; profile.pixel_size()];
            pixel(frame, m, b).emit(profile, &mut px);
            out[b * w + m] = PixelRepr::parse(profile, &px).range;
        }
    }
    out
}

fn lidar_datagrams<'a>(
    src: &'a str,
    frames: &[(u32, Vec<Vec<u8>>)],
) -> Vec<(&'a str, &'a str, Vec<u8>)> {
    frames
        .iter()
        .flat_map(|(_, p)| p.iter().map(move |b| (src, HOST, b.clone())))
        .collect()
}

#[test]
fn every_profile_round_trips_through_a_fragmented_pcap() {
    for profile in LidarProfile::ALL {
        let info = sensor(profile);
        let frames = emit_frames(&info, &[10, 11, 12]);
        let cap = Capture::new(&lidar_datagrams(SENSOR_A, &frames));
        let d = decode(&cap.bytes, vec![info.clone()]);
        assert_eq!(d.scans[0].len(), 3, "{profile:?}: {:?}", d.stats[0]);
        for (k, (fid, complete, cols, range)) in d.scans[0].iter().enumerate() {
            assert_eq!(*fid, 10 + k as u32);
            assert!(complete, "{profile:?} frame {fid}");
            assert_eq!(*cols, 512);
            assert_eq!(
                range,
                &expected_range(&info, *fid),
                "{profile:?} frame {fid}"
            );
        }
        assert_eq!(d.stats[0].dropped(), 0);
    }
}

#[test]
fn wrapped_column_window_gives_complete_scans_of_the_window() {
    let mut info = sensor(LidarProfile::RNG15_RFL8_NIR8);
    info.column_window = (370, 85); // wraps through measurement id 0
    let frames = emit_frames(&info, &[5, 6]);
    // The sensor sends only the 16-column blocks that overlap the window.
    assert_eq!(frames[0].1.len(), 15);
    let cap = Capture::new(&lidar_datagrams(SENSOR_A, &frames));
    let d = decode(&cap.bytes, vec![info.clone()]);
    assert_eq!(d.scans[0].len(), 2);
    for (fid, complete, cols, range) in &d.scans[0] {
        assert!(complete);
        assert_eq!(*cols, 512 - 370 + 85 + 1);
        assert_eq!(range, &expected_range(&info, *fid));
        // Outside the window nothing was measured.
        assert!((86..370).all(|m| range[m] == 0));
    }
    assert_eq!(d.stats[0].assembly.scans_partial, 0);
}

#[test]
fn frame_id_wraps_without_losing_or_reordering_scans() {
    let info = sensor(LidarProfile::RNG19_RFL8_SIG16_NIR16);
    let ids = [65533, 65534, 65535, 0, 1, 2];
    let frames = emit_frames(&info, &ids);
    let d = decode(
        &Capture::new(&lidar_datagrams(SENSOR_A, &frames)).bytes,
        vec![info],
    );
    let got: Vec<u32> = d.scans[0].iter().map(|s| s.0).collect();
    assert_eq!(got, ids);
    assert!(d.scans[0].iter().all(|s| s.1));
    assert_eq!(d.stats[0].assembly.late_packets, 0);
}

#[test]
fn fusa_frame_id_is_32_bits_and_wraps_at_u32() {
    let info = sensor(LidarProfile::FUSA_RNG15_RFL8_NIR8_DUAL);
    let ids = [u32::MAX - 1, u32::MAX, 0, 1];
    let frames = emit_frames(&info, &ids);
    let d = decode(
        &Capture::new(&lidar_datagrams(SENSOR_A, &frames)).bytes,
        vec![info.clone()],
    );
    let got: Vec<u32> = d.scans[0].iter().map(|s| s.0).collect();
    assert_eq!(got, ids);
    assert_eq!(d.scans[0][1].3, expected_range(&info, u32::MAX));
}

#[test]
fn a_restarted_frame_counter_is_followed_not_dropped() {
    let info = sensor(LidarProfile::RNG19_RFL8_SIG16_NIR16);
    // The sensor reboots: frame ids jump back from 5000 to 0.
    let ids = [4998, 4999, 5000, 0, 1];
    let frames = emit_frames(&info, &ids);
    let d = decode(
        &Capture::new(&lidar_datagrams(SENSOR_A, &frames)).bytes,
        vec![info],
    );
    assert_eq!(d.scans[0].iter().map(|s| s.0).collect::<Vec<_>>(), ids);
    assert!(d.scans[0].iter().all(|s| s.1));
    assert_eq!(d.stats[0].assembly.late_packets, 0);
}

#[test]
fn dropped_packets_give_partial_scans_with_their_column_count() {
    let info = sensor(LidarProfile::RNG19_RFL8_SIG16_NIR16);
    let mut frames = emit_frames(&info, &[1, 2, 3]);
    // Lose the last packet of frame 1 (16 columns) and three packets of frame 2.
    frames[0].1.pop();
    frames[1].1.remove(3);
    frames[1].1.remove(7);
    frames[1].1.remove(0);
    let d = decode(
        &Capture::new(&lidar_datagrams(SENSOR_A, &frames)).bytes,
        vec![info.clone()],
    );
    let s = &d.scans[0];
    assert_eq!(s.len(), 3);
    assert_eq!((s[0].0, s[0].1, s[0].2), (1, false, 512 - 16));
    assert_eq!((s[1].0, s[1].1, s[1].2), (2, false, 512 - 48));
    assert_eq!((s[2].0, s[2].1, s[2].2), (3, true, 512));
    assert_eq!(d.stats[0].assembly.scans_partial, 2);
    // What did arrive is in the right place; missing columns are empty.
    let want = expected_range(&info, 1);
    for m in 0..512 {
        for b in 0..32 {
            let i = b * 512 + m;
            let expect = if m >= 512 - 16 { 0 } else { want[i] };
            assert_eq!(s[0].3[i], expect, "column {m} beam {b}");
        }
    }
}

#[test]
fn late_and_duplicate_packets_are_counted_not_misfiled() {
    let info = sensor(LidarProfile::RNG19_RFL8_SIG16_NIR16);
    let frames = emit_frames(&info, &[7, 8]);
    let mut dg = lidar_datagrams(SENSOR_A, &frames);
    // A packet of frame 7 arrives after frame 8 began; a packet of frame 8 arrives twice.
    let late = dg.remove(5);
    dg.insert(40, late);
    let dup = dg[45].clone();
    dg.insert(46, dup);
    let d = decode(&Capture::new(&dg).bytes, vec![info.clone()]);
    assert_eq!(d.scans[0].len(), 2);
    assert_eq!((d.scans[0][0].1, d.scans[0][0].2), (false, 512 - 16));
    assert!(d.scans[0][1].1, "frame 8 must be complete");
    assert_eq!(d.scans[0][1].3, expected_range(&info, 8));
    assert_eq!(d.stats[0].assembly.late_packets, 1);
    assert_eq!(d.stats[0].assembly.duplicate_columns, 16);
}

#[test]
fn a_corrupted_packet_fails_its_crc_and_only_it_is_lost() {
    let info = sensor(LidarProfile::RNG19_RFL8_SIG16_NIR16);
    assert_eq!(info.crc_mode(), livehps::ouster::packet::CrcMode::Checked);
    let mut frames = emit_frames(&info, &[3]);
    frames[0].1[4][500] ^= 0x04; // one bit in a pixel
    let d = decode(
        &Capture::new(&lidar_datagrams(SENSOR_A, &frames)).bytes,
        vec![info],
    );
    assert_eq!(d.stats[0].bad_crc, 1);
    assert_eq!((d.scans[0][0].1, d.scans[0][0].2), (false, 512 - 16));
}

#[test]
fn foreign_traffic_on_the_port_is_counted_by_reason() {
    let info = sensor(LidarProfile::RNG19_RFL8_SIG16_NIR16);
    let frames = emit_frames(&info, &[1, 2]);
    let mut dg = lidar_datagrams(SENSOR_A, &frames);
    let mut other = info.clone();
    other.prod_sn = 123_456_789;
    let foreign_sensor = emit_frames(&other, &[1]);
    // Junk of a wrong size, a DNS-sized datagram, a packet of another sensor (same port,
    // same source: e.g. a replayed capture), an IMU-type packet of lidar size, and traffic
    // to a port nobody listens on.
    dg.insert(3, (SENSOR_A, HOST, vec![0xab; 100]));
    dg.insert(9, (SENSOR_A, HOST, vec![0; 0]));
    dg.insert(12, (SENSOR_A, HOST, foreign_sensor[0].1[0].clone()));
    let mut imu_typed = frames[0].1[0].clone();
    imu_typed[0] = 2;
    dg.insert(20, (SENSOR_A, HOST, imu_typed));
    dg.insert(30, ("10.9.9.9:5353", "10.5.5.1:5353", vec![1, 2, 3]));
    let d = decode(&Capture::new(&dg).bytes, vec![info.clone()]);
    let s = &d.stats[0];
    assert_eq!(s.wrong_size, 2);
    assert_eq!(s.serial_mismatch, 1);
    assert_eq!(s.unknown_packet_type, 1);
    assert_eq!(d.foreign, 1);
    assert_eq!(d.scans[0].len(), 2);
    assert!(
        d.scans[0].iter().all(|s| s.1),
        "the sensor's own scans are untouched"
    );
    assert_eq!(d.scans[0][1].3, expected_range(&info, 2));
}

#[test]
fn two_sensors_on_one_port_are_told_apart() {
    let a = sensor(LidarProfile::RNG19_RFL8_SIG16_NIR16);
    let mut b = sensor(LidarProfile::RNG19_RFL8_SIG16_NIR16);
    b.prod_sn = 992_000_000_777;
    b.init_id = 0x12_3456;
    let fa = emit_frames(&a, &[100, 101]);
    let fb = emit_frames(&b, &[9, 10]);
    // Interleave the two streams packet by packet, as a switch would.
    let da = lidar_datagrams(SENSOR_A, &fa);
    let db = lidar_datagrams(SENSOR_B, &fb);
    let mut dg = Vec::new();
    for (x, y) in da.into_iter().zip(db) {
        dg.push(y);
        dg.push(x);
    }
    let d = decode(&Capture::new(&dg).bytes, vec![a.clone(), b.clone()]);
    assert_eq!(
        d.scans[0].iter().map(|s| s.0).collect::<Vec<_>>(),
        vec![100, 101]
    );
    assert_eq!(
        d.scans[1].iter().map(|s| s.0).collect::<Vec<_>>(),
        vec![9, 10]
    );
    assert!(d.scans.iter().flatten().all(|s| s.1));
    assert_eq!(d.scans[0][1].3, expected_range(&a, 101));
    assert_eq!(d.scans[1][0].3, expected_range(&b, 9));
    assert_eq!(d.stats[0].dropped() + d.stats[1].dropped(), 0);
}

#[test]
fn a_truncated_capture_keeps_everything_before_the_cut() {
    let info = sensor(LidarProfile::RNG19_RFL8_SIG16_NIR16);
    let frames = emit_frames(&info, &[1, 2, 3]);
    let cap = Capture::new(&lidar_datagrams(SENSOR_A, &frames));
    let full = decode(&cap.bytes, vec![info.clone()]);
    assert_eq!(full.scans[0].len(), 3);
    // Cut inside the last fragment of frame 3's 10th packet, and at many other places.
    for cut in (cap.bytes.len() / 2..cap.bytes.len()).step_by(7919) {
        let d = decode(&cap.bytes[..cut], vec![info.clone()]);
        assert!(d.truncated <= 1);
        let n = d.scans[0].len();
        assert!((2..=3).contains(&n), "cut at {cut}: {n} scans");
        assert!(d.scans[0][0].1 && d.scans[0][0].3 == full.scans[0][0].3);
    }
}
