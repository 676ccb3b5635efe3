//! Segmentation + tracking time per scan, on one core.
//!
//! - synthetic crowd: 17 walking people (cylinders) in a walled 24 x 20 m square around an
//!   OS1-128 at 2048x10, ray-cast analytically (`perception::synth`); the same scans for
//!   every run.
//! - a real capture, when `LIVEHPS_BENCH_CAPTURE=DIR` names a simulator output directory
//!   (`DIR/capture.pcap` + `DIR/metadata.json`, e.g. `livehps simulate --scene
//!   scenes/crowd.toml --out DIR`): its decoded scans, replayed through the stage.
//!
//! Only `Perception::process` is timed (thread CPU time), after the background learning
//! scans.
//! Run: cargo bench --bench perception

use livehps::capture::pcap::PcapReader;
use livehps::capture::{DatagramSource, Next};
use livehps::ouster::decoder::DecodeOptions;
use livehps::ouster::lut::XyzLut;
use livehps::ouster::metadata::{SensorInfo, synthetic_sensor};
use livehps::ouster::packet::LidarProfile;
use livehps::ouster::scan::LidarScan;
use livehps::ouster::sensors::{SensorEvent, SensorSet};
use livehps::perception::synth::{SynthPerson, SynthScene};
use livehps::perception::{Perception, PerceptionConfig};
use std::path::Path;

/// CPU time of this thread (ms): the box is shared, so wall time measures the neighbours.
fn thread_cpu_ms() -> f64 {
    livehps::cputime::thread_cpu_s() * 1e3
}

fn pin_to_one_cpu() -> Option<usize> {
    // SAFETY: plain libc calls on a zeroed cpu_set_t owned by this frame.
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        let cpu = libc::sched_getcpu();
        if cpu < 0 {
            return None;
        }
        libc::CPU_SET(cpu as usize, &mut set);
        (libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) == 0)
            .then_some(cpu as usize)
    }
}

fn crowd_scans(info: &SensorInfo, n: u32) -> Vec<LidarScan> {
    let lut = XyzLut::new(info, false);
    let mut scene = SynthScene::yard(14.0);
    // 17 people on crossing straight paths through the square, 1.0-1.6 m/s.
    for i in 0..17u32 {
        let a = i as f32 * 2.399; // golden angle: spread headings
        let r = 3.0 + (i % 5) as f32 * 2.0;
        let pos = [r * a.cos(), r * a.sin()];
        let speed = 1.0 + (i % 4) as f32 * 0.2;
        let vel = [-(a + 0.7).cos() * speed, -(a + 0.7).sin() * speed];
        scene.people.push(SynthPerson {
            id: i + 1,
            pos,
            vel,
            radius: 0.24,
            height: 1.6 + (i % 5) as f32 * 0.07,
        });
    }
    let mut labels = vec![0u32; lut.w * lut.h];
    let mut s = LidarScan::new(lut.w, lut.h, LidarProfile::Legacy);
    // Only the range image of each scan is kept (the rest is the same every scan).
    (0..n)
        .map(|k| {
            // Walkers bounce back inside the square: time runs forward then backward.
            let t = (k % 60) as f32 * 0.1;
            let t = if (k / 60) % 2 == 0 { t } else { 6.0 - t };
            scene.render(&lut, t, k, &mut s, &mut labels);
            let mut one = LidarScan::new(0, 0, LidarProfile::Legacy);
            one.range = s.range.clone();
            one.timestamp = s.timestamp.clone();
            one.received = s.received.clone();
            one.frame_id = k;
            (one.w, one.h) = (lut.w, lut.h);
            one
        })
        .collect()
}

fn capture_scans(dir: &Path) -> Result<(SensorInfo, Vec<LidarScan>), String> {
    let info = SensorInfo::from_file(&dir.join("metadata.json")).map_err(|e| e.to_string())?;
    let mut set =
        SensorSet::new(vec![info.clone()], DecodeOptions::default()).map_err(|e| e.to_string())?;
    let mut reader = PcapReader::open(&dir.join("capture.pcap")).map_err(|e| e.to_string())?;
    let mut scans = Vec::new();
    loop {
        match reader.next().map_err(|e| e.to_string())? {
            Next::Datagram(d) => set.push(&d, |_, ev| {
                if let SensorEvent::Scan(s) = ev {
                    scans.push(s.clone())
                }
            }),
            Next::Idle => {}
            Next::End => break,
        }
    }
    set.flush(|_, ev| {
        if let SensorEvent::Scan(s) = ev {
            scans.push(s.clone())
        }
    });
    Ok((info, scans))
}

fn time_scans(name: &str, info: &SensorInfo, scans: &[LidarScan]) {
    let cfg = PerceptionConfig::default();
    let learn = cfg.bg_learn_scans as usize;
    let mut p = match Perception::new(info, cfg) {
        Ok(p) => p,
        Err(e) => return eprintln!("{name}: {e}"),
    };
    let mut times = Vec::new();
    let mut people = 0usize;
    for (k, s) in scans.iter().enumerate() {
        let t0 = thread_cpu_ms();
        p.process(s);
        let dt = thread_cpu_ms() - t0;
        if k >= learn {
            times.push(dt);
            people = people.max(p.people().count());
        }
    }
    if times.is_empty() {
        return eprintln!("{name}: only {} scans, all learning", scans.len());
    }
    let mean = times.iter().sum::<f64>() / times.len() as f64;
    times.sort_by(f64::total_cmp);
    let q = |f: f64| times[((times.len() - 1) as f64 * f) as usize];
    println!(
        "{name:<28} {}x{}  {:>4} scans  mean {mean:>6.2} ms  p50 {:>6.2}  p99 {:>6.2}  max {:>6.2}  (max {people} people)",
        info.columns_per_frame,
        info.pixels_per_column,
        times.len(),
        q(0.5),
        q(0.99),
        q(1.0)
    );
}

fn main() {
    let cpu = pin_to_one_cpu();
    println!("perception per scan (thread CPU time), pinned to cpu {cpu:?}");
    let info = match synthetic_sensor("OS-1-128", 128, "2048x10", LidarProfile::Legacy) {
        Ok(i) => i,
        Err(e) => return eprintln!("{e}"),
    };
    let scans = crowd_scans(&info, 140);
    time_scans("synthetic crowd (17 people)", &info, &scans);
    drop(scans);
    if let Some(dir) = std::env::var_os("LIVEHPS_BENCH_CAPTURE") {
        let dir = Path::new(&dir);
        match capture_scans(dir) {
            Ok((info, scans)) => time_scans(&dir.display().to_string(), &info, &scans),
            Err(e) => eprintln!("{}: {e}", dir.display()),
        }
    }
}
