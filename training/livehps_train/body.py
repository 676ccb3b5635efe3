"""The SMPL-layout body model in torch: rotation conversions, forward kinematics and linear
blend skinning, the same as the Rust `livehps::body` (the two are cross-checked by
tests/body_fk_python.rs and training/tests/test_body.py).

Conventions (see src/body/mod.rs):
- Model frame: SMPL's, Y-up, metres, facing +Z in the rest (T) pose.
- joints = FK(pose, betas) + trans, FK putting the root at the shaped template's regressed
  root joint, as SMPL does: `trans` is not the pelvis position.
- Rotation matrices act on column vectors. 6D = the first two ROWS of the matrix, Gram-Schmidt
  back (pytorch3d's convention, which the released LiveHPS code uses; Zhou et al.'s own code
  uses columns).
"""

from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

NUM_JOINTS = 24
NUM_BETAS = 10
SMPL_JOINT_NAMES = [
    "pelvis", "left_hip", "right_hip", "spine1", "left_knee", "right_knee", "spine2",
    "left_ankle", "right_ankle", "spine3", "left_foot", "right_foot", "neck", "left_collar",
    "right_collar", "head", "left_shoulder", "right_shoulder", "left_elbow", "right_elbow",
    "left_wrist", "right_wrist", "left_hand", "right_hand",
]
SMPL_PARENTS = [-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19, 20, 21]
NUM_POSE_FEATURES = (NUM_JOINTS - 1) * 9


# ---------------------------------------------------------------- rotations

def sixd_to_matrix(d6: torch.Tensor) -> torch.Tensor:
    """(..., 6) -> (..., 3, 3): the 6D vector holds the first two rows."""
    a1, a2 = d6[..., :3], d6[..., 3:6]
    b1 = F.normalize(a1, dim=-1)
    b2 = F.normalize(a2 - (b1 * a2).sum(-1, keepdim=True) * b1, dim=-1)
    b3 = torch.cross(b1, b2, dim=-1)
    return torch.stack((b1, b2, b3), dim=-2)


def matrix_to_sixd(m: torch.Tensor) -> torch.Tensor:
    """(..., 3, 3) -> (..., 6): the first two rows."""
    return m[..., :2, :].reshape(*m.shape[:-2], 6)


def axis_angle_to_matrix(aa: torch.Tensor) -> torch.Tensor:
    """(..., 3) axis times angle -> (..., 3, 3), Rodrigues with a Taylor series near zero."""
    theta2 = (aa * aa).sum(-1, keepdim=True)
    small = theta2 < 1e-8
    t = torch.sqrt(torch.where(small, torch.ones_like(theta2), theta2))
    a = torch.where(small, 1 - theta2 / 6, torch.sin(t) / t)
    b = torch.where(small, 0.5 - theta2 / 24, (1 - torch.cos(t)) / torch.where(small, torch.ones_like(theta2), theta2))
    x, y, z = aa[..., 0:1], aa[..., 1:2], aa[..., 2:3]
    rows = [
        torch.cat([1 - b * (y * y + z * z), -a * z + b * x * y, a * y + b * x * z], -1),
        torch.cat([a * z + b * x * y, 1 - b * (x * x + z * z), -a * x + b * y * z], -1),
        torch.cat([-a * y + b * x * z, a * x + b * y * z, 1 - b * (x * x + y * y)], -1),
    ]
    return torch.stack(rows, dim=-2)


def matrix_to_quaternion(m: torch.Tensor) -> torch.Tensor:
    """(..., 3, 3) -> (..., 4) unit quaternions [w, x, y, z] with w >= 0 (Shepperd)."""
    m00, m01, m02 = m[..., 0, 0], m[..., 0, 1], m[..., 0, 2]
    m10, m11, m12 = m[..., 1, 0], m[..., 1, 1], m[..., 1, 2]
    m20, m21, m22 = m[..., 2, 0], m[..., 2, 1], m[..., 2, 2]
    tr = m00 + m11 + m22
    def branch(s_arg, f):
        s = torch.sqrt(torch.clamp(s_arg, min=0.0)) * 2
        s = torch.where(s == 0, torch.ones_like(s), s)
        return torch.stack(f(s), -1)
    q_w = branch(1 + tr, lambda s: [0.25 * s, (m21 - m12) / s, (m02 - m20) / s, (m10 - m01) / s])
    q_x = branch(1 + m00 - m11 - m22, lambda s: [(m21 - m12) / s, 0.25 * s, (m01 + m10) / s, (m02 + m20) / s])
    q_y = branch(1 + m11 - m00 - m22, lambda s: [(m02 - m20) / s, (m01 + m10) / s, 0.25 * s, (m12 + m21) / s])
    q_z = branch(1 + m22 - m00 - m11, lambda s: [(m10 - m01) / s, (m02 + m20) / s, (m12 + m21) / s, 0.25 * s])
    use_w = (tr > torch.maximum(torch.maximum(m00, m11), m22))[..., None]
    use_x = ((m00 >= m11) & (m00 >= m22))[..., None]
    use_y = (m11 >= m22)[..., None]
    q = torch.where(use_w, q_w, torch.where(use_x, q_x, torch.where(use_y, q_y, q_z)))
    q = F.normalize(q, dim=-1)
    return torch.where(q[..., :1] < 0, -q, q)


def matrix_to_axis_angle(m: torch.Tensor) -> torch.Tensor:
    """(..., 3, 3) -> (..., 3), angle in [0, pi]."""
    q = matrix_to_quaternion(m)
    w, v = q[..., :1], q[..., 1:]
    s = v.norm(dim=-1, keepdim=True)
    k = torch.where(s < 1e-7, 2 / torch.clamp(w, min=1e-12), 2 * torch.atan2(s, w) / torch.where(s < 1e-7, torch.ones_like(s), s))
    return k * v


# ---------------------------------------------------------------- model file

class BodyModelError(ValueError):
    """A body model file that cannot be used; the message names the file and the key."""


def _read_npz(path: Path) -> dict[str, np.ndarray]:
    try:
        with np.load(path, allow_pickle=False) as z:
            return {k: z[k] for k in z.files if k in _SHAPES}
    except FileNotFoundError as e:
        raise BodyModelError(f"body model {path}: cannot open: {e}") from e
    except (zipfile.BadZipFile, ValueError, OSError) as e:
        raise BodyModelError(f"body model {path}: not a readable npz: {e}") from e


# Expected shapes; None = any size, "V" = the vertex count.
_SHAPES = {
    "v_template": ("V", 3),
    "shapedirs": ("V", 3, None),
    "posedirs": ("V", 3, NUM_POSE_FEATURES),
    "J_regressor": (NUM_JOINTS, "V"),
    "weights": ("V", NUM_JOINTS),
    "kintree_table": (2, NUM_JOINTS),
    "f": (None, 3),
}


class BodyModel(torch.nn.Module):
    """An SMPL-layout model (`.npz`). Buffers are float32 unless `dtype` says otherwise; the
    regressed template joints are computed in float64 once, as in Rust."""

    def __init__(self, path: str | Path, dtype: torch.dtype = torch.float32):
        super().__init__()
        path = Path(path)
        arrays = _read_npz(path)
        for key in _SHAPES:
            if key not in arrays:
                raise BodyModelError(f"body model {path}: key `{key}` is missing")
        nv = arrays["v_template"].shape[0] if arrays["v_template"].ndim == 2 else -1
        for key, want in _SHAPES.items():
            got = arrays[key].shape
            ok = len(got) == len(want) and all(
                w is None or g == (nv if w == "V" else w) for g, w in zip(got, want))
            if key == "shapedirs" and ok and got[2] < NUM_BETAS:
                ok = False
            if not ok:
                raise BodyModelError(
                    f"body model {path}: key `{key}` has shape {list(got)}, expected "
                    f"{tuple(nv if w == 'V' else w for w in want)}")
        parents = arrays["kintree_table"][0].astype(np.int64)
        for j in range(1, NUM_JOINTS):
            if parents[j] != SMPL_PARENTS[j]:
                raise BodyModelError(
                    f"body model {path}: key `kintree_table`: parent of joint {j} is "
                    f"{parents[j]}, SMPL's is {SMPL_PARENTS[j]}")
        v64 = arrays["v_template"].astype(np.float64)
        sd64 = arrays["shapedirs"][:, :, :NUM_BETAS].astype(np.float64)
        jr64 = arrays["J_regressor"].astype(np.float64)
        self.path = path
        self.num_vertices = nv
        self.register_buffer("v_template", torch.tensor(v64, dtype=dtype))
        self.register_buffer("shapedirs", torch.tensor(sd64, dtype=dtype))
        pd = arrays["posedirs"]
        self.has_posedirs = bool(np.any(pd != 0))
        self.register_buffer("posedirs", torch.tensor(pd.reshape(nv * 3, NUM_POSE_FEATURES).T.copy(), dtype=dtype))
        self.register_buffer("J_regressor", torch.tensor(jr64, dtype=dtype))
        self.register_buffer("j_template", torch.tensor(jr64 @ v64, dtype=dtype))
        self.register_buffer("j_shapedirs", torch.tensor(np.einsum("jv,vck->jck", jr64, sd64), dtype=dtype))
        self.register_buffer("weights", torch.tensor(arrays["weights"], dtype=dtype))
        self.register_buffer("faces", torch.tensor(arrays["f"].astype(np.int64)))
        self.parents = list(SMPL_PARENTS)

    def rest_joints(self, betas: torch.Tensor) -> torch.Tensor:
        """(B, 10) -> (B, 24, 3): joints of the shaped template."""
        return self.j_template + torch.einsum("jck,bk->bjc", self.j_shapedirs, betas)

    def forward(self, pose: torch.Tensor, betas: torch.Tensor, trans: torch.Tensor,
                with_vertices: bool = True) -> dict[str, torch.Tensor]:
        """pose (B, 24, 3, 3) local rotation matrices (joint 0's is the global orientation),
        betas (B, 10), trans (B, 3) -> joints (B, 24, 3), rotations (B, 24, 3, 3) global,
        rest_joints (B, 24, 3), vertices (B, V, 3) if asked."""
        rest = self.rest_joints(betas)
        rots = [pose[:, 0]]
        pos = [rest[:, 0]]
        for j in range(1, NUM_JOINTS):
            p = self.parents[j]
            rel = rest[:, j] - rest[:, p]
            pos.append(pos[p] + torch.einsum("bij,bj->bi", rots[p], rel))
            rots.append(rots[p] @ pose[:, j])
        rotations = torch.stack(rots, 1)
        joints = torch.stack(pos, 1) + trans[:, None]
        out = {"joints": joints, "rotations": rotations, "rest_joints": rest}
        if not with_vertices:
            return out
        v = self.v_template + torch.einsum("vck,bk->bvc", self.shapedirs, betas)
        if self.has_posedirs:
            eye = torch.eye(3, dtype=pose.dtype, device=pose.device)
            feat = (pose[:, 1:] - eye).reshape(pose.shape[0], -1)
            v = v + (feat @ self.posedirs).reshape(v.shape)
        # A_j = G_j [I | -J_j], trans folded in.
        a_t = joints - torch.einsum("bjik,bjk->bji", rotations, rest)
        m = torch.einsum("vj,bjik->bvik", self.weights, rotations)
        t = torch.einsum("vj,bji->bvi", self.weights, a_t)
        out["vertices"] = torch.einsum("bvik,bvk->bvi", m, v) + t
        return out
