//! Copying a packet's pixels into a scan's row-major H x W images, one function per profile.
//!
//! This is the decoder's inner loop (2048 pixels per OS1-128 packet). The columns of a packet
//! normally carry consecutive measurement ids, so for each beam row the packet's pixels land
//! in one contiguous run of each image: the loop goes row by row, and within a row over the
//! run's columns, in blocks of 16 (see [`block`]). With the profile's channel layouts as
//! compile-time constants each channel read is a single load, mask and shift, and there are
//! no per-pixel checks left. Where the CPU has AVX-512, blocks of 16 columns go through the
//! vector kernel instead (`avx512`: whole rows of a channel per store); this scalar copy stays
//! the reference the tests hold it to, and the path everywhere else.
//!
//! Besides the stores themselves (one per pixel and channel), what limits it is the
//! destination: a packet writes one or two cache lines in each of H rows of every image, rows
//! 8 KiB apart at 2048 columns (other pages, the same few cache sets), and a scan (2.5 MB for
//! single return, all channels) does not stay in L2 from one frame to the next. Every line
//! would be a read-for-ownership miss, serialised behind the stores. So as each row is
//! written, the lines the next packet will write in it (the same row, the next columns) are
//! prefetched, and they arrive while the next packet is received and checked. Measured in the
//! decode bench (same binary, prefetch switched off by hand): about twice the packet rate
//! with it (on the scalar path; the vector kernel's fewer, wider stores gain little from it).
//! What is left on the vector path is memory traffic: reading the packet, and the stores'
//! destinations (see README, Performance).

use super::packet::{Channel, ChannelLayout, LidarProfile};
use super::scan::LidarScan;

#[cfg(target_arch = "x86_64")]
mod avx512;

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

/// Whether the vector kernel runs on this CPU (x86_64 with AVX-512 F and BW).
pub(super) fn simd_available() -> bool {
    #[cfg(target_arch = "x86_64")]
    return avx512::available();
    #[cfg(not(target_arch = "x86_64"))]
    return false;
}

/// Copies the pixels of the valid columns `cols` (column index in the packet, measurement id)
/// into `s`. Runs of consecutive columns with consecutive ids are copied together, on the
/// vector kernel where `allow_simd` and the CPU has it, else on the scalar one, which stays
/// the reference the tests hold the other to (they pass `allow_simd` false for it).
pub(super) fn write_block(
    allow_simd: bool,
    profile: LidarProfile,
    fields: Fields,
    bytes: &[u8],
    g: &BlockGeometry,
    cols: &[(usize, usize)],
    s: &mut LidarScan,
) {
    let simd = allow_simd && simd_available();
    let mut i = 0;
    while i < cols.len() {
        let (ci, m) = cols[i];
        let mut n = 1;
        while i + n < cols.len() && cols[i + n] == (ci + n, m + n) {
            n += 1;
        }
        let run = Run { ci, m, n };
        match (profile, fields) {
            (LidarProfile::Legacy, Fields::All) => {
                rows::<Legacy, { Legacy::SIZE }, true>(bytes, g, &run, simd, s)
            }
            (LidarProfile::Legacy, Fields::Range) => {
                rows::<Legacy, { Legacy::SIZE }, false>(bytes, g, &run, simd, s)
            }
            (LidarProfile::RNG19_RFL8_SIG16_NIR16, Fields::All) => {
                rows::<Single, { Single::SIZE }, true>(bytes, g, &run, simd, s)
            }
            (LidarProfile::RNG19_RFL8_SIG16_NIR16, Fields::Range) => {
                rows::<Single, { Single::SIZE }, false>(bytes, g, &run, simd, s)
            }
            (LidarProfile::RNG19_RFL8_SIG16_NIR16_DUAL, Fields::All) => {
                rows::<Dual, { Dual::SIZE }, true>(bytes, g, &run, simd, s)
            }
            (LidarProfile::RNG19_RFL8_SIG16_NIR16_DUAL, Fields::Range) => {
                rows::<Dual, { Dual::SIZE }, false>(bytes, g, &run, simd, s)
            }
            (LidarProfile::RNG15_RFL8_NIR8, Fields::All) => {
                rows::<LowRate, { LowRate::SIZE }, true>(bytes, g, &run, simd, s)
            }
            (LidarProfile::RNG15_RFL8_NIR8, Fields::Range) => {
                rows::<LowRate, { LowRate::SIZE }, false>(bytes, g, &run, simd, s)
            }
            (LidarProfile::FUSA_RNG15_RFL8_NIR8_DUAL, Fields::All) => {
                rows::<FusaDual, { FusaDual::SIZE }, true>(bytes, g, &run, simd, s)
            }
            (LidarProfile::FUSA_RNG15_RFL8_NIR8_DUAL, Fields::Range) => {
                rows::<FusaDual, { FusaDual::SIZE }, false>(bytes, g, &run, simd, s)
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

/// A channel's value from a pixel of the profile's pixel size. With `l` a constant the
/// offsets are known at compile time, so there is no index check: one load, mask and shift.
/// Whole-width loads on purpose: assembling the value from single bytes lets the mask
/// eliminate the top byte before the loads are merged, leaving three byte loads and shifts.
#[inline(always)]
fn read<const SIZE: usize>(px: &[u8; SIZE], l: ChannelLayout) -> u32 {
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

/// Copies a run, in blocks of 16 columns (what every Ouster sensor sends in a packet), then
/// of 4 and 1 for what is left (packets with invalid or out-of-window columns).
#[inline(always)]
fn rows<L: Layout, const SIZE: usize, const ALL: bool>(
    bytes: &[u8],
    g: &BlockGeometry,
    run: &Run,
    simd: bool,
    s: &mut LidarScan,
) {
    let w = g.w;
    if run.m + run.n > w || s.range.len() < s.h * w {
        return;
    }
    // The next packet's run in each row: columns `m + n..m + 2n`, none at the frame's end.
    let (m, n) = (run.m, run.n);
    let mut ahead = (m + n < w).then(|| (m + n, (m + 2 * n).min(w) - 1));
    let mut k = 0;
    while k < n {
        let at = (run.ci + k, m + k);
        k += match n - k {
            16.. => block::<L, SIZE, ALL, 16>(bytes, g, at, ahead.take(), simd, s),
            4.. => block::<L, SIZE, ALL, 4>(bytes, g, at, ahead.take(), simd, s),
            _ => block::<L, SIZE, ALL, 1>(bytes, g, at, ahead.take(), simd, s),
        };
    }
}

/// Copies `N` consecutive columns (packet columns `ci..`, measurement ids `m..`) into columns
/// `m..m + N` of the images, row by row. The slices are checked before the loops (each
/// column's pixels, then each row's `N` pixels and each image's run), so that with `N` and
/// the pixel size constants the compiler drops every index check and unrolls the channel
/// loops: per pixel and channel a load, mask and store (generic over the run length, the
/// same loop was 2-3 times the instructions). With `simd` (the CPU has it), blocks of 16
/// go through the vector kernel, and only the rows it leaves come here. Returns `N`.
#[inline(always)]
fn block<L: Layout, const SIZE: usize, const ALL: bool, const N: usize>(
    bytes: &[u8],
    g: &BlockGeometry,
    (ci, m): (usize, usize),
    ahead: Option<(usize, usize)>,
    simd: bool,
    s: &mut LidarScan,
) -> usize {
    const { assert!(SIZE == L::SIZE) };
    let (h, w) = (s.h, g.w);
    // Each column's pixels as `h` pixel-sized arrays; all `h` long, so `row < h` indexes any.
    let mut cols: [&[[u8; SIZE]]; N] = [&[]; N];
    for (k, c) in cols.iter_mut().enumerate() {
        let start = g.first_pixel + (ci + k) * g.col_size;
        let Some(px) = bytes.get(start..start + h * SIZE) else {
            return N;
        };
        *c = px.as_chunks::<SIZE>().0;
        if c.len() != h {
            return N;
        }
    }
    // The rows the vector kernel copied (whole tiles of them); the loop below does the rest.
    #[cfg(target_arch = "x86_64")]
    let first = match <&[_; 16]>::try_from(cols.as_slice()) {
        // SAFETY: `simd` is only set where `avx512::available()` said the CPU has it.
        Ok(cols16) if simd => unsafe { avx512::rows16::<L, SIZE, ALL>(cols16, g, m, ahead, s) },
        _ => 0,
    };
    #[cfg(not(target_arch = "x86_64"))]
    let first = {
        let _ = simd;
        0
    };
    for row in first..h {
        let o = row * w;
        prefetch_row(s, o, ahead, ALL);
        let o = o + m;
        // The row's pixel in each column: checked here, so the channel loops below have none.
        let mut px: [&[u8; SIZE]; N] = [&[0; SIZE]; N];
        for (p, c) in px.iter_mut().zip(&cols) {
            let Some(v) = c.get(row) else { return N };
            *p = v;
        }
        if let Some(l) = L::RANGE {
            put::<_, N>(&mut s.range, o, |k| read(px[k], l));
        }
        if let Some(l) = L::RANGE2 {
            put::<_, N>(&mut s.range2, o, |k| read(px[k], l));
        }
        if ALL {
            let put16 = |img: &mut [u16], l: Option<ChannelLayout>| {
                if let Some(l) = l {
                    put::<_, N>(img, o, |k| read(px[k], l) as u16);
                }
            };
            put16(&mut s.signal, L::SIGNAL);
            put16(&mut s.signal2, L::SIGNAL2);
            put16(&mut s.reflectivity, L::REFL);
            put16(&mut s.reflectivity2, L::REFL2);
            put16(&mut s.near_ir, L::NIR);
        }
    }
    N
}

/// Prefetches, in the row starting at image index `o`, the run `ahead` the next packet will
/// write (nothing for the frame's last packet): the lines arrive while it is received.
#[inline(always)]
fn prefetch_row(s: &LidarScan, o: usize, ahead: Option<(usize, usize)>, all: bool) {
    let Some((first, last)) = ahead else { return };
    prefetch_run(&s.range, o + first, o + last);
    prefetch_run(&s.range2, o + first, o + last);
    if all {
        for img in s.images16() {
            prefetch_run(img, o + first, o + last);
        }
    }
}

/// Writes `img[o + k] = v(k)` for the `N` pixels of a row's run (one check for the run).
#[inline(always)]
fn put<T, const N: usize>(img: &mut [T], o: usize, v: impl Fn(usize) -> T) {
    if let Some(d) = img.get_mut(o..o + N) {
        for (k, d) in d.iter_mut().enumerate() {
            *d = v(k);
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

#[cfg(test)]
mod tests {
    use super::*;

    /// A packet-like buffer of pseudo-random bytes (xorshift from `seed`) for `cpp` columns
    /// of `h` pixels, and its geometry for a scan `w` wide.
    fn random_packet(
        profile: LidarProfile,
        (w, h, cpp): (usize, usize, usize),
        seed: u64,
    ) -> (Vec<u8>, BlockGeometry) {
        let col_size = 16 + h * profile.pixel_size();
        let first_pixel = 32 + 16;
        let mut x = seed | 1;
        let bytes = (0..first_pixel + cpp * col_size + 32)
            .map(|_| {
                x ^= x << 13;
                x ^= x >> 7;
                x ^= x << 17;
                (x >> 24) as u8
            })
            .collect();
        let g = BlockGeometry {
            first_pixel,
            col_size,
            w,
        };
        (bytes, g)
    }

    /// Packet columns 0.. to ids in runs of these lengths, one id skipped after each.
    fn runs(lens: &[usize]) -> Vec<(usize, usize)> {
        let (mut cols, mut m) = (Vec::new(), 0);
        for &len in lens {
            for k in 0..len {
                cols.push((cols.len(), m + k));
            }
            m += len + 1;
        }
        cols
    }

    /// Every profile and field choice, on both kernels, runs of 1 to 17 columns with gaps
    /// between them, heights that leave the vector kernel whole tiles or a remainder: each
    /// pixel equals its channel read straight from the packet bytes.
    #[test]
    fn blocks_of_any_length_copy_every_channel() {
        let cols = runs(&[16, 1, 3, 4, 7, 17, 5, 2, 9]);
        for (h, simd) in [(8, false), (8, true), (37, false), (37, true), (64, true)] {
            let w = 128;
            for profile in LidarProfile::ALL {
                let size = profile.pixel_size();
                let (bytes, g) = random_packet(profile, (w, h, MAX_COLUMNS_PER_PACKET), 7);
                for fields in [Fields::All, Fields::Range] {
                    let mut s = LidarScan::new(w, h, profile);
                    write_block(simd, profile, fields, &bytes, &g, &cols, &mut s);
                    for &(ci, m) in &cols {
                        for row in 0..h {
                            let at = g.first_pixel + ci * g.col_size + row * size;
                            let px = &bytes[at..at + size];
                            let want = |c: Channel, copied: bool| match profile.channel(c) {
                                Some(l) if copied => l.read(px),
                                _ => 0,
                            };
                            let all = fields == Fields::All;
                            let i = row * w + m;
                            let at16 = |v: &[u16]| v.get(i).map_or(0, |x| *x as u32);
                            let ctx = format!("{profile:?} h {h} simd {simd} row {row} id {m}");
                            assert_eq!(s.range[i], want(Channel::Range, true), "{ctx}");
                            let r2 = s.range2.get(i).copied().unwrap_or(0);
                            assert_eq!(r2, want(Channel::Range2, true), "{ctx}");
                            assert_eq!(at16(&s.signal), want(Channel::Signal, all), "{ctx}");
                            assert_eq!(at16(&s.signal2), want(Channel::Signal2, all), "{ctx}");
                            let rf = at16(&s.reflectivity);
                            assert_eq!(rf, want(Channel::Reflectivity, all), "{ctx}");
                            let rf2 = at16(&s.reflectivity2);
                            assert_eq!(rf2, want(Channel::Reflectivity2, all), "{ctx}");
                            assert_eq!(at16(&s.near_ir), want(Channel::NearIr, all), "{ctx}");
                        }
                    }
                    // Ids no run covers are left alone (zero).
                    let covered: Vec<usize> = cols.iter().map(|c| c.1).collect();
                    for m in (0..w).filter(|m| !covered.contains(m)) {
                        assert!(
                            (0..h).all(|r| s.range[r * w + m] == 0),
                            "{profile:?} id {m}"
                        );
                    }
                }
            }
        }
    }

    /// The vector kernel gives the scalar one's scans, image for image, on random packets of
    /// every profile: whole packets of 16 columns at 128 beams (what sensors send), and split
    /// runs at heights with a remainder of rows. Where the CPU lacks AVX-512 both sides run
    /// the scalar kernel (said on stderr; CI on such a machine only checks the fallback).
    #[test]
    fn vector_kernel_matches_the_scalar_one_on_random_packets() {
        if !simd_available() {
            eprintln!("no AVX-512 on this CPU: the vector kernel is not exercised");
        }
        let shapes = [
            (2048, 128, 16),
            (1024, 64, 16),
            (512, 33, 16),
            (256, 17, 64),
        ];
        for (seed, &(w, h, cpp)) in (1u64..).zip(&shapes) {
            let split = runs(&[16, 15, 17, 16]);
            let whole: Vec<(usize, usize)> = (0..cpp).map(|c| (c, w - cpp + c)).collect();
            for cols in [whole, split.into_iter().filter(|c| c.0 < cpp).collect()] {
                for profile in LidarProfile::ALL {
                    let (bytes, g) = random_packet(profile, (w, h, cpp), seed * 7919);
                    for fields in [Fields::All, Fields::Range] {
                        let scan = |simd| {
                            let mut s = LidarScan::new(w, h, profile);
                            write_block(simd, profile, fields, &bytes, &g, &cols, &mut s);
                            s
                        };
                        let (a, b) = (scan(false), scan(true));
                        let ctx = format!("{profile:?} {fields:?} {w}x{h}");
                        assert!(a.range.iter().any(|r| *r != 0), "{ctx}: something copied");
                        assert_eq!(a.range, b.range, "{ctx}");
                        assert_eq!(a.range2, b.range2, "{ctx}");
                        assert_eq!(a.signal, b.signal, "{ctx}");
                        assert_eq!(a.signal2, b.signal2, "{ctx}");
                        assert_eq!(a.reflectivity, b.reflectivity, "{ctx}");
                        assert_eq!(a.reflectivity2, b.reflectivity2, "{ctx}");
                        assert_eq!(a.near_ir, b.near_ir, "{ctx}");
                    }
                }
            }
        }
    }
}
