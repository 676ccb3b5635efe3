"""Reference data for the Rust inference test (tests/inference_tract.rs): a small randomly
initialised model exported to ONNX, raw windows in the dataset's format, the training-side
preprocessing of them (livehps_train.data.preprocess_window), and onnxruntime's outputs.

Usage: python training/tools/inference_reference.py [--out target/inference-ref] [--preset tiny]
"""
import argparse
from pathlib import Path

import numpy as np
import onnxruntime as ort
import torch

from livehps_train.config import preset
from livehps_train.data import preprocess_window
from livehps_train.export import export_onnx, export_split, stream_paths
from livehps_train.model import LiveHPS


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default="target/inference-ref")
    ap.add_argument("--preset", default="tiny")
    ap.add_argument("--windows", type=int, default=3)
    a = ap.parse_args()
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    torch.manual_seed(7)
    model = LiveHPS(preset(a.preset))
    export_onnx(model, out / "model.onnx")
    # The streaming files beside it, named as the daemon looks for them.
    export_split(model, *stream_paths(out / "model.onnx"))
    T = model.cfg.T
    rng = np.random.default_rng(7)
    B, P = a.windows, 700
    raw = np.zeros((B, T, P, 3), np.float32)
    counts = np.zeros((B, T), np.int32)
    for w in range(B):
        centre = rng.uniform([-10, -10, -1], [10, 10, 1]).astype(np.float32)
        for t in range(T):
            # Sizes around the 256 boundary, plus empty frames (occlusion) in one window.
            n = int(rng.choice([0, 1, 37, 255, 256, 257, 600, 700])) if w == 0 else int(rng.integers(100, P + 1))
            counts[w, t] = n
            raw[w, t, :n] = centre + rng.normal(0, [0.2, 0.2, 0.5], (n, 3)).astype(np.float32)
    pts = np.zeros((B, T, 256, 3), np.float32)
    loc = np.zeros((B, T, 3), np.float32)
    for w in range(B):
        pts[w], loc[w], _ = preprocess_window(raw[w], counts[w])
    sess = ort.InferenceSession(str(out / "model.onnx"), providers=["CPUExecutionProvider"])
    names = [o.name for o in sess.get_outputs()]
    res = dict(zip(names, sess.run(None, {"points": pts})))
    np.save(out / "raw_points.npy", raw)
    np.save(out / "num_points.npy", counts)
    np.save(out / "points.npy", pts)
    np.save(out / "loc.npy", loc)
    for k in ["joints", "pose6d", "betas", "trans_bias"]:
        np.save(out / f"{k}.npy", res[k].astype(np.float32))
    print(f"wrote {out}: {B} windows of T={T}, outputs {names}")


if __name__ == "__main__":
    main()
