//! Scene files (TOML): the sensor, the ground, static objects and people. The format is
//! documented in scenes/README.md; everything here is checked on load, and every error names
//! the file and the key that was wrong.

use super::sensor::SensorModel;
use serde::Deserialize;
use std::path::{Path, PathBuf};

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SceneSpec {
    #[serde(default)]
    pub name: String,
    #[serde(default = "default_seed")]
    pub seed: u64,
    pub duration_s: f32,
    /// SMPL-layout body model (relative paths are relative to the scene file).
    #[serde(default)]
    pub body_model: Option<PathBuf>,
    /// Also write per-point object labels (labels.npy).
    #[serde(default)]
    pub labels: bool,
    #[serde(default)]
    pub sensor: SensorSpec,
    #[serde(default)]
    pub ground: GroundSpec,
    #[serde(default)]
    pub objects: Vec<ObjectSpec>,
    #[serde(default)]
    pub people: Vec<PersonSpec>,
}

fn default_seed() -> u64 {
    1
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SensorSpec {
    pub prod_line: String,
    pub beams: usize,
    pub mode: String,
    pub profile: String,
    /// Sensor origin in the world (metres; the ground is z = 0).
    pub position: [f32; 3],
    pub yaw_deg: f32,
    pub pitch_deg: f32,
    pub roll_deg: f32,
    /// First and last measurement id sent (the azimuth window), inclusive.
    pub column_window: Option<[usize; 2]>,
    /// Emit IMU packets (100 Hz) on the IMU port.
    pub imu: bool,
    /// Source and destination of the packets in the capture.
    pub ip: String,
    pub dest_ip: String,
    pub noise: SensorModel,
}

impl Default for SensorSpec {
    fn default() -> Self {
        SensorSpec {
            prod_line: "OS-1-128".into(),
            beams: 128,
            mode: "2048x10".into(),
            profile: "RNG19_RFL8_SIG16_NIR16".into(),
            position: [0.0, 0.0, 2.0],
            yaw_deg: 0.0,
            pitch_deg: 0.0,
            roll_deg: 0.0,
            column_window: None,
            imu: true,
            ip: "169.254.10.20".into(),
            dest_ip: "169.254.10.1".into(),
            noise: SensorModel::default(),
        }
    }
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GroundSpec {
    pub enabled: bool,
    pub albedo: f32,
}

impl Default for GroundSpec {
    fn default() -> Self {
        GroundSpec {
            enabled: true,
            albedo: 0.25,
        }
    }
}

#[derive(Debug, Clone, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase", deny_unknown_fields)]
pub enum ObjectSpec {
    /// A box standing on `center` (its centre in the world) of `size` (x, y, z extents).
    Box {
        center: [f32; 3],
        size: [f32; 3],
        #[serde(default)]
        yaw_deg: f32,
        #[serde(default = "albedo_default")]
        albedo: f32,
    },
    /// A vertical wall from `from` to `to` (ground points).
    Wall {
        from: [f32; 2],
        to: [f32; 2],
        #[serde(default = "wall_height")]
        height: f32,
        #[serde(default = "wall_thickness")]
        thickness: f32,
        #[serde(default = "albedo_default")]
        albedo: f32,
    },
    /// A vertical cylinder standing at `at`.
    Pole {
        at: [f32; 2],
        #[serde(default = "pole_radius")]
        radius: f32,
        #[serde(default = "pole_height")]
        height: f32,
        #[serde(default = "albedo_default")]
        albedo: f32,
    },
    /// A park bench (seat, back rest and legs) centred at `at`, its length along `yaw_deg`.
    Bench {
        at: [f32; 2],
        #[serde(default)]
        yaw_deg: f32,
        #[serde(default = "bench_length")]
        length: f32,
        #[serde(default = "albedo_default")]
        albedo: f32,
    },
}

fn albedo_default() -> f32 {
    0.4
}
fn wall_height() -> f32 {
    2.5
}
fn wall_thickness() -> f32 {
    0.2
}
fn pole_radius() -> f32 {
    0.06
}
fn pole_height() -> f32 {
    3.0
}
fn bench_length() -> f32 {
    1.8
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum MotionKind {
    Walk,
    Run,
    Stand,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PathEnd {
    /// Walk back along the path, and so on.
    Bounce,
    /// Stop at the last point and stand.
    Stop,
    /// Leave the scene at the last point.
    Leave,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Carry {
    /// A shoulder bag hanging at the right hand.
    Bag,
    /// A box held in front of the chest with both hands.
    Box,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PersonSpec {
    #[serde(default)]
    pub name: String,
    /// Shape coefficients (at most 10; missing ones are 0).
    #[serde(default)]
    pub betas: Vec<f32>,
    #[serde(default = "walk")]
    pub motion: MotionKind,
    /// Ground points (world x, y) the person walks through; one point for a standing person.
    pub path: Vec<[f32; 2]>,
    /// Walking speed (m/s); default 1.3 walking, 3.0 running.
    #[serde(default)]
    pub speed: Option<f32>,
    /// When the person enters the scene (seconds from the start).
    #[serde(default)]
    pub start_s: f32,
    /// Seconds the person stands at `path[0]` (facing along the path) after `start_s`
    /// before walking off (walkers and runners).
    #[serde(default)]
    pub stand_s: f32,
    /// What happens at the end of the path.
    #[serde(default = "bounce")]
    pub end: PathEnd,
    /// Facing direction of a standing person (degrees from +x, counter-clockwise).
    #[serde(default)]
    pub heading_deg: f32,
    /// Gait style (any integer): stride, arm swing and posture vary with it.
    #[serde(default)]
    pub style: u64,
    #[serde(default = "person_albedo")]
    pub albedo: f32,
    #[serde(default)]
    pub carry: Option<Carry>,
    /// A mocap clip (.bvh, relative to the scene file) played instead of the gait, from
    /// `path[0]` facing `heading_deg`; `end` decides what happens when it is over (bounce
    /// replays it).
    #[serde(default)]
    pub clip: Option<PathBuf>,
}

fn walk() -> MotionKind {
    MotionKind::Walk
}
fn bounce() -> PathEnd {
    PathEnd::Bounce
}
fn person_albedo() -> f32 {
    0.45
}

/// A scene file that could not be used: the file and what was wrong (naming the key).
#[derive(Debug, thiserror::Error)]
#[error("{path}: {msg}")]
pub struct SceneError {
    pub path: String,
    pub msg: String,
}

fn check(ok: bool, path: &Path, key: &str, what: &str) -> Result<(), SceneError> {
    if ok {
        Ok(())
    } else {
        Err(SceneError {
            path: path.display().to_string(),
            msg: format!("`{key}`: {what}"),
        })
    }
}

fn finite<const N: usize>(v: &[f32; N]) -> bool {
    v.iter().all(|x| x.is_finite())
}

impl SceneSpec {
    pub fn load(path: &Path) -> Result<SceneSpec, SceneError> {
        let text = std::fs::read_to_string(path).map_err(|e| SceneError {
            path: path.display().to_string(),
            msg: format!("cannot read: {e}"),
        })?;
        SceneSpec::parse(&text, path)
    }

    /// Parses and validates; `path` names the file in errors and anchors relative paths.
    pub fn parse(text: &str, path: &Path) -> Result<SceneSpec, SceneError> {
        let mut spec: SceneSpec = toml::from_str(text).map_err(|e| SceneError {
            path: path.display().to_string(),
            msg: e.to_string().trim().replace('\n', " "),
        })?;
        let dir = path.parent().unwrap_or(Path::new("."));
        if let Some(b) = &spec.body_model
            && b.is_relative()
        {
            spec.body_model = Some(dir.join(b));
        }
        for p in &mut spec.people {
            if let Some(c) = &p.clip
                && c.is_relative()
            {
                p.clip = Some(dir.join(c));
            }
        }
        spec.validate(path)?;
        Ok(spec)
    }

    fn validate(&self, p: &Path) -> Result<(), SceneError> {
        check(
            self.duration_s.is_finite() && self.duration_s > 0.0,
            p,
            "duration_s",
            "must be > 0",
        )?;
        check(self.duration_s <= 3600.0, p, "duration_s", "at most 3600 s")?;
        let s = &self.sensor;
        check(finite(&s.position), p, "sensor.position", "must be finite")?;
        check(
            [s.yaw_deg, s.pitch_deg, s.roll_deg]
                .iter()
                .all(|x| x.is_finite()),
            p,
            "sensor.yaw_deg/pitch_deg/roll_deg",
            "must be finite",
        )?;
        check(
            s.ip.parse::<std::net::Ipv4Addr>().is_ok(),
            p,
            "sensor.ip",
            "not an IPv4 address",
        )?;
        check(
            s.dest_ip.parse::<std::net::Ipv4Addr>().is_ok(),
            p,
            "sensor.dest_ip",
            "not an IPv4 address",
        )?;
        let n = &s.noise;
        check(
            n.range_noise_m >= 0.0 && n.range_noise_m < 1.0,
            p,
            "sensor.noise.range_noise_m",
            "must be in [0, 1)",
        )?;
        check(
            n.max_range_m > 0.0,
            p,
            "sensor.noise.max_range_m",
            "must be > 0",
        )?;
        check(
            (0.0..=90.0).contains(&n.grazing_deg),
            p,
            "sensor.noise.grazing_deg",
            "must be in [0, 90]",
        )?;
        check(
            (0.0..=1.0).contains(&n.dropout),
            p,
            "sensor.noise.dropout",
            "must be in [0, 1]",
        )?;
        check(
            self.ground.albedo > 0.0 && self.ground.albedo <= 1.0,
            p,
            "ground.albedo",
            "must be in (0, 1]",
        )?;
        for (i, o) in self.objects.iter().enumerate() {
            let key = |k: &str| format!("objects[{i}].{k}");
            let (albedo, ok_dims) = match o {
                ObjectSpec::Box {
                    center,
                    size,
                    yaw_deg,
                    albedo,
                } => (
                    *albedo,
                    finite(center)
                        && yaw_deg.is_finite()
                        && size.iter().all(|x| *x > 0.0 && x.is_finite()),
                ),
                ObjectSpec::Wall {
                    from,
                    to,
                    height,
                    thickness,
                    albedo,
                } => (
                    *albedo,
                    finite(from) && finite(to) && from != to && *height > 0.0 && *thickness > 0.0,
                ),
                ObjectSpec::Pole {
                    at,
                    radius,
                    height,
                    albedo,
                } => (*albedo, finite(at) && *radius > 0.0 && *height > 0.0),
                ObjectSpec::Bench {
                    at,
                    yaw_deg,
                    length,
                    albedo,
                } => (*albedo, finite(at) && yaw_deg.is_finite() && *length > 0.2),
            };
            check(
                ok_dims,
                p,
                &key("size/position"),
                "sizes must be > 0 and positions finite (walls need from != to)",
            )?;
            check(
                albedo > 0.0 && albedo <= 1.0,
                p,
                &key("albedo"),
                "must be in (0, 1]",
            )?;
        }
        for (i, h) in self.people.iter().enumerate() {
            let key = |k: &str| format!("people[{i}].{k}");
            check(
                !h.path.is_empty(),
                p,
                &key("path"),
                "needs at least one [x, y] point",
            )?;
            check(
                h.path.iter().all(finite),
                p,
                &key("path"),
                "points must be finite",
            )?;
            check(
                h.motion == MotionKind::Stand || h.clip.is_some() || h.path.len() >= 2,
                p,
                &key("path"),
                "a walking or running person needs at least two points",
            )?;
            check(h.betas.len() <= 10, p, &key("betas"), "at most 10 values")?;
            check(
                h.betas.iter().all(|b| b.is_finite() && b.abs() <= 5.0),
                p,
                &key("betas"),
                "values must be in [-5, 5]",
            )?;
            if let Some(v) = h.speed {
                check(
                    v > 0.0 && v < 12.0,
                    p,
                    &key("speed"),
                    "must be in (0, 12) m/s",
                )?;
            }
            check(
                h.start_s.is_finite() && h.start_s >= 0.0,
                p,
                &key("start_s"),
                "must be >= 0",
            )?;
            check(
                h.stand_s.is_finite() && h.stand_s >= 0.0,
                p,
                &key("stand_s"),
                "must be >= 0",
            )?;
            check(
                h.albedo > 0.0 && h.albedo <= 1.0,
                p,
                &key("albedo"),
                "must be in (0, 1]",
            )?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(s: &str) -> Result<SceneSpec, SceneError> {
        SceneSpec::parse(s, Path::new("t.toml"))
    }

    #[test]
    fn minimal_scene_gets_defaults() {
        let s = parse("duration_s = 1.0\n[[people]]\npath = [[5, 0], [5, 3]]\n").unwrap();
        assert_eq!(s.sensor.beams, 128);
        assert_eq!(s.sensor.mode, "2048x10");
        assert_eq!(s.people[0].motion, MotionKind::Walk);
        assert!(s.ground.enabled);
    }

    #[test]
    fn errors_name_the_key() {
        let e = parse("duration_s = 1.0\n[sensor]\nbeems = 64\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("beems") && e.starts_with("t.toml"), "{e}");
        let e = parse("duration_s = 1.0\n[[people]]\npath = [[1, 2]]\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("people[0].path"), "{e}");
        let e = parse("duration_s = 1.0\n[[objects]]\nkind = \"pole\"\nat = [1, 2]\nradius = -1\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("objects[0]"), "{e}");
        let e = parse("duration_s = 0\n").unwrap_err().to_string();
        assert!(e.contains("duration_s"), "{e}");
        let e = parse("duration_s = 1\n[[objects]]\nkind = \"tree\"\nat = [1, 2]\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("tree"), "{e}");
    }
}
