#!/usr/bin/env bash
# Runs every test of the project on a fresh machine: installs what the tests need (Rust crates
# via cargo, a Python venv with Ouster's SDK as the reference decoder and the training stack),
# generates the reference data, then runs the Rust and Python test suites.
set -euo pipefail
cd "$(dirname "$0")/.."

PY=${PYTHON:-python3}
VENV=.venv
if [ ! -x "$VENV/bin/python" ]; then
    "$PY" -m venv "$VENV"
fi
"$VENV/bin/pip" install --quiet --disable-pip-version-check -r tests/reference/requirements.txt \
    -r clients/python/requirements.txt
if [ -f training/pyproject.toml ]; then
    "$VENV/bin/pip" install --quiet --disable-pip-version-check -e "training[test]"
fi
# Rerun (viewing, tests/viz.rs): see the file for why --no-deps.
"$VENV/bin/pip" install --quiet --disable-pip-version-check --no-deps -r tests/reference/requirements-view.txt

# Reference decodes of every shared capture by ouster-sdk, compared against ours in cargo test.
if [ -d ../shared/captures/ouster-sdk ]; then
    "$VENV/bin/python" tests/reference/make_ouster_reference.py \
        --captures ../shared/captures/ouster-sdk --out target/ouster-ref
    export LIVEHPS_REQUIRE_REFERENCE=1
else
    echo "note: ../shared/captures/ouster-sdk not found; SDK comparison tests will skip" >&2
fi

# A small exported network, its training-side preprocessing and onnxruntime's outputs: the
# reference for tract (tests/inference_tract.rs) and the model of the end-to-end tests.
"$VENV/bin/python" training/tools/inference_reference.py --out target/inference-ref

export LIVEHPS_PYTHON="$PWD/$VENV/bin/python"
# Unit, integration and doc tests (benchmarks are run separately: cargo bench). One build, so
# no incremental cache (it would add ~0.6 GB to a CI machine's disk for nothing).
# The whole workspace: the daemon and the C client library (clients/c), whose cdylib
# tests/e2e_subscribers.rs builds its C++ example against (built first, so that it is there).
CARGO_INCREMENTAL=0 cargo build --workspace --all-features
CARGO_INCREMENTAL=0 cargo test --workspace --all-features

# Every fuzz target over its committed corpus once (fuzz/run.sh regress; docs/fuzzing.md): the
# target bodies as a plain test of the fuzz crate, no libFuzzer, so stable Rust builds it.
CARGO_INCREMENTAL=0 bash fuzz/run.sh regress

# The Python client's helpers and ctypes mirror (its layout against Rust's is in
# tests/e2e_subscribers.rs).
"$VENV/bin/python" -m pytest -q clients/python

if [ -d training/tests ]; then
    "$VENV/bin/python" -m pytest -q training/tests
fi
