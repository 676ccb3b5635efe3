//! The bundled scenes load and validate, and the committed demo capture decodes into complete
//! scans whose truth pixels all carry returns.

use livehps::capture::pcap::PcapReader;
use livehps::capture::{DatagramSource, Next};
use livehps::ouster::decoder::DecodeOptions;
use livehps::ouster::metadata::SensorInfo;
use livehps::ouster::sensors::{SensorEvent, SensorSet};
use livehps::sim::frame::scene_sensor;
use livehps::sim::scene::SceneSpec;
use std::path::PathBuf;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

#[test]
fn bundled_scenes_load_with_the_people_the_issue_asks_for() {
    for (name, people) in [
        ("walkway", 3),
        ("court", 7),
        ("crowd", 17),
        ("far", 1),
        ("demo", 3),
        ("test-small", 2),
    ] {
        let s = SceneSpec::load(&root().join(format!("scenes/{name}.toml"))).unwrap();
        assert_eq!(s.people.len(), people, "{name}");
        scene_sensor(&s).unwrap();
        for p in &s.people {
            if let Some(c) = &p.clip {
                assert!(
                    c.exists() || !root().join("../shared").exists(),
                    "{name}: clip {} missing",
                    c.display()
                );
            }
        }
    }
    let w = SceneSpec::load(&root().join("scenes/walkway.toml")).unwrap();
    assert!(
        w.people.iter().any(|p| p.carry.is_some()),
        "walkway: one person carries a bag"
    );
}

#[test]
fn committed_demo_decodes_and_its_truth_points_are_returns() {
    let dir = root().join("data/demo/walkway");
    let info = SensorInfo::from_file(&dir.join("metadata.json")).unwrap();
    let w = info.columns_per_frame;
    let mut set = SensorSet::new(vec![info], DecodeOptions::default()).unwrap();
    let mut reader = PcapReader::open(dir.join("capture.pcap")).unwrap();
    let mut scans = Vec::new();
    let mut on = |_: usize, ev: SensorEvent<'_>| {
        if let SensorEvent::Scan(s) = ev {
            scans.push((s.frame_id, s.complete, s.range.to_vec()));
        }
    };
    loop {
        match reader.next().unwrap() {
            Next::Datagram(d) => set.push(&d, &mut on),
            Next::Idle => continue,
            Next::End => break,
        }
    }
    set.flush(&mut on);
    let truth: Vec<serde_json::Value> = std::fs::read_to_string(dir.join("truth.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(scans.len(), 42);
    assert_eq!(truth.len(), 42);
    for ((fid, complete, range), t) in scans.iter().zip(&truth) {
        assert!(*complete);
        assert_eq!(t["frame_id"].as_u64().unwrap(), *fid as u64);
        for p in t["persons"].as_array().unwrap() {
            let px = p["pixels"].as_array().unwrap();
            assert_eq!(px.len() as u64, p["num_points"].as_u64().unwrap());
            for i in px {
                let i = i.as_u64().unwrap() as usize;
                assert_ne!(
                    range[i],
                    0,
                    "frame {fid}: truth pixel {i} (col {}) has no return",
                    i % w
                );
            }
        }
    }
}
