// TEMPORARY diagnostics (deleted before handing back).
use livehps::capture::pcap::PcapReader;
use livehps::capture::{DatagramSource, Next};
use livehps::ouster::decoder::DecodeOptions;
use livehps::ouster::metadata::SensorInfo;
use livehps::ouster::sensors::{SensorEvent, SensorSet};
use livehps::perception::{Perception, PerceptionConfig};

#[test]
#[ignore]
fn debug_scene() {
    let scene = std::env::var("SCENE").unwrap();
    let targets: Vec<[f32; 2]> = std::env::var("AT").unwrap().split(';').map(|s| {
        let v: Vec<f32> = s.split(',').map(|x| x.parse().unwrap()).collect();
        [v[0], v[1]]
    }).collect();
    let frames: u32 = std::env::var("FRAMES").map(|f| f.parse().unwrap()).unwrap_or(25);
    let dir = std::path::PathBuf::from(format!("/tmp/pc/{scene}"));
    let info = SensorInfo::from_file(&dir.join(std::env::var("META").unwrap_or("metadata.json".into()))).unwrap();
    let mut set = SensorSet::new(vec![info.clone()], DecodeOptions::default()).unwrap();
    let mut p = Perception::new(&info, PerceptionConfig::default()).unwrap();
    let mut k = 0u32;
    let mut scans = Vec::new();
    {
        let mut reader = PcapReader::open(&dir.join(std::env::var("PCAP").unwrap_or("capture.pcap".into()))).unwrap();
        loop {
            match reader.next().unwrap() {
                Next::Datagram(d) => set.push(&d, |_, ev| if let SensorEvent::Scan(s) = ev { scans.push(s.clone()) }),
                Next::Idle => {}
                Next::End => break,
            }
        }
        set.flush(|_, ev| if let SensorEvent::Scan(s) = ev { scans.push(s.clone()) });
    }
    for kk in 0..frames {
        let mut s = scans[kk as usize % scans.len()].clone();
        s.frame_id = k;
        for (t, r) in s.timestamp.iter_mut().zip(&s.received) { if *r { *t = 1_000_000_000 + k as u64 * 100_000_000; } }
        p.process(&s);
        let g = p.geometry();
        let cl = p.clusters();
        for c in &cl.clusters {
            let px = cl.pixels(c);
            let n = px.len() as f32;
            let mut m = [0.0f32; 3];
            for &i in px { for a in 0..3 { m[a] += g.points[i as usize][a] / n; } }
            for t in &targets {
                if ((m[0]-t[0]).powi(2) + (m[1]-t[1]).powi(2)).sqrt() < 1.5 {
                    let gz = p.ground_model().height_at(m[0], m[1]);
                    let rxy = (m[0]*m[0]+m[1]*m[1]).sqrt();
                    let u = [-m[1]/rxy, m[0]/rxy];
                    let top = c.max_z;
                    let w = |lo: f32, hi: f32| { let (mut a0, mut a1, mut nn) = (f32::INFINITY, f32::NEG_INFINITY, 0); for &i in px { let q = g.points[i as usize]; if q[2] >= lo && q[2] <= hi { let a = q[0]*u[0]+q[1]*u[1]; a0=a0.min(a); a1=a1.max(a); nn+=1; } } (a1-a0, nn) };
                    let (mut sxx, mut sxy, mut syy) = (0.0f32, 0.0f32, 0.0f32);
                    for &i in px { let q = g.points[i as usize]; let (dx, dy) = (q[0]-m[0], q[1]-m[1]); sxx += dx*dx; sxy += dx*dy; syy += dy*dy; }
                    let th = 0.5 * (2.0 * sxy).atan2(sxx - syy);
                    let ax = [th.cos(), th.sin()];
                    let (mut a0, mut a1, mut b0, mut b1) = (f32::INFINITY, f32::NEG_INFINITY, f32::INFINITY, f32::NEG_INFINITY);
                    for &i in px { let q = g.points[i as usize]; let a = q[0]*ax[0]+q[1]*ax[1]; let b = -q[0]*ax[1]+q[1]*ax[0]; a0=a0.min(a); a1=a1.max(a); b0=b0.min(b); b1=b1.max(b); }
                    eprintln!("  len {:.2} wid {:.2}", a1-a0, b1-b0);
                    eprintln!("scan {k} target {t:?}: n {} mean {:?} z {:.2}..{:.2} ground {:?} head {:?} sh {:?}", px.len(), m, c.min_z, c.max_z, gz, w(top-0.25, top+1.0), w(top-0.55, top-0.3));
                }
            }
        }
        let st = p.stats();
        eprintln!("scan {k}: learning {} detecting {} change {:.3} relearn {} people {}", st.learning, st.detecting, st.view_change, st.relearned, p.people().count());
        eprintln!("scan {k}: fg {} ground {} clusters {} det {} strong {} rejected {}", st.foreground, st.ground_removed, st.clusters, st.detections, st.strong_detections, st.rejected);
        k += 1;
    }
}
