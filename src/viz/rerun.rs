//! Rerun recordings of what the pipeline sees (`replay --rerun FILE`, `livehps view`): the
//! scan's points by what perception made of them, each person's points, skeleton (and body
//! mesh when asked), id and path, the sensor's mount and the ground, and numbers as time
//! series. The viewer is the PyPI `rerun-sdk` package of the same version as the `rerun`
//! crate (the .rrd format changes with it).
//!
//! Entities (the world frame of docs/frames.md, z up):
//! - `world/scan/{background,ground,foreground}`: the scan's other points, dimmed;
//! - `world/people/<id>/{points,joints,skeleton,head,mesh}`: a confirmed track, cleared when
//!   it is no longer published;
//! - `world/paths/<id>`: the pelvis's path on the ground, kept after the track ends;
//! - `world/sensor`: the sensor-to-world transform of the scan, with its forward axis;
//! - `stats/...`: scalars (people, latency, packet counters).
//!
//! Timelines: `scan` (1, 2, ...) and `sensor_time` (the scan's timestamp, when it has one).

use super::canvas::{Rgb, track_colour};
use super::scene::{PointKind, SceneView};
use crate::body::rotation::Mat3;
use crate::body::{BodyModel, BodyOutput, NUM_JOINTS, SMPL_PARENTS};
use crate::ipc::{Person, TrackPoint};
use rerun::{
    Arrows3D, Clear, LineStrips3D, Mesh3D, Points3D, RecordingStream, Scalars, Transform3D,
    ViewCoordinates,
};
use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

/// Where the recording goes.
pub enum Sink<'a> {
    /// An .rrd file, to open with `rerun FILE`.
    File(&'a Path),
    /// A viewer started here (`rerun` from rerun-sdk on the PATH).
    Spawn,
    /// A running viewer at this gRPC URL (`rerun+http://HOST:9876/proxy`).
    Connect(&'a str),
}

const HEAD: usize = 15;
/// Half the side of the ground grid (metres).
const GROUND_HALF_M: f32 = 15.0;
/// Points of a path kept (at 10 Hz, about 3 minutes).
const PATH_LEN: usize = 2000;

pub struct RerunLog {
    rec: RecordingStream,
    /// Body model and output buffer for meshes (only when asked: a mesh is 13k vertices a
    /// person a scan).
    mesh: Option<(BodyModel, BodyOutput)>,
    shown: BTreeSet<u32>,
    paths: BTreeMap<u32, Vec<[f32; 3]>>,
    ground_logged: bool,
}

fn err(what: &str, e: impl std::fmt::Display) -> String {
    format!("rerun: {what}: {e}")
}

fn dim(c: Rgb) -> [u8; 4] {
    [c[0], c[1], c[2], 255]
}

impl RerunLog {
    /// A recording into `sink`; with `mesh_body`, person meshes from that body model too.
    pub fn new(sink: Sink<'_>, mesh_body: Option<&Path>) -> Result<RerunLog, String> {
        let b = rerun::RecordingStreamBuilder::new("livehps");
        let rec = match sink {
            Sink::File(p) => b
                .save(p)
                .map_err(|e| err(&format!("{}: cannot write", p.display()), e))?,
            Sink::Spawn => b.spawn().map_err(|e| {
                err(
                    "cannot start the viewer (install it with `pip install rerun-sdk==0.36.3`)",
                    e,
                )
            })?,
            Sink::Connect(url) => b
                .connect_grpc_opts(url.to_string())
                .map_err(|e| err(url, e))?,
        };
        let mesh = match mesh_body {
            Some(p) => {
                let m = BodyModel::load(p).map_err(|e| err("body model", e))?;
                let out = m.new_output(true);
                Some((m, out))
            }
            None => None,
        };
        let log = RerunLog {
            rec,
            mesh,
            shown: BTreeSet::new(),
            paths: BTreeMap::new(),
            ground_logged: false,
        };
        log.rec
            .log_static("world", &ViewCoordinates::RIGHT_HAND_Z_UP())
            .map_err(|e| err("world", e))?;
        Ok(log)
    }

    /// Sets the timelines for what is logged next.
    pub fn time(&self, scan: u64, timestamp_ns: u64) {
        self.rec.set_time_sequence("scan", scan as i64);
        if timestamp_ns > 0 {
            self.rec
                .set_timestamp_nanos_since_epoch("sensor_time", timestamp_ns as i64);
        }
    }

    /// One scan of `replay`: its points, persons, sensor and the person count.
    pub fn scene(&mut self, v: &SceneView) -> Result<(), String> {
        self.time(v.scan, v.timestamp_ns);
        for (name, kind, c) in [
            ("background", PointKind::Background, [90, 90, 105]),
            ("ground", PointKind::Ground, [60, 60, 60]),
            ("foreground", PointKind::Foreground, [180, 180, 180]),
        ] {
            let pts = v
                .points
                .iter()
                .zip(&v.kinds)
                .filter(|(_, k)| **k == kind)
                .map(|(p, _)| *p);
            let path = format!("world/scan/{name}");
            let p = Points3D::new(pts).with_colors([dim(c)]).with_radii([0.02]);
            self.rec.log(path.as_str(), &p).map_err(|e| err(&path, e))?;
        }
        let mut by_track: BTreeMap<u32, Vec<[f32; 3]>> = BTreeMap::new();
        for (p, k) in v.points.iter().zip(&v.kinds) {
            if let PointKind::Person(id) = k {
                by_track.entry(*id).or_default().push(*p);
            }
        }
        for (id, pts) in &by_track {
            self.track_points(*id, pts)?;
        }
        self.persons(&v.persons, &v.sensor_to_world)?;
        self.scalar("stats/people", v.persons.len() as f64)
    }

    /// A track's points this scan.
    pub fn track_points(&self, id: u32, pts: &[[f32; 3]]) -> Result<(), String> {
        let path = format!("world/people/{id}/points");
        let p = Points3D::new(pts.iter().copied())
            .with_colors([dim(track_colour(id))])
            .with_radii([0.03]);
        self.rec.log(path.as_str(), &p).map_err(|e| err(&path, e))
    }

    /// The points service's slice (`livehps view`): every track's points.
    pub fn service_points(&self, pts: &[TrackPoint]) -> Result<(), String> {
        let mut by_track: BTreeMap<u32, Vec<[f32; 3]>> = BTreeMap::new();
        for p in pts {
            by_track
                .entry(p.track_id)
                .or_default()
                .push([p.x, p.y, p.z]);
        }
        for (id, pts) in &by_track {
            self.track_points(*id, pts)?;
        }
        Ok(())
    }

    /// The published persons of a scan and the sensor; tracks no longer published are
    /// cleared.
    pub fn persons(
        &mut self,
        persons: &[Person],
        sensor_to_world: &[f32; 16],
    ) -> Result<(), String> {
        let now: BTreeSet<u32> = persons.iter().map(|p| p.track_id).collect();
        for gone in self.shown.difference(&now) {
            let path = format!("world/people/{gone}");
            self.rec
                .log(path.as_str(), &Clear::recursive())
                .map_err(|e| err(&path, e))?;
        }
        self.shown = now;
        for p in persons {
            self.person(p)?;
        }
        let m = sensor_to_world;
        if !self.ground_logged {
            self.ground_grid([m[3], m[7]])?;
        }
        let cols = [[m[0], m[4], m[8]], [m[1], m[5], m[9]], [m[2], m[6], m[10]]];
        let t = Transform3D::from_translation_mat3x3([m[3], m[7], m[11]], cols);
        self.rec
            .log("world/sensor", &t)
            .map_err(|e| err("world/sensor", e))?;
        let fwd =
            Arrows3D::from_vectors([[0.8f32, 0.0, 0.0]]).with_colors([[255u8, 255, 255, 255]]);
        self.rec
            .log("world/sensor/forward", &fwd)
            .map_err(|e| err("world/sensor/forward", e))
    }

    fn person(&mut self, p: &Person) -> Result<(), String> {
        let id = p.track_id;
        let c = dim(track_colour(id));
        let base = format!("world/people/{id}");
        let joints = Points3D::new(p.joints.iter().copied())
            .with_colors([[255u8, 255, 255, 255]])
            .with_radii([0.025]);
        let path = format!("{base}/joints");
        self.rec
            .log(path.as_str(), &joints)
            .map_err(|e| err(&path, e))?;
        let bones = (1..NUM_JOINTS).map(|j| [p.joints[SMPL_PARENTS[j] as usize], p.joints[j]]);
        let sk = LineStrips3D::new(bones).with_colors([c]).with_radii([0.02]);
        let path = format!("{base}/skeleton");
        self.rec
            .log(path.as_str(), &sk)
            .map_err(|e| err(&path, e))?;
        let head = Points3D::new([p.joints[HEAD]])
            .with_colors([c])
            .with_radii([0.05])
            .with_labels([format!("{id}")]);
        let path = format!("{base}/head");
        self.rec
            .log(path.as_str(), &head)
            .map_err(|e| err(&path, e))?;
        if let Some((model, out)) = self.mesh.as_mut() {
            let mut pose: [Mat3; NUM_JOINTS] = [[[0.0; 3]; 3]; NUM_JOINTS];
            for (j, r) in pose.iter_mut().enumerate() {
                for row in 0..3 {
                    r[row].copy_from_slice(&p.rotmats[j][row * 3..row * 3 + 3]);
                }
            }
            model.forward(&pose, &p.betas, p.translation, out);
            let tris = model.faces().iter().map(|f| [f[0], f[1], f[2]]);
            let mesh = Mesh3D::new(out.vertices.iter().copied())
                .with_triangle_indices(tris)
                .with_albedo_factor(c);
            let path = format!("{base}/mesh");
            self.rec
                .log(path.as_str(), &mesh)
                .map_err(|e| err(&path, e))?;
        }
        let trail = self.paths.entry(id).or_default();
        if trail.len() == PATH_LEN {
            trail.remove(0);
        }
        let pelvis = p.joints[0];
        trail.push([pelvis[0], pelvis[1], 0.02]);
        let path = format!("world/paths/{id}");
        let line = LineStrips3D::new([trail.iter().copied()])
            .with_colors([c])
            .with_radii([0.01]);
        self.rec
            .log(path.as_str(), &line)
            .map_err(|e| err(&path, e))
    }

    /// The ground (z = 0 in the world frame): a 1 m grid 30 m across under the sensor,
    /// logged once.
    fn ground_grid(&mut self, c: [f32; 2]) -> Result<(), String> {
        let (c, r) = ([c[0].round(), c[1].round()], GROUND_HALF_M);
        let mut strips = Vec::new();
        for k in -(r as i32)..=r as i32 {
            let k = k as f32;
            strips.push([[c[0] + k, c[1] - r, 0.0], [c[0] + k, c[1] + r, 0.0]]);
            strips.push([[c[0] - r, c[1] + k, 0.0], [c[0] + r, c[1] + k, 0.0]]);
        }
        let grid = LineStrips3D::new(strips)
            .with_colors([[70u8, 70, 80, 255]])
            .with_radii([0.005]);
        self.rec
            .log_static("world/ground", &grid)
            .map_err(|e| err("world/ground", e))?;
        self.ground_logged = true;
        Ok(())
    }

    /// A number on the `stats/...` time series.
    pub fn scalar(&self, path: &str, value: f64) -> Result<(), String> {
        self.rec
            .log(path, &Scalars::new([value]))
            .map_err(|e| err(path, e))
    }

    /// Writes out everything logged so far (files and viewers lag behind otherwise).
    pub fn flush(&self) -> Result<(), String> {
        self.rec.flush_blocking().map_err(|e| err("flush", e))
    }
}
