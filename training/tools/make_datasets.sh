#!/bin/bash
# The training datasets of the session-8 recipe (models/README.md): one per sensor kind and
# frame rate, all in the world frame with random mounts (1-6 m, 0-20 deg down, +-5 roll) and
# playback speeds 0.8/1/1.25, and the same subject split (val 61, test 144: the default split
# of the 222 shared clips). ~35 min on one core. Usage: tools/make_datasets.sh OUT_DIR [LIVEHPS]
set -euo pipefail
out=${1:?usage: make_datasets.sh OUT_DIR [path/to/livehps]}
B=${2:-target/release/livehps}
cd "$(dirname "$0")/../.."
S="val=61;test=144"
run() { "$B" simulate --dataset --split "$S" "$@" 2>&1 | grep -v "skipped:" || true; }
run --out "$out/os1-128-2048x10" --sequences 6000 --frames 32 --seed 1
run --out "$out/os1-64-1024x20-near" --prod-line OS-1-64 --beams 64 --mode 1024x20 --fps 20 --frames 64 --max-distance 12 --sequences 4000 --seed 2
run --out "$out/os0-32-1024x10" --prod-line OS-0-32 --beams 32 --mode 1024x10 --frames 32 --sequences 3000 --seed 3
run --out "$out/os1-32-512x20" --prod-line OS-1-32 --beams 32 --mode 512x20 --fps 20 --frames 64 --max-distance 20 --sequences 3000 --seed 4
run --out "$out/os2-128-2048x10-near" --prod-line OS-2-128 --beams 128 --mode 2048x10 --frames 32 --max-distance 12 --sequences 3000 --seed 5
# The default test split (what `livehps simulate --dataset` makes), 200 test sequences.
"$B" simulate --dataset --out "$out/default-test" --sequences 2000 2>&1 | grep -v "skipped:" || true
