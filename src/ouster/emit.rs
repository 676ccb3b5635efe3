//! Emits a sensor's lidar packets from per-pixel values: the inverse of scan assembly, used by
//! the simulator, the sensor emulator, tests and benchmarks. Packets are written with the same
//! `Repr`s the decoder parses, so what is emitted is exactly what decodes.

use super::metadata::SensorInfo;
use super::packet::lidar::{ColumnRepr, LEGACY_STATUS_VALID, LidarPacket};
use super::packet::{LidarHeaderRepr, LidarProfile, PacketFormat, PixelRepr};

/// Encoder ticks per revolution of the legacy column header.
pub const ENCODER_TICKS_PER_REV: u32 = 90112;

pub struct PacketEmitter {
    format: PacketFormat,
    window: (usize, usize),
    buf: Vec<u8>,
    pub header: LidarHeaderRepr,
}

impl PacketEmitter {
    pub fn new(info: &SensorInfo) -> PacketEmitter {
        let format = info.packet_format();
        let buf = vec![0u8; format.packet_size];
        PacketEmitter {
            header: LidarHeaderRepr {
                init_id: info.init_id,
                prod_sn: info.prod_sn,
                ..LidarHeaderRepr::default()
            },
            window: info.column_window,
            format,
            buf,
        }
    }

    pub fn format(&self) -> &PacketFormat {
        &self.format
    }

    /// Emits one frame as the sensor does: packets of `columns_per_packet` consecutive
    /// measurement ids from id 0 (the frame boundary), only those overlapping the column
    /// window, with columns outside the window marked invalid. `pixel(measurement_id, beam)`
    /// gives the values, `column_ts(m)` the column timestamps (ns), and `on_packet` receives
    /// each packet's bytes.
    pub fn emit_frame(
        &mut self,
        frame_id: u32,
        mut column_ts: impl FnMut(usize) -> u64,
        mut pixel: impl FnMut(usize, usize) -> PixelRepr,
        mut on_packet: impl FnMut(&[u8]),
    ) {
        let cpp = self.format.columns_per_packet;
        let w = self.format.columns_per_frame;
        let h = self.format.pixels_per_column;
        let profile = self.format.profile;
        let legacy = profile == LidarProfile::Legacy;
        let (a, b) = self.window;
        let in_window = |m: usize| {
            if a <= b {
                (a..=b).contains(&m)
            } else {
                m >= a || m <= b
            }
        };
        self.header.frame_id = frame_id;
        for first in (0..w).step_by(cpp) {
            if !(first..(first + cpp).min(w)).any(in_window) {
                continue;
            }
            self.buf.fill(0);
            let mut p = LidarPacket::new_unchecked(&mut self.buf[..], &self.format);
            self.header.emit(&mut p);
            for i in 0..cpp {
                let m = (first + i) % w;
                let valid = first + i < w && in_window(m);
                let col = ColumnRepr {
                    timestamp: column_ts(m),
                    measurement_id: m as u16,
                    status: match (legacy, valid) {
                        (true, true) => LEGACY_STATUS_VALID,
                        (false, true) => 1,
                        _ => 0,
                    },
                    frame_id: frame_id as u16,
                    encoder_count: (m as u64 * ENCODER_TICKS_PER_REV as u64 / w as u64) as u32,
                };
                let mut cm = p.column_mut(i);
                col.emit(&mut cm);
                if valid {
                    for beam in 0..h {
                        pixel(m, beam).emit(profile, cm.pixel_mut(beam));
                    }
                }
            }
            p.fill_crc();
            on_packet(&self.buf);
        }
    }
}
