"""ONNX export (SYSTEM.md "Files: Model") and int8 static quantization.

One self-contained .onnx file (weights inline, no .onnx.data), opset 17, made by torch's
TorchScript exporter: it writes nn.GRU as one ONNX GRU node and our attention as
MatMul/Softmax, all of which tract-onnx 0.23 loads (DEPENDENCIES.md). The batch axis is
dynamic so the daemon can batch tracks; T is fixed by the model (read it from the input shape).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch
from torch import nn

from .model import LiveHPS

INPUT = "points"
OUTPUTS = ["joints", "pose6d", "betas", "trans_bias"]
OPSET = 17


class _Deploy(nn.Module):
    """The four deploy outputs only (training extras are dropped from the graph)."""

    def __init__(self, model: LiveHPS):
        super().__init__()
        self.model = model

    def forward(self, points: torch.Tensor):
        out = self.model(points)
        return tuple(out[k] for k in OUTPUTS)


def export_onnx(model: LiveHPS, path: str | Path, batch: int = 1) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    model = model.eval()
    dummy = torch.zeros(batch, model.cfg.T, 256, 3)
    with torch.no_grad():
        torch.onnx.export(
            _Deploy(model),
            (dummy,),
            str(path),
            input_names=[INPUT],
            output_names=OUTPUTS,
            dynamic_axes={INPUT: {0: "B"}, **{k: {0: "B"} for k in OUTPUTS}},
            opset_version=OPSET,
            dynamo=False,
            do_constant_folding=True,
        )
    import onnx

    m = onnx.load(str(path))
    onnx.checker.check_model(m)
    # Record the preset in the file so a reader can tell widths without guessing.
    meta = m.metadata_props.add()
    meta.key, meta.value = "livehps_config", json.dumps(model.cfg.to_dict())
    onnx.save(m, str(path), save_as_external_data=False)
    return path


class _Calibration:
    """CalibrationDataReader over a list of [1,T,256,3] float32 windows."""

    def __init__(self, windows: list[np.ndarray]):
        self._it = iter(windows)

    def get_next(self):
        w = next(self._it, None)
        return None if w is None else {INPUT: w.astype(np.float32)}

    def rewind(self):  # pragma: no cover - onnxruntime may call it in newer versions
        pass


def quantize_int8(f32_path: str | Path, int8_path: str | Path, windows: list[np.ndarray]) -> Path:
    """Static QDQ int8 (weights per-channel int8, activations uint8) calibrated on real
    training windows. MinMax calibration: the windows are already representative."""
    from onnxruntime.quantization import CalibrationMethod, QuantFormat, QuantType, quantize_static

    int8_path = Path(int8_path)
    quantize_static(
        str(f32_path),
        str(int8_path),
        _Calibration(windows),
        quant_format=QuantFormat.QDQ,
        activation_type=QuantType.QUInt8,
        weight_type=QuantType.QInt8,
        per_channel=True,
        calibrate_method=CalibrationMethod.MinMax,
        # The GRU stays f32: onnxruntime's QDQ for recurrent ops is not supported by tract.
        op_types_to_quantize=["MatMul", "Gemm", "Conv"],
    )
    return int8_path


def run_onnx(path: str | Path, points: np.ndarray, threads: int = 1) -> dict[str, np.ndarray]:
    import onnxruntime as ort

    so = ort.SessionOptions()
    so.intra_op_num_threads = threads
    so.inter_op_num_threads = 1
    sess = ort.InferenceSession(str(path), so, providers=["CPUExecutionProvider"])
    outs = sess.run(OUTPUTS, {INPUT: points.astype(np.float32)})
    return dict(zip(OUTPUTS, outs))


def calibration_windows(data_dir, T: int, n: int, seed: int = 0) -> list[np.ndarray]:
    """n training windows [1,T,256,3] (seeded random sequences and offsets): int8 ranges must
    come from the input distribution the daemon sees, not from random tensors."""
    from .batches import Windows
    from .data import load_split

    from .batches import canonicalize

    w = Windows(load_split(data_dir, "train"), T)
    b = canonicalize(w.random_batch(np.random.default_rng(seed), n), None)
    return [b["points"][i : i + 1].numpy() for i in range(n)]


# ---------------------------------------------------------------- streaming split

SPLIT_ENCODER_OUTPUTS = ["frame_feature", "point_tokens"]


class _Encoder(nn.Module):
    def __init__(self, model: LiveHPS):
        super().__init__()
        self.model = model

    def forward(self, points: torch.Tensor):
        return self.model.encode_frames(points)


class _Head(nn.Module):
    def __init__(self, model: LiveHPS):
        super().__init__()
        self.model = model

    def forward(self, frame_feature: torch.Tensor, point_tokens: torch.Tensor):
        out = self.model.head(frame_feature, point_tokens)
        return tuple(out[k] for k in OUTPUTS)


def export_split(model: LiveHPS, encoder_path: str | Path, head_path: str | Path) -> tuple[Path, Path]:
    """The same network as two files for a streaming daemon: the per-frame encoder
    (`points [N,256,3]` -> `frame_feature [N,C]`, `point_tokens [N,256,d]`), run once per new
    frame and cached, and the window head (`frame_feature [B,T,C]`, `point_tokens
    [B,T,256,d]` -> the four outputs of the one-file model). Only for the skeleton-aware
    translation (the "average" variant has no point tokens)."""
    import onnx

    if model.trans is None:
        raise ValueError("export_split needs the skeleton-aware translation solver")
    model = model.eval()
    enc_path, head_path = Path(encoder_path), Path(head_path)
    pts = torch.zeros(1, 256, 3)
    with torch.no_grad():
        feat, tok = model.encode_frames(pts)
        torch.onnx.export(_Encoder(model), (pts,), str(enc_path), input_names=[INPUT],
                          output_names=SPLIT_ENCODER_OUTPUTS, opset_version=OPSET, dynamo=False,
                          dynamic_axes={INPUT: {0: "N"}, **{k: {0: "N"} for k in SPLIT_ENCODER_OUTPUTS}})
        T = model.cfg.T
        f = feat[:, None].expand(1, T, feat.shape[-1]).contiguous()
        k = tok[:, None].expand(1, T, *tok.shape[1:]).contiguous()
        torch.onnx.export(_Head(model), (f, k), str(head_path), input_names=SPLIT_ENCODER_OUTPUTS,
                          output_names=OUTPUTS, opset_version=OPSET, dynamo=False,
                          dynamic_axes={**{n: {0: "B"} for n in SPLIT_ENCODER_OUTPUTS}, **{n: {0: "B"} for n in OUTPUTS}})
    for p in (enc_path, head_path):
        m = onnx.load(str(p))
        onnx.checker.check_model(m)
        meta = m.metadata_props.add()
        meta.key, meta.value = "livehps_config", json.dumps(model.cfg.to_dict())
        onnx.save(m, str(p), save_as_external_data=False)
    return enc_path, head_path
