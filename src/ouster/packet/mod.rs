//! Ouster UDP packet formats as zero-copy views (smoltcp style).
//!
//! Layouts depend on the sensor's configuration (lidar profile, header type, beams per column,
//! columns per packet), so a [`PacketFormat`] computed once from the metadata describes where
//! every field sits, and the views read through it. Each view has a `Repr` with symmetric
//! `parse`/`emit`: the simulator emits exactly what the decoder parses.

pub mod crc;
pub mod format;
pub mod imu;
pub mod lidar;

pub use format::{
    Channel, ChannelLayout, CrcMode, HeaderType, ImuFormat, ImuProfile, LidarProfile, PacketFormat,
};
pub use imu::{ImuPacket, ImuRepr};
pub use lidar::{ColumnRepr, LidarHeaderRepr, LidarPacket, PixelRepr};

/// Why a packet was not accepted. Every variant is a counter in the decoder's statistics.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize)]
pub enum PacketError {
    /// The datagram's length is not the one the profile defines.
    WrongSize { expected: usize, got: usize },
    /// The header's packet type is not a lidar packet.
    UnknownPacketType(u16),
    /// The CRC-64 in the footer does not match the packet's bytes.
    BadCrc,
    /// The header's serial number is not the metadata's.
    SerialMismatch,
    /// The header's init_id is not the metadata's (the sensor restarted or was reconfigured).
    InitIdMismatch,
    /// A column's measurement_id is not below columns_per_frame.
    BadMeasurementId(u16),
}

impl core::fmt::Display for PacketError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            PacketError::WrongSize { expected, got } => {
                write!(f, "packet is {got} bytes, the profile needs {expected}")
            }
            PacketError::UnknownPacketType(t) => write!(f, "unknown packet type {t:#x}"),
            PacketError::BadCrc => f.write_str("CRC-64 mismatch"),
            PacketError::SerialMismatch => f.write_str("serial number differs from metadata"),
            PacketError::InitIdMismatch => f.write_str("init_id differs from metadata"),
            PacketError::BadMeasurementId(m) => write!(f, "measurement_id {m} out of range"),
        }
    }
}

impl std::error::Error for PacketError {}

/// Little-endian field access on byte slices. Callers have validated lengths with
/// `new_checked`, so the slices below are in range by construction.
pub(crate) mod le {
    #[inline(always)]
    pub fn u16_at(b: &[u8], off: usize) -> u16 {
        u16::from_le_bytes([b[off], b[off + 1]])
    }
    #[inline(always)]
    pub fn u32_at(b: &[u8], off: usize) -> u32 {
        u32::from_le_bytes([b[off], b[off + 1], b[off + 2], b[off + 3]])
    }
    #[inline(always)]
    pub fn u64_at(b: &[u8], off: usize) -> u64 {
        let mut a = [0u8; 8];
        a.copy_from_slice(&b[off..off + 8]);
        u64::from_le_bytes(a)
    }
    /// An unsigned little-endian integer of `n` (1..=8) bytes.
    #[inline(always)]
    pub fn uint_at(b: &[u8], off: usize, n: usize) -> u64 {
        let mut v = 0u64;
        for i in (0..n).rev() {
            v = (v << 8) | b[off + i] as u64;
        }
        v
    }
    #[inline(always)]
    pub fn put_uint(b: &mut [u8], off: usize, n: usize, v: u64) {
        for i in 0..n {
            b[off + i] = (v >> (8 * i)) as u8;
        }
    }
    #[inline(always)]
    pub fn f32_at(b: &[u8], off: usize) -> f32 {
        f32::from_bits(u32_at(b, off))
    }
}
