//! The perception stage end to end on analytic synthetic scans (ray-cast ground, walls,
//! clutter and cylinder people through a real sensor's rays): people found with their own
//! points, ids kept through a side-by-side crossing, clutter and walls never called people,
//! a person standing still for over a minute never absorbed by the background.

use livehps::ouster::lut::XyzLut;
use livehps::ouster::metadata::{SensorInfo, synthetic_sensor};
use livehps::ouster::packet::LidarProfile;
use livehps::ouster::scan::LidarScan;
use livehps::perception::metrics::{
    EvalOptions, HypPerson, MotAccumulator, TrackingReport, TruthPerson,
};
use livehps::perception::synth::{Aabb, SynthPerson, SynthScene};
use livehps::perception::{Perception, PerceptionConfig};

fn person(id: u32, pos: [f32; 2], vel: [f32; 2]) -> SynthPerson {
    SynthPerson {
        id,
        pos,
        vel,
        radius: 0.25,
        height: 1.75,
    }
}

/// Runs `scans` scans at 10 Hz; people are offset in time so that they are absent (far
/// away, outside the walls) during the first `hidden_scans`.
fn run(
    info: &SensorInfo,
    scene: &SynthScene,
    cfg: PerceptionConfig,
    scans: u32,
    score_from: u32,
    mut each: impl FnMut(u32, &Perception),
) -> TrackingReport {
    let lut = XyzLut::new(info, false);
    let mut p = Perception::new(info, cfg).unwrap();
    let mut scan = LidarScan::new(lut.w, lut.h, LidarProfile::Legacy);
    let mut labels = vec![0u32; lut.w * lut.h];
    let mut mot = MotAccumulator::new(EvalOptions::default());
    for k in 0..scans {
        let t = k as f32 * 0.1;
        scene.render(&lut, t, k, &mut scan, &mut labels);
        p.process(&scan);
        each(k, &p);
        if k < score_from {
            continue;
        }
        let truth: Vec<TruthPerson> = scene
            .people
            .iter()
            .map(|sp| {
                let px: Vec<u32> = (0..labels.len() as u32)
                    .filter(|&i| labels[i as usize] == sp.id)
                    .collect();
                TruthPerson {
                    id: sp.id,
                    pos: sp.at(t),
                    num_points: px.len() as u32,
                    pixels: Some(px),
                }
            })
            .collect();
        let hyp: Vec<HypPerson> = p
            .people()
            .filter(|t| t.num_points > 0)
            .map(|t| {
                let mut px: Vec<u32> = p.track_pixels(t).collect();
                px.sort_unstable();
                HypPerson {
                    id: t.id,
                    pos: [t.centroid[0], t.centroid[1]],
                    pixels: px,
                }
            })
            .collect();
        mot.frame(&truth, &hyp);
    }
    mot.report()
}

#[test]
fn walkers_crossing_side_by_side_keep_ids_and_their_points() {
    let info = synthetic_sensor("OS-1-64", 64, "1024x10", LidarProfile::Legacy).unwrap();
    let mut scene = SynthScene::yard(22.0);
    scene.slope = [0.03, 0.01];
    // Learning takes 2 s; the people enter from behind the walls' line after it.
    // A and B pass each other 0.55 m apart (centre to centre: their cylinders almost touch,
    // one cluster), C walks far out at about 18 m.
    scene.people = vec![
        person(1, [-9.0, -4.6], [1.5, 0.2]),
        person(2, [9.0, -4.05], [-1.5, 0.2]),
        person(3, [14.0, 10.0], [0.0, -1.2]),
    ];
    // Keep them outside during learning by starting the clock 2 s in: positions above are
    // at t = 2 s.
    for sp in &mut scene.people {
        sp.pos = [sp.pos[0] - 2.0 * sp.vel[0], sp.pos[1] - 2.0 * sp.vel[1]];
    }
    // Learning sees them walking in the open, which the model sees past; score from 3 s.
    let r = run(
        &info,
        &scene,
        PerceptionConfig::default(),
        110,
        30,
        |_, _| {},
    );
    eprintln!("{}", serde_json::to_string_pretty(&r).unwrap());
    assert_eq!(r.id_switches, 0);
    assert_eq!(r.false_positives, 0);
    assert_eq!(r.mostly_tracked, 3);
    assert!(r.mota >= 0.95, "MOTA {}", r.mota);
    assert!(
        r.min_person_precision.unwrap() >= 0.95,
        "{:?}",
        r.min_person_precision
    );
    assert!(
        r.min_person_recall.unwrap() >= 0.95,
        "{:?}",
        r.min_person_recall
    );
    for pr in &r.per_person {
        assert_eq!(pr.track_ids, 1, "person {} got several tracks", pr.id);
    }
}

#[test]
fn without_background_ground_walls_and_clutter_are_not_people_on_a_slope() {
    let info = synthetic_sensor("OS-1-64", 64, "1024x10", LidarProfile::Legacy).unwrap();
    let mut scene = SynthScene::yard(15.0);
    scene.slope = [0.08, -0.04];
    let gz = |s: &SynthScene, x: f32, y: f32| s.ground_z(x, y);
    let g0 = gz(&scene, 4.0, -4.0);
    let g1 = gz(&scene, -5.0, 2.0);
    let g2 = gz(&scene, 6.0, 6.0);
    scene.boxes.extend([
        // A crate 0.6 m tall, a 3.5 m pole, a 1.2 m tall 4 m long hedge.
        Aabb {
            min: [4.0, -4.0, g0 - 0.2],
            max: [4.6, -3.4, g0 + 0.6],
        },
        Aabb {
            min: [-5.0, 2.0, g1 - 0.2],
            max: [-4.9, 2.1, g1 + 3.5],
        },
        Aabb {
            min: [6.0, 6.0, g2 - 0.3],
            max: [10.0, 6.5, g2 + 1.2],
        },
    ]);
    scene.people = vec![person(1, [-3.0, -6.0], [0.0, 1.0])];
    // No learning: every return is foreground, so only ground removal and the person test
    // stand between the scene and false people.
    let cfg = PerceptionConfig {
        bg_learn_scans: 0,
        ..PerceptionConfig::default()
    };
    let mut max_people = 0;
    let r = run(&info, &scene, cfg, 30, 5, |_, p| {
        max_people = max_people.max(p.people().count())
    });
    eprintln!("{}", serde_json::to_string_pretty(&r).unwrap());
    assert_eq!(max_people, 1);
    assert_eq!(r.false_positives, 0);
    assert_eq!(r.mostly_tracked, 1);
    assert!(
        r.min_person_recall.unwrap() >= 0.9,
        "{:?}",
        r.min_person_recall
    );
}

#[test]
fn a_person_standing_still_for_over_a_minute_stays_tracked() {
    let info = synthetic_sensor("OS-1-32", 32, "512x10", LidarProfile::Legacy).unwrap();
    let mut scene = SynthScene::yard(12.0);
    // Walks in after learning (3 m in 3 s) and then stands for 65 s: modelled as a second,
    // motionless person appearing where the walker stops.
    let walk = person(1, [-8.0, 0.0], [1.0, 0.0]);
    scene.people = vec![walk];
    let lut = XyzLut::new(&info, false);
    let mut p = Perception::new(&info, PerceptionConfig::default()).unwrap();
    let mut scan = LidarScan::new(lut.w, lut.h, LidarProfile::Legacy);
    let mut labels = vec![0u32; lut.w * lut.h];
    let mut ids = Vec::new();
    let (walk_until, stand_until) = (50u32, 50 + 650);
    for k in 0..stand_until {
        let t = (k.min(walk_until)) as f32 * 0.1;
        scene.render(&lut, t, k, &mut scan, &mut labels);
        p.process(&scan);
        if k >= walk_until {
            let people: Vec<u32> = p
                .people()
                .filter(|t| t.num_points > 0)
                .map(|t| t.id)
                .collect();
            assert_eq!(people.len(), 1, "scan {k}: {people:?}");
            ids.push(people[0]);
        }
    }
    assert!(
        ids.iter().all(|&i| i == ids[0]),
        "id changed while standing"
    );
}

#[test]
fn people_in_view_from_the_start_are_tracked_during_learning() {
    // Two walkers in the yard from the first scan. Learning takes 2 s (20 scans); before,
    // nobody was reported until three scans after it (scan 23). They must be confirmed in
    // the first half of it (measured: scan 11, once the pixels ahead of them have settled
    // for 5 scans and the track has 3 hits) and stay tracked under one id each.
    let info = synthetic_sensor("OS-1-64", 64, "1024x10", LidarProfile::Legacy).unwrap();
    let mut scene = SynthScene::yard(15.0);
    scene.people = vec![
        person(1, [-6.0, -5.0], [1.2, 0.0]),
        person(2, [5.0, 6.0], [0.0, -1.0]),
    ];
    let mut first_seen = [None; 2];
    let r = run(
        &info,
        &scene,
        PerceptionConfig::default(),
        40,
        10,
        |k, p| {
            for t in p.people().filter(|t| t.num_points > 0) {
                for (j, sp) in scene.people.iter().enumerate() {
                    let at = sp.at(k as f32 * 0.1);
                    if (t.centroid[0] - at[0]).hypot(t.centroid[1] - at[1]) < 0.7
                        && first_seen[j].is_none()
                    {
                        first_seen[j] = Some(k);
                    }
                }
            }
        },
    );
    eprintln!(
        "first seen {first_seen:?}; {}",
        serde_json::to_string_pretty(&r).unwrap()
    );
    for (j, f) in first_seen.iter().enumerate() {
        assert!(
            f.is_some_and(|k| k <= 12),
            "person {} first tracked at {f:?}",
            j + 1
        );
    }
    assert_eq!(r.false_positives, 0);
    assert_eq!(r.id_switches, 0);
    assert_eq!(r.mostly_tracked, 2);
}
