//! A scene in motion: builds the sensor, the static world and the people from a scene spec,
//! and simulates one frame at a time (returns per pixel, with the object each came from, and
//! the truth of every person present).

use super::bvh::Bvh;
use super::caster::{HitBuffer, MeshRef, NONE, RayTable};
use super::geom::{Rigid, V3};
use super::person::{BodyTruth, Person};
use super::rng::Rng;
use super::scene::{ObjectSpec, SceneSpec};
use super::sensor::{FrameReturns, RangeCode, SensorModel};
use super::world::Mesh;
use crate::body::BodyModel;
use crate::ouster::metadata::{SensorInfo, synthetic_sensor};
use crate::ouster::packet::LidarProfile;
use std::path::Path;

/// Object ids: the ground, static objects from 1, people and what they carry.
pub const GROUND: u32 = 0;
pub const PERSON_BASE: u32 = 1000;
pub const CARRIED_BASE: u32 = 2000;
/// A pixel with no return.
pub const NONE_LABEL: u32 = NONE;

/// One person's truth in one frame.
#[derive(Debug, Clone)]
pub struct PersonFrame {
    pub track_id: u32,
    pub name: String,
    /// Pixels whose first return hit this person's body.
    pub num_points: u32,
    /// Those pixels, as `row * W + measurement_id` (the staggered image's index), sorted.
    pub pixels: Vec<u32>,
    pub body: BodyTruth,
}

#[derive(Debug, Clone)]
pub struct FrameTruth {
    pub frame_id: u32,
    pub timestamp_ns: u64,
    pub persons: Vec<PersonFrame>,
}

impl FrameTruth {
    /// One line of truth.jsonl (format in ../shared/design/SYSTEM.md).
    pub fn to_json(&self) -> serde_json::Value {
        let persons: Vec<_> = self
            .persons
            .iter()
            .map(|p| {
                serde_json::json!({
                    "track_id": p.track_id,
                    "name": p.name,
                    "num_points": p.num_points,
                    "pixels": p.pixels,
                    "pose_aa": p.body.pose_aa.iter().flatten().collect::<Vec<_>>(),
                    "betas": p.body.betas,
                    "translation": p.body.trans,
                    "joints": p.body.joints,
                })
            })
            .collect();
        serde_json::json!({ "frame_id": self.frame_id, "timestamp_ns": self.timestamp_ns, "persons": persons })
    }
}

#[derive(Debug, thiserror::Error)]
pub enum SimError {
    #[error("{0}")]
    Scene(#[from] super::scene::SceneError),
    #[error("{0}")]
    Body(#[from] crate::body::BodyModelError),
    #[error("{0}")]
    Sensor(String),
}

/// First frame's timestamp: a plausible sensor clock (PTP time, 2023-11-14).
pub const T0_NS: u64 = 1_700_000_000_000_000_000;

pub struct SceneSim {
    pub info: SensorInfo,
    pub rays: RayTable,
    pub code: RangeCode,
    pub model: SensorModel,
    pub w2s: Rigid,
    pub seed: u64,
    pub frames: usize,
    /// Static objects, one mesh and tree each, so that each is cast only where it can be seen.
    world: Vec<(u32, Mesh, Bvh)>,
    albedo: Vec<f32>,
    ground: Option<(V3, f32, f32)>,
    pub people: Vec<Person>,
    body: BodyModel,
    hits: HitBuffer,
    pub returns: FrameReturns,
}

/// The sensor a scene asks for, as metadata.
pub fn scene_sensor(spec: &SceneSpec) -> Result<SensorInfo, SimError> {
    let s = &spec.sensor;
    let profile = LidarProfile::from_name(&s.profile).ok_or_else(|| {
        SimError::Sensor(format!("`sensor.profile`: unknown profile {:?}", s.profile))
    })?;
    let mut info = synthetic_sensor(&s.prod_line, s.beams, &s.mode, profile)
        .map_err(|e| SimError::Sensor(format!("`sensor.{}`: {}", e.field, e.problem)))?;
    if let Some([a, b]) = s.column_window {
        if a >= info.columns_per_frame || b >= info.columns_per_frame {
            return Err(SimError::Sensor(format!(
                "`sensor.column_window`: [{a}, {b}] outside 0..{}",
                info.columns_per_frame
            )));
        }
        info.column_window = (a, b);
    }
    Ok(info)
}

impl SceneSim {
    /// Builds the simulation; `default_body` is used when the scene names no body model.
    pub fn new(spec: &SceneSpec, default_body: &Path) -> Result<SceneSim, SimError> {
        let info = scene_sensor(spec)?;
        let body = BodyModel::load(spec.body_model.as_deref().unwrap_or(default_body))?;
        let s = &spec.sensor;
        let s2w = Rigid::from_ypr(
            s.position,
            s.yaw_deg.to_radians(),
            s.pitch_deg.to_radians(),
            s.roll_deg.to_radians(),
        );
        let w2s = s2w.inverse();
        let mut world = Vec::new();
        let mut albedo = vec![spec.ground.albedo];
        for (i, o) in spec.objects.iter().enumerate() {
            let id = 1 + i as u32;
            let mut m = Mesh::default();
            m.add_object(o, id);
            m.transform(&w2s);
            let bvh = m.build_bvh();
            world.push((id, m, bvh));
            albedo.push(match *o {
                ObjectSpec::Box { albedo, .. }
                | ObjectSpec::Wall { albedo, .. }
                | ObjectSpec::Pole { albedo, .. }
                | ObjectSpec::Bench { albedo, .. } => albedo,
            });
        }
        // The ground z = 0 in the sensor frame: n . x = d with n = R e_z, d = n . t.
        let ground = spec.ground.enabled.then(|| {
            let n = w2s.rotate([0.0, 0.0, 1.0]);
            (n, super::geom::dot(n, w2s.t), spec.ground.albedo)
        });
        let people = spec
            .people
            .iter()
            .enumerate()
            .map(|(i, p)| {
                Person::new(p, &body, info.fps as f64)
                    .map_err(|e| SimError::Sensor(format!("people[{i}].clip: {e}")))
            })
            .collect::<Result<Vec<_>, _>>()?;
        let n = info.columns_per_frame * info.pixels_per_column;
        let frames = (spec.duration_s * info.fps as f32).round().max(1.0) as usize;
        Ok(SceneSim {
            rays: RayTable::new(&info),
            code: RangeCode::of(info.profile),
            model: s.noise,
            info,
            w2s,
            seed: spec.seed,
            frames,
            world,
            albedo,
            ground,
            people,
            body,
            hits: HitBuffer::new(n),
            returns: FrameReturns::new(n),
        })
    }

    /// The closest hits of the last frame (distances before noise and quantisation).
    pub fn hits(&self) -> &HitBuffer {
        &self.hits
    }

    pub fn body_model(&self) -> &BodyModel {
        &self.body
    }

    /// Simulates frame `k`: fills `self.returns` and returns the truth.
    pub fn step(&mut self, k: usize) -> FrameTruth {
        let fps = self.info.fps.max(1) as f64;
        let t = (k as f64 / fps) as f32;
        self.hits.clear();
        if let Some((n, d, _)) = self.ground {
            self.rays.cast_plane(n, d, GROUND, &mut self.hits);
        }
        for (id, mesh, bvh) in &self.world {
            let m = MeshRef {
                vertices: &mesh.vertices,
                faces: &mesh.faces,
                bvh,
            };
            self.rays.cast_mesh(&m, *id, &mut self.hits);
        }
        let mut persons = Vec::new();
        for (i, p) in self.people.iter_mut().enumerate() {
            let Some(truth) = p.update(&self.body, t, &self.w2s) else {
                continue;
            };
            if let Some(bvh) = &p.bvh {
                let m = MeshRef {
                    vertices: &p.vertices,
                    faces: self.body.faces(),
                    bvh,
                };
                self.rays
                    .cast_mesh(&m, PERSON_BASE + i as u32, &mut self.hits);
            }
            if let Some((mesh, bvh)) = &p.carried {
                let m = MeshRef {
                    vertices: &mesh.vertices,
                    faces: &mesh.faces,
                    bvh,
                };
                self.rays
                    .cast_mesh(&m, CARRIED_BASE + i as u32, &mut self.hits);
            }
            persons.push(PersonFrame {
                track_id: i as u32 + 1,
                name: p.name.clone(),
                num_points: 0,
                pixels: Vec::new(),
                body: truth,
            });
        }
        let mut rng = Rng::derive(self.seed, k as u64);
        let (albedo, people) = (&self.albedo, &self.people);
        let albedo_of = |id: u32| -> f32 {
            if id >= CARRIED_BASE {
                0.3
            } else if id >= PERSON_BASE {
                people
                    .get((id - PERSON_BASE) as usize)
                    .map_or(0.4, |p| p.albedo)
            } else {
                albedo.get(id as usize).copied().unwrap_or(0.4)
            }
        };
        self.returns
            .fill(&self.model, self.code, &self.hits, albedo_of, &mut rng);
        // Only columns inside the window are sent: returns elsewhere do not exist.
        let w = self.info.columns_per_frame;
        for (p, l) in self.returns.label.iter_mut().enumerate() {
            if *l != NONE && !self.info.in_window(p % w) {
                *l = NONE;
            }
        }
        // Person index -> slot in `persons` (absent people have none).
        let mut slot = vec![usize::MAX; self.people.len()];
        for (k, pf) in persons.iter().enumerate() {
            slot[pf.track_id as usize - 1] = k;
        }
        for (px, l) in self.returns.label.iter().enumerate() {
            if (PERSON_BASE..CARRIED_BASE).contains(l)
                && let Some(pf) = slot
                    .get((l - PERSON_BASE) as usize)
                    .and_then(|&k| persons.get_mut(k))
            {
                pf.pixels.push(px as u32);
            }
        }
        for pf in &mut persons {
            pf.num_points = pf.pixels.len() as u32;
        }
        FrameTruth {
            frame_id: k as u32,
            timestamp_ns: T0_NS + (k as f64 * 1e9 / fps) as u64,
            persons,
        }
    }
}
