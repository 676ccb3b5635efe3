//! The XYZ lookup table: per pixel a unit direction and an offset, so that a point is
//! `range * direction + offset` (metres, sensor frame). This is the formula of Ouster's
//! XYZLut: beams leave from a point `n` mm off the lidar axis (the beam origin), at the beam's
//! altitude, and at the encoder angle plus the beam's azimuth offset.

use super::metadata::SensorInfo;

#[cfg(target_arch = "x86_64")]
mod avx512;

/// Precomputed directions and offsets for every pixel (staggered, row-major H x W).
#[derive(Debug, Clone)]
pub struct XyzLut {
    pub w: usize,
    pub h: usize,
    direction: Vec<[f32; 3]>,
    offset: Vec<[f32; 3]>,
}

/// Row-major 4x4 times a point (w = 1) or a direction (w = 0).
fn apply(m: &[f64; 16], v: [f64; 3], w: f64) -> [f64; 3] {
    [
        m[0] * v[0] + m[1] * v[1] + m[2] * v[2] + m[3] * w,
        m[4] * v[0] + m[5] * v[1] + m[6] * v[2] + m[7] * w,
        m[8] * v[0] + m[9] * v[1] + m[10] * v[2] + m[11] * w,
    ]
}

impl XyzLut {
    /// Builds the table. `use_extrinsics` also applies the metadata's user extrinsic
    /// (`ouster-sdk.extrinsic`, metres) after the lidar-to-sensor transform.
    pub fn new(info: &SensorInfo, use_extrinsics: bool) -> XyzLut {
        let (w, h) = (info.columns_per_frame, info.pixels_per_column);
        let b2l = &info.beam_to_lidar_transform;
        let l2s = &info.lidar_to_sensor_transform;
        let ext = &info.extrinsic;
        // The beam origin's distance from the lidar axis (mm), and its height.
        let n = (b2l[3] * b2l[3] + b2l[11] * b2l[11]).sqrt();
        let mut direction = Vec::with_capacity(w * h);
        let mut offset = Vec::with_capacity(w * h);
        for row in 0..h {
            let alt = info.beam_altitude_angles[row].to_radians();
            let az = -info.beam_azimuth_angles[row].to_radians();
            for col in 0..w {
                let enc = 2.0 * std::f64::consts::PI * (1.0 - col as f64 / w as f64);
                let d = [
                    (enc + az).cos() * alt.cos(),
                    (enc + az).sin() * alt.cos(),
                    alt.sin(),
                ];
                let o = [
                    b2l[3] * enc.cos() - n * d[0],
                    b2l[3] * enc.sin() - n * d[1],
                    b2l[11] - n * d[2],
                ];
                // Into the sensor frame, millimetres -> metres for the offset.
                let mut d = apply(l2s, d, 0.0);
                let mut o = apply(l2s, o, 1.0).map(|x| x * 1e-3);
                if use_extrinsics {
                    d = apply(ext, d, 0.0);
                    o = apply(ext, o, 1.0);
                }
                direction.push(d.map(|x| x as f32));
                offset.push(o.map(|x| x as f32));
            }
        }
        XyzLut {
            w,
            h,
            direction,
            offset,
        }
    }

    /// Points for a staggered range image (mm). Pixels with no return (range 0) give the
    /// origin, as Ouster's SDK does.
    pub fn project(&self, range_mm: &[u32], out: &mut [[f32; 3]]) {
        self.project_with(true, range_mm, out);
    }

    /// [`project`](Self::project), 16 points at a time on AVX-512 where `allow_simd` and the
    /// CPU has it; the rest (and every point elsewhere) by [`point_at`](Self::point_at)'s
    /// formula, which the vector path reproduces bit for bit.
    fn project_with(&self, allow_simd: bool, range_mm: &[u32], out: &mut [[f32; 3]]) {
        let n = self.w * self.h;
        let (out, range) = (&mut out[..n], &range_mm[..n]);
        let mut done = 0;
        #[cfg(target_arch = "x86_64")]
        if allow_simd && super::pixels::simd_available() {
            let dir = self.direction.as_flattened().as_chunks::<48>().0;
            let off = self.offset.as_flattened().as_chunks::<48>().0;
            let ranges = range.as_chunks::<16>().0;
            let pts = out.as_flattened_mut().as_chunks_mut::<48>().0;
            for (((p, r), d), o) in pts.iter_mut().zip(ranges).zip(dir).zip(off) {
                // SAFETY: `simd_available` said the CPU has AVX-512 F.
                unsafe { avx512::project16(r, d, o, p) };
                done += 16;
            }
        }
        #[cfg(not(target_arch = "x86_64"))]
        let _ = allow_simd;
        for (i, (p, &r)) in out.iter_mut().zip(range).enumerate().skip(done) {
            *p = self.point_at(i, r);
        }
    }

    fn point_at(&self, i: usize, range_mm: u32) -> [f32; 3] {
        if range_mm == 0 {
            return [0.0; 3];
        }
        let (d, o) = (self.direction[i], self.offset[i]);
        let m = range_mm as f32 * 1e-3;
        [m * d[0] + o[0], m * d[1] + o[1], m * d[2] + o[2]]
    }

    /// One pixel's point.
    pub fn point(&self, row: usize, col: usize, range_mm: u32) -> [f32; 3] {
        self.point_at(row * self.w + col, range_mm)
    }

    /// The unit ray direction of a pixel (sensor frame).
    pub fn direction(&self, row: usize, col: usize) -> [f32; 3] {
        self.direction[row * self.w + col]
    }

    /// The offset of a pixel's ray origin (metres, sensor frame).
    pub fn offset(&self, row: usize, col: usize) -> [f32; 3] {
        self.offset[row * self.w + col]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ouster::metadata::synthetic_sensor;
    use crate::ouster::packet::LidarProfile;

    #[test]
    fn project_matches_the_per_point_formula_bit_for_bit() {
        let info = synthetic_sensor("OS-1-32", 32, "512x10", LidarProfile::Legacy).unwrap();
        let lut = XyzLut::new(&info, false);
        let n = lut.w * lut.h;
        // Zeros (no return) among ranges from 1 mm to ~1000 m.
        let range: Vec<u32> = (0..n as u32)
            .map(|i| {
                if i % 7 == 3 {
                    0
                } else {
                    1 + i.wrapping_mul(2_654_435_761) % 1_000_000
                }
            })
            .collect();
        // Both paths (the vector one where the CPU has AVX-512), and a 13 x 7 table (the
        // first 91 pixels'): not a multiple of 16 pixels, so the scalar tail too.
        let small = XyzLut {
            w: 13,
            h: 7,
            direction: lut.direction[..91].to_vec(),
            offset: lut.offset[..91].to_vec(),
        };
        for (simd, lut) in [(false, &lut), (true, &lut), (true, &small), (false, &small)] {
            let n = lut.w * lut.h;
            let mut pts = vec![[1f32; 3]; n];
            lut.project_with(simd, &range[..n], &mut pts);
            for (i, p) in pts.iter().enumerate() {
                let q = lut.point(i / lut.w, i % lut.w, range[i]);
                assert_eq!(
                    p.map(f32::to_bits),
                    q.map(f32::to_bits),
                    "pixel {i} simd {simd}"
                );
            }
            assert_eq!(pts[3], [0.0; 3]);
        }
    }
}
