"""The paper's metrics (Sec. 4), with its definitions, not those of the authors' released
evaluation code (SYSTEM.md "Metrics" lists the differences).

- J/V Err (P / PS / PST), mm: mean Euclidean distance per joint / vertex between the body
  model's output for the predicted parameters and for the true ones, where P uses the
  predicted pose with the true shape and translation, PS the predicted pose and shape with the
  true translation, PST all predicted. Global positions (sensor frame).
- Ang Err, degrees: mean over frames and the 24 joints of the geodesic angle
  arccos((tr(R_pred^T R_true) - 1) / 2) between GLOBAL joint rotations (accumulated down the
  kinematic chain).
- SUCD: per frame, the mean over ALL input points of the squared distance to the nearest
  predicted (PST) vertex; then the mean over frames with points. The paper calls it
  "millimetres" but its values (~3) fit a squared distance in m^2 x 1e3 (= 1e3 mm^2), the
  same scale as its lambda8 = 1e3; we report that unit.
- Jitter (not defined in the paper; the usual definition from PIP/LIP): mean norm of the third
  finite difference of the predicted global joint positions, times fps^3, in m/s^3.
"""

from __future__ import annotations

import math

import torch

from .smpl import BodyModel, full_vertices


def mean_distance_mm(pred: torch.Tensor, true: torch.Tensor) -> float:
    """(...,K,3) positions in metres -> mean Euclidean distance in millimetres."""
    return float((pred - true).norm(dim=-1).mean()) * 1000.0


def geodesic_deg(r_pred: torch.Tensor, r_true: torch.Tensor) -> torch.Tensor:
    """(...,3,3) x2 -> (...) angles in degrees. atan2 form: accurate near 0 and 180 degrees,
    where arccos of the trace loses precision."""
    rel = r_pred.transpose(-1, -2) @ r_true
    tr = rel[..., 0, 0] + rel[..., 1, 1] + rel[..., 2, 2]
    skew = torch.stack([rel[..., 2, 1] - rel[..., 1, 2], rel[..., 0, 2] - rel[..., 2, 0],
                        rel[..., 1, 0] - rel[..., 0, 1]], -1)
    return torch.rad2deg(torch.atan2(skew.norm(dim=-1), tr - 1.0))


def sucd_frames(points: torch.Tensor, num_points: torch.Tensor, vertices: torch.Tensor) -> torch.Tensor:
    """points (N,P,3) zero-padded, num_points (N,), vertices (N,V,3) -> (N,) mean squared
    nearest-vertex distance (m^2) per frame; NaN for frames with no points."""
    out = torch.full((points.shape[0],), float("nan"), dtype=points.dtype)
    for i in range(points.shape[0]):
        n = int(num_points[i])
        if n:
            # Direct differences, not the |x|^2 - 2xy + |y|^2 shortcut, which loses ~0.2 mm
            # to float32 cancellation at sensor-frame coordinates of a few metres.
            d = torch.cdist(points[i, :n], vertices[i], compute_mode="donot_use_mm_for_euclid_dist")
            out[i] = d.amin(-1).pow(2).mean()
    return out


SUCD_SCALE = 1e3  # m^2 -> the paper's unit


def jitter(joints: torch.Tensor, fps: float) -> float:
    """joints (W,T,K,3) in metres (windows of consecutive frames) -> m/s^3."""
    if joints.shape[1] < 4:
        return float("nan")
    d3 = joints[:, 3:] - 3 * joints[:, 2:-1] + 3 * joints[:, 1:-2] - joints[:, :-3]
    return float(d3.norm(dim=-1).mean()) * fps**3


@torch.no_grad()
def evaluate_frames(body: BodyModel, pred: dict[str, torch.Tensor], true: dict[str, torch.Tensor],
                    points: torch.Tensor | None = None, num_points: torch.Tensor | None = None) -> dict[str, float]:
    """Per-frame parameters, N frames: pred/true each with `rotmats` (N,24,3,3) local,
    `betas` (N,10), `trans` (N,3). points (N,P,3) raw input, num_points (N,) for SUCD."""
    tj, trot, tv = full_vertices(body, true["rotmats"], true["betas"], true["trans"])
    res: dict[str, float] = {}
    variants = {
        "P": (pred["rotmats"], true["betas"], true["trans"]),
        "PS": (pred["rotmats"], pred["betas"], true["trans"]),
        "PST": (pred["rotmats"], pred["betas"], pred["trans"]),
    }
    for name, (r, b, t) in variants.items():
        pj, prot, pv = full_vertices(body, r, b, t)
        res[f"J_err_{name}"] = mean_distance_mm(pj, tj)
        res[f"V_err_{name}"] = mean_distance_mm(pv, tv)
    res["ang_err"] = float(geodesic_deg(prot, trot).mean())
    if points is not None:
        s = sucd_frames(points, num_points, pv)
        res["sucd"] = float(s[~torch.isnan(s)].mean()) * SUCD_SCALE if (~torch.isnan(s)).any() else math.nan
    return res
