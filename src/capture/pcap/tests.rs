use std::collections::BTreeMap;
use std::net::{IpAddr, Ipv4Addr, SocketAddr};
use std::path::PathBuf;

use super::*;
use crate::capture::pcap_write::{FrameBuilder, PcapWriter, TsResolution, WriterOptions};

#[derive(Debug, Clone, PartialEq, Eq)]
struct Owned {
    ts: u64,
    src: SocketAddr,
    dst: SocketAddr,
    payload: Vec<u8>,
}

fn addr(s: &str) -> SocketAddr {
    s.parse().unwrap()
}

fn pattern(n: usize, seed: u8) -> Vec<u8> {
    (0..n)
        .map(|i| {
            (i as u8)
                .wrapping_mul(13)
                .wrapping_add(seed)
                .rotate_left(i as u32 % 7)
        })
        .collect()
}

/// Writes `n` UDP datagrams, datagram `k` at time `k`: `pattern(first + k * step, k)`.
fn write_patterns(w: &mut PcapWriter<Vec<u8>>, n: u8, first: usize, step: usize) {
    for k in 0..n {
        w.write_udp(
            u64::from(k),
            addr("192.0.2.10:7502"),
            addr("192.0.2.1:7502"),
            &pattern(first + usize::from(k) * step, k),
        )
        .unwrap();
    }
}

/// Reads everything; the error, if any, is what stopped it.
fn drain<R: Read>(r: &mut PcapReader<R>) -> (Vec<Owned>, Option<CaptureError>) {
    let mut out = Vec::new();
    loop {
        match r.next() {
            Ok(Next::Datagram(d)) => out.push(Owned {
                ts: d.timestamp_ns,
                src: d.src,
                dst: d.dst,
                payload: d.payload.to_vec(),
            }),
            Ok(Next::End) => return (out, None),
            Ok(Next::Idle) => panic!("a file source never idles"),
            Err(e) => return (out, Some(e)),
        }
    }
}

fn read_bytes(bytes: &[u8]) -> (Vec<Owned>, SourceStats, Option<CaptureError>) {
    read_with(bytes, PcapOptions::default())
}

/// Reads `bytes` as a stream, and as a file (memory-mapped, where it is not empty), and
/// checks that both readings agree: the same datagrams, counters and error, at the same
/// byte offset. Returns the stream's.
fn read_with(bytes: &[u8], o: PcapOptions) -> (Vec<Owned>, SourceStats, Option<CaptureError>) {
    let stream = match PcapReader::from_reader_with("test.pcap", bytes, o) {
        Ok(mut r) => {
            let (d, e) = drain(&mut r);
            (d, *r.stats(), e)
        }
        Err(e) => (Vec::new(), SourceStats::default(), Some(e)),
    };
    let file = temp_file("read-with.pcap", bytes);
    let mapped = match PcapReader::open_with(&file, o) {
        Ok(mut r) => {
            let (d, e) = drain(&mut r);
            (d, *r.stats(), e)
        }
        Err(e) => (Vec::new(), SourceStats::default(), Some(e)),
    };
    let name = file.display().to_string();
    std::fs::remove_file(&file).unwrap();
    assert_eq!(mapped.0, stream.0, "mapped and streamed datagrams");
    assert_eq!(mapped.1, stream.1, "mapped and streamed counters");
    let msg = |e: &Option<CaptureError>| e.as_ref().map(|e| e.to_string());
    assert_eq!(
        msg(&mapped.2).map(|m| m.replace(&name, "test.pcap")),
        msg(&stream.2),
        "mapped and streamed errors"
    );
    stream
}

/// Writes a file of this test process's own in the temporary directory (tests run in
/// parallel threads: the thread id keeps their files apart). The caller removes it.
fn temp_file(name: &str, bytes: &[u8]) -> PathBuf {
    let thread = format!("{:?}", std::thread::current().id()).replace(['(', ')'], "");
    let path = std::env::temp_dir().join(format!(
        "livehps-pcap-{}-{thread}-{name}",
        std::process::id()
    ));
    std::fs::write(&path, bytes).unwrap();
    path
}

#[test]
fn a_file_is_mapped_and_a_pipe_is_read() {
    let mut w = writer(TsResolution::Nano);
    write_patterns(&mut w, 5, 100, 3000);
    let bytes = w.finish().unwrap();
    let file = temp_file("mapped.pcap", &bytes);
    let r = PcapReader::open(&file).unwrap();
    assert!(r.input.is_mapped(), "a regular file is mapped");
    std::fs::remove_file(&file).unwrap();
    // A pipe cannot be mapped: read through the buffer, to the same datagrams.
    let (rd, mut wr) = std::io::pipe().unwrap();
    let writer = std::thread::spawn(move || std::io::Write::write_all(&mut wr, &bytes));
    let path = format!("/proc/self/fd/{}", std::os::fd::AsRawFd::as_raw_fd(&rd));
    let mut r = PcapReader::open(&path).unwrap();
    assert!(!r.input.is_mapped(), "a pipe is read");
    let (got, e) = drain(&mut r);
    writer.join().unwrap().unwrap();
    assert!(e.is_none(), "{e:?}");
    assert_eq!(got.len(), 5);
    for (k, d) in got.iter().enumerate() {
        assert_eq!(d.payload, pattern(100 + k * 3000, k as u8));
    }
}

#[test]
fn a_mapped_file_that_grows_is_read_on_past_the_mapping() {
    let mut w = writer(TsResolution::Nano);
    let mut fb = builder();
    let (src, dst) = (addr("192.0.2.10:7502"), addr("192.0.2.1:7502"));
    let payloads: Vec<Vec<u8>> = (0..6u8)
        .map(|k| pattern(2900 + usize::from(k), k))
        .collect();
    for p in &payloads {
        for f in frames(&mut fb, src, dst, p) {
            w.write_frame(7, &f).unwrap();
        }
    }
    let bytes = w.finish().unwrap();
    let ends = record_ends(&bytes);
    // Mapped with one datagram and a fragment of the next (cut inside a record), then
    // the rest appended before the reader gets there.
    for cut in [ends[3], ends[3] + 7, ends[4] - 1] {
        let file = temp_file("grows.pcap", &bytes[..cut]);
        let mut r = PcapReader::open(&file).unwrap();
        assert!(r.input.is_mapped());
        let mut f = std::fs::OpenOptions::new()
            .append(true)
            .open(&file)
            .unwrap();
        std::io::Write::write_all(&mut f, &bytes[cut..]).unwrap();
        let (got, e) = drain(&mut r);
        std::fs::remove_file(&file).unwrap();
        assert!(e.is_none(), "cut {cut}: {e:?}");
        let got: Vec<Vec<u8>> = got.into_iter().map(|d| d.payload).collect();
        assert_eq!(got, payloads, "cut {cut}");
        assert_eq!(r.stats().truncated, 0);
    }
}

fn writer(resolution: TsResolution) -> PcapWriter<Vec<u8>> {
    PcapWriter::new(
        "mem",
        Vec::new(),
        WriterOptions {
            resolution,
            ..Default::default()
        },
    )
    .unwrap()
}

/// The Ethernet frames of one datagram, as the writer would emit them.
fn frames(b: &mut FrameBuilder, src: SocketAddr, dst: SocketAddr, payload: &[u8]) -> Vec<Vec<u8>> {
    let mut v = Vec::new();
    b.frames(src, dst, payload, |f| {
        v.push(f.to_vec());
        Ok(())
    })
    .unwrap();
    v
}

fn builder() -> FrameBuilder {
    FrameBuilder::new(WriterOptions::default()).unwrap()
}

/// A classic pcap of any link type, in either byte order and resolution.
fn classic(linktype: u32, big: bool, nanos: bool, records: &[(u64, Vec<u8>)]) -> Vec<u8> {
    let w32 = |v: u32| {
        if big {
            v.to_be_bytes()
        } else {
            v.to_le_bytes()
        }
    };
    let w16 = |v: u16| {
        if big {
            v.to_be_bytes()
        } else {
            v.to_le_bytes()
        }
    };
    let mut f = Vec::new();
    f.extend_from_slice(&w32(if nanos { 0xa1b2_3c4d } else { 0xa1b2_c3d4 }));
    f.extend_from_slice(&w16(2));
    f.extend_from_slice(&w16(4));
    f.extend_from_slice(&[0; 8]);
    f.extend_from_slice(&w32(65535));
    f.extend_from_slice(&w32(linktype));
    for (ts, frame) in records {
        let frac = if nanos {
            ts % 1_000_000_000
        } else {
            ts % 1_000_000_000 / 1000
        };
        f.extend_from_slice(&w32((ts / 1_000_000_000) as u32));
        f.extend_from_slice(&w32(frac as u32));
        f.extend_from_slice(&w32(frame.len() as u32));
        f.extend_from_slice(&w32(frame.len() as u32));
        f.extend_from_slice(frame);
    }
    f
}

/// Offsets at which each record ends, for a classic pcap.
fn record_ends(file: &[u8]) -> Vec<usize> {
    let mut ends = Vec::new();
    let mut at = 24;
    while at + 16 <= file.len() {
        at += 16 + u32::from_le_bytes(file[at + 8..at + 12].try_into().unwrap()) as usize;
        ends.push(at);
    }
    ends
}

// ---------------------------------------------------------------------------------------
// Real captures from the Ouster SDK's test data.

/// (UDP destination port, datagrams, payload bytes of each).
type PortCounts = &'static [(u16, usize, usize)];

/// Per capture: records, then the datagrams per port.
/// Counted independently with a Python script using only `struct`: it walks the pcap
/// records, the Ethernet header (following 0x8100 tags) and the IPv4 header (IHL), and
/// counts UDP datagrams by destination port, checking incl == orig length and that no
/// fragments (MF or offset) occur. All records are IPv4 UDP from 127.0.0.1 and none is
/// fragmented (the SDK wrote them from loopback).
#[rustfmt::skip]
const OUSTER_CAPTURES: &[(&str, u64, PortCounts)] = &[
    ("OS-0-32-U1_v2.2.0_1024x10-single-packet.pcap", 1, &[(7502, 1, 8448)]),
    ("OS-0-32-U1_v2.2.0_1024x10.pcap", 74, &[(7502, 64, 8448), (7503, 10, 48)]),
    ("OS-1-128_767798045_1024x10_20230712_120049.pcap", 10, &[(7502, 8, 16640), (7503, 2, 48)]),
    ("OS-1-128_v2.3.0_1024x10_lb_n3.pcap", 222, &[(7502, 192, 8448), (7503, 30, 48)]),
    ("OS-1-32-G_v2.1.1_1024x10.pcap", 64, &[(7502, 64, 6464)]),
    ("OS-1-64_1024x10_fw20.pcap", 75, &[(7502, 64, 12608), (7503, 11, 48)]),
    ("OS-2-128-U1_v2.3.0_1024x10.pcap", 74, &[(7502, 64, 24832), (7503, 10, 48)]),
    ("crc_test.pcap", 44, &[(7502, 34, 8448), (7503, 10, 48)]),
    ("imu_zm_no_lidar.pcap", 9, &[(7513, 8, 452), (7514, 1, 680)]),
    ("shot_limiting_test.pcap", 1, &[(7702, 1, 24832)]),
    ("windowed_frame1.pcap", 27, &[(53750, 17, 8448), (7503, 10, 48)]),
    ("windowed_frame2.pcap", 25, &[(53750, 15, 8448), (7503, 10, 48)]),
];

fn shared_captures() -> Option<PathBuf> {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/captures/ouster-sdk");
    if dir.is_dir() {
        Some(dir)
    } else {
        eprintln!("skipping: {} not found", dir.display());
        None
    }
}

#[test]
fn ouster_sdk_captures_read_to_the_end_with_the_expected_datagrams_per_port() {
    let Some(dir) = shared_captures() else { return };
    for &(file, records, ports) in OUSTER_CAPTURES {
        let mut r = PcapReader::open(dir.join(file)).unwrap_or_else(|e| panic!("{e}"));
        let mut per_port: BTreeMap<u16, (usize, usize)> = BTreeMap::new();
        let mut last_ts = 0;
        loop {
            match r.next() {
                Ok(Next::Datagram(d)) => {
                    let e = per_port.entry(d.dst.port()).or_insert((0, d.payload.len()));
                    e.0 += 1;
                    assert_eq!(
                        e.1,
                        d.payload.len(),
                        "{file}: payload sizes on port {} vary",
                        d.dst.port()
                    );
                    assert_eq!(d.src.ip(), IpAddr::V4(Ipv4Addr::LOCALHOST), "{file}");
                    // 2018..2040: catches a wrong timestamp unit.
                    assert!(
                        (1_514_764_800_000_000_000..2_208_988_800_000_000_000)
                            .contains(&d.timestamp_ns),
                        "{file}"
                    );
                    last_ts = d.timestamp_ns;
                }
                Ok(Next::End) => break,
                other => panic!("{file}: {other:?}"),
            }
        }
        assert!(last_ts > 0);
        let s = r.stats();
        let want: BTreeMap<u16, (usize, usize)> =
            ports.iter().map(|&(p, n, len)| (p, (n, len))).collect();
        assert_eq!(per_port, want, "{file}");
        let total: usize = ports.iter().map(|p| p.1).sum();
        assert_eq!((s.frames, s.datagrams), (records, total as u64), "{file}");
        assert_eq!(
            (s.malformed, s.truncated, s.non_udp, s.fragments_dropped),
            (0, 0, 0, 0),
            "{file}: {s:?}"
        );
    }
}

#[test]
fn microsecond_timestamps_of_a_real_capture_are_exact() {
    let Some(dir) = shared_captures() else { return };
    // The first record header of OS-1-32-G_v2.1.1_1024x10.pcap, read with xxd: ts_sec and
    // ts_usec; the reader must give sec * 1e9 + usec * 1e3.
    let bytes = std::fs::read(dir.join("OS-1-32-G_v2.1.1_1024x10.pcap")).unwrap();
    let sec = u64::from(u32::from_le_bytes(bytes[24..28].try_into().unwrap()));
    let usec = u64::from(u32::from_le_bytes(bytes[28..32].try_into().unwrap()));
    let (d, _, e) = read_bytes(&bytes);
    assert!(e.is_none());
    assert_eq!(d[0].ts, sec * 1_000_000_000 + usec * 1000);
}

// ---------------------------------------------------------------------------------------
// Round trips through the writer.

const SIZES: [usize; 6] = [0, 1, 1472, 1473, 24896, 65507];

#[test]
fn write_then_read_round_trips_fragmented_datagrams_exactly() {
    for resolution in [TsResolution::Nano, TsResolution::Micro] {
        let mut w = writer(resolution);
        let mut sent = Vec::new();
        for (k, &n) in SIZES.iter().enumerate() {
            // Micro files keep only whole microseconds.
            let sub = if resolution == TsResolution::Nano {
                123_456_789
            } else {
                123_456_000
            };
            let ts = 1_700_000_000_000_000_000 + k as u64 * 1_000_000_000 + sub;
            let (src, dst) = (
                addr(&format!("192.0.2.{}:{}", 10 + k, 7502 + k)),
                addr("192.0.2.1:7502"),
            );
            let payload = pattern(n, k as u8);
            w.write_udp(ts, src, dst, &payload).unwrap();
            sent.push(Owned {
                ts,
                src,
                dst,
                payload,
            });
        }
        let v6 = Owned {
            ts: 1_800_000_000_000_000_001,
            src: addr("[fd00::10]:7503"),
            dst: addr("[fd00::1]:7503"),
            payload: pattern(3000, 9),
        };
        let v6 = Owned {
            ts: if resolution == TsResolution::Nano {
                v6.ts
            } else {
                v6.ts - 1
            },
            ..v6
        };
        w.write_udp(v6.ts, v6.src, v6.dst, &v6.payload).unwrap();
        sent.push(v6);
        // 1 + 1 + 1 + 2 + 17 + 45 IPv4 frames (1480 data bytes each at MTU 1500), 1 IPv6.
        assert_eq!(w.frames_written(), 68);
        let bytes = w.finish().unwrap();
        let (got, s, e) = read_bytes(&bytes);
        assert!(e.is_none(), "{e:?}");
        assert_eq!(got, sent);
        assert_eq!(
            s,
            SourceStats {
                frames: 68,
                datagrams: 7,
                ..Default::default()
            }
        );
    }
}

#[test]
fn fragments_of_two_sensors_with_the_same_ident_interleave_cleanly() {
    let (a, b) = (pattern(24896, 1), pattern(24896, 2));
    let mut fa = builder();
    let mut fb = builder();
    let ra = frames(&mut fa, addr("192.0.2.10:7502"), addr("192.0.2.1:7502"), &a);
    let rb = frames(&mut fb, addr("192.0.2.11:7502"), addr("192.0.2.1:7502"), &b);
    let mut w = writer(TsResolution::Nano);
    for (x, y) in ra.iter().zip(&rb) {
        w.write_frame(5, x).unwrap();
        w.write_frame(5, y).unwrap();
    }
    let (got, s, _) = read_bytes(&w.finish().unwrap());
    assert_eq!(got.len(), 2);
    assert_eq!(
        (&got[0].payload, got[0].src.ip()),
        (&a, "192.0.2.10".parse::<IpAddr>().unwrap())
    );
    assert_eq!(&got[1].payload, &b);
    assert_eq!(s.fragments_dropped, 0);
}

#[test]
fn out_of_order_and_duplicated_fragments_reassemble() {
    let a = pattern(24896, 3);
    let b = pattern(9000, 4);
    let mut fb = builder();
    let fa = frames(&mut fb, addr("192.0.2.10:7502"), addr("192.0.2.1:7502"), &a);
    let fr = frames(&mut fb, addr("192.0.2.10:7503"), addr("192.0.2.1:7503"), &b);
    let mut w = writer(TsResolution::Nano);
    // A: last fragment first, then the rest backwards, with duplicates along the way.
    for (k, f) in fa.iter().enumerate().rev() {
        w.write_frame(100, f).unwrap();
        if k % 5 == 0 && k > 0 {
            w.write_frame(100, f).unwrap();
            w.write_frame(100, &fa[k + 1]).unwrap();
        }
    }
    // B: a fixed shuffle.
    for k in [3, 0, 6, 1, 5, 2, 4] {
        w.write_frame(200, &fr[k]).unwrap();
    }
    let (got, s, _) = read_bytes(&w.finish().unwrap());
    assert_eq!(
        got.iter().map(|d| (&d.payload, d.ts)).collect::<Vec<_>>(),
        vec![(&a, 100), (&b, 200)]
    );
    assert_eq!((s.fragments_dropped, s.malformed), (0, 0));
}

#[test]
fn a_datagram_missing_a_fragment_is_dropped_and_counted_and_the_rest_flow() {
    let mut fb = builder();
    let (src, dst) = (addr("192.0.2.10:7502"), addr("192.0.2.1:7502"));
    let before = frames(&mut fb, src, dst, &pattern(5000, 1));
    let broken = frames(&mut fb, src, dst, &pattern(24896, 2));
    let after = frames(&mut fb, src, dst, &pattern(24896, 3));
    let mut w = writer(TsResolution::Nano);
    for f in before.iter().chain(broken.iter().take(16)).chain(&after) {
        w.write_frame(1, f).unwrap();
    }
    let (got, s, _) = read_bytes(&w.finish().unwrap());
    assert_eq!(
        got.iter().map(|d| d.payload.clone()).collect::<Vec<_>>(),
        vec![pattern(5000, 1), pattern(24896, 3)]
    );
    assert_eq!(
        s.fragments_dropped, 16,
        "the 16 fragments that arrived, counted at the end"
    );
}

#[test]
fn more_incomplete_datagrams_than_slots_evict_the_oldest() {
    let mut fb = builder();
    let (src, dst) = (addr("192.0.2.10:7502"), addr("192.0.2.1:7502"));
    let mut w = writer(TsResolution::Nano);
    for k in 0..10 {
        let f = frames(&mut fb, src, dst, &pattern(3000, k));
        w.write_frame(1, &f[0]).unwrap();
        w.write_frame(1, &f[1]).unwrap();
    }
    let ok = frames(&mut fb, src, dst, &pattern(3000, 99));
    for f in &ok {
        w.write_frame(2, f).unwrap();
    }
    let bytes = w.finish().unwrap();
    let mut r = PcapReader::from_reader_with(
        "t",
        &bytes[..],
        PcapOptions {
            reassembly_slots: 8,
            ..Default::default()
        },
    )
    .unwrap();
    match r.next().unwrap() {
        Next::Datagram(d) => assert_eq!(d.payload, &pattern(3000, 99)[..]),
        other => panic!("{other:?}"),
    }
    // 10 incomplete datagrams in 8 slots: the 2 oldest evicted, then the complete one took
    // the slot of a third.
    assert_eq!(r.stats().fragments_dropped, 6);
    assert!(matches!(r.next().unwrap(), Next::End));
    assert_eq!(
        r.stats().fragments_dropped,
        20,
        "all of the 10 incomplete ones by the end"
    );
}

#[test]
fn an_incomplete_datagram_times_out_by_capture_time() {
    let mut fb = builder();
    let (src, dst) = (addr("192.0.2.10:7502"), addr("192.0.2.1:7502"));
    let stale = frames(&mut fb, src, dst, &pattern(3000, 1));
    let fresh = frames(&mut fb, src, dst, &pattern(3000, 2));
    let mut w = writer(TsResolution::Nano);
    w.write_frame(1_000_000_000, &stale[0]).unwrap();
    for f in &fresh {
        w.write_frame(32_000_000_000, f).unwrap();
    }
    let bytes = w.finish().unwrap();
    let mut r = PcapReader::from_reader("t", &bytes[..]).unwrap();
    assert!(matches!(r.next().unwrap(), Next::Datagram(_)));
    assert_eq!(
        r.stats().fragments_dropped,
        1,
        "expired 31 s later, before the end of the file"
    );
}

#[test]
fn conflicting_overlap_drops_only_that_datagram() {
    let mut fb = builder();
    let (src, dst) = (addr("192.0.2.10:7502"), addr("192.0.2.1:7502"));
    let bad = frames(&mut fb, src, dst, &pattern(3000, 1));
    let good = frames(&mut fb, src, dst, &pattern(3000, 2));
    let mut tampered = bad[1].clone();
    *tampered.last_mut().unwrap() ^= 0xff;
    let mut w = writer(TsResolution::Nano);
    for f in [&bad[0], &bad[1], &tampered, &bad[2]] {
        w.write_frame(1, f).unwrap();
    }
    for f in &good {
        w.write_frame(2, f).unwrap();
    }
    let (got, s, _) = read_bytes(&w.finish().unwrap());
    assert_eq!(got.len(), 1);
    assert_eq!(got[0].payload, pattern(3000, 2));
    // bad[0..2] and the tampered copy were dropped together; bad[2] then waited alone.
    assert_eq!(s.fragments_dropped, 4);
}

// ---------------------------------------------------------------------------------------
// Cut and corrupt files.

#[test]
fn a_file_cut_at_any_byte_keeps_earlier_datagrams_and_counts_the_cut_record() {
    let mut fb = builder();
    let (src, dst) = (addr("192.0.2.10:7502"), addr("192.0.2.1:7503"));
    let mut w = writer(TsResolution::Nano);
    // Records: [small], [frag, frag, frag], [small].
    let groups = [
        frames(&mut fb, src, dst, &pattern(100, 1)),
        frames(&mut fb, src, dst, &pattern(3000, 2)),
        frames(&mut fb, src, dst, &pattern(48, 3)),
    ];
    for g in &groups {
        for f in g {
            w.write_frame(7, f).unwrap();
        }
    }
    let bytes = w.finish().unwrap();
    let ends = record_ends(&bytes);
    assert_eq!(ends.len(), 5);
    let datagram_ends = [ends[0], ends[3], ends[4]];
    for cut in 0..=bytes.len() {
        let (got, s, e) = read_bytes(&bytes[..cut]);
        if cut < 24 {
            assert!(
                matches!(e, Some(CaptureError::Format { .. })),
                "cut {cut}: {e:?}"
            );
            continue;
        }
        assert!(e.is_none(), "cut {cut}: {e:?}");
        let whole_records = ends.iter().filter(|&&end| end <= cut).count();
        let expect = datagram_ends.iter().filter(|&&end| end <= cut).count();
        assert_eq!(got.len(), expect, "cut {cut}");
        for (d, g) in got
            .iter()
            .zip([pattern(100, 1), pattern(3000, 2), pattern(48, 3)])
        {
            assert_eq!(d.payload, g);
        }
        let on_boundary = cut == 24 || ends.contains(&cut);
        assert_eq!(s.truncated, u64::from(!on_boundary), "cut {cut}");
        assert_eq!(s.frames as usize, whole_records, "cut {cut}");
        // Fragments of the middle datagram that arrived without the rest are counted.
        let frags_in = ends[1..4].iter().filter(|&&end| end <= cut).count() as u64;
        assert_eq!(
            s.fragments_dropped,
            if frags_in == 3 { 0 } else { frags_in },
            "cut {cut}"
        );
    }
}

#[test]
fn a_garbage_record_length_stops_with_the_byte_offset() {
    let mut w = writer(TsResolution::Micro);
    w.write_udp(
        1_000,
        addr("192.0.2.10:7502"),
        addr("192.0.2.1:7502"),
        &[1, 2, 3],
    )
    .unwrap();
    w.write_udp(
        2_000,
        addr("192.0.2.10:7502"),
        addr("192.0.2.1:7502"),
        &[4, 5, 6],
    )
    .unwrap();
    let mut bytes = w.finish().unwrap();
    let second = record_ends(&bytes)[0];
    bytes[second + 8..second + 12].copy_from_slice(&0xffff_fff0u32.to_le_bytes());
    let mut r = PcapReader::from_reader("cut.pcap", &bytes[..]).unwrap();
    assert!(matches!(r.next().unwrap(), Next::Datagram(d) if d.payload == [1, 2, 3]));
    let e = r.next().unwrap_err();
    let msg = e.to_string();
    assert!(
        matches!(e, CaptureError::Corrupt { offset, .. } if offset == second as u64),
        "{msg}"
    );
    assert!(
        msg.starts_with("cut.pcap: ") && msg.contains(&format!("byte offset {second}")),
        "{msg}"
    );
    assert!(
        matches!(r.next().unwrap(), Next::End),
        "stays ended after the error"
    );
}

#[test]
fn randomly_corrupted_files_never_panic() {
    let mut w = writer(TsResolution::Nano);
    let mut fb = builder();
    write_patterns(&mut w, 6, 200, 700);
    for f in frames(
        &mut fb,
        addr("[fd00::1]:1"),
        addr("[fd00::2]:2"),
        &pattern(300, 7),
    ) {
        w.write_frame(9, &f).unwrap();
    }
    let clean = w.finish().unwrap();
    let ng = pcapng_sample(false);
    let mut seed = 0x2545_f491_4f6c_dd1du64;
    let mut rand = move || {
        seed ^= seed << 13;
        seed ^= seed >> 7;
        seed ^= seed << 17;
        seed
    };
    for base in [&clean, &ng] {
        for _ in 0..400 {
            let mut b = base.clone();
            for _ in 0..1 + rand() % 8 {
                let i = (rand() as usize) % b.len();
                b[i] = rand() as u8;
            }
            let cut = b.len() - (rand() as usize % 64).min(b.len());
            let (got, s, _) = read_bytes(&b[..cut]);
            assert!(got.len() as u64 == s.datagrams && s.datagrams <= s.frames);
        }
    }
}

#[test]
fn errors_name_the_file() {
    let dir = std::env::temp_dir().join(format!("livehps-pcap-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let missing = dir.join("missing.pcap");
    let e = PcapReader::open(&missing).err().unwrap().to_string();
    assert!(e.contains("missing.pcap"), "{e}");
    let junk = dir.join("junk.pcap");
    std::fs::write(&junk, b"{\"not\": \"a capture\"}").unwrap();
    let e = PcapReader::open(&junk).err().unwrap().to_string();
    assert!(e.contains("junk.pcap") && e.contains("magic"), "{e}");
    let odd = classic(147, false, false, &[]);
    let e = PcapReader::from_reader("odd.pcap", &odd[..])
        .err()
        .unwrap()
        .to_string();
    assert_eq!(e, "odd.pcap: unsupported link type 147");
    std::fs::remove_dir_all(&dir).unwrap();
}

// ---------------------------------------------------------------------------------------
// Link types, byte orders, what is not UDP.

fn v4_frame(payload: &[u8]) -> Vec<u8> {
    frames(
        &mut builder(),
        addr("192.0.2.10:7502"),
        addr("192.0.2.1:7502"),
        payload,
    )
    .remove(0)
}

fn v6_frame(payload: &[u8]) -> Vec<u8> {
    frames(
        &mut builder(),
        addr("[fd00::10]:7503"),
        addr("[fd00::1]:7503"),
        payload,
    )
    .remove(0)
}

#[test]
fn every_supported_link_type_in_both_byte_orders() {
    let eth4 = v4_frame(b"four");
    let eth6 = v6_frame(b"six");
    let (ip4, ip6) = (eth4[14..].to_vec(), eth6[14..].to_vec());
    let with = |head: &[u8], ip: &[u8]| [head, ip].concat();
    let mut sll = vec![0u8; 16];
    sll[14..16].copy_from_slice(&0x0800u16.to_be_bytes());
    let mut sll6 = sll.clone();
    sll6[14..16].copy_from_slice(&0x86ddu16.to_be_bytes());
    let mut sll2 = vec![0u8; 20];
    sll2[0..2].copy_from_slice(&0x0800u16.to_be_bytes());
    // 802.1Q inside 802.1ad (QinQ), as a mirror port on a provider switch adds them.
    let mut qinq = eth4[..12].to_vec();
    qinq.extend_from_slice(&[0x88, 0xa8, 0x00, 0x0a, 0x81, 0x00, 0x00, 0x14, 0x08, 0x00]);
    qinq.extend_from_slice(&ip4);
    let cases: Vec<(u32, Vec<Vec<u8>>)> = vec![
        (linktype::ETHERNET, vec![eth4.clone(), eth6.clone(), qinq]),
        (linktype::RAW, vec![ip4.clone(), ip6.clone()]),
        (linktype::IPV4, vec![ip4.clone()]),
        (linktype::IPV6, vec![ip6.clone()]),
        (
            linktype::LINUX_SLL,
            vec![with(&sll, &ip4), with(&sll6, &ip6)],
        ),
        (linktype::LINUX_SLL2, vec![with(&sll2, &ip4)]),
        (
            linktype::NULL,
            vec![
                with(&2u32.to_le_bytes(), &ip4),
                with(&30u32.to_be_bytes(), &ip6),
            ],
        ),
        (linktype::LOOP, vec![with(&2u32.to_be_bytes(), &ip4)]),
    ];
    for (lt, frames) in cases {
        for (big, nanos) in [(false, false), (true, false), (false, true), (true, true)] {
            let recs: Vec<_> = frames
                .iter()
                .map(|f| (1_600_000_000_123_456_789u64, f.clone()))
                .collect();
            let (got, s, e) = read_bytes(&classic(lt, big, nanos, &recs));
            assert!(e.is_none(), "linktype {lt}: {e:?}");
            assert_eq!(s.malformed, 0, "linktype {lt}");
            assert_eq!(got.len(), frames.len(), "linktype {lt} big {big}");
            for d in &got {
                let want_ts = if nanos {
                    1_600_000_000_123_456_789
                } else {
                    1_600_000_000_123_456_000
                };
                assert_eq!(d.ts, want_ts);
                match d.src {
                    SocketAddr::V4(_) => assert_eq!(
                        (d.payload.as_slice(), d.dst),
                        (&b"four"[..], addr("192.0.2.1:7502"))
                    ),
                    SocketAddr::V6(_) => assert_eq!(
                        (d.payload.as_slice(), d.dst),
                        (&b"six"[..], addr("[fd00::1]:7503"))
                    ),
                }
            }
        }
    }
}

#[test]
fn non_udp_and_malformed_frames_are_counted_and_skipped() {
    let good = v4_frame(b"ok");
    let mut arp = good.clone();
    arp[12..14].copy_from_slice(&0x0806u16.to_be_bytes());
    let mut llc = good.clone();
    llc[12..14].copy_from_slice(&100u16.to_be_bytes()); // an 802.3 length, not an ethertype
    let mut tcp = good.clone();
    tcp[14 + 9] = 6;
    let mut long_ip = good.clone();
    long_ip[16..18].copy_from_slice(&1000u16.to_be_bytes()); // total length past the frame
    let mut long_udp = good.clone();
    long_udp[14 + 20 + 4..14 + 20 + 6].copy_from_slice(&200u16.to_be_bytes());
    let mut bad_version = good.clone();
    bad_version[14] = 0x55;
    let runt = good[..10].to_vec();
    let recs: Vec<_> = [
        &good,
        &arp,
        &llc,
        &tcp,
        &long_ip,
        &long_udp,
        &bad_version,
        &runt,
        &good,
    ]
    .iter()
    .map(|f| (0u64, f.to_vec()))
    .collect();
    let (got, s, e) = read_bytes(&classic(linktype::ETHERNET, false, false, &recs));
    assert!(e.is_none());
    assert_eq!(got.len(), 2);
    assert_eq!(
        (s.frames, s.datagrams, s.non_udp, s.malformed),
        (9, 2, 3, 4)
    );
}

// ---------------------------------------------------------------------------------------
// pcapng, written by hand.

struct Ng {
    big: bool,
    out: Vec<u8>,
}

impl Ng {
    fn u16(&self, v: u16) -> [u8; 2] {
        if self.big {
            v.to_be_bytes()
        } else {
            v.to_le_bytes()
        }
    }
    fn u32(&self, v: u32) -> [u8; 4] {
        if self.big {
            v.to_be_bytes()
        } else {
            v.to_le_bytes()
        }
    }
    fn block(&mut self, kind: u32, body: &[u8]) {
        let len = 12 + body.len().div_ceil(4) * 4;
        let mut b = Vec::new();
        b.extend_from_slice(&self.u32(kind));
        b.extend_from_slice(&self.u32(len as u32));
        b.extend_from_slice(body);
        b.resize(len - 4, 0);
        b.extend_from_slice(&self.u32(len as u32));
        self.out.extend_from_slice(&b);
    }
    fn option(&self, code: u16, value: &[u8]) -> Vec<u8> {
        let mut o = [self.u16(code), self.u16(value.len() as u16)].concat();
        o.extend_from_slice(value);
        o.resize(4 + value.len().div_ceil(4) * 4, 0);
        o
    }
    fn shb(&mut self, big: bool) {
        self.big = big;
        let mut body = self.u32(0x1a2b_3c4d).to_vec();
        body.extend_from_slice(&self.u16(1));
        body.extend_from_slice(&self.u16(0));
        body.extend_from_slice(&u64::MAX.to_le_bytes()); // section length unknown (-1)
        let opt = self.option(4, b"livehps test"); // shb_userappl
        body.extend_from_slice(&opt);
        body.extend_from_slice(&[0; 4]); // opt_endofopt
        self.block(PCAPNG_SHB, &body);
    }
    fn idb(&mut self, linktype: u16, tsresol: Option<u8>, tsoffset: Option<i64>) {
        let mut body = [self.u16(linktype), self.u16(0)].concat();
        body.extend_from_slice(&self.u32(262_144));
        if let Some(r) = tsresol {
            body.extend(self.option(9, &[r]));
        }
        if let Some(o) = tsoffset {
            let v = if self.big {
                o.to_be_bytes()
            } else {
                o.to_le_bytes()
            };
            body.extend(self.option(14, &v));
        }
        body.extend_from_slice(&[0; 4]);
        self.block(BLOCK_IDB, &body);
    }
    fn epb(&mut self, iface: u32, ticks: u64, frame: &[u8]) {
        let mut body = self.u32(iface).to_vec();
        body.extend_from_slice(&self.u32((ticks >> 32) as u32));
        body.extend_from_slice(&self.u32(ticks as u32));
        body.extend_from_slice(&self.u32(frame.len() as u32));
        body.extend_from_slice(&self.u32(frame.len() as u32));
        body.extend_from_slice(frame);
        body.resize(body.len().div_ceil(4) * 4, 0);
        body.extend(self.option(1, b"a comment after the packet"));
        body.extend_from_slice(&[0; 4]);
        self.block(BLOCK_EPB, &body);
    }
    fn spb(&mut self, frame: &[u8]) {
        let mut body = self.u32(frame.len() as u32).to_vec();
        body.extend_from_slice(frame);
        self.block(BLOCK_SPB, &body);
    }
}

/// Two sections (the second in the other byte order), interfaces with three timestamp
/// resolutions and an offset, EPB and SPB, and blocks to skip.
fn pcapng_sample(big: bool) -> Vec<u8> {
    let mut ng = Ng {
        big,
        out: Vec::new(),
    };
    ng.shb(big);
    ng.idb(linktype::ETHERNET as u16, Some(9), None); // nanoseconds
    ng.block(4, &[0; 8]); // name resolution block: skipped
    ng.idb(linktype::IPV4 as u16, Some(0x80 | 20), Some(100)); // 2^-20 s, +100 s
    ng.epb(0, 1_700_000_000_123_456_789, &v4_frame(b"ns"));
    ng.epb(1, 5u64 << 20 | 1 << 19, &v4_frame(b"bin")[14..]); // 5.5 s + 100 s
    ng.spb(&v4_frame(b"simple"));
    ng.block(0x0000_0bad, &[0xee; 300]); // custom block: skipped
    ng.shb(!big);
    ng.idb(linktype::LINUX_SLL2 as u16, None, None); // microseconds by default
    let mut sll2 = vec![0x08, 0x00];
    sll2.resize(20, 0);
    sll2.extend_from_slice(&v4_frame(b"second section")[14..]);
    ng.epb(0, 1_700_000_001_000_002, &sll2);
    ng.out
}

#[test]
fn pcapng_in_both_byte_orders_with_several_sections_and_resolutions() {
    for big in [false, true] {
        let (got, s, e) = read_bytes(&pcapng_sample(big));
        assert!(e.is_none(), "{e:?}");
        let seen: Vec<_> = got.iter().map(|d| (d.payload.as_slice(), d.ts)).collect();
        assert_eq!(
            seen,
            vec![
                (&b"ns"[..], 1_700_000_000_123_456_789),
                (&b"bin"[..], 105_500_000_000),
                (&b"simple"[..], 105_500_000_000), // SPBs have no time: the previous one's
                (&b"second section"[..], 1_700_000_001_000_002_000),
            ],
            "big endian: {big}"
        );
        assert_eq!(
            s,
            SourceStats {
                frames: 4,
                datagrams: 4,
                ..Default::default()
            }
        );
    }
}

#[test]
fn pcapng_cut_anywhere_never_panics_and_counts_the_cut_block() {
    let bytes = pcapng_sample(false);
    // Block boundaries, to know when a cut is clean.
    let mut ends = Vec::new();
    let (mut at, mut big) = (0, false);
    while at < bytes.len() {
        if bytes[at..at + 4] == [0x0a, 0x0d, 0x0d, 0x0a] {
            big = bytes[at + 8..at + 12] == [0x1a, 0x2b, 0x3c, 0x4d];
        }
        let l: [u8; 4] = bytes[at + 4..at + 8].try_into().unwrap();
        at += if big {
            u32::from_be_bytes(l)
        } else {
            u32::from_le_bytes(l)
        } as usize;
        ends.push(at);
    }
    for cut in 0..=bytes.len() {
        let (got, s, e) = read_bytes(&bytes[..cut]);
        if cut < ends[0] {
            assert!(e.is_some(), "cut {cut} inside the first section header");
            continue;
        }
        assert!(e.is_none(), "cut {cut}: {e:?}");
        assert_eq!(s.truncated, u64::from(!ends.contains(&cut)), "cut {cut}");
        assert!(got.len() <= 4);
    }
}

#[test]
fn pcapng_corrupt_block_lengths_are_errors_with_offsets() {
    let good = pcapng_sample(false);
    let shb_len = u32::from_le_bytes(good[4..8].try_into().unwrap()) as usize;
    // The first IDB's length made odd, then made to disagree with its trailing copy.
    let mut odd = good.clone();
    odd[shb_len + 4] = 0x21;
    let (_, _, e) = read_bytes(&odd);
    assert!(
        matches!(e, Some(CaptureError::Corrupt { offset, .. }) if offset == shb_len as u64),
        "{e:?}"
    );
    let mut mismatch = good.clone();
    mismatch[shb_len + 4] += 4;
    let (_, _, e) = read_bytes(&mismatch);
    assert!(e.unwrap().to_string().contains("trailing copy"));
    let mut huge = good;
    huge[shb_len + 4..shb_len + 8].copy_from_slice(&0x7fff_fff0u32.to_le_bytes());
    let (_, _, e) = read_bytes(&huge);
    assert!(e.unwrap().to_string().contains("limit"));
}
