"""Vertex-guided Adaptive Distillation (paper Sec. 3.2), training only.

Stage 1: a vertex body tracker (same class as the point tracker, its own weights) learns joints
from V_pc, the true mesh vertices nearest to each sampled input point (the simulator stores
them per point; data.py samples them with the points' FPS indices): sum_t |J_v - J|^2.
Stage 2: it is frozen, and its features F_v on V_pc guide the point tracker's F_p through the
pose-prior consistency loss (losses.feature_kl, weight lambda2 = 1e3).
"""

from __future__ import annotations

import torch

from .losses import sum_sq
from .model import BodyTracker


def vertex_tracker_loss(tracker: BodyTracker, batch: dict[str, torch.Tensor]) -> torch.Tensor:
    j = batch["joints"]
    _, pred = tracker(batch["vertex_points"])
    return sum_sq(pred, j - j[..., :1, :]).mean()


def freeze(tracker: BodyTracker) -> BodyTracker:
    tracker.eval()
    for p in tracker.parameters():
        p.requires_grad_(False)
    return tracker


@torch.no_grad()
def vertex_features(tracker: BodyTracker, batch: dict[str, torch.Tensor]) -> torch.Tensor:
    feat, _ = tracker(batch["vertex_points"])
    return feat
