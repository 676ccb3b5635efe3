//! Where segmentation loses a person's points: runs the perception stage over a simulated
//! capture and sorts every true person pixel (truth.jsonl `pixels`) of every scan into
//! what became of it, and every pixel of the track matched to that person into what it was.
//!
//!   cargo run --release --no-default-features --example perception_diag -- DIR [CONFIG.toml]
//!
//! DIR is a `livehps simulate` output (capture.pcap, metadata.json, truth.jsonl and,
//! optionally, labels.npy: with labels the track's extra pixels are told apart into
//! carried objects, other people and the rest). Writes DIR/diag.csv (one line per person
//! and scan) and prints a per-person summary. A development tool: it allocates freely.

use livehps::capture::pcap::PcapReader;
use livehps::cli::decode::load_metas;
use livehps::ouster::decoder::DecodeOptions;
use livehps::ouster::sensors::{SensorEvent, SensorSet};
use livehps::perception::{Perception, PerceptionConfig, TrackState};
use std::collections::HashMap;
use std::io::{BufRead, Read, Write};
use std::path::PathBuf;

/// What became of a true person pixel.
const CLASSES: [&str; 8] = [
    "track", // in the confirmed track matched to the person
    "other_track",
    "tentative",
    "detection_untracked",
    "cluster_rejected",
    "fg_unclustered",
    "ground",
    "background",
];

#[derive(Default, Clone)]
struct Acc {
    frames: u64,
    missed: u64,
    tentative_frames: u64,
    near: u64,
    px: [u64; 8],
    fp_carried: u64,
    fp_person: u64,
    fp_other: u64,
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let dir = PathBuf::from(args.get(1).ok_or("usage: perception_diag DIR [CONFIG]")?);
    let cfg: PerceptionConfig = match args.get(2) {
        Some(p) => toml::from_str(&std::fs::read_to_string(p)?)?,
        None => PerceptionConfig::default(),
    };
    let verbose = std::env::var_os("DIAG_VERBOSE").is_some();
    let capture = dir.join("capture.pcap");
    let infos = load_metas(&capture, &[]).map_err(|e| e.0)?;
    let mut perception = Perception::new(&infos[0], cfg)?;
    let mut sensors = SensorSet::new(infos, DecodeOptions::default())?;
    let mut reader = PcapReader::open(&capture)?;

    // Truth by frame id: (person id, name, position, pixels).
    type Person = (u32, String, [f32; 2], Vec<u32>);
    let mut truth: HashMap<u32, Vec<Person>> = HashMap::new();
    let mut frame_order: Vec<u32> = Vec::new();
    for line in std::io::BufReader::new(std::fs::File::open(dir.join("truth.jsonl"))?).lines() {
        let v: serde_json::Value = serde_json::from_str(&line?)?;
        let f = v["frame_id"].as_u64().unwrap_or(0) as u32;
        frame_order.push(f);
        let mut ps = Vec::new();
        for q in v["persons"].as_array().cloned().unwrap_or_default() {
            let id = q["track_id"].as_u64().unwrap_or(0) as u32;
            let name = q["name"].as_str().unwrap_or("").to_string();
            let pos = [
                q["joints"][0][0].as_f64().unwrap_or(0.0) as f32,
                q["joints"][0][1].as_f64().unwrap_or(0.0) as f32,
            ];
            let px = livehps::cli::eval::pixel_ids(&q["pixels"]);
            ps.push((id, name, pos, px));
        }
        truth.insert(f, ps);
    }
    // Optional labels (frames x H x W int32, staggered), read in truth order.
    let mut labels = match std::fs::File::open(dir.join("labels.npy")) {
        Ok(f) => {
            let mut r = std::io::BufReader::new(f);
            let (_, shape, _) = livehps::npy::read_header(&mut r)?;
            Some((r, shape[1] * shape[2]))
        }
        Err(_) => None,
    };
    let mut label_frames: HashMap<u32, Vec<i32>> = HashMap::new();
    if let Some((r, n)) = labels.as_mut() {
        let mut buf = vec![0u8; *n * 4];
        for &f in &frame_order {
            if r.read_exact(&mut buf).is_err() {
                break;
            }
            let l: Vec<i32> = buf
                .chunks_exact(4)
                .map(|b| i32::from_le_bytes([b[0], b[1], b[2], b[3]]))
                .collect();
            label_frames.insert(f, l);
        }
    }

    let mut csv = std::io::BufWriter::new(std::fs::File::create(dir.join("diag.csv"))?);
    writeln!(
        csv,
        "frame,person,name,range,truth_px,state,{},hyp_px,fp_carried,fp_person,fp_other",
        CLASSES.join(",")
    )?;
    let mut acc: std::collections::BTreeMap<(u32, String), Acc> = Default::default();
    let mut scan_no = 0u32;
    let mut err: Option<std::io::Error> = None;
    sensors.run_to_end(&mut reader, &mut |sensor: usize, ev: SensorEvent<'_>| {
        let SensorEvent::Scan(s) = ev else { return };
        if sensor != 0 {
            return;
        }
        perception.process(s);
        scan_no += 1;
        let g = perception.geometry();
        let n = g.w * g.h;
        // staggered -> image order
        let mut img = vec![0u32; n];
        for (i, &st) in g.staggered.iter().enumerate() {
            img[st as usize] = i as u32;
        }
        // Per image pixel: class of what holds it.
        let mut track_of = vec![u32::MAX; n];
        let mut tent = vec![false; n];
        let det = perception.detector();
        let mut in_det = vec![false; n];
        for d in &det.detections {
            for &i in det.pixels(d) {
                in_det[i as usize] = true;
            }
        }
        let mut in_cluster = vec![false; n];
        let mut cluster_of = vec![u32::MAX; n];
        let cl = perception.clusters();
        for (k, c) in cl.clusters.iter().enumerate() {
            for &i in cl.pixels(c) {
                in_cluster[i as usize] = true;
                cluster_of[i as usize] = k as u32;
            }
        }
        let fg = perception.foreground();
        let ground = perception.ground();
        let mut track_px: HashMap<u32, Vec<u32>> = HashMap::new();
        for (k, t) in perception.tracks().iter().enumerate() {
            for st in perception.track_pixels(t) {
                let i = img[st as usize] as usize;
                if t.state == TrackState::Confirmed {
                    track_of[i] = k as u32;
                    track_px.entry(k as u32).or_default().push(st);
                } else {
                    tent[i] = true;
                }
            }
        }
        let Some(persons) = truth.get(&s.frame_id) else {
            return;
        };
        let lab = label_frames.get(&s.frame_id);
        for (id, name, pos, px) in persons {
            if px.len() < 10 {
                continue;
            }
            let range = (pos[0] * pos[0] + pos[1] * pos[1]).sqrt();
            // The confirmed track holding most of the person's pixels.
            let mut votes: HashMap<u32, u32> = HashMap::new();
            for &st in px {
                let i = img[st as usize] as usize;
                if track_of[i] != u32::MAX {
                    *votes.entry(track_of[i]).or_default() += 1;
                }
            }
            let best = votes.iter().max_by_key(|(_, v)| **v).map(|(k, _)| *k);
            let mut cls = [0u64; 8];
            let mut tentative_any = false;
            for &st in px {
                let i = img[st as usize] as usize;
                let c = if track_of[i] != u32::MAX && Some(track_of[i]) == best {
                    0
                } else if track_of[i] != u32::MAX {
                    1
                } else if tent[i] {
                    tentative_any = true;
                    2
                } else if in_det[i] {
                    3
                } else if in_cluster[i] {
                    4
                } else if fg[i] {
                    5
                } else if ground[i] {
                    6
                } else {
                    7
                };
                cls[c] += 1;
            }
            if verbose && cls[4] > 0 {
                // The rejected clusters holding the person's pixels: their extent.
                let mut seen: Vec<u32> = Vec::new();
                for &st in px {
                    let i = img[st as usize] as usize;
                    let k = cluster_of[i];
                    if k == u32::MAX || track_of[i] != u32::MAX || in_det[i] || seen.contains(&k) {
                        continue;
                    }
                    seen.push(k);
                    let c = &cl.clusters[k as usize];
                    let cp = cl.pixels(c);
                    let mine = cp
                        .iter()
                        .filter(|&&j| px.binary_search(&g.staggered[j as usize]).is_ok())
                        .count();
                    let others = cp
                        .iter()
                        .filter(|&&j| {
                            let l = lab.map(|l| l[g.staggered[j as usize] as usize]).unwrap_or(-1);
                            (1000..2000).contains(&l) && l != 999 + *id as i32
                        })
                        .count();
                    print!("  [others' px {others}]");
                    {
                        // PCA footprint, as the person test measures it.
                        let n = cp.len() as f32;
                        let (mut mx, mut my) = (0.0f32, 0.0f32);
                        for &j in cp {
                            mx += g.points[j as usize][0] / n;
                            my += g.points[j as usize][1] / n;
                        }
                        let (mut sxx, mut sxy, mut syy) = (0.0f32, 0.0f32, 0.0f32);
                        for &j in cp {
                            let p = g.points[j as usize];
                            sxx += (p[0] - mx).powi(2);
                            sxy += (p[0] - mx) * (p[1] - my);
                            syy += (p[1] - my).powi(2);
                        }
                        let th = 0.5 * (2.0 * sxy).atan2(sxx - syy);
                        let (c, s_) = (th.cos(), th.sin());
                        let (mut a0, mut a1, mut b0, mut b1) = (f32::INFINITY, f32::NEG_INFINITY, f32::INFINITY, f32::NEG_INFINITY);
                        for &j in cp {
                            let p = g.points[j as usize];
                            let a = p[0] * c + p[1] * s_;
                            let b = -p[0] * s_ + p[1] * c;
                            a0 = a0.min(a);
                            a1 = a1.max(a);
                            b0 = b0.min(b);
                            b1 = b1.max(b);
                        }
                        let gzc = perception.ground_model().height_at(mx, my).unwrap_or(f32::NAN);
                        let zmax = cp.iter().map(|&j| g.points[j as usize][2]).fold(f32::NEG_INFINITY, f32::max);
                        let zmin = cp.iter().map(|&j| g.points[j as usize][2]).fold(f32::INFINITY, f32::min);
                        print!("  [pca {:.2} x {:.2}, h {:.2} bottom {:.2}]", a1 - a0, b1 - b0, zmax - gzc, zmin - gzc);
                    }
                    let (mut lo, mut hi) = ([f32::INFINITY; 2], [f32::NEG_INFINITY; 2]);
                    for &j in cp {
                        let p = g.points[j as usize];
                        for a in 0..2 {
                            lo[a] = lo[a].min(p[a]);
                            hi[a] = hi[a].max(p[a]);
                        }
                    }
                    let tc = perception
                        .tracks()
                        .get(best.unwrap_or(0) as usize)
                        .map(|t| t.centroid)
                        .unwrap_or([0.0; 3]);
                    let far = cp
                        .iter()
                        .map(|&j| {
                            let p = g.points[j as usize];
                            ((p[0] - tc[0]).powi(2) + (p[1] - tc[1]).powi(2)).sqrt()
                        })
                        .fold(0.0f32, f32::max);
                    let near = cp
                        .iter()
                        .map(|&j| {
                            let p = g.points[j as usize];
                            ((p[0] - tc[0]).powi(2) + (p[1] - tc[1]).powi(2)).sqrt()
                        })
                        .fold(f32::INFINITY, f32::min);
                    let tpts: Vec<[f32; 3]> = perception
                        .tracks()
                        .get(best.unwrap_or(0) as usize)
                        .map(|t| perception.track_points(t).collect())
                        .unwrap_or_default();
                    let gap = cp
                        .iter()
                        .map(|&j| {
                            let p = g.points[j as usize];
                            tpts.iter()
                                .map(|q| {
                                    ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2))
                                        .sqrt()
                                })
                                .fold(f32::INFINITY, f32::min)
                        })
                        .fold(f32::INFINITY, f32::min);
                    print!("  [from track centroid {near:.2}..{far:.2} m, gap {gap:.2}]");
                    let gz = perception.ground_model().height_at(pos[0], pos[1]).unwrap_or(f32::NAN);
                    println!(
                        "  f{} {} rejected cluster: {} px ({} of the person's {}), z {:.2}..{:.2} above ground, xy extent {:.2} x {:.2}",
                        s.frame_id, name, cp.len(), mine, px.len(), c.min_z - gz, c.max_z - gz,
                        hi[0] - lo[0], hi[1] - lo[1]
                    );
                }
            }
            let (mut fpc, mut fpp, mut fpo, mut hyp) = (0u64, 0u64, 0u64, 0u64);
            if let Some(b) = best {
                let tp: std::collections::HashSet<u32> = px.iter().copied().collect();
                for &st in &track_px[&b] {
                    hyp += 1;
                    if tp.contains(&st) {
                        continue;
                    }
                    match lab.map(|l| l[st as usize]) {
                        Some(l) if l >= 2000 => fpc += 1,
                        Some(l) if l >= 1000 => fpp += 1,
                        _ => fpo += 1,
                    }
                }
            }
            if verbose && fpc > 0 {
                if let Some(b) = best {
                    // The carried object's returns against the person's, across the line
                    // of sight (u), along it (v) and up, from the person's mean.
                    let tp: std::collections::HashSet<u32> = px.iter().copied().collect();
                    let pts = |carried: bool| -> Vec<[f32; 3]> {
                        track_px[&b]
                            .iter()
                            .filter(|st| {
                                let l = lab.map(|l| l[**st as usize]).unwrap_or(-1);
                                if carried { l >= 2000 } else { tp.contains(st) }
                            })
                            .map(|&st| g.points[img[st as usize] as usize])
                            .collect()
                    };
                    let (body, bag) = (pts(false), pts(true));
                    let m = body.iter().fold([0.0f32; 3], |a, p| [a[0] + p[0], a[1] + p[1], a[2] + p[2]]);
                    let m = m.map(|v| v / body.len().max(1) as f32);
                    let r = (m[0] * m[0] + m[1] * m[1]).sqrt().max(1e-3);
                    let (u, v) = ([-m[1] / r, m[0] / r], [m[0] / r, m[1] / r]);
                    let gz = perception.ground_model().height_at(m[0], m[1]).unwrap_or(f32::NAN);
                    let ext = |ps: &Vec<[f32; 3]>| {
                        let mut lo = [f32::INFINITY; 3];
                        let mut hi = [f32::NEG_INFINITY; 3];
                        for p in ps {
                            let q = [
                                (p[0] - m[0]) * u[0] + (p[1] - m[1]) * u[1],
                                (p[0] - m[0]) * v[0] + (p[1] - m[1]) * v[1],
                                p[2] - gz,
                            ];
                            for a in 0..3 {
                                lo[a] = lo[a].min(q[a]);
                                hi[a] = hi[a].max(q[a]);
                            }
                        }
                        format!(
                            "u {:.2}..{:.2} v {:.2}..{:.2} z {:.2}..{:.2}",
                            lo[0], hi[0], lo[1], hi[1], lo[2], hi[2]
                        )
                    };
                    println!(
                        "  f{} {} carried {} px: {} | body {} px: {}",
                        s.frame_id,
                        name,
                        bag.len(),
                        ext(&bag),
                        body.len(),
                        ext(&body)
                    );
                }
            }
            let state = if best.is_some() {
                "tracked"
            } else if tentative_any {
                "tentative"
            } else {
                "missed"
            };
            let _ = writeln!(
                csv,
                "{},{},{},{:.2},{},{},{},{},{},{},{}",
                s.frame_id,
                id,
                name,
                range,
                px.len(),
                state,
                cls.map(|c| c.to_string()).join(","),
                hyp,
                fpc,
                fpp,
                fpo
            );
            let a = acc.entry((*id, name.clone())).or_default();
            a.frames += 1;
            a.missed += u64::from(best.is_none());
            a.tentative_frames += u64::from(best.is_none() && tentative_any);
            if range <= 25.0 {
                a.near += 1;
                for k in 0..8 {
                    a.px[k] += cls[k];
                }
                a.fp_carried += fpc;
                a.fp_person += fpp;
                a.fp_other += fpo;
            }
        }
        let _ = &mut err;
    })?;
    csv.flush()?;
    println!(
        "{:>4} {:<10} {:>6} {:>6} {:>5} {:>6} {:>6}  lost pixels (of all in range): {}",
        "id",
        "name",
        "frames",
        "missed",
        "tent",
        "recall",
        "prec",
        CLASSES[1..].join(" ")
    );
    let mut tot = Acc::default();
    for ((id, name), a) in &acc {
        let all: u64 = a.px.iter().sum();
        let tp = a.px[0];
        let fp = a.fp_carried + a.fp_person + a.fp_other;
        let lost: Vec<String> = (1..8)
            .map(|k| format!("{:.3}", a.px[k] as f64 / all.max(1) as f64))
            .collect();
        println!(
            "{:>4} {:<10} {:>6} {:>6} {:>5} {:>6.3} {:>6.3}  {}  fp carried/person/other {}/{}/{}",
            id,
            name,
            a.frames,
            a.missed,
            a.tentative_frames,
            tp as f64 / all.max(1) as f64,
            tp as f64 / (tp + fp).max(1) as f64,
            lost.join(" "),
            a.fp_carried,
            a.fp_person,
            a.fp_other
        );
        for k in 0..8 {
            tot.px[k] += a.px[k];
        }
        tot.fp_carried += a.fp_carried;
        tot.fp_person += a.fp_person;
        tot.fp_other += a.fp_other;
    }
    let all: u64 = tot.px.iter().sum();
    let lost: Vec<String> = (1..8)
        .map(|k| format!("{}={:.4}", CLASSES[k], tot.px[k] as f64 / all.max(1) as f64))
        .collect();
    println!(
        "total recall {:.4}; lost: {}; fp carried/person/other {}/{}/{} (prec {:.4})",
        tot.px[0] as f64 / all.max(1) as f64,
        lost.join(" "),
        tot.fp_carried,
        tot.fp_person,
        tot.fp_other,
        tot.px[0] as f64
            / (tot.px[0] + tot.fp_carried + tot.fp_person + tot.fp_other).max(1) as f64
    );
    Ok(())
}
