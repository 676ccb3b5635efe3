"""ONNX export: one self-contained file that onnxruntime runs with the torch model's numbers,
any batch size, and a static-int8 version from calibration windows."""

import json

import numpy as np
import onnx
import pytest
import torch

from livehps_train.config import preset
from livehps_train.export import OUTPUTS, calibration_windows, export_onnx, quantize_int8, run_onnx
from livehps_train.fixtures import ensure_fixture
from livehps_train.model import LiveHPS

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    torch.manual_seed(0)
    model = LiveHPS(preset("tiny")).eval()
    path = export_onnx(model, tmp_path_factory.mktemp("onnx") / "tiny.onnx")
    return model, path


def test_onnxruntime_matches_torch(exported):
    model, path = exported
    x = np.random.default_rng(0).normal(0, 0.3, (2, model.cfg.T, 256, 3)).astype(np.float32)
    got = run_onnx(path, x)
    with torch.no_grad():
        want = model(torch.from_numpy(x))
    for k in OUTPUTS:
        assert got[k].shape == tuple(want[k].shape), k
        np.testing.assert_allclose(got[k], want[k].numpy(), atol=1e-4, rtol=0, err_msg=k)


def test_single_file_with_the_documented_interface(exported):
    model, path = exported
    assert not list(path.parent.glob("*.data"))
    m = onnx.load(str(path))
    assert [i.name for i in m.graph.input] == ["points"]
    dims = [d.dim_value or d.dim_param for d in m.graph.input[0].type.tensor_type.shape.dim]
    assert dims == ["B", model.cfg.T, 256, 3]
    assert [o.name for o in m.graph.output] == OUTPUTS
    meta = {p.key: p.value for p in m.metadata_props}
    assert json.loads(meta["livehps_config"])["T"] == model.cfg.T
    ops = {n.op_type for n in m.graph.node}
    # onnx_rewrite.py: softmax and the point max-pool as MaxPool + element-wise ops for tract.
    assert {"GRU", "MatMul", "MaxPool", "Exp"} <= ops and "Softmax" not in ops


def test_int8_static_quantization_runs_close_to_f32(exported, tmp_path_factory):
    model, path = exported
    data = ensure_fixture(tmp_path_factory.getbasetemp() / "fixture")
    wins = calibration_windows(data, model.cfg.T, 8)
    q = quantize_int8(path, path.with_name("tiny-int8.onnx"), wins)
    ops = {n.op_type for n in onnx.load(str(q)).graph.node}
    assert "QuantizeLinear" in ops and "DequantizeLinear" in ops
    f32 = run_onnx(path, wins[0])
    i8 = run_onnx(q, wins[0])
    err = np.linalg.norm(f32["joints"] - i8["joints"], axis=-1).mean()
    assert err < 0.02, err  # metres, on calibration-like input


def test_split_encoder_and_newest_frame_heads_reproduce_the_one_file_model(exported, tmp_path):
    import onnxruntime as ort

    from livehps_train.export import POSE_OUTPUTS, export_split, stream_paths

    model, path = exported
    enc, head, pose = export_split(model, *stream_paths(tmp_path / "m.onnx"))
    assert [p.name for p in (enc, head, pose)] == ["m.encoder.onnx", "m.head.onnx", "m.posehead.onnx"]
    T = model.cfg.T
    x = np.random.default_rng(3).normal(0, 0.3, (2, T, 256, 3)).astype(np.float32)
    e = ort.InferenceSession(str(enc), providers=["CPUExecutionProvider"])
    feat, tok = e.run(None, {"points": x.reshape(2 * T, 256, 3)})  # frame by frame, as cached
    feeds = {"frame_feature": feat.reshape(2, T, -1),
             "point_tokens": tok.reshape(2, T, 256, -1)[:, -1:]}  # the newest frame's only
    whole = run_onnx(path, x)
    outs = ort.InferenceSession(str(head), providers=["CPUExecutionProvider"]).run(OUTPUTS, feeds)
    for k, v in zip(OUTPUTS, outs):
        want = whole[k] if k == "betas" else whole[k][:, -1:]
        assert v.shape == want.shape, k
        np.testing.assert_allclose(v, want, atol=1e-4, rtol=0, err_msg=k)
    outs = ort.InferenceSession(str(pose), providers=["CPUExecutionProvider"]).run(POSE_OUTPUTS, feeds)
    for k, v in zip(POSE_OUTPUTS, outs):
        np.testing.assert_allclose(v, whole[k][:, -1:], atol=1e-4, rtol=0, err_msg=k)


def test_tract_rewrite_keeps_the_math(exported):
    """The rewritten graph (what export writes) against the torch model on a batch of 3 and
    inputs far from zero, where an unstabilised softmax would overflow."""
    model, path = exported
    x = np.random.default_rng(5).normal(0, 3.0, (3, model.cfg.T, 256, 3)).astype(np.float32)
    got = run_onnx(path, x)
    with torch.no_grad():
        want = model(torch.from_numpy(x))
    for k in OUTPUTS:
        assert np.isfinite(got[k]).all(), k
        np.testing.assert_allclose(got[k], want[k].numpy(), atol=1e-4, rtol=1e-4, err_msg=k)
