//! The emulator acts as a sensor on loopback: its HTTP API serves metadata the decoder
//! accepts, its UDP packets decode into complete scans equal to the simulation at the
//! sensor's rate, IMU arrives on its own port, and config POSTs move the stream or are
//! refused with the key named.

use livehps::ouster::decoder::{DecodeOptions, SensorDecoder};
use livehps::ouster::metadata::SensorInfo;
use livehps::sim::emulate::{EmuOptions, EmuSource, Emulator};
use livehps::sim::frame::SceneSim;
use livehps::sim::scene::SceneSpec;
use std::net::UdpSocket;
use std::path::PathBuf;
use std::time::{Duration, Instant};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn post(host: &str, body: &str) -> Result<u16, String> {
    livehps::ouster::http::request(
        "POST",
        host,
        "/api/v1/sensor/config",
        Some(body.as_bytes()),
        Duration::from_secs(2),
    )
    .map(|r| r.status)
    .map_err(|e| e.to_string())
}

#[test]
fn emulated_sensor_streams_decodable_scans_at_the_real_rate() {
    let path = root().join("scenes/test-small.toml");
    let spec = SceneSpec::load(&path).unwrap();
    let body = root().join("models/body/open-body.npz");
    let lidar = UdpSocket::bind("127.0.0.1:0").unwrap();
    let imu = UdpSocket::bind("127.0.0.1:0").unwrap();
    let other = UdpSocket::bind("127.0.0.1:0").unwrap();
    for s in [&lidar, &imu, &other] {
        // Generous: a debug build on a loaded machine takes seconds to build the scene first.
        s.set_read_timeout(Some(Duration::from_secs(20))).unwrap();
        s.set_nonblocking(false).unwrap();
    }
    let opts = EmuOptions {
        dest: lidar.local_addr().unwrap(),
        imu_port: imu.local_addr().unwrap().port(),
        speed: 1.0,
        repeat: true,
    };
    let started = Instant::now();
    let emu = Emulator::start(
        EmuSource::Scene {
            spec: spec.clone(),
            default_body: body.clone(),
        },
        opts,
        Some("127.0.0.1:0".parse().unwrap()),
    )
    .unwrap();
    let host = emu.http_addr.unwrap().to_string();
    let info = SensorInfo::fetch(&host, Duration::from_secs(2)).unwrap();
    assert_eq!(info.columns_per_frame, 512);
    assert_eq!(info.udp_port_lidar, lidar.local_addr().unwrap().port());
    let mut dec = SensorDecoder::new(info, DecodeOptions::default());
    let mut scans = Vec::new();
    let mut buf = vec![0u8; 65536];
    // The scene has 5 frames and repeats; take the first pass's first four.
    while scans.len() < 4 {
        let n = lidar.recv(&mut buf).expect("lidar packets must arrive");
        dec.lidar(&buf[..n], |s| {
            scans.push((s.frame_id, s.complete, s.range.to_vec()))
        })
        .unwrap();
    }
    let n = imu
        .recv(&mut buf)
        .expect("IMU packets must arrive on their port");
    assert_eq!(n, 48, "legacy IMU packet");
    // The scans are the simulation's, frame by frame.
    let mut sim = SceneSim::new(&spec, &body).unwrap();
    for (frame_id, complete, range) in &scans {
        assert!(*complete, "frame {frame_id} complete");
        sim.step(*frame_id as usize);
        let want: Vec<u32> = sim.returns.pixels.iter().map(|p| p.range).collect();
        assert_eq!(range, &want, "frame {frame_id}");
    }
    // Four scans out at 10 Hz: at least ~0.3 s of real time.
    assert!(
        started.elapsed() >= Duration::from_millis(300),
        "paced at the sensor rate: {:?}",
        started.elapsed()
    );
    // Config: a bad key is refused naming it; a new lidar port moves the stream.
    let e = post(&host, r#"{"udp_port_lidarr": 1}"#).unwrap_err();
    assert!(e.contains("400") && e.contains("udp_port_lidarr"), "{e}");
    let e = post(&host, r#"{"columns_per_packet": 8}"#).unwrap_err();
    assert!(e.contains("columns_per_packet"), "{e}");
    let port = other.local_addr().unwrap().port();
    assert_eq!(
        post(&host, &format!(r#"{{"udp_port_lidar": {port}}}"#)).unwrap(),
        204
    );
    let n = other.recv(&mut buf).expect("packets follow the new port");
    assert!(n > 1000);
    let cfg =
        livehps::ouster::http::get(&host, "/api/v1/sensor/config", Duration::from_secs(2)).unwrap();
    let cfg: serde_json::Value = serde_json::from_slice(&cfg.body).unwrap();
    assert_eq!(cfg["udp_port_lidar"], port);
    emu.stop().unwrap();
}
