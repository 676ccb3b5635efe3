//! The pixel copy on AVX-512 (F and BW): 16 columns at a time, whole vectors per store.
//!
//! The scalar copy stores each pixel's channels one by one (a DUAL packet: 2048 pixels x 7
//! channels, 14,336 stores). Here a tile of the block's 16 columns is loaded as 16 vectors,
//! column `k`'s vector holding the 16 dwords of its next `R = 16 / D` rows (`D` dwords a
//! pixel: 1, 2, 3 or 4), and transposed 16 x 16, so that vector `j` holds dword `j % D` of
//! row `j / D` for all 16 columns. Every channel sits inside one dword (checked at compile
//! time below), so a channel of a row is a shift and mask of one of those vectors, and 16 of
//! its pixels are one store: 64 bytes for a range image, 32 (narrowed) for the others.
//! Rows left over (h not a multiple of R) are the caller's, on the scalar path.

use super::{BlockGeometry, Layout, prefetch_row};
use crate::ouster::packet::ChannelLayout;
use crate::ouster::scan::LidarScan;
use core::arch::x86_64::*;

/// How many tiles ahead of the one it copies the kernel prefetches the packet's pixels.
const INPUT_AHEAD: usize = 4;

/// Whether this CPU runs the kernel (std caches the answer; the check is one atomic load).
pub(super) fn available() -> bool {
    is_x86_feature_detected!("avx512f") && is_x86_feature_detected!("avx512bw")
}

/// Copies rows `0..` of a block of 16 columns (`cols[k]`: column `k`'s `h` pixels) into
/// columns `m..m + 16` of the images, tile by tile; returns how many rows it copied (a
/// multiple of the tile height, at most `h`).
///
/// # Safety
/// The CPU must have AVX-512 F and BW ([`available`]).
#[target_feature(enable = "avx512f,avx512bw")]
pub(super) unsafe fn rows16<L: Layout, const SIZE: usize, const ALL: bool>(
    cols: &[&[[u8; SIZE]]; 16],
    g: &BlockGeometry,
    m: usize,
    ahead: Option<(usize, usize)>,
    s: &mut LidarScan,
) -> usize {
    let d = const {
        assert!(SIZE % 4 == 0 && SIZE / 4 >= 1 && SIZE / 4 <= 4);
        SIZE / 4
    };
    const { assert_fits::<L>() };
    let r = 16 / d;
    // The tile's dwords per column: the low R * D of the vector's 16 (all but D = 3).
    let mask: __mmask16 = ((1u32 << (r * d)) - 1) as u16;
    let (h, w) = (s.h, g.w);
    let mut row = 0;
    while row + r <= h {
        let mut v = [_mm512_setzero_si512(); 16];
        for (v, c) in v.iter_mut().zip(cols) {
            let Some(px) = c.get(row..row + r) else {
                return row;
            };
            // The packet itself may come from memory: ask for its lines a few tiles early.
            if let Some(next) = c.get(row + INPUT_AHEAD * r) {
                _mm_prefetch::<_MM_HINT_T0>(next.as_ptr().cast());
            }
            // SAFETY: `px` is R pixels, R * D dwords: the mask reads those and no further
            // (masked-out lanes are not accessed). Unaligned loads are what loadu is for.
            *v = unsafe { _mm512_maskz_loadu_epi32(mask, px.as_ptr().cast::<i32>()) };
        }
        transpose(&mut v);
        for t in 0..r {
            let o = (row + t) * w;
            prefetch_row(s, o, ahead, ALL);
            let px = &v[t * d..t * d + d];
            let o = o + m;
            store32(&mut s.range, o, L::RANGE, px);
            store32(&mut s.range2, o, L::RANGE2, px);
            if ALL {
                store16(&mut s.signal, o, L::SIGNAL, px);
                store16(&mut s.signal2, o, L::SIGNAL2, px);
                store16(&mut s.reflectivity, o, L::REFL, px);
                store16(&mut s.reflectivity2, o, L::REFL2, px);
                store16(&mut s.near_ir, o, L::NIR, px);
            }
        }
        row += r;
    }
    row
}

/// Every channel of the layout lies within one dword of its pixel, so one vector of a row's
/// dwords holds it whole.
const fn assert_fits<L: Layout>() {
    let chans = [
        L::RANGE,
        L::RANGE2,
        L::SIGNAL,
        L::SIGNAL2,
        L::REFL,
        L::REFL2,
        L::NIR,
    ];
    let mut i = 0;
    while i < chans.len() {
        if let Some(l) = chans[i] {
            assert!(l.offset % 4 + l.bytes <= 4 && l.offset / 4 < L::SIZE / 4);
        }
        i += 1;
    }
}

/// The channel `l` of 16 pixels, from the vectors of their dwords: shift, mask and scale,
/// exactly as the scalar read does (the mask lies within the channel's bytes).
#[target_feature(enable = "avx512f")]
#[inline]
fn channel(px: &[__m512i], l: ChannelLayout) -> Option<__m512i> {
    let v = *px.get(l.offset / 4)?;
    let v = _mm512_srlv_epi32(v, _mm512_set1_epi32((8 * (l.offset % 4)) as i32));
    let v = _mm512_and_si512(v, _mm512_set1_epi32(l.mask as i32));
    Some(_mm512_sllv_epi32(v, _mm512_set1_epi32(l.shift as i32)))
}

/// Stores channel `l` of a row's 16 pixels at `img[o..o + 16]` (nothing for an absent
/// channel, or an image too short: the caller checked, this only stays safe).
#[target_feature(enable = "avx512f")]
#[inline]
fn store32(img: &mut [u32], o: usize, l: Option<ChannelLayout>, px: &[__m512i]) {
    if let (Some(v), Some(d)) = (l.and_then(|l| channel(px, l)), img.get_mut(o..o + 16)) {
        // SAFETY: `d` is 16 u32s, the 64 bytes stored.
        unsafe { _mm512_storeu_si512(d.as_mut_ptr().cast(), v) };
    }
}

/// [`store32`] for a 16-bit image (the values fit: no channel but range is wider).
#[target_feature(enable = "avx512f,avx512bw")]
#[inline]
fn store16(img: &mut [u16], o: usize, l: Option<ChannelLayout>, px: &[__m512i]) {
    if let (Some(v), Some(d)) = (l.and_then(|l| channel(px, l)), img.get_mut(o..o + 16)) {
        // SAFETY: `d` is 16 u16s, the 32 bytes stored.
        unsafe { _mm256_storeu_si256(d.as_mut_ptr().cast(), _mm512_cvtepi32_epi16(v)) };
    }
}

/// Transposes a 16 x 16 matrix of dwords in place (`v[k]` row k in, column k out): pairs of
/// dwords, then of qwords, then 128-bit lanes twice.
#[target_feature(enable = "avx512f")]
#[inline]
fn transpose(v: &mut [__m512i; 16]) {
    let mut t = [_mm512_setzero_si512(); 16];
    for i in 0..8 {
        t[2 * i] = _mm512_unpacklo_epi32(v[2 * i], v[2 * i + 1]);
        t[2 * i + 1] = _mm512_unpackhi_epi32(v[2 * i], v[2 * i + 1]);
    }
    for i in 0..4 {
        let (a, b, c, e) = (t[4 * i], t[4 * i + 1], t[4 * i + 2], t[4 * i + 3]);
        v[4 * i] = _mm512_unpacklo_epi64(a, c);
        v[4 * i + 1] = _mm512_unpackhi_epi64(a, c);
        v[4 * i + 2] = _mm512_unpacklo_epi64(b, e);
        v[4 * i + 3] = _mm512_unpackhi_epi64(b, e);
    }
    for g in 0..2 {
        for j in 0..4 {
            let (a, b) = (v[8 * g + j], v[8 * g + j + 4]);
            t[8 * g + j] = _mm512_shuffle_i32x4::<0x88>(a, b);
            t[8 * g + j + 4] = _mm512_shuffle_i32x4::<0xdd>(a, b);
        }
    }
    for j in 0..8 {
        v[j] = _mm512_shuffle_i32x4::<0x88>(t[j], t[j + 8]);
        v[j + 8] = _mm512_shuffle_i32x4::<0xdd>(t[j], t[j + 8]);
    }
}
