"""The paper's losses (Sec. 3.2-3.4). Every term is, as in the paper, a sum over the T frames of
a window; we then average over the windows of a batch so the weights do not depend on the
batch size.

  L = L_prior + L_refine + L_solver
  L_prior  = l1 * sum_t |J_p - J|^2 + l2 * sum_t KL(F_v || F_p)                 (l1=1, l2=1e3)
  L_refine = sum_t |J_refine - J|^2
  L_solver = l3 sum_t |J_smpl - J_gt|^2 + l4 sum_t |V_smpl - V_gt|^2 + l5 sum_t |theta - theta_gt|^2
           + l6 |beta - beta_gt|^2 + l7 sum_t |Tr - Tr_gt|^2 + l8 SUCD
  with l3 = 100/N_J, l4 = 100/N_V, l5 = 1/5, l6 = 1, l7 = 1, l8 = 1e3.

J are root-relative joints (pelvis subtracted), J_smpl / V_smpl are global (sensor frame) from
the body model with the predicted pose, shape and translation (= point mean + bias). |x|^2 sums
over all coordinates (e.g. 72 for joints), so l3 = 100/N_J makes that term 100 x the mean
per-joint squared error. V uses the loss vertex subset (smpl.SubsetBody), so N_V is its size.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import torch
import torch.nn.functional as F

from .config import NUM_JOINTS
from .smpl import SubsetBody, axis_angle_to_matrix, matrix_to_sixd, sixd_to_matrix


@dataclass
class LossWeights:
    l1: float = 1.0
    l2: float = 1e3
    refine: float = 1.0
    l3: float = 100.0 / NUM_JOINTS
    l4_numerator: float = 100.0  # l4 = 100 / N_V
    l5: float = 1.0 / 5.0
    l6: float = 1.0
    l7: float = 1.0
    l8: float = 1e3
    # SUCD loss on the first K of the 256 FPS points: a prefix of an FPS order is itself an
    # even cover of the cloud, and the nearest-vertex search is most of a CPU step's cost.
    sucd_points: int = 64

    def to_dict(self) -> dict:
        return asdict(self)


def feature_kl(f_v: torch.Tensor, f_p: torch.Tensor) -> torch.Tensor:
    """Pose-prior consistency sum_t F_v log(F_v / F_p), (B,T,C) -> (B,): the features are
    turned into distributions over channels by softmax (the paper's Eq. needs positive,
    normalised F; a softmax is what KL-based distillation uses)."""
    lv = F.log_softmax(f_v, dim=-1)
    lp = F.log_softmax(f_p, dim=-1)
    return (lv.exp() * (lv - lp)).sum(dim=(-1, -2))


def sum_sq(a: torch.Tensor, b: torch.Tensor, keep: int = 1) -> torch.Tensor:
    """Sum of squared differences over all but the first `keep` dims."""
    d = (a - b) ** 2
    return d.reshape(*d.shape[:keep], -1).sum(-1)


def sucd(points: torch.Tensor, valid: torch.Tensor, vertices: torch.Tensor) -> torch.Tensor:
    """One-way Chamfer: per frame the mean over points of the squared distance to the nearest
    vertex. points (N,P,3), valid (N,P) bool, vertices (N,V,3) -> (N,). Frames without points
    give 0."""
    # The nearest vertex is found without autograd and only the chosen pairs carry gradient:
    # the same value and (sub)gradient as min over cdist, without back-propagating through a
    # (N,P,V) distance tensor (the dominant cost of a CPU training step otherwise).
    with torch.no_grad():
        near = torch.cdist(points, vertices).argmin(-1)  # (N,P)
    y = torch.gather(vertices, 1, near[..., None].expand(*near.shape, 3))
    d2 = ((points - y) ** 2).sum(-1)
    w = valid.to(d2.dtype)
    return (d2 * w).sum(-1) / w.sum(-1).clamp(min=1.0)


def targets(batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    j = batch["joints"]
    # rotmats when present: augmentation rotates them and leaves the axis-angle stale.
    rot = batch["rotmats"] if "rotmats" in batch else axis_angle_to_matrix(batch["pose"])
    return {"joints_rel": j - j[..., :1, :], "rotmats": rot, "pose6d": matrix_to_sixd(rot)}


def livehps_loss(out: dict[str, torch.Tensor], batch: dict[str, torch.Tensor], body: SubsetBody,
                 w: LossWeights, f_vertex: torch.Tensor | None = None) -> tuple[torch.Tensor, dict[str, float]]:
    B, T = batch["trans"].shape[:2]
    tg = targets(batch)
    terms: dict[str, torch.Tensor] = {}
    terms["tracker"] = w.l1 * sum_sq(out["tracker_joints"], tg["joints_rel"]).mean()
    if f_vertex is not None:
        terms["pc"] = w.l2 * feature_kl(f_vertex, out["feature"]).mean()
    terms["refine"] = w.refine * sum_sq(out["joints"], tg["joints_rel"]).mean()

    n = B * T
    rot = sixd_to_matrix(out["pose6d"]).reshape(n, NUM_JOINTS, 3, 3)
    betas = out["betas"][:, None].expand(B, T, -1).reshape(n, -1)
    tr = (batch["loc"] + out["trans_bias"]).reshape(n, 3)
    pred = body(rot, betas, tr)
    with torch.no_grad():
        gt = body(tg["rotmats"].reshape(n, NUM_JOINTS, 3, 3),
                  batch["betas"][:, None].expand(B, T, -1).reshape(n, -1), batch["trans"].reshape(n, 3))
    terms["smpl_joints"] = w.l3 * sum_sq(pred["joints"], batch["joints"].reshape(n, NUM_JOINTS, 3)).reshape(B, T).sum(1).mean()
    terms["smpl_vertices"] = (w.l4_numerator / body.num_vertices) * sum_sq(pred["vertices"], gt["vertices"]).reshape(B, T).sum(1).mean()
    terms["pose"] = w.l5 * sum_sq(out["pose6d"], tg["pose6d"]).mean()
    terms["shape"] = w.l6 * sum_sq(out["betas"], batch["betas"]).mean()
    terms["trans"] = w.l7 * sum_sq(tr.reshape(B, T, 3), batch["trans"]).mean()
    pts = (batch["points"][:, :, : w.sucd_points] + batch["loc"][:, :, None]).reshape(n, -1, 3)
    valid = (batch["num_points"] > 0).reshape(n, 1).expand(n, pts.shape[1])
    terms["sucd"] = w.l8 * sucd(pts, valid, pred["vertices"]).reshape(B, T).sum(1).mean()
    total = sum(terms.values())
    return total, {k: float(v.detach()) for k, v in terms.items()}
