//! Per scan, what the perception stage makes of a ground-plane box: clusters, detections
//! (with their test flags) and tracks whose centroid lies in it. A development tool.
//!
//!   cargo run --release --example region_diag -- CAPTURE X0 X1 Y0 Y1 [FIRST LAST]
//!
//! Prints, per scan from FIRST to LAST, `C[x,y n z..]` clusters, `D[x,y n h s t p b]`
//! detections (strong, shape trusted, static plausible, believed) and `T<id>[state hits
//! static_run hits_without_evidence]` tracks. `DIAG_CONFIG` names a perception TOML.

use livehps::capture::pcap::PcapReader;
use livehps::cli::decode::load_metas;
use livehps::ouster::decoder::DecodeOptions;
use livehps::ouster::sensors::{SensorEvent, SensorSet};
use livehps::perception::{Perception, PerceptionConfig};
use std::path::PathBuf;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let a: Vec<String> = std::env::args().collect();
    if a.len() < 6 {
        return Err(
            "usage: region_diag CAPTURE X0 X1 Y0 Y1 [FIRST LAST] (DIAG_CONFIG=perception.toml)"
                .into(),
        );
    }
    let capture = PathBuf::from(&a[1]);
    let mut v = [0.0f32; 4];
    for (k, s) in a[2..6].iter().enumerate() {
        v[k] = s.parse().map_err(|_| format!("not a number: {s}"))?;
    }
    let first: u32 = a.get(6).and_then(|s| s.parse().ok()).unwrap_or(0);
    let last: u32 = a.get(7).and_then(|s| s.parse().ok()).unwrap_or(u32::MAX);
    let inside = |p: [f32; 3]| p[0] >= v[0] && p[0] <= v[1] && p[1] >= v[2] && p[1] <= v[3];
    let infos = load_metas(&capture, &[]).map_err(|e| e.0)?;
    let cfg: PerceptionConfig = match std::env::var("DIAG_CONFIG") {
        Ok(p) => toml::from_str(&std::fs::read_to_string(p)?)?,
        Err(_) => PerceptionConfig::default(),
    };
    let mut perception = Perception::new(&infos[0], cfg)?;
    let mut sensors = SensorSet::new(infos, DecodeOptions::default())?;
    let mut reader = PcapReader::open(&capture)?;
    let mut k = 0u32;
    sensors.run_to_end(&mut reader, &mut |_s: usize, ev: SensorEvent<'_>| {
        let SensorEvent::Scan(s) = ev else { return };
        perception.process(s);
        k += 1;
        if k < first || k > last {
            return;
        }
        let g = perception.geometry();
        let mut line = format!("scan {k}:");
        let cl = perception.clusters();
        for c in &cl.clusters {
            let px = cl.pixels(c);
            let n = px.len() as f32;
            let mut m = [0.0f32; 3];
            for &i in px {
                for j in 0..3 {
                    m[j] += g.points[i as usize][j] / n;
                }
            }
            if inside(m) {
                line += &format!(
                    " C[{:.2},{:.2} n{} z{:.2}..{:.2}]",
                    m[0],
                    m[1],
                    px.len(),
                    c.min_z,
                    c.max_z
                );
            }
        }
        let det = perception.detector();
        for d in &det.detections {
            if inside(d.centroid) {
                line += &format!(
                    " D[{:.2},{:.2} n{} h{:.2} s{} t{} p{} b{}]",
                    d.centroid[0],
                    d.centroid[1],
                    d.len,
                    d.height,
                    d.strong as u8,
                    d.shape_trusted as u8,
                    d.static_plausible as u8,
                    d.believed as u8
                );
            }
        }
        for t in perception.tracks() {
            if inside(t.centroid) {
                line += &format!(
                    " T{}[{:?} hits{} st{} nev{}]",
                    t.id, t.state, t.hits, t.static_run, t.hits_without_evidence
                );
            }
        }
        println!("{line}");
    })?;
    Ok(())
}
