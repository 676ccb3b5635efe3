//! `livehps sensor metadata HOST [-o FILE]` and `livehps sensor configure HOST --preset FILE`:
//! the sensor's HTTP API (`/api/v1/sensor/metadata`, `/api/v1/sensor/config`), for setting a
//! sensor up before the daemon runs (presets in firmware-config/).

use super::CliError;
use crate::ouster::http;
use crate::ouster::metadata::SensorInfo;
use serde_json::{Map, Value};
use std::path::PathBuf;
use std::time::{Duration, Instant};

#[derive(clap::Args, Debug)]
pub struct SensorArgs {
    #[command(subcommand)]
    pub command: SensorCommand,
}

#[derive(clap::Subcommand, Debug)]
pub enum SensorCommand {
    /// Fetch the sensor's metadata (print a summary; -o writes the JSON the daemon reads).
    Metadata {
        /// Sensor host name or address (":port" if not 80).
        host: String,
        /// Write the metadata JSON here (for `sensor.metadata = "file"`).
        #[arg(short = 'o', long)]
        out: Option<PathBuf>,
        #[arg(long, default_value_t = 5.0)]
        timeout: f64,
    },
    /// Apply a config preset: show what changes, POST it, wait until the sensor is RUNNING.
    Configure {
        host: String,
        /// A JSON object of config keys (firmware-config/*.json).
        #[arg(long)]
        preset: PathBuf,
        /// Show the difference only; change nothing.
        #[arg(long)]
        dry_run: bool,
        /// Longest wait for RUNNING after applying (a mode change reinitialises the sensor).
        #[arg(long, default_value_t = 60.0)]
        wait: f64,
        /// Per HTTP request.
        #[arg(long, default_value_t = 5.0)]
        timeout: f64,
    },
}

fn secs(flag: &str, v: f64) -> Result<Duration, CliError> {
    if v.is_finite() && v > 0.0 && v <= 3600.0 {
        Ok(Duration::from_secs_f64(v))
    } else {
        Err(CliError(format!(
            "{flag} {v}: expected seconds in (0, 3600]"
        )))
    }
}

fn object(bytes: &[u8], what: &str) -> Result<Map<String, Value>, CliError> {
    match serde_json::from_slice::<Value>(bytes) {
        Ok(Value::Object(m)) => Ok(m),
        Ok(_) => Err(CliError(format!("{what}: expected a JSON object"))),
        Err(e) => Err(CliError(format!("{what}: not valid JSON: {e}"))),
    }
}

/// Keys whose value the preset changes: (key, current, wanted).
pub fn diff(
    current: &Map<String, Value>,
    preset: &Map<String, Value>,
) -> Vec<(String, Option<Value>, Value)> {
    preset
        .iter()
        .filter(|(k, v)| current.get(*k) != Some(v))
        .map(|(k, v)| (k.clone(), current.get(k).cloned(), v.clone()))
        .collect()
}

/// The sensor's status ("RUNNING", "INITIALIZING", ...), from the sensor_info section.
fn status(host: &str, timeout: Duration) -> Result<String, CliError> {
    let r = http::get(host, "/api/v1/sensor/metadata/sensor_info", timeout)?;
    let m = object(
        &r.body,
        &format!("http://{host}/api/v1/sensor/metadata/sensor_info"),
    )?;
    Ok(m.get("status")
        .and_then(|v| v.as_str())
        .unwrap_or("UNKNOWN")
        .to_string())
}

pub fn run(args: SensorArgs) -> Result<(), CliError> {
    match args.command {
        SensorCommand::Metadata { host, out, timeout } => {
            let t = secs("--timeout", timeout)?;
            let path = "/api/v1/sensor/metadata";
            let raw = http::get(&host, path, t)?;
            let text = String::from_utf8(raw.body)
                .map_err(|_| CliError(format!("http://{host}{path}: not UTF-8 text")))?;
            // Parse it as the daemon will, so a file that is written is one the daemon reads.
            let info = SensorInfo::from_json(&text, &format!("http://{host}{path}"))?;
            println!(
                "{} sn {} firmware {} mode {} profile {} {}x{} init_id {} ports lidar {} imu {}",
                info.prod_line,
                info.prod_sn,
                info.image_rev,
                info.lidar_mode,
                info.profile.name(),
                info.pixels_per_column,
                info.columns_per_frame,
                info.init_id,
                info.udp_port_lidar,
                info.udp_port_imu
            );
            if let Some(o) = out {
                std::fs::write(&o, &text).map_err(|e| CliError(format!("{}: {e}", o.display())))?;
                println!("metadata written to {}", o.display());
            }
            Ok(())
        }
        SensorCommand::Configure {
            host,
            preset,
            dry_run,
            wait,
            timeout,
        } => {
            let t = secs("--timeout", timeout)?;
            let wait = secs("--wait", wait)?;
            let bytes = std::fs::read(&preset)
                .map_err(|e| CliError(format!("{}: {e}", preset.display())))?;
            let want = object(&bytes, &preset.display().to_string())?;
            let config = |t| -> Result<Map<String, Value>, CliError> {
                let path = "/api/v1/sensor/config";
                object(
                    &http::get(&host, path, t)?.body,
                    &format!("http://{host}{path}"),
                )
            };
            let current = config(t)?;
            let changes = diff(&current, &want);
            if changes.is_empty() {
                println!("{host}: already configured as {}", preset.display());
                return Ok(());
            }
            for (k, old, new) in &changes {
                let old = old
                    .as_ref()
                    .map_or("(unset)".to_string(), |v| v.to_string());
                println!("  {k}: {old} -> {new}");
            }
            if dry_run {
                println!("{} change(s); --dry-run: nothing applied", changes.len());
                return Ok(());
            }
            let body: Map<String, Value> = changes
                .iter()
                .map(|(k, _, v)| (k.clone(), v.clone()))
                .collect();
            http::request(
                "POST",
                &host,
                "/api/v1/sensor/config",
                Some(Value::Object(body).to_string().as_bytes()),
                t,
            )?;
            // A mode change reinitialises the sensor: wait until it says RUNNING again.
            let t0 = Instant::now();
            let mut last: String;
            loop {
                match status(&host, t) {
                    Ok(s) if s == "RUNNING" => break,
                    Ok(s) => last = s,
                    // While it reboots its API may not answer: keep asking until --wait.
                    Err(e) => last = e.0,
                }
                if t0.elapsed() >= wait {
                    return Err(CliError(format!(
                        "{host}: not RUNNING {:.0} s after applying (last: {last})",
                        wait.as_secs_f64()
                    )));
                }
                std::thread::sleep(Duration::from_millis(250));
            }
            let now = config(t)?;
            let left = diff(&now, &want);
            if !left.is_empty() {
                let keys: Vec<_> = left.iter().map(|(k, ..)| k.as_str()).collect();
                return Err(CliError(format!(
                    "{host}: RUNNING, but these keys did not take: {}",
                    keys.join(", ")
                )));
            }
            println!(
                "{host}: {} change(s) applied, RUNNING after {:.1} s",
                changes.len(),
                t0.elapsed().as_secs_f64()
            );
            Ok(())
        }
    }
}
