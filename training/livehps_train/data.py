"""Loader for the simulator's `livehps-seq-v2` dataset and the per-frame preprocessing that the
Rust inference (`inference::fps`) reproduces bit for bit. The exact definition is in
training/README.md ("Preprocessing"); in short, for one frame with n valid points p[0..n):

- n == 0: the 256 points are zeros and `loc` is copied from the nearest non-empty frame of the
  window (earlier first, then later; zeros if the whole window is empty).
- mean: the sum of the n points in stored order, accumulated in float64, divided by n, cast to
  float32; centred q[i] = p[i] - mean, in float32.
- n <= 256: index i -> i mod n (tile in stored order).
- n > 256: farthest point sampling on q: the first index is 0; d[i] = +inf; each next index is
  the argmax of d after d[i] = min(d[i], |q[i] - q[last]|^2) with the squared distance
  evaluated in float32 as (dx*dx + dy*dy) + dz*dz; ties go to the lowest index.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

NUM_FPS = 256
FORMAT = "livehps-seq-v2"
PREPROCESS_VERSION = 2  # part of the cache file name: bump when preprocessing changes


class DatasetError(ValueError):
    pass


def centre(points: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """(P,3) points with n valid -> (centred valid points (n,3) f32, mean (3,) f32)."""
    p = points[:n].astype(np.float32)
    # Sequential float64 sum (cumsum), not numpy's pairwise sum(): the Rust side adds in
    # index order, and the two orders can round differently.
    mean = (np.cumsum(p.astype(np.float64), axis=0)[-1] / n).astype(np.float32)
    return (p - mean).astype(np.float32), mean


def fps_indices(q: np.ndarray, k: int = NUM_FPS) -> np.ndarray:
    """Indices into q (n,3) f32, as defined in the module docstring (tiling when n <= k)."""
    n = len(q)
    if n <= k:
        return np.arange(k) % n
    idx = np.empty(k, dtype=np.int64)
    idx[0] = 0
    d = np.full(n, np.inf, dtype=np.float32)
    for i in range(1, k):
        diff = q - q[idx[i - 1]]
        dd = (diff[:, 0] * diff[:, 0] + diff[:, 1] * diff[:, 1]) + diff[:, 2] * diff[:, 2]
        np.minimum(d, dd, out=d)
        idx[i] = int(np.argmax(d))  # numpy returns the first maximum: lowest index
    return idx


def fps_batch(q: np.ndarray, n: np.ndarray, k: int = NUM_FPS) -> np.ndarray:
    """fps_indices for F frames at once: q (F,P,3) f32 centred (rows >= n[f] ignored), every
    n[f] > k. Elementwise the same float32 operations as fps_indices, so the same indices;
    batching frames only amortises numpy's per-call overhead."""
    F_, P = q.shape[:2]
    idx = np.zeros((F_, k), dtype=np.int64)
    d = np.full((F_, P), np.inf, dtype=np.float32)
    d[np.arange(P)[None, :] >= n[:, None]] = -np.inf  # padding is never the farthest
    rows = np.arange(F_)
    for i in range(1, k):
        diff = q - q[rows, idx[:, i - 1]][:, None, :]
        dd = (diff[..., 0] * diff[..., 0] + diff[..., 1] * diff[..., 1]) + diff[..., 2] * diff[..., 2]
        np.minimum(d, dd, out=d)
        idx[:, i] = np.argmax(d, axis=1)
    return idx


def preprocess_window(points: np.ndarray, num_points: np.ndarray, k: int = NUM_FPS):
    """(T,P,3), (T,) -> centred (T,k,3) f32, loc (T,3) f32, indices (T,k) (-1 for empty
    frames)."""
    T, P = points.shape[:2]
    out = np.zeros((T, k, 3), np.float32)
    loc = np.zeros((T, 3), np.float32)
    idx = np.full((T, k), -1, np.int64)
    num = np.asarray(num_points).astype(np.int64)
    valid = num > 0
    q = np.zeros((T, P, 3), np.float32)
    for t in np.flatnonzero(valid):
        q[t, : num[t]], loc[t] = centre(points[t], int(num[t]))
    small = np.flatnonzero(valid & (num <= k))
    for t in small:
        idx[t] = np.arange(k) % num[t]
    big = np.flatnonzero(num > k)
    if len(big):
        idx[big] = fps_batch(q[big], num[big], k)
    for t in np.flatnonzero(valid):
        out[t] = q[t, idx[t]]
    if valid.any() and not valid.all():
        for t in np.flatnonzero(~valid):
            before = np.flatnonzero(valid[:t])
            src = before[-1] if len(before) else np.flatnonzero(valid)[0]
            loc[t] = loc[src]
    return out, loc, idx


def read_manifest(root: str | Path) -> dict:
    root = Path(root)
    path = root / "manifest.json"
    try:
        m = json.loads(path.read_text())
    except FileNotFoundError:
        raise DatasetError(f"{path}: not found (make one with `livehps simulate --dataset --out {root}`)")
    except json.JSONDecodeError as e:
        raise DatasetError(f"{path}: not JSON ({e})")
    if m.get("format") != FORMAT:
        raise DatasetError(f"{path}: format is {m.get('format')!r}, expected {FORMAT!r}")
    return m


KEYS = ["points", "num_points", "true_points", "nearest_vertex", "pose", "betas", "trans",
        "joints", "subject", "clip", "start_frame", "distance"]


def _prepare_shard(path: Path) -> dict[str, np.ndarray]:
    z = np.load(path)
    missing = [k for k in KEYS if k not in z]
    if missing:
        raise DatasetError(f"{path}: missing arrays {missing}")
    pts, num = z["points"], z["num_points"]
    N, T = num.shape
    P = np.zeros((N, T, NUM_FPS, 3), np.float32)
    V = np.zeros((N, T, NUM_FPS, 3), np.float32)
    L = np.zeros((N, T, 3), np.float32)
    nvx = z["nearest_vertex"]
    for i in range(N):
        P[i], L[i], idx = preprocess_window(pts[i], num[i])
        for t in range(T):
            if idx[t, 0] < 0:
                continue
            # Vertex-tracker input (VAD): the true vertex nearest to each sampled point,
            # centred on its own mean like the points are.
            v = nvx[i, t, idx[t]]
            V[i, t] = v - v.mean(0)
    return {
        "points": P, "loc": L, "vertex_points": V, "num_points": num.astype(np.int32),
        "true_points": z["true_points"].astype(np.int32), "pose": z["pose"].astype(np.float32),
        "betas": z["betas"].astype(np.float32), "trans": z["trans"].astype(np.float32),
        "joints": z["joints"].astype(np.float32), "subject": z["subject"].astype(np.int32),
        "distance": z["distance"].astype(np.float32),
    }


def load_split(root: str | Path, split: str, cache: bool = True, limit: int | None = None) -> dict[str, np.ndarray]:
    """All sequences of `split`, preprocessed. Preprocessing (FPS) is cached per shard in
    ROOT/.fps-cache/ (keyed by the shard's size and mtime) because FPS over every frame
    costs minutes on 2 cores and is deterministic."""
    root = Path(root)
    m = read_manifest(root)
    parts = []
    for sh in m["shards"]:
        if sh["split"] != split:
            continue
        src = root / sh["file"]
        if not src.exists():
            raise DatasetError(f"{src}: listed in manifest.json but missing")
        st = src.stat()
        cpath = root / ".fps-cache" / f"{src.stem}-{st.st_size}-{int(st.st_mtime)}-v{PREPROCESS_VERSION}.npz"
        if cache and cpath.exists():
            parts.append(dict(np.load(cpath)))
        else:
            d = _prepare_shard(src)
            if cache:
                try:
                    cpath.parent.mkdir(exist_ok=True)
                    np.savez(cpath, **d)
                except OSError:
                    pass  # read-only dataset: recompute next time
            parts.append(d)
        if limit and sum(len(p["betas"]) for p in parts) >= limit:
            break
    if not parts:
        raise DatasetError(f"{root}/manifest.json: no shards for split {split!r}")
    out = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    if limit:
        out = {k: v[:limit] for k, v in out.items()}
    out["fps"] = np.float32(m.get("fps", 10.0))
    return out


def raw_split(root: str | Path, split: str, limit: int | None = None):
    """Raw points and counts of `split` in the same order as load_split (for SUCD, which is
    defined on all the input points, not the 256 sampled)."""
    root = Path(root)
    m = read_manifest(root)
    pts, num = [], []
    for sh in m["shards"]:
        if sh["split"] == split:
            z = np.load(root / sh["file"])
            pts.append(z["points"])
            num.append(z["num_points"])
            if limit and sum(len(n) for n in num) >= limit:
                break
    pts, num = np.concatenate(pts), np.concatenate(num)
    return (pts[:limit], num[:limit]) if limit else (pts, num)
