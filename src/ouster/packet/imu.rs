//! IMU packets, converted to SI units (m/s^2, rad/s) on parse.
//!
//! Legacy: 48 bytes, one sample (three timestamps, acceleration in g, angular rate in deg/s).
//! ACCEL32_GYRO32_NMEA (firmware 3.2): the 32-byte packet header (type 2), an NMEA block
//! (timestamp and a 92-byte sentence), N samples of 36 bytes already in SI units, and a
//! 32-byte footer whose last 8 bytes are a CRC-64.

use super::PacketError;
use super::crc::crc64_xz;
use super::format::{CRC_PLACEHOLDER, ImuFormat, ImuProfile};
use super::le;

/// Standard gravity, for g -> m/s^2.
pub const G: f64 = 9.80665;

mod legacy {
    pub const SIZE: usize = 48;
    pub const SYS_TS: usize = 0;
    pub const ACCEL_TS: usize = 8;
    pub const GYRO_TS: usize = 16;
    pub const ACCEL: usize = 24;
    pub const GYRO: usize = 36;
}

mod nmea {
    pub const HEADER: usize = 32;
    pub const NMEA_TS: usize = 32;
    pub const SENTENCE: core::ops::Range<usize> = 40..132;
    pub const FIRST_BLOCK: usize = 132;
    pub const BLOCK: usize = 36;
    pub const FOOTER: usize = 32;
    pub const PACKET_TYPE_IMU: u16 = 2;
    pub mod block {
        pub const TIMESTAMP: usize = 0;
        pub const MEASUREMENT_ID: usize = 8;
        pub const STATUS: usize = 10;
        pub const ACCEL: usize = 12;
        pub const GYRO: usize = 24;
    }
}

pub fn packet_size(f: ImuFormat) -> usize {
    match f.profile {
        ImuProfile::Legacy => legacy::SIZE,
        ImuProfile::Accel32Gyro32Nmea => {
            nmea::FIRST_BLOCK + f.measurements_per_packet * nmea::BLOCK + nmea::FOOTER
        }
    }
}

/// A zero-copy view of an IMU packet.
#[derive(Debug, Clone, Copy)]
pub struct ImuPacket<T: AsRef<[u8]>> {
    buffer: T,
    format: ImuFormat,
}

impl<T: AsRef<[u8]>> ImuPacket<T> {
    pub fn new_unchecked(buffer: T, format: ImuFormat) -> Self {
        ImuPacket { buffer, format }
    }

    /// Checks the length, and for ACCEL32_GYRO32_NMEA the packet type and CRC.
    pub fn new_checked(buffer: T, format: ImuFormat) -> Result<Self, PacketError> {
        let expected = packet_size(format);
        let got = buffer.as_ref().len();
        if got != expected {
            return Err(PacketError::WrongSize { expected, got });
        }
        let p = ImuPacket { buffer, format };
        if format.profile == ImuProfile::Accel32Gyro32Nmea {
            let b = p.bytes();
            let t = le::u16_at(b, 0);
            if t != nmea::PACKET_TYPE_IMU {
                return Err(PacketError::UnknownPacketType(t));
            }
            let stored = le::u64_at(b, expected - 8);
            if stored != 0 && stored != CRC_PLACEHOLDER && stored != crc64_xz(&b[..expected - 8]) {
                return Err(PacketError::BadCrc);
            }
        }
        Ok(p)
    }

    pub fn bytes(&self) -> &[u8] {
        self.buffer.as_ref()
    }

    pub fn format(&self) -> ImuFormat {
        self.format
    }

    /// Samples in this packet.
    pub fn measurements(&self) -> usize {
        match self.format.profile {
            ImuProfile::Legacy => 1,
            ImuProfile::Accel32Gyro32Nmea => self.format.measurements_per_packet,
        }
    }

    /// The NMEA sentence (ACCEL32_GYRO32_NMEA; empty when none was received), and its time.
    pub fn nmea(&self) -> Option<(u64, &[u8])> {
        if self.format.profile != ImuProfile::Accel32Gyro32Nmea {
            return None;
        }
        let b = self.bytes();
        let s = &b[nmea::SENTENCE];
        let len = s.iter().position(|&c| c == 0).unwrap_or(s.len());
        Some((le::u64_at(b, nmea::NMEA_TS), &s[..len]))
    }

    /// The lidar measurement id and status recorded with sample `i` (ACCEL32_GYRO32_NMEA).
    pub fn sample_ids(&self, i: usize) -> Option<(u16, u16)> {
        if self.format.profile != ImuProfile::Accel32Gyro32Nmea || i >= self.measurements() {
            return None;
        }
        let o = nmea::FIRST_BLOCK + i * nmea::BLOCK;
        let b = self.bytes();
        Some((
            le::u16_at(b, o + nmea::block::MEASUREMENT_ID),
            le::u16_at(b, o + nmea::block::STATUS),
        ))
    }
}

/// One IMU sample in SI units.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize)]
pub struct ImuRepr {
    /// Time of the sample (ns; the accelerometer's timestamp where they differ).
    pub timestamp_ns: u64,
    pub gyro_timestamp_ns: u64,
    /// m/s^2, IMU frame.
    pub accel: [f64; 3],
    /// rad/s, IMU frame.
    pub gyro: [f64; 3],
}

impl ImuRepr {
    /// Sample `i` of a packet (`i < measurements()`).
    pub fn parse<T: AsRef<[u8]>>(p: &ImuPacket<T>, i: usize) -> ImuRepr {
        let b = p.bytes();
        match p.format.profile {
            ImuProfile::Legacy => {
                let f = |off| le::f32_at(b, off) as f64;
                ImuRepr {
                    timestamp_ns: le::u64_at(b, legacy::ACCEL_TS),
                    gyro_timestamp_ns: le::u64_at(b, legacy::GYRO_TS),
                    accel: [0, 1, 2].map(|k| f(legacy::ACCEL + 4 * k) * G),
                    gyro: [0, 1, 2].map(|k| f(legacy::GYRO + 4 * k).to_radians()),
                }
            }
            ImuProfile::Accel32Gyro32Nmea => {
                let o = nmea::FIRST_BLOCK + i * nmea::BLOCK;
                let f = |off: usize| le::f32_at(b, o + off) as f64;
                let ts = le::u64_at(b, o + nmea::block::TIMESTAMP);
                ImuRepr {
                    timestamp_ns: ts,
                    gyro_timestamp_ns: ts,
                    accel: [0, 1, 2].map(|k| f(nmea::block::ACCEL + 4 * k)),
                    gyro: [0, 1, 2].map(|k| f(nmea::block::GYRO + 4 * k)),
                }
            }
        }
    }

    /// Writes a legacy packet (48 bytes) holding this sample; `sys_ts` is the read time.
    pub fn emit_legacy(&self, sys_ts: u64, out: &mut [u8]) {
        out[legacy::SYS_TS..legacy::SYS_TS + 8].copy_from_slice(&sys_ts.to_le_bytes());
        out[legacy::ACCEL_TS..legacy::ACCEL_TS + 8]
            .copy_from_slice(&self.timestamp_ns.to_le_bytes());
        out[legacy::GYRO_TS..legacy::GYRO_TS + 8]
            .copy_from_slice(&self.gyro_timestamp_ns.to_le_bytes());
        for k in 0..3 {
            let a = (self.accel[k] / G) as f32;
            let g = self.gyro[k].to_degrees() as f32;
            out[legacy::ACCEL + 4 * k..legacy::ACCEL + 4 * k + 4].copy_from_slice(&a.to_le_bytes());
            out[legacy::GYRO + 4 * k..legacy::GYRO + 4 * k + 4].copy_from_slice(&g.to_le_bytes());
        }
    }

    /// Writes sample `i` of an ACCEL32_GYRO32_NMEA packet (`out` sized by `packet_size`).
    /// The header and CRC are the caller's (see [`emit_nmea_header`]).
    pub fn emit_nmea_sample(&self, i: usize, measurement_id: u16, status: u16, out: &mut [u8]) {
        let o = nmea::FIRST_BLOCK + i * nmea::BLOCK;
        out[o..o + 8].copy_from_slice(&self.timestamp_ns.to_le_bytes());
        out[o + 8..o + 10].copy_from_slice(&measurement_id.to_le_bytes());
        out[o + 10..o + 12].copy_from_slice(&status.to_le_bytes());
        for k in 0..3 {
            let a = (self.accel[k] as f32).to_le_bytes();
            let g = (self.gyro[k] as f32).to_le_bytes();
            out[o + 12 + 4 * k..o + 16 + 4 * k].copy_from_slice(&a);
            out[o + 24 + 4 * k..o + 28 + 4 * k].copy_from_slice(&g);
        }
    }

    /// The legacy packet's system clock field.
    pub fn legacy_sys_ts<T: AsRef<[u8]>>(p: &ImuPacket<T>) -> Option<u64> {
        (p.format.profile == ImuProfile::Legacy).then(|| le::u64_at(p.bytes(), legacy::SYS_TS))
    }
}

/// Writes an ACCEL32_GYRO32_NMEA packet's header (type 2, frame id, init id, serial). Write
/// the samples next, then [`fill_nmea_crc`].
pub fn emit_nmea_header(frame_id: u16, init_id: u32, prod_sn: u64, out: &mut [u8]) {
    out[..nmea::HEADER].fill(0);
    out[0..2].copy_from_slice(&nmea::PACKET_TYPE_IMU.to_le_bytes());
    out[2..4].copy_from_slice(&frame_id.to_le_bytes());
    le::put_uint(out, 4, 3, init_id as u64);
    le::put_uint(out, 7, 5, prod_sn);
}

/// Fills the CRC of an ACCEL32_GYRO32_NMEA packet.
pub fn fill_nmea_crc(out: &mut [u8]) {
    let n = out.len() - 8;
    let crc = crc64_xz(&out[..n]);
    out[n..].copy_from_slice(&crc.to_le_bytes());
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn legacy_round_trip_in_si_units() {
        let s = ImuRepr {
            timestamp_ns: 123_456_789,
            gyro_timestamp_ns: 123_456_999,
            accel: [0.0, 0.0, G],
            gyro: [0.1, -0.2, 0.3],
        };
        let mut buf = [0u8; 48];
        s.emit_legacy(42, &mut buf);
        let p = ImuPacket::new_checked(&buf[..], ImuFormat::LEGACY).unwrap();
        let r = ImuRepr::parse(&p, 0);
        assert_eq!(r.timestamp_ns, s.timestamp_ns);
        assert!(
            (r.accel[2] - G).abs() < 1e-5,
            "1 g must read as 9.80665 m/s^2"
        );
        for k in 0..3 {
            assert!((r.gyro[k] - s.gyro[k]).abs() < 1e-6);
        }
        assert_eq!(ImuRepr::legacy_sys_ts(&p), Some(42));
    }

    #[test]
    fn nmea_profile_round_trip_and_crc() {
        let f = ImuFormat {
            profile: ImuProfile::Accel32Gyro32Nmea,
            measurements_per_packet: 8,
        };
        let mut buf = vec![0u8; packet_size(f)];
        assert_eq!(buf.len(), 452, "the size seen in firmware 3.2 captures");
        emit_nmea_header(7, 0xabcdef, 122247000785, &mut buf);
        for i in 0..8 {
            let s = ImuRepr {
                timestamp_ns: 1000 + i as u64,
                gyro_timestamp_ns: 1000 + i as u64,
                accel: [0.5, -0.25, 9.75],
                gyro: [0.125, 0.0, -0.5],
            };
            s.emit_nmea_sample(i, 31 + 32 * i as u16, 1, &mut buf);
        }
        fill_nmea_crc(&mut buf);
        let p = ImuPacket::new_checked(&buf[..], f).unwrap();
        assert_eq!(p.measurements(), 8);
        let r = ImuRepr::parse(&p, 3);
        assert_eq!(r.timestamp_ns, 1003);
        assert_eq!(r.accel, [0.5, -0.25, 9.75]);
        assert_eq!(p.sample_ids(3), Some((127, 1)));
        buf[200] ^= 1;
        assert_eq!(
            ImuPacket::new_checked(&buf[..], f).err(),
            Some(PacketError::BadCrc)
        );
    }

    #[test]
    fn wrong_size_is_rejected() {
        assert_eq!(
            ImuPacket::new_checked(&[0u8; 47][..], ImuFormat::LEGACY).err(),
            Some(PacketError::WrongSize {
                expected: 48,
                got: 47
            })
        );
    }
}
