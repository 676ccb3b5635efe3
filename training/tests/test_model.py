"""The pose solver's skeleton-initialised global orientation (ModelConfig.root_from_skeleton)."""

import torch

from livehps_train.baselines import build_model
from livehps_train.body import axis_angle_to_matrix, sixd_to_matrix
from livehps_train.config import preset
from livehps_train.model import template_joints, torso_frame
from livehps_train.smpl import load_body


def _geodesic_deg(a, b):
    c = (((a.transpose(-1, -2) @ b).diagonal(dim1=-1, dim2=-2).sum(-1) - 1) / 2).clamp(-1, 1)
    return torch.rad2deg(torch.acos(c))


def test_torso_frame_recovers_the_global_orientation_of_a_rest_body():
    """Joints of the mean body in its rest pose, turned by a random global orientation and
    shifted: torso_frame(j) A(rest)^T is that orientation (what the untrained root starts at)."""
    torch.manual_seed(0)
    body = load_body()
    n = 16
    pose = torch.eye(3).repeat(n, 24, 1, 1)
    pose[:, 0] = axis_angle_to_matrix(torch.randn(n, 3))
    j = body(pose, torch.zeros(n, 10), torch.randn(n, 3), with_vertices=False)["joints"]
    rest_t = torso_frame(template_joints()).T
    err = _geodesic_deg(torso_frame(j) @ rest_t, pose[:, 0])
    assert float(err.max()) < 0.1  # degrees; acos near 1 in float32
    # Left and right hips swapped (a mirrored skeleton) is a half-turn about the body's up axis.
    flip = j.clone()
    flip[:, [1, 2]] = j[:, [2, 1]]
    assert float(_geodesic_deg(torso_frame(flip) @ rest_t, pose[:, 0]).min()) > 150.0


def test_untrained_model_root_follows_the_refined_skeleton():
    """With the heads at their zero init, the root rotation the model outputs is the turn of its
    own refined joints' torso frame; the other joints stay at identity."""
    torch.manual_seed(0)
    model = build_model(preset("tiny")).eval()
    with torch.no_grad():
        out = model(torch.randn(2, 8, 256, 3) * 0.3)
    r = sixd_to_matrix(out["pose6d"])
    want = torso_frame(out["joints"]) @ torso_frame(template_joints()).T
    assert float(_geodesic_deg(r[:, :, 0], want).max()) < 0.1
    assert float(_geodesic_deg(r[:, :, 1:], torch.eye(3)).max()) < 0.1
