//! Times the network alone in tract for batches 1..8: `cargo run --release --example
//! network_latency -- MODEL.onnx`. Prints CPU milliseconds per run (thread CPU time, so
//! other processes on the machine do not inflate it).

use livehps::cputime::thread_cpu_s;
use livehps::inference::fps::NUM_FPS;
use livehps::inference::model::{Network, TrackEstimate};

fn main() {
    let Some(path) = std::env::args().nth(1) else {
        eprintln!("usage: network_latency MODEL.onnx");
        std::process::exit(2);
    };
    let mut net = match Network::load(std::path::Path::new(&path), 8) {
        Ok(n) => n,
        Err(e) => {
            eprintln!("{e}");
            std::process::exit(1);
        }
    };
    let t = net.window();
    println!("{path}: T = {t}");
    println!(
        "{:>5} {:>12} {:>14}",
        "batch", "ms per run", "ms per window"
    );
    for b in [1usize, 2, 4, 8] {
        let pts: Vec<[f32; 3]> = (0..b * t * NUM_FPS)
            .map(|i| {
                [
                    (i % 7) as f32 * 0.01,
                    (i % 11) as f32 * 0.01,
                    (i % 13) as f32 * 0.02,
                ]
            })
            .collect();
        let mut out = vec![TrackEstimate::ZERO; b];
        net.run(&pts, b, &mut out).expect("run");
        let runs = 5;
        let t0 = thread_cpu_s();
        for _ in 0..runs {
            net.run(&pts, b, &mut out).expect("run");
        }
        let ms = (thread_cpu_s() - t0) * 1e3 / runs as f64;
        println!("{b:>5} {ms:>12.2} {:>14.2}", ms / b as f64);
    }
}
