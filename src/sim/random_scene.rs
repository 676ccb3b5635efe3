//! Random scenes for the perception benchmark (`livehps simulate --random-scene SEED`): a
//! sensor of any kind and mode on any mount, 1-25 people doing different things, occluders
//! and clutter, all drawn from one seed.
//!
//! The generator writes scene TOML (the format of scenes/README.md) and the scene the
//! simulator runs is that text parsed back, so `scene.toml` written beside a capture
//! reproduces it exactly with `livehps simulate --scene`.
//!
//! What a scene holds (each drawn per seed):
//! - sensor: OS-0, OS-1 or OS-2 beam layouts, 16/32/64/128 beams, 512x10, 512x20, 1024x10,
//!   1024x20 or 2048x10 (the modes Ouster firmware offers), any profile;
//! - mount: height 1-6 m, pitched 0-20 degrees down, rolled +-5 degrees, any yaw, above the
//!   world origin (docs/frames.md);
//! - people (1-25): walkers and runners (some carrying a bag or a box), standing groups and
//!   single people standing from the first scan, people who walk and stop, people who stand
//!   still for a while and then walk off, and people playing an in-place mocap clip (crouch,
//!   pick-up, idle, look around, arm swings) when the clip folder is there (otherwise they
//!   stand). Mostly within `area` (8-25 m from the sensor, and at least `VISIBLE_BEYOND_M`
//!   beyond where the lowest beam passes over a standing person's head); a few walkers out
//!   to 35 m.
//! - objects (0-8): walls, benches, poles and boxes; standing people are not put inside one.

use super::geom::Rigid;
use super::rng::Rng;
use super::scene::{SceneError, SceneSpec};
use crate::ouster::metadata::synthetic_half_fov_deg;
use std::fmt::Write;
use std::path::{Path, PathBuf};

/// In-place clips (ACCAD, in ../shared/data/cmu-mocap) people may play.
pub const CLIPS: &[&str] = &[
    "Female1_A07_Crouch.bvh",
    "Female1_A05_PickUpBox.bvh",
    "Female1_A04_Look.bvh",
    "Female1_A02_Sway.bvh",
    "Female1_A03_Swing.bvh",
    "Female1_D3_ConversationGestures.bvh",
];

pub const PROD_LINES: &[&str] = &["OS-0", "OS-1", "OS-2"];
pub const BEAMS: &[usize] = &[16, 32, 64, 128];
pub const MODES: &[&str] = &["512x10", "512x20", "1024x10", "1024x20", "2048x10"];
pub const PROFILES: &[&str] = &[
    "RNG19_RFL8_SIG16_NIR16",
    "LEGACY",
    "RNG15_RFL8_NIR8",
    "RNG19_RFL8_SIG16_NIR16_DUAL",
    "FUSA_RNG15_RFL8_NIR8_DUAL",
];
/// Mount ranges (docs/frames.md): height (m), pitch down (degrees), roll +- (degrees).
pub const HEIGHT_M: [f32; 2] = [1.0, 6.0];
pub const PITCH_DOWN_DEG: [f32; 2] = [0.0, 20.0];
pub const ROLL_DEG: f32 = 5.0;
pub const MAX_PEOPLE: usize = 25;
pub const MAX_OBJECTS: usize = 8;
/// The area people are mostly in: a disc of this radius (m) about the sensor, drawn per seed.
pub const AREA_M: [f32; 2] = [8.0, 25.0];
/// The area reaches at least this far (m) beyond where the lowest beam passes over a
/// standing person's head (`blind_radius_m`): a high sensor with a narrow field of view
/// (an OS-2 at 5 m, looking level) sees nobody within 17 m, and a scene whose people all
/// stand nearer has no ground truth at all.
pub const VISIBLE_BEYOND_M: f32 = 5.0;
/// The head height used for `blind_radius_m` (m).
const HEAD_M: f32 = 1.7;
/// Nobody is put nearer the sensor than this (m, ground plane).
pub const MIN_RANGE_M: f32 = 1.5;
/// Walkers that start far out do so within this (m).
pub const FAR_M: f32 = 35.0;

#[derive(Debug, Clone)]
pub struct RandomSceneOptions {
    pub duration_s: f32,
    /// Folder of the clips in [`CLIPS`]; clip people stand when it (or the clip) is missing.
    pub mocap_dir: Option<PathBuf>,
}

impl Default for RandomSceneOptions {
    fn default() -> Self {
        RandomSceneOptions {
            duration_s: 8.0,
            mocap_dir: Some(PathBuf::from("../shared/data/cmu-mocap")),
        }
    }
}

/// The true mount of the sensor (docs/frames.md), for scoring a mount estimator.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct MountTruth {
    pub height_m: f32,
    /// Positive: +x tipped toward the ground.
    pub pitch_deg: f32,
    pub roll_deg: f32,
    /// The sensor's yaw in the scene (not part of the world frame of docs/frames.md).
    pub yaw_deg: f32,
    /// Row-major 4x4, p_world = R p_sensor + t with R = Ry(pitch) Rx(roll), t = (0, 0, h).
    pub sensor_to_world: [f32; 16],
    /// The same into the scene's own frame (with the yaw): p_scene = R p_sensor + t.
    pub sensor_to_scene: [f32; 16],
}

/// What kind of person (the scene's `name` says it too).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Role {
    Walker,
    Runner,
    /// Walks, then stops and stands.
    Stopper,
    /// Stands from the first scan, then walks off.
    Starter,
    /// Standing from the first scan, alone or in a group.
    Standing,
    /// Plays an in-place mocap clip (or stands, without the clip folder).
    Clip,
}

impl Role {
    pub fn name(self) -> &'static str {
        match self {
            Role::Walker => "walker",
            Role::Runner => "runner",
            Role::Stopper => "stopper",
            Role::Starter => "starter",
            Role::Standing => "standing",
            Role::Clip => "clip",
        }
    }
}

#[derive(Debug, Clone)]
pub struct RandomScene {
    pub seed: u64,
    /// The scene file's text.
    pub toml: String,
    pub mount: MountTruth,
    pub prod_line: String,
    pub beams: usize,
    pub mode: String,
    pub profile: String,
    /// Per person, in scene order (truth track id = index + 1).
    pub roles: Vec<Role>,
    pub objects: usize,
}

impl RandomScene {
    /// The scene, parsed as if read from `path` (which anchors nothing: clip paths are
    /// absolute or as given).
    pub fn spec(&self, path: &Path) -> Result<SceneSpec, SceneError> {
        SceneSpec::parse(&self.toml, path)
    }

    /// "OS-1-64 1024x10"
    pub fn sensor_label(&self) -> String {
        format!("{} {}", self.prod_line, self.mode)
    }

    /// mount.json: the true mount and what the scene holds.
    pub fn mount_json(&self) -> String {
        let v = serde_json::json!({
            "seed": self.seed,
            "mount": self.mount,
            "sensor": {
                "prod_line": self.prod_line,
                "beams": self.beams,
                "mode": self.mode,
                "profile": self.profile,
            },
            "people": self.roles.iter().enumerate().map(|(i, r)| serde_json::json!({
                "track_id": i + 1, "role": r
            })).collect::<Vec<_>>(),
            "objects": self.objects,
        });
        serde_json::to_string_pretty(&v).unwrap_or_default() + "\n"
    }
}

/// A circle (or a segment with a half width) people must not stand in.
#[derive(Debug, Clone, Copy)]
struct Obstacle {
    a: [f32; 2],
    b: [f32; 2],
    r: f32,
}

impl Obstacle {
    fn dist(&self, p: [f32; 2]) -> f32 {
        let d = [self.b[0] - self.a[0], self.b[1] - self.a[1]];
        let l2 = d[0] * d[0] + d[1] * d[1];
        let t = if l2 > 0.0 {
            (((p[0] - self.a[0]) * d[0] + (p[1] - self.a[1]) * d[1]) / l2).clamp(0.0, 1.0)
        } else {
            0.0
        };
        let q = [self.a[0] + t * d[0], self.a[1] + t * d[1]];
        ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2)).sqrt() - self.r
    }
}

fn norm(p: [f32; 2]) -> f32 {
    (p[0] * p[0] + p[1] * p[1]).sqrt()
}

/// Ground distance (m) within which the lowest beam of `prod_line` (its lower field of view,
/// plus the pitch down) passes over a standing person's head, for a sensor `height_m` up.
pub fn blind_radius_m(prod_line: &str, height_m: f32, pitch_down_deg: f32) -> f32 {
    let down = (synthetic_half_fov_deg(prod_line) as f32 + pitch_down_deg).to_radians();
    if height_m <= HEAD_M || down <= 0.0 {
        return 0.0;
    }
    (height_m - HEAD_M) / down.tan()
}

/// A point in the annulus MIN_RANGE_M..r, uniform in area.
fn in_disc(rng: &mut Rng, r: f32) -> [f32; 2] {
    let r0 = MIN_RANGE_M;
    let rr = (r0 * r0 + rng.f32() * (r * r - r0 * r0)).sqrt();
    let a = rng.range(-std::f32::consts::PI, std::f32::consts::PI);
    [rr * a.cos(), rr * a.sin()]
}

fn f(x: f32) -> String {
    // Always with a decimal point (TOML floats), and -0.000 written as 0.000.
    let s = format!("{x:.3}");
    if s == "-0.000" { "0.000".into() } else { s }
}

fn xy(p: [f32; 2]) -> String {
    format!("[{}, {}]", f(p[0]), f(p[1]))
}

/// A TOML basic string (JSON's escapes are TOML's).
fn quoted(s: &str) -> String {
    serde_json::to_string(s).unwrap_or_else(|_| "\"\"".into())
}

struct Builder<'a> {
    rng: Rng,
    opts: &'a RandomSceneOptions,
    area: f32,
    obstacles: Vec<Obstacle>,
    text: String,
    roles: Vec<Role>,
}

impl Builder<'_> {
    fn clear(&self, p: [f32; 2], margin: f32) -> bool {
        norm(p) >= MIN_RANGE_M && self.obstacles.iter().all(|o| o.dist(p) > margin)
    }

    /// A free standing spot in the area (the last try when none is free).
    fn spot(&mut self) -> [f32; 2] {
        self.spot_beyond(MIN_RANGE_M, 0.6)
    }

    /// ... at least `r0` from the sensor and `margin` from every obstacle.
    fn spot_beyond(&mut self, r0: f32, margin: f32) -> [f32; 2] {
        let mut p = in_disc(&mut self.rng, self.area);
        for _ in 0..30 {
            if self.clear(p, margin) && norm(p) >= r0 {
                break;
            }
            p = in_disc(&mut self.rng, self.area);
        }
        if norm(p) < r0 {
            let s = r0 / norm(p).max(1e-3);
            p = [p[0] * s, p[1] * s];
        }
        p
    }

    /// A walking path: 2-4 points, legs 3-12 m, kept within 1.2 x the area (or `far`), with
    /// few legs through an obstacle.
    fn path(&mut self, start: [f32; 2], limit: f32) -> Vec<[f32; 2]> {
        let n = 2 + self.rng.below(3);
        let mut pts = vec![start];
        let mut heading = self.rng.range(-std::f32::consts::PI, std::f32::consts::PI);
        for _ in 1..n {
            let prev = *pts.last().unwrap_or(&start);
            let mut best = None;
            for _ in 0..20 {
                let len = self.rng.range(3.0, 12.0);
                let h = heading + self.rng.range(-1.2, 1.2);
                let q = [prev[0] + len * h.cos(), prev[1] + len * h.sin()];
                let steps = (len / 0.5) as usize;
                let free = (0..=steps).all(|k| {
                    let a = k as f32 / steps.max(1) as f32;
                    let p = [
                        prev[0] + a * (q[0] - prev[0]),
                        prev[1] + a * (q[1] - prev[1]),
                    ];
                    self.obstacles.iter().all(|o| o.dist(p) > 0.35) && norm(p) > 0.8
                });
                if norm(q) <= limit && free {
                    best = Some((q, h));
                    break;
                }
                if best.is_none() && norm(q) <= limit {
                    best = Some((q, h));
                }
            }
            let (q, h) = best.unwrap_or((
                [prev[0] * 0.5, prev[1] * 0.5 + 3.0], // toward the middle
                heading,
            ));
            heading = h;
            pts.push(q);
        }
        pts
    }

    fn person_common(&mut self, name: &str, role: Role) {
        let r = &mut self.rng;
        let betas = [
            (r.normal() * 0.9).clamp(-2.5, 2.5),
            (r.normal() * 0.9).clamp(-2.5, 2.5),
        ];
        let style = r.next_u64() % 1000;
        let albedo = r.range(0.15, 0.8);
        let n = self.roles.len() + 1;
        let _ = write!(
            self.text,
            "\n[[people]]\nname = \"p{n:02}-{name}\"\nbetas = [{}, {}]\nstyle = {style}\nalbedo = {}\n",
            f(betas[0]),
            f(betas[1]),
            f(albedo)
        );
        self.roles.push(role);
    }

    fn carry(&mut self, p_bag: f32, p_box: f32) {
        let u = self.rng.f32();
        if u < p_bag {
            self.text.push_str("carry = \"bag\"\n");
        } else if u < p_bag + p_box {
            self.text.push_str("carry = \"box\"\n");
        }
    }

    fn walker(&mut self, role: Role) {
        let dur = self.opts.duration_s;
        let far = role == Role::Walker && self.rng.f32() < 0.1;
        let (start, limit) = if far {
            let mut p = in_disc(&mut self.rng, FAR_M);
            if norm(p) < self.area {
                let s = self.area / norm(p).max(1e-3);
                p = [p[0] * s, p[1] * s];
            }
            (p, FAR_M)
        } else {
            (self.spot(), self.area * 1.2)
        };
        let path = self.path(start, limit);
        let run = role == Role::Runner;
        let speed = if run {
            self.rng.range(2.4, 3.8)
        } else {
            self.rng.range(0.9, 1.7)
        };
        // Half are there from the first scan; the others walk in later.
        let start_s = if role == Role::Starter || self.rng.f32() < 0.5 {
            0.0
        } else {
            self.rng.range(0.0, dur * 0.6)
        };
        let end = match role {
            Role::Stopper => "stop",
            _ => ["bounce", "bounce", "leave", "stop"][self.rng.below(4)],
        };
        let stand_s = if role == Role::Starter {
            self.rng.range(1.0, (dur * 0.6).max(1.5))
        } else {
            0.0
        };
        self.person_common(role.name(), role);
        let pts: Vec<String> = path.iter().map(|p| xy(*p)).collect();
        let _ = write!(
            self.text,
            "motion = \"{}\"\npath = [{}]\nspeed = {}\nstart_s = {}\nend = \"{end}\"\n",
            if run { "run" } else { "walk" },
            pts.join(", "),
            f(speed),
            f(start_s)
        );
        if stand_s > 0.0 {
            let _ = writeln!(self.text, "stand_s = {}", f(stand_s));
        }
        if !run {
            self.carry(0.12, 0.06);
        }
    }

    fn standing(&mut self, at: [f32; 2], heading: f32) {
        self.person_common(Role::Standing.name(), Role::Standing);
        let _ = write!(
            self.text,
            "motion = \"stand\"\npath = [{}]\nheading_deg = {}\n",
            xy(at),
            f(heading.to_degrees())
        );
        self.carry(0.1, 0.0);
    }

    /// 2-4 people around a spot, facing its middle (at most `left`).
    fn group(&mut self, left: usize) -> usize {
        let n = (2 + self.rng.below(3)).min(left);
        let c = self.spot_beyond(MIN_RANGE_M + 1.0, 1.6);
        let r = self.rng.range(0.55, 1.0);
        let a0 = self.rng.range(0.0, std::f32::consts::TAU);
        for k in 0..n {
            let a = a0 + std::f32::consts::TAU * k as f32 / n as f32 + self.rng.range(-0.3, 0.3);
            let p = [c[0] + r * a.cos(), c[1] + r * a.sin()];
            let heading = (c[1] - p[1]).atan2(c[0] - p[0]);
            self.standing(p, heading);
        }
        n
    }

    fn clip(&mut self) {
        let name = CLIPS[self.rng.below(CLIPS.len())];
        let at = self.spot();
        let heading = self.rng.range(-180.0, 180.0);
        let file = self
            .opts
            .mocap_dir
            .as_ref()
            .map(|d| d.join(name))
            .filter(|p| p.is_file())
            .map(|p| std::fs::canonicalize(&p).unwrap_or(p));
        self.person_common(Role::Clip.name(), Role::Clip);
        match file {
            Some(p) => {
                let _ = write!(
                    self.text,
                    "path = [{}]\nheading_deg = {}\nclip = {}\nend = \"bounce\"\n",
                    xy(at),
                    f(heading),
                    quoted(&p.display().to_string())
                );
            }
            None => {
                let _ = writeln!(
                    self.text,
                    "# no {name} here: standing instead\nmotion = \"stand\"\npath = [{}]\nheading_deg = {}",
                    xy(at),
                    f(heading)
                );
            }
        }
    }

    fn object(&mut self) {
        let kind = self.rng.below(4);
        let at = in_disc(&mut self.rng, self.area);
        let at = if norm(at) < 3.0 {
            let s = 3.0 / norm(at).max(1e-3);
            [at[0] * s, at[1] * s]
        } else {
            at
        };
        let albedo = self.rng.range(0.1, 0.8);
        let r = &mut self.rng;
        let t = &mut self.text;
        let yaw = r.range(-180.0f32, 180.0);
        match kind {
            0 => {
                let len = r.range(3.0, 12.0);
                let (c, s) = (yaw.to_radians().cos(), yaw.to_radians().sin());
                let a = [at[0] - 0.5 * len * c, at[1] - 0.5 * len * s];
                let b = [at[0] + 0.5 * len * c, at[1] + 0.5 * len * s];
                let height = r.range(1.0, 3.0);
                let _ = write!(
                    t,
                    "\n[[objects]]\nkind = \"wall\"\nfrom = {}\nto = {}\nheight = {}\nalbedo = {}\n",
                    xy(a),
                    xy(b),
                    f(height),
                    f(albedo)
                );
                self.obstacles.push(Obstacle { a, b, r: 0.1 });
            }
            1 => {
                let length = r.range(1.2, 2.5);
                let _ = write!(
                    t,
                    "\n[[objects]]\nkind = \"bench\"\nat = {}\nyaw_deg = {}\nlength = {}\nalbedo = {}\n",
                    xy(at),
                    f(yaw),
                    f(length),
                    f(albedo)
                );
                self.obstacles.push(Obstacle {
                    a: at,
                    b: at,
                    r: 0.5 * length,
                });
            }
            2 => {
                let radius = r.range(0.04, 0.2);
                let height = r.range(2.5, 6.0);
                let _ = write!(
                    t,
                    "\n[[objects]]\nkind = \"pole\"\nat = {}\nradius = {}\nheight = {}\nalbedo = {}\n",
                    xy(at),
                    f(radius),
                    f(height),
                    f(albedo)
                );
                self.obstacles.push(Obstacle {
                    a: at,
                    b: at,
                    r: radius,
                });
            }
            _ => {
                let size = [r.range(0.4, 2.0), r.range(0.4, 2.0), r.range(0.4, 1.8)];
                let _ = write!(
                    t,
                    "\n[[objects]]\nkind = \"box\"\ncenter = [{}, {}, {}]\nsize = [{}, {}, {}]\nyaw_deg = {}\nalbedo = {}\n",
                    f(at[0]),
                    f(at[1]),
                    f(0.5 * size[2]),
                    f(size[0]),
                    f(size[1]),
                    f(size[2]),
                    f(yaw),
                    f(albedo)
                );
                self.obstacles.push(Obstacle {
                    a: at,
                    b: at,
                    r: 0.5 * (size[0] * size[0] + size[1] * size[1]).sqrt(),
                });
            }
        }
    }
}

/// The scene of `seed`: the same text for the same seed and options, on any machine.
pub fn random_scene(seed: u64, opts: &RandomSceneOptions) -> RandomScene {
    // Separate streams for the sensor, the objects and the people: a change to how one part
    // draws leaves the others as they were.
    let mut rs = Rng::derive(seed, 0x5e75);
    // OS-1 half the time, OS-0 a third, OS-2 (narrow, for long range) a sixth.
    let line = PROD_LINES[[0, 0, 1, 1, 1, 2][rs.below(6)]];
    let beams = BEAMS[rs.below(BEAMS.len())];
    let mode = MODES[rs.below(MODES.len())];
    // Mostly the default profile.
    let profile = PROFILES[[0, 0, 0, 1, 2, 3, 4][rs.below(7)]];
    let height = rs.range(HEIGHT_M[0], HEIGHT_M[1]);
    let pitch = rs.range(PITCH_DOWN_DEG[0], PITCH_DOWN_DEG[1]);
    let roll = rs.range(-ROLL_DEG, ROLL_DEG);
    let yaw = rs.range(-180.0, 180.0);
    // The values as the file holds them, so that the truth is what is simulated.
    let q = |x: f32| f(x).parse::<f32>().unwrap_or(x);
    let (height, pitch, roll, yaw) = (q(height), q(pitch), q(roll), q(yaw));
    let area = rs.range(AREA_M[0], AREA_M[1]);
    // People out where the beams reach them (the sensor's draws stay as they were).
    let area = area.max(blind_radius_m(line, height, pitch) + VISIBLE_BEYOND_M);
    let ground_albedo = rs.range(0.1, 0.4);
    let prod_line = format!("{line}-{beams}");
    let mut text = String::new();
    let _ = write!(
        text,
        "# livehps simulate --random-scene {seed} (src/sim/random_scene.rs)\nname = \"random-{seed}\"\nseed = {seed}\nduration_s = {}\n\n[sensor]\nprod_line = \"{prod_line}\"\nbeams = {beams}\nmode = \"{mode}\"\nprofile = \"{profile}\"\nposition = [0.0, 0.0, {}]\nyaw_deg = {}\npitch_deg = {}\nroll_deg = {}\n\n[ground]\nalbedo = {}\n",
        f(opts.duration_s),
        f(height),
        f(yaw),
        f(pitch),
        f(roll),
        f(ground_albedo)
    );
    let mut b = Builder {
        rng: Rng::derive(seed, 0x0b1ec7),
        opts,
        area,
        obstacles: Vec::new(),
        text,
        roles: Vec::new(),
    };
    let objects = b.rng.below(MAX_OBJECTS + 1);
    for _ in 0..objects {
        b.object();
    }
    b.rng = Rng::derive(seed, 0x9e091e);
    let people = 1 + b.rng.below(MAX_PEOPLE);
    while b.roles.len() < people {
        let u = b.rng.f32();
        if u < 0.34 {
            b.walker(Role::Walker);
        } else if u < 0.44 {
            b.walker(Role::Runner);
        } else if u < 0.56 {
            b.group(people - b.roles.len());
        } else if u < 0.66 {
            let at = b.spot();
            let h = b.rng.range(-std::f32::consts::PI, std::f32::consts::PI);
            b.standing(at, h);
        } else if u < 0.76 {
            b.walker(Role::Stopper);
        } else if u < 0.88 {
            b.walker(Role::Starter);
        } else {
            b.clip();
        }
    }
    let s2scene = Rigid::from_ypr(
        [0.0, 0.0, height],
        yaw.to_radians(),
        pitch.to_radians(),
        roll.to_radians(),
    );
    let s2w = Rigid::from_ypr(
        [0.0, 0.0, height],
        0.0,
        pitch.to_radians(),
        roll.to_radians(),
    );
    RandomScene {
        seed,
        toml: b.text,
        mount: MountTruth {
            height_m: height,
            pitch_deg: pitch,
            roll_deg: roll,
            yaw_deg: yaw,
            sensor_to_world: s2w.to_matrix4(),
            sensor_to_scene: s2scene.to_matrix4(),
        },
        prod_line,
        beams,
        mode: mode.into(),
        profile: profile.into(),
        roles: b.roles,
        objects,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::scene::{MotionKind, ObjectSpec};

    fn opts() -> RandomSceneOptions {
        RandomSceneOptions {
            duration_s: 6.0,
            mocap_dir: None,
        }
    }

    #[test]
    fn same_seed_same_text_other_seed_other_text() {
        let a = random_scene(7, &opts());
        assert_eq!(a.toml, random_scene(7, &opts()).toml);
        assert_ne!(a.toml, random_scene(8, &opts()).toml);
    }

    #[test]
    fn ranges_hold_over_many_seeds() {
        let mut seen_lines = std::collections::BTreeSet::new();
        let mut seen_modes = std::collections::BTreeSet::new();
        let mut seen_beams = std::collections::BTreeSet::new();
        let mut roles = std::collections::BTreeSet::new();
        let (mut n_min, mut n_max) = (usize::MAX, 0);
        let (mut all_within, mut all_points) = (0, 0);
        for seed in 0..300u64 {
            let s = random_scene(seed, &opts());
            let spec = s
                .spec(Path::new("random.toml"))
                .unwrap_or_else(|e| panic!("seed {seed}: {e}\n{}", s.toml));
            let m = &s.mount;
            assert!((1.0..=6.0).contains(&m.height_m), "seed {seed}: {m:?}");
            assert!((0.0..=20.0).contains(&m.pitch_deg), "seed {seed}: {m:?}");
            assert!(m.roll_deg.abs() <= 5.0, "seed {seed}: {m:?}");
            assert_eq!(spec.sensor.position, [0.0, 0.0, m.height_m]);
            assert_eq!(
                (spec.sensor.pitch_deg, spec.sensor.roll_deg),
                (m.pitch_deg, m.roll_deg)
            );
            // sensor_to_world: t = (0, 0, h); +x of a pitched-down sensor points down.
            assert_eq!(m.sensor_to_world[3], 0.0);
            assert_eq!(m.sensor_to_world[11], m.height_m);
            assert!(m.sensor_to_world[8] <= 1e-6, "{m:?}");
            crate::sim::frame::scene_sensor(&spec).unwrap_or_else(|e| panic!("seed {seed}: {e}"));
            assert!(
                BEAMS.contains(&spec.sensor.beams) && MODES.contains(&spec.sensor.mode.as_str())
            );
            seen_lines.insert(s.prod_line[..4].to_string());
            seen_modes.insert(s.mode.clone());
            seen_beams.insert(s.beams);
            let n = spec.people.len();
            assert!((1..=MAX_PEOPLE).contains(&n), "seed {seed}: {n} people");
            assert_eq!(n, s.roles.len());
            (n_min, n_max) = (n_min.min(n), n_max.max(n));
            assert!(spec.objects.len() <= MAX_OBJECTS);
            let mut within = 0;
            let mut points = 0;
            for (p, role) in spec.people.iter().zip(&s.roles) {
                roles.insert(role.name());
                for q in &p.path {
                    let r = norm(*q);
                    assert!(r <= FAR_M + 1e-3, "seed {seed}: {q:?}");
                    points += 1;
                    if r <= AREA_M[1] * 1.2 {
                        within += 1;
                    }
                }
                assert!(
                    norm(p.path[0]) >= 0.999 * MIN_RANGE_M,
                    "seed {seed}: {:?}",
                    p.path
                );
                if *role == Role::Standing {
                    assert_eq!(p.motion, MotionKind::Stand);
                    assert_eq!(p.start_s, 0.0);
                }
                if *role == Role::Starter {
                    assert!(p.stand_s >= 1.0 && p.start_s == 0.0);
                }
                assert!(p.start_s <= 0.6 * 6.0 + 1e-3);
            }
            (all_within, all_points) = (all_within + within, all_points + points);
            for o in &spec.objects {
                if let ObjectSpec::Wall { height, .. } = o {
                    assert!((1.0..=3.0).contains(height));
                }
            }
        }
        // People mostly within the area: 90 % of all path points over the seeds.
        assert!(
            all_within * 10 >= all_points * 9,
            "{all_within} of {all_points}"
        );
        assert_eq!(seen_lines.len(), 3, "{seen_lines:?}");
        assert_eq!(seen_modes.len(), MODES.len(), "{seen_modes:?}");
        assert_eq!(seen_beams.len(), 4);
        assert_eq!(roles.len(), 6, "{roles:?}");
        assert!(n_min <= 3 && n_max >= 22, "{n_min}..{n_max}");
    }

    #[test]
    fn someone_is_where_the_beams_reach() {
        // A scene whose people all stand where the lowest beam passes over their heads has
        // no ground truth (seed 3 did: an OS-2 5.4 m up, looking level, blind to 17.5 m,
        // everyone within 18 m). The area reaches past the blind radius, so such scenes are
        // rare, and none among the bench's seeds.
        let mut blind_scenes = Vec::new();
        for seed in 1..=300u64 {
            let s = random_scene(seed, &opts());
            let spec = s.spec(Path::new("x.toml")).unwrap();
            let m = &s.mount;
            let blind = blind_radius_m(&s.prod_line[..4], m.height_m, m.pitch_deg);
            let seen = spec
                .people
                .iter()
                .any(|p| p.path.iter().any(|q| norm(*q) > blind + 1.0));
            if !seen {
                blind_scenes.push(seed);
            }
        }
        assert!(
            blind_scenes.iter().all(|&s| s > 30) && blind_scenes.len() <= 3,
            "seeds with nobody beyond the blind radius: {blind_scenes:?}"
        );
    }

    #[test]
    fn clip_people_stand_without_the_clip_folder() {
        // Some seed has a clip person; without clips it stands, and the scene parses.
        let s = (0..200u64)
            .map(|k| random_scene(k, &opts()))
            .find(|s| s.roles.contains(&Role::Clip))
            .expect("a clip person in 200 seeds");
        let spec = s.spec(Path::new("x.toml")).unwrap();
        let i = s.roles.iter().position(|r| *r == Role::Clip).unwrap();
        assert_eq!(spec.people[i].motion, MotionKind::Stand);
        assert!(spec.people[i].clip.is_none());
    }
}
