//! Times the network alone in tract for batches 1..8: `cargo run --release --example
//! network_latency -- MODEL.onnx`. Prints CPU milliseconds per run (thread CPU time, so
//! other processes on the machine do not inflate it).

use livehps::inference::fps::NUM_FPS;
use livehps::inference::model::{Network, TrackEstimate};

fn cpu_s() -> f64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: a valid timespec pointer for the duration of the call.
    unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    ts.tv_sec as f64 + ts.tv_nsec as f64 * 1e-9
}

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
        let t0 = cpu_s();
        for _ in 0..runs {
            net.run(&pts, b, &mut out).expect("run");
        }
        let ms = (cpu_s() - t0) * 1e3 / runs as f64;
        println!("{b:>5} {ms:>12.2} {:>14.2}", ms / b as f64);
    }
}
