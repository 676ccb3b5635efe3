//! The daemon's mode-change detector ([`livehps::daemon::link::Fit`]) on real packets: the
//! same scene captured at 512x10 and 1024x10 (same profile and beams, so every packet is
//! accepted whichever metadata decodes it). A decoder whose metadata matches the stream, even
//! with 10% of its packets lost, has good scans and nothing suspect; one that runs the other
//! mode gets misfits (packets of frames already complete, or scans half full) and no good
//! scan after the first, which is what sends the daemon back to the metadata.
#![cfg(all(feature = "ipc", feature = "inference"))]

mod daemon_support;

use livehps::capture::pcap::PcapReader;
use livehps::capture::{DatagramSource, Next};
use livehps::daemon::link::Fit;
use livehps::ouster::decoder::{DecodeOptions, SensorDecoder};
use livehps::ouster::metadata::SensorInfo;
use std::path::Path;
use std::time::{Duration, Instant};

struct Outcome {
    scans: u64,
    /// Packets after which the fit had seen a good scan (last_good moved).
    good: u64,
    suspect: u64,
    accepted: u64,
    /// What the daemon asks before re-reading the metadata (with no time limit here).
    misfits: bool,
}

/// Decodes the lidar packets of `pcap` (but those `lose` picks by their 1-based index) with
/// `meta`'s decoder.
fn feed(pcap: &Path, meta: &Path, lose: impl Fn(u64) -> bool) -> Outcome {
    let info = SensorInfo::from_file(meta).expect("metadata");
    let port = info.udp_port_lidar;
    let opts = DecodeOptions {
        // Both captures come from one simulated sensor: the same init_id anyway.
        check_init_id: false,
        ..DecodeOptions::default()
    };
    let mut dec = SensorDecoder::new(info, opts);
    let t0 = Instant::now();
    let mut fit = Fit::new(t0);
    let mut r = PcapReader::open(pcap).expect("capture");
    let (mut n, mut scans, mut good) = (0u64, 0u64, 0u64);
    // A clock one tick per packet, so that each good scan moves last_good.
    let mut now = t0;
    loop {
        let d = match r.next().expect("read") {
            Next::Datagram(d) => d,
            Next::Idle => continue,
            Next::End => break,
        };
        if d.dst.port() != port {
            continue;
        }
        n += 1;
        if lose(n) {
            continue;
        }
        now += Duration::from_millis(1);
        let before = fit.last_good;
        fit.decode(&mut dec, d.payload, now, |_| scans += 1)
            .expect("the packet layout matches either metadata");
        if fit.last_good != before {
            good += 1;
        }
    }
    Outcome {
        scans,
        good,
        suspect: fit.suspect,
        accepted: dec.stats().accepted_lidar,
        misfits: fit.misfits(now, Duration::ZERO),
    }
}

#[test]
fn fit_tells_a_mode_change_from_packet_loss() {
    let (pcap_512, meta_512) = daemon_support::capture();
    let (pcap_1024, meta_1024) = daemon_support::capture_in_mode("1024x10");

    let same = feed(&pcap_512, &meta_512, |_| false);
    assert!(same.scans >= 4, "{} scans", same.scans);
    assert_eq!(
        (same.suspect, same.good),
        (0, same.scans),
        "matching metadata"
    );
    assert!(!same.misfits);

    // 10% loss: scans are partial but good; nothing suspect at the end.
    let lossy = feed(&pcap_512, &meta_512, |n| n % 10 == 0);
    assert!(
        lossy.good + 1 >= lossy.scans,
        "{} good of {}",
        lossy.good,
        lossy.scans
    );
    assert_eq!(lossy.suspect, 0, "10% loss is no mode change");
    assert!(!lossy.misfits);

    // Bursts that take the second half of every other frame (32 packets a frame): those
    // scans look narrow, but good ones come between, so it is no mode change either.
    let bursts = feed(&pcap_512, &meta_512, |n| {
        (17..=32).contains(&((n - 1) % 64 + 1))
    });
    eprintln!(
        "bursts: {} scans, {} good, suspect {}",
        bursts.scans, bursts.good, bursts.suspect
    );
    assert!(
        bursts.good >= 2 && bursts.good < bursts.scans,
        "{} good of {}",
        bursts.good,
        bursts.scans
    );
    assert!(!bursts.misfits, "bursty loss taken for a mode change");

    eprintln!(
        "same mode: {} scans, {} good; 10% loss: {} scans, {} good",
        same.scans, same.good, lossy.scans, lossy.good
    );
    let wide = feed(&pcap_1024, &meta_512, |_| false);
    let narrow = feed(&pcap_512, &meta_1024, |_| false);
    for (what, o) in [
        ("1024x10 stream, 512x10 decoder", &wide),
        ("512x10 stream, 1024x10 decoder", &narrow),
    ] {
        eprintln!(
            "{what}: {} scans, {} good, suspect {}",
            o.scans, o.good, o.suspect
        );
        assert!(o.accepted > 0 && o.scans >= 4, "{what}: {} scans", o.scans);
        // At most the very first scan looks fine (the first half of a wide frame fills a
        // narrow scan before anything misfits).
        assert!(o.good <= 1, "{what}: {} good scans of {}", o.good, o.scans);
        assert!(
            o.suspect >= o.scans - 1,
            "{what}: suspect {} of {} scans",
            o.suspect,
            o.scans
        );
        assert!(o.misfits, "{what}: the daemon would re-read the metadata");
    }
}
