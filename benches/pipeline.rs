//! End-to-end latency per scan and sustained throughput of the pipeline (decode -> perception
//! -> network -> body model -> publish), for the bundled scenes, f32 and int8 models.
//!
//! Run: cargo bench --features ipc,inference --bench pipeline
//! Scenes are simulated into target/bench-scenes on first use (`livehps simulate`).

use livehps::capture::pcap::PcapReader;
use livehps::capture::{DatagramSource, Next};
use livehps::ipc::HumanPublisher;
use livehps::ouster::decoder::DecodeOptions;
use livehps::ouster::metadata::SensorInfo;
use livehps::ouster::scan::LidarScan;
use livehps::ouster::sensors::{SensorEvent, SensorSet};
use livehps::pipeline::latency::Histogram;
use livehps::pipeline::{Pipeline, PipelineConfig};
use std::path::{Path, PathBuf};
use std::time::Instant;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn scene_capture(name: &str) -> Option<PathBuf> {
    let dir = root().join("target/bench-scenes").join(name);
    let pcap = dir.join("capture.pcap");
    if !pcap.exists() {
        let status = std::process::Command::new(env!("CARGO_BIN_EXE_livehps"))
            .args(["simulate", "--scene"])
            .arg(root().join(format!("scenes/{name}.toml")))
            .arg("--out")
            .arg(&dir)
            .current_dir(root())
            .status()
            .ok()?;
        if !status.success() {
            eprintln!("{name}: simulate failed");
            return None;
        }
    }
    Some(pcap)
}

/// Decodes a capture into scans, with the decode time attributed to each scan.
fn decode(pcap: &Path, info: &SensorInfo) -> Vec<(LidarScan, u64)> {
    let mut set = SensorSet::new(vec![info.clone()], DecodeOptions::default()).expect("sensor set");
    let mut reader = PcapReader::open(pcap).expect("capture");
    let mut out = Vec::new();
    let mut busy = 0u64;
    loop {
        let t = Instant::now();
        let next = reader.next().expect("read");
        let Next::Datagram(d) = next else {
            if matches!(next, Next::End) {
                break;
            }
            continue;
        };
        let mut got = None;
        set.push(&d, |_, ev| {
            if let SensorEvent::Scan(s) = ev {
                got = Some(s.clone());
            }
        });
        busy += t.elapsed().as_nanos() as u64;
        if let Some(s) = got {
            out.push((s, busy));
            busy = 0;
        }
    }
    out
}

fn ms(h: &Histogram, q: f64) -> f64 {
    h.quantile_ns(q) / 1e6
}

fn main() {
    // LIVEHPS_BENCH_MODEL=FILE times another model (latency does not depend on the weights).
    let models: Vec<(&str, PathBuf)> = match std::env::var_os("LIVEHPS_BENCH_MODEL") {
        Some(p) => vec![("env", PathBuf::from(p))],
        None => vec![
            ("f32", root().join("models/livehps-edge-f32.onnx")),
            ("int8", root().join("models/livehps-edge-int8.onnx")),
        ],
    }
    .into_iter()
    .filter(|(_, p)| p.exists())
    .collect();
    if models.is_empty() {
        eprintln!("no shipped model under models/: nothing to measure");
        return;
    }
    println!(
        "{:<8} {:<5} {:>6} {:>7} {:>9} {:>9} {:>9} {:>9} {:>9} {:>9} {:>9} {:>10}",
        "scene",
        "model",
        "scans",
        "people",
        "decode50",
        "percep50",
        "infer50",
        "infer99",
        "total50",
        "total99",
        "scans/s",
        "realtime"
    );
    for scene in ["walkway", "court", "crowd"] {
        let Some(pcap) = scene_capture(scene) else {
            continue;
        };
        let info = SensorInfo::from_file(&pcap.with_file_name("metadata.json")).expect("metadata");
        let scans = decode(&pcap, &info);
        for (label, model) in &models {
            let cfg = PipelineConfig {
                model: model.clone(),
                max_people: 32,
                ..PipelineConfig::default()
            };
            let mut p = match Pipeline::new(&info, &cfg) {
                Ok(p) => p,
                Err(e) => {
                    println!("{scene:<8} {label:<5} cannot run: {e}");
                    continue;
                }
            };
            let mut publisher =
                HumanPublisher::new(&format!("bench-{}", std::process::id()), false)
                    .expect("publisher");
            let mut people = 0u32;
            let mut busy = 0f64;
            for (s, decode_ns) in &scans {
                let t = Instant::now();
                let frame = *p.process(s).expect("process");
                let t1 = Instant::now();
                publisher.publish_humans(&frame);
                let t2 = Instant::now();
                p.latency.decode.record(*decode_ns);
                p.latency.publish.record((t2 - t1).as_nanos() as u64);
                p.latency
                    .total
                    .record((t2 - t).as_nanos() as u64 + decode_ns);
                busy += (t2 - t).as_secs_f64() + *decode_ns as f64 / 1e9;
                people = people.max(frame.n_persons);
            }
            let l = &p.latency;
            let rate = scans.len() as f64 / busy;
            println!(
                "{:<8} {:<5} {:>6} {:>7} {:>9.2} {:>9.2} {:>9.2} {:>9.2} {:>9.2} {:>9.2} {:>9.1} {:>9.1}x",
                scene,
                label,
                scans.len(),
                people,
                ms(&l.decode, 0.5),
                ms(&l.perception, 0.5),
                ms(&l.infer, 0.5),
                ms(&l.infer, 0.99),
                ms(&l.total, 0.5),
                ms(&l.total, 0.99),
                rate,
                rate / info.fps as f64,
            );
        }
    }
    println!(
        "latencies in ms per scan (p50/p99); realtime = sustained scans/s over the sensor's frame rate"
    );
}
