//! Scan assembly: lidar packets in, whole scans (H x W images) out.
//!
//! Columns land at their measurement_id, so packets may arrive in any order within a frame. A
//! scan is released as soon as every column of the column window has arrived (no waiting for
//! the next frame), or when a packet of a newer frame arrives, in which case it is flagged
//! incomplete with its valid-column count. Packets of a frame already released are late: they
//! are counted and dropped rather than starting a bogus scan. Frame ids wrap (u16, or u32 with
//! the FUSA header); "late" is decided modulo the wrap, and a frame id far behind the current
//! one means the sensor's counter restarted, which begins a new scan.
//!
//! One scan buffer, allocated once, serves every frame: a released scan is handed to the
//! caller's callback before the next packet is written, so nothing needs a second one (half
//! the memory per sensor, and half the image lines the pixel copy keeps in cache). Steady-state
//! assembly allocates nothing.

pub use super::image::{Image, Pixel};
use super::metadata::SensorInfo;
use super::packet::lidar::LidarPacket;
use super::packet::{Channel, LidarHeaderRepr, LidarProfile, PacketFormat};
use super::pixels::{BlockGeometry, write_block};
pub use super::pixels::{Fields, MAX_COLUMNS_PER_PACKET};

/// One scan's images, staggered (columns in measurement order), row-major H x W; each
/// image starts on a cache line ([`Image`]).
#[derive(Debug, Clone)]
pub struct LidarScan {
    pub w: usize,
    pub h: usize,
    pub frame_id: u32,
    /// Range in millimetres, first return.
    pub range: Image<u32>,
    /// Second return (dual profiles; empty otherwise).
    pub range2: Image<u32>,
    pub signal: Image<u16>,
    pub signal2: Image<u16>,
    pub reflectivity: Image<u16>,
    pub reflectivity2: Image<u16>,
    pub near_ir: Image<u16>,
    /// Per column: timestamp (ns), measurement id, status word, and whether it arrived.
    pub timestamp: Vec<u64>,
    pub measurement_id: Vec<u16>,
    pub status: Vec<u32>,
    pub received: Vec<bool>,
    /// Columns of the window that arrived with valid status.
    pub valid_columns: usize,
    /// Columns of the window (what a complete scan has).
    pub window_columns: usize,
    pub complete: bool,
    pub packets: u32,
    /// The header of the latest packet of this scan (init_id, alerts, thermal state, ...).
    pub header: LidarHeaderRepr,
}

impl LidarScan {
    /// The 16-bit images (signal, reflectivity, near-IR, second returns), for the loops that
    /// treat every channel but range alike (clearing, prefetching, checks).
    pub fn images16(&self) -> [&Image<u16>; 5] {
        [
            &self.signal,
            &self.signal2,
            &self.reflectivity,
            &self.reflectivity2,
            &self.near_ir,
        ]
    }

    /// [`Self::images16`], writable.
    pub fn images16_mut(&mut self) -> [&mut Image<u16>; 5] {
        [
            &mut self.signal,
            &mut self.signal2,
            &mut self.reflectivity,
            &mut self.reflectivity2,
            &mut self.near_ir,
        ]
    }

    pub fn new(w: usize, h: usize, profile: LidarProfile) -> LidarScan {
        let n = w * h;
        let dual = profile.is_dual();
        let has = |c| profile.channel(c).is_some();
        LidarScan {
            w,
            h,
            frame_id: 0,
            range: Image::zeroed(n),
            range2: if dual {
                Image::zeroed(n)
            } else {
                Image::default()
            },
            signal: if has(Channel::Signal) {
                Image::zeroed(n)
            } else {
                Image::default()
            },
            signal2: if has(Channel::Signal2) {
                Image::zeroed(n)
            } else {
                Image::default()
            },
            reflectivity: Image::zeroed(n),
            reflectivity2: if dual {
                Image::zeroed(n)
            } else {
                Image::default()
            },
            near_ir: Image::zeroed(n),
            timestamp: vec![0; w],
            measurement_id: vec![0; w],
            status: vec![0; w],
            received: vec![false; w],
            valid_columns: 0,
            window_columns: w,
            complete: false,
            packets: 0,
            header: LidarHeaderRepr::default(),
        }
    }

    /// Starts a new frame. The images are not cleared: the assembler zeroes the columns a
    /// frame did not fill when it releases the scan (a complete scan needs none of that).
    fn clear(&mut self, frame_id: u32, window_columns: usize) {
        self.timestamp.fill(0);
        self.measurement_id.fill(0);
        self.status.fill(0);
        self.received.fill(false);
        self.frame_id = frame_id;
        self.valid_columns = 0;
        self.window_columns = window_columns;
        self.complete = false;
        self.packets = 0;
    }

    /// Pixels with a nonzero first-return range.
    pub fn valid_points(&self) -> usize {
        self.range.iter().filter(|r| **r != 0).count()
    }

    /// Copies a staggered image into image order: row r's column c moves to c + shift[r].
    pub fn destagger<T: Copy>(&self, shift: &[i32], staggered: &[T], out: &mut [T]) {
        destagger(self.w, self.h, shift, staggered, out);
    }
}

/// Staggered -> image order for a row-major H x W image.
pub fn destagger<T: Copy>(w: usize, h: usize, shift: &[i32], staggered: &[T], out: &mut [T]) {
    for r in 0..h.min(shift.len()) {
        let s = shift[r].rem_euclid(w as i32) as usize;
        let src = &staggered[r * w..(r + 1) * w];
        let dst = &mut out[r * w..(r + 1) * w];
        dst[s..].copy_from_slice(&src[..w - s]);
        dst[..s].copy_from_slice(&src[w - s..]);
    }
}

/// Image order -> staggered, the inverse of [`destagger`].
pub fn restagger<T: Copy>(w: usize, h: usize, shift: &[i32], image: &[T], out: &mut [T]) {
    let inv: Vec<i32> = shift.iter().map(|s| -s).collect();
    destagger(w, h, &inv, image, out);
}

/// How many frames back a packet may be and still count as late rather than as a restart.
pub const LATE_FRAMES: u64 = 2;

/// What the assembler counted besides scans.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub struct AssemblyStats {
    pub scans_complete: u64,
    pub scans_partial: u64,
    /// Packets of a frame already released (arrived after the next frame began or completed).
    pub late_packets: u64,
    /// Columns whose measurement id was already filled in this frame.
    pub duplicate_columns: u64,
    /// Columns with a measurement id past the frame width.
    pub bad_measurement_ids: u64,
    /// Columns flagged invalid by their status.
    pub invalid_columns: u64,
    /// Columns outside the column window.
    pub out_of_window_columns: u64,
}

/// Turns a stream of lidar packets from one sensor into scans.
pub struct ScanAssembler {
    format: PacketFormat,
    window: (usize, usize),
    window_columns: usize,
    modulus: u64,
    /// The frame being filled; when released, the scan handed to the callback.
    current: LidarScan,
    /// Columns of `current` whose pixels were written this frame.
    written: Vec<bool>,
    /// Runs of columns not written (start, length), found at release; capacity for all.
    unwritten: Vec<(usize, usize)>,
    has_current: bool,
    last_released: Option<u32>,
    fields: Fields,
    /// Whether any packet's pixels were written (else the images are all zero, as made).
    written_any: bool,
    pub stats: AssemblyStats,
}

impl ScanAssembler {
    pub fn new(info: &SensorInfo) -> ScanAssembler {
        let format = info.packet_format();
        let (w, h) = (info.columns_per_frame, info.pixels_per_column);
        ScanAssembler {
            modulus: format.frame_id_modulus(),
            window: info.column_window,
            window_columns: info.window_columns(),
            current: LidarScan::new(w, h, format.profile),
            written: vec![false; w],
            unwritten: Vec::with_capacity(w.div_ceil(2)),
            format,
            has_current: false,
            last_released: None,
            fields: Fields::All,
            written_any: false,
            stats: AssemblyStats::default(),
        }
    }

    pub fn format(&self) -> &PacketFormat {
        &self.format
    }

    /// Which channels to decode from now on; channels not decoded stay zero.
    ///
    /// The images these fields write are backed with memory here ([`Image::prefault`]): a
    /// daemon makes its decoder once, and its first scans then take no page faults.
    pub fn set_fields(&mut self, fields: Fields) {
        let s = &mut self.current;
        s.range.prefault();
        s.range2.prefault();
        if fields == Fields::All {
            for v in s.images16_mut() {
                v.prefault();
            }
        }
        let before = std::mem::replace(&mut self.fields, fields);
        if before == fields || !self.written_any {
            // Nothing decoded with other fields: the images hold no stale channels.
            return;
        }
        // Channels decoded before would otherwise keep stale pixels.
        let s = &mut self.current;
        for v in [&mut s.range, &mut s.range2] {
            v.fill(0);
        }
        for v in s.images16_mut() {
            v.fill(0);
        }
    }

    /// Whether `a` is a slightly older frame id than `b` (modulo the wrap): a late packet.
    /// Further back than [`LATE_FRAMES`] is no late packet but a restarted frame counter
    /// (sensor reboot, replayed capture), which starts a new scan instead of being dropped.
    fn older(&self, a: u32, b: u32) -> bool {
        let d = (b as u64 + self.modulus - a as u64) % self.modulus;
        d != 0 && d <= LATE_FRAMES
    }

    fn in_window(&self, m: usize) -> bool {
        let (a, b) = self.window;
        if a <= b {
            (a..=b).contains(&m)
        } else {
            m >= a || m <= b
        }
    }

    /// Adds one validated packet; calls `on_scan` for each scan it releases (at most two: the
    /// previous frame's, and this frame's when this packet completes it).
    pub fn push<T: AsRef<[u8]>>(
        &mut self,
        p: &LidarPacket<'_, T>,
        mut on_scan: impl FnMut(&LidarScan),
    ) {
        let fid = p.frame_id();
        if self.has_current && fid != self.current.frame_id {
            if self.older(fid, self.current.frame_id) {
                self.stats.late_packets += 1;
                return;
            }
            self.release();
            on_scan(&self.current);
        }
        if !self.has_current {
            if let Some(last) = self.last_released {
                if fid == last || self.older(fid, last) {
                    self.stats.late_packets += 1;
                    return;
                }
            }
            self.current.clear(fid, self.window_columns);
            self.written.fill(false);
            self.has_current = true;
        }
        self.write_packet(p);
        if self.current.valid_columns >= self.window_columns {
            self.release();
            on_scan(&self.current);
        }
    }

    /// Releases the scan in progress, if any (end of a capture, or a sensor gone silent).
    pub fn flush(&mut self, mut on_scan: impl FnMut(&LidarScan)) {
        if self.has_current {
            self.release();
            on_scan(&self.current);
        }
    }

    fn release(&mut self) {
        let s = &mut self.current;
        s.complete = s.valid_columns >= s.window_columns;
        if s.complete {
            self.stats.scans_complete += 1;
        } else {
            self.stats.scans_partial += 1;
        }
        self.last_released = Some(s.frame_id);
        self.has_current = false;
        self.zero_unwritten();
    }

    /// Zeroes the pixels of every column this frame did not write (missing, invalid or
    /// outside the window), so that they read as "no return". Images are not cleared when a
    /// frame starts: a complete scan overwrites every pixel, and this is cheaper than a
    /// memset of the whole scan per frame.
    fn zero_unwritten(&mut self) {
        self.unwritten.clear();
        let mut m = 0;
        while m < self.written.len() {
            if self.written[m] {
                m += 1;
                continue;
            }
            let start = m;
            while m < self.written.len() && !self.written[m] {
                m += 1;
            }
            // Capacity holds every possible run (they alternate with written ones).
            if self.unwritten.len() < self.unwritten.capacity() {
                self.unwritten.push((start, m - start));
            }
        }
        if self.unwritten.is_empty() {
            return;
        }
        let s = &mut self.current;
        let w = s.w;
        let zero = |img: &mut [u32]| zero_runs(img, w, &self.unwritten);
        zero(&mut s.range);
        zero(&mut s.range2);
        for v in s.images16_mut() {
            zero_runs(v, w, &self.unwritten);
        }
    }

    fn write_packet<T: AsRef<[u8]>>(&mut self, p: &LidarPacket<'_, T>) {
        self.written_any = true;
        let w = self.current.w;
        self.current.packets += 1;
        self.current.header = LidarHeaderRepr::parse(p);
        // Bookkeeping per column first; then the pixels of the valid columns (below).
        let mut valid: heapless::Vec<(usize, usize), MAX_COLUMNS_PER_PACKET> = heapless::Vec::new();
        for (ci, c) in p.columns().enumerate() {
            let m = c.measurement_id() as usize;
            if m >= w {
                self.stats.bad_measurement_ids += 1;
                continue;
            }
            if !self.in_window(m) {
                self.stats.out_of_window_columns += 1;
                continue;
            }
            let scan = &mut self.current;
            if scan.received[m] {
                self.stats.duplicate_columns += 1;
                continue;
            }
            scan.status[m] = c.status();
            scan.received[m] = true;
            // Invalid columns carry a timestamp on the wire, but nothing was measured: keep
            // 0 as Ouster's SDK does, so that consumers see "no data" consistently.
            if !c.is_valid() {
                self.stats.invalid_columns += 1;
                continue;
            }
            scan.timestamp[m] = c.timestamp();
            scan.measurement_id[m] = m as u16;
            scan.valid_columns += 1;
            self.written[m] = true;
            // Metadata limits columns_per_packet to MAX_COLUMNS_PER_PACKET, so this fits.
            let _ = valid.push((ci, m));
        }
        let f = &self.format;
        let first_pixel = f.packet_header_size + f.col_header_size;
        let geometry = BlockGeometry {
            first_pixel,
            col_size: f.col_size,
            w,
        };
        write_block(
            true,
            f.profile,
            self.fields,
            p.bytes(),
            &geometry,
            &valid,
            &mut self.current,
        );
    }
}

/// Zeroes columns `start..start + len` of every row of a row-major image `w` wide.
fn zero_runs<T: Copy + Default>(img: &mut [T], w: usize, runs: &[(usize, usize)]) {
    for row in img.chunks_exact_mut(w) {
        for &(start, len) in runs {
            if let Some(r) = row.get_mut(start..start + len) {
                r.fill(T::default());
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ouster::emit::PacketEmitter;
    use crate::ouster::metadata::synthetic_sensor;
    use crate::ouster::packet::PixelRepr;

    #[test]
    fn switching_fields_after_decoding_clears_the_channels_no_longer_decoded() {
        let profile = LidarProfile::RNG19_RFL8_SIG16_NIR16_DUAL;
        let info = synthetic_sensor("OS-1-32", 32, "512x10", profile).unwrap();
        let mut em = PacketEmitter::new(&info);
        let mut a = ScanAssembler::new(&info);
        // Fresh images are zero; choosing fields before any packet changes nothing.
        a.set_fields(Fields::Range);
        a.set_fields(Fields::All);
        let px = |m: usize, b: usize| PixelRepr {
            range: 1000 + 8 * (m + b) as u32,
            range2: 2000,
            signal: 7,
            signal2: 8,
            reflectivity: 9,
            reflectivity2: 10,
            near_ir: 16,
        };
        let mut scans = 0;
        for f in 1..=2 {
            let mut packets = Vec::new();
            em.emit_frame(f, |m| m as u64, px, |p| packets.push(p.to_vec()));
            let format = a.format().clone();
            for p in &packets {
                a.push(&LidarPacket::new_unchecked(&p[..], &format), |s| {
                    assert!(s.complete);
                    assert!(s.signal.iter().all(|&v| v == 7) && s.near_ir.iter().all(|&v| v == 16));
                    scans += 1;
                });
            }
        }
        assert_eq!(scans, 2);
        a.set_fields(Fields::Range);
        for img in a.current.images16() {
            assert!(img.iter().all(|&v| v == 0));
        }
    }
}
