"""The input files of tools/card_v2_section.py: the shipped ONNX files (f32, int8) and a run's
best weights on the default test split, plus the shipped model's diagnosis with the reference
rows. Usage (from training/): python tools/score_default_test.py DATA RUNS [RUN_NAME]
  DATA: the default test set (tools/make_datasets.sh's default-test); RUNS: training/runs."""

import json
import sys
from pathlib import Path

import torch

from livehps_train.config import preset
from livehps_train.diagnose import diagnose, write
from livehps_train.evaluate import evaluate_run
from livehps_train.onnx_model import OnnxModel
from livehps_train.smpl import load_body
from livehps_train.train import load_model

torch.set_num_threads(1)
data, runs = sys.argv[1], Path(sys.argv[2])
run = runs / (sys.argv[3] if len(sys.argv) > 3 else "s8-world")
body = load_body()
models = Path(__file__).resolve().parents[2] / "models"
shipped = runs / "shipped-edge-novad"
shipped.mkdir(parents=True, exist_ok=True)
out = {}
for name in ["f32", "int8"]:
    m = OnnxModel(str(models / f"livehps-edge-{name}.onnx"), preset("edge"))
    out[name] = evaluate_run(m, body, data, "test", tables=False)["main"]
(shipped / "onnx-default-test.json").write_text(json.dumps(out, indent=1))
print(write(diagnose(OnnxModel(str(models / "livehps-edge-f32.onnx"), preset("edge")), body, data), shipped))
best = run / "best.pt" if (run / "best.pt").exists() else run
r = evaluate_run(load_model(best), body, data, "test", tables=False)["main"]
(run / "final-default-test.json").write_text(json.dumps(r, indent=1))
print(write(diagnose(load_model(best), body, data, baselines=False), run))
