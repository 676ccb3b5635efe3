//! Decode throughput per lidar profile, on one core, against Ouster's SDK.
//!
//! For each profile an OS1-128 at 2048x10 is simulated (synthetic packets from the same
//! emitter the simulator uses) and written as a real, IPv4-fragmented pcap with its metadata.
//! Measured side by side in one run, pinned to one CPU:
//! - decode: packets in memory (16 frames, 51 MB for DUAL: read from DRAM, as the SDK's
//!   ScanBatcher reads its list of them) validated and assembled into scans by one long-lived
//!   decoder: the daemon's path after the socket; every channel, and range only (what the
//!   daemon decodes);
//! - floor: the same packets in memory merely read once (a sum of their u64 lanes): the
//!   bound for any decoder that must read every byte, as a CRC check does;
//! - pcap: file -> datagrams (fragment reassembly) -> scans, the same path ouster-sdk takes;
//! - xyz: range image -> points through the lookup table;
//! - ouster-sdk (Python API, C++ core) over the same files, when `.venv` has it.
//!
//! Run: cargo bench --bench decode
//! Options (environment): LIVEHPS_BENCH_NO_SDK=1 skips ouster-sdk; LIVEHPS_BENCH_PROFILE=NAME
//! measures only the profiles whose name contains NAME (e.g. DUAL); LIVEHPS_BENCH_MODE=512x10
//! (or another lidar mode) simulates that mode instead of 2048x10 ("x line" stays per 1280/s).

use livehps::capture::pcap::PcapReader;
use livehps::capture::pcap_write::{PcapWriter, WriterOptions};
use livehps::capture::{DatagramSource, Next};
use livehps::ouster::decoder::{DecodeOptions, SensorDecoder};
use livehps::ouster::emit::PacketEmitter;
use livehps::ouster::lut::XyzLut;
use livehps::ouster::metadata::{SensorInfo, synthetic_sensor};
use livehps::ouster::packet::{LidarProfile, PixelRepr};
use livehps::ouster::scan::Fields;
use livehps::ouster::sensors::{SensorEvent, SensorSet};
use std::hint::black_box;
use std::path::{Path, PathBuf};

/// CPU time of this thread: rates per CPU-second are what "on one core" means, and they stay
/// meaningful when other processes share the machine (wall time would not).
#[derive(Clone, Copy)]
struct Instant(f64);

impl Instant {
    fn now() -> Instant {
        Instant(livehps::cputime::thread_cpu_s())
    }
    fn elapsed(&self) -> Elapsed {
        Elapsed(Instant::now().0 - self.0)
    }
}

struct Elapsed(f64);

impl Elapsed {
    fn as_secs_f64(&self) -> f64 {
        self.0
    }
}

const FRAMES: u32 = 16;
const LINE_RATE: f64 = 1280.0; // packets/s of an OS1-128 at 2048x10

fn pin_to_one_cpu() -> Option<usize> {
    // SAFETY: plain libc calls on a zeroed cpu_set_t owned by this frame.
    unsafe {
        let cpu = libc::sched_getcpu();
        if cpu < 0 {
            return None;
        }
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        libc::CPU_SET(cpu as usize, &mut set);
        (libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) == 0)
            .then_some(cpu as usize)
    }
}

/// A scene-like range pattern: ground, walls, some empty sky.
fn pixel(frame: u32, m: usize, beam: usize) -> PixelRepr {
    let empty = beam < 20 && (m / 64) % 3 == 0;
    let r = if empty {
        0
    } else {
        2000 + ((m * 37 + beam * 101 + frame as usize * 13) % 60000) as u32
    };
    PixelRepr {
        range: r & !7,
        range2: if r == 0 { 0 } else { (r + 1500) & !7 },
        signal: 40 + (beam as u32 % 200),
        signal2: 12,
        reflectivity: (m % 250) as u32,
        reflectivity2: 4,
        near_ir: ((m * 3) as u32 % 4000) & !15,
    }
}

struct Prepared {
    info: SensorInfo,
    frames: Vec<Vec<Vec<u8>>>,
    pcap: PathBuf,
    meta: PathBuf,
}

fn prepare(profile: LidarProfile, dir: &Path) -> Prepared {
    let mode = std::env::var("LIVEHPS_BENCH_MODE").unwrap_or_else(|_| "2048x10".into());
    let info = synthetic_sensor("OS-1-128", 128, &mode, profile).expect("sensor");
    let mut em = PacketEmitter::new(&info);
    let frames: Vec<Vec<Vec<u8>>> = (0..FRAMES)
        .map(|f| {
            let mut pk = Vec::new();
            em.emit_frame(
                f + 1,
                |m| 1_000_000_000 + (f as u64 * 2048 + m as u64) * 48_828,
                |m, b| pixel(f, m, b),
                |p| pk.push(p.to_vec()),
            );
            pk
        })
        .collect();
    let pcap = dir.join(format!("{}.pcap", profile.name()));
    let meta = dir.join(format!("{}.json", profile.name()));
    let mut w = PcapWriter::create(&pcap, WriterOptions::default()).expect("pcap");
    let src = "192.168.1.50:7502".parse().expect("addr");
    let dst = "192.168.1.10:7502".parse().expect("addr");
    let mut t = 1_700_000_000_000_000_000u64;
    for p in frames.iter().flatten() {
        w.write_udp(t, src, dst, p).expect("write");
        t += 781_250;
    }
    w.finish().expect("flush");
    std::fs::write(&meta, info.to_json()).expect("meta");
    Prepared {
        info,
        frames,
        pcap,
        meta,
    }
}

/// The fastest of the timed runs of `f`, which returns its rate: at least `runs` runs and
/// at least `MIN_SECONDS` of CPU time, the same rule as the ouster-sdk side
/// (benches/ouster_sdk_rate.py, `--min-seconds`), so both sides get a like number of tries
/// at a quiet moment of a shared machine.
fn best_of(runs: usize, mut f: impl FnMut() -> f64) -> f64 {
    let start = Instant::now();
    let mut best = 0.0f64;
    let mut done = 0;
    while done < runs || start.elapsed().as_secs_f64() < MIN_SECONDS {
        best = best.max(f());
        done += 1;
    }
    best
}

/// CPU seconds each rate is measured for, at least (the SDK side's `--min-seconds` default).
const MIN_SECONDS: f64 = 1.0;

fn decode_rate(p: &Prepared, fields: Fields) -> f64 {
    let opts = DecodeOptions {
        fields,
        ..DecodeOptions::default()
    };
    // One decoder for every run, as a daemon has: the first run also pays for the first
    // touch of the scan buffers (page faults), the best one is the steady state. The
    // capture starts over at frame 1, which the assembler takes as a restarted counter.
    let mut dec = SensorDecoder::new(p.info.clone(), opts);
    best_of(5, || {
        let n: usize = p.frames.iter().map(Vec::len).sum();
        // Decoded where they lie, as the SDK's ScanBatcher is given them.
        let mut scans = 0;
        let t = Instant::now();
        for pk in p.frames.iter().flatten() {
            let _ = dec.lidar(pk, |s| {
                scans += s.complete as u32;
                black_box(s.valid_columns);
            });
        }
        let rate = n as f64 / t.elapsed().as_secs_f64();
        assert_eq!(scans, FRAMES, "every frame decodes, every run");
        rate
    })
}

/// The floor for the in-memory decode: packets/s of merely reading every byte of the same
/// packets once (a sum of their u64 lanes), the same way round, the best run (`best_of`). A decoder that
/// checks a CRC over every byte cannot beat it; one near it is bound by memory, not work.
fn floor_rate(p: &Prepared) -> f64 {
    best_of(5, || {
        let n: usize = p.frames.iter().map(Vec::len).sum();
        let t = Instant::now();
        for pk in p.frames.iter().flatten() {
            let (lanes, rest) = pk.as_chunks::<8>();
            let mut sum = rest.iter().fold(0u64, |a, b| a.wrapping_add(u64::from(*b)));
            for l in lanes {
                sum = sum.wrapping_add(u64::from_le_bytes(*l));
            }
            black_box(sum);
        }
        n as f64 / t.elapsed().as_secs_f64()
    })
}

fn pcap_rate(p: &Prepared, fields: Fields) -> (f64, usize) {
    let mut scans = 0;
    let r = best_of(5, || {
        let t = Instant::now();
        let opts = DecodeOptions {
            fields,
            ..DecodeOptions::default()
        };
        let mut set = SensorSet::new(vec![p.info.clone()], opts).expect("set");
        let mut reader = PcapReader::open(&p.pcap).expect("open");
        scans = 0;
        loop {
            match reader.next().expect("read") {
                Next::Datagram(d) => set.push(&d, |_, ev| {
                    if let SensorEvent::Scan(_) = ev {
                        scans += 1
                    }
                }),
                Next::Idle => {}
                Next::End => break,
            }
        }
        set.flush(|_, _| scans += 1);
        set.stats(0).accepted_lidar as f64 / t.elapsed().as_secs_f64()
    });
    (r, scans)
}

fn xyz_rate(p: &Prepared) -> f64 {
    let lut = XyzLut::new(&p.info, false);
    let mut dec = SensorDecoder::new(p.info.clone(), DecodeOptions::default());
    let mut range = Vec::new();
    for pk in &p.frames[0] {
        let _ = dec.lidar(pk, |s| range = s.range.to_vec());
    }
    let mut pts = vec![[0f32; 3]; range.len()];
    best_of(5, || {
        let t = Instant::now();
        for _ in 0..20 {
            lut.project(&range, &mut pts);
            black_box(&pts);
        }
        (20 * range.len()) as f64 / t.elapsed().as_secs_f64()
    })
}

fn sdk_rate(p: &Prepared, cpu: Option<usize>) -> Option<serde_json::Value> {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let py = root.join(".venv/bin/python");
    if !py.exists() || std::env::var_os("LIVEHPS_BENCH_NO_SDK").is_some() {
        return None;
    }
    let n: usize = p.frames.iter().map(Vec::len).sum();
    let mut cmd = match cpu {
        Some(c) => {
            let mut c2 = std::process::Command::new("taskset");
            c2.arg("-c").arg(c.to_string()).arg(&py);
            c2
        }
        None => std::process::Command::new(&py),
    };
    let out = cmd
        .arg(root.join("benches/ouster_sdk_rate.py"))
        .arg(&p.pcap)
        .arg(&p.meta)
        .arg("--packets")
        .arg(n.to_string())
        .output()
        .ok()?;
    if !out.status.success() {
        eprintln!(
            "ouster-sdk failed: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        return None;
    }
    serde_json::from_slice(&out.stdout).ok()
}

fn main() {
    let cpu = pin_to_one_cpu();
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("target/bench-decode");
    std::fs::create_dir_all(&dir).expect("bench dir");
    println!(
        "OS1-128 2048x10, {FRAMES} frames per profile, one core (cpu {cpu:?}); rates per CPU-second, the best run of >= 5 and >= 1 s (sdk: >= 3 and >= 1 s)"
    );
    println!(
        "{:<28} {:>11} {:>7} {:>10} {:>7} {:>11} {:>6} {:>10} {:>10} {:>10} {:>6} {:>10} {:>10} {:>6} {:>10} {:>10} {:>6}",
        "profile",
        "decode p/s",
        "x line",
        "range p/s",
        "x line",
        "sdk p/s",
        "ratio",
        "floor p/s",
        "pcap p/s",
        "sdk pcap",
        "ratio",
        "xyz pt/s",
        "sdk pt/s",
        "ratio",
        "xyz rng",
        "sdk rng",
        "ratio"
    );
    let only = std::env::var("LIVEHPS_BENCH_PROFILE").unwrap_or_default();
    for profile in LidarProfile::ALL {
        if !profile.name().contains(only.as_str()) {
            continue;
        }
        let p = prepare(profile, &dir);
        let dec = decode_rate(&p, Fields::All);
        let dec_range = decode_rate(&p, Fields::Range);
        let floor = floor_rate(&p);
        let (pcap, scans) = pcap_rate(&p, Fields::All);
        assert_eq!(scans, FRAMES as usize, "{profile:?}: every frame decodes");
        let (pcap_range, scans) = pcap_rate(&p, Fields::Range);
        assert_eq!(scans, FRAMES as usize, "{profile:?}: every frame decodes");
        let xyz = xyz_rate(&p);
        let sdk = sdk_rate(&p, cpu);
        let get = |k: &str| sdk.as_ref().and_then(|v| v[k].as_f64()).unwrap_or(0.0);
        let (sd, sp, sx, sxr) = (
            get("decode_packets_per_s"),
            get("packets_per_s"),
            get("points_per_s_with_xyz"),
            get("points_per_s_with_xyz_range_only"),
        );
        let ratio = |a: f64, b: f64| {
            if b > 0.0 {
                format!("{:.1}x", a / b)
            } else {
                "-".into()
            }
        };
        let num = |v: f64| {
            if v > 0.0 {
                format!("{v:.3e}")
            } else {
                "n/a".into()
            }
        };
        // Points/s with XYZ included: file -> scans plus projection, per scan.
        let pts_per_scan = (p.info.columns_per_frame * p.info.pixels_per_column) as f64;
        let pkts_per_scan = p.frames[0].len() as f64;
        let ours_pts = 1.0 / (pkts_per_scan / pcap / pts_per_scan + 1.0 / xyz);
        let ours_pts_range = 1.0 / (pkts_per_scan / pcap_range / pts_per_scan + 1.0 / xyz);
        println!(
            "{:<28} {:>11.0} {:>6.0}x {:>10.0} {:>6.0}x {:>11} {:>6} {:>10.0} {:>10.0} {:>10} {:>6} {:>10.3e} {:>10} {:>6} {:>10.3e} {:>10} {:>6}",
            profile.name(),
            dec,
            dec / LINE_RATE,
            dec_range,
            dec_range / LINE_RATE,
            num(sd),
            ratio(dec, sd),
            floor,
            pcap,
            num(sp),
            ratio(pcap, sp),
            ours_pts,
            num(sx),
            ratio(ours_pts, sx),
            ours_pts_range,
            num(sxr),
            ratio(ours_pts_range, sxr),
        );
    }
    println!(
        "decode: packets in memory -> scans, every channel (ours checks CRCs where the profile has one; sdk: ScanBatcher, no CRC)"
    );
    println!(
        "floor: packets in memory merely read once (u64 sum), the bound for any decoder that reads (CRCs) every byte"
    );
    println!(
        "range: the same, range images only (DecodeOptions::fields = Range, what the daemon runs)"
    );
    println!(
        "pcap: file -> scans (ours vs open_source); xyz: file -> scans -> points (vs open_source + XYZLut)"
    );
    println!(
        "xyz rng: the same with range only decoded (ours Fields::Range vs open_source(field_names=[\"RANGE\"]))"
    );
    println!("x line = decode rate / 1280 packets/s (an OS1-128 at 2048x10)");
}
