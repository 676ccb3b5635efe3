"""Reads a Rerun recording (.rrd) that `livehps replay --rerun` wrote and prints one JSON
object: per entity path, per `scan` index, the number of positions logged (points, mesh
vertices) and, for
`world/people/<id>/joints`, the joints themselves; and the entities cleared per scan. Used by
tests/viz_replay.rs, which compares it with the replay's results.jsonl.

Usage: read_rrd.py FILE.rrd
"""

import json
import sys

from rerun.experimental import RrdReader


def main() -> None:
    counts: dict[str, dict[int, int]] = {}
    joints: dict[str, dict[int, list]] = {}
    cleared: dict[str, list[int]] = {}
    for chunk in RrdReader(sys.argv[1]).stream():
        rb = chunk.to_record_batch()
        names = rb.schema.names
        if "scan" not in names:
            continue
        path = chunk.entity_path
        scans = rb.column("scan").to_pylist()
        if "Clear:is_recursive" in names:
            cleared.setdefault(path, []).extend(scans)
        col = next((n for n in names if n.endswith(":positions") or n.endswith(":vertex_positions")), None)
        if col is None:
            continue
        for scan, pos in zip(scans, rb.column(col).to_pylist()):
            counts.setdefault(path, {})[scan] = len(pos or [])
            if path.endswith("/joints"):
                joints.setdefault(path, {})[scan] = pos
    print(json.dumps({"counts": counts, "joints": joints, "cleared": cleared}))


if __name__ == "__main__":
    main()
