//! One sensor's decoder: validates each datagram against the sensor's metadata, counts every
//! rejection by reason, and feeds accepted lidar packets to the scan assembler.

use super::metadata::SensorInfo;
use super::packet::imu::{ImuPacket, ImuRepr};
use super::packet::lidar::LidarPacket;
use super::packet::{PacketError, PacketFormat};
use super::scan::{AssemblyStats, Fields, LidarScan, ScanAssembler};

/// Packets by kind and drops by reason.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub struct DecodeStats {
    pub lidar_packets: u64,
    pub imu_packets: u64,
    pub accepted_lidar: u64,
    pub accepted_imu: u64,
    pub wrong_size: u64,
    pub unknown_packet_type: u64,
    pub bad_crc: u64,
    pub serial_mismatch: u64,
    pub init_id_mismatch: u64,
    pub assembly: AssemblyStats,
}

impl DecodeStats {
    /// Total packets dropped before assembly.
    pub fn dropped(&self) -> u64 {
        self.wrong_size
            + self.unknown_packet_type
            + self.bad_crc
            + self.serial_mismatch
            + self.init_id_mismatch
    }

    fn count(&mut self, e: PacketError) {
        match e {
            PacketError::WrongSize { .. } => self.wrong_size += 1,
            PacketError::UnknownPacketType(_) => self.unknown_packet_type += 1,
            PacketError::BadCrc => self.bad_crc += 1,
            PacketError::SerialMismatch => self.serial_mismatch += 1,
            PacketError::InitIdMismatch => self.init_id_mismatch += 1,
            PacketError::BadMeasurementId(_) => self.assembly.bad_measurement_ids += 1,
        }
    }
}

/// Checks a decoder applies beyond the layout.
#[derive(Debug, Clone, Copy)]
pub struct DecodeOptions {
    /// Verify the footer CRC where the firmware fills one.
    pub check_crc: bool,
    /// Drop packets whose serial differs from the metadata's (when both are known).
    pub check_serial: bool,
    /// Drop packets whose init_id differs from the metadata's (when both are known). The
    /// daemon turns this into "re-read metadata" instead.
    pub check_init_id: bool,
    /// Which channels to copy into scans. Range alone (all XYZ and perception need) is
    /// about twice as fast as every channel of a single-return profile.
    pub fields: Fields,
}

impl Default for DecodeOptions {
    fn default() -> Self {
        DecodeOptions {
            check_crc: true,
            check_serial: true,
            check_init_id: true,
            fields: Fields::All,
        }
    }
}

pub struct SensorDecoder {
    info: SensorInfo,
    format: PacketFormat,
    assembler: ScanAssembler,
    options: DecodeOptions,
    stats: DecodeStats,
}

impl SensorDecoder {
    pub fn new(info: SensorInfo, options: DecodeOptions) -> SensorDecoder {
        let format = info.packet_format();
        let mut assembler = ScanAssembler::new(&info);
        assembler.set_fields(options.fields);
        SensorDecoder {
            info,
            format,
            assembler,
            options,
            stats: DecodeStats::default(),
        }
    }

    pub fn info(&self) -> &SensorInfo {
        &self.info
    }

    pub fn format(&self) -> &PacketFormat {
        &self.format
    }

    pub fn stats(&self) -> DecodeStats {
        DecodeStats {
            assembly: self.assembler.stats,
            ..self.stats
        }
    }

    /// Validates a lidar datagram without assembling it.
    pub fn check_lidar<'b>(
        &self,
        bytes: &'b [u8],
    ) -> Result<LidarPacket<'_, &'b [u8]>, PacketError> {
        let p = LidarPacket::new_checked(bytes, &self.format)?;
        if self.options.check_crc && !p.crc_ok() {
            return Err(PacketError::BadCrc);
        }
        if self.options.check_serial && self.info.prod_sn != 0 {
            if let Some(sn) = p.prod_sn() {
                if sn != self.info.prod_sn {
                    return Err(PacketError::SerialMismatch);
                }
            }
        }
        if self.options.check_init_id && self.info.init_id != 0 {
            if let Some(id) = p.init_id() {
                if id != self.info.init_id {
                    return Err(PacketError::InitIdMismatch);
                }
            }
        }
        Ok(p)
    }

    /// Decodes a lidar datagram; `on_scan` receives each scan it completes.
    pub fn lidar(
        &mut self,
        bytes: &[u8],
        on_scan: impl FnMut(&LidarScan),
    ) -> Result<(), PacketError> {
        self.stats.lidar_packets += 1;
        // The checked view borrows all of `self`; re-wrap unchecked to assemble.
        let checked = self.check_lidar(bytes).map(|_| ());
        match checked {
            Ok(()) => {
                self.stats.accepted_lidar += 1;
                let p = LidarPacket::new_unchecked(bytes, &self.format);
                self.assembler.push(&p, on_scan);
                Ok(())
            }
            Err(e) => {
                self.stats.count(e);
                Err(e)
            }
        }
    }

    /// Decodes an IMU datagram into its samples (`on_sample` per measurement).
    pub fn imu(
        &mut self,
        bytes: &[u8],
        mut on_sample: impl FnMut(&ImuRepr),
    ) -> Result<(), PacketError> {
        self.stats.imu_packets += 1;
        match ImuPacket::new_checked(bytes, self.format.imu) {
            Ok(p) => {
                self.stats.accepted_imu += 1;
                for i in 0..p.measurements() {
                    on_sample(&ImuRepr::parse(&p, i));
                }
                Ok(())
            }
            Err(e) => {
                self.stats.count(e);
                Err(e)
            }
        }
    }

    /// Releases the scan in progress (end of capture, or the sensor went silent).
    pub fn flush(&mut self, on_scan: impl FnMut(&LidarScan)) {
        self.assembler.flush(on_scan);
    }
}
