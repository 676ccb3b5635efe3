"""Every metric on hand-made cases whose answers are known in closed form."""

import math

import pytest
import torch

from livehps_train.metrics import SUCD_SCALE, evaluate_frames, geodesic_deg, jitter, mean_distance_mm, sucd_frames
from livehps_train.smpl import axis_angle_to_matrix, load_body

torch.set_num_threads(1)


def test_mean_distance_is_euclidean_in_mm():
    a = torch.zeros(2, 24, 3)
    b = a.clone()
    b[..., 0], b[..., 1] = 0.003, 0.004  # a 3-4-5 triangle: 5 mm
    assert mean_distance_mm(a, b) == pytest.approx(5.0, abs=1e-4)


def test_geodesic_angle_of_known_rotations():
    eye = torch.eye(3)
    for deg in (0.0, 1.0, 30.0, 90.0, 179.0, 180.0):
        r = axis_angle_to_matrix(torch.tensor([0.0, 0.0, math.radians(deg)]))
        assert float(geodesic_deg(r, eye)) == pytest.approx(deg, abs=1e-3)
    # the angle of the relative rotation, not the difference of magnitudes
    r1 = axis_angle_to_matrix(torch.tensor([math.radians(40.0), 0.0, 0.0]))
    r2 = axis_angle_to_matrix(torch.tensor([0.0, math.radians(40.0), 0.0]))
    assert float(geodesic_deg(r1, r2)) > 50.0


def test_sucd_is_one_way_mean_squared_distance():
    verts = torch.zeros(1, 3, 3)
    verts[0, 1] = torch.tensor([10.0, 0, 0])  # vertices far from every point do not count
    verts[0, 2] = torch.tensor([0, 10.0, 0])
    pts = torch.zeros(1, 5, 3)
    pts[0, 0, 0], pts[0, 1, 1], pts[0, 2, 2] = 0.1, 0.2, 0.3
    pts[0, 3:] = 99.0  # zero-padding beyond num_points is ignored
    got = sucd_frames(pts, torch.tensor([3]), verts)
    assert float(got[0]) == pytest.approx((0.01 + 0.04 + 0.09) / 3, rel=1e-5)
    assert math.isnan(float(sucd_frames(pts, torch.tensor([0]), verts)[0]))


def test_jitter_is_zero_for_constant_velocity_and_six_for_unit_cubic():
    fps = 10.0
    t = torch.arange(8) / fps
    lin = torch.zeros(1, 8, 24, 3)
    lin[..., 0] = (2.0 * t)[None, :, None]
    assert jitter(lin, fps) == pytest.approx(0.0, abs=1e-4)
    cub = torch.zeros(1, 8, 24, 3)
    cub[..., 0] = (t**3)[None, :, None]  # third derivative 6 m/s^3
    assert jitter(cub, fps) == pytest.approx(6.0, rel=1e-3)


@pytest.fixture(scope="module")
def body():
    return load_body()


def _params(n=3, seed=0):
    g = torch.Generator().manual_seed(seed)
    aa = torch.randn(n, 24, 3, generator=g) * 0.2
    return {"rotmats": axis_angle_to_matrix(aa), "betas": torch.randn(n, 10, generator=g),
            "trans": torch.randn(n, 3, generator=g)}


def test_perfect_prediction_scores_zero(body):
    p = _params()
    r = evaluate_frames(body, p, p)
    for k in ("J_err_P", "J_err_PS", "J_err_PST", "V_err_P", "V_err_PS", "V_err_PST", "ang_err"):
        assert r[k] == pytest.approx(0.0, abs=1e-3), k


def test_translation_error_shows_only_in_pst(body):
    true = _params()
    pred = dict(true, trans=true["trans"] + torch.tensor([0.03, 0.0, 0.04]))  # 50 mm off
    r = evaluate_frames(body, pred, true)
    assert r["J_err_P"] == pytest.approx(0.0, abs=1e-3) and r["J_err_PS"] == pytest.approx(0.0, abs=1e-3)
    assert r["J_err_PST"] == pytest.approx(50.0, abs=1e-2) and r["V_err_PST"] == pytest.approx(50.0, abs=1e-2)


def test_shape_error_shows_in_ps_not_p(body):
    true = _params()
    pred = dict(true, betas=true["betas"] + 1.0)
    r = evaluate_frames(body, pred, true)
    assert r["J_err_P"] == pytest.approx(0.0, abs=1e-3)
    assert r["V_err_PS"] > 5.0 and r["V_err_PST"] == pytest.approx(r["V_err_PS"], abs=1e-3)


def test_ang_err_uses_global_rotations(body):
    # Turning only the root by 30 degrees turns every joint's GLOBAL rotation by 30 degrees:
    # the paper's Ang Err is 30, an error on local rotations would be 30/24.
    true = _params()
    rot = true["rotmats"].clone()
    rot[:, 0] = axis_angle_to_matrix(torch.tensor([0.0, math.radians(30.0), 0.0])) @ rot[:, 0]
    r = evaluate_frames(body, dict(true, rotmats=rot), true)
    assert r["ang_err"] == pytest.approx(30.0, abs=1e-2)


def test_sucd_through_evaluate_uses_the_predicted_mesh(body):
    true = _params(n=2)
    verts = body(true["rotmats"], true["betas"], true["trans"])["vertices"]
    pts = verts[:, :50].clone()  # points on the true mesh: SUCD 0 for a perfect prediction
    num = torch.tensor([50, 50])
    assert evaluate_frames(body, true, true, pts, num)["sucd"] == pytest.approx(0.0, abs=1e-6)
    # shifting the prediction 1 m away: every point is ~>= 0.5 m from the predicted mesh
    far = dict(true, trans=true["trans"] + torch.tensor([0.0, 0.0, 1.0]))
    assert evaluate_frames(body, far, true, pts, num)["sucd"] > 0.2 * SUCD_SCALE
