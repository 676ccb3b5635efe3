//! Constant-velocity Kalman filter on the ground plane. With isotropic noise the x and y
//! axes are independent and share one 2 x 2 covariance (position, velocity), so a track
//! costs a handful of floats and the update is closed-form.

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Kalman {
    pub pos: [f32; 2],
    pub vel: [f32; 2],
    /// Covariance of (position, velocity), the same for both axes.
    pp: f32,
    pv: f32,
    vv: f32,
}

/// Initial velocity uncertainty (m/s): a walking or running person.
const INIT_VEL_SIGMA: f32 = 1.5;

impl Kalman {
    pub fn new(pos: [f32; 2], meas_sigma: f32) -> Kalman {
        Kalman {
            pos,
            vel: [0.0; 2],
            pp: meas_sigma * meas_sigma,
            pv: 0.0,
            vv: INIT_VEL_SIGMA * INIT_VEL_SIGMA,
        }
    }

    /// Moves the state `dt` seconds ahead under white acceleration noise `accel_sigma`.
    pub fn predict(&mut self, dt: f32, accel_sigma: f32) {
        let q = accel_sigma * accel_sigma;
        for k in 0..2 {
            self.pos[k] += self.vel[k] * dt;
        }
        let (pp, pv, vv) = (self.pp, self.pv, self.vv);
        self.pp = pp + 2.0 * dt * pv + dt * dt * vv + q * dt.powi(4) / 4.0;
        self.pv = pv + dt * vv + q * dt.powi(3) / 2.0;
        self.vv = vv + q * dt * dt;
    }

    /// Folds in a measured position.
    pub fn update(&mut self, z: [f32; 2], meas_sigma: f32) {
        let s = self.pp + meas_sigma * meas_sigma;
        let (k0, k1) = (self.pp / s, self.pv / s);
        for k in 0..2 {
            let innov = z[k] - self.pos[k];
            self.pos[k] += k0 * innov;
            self.vel[k] += k1 * innov;
        }
        let (pp, pv, vv) = (self.pp, self.pv, self.vv);
        self.pp = pp - k0 * pp;
        self.pv = pv - k0 * pv;
        self.vv = vv - k1 * pv;
    }

    /// Position standard deviation (per axis).
    pub fn pos_sigma(&self) -> f32 {
        self.pp.max(0.0).sqrt()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn learns_a_walking_velocity_and_predicts_through_a_gap() {
        let mut k = Kalman::new([0.0, 0.0], 0.1);
        for step in 1..=20 {
            k.predict(0.1, 2.0);
            k.update([0.14 * step as f32, 0.0], 0.1);
        }
        assert!((k.vel[0] - 1.4).abs() < 0.1, "{:?}", k.vel);
        // Ten scans hidden: predicted 1.4 m further, within 0.2 m.
        for _ in 0..10 {
            k.predict(0.1, 2.0);
        }
        assert!((k.pos[0] - 4.2).abs() < 0.2, "{:?}", k.pos);
        assert!(k.pos_sigma() > 0.1);
    }
}
