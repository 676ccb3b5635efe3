"""The only place livehps_train (outside body.py) touches the body model: `body.py` is owned by
another module and may change names; callers use these helpers.

`SubsetBody` evaluates LBS on a fixed subset of the mesh vertices. The losses need vertices for
every frame of every window of a batch (B*T = 256+ frames per step on CPU); the full open
model has 13718 vertices, so the per-vertex loss and the SUCD loss use an evenly spread subset
(farthest-point sampled on the template). Metrics always use the full mesh.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from . import body
from .body import BodyModel, axis_angle_to_matrix, matrix_to_sixd, sixd_to_matrix  # noqa: F401

REPO = Path(__file__).resolve().parents[2]
DEFAULT_BODY = REPO / "models" / "body" / "open-body.npz"
PARENTS = body.SMPL_PARENTS


def load_body(path: str | Path | None = None) -> BodyModel:
    return BodyModel(path or DEFAULT_BODY)


def template_fps(vertices: np.ndarray, k: int) -> np.ndarray:
    """k vertex indices by farthest point sampling on the template, starting at vertex 0."""
    v = vertices.astype(np.float64)
    idx = np.zeros(k, dtype=np.int64)
    d = np.full(len(v), np.inf)
    for i in range(1, k):
        d = np.minimum(d, ((v - v[idx[i - 1]]) ** 2).sum(1))
        idx[i] = int(np.argmax(d))
    return idx


class SubsetBody(torch.nn.Module):
    """Body model restricted to `vertex_idx` for the vertex outputs (joints use the full
    model: they come from the regressor, not from the vertices)."""

    def __init__(self, model: BodyModel, vertex_idx: np.ndarray | None):
        super().__init__()
        self.model = model
        idx = torch.arange(model.num_vertices) if vertex_idx is None else torch.as_tensor(vertex_idx)
        self.register_buffer("idx", idx.long())
        self.register_buffer("v_template", model.v_template[idx].clone())
        self.register_buffer("shapedirs", model.shapedirs[idx].clone())
        self.register_buffer("weights", model.weights[idx].clone())
        self.num_vertices = len(idx)

    def forward(self, rotmats: torch.Tensor, betas: torch.Tensor, trans: torch.Tensor,
                with_vertices: bool = True) -> dict[str, torch.Tensor]:
        """rotmats (N,24,3,3) local, betas (N,10), trans (N,3) -> joints, rotations (global),
        vertices (N,V_subset,3). No pose correctives: the shipped model has none, and a
        licensed SMPL's posedirs matter little next to the loss subset; metrics use body.py."""
        out = self.model(rotmats, betas, trans, with_vertices=False)
        if not with_vertices:
            return out
        rot, rest, joints = out["rotations"], out["rest_joints"], out["joints"]
        v = self.v_template + torch.einsum("vck,bk->bvc", self.shapedirs, betas)
        a_t = joints - torch.einsum("bjik,bjk->bji", rot, rest)
        m = torch.einsum("vj,bjik->bvik", self.weights, rot)
        t = self.weights @ a_t
        out["vertices"] = torch.einsum("bvik,bvk->bvi", m, v) + t
        return out


def full_vertices(model: BodyModel, rotmats: torch.Tensor, betas: torch.Tensor, trans: torch.Tensor,
                  chunk: int = 64) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Full-mesh forward in chunks of frames (bounded memory): joints, global rotations,
    vertices."""
    js, rs, vs = [], [], []
    for s in range(0, rotmats.shape[0], chunk):
        o = model(rotmats[s:s + chunk], betas[s:s + chunk], trans[s:s + chunk])
        js.append(o["joints"])
        rs.append(o["rotations"])
        vs.append(o["vertices"])
    return torch.cat(js), torch.cat(rs), torch.cat(vs)
