//! No person track on the static real captures of ../shared/captures/ouster-sdk (rooms and
//! streets without anyone walking). Each capture holds one to three scans, so they are
//! replayed in a loop for 10 s of scans (new frame ids and timestamps each pass): the
//! background is learned over the first 2 s, and for the remaining 8 s nothing may be
//! confirmed as a person. One of them (OS-1-128 lb_n3) is of a moving sensor: about 18% of
//! its pixels change by more than 30 cm from scan to scan, which the stage must recognise as
//! a changed view (it relearns) rather than report clutter as people.

use livehps::capture::pcap::PcapReader;
use livehps::capture::{DatagramSource, Next};
use livehps::ouster::decoder::DecodeOptions;
use livehps::ouster::metadata::SensorInfo;
use livehps::ouster::scan::LidarScan;
use livehps::ouster::sensors::{SensorEvent, SensorSet};
use livehps::perception::{Perception, PerceptionConfig};
use std::path::PathBuf;

/// Capture and metadata pairs, as tests/ouster_reference.rs pairs them (lidar captures only).
const PAIRS: &[(&str, &str)] = &[
    (
        "OS-0-32-U1_v2.2.0_1024x10.pcap",
        "OS-0-32-U1_v2.2.0_1024x10.json",
    ),
    (
        "OS-1-128_767798045_1024x10_20230712_120049.pcap",
        "OS-1-128_767798045_1024x10_20230712_120049.json",
    ),
    (
        "OS-1-128_v2.3.0_1024x10_lb_n3.pcap",
        "OS-1-128_v2.3.0_1024x10.json",
    ),
    (
        "OS-1-32-G_v2.1.1_1024x10.pcap",
        "OS-1-32-G_v2.1.1_1024x10.json",
    ),
    (
        "OS-1-64_1024x10_fw20.pcap",
        "OS-1-64_sensor_config_reduced.json",
    ),
    (
        "OS-2-128-U1_v2.3.0_1024x10.pcap",
        "OS-2-128-U1_v2.3.0_1024x10.json",
    ),
    ("crc_test.pcap", "crc_test.json"),
    ("shot_limiting_test.pcap", "shot_limiting_test.json"),
    ("windowed_frame1.pcap", "windowed_frame1_0.json"),
    ("windowed_frame2.pcap", "windowed_frame2_0.json"),
];

fn captures() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/captures/ouster-sdk")
}

fn decode(pcap: &str, meta: &str) -> (SensorInfo, Vec<LidarScan>) {
    let dir = captures();
    let info = SensorInfo::from_file(&dir.join(meta)).unwrap_or_else(|e| panic!("{e}"));
    let mut set = SensorSet::new(vec![info.clone()], DecodeOptions::default()).unwrap();
    let mut reader = PcapReader::open(&dir.join(pcap)).unwrap_or_else(|e| panic!("{e}"));
    let mut scans = Vec::new();
    loop {
        match reader.next().unwrap_or_else(|e| panic!("{pcap}: {e}")) {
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
    (info, scans)
}

/// Most confirmed tracks at once over 10 s of the capture's scans on a loop.
fn max_people(info: &SensorInfo, scans: &[LidarScan], cfg: PerceptionConfig) -> (usize, u32) {
    let mut p = Perception::new(info, cfg).unwrap();
    let (mut most, mut detections) = (0, 0);
    let mut scan = scans[0].clone();
    for k in 0..100u32 {
        let src = &scans[k as usize % scans.len()];
        scan.clone_from(src);
        scan.frame_id = k;
        for (t, r) in scan.timestamp.iter_mut().zip(&scan.received) {
            if *r {
                *t = 1_000_000_000 + k as u64 * 100_000_000;
            }
        }
        p.process(&scan);
        most = most.max(p.people().count());
        detections += p.stats().detections;
    }
    (most, detections)
}

#[test]
fn static_real_captures_have_no_person_tracks() {
    let mut checked = 0;
    for (pcap, meta) in PAIRS {
        let (info, scans) = decode(pcap, meta);
        assert!(!scans.is_empty(), "{pcap}: no scans");
        let (most, detections) = max_people(&info, &scans, PerceptionConfig::default());
        // Without the background model only ground removal and the person test stand
        // between the clutter of a real scene and a false person: reported, not asserted.
        let no_bg = PerceptionConfig {
            bg_learn_scans: 0,
            bg_relearn_fraction: 0.0,
            ..PerceptionConfig::default()
        };
        let (most_no_bg, _) = max_people(&info, &scans, no_bg);
        eprintln!(
            "{pcap}: {} scans {}x{}: people {most} (detections {detections}); without background model: {most_no_bg}",
            scans.len(),
            info.columns_per_frame,
            info.pixels_per_column
        );
        assert_eq!(most, 0, "{pcap}: a person track on a static capture");
        checked += 1;
    }
    assert_eq!(checked, PAIRS.len());
}
