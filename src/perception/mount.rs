//! The sensor's pose against the ground (docs/frames.md): pitch, roll and height, yaw free.
//!
//! Two sources, combined when both are there:
//! - the ground: a plane fitted to the low points of the scans, in the sensor frame. Each
//!   observed scan samples its low returns (below the sensor along the best "up" known),
//!   finds the dominant plane among them by RANSAC (its normal within a tilt limit of that
//!   up), refines it by least squares on the inliers and adds those inliers' normal
//!   equations to a running sum that forgets slowly, so the fit is over the last scans and
//!   not only the last one. A markedly better plane (a wrong first pick) starts the sum
//!   afresh.
//! - the IMU: the accelerometer's mean while the sensor is still (gyro quiet, |a| near g)
//!   reads +1 g along "up"; `imu_to_sensor_transform` (and the user extrinsic, which the
//!   points carry too) turns it into the points' frame. Motion restarts the mean.
//!
//! The IMU gives pitch and roll, the plane height and also pitch and roll: with both, "up" is
//! their mean when they agree within `MAX_AGREE_DEG` (else the IMU's: gravity defines the
//! world frame and a sloped site tilts the plane), and the height is the distance from the
//! sensor to the plane along it. The IMU alone leaves the height unknown (0: the world frame
//! is then levelled but keeps the sensor at its origin).
//!
//! Nothing is allocated after [`MountEstimator::new`].

use serde::{Deserialize, Serialize};

use super::geometry::ScanGeometry;
use crate::ouster::metadata::SensorInfo;
use crate::ouster::packet::ImuRepr;

pub type M3 = [[f32; 3]; 3];

/// A rigid transform `p -> r p + t`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose {
    pub r: M3,
    pub t: [f32; 3],
}

impl Pose {
    pub const IDENTITY: Pose = Pose {
        r: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
        t: [0.0; 3],
    };

    /// `R = Ry(pitch) Rx(roll)`, `t = (0, 0, h)` (docs/frames.md).
    pub fn from_mount(height_m: f32, pitch_rad: f32, roll_rad: f32) -> Pose {
        let (sp, cp) = pitch_rad.sin_cos();
        let (sr, cr) = roll_rad.sin_cos();
        Pose {
            r: [
                [cp, sp * sr, sp * cr],
                [0.0, cr, -sr],
                [-sp, cp * sr, cp * cr],
            ],
            t: [0.0, 0.0, height_m],
        }
    }

    #[inline(always)]
    pub fn rotate(&self, p: [f32; 3]) -> [f32; 3] {
        let r = &self.r;
        [
            r[0][0] * p[0] + r[0][1] * p[1] + r[0][2] * p[2],
            r[1][0] * p[0] + r[1][1] * p[1] + r[1][2] * p[2],
            r[2][0] * p[0] + r[2][1] * p[1] + r[2][2] * p[2],
        ]
    }

    #[inline(always)]
    pub fn apply(&self, p: [f32; 3]) -> [f32; 3] {
        let q = self.rotate(p);
        [q[0] + self.t[0], q[1] + self.t[1], q[2] + self.t[2]]
    }

    pub fn inverse(&self) -> Pose {
        let r = self.r;
        let rt = [
            [r[0][0], r[1][0], r[2][0]],
            [r[0][1], r[1][1], r[2][1]],
            [r[0][2], r[1][2], r[2][2]],
        ];
        let p = Pose { r: rt, t: [0.0; 3] };
        let t = p.rotate(self.t);
        Pose {
            r: rt,
            t: [-t[0], -t[1], -t[2]],
        }
    }

    /// `self` after `other`: `p -> self(other(p))`.
    pub fn after(&self, other: &Pose) -> Pose {
        let mut r = [[0.0f32; 3]; 3];
        for (i, row) in r.iter_mut().enumerate() {
            for (j, v) in row.iter_mut().enumerate() {
                *v = (0..3).map(|k| self.r[i][k] * other.r[k][j]).sum();
            }
        }
        Pose {
            r,
            t: self.apply(other.t),
        }
    }

    /// Row-major homogeneous 4x4 `[R t; 0 1]`.
    pub fn to_matrix4(&self) -> [f32; 16] {
        let (r, t) = (&self.r, &self.t);
        [
            r[0][0], r[0][1], r[0][2], t[0], r[1][0], r[1][1], r[1][2], t[1], r[2][0], r[2][1],
            r[2][2], t[2], 0.0, 0.0, 0.0, 1.0,
        ]
    }
}

/// Where the mount in use comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
pub enum MountSource {
    /// Nothing known yet: the sensor frame is taken as level (identity).
    #[default]
    #[serde(rename = "level")]
    Level,
    /// The config's `[sensor] mount`.
    #[serde(rename = "configured")]
    Configured,
    /// The IMU's gravity only (pitch and roll; height unknown, 0).
    #[serde(rename = "imu")]
    Imu,
    /// The ground plane only.
    #[serde(rename = "ground")]
    Ground,
    #[serde(rename = "imu+ground")]
    ImuGround,
}

impl MountSource {
    pub fn name(self) -> &'static str {
        match self {
            MountSource::Level => "level",
            MountSource::Configured => "configured",
            MountSource::Imu => "imu",
            MountSource::Ground => "ground",
            MountSource::ImuGround => "imu+ground",
        }
    }
}

/// How far the estimate can be trusted.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct MountConfidence {
    /// The height (and so the whole transform) is known: configured, or a ground fit
    /// passing the tests below.
    pub confident: bool,
    /// Ground fit: low points sampled in the last observed scan, and the plane's inliers
    /// among them.
    pub ground_candidates: u32,
    pub ground_inliers: u32,
    /// RMS distance of the running fit's inliers from the plane (m); 0 without a fit.
    pub ground_rms_m: f32,
    /// Still IMU samples in the running gravity mean.
    pub imu_samples: u32,
    /// Angle between the IMU's up and the plane's normal (degrees); negative unless both.
    pub imu_ground_deg: f32,
}

/// The sensor's pose against the ground.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Mount {
    pub height_m: f32,
    /// Positive: +x tipped toward the ground.
    pub pitch_deg: f32,
    pub roll_deg: f32,
    /// Row-major 4x4, `p_world = R p_sensor + t` (docs/frames.md).
    pub sensor_to_world: [f32; 16],
    pub source: MountSource,
    pub confidence: MountConfidence,
}

impl Default for Mount {
    fn default() -> Self {
        Mount::level()
    }
}

impl Mount {
    /// The level assumption: the sensor frame as it is.
    pub fn level() -> Mount {
        Mount::new(
            0.0,
            0.0,
            0.0,
            MountSource::Level,
            MountConfidence::default(),
        )
    }

    pub fn new(
        height_m: f32,
        pitch_deg: f32,
        roll_deg: f32,
        source: MountSource,
        confidence: MountConfidence,
    ) -> Mount {
        let pose = Pose::from_mount(height_m, pitch_deg.to_radians(), roll_deg.to_radians());
        Mount {
            height_m,
            pitch_deg,
            roll_deg,
            sensor_to_world: pose.to_matrix4(),
            source,
            confidence,
        }
    }

    /// From "up" in the sensor frame (unit) and the height along it.
    pub fn from_up(
        up: [f32; 3],
        height_m: f32,
        source: MountSource,
        confidence: MountConfidence,
    ) -> Mount {
        let (pitch, roll) = pitch_roll(up);
        Mount::new(
            height_m,
            pitch.to_degrees(),
            roll.to_degrees(),
            source,
            confidence,
        )
    }

    pub fn pose(&self) -> Pose {
        Pose::from_mount(
            self.height_m,
            self.pitch_deg.to_radians(),
            self.roll_deg.to_radians(),
        )
    }

    /// Differs from `other` by more than `deg` in pitch or roll or `m` in height.
    pub fn moved_from(&self, other: &Mount, deg: f32, m: f32) -> bool {
        (self.pitch_deg - other.pitch_deg).abs() > deg
            || (self.roll_deg - other.roll_deg).abs() > deg
            || (self.height_m - other.height_m).abs() > m
    }
}

/// Pitch and roll (radians) of a sensor whose "up" (world +z) reads `up` in its own frame:
/// `up = R^T e_z = (-sin p, sin r cos p, cos r cos p)` for `R = Ry(p) Rx(r)`.
pub fn pitch_roll(up: [f32; 3]) -> (f32, f32) {
    let pitch = (-up[0]).atan2((up[1] * up[1] + up[2] * up[2]).sqrt());
    let roll = up[1].atan2(up[2]);
    (pitch, roll)
}

/// The config's `[sensor] mount`: either `height_m` (with `pitch_deg`, `roll_deg`, 0 when
/// left out) or a full row-major 4x4 `sensor_to_world`. Of a full matrix only what
/// docs/frames.md's world frame keeps is used: the pitch and roll of its rotation and its
/// height `t_z` (yaw and the x/y offset belong to a site frame on top).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MountSpec {
    pub height_m: Option<f32>,
    pub pitch_deg: Option<f32>,
    pub roll_deg: Option<f32>,
    pub sensor_to_world: Option<Vec<f32>>,
}

impl MountSpec {
    /// Checks the values; the message names the key and what is allowed.
    pub fn validate(&self) -> Result<(), String> {
        let angles = self.pitch_deg.is_some() || self.roll_deg.is_some();
        match (&self.sensor_to_world, self.height_m) {
            (Some(_), Some(_)) => {
                return Err("sensor.mount: give either height_m (with pitch_deg, roll_deg) or sensor_to_world, not both".into());
            }
            (Some(_), None) if angles => {
                return Err("sensor.mount: pitch_deg/roll_deg come with height_m; a sensor_to_world matrix holds them already".into());
            }
            (None, None) => {
                return Err("sensor.mount: needs height_m (metres above the ground, with pitch_deg and roll_deg in degrees) or sensor_to_world (16 numbers, row-major 4x4)".into());
            }
            _ => {}
        }
        if let Some(h) = self.height_m {
            if !(h.is_finite() && (0.0..=100.0).contains(&h)) {
                return Err(format!(
                    "sensor.mount.height_m = {h}: allowed 0..=100 (metres above the ground)"
                ));
            }
        }
        for (key, v) in [("pitch_deg", self.pitch_deg), ("roll_deg", self.roll_deg)] {
            if let Some(v) = v {
                if !(v.is_finite() && (-90.0..=90.0).contains(&v)) {
                    return Err(format!(
                        "sensor.mount.{key} = {v}: allowed -90..=90 (degrees; positive pitch tips +x toward the ground)"
                    ));
                }
            }
        }
        if let Some(m) = &self.sensor_to_world {
            if m.len() != 16 {
                return Err(format!(
                    "sensor.mount.sensor_to_world: {} numbers: allowed 16 (a row-major 4x4)",
                    m.len()
                ));
            }
            if m.iter().any(|v| !v.is_finite()) {
                return Err("sensor.mount.sensor_to_world: not every number is finite".into());
            }
            if m[12] != 0.0 || m[13] != 0.0 || m[14] != 0.0 || m[15] != 1.0 {
                return Err("sensor.mount.sensor_to_world: the last row must be 0, 0, 0, 1".into());
            }
            let r = |i: usize, j: usize| m[4 * i + j];
            for i in 0..3 {
                for j in 0..3 {
                    let dot: f32 = (0..3).map(|k| r(k, i) * r(k, j)).sum();
                    let want = if i == j { 1.0 } else { 0.0 };
                    if (dot - want).abs() > 1e-3 {
                        return Err("sensor.mount.sensor_to_world: the upper-left 3x3 is not a rotation (its columns must be orthonormal)".into());
                    }
                }
            }
            let det = r(0, 0) * (r(1, 1) * r(2, 2) - r(1, 2) * r(2, 1))
                - r(0, 1) * (r(1, 0) * r(2, 2) - r(1, 2) * r(2, 0))
                + r(0, 2) * (r(1, 0) * r(2, 1) - r(1, 1) * r(2, 0));
            if det < 0.0 {
                return Err(
                    "sensor.mount.sensor_to_world: the rotation is a reflection (determinant -1)"
                        .into(),
                );
            }
            if r(2, 2) <= 0.0 {
                return Err("sensor.mount.sensor_to_world: the sensor's z axis points down (upside-down mounts are not supported)".into());
            }
            if m[11] < 0.0 {
                return Err(format!(
                    "sensor.mount.sensor_to_world: height t_z = {}: must be 0 or more",
                    m[11]
                ));
            }
        }
        Ok(())
    }

    /// The mount it describes (call `validate` first; invalid values give a level mount).
    pub fn to_mount(&self) -> Mount {
        let confidence = MountConfidence {
            confident: true,
            imu_ground_deg: -1.0,
            ..Default::default()
        };
        if let Some(m) = self.sensor_to_world.as_deref().filter(|m| m.len() == 16) {
            // up in the sensor frame = R^T e_z: the third row of R.
            let up = normalize([m[8], m[9], m[10]]);
            return Mount::from_up(up, m[11], MountSource::Configured, confidence);
        }
        Mount::new(
            self.height_m.unwrap_or(0.0),
            self.pitch_deg.unwrap_or(0.0),
            self.roll_deg.unwrap_or(0.0),
            MountSource::Configured,
            confidence,
        )
    }
}

// ---- the estimator ----

/// Most low points sampled per scan.
const MAX_CANDIDATES: usize = 16384;
/// Candidates nearer than this are the sensor's own mount or housing; farther ones are few
/// and noisy.
const MIN_RANGE_M: f32 = 1.0;
const MAX_RANGE_M: f32 = 60.0;
/// A candidate lies at least this far below the sensor along the prior up.
const MIN_BELOW_M: f32 = 0.2;
/// The plane's normal within this of the prior up: the sensor's own z with nothing known,
/// the IMU's or the last fit's otherwise.
const MAX_TILT_UNKNOWN_DEG: f32 = 35.0;
const MAX_TILT_KNOWN_DEG: f32 = 6.0;
/// RANSAC hypotheses on the first fit and on later scans, and the candidates each is
/// scored on.
const HYPOTHESES_FIRST: usize = 96;
const HYPOTHESES_LATER: usize = 16;
const SCORE_POINTS: usize = 2048;
/// Inlier distance of the hypotheses and of the least-squares refinement.
const RANSAC_THRESHOLD_M: f32 = 0.10;
const REFINE_THRESHOLD_M: f32 = 0.06;
/// A fresh hypothesis this many times better (inliers) than the running plane on the same
/// scan replaces it.
const RESTART_RATIO: f32 = 1.5;
/// Weight of the running sums kept per observed scan.
const FORGET: f64 = 0.9;
/// Observe every scan for this many, then every `REFINE_EVERY`-th.
const SETTLE_SCANS: u32 = 50;
const REFINE_EVERY: u32 = 10;
/// A plane is trusted with at least this many inliers on its last scan, this fraction of
/// the candidates, a running RMS at most `max_rms_m` and the sensor at least this high.
const MIN_INLIERS: u32 = 150;
const MIN_INLIER_FRACTION: f32 = 0.15;
const MIN_HEIGHT_M: f32 = 0.2;
/// IMU: still when |gyro| is under this (rad/s) and |a| within this of g (m/s^2), and the
/// sample within `IMU_JUMP` of the mean so far; trusted after `IMU_MIN_SAMPLES` (0.5 s at
/// 100 Hz); the mean covers at most `IMU_WINDOW` samples.
const IMU_MAX_GYRO: f64 = 0.05;
const IMU_MAX_DEV_G: f64 = 0.5;
const IMU_JUMP: f64 = 0.5;
const IMU_MIN_SAMPLES: u32 = 50;
const IMU_WINDOW: u32 = 2000;
/// IMU and plane agree when their "up"s are within this (degrees): up is then their mean.
pub const MAX_AGREE_DEG: f32 = 2.0;

/// Tunables of the estimator (from the perception config).
#[derive(Debug, Clone, Copy)]
pub struct MountTunables {
    pub max_rms_m: f32,
}

#[derive(Debug, Clone, Copy)]
struct Plane {
    /// Unit normal pointing up (toward the sensor), sensor frame.
    n: [f32; 3],
    /// The sensor's distance from the plane: `n . p = -h` on it.
    h: f32,
}

impl Plane {
    #[inline(always)]
    fn dist(&self, p: [f32; 3]) -> f32 {
        dot(self.n, p) + self.h
    }
}

/// Normal equations of `z = a x + b y + c` in a fixed frame (e1, e2, n0).
#[derive(Debug, Clone, Copy, Default)]
struct Sums {
    xx: f64,
    xy: f64,
    x: f64,
    yy: f64,
    y: f64,
    n: f64,
    xz: f64,
    yz: f64,
    z: f64,
    zz: f64,
}

impl Sums {
    fn add(&mut self, q: [f32; 3]) {
        let (x, y, z) = (q[0] as f64, q[1] as f64, q[2] as f64);
        self.xx += x * x;
        self.xy += x * y;
        self.x += x;
        self.yy += y * y;
        self.y += y;
        self.n += 1.0;
        self.xz += x * z;
        self.yz += y * z;
        self.z += z;
        self.zz += z * z;
    }

    fn scaled_add(&mut self, k: f64, o: &Sums) {
        let s = self;
        s.xx = k * s.xx + o.xx;
        s.xy = k * s.xy + o.xy;
        s.x = k * s.x + o.x;
        s.yy = k * s.yy + o.yy;
        s.y = k * s.y + o.y;
        s.n = k * s.n + o.n;
        s.xz = k * s.xz + o.xz;
        s.yz = k * s.yz + o.yz;
        s.z = k * s.z + o.z;
        s.zz = k * s.zz + o.zz;
    }

    /// (a, b, c) and the RMS residual, or None when singular.
    fn solve(&self) -> Option<([f64; 3], f64)> {
        let m = [
            [self.xx, self.xy, self.x],
            [self.xy, self.yy, self.y],
            [self.x, self.y, self.n],
        ];
        let v = [self.xz, self.yz, self.z];
        let det3 = |m: &[[f64; 3]; 3]| {
            m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
                - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
                + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
        };
        let d = det3(&m);
        if self.n < 3.0 || !d.is_finite() || d.abs() < 1e-9 * self.n.powi(3).max(1.0) {
            return None;
        }
        let mut abc = [0.0; 3];
        for (k, out) in abc.iter_mut().enumerate() {
            let mut mk = m;
            for row in 0..3 {
                mk[row][k] = v[row];
            }
            *out = det3(&mk) / d;
        }
        let [a, b, c] = abc;
        // sum (z - a x - b y - c)^2 expanded over the sums.
        let sse = self.zz - 2.0 * (a * self.xz + b * self.yz + c * self.z)
            + a * a * self.xx
            + b * b * self.yy
            + c * c * self.n
            + 2.0 * (a * b * self.xy + a * c * self.x + b * c * self.y);
        Some((abc, (sse.max(0.0) / self.n).sqrt()))
    }
}

/// The running fit: a frame, its sums, and the plane they give.
#[derive(Debug, Clone, Copy)]
struct Running {
    frame: [[f32; 3]; 3],
    sums: Sums,
    plane: Plane,
    rms: f32,
}

pub struct MountEstimator {
    tunables: MountTunables,
    col_stride: usize,
    candidates: Vec<[f32; 3]>,
    rng: u64,
    scans: u32,
    running: Option<Running>,
    last_inliers: u32,
    last_candidates: u32,
    /// IMU frame -> the points' frame (imu_to_sensor's rotation, then the user extrinsic's).
    imu_rot: M3,
    imu_sum: [f64; 3],
    imu_n: u32,
}

impl MountEstimator {
    pub fn new(info: &SensorInfo, geom: &ScanGeometry, tunables: MountTunables) -> MountEstimator {
        let n = geom.w * geom.h;
        let col_stride = n.div_ceil(MAX_CANDIDATES).max(1);
        let rot = |m: &[f64; 16]| -> M3 {
            std::array::from_fn(|i| std::array::from_fn(|j| m[4 * i + j] as f32))
        };
        let ext = Pose {
            r: rot(&info.extrinsic),
            t: [0.0; 3],
        };
        let i2s = Pose {
            r: rot(&info.imu_to_sensor_transform),
            t: [0.0; 3],
        };
        MountEstimator {
            tunables,
            col_stride,
            candidates: Vec::with_capacity(MAX_CANDIDATES),
            rng: 0x9e37_79b9_7f4a_7c15,
            scans: 0,
            running: None,
            last_inliers: 0,
            last_candidates: 0,
            imu_rot: ext.after(&i2s).r,
            imu_sum: [0.0; 3],
            imu_n: 0,
        }
    }

    /// Forgets everything observed (a new configuration).
    pub fn reset(&mut self) {
        self.scans = 0;
        self.running = None;
        self.last_inliers = 0;
        self.last_candidates = 0;
        self.imu_sum = [0.0; 3];
        self.imu_n = 0;
    }

    pub fn set_tunables(&mut self, tunables: MountTunables) {
        self.tunables = tunables;
    }

    /// One IMU sample.
    pub fn imu(&mut self, s: &ImuRepr) {
        let g = crate::ouster::packet::imu::G;
        let a = s.accel;
        let norm = (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt();
        let w = (s.gyro[0] * s.gyro[0] + s.gyro[1] * s.gyro[1] + s.gyro[2] * s.gyro[2]).sqrt();
        let finite = a.iter().chain(&s.gyro).all(|v| v.is_finite());
        let jump = self.imu_n > 0 && {
            let k = 1.0 / self.imu_n as f64;
            (0..3)
                .map(|i| (a[i] - self.imu_sum[i] * k).powi(2))
                .sum::<f64>()
                .sqrt()
                > IMU_JUMP
        };
        if !finite || w > IMU_MAX_GYRO || (norm - g).abs() > IMU_MAX_DEV_G || jump {
            // Moving (or a bad sample): what was averaged may no longer hold.
            self.imu_sum = [0.0; 3];
            self.imu_n = 0;
            return;
        }
        if self.imu_n >= IMU_WINDOW {
            let k = (IMU_WINDOW - 1) as f64 / IMU_WINDOW as f64;
            self.imu_sum = self.imu_sum.map(|v| v * k);
            self.imu_n = IMU_WINDOW - 1;
        }
        for (s, v) in self.imu_sum.iter_mut().zip(a) {
            *s += v;
        }
        self.imu_n += 1;
    }

    /// "Up" from the IMU in the points' frame, once enough still samples are in.
    pub fn imu_up(&self) -> Option<[f32; 3]> {
        if self.imu_n < IMU_MIN_SAMPLES {
            return None;
        }
        let m = self.imu_sum.map(|v| v as f32);
        let r = Pose {
            r: self.imu_rot,
            t: [0.0; 3],
        };
        let up = normalize(r.rotate(m));
        up.iter().all(|v| v.is_finite()).then_some(up)
    }

    fn next_rand(&mut self, n: usize) -> usize {
        // xorshift64*
        let mut x = self.rng;
        x ^= x >> 12;
        x ^= x << 25;
        x ^= x >> 27;
        self.rng = x;
        ((x.wrapping_mul(0x2545_f491_4f6c_dd1d) >> 33) % n as u64) as usize
    }

    /// Observes a projected scan (`geom.range` and the rays: sensor frame). Returns whether
    /// the ground fit was updated.
    pub fn observe(&mut self, geom: &ScanGeometry) -> bool {
        let k = self.scans;
        self.scans = self.scans.saturating_add(1);
        if k >= SETTLE_SCANS && k % REFINE_EVERY != 0 {
            return false;
        }
        let imu_up = self.imu_up();
        let (prior, max_tilt) = match (&self.running, imu_up) {
            (Some(r), _) => (r.plane.n, MAX_TILT_KNOWN_DEG),
            (None, Some(u)) => (u, MAX_TILT_KNOWN_DEG),
            (None, None) => ([0.0, 0.0, 1.0], MAX_TILT_UNKNOWN_DEG),
        };
        let min_cos = max_tilt.to_radians().cos();
        // Candidates: returns below the sensor along the prior up.
        self.candidates.clear();
        'rows: for r in 0..geom.h {
            for c in (0..geom.w).step_by(self.col_stride) {
                let i = r * geom.w + c;
                let m = geom.range[i];
                if !(MIN_RANGE_M..=MAX_RANGE_M).contains(&m) {
                    continue;
                }
                let p = geom.sensor_point(i);
                if dot(prior, p) > -MIN_BELOW_M {
                    continue;
                }
                if self.candidates.len() == self.candidates.capacity() {
                    break 'rows;
                }
                self.candidates.push(p);
            }
        }
        let n = self.candidates.len();
        self.last_candidates = n as u32;
        if n < 3 * MIN_INLIERS as usize / 2 {
            self.last_inliers = 0;
            return false;
        }
        let score_step = n.div_ceil(SCORE_POINTS).max(1);
        let score = |cands: &[[f32; 3]], pl: &Plane| {
            cands
                .iter()
                .step_by(score_step)
                .filter(|p| pl.dist(**p).abs() <= RANSAC_THRESHOLD_M)
                .count()
        };
        let current = self.running.map(|r| r.plane);
        let current_score = current.map(|p| score(&self.candidates, &p)).unwrap_or(0);
        let hyps = if current.is_some() {
            HYPOTHESES_LATER
        } else {
            HYPOTHESES_FIRST
        };
        let mut best: Option<(Plane, usize)> = None;
        for _ in 0..hyps {
            let (a, b, c) = (self.next_rand(n), self.next_rand(n), self.next_rand(n));
            let (pa, pb, pc) = (self.candidates[a], self.candidates[b], self.candidates[c]);
            let mut nrm = cross(sub(pb, pa), sub(pc, pa));
            let len = dot(nrm, nrm).sqrt();
            if !(len > 1e-6) {
                continue;
            }
            nrm = nrm.map(|v| v / len);
            if dot(nrm, prior) < 0.0 {
                nrm = nrm.map(|v| -v);
            }
            if dot(nrm, prior) < min_cos {
                continue;
            }
            let pl = Plane {
                n: nrm,
                h: -dot(nrm, pa),
            };
            if pl.h < MIN_HEIGHT_M {
                continue;
            }
            let s = score(&self.candidates, &pl);
            if best.is_none_or(|(_, bs)| s > bs) {
                best = Some((pl, s));
            }
        }
        // Keep the running plane unless a fresh one is markedly better.
        let restart = match (current, best) {
            (None, Some(_)) => true,
            (Some(_), Some((_, bs))) => bs as f32 > RESTART_RATIO * current_score.max(1) as f32,
            _ => false,
        };
        let seed = if restart { best.map(|b| b.0) } else { current };
        let Some(seed) = seed else {
            self.last_inliers = 0;
            return false;
        };
        // Least squares in the seed's frame, twice: the RANSAC inliers, then those near the
        // refined plane.
        let frame = match (&self.running, restart) {
            (Some(r), false) => r.frame,
            _ => frame_of(seed.n),
        };
        let mut plane = seed;
        let mut scan_sums = Sums::default();
        for (pass, thr) in [RANSAC_THRESHOLD_M, REFINE_THRESHOLD_M]
            .into_iter()
            .enumerate()
        {
            let mut s = Sums::default();
            for &p in &self.candidates {
                if plane.dist(p).abs() <= thr {
                    s.add(local(&frame, p));
                }
            }
            if pass == 1 {
                scan_sums = s;
                break;
            }
            let Some((abc, _)) = s.solve() else {
                self.last_inliers = 0;
                return false;
            };
            plane = plane_from(&frame, abc);
        }
        self.last_inliers = scan_sums.n as u32;
        let mut sums = match (&self.running, restart) {
            (Some(r), false) => r.sums,
            _ => Sums::default(),
        };
        sums.scaled_add(FORGET, &scan_sums);
        let Some((abc, rms)) = sums.solve() else {
            return false;
        };
        let plane = plane_from(&frame, abc);
        if !(plane.h.is_finite() && plane.n.iter().all(|v| v.is_finite())) {
            return false;
        }
        self.running = Some(Running {
            frame,
            sums,
            plane,
            rms: rms as f32,
        });
        true
    }

    /// The ground plane's (up, height) when it passes the confidence tests.
    fn plane_ok(&self) -> Option<(Plane, f32)> {
        let r = self.running?;
        let ok = self.last_inliers >= MIN_INLIERS
            && self.last_inliers as f32 >= MIN_INLIER_FRACTION * self.last_candidates as f32
            && r.rms <= self.tunables.max_rms_m
            && r.plane.h >= MIN_HEIGHT_M;
        ok.then_some((r.plane, r.rms))
    }

    /// The best estimate so far (level when nothing is known).
    pub fn estimate(&self) -> Mount {
        let imu = self.imu_up();
        let plane = self.plane_ok();
        let mut conf = MountConfidence {
            confident: plane.is_some(),
            ground_candidates: self.last_candidates,
            ground_inliers: self.last_inliers,
            ground_rms_m: self.running.map(|r| r.rms).unwrap_or(0.0),
            imu_samples: self.imu_n,
            imu_ground_deg: -1.0,
        };
        match (imu, plane) {
            (Some(u), Some((pl, _))) => {
                let agree = dot(u, pl.n).clamp(-1.0, 1.0).acos().to_degrees();
                conf.imu_ground_deg = agree;
                let up = if agree <= MAX_AGREE_DEG {
                    normalize(add(u, pl.n))
                } else {
                    u
                };
                // The plane's distance along `up`: n . (-s up) = -h.
                let h = pl.h / dot(pl.n, up).max(0.5);
                Mount::from_up(up, h, MountSource::ImuGround, conf)
            }
            (None, Some((pl, _))) => Mount::from_up(pl.n, pl.h, MountSource::Ground, conf),
            (Some(u), None) => Mount::from_up(u, 0.0, MountSource::Imu, conf),
            (None, None) => Mount {
                confidence: conf,
                ..Mount::level()
            },
        }
    }
}

fn frame_of(n: [f32; 3]) -> [[f32; 3]; 3] {
    // e1: the sensor's x made perpendicular to n (n is near z, never near x).
    let x = [1.0, 0.0, 0.0];
    let e1 = normalize(sub(x, n.map(|v| v * dot(x, n))));
    let e2 = cross(n, e1);
    [e1, e2, n]
}

#[inline(always)]
fn local(f: &[[f32; 3]; 3], p: [f32; 3]) -> [f32; 3] {
    [dot(f[0], p), dot(f[1], p), dot(f[2], p)]
}

/// The plane `z = a x + b y + c` of frame `f` in the sensor frame.
fn plane_from(f: &[[f32; 3]; 3], abc: [f64; 3]) -> Plane {
    let (a, b, c) = (abc[0] as f32, abc[1] as f32, abc[2] as f32);
    // (n0 - a e1 - b e2) . p = c
    let m = [
        f[2][0] - a * f[0][0] - b * f[1][0],
        f[2][1] - a * f[0][1] - b * f[1][1],
        f[2][2] - a * f[0][2] - b * f[1][2],
    ];
    let len = dot(m, m).sqrt();
    Plane {
        n: m.map(|v| v / len),
        h: -c / len,
    }
}

#[inline(always)]
fn dot(a: [f32; 3], b: [f32; 3]) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
#[inline(always)]
fn sub(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
#[inline(always)]
fn add(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}
fn cross(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}
fn normalize(a: [f32; 3]) -> [f32; 3] {
    let l = dot(a, a).sqrt();
    a.map(|v| v / l)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ouster::metadata::synthetic_sensor;
    use crate::ouster::packet::LidarProfile;

    struct Lcg(u64);
    impl Lcg {
        fn uniform(&mut self) -> f32 {
            self.0 = self
                .0
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (self.0 >> 40) as f32 / (1u64 << 24) as f32
        }
        /// Roughly normal (sum of four uniforms), unit variance.
        fn normal(&mut self) -> f32 {
            let s: f32 = (0..4).map(|_| self.uniform()).sum();
            (s - 2.0) * 3.0f32.sqrt()
        }
    }

    /// A scan of flat ground seen from `mount`, with a wall, a box, a crowd of clutter
    /// returns (people, bushes: 15% of the rays at random ranges) and range noise.
    fn scan(geom: &ScanGeometry, mount: &Mount, noise_m: f32, rng: &mut Lcg) -> Vec<u32> {
        let pose = mount.pose();
        let mut range = vec![0u32; geom.w * geom.h];
        for i in 0..geom.w * geom.h {
            let (o, d) = (pose.apply(geom.origin(i)), pose.rotate(geom.direction(i)));
            let mut s = f32::INFINITY;
            if d[2] < -1e-4 {
                s = s.min(-o[2] / d[2]);
            }
            // A wall 9 m out along +y, 3 m high.
            if d[1] > 1e-4 {
                let k = (9.0 - o[1]) / d[1];
                if o[2] + k * d[2] < 3.0 && k < s {
                    s = k;
                }
            }
            // A 1 m high platform between x = 4 and 7 (a box's top and its front face).
            if d[0] > 1e-4 {
                let k = (4.0 - o[0]) / d[0];
                let (y, z) = (o[1] + k * d[1], o[2] + k * d[2]);
                if (-2.0..2.0).contains(&y) && z < 1.0 && k < s {
                    s = k;
                }
            }
            if d[2] < -1e-4 {
                let k = (1.0 - o[2]) / d[2];
                let (x, y) = (o[0] + k * d[0], o[1] + k * d[1]);
                if (4.0..7.0).contains(&x) && (-2.0..2.0).contains(&y) && k < s {
                    s = k;
                }
            }
            if rng.uniform() < 0.15 {
                s = s.min(1.0 + 19.0 * rng.uniform());
            }
            if s.is_finite() && s < 100.0 {
                let m = s + noise_m * rng.normal();
                range[geom.staggered[i] as usize] = (m * 1000.0).max(1.0) as u32;
            }
        }
        range
    }

    fn sensor() -> SensorInfo {
        synthetic_sensor("OS-1-64", 64, "1024x10", LidarProfile::Legacy).unwrap()
    }

    fn tunables() -> MountTunables {
        MountTunables { max_rms_m: 0.06 }
    }

    #[test]
    fn pose_matches_the_simulators_convention() {
        let p = Pose::from_mount(3.0, 0.3, -0.1);
        let r = crate::sim::geom::Rigid::from_ypr([0.0, 0.0, 3.0], 0.0, 0.3, -0.1);
        for v in [[1.0, 0.0, 0.0], [0.3, -2.0, 0.5], [0.0, 0.0, 1.0]] {
            let (a, b) = (p.apply(v), r.apply(v));
            assert!((0..3).all(|k| (a[k] - b[k]).abs() < 1e-5), "{a:?} {b:?}");
        }
        // Positive pitch tips +x toward the ground.
        assert!(p.rotate([1.0, 0.0, 0.0])[2] < 0.0);
        let back = p.after(&p.inverse());
        assert!((0..3).all(|k| back.t[k].abs() < 1e-5));
        // pitch_roll inverts R^T e_z.
        let inv = p.inverse();
        let up = inv.rotate([0.0, 0.0, 1.0]);
        let (pitch, roll) = pitch_roll(up);
        assert!((pitch - 0.3).abs() < 1e-5 && (roll + 0.1).abs() < 1e-5);
    }

    #[test]
    fn plane_fit_recovers_pitch_roll_and_height_through_clutter() {
        let info = sensor();
        let mut geom = ScanGeometry::new(&info);
        let mut rng = Lcg(7);
        for (h, pitch, roll) in [(3.5f32, 7.0f32, -3.0f32), (1.2, 0.0, 0.0), (5.5, 18.0, 4.0)] {
            let truth = Mount::new(h, pitch, roll, MountSource::Configured, Default::default());
            let mut est = MountEstimator::new(&info, &geom, tunables());
            for _ in 0..5 {
                geom.project(&scan(&geom, &truth, 0.015, &mut rng));
                est.observe(&geom);
            }
            let m = est.estimate();
            assert_eq!(m.source, MountSource::Ground);
            assert!(m.confidence.confident, "{m:?}");
            assert!(
                (m.pitch_deg - pitch).abs() < 0.5,
                "pitch {m:?} want {pitch}"
            );
            assert!((m.roll_deg - roll).abs() < 0.5, "roll {m:?} want {roll}");
            assert!((m.height_m - h).abs() < 0.05, "height {m:?} want {h}");
            assert!(m.confidence.ground_rms_m < 0.03, "{m:?}");
            eprintln!(
                "truth h {h} pitch {pitch} roll {roll}: est h {:.3} pitch {:.3} roll {:.3} rms {:.4} inliers {}/{}",
                m.height_m,
                m.pitch_deg,
                m.roll_deg,
                m.confidence.ground_rms_m,
                m.confidence.ground_inliers,
                m.confidence.ground_candidates
            );
        }
    }

    #[test]
    fn nothing_below_gives_no_confident_plane() {
        let info = sensor();
        let mut geom = ScanGeometry::new(&info);
        let mut est = MountEstimator::new(&info, &geom, tunables());
        // Only clutter at random ranges, no ground.
        let mut rng = Lcg(3);
        let range: Vec<u32> = (0..geom.w * geom.h)
            .map(|_| (1000.0 + 30000.0 * rng.uniform()) as u32)
            .collect();
        geom.project(&range);
        est.observe(&geom);
        let m = est.estimate();
        assert!(!m.confidence.confident, "{m:?}");
        assert_eq!(m.source, MountSource::Level);
    }

    /// IMU samples of a still sensor mounted at `m`, its IMU turned 90 degrees about z
    /// against the sensor frame.
    fn imu_samples(info: &mut SensorInfo, m: &Mount, n: usize, rng: &mut Lcg) -> Vec<ImuRepr> {
        info.imu_to_sensor_transform = [
            0., -1., 0., 6.2, 1., 0., 0., -11.7, 0., 0., 1., 7.6, 0., 0., 0., 1.,
        ];
        let up_s = m.pose().inverse().rotate([0.0, 0.0, 1.0]);
        // imu = R_i2s^T sensor
        let up_imu = [up_s[1], -up_s[0], up_s[2]];
        let g = crate::ouster::packet::imu::G;
        (0..n)
            .map(|k| ImuRepr {
                timestamp_ns: k as u64 * 10_000_000,
                gyro_timestamp_ns: k as u64 * 10_000_000,
                accel: up_imu.map(|v| v as f64 * g + 0.02 * rng.normal() as f64),
                gyro: [0.002 * rng.normal() as f64, 0.0, 0.0],
            })
            .collect()
    }

    #[test]
    fn imu_gravity_gives_pitch_and_roll_and_motion_restarts_it() {
        let mut info = sensor();
        let truth = Mount::new(4.0, 6.0, -2.0, MountSource::Configured, Default::default());
        let mut rng = Lcg(11);
        let samples = imu_samples(&mut info, &truth, 120, &mut rng);
        let geom = ScanGeometry::new(&info);
        let mut est = MountEstimator::new(&info, &geom, tunables());
        for s in &samples[..IMU_MIN_SAMPLES as usize - 1] {
            est.imu(s);
        }
        assert_eq!(
            est.estimate().source,
            MountSource::Level,
            "too few samples yet"
        );
        for s in &samples[IMU_MIN_SAMPLES as usize - 1..] {
            est.imu(s);
        }
        let m = est.estimate();
        assert_eq!(m.source, MountSource::Imu);
        assert!(!m.confidence.confident, "the IMU alone knows no height");
        assert!((m.pitch_deg - 6.0).abs() < 0.1, "{m:?}");
        assert!((m.roll_deg + 2.0).abs() < 0.1, "{m:?}");
        assert_eq!(m.confidence.imu_samples, 120);
        // The sensor swings: the mean starts again.
        let mut moving = samples[0];
        moving.gyro = [0.0, 0.8, 0.0];
        est.imu(&moving);
        assert_eq!(est.estimate().source, MountSource::Level);
        // A sample out of line with the mean (a bump) restarts it too.
        for s in &samples[..60] {
            est.imu(s);
        }
        let mut bump = samples[0];
        bump.accel[0] += 2.0;
        est.imu(&bump);
        assert_eq!(est.estimate().confidence.imu_samples, 0);
    }

    #[test]
    fn imu_and_ground_combine() {
        let mut info = sensor();
        let truth = Mount::new(3.0, 8.0, 2.5, MountSource::Configured, Default::default());
        let mut rng = Lcg(5);
        let samples = imu_samples(&mut info, &truth, 100, &mut rng);
        let mut geom = ScanGeometry::new(&info);
        let mut est = MountEstimator::new(&info, &geom, tunables());
        for s in &samples {
            est.imu(s);
        }
        for _ in 0..3 {
            geom.project(&scan(&geom, &truth, 0.015, &mut rng));
            est.observe(&geom);
        }
        let m = est.estimate();
        assert_eq!(m.source, MountSource::ImuGround);
        assert!(m.confidence.confident);
        assert!(m.confidence.imu_ground_deg < 0.5, "{m:?}");
        assert!((m.pitch_deg - 8.0).abs() < 0.3, "{m:?}");
        assert!((m.roll_deg - 2.5).abs() < 0.3, "{m:?}");
        assert!((m.height_m - 3.0).abs() < 0.05, "{m:?}");
    }

    #[test]
    fn configured_mounts_are_validated() {
        let ok = MountSpec {
            height_m: Some(4.0),
            pitch_deg: Some(6.0),
            ..Default::default()
        };
        assert!(ok.validate().is_ok());
        let m = ok.to_mount();
        assert_eq!((m.height_m, m.pitch_deg, m.roll_deg), (4.0, 6.0, 0.0));
        assert_eq!(m.source, MountSource::Configured);
        assert!(m.confidence.confident);
        // A full matrix: pitch and roll and height kept, yaw and x/y dropped.
        let mut full = crate::sim::geom::Rigid::from_ypr(
            [1.0, 2.0, 3.5],
            0.4,
            5f32.to_radians(),
            (-1f32).to_radians(),
        )
        .to_matrix4()
        .to_vec();
        let spec = MountSpec {
            sensor_to_world: Some(full.clone()),
            ..Default::default()
        };
        assert!(spec.validate().is_ok(), "{:?}", spec.validate());
        let m = spec.to_mount();
        assert!(
            (m.pitch_deg - 5.0).abs() < 1e-3 && (m.roll_deg + 1.0).abs() < 1e-3,
            "{m:?}"
        );
        assert_eq!(m.height_m, 3.5);
        let bad = |s: MountSpec, want: &str| {
            let e = s.validate().unwrap_err();
            assert!(e.contains(want), "{e} lacks {want}");
        };
        bad(MountSpec::default(), "needs height_m");
        bad(
            MountSpec {
                height_m: Some(-1.0),
                ..Default::default()
            },
            "height_m = -1",
        );
        bad(
            MountSpec {
                height_m: Some(2.0),
                pitch_deg: Some(120.0),
                ..Default::default()
            },
            "pitch_deg = 120",
        );
        bad(
            MountSpec {
                height_m: Some(2.0),
                sensor_to_world: Some(full.clone()),
                ..Default::default()
            },
            "not both",
        );
        bad(
            MountSpec {
                sensor_to_world: Some(full[..12].to_vec()),
                ..Default::default()
            },
            "12 numbers",
        );
        full[0] *= 2.0;
        bad(
            MountSpec {
                sensor_to_world: Some(full),
                ..Default::default()
            },
            "not a rotation",
        );
    }
}
