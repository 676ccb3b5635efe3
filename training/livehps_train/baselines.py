"""Baselines of the paper's tables, trained and evaluated by the same pipeline.

- LIP's LiDAR branch (Ren et al. 2023): PointNet + bidirectional GRU -> joints, then a GRU
  "pose estimator" on [feature, joints] -> 24 x 6D, and (as the LiveHPS paper does for a fair
  comparison) a shape head of the same architecture, max-pooled over time; translation = the
  point mean (bias 0).
- "Average" translation and the "w/o CPO" ablation are flags of the LiveHPS model itself
  (ModelConfig.translation = "average", use_cpo = False); "w/o VAD" is a training flag.
"""

from __future__ import annotations

import torch
from torch import nn

from .config import NUM_BETAS, NUM_JOINTS, ModelConfig
from .layers import MLP
from .model import BodyTracker, LiveHPS, start_pose_6d


class LIP(nn.Module):
    def __init__(self, cfg: ModelConfig):
        super().__init__()
        self.cfg = cfg
        self.tracker = BodyTracker(cfg)
        f = self.tracker.feature_dim
        h = cfg.gru_hidden
        self.pose_gru = nn.GRU(f + NUM_JOINTS * 3, h, batch_first=True, bidirectional=True)
        self.pose_head = MLP([2 * h, 2 * h, NUM_JOINTS * 6], last_act=False)
        self.shape_gru = nn.GRU(f + NUM_JOINTS * 3, h, batch_first=True, bidirectional=True)
        self.shape_head = MLP([2 * h, 2 * h, NUM_BETAS], last_act=False)
        self.register_buffer("identity6d", start_pose_6d(), persistent=False)
        nn.init.zeros_(self.pose_head.net[-1].weight)
        nn.init.zeros_(self.pose_head.net[-1].bias)

    def forward(self, points: torch.Tensor) -> dict[str, torch.Tensor]:
        b, t = points.shape[:2]
        feat, joints = self.tracker(points)
        x = torch.cat([feat, joints.reshape(b, t, -1)], -1)
        pose6d = self.pose_head(self.pose_gru(x)[0]).reshape(b, t, NUM_JOINTS, 6) + self.identity6d
        betas = self.shape_head(self.shape_gru(x)[0].amax(dim=1))
        return {"joints": joints, "pose6d": pose6d, "betas": betas,
                "trans_bias": torch.zeros_like(points[:, :, 0, :]),
                "tracker_joints": joints, "feature": feat}


def build_model(cfg: ModelConfig) -> nn.Module:
    if cfg.arch == "livehps":
        return LiveHPS(cfg)
    if cfg.arch == "lip":
        return LIP(cfg)
    raise ValueError(f"unknown arch {cfg.arch!r} (livehps, lip)")


# name -> (ModelConfig overrides, use VAD). The rows of the paper's ablation table we run.
VARIANTS: dict[str, tuple[dict, bool]] = {
    "livehps": ({}, True),
    "no-vad": ({}, False),
    "no-cpo": ({"use_cpo": False}, True),
    "average": ({"translation": "average"}, True),
    # The point mean in the design as shipped (trained without VAD).
    "average-no-vad": ({"translation": "average"}, False),
    "lip": ({"arch": "lip"}, False),
}
