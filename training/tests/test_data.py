"""The preprocessing the Rust inference must reproduce bit for bit, on hand-made inputs, and
the loader on a fixture dataset in the simulator's format."""

import numpy as np
import pytest

from livehps_train.data import DatasetError, centre, fps_batch, fps_indices, load_split, preprocess_window
from livehps_train.fixtures import ensure_fixture


def test_fewer_points_than_samples_tile_in_stored_order():
    q = np.arange(15, dtype=np.float32).reshape(5, 3)
    assert fps_indices(q, 12).tolist() == [0, 1, 2, 3, 4, 0, 1, 2, 3, 4, 0, 1]


def test_fps_on_a_line_picks_ends_then_middles():
    # x = 0..10: start at index 0, farthest is 10, then 5, then the first of the tied 2/3
    # (2.5 from both ends is impossible; 2 and 8... distances to {0,10,5}: 2->2, 3->2, 7->2, 8->2)
    q = np.zeros((11, 3), np.float32)
    q[:, 0] = np.arange(11)
    idx = fps_indices(q, 4)
    assert idx.tolist() == [0, 10, 5, 2]  # ties (2, 3, 7, 8 all at distance 2): lowest index


def test_fps_ties_go_to_the_lowest_index():
    # unit square corners: from corner 0, corners 1 and 3 are at distance 1, corner 2 at sqrt 2
    q = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0.5, 0.5, 0]], np.float32)
    assert fps_indices(q, 3).tolist() == [0, 2, 1]


def test_centre_uses_the_valid_points_only():
    p = np.zeros((6, 3), np.float32)
    p[:4] = [[1, 2, 3], [3, 2, 1], [1, 0, 1], [3, 0, 3]]
    p[4:] = 99.0  # padding beyond num_points must not move the mean
    q, mean = centre(p, 4)
    np.testing.assert_array_equal(mean, [2, 1, 2])
    np.testing.assert_array_equal(q.mean(0), [0, 0, 0])


def test_window_output_is_centred_and_empty_frames_copy_loc():
    rng = np.random.default_rng(1)
    T, P = 4, 400
    pts = rng.normal(size=(T, P, 3)).astype(np.float32) + np.array([5, 0, 1], np.float32)
    num = np.array([0, 400, 100, 0])
    out, loc, idx = preprocess_window(pts, num)
    assert out.shape == (4, 256, 3)
    np.testing.assert_array_equal(out[0], 0)
    np.testing.assert_array_equal(loc[0], loc[1])  # no earlier frame: the next non-empty one
    np.testing.assert_array_equal(loc[3], loc[2])  # earlier non-empty frame wins
    np.testing.assert_allclose(loc[1], pts[1].astype(np.float64).mean(0), atol=1e-6)
    assert len(set(idx[1].tolist())) == 256  # FPS picks distinct points
    assert idx[2].tolist() == [i % 100 for i in range(256)]
    np.testing.assert_array_equal(out[1], pts[1, idx[1]] - loc[1])


def test_batched_fps_equals_the_per_frame_definition():
    rng = np.random.default_rng(2)
    q = rng.normal(size=(3, 700, 3)).astype(np.float32)
    n = np.array([700, 300, 257])
    got = fps_batch(q, n)
    for f in range(3):
        assert got[f].tolist() == fps_indices(q[f, : n[f]]).tolist()


@pytest.fixture(scope="module")
def fixture_dir(tmp_path_factory):
    return ensure_fixture(tmp_path_factory.getbasetemp() / "fixture")


def test_loader_reads_the_simulator_format(fixture_dir):
    d = load_split(fixture_dir, "train")
    n, T = d["num_points"].shape
    assert d["points"].shape == (n, T, 256, 3)
    assert d["joints"].shape == (n, T, 24, 3) and d["betas"].shape == (n, 10)
    # FPS spreads samples evenly, so their mean stays near the raw mean (the centre)
    assert np.abs(d["points"].mean(2)).max() < 0.1
    # loc is where the person is (2-12 m away in the fixture), not the sensor origin
    assert (np.linalg.norm(d["loc"], axis=-1) > 1.5).all()
    # the VAD vertices lie near the points they were matched to (1 cm noise, ~2 cm spacing)
    assert np.abs(d["vertex_points"] - d["points"]).max() < 0.15
    assert set(d["subject"].tolist()) <= {0, 1, 2, 3}
    assert set(load_split(fixture_dir, "test")["subject"].tolist()) == {5}


def test_loader_reports_a_missing_manifest(tmp_path):
    with pytest.raises(DatasetError, match="manifest.json"):
        load_split(tmp_path, "train")
