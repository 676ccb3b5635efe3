use livehps::capture::pcap::PcapReader;
use livehps::capture::{DatagramSource, Next};
use livehps::ouster::decoder::DecodeOptions;
use livehps::ouster::metadata::SensorInfo;
use livehps::ouster::sensors::{SensorEvent, SensorSet};
use livehps::npy::NpyArray;
use livehps::perception::{Perception, PerceptionConfig};
#[test]
fn dbg() {
    let dir = std::path::Path::new("/tmp/pscenes/court");
    let want: u32 = std::env::var("PID").unwrap().parse().unwrap();
    let frames: Vec<u32> = std::env::var("FRAMES").unwrap().split(',').map(|x| x.parse().unwrap()).collect();
    let info = SensorInfo::from_file(&dir.join("metadata.json")).unwrap();
    let mut set = SensorSet::new(vec![info.clone()], DecodeOptions::default()).unwrap();
    let mut reader = PcapReader::open(&dir.join("capture.pcap")).unwrap();
    let mut p = Perception::new(&info, PerceptionConfig::default()).unwrap();
    let max = *frames.iter().max().unwrap();
    // labels: read only needed frames
    let bytes = std::fs::read(dir.join("labels.npy")).unwrap();
    let hdr = 128usize; // write_header_fixed pads
    let n = info.columns_per_frame * info.pixels_per_column;
    let _ = NpyArray::parse;
    let mut k = 0u32;
    loop {
        match reader.next().unwrap() {
            Next::Datagram(d) => set.push(&d, |_, ev| {
                if let SensorEvent::Scan(s) = ev {
                    if k <= max { p.process(s); }
                    if frames.contains(&k) {
                        let lab = &bytes[hdr + k as usize * n * 4..hdr + (k as usize + 1) * n * 4];
                        let l = |i: usize| i32::from_le_bytes([lab[4*i], lab[4*i+1], lab[4*i+2], lab[4*i+3]]);
                        let g = p.geometry();
                        let (mut tot, mut fg, mut gr) = (0, 0, 0);
                        let mut zmin = f32::INFINITY; let mut zmax = f32::NEG_INFINITY;
                        for i in 0..n { if l(g.staggered[i] as usize) == 1000 + want as i32 - 1 { tot += 1; if p.foreground()[i] { fg += 1 } if p.ground()[i] { gr += 1 } let z = g.points[i][2]; zmin = zmin.min(z); zmax = zmax.max(z);} }
                        eprintln!("frame {k}: person {want} pixels {tot} fg {fg} ground {gr} z {zmin:.2}..{zmax:.2} stats {:?}", p.stats());
                        let cl = p.clusters();
                        for c in &cl.clusters {
                            let px = cl.pixels(c);
                            let mine = px.iter().filter(|&&i| l(g.staggered[i as usize] as usize) == 1000 + want as i32 - 1).count();
                            if mine > 0 {
                                let (mut x0, mut x1, mut y0, mut y1) = (f32::INFINITY, f32::NEG_INFINITY, f32::INFINITY, f32::NEG_INFINITY);
                                let mut others = std::collections::BTreeMap::new();
                                for &i in px { let q = g.points[i as usize]; x0 = x0.min(q[0]); x1 = x1.max(q[0]); y0 = y0.min(q[1]); y1 = y1.max(q[1]); *others.entry(l(g.staggered[i as usize] as usize)).or_insert(0) += 1; }
                                let gz = p.ground_model().height_at((x0+x1)/2.0, (y0+y1)/2.0);
                                eprintln!("   cluster len {} mine {mine} z {:.2}..{:.2} x {x0:.2}..{x1:.2} y {y0:.2}..{y1:.2} ground {gz:?} labels {others:?}", c.len, c.min_z, c.max_z);
                            }
                        }
                        for t in p.tracks() { eprintln!("   track {} {:?} n {} c {:?} misses {}", t.id, t.state, t.num_points, t.centroid, t.misses); }
                    }
                    k += 1;
                }
            }),
            Next::Idle => {}
            Next::End => break,
        }
    }
}
