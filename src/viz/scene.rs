//! What one scan looked like to the pipeline, for the viewers: its points sorted by what
//! perception made of them, and the persons it published. Both the pictures (`pictures`) and
//! the Rerun log (`rerun`) draw from this, so they show the same thing.

use crate::ipc::{HumanFrame, Person};
use crate::perception::Perception;

/// What perception made of a point.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PointKind {
    /// Learnt background (walls, poles, parked objects).
    Background,
    /// Ground (removed before clustering).
    Ground,
    /// Foreground that is not a tracked person this scan (a cluster that failed the person
    /// test, a track not yet confirmed).
    Foreground,
    /// One of a confirmed track's points.
    Person(u32),
}

pub struct SceneView {
    /// Scans seen so far, this one included (1 for the first).
    pub scan: u64,
    pub frame_id: u64,
    pub timestamp_ns: u64,
    /// Points in the frame the persons are in (the world frame once the mount is known).
    pub points: Vec<[f32; 3]>,
    pub kinds: Vec<PointKind>,
    pub persons: Vec<Person>,
    pub sensor_to_world: [f32; 16],
    /// Background and ground pixels kept: every `stride`-th, so that a 128 x 2048 scan does
    /// not make a viewer's file grow by 3 MB a scan. Person and foreground points are all kept.
    pub stride: usize,
    /// Per image pixel: the track id it belongs to, or u32::MAX (reused scan to scan).
    person_px: Vec<u32>,
}

impl Default for SceneView {
    fn default() -> SceneView {
        SceneView::new()
    }
}

impl SceneView {
    pub fn new() -> SceneView {
        SceneView {
            scan: 0,
            frame_id: 0,
            timestamp_ns: 0,
            points: Vec::new(),
            kinds: Vec::new(),
            persons: Vec::new(),
            sensor_to_world: crate::ipc::types::IDENTITY4,
            stride: 1,
            person_px: Vec::new(),
        }
    }

    /// Takes this scan's state from the perception stage and the frame the pipeline made of
    /// it (call right after `Pipeline::process`). `max_background`: about how many
    /// background and ground points to keep.
    pub fn capture(&mut self, perception: &Perception, frame: &HumanFrame, max_background: usize) {
        let geom = perception.geometry();
        let n = geom.points.len();
        self.scan += 1;
        self.frame_id = frame.frame_id;
        self.timestamp_ns = frame.timestamp_ns;
        self.sensor_to_world = frame.sensor_to_world;
        self.persons.clear();
        self.persons.extend_from_slice(frame.persons());
        self.points.clear();
        self.kinds.clear();
        // Person pixels first (marked), then everything else with a return.
        let person = &mut self.person_px;
        person.clear();
        person.resize(n, u32::MAX);
        for t in perception.people() {
            for &i in perception.image_pixels(t) {
                if let Some(p) = person.get_mut(i as usize) {
                    *p = t.id;
                }
            }
        }
        let returns = geom.range.iter().filter(|&&r| r > 0.0).count();
        self.stride = returns.div_ceil(max_background.max(1)).max(1);
        let (fg, ground) = (perception.foreground(), perception.ground());
        for i in 0..n {
            if geom.range[i] <= 0.0 {
                continue;
            }
            let kind = if person[i] != u32::MAX {
                PointKind::Person(person[i])
            } else if fg.get(i).copied().unwrap_or(false) {
                PointKind::Foreground
            } else if i % self.stride != 0 {
                continue;
            } else if ground.get(i).copied().unwrap_or(false) {
                PointKind::Ground
            } else {
                PointKind::Background
            };
            self.points.push(geom.points[i]);
            self.kinds.push(kind);
        }
    }

    /// The sensor's position in the points' frame.
    pub fn sensor_position(&self) -> [f32; 3] {
        let m = &self.sensor_to_world;
        [m[3], m[7], m[11]]
    }

    /// The sensor's forward axis (its +x) in the points' frame.
    pub fn sensor_forward(&self) -> [f32; 3] {
        let m = &self.sensor_to_world;
        [m[0], m[4], m[8]]
    }
}
