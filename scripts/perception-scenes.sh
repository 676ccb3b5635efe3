#!/usr/bin/env bash
# Segment and score the simulator's bundled scenes (walkway, court, crowd): the numbers of
# issue 5. Captures are simulated once into $SCENES (default target/scenes).
#   scripts/perception-scenes.sh [LIVEHPS_BINARY] [PERCEPTION_TOML]
# Prints per scene: all scored scans, and the scans after the background's 2 s learning.
set -euo pipefail
cd "$(dirname "$0")/.."
bin=${1:-target/release/livehps}
cfg=${2:-}
scenes=${SCENES:-target/scenes}
learn=${LEARN_SCANS:-20}
for s in walkway court crowd; do
    d=$scenes/$s
    [ -f "$d/truth.jsonl" ] || "$bin" simulate --scene "scenes/$s.toml" --out "$d" >/dev/null
    "$bin" segment "$d/capture.pcap" ${cfg:+--config "$cfg"} --out "$d/seg.jsonl" 2>/dev/null
    # The scans after learning, in a folder of their own: a labels.npy beside truth.jsonl
    # holds every scan's labels from the first, and would be read against the wrong scans.
    mkdir -p "$d/after"
    tail -n +$((learn + 1)) "$d/truth.jsonl" >"$d/after/truth.jsonl"
    for t in truth after/truth; do
        "$bin" eval --truth "$d/$t.jsonl" --seg "$d/seg.jsonl" --json |
            jq -r --arg s "$s" --arg t "$t" '.tracking |
            "\($s) \($t | sub("after/truth";"after ") | sub("truth";"all   ")): MOTA \(.mota*1000|round/1000) idsw \(.id_switches) (\(.id_switches_per_100_track_frames*100|round/100)/100) fp \(.false_positives) miss \(.misses)/\(.gt) prec \((.point_precision // 0)*1000|round/1000) rec \((.point_recall // 0)*1000|round/1000) minP \((.min_person_precision // 0)*1000|round/1000) minR \((.min_person_recall // 0)*1000|round/1000) MT \(.mostly_tracked)/\(.people) found \([.per_person[] | select(.tracked_frames > 0)] | length)"'
    done
done
