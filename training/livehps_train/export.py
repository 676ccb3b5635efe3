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
    _finish(path, model, {INPUT: np.zeros((batch, model.cfg.T, 256, 3), np.float32)})
    return path


def _finish(path: Path, model: LiveHPS, feeds: dict[str, np.ndarray]) -> None:
    """Rewrites the graph into ops tract runs fast (onnx_rewrite.py, same math), checks it and
    records the preset in the file so a reader can tell widths without guessing."""
    import onnx

    from .onnx_rewrite import rewrite_for_tract

    m = rewrite_for_tract(onnx.load(str(path)), feeds)
    onnx.checker.check_model(m)
    meta = m.metadata_props.add()
    meta.key, meta.value = "livehps_config", json.dumps(model.cfg.to_dict())
    onnx.save(m, str(path), save_as_external_data=False)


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
    # onnxruntime's quantizer leaves shape hints (value_info, with the symbolic batch) on the
    # Q/DQ outputs that tract 0.23 fails to unify ("Failed analyse ... QuantizeLinear"); the
    # graph is complete without them.
    import onnx

    m = onnx.load(str(int8_path))
    del m.graph.value_info[:]
    onnx.save(m, str(int8_path), save_as_external_data=False)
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


def _st_block_newest(block, feat: torch.Tensor, joints: torch.Tensor) -> torch.Tensor:
    """STBlock.forward (model.py) with the spatial part for the newest frame only: the
    temporal attention still runs over the whole window, the 24-joint attention (which is
    per frame) only where an output is read. Returns [B,1,24,spatial_dim]. It repeats
    STBlock's steps, so export_split checks it against the full block on every export."""
    b, t = feat.shape[:2]
    x = block.t_in(torch.cat([feat, joints.reshape(b, t, -1)], dim=-1))
    x = block.temporal(x + block.t_pos[:t])
    ft = block.t_out(x[:, -1:])
    frame = block.s_frame(torch.cat([ft, feat[:, -1:]], dim=-1)).unsqueeze(2)
    tok = frame + block.s_joint(joints[:, -1:]) + block.s_pos
    d = tok.shape[-1]
    return block.spatial(tok.reshape(b, -1, d)).reshape(b, 1, -1, d)


class _NewestHead(nn.Module):
    """LiveHPS.head for a streaming daemon that publishes the newest frame of each window:
    the tracker GRU, the CPO and the temporal attention of every block still see all T
    frames (each frame's refined joints feed the pose block's temporal attention), the shape
    head still pools the whole window; the pose block's spatial attention and the
    translation cross-attention run for the newest frame only, so the head takes only that
    frame's point tokens. Outputs keep the one-file names with T = 1 where per frame."""

    def __init__(self, model: LiveHPS, betas: bool = True):
        super().__init__()
        self.model = model
        self.betas = betas

    def forward(self, frame_feature: torch.Tensor, point_tokens: torch.Tensor):
        m = self.model
        feat, j_track = m.tracker.from_frames(frame_feature)
        j_ref = j_track + m.cpo_head(m.cpo(feat, j_track)) if m.cpo is not None else j_track
        pose6d = m.pose6d(_st_block_newest(m.pose_block, feat, j_ref), feat[:, -1:], j_ref[:, -1:])
        bias = m.trans.attend(point_tokens, j_ref[:, -1:])
        if not self.betas:  # the pose head: no shape block (a third of the head's work)
            return j_ref[:, -1:], pose6d, bias
        betas = m.shape_head(m.shape_block(feat, j_ref).amax(dim=(1, 2)))
        return j_ref[:, -1:], pose6d, betas, bias


POSE_OUTPUTS = ["joints", "pose6d", "trans_bias"]


def stream_paths(one_file: str | Path) -> tuple[Path, Path, Path]:
    """Where the daemon looks for the streaming files of NAME.onnx (src/pipeline/mod.rs,
    `split_pair`): NAME.encoder.onnx, NAME.head.onnx, NAME.posehead.onnx."""
    p = Path(one_file)
    return tuple(p.with_name(f"{p.stem}.{k}.onnx") for k in ("encoder", "head", "posehead"))


def export_split(model: LiveHPS, encoder_path: str | Path, head_path: str | Path,
                 pose_head_path: str | Path | None = None) -> tuple[Path, ...]:
    """The same network as two files for a streaming daemon: the per-frame encoder
    (`points [N,256,3]` -> `frame_feature [N,C]`, `point_tokens [N,256,d]`), run once per new
    frame and cached, and the newest-frame head (`frame_feature [B,T,C]` of the window and
    `point_tokens [B,1,256,d]` of its newest frame -> `joints [B,1,24,3]`, `pose6d [B,1,24,6]`,
    `betas [B,10]`, `trans_bias [B,1,3]`: the one-file model's outputs for the newest frame),
    and optionally the same head without the shape block (`pose_head_path`: no `betas`), which
    the daemon runs on the scans where a track's shape is not due (betas are fused over a
    track's life anyway). Only for the skeleton-aware translation (the "average" variant has
    no point tokens)."""
    if model.trans is None:
        raise ValueError("export_split needs the skeleton-aware translation solver")
    model = model.eval()
    enc_path, head_path = Path(encoder_path), Path(head_path)
    T = model.cfg.T
    g = torch.Generator().manual_seed(0)
    pts = torch.randn(2, T, 256, 3, generator=g) * 0.3
    with torch.no_grad():
        feat, tok = model.encode_frames(pts)
        whole = model.head(feat, tok)
        newest = _NewestHead(model)(feat, tok[:, -1:])
        # The newest-frame head repeats STBlock's steps: refuse to export if they drifted.
        for k, v in zip(OUTPUTS, newest):
            w = whole[k] if k == "betas" else whole[k][:, -1:]
            err = float((v - w).abs().max())
            if err > 1e-5:
                raise RuntimeError(f"newest-frame head differs from LiveHPS.head on {k} by {err}")
        one = pts[0, :1]
        torch.onnx.export(_Encoder(model), (one,), str(enc_path), input_names=[INPUT],
                          output_names=SPLIT_ENCODER_OUTPUTS, opset_version=OPSET, dynamo=False,
                          dynamic_axes={INPUT: {0: "N"}, **{k: {0: "N"} for k in SPLIT_ENCODER_OUTPUTS}})
        f, k = feat[:1], tok[:1, -1:]
        torch.onnx.export(_NewestHead(model), (f, k), str(head_path), input_names=SPLIT_ENCODER_OUTPUTS,
                          output_names=OUTPUTS, opset_version=OPSET, dynamo=False,
                          dynamic_axes={**{n: {0: "B"} for n in SPLIT_ENCODER_OUTPUTS}, **{n: {0: "B"} for n in OUTPUTS}})
        if pose_head_path is not None:
            torch.onnx.export(_NewestHead(model, betas=False), (f, k), str(pose_head_path),
                              input_names=SPLIT_ENCODER_OUTPUTS, output_names=POSE_OUTPUTS,
                              opset_version=OPSET, dynamo=False,
                              dynamic_axes={n: {0: "B"} for n in SPLIT_ENCODER_OUTPUTS + POSE_OUTPUTS})
    feeds = {"frame_feature": f.numpy(), "point_tokens": k.numpy()}
    _finish(enc_path, model, {INPUT: one.numpy()})
    _finish(head_path, model, feeds)
    if pose_head_path is None:
        return enc_path, head_path
    _finish(Path(pose_head_path), model, feeds)
    return enc_path, head_path, Path(pose_head_path)
