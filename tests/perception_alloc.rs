//! The perception stage allocates nothing per scan in steady state: background, ground,
//! clustering, person test (with splits), tracking (births, deaths, coasting) and windows all
//! run in buffers sized at construction. Its own test binary, because it replaces the global
//! allocator with one that counts (on this test's thread only).

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicU64, Ordering};

use livehps::ouster::lut::XyzLut;
use livehps::ouster::metadata::synthetic_sensor;
use livehps::ouster::packet::LidarProfile;
use livehps::ouster::scan::LidarScan;
use livehps::perception::synth::{SynthCarried, SynthPerson, SynthScene};
use livehps::perception::{Perception, PerceptionConfig};

struct Counting;

static ALLOCATIONS: AtomicU64 = AtomicU64::new(0);

thread_local! {
    static COUNTING: Cell<bool> = const { Cell::new(false) };
}

fn note() {
    if COUNTING.with(Cell::get) {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
    }
}

// SAFETY: forwards to the system allocator unchanged; only counts.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        note();
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        note();
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        note();
        unsafe { System.realloc(ptr, layout, new_size) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn steady_state_scans_allocate_nothing() {
    let info = synthetic_sensor("OS-1-64", 64, "1024x10", LidarProfile::Legacy).unwrap();
    let lut = XyzLut::new(&info, false);
    let mut scene = SynthScene::yard(14.0);
    let p = |id, pos, vel| SynthPerson {
        id,
        pos,
        vel,
        radius: 0.25,
        height: 1.75,
    };
    // Walkers who cross side by side (merged clusters, track-seeded splits), one who walks
    // behind a wall and back out (coasting, re-identification), and one who walks out of
    // the yard (track death) while another walks in later (birth into a reused slot).
    scene.people = vec![
        p(1, [-10.0, -3.0], [1.2, 0.0]),
        p(2, [10.0, -2.5], [-1.2, 0.0]),
        p(3, [5.0, 8.0], [0.0, -1.0]),
        p(4, [-4.0, 4.0], [0.0, 1.5]),
        p(5, [-30.0, 6.0], [3.0, 0.0]),
    ];
    // The first walker carries a case on the side facing the sensor, a little ahead of them
    // and clustered with them (split off once seen for a few scans: see
    // `perception::carried`).
    scene.carried.push(SynthCarried {
        carrier: 0,
        min: [0.25, 0.15, 0.5],
        max: [0.5, 0.45, 0.9],
        label: 99,
    });
    scene.boxes.push(livehps::perception::synth::Aabb {
        min: [3.0, 1.0, -2.0],
        max: [7.0, 1.3, 1.0],
    });
    let mut perception = Perception::new(&info, PerceptionConfig::default()).unwrap();
    let mut scan = LidarScan::new(lut.w, lut.h, LidarProfile::Legacy);
    let mut labels = vec![0u32; lut.w * lut.h];
    let (warm, measured) = (40u32, 120u32);
    let mut max_people = 0;
    let mut births = 0;
    let mut last_ids = Vec::new();
    let mut carried = 0;
    for k in 0..warm + measured {
        scene.render(&lut, k as f32 * 0.1, k, &mut scan, &mut labels);
        COUNTING.with(|c| c.set(k >= warm));
        perception.process(&scan);
        COUNTING.with(|c| c.set(false));
        carried += perception.stats().carried_points * u32::from(k >= warm);
        let ids: Vec<u32> = perception.people().map(|t| t.id).collect();
        births += ids.iter().filter(|i| !last_ids.contains(*i)).count();
        max_people = max_people.max(ids.len());
        last_ids = ids;
        let _ = perception.windows().map(|w| w.len()).sum::<usize>();
    }
    // The scene did exercise what it is meant to: several people, births during the
    // measured scans as well as before.
    assert!(max_people >= 4, "{max_people}");
    assert!(births >= 5, "{births}");
    assert!(carried > 0, "the case was never split off");
    assert_eq!(
        ALLOCATIONS.load(Ordering::Relaxed),
        0,
        "allocations in {measured} steady-state scans"
    );
}
