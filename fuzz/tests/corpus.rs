//! The regression run: every fuzz target over every file of its committed corpus
//! (`corpus/<target>/`), once, without libFuzzer (stable Rust, no sanitizer build). A file that
//! once crashed a target stays in its corpus, so the bug cannot come back unnoticed.

use std::path::Path;

#[test]
fn every_target_passes_its_corpus() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("corpus");
    let mut missing = Vec::new();
    let mut failed = Vec::new();
    for (name, target) in livehps_fuzz::TARGETS {
        let dir = root.join(name);
        let mut files: Vec<_> = match std::fs::read_dir(&dir) {
            Ok(d) => d.filter_map(|e| e.ok()).map(|e| e.path()).collect(),
            Err(_) => Vec::new(),
        };
        files.sort();
        if files.is_empty() {
            missing.push(*name);
            continue;
        }
        let t = std::time::Instant::now();
        for f in &files {
            let data = std::fs::read(f).unwrap_or_else(|e| panic!("{}: {e}", f.display()));
            if std::panic::catch_unwind(|| target(&data)).is_err() {
                failed.push(f.display().to_string());
            }
        }
        println!(
            "{name}: {} inputs in {:.2} s",
            files.len(),
            t.elapsed().as_secs_f64()
        );
    }
    assert!(failed.is_empty(), "inputs that panicked: {failed:#?}");
    assert!(missing.is_empty(), "targets without a corpus: {missing:?}");
}
