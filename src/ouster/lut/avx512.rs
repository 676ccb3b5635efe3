//! The XYZ projection on AVX-512 F: 16 points (48 floats) at a time.
//!
//! The points are stored interleaved (x, y, z), so the table and the output are read and
//! written as flat float arrays: the 16 ranges' metres are spread over the 48 lanes with three
//! permutes, then multiplied and added lane by lane: the scalar formula's own operations (a
//! multiply, then an add: no fused multiply-add), so the bits are the same.

use core::arch::x86_64::*;

/// Points for 16 pixels: `out[3k + c] = m_k * dir[3k + c] + off[3k + c]`, `m_k` the range in
/// metres, and 0 for a pixel with no return.
#[target_feature(enable = "avx512f")]
pub(super) fn project16(range: &[u32; 16], dir: &[f32; 48], off: &[f32; 48], out: &mut [f32; 48]) {
    // SAFETY: the loads and stores stay within the arrays (64 bytes each, at 0, 16 and 32).
    unsafe {
        let r = _mm512_loadu_si512(range.as_ptr().cast());
        let m = _mm512_mul_ps(_mm512_cvtepu32_ps(r), _mm512_set1_ps(1e-3));
        for q in 0..3 {
            // Lane i of this third is float 16q + i, which belongs to point (16q + i) / 3.
            let idx = match q {
                0 => _mm512_setr_epi32(0, 0, 0, 1, 1, 1, 2, 2, 2, 3, 3, 3, 4, 4, 4, 5),
                1 => _mm512_setr_epi32(5, 5, 6, 6, 6, 7, 7, 7, 8, 8, 8, 9, 9, 9, 10, 10),
                _ => _mm512_setr_epi32(
                    10, 11, 11, 11, 12, 12, 12, 13, 13, 13, 14, 14, 14, 15, 15, 15,
                ),
            };
            let mq = _mm512_permutexvar_ps(idx, m);
            let d = _mm512_loadu_ps(dir.as_ptr().add(16 * q));
            let o = _mm512_loadu_ps(off.as_ptr().add(16 * q));
            let p = _mm512_add_ps(_mm512_mul_ps(mq, d), o);
            // Range 0 (no return) is the only range whose metres are 0.
            let hit = _mm512_cmp_ps_mask::<_CMP_NEQ_OQ>(mq, _mm512_setzero_ps());
            _mm512_storeu_ps(out.as_mut_ptr().add(16 * q), _mm512_maskz_mov_ps(hit, p));
        }
    }
}
