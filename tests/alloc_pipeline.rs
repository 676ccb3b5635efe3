//! Steady state of the pipeline: every allocation of a scan is tract's own (exactly what the
//! network alone allocates for that many people), none is ours, and the count is the same on
//! every pass over the same scans (so an hour of replay holds as much memory as a minute).
#![cfg(all(feature = "ipc", feature = "inference"))]

use livehps::pipeline::{Pipeline, PipelineConfig};
use std::path::PathBuf;

#[path = "support/pipeline_alloc.rs"]
mod support;
use std::sync::atomic::Ordering;
use support::{ALLOCS, Counting, LIVE, demo_scans};

#[global_allocator]
static A: Counting = Counting;

#[test]
fn pipeline_allocations_are_zero_or_constant() {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let model = root.join("target/inference-ref/model.onnx");
    if !model.exists() {
        assert!(
            std::env::var_os("LIVEHPS_REQUIRE_REFERENCE").is_none(),
            "{} missing",
            model.display()
        );
        eprintln!("skipping: no model at {}", model.display());
        return;
    }
    let (info, scans) = demo_scans(&root);
    // What tract alone allocates per run, by number of windows.
    let mut net = livehps::inference::model::Network::load(&model, 8).unwrap();
    let per = net.window() * livehps::inference::fps::NUM_FPS;
    let mut tract_allocs = vec![0u64; 17];
    for n in 1..=16usize {
        let pts = vec![[0.1f32, 0.2, 0.3]; n * per];
        let mut out = vec![livehps::inference::model::TrackEstimate::ZERO; n];
        for _ in 0..2 {
            net.run(&pts, n, &mut out).unwrap();
        }
        let before = ALLOCS.load(Ordering::Relaxed);
        net.run(&pts, n, &mut out).unwrap();
        tract_allocs[n] = ALLOCS.load(Ordering::Relaxed) - before;
    }
    drop(net);
    // The one-file model here; the streaming files beside it have their own test below.
    let cfg = PipelineConfig {
        model,
        streaming: false,
        ..PipelineConfig::default()
    };
    let mut p = Pipeline::new(&info, &cfg).unwrap();
    // The background needs the first seconds; run the capture once to learn it and warm up.
    let pass = |p: &mut Pipeline| -> Vec<(u32, u64)> {
        scans
            .iter()
            .map(|s| {
                let before = ALLOCS.load(Ordering::Relaxed);
                let n = p.process(s).unwrap().n_persons;
                (n, ALLOCS.load(Ordering::Relaxed) - before)
            })
            .collect()
    };
    let _warm = pass(&mut p);
    let live_after_warmup = LIVE.load(Ordering::Relaxed);
    let a = pass(&mut p);
    let b = pass(&mut p);
    assert!(a.iter().any(|x| x.0 > 0), "the demo has people");
    for (i, &(n, allocs)) in a.iter().enumerate() {
        assert_eq!(
            allocs, tract_allocs[n as usize],
            "scan {i} with {n} people: {allocs} allocations, tract alone makes {}",
            tract_allocs[n as usize]
        );
    }
    assert_eq!(
        a, b,
        "allocations per scan must not change from pass to pass"
    );
    let live = LIVE.load(Ordering::Relaxed);
    assert!(
        live <= live_after_warmup + 64 * 1024,
        "memory grew from {live_after_warmup} to {live} bytes"
    );
}
