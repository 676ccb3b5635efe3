//! Publishing through iceoryx2: a subscriber receives every frame intact, a subscriber that
//! never reads does not block the publisher, and the message layout is what clients expect.
#![cfg(feature = "ipc")]

use livehps::ipc::{HumanFrame, HumanPublisher, HumanSubscriber, Person, Stats};
use std::time::Duration;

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
    assert_eq!(
        std::mem::size_of::<HumanFrame>(),
        40 + 32 * std::mem::size_of::<Person>()
    );
    // Stats: version 2 appended its counters after version 1's fields, which kept their
    // offsets (8 header bytes, 18 u64 counters, two [f32; 6]); then 13 u64 and 4 u32.
    let st = &l["Stats"]["offsets"];
    assert_eq!(l["layout_version"], 2);
    assert_eq!(st["latency_p99_us"], 8 + 18 * 8 + 24);
    assert_eq!(st["datagrams"], 8 + 18 * 8 + 48);
    assert_eq!(st["init_id"], 8 + 18 * 8 + 48 + 13 * 8 + 12);
    assert_eq!(l["Stats"]["size"], 8 + 18 * 8 + 48 + 13 * 8 + 16);
    assert_eq!(
        st.as_object().map(|o| o.len()),
        Some(39),
        "every Stats field is described"
    );
}
