use livehps::ouster::lut::XyzLut;
use livehps::ouster::metadata::synthetic_sensor;
use livehps::ouster::packet::LidarProfile;
use livehps::ouster::scan::LidarScan;
use livehps::perception::synth::{SynthPerson, SynthScene};
use livehps::perception::{Perception, PerceptionConfig};
#[test]
fn dbg() {
    let info = synthetic_sensor("OS-1-64", 64, "1024x10", LidarProfile::Legacy).unwrap();
    let mut scene = SynthScene::yard(15.0);
    scene.slope = [0.08, -0.04];
    let g0 = scene.ground_z(4.0, -4.0);
    let g1 = scene.ground_z(-5.0, 2.0);
    let g2 = scene.ground_z(6.0, 6.0);
    use livehps::perception::synth::Aabb;
    scene.boxes.extend([
        Aabb { min: [4.0, -4.0, g0 - 0.2], max: [4.6, -3.4, g0 + 0.6] },
        Aabb { min: [-5.0, 2.0, g1 - 0.2], max: [-4.9, 2.1, g1 + 3.5] },
        Aabb { min: [6.0, 6.0, g2 - 0.3], max: [10.0, 6.5, g2 + 1.2] },
    ]);
    scene.people = vec![SynthPerson { id: 1, pos: [-3.0, -6.0], vel: [0.0, 1.0], radius: 0.25, height: 1.75 }];
    let lut = XyzLut::new(&info, false);
    let mut p = Perception::new(&info, PerceptionConfig { bg_learn_scans: 0, ..PerceptionConfig::default() }).unwrap();
    let mut scan = LidarScan::new(lut.w, lut.h, LidarProfile::Legacy);
    let mut labels = vec![0u32; lut.w * lut.h];
    for k in 0..30 {
        scene.render(&lut, k as f32 * 0.1, k, &mut scan, &mut labels);
        p.process(&scan);
        if k % 10 == 0 {
            let n = labels.iter().filter(|l| **l == 1).count();
            eprintln!("k {k} pos {:?} truth {n} stats {:?}", scene.people[0].at(k as f32 * 0.1), p.stats());
            for t in p.tracks() { eprintln!("   track {} {:?} n {} c {:?} h {}", t.id, t.state, t.num_points, t.centroid, t.height); }
        }
    }
}
