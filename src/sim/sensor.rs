//! The sensor model: what an OS sensor reports for a ray's closest hit. Range noise, dropouts
//! at grazing angles, past the maximum range and at random, and reflectivity, signal and NIR
//! values derived from the surface's albedo, the range and the incidence angle, so that they
//! vary the way real ones do rather than being constant. Ranges are quantised exactly as the
//! profile carries them, so decoding gives back the simulated ranges bit for bit.

use super::caster::{HitBuffer, NONE};
use super::rng::Rng;
use crate::ouster::packet::{Channel, LidarProfile, PixelRepr};
use serde::{Deserialize, Serialize};

/// Noise and dropout settings. Defaults are close to an OS1's datasheet: about 1 cm range
/// precision at short range, returns to 100 m or so on a 10 % target class, and no returns at
/// near-grazing incidence.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SensorModel {
    /// Standard deviation of the range noise (metres).
    pub range_noise_m: f32,
    /// Returns farther than this are dropped (metres), scaled by sqrt(albedo / 0.5) so that
    /// dark targets fade earlier.
    pub max_range_m: f32,
    /// Returns closer than this are dropped (metres): the sensor's blind zone.
    pub min_range_m: f32,
    /// Incidence angle (degrees from the surface normal) past which returns start to drop;
    /// none survive at 90.
    pub grazing_deg: f32,
    /// Probability that any return is lost anyway.
    pub dropout: f32,
    /// Ambient (sunlight) level in NIR counts on a white surface.
    pub ambient: f32,
}

impl Default for SensorModel {
    fn default() -> Self {
        SensorModel {
            range_noise_m: 0.01,
            max_range_m: 120.0,
            min_range_m: 0.3,
            grazing_deg: 80.0,
            dropout: 0.002,
            ambient: 400.0,
        }
    }
}

/// How the profile carries range: the step (mm) and the largest value.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RangeCode {
    pub step_mm: u32,
    pub max_mm: u32,
}

impl RangeCode {
    pub fn of(profile: LidarProfile) -> RangeCode {
        match profile.channel(Channel::Range) {
            Some(l) => RangeCode {
                step_mm: 1 << l.shift,
                max_mm: l.mask << l.shift,
            },
            None => RangeCode {
                step_mm: 1,
                max_mm: 0,
            },
        }
    }

    /// The range as the packet will carry it, or `None` when it cannot be carried (0 means
    /// "no return" on the wire, so a hit must quantise to at least one step).
    #[inline]
    pub fn quantise(&self, metres: f32) -> Option<u32> {
        let mm = (metres as f64 * 1000.0 / self.step_mm as f64).round();
        if mm.is_nan() || mm < 1.0 {
            return None;
        }
        let v = mm as u64 * self.step_mm as u64;
        (v <= self.max_mm as u64).then_some(v as u32)
    }
}

/// One pixel's simulated return.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Return {
    pub range_mm: u32,
    pub repr: PixelRepr,
}

impl SensorModel {
    /// The return for a hit at `t` metres with incidence cosine `cos` on a surface of
    /// `albedo` (0..1), or `None` when the sensor would report nothing.
    pub fn sense(
        &self,
        t: f32,
        cos: f32,
        albedo: f32,
        code: RangeCode,
        rng: &mut Rng,
    ) -> Option<Return> {
        let cos_limit = self.grazing_deg.to_radians().cos();
        if cos < cos_limit {
            // Linear fade from the limit to grazing: the return weakens below the detection
            // threshold as the spot spreads.
            if rng.f32() * cos_limit > cos {
                return None;
            }
        }
        let reach = self.max_range_m * (albedo.max(0.01) / 0.5).sqrt();
        if t > reach || t < self.min_range_m || rng.chance(self.dropout) {
            return None;
        }
        let measured = t + self.range_noise_m * rng.normal_fast();
        let range_mm = code.quantise(measured)?;
        // Lambertian return: photons ~ albedo cos / r^2, with shot noise. The constant puts a
        // 50 % target at 10 m near 300 counts, as OS1 captures show.
        let r = measured.max(0.3);
        let photons = 60_000.0 * albedo * cos.max(0.05) / (r * r);
        let signal = (photons + photons.sqrt() * rng.normal_fast()).clamp(1.0, 65_535.0);
        // Calibrated reflectivity: about albedo in percent for diffuse targets.
        let refl = (albedo * 100.0 * (1.0 + 0.05 * rng.normal_fast())).clamp(1.0, 255.0);
        let nir = (self.ambient * albedo * (1.0 + 0.1 * rng.normal_fast())).clamp(0.0, 65_535.0);
        Some(Return {
            range_mm,
            repr: PixelRepr {
                range: range_mm,
                signal: signal as u32,
                reflectivity: refl as u32,
                near_ir: nir as u32,
                ..PixelRepr::default()
            },
        })
    }

    /// NIR of a pixel with no return (sky or beyond range): ambient light only.
    pub fn sky(&self, rng: &mut Rng) -> PixelRepr {
        let nir = (self.ambient * 0.3 * (1.0 + 0.2 * rng.normal_fast())).clamp(0.0, 65_535.0);
        PixelRepr {
            near_ir: nir as u32,
            ..PixelRepr::default()
        }
    }
}

/// A whole frame's returns (staggered, row-major), with the object each return came from.
#[derive(Debug, Clone)]
pub struct FrameReturns {
    pub pixels: Vec<PixelRepr>,
    /// Object id of each pixel's return, [`NONE`] where there is none.
    pub label: Vec<u32>,
}

impl FrameReturns {
    pub fn new(n: usize) -> FrameReturns {
        FrameReturns {
            pixels: vec![PixelRepr::default(); n],
            label: vec![NONE; n],
        }
    }

    /// Turns every pixel's closest hit into a return; `albedo(id)` gives an object's albedo.
    pub fn fill(
        &mut self,
        model: &SensorModel,
        code: RangeCode,
        hits: &HitBuffer,
        albedo: impl Fn(u32) -> f32,
        rng: &mut Rng,
    ) {
        for p in 0..self.pixels.len() {
            let id = hits.id[p];
            let ret = if id == NONE {
                None
            } else {
                model.sense(hits.t[p], hits.cos[p], albedo(id), code, rng)
            };
            match ret {
                Some(r) => {
                    self.pixels[p] = r.repr;
                    self.label[p] = id;
                }
                None => {
                    self.pixels[p] = model.sky(rng);
                    self.label[p] = NONE;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ranges_quantise_as_each_profile_carries_them() {
        let r19 = RangeCode::of(LidarProfile::RNG19_RFL8_SIG16_NIR16);
        assert_eq!(
            r19,
            RangeCode {
                step_mm: 1,
                max_mm: (1 << 19) - 1
            }
        );
        assert_eq!(r19.quantise(12.3456), Some(12346));
        assert_eq!(r19.quantise(600.0), None, "beyond 19 bits");
        let r15 = RangeCode::of(LidarProfile::RNG15_RFL8_NIR8);
        assert_eq!(r15.step_mm, 8);
        assert_eq!(r15.quantise(1.0005), Some(1000));
        assert_eq!(r15.quantise(1.005), Some(1008));
        assert_eq!(r15.quantise(0.003), None, "rounds to 0 = no return");
    }

    #[test]
    fn returns_fade_with_grazing_and_signal_falls_with_range() {
        let m = SensorModel {
            dropout: 0.0,
            ..SensorModel::default()
        };
        let code = RangeCode::of(LidarProfile::RNG19_RFL8_SIG16_NIR16);
        let mut rng = Rng::new(1);
        let count = |cos: f32, rng: &mut Rng| {
            (0..2000)
                .filter(|_| m.sense(10.0, cos, 0.5, code, rng).is_some())
                .count()
        };
        assert_eq!(count(1.0, &mut rng), 2000);
        assert!(count(0.05, &mut rng) < 1200);
        assert_eq!(count(0.0, &mut rng), 0);
        let sig =
            |t: f32, rng: &mut Rng| m.sense(t, 1.0, 0.5, code, rng).map_or(0, |r| r.repr.signal);
        assert!(sig(5.0, &mut rng) > 2 * sig(10.0, &mut rng));
        assert!(
            m.sense(200.0, 1.0, 0.5, code, &mut rng).is_none(),
            "past max range"
        );
    }
}
