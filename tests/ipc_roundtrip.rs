//! Publishing through iceoryx2: a subscriber receives every frame intact, a subscriber that
//! never reads does not block the publisher, the frame code and sensor_to_world of a world-frame
//! scan and the stats' mount arrive intact, and the message layout is what clients expect.
#![cfg(feature = "ipc")]

use livehps::ipc::types::{FRAME_WORLD, IDENTITY4, frame_name, mount_source_name};
use livehps::ipc::{HumanFrame, HumanPublisher, HumanSubscriber, LAYOUT_VERSION, Person, Stats};
use std::time::Duration;

#[path = "support/mount.rs"]
mod mount;
use mount::tilted;

fn frame(i: u64) -> HumanFrame {
    let mut f = HumanFrame::EMPTY;
    f.frame_id = i;
    f.sensor_id = 992;
    f.n_persons = 2;
    for k in 0..2 {
        let mut p = Person::ZERO;
        p.track_id = 10 + k;
        p.num_points = 300 + i as u32;
        p.translation = [i as f32, k as f32, 1.0];
        p.joints[23] = [0.5, 0.25, i as f32];
        f.persons[k as usize] = p;
    }
    f
}

#[test]
fn frames_arrive_intact_and_a_stuck_subscriber_never_blocks() {
    let sensor = format!("test-{}", std::process::id());
    let mut publisher = HumanPublisher::new(&sensor, true).unwrap();
    let reader = HumanSubscriber::new(&sensor).unwrap();
    // Subscribes and never reads: the publisher must keep going regardless.
    let _stuck = HumanSubscriber::new(&sensor).unwrap();
    let mut got = Vec::new();
    for i in 0..200u64 {
        assert!(publisher.publish_humans(&frame(i)), "publish {i}");
        if i % 4 == 3 {
            reader
                .wait(
                    Duration::from_millis(100),
                    |f| {
                        got.push((
                            f.frame_id,
                            f.n_persons,
                            f.persons[1].translation,
                            f.persons[1].joints[23],
                        ))
                    },
                    |_| {},
                )
                .unwrap();
        }
    }
    let ids: Vec<u64> = got.iter().map(|g| g.0).collect();
    assert_eq!(
        ids,
        (0..200).collect::<Vec<_>>(),
        "a reading subscriber sees every frame"
    );
    assert!(
        got.iter()
            .all(|g| g.1 == 2 && g.2 == [g.0 as f32, 1.0, 1.0] && g.3 == [0.5, 0.25, g.0 as f32])
    );
    let mut stats = Stats::default();
    stats.frames_published = 200;
    assert!(publisher.publish_stats(&stats));
    let mut seen = 0;
    reader
        .wait(
            Duration::from_millis(100),
            |_| {},
            |s| seen = s.frames_published,
        )
        .unwrap();
    assert_eq!(seen, 200);
    assert_eq!(publisher.failures, 0);
}

#[test]
fn layout_is_stable_and_described() {
    let l = livehps::ipc::types::layout_json();
    assert_eq!(l["Person"]["size"], std::mem::size_of::<Person>());
    assert_eq!(l["HumanFrame"]["offsets"]["persons"], 40);
    assert_eq!(
        std::mem::size_of::<Person>(),
        16 + 24 * 12 + 24 * 36 + 40 + 12 + 24 * 12
    );
    // HumanFrame: version 3 appended the frame code, the mount source and the 4x4
    // sensor_to_world after the persons, which kept their offsets.
    let persons_end = 40 + 32 * std::mem::size_of::<Person>();
    let hf = &l["HumanFrame"]["offsets"];
    assert_eq!(hf["frame"], persons_end);
    assert_eq!(hf["mount_source"], persons_end + 4);
    assert_eq!(hf["sensor_to_world"], persons_end + 8);
    assert_eq!(std::mem::size_of::<HumanFrame>(), persons_end + 8 + 64);
    assert_eq!(l["HumanFrame"]["size"], persons_end + 8 + 64);
    assert_eq!(
        hf.as_object().map(|o| o.len()),
        Some(10),
        "every HumanFrame field is described"
    );
    // Stats: version 2 appended its counters after version 1's fields, which kept their
    // offsets (8 header bytes, 18 u64 counters, two [f32; 6]); then 13 u64 and 4 u32.
    // Version 3 appended the mount: 10 four-byte fields and a [f32; 16].
    let st = &l["Stats"]["offsets"];
    assert_eq!(l["layout_version"], 3);
    assert_eq!(st["latency_p99_us"], 8 + 18 * 8 + 24);
    assert_eq!(st["datagrams"], 8 + 18 * 8 + 48);
    assert_eq!(st["init_id"], 8 + 18 * 8 + 48 + 13 * 8 + 12);
    let v2 = 8 + 18 * 8 + 48 + 13 * 8 + 16;
    assert_eq!(st["mount_height_m"], v2);
    assert_eq!(st["mount_source"], v2 + 12);
    assert_eq!(st["mount_imu_ground_deg"], v2 + 36);
    assert_eq!(st["mount_sensor_to_world"], v2 + 40);
    assert_eq!(l["Stats"]["size"], v2 + 40 + 64);
    assert_eq!(std::mem::size_of::<Stats>(), v2 + 40 + 64);
    assert_eq!(
        st.as_object().map(|o| o.len()),
        Some(50),
        "every Stats field is described"
    );
}

#[test]
fn a_world_frame_and_its_transform_arrive_and_lead_back_to_the_sensor_frame() {
    let sensor = format!("test-mount-{}", std::process::id());
    let mut publisher = HumanPublisher::new(&sensor, false).unwrap();
    let reader = HumanSubscriber::new(&sensor).unwrap();
    let m = tilted();
    let pose = m.pose();
    // A person 6 m ahead of the sensor, seen in the sensor frame, published in the world frame.
    let pelvis_sensor = [6.0f32, 0.5, -3.1];
    let head_sensor = [6.1f32, 0.45, -2.5];
    let mut f = frame(7);
    f.set_mount(&m);
    f.persons[0].translation = pose.apply(pelvis_sensor);
    f.persons[0].joints[0] = pose.apply(pelvis_sensor);
    f.persons[0].joints[15] = pose.apply(head_sensor);
    assert_ne!(f.sensor_to_world, IDENTITY4);
    let mut stats = Stats::default();
    stats.set_mount(&m);
    stats.frames_published = 1;
    assert!(publisher.publish_humans(&f));
    assert!(publisher.publish_stats(&stats));
    let (mut got, mut got_stats) = (None, None);
    let deadline = std::time::Instant::now() + Duration::from_secs(2);
    while (got.is_none() || got_stats.is_none()) && std::time::Instant::now() < deadline {
        reader
            .wait(
                Duration::from_millis(100),
                |g| got = Some(*g),
                |s| got_stats = Some(*s),
            )
            .unwrap();
    }
    let g = got.expect("the frame arrives");
    assert_eq!(g.layout_version, LAYOUT_VERSION);
    assert_eq!((g.frame, frame_name(g.frame)), (FRAME_WORLD, "world"));
    assert_eq!(mount_source_name(g.mount_source), "imu+ground");
    assert_eq!(g.sensor_to_world, m.sensor_to_world, "bit for bit");
    assert_eq!(g.sensor_to_world[11], 4.0);
    for (world, sensor) in [
        (g.persons[0].joints[0], pelvis_sensor),
        (g.persons[0].joints[15], head_sensor),
        (g.persons[0].translation, pelvis_sensor),
    ] {
        let back = g.to_sensor(world);
        for k in 0..3 {
            assert!((back[k] - sensor[k]).abs() < 1e-5, "{back:?} vs {sensor:?}");
        }
    }
    // The JSON of `livehps echo --json` carries the same.
    let j = livehps::ipc::json::frame_json(&g);
    assert_eq!(j["frame"], "world");
    assert_eq!(j["sensor_to_world"][11], 4.0);
    let s = got_stats.expect("the stats arrive");
    assert_eq!(
        (s.mount_height_m, s.mount_pitch_deg, s.mount_roll_deg),
        (4.0, 6.0, -2.0)
    );
    assert_eq!(mount_source_name(s.mount_source), "imu+ground");
    assert_eq!((s.mount_confident, s.mount_ground_inliers), (1, 1234));
    assert_eq!(
        (s.mount_ground_candidates, s.mount_imu_samples),
        (1500, 400)
    );
    assert_eq!(
        (s.mount_ground_rms_m, s.mount_imu_ground_deg),
        (0.012, 0.25)
    );
    assert_eq!(s.mount_sensor_to_world, m.sensor_to_world);
    assert_eq!(publisher.failures, 0);
}
