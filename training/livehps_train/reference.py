"""Reference rows that show what the network adds (issue 17, "measure before changing"):

- `MeanPose`: the constant mean pose of the training windows in the canonical heading frame
  (per-joint chordal mean of the local rotations, the mean translation bias from the point
  mean, the mean shape): what a model that ignores its input scores.
- `nearest_neighbour_predict`: for every frame, the training pose (a fixed sample of them)
  whose body, placed with the TRUE global orientation and translation and the true shape, lies
  closest to the frame's points (one-way squared distance from points to a vertex subset).
  It knows the root exactly, so its error is the local pose a lookup can read off the points.
- `root_errors`: the global-orientation error on its own (median, mean, share of frames with
  the heading off by more than 90 degrees: front/back flips).
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from .batches import Windows, canonicalize
from .config import NUM_BETAS, NUM_JOINTS, ModelConfig
from .smpl import BodyModel, SubsetBody, axis_angle_to_matrix, matrix_to_sixd, template_fps


def _project_rotation(m: torch.Tensor) -> torch.Tensor:
    """Nearest rotation (SVD) to each (...,3,3) matrix: the chordal mean of rotations."""
    u, _, vt = torch.linalg.svd(m)
    d = torch.sign(torch.det(u @ vt))
    fix = torch.diag_embed(torch.stack([torch.ones_like(d), torch.ones_like(d), d], -1))
    return u @ fix @ vt


class MeanPose(nn.Module):
    """Outputs the same pose, shape and translation bias for every frame (canonical frame)."""

    def __init__(self, cfg: ModelConfig, pose6d: torch.Tensor, betas: torch.Tensor, bias: torch.Tensor,
                 joints: torch.Tensor):
        super().__init__()
        self.cfg = cfg
        self.register_buffer("p6", pose6d)
        self.register_buffer("b", betas)
        self.register_buffer("bias", bias)
        self.register_buffer("j", joints)
        self.anchor = nn.Parameter(torch.zeros(1))  # evaluate.predict asks for a device

    @classmethod
    def fit(cls, cfg: ModelConfig, windows: Windows, body: BodyModel, batches: int = 64, batch: int = 16,
            seed: int = 0) -> "MeanPose":
        rng = np.random.default_rng(seed)
        rot_sum = torch.zeros(NUM_JOINTS, 3, 3)
        bias_sum, betas_sum, joints_sum, n, nb = torch.zeros(3), torch.zeros(NUM_BETAS), torch.zeros(NUM_JOINTS, 3), 0, 0
        for _ in range(batches):
            b = canonicalize(windows.random_batch(rng, batch), body)
            rot_sum += b["rotmats"].sum(dim=(0, 1))
            bias_sum += (b["trans"] - b["loc"]).sum(dim=(0, 1))
            j = b["joints"]
            joints_sum += (j - j[..., :1, :]).sum(dim=(0, 1))
            betas_sum += b["betas"].sum(0)
            n += b["trans"].shape[0] * b["trans"].shape[1]
            nb += b["betas"].shape[0]
        rot = _project_rotation(rot_sum / n)
        return cls(cfg, matrix_to_sixd(rot), betas_sum / nb, bias_sum / n, joints_sum / n)

    def forward(self, points: torch.Tensor) -> dict[str, torch.Tensor]:
        B, T = points.shape[:2]
        return {
            "joints": self.j.expand(B, T, NUM_JOINTS, 3),
            "pose6d": self.p6.expand(B, T, NUM_JOINTS, 6),
            "betas": self.b.expand(B, NUM_BETAS),
            "trans_bias": self.bias.expand(B, T, 3),
        }


@torch.no_grad()
def nearest_neighbour_predict(body: BodyModel, train: Windows, test: Windows, candidates: int = 1024,
                              points: int = 64, vertices: int = 431, seed: int = 0, limit: int | None = None):
    """Per-frame predictions (the shape of evaluate.predict's) of the lookup described above."""
    rng = np.random.default_rng(seed)
    sub = SubsetBody(body, template_fps(body.v_template.numpy(), vertices))
    seq = train.keep[rng.integers(0, train.n, candidates)]
    fr = rng.integers(0, train.seq_len, candidates)
    cand = torch.from_numpy(train.d["pose"][seq, fr])  # (K,24,3) axis-angle
    cand_rot = axis_angle_to_matrix(cand)
    P = {"rotmats": [], "betas": [], "trans": []}
    G = {"rotmats": [], "betas": [], "trans": [], "num_points": [], "true_points": []}
    for b, _ in test.eval_windows(8, None, limit):
        B, t = b["trans"].shape[:2]
        rot = b["rotmats"].reshape(B * t, NUM_JOINTS, 3, 3)
        betas = b["betas"][:, None].expand(B, t, -1).reshape(B * t, -1)
        trans = b["trans"].reshape(B * t, 3)
        pts = (b["points"][:, :, :points] + b["loc"][:, :, None]).reshape(B * t, points, 3)
        has = (b["num_points"] > 0).reshape(B * t)
        best = torch.zeros(B * t, dtype=torch.long)
        for i in range(B * t):
            if not bool(has[i]):
                continue
            # Every candidate's local pose under this frame's true root, shape and translation.
            r = cand_rot.clone()
            r[:, 0] = rot[i, 0]
            v = sub(r, betas[i].expand(candidates, -1), trans[i].expand(candidates, 3))["vertices"]
            d = torch.cdist(pts[i].expand(candidates, points, 3), v).amin(-1).pow(2).mean(-1)
            best[i] = int(d.argmin())
        pr = cand_rot[best].clone()
        pr[:, 0] = rot[:, 0]
        P["rotmats"].append(pr)
        P["betas"].append(betas)
        P["trans"].append(trans)
        G["rotmats"].append(rot)
        G["betas"].append(betas)
        G["trans"].append(trans)
        G["num_points"].append(b["num_points"].reshape(B * t))
        G["true_points"].append(b["true_points"].reshape(B * t))
    cat = lambda d: {k: torch.cat(v) for k, v in d.items()}  # noqa: E731
    return cat(P), cat(G)


def root_errors(pred_rot: torch.Tensor, true_rot: torch.Tensor) -> dict[str, float]:
    """(N,3,3) predicted and true global orientations -> geodesic error statistics and the
    share of frames whose facing (the body's z axis projected on the ground) is off > 90 deg."""
    from .metrics import geodesic_deg

    ang = geodesic_deg(pred_rot, true_rot)
    # SMPL's forward axis is the body's +z; its heading in the world's ground plane.
    fp, ft = pred_rot[:, :2, 2], true_rot[:, :2, 2]
    cos = (fp * ft).sum(-1) / (fp.norm(dim=-1) * ft.norm(dim=-1)).clamp_min(1e-9)
    return {"root_err_median": float(ang.median()), "root_err_mean": float(ang.mean()),
            "heading_flip_share": float((cos < 0).float().mean())}
