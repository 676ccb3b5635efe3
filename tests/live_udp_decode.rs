//! The live path on loopback: packets sent over UDP to a `UdpSource` decode into the same
//! scans and IMU samples as sent, including when foreign datagrams share the port.

use livehps::capture::udp::{UdpConfig, UdpSource};
use livehps::capture::{DatagramSource, Next};
use livehps::ouster::decoder::DecodeOptions;
use livehps::ouster::emit::PacketEmitter;
use livehps::ouster::metadata::synthetic_sensor;
use livehps::ouster::packet::{ImuRepr, LidarProfile, PixelRepr};
use livehps::ouster::sensors::{SensorEvent, SensorSet};
use std::net::UdpSocket;
use std::time::{Duration, Instant};

#[test]
fn scans_and_imu_arrive_over_loopback_udp() {
    let mut info = synthetic_sensor(
        "OS-1-32",
        32,
        "512x10",
        LidarProfile::RNG19_RFL8_SIG16_NIR16,
    )
    .unwrap();
    // Ephemeral ports: bind first, then tell the decoder what we got.
    let cfg = UdpConfig {
        bind: "127.0.0.1".parse().unwrap(),
        ports: vec![0, 0],
        recv_buffer_bytes: 4 << 20,
        poll_timeout: Duration::from_millis(20),
        ..UdpConfig::default()
    };
    let mut src = UdpSource::bind(&cfg).unwrap();
    let ports: Vec<u16> = src.local_addrs().map(|a| a.port()).collect();
    info.udp_port_lidar = ports[0];
    info.udp_port_imu = ports[1];
    let mut set = SensorSet::new(vec![info.clone()], DecodeOptions::default()).unwrap();

    let tx = UdpSocket::bind("127.0.0.1:0").unwrap();
    let mut em = PacketEmitter::new(&info);
    let mut sent_frames = 0;
    let frames: Vec<Vec<Vec<u8>>> = (0..3u32)
        .map(|f| {
            let mut v = Vec::new();
            em.emit_frame(
                f,
                |m| m as u64,
                |m, b| PixelRepr {
                    range: (3000 + m + b * 10) as u32,
                    ..Default::default()
                },
                |p| v.push(p.to_vec()),
            );
            v
        })
        .collect();
    let mut imu = [0u8; 48];
    ImuRepr {
        timestamp_ns: 5,
        gyro_timestamp_ns: 6,
        accel: [0.0, 0.0, 9.80665],
        gyro: [0.0; 3],
    }
    .emit_legacy(4, &mut imu);

    let mut scans = Vec::new();
    let mut imu_samples = 0;
    for f in &frames {
        for (i, p) in f.iter().enumerate() {
            tx.send_to(p, ("127.0.0.1", ports[0])).unwrap();
            if i == 10 {
                tx.send_to(b"not an ouster packet", ("127.0.0.1", ports[0]))
                    .unwrap();
                tx.send_to(&imu, ("127.0.0.1", ports[1])).unwrap();
            }
            // Drain as we go so the socket buffer never overflows.
            while let Next::Datagram(d) = src.next().unwrap() {
                set.push(&d, |_, ev| match ev {
                    SensorEvent::Scan(s) => {
                        scans.push((s.frame_id, s.complete, s.range[5 * 512 + 7]))
                    }
                    SensorEvent::Imu(_) => imu_samples += 1,
                });
                if d.payload.is_empty() {
                    break;
                }
            }
        }
        sent_frames += 1;
    }
    let deadline = Instant::now() + Duration::from_secs(3);
    while scans.len() < sent_frames && Instant::now() < deadline {
        match src.next().unwrap() {
            Next::Datagram(d) => set.push(&d, |_, ev| match ev {
                SensorEvent::Scan(s) => scans.push((s.frame_id, s.complete, s.range[5 * 512 + 7])),
                SensorEvent::Imu(_) => imu_samples += 1,
            }),
            Next::Idle | Next::End => {}
        }
    }
    assert_eq!(
        scans,
        vec![(0, true, 3057), (1, true, 3057), (2, true, 3057)]
    );
    assert_eq!(imu_samples, 3);
    assert_eq!(set.stats(0).wrong_size, 3);
    assert_eq!(src.stats().kernel_drops, 0);
}
