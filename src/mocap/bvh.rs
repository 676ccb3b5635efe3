//! BVH motion files: the hierarchy (joints, offsets, channels, end sites) and the motion
//! table, and forward kinematics in the file's own frame and units.

use std::path::{Path, PathBuf};

/// One channel of a joint.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Channel {
    Xposition,
    Yposition,
    Zposition,
    Xrotation,
    Yrotation,
    Zrotation,
}

impl Channel {
    fn parse(s: &str) -> Option<Channel> {
        Some(match s.to_ascii_lowercase().as_str() {
            "xposition" => Channel::Xposition,
            "yposition" => Channel::Yposition,
            "zposition" => Channel::Zposition,
            "xrotation" => Channel::Xrotation,
            "yrotation" => Channel::Yrotation,
            "zrotation" => Channel::Zrotation,
            _ => return None,
        })
    }
}

#[derive(Debug, Clone)]
pub struct BvhJoint {
    pub name: String,
    pub parent: Option<usize>,
    pub offset: [f64; 3],
    pub channels: Vec<Channel>,
    /// Index of this joint's first channel in a frame's row.
    pub first_channel: usize,
    /// The End Site offset, if the joint has one.
    pub end_site: Option<[f64; 3]>,
}

/// A parsed BVH file.
#[derive(Debug, Clone)]
pub struct Bvh {
    pub path: PathBuf,
    /// Joints in file order; parents come before children.
    pub joints: Vec<BvhJoint>,
    pub frame_time: f64,
    pub num_channels: usize,
    /// `frames x num_channels`, row-major.
    pub motion: Vec<f32>,
}

/// A BVH file that could not be parsed: the file, the line, and what was wrong.
#[derive(Debug, thiserror::Error)]
#[error("{}{}: {msg}", path.display(), line.map(|l| format!(":{l}")).unwrap_or_default())]
pub struct BvhError {
    pub path: PathBuf,
    pub line: Option<usize>,
    pub msg: String,
}

type Mat3d = [[f64; 3]; 3];

fn mul(a: &Mat3d, b: &Mat3d) -> Mat3d {
    std::array::from_fn(|r| {
        std::array::from_fn(|c| a[r][0] * b[0][c] + a[r][1] * b[1][c] + a[r][2] * b[2][c])
    })
}

fn apply(m: &Mat3d, v: [f64; 3]) -> [f64; 3] {
    std::array::from_fn(|r| m[r][0] * v[0] + m[r][1] * v[1] + m[r][2] * v[2])
}

fn axis_rot(ch: Channel, deg: f64) -> Mat3d {
    let (s, c) = deg.to_radians().sin_cos();
    match ch {
        Channel::Xrotation => [[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]],
        Channel::Yrotation => [[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]],
        _ => [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]],
    }
}

/// Angle between two rotations, radians.
fn angle(a: &Mat3d, b: &Mat3d) -> f64 {
    let tr: f64 = (0..3)
        .map(|r| (0..3).map(|c| a[r][c] * b[r][c]).sum::<f64>())
        .sum();
    ((tr - 1.0) * 0.5).clamp(-1.0, 1.0).acos()
}

const I3: Mat3d = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];

/// Global joint positions and rotations of one frame, in the file's units and axes.
#[derive(Debug, Clone, Default)]
pub struct BvhPose {
    pub positions: Vec<[f64; 3]>,
    pub rotations: Vec<Mat3d>,
}

/// Tokens with their line numbers.
struct Lexer<'a> {
    toks: Vec<(usize, &'a str)>,
    pos: usize,
}

impl<'a> Lexer<'a> {
    fn peek(&self) -> Option<&'a str> {
        self.toks.get(self.pos).map(|t| t.1)
    }
    fn line(&self) -> usize {
        self.toks
            .get(self.pos)
            .or(self.toks.last())
            .map(|t| t.0)
            .unwrap_or(1)
    }
    fn next(&mut self) -> Option<&'a str> {
        let t = self.peek();
        self.pos += 1;
        t
    }
}

impl Bvh {
    pub fn load(path: impl AsRef<Path>) -> Result<Bvh, BvhError> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|e| BvhError {
            path: path.into(),
            line: None,
            msg: format!("cannot read: {e}"),
        })?;
        Bvh::parse(&text, path)
    }

    /// Parses BVH text; `path` only names the source in errors.
    pub fn parse(text: &str, path: &Path) -> Result<Bvh, BvhError> {
        let err = |line: usize, msg: String| BvhError {
            path: path.into(),
            line: Some(line),
            msg,
        };
        let motion_at = text
            .find("MOTION")
            .ok_or_else(|| err(1, "no MOTION section".into()))?;
        let (head, motion_txt) = text.split_at(motion_at);
        let toks: Vec<(usize, &str)> = head
            .lines()
            .enumerate()
            .flat_map(|(i, l)| l.split_whitespace().map(move |t| (i + 1, t)))
            .collect();
        let mut lx = Lexer { toks, pos: 0 };
        if lx.next() != Some("HIERARCHY") {
            return Err(err(lx.line(), "file does not start with HIERARCHY".into()));
        }
        let mut joints: Vec<BvhJoint> = Vec::new();
        // Names seen, for the duplicate check (a scan of `joints` made big files quadratic).
        let mut names = std::collections::HashSet::new();
        let mut stack: Vec<usize> = Vec::new();
        let mut num_channels = 0;
        let number = |lx: &mut Lexer, what: &str| -> Result<f64, BvhError> {
            let line = lx.line();
            let t = lx
                .next()
                .ok_or_else(|| err(line, format!("file ends inside {what}")))?;
            t.parse::<f64>()
                .map_err(|_| err(line, format!("{what}: `{t}` is not a number")))
        };
        while let Some(t) = lx.peek() {
            let line = lx.line();
            match t {
                "ROOT" | "JOINT" => {
                    lx.next();
                    if t == "ROOT" && !joints.is_empty() {
                        return Err(err(line, "only one ROOT is supported".into()));
                    }
                    if t == "JOINT" && stack.is_empty() {
                        return Err(err(line, "JOINT outside of a parent's braces".into()));
                    }
                    let name = lx
                        .next()
                        .ok_or_else(|| err(line, "joint without a name".into()))?
                        .to_string();
                    if lx.next() != Some("{") {
                        return Err(err(line, format!("expected `{{` after joint {name}")));
                    }
                    if lx.next() != Some("OFFSET") {
                        return Err(err(lx.line(), format!("joint {name}: expected OFFSET")));
                    }
                    let offset = [
                        number(&mut lx, "OFFSET")?,
                        number(&mut lx, "OFFSET")?,
                        number(&mut lx, "OFFSET")?,
                    ];
                    let cl = lx.line();
                    if lx.next() != Some("CHANNELS") {
                        return Err(err(cl, format!("joint {name}: expected CHANNELS")));
                    }
                    let n = number(&mut lx, "CHANNELS")?;
                    if !(0.0..=6.0).contains(&n) || n.fract() != 0.0 {
                        return Err(err(
                            cl,
                            format!("joint {name}: {n} channels (0 to 6 allowed)"),
                        ));
                    }
                    let mut channels = Vec::new();
                    for _ in 0..n as usize {
                        let c = lx.next().unwrap_or("");
                        channels.push(Channel::parse(c).ok_or_else(|| {
                            err(cl, format!("joint {name}: unknown channel `{c}`"))
                        })?);
                    }
                    if !names.insert(name.clone()) {
                        return Err(err(line, format!("joint name {name} appears twice")));
                    }
                    joints.push(BvhJoint {
                        name,
                        parent: stack.last().copied(),
                        offset,
                        first_channel: num_channels,
                        channels,
                        end_site: None,
                    });
                    num_channels += n as usize;
                    stack.push(joints.len() - 1);
                }
                "End" => {
                    lx.next();
                    let parent = *stack
                        .last()
                        .ok_or_else(|| err(line, "End Site outside a joint".into()))?;
                    if lx.next() != Some("Site")
                        || lx.next() != Some("{")
                        || lx.next() != Some("OFFSET")
                    {
                        return Err(err(line, "expected `End Site { OFFSET x y z }`".into()));
                    }
                    let o = [
                        number(&mut lx, "OFFSET")?,
                        number(&mut lx, "OFFSET")?,
                        number(&mut lx, "OFFSET")?,
                    ];
                    if lx.next() != Some("}") {
                        return Err(err(lx.line(), "expected `}` closing End Site".into()));
                    }
                    joints[parent].end_site = Some(o);
                }
                "}" => {
                    lx.next();
                    if stack.pop().is_none() {
                        return Err(err(line, "unbalanced `}`".into()));
                    }
                }
                other => return Err(err(line, format!("unexpected `{other}` in HIERARCHY"))),
            }
        }
        if joints.is_empty() {
            return Err(err(lx.line(), "no ROOT joint".into()));
        }
        if !stack.is_empty() {
            return Err(err(lx.line(), "HIERARCHY ends with unclosed `{`".into()));
        }

        // MOTION: "Frames: N", "Frame Time: t", then N rows of num_channels numbers.
        let first_line = head.lines().count() + 1;
        let mut lines = motion_txt
            .lines()
            .enumerate()
            .map(|(i, l)| (i + first_line, l));
        lines.next();
        let mut header = |key: &str| -> Result<f64, BvhError> {
            let (ln, l) = lines
                .next()
                .ok_or_else(|| err(first_line, format!("MOTION without `{key}`")))?;
            let v = l
                .trim()
                .strip_prefix(key)
                .ok_or_else(|| err(ln, format!("expected `{key}`")))?
                .trim();
            v.parse::<f64>()
                .map_err(|_| err(ln, format!("{key} `{v}` is not a number")))
        };
        let frames = header("Frames:")?;
        let frame_time = header("Frame Time:")?;
        if frames < 0.0 || frames.fract() != 0.0 {
            return Err(err(
                first_line + 1,
                format!("Frames: {frames} is not a count"),
            ));
        }
        if !(frame_time > 0.0 && frame_time.is_finite()) {
            return Err(err(
                first_line + 2,
                format!("Frame Time {frame_time} must be positive"),
            ));
        }
        let frames = frames as usize;
        // The header's count is only a claim: every value takes at least two bytes of text
        // ("0 "), so the text bounds what can be reserved (a short file claiming a million
        // frames of a huge hierarchy must be an error, not an allocation of hundreds of GB).
        let mut motion = Vec::with_capacity(
            frames
                .saturating_mul(num_channels)
                .min(motion_txt.len() / 2 + 1),
        );
        let mut rows = 0;
        for (ln, l) in lines {
            if l.trim().is_empty() {
                continue;
            }
            let before = motion.len();
            for t in l.split_whitespace() {
                let v: f32 = t
                    .parse()
                    .map_err(|_| err(ln, format!("`{t}` is not a number")))?;
                if !v.is_finite() {
                    return Err(err(ln, format!("`{t}` is not finite")));
                }
                motion.push(v);
            }
            let got = motion.len() - before;
            if got != num_channels {
                return Err(err(
                    ln,
                    format!(
                        "frame {rows} has {got} values, the hierarchy has {num_channels} channels"
                    ),
                ));
            }
            rows += 1;
        }
        if rows != frames {
            return Err(err(
                first_line + 1,
                format!("Frames: {frames}, but the file holds {rows} frames"),
            ));
        }
        Ok(Bvh {
            path: path.into(),
            joints,
            frame_time,
            num_channels,
            motion,
        })
    }

    pub fn num_frames(&self) -> usize {
        self.motion
            .len()
            .checked_div(self.num_channels)
            .unwrap_or(0)
    }

    pub fn joint(&self, name: &str) -> Option<usize> {
        self.joints.iter().position(|j| j.name == name)
    }

    /// Forward kinematics of frame `f`: global positions and rotations. Rotation channels
    /// compose in the order listed (`Zrotation Yrotation Xrotation` is `Rz Ry Rx`). The
    /// root's position channels are taken as absolute (both the CMU conversion, whose ROOT
    /// OFFSET is zero, and ACCAD, whose ROOT OFFSET repeats frame 0, mean it so); a root
    /// without position channels sits at its OFFSET. `frame = None` is the rest pose (all
    /// channels zero).
    pub fn pose(&self, frame: Option<usize>, out: &mut BvhPose) {
        out.positions.resize(self.joints.len(), [0.0; 3]);
        out.rotations.resize(self.joints.len(), I3);
        let row = frame.map(|f| &self.motion[f * self.num_channels..(f + 1) * self.num_channels]);
        for (i, j) in self.joints.iter().enumerate() {
            let mut local = I3;
            let mut pos = j.offset;
            let mut has_pos = false;
            for (k, &ch) in j.channels.iter().enumerate() {
                let v = row.map_or(0.0, |r| r[j.first_channel + k] as f64);
                match ch {
                    Channel::Xposition | Channel::Yposition | Channel::Zposition => {
                        if !has_pos && j.parent.is_none() {
                            pos = [0.0; 3];
                        }
                        has_pos = true;
                        let axis = match ch {
                            Channel::Xposition => 0,
                            Channel::Yposition => 1,
                            _ => 2,
                        };
                        // Rest pose of a root with position channels: its OFFSET.
                        pos[axis] += if row.is_some() || j.parent.is_some() {
                            v
                        } else {
                            j.offset[axis]
                        };
                    }
                    _ => local = mul(&local, &axis_rot(ch, v)),
                }
            }
            match j.parent {
                None => {
                    out.positions[i] = pos;
                    out.rotations[i] = local;
                }
                Some(p) => {
                    let off = apply(&out.rotations[p], pos);
                    let pp = out.positions[p];
                    out.positions[i] = [pp[0] + off[0], pp[1] + off[1], pp[2] + off[2]];
                    out.rotations[i] = mul(&out.rotations[p], &local);
                }
            }
        }
    }

    /// Whether frame `f` has no root data: every root channel exactly 0 (a real capture never
    /// gives exactly 0 for all six; some CMU clips start with such frames).
    pub fn blank_root(&self, f: usize) -> bool {
        let j = &self.joints[0];
        let row = &self.motion[f * self.num_channels..(f + 1) * self.num_channels];
        !j.channels.is_empty() && (0..j.channels.len()).all(|k| row[j.first_channel + k] == 0.0)
    }

    /// The frames from `start` on without the leading and trailing blank ones
    /// ([`Bvh::blank_root`]); blank frames in between are filled with the frame before.
    /// Returns the first and one-past-last frame kept (equal if none is left).
    pub fn trim_blank(&mut self, start: usize) -> (usize, usize) {
        let n = self.num_frames();
        let mut first = start.min(n);
        while first < n && self.blank_root(first) {
            first += 1;
        }
        let mut end = n;
        while end > first && self.blank_root(end - 1) {
            end -= 1;
        }
        let c = self.num_channels;
        for f in first + 1..end {
            if self.blank_root(f) {
                self.motion.copy_within((f - 1) * c..f * c, f * c);
            }
        }
        (first, end)
    }

    /// Repairs capture glitches from frame `start` on: a joint whose local rotation jumps
    /// away from its last good value faster than `max_deg_per_s` and comes back to within
    /// one such step of it within `max_run_s` is held at the last good value for those
    /// frames. (CMU clips have such one-frame flips of a whole leg.) Returns how many
    /// joint-frames were changed.
    pub fn repair_glitches(&mut self, start: usize, max_deg_per_s: f64, max_run_s: f64) -> usize {
        let n = self.num_frames();
        let thr = (max_deg_per_s * self.frame_time).to_radians();
        let max_run = ((max_run_s / self.frame_time).round() as usize).max(1);
        let mut fixed = 0;
        for j in 0..self.joints.len() {
            let rot_ch: Vec<(usize, Channel)> = self.joints[j]
                .channels
                .iter()
                .enumerate()
                .filter(|(_, c)| {
                    matches!(
                        c,
                        Channel::Xrotation | Channel::Yrotation | Channel::Zrotation
                    )
                })
                .map(|(k, c)| (self.joints[j].first_channel + k, *c))
                .collect();
            if rot_ch.is_empty() {
                continue;
            }
            let local = |motion: &[f32], f: usize| {
                rot_ch.iter().fold(I3, |m, &(i, c)| {
                    mul(&m, &axis_rot(c, motion[f * self.num_channels + i] as f64))
                })
            };
            let mut good = start;
            let mut f = start + 1;
            while f < n {
                let g = local(&self.motion, good);
                if angle(&g, &local(&self.motion, f)) <= thr {
                    good = f;
                    f += 1;
                    continue;
                }
                // A jump: does the joint come back within max_run frames?
                let back = (f + 1..n.min(f + 1 + max_run))
                    .find(|&k| angle(&g, &local(&self.motion, k)) <= thr);
                match back {
                    Some(k) => {
                        for bad in f..k {
                            for &(i, _) in &rot_ch {
                                self.motion[bad * self.num_channels + i] =
                                    self.motion[good * self.num_channels + i];
                            }
                            fixed += 1;
                        }
                        good = k;
                        f = k + 1;
                    }
                    // A lasting change (real motion, or a wrap we cannot tell apart): keep it.
                    None => {
                        good = f;
                        f += 1;
                    }
                }
            }
        }
        fixed
    }

    /// Global position of joint `j`'s End Site in `pose` (the joint itself if it has none).
    pub fn end_site(&self, j: usize, pose: &BvhPose) -> [f64; 3] {
        let o = self.joints[j].end_site.unwrap_or([0.0; 3]);
        let off = apply(&pose.rotations[j], o);
        let p = pose.positions[j];
        [p[0] + off[0], p[1] + off[1], p[2] + off[2]]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Found while fuzzing (fuzz/corpus/bvh/crash-huge-frames-claim): a 190 KB file whose
    /// header claims 2^20 frames of a 9000-channel hierarchy reserved 36 GB for the motion
    /// and aborted the process; now it is the error its first frame earns.
    #[test]
    fn a_frame_count_the_text_cannot_hold_is_an_error_not_an_allocation() {
        let mut t = String::from("HIERARCHY\nROOT J0\n{\nOFFSET 0 0 0\n");
        let six = "CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\n";
        t.push_str(six);
        for i in 1..1500 {
            t.push_str(&format!(
                "JOINT J{i}\n{{\nOFFSET 0 1 0\n{six}End Site\n{{\nOFFSET 0 1 0\n}}\n}}\n"
            ));
        }
        t.push_str("}\nMOTION\nFrames: 1048576\nFrame Time: 0.01\n0 0 0 0 0 0\n");
        let e = Bvh::parse(&t, Path::new("huge.bvh"))
            .err()
            .map(|e| e.to_string());
        let e = e.unwrap_or_default();
        assert!(e.contains("has 6 values"), "{e}");
    }

    /// Joint names were checked for duplicates by scanning every joint before: quadratic, so a
    /// large hierarchy stalled the parse (seen as slow inputs while fuzzing). Now a set.
    #[test]
    fn a_large_hierarchy_parses_and_duplicate_names_are_still_errors() {
        let six = "CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\n";
        let hierarchy = |n: usize, dup: bool| {
            let mut t = format!("HIERARCHY\nROOT J0\n{{\nOFFSET 0 0 0\n{six}");
            for i in 1..n {
                let name = if dup && i == n - 1 { 1 } else { i };
                t.push_str(&format!(
                    "JOINT J{name}\n{{\nOFFSET 0 1 0\nCHANNELS 0\nEnd Site\n{{\nOFFSET 0 1 0\n}}\n}}\n"
                ));
            }
            t + "}\nMOTION\nFrames: 1\nFrame Time: 0.01\n0 0 0 0 0 0\n"
        };
        let b = Bvh::parse(&hierarchy(60_000, false), Path::new("big.bvh")).unwrap();
        assert_eq!(b.joints.len(), 60_000);
        let e = Bvh::parse(&hierarchy(60_000, true), Path::new("big.bvh")).unwrap_err();
        assert!(e.to_string().contains("J1 appears twice"), "{e}");
    }

    const TINY: &str = "HIERARCHY\nROOT Hips\n{\n OFFSET 0 0 0\n CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation\n JOINT Leg\n {\n  OFFSET 0 -10 0\n  CHANNELS 3 Zrotation Yrotation Xrotation\n  End Site\n  {\n   OFFSET 0 -5 0\n  }\n }\n}\nMOTION\nFrames: 2\nFrame Time: 0.5\n1 2 3 0 0 0 0 0 0\n0 0 0 90 0 0 0 0 90\n";

    #[test]
    fn parses_and_poses_a_tiny_file() {
        let b = Bvh::parse(TINY, Path::new("tiny.bvh")).unwrap();
        assert_eq!(b.joints.len(), 2);
        assert_eq!(b.num_frames(), 2);
        assert_eq!(b.joints[1].parent, Some(0));
        let mut p = BvhPose::default();
        b.pose(Some(0), &mut p);
        assert_eq!(p.positions[1], [1.0, -8.0, 3.0]);
        b.pose(Some(1), &mut p);
        // Hips Rz(90) takes the leg's (0,-10,0) to (10,0,0).
        assert!((p.positions[1][0] - 10.0).abs() < 1e-9 && p.positions[1][1].abs() < 1e-9);
        // Leg Rx(90) after Hips Rz(90): end (0,-5,0) -> Rx -> (0,0,-5) -> Rz -> (0,0,-5).
        let e = b.end_site(1, &p);
        assert!(
            (e[0] - 10.0).abs() < 1e-9 && (e[2] + 5.0).abs() < 1e-9,
            "{e:?}"
        );
    }

    #[test]
    fn one_frame_flips_are_repaired_and_real_turns_kept() {
        // 10 frames at 0.1 s; the leg's X rotation: a slow ramp, a 170-degree one-frame
        // glitch at frame 4, then a lasting 120-degree turn at frame 7.
        let xs = [0.0, 1.0, 2.0, 3.0, 170.0, 5.0, 6.0, 126.0, 127.0, 128.0];
        let rows: String = xs
            .iter()
            .map(|x| format!("0 0 0 0 0 0 0 0 {x}\n"))
            .collect();
        let text = TINY
            .replace("Frames: 2", "Frames: 10")
            .replace("Frame Time: 0.5", "Frame Time: 0.1");
        let text = format!("{}{rows}", &text[..text.find("1 2 3").unwrap()]);
        let mut b = Bvh::parse(&text, Path::new("t.bvh")).unwrap();
        // 300 deg/s allows 30 degrees per frame.
        assert_eq!(b.repair_glitches(0, 300.0, 0.3), 1);
        let x: Vec<f32> = (0..10).map(|f| b.motion[f * 9 + 8]).collect();
        assert_eq!(x, [0.0, 1.0, 2.0, 3.0, 3.0, 5.0, 6.0, 126.0, 127.0, 128.0]);
    }

    #[test]
    fn malformed_files_name_file_line_and_problem() {
        let cases = [
            (TINY.replace("MOTION", "MOTON"), "no MOTION section"),
            (TINY.replace("Frames: 2", "Frames: 3"), "holds 2 frames"),
            (
                TINY.replace("0 0 0 90 0 0 0 0 90", "0 0 0 90 0 0 0 0"),
                "has 8 values",
            ),
            (
                TINY.replace("OFFSET 0 -10 0", "OFFSET 0 x 0"),
                "`x` is not a number",
            ),
            (
                TINY.replace(
                    "Zrotation Yrotation Xrotation\n  End",
                    "Zrotation Yrotation Wrotation\n  End",
                ),
                "unknown channel",
            ),
            (TINY.replace(" }\n}\nMOTION", " }\nMOTION"), "unclosed"),
            (TINY.replace("1 2 3", "1 nan 3"), "not finite"),
        ];
        for (text, want) in cases {
            let e = Bvh::parse(&text, Path::new("bad.bvh"))
                .unwrap_err()
                .to_string();
            assert!(
                e.starts_with("bad.bvh:") && e.contains(want),
                "{e} (wanted {want})"
            );
        }
        let e = Bvh::load("/nonexistent/x.bvh").unwrap_err().to_string();
        assert!(
            e.contains("/nonexistent/x.bvh") && e.contains("cannot read"),
            "{e}"
        );
    }
}
