#!/bin/bash
# models/README.md from the shipped run and the equal-budget comparison runs (run from anywhere;
# the runs live in training/runs). Every number in the card comes from these runs' files.
set -euo pipefail
cd "$(dirname "$0")/.."
py=${PYTHON:-../.venv-anny/bin/python}
PYTHONPATH=. "$py" -m livehps_train card runs/full-novad --out ../models/README.md \
  --f32-eval runs/full-novad/eval-f32/final.json --int8-eval runs/full-novad/eval-int8/final.json \
  --other "LIP (full budget)=runs/full-lip" \
          "previous release edge6 (edge4 fine-tuned w/o VAD, 10,000 main steps in five stages)=runs/edge6" \
          "LIP (equal budget)=runs/cmp-lip" \
          "LiveHPS edge, with VAD (equal budget)=runs/cmp-livehps-rs" \
          "Average translation (equal budget)=runs/cmp-average-rs" \
          "Average translation, w/o VAD (equal budget)=runs/cmp-average-no-vad" \
          "w/o root from skeleton (equal budget)=runs/cmp-livehps-pm" \
          "w/o root from skeleton, w/o frame-level pose path (equal budget)=runs/cmp-livehps" \
          "w/o CPO (equal budget)=runs/cmp-no-cpo-rs" \
          "w/o VAD (equal budget)=runs/cmp-no-vad-rs" \
          "w/o VAD, w/o both pose additions (equal budget)=runs/cmp-no-vad" \
  --file "livehps-edge-f32.onnx=edge preset, f32, one file (input points [B,32,256,3] centred per frame in the canonical heading frame)" \
         "livehps-edge-int8.onnx=the same, static int8 QDQ (onnxruntime quantize_static, MinMax on training windows; loads in tract but runs slower there than f32, so the daemon uses f32)" \
         "livehps-edge-f32.encoder.onnx=streaming: per-frame encoder points [N,256,3] -> frame_feature, point_tokens (export --stream)" \
         "livehps-edge-f32.head.onnx=streaming: newest-frame head (temporal parts over the window, spatial/translation for the newest frame) with betas" \
         "livehps-edge-f32.posehead.onnx=streaming: the same head without the shape block (run between shape estimates)" \
  --status "$(cat tools/card-status.md)"
