//! `livehps status [--sensor NAME] [--json]`: the latest counters and stage latencies of the
//! running daemon, read from its `livehps/<sensor>/stats` service.

use super::CliError;
use crate::ipc::types::{STAGES, mount_source_name};
use crate::ipc::{HumanSubscriber, Stats};
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

#[derive(clap::Args, Debug)]
pub struct StatusArgs {
    /// The sensor name in the service names (`ipc.sensor_name` of the daemon's config).
    #[arg(long, default_value = "default")]
    pub sensor: String,
    /// How long to wait for a stats sample (the daemon publishes about once a second).
    #[arg(long, default_value_t = 3.0)]
    pub timeout: f64,
    /// Print the sample as one JSON object.
    #[arg(long)]
    pub json: bool,
}

fn json(s: &Stats) -> serde_json::Value {
    let lat: serde_json::Map<String, serde_json::Value> = STAGES
        .iter()
        .enumerate()
        .map(|(i, n)| {
            (
                n.to_string(),
                serde_json::json!({"p50_us": s.latency_p50_us[i], "p99_us": s.latency_p99_us[i]}),
            )
        })
        .collect();
    serde_json::json!({
        "sensor_id": s.sensor_id, "uptime_s": s.uptime_ns as f64 / 1e9,
        "lidar_packets": s.lidar_packets, "imu_packets": s.imu_packets,
        "scans_complete": s.scans_complete, "scans_partial": s.scans_partial,
        "people": s.people, "frames_published": s.frames_published, "datagrams": s.datagrams,
        "mode": {
            "columns_per_frame": s.columns_per_frame, "pixels_per_column": s.pixels_per_column,
            "frames_per_s": s.frames_per_s, "init_id": s.init_id,
        },
        "dropped": {
            "queue_overflow": s.queue_overflows, "kernel": s.kernel_drops, "foreign": s.dropped_foreign,
            "wrong_size": s.dropped_wrong_size, "bad_crc": s.dropped_bad_crc, "unknown_type": s.dropped_unknown_type,
            "serial": s.dropped_serial, "init_id": s.dropped_init_id, "late": s.dropped_late,
            "oversize": s.dropped_oversize, "resync": s.dropped_resync,
        },
        "columns": {"bad_measurement_id": s.bad_measurement_ids, "duplicate": s.duplicate_columns},
        "events": {
            "resyncs": s.resyncs, "mode_changes": s.mode_changes, "metadata_reloads": s.metadata_reloads,
            "metadata_failures": s.metadata_failures, "silences": s.silences,
        },
        "errors": {"socket": s.socket_errors, "publish": s.publish_failures, "pipeline": s.pipeline_errors},
        "latency": lat,
        "mount": mount_json(s),
    })
}

/// The mount perception uses and how sure it is (`Stats::mount_*`).
fn mount_json(s: &Stats) -> serde_json::Value {
    serde_json::json!({
        "source": mount_source_name(s.mount_source),
        "height_m": s.mount_height_m, "pitch_deg": s.mount_pitch_deg, "roll_deg": s.mount_roll_deg,
        "sensor_to_world": s.mount_sensor_to_world,
        "confident": s.mount_confident != 0,
        "ground_candidates": s.mount_ground_candidates, "ground_inliers": s.mount_ground_inliers,
        "ground_rms_m": s.mount_ground_rms_m,
        "imu_samples": s.mount_imu_samples,
        "imu_ground_deg": imu_ground_deg(s),
    })
}

/// The angle between the IMU's up and the ground's normal: only with both (imu+ground).
fn imu_ground_deg(s: &Stats) -> Option<f32> {
    (mount_source_name(s.mount_source) == "imu+ground" && s.mount_imu_ground_deg >= 0.0)
        .then_some(s.mount_imu_ground_deg)
}

/// One line: the mount, then what it rests on.
fn mount_line(s: &Stats) -> String {
    let source = mount_source_name(s.mount_source);
    let mut line = format!(
        "{source}: height {:.2} m  pitch {:.2} deg  roll {:.2} deg  ({})",
        s.mount_height_m,
        s.mount_pitch_deg,
        s.mount_roll_deg,
        if s.mount_confident != 0 {
            "confident"
        } else {
            "not confident"
        }
    );
    if s.mount_ground_candidates > 0 || s.mount_ground_rms_m > 0.0 {
        line.push_str(&format!(
            "; ground rms {:.3} m, {} of {} inliers",
            s.mount_ground_rms_m, s.mount_ground_inliers, s.mount_ground_candidates
        ));
    }
    if s.mount_imu_samples > 0 {
        line.push_str(&format!("; imu {} still samples", s.mount_imu_samples));
    }
    if let Some(d) = imu_ground_deg(s) {
        line.push_str(&format!("; imu vs ground {d:.2} deg"));
    }
    line
}

pub fn run(args: StatusArgs) -> Result<(), CliError> {
    if !(args.timeout > 0.0 && args.timeout.is_finite()) {
        return Err(CliError(format!(
            "--timeout {}: expected a positive number of seconds",
            args.timeout
        )));
    }
    let stop = crate::shutdown::stop_flag()
        .map_err(|e| CliError(format!("status: cannot handle SIGTERM/SIGINT: {e}")))?;
    let sub = HumanSubscriber::new(&args.sensor)?;
    let deadline = Instant::now() + Duration::from_secs_f64(args.timeout);
    let mut latest: Option<Stats> = None;
    while latest.is_none() && Instant::now() < deadline {
        if stop.load(Ordering::Relaxed) {
            return Ok(()); // asked to stop before a sample came: nothing to report
        }
        match sub.wait(Duration::from_millis(100), |_| {}, |s| latest = Some(*s)) {
            Err(_) if stop.load(Ordering::Relaxed) => return Ok(()),
            r => r?,
        }
    }
    let Some(s) = latest else {
        return Err(CliError(format!(
            "no stats on livehps/{}/stats within {} s: is the daemon running with ipc.sensor_name = {:?}?",
            args.sensor, args.timeout, args.sensor
        )));
    };
    if args.json {
        println!("{}", json(&s));
        return Ok(());
    }
    println!(
        "sensor {} (serial {}), up {:.0} s",
        args.sensor,
        s.sensor_id,
        s.uptime_ns as f64 / 1e9
    );
    if s.columns_per_frame > 0 {
        println!(
            "mode         {}x{} ({} beams), init_id {}",
            s.columns_per_frame, s.frames_per_s, s.pixels_per_column, s.init_id
        );
    } else {
        println!("mode         (no sensor metadata yet)");
    }
    println!("mount        {}", mount_line(&s));
    println!(
        "packets      datagrams {}  lidar {}  imu {}",
        s.datagrams, s.lidar_packets, s.imu_packets
    );
    println!(
        "scans        complete {}  partial {}",
        s.scans_complete, s.scans_partial
    );
    println!(
        "people       {} now; frames published {}",
        s.people, s.frames_published
    );
    println!(
        "dropped      queue {}  kernel {}  foreign {}  oversize {}  resync {}  wrong_size {}  bad_crc {}  unknown_type {}  serial {}  init_id {}  late {}",
        s.queue_overflows,
        s.kernel_drops,
        s.dropped_foreign,
        s.dropped_oversize,
        s.dropped_resync,
        s.dropped_wrong_size,
        s.dropped_bad_crc,
        s.dropped_unknown_type,
        s.dropped_serial,
        s.dropped_init_id,
        s.dropped_late
    );
    println!(
        "columns      bad_measurement_id {}  duplicate {}",
        s.bad_measurement_ids, s.duplicate_columns
    );
    println!(
        "events       resyncs {}  mode_changes {}  metadata_reloads {}  metadata_failures {}  silences {}",
        s.resyncs, s.mode_changes, s.metadata_reloads, s.metadata_failures, s.silences
    );
    println!(
        "errors       socket {}  publish {}  pipeline {}",
        s.socket_errors, s.publish_failures, s.pipeline_errors
    );
    println!("{:<10} {:>9} {:>9}", "stage", "p50 ms", "p99 ms");
    for (i, n) in STAGES.iter().enumerate() {
        println!(
            "{n:<10} {:>9.2} {:>9.2}",
            s.latency_p50_us[i] / 1e3,
            s.latency_p99_us[i] / 1e3
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::perception::mount::{Mount, MountConfidence, MountSource};

    #[test]
    fn ipc_status_shows_the_mount_and_how_sure_it_is() {
        let mut s = Stats::default();
        s.set_mount(&Mount::new(
            4.0,
            6.0,
            -2.0,
            MountSource::ImuGround,
            MountConfidence {
                confident: true,
                ground_candidates: 1500,
                ground_inliers: 1234,
                ground_rms_m: 0.012,
                imu_samples: 400,
                imu_ground_deg: 0.25,
            },
        ));
        let line = mount_line(&s);
        assert_eq!(
            line,
            "imu+ground: height 4.00 m  pitch 6.00 deg  roll -2.00 deg  (confident); \
             ground rms 0.012 m, 1234 of 1500 inliers; imu 400 still samples; imu vs ground 0.25 deg"
        );
        let j = json(&s);
        assert_eq!(j["mount"]["source"], "imu+ground");
        assert_eq!(j["mount"]["confident"], true);
        assert_eq!(j["mount"]["ground_inliers"], 1234);
        assert_eq!(j["mount"]["sensor_to_world"][11], 4.0);
        let mut level = Stats::default();
        level.set_mount(&Mount::level());
        assert_eq!(
            mount_line(&level),
            "level: height 0.00 m  pitch 0.00 deg  roll 0.00 deg  (not confident)"
        );
        assert!(json(&level)["mount"]["imu_ground_deg"].is_null());
    }
}
