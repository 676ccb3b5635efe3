"""Windows of T frames from a preprocessed split (data.load_split), as torch batches, and the
training-time augmentation that is exact on preprocessed data (a heading rotation about the
sensor's vertical axis; distance, shape, occlusion and noise come from the simulator)."""

from __future__ import annotations

import math

import numpy as np
import torch

from .smpl import BodyModel, axis_angle_to_matrix, matrix_to_sixd, sixd_to_matrix

WINDOW_KEYS = ["points", "loc", "vertex_points", "num_points", "true_points", "pose", "trans", "joints"]


class Windows:
    def __init__(self, split: dict[str, np.ndarray], T: int):
        self.d = split
        self.T = T
        self.seq_len = split["points"].shape[1]
        if self.seq_len < T:
            raise ValueError(f"sequences have {self.seq_len} frames, the model needs windows of {T}")
        # Sequences without a single point carry no input to learn from or score (the daemon
        # never runs the model on an empty track); they are skipped everywhere, counted here.
        self.keep = np.flatnonzero((split["num_points"] > 0).any(axis=1))
        self.skipped = len(split["betas"]) - len(self.keep)
        self.n = len(self.keep)

    def _gather(self, seq: np.ndarray, start: np.ndarray, T: int, stride: np.ndarray | int = 1) -> dict[str, torch.Tensor]:
        frames = start[:, None] + np.asarray(stride).reshape(-1, 1) * np.arange(T)[None]
        b = {k: torch.from_numpy(np.ascontiguousarray(self.d[k][seq[:, None], frames])) for k in WINDOW_KEYS}
        b["betas"] = torch.from_numpy(self.d["betas"][seq])
        b["rotmats"] = axis_angle_to_matrix(b["pose"])
        b["seq"] = torch.from_numpy(seq)
        return b

    def random_batch(self, rng: np.random.Generator, batch: int, strides: tuple[int, ...] = (1,)) -> dict[str, torch.Tensor]:
        """Random windows at a random offset; with several `strides`, each window takes every
        s-th frame for an s drawn from those that fit (20 Hz sequences give 20 and 10 Hz
        windows: the daemon runs at either rate)."""
        seq = self.keep[rng.integers(0, self.n, batch)]
        fit = [s for s in strides if (self.T - 1) * s + 1 <= self.seq_len] or [1]
        stride = np.asarray(fit)[rng.integers(0, len(fit), batch)] if len(fit) > 1 else np.ones(batch, np.int64)
        span = (self.T - 1) * stride + 1
        start = (rng.random(batch) * (self.seq_len - span + 1)).astype(np.int64)
        return self._gather(seq, start, self.T, stride)

    def epoch_batches(self, rng: np.random.Generator, batch: int):
        """Every sequence once per epoch, in a seeded random order, at a random offset."""
        order = self.keep[rng.permutation(self.n)]
        for s in range(0, self.n - batch + 1 if self.n >= batch else 1, batch):
            seq = order[s:s + batch]
            start = rng.integers(0, self.seq_len - self.T + 1, len(seq))
            yield self._gather(seq, start, self.T)

    def steps_per_epoch(self, batch: int) -> int:
        return max(1, self.n // batch)

    def eval_windows(self, batch: int, T: int | None = None, limit: int | None = None):
        """Non-overlapping windows from frame 0, in order (deterministic evaluation)."""
        T = T or self.T
        per = self.seq_len // T
        items = [(i, k * T) for i in self.keep for k in range(per)]
        if limit:
            items = items[:limit]
        for s in range(0, len(items), batch):
            chunk = np.array(items[s:s + batch])
            yield self._gather(chunk[:, 0], chunk[:, 1], T), chunk


class WindowMix:
    """Random windows from several datasets (e.g. one per sensor kind and frame rate), each
    window's dataset drawn in proportion to its sequences."""

    def __init__(self, parts: list[Windows]):
        if not parts:
            raise ValueError("no datasets")
        self.parts = parts
        self.n = sum(w.n for w in parts)
        self.p = np.array([w.n for w in parts], np.float64) / max(1, self.n)
        self.T = parts[0].T
        self.skipped = sum(w.skipped for w in parts)
        self.seq_len = min(w.seq_len for w in parts)
        self.d = parts[0].d

    def random_batch(self, rng: np.random.Generator, batch: int, strides: tuple[int, ...] = (1,)) -> dict[str, torch.Tensor]:
        if len(self.parts) == 1:
            return self.parts[0].random_batch(rng, batch, strides)
        counts = rng.multinomial(batch, self.p)
        bs = [w.random_batch(rng, int(c), strides) for w, c in zip(self.parts, counts) if c > 0]
        return {k: torch.cat([b[k] for b in bs]) for k in bs[0]}

    def steps_per_epoch(self, batch: int) -> int:
        return max(1, self.n // batch)


def _rot_z(angles: torch.Tensor) -> torch.Tensor:
    c, s = torch.cos(angles), torch.sin(angles)
    z, o = torch.zeros_like(c), torch.ones_like(c)
    return torch.stack([c, -s, z, s, c, z, z, z, o], -1).reshape(-1, 3, 3)


def augment_heading(b: dict[str, torch.Tensor], body: BodyModel, rng: np.random.Generator) -> dict[str, torch.Tensor]:
    """Rotates each window's whole scene about the sensor z axis by a random angle. Exact: the
    FPS choice is rotation-invariant up to float rounding, points and joints rotate, the
    global orientation is left-multiplied, and SMPL's translation (not the pelvis) becomes
    R (trans + J0) - J0 with J0 the shaped rest pelvis."""
    B = b["trans"].shape[0]
    R = _rot_z(torch.from_numpy(rng.uniform(-math.pi, math.pi, B).astype(np.float32)))
    rot = lambda x: torch.einsum("bij,b...j->b...i", R, x)  # noqa: E731
    out = dict(b)
    for k in ("points", "loc", "vertex_points", "joints"):
        out[k] = rot(b[k])
    j0 = body.rest_joints(b["betas"])[:, 0]  # (B,3)
    out["trans"] = rot(b["trans"] + j0[:, None]) - j0[:, None]
    rm = b["rotmats"].clone()
    rm[:, :, 0] = torch.einsum("bij,btjk->btik", R, b["rotmats"][:, :, 0])
    out["rotmats"] = rm
    return out


def heading_rotation(loc: torch.Tensor) -> torch.Tensor:
    """(B,T,3) window point means -> (B,3,3) rotations about the sensor's vertical axis that
    bring the window's mean bearing onto +x. Centred points alone cannot tell the network
    where the sensor is, hence which side of the person it sees; in this canonical frame the
    sensor is always at -x. The daemon applies the same rotation (src/pipeline/heading.rs)."""
    m = loc[..., :2].mean(1)
    n = m.norm(dim=-1, keepdim=True).clamp_min(1e-6)
    c, s = (m[:, 0:1] / n)[:, 0], (m[:, 1:2] / n)[:, 0]
    z, o = torch.zeros_like(c), torch.ones_like(c)
    return torch.stack([c, s, z, -s, c, z, z, z, o], -1).reshape(-1, 3, 3)


def canonicalize(b: dict[str, torch.Tensor], body: BodyModel | None) -> dict[str, torch.Tensor]:
    """Rotates each window (inputs and targets) into its canonical heading frame. Without a
    body model only the inputs (points, loc, vertex_points) are rotated."""
    R = heading_rotation(b["loc"])
    rot = lambda x: torch.einsum("bij,b...j->b...i", R, x)  # noqa: E731
    out = dict(b)
    out["heading"] = R
    for k in ("points", "loc", "vertex_points", "joints"):
        if k in b:
            out[k] = rot(b[k])
    if body is not None:
        j0 = body.rest_joints(b["betas"])[:, 0]
        out["trans"] = rot(b["trans"] + j0[:, None]) - j0[:, None]
        rm = b["rotmats"].clone()
        rm[:, :, 0] = torch.einsum("bij,btjk->btik", R, b["rotmats"][:, :, 0])
        out["rotmats"] = rm
    return out


def outputs_to_sensor(out: dict[str, torch.Tensor], R: torch.Tensor, body: BodyModel) -> dict[str, torch.Tensor]:
    """Network outputs from the canonical heading frame back to the sensor frame: R^T on the
    root-relative joints and the root rotation (6D = its first two rows; a rotation about z
    mixes only those). SMPL's translation turns about the rest pelvis j0 (canonicalize), so
    the sensor-frame bias is R^T b + (R^T - I) j0: then loc + bias is the SMPL translation."""
    Rt = R.transpose(1, 2)
    rot = lambda x: torch.einsum("bij,b...j->b...i", Rt, x)  # noqa: E731
    o = dict(out)
    o["joints"] = rot(out["joints"])
    j0 = body.rest_joints(out["betas"])[:, 0]
    o["trans_bias"] = rot(out["trans_bias"]) + (rot(j0) - j0)[:, None]
    p6 = out["pose6d"].clone()
    # The raw 6D is first made a rotation (Gram-Schmidt), then turned: Gram-Schmidt does not
    # commute with mixing the two rows, and mixing them first put the root 2.2 deg (median)
    # off the rotation that training scored.
    m = Rt[:, None] @ sixd_to_matrix(out["pose6d"][:, :, 0])
    p6[:, :, 0] = matrix_to_sixd(m)
    o["pose6d"] = p6
    return o


# SMPL joint order with left and right exchanged.
LR_SWAP = [0, 2, 1, 3, 5, 4, 6, 8, 7, 9, 11, 10, 12, 14, 13, 15, 17, 16, 19, 18, 21, 20, 23, 22]
_M_WORLD = torch.diag(torch.tensor([1.0, -1.0, 1.0]))  # mirror y in the sensor frame
_M_BODY = torch.diag(torch.tensor([-1.0, 1.0, 1.0]))  # SMPL's left-right axis is x


def augment_mirror(b: dict[str, torch.Tensor], body: BodyModel, rng: np.random.Generator, p: float = 0.5):
    """Left-right mirroring of a random subset of windows (the simulator leaves it to training).

    The scene is mirrored in the plane y = 0 of the sensor (followed by the random heading,
    any vertical plane); the person becomes the mirror-image person: joints swap sides, a
    local rotation L_k becomes Mb L_swap(k) Mb (Mb mirrors SMPL's x axis), the root
    M G_0 Mb, and trans M (trans + J0) - J0. Exact for a left-right symmetric template (the
    shipped one is symmetric to 0.1 mm). Negating y is exact in float, so the FPS choice is
    unchanged."""
    flip = torch.from_numpy(rng.uniform(size=b["trans"].shape[0]) < p)
    if not bool(flip.any()):
        return b
    out = dict(b)
    neg = torch.tensor([1.0, -1.0, 1.0])
    for k in ("points", "loc", "vertex_points"):
        out[k] = torch.where(flip.view(-1, *[1] * (b[k].dim() - 1)), b[k] * neg, b[k])
    j = b["joints"][:, :, LR_SWAP] * neg
    out["joints"] = torch.where(flip.view(-1, 1, 1, 1), j, b["joints"])
    rm = b["rotmats"][:, :, LR_SWAP]
    mirrored = _M_BODY @ rm @ _M_BODY
    mirrored[:, :, 0] = _M_WORLD @ b["rotmats"][:, :, 0] @ _M_BODY
    out["rotmats"] = torch.where(flip.view(-1, 1, 1, 1, 1), mirrored, b["rotmats"])
    j0 = body.rest_joints(b["betas"])[:, 0][:, None]
    tr = (b["trans"] + j0) * neg - j0
    out["trans"] = torch.where(flip.view(-1, 1, 1), tr, b["trans"])
    return out
