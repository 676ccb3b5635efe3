#!/usr/bin/env bash
# The fuzzers (see docs/fuzzing.md).
#
#   fuzz/run.sh SECONDS [TARGET...]   each target (default: all) under libFuzzer for SECONDS, one
#                                     after another, one process each; prints a table of target,
#                                     executions, coverage (edges), crashes, peak RSS and bound.
#                                     RUNS=N also stops a target after N executions;
#                                     SANITIZER=none|address (default address),
#                                     FUZZ_BUILD_FLAGS=-a for overflow checks,
#                                     FUZZ_TARGET_DIR to keep builds of both apart.
#   fuzz/run.sh regress               every target over its committed corpus once, without
#                                     libFuzzer (stable Rust, a plain cargo test; seconds).
#
# New inputs a run finds go to fuzz/work/TARGET (not committed); crashes, hangs (-timeout=5 s)
# and memory over the bound (-rss_limit_mb=512, also the largest single allocation) go to
# fuzz/artifacts/TARGET/. Commit a crashing input to fuzz/corpus/TARGET/ with its fix.
set -euo pipefail
cd "$(dirname "$0")"

targets() {
    sed -n 's/^name = "\(.*\)"$/\1/p' Cargo.toml | grep -v '^livehps-fuzz$'
}

if [ "${1:-}" = regress ]; then
    exec cargo test --no-default-features --quiet -- --nocapture
fi

secs=${1:?usage: fuzz/run.sh SECONDS [TARGET...] | fuzz/run.sh regress}
shift
list=("$@")
[ ${#list[@]} -gt 0 ] || mapfile -t list < <(targets)
rss=${RSS_LIMIT_MB:-512}
san=${SANITIZER:-address}

command -v cargo-fuzz >/dev/null || cargo install --locked cargo-fuzz
# FUZZ_BUILD_FLAGS: more cargo-fuzz build flags, e.g. -a (debug assertions: overflow checks).
# shellcheck disable=SC2086
tdir=${FUZZ_TARGET_DIR:-target}
cargo +nightly fuzz build -s "$san" --target-dir "$tdir" ${FUZZ_BUILD_FLAGS:-}
bin=$tdir/x86_64-unknown-linux-gnu/release
# ASan's quarantine of freed memory (256 MB by default) would count against the RSS bound.
export ASAN_OPTIONS=${ASAN_OPTIONS:-quarantine_size_mb=16}

mkdir -p work artifacts
results=work/results.tsv
for t in "${list[@]}"; do
    mkdir -p "work/$t" "artifacts/$t"
    log="work/$t.log"
    extra=()
    [ -n "${RUNS:-}" ] && extra+=("-runs=$RUNS")
    # Inputs up to 64 KB (longer corpus files, such as a crash that needs a big file, are
    # read truncated): long inputs would slow every execution of the text targets.
    extra+=("-max_len=${MAX_LEN:-65536}")
    start=$(date +%s)
    set +e
    "$bin/$t" "work/$t" "corpus/$t" -max_total_time="$secs" -timeout=5 -rss_limit_mb="$rss" \
        -malloc_limit_mb="$rss" -artifact_prefix="artifacts/$t/" -print_final_stats=1 \
        "${extra[@]}" >"$log" 2>&1
    rc=$?
    set -e
    wall=$(( $(date +%s) - start ))
    execs=$(sed -n 's/^stat::number_of_executed_units: *//p' "$log" | tail -1)
    peak=$(sed -n 's/^stat::peak_rss_mb: *//p' "$log" | tail -1)
    cov=$(grep -o 'cov: [0-9]*' "$log" | tail -1 | awk '{print $2}')
    crashes=$(find "artifacts/$t" -type f | wc -l)
    printf '%s\t%s\t%s\t%s\t%s\t%s\t%s\t%s\t%s\n' "$t" "${execs:-?}" "${cov:-?}" "$crashes" \
        "${peak:-?}" "$rss" "$wall" "$san" "$rc" | tee -a "$results"
done

echo
echo "| target | executions | edges (cov) | crash/hang/OOM artifacts | peak RSS MB | RSS bound MB | seconds | sanitizer | exit |"
echo "|---|---|---|---|---|---|---|---|---|"
for t in "${list[@]}"; do
    grep -P "^$t\t" "$results" | tail -1 | awk -F'\t' '{printf "| %s | %s | %s | %s | %s | %s | %s | %s | %s |\n", $1,$2,$3,$4,$5,$6,$7,$8,$9}'
done
