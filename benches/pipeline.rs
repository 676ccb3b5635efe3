//! End-to-end latency per scan and sustained throughput of the pipeline (decode -> perception
//! -> network -> body model -> publish), for the bundled scenes: the one-file f32 model, its
//! streaming files (exact; 3 degrees heading tolerance with a shape every scan or every 4th;
//! 10 degrees), the int8 model, and optionally an
//! older model as the "before" row (LIVEHPS_BENCH_BEFORE=FILE), all in one run.
//!
//! Run: cargo bench --features ipc,inference --bench pipeline
//! Scenes are simulated into target/bench-scenes on first use (`livehps simulate`).

use livehps::body::BodyModel;
use livehps::capture::pcap::PcapReader;
use livehps::capture::{DatagramSource, Next};
use livehps::cputime::thread_cpu_s;
use livehps::eval::pose::{Frames, evaluate, read_frames};
use livehps::ipc::HumanPublisher;
use livehps::ipc::json::frame_json;
use livehps::ouster::decoder::DecodeOptions;
use livehps::ouster::metadata::SensorInfo;
use livehps::ouster::scan::LidarScan;
use livehps::ouster::sensors::{SensorEvent, SensorSet};
use livehps::pipeline::latency::Histogram;
use livehps::pipeline::{Pipeline, PipelineConfig, split_pair};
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

/// J Err(PST) in mm and Ang Err in degrees of one row's frames against the scene's truth,
/// with `livehps eval`'s defaults (1 m match distance, people with >= 10 points, 10 fps).
fn accuracy(results: &Frames, truth: &Frames, body: &BodyModel) -> (String, String) {
    match evaluate(results, truth, body, 1.0, 10, 10.0) {
        Ok(r) if r.matched > 0 => (
            format!("{:.1}", r.j_err_pst_mm),
            format!("{:.1}", r.ang_err_deg),
        ),
        _ => ("-".into(), "-".into()),
    }
}

fn ms(h: &Histogram, q: f64) -> f64 {
    h.quantile_ns(q) / 1e6
}

/// One row: a label, the model path, and whether its streaming pair may run.
struct Variant {
    label: String,
    model: PathBuf,
    streaming: bool,
    tolerance_deg: f32,
    betas_every: usize,
}

fn variants() -> Vec<Variant> {
    let v = |label: &str, model: PathBuf, streaming: bool, tol: f32, every: usize| Variant {
        label: label.to_string(),
        model,
        streaming,
        tolerance_deg: tol,
        betas_every: every,
    };
    // LIVEHPS_BENCH_MODEL=FILE times another model (latency does not depend on the weights);
    // LIVEHPS_BENCH_BEFORE=FILE adds an older one-file model as the "before" row.
    let mut out = Vec::new();
    if let Some(p) = std::env::var_os("LIVEHPS_BENCH_BEFORE") {
        out.push(v("before", PathBuf::from(p), false, 0.0, 1));
    }
    let (f32m, int8m) = match std::env::var_os("LIVEHPS_BENCH_MODEL") {
        Some(p) => (PathBuf::from(p), None),
        None => (
            root().join("models/livehps-edge-f32.onnx"),
            Some(root().join("models/livehps-edge-int8.onnx")),
        ),
    };
    out.push(v("f32-1file", f32m.clone(), false, 0.0, 1));
    if split_pair(&f32m).is_some() {
        // Streaming, exact (tolerance 0, shape every scan), then as the daemon runs it by
        // default (3 degrees, shape every 4th scan), and looser.
        out.push(v("st-exact", f32m.clone(), true, 0.0, 1));
        out.push(v("st3-b1", f32m.clone(), true, 3.0, 1));
        out.push(v("st3-b4", f32m.clone(), true, 3.0, 4));
        out.push(v("st10-b4", f32m, true, 10.0, 4));
    }
    if let Some(p) = int8m {
        out.push(v("int8", p, false, 0.0, 1));
    }
    // LIVEHPS_BENCH_ROWS=label,label,... keeps only those rows.
    let keep = std::env::var("LIVEHPS_BENCH_ROWS").ok();
    let wanted = |l: &str| keep.as_deref().is_none_or(|k| k.split(',').any(|x| x == l));
    out.into_iter()
        .filter(|r| r.model.exists() && wanted(&r.label))
        .collect()
}

fn main() {
    let rows = variants();
    if rows.is_empty() {
        eprintln!("no shipped model under models/: nothing to measure");
        return;
    }
    let body = BodyModel::load(&root().join("models/body/open-body.npz")).expect("body model");
    println!(
        "{:<8} {:<9} {:>5} {:>6} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8} {:>7} {:>6}",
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
        "cpu50",
        "cpu99",
        "scans/s",
        "enc/pf",
        "PST mm",
        "Ang"
    );
    for scene in ["walkway", "court", "crowd"] {
        let Some(pcap) = scene_capture(scene) else {
            continue;
        };
        let info = SensorInfo::from_file(&pcap.with_file_name("metadata.json")).expect("metadata");
        let scans = decode(&pcap, &info);
        let truth = read_frames(&pcap.with_file_name("truth.jsonl")).ok();
        for row in &rows {
            let cfg = PipelineConfig {
                model: row.model.clone(),
                streaming: row.streaming,
                heading_tolerance_deg: row.tolerance_deg,
                betas_every: row.betas_every,
                max_people: 32,
                ..PipelineConfig::default()
            };
            let label = &row.label;
            let mut p = match Pipeline::new(&info, &cfg) {
                Ok(p) => p,
                Err(e) => {
                    println!("{scene:<8} {label:<9} cannot run: {e}");
                    continue;
                }
            };
            let mut publisher =
                HumanPublisher::new(&format!("bench-{}", std::process::id()), false)
                    .expect("publisher");
            let mut people = 0u32;
            let mut busy = 0f64;
            let mut cpu = Histogram::default();
            let (mut encoded, mut person_frames) = (0usize, 0usize);
            let mut results = Frames::default();
            for (s, decode_ns) in &scans {
                let c0 = thread_cpu_s();
                let t = Instant::now();
                let frame = *p.process(s).expect("process");
                let t1 = Instant::now();
                publisher.publish_humans(&frame);
                let t2 = Instant::now();
                let c = thread_cpu_s() - c0 + *decode_ns as f64 / 1e9;
                p.latency.decode.record(*decode_ns);
                p.latency.publish.record((t2 - t1).as_nanos() as u64);
                p.latency
                    .total
                    .record((t2 - t).as_nanos() as u64 + decode_ns);
                cpu.record((c * 1e9) as u64);
                busy += c;
                people = people.max(frame.n_persons);
                encoded += p.encoded_frames().unwrap_or(0);
                person_frames += frame.n_persons as usize;
                let v = frame_json(&frame);
                let persons = v["persons"].as_array().cloned().unwrap_or_default();
                results.frames.insert(frame.frame_id, persons);
            }
            let (pst, ang) = match &truth {
                Some(t) => accuracy(&results, t, &body),
                None => ("-".into(), "-".into()),
            };
            let l = &p.latency;
            let rate = scans.len() as f64 / busy;
            let enc = if row.streaming {
                format!("{:.2}", encoded as f64 / person_frames.max(1) as f64)
            } else {
                format!("{}", p.window())
            };
            println!(
                "{:<8} {:<9} {:>5} {:>6} {:>8.2} {:>8.2} {:>8.2} {:>8.2} {:>8.2} {:>8.2} {:>8.2} {:>8.2} {:>8.1} {:>8} {:>7} {:>6}",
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
                ms(&cpu, 0.5),
                ms(&cpu, 0.99),
                rate,
                enc,
                pst,
                ang,
            );
        }
    }
    println!(
        "ms per scan (p50/p99): stages and total in wall time, cpu = the scan's thread CPU time \
         (decode included); scans/s = scans per CPU second; enc/pf = frames encoded per \
         person-frame (the one-file model runs all T); PST mm / Ang = J Err(PST) and Ang Err \
         against the scene's truth (livehps eval's defaults)"
    );
}
