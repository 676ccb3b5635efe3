//! Where every field of an Ouster packet sits, per lidar profile and header type.
//!
//! Facts from Ouster's sensor documentation and firmware, checked against the SDK and the real
//! captures (see docs/ouster-formats.md).

use serde::Serialize;

/// The lidar data profile (`udp_profile_lidar` in the metadata). Variants keep Ouster's names
/// so that they read like the metadata and the sensor manual.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize)]
#[allow(non_camel_case_types)]
pub enum LidarProfile {
    /// Firmware < 2.0 layout (and the LEGACY profile of later firmware): no packet header,
    /// per-column frame_id and encoder count, column status after the pixels.
    Legacy,
    RNG19_RFL8_SIG16_NIR16,
    RNG19_RFL8_SIG16_NIR16_DUAL,
    /// Low data rate: 15-bit range in 8 mm units, 8-bit NIR in 16-count units.
    RNG15_RFL8_NIR8,
    FUSA_RNG15_RFL8_NIR8_DUAL,
}

impl LidarProfile {
    pub const ALL: [LidarProfile; 5] = [
        LidarProfile::Legacy,
        LidarProfile::RNG19_RFL8_SIG16_NIR16,
        LidarProfile::RNG19_RFL8_SIG16_NIR16_DUAL,
        LidarProfile::RNG15_RFL8_NIR8,
        LidarProfile::FUSA_RNG15_RFL8_NIR8_DUAL,
    ];

    pub fn name(self) -> &'static str {
        match self {
            LidarProfile::Legacy => "LEGACY",
            LidarProfile::RNG19_RFL8_SIG16_NIR16 => "RNG19_RFL8_SIG16_NIR16",
            LidarProfile::RNG19_RFL8_SIG16_NIR16_DUAL => "RNG19_RFL8_SIG16_NIR16_DUAL",
            LidarProfile::RNG15_RFL8_NIR8 => "RNG15_RFL8_NIR8",
            LidarProfile::FUSA_RNG15_RFL8_NIR8_DUAL => "FUSA_RNG15_RFL8_NIR8_DUAL",
        }
    }

    pub fn from_name(s: &str) -> Option<LidarProfile> {
        LidarProfile::ALL.into_iter().find(|p| p.name() == s)
    }

    /// Whether the profile carries a second return.
    pub const fn is_dual(self) -> bool {
        matches!(
            self,
            LidarProfile::RNG19_RFL8_SIG16_NIR16_DUAL | LidarProfile::FUSA_RNG15_RFL8_NIR8_DUAL
        )
    }

    /// Bytes per pixel (one beam of one column).
    pub const fn pixel_size(self) -> usize {
        match self {
            LidarProfile::Legacy | LidarProfile::RNG19_RFL8_SIG16_NIR16 => 12,
            LidarProfile::RNG19_RFL8_SIG16_NIR16_DUAL => 16,
            LidarProfile::RNG15_RFL8_NIR8 => 4,
            LidarProfile::FUSA_RNG15_RFL8_NIR8_DUAL => 8,
        }
    }

    /// Where a channel sits inside a pixel, or None when the profile lacks it.
    pub const fn channel(self, c: Channel) -> Option<ChannelLayout> {
        use Channel::*;
        use LidarProfile::*;
        Some(match (self, c) {
            (Legacy, Range) => ChannelLayout::new(0, 4, 0x000f_ffff, 0),
            // Byte 5 is not part of reflectivity (nonzero on firmware 2.0, ignored by Ouster's SDK).
            (Legacy, Reflectivity) => ChannelLayout::new(4, 1, 0xff, 0),
            (Legacy, Signal) => ChannelLayout::new(6, 2, 0xffff, 0),
            (Legacy, NearIr) => ChannelLayout::new(8, 2, 0xffff, 0),

            (RNG19_RFL8_SIG16_NIR16, Range) => ChannelLayout::new(0, 4, 0x0007_ffff, 0),
            (RNG19_RFL8_SIG16_NIR16, Reflectivity) => ChannelLayout::new(4, 1, 0xff, 0),
            (RNG19_RFL8_SIG16_NIR16, Signal) => ChannelLayout::new(6, 2, 0xffff, 0),
            (RNG19_RFL8_SIG16_NIR16, NearIr) => ChannelLayout::new(8, 2, 0xffff, 0),

            (RNG19_RFL8_SIG16_NIR16_DUAL, Range) => ChannelLayout::new(0, 4, 0x0007_ffff, 0),
            (RNG19_RFL8_SIG16_NIR16_DUAL, Reflectivity) => ChannelLayout::new(3, 1, 0xff, 0),
            (RNG19_RFL8_SIG16_NIR16_DUAL, Range2) => ChannelLayout::new(4, 4, 0x0007_ffff, 0),
            (RNG19_RFL8_SIG16_NIR16_DUAL, Reflectivity2) => ChannelLayout::new(7, 1, 0xff, 0),
            (RNG19_RFL8_SIG16_NIR16_DUAL, Signal) => ChannelLayout::new(8, 2, 0xffff, 0),
            (RNG19_RFL8_SIG16_NIR16_DUAL, Signal2) => ChannelLayout::new(10, 2, 0xffff, 0),
            (RNG19_RFL8_SIG16_NIR16_DUAL, NearIr) => ChannelLayout::new(12, 2, 0xffff, 0),

            (RNG15_RFL8_NIR8, Range) => ChannelLayout::new(0, 2, 0x7fff, 3),
            (RNG15_RFL8_NIR8, Reflectivity) => ChannelLayout::new(2, 1, 0xff, 0),
            (RNG15_RFL8_NIR8, NearIr) => ChannelLayout::new(3, 1, 0xff, 4),

            (FUSA_RNG15_RFL8_NIR8_DUAL, Range) => ChannelLayout::new(0, 2, 0x7fff, 3),
            (FUSA_RNG15_RFL8_NIR8_DUAL, Reflectivity) => ChannelLayout::new(2, 1, 0xff, 0),
            (FUSA_RNG15_RFL8_NIR8_DUAL, NearIr) => ChannelLayout::new(3, 1, 0xff, 4),
            (FUSA_RNG15_RFL8_NIR8_DUAL, Range2) => ChannelLayout::new(4, 2, 0x7fff, 3),
            (FUSA_RNG15_RFL8_NIR8_DUAL, Reflectivity2) => ChannelLayout::new(6, 1, 0xff, 0),
            _ => return None,
        })
    }

    /// The channels this profile carries.
    pub fn channels(self) -> impl Iterator<Item = Channel> {
        Channel::ALL
            .into_iter()
            .filter(move |c| self.channel(*c).is_some())
    }
}

/// A per-pixel measurement channel.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize)]
pub enum Channel {
    Range,
    Range2,
    Signal,
    Signal2,
    Reflectivity,
    Reflectivity2,
    NearIr,
}

impl Channel {
    pub const ALL: [Channel; 7] = [
        Channel::Range,
        Channel::Range2,
        Channel::Signal,
        Channel::Signal2,
        Channel::Reflectivity,
        Channel::Reflectivity2,
        Channel::NearIr,
    ];
}

/// A channel's place in a pixel: `bytes` little-endian bytes at `offset`, masked, then shifted
/// left by `shift` (the low-data-rate profiles send range in 8 mm and NIR in 16-count units).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ChannelLayout {
    pub offset: usize,
    pub bytes: usize,
    pub mask: u32,
    pub shift: u32,
}

impl ChannelLayout {
    pub const fn new(offset: usize, bytes: usize, mask: u32, shift: u32) -> Self {
        ChannelLayout {
            offset,
            bytes,
            mask,
            shift,
        }
    }

    /// The channel's value in a pixel's bytes, in the sensor's full-resolution unit.
    #[inline(always)]
    pub fn read(&self, px: &[u8]) -> u32 {
        let raw = super::le::uint_at(px, self.offset, self.bytes) as u32;
        (raw & self.mask) << self.shift
    }

    /// [`read`](Self::read) from a pixel copied into a 16-byte array (every profile's pixel
    /// fits): with constant layouts the compiler turns this into one load, mask and shift.
    #[inline(always)]
    pub fn read_padded(&self, px: &[u8; 16]) -> u32 {
        let o = self.offset;
        let raw = match self.bytes {
            1 => px[o & 15] as u32,
            2 => u16::from_le_bytes([px[o & 15], px[(o + 1) & 15]]) as u32,
            _ => u32::from_le_bytes([
                px[o & 15],
                px[(o + 1) & 15],
                px[(o + 2) & 15],
                px[(o + 3) & 15],
            ]),
        };
        (raw & self.mask) << self.shift
    }

    /// Writes a value (full-resolution unit) into a pixel, leaving the other bits alone: some
    /// channels share bytes with others (dual-return reflectivity sits in the range word).
    #[inline]
    pub fn write(&self, px: &mut [u8], value: u32) {
        let old = super::le::uint_at(px, self.offset, self.bytes) as u32;
        let v = (old & !self.mask) | ((value >> self.shift) & self.mask);
        super::le::put_uint(px, self.offset, self.bytes, v as u64);
    }

    /// The largest value the channel can carry.
    pub fn max_value(&self) -> u32 {
        self.mask << self.shift
    }
}

/// The packet header layout (`header_type` in the metadata, firmware 3.1 and later).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize)]
pub enum HeaderType {
    Standard,
    /// Functional-safety header: 32-bit frame id, fields in other places.
    Fusa,
}

/// The IMU data profile (`udp_profile_imu`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize)]
pub enum ImuProfile {
    /// 48 bytes: three timestamps, acceleration in g, angular rate in deg/s.
    Legacy,
    /// Firmware 3.2: a lidar-style packet header, a batch of 32-bit accel/gyro samples, NMEA.
    Accel32Gyro32Nmea,
}

impl ImuProfile {
    pub fn from_name(s: &str) -> Option<ImuProfile> {
        match s {
            "LEGACY" => Some(ImuProfile::Legacy),
            "ACCEL32_GYRO32_NMEA" => Some(ImuProfile::Accel32Gyro32Nmea),
            _ => None,
        }
    }
}

/// A field in a header: `bytes` little-endian bytes at `offset`, masked, shifted right.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FieldLayout {
    pub offset: usize,
    pub bytes: usize,
    pub mask: u64,
    pub shift: u32,
}

impl FieldLayout {
    pub const fn new(offset: usize, bytes: usize) -> Self {
        let mask = if bytes >= 8 {
            u64::MAX
        } else {
            (1u64 << (8 * bytes)) - 1
        };
        FieldLayout {
            offset,
            bytes,
            mask,
            shift: 0,
        }
    }
    pub const fn masked(offset: usize, bytes: usize, mask: u64, shift: u32) -> Self {
        FieldLayout {
            offset,
            bytes,
            mask,
            shift,
        }
    }
    #[inline(always)]
    pub fn read(&self, b: &[u8]) -> u64 {
        (super::le::uint_at(b, self.offset, self.bytes) & self.mask) >> self.shift
    }
    #[inline]
    pub fn write(&self, b: &mut [u8], value: u64) {
        let old = super::le::uint_at(b, self.offset, self.bytes);
        let v = (old & !self.mask) | ((value << self.shift) & self.mask);
        super::le::put_uint(b, self.offset, self.bytes, v);
    }
}

/// Packet header fields of the non-legacy profiles. All live in the first 32 bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct HeaderLayout {
    pub packet_type: FieldLayout,
    pub frame_id: FieldLayout,
    pub init_id: FieldLayout,
    pub prod_sn: FieldLayout,
    pub alert_flags: FieldLayout,
    pub countdown_thermal_shutdown: FieldLayout,
    pub countdown_shot_limiting: FieldLayout,
    pub thermal_shutdown: FieldLayout,
    pub shot_limiting: FieldLayout,
}

impl HeaderLayout {
    pub const STANDARD: HeaderLayout = HeaderLayout {
        packet_type: FieldLayout::new(0, 2),
        frame_id: FieldLayout::new(2, 2),
        init_id: FieldLayout::new(4, 3),
        prod_sn: FieldLayout::new(7, 5),
        alert_flags: FieldLayout::new(12, 1),
        countdown_thermal_shutdown: FieldLayout::new(16, 1),
        countdown_shot_limiting: FieldLayout::new(17, 1),
        thermal_shutdown: FieldLayout::masked(18, 1, 0x0f, 0),
        shot_limiting: FieldLayout::masked(19, 1, 0x0f, 0),
    };

    pub const FUSA: HeaderLayout = HeaderLayout {
        packet_type: FieldLayout::new(0, 1),
        init_id: FieldLayout::new(1, 3),
        frame_id: FieldLayout::new(4, 4),
        alert_flags: FieldLayout::new(8, 1),
        prod_sn: FieldLayout::new(11, 5),
        countdown_thermal_shutdown: FieldLayout::new(16, 1),
        countdown_shot_limiting: FieldLayout::new(17, 1),
        thermal_shutdown: FieldLayout::masked(18, 1, 0x0f, 0),
        shot_limiting: FieldLayout::masked(19, 1, 0x0f, 0),
    };
}

/// Whether and how the footer CRC is checked.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum CrcMode {
    /// No footer, or firmware that never fills it (legacy, FUSA, firmware before 3.0).
    Absent,
    /// Firmware 3.x with the standard header: checked, except that a footer holding 0 or the
    /// 0xDEADBEEF0000C0DE placeholder (what firmware 2.2/2.3 write) counts as unfilled.
    Checked,
}

/// The placeholder firmware 2.3 writes where later firmware puts the CRC.
pub const CRC_PLACEHOLDER: u64 = 0xDEAD_BEEF_0000_C0DE;

/// How the IMU packets of a configuration are laid out.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct ImuFormat {
    pub profile: ImuProfile,
    /// Samples per packet (ACCEL32_GYRO32_NMEA; 1 for legacy).
    pub measurements_per_packet: usize,
}

impl ImuFormat {
    pub const LEGACY: ImuFormat = ImuFormat {
        profile: ImuProfile::Legacy,
        measurements_per_packet: 1,
    };
}

/// The packet type of lidar data in the non-legacy headers.
pub const PACKET_TYPE_LIDAR: u64 = 0x1;

/// The byte layout of one sensor configuration's lidar packets.
#[derive(Debug, Clone, PartialEq)]
pub struct PacketFormat {
    pub profile: LidarProfile,
    pub header_type: HeaderType,
    pub pixels_per_column: usize,
    pub columns_per_packet: usize,
    pub columns_per_frame: usize,
    pub packet_header_size: usize,
    pub col_header_size: usize,
    pub col_footer_size: usize,
    pub pixel_size: usize,
    pub packet_footer_size: usize,
    pub col_size: usize,
    pub packet_size: usize,
    /// Non-legacy header fields; None for the legacy profile.
    pub header: Option<HeaderLayout>,
    /// Whether the firmware writes a CRC-64 into the last 8 bytes of the footer.
    pub crc: CrcMode,
    pub imu: ImuFormat,
}

impl PacketFormat {
    /// The layout for a profile and header type. `crc` follows from the firmware version
    /// (3.x fills the footer CRC for the standard header).
    pub fn new(
        profile: LidarProfile,
        header_type: HeaderType,
        pixels_per_column: usize,
        columns_per_packet: usize,
        columns_per_frame: usize,
        crc: CrcMode,
        imu: ImuFormat,
    ) -> PacketFormat {
        let legacy = profile == LidarProfile::Legacy;
        let (packet_header_size, col_header_size, col_footer_size, packet_footer_size) = if legacy {
            (0, 16, 4, 0)
        } else {
            (32, 12, 0, 32)
        };
        let pixel_size = profile.pixel_size();
        let col_size = col_header_size + pixels_per_column * pixel_size + col_footer_size;
        let packet_size = packet_header_size + columns_per_packet * col_size + packet_footer_size;
        let header = if legacy {
            None
        } else {
            Some(match header_type {
                HeaderType::Standard => HeaderLayout::STANDARD,
                HeaderType::Fusa => HeaderLayout::FUSA,
            })
        };
        PacketFormat {
            profile,
            header_type,
            pixels_per_column,
            columns_per_packet,
            columns_per_frame,
            packet_header_size,
            col_header_size,
            col_footer_size,
            pixel_size,
            packet_footer_size,
            col_size,
            packet_size,
            header,
            crc: if legacy { CrcMode::Absent } else { crc },
            imu,
        }
    }

    /// The largest frame id before it wraps: u16 for the standard header and legacy columns,
    /// u32 for the FUSA header.
    pub fn frame_id_modulus(&self) -> u64 {
        match (self.profile, self.header_type) {
            (LidarProfile::Legacy, _) => 1 << 16,
            (_, HeaderType::Standard) => 1 << 16,
            (_, HeaderType::Fusa) => 1 << 32,
        }
    }

    /// Size of an IMU packet for the configured IMU profile.
    pub fn imu_packet_size(&self) -> usize {
        super::imu::packet_size(self.imu)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn packet_sizes_match_the_sensor_documentation() {
        // OS1-64 legacy: 16 columns of 16 + 64*12 + 4 bytes.
        let f = PacketFormat::new(
            LidarProfile::Legacy,
            HeaderType::Standard,
            64,
            16,
            1024,
            CrcMode::Absent,
            ImuFormat::LEGACY,
        );
        assert_eq!(f.packet_size, 12608);
        // OS1-128 single return: 32 + 16 * (12 + 128*12) + 32.
        let f = PacketFormat::new(
            LidarProfile::RNG19_RFL8_SIG16_NIR16,
            HeaderType::Standard,
            128,
            16,
            2048,
            CrcMode::Checked,
            ImuFormat::LEGACY,
        );
        assert_eq!(f.packet_size, 24832);
        let f = PacketFormat::new(
            LidarProfile::RNG19_RFL8_SIG16_NIR16_DUAL,
            HeaderType::Standard,
            128,
            16,
            1024,
            CrcMode::Checked,
            ImuFormat::LEGACY,
        );
        assert_eq!(f.packet_size, 32 + 16 * (12 + 128 * 16) + 32);
        let f = PacketFormat::new(
            LidarProfile::RNG15_RFL8_NIR8,
            HeaderType::Standard,
            128,
            16,
            512,
            CrcMode::Checked,
            ImuFormat::LEGACY,
        );
        assert_eq!(f.packet_size, 8448);
    }

    #[test]
    fn channel_write_then_read_round_trips_and_keeps_neighbours() {
        for p in LidarProfile::ALL {
            let mut px = vec![0u8; p.pixel_size()];
            let chans: Vec<_> = p.channels().collect();
            for (i, c) in chans.iter().enumerate() {
                let l = p.channel(*c).unwrap();
                let v = (l.max_value() / (i as u32 + 2)) & (l.mask << l.shift);
                l.write(&mut px, v);
            }
            for (i, c) in chans.iter().enumerate() {
                let l = p.channel(*c).unwrap();
                let v = (l.max_value() / (i as u32 + 2)) & (l.mask << l.shift);
                assert_eq!(l.read(&px), v, "{p:?} {c:?}");
            }
        }
    }

    #[test]
    fn low_rate_profiles_upshift_range_and_nir() {
        let p = LidarProfile::RNG15_RFL8_NIR8;
        let px = [0x10, 0x00, 0x7f, 0x03];
        assert_eq!(p.channel(Channel::Range).unwrap().read(&px), 0x10 << 3);
        assert_eq!(p.channel(Channel::NearIr).unwrap().read(&px), 3 << 4);
        assert_eq!(p.channel(Channel::Reflectivity).unwrap().read(&px), 0x7f);
    }
}
