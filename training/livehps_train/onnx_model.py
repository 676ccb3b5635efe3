"""An exported .onnx behind the torch model's call interface, so evaluate.py scores the f32 and
int8 files exactly as the daemon would run them (onnxruntime here, tract in the daemon)."""

from __future__ import annotations

import numpy as np
import torch

from .config import ModelConfig
from .export import INPUT, OUTPUTS


class OnnxModel:
    def __init__(self, path, cfg: ModelConfig, threads: int = 2):
        import onnxruntime as ort

        so = ort.SessionOptions()
        so.intra_op_num_threads = threads
        self.sess = ort.InferenceSession(str(path), so, providers=["CPUExecutionProvider"])
        self.cfg = cfg

    def eval(self):
        return self

    def __call__(self, points: torch.Tensor) -> dict[str, torch.Tensor]:
        if points.shape[1] != self.cfg.T:
            raise ValueError(f"the ONNX model takes windows of {self.cfg.T} frames, got {points.shape[1]}")
        outs = self.sess.run(OUTPUTS, {INPUT: points.numpy().astype(np.float32)})
        return {k: torch.from_numpy(v) for k, v in zip(OUTPUTS, outs)}
