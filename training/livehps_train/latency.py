"""Per-window latency of an exported model in onnxruntime on 1 and 2 threads: the proxy we
use to size the `edge` preset for the daemon (tract, ~5 ms per person-frame on 2 cores)."""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from .baselines import build_model
from .config import preset
from .export import export_onnx
from .model import count_parameters


def measure(onnx_path, T: int, threads=(1, 2), runs: int = 50, batch: int = 1, feeds=None) -> dict[int, dict]:
    import onnxruntime as ort

    x = np.random.default_rng(0).normal(0, 0.3, (batch, T, 256, 3)).astype(np.float32)
    feeds = feeds or {"points": x}
    res = {}
    for th in threads:
        so = ort.SessionOptions()
        so.intra_op_num_threads = th
        so.inter_op_num_threads = 1
        s = ort.InferenceSession(str(onnx_path), so, providers=["CPUExecutionProvider"])
        for _ in range(5):
            s.run(None, feeds)
        ts = []
        for _ in range(runs):
            t = time.perf_counter()
            s.run(None, feeds)
            ts.append(time.perf_counter() - t)
        res[th] = {"median_ms": float(np.median(ts) * 1e3), "min_ms": float(np.min(ts) * 1e3),
                   "p90_ms": float(np.percentile(ts, 90) * 1e3)}
    return res


def main(name: str, onnx_path: str | None = None) -> str:
    torch.manual_seed(0)
    model = build_model(preset(name)).eval()
    with tempfile.TemporaryDirectory() as d:
        path = Path(onnx_path) if onnx_path else export_onnx(model, Path(d) / "m.onnx")
        r = measure(path, model.cfg.T)
        split = {}
        if onnx_path is None and getattr(model, "trans", None) is not None:
            from .export import export_split

            enc, head = export_split(model, Path(d) / "enc.onnx", Path(d) / "head.onnx")
            T = model.cfg.T
            with torch.no_grad():
                f, k = model.encode_frames(torch.zeros(1, 256, 3))
            split["encoder, one frame"] = measure(enc, T, feeds={"points": np.zeros((1, 256, 3), np.float32)})
            split["window head"] = measure(head, T, feeds={
                "frame_feature": np.zeros((1, T, f.shape[-1]), np.float32),
                "point_tokens": np.zeros((1, T, 256, k.shape[-1]), np.float32)})
    lines = [f"{name}: {count_parameters(model)} parameters, T={model.cfg.T}, batch 1"]
    for what, rr in [("one-file model, one window", r), *split.items()]:
        for th, v in rr.items():
            lines.append(f"  {what}: onnxruntime {th} thread(s): median {v['median_ms']:.2f} ms, "
                         f"min {v['min_ms']:.2f}, p90 {v['p90_ms']:.2f}")
    return "\n".join(lines)
