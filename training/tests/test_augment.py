"""Augmentations keep the labels consistent with the body model: FK(pose, betas) + trans must
still give the (transformed) joints, and the points must move with the person."""

import numpy as np
import pytest
import torch

from livehps_train.batches import Windows, augment_heading, augment_mirror
from livehps_train.data import load_split
from livehps_train.fixtures import ensure_fixture
from livehps_train.smpl import load_body

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def batch(tmp_path_factory):
    d = ensure_fixture(tmp_path_factory.getbasetemp() / "fixture")
    return Windows(load_split(d, "train"), 8).random_batch(np.random.default_rng(0), 4)


def _fk_error(body, b):
    B, T = b["trans"].shape[:2]
    o = body(b["rotmats"].reshape(B * T, 24, 3, 3), b["betas"].repeat_interleave(T, 0),
             b["trans"].reshape(B * T, 3), with_vertices=False)
    return float((o["joints"] - b["joints"].reshape(B * T, 24, 3)).abs().max())


@pytest.mark.parametrize("aug", ["heading", "mirror"])
def test_augmented_labels_match_forward_kinematics(batch, aug):
    body = load_body()
    assert _fk_error(body, batch) < 1e-4
    rng = np.random.default_rng(1)
    a = augment_heading(batch, body, rng) if aug == "heading" else augment_mirror(batch, body, rng, p=1.0)
    assert _fk_error(body, a) < 1e-3  # mirror: the template is symmetric to ~0.1 mm
    # the person's points stay where the person is: near the new pelvis
    pelvis = a["joints"][:, :, 0]
    dist = (a["points"] + a["loc"][:, :, None] - pelvis[:, :, None]).norm(dim=-1)
    assert float(dist.median()) < 0.6
    if aug == "mirror":  # left and right swapped: the left hip is now where the right one was
        torch.testing.assert_close(a["joints"][..., 1, 1], -batch["joints"][..., 2, 1])
