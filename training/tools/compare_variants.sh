#!/bin/bash
# Equal-budget comparison of the paper's table rows (same data, recipe, seed, steps).
cd "$(dirname "$0")/.."
for v in lip average livehps no-vad no-cpo average-no-vad; do
  ../.venv-anny/bin/python -m livehps_train train --data ../data/train-seq --out runs/cmp-$v --preset edge --variant $v \
    --encoder-steps 2000 --encoder-batch 64 --vad-epochs 1 --steps 1000 --epoch-steps 250 --batch 8 --eval-limit 64 \
    > runs-cmp-$v.log 2>&1
done
