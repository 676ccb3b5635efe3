"""The LiveHPS network (paper Sec. 3): point-based body tracker, consecutive pose optimizer
(CPO), multi-head SMPL solver (pose / shape heads with the CPO block structure, skeleton-aware
translation solver).

Input: points [B,T,256,3], each frame centred on its own point mean (data.py).
Outputs (ONNX names, SYSTEM.md "Files: Model"): joints [B,T,24,3] root-relative (refined by the
CPO), pose6d [B,T,24,6] local rotations (joint 0 = global orientation in the sensor frame),
betas [B,10], trans_bias [B,T,3] (SMPL translation = bias + the frame's point mean).
"""

from __future__ import annotations

import torch
from torch import nn

from .config import NUM_BETAS, NUM_JOINTS, ModelConfig
from .layers import MLP, Attention, Encoder

# The pose head predicts an offset from a start pose so an untrained model outputs a standing
# rest pose, not garbage: identity for every local joint rotation, and for joint 0 the turn
# from SMPL's Y-up model frame to the Z-up sensor frame (+90 deg about x), because people
# stand upright in front of a level lidar. 6D = the first two ROWS (body.py's convention).
IDENTITY_6D = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0)
ROOT_UPRIGHT_6D = (1.0, 0.0, 0.0, 0.0, 0.0, -1.0)


def start_pose_6d() -> torch.Tensor:
    t = torch.tensor(IDENTITY_6D).repeat(NUM_JOINTS, 1)
    t[0] = torch.tensor(ROOT_UPRIGHT_6D)
    return t


# SMPL joint indices of the torso frame (torso_frame): the pelvis's own children. Spine3
# (9) was used first; from TRUE joints its frame is 8.5 deg (median) off the true root, the
# children's 3.2 deg (p90 4.8), because the spine bends between them (ACCURACY-NOTES.md).
L_HIP, R_HIP, SPINE1 = 1, 2, 3


def _unit(v: torch.Tensor) -> torch.Tensor:
    # Written out (no F.normalize / torch.cross) so the ONNX graph holds only basic ops.
    return v / (v * v).sum(-1, keepdim=True).clamp_min(1e-12).sqrt()


def torso_frame(joints: torch.Tensor) -> torch.Tensor:
    """[..., 24, 3] joints -> [..., 3, 3] rotation whose columns are the body's left (hip axis),
    up (hip centre -> spine1, made orthogonal to the hip axis) and forward (left x up): the
    directions of SMPL's model axes x, y, z on this skeleton."""
    a = _unit(joints[..., L_HIP, :] - joints[..., R_HIP, :])
    up = joints[..., SPINE1, :] - 0.5 * (joints[..., L_HIP, :] + joints[..., R_HIP, :])
    u = _unit(up - (up * a).sum(-1, keepdim=True) * a)
    f = torch.stack([a[..., 1] * u[..., 2] - a[..., 2] * u[..., 1],
                     a[..., 2] * u[..., 0] - a[..., 0] * u[..., 2],
                     a[..., 0] * u[..., 1] - a[..., 1] * u[..., 0]], dim=-1)
    return torch.stack([a, u, f], dim=-1)


def template_joints() -> torch.Tensor:
    """The body model's rest joints (mean shape), [24, 3]."""
    from .smpl import load_body

    return load_body().j_template.detach().clone().float()


class BodyTracker(nn.Module):
    """PointNet (shared per-point MLP, max-pool) + bidirectional GRU + MLP -> joints.

    Returns (feature F [B,T,2*gru_hidden], joints [B,T,24,3]). The vertex tracker of the
    distillation is a second instance of this class."""

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        self.pointnet = MLP([3] + cfg.pointnet, norm=cfg.point_norm)
        self.gru = nn.GRU(cfg.pointnet[-1], cfg.gru_hidden, batch_first=True, bidirectional=True)
        self.decoder = MLP([2 * cfg.gru_hidden] + cfg.tracker_mlp + [NUM_JOINTS * 3], last_act=False,
                           norm=cfg.point_norm)
        self.feature_dim = 2 * cfg.gru_hidden

    def encode(self, points: torch.Tensor) -> torch.Tensor:
        """The per-frame part (PointNet + max-pool): [..., 256, 3] -> [..., C]. A streaming
        daemon computes it once per frame and caches it (export.export_split)."""
        return self.pointnet(points).amax(dim=-2)

    def from_frames(self, per_frame: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        b, t = per_frame.shape[:2]
        feat, _ = self.gru(per_frame)
        joints = self.decoder(feat).reshape(b, t, NUM_JOINTS, 3)
        return feat, joints

    def forward(self, points: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self.from_frames(self.encode(points))


class STBlock(nn.Module):
    """The CPO block: temporal attention over frames on [F_p, joints], then spatial attention
    over 24 joint tokens built from [F_t, joint xyz, F_p]. Returns the spatial tokens
    [B,T,24,spatial_dim]; each user (CPO, pose head, shape head) puts its own decoder on top."""

    def __init__(self, cfg: ModelConfig, feat_dim: int):
        super().__init__()
        self.t_in = nn.Linear(feat_dim + NUM_JOINTS * 3, cfg.temporal_dim)
        self.t_pos = nn.Parameter(torch.zeros(cfg.T, cfg.temporal_dim))
        self.temporal = Encoder(cfg.temporal_dim, cfg.temporal_heads, cfg.temporal_layers, cfg.ff_mult, cfg.dropout)
        self.t_out = nn.Linear(cfg.temporal_dim, cfg.temporal_out)
        self.s_frame = nn.Linear(cfg.temporal_out + feat_dim, cfg.spatial_dim)
        self.s_joint = nn.Linear(3, cfg.spatial_dim, bias=False)
        self.s_pos = nn.Parameter(torch.zeros(NUM_JOINTS, cfg.spatial_dim))
        self.spatial = Encoder(cfg.spatial_dim, cfg.spatial_heads, cfg.spatial_layers, cfg.ff_mult, cfg.dropout)
        nn.init.normal_(self.t_pos, std=0.02)
        nn.init.normal_(self.s_pos, std=0.02)

    def forward(self, feat: torch.Tensor, joints: torch.Tensor) -> torch.Tensor:
        b, t = feat.shape[:2]
        x = self.t_in(torch.cat([feat, joints.reshape(b, t, NUM_JOINTS * 3)], dim=-1))
        # Windows shorter than the configured T (generalization table) use the first t slots.
        x = self.temporal(x + self.t_pos[:t])
        ft = self.t_out(x)  # F_t [B,T,k2]
        # The joint token is Linear([F_t, joint xyz, F_p]); the frame-wide part [F_t, F_p] is
        # the same for all 24 tokens of a frame, so it is projected once per frame and
        # broadcast (identical math, 24x fewer multiply-adds on the widest input).
        frame = self.s_frame(torch.cat([ft, feat], dim=-1)).unsqueeze(2)
        tok = frame + self.s_joint(joints) + self.s_pos
        d = tok.shape[-1]
        tok = self.spatial(tok.reshape(b * t, NUM_JOINTS, d))
        return tok.reshape(b, t, NUM_JOINTS, d)


class TranslationSolver(nn.Module):
    """Skeleton-aware translation: queries from the 24 refined joints, keys/values from the 256
    centred points, -> per-frame bias from the point mean to the SMPL translation."""

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        d = cfg.trans_dim
        self.q_in = MLP([3, d, d], last_act=False)
        self.kv_in = MLP([3, d, d], last_act=False)
        self.j_pos = nn.Parameter(torch.zeros(NUM_JOINTS, d))
        self.att = Attention(d, cfg.trans_heads)
        self.norm = nn.LayerNorm(d)
        self.head = MLP([d, d, 3], last_act=False)
        nn.init.normal_(self.j_pos, std=0.02)

    def tokens(self, points: torch.Tensor) -> torch.Tensor:
        """Per-frame point tokens [..., 256, 3] -> [..., 256, d] (cacheable per frame)."""
        return self.kv_in(points)

    def attend(self, tokens: torch.Tensor, joints: torch.Tensor) -> torch.Tensor:
        b, t, p, d = tokens.shape
        q = self.q_in(joints.reshape(b * t, NUM_JOINTS, 3)) + self.j_pos
        y = self.norm(q + self.att(q, tokens.reshape(b * t, p, d)))
        return self.head(y.mean(dim=1)).reshape(b, t, 3)

    def forward(self, points: torch.Tensor, joints: torch.Tensor) -> torch.Tensor:
        return self.attend(self.tokens(points), joints)


class LiveHPS(nn.Module):
    def __init__(self, cfg: ModelConfig):
        super().__init__()
        self.cfg = cfg
        self.tracker = BodyTracker(cfg)
        f = self.tracker.feature_dim
        self.cpo = STBlock(cfg, f) if cfg.use_cpo else None
        self.cpo_head = nn.Linear(cfg.spatial_dim, 3) if cfg.use_cpo else None
        self.pose_block = STBlock(cfg, f)
        self.pose_head = nn.Linear(cfg.spatial_dim, 6)
        self.pose_frame = (MLP([f + NUM_JOINTS * 3, cfg.pose_mlp, NUM_JOINTS * 6], last_act=False)
                           if cfg.pose_mlp else None)
        self.shape_block = STBlock(cfg, f)
        self.shape_head = MLP([cfg.spatial_dim, cfg.spatial_dim, NUM_BETAS], last_act=False)
        self.trans = TranslationSolver(cfg) if cfg.translation == "solver" else None
        self.register_buffer("identity6d", start_pose_6d(), persistent=False)
        if cfg.root_from_skeleton:
            # R_root maps the template's torso frame onto the predicted one: A(j) A(rest)^T.
            # From the body model file at construction (not a weight), like the start pose.
            self.register_buffer("torso_rest_t", torso_frame(template_joints()).T.contiguous(), persistent=False)
        else:
            self.torso_rest_t = None
        last = self.pose_frame.net[-1] if self.pose_frame is not None else None
        for head in (self.cpo_head, self.pose_head, last):
            if head is not None:  # start from "no correction" / identity rotations
                nn.init.zeros_(head.weight)
                nn.init.zeros_(head.bias)

    def pose6d(self, tokens: torch.Tensor, feat: torch.Tensor, j_ref: torch.Tensor) -> torch.Tensor:
        """The pose solver's output from the pose block's joint tokens [B,t,24,d] and the same
        frames' tracker feature [B,t,C] and refined joints [B,t,24,3] -> [B,t,24,6]."""
        pose6d = self.pose_head(tokens) + self.identity6d
        b, t = feat.shape[:2]
        if self.pose_frame is not None:
            x = torch.cat([feat, j_ref.reshape(b, t, NUM_JOINTS * 3)], dim=-1)
            pose6d = pose6d + self.pose_frame(x).reshape(b, t, NUM_JOINTS, 6)
        if self.torso_rest_t is not None:
            # The root's start is the skeleton's torso turn instead of the fixed upright one.
            # Detached: the root's losses (SMPL joints, vertices, SUCD) would otherwise reach
            # the refined hips and spine through this frame with ~250x the gradient of the
            # refine term and pull them apart (hip separation 339 mm against 228). The
            # refined joints learn from their own loss; the root learns a residual on them.
            base = (torso_frame(j_ref.detach()) @ self.torso_rest_t)[..., :2, :].reshape(b, t, 1, 6)
            root = pose6d[:, :, :1] - self.identity6d[:1] + base
            pose6d = torch.cat([root, pose6d[:, :, 1:]], dim=2)
        return pose6d

    def encode_frames(self, points: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor | None]:
        """Everything that depends on one frame only: [..., 256, 3] -> (PointNet feature
        [..., C], point tokens [..., 256, d] or None for the "average" variant)."""
        tok = self.trans.tokens(points) if self.trans is not None else None
        return self.tracker.encode(points), tok

    def head(self, per_frame: torch.Tensor, tokens: torch.Tensor | None) -> dict[str, torch.Tensor]:
        """The window part: [B,T,C] frame features (+ [B,T,256,d] point tokens) -> outputs."""
        feat, j_track = self.tracker.from_frames(per_frame)
        if self.cpo is not None:
            j_ref = j_track + self.cpo_head(self.cpo(feat, j_track))
        else:
            j_ref = j_track
        pose6d = self.pose6d(self.pose_block(feat, j_ref), feat, j_ref)
        betas = self.shape_head(self.shape_block(feat, j_ref).amax(dim=(1, 2)))
        if self.trans is not None:
            bias = self.trans.attend(tokens, j_ref)
        else:  # "Average" baseline: translation = the point mean
            bias = per_frame.new_zeros(per_frame.shape[0], per_frame.shape[1], 3)
        return {
            "joints": j_ref,
            "pose6d": pose6d,
            "betas": betas,
            "trans_bias": bias,
            "tracker_joints": j_track,
            "feature": feat,
        }

    def forward(self, points: torch.Tensor) -> dict[str, torch.Tensor]:
        return self.head(*self.encode_frames(points))


def count_parameters(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())
