//! Steady state of the streaming pipeline (its own test binary: the allocation counter is
//! global, so no other test may run beside it).
#![cfg(all(feature = "ipc", feature = "inference"))]

use livehps::pipeline::{Pipeline, PipelineConfig};
use std::path::PathBuf;

#[path = "support/pipeline_alloc.rs"]
mod support;
use std::sync::atomic::Ordering;
use support::{ALLOCS, Counting, LIVE, demo_scans};

#[global_allocator]
static A: Counting = Counting;

/// The streaming path (encoder per new frame, heads per scan): scans without people allocate
/// nothing (the caches and queues are preallocated), scans with people allocate exactly as
/// much on every pass (tract's per-run allocations), and memory does not grow.
#[test]
fn streaming_allocations_are_zero_or_constant() {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let model = root.join("target/inference-ref/model.onnx");
    if livehps::pipeline::split_pair(&model).is_none() {
        assert!(
            std::env::var_os("LIVEHPS_REQUIRE_REFERENCE").is_none(),
            "{}: no streaming files beside it",
            model.display()
        );
        eprintln!("skipping: no streaming files beside {}", model.display());
        return;
    }
    let (info, scans) = demo_scans(&root);
    let cfg = PipelineConfig {
        model,
        ..PipelineConfig::default()
    };
    let mut p = Pipeline::new(&info, &cfg).unwrap();
    // Per scan: (people, frames encoded, shapes estimated) -> allocations. tract's count per
    // run depends on the batch sizes, hence on these three; the same key must always cost the
    // same (the shape schedule's phase differs from pass to pass, so scans are compared by key).
    let pass = |p: &mut Pipeline| -> Vec<((u32, usize, usize), u64)> {
        scans
            .iter()
            .map(|s| {
                let before = ALLOCS.load(Ordering::Relaxed);
                let n = p.process(s).unwrap().n_persons;
                let allocs = ALLOCS.load(Ordering::Relaxed) - before;
                let enc = p.encoded_frames().unwrap_or(usize::MAX);
                ((n, enc, p.shape_estimates().unwrap_or(usize::MAX)), allocs)
            })
            .collect()
    };
    let _warm = pass(&mut p);
    let live_after_warmup = LIVE.load(Ordering::Relaxed);
    let a = pass(&mut p);
    let b = pass(&mut p);
    assert!(a.iter().any(|x| x.0.0 > 0), "the demo has people");
    let mut cost = std::collections::HashMap::new();
    for (i, &(key, allocs)) in a.iter().chain(&b).enumerate() {
        assert_ne!(key.1, usize::MAX, "scan {i}: the streaming path runs");
        if key.0 == 0 {
            assert_eq!(
                allocs, 0,
                "scan {i} without people allocated {allocs} times"
            );
        } else {
            assert!(
                allocs > 0,
                "scan {i}: tract allocates per run; counting works"
            );
        }
        let c = *cost.entry(key).or_insert(allocs);
        assert_eq!(
            c, allocs,
            "scan {i} {key:?}: {allocs} allocations, before {c}"
        );
    }
    assert!(
        a.iter().any(|x| x.0.2 < x.0.0 as usize),
        "some scans run the pose head only"
    );
    let live = LIVE.load(Ordering::Relaxed);
    assert!(
        live <= live_after_warmup + 64 * 1024,
        "memory grew from {live_after_warmup} to {live} bytes"
    );
}
