//! Lidar data packets: a header (non-legacy profiles), `columns_per_packet` columns of
//! `pixels_per_column` pixels, and a footer whose last 8 bytes hold a CRC-64 (firmware 3.x).

use super::PacketError;
use super::crc::crc64_xz;
use super::format::{
    CRC_PLACEHOLDER, Channel, CrcMode, LidarProfile, PACKET_TYPE_LIDAR, PacketFormat,
};
use super::le;

/// A zero-copy view of a lidar packet laid out by `format`.
#[derive(Debug, Clone, Copy)]
pub struct LidarPacket<'f, T: AsRef<[u8]>> {
    buffer: T,
    format: &'f PacketFormat,
}

impl<'f, T: AsRef<[u8]>> LidarPacket<'f, T> {
    /// Wraps a buffer without checks; accessors may panic if it is shorter than the format's
    /// packet size. Use for buffers you sized yourself (emitting).
    pub fn new_unchecked(buffer: T, format: &'f PacketFormat) -> Self {
        LidarPacket { buffer, format }
    }

    /// Wraps a received buffer after checking its length and (non-legacy) packet type.
    pub fn new_checked(buffer: T, format: &'f PacketFormat) -> Result<Self, PacketError> {
        let got = buffer.as_ref().len();
        if got != format.packet_size {
            return Err(PacketError::WrongSize {
                expected: format.packet_size,
                got,
            });
        }
        let p = LidarPacket { buffer, format };
        if let Some(h) = &format.header {
            let t = h.packet_type.read(p.bytes());
            if t != PACKET_TYPE_LIDAR {
                return Err(PacketError::UnknownPacketType(t as u16));
            }
        }
        Ok(p)
    }

    pub fn format(&self) -> &'f PacketFormat {
        self.format
    }

    pub fn bytes(&self) -> &[u8] {
        self.buffer.as_ref()
    }

    pub fn into_inner(self) -> T {
        self.buffer
    }

    fn header_field(
        &self,
        pick: impl Fn(&super::format::HeaderLayout) -> super::format::FieldLayout,
    ) -> Option<u64> {
        self.format
            .header
            .as_ref()
            .map(|h| pick(h).read(self.bytes()))
    }

    /// The frame id: from the packet header, or from the first column for legacy packets.
    pub fn frame_id(&self) -> u32 {
        match self.header_field(|h| h.frame_id) {
            Some(v) => v as u32,
            None => self.column(0).legacy_frame_id() as u32,
        }
    }

    pub fn init_id(&self) -> Option<u32> {
        self.header_field(|h| h.init_id).map(|v| v as u32)
    }

    pub fn prod_sn(&self) -> Option<u64> {
        self.header_field(|h| h.prod_sn)
    }

    pub fn alert_flags(&self) -> Option<u8> {
        self.header_field(|h| h.alert_flags).map(|v| v as u8)
    }

    pub fn countdown_thermal_shutdown(&self) -> Option<u8> {
        self.header_field(|h| h.countdown_thermal_shutdown)
            .map(|v| v as u8)
    }

    pub fn countdown_shot_limiting(&self) -> Option<u8> {
        self.header_field(|h| h.countdown_shot_limiting)
            .map(|v| v as u8)
    }

    pub fn thermal_shutdown(&self) -> Option<u8> {
        self.header_field(|h| h.thermal_shutdown).map(|v| v as u8)
    }

    pub fn shot_limiting(&self) -> Option<u8> {
        self.header_field(|h| h.shot_limiting).map(|v| v as u8)
    }

    /// The CRC stored in the footer, when the profile has a footer.
    pub fn stored_crc(&self) -> Option<u64> {
        if self.format.packet_footer_size < 8 {
            return None;
        }
        Some(le::u64_at(self.bytes(), self.format.packet_size - 8))
    }

    /// The CRC-64 computed over everything before the stored CRC.
    pub fn computed_crc(&self) -> u64 {
        crc64_xz(&self.bytes()[..self.format.packet_size - 8])
    }

    /// Whether the CRC checks out; true where the firmware does not fill one.
    pub fn crc_ok(&self) -> bool {
        match (self.format.crc, self.stored_crc()) {
            (CrcMode::Absent, _) | (_, None) => true,
            (CrcMode::Checked, Some(0 | CRC_PLACEHOLDER)) => true,
            (CrcMode::Checked, Some(stored)) => stored == self.computed_crc(),
        }
    }

    pub fn column(&self, i: usize) -> Column<'_> {
        let f = self.format;
        let start = f.packet_header_size + i * f.col_size;
        Column {
            bytes: &self.bytes()[start..start + f.col_size],
            format: f,
        }
    }

    pub fn columns(&self) -> impl Iterator<Item = Column<'_>> {
        (0..self.format.columns_per_packet).map(move |i| self.column(i))
    }
}

impl<'f, T: AsRef<[u8]> + AsMut<[u8]>> LidarPacket<'f, T> {
    pub fn bytes_mut(&mut self) -> &mut [u8] {
        self.buffer.as_mut()
    }

    pub fn column_mut(&mut self, i: usize) -> ColumnMut<'_> {
        let f = self.format;
        let start = f.packet_header_size + i * f.col_size;
        ColumnMut {
            bytes: &mut self.buffer.as_mut()[start..start + f.col_size],
            format: f,
        }
    }

    /// Writes the footer CRC where the firmware would.
    pub fn fill_crc(&mut self) {
        if self.format.crc == CrcMode::Checked {
            let n = self.format.packet_size - 8;
            let crc = crc64_xz(&self.buffer.as_ref()[..n]);
            self.buffer.as_mut()[n..n + 8].copy_from_slice(&crc.to_le_bytes());
        }
    }
}

/// One column (all beams at one azimuth) of a lidar packet.
#[derive(Debug, Clone, Copy)]
pub struct Column<'a> {
    bytes: &'a [u8],
    format: &'a PacketFormat,
}

mod col_field {
    use core::ops::Range;
    pub const TIMESTAMP: Range<usize> = 0..8;
    pub const MEASUREMENT_ID: usize = 8;
    /// Non-legacy: 16-bit status right after the measurement id.
    pub const STATUS: usize = 10;
    /// Legacy: per-column frame id and encoder count.
    pub const LEGACY_FRAME_ID: usize = 10;
    pub const LEGACY_ENCODER: usize = 12;
}

/// The legacy status word for a column with valid data.
pub const LEGACY_STATUS_VALID: u32 = 0xffff_ffff;

impl<'a> Column<'a> {
    #[inline]
    pub fn timestamp(&self) -> u64 {
        le::u64_at(self.bytes, col_field::TIMESTAMP.start)
    }

    #[inline]
    pub fn measurement_id(&self) -> u16 {
        le::u16_at(self.bytes, col_field::MEASUREMENT_ID)
    }

    /// The column status: the legacy 32-bit word after the pixels, or the 16-bit header word.
    #[inline]
    pub fn status(&self) -> u32 {
        if self.format.profile == LidarProfile::Legacy {
            le::u32_at(self.bytes, self.format.col_size - 4)
        } else {
            le::u16_at(self.bytes, col_field::STATUS) as u32
        }
    }

    /// Whether the column carries data (legacy: all status bits set; others: bit 0).
    #[inline]
    pub fn is_valid(&self) -> bool {
        if self.format.profile == LidarProfile::Legacy {
            self.status() == LEGACY_STATUS_VALID
        } else {
            self.status() & 1 == 1
        }
    }

    fn legacy_frame_id(&self) -> u16 {
        le::u16_at(self.bytes, col_field::LEGACY_FRAME_ID)
    }

    /// Legacy only: the encoder count (90112 ticks per turn).
    pub fn encoder_count(&self) -> Option<u32> {
        (self.format.profile == LidarProfile::Legacy)
            .then(|| le::u32_at(self.bytes, col_field::LEGACY_ENCODER))
    }

    /// Legacy only: the frame id stored in the column.
    pub fn frame_id(&self) -> Option<u16> {
        (self.format.profile == LidarProfile::Legacy).then(|| self.legacy_frame_id())
    }

    /// All pixel bytes of the column, beam 0 first.
    pub fn pixels(&self) -> &'a [u8] {
        let f = self.format;
        &self.bytes[f.col_header_size..f.col_header_size + f.pixels_per_column * f.pixel_size]
    }

    pub fn pixel(&self, beam: usize) -> &'a [u8] {
        let s = self.format.pixel_size;
        &self.pixels()[beam * s..(beam + 1) * s]
    }
}

/// A mutable column, for emitting packets.
pub struct ColumnMut<'a> {
    bytes: &'a mut [u8],
    format: &'a PacketFormat,
}

impl<'a> ColumnMut<'a> {
    pub fn pixel_mut(&mut self, beam: usize) -> &mut [u8] {
        let f = self.format;
        let start = f.col_header_size + beam * f.pixel_size;
        &mut self.bytes[start..start + f.pixel_size]
    }
}

/// The packet header's fields. Legacy packets have no header: `emit` writes nothing and
/// `parse` reads the frame id from the first column.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
pub struct LidarHeaderRepr {
    pub frame_id: u32,
    pub init_id: u32,
    pub prod_sn: u64,
    pub alert_flags: u8,
    pub countdown_thermal_shutdown: u8,
    pub countdown_shot_limiting: u8,
    pub thermal_shutdown: u8,
    pub shot_limiting: u8,
}

impl LidarHeaderRepr {
    pub fn parse<T: AsRef<[u8]>>(p: &LidarPacket<'_, T>) -> LidarHeaderRepr {
        LidarHeaderRepr {
            frame_id: p.frame_id(),
            init_id: p.init_id().unwrap_or(0),
            prod_sn: p.prod_sn().unwrap_or(0),
            alert_flags: p.alert_flags().unwrap_or(0),
            countdown_thermal_shutdown: p.countdown_thermal_shutdown().unwrap_or(0),
            countdown_shot_limiting: p.countdown_shot_limiting().unwrap_or(0),
            thermal_shutdown: p.thermal_shutdown().unwrap_or(0),
            shot_limiting: p.shot_limiting().unwrap_or(0),
        }
    }

    pub fn emit<T: AsRef<[u8]> + AsMut<[u8]>>(&self, p: &mut LidarPacket<'_, T>) {
        let Some(h) = p.format.header else { return };
        let b = p.bytes_mut();
        h.packet_type.write(b, PACKET_TYPE_LIDAR);
        h.frame_id.write(b, self.frame_id as u64);
        h.init_id.write(b, self.init_id as u64);
        h.prod_sn.write(b, self.prod_sn);
        h.alert_flags.write(b, self.alert_flags as u64);
        h.countdown_thermal_shutdown
            .write(b, self.countdown_thermal_shutdown as u64);
        h.countdown_shot_limiting
            .write(b, self.countdown_shot_limiting as u64);
        h.thermal_shutdown.write(b, self.thermal_shutdown as u64);
        h.shot_limiting.write(b, self.shot_limiting as u64);
    }
}

/// A column header (and, for legacy, footer).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
pub struct ColumnRepr {
    pub timestamp: u64,
    pub measurement_id: u16,
    /// Legacy: 0xffffffff when valid; others: bit 0 set when valid.
    pub status: u32,
    /// Legacy only (ignored otherwise).
    pub frame_id: u16,
    /// Legacy only (ignored otherwise).
    pub encoder_count: u32,
}

impl ColumnRepr {
    pub fn parse(c: &Column<'_>) -> ColumnRepr {
        ColumnRepr {
            timestamp: c.timestamp(),
            measurement_id: c.measurement_id(),
            status: c.status(),
            frame_id: c.frame_id().unwrap_or(0),
            encoder_count: c.encoder_count().unwrap_or(0),
        }
    }

    pub fn emit(&self, c: &mut ColumnMut<'_>) {
        let f = c.format;
        c.bytes[col_field::TIMESTAMP].copy_from_slice(&self.timestamp.to_le_bytes());
        let m = col_field::MEASUREMENT_ID;
        c.bytes[m..m + 2].copy_from_slice(&self.measurement_id.to_le_bytes());
        if f.profile == LidarProfile::Legacy {
            let fi = col_field::LEGACY_FRAME_ID;
            c.bytes[fi..fi + 2].copy_from_slice(&self.frame_id.to_le_bytes());
            let e = col_field::LEGACY_ENCODER;
            c.bytes[e..e + 4].copy_from_slice(&self.encoder_count.to_le_bytes());
            let s = f.col_size - 4;
            c.bytes[s..s + 4].copy_from_slice(&self.status.to_le_bytes());
        } else {
            let s = col_field::STATUS;
            c.bytes[s..s + 2].copy_from_slice(&(self.status as u16).to_le_bytes());
        }
    }
}

/// One pixel's measurements in full-resolution units (range in mm). Channels the profile lacks
/// parse as 0 and are not emitted.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
pub struct PixelRepr {
    pub range: u32,
    pub range2: u32,
    pub signal: u32,
    pub signal2: u32,
    pub reflectivity: u32,
    pub reflectivity2: u32,
    pub near_ir: u32,
}

impl PixelRepr {
    fn slot(&mut self, c: Channel) -> &mut u32 {
        match c {
            Channel::Range => &mut self.range,
            Channel::Range2 => &mut self.range2,
            Channel::Signal => &mut self.signal,
            Channel::Signal2 => &mut self.signal2,
            Channel::Reflectivity => &mut self.reflectivity,
            Channel::Reflectivity2 => &mut self.reflectivity2,
            Channel::NearIr => &mut self.near_ir,
        }
    }

    pub fn get(&self, c: Channel) -> u32 {
        let mut copy = *self;
        *copy.slot(c)
    }

    pub fn parse(profile: LidarProfile, px: &[u8]) -> PixelRepr {
        let mut r = PixelRepr::default();
        for c in profile.channels() {
            if let Some(l) = profile.channel(c) {
                *r.slot(c) = l.read(px);
            }
        }
        r
    }

    /// Writes the channels the profile carries. Values are truncated to the profile's
    /// resolution (the low-rate profiles drop the low 3 bits of range, 4 of NIR).
    pub fn emit(&self, profile: LidarProfile, px: &mut [u8]) {
        for c in profile.channels() {
            if let Some(l) = profile.channel(c) {
                l.write(px, self.get(c));
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::format::{HeaderType, ImuFormat};
    use super::*;

    fn format(profile: LidarProfile, header: HeaderType) -> PacketFormat {
        PacketFormat::new(
            profile,
            header,
            16,
            8,
            512,
            CrcMode::Checked,
            ImuFormat::LEGACY,
        )
    }

    /// Emits a packet with distinct values everywhere, parses it back, and compares.
    fn round_trip(profile: LidarProfile, header: HeaderType) {
        let f = format(profile, header);
        let mut buf = vec![0u8; f.packet_size];
        let mut p = LidarPacket::new_unchecked(&mut buf[..], &f);
        let hdr = LidarHeaderRepr {
            frame_id: if header == HeaderType::Fusa {
                0x0102_0304
            } else {
                0xbeef
            },
            init_id: 0x00ab_cdef,
            prod_sn: 0x1c_766d_eea5,
            alert_flags: 0x41,
            countdown_thermal_shutdown: 7,
            countdown_shot_limiting: 9,
            thermal_shutdown: 1,
            shot_limiting: 2,
        };
        hdr.emit(&mut p);
        let mut cols = Vec::new();
        for i in 0..f.columns_per_packet {
            let col = ColumnRepr {
                timestamp: 1_000_000_000 + i as u64 * 48_828,
                measurement_id: 100 + i as u16,
                status: if profile == LidarProfile::Legacy {
                    LEGACY_STATUS_VALID
                } else {
                    1
                },
                frame_id: if profile == LidarProfile::Legacy {
                    0xbeef
                } else {
                    0
                },
                encoder_count: if profile == LidarProfile::Legacy {
                    (100 + i as u32) * 176
                } else {
                    0
                },
            };
            let mut cm = p.column_mut(i);
            col.emit(&mut cm);
            for b in 0..f.pixels_per_column {
                let mut px = PixelRepr::default();
                for c in profile.channels() {
                    let l = profile.channel(c).unwrap();
                    let seed = (i * 131 + b * 17 + c as usize * 7) as u32;
                    let v = seed.wrapping_mul(2654435761) % l.max_value();
                    *px.slot(c) = (v >> l.shift) << l.shift;
                }
                px.emit(profile, cm.pixel_mut(b));
            }
            cols.push(col);
        }
        p.fill_crc();
        let q = LidarPacket::new_checked(&buf[..], &f).expect("emitted packet must parse");
        assert!(q.crc_ok());
        let parsed = LidarHeaderRepr::parse(&q);
        if profile == LidarProfile::Legacy {
            assert_eq!(parsed.frame_id, 0xbeef);
        } else {
            assert_eq!(parsed, hdr);
        }
        for (i, col) in cols.iter().enumerate() {
            let c = q.column(i);
            assert_eq!(
                ColumnRepr::parse(&c),
                if profile == LidarProfile::Legacy {
                    *col
                } else {
                    ColumnRepr {
                        frame_id: 0,
                        encoder_count: 0,
                        ..*col
                    }
                }
            );
            assert!(c.is_valid());
        }
    }

    #[test]
    fn every_profile_and_header_round_trips() {
        for p in LidarProfile::ALL {
            round_trip(p, HeaderType::Standard);
            if p != LidarProfile::Legacy {
                round_trip(p, HeaderType::Fusa);
            }
        }
    }

    #[test]
    fn wrong_size_and_type_are_rejected() {
        let f = format(LidarProfile::RNG19_RFL8_SIG16_NIR16, HeaderType::Standard);
        let buf = vec![0u8; f.packet_size - 1];
        assert_eq!(
            LidarPacket::new_checked(&buf[..], &f).err(),
            Some(PacketError::WrongSize {
                expected: f.packet_size,
                got: f.packet_size - 1
            })
        );
        let mut buf = vec![0u8; f.packet_size];
        buf[0] = 2; // IMU packet type
        assert_eq!(
            LidarPacket::new_checked(&buf[..], &f).err(),
            Some(PacketError::UnknownPacketType(2))
        );
    }

    #[test]
    fn a_flipped_bit_fails_the_crc() {
        let f = format(LidarProfile::RNG15_RFL8_NIR8, HeaderType::Standard);
        let mut buf = vec![0u8; f.packet_size];
        buf[0] = 1;
        LidarPacket::new_unchecked(&mut buf[..], &f).fill_crc();
        assert!(LidarPacket::new_checked(&buf[..], &f).unwrap().crc_ok());
        buf[100] ^= 0x10;
        assert!(!LidarPacket::new_checked(&buf[..], &f).unwrap().crc_ok());
    }
}
