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
//! Both scan buffers are allocated once; steady-state assembly allocates nothing.

use super::metadata::SensorInfo;
use super::packet::lidar::LidarPacket;
use super::packet::{Channel, ChannelLayout, LidarHeaderRepr, LidarProfile, PacketFormat};

/// One scan's images, staggered (columns in measurement order), row-major H x W.
#[derive(Debug, Clone)]
pub struct LidarScan {
    pub w: usize,
    pub h: usize,
    pub frame_id: u32,
    /// Range in millimetres, first return.
    pub range: Vec<u32>,
    /// Second return (dual profiles; empty otherwise).
    pub range2: Vec<u32>,
    pub signal: Vec<u16>,
    pub signal2: Vec<u16>,
    pub reflectivity: Vec<u16>,
    pub reflectivity2: Vec<u16>,
    pub near_ir: Vec<u16>,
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
    pub fn new(w: usize, h: usize, profile: LidarProfile) -> LidarScan {
        let n = w * h;
        let dual = profile.is_dual();
        let has = |c| profile.channel(c).is_some();
        LidarScan {
            w,
            h,
            frame_id: 0,
            range: vec![0; n],
            range2: if dual { vec![0; n] } else { Vec::new() },
            signal: if has(Channel::Signal) {
                vec![0; n]
            } else {
                Vec::new()
            },
            signal2: if has(Channel::Signal2) {
                vec![0; n]
            } else {
                Vec::new()
            },
            reflectivity: vec![0; n],
            reflectivity2: if dual { vec![0; n] } else { Vec::new() },
            near_ir: vec![0; n],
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

    fn clear(&mut self, frame_id: u32, window_columns: usize) {
        for v in [&mut self.range, &mut self.range2] {
            v.fill(0);
        }
        for v in [
            &mut self.signal,
            &mut self.signal2,
            &mut self.reflectivity,
            &mut self.reflectivity2,
            &mut self.near_ir,
        ] {
            v.fill(0);
        }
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
    current: LidarScan,
    done: LidarScan,
    has_current: bool,
    last_released: Option<u32>,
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
            done: LidarScan::new(w, h, format.profile),
            format,
            has_current: false,
            last_released: None,
            stats: AssemblyStats::default(),
        }
    }

    pub fn format(&self) -> &PacketFormat {
        &self.format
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
            on_scan(&self.done);
        }
        if !self.has_current {
            if let Some(last) = self.last_released {
                if fid == last || self.older(fid, last) {
                    self.stats.late_packets += 1;
                    return;
                }
            }
            self.current.clear(fid, self.window_columns);
            self.has_current = true;
        }
        self.write_packet(p);
        if self.current.valid_columns >= self.window_columns {
            self.release();
            on_scan(&self.done);
        }
    }

    /// Releases the scan in progress, if any (end of a capture, or a sensor gone silent).
    pub fn flush(&mut self, mut on_scan: impl FnMut(&LidarScan)) {
        if self.has_current {
            self.release();
            on_scan(&self.done);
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
        std::mem::swap(&mut self.current, &mut self.done);
    }

    fn write_packet<T: AsRef<[u8]>>(&mut self, p: &LidarPacket<'_, T>) {
        let w = self.current.w;
        self.current.packets += 1;
        self.current.header = LidarHeaderRepr::parse(p);
        // Bookkeeping per column first; pixels are then copied row by row (below).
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
        write_block(f.profile, p.bytes(), &geometry, &valid, &mut self.current);
    }
}

/// Most columns a packet may carry (the metadata validation enforces it).
pub const MAX_COLUMNS_PER_PACKET: usize = 64;

/// Where a packet's pixels sit: column `ci`'s beam `row` starts at
/// `first_pixel + ci * col_size + row * pixel_size`.
struct BlockGeometry {
    first_pixel: usize,
    col_size: usize,
    w: usize,
}

/// Copies the pixels of a packet's valid columns into the scan's row-major images, row by
/// row: all of a packet's columns of one row land in one or two cache lines of each image,
/// where a column-by-column copy would touch a different page for every beam.
fn write_block(
    profile: LidarProfile,
    bytes: &[u8],
    g: &BlockGeometry,
    cols: &[(usize, usize)],
    s: &mut LidarScan,
) {
    match profile {
        LidarProfile::Legacy => rows::<Legacy>(bytes, g, cols, s),
        LidarProfile::RNG19_RFL8_SIG16_NIR16 => rows::<Single>(bytes, g, cols, s),
        LidarProfile::RNG19_RFL8_SIG16_NIR16_DUAL => rows::<Dual>(bytes, g, cols, s),
        LidarProfile::RNG15_RFL8_NIR8 => rows::<LowRate>(bytes, g, cols, s),
        LidarProfile::FUSA_RNG15_RFL8_NIR8_DUAL => rows::<FusaDual>(bytes, g, cols, s),
    }
}

/// A profile's channel layout as compile-time constants, so that each channel read in the
/// per-pixel loop is a load at a fixed offset with a fixed mask.
trait Layout {
    const P: LidarProfile;
    const SIZE: usize = Self::P.pixel_size();
    const RANGE: Option<ChannelLayout> = Self::P.channel(Channel::Range);
    const RANGE2: Option<ChannelLayout> = Self::P.channel(Channel::Range2);
    const SIGNAL: Option<ChannelLayout> = Self::P.channel(Channel::Signal);
    const SIGNAL2: Option<ChannelLayout> = Self::P.channel(Channel::Signal2);
    const REFL: Option<ChannelLayout> = Self::P.channel(Channel::Reflectivity);
    const REFL2: Option<ChannelLayout> = Self::P.channel(Channel::Reflectivity2);
    const NIR: Option<ChannelLayout> = Self::P.channel(Channel::NearIr);
}
struct Legacy;
struct Single;
struct Dual;
struct LowRate;
struct FusaDual;
impl Layout for Legacy {
    const P: LidarProfile = LidarProfile::Legacy;
}
impl Layout for Single {
    const P: LidarProfile = LidarProfile::RNG19_RFL8_SIG16_NIR16;
}
impl Layout for Dual {
    const P: LidarProfile = LidarProfile::RNG19_RFL8_SIG16_NIR16_DUAL;
}
impl Layout for LowRate {
    const P: LidarProfile = LidarProfile::RNG15_RFL8_NIR8;
}
impl Layout for FusaDual {
    const P: LidarProfile = LidarProfile::FUSA_RNG15_RFL8_NIR8_DUAL;
}

#[inline(always)]
fn rows<L: Layout>(bytes: &[u8], g: &BlockGeometry, cols: &[(usize, usize)], s: &mut LidarScan) {
    // One pixel iterator per valid column, advanced together row by row.
    let mut its: heapless::Vec<(core::slice::ChunksExact<'_, u8>, usize), MAX_COLUMNS_PER_PACKET> =
        heapless::Vec::new();
    let h = s.h;
    for &(ci, m) in cols {
        let start = g.first_pixel + ci * g.col_size;
        if let Some(px) = bytes.get(start..start + h * L::SIZE) {
            let _ = its.push((px.chunks_exact(L::SIZE), m));
        }
    }
    // Images as local slices: their pointers and lengths stay in registers across the loop.
    let range = &mut s.range[..];
    let range2 = &mut s.range2[..];
    let signal = &mut s.signal[..];
    let signal2 = &mut s.signal2[..];
    let refl = &mut s.reflectivity[..];
    let refl2 = &mut s.reflectivity2[..];
    let nir = &mut s.near_ir[..];
    for row in 0..h {
        let base = row * g.w;
        for (it, m) in its.iter_mut() {
            let Some(chunk) = it.next() else { continue };
            let mut p = [0u8; 16];
            p[..L::SIZE].copy_from_slice(chunk);
            let i = base + *m;
            if let Some(l) = L::RANGE {
                range[i] = l.read_padded(&p);
            }
            if let Some(l) = L::RANGE2 {
                range2[i] = l.read_padded(&p);
            }
            if let Some(l) = L::SIGNAL {
                signal[i] = l.read_padded(&p) as u16;
            }
            if let Some(l) = L::SIGNAL2 {
                signal2[i] = l.read_padded(&p) as u16;
            }
            if let Some(l) = L::REFL {
                refl[i] = l.read_padded(&p) as u16;
            }
            if let Some(l) = L::REFL2 {
                refl2[i] = l.read_padded(&p) as u16;
            }
            if let Some(l) = L::NIR {
                nir[i] = l.read_padded(&p) as u16;
            }
        }
    }
}
