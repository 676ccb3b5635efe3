"""The evaluation tables (main, input length, points on the body) run end to end on the
fixture and account for every test frame."""

import math

import pytest
import torch

from livehps_train.config import preset
from livehps_train.evaluate import evaluate_run, markdown_table
from livehps_train.fixtures import ensure_fixture
from livehps_train.model import LiveHPS
from livehps_train.smpl import load_body

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def fixture_dir(tmp_path_factory):
    return ensure_fixture(tmp_path_factory.getbasetemp() / "fixture")


def test_tables_have_every_length_and_point_bin(fixture_dir):
    torch.manual_seed(0)
    res = evaluate_run(LiveHPS(preset("tiny")), load_body(), fixture_dir)
    assert list(res["lengths"]) == ["1", "4", "8"]
    assert list(res["points"]) == ["0-100", "100-200", "200-300", "300-1000", ">1000"]
    assert sum(r["frames"] for r in res["points"].values()) == res["main"]["frames"]
    for k in ("J_err_PST", "V_err_PST", "ang_err", "sucd", "jitter"):
        assert math.isfinite(res["main"][k]), k
    assert "| J/V Err(PST) |" in markdown_table({"x": res["main"]})
