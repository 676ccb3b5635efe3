//! Copying a packet's pixels into a scan's row-major H x W images, one function per profile.
//!
//! This is the decoder's inner loop (2048 pixels per OS1-128 packet). The columns of a packet
//! normally carry consecutive measurement ids, so for each beam row the packet's pixels land
//! in one contiguous run of each image: the loop goes row by row, and within a row over the
//! run's columns. With the profile's channel layouts as compile-time constants each channel
//! read is a single load, mask and shift; the only per-pixel check is the pixel slice.
//!
//! What limits it is not the arithmetic but the destination: a packet writes one or two
//! cache lines in each of H rows of every image, rows 8 KiB apart at 2048 columns (other
//! pages, the same few cache sets), and a scan (2.5 MB for single return, all channels) does
//! not stay in L2 from one frame to the next. Every line would be a read-for-ownership miss,
//! serialised behind the stores. So as each row is written, the lines the next packet will
//! write in it (the same row, the next columns) are prefetched, and they arrive while the
//! next packet is received and checked. Measured in the decode bench (same binary, prefetch
//! switched off by hand): about twice the packet rate with it.

use super::packet::{Channel, ChannelLayout, LidarProfile};
use super::scan::LidarScan;

/// Most columns a packet may carry (the metadata validation enforces it).
pub const MAX_COLUMNS_PER_PACKET: usize = 64;

/// Where a packet's pixels sit: column `ci`'s beam `row` starts at
/// `first_pixel + ci * col_size + row * pixel_size`.
pub(super) struct BlockGeometry {
    pub first_pixel: usize,
    pub col_size: usize,
    pub w: usize,
}

/// Which channels to copy (the others are left as they are, normally zero).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Fields {
    /// Every channel the profile carries.
    All,
    /// Range (and the second return's range) only: what XYZ and perception need.
    Range,
}

/// Copies the pixels of the valid columns `cols` (column index in the packet, measurement id)
/// into `s`. Runs of consecutive columns with consecutive ids are copied together.
pub(super) fn write_block(
    profile: LidarProfile,
    fields: Fields,
    bytes: &[u8],
    g: &BlockGeometry,
    cols: &[(usize, usize)],
    s: &mut LidarScan,
) {
    let mut i = 0;
    while i < cols.len() {
        let (ci, m) = cols[i];
        let mut n = 1;
        while i + n < cols.len() && cols[i + n] == (ci + n, m + n) {
            n += 1;
        }
        let run = Run { ci, m, n };
        match (profile, fields) {
            (LidarProfile::Legacy, Fields::All) => rows::<Legacy, true>(bytes, g, &run, s),
            (LidarProfile::Legacy, Fields::Range) => rows::<Legacy, false>(bytes, g, &run, s),
            (LidarProfile::RNG19_RFL8_SIG16_NIR16, Fields::All) => {
                rows::<Single, true>(bytes, g, &run, s)
            }
            (LidarProfile::RNG19_RFL8_SIG16_NIR16, Fields::Range) => {
                rows::<Single, false>(bytes, g, &run, s)
            }
            (LidarProfile::RNG19_RFL8_SIG16_NIR16_DUAL, Fields::All) => {
                rows::<Dual, true>(bytes, g, &run, s)
            }
            (LidarProfile::RNG19_RFL8_SIG16_NIR16_DUAL, Fields::Range) => {
                rows::<Dual, false>(bytes, g, &run, s)
            }
            (LidarProfile::RNG15_RFL8_NIR8, Fields::All) => {
                rows::<LowRate, true>(bytes, g, &run, s)
            }
            (LidarProfile::RNG15_RFL8_NIR8, Fields::Range) => {
                rows::<LowRate, false>(bytes, g, &run, s)
            }
            (LidarProfile::FUSA_RNG15_RFL8_NIR8_DUAL, Fields::All) => {
                rows::<FusaDual, true>(bytes, g, &run, s)
            }
            (LidarProfile::FUSA_RNG15_RFL8_NIR8_DUAL, Fields::Range) => {
                rows::<FusaDual, false>(bytes, g, &run, s)
            }
        }
        i += n;
    }
}

/// `n` columns starting at packet column `ci`, carrying measurement ids `m..m + n`.
struct Run {
    ci: usize,
    m: usize,
    n: usize,
}

/// A profile's channel layout as compile-time constants.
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

/// A channel's value from a pixel slice of the profile's pixel size: with `l` constant and
/// `px.len()` known, the index checks fold away. Whole-width loads (`first_chunk`) on
/// purpose: assembling the value from single bytes lets the mask eliminate the top byte
/// before the loads are merged, leaving three byte loads and shifts instead of one load.
#[inline(always)]
fn read(px: &[u8], l: ChannelLayout) -> u32 {
    let at = px.get(l.offset..).unwrap_or(&[]);
    let raw = match l.bytes {
        1 => at.first().map_or(0, |b| *b as u32),
        2 => at
            .first_chunk::<2>()
            .map_or(0, |b| u16::from_le_bytes(*b) as u32),
        _ => at.first_chunk::<4>().map_or(0, |b| u32::from_le_bytes(*b)),
    };
    (raw & l.mask) << l.shift
}

/// This row's run of an image, or an empty slice for a channel not copied.
#[inline(always)]
fn run_of<T>(img: &mut [T], copy: bool, o: usize, n: usize) -> &mut [T] {
    if copy {
        img.get_mut(o..o + n).unwrap_or(&mut [])
    } else {
        &mut []
    }
}

#[inline(always)]
fn rows<L: Layout, const ALL: bool>(bytes: &[u8], g: &BlockGeometry, run: &Run, s: &mut LidarScan) {
    let (h, w, n) = (s.h, g.w, run.n);
    let start = g.first_pixel + run.ci * g.col_size;
    // The run's bytes, checked once: the last column's last pixel ends inside them.
    let Some(src) = bytes.get(start..start + (n - 1) * g.col_size + h * L::SIZE) else {
        return;
    };
    if run.m + n > w || s.range.len() < h * w {
        return;
    }
    // The next packet's run in this row: columns `m + n..m + 2n`, none at the frame's end.
    let ahead = (run.m + n < w).then(|| (n, (2 * n).min(w - run.m) - 1));
    for row in 0..h {
        let o = row * w + run.m;
        if let Some((first, last)) = ahead {
            // Prefetched now, the lines arrive while the next packet is received and checked.
            prefetch_run(&s.range, o + first, o + last);
            prefetch_run(&s.range2, o + first, o + last);
            if ALL {
                for img in [
                    &s.signal,
                    &s.signal2,
                    &s.reflectivity,
                    &s.reflectivity2,
                    &s.near_ir,
                ] {
                    prefetch_run(img, o + first, o + last);
                }
            }
        }
        let range = &mut s.range[o..o + n];
        let range2 = run_of(&mut s.range2, L::RANGE2.is_some(), o, n);
        let signal = run_of(&mut s.signal, ALL && L::SIGNAL.is_some(), o, n);
        let signal2 = run_of(&mut s.signal2, ALL && L::SIGNAL2.is_some(), o, n);
        let refl = run_of(&mut s.reflectivity, ALL && L::REFL.is_some(), o, n);
        let refl2 = run_of(&mut s.reflectivity2, ALL && L::REFL2.is_some(), o, n);
        let nir = run_of(&mut s.near_ir, ALL && L::NIR.is_some(), o, n);
        let mut at = row * L::SIZE;
        for k in 0..n {
            let Some(px) = src.get(at..at + L::SIZE) else {
                break;
            };
            at += g.col_size;
            if let Some(l) = L::RANGE {
                range[k] = read(px, l);
            }
            let put16 = |img: &mut [u16], l: Option<ChannelLayout>| {
                if let (Some(l), Some(d)) = (l, img.get_mut(k)) {
                    *d = read(px, l) as u16;
                }
            };
            if let (Some(l), Some(d)) = (L::RANGE2, range2.get_mut(k)) {
                *d = read(px, l);
            }
            if ALL {
                put16(signal, L::SIGNAL);
                put16(signal2, L::SIGNAL2);
                put16(refl, L::REFL);
                put16(refl2, L::REFL2);
                put16(nir, L::NIR);
            }
        }
    }
}

/// Prefetches the first and last line of `img[first..=last]` (nothing for an empty image).
#[inline(always)]
fn prefetch_run<T>(img: &[T], first: usize, last: usize) {
    if let (Some(a), Some(b)) = (img.get(first), img.get(last)) {
        prefetch(a);
        prefetch(b);
    }
}

/// A hint to bring the line holding `v` into L2; nothing where there is no such hint.
#[inline(always)]
fn prefetch<T>(v: &T) {
    #[cfg(target_arch = "x86_64")]
    // SAFETY: PREFETCHT1 is part of SSE, which every x86_64 CPU has; a prefetch only hints the
    // cache, never faults, and reads or writes nothing visible to the program.
    unsafe {
        use core::arch::x86_64::{_MM_HINT_T1, _mm_prefetch};
        _mm_prefetch::<_MM_HINT_T1>((v as *const T).cast::<i8>());
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = v;
}
