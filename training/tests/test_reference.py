"""The reference rows and the diagnosis (issue 17): the mean pose is the training windows'
mean, the nearest neighbour reads a pose off the points given the true root, the root
statistics count front/back flips, and the diagnosis accounts for every frame."""

import math

import numpy as np
import pytest
import torch

from livehps_train.batches import Windows
from livehps_train.config import preset
from livehps_train.data import load_split
from livehps_train.diagnose import BANDS, breakdown, diagnose
from livehps_train.evaluate import predict
from livehps_train.fixtures import ensure_fixture
from livehps_train.model import LiveHPS
from livehps_train.reference import MeanPose, nearest_neighbour_predict, root_errors
from livehps_train.smpl import load_body, sixd_to_matrix

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def fixture_dir(tmp_path_factory):
    return ensure_fixture(tmp_path_factory.getbasetemp() / "fixture")


def _rz(a: float) -> torch.Tensor:
    c, s = math.cos(a), math.sin(a)
    return torch.tensor([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def test_root_errors_count_front_back_flips():
    # Upright bodies (SMPL's y up turned onto the world's z) facing different ways.
    rx = torch.tensor([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
    base = torch.stack([_rz(0.1 * k) @ rx for k in range(10)])
    same = root_errors(base, base)
    assert same["root_err_mean"] < 1e-3 and same["heading_flip_share"] == 0.0
    # Half the frames turned by 180 degrees about the vertical: half are flips of 180 degrees.
    turned = base.clone()
    turned[:5] = _rz(math.pi) @ base[:5]
    r = root_errors(turned, base)
    assert r["heading_flip_share"] == pytest.approx(0.5)
    assert r["root_err_mean"] == pytest.approx(90.0, abs=0.1)


def test_mean_pose_is_a_rotation_and_ignores_the_input(fixture_dir):
    body = load_body()
    cfg = preset("tiny")
    w = Windows(load_split(fixture_dir, "train"), cfg.T)
    m = MeanPose.fit(cfg, w, body, batches=4, batch=4)
    rot = sixd_to_matrix(m.p6)
    eye = torch.eye(3).expand(24, 3, 3)
    assert torch.allclose(rot @ rot.transpose(-1, -2), eye, atol=1e-5)
    a = m(torch.zeros(2, cfg.T, 256, 3))
    b = m(torch.randn(2, cfg.T, 256, 3))
    for k in a:
        assert torch.equal(a[k], b[k]), k


def test_nearest_neighbour_with_the_test_poses_as_candidates_finds_them(fixture_dir):
    """When the candidates hold every test pose, the lookup (true root, true shape) must find
    a pose at least as close to the points as the true one: its pose error is small."""
    body = load_body()
    T = preset("tiny").T
    test = Windows(load_split(fixture_dir, "test"), T)
    pred, true = nearest_neighbour_predict(body, test, test, candidates=256, vertices=200)
    res = breakdown(body, pred, true)
    mean = MeanPose.fit(preset("tiny"), test, body, batches=4, batch=4)
    pm, tm, _, _ = predict(mean, body, test)
    assert res["all"]["J_err_P"] < 0.5 * breakdown(body, pm, tm)["all"]["J_err_P"]


def test_diagnosis_covers_every_band_joint_and_reference_row(fixture_dir):
    torch.manual_seed(0)
    res = diagnose(LiveHPS(preset("tiny")), load_body(), str(fixture_dir), train_limit=4, nn_limit=2)
    for key in ("model", "train_subjects", "mean_pose", "nearest_neighbour_true_root", "model_on_nn_frames"):
        assert key in res, key
        assert math.isfinite(res[key]["all"]["J_err_PST"])
    m = res["model"]
    assert len(m["per_joint_PST_mm"]) == 24
    assert {f"{lo:g}-{hi:g} m" for lo, hi in BANDS} <= set(m)
    # The bands partition the 2-35 m frames.
    parts = sum(m[f"{lo:g}-{hi:g} m"]["frames"] for lo, hi in BANDS[:-1])
    assert parts == m["2-35 m"]["frames"]
    assert 0.0 <= m["root"]["heading_flip_share"] <= 1.0
    assert np.isfinite(m["root"]["root_err_median"])
