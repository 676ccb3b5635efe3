"""Model presets. Widths and T are configuration, not constants: the ONNX file carries them and
the Rust side reads them from the model.

`paper` reproduces the sizes of the authors' released inference code (SYSTEM.md "Method").
`edge` keeps every block of the design with smaller widths, chosen by measured latency
(training/README.md has the numbers). `tiny` exists only so tests run in seconds.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

NUM_JOINTS = 24
NUM_BETAS = 10
NUM_POINTS = 256  # N_fps in the paper


@dataclass
class ModelConfig:
    T: int = 32
    pointnet: list[int] = field(default_factory=lambda: [64, 128, 1024])  # after the xyz input
    gru_hidden: int = 512  # per direction; the tracker feature F_p is 2 * gru_hidden wide
    tracker_mlp: list[int] = field(default_factory=lambda: [512, 256])  # then -> 72
    temporal_dim: int = 1024
    temporal_layers: int = 2
    temporal_heads: int = 8
    temporal_out: int = 256  # k2: width of F_t
    spatial_dim: int = 512  # k3
    spatial_layers: int = 2
    spatial_heads: int = 8
    ff_mult: int = 4  # transformer feed-forward width = ff_mult * d_model
    trans_dim: int = 128  # skeleton-aware translation solver (cross-attention width)
    trans_heads: int = 4
    dropout: float = 0.0
    # LayerNorm inside the tracker's PointNet and joint decoder (layers.MLP): not in the
    # released code (its PointNet has none), on in `edge`, where the CPU budget needs it.
    point_norm: bool = False
    # Hidden width of the pose solver's frame-level path (0: off, as in the released code): an
    # MLP on [F_p, refined joints] of the frame -> 24 x 6D, added to the joint-token head.
    # At `edge` widths every joint token is only spatial_dim (32) wide, and the whole-body
    # facing (joint 0) must be read across tokens by the spatial attention; at an equal CPU
    # training budget the LIP baseline's frame-wide decoder learned it faster (root error
    # 54 vs 83 deg). This path gives the solver the same frame-wide view; its cost is one
    # small MLP per frame (~50k multiply-adds).
    pose_mlp: int = 0
    # The global orientation (joint 0) as a residual on the refined skeleton's own torso frame
    # (hip axis and hip-centre -> spine1, relative to the template's), instead of on a fixed
    # upright pose: the joints already say which way the body faces (at an equal budget,
    # the torso frame of the refined joints was 50 deg off the true root, the pose head's
    # root 70 deg).
    root_from_skeleton: bool = False
    arch: str = "livehps"  # or "lip": the LIP LiDAR-branch baseline (baselines.py)
    # Ablations of the paper's table (the model is otherwise identical):
    use_cpo: bool = True  # False: "w/o CPO", the tracker joints go straight to the solver
    translation: str = "solver"  # "solver" (skeleton-aware) or "average" (bias = 0)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "ModelConfig":
        names = {f.name for f in dataclasses.fields(cls)}
        return cls(**{k: v for k, v in d.items() if k in names})


PRESETS: dict[str, ModelConfig] = {
    "paper": ModelConfig(),
    # Widths picked by onnxruntime latency on 1 thread of this (shared) 2-core box, see
    # training/README.md "edge latency".
    "edge": ModelConfig(
        pointnet=[32, 64, 128],
        gru_hidden=64,
        tracker_mlp=[128, 128],
        temporal_dim=64,
        temporal_layers=2,
        temporal_heads=4,
        temporal_out=32,
        spatial_dim=32,
        spatial_layers=2,
        spatial_heads=4,
        ff_mult=2,
        trans_dim=32,
        trans_heads=2,
        point_norm=True,
        pose_mlp=128,
        root_from_skeleton=True,
    ),
    "tiny": ModelConfig(
        T=8,
        pointnet=[16, 32],
        gru_hidden=16,
        tracker_mlp=[32],
        temporal_dim=32,
        temporal_layers=1,
        temporal_heads=2,
        temporal_out=16,
        spatial_dim=16,
        spatial_layers=1,
        spatial_heads=2,
        trans_dim=16,
        trans_heads=2,
        point_norm=True,
        pose_mlp=16,
        root_from_skeleton=True,
    ),
}


def preset(name: str, **overrides) -> ModelConfig:
    if name not in PRESETS:
        raise ValueError(f"unknown preset {name!r}; choose one of {sorted(PRESETS)}")
    return dataclasses.replace(PRESETS[name], **overrides)
