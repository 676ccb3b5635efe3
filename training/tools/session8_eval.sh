#!/bin/bash
# Export and score a run on the default test split (`livehps simulate --dataset` defaults),
# f32 and int8 through onnxruntime, plus the diagnosis with the reference rows.
# Usage: tools/session8_eval.sh RUN DEFAULT_DATA CALIB_DATA
set -euo pipefail
cd "$(dirname "$0")/.."
run=$1; data=$2; calib=$3
py=${PYTHON:-../.venv/bin/python}
"$py" -m livehps_train export "$run" --out "$run/export/livehps-edge-f32.onnx" \
  --int8 "$run/export/livehps-edge-int8.onnx" --data "$calib" --stream
"$py" -m livehps_train evaluate "$run" --data "$data" --onnx "$run/export/livehps-edge-f32.onnx" --out "$run/eval-f32"
"$py" -m livehps_train evaluate "$run" --data "$data" --onnx "$run/export/livehps-edge-int8.onnx" --out "$run/eval-int8"
"$py" -m livehps_train evaluate "$run" --data "$data" --out "$run"
"$py" -m livehps_train diagnose "$run" --data "$data" --out "$run"
