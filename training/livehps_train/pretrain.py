"""Stage 0 of the CPU recipe: per-frame pre-training of the body tracker's PointNet.

Why: a training step of the full network sees B windows of T strongly correlated frames (8 x 32
on CPU), i.e. only B different people and motions. On 2 cores that is too few for the point
encoder to learn a person's orientation from a sparse cloud within the budget: the previous
edge run (2400 full steps, 40 min) stayed at the error of the constant mean pose. One frame
from each of many windows gives the encoder that variety at a fraction of the cost (no GRU,
attention, body model or SUCD): with 64 frames per step it beats the mean pose on held-out
subjects within ~1000 steps. The encoder learns root-relative joints through a temporary
per-frame head (max-pooled PointNet feature -> MLP -> 24 x 3), which is then discarded; the
paper's stages follow unchanged. `--encoder-steps 0` is the paper's recipe exactly.
"""

from __future__ import annotations

import torch
from torch import nn

from .config import NUM_JOINTS
from .layers import MLP
from .model import BodyTracker


class FrameJointHead(nn.Module):
    """The temporary head: PointNet feature [..., C] -> joints [..., 24, 3]."""

    def __init__(self, feature_dim: int, hidden: list[int], norm: bool):
        super().__init__()
        self.mlp = MLP([feature_dim] + hidden + [NUM_JOINTS * 3], last_act=False, norm=norm)

    def forward(self, feature: torch.Tensor) -> torch.Tensor:
        return self.mlp(feature).reshape(*feature.shape[:-1], NUM_JOINTS, 3)


def frame_joint_loss(tracker: BodyTracker, head: FrameJointHead, batch: dict[str, torch.Tensor]) -> torch.Tensor:
    """Mean over frames of sum over joints of the squared root-relative joint error (the
    tracker loss of losses.py per frame instead of summed over a window)."""
    j = batch["joints"]
    pred = head(tracker.encode(batch["points"]))
    return ((pred - (j - j[..., :1, :])) ** 2).sum(dim=(-1, -2)).mean()
