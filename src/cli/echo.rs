//! `livehps echo [--sensor NAME] [--json] [--count N] [--layout]`: subscribe to what the daemon
//! publishes and print each frame's persons (in the frame the message names: world or sensor;
//! `--json` carries its `sensor_to_world`).

use super::CliError;
use crate::ipc::HumanSubscriber;
use crate::ipc::json::frame_json;
use std::io::Write;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

#[derive(clap::Args, Debug)]
pub struct EchoArgs {
    /// The sensor name in the service names (`livehps/<sensor>/humans`).
    #[arg(long, default_value = "default")]
    pub sensor: String,
    /// One JSON object per frame (the results.jsonl format) instead of text.
    #[arg(long)]
    pub json: bool,
    /// Exit after this many frames.
    #[arg(long)]
    pub count: Option<u64>,
    /// Exit when nothing arrives for this many seconds after the first frame (default: never).
    #[arg(long)]
    pub idle_timeout: Option<f64>,
    /// Print the message layout (sizes, offsets, type names) as JSON and exit.
    #[arg(long)]
    pub layout: bool,
}

pub fn run(args: EchoArgs) -> Result<(), CliError> {
    if args.layout {
        println!("{}", crate::ipc::types::layout_json());
        return Ok(());
    }
    if let Some(t) = args.idle_timeout.filter(|t| !(*t > 0.0 && t.is_finite())) {
        return Err(CliError(format!(
            "--idle-timeout {t}: expected a positive number of seconds"
        )));
    }
    // Ctrl-C / SIGTERM end the loop: exit 0, and the subscriber's node is dropped (its
    // iceoryx2 files removed) instead of the process dying with them left behind.
    let stop = crate::shutdown::stop_flag()
        .map_err(|e| CliError(format!("echo: cannot handle SIGTERM/SIGINT: {e}")))?;
    let sub = HumanSubscriber::new(&args.sensor)?;
    let mut out = std::io::stdout().lock();
    let mut frames = 0u64;
    let mut last = Instant::now();
    while !stop.load(Ordering::Relaxed) {
        let mut write_err = None;
        let waited = sub.wait(
            Duration::from_millis(200),
            |f| {
                frames += 1;
                last = Instant::now();
                let r = if args.json {
                    writeln!(out, "{}", frame_json(f))
                } else {
                    let mut line = format!(
                        "frame {} ({} persons, {} frame)",
                        f.frame_id,
                        f.n_persons,
                        crate::ipc::types::frame_name(f.frame)
                    );
                    for p in f.persons() {
                        let t = p.translation;
                        line.push_str(&format!(
                            "  #{} {} pts at ({:.2}, {:.2}, {:.2})",
                            p.track_id, p.num_points, t[0], t[1], t[2]
                        ));
                    }
                    writeln!(out, "{line}")
                };
                if let Err(e) = r {
                    write_err.get_or_insert(e);
                }
            },
            |_| {},
        );
        match waited {
            // A signal interrupts the wait itself: that is a stop, not an error.
            Err(_) if stop.load(Ordering::Relaxed) => break,
            r => r?,
        }
        if let Some(e) = write_err {
            // A closed pipe (e.g. `| head`) ends the command quietly.
            if e.kind() == std::io::ErrorKind::BrokenPipe {
                return Ok(());
            }
            return Err(CliError(format!("writing output: {e}")));
        }
        let _ = out.flush();
        if args.count.is_some_and(|n| frames >= n) {
            return Ok(());
        }
        if frames > 0
            && args
                .idle_timeout
                .is_some_and(|t| last.elapsed().as_secs_f64() > t)
        {
            return Ok(());
        }
    }
    let _ = out.flush();
    Ok(())
}
