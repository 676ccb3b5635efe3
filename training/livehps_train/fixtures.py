"""A tiny dataset in the simulator's format (`livehps-seq-v2`, see data.py) made from the body
model alone, so the Python tests need no Rust binary.

People stand on the ground (sensor 1.2 m above it, Z-up sensor frame), face a random heading,
sway their joints sinusoidally and drift slowly. Points are drawn on the mesh faces that face
the sensor (back-face culling; no self-occlusion ray test, which is the simulator's job),
with a count falling with distance like a spinning lidar's, plus 1 cm Gaussian noise.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch

from .smpl import axis_angle_to_matrix, load_body

SENSOR_HEIGHT = 1.2
# SMPL model frame (Y-up, facing +Z) -> sensor frame (Z-up): +90 deg about x.
Y_UP_TO_Z_UP = np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]], dtype=np.float64)


def _rot_z(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def _matrix_to_axis_angle(m: np.ndarray) -> np.ndarray:
    ang = np.arccos(np.clip((np.trace(m) - 1) / 2, -1, 1))
    if ang < 1e-8:
        return np.zeros(3)
    axis = np.array([m[2, 1] - m[1, 2], m[0, 2] - m[2, 0], m[1, 0] - m[0, 1]]) / (2 * np.sin(ang))
    return axis * ang


def _sequence(rng: np.random.Generator, model, T: int, fps: float, max_points: int) -> dict:
    betas = rng.normal(0, 1, 10).clip(-2.5, 2.5)
    t = np.arange(T) / fps
    amp = rng.normal(0, 0.25, (24, 3))
    freq = rng.uniform(0.3, 1.5, (24, 3))
    phase = rng.uniform(0, 2 * np.pi, (24, 3))
    pose = amp[None] * np.sin(2 * np.pi * freq[None] * t[:, None, None] + phase[None])  # (T,24,3)
    heading = rng.uniform(-np.pi, np.pi)
    for k in range(T):
        r0 = _rot_z(heading + 0.3 * np.sin(t[k])) @ Y_UP_TO_Z_UP
        pose[k, 0] = _matrix_to_axis_angle(r0)
    dist = rng.uniform(2.0, 12.0)
    az = rng.uniform(-np.pi, np.pi)
    vel = rng.normal(0, 0.5, 2)
    rest_y = float(model.v_template[:, 1].min())  # feet below the model origin
    trans = np.zeros((T, 3))
    trans[:, 0] = dist * np.cos(az) + vel[0] * t
    trans[:, 1] = dist * np.sin(az) + vel[1] * t
    trans[:, 2] = -SENSOR_HEIGHT - rest_y
    with torch.no_grad():
        out = model(axis_angle_to_matrix(torch.tensor(pose, dtype=torch.float32)),
                    torch.tensor(betas, dtype=torch.float32).expand(T, 10),
                    torch.tensor(trans, dtype=torch.float32))
    verts = out["vertices"].numpy().astype(np.float64)
    faces = model.faces.numpy()
    pts = np.zeros((T, max_points, 3), np.float32)
    nv = np.zeros((T, max_points, 3), np.float32)
    npts = np.zeros(T, np.int32)
    true_n = np.zeros(T, np.int32)
    for k in range(T):
        tri = verts[k][faces]  # (F,3,3)
        n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        c = tri.mean(1)
        area = 0.5 * np.linalg.norm(n, axis=1)
        vis = (n * -c).sum(1) > 0  # faces whose front side looks at the sensor
        r = float(np.linalg.norm(c[vis].mean(0)))
        want = int(np.clip(30000.0 / r**2, 20, 4000))
        true_n[k] = want
        m = min(want, max_points)
        w = area * vis
        f = rng.choice(len(faces), size=m, p=w / w.sum())
        u = rng.uniform(size=(m, 2))
        flip = u.sum(1) > 1
        u[flip] = 1 - u[flip]
        p = tri[f, 0] + u[:, :1] * (tri[f, 1] - tri[f, 0]) + u[:, 1:] * (tri[f, 2] - tri[f, 0])
        p = p + rng.normal(0, 0.01, p.shape)
        # Candidates: vertices of the visible faces (a point lies on one, so its nearest vertex
        # is one of them up to noise); float32 keeps the distance matrix small.
        cand = np.unique(faces[vis])
        cv = torch.from_numpy(verts[k][cand].astype(np.float32))
        near = torch.cdist(torch.from_numpy(p.astype(np.float32)), cv).argmin(1).numpy()
        pts[k, :m] = p
        nv[k, :m] = verts[k][cand[near]]
        npts[k] = m
    return {
        "points": pts, "num_points": npts, "true_points": true_n, "nearest_vertex": nv,
        "pose": pose.astype(np.float32), "betas": betas.astype(np.float32),
        "trans": trans.astype(np.float32), "joints": out["joints"].numpy().astype(np.float32),
        "distance": np.float32(dist),
    }


def write_fixture(out: str | Path, n_per_split: dict[str, int] | None = None, T: int = 16,
                  max_points: int = 512, fps: float = 10.0, seed: int = 0, body_path=None) -> Path:
    """Writes DIR/manifest.json and one shard per split. Subjects 0-3 train, 4 val, 5 test."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    n_per_split = n_per_split or {"train": 8, "val": 2, "test": 2}
    subjects = {"train": [0, 1, 2, 3], "val": [4], "test": [5]}
    model = load_body(body_path)
    rng = np.random.default_rng(seed)
    shards = []
    for split, n in n_per_split.items():
        seqs = [_sequence(rng, model, T, fps, max_points) for _ in range(n)]
        arrays = {k: np.stack([s[k] for s in seqs]) for k in seqs[0]}
        subj = subjects[split]
        arrays["subject"] = np.array([subj[i % len(subj)] for i in range(n)], np.int32)
        arrays["clip"] = np.arange(n, dtype=np.int32)
        arrays["start_frame"] = np.zeros(n, np.int32)
        name = f"{split}-00000.npz"
        np.savez(out / name, **arrays)
        shards.append({"file": name, "split": split, "n": n})
    manifest = {
        "format": "livehps-seq-v2", "seed": seed, "options": {"fixture": True}, "T": T,
        "fps": fps, "max_points": max_points, "clips": [f"fixture_{i}" for i in range(max(n_per_split.values()))],
        "subject_names": [f"s{i}" for i in range(6)], "subjects": subjects,
        "counts": {s: n for s, n in n_per_split.items()}, "shards": shards,
    }
    (out / "manifest.json").write_text(json.dumps(manifest, indent=1))
    return out


def ensure_fixture(out: str | Path, **kw) -> Path:
    """write_fixture unless `out` already holds one (tests share one per pytest session)."""
    out = Path(out)
    if not (out / "manifest.json").exists():
        write_fixture(out, **kw)
    return out
