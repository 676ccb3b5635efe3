"""livehps_train.body: hand-computed cases, the committed Rust reference, the open model."""

import math
from pathlib import Path

import numpy as np
import pytest
import torch

from livehps_train import body

ROOT = Path(__file__).resolve().parents[2]
MODEL = ROOT / "models/body/open-body.npz"
REFERENCE = Path(__file__).parent / "data/body_fk_reference.npz"


def test_sixd_is_the_first_two_rows():
    r = body.axis_angle_to_matrix(torch.tensor([0.0, 0.0, math.pi / 2]))
    want = torch.tensor([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    assert torch.allclose(r, want, atol=1e-6)
    assert torch.equal(body.matrix_to_sixd(r), r[:2].reshape(6))
    # Rows (2,0,0) and (1,3,0) Gram-Schmidt to the identity.
    m = body.sixd_to_matrix(torch.tensor([2.0, 0.0, 0.0, 1.0, 3.0, 0.0]))
    assert torch.allclose(m, torch.eye(3), atol=1e-7)
    aa = body.matrix_to_axis_angle(r)
    assert torch.allclose(aa, torch.tensor([0.0, 0.0, math.pi / 2]), atol=1e-6)


def test_round_trips():
    g = torch.Generator().manual_seed(0)
    axis = torch.nn.functional.normalize(torch.randn(500, 3, generator=g), dim=-1)
    ang = torch.rand(500, 1, generator=g) * math.pi
    ang[::5] = math.pi - 1e-3
    ang[1::5] = 1e-6
    r = body.axis_angle_to_matrix(axis * ang)
    assert torch.allclose(r @ r.transpose(-1, -2), torch.eye(3).expand(500, 3, 3), atol=2e-6)
    assert torch.allclose(body.sixd_to_matrix(body.matrix_to_sixd(r)), r, atol=2e-6)
    assert torch.allclose(body.axis_angle_to_matrix(body.matrix_to_axis_angle(r)), r, atol=2e-5)


def _toy(tmp_path, **override):
    """The same toy as tests/body_model.rs: vertex i at joint i, skinned to it."""
    j = np.zeros((24, 3), np.float32)
    for i, p in {0: (0, 0, 0), 1: (0.1, -0.1, 0), 2: (-0.1, -0.1, 0), 3: (0, 0.1, 0),
                 4: (0.1, -0.5, 0), 5: (-0.1, -0.5, 0), 6: (0, 0.2, 0), 7: (0.1, -0.9, 0),
                 8: (-0.1, -0.9, 0), 9: (0, 0.3, 0), 10: (0.1, -0.95, 0.1),
                 11: (-0.1, -0.95, 0.1)}.items():
        j[i] = p
    for i in range(12, 24):
        j[i] = (0.05 * (i - 11), 0.5, 0.0)
    v = np.concatenate([j, [[0.1, -0.3, 0.0]]]).astype(np.float32)
    nv = len(v)
    w = np.zeros((nv, 24), np.float32)
    w[np.arange(24), np.arange(24)] = 1
    w[24, 1] = w[24, 4] = 0.5
    jr = np.zeros((24, nv), np.float32)
    jr[np.arange(24), np.arange(24)] = 1
    sd = np.zeros((nv, 3, 10), np.float32)
    sd[:, 1, 0] = 0.1 * v[:, 1]
    arrays = dict(v_template=v, shapedirs=sd, posedirs=np.zeros((nv, 3, 207), np.float32),
                  J_regressor=jr, weights=w,
                  kintree_table=np.array([body.SMPL_PARENTS, list(range(24))]),
                  f=np.array([[0, 1, 4]], np.int32))
    arrays.update(override)
    arrays = {k: a for k, a in arrays.items() if a is not None}
    path = tmp_path / "toy.npz"
    np.savez(path, **arrays)
    return path, j


def test_hip_rotation_by_hand(tmp_path):
    path, j = _toy(tmp_path)
    m = body.BodyModel(path)
    pose = torch.eye(3).repeat(1, 24, 1, 1)
    pose[0, 1] = body.axis_angle_to_matrix(torch.tensor([0.0, 0.0, math.pi / 2]))
    betas = torch.zeros(1, 10)
    betas[0, 0] = 1.0
    out = m(pose, betas, torch.tensor([[0.0, 1.0, 0.0]]))
    # Shaped: y * 1.1. Hip (0.1, -0.11); knee (0.1, -0.55) swings to hip + (0.44, 0).
    assert torch.allclose(out["joints"][0, 1], torch.tensor([0.1, 0.89, 0.0]), atol=1e-6)
    assert torch.allclose(out["joints"][0, 4], torch.tensor([0.54, 0.89, 0.0]), atol=1e-6)
    assert torch.allclose(out["joints"][0, 5], torch.tensor([-0.1, 0.45, 0.0]), atol=1e-6)
    # The blended vertex (0.1, -0.33) -> hip + (0.22, 0).
    assert torch.allclose(out["vertices"][0, 24], torch.tensor([0.32, 0.89, 0.0]), atol=1e-6)


def test_pose_correctives_by_hand(tmp_path):
    """posedirs feature 0 is R_left_hip[0][0] - 1, as in SMPL and the Rust loader."""
    pd = np.zeros((25, 3, 207), np.float32)
    pd[24, 0, 0] = 0.5
    path, _ = _toy(tmp_path, posedirs=pd)
    m = body.BodyModel(path)
    pose = torch.eye(3).repeat(1, 24, 1, 1)
    pose[0, 1] = body.axis_angle_to_matrix(torch.tensor([0.0, 0.0, math.pi / 2]))
    out = m(pose, torch.zeros(1, 10), torch.zeros(1, 3))
    # (0.1, -0.3) - 0.5 x = (-0.4, -0.3); from the hip (-0.5, -0.2) turns to (0.2, -0.5).
    assert torch.allclose(out["vertices"][0, 24], torch.tensor([0.3, -0.6, 0.0]), atol=1e-6)


def test_bad_files_name_the_file_and_key(tmp_path):
    path, _ = _toy(tmp_path, weights=None)
    with pytest.raises(body.BodyModelError, match=r"toy.npz: key `weights` is missing"):
        body.BodyModel(path)
    path, _ = _toy(tmp_path, J_regressor=np.zeros((24, 7), np.float32))
    with pytest.raises(body.BodyModelError, match=r"toy.npz: key `J_regressor` has shape \[24, 7\]"):
        body.BodyModel(path)
    bad = tmp_path / "junk.npz"
    bad.write_bytes(b"hello")
    with pytest.raises(body.BodyModelError, match="junk.npz"):
        body.BodyModel(bad)


def test_matches_the_rust_reference():
    """training/tests/data/body_fk_reference.npz was written by tests/body_fk_python.rs."""
    ref = np.load(REFERENCE)
    m = body.BodyModel(MODEL)
    t = {k: torch.from_numpy(ref[k]) for k in ("pose", "betas", "trans", "sixd", "mats")}
    with torch.no_grad():
        out = m(t["pose"], t["betas"], t["trans"])
    np.testing.assert_allclose(out["joints"].numpy(), ref["joints"], atol=1e-5, rtol=0)
    np.testing.assert_allclose(out["rotations"].numpy(), ref["rotations"], atol=1e-5, rtol=0)
    np.testing.assert_allclose(out["vertices"][:, ::4].numpy(), ref["vertices_every4"], atol=1e-5, rtol=0)
    np.testing.assert_allclose(body.sixd_to_matrix(t["sixd"]).numpy(), ref["sixd_to_matrix"], atol=1e-5, rtol=0)
    np.testing.assert_allclose(body.matrix_to_sixd(t["mats"]).numpy(), ref["matrix_to_sixd"], atol=1e-6, rtol=0)
    aa = body.matrix_to_axis_angle(t["mats"])
    np.testing.assert_allclose(body.axis_angle_to_matrix(aa).numpy(), ref["axis_angle_to_matrix"], atol=1e-4, rtol=0)


def test_open_model_regressor_is_local_and_translation_invariant():
    """The build solves J_regressor so that it reproduces the joints of every shape (checked
    there against Anny's bone heads); here: rows sum to 1 (moving the mesh moves the joints
    alike), weights are nearly non-negative, and each joint lies inside the body's extent."""
    m = body.BodyModel(MODEL, dtype=torch.float64)
    jr = m.J_regressor
    assert torch.allclose(jr.sum(1), torch.ones(24, dtype=torch.float64), atol=1e-4)
    assert jr.min() > -0.25 and jr.max() < 1.0
    shift = torch.tensor([0.3, -1.0, 2.0], dtype=torch.float64)
    moved = torch.einsum("jv,vc->jc", jr, m.v_template + shift)
    assert torch.allclose(moved, m.j_template + shift, atol=1e-4)
    lo, hi = m.v_template.min(0).values, m.v_template.max(0).values
    assert bool(((m.j_template > lo) & (m.j_template < hi)).all())


def test_open_model_heights():
    m = body.BodyModel(MODEL)
    betas = torch.zeros(5, 10)
    betas[:, 0] = torch.tensor([-2.0, -1.0, 0.0, 1.0, 2.0])
    out = m(torch.eye(3).repeat(5, 24, 1, 1), betas, torch.zeros(5, 3))
    y = out["vertices"][..., 1]
    h = (y.max(1).values - y.min(1).values).tolist()
    assert 1.45 < h[0] < 1.55 and 1.95 < h[4] < 2.05, h
    assert all(b > a for a, b in zip(h, h[1:])), h
