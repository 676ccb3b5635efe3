//! Turns simulated frames into the datagrams a sensor sends, in time order: lidar packets
//! (real layout, frame and measurement ids, encoder counts, column timestamps, status, CRC)
//! and IMU packets at 100 Hz. The capture writer and the emulator both consume this.

use super::frame::{FrameTruth, SceneSim, T0_NS};
use crate::ouster::emit::PacketEmitter;
use crate::ouster::packet::{ImuProfile, ImuRepr};

/// Which port a datagram goes to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Port {
    Lidar,
    Imu,
}

/// IMU sample period: the sensor's 100 Hz.
const IMU_PERIOD_NS: u64 = 10_000_000;
/// Delay from a packet's last column to its departure (the firmware's batching).
const SEND_DELAY_NS: u64 = 40_000;

pub struct PacketGen {
    emitter: PacketEmitter,
    imu_next_ns: u64,
    imu_buf: [u8; 48],
    /// Gravity as the IMU sees it (m/s^2): the sensor's tilt shows here.
    gravity_imu: [f64; 3],
    imu: bool,
    packet_first: Vec<usize>,
}

impl PacketGen {
    /// `imu`: also emit IMU packets (only the legacy IMU profile is emitted).
    pub fn new(sim: &SceneSim, imu: bool) -> PacketGen {
        let info = &sim.info;
        let emitter = PacketEmitter::new(info);
        let cpp = emitter.format().columns_per_packet;
        let w = info.columns_per_frame;
        // The first column of every packet the emitter sends (those overlapping the window).
        let packet_first = (0..w)
            .step_by(cpp)
            .filter(|&f| (f..(f + cpp).min(w)).any(|m| info.in_window(m)))
            .collect();
        // The accelerometer reads +1 g along the world's up axis, expressed in the IMU frame.
        let up_s = sim.w2s.rotate([0.0, 0.0, 1.0]);
        let i2s = &info.imu_to_sensor_transform;
        let r = [
            [i2s[0], i2s[1], i2s[2]],
            [i2s[4], i2s[5], i2s[6]],
            [i2s[8], i2s[9], i2s[10]],
        ];
        // IMU frame = R^T (sensor frame) for the rotation part of imu_to_sensor.
        let g = crate::ouster::packet::imu::G;
        let gravity_imu =
            std::array::from_fn(|k| (0..3).map(|i| r[i][k] * up_s[i] as f64).sum::<f64>() * g);
        PacketGen {
            emitter,
            imu_next_ns: T0_NS,
            imu_buf: [0; 48],
            gravity_imu,
            imu: imu && info.imu_profile == ImuProfile::Legacy,
            packet_first,
        }
    }

    /// Simulates frame `k` and hands every datagram to `sink(timestamp_ns, port, bytes)` in
    /// time order. Returns the frame's truth.
    pub fn frame(
        &mut self,
        sim: &mut SceneSim,
        k: usize,
        mut sink: impl FnMut(u64, Port, &[u8]),
    ) -> FrameTruth {
        let truth = sim.step(k);
        let info = &sim.info;
        let w = info.columns_per_frame;
        let period = 1e9 / info.fps.max(1) as f64;
        let t_frame = truth.timestamp_ns;
        let col_ts = |m: usize| t_frame + (m as f64 * period / w as f64) as u64;
        let cpp = self.emitter.format().columns_per_packet;
        let pixels = &sim.returns.pixels;
        let mut i = 0usize;
        let (firsts, imu_on) = (&self.packet_first, self.imu);
        let (imu_next, imu_buf, grav) =
            (&mut self.imu_next_ns, &mut self.imu_buf, self.gravity_imu);
        let mut emit_imu_until = |ts: u64, sink: &mut dyn FnMut(u64, Port, &[u8])| {
            while imu_on && *imu_next <= ts {
                let s = ImuRepr {
                    timestamp_ns: *imu_next,
                    gyro_timestamp_ns: *imu_next,
                    accel: grav,
                    gyro: [0.0; 3],
                };
                s.emit_legacy(*imu_next, imu_buf);
                sink(*imu_next, Port::Imu, &imu_buf[..]);
                *imu_next += IMU_PERIOD_NS;
            }
        };
        self.emitter.emit_frame(
            k as u32,
            col_ts,
            |m, beam| pixels[beam * w + m],
            |bytes| {
                let first = firsts.get(i).copied().unwrap_or(0);
                i += 1;
                let ts = col_ts((first + cpp - 1).min(w - 1)) + SEND_DELAY_NS;
                emit_imu_until(ts, &mut sink);
                sink(ts, Port::Lidar, bytes);
            },
        );
        truth
    }
}
