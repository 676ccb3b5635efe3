//! Profiling aid for the decode paths of `cargo bench --bench decode`: replays the captures
//! that bench wrote (target/bench-decode) many times, nothing else, so `perf` sees only this
//! path. Usage: pcap_profile PROFILE [passes] [range]; REUSE=1 keeps one SensorSet for every
//! pass (a daemon's steady state) instead of a new one per pass; MEMORY=1 reads the capture's
//! lidar datagrams into memory once and decodes them from there (the bench's in-memory
//! decode, one decoder kept); with it, LIMIT=N keeps only the first N packets (more than
//! three frames' worth, or each pass's repeated frames are dropped as late).
use livehps::capture::pcap::PcapReader;
use livehps::capture::{DatagramSource, Next};
use livehps::ouster::decoder::{DecodeOptions, SensorDecoder};
use livehps::ouster::metadata::SensorInfo;
use livehps::ouster::scan::Fields;
use livehps::ouster::sensors::SensorSet;
use std::path::PathBuf;

fn main() {
    let mut args = std::env::args().skip(1);
    let name = args.next().unwrap_or_else(|| "LEGACY".into());
    let passes: usize = args.next().and_then(|s| s.parse().ok()).unwrap_or(20);
    let fields = match args.next().as_deref() {
        Some("range") => Fields::Range,
        _ => Fields::All,
    };
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("target/bench-decode");
    let info = SensorInfo::from_file(&dir.join(format!("{name}.json"))).expect("meta");
    let pcap = dir.join(format!("{name}.pcap"));
    let reuse = std::env::var_os("REUSE").is_some();
    let opts = DecodeOptions {
        fields,
        ..DecodeOptions::default()
    };
    if std::env::var_os("MEMORY").is_some() {
        return in_memory(&name, &pcap, info, opts, passes);
    }
    let mut kept = SensorSet::new(vec![info.clone()], opts).expect("set");
    let mut best = 0f64;
    for _ in 0..passes {
        let t = livehps::cputime::thread_cpu_s();
        let mut fresh;
        let set = if reuse {
            &mut kept
        } else {
            fresh = SensorSet::new(vec![info.clone()], opts).expect("set");
            &mut fresh
        };
        let before = set.stats(0).accepted_lidar;
        let mut reader = PcapReader::open(&pcap).expect("open");
        loop {
            match reader.next().expect("read") {
                Next::Datagram(d) => set.push(&d, |_, _| {}),
                Next::Idle => {}
                Next::End => break,
            }
        }
        set.flush(|_, _| {});
        let n = set.stats(0).accepted_lidar - before;
        best = best.max(n as f64 / (livehps::cputime::thread_cpu_s() - t));
    }
    println!("{name}: best {best:.0} p/s over {passes} passes (reuse set: {reuse})");
}

fn in_memory(name: &str, pcap: &PathBuf, info: SensorInfo, opts: DecodeOptions, passes: usize) {
    let lidar_size = info.packet_format().packet_size;
    let mut packets: Vec<Vec<u8>> = Vec::new();
    let mut reader = PcapReader::open(pcap).expect("open");
    loop {
        match reader.next().expect("read") {
            Next::Datagram(d) if d.payload.len() == lidar_size => packets.push(d.payload.to_vec()),
            Next::Datagram(_) | Next::Idle => {}
            Next::End => break,
        }
    }
    if let Some(n) = std::env::var("LIMIT").ok().and_then(|v| v.parse().ok()) {
        packets.truncate(n);
    }
    let mut dec = SensorDecoder::new(info, opts);
    let mut best = 0f64;
    for _ in 0..passes {
        let t = livehps::cputime::thread_cpu_s();
        for p in &packets {
            let _ = dec.lidar(p, |s| {
                std::hint::black_box(s.valid_columns);
            });
        }
        best = best.max(packets.len() as f64 / (livehps::cputime::thread_cpu_s() - t));
    }
    println!("{name}: in memory, best {best:.0} p/s over {passes} passes");
}
