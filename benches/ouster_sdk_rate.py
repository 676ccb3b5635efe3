"""Times Ouster's SDK (ouster-sdk from PyPI, its C++ core) on the same captures as
`cargo bench --bench decode`: packets in memory -> ScanBatcher, pcap -> scans, and
pcap -> scans -> XYZ (with every field, and with field_names=["RANGE"]). Times are CPU time of the process (all its threads), comparable with
the Rust side's thread CPU time on a shared machine.

Usage: ouster_sdk_rate.py PCAP JSON --packets N [--min-seconds S]
Prints one JSON object with the best rates seen.
"""
import argparse
import json
import time
import warnings

from ouster.sdk import core, open_source
from ouster.sdk import pcap as opcap


def best_time(run, min_seconds):
    """Runs `run()` until min_seconds of CPU time and at least 3 passes; returns the fastest
    pass's seconds and the last pass's result."""
    best, total, passes, result = None, 0.0, 0, None
    while total < min_seconds or passes < 3:
        t0 = time.process_time()
        result = run()
        dt = time.process_time() - t0
        total += dt
        passes += 1
        best = dt if best is None else min(best, dt)
    return best, result


def scans_and_points(pcap, meta, xyz, fields=None):
    src = open_source(pcap, meta=[meta], **({"field_names": fields} if fields else {}))
    lut = core.XYZLut(src.sensor_info[0]) if xyz else None
    scans = points = 0
    for frame in src:
        scan = frame[0]
        if scan is None:
            continue
        scans += 1
        if lut is not None:
            pts = lut(scan)
            points += pts.shape[0] * pts.shape[1]
    src.close()
    return scans, points


def batch(info, scan, packets):
    # A fresh batcher each pass (one kept across passes drops the repeated frames as old).
    batcher = core.ScanBatcher(info)
    for p in packets:
        batcher(p, scan)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("pcap")
    ap.add_argument("json")
    ap.add_argument("--packets", type=int, required=True, help="lidar packets in the capture")
    ap.add_argument("--min-seconds", type=float, default=1.0)
    a = ap.parse_args()
    warnings.simplefilter("ignore")
    info = core.SensorInfo(open(a.json).read())
    packets = [p for _, p in opcap.PcapPacketSource(a.pcap, sensor_info=[info])]
    # One scan for every pass, as the Rust side keeps one decoder: the first pass pays for
    # the first touch of the scan's memory, the best pass is the steady state.
    scan = core.LidarScan(info)
    t_dec, _ = best_time(lambda: batch(info, scan, packets), a.min_seconds)
    t_scan, (scans, _) = best_time(lambda: scans_and_points(a.pcap, a.json, False), a.min_seconds)
    t_xyz, (_, points) = best_time(lambda: scans_and_points(a.pcap, a.json, True), a.min_seconds)
    t_xyz_r, (_, points_r) = best_time(
        lambda: scans_and_points(a.pcap, a.json, True, ["RANGE"]), a.min_seconds
    )
    print(json.dumps({
        "scans": scans,
        "decode_packets_per_s": len(packets) / t_dec,
        "packets_per_s": a.packets / t_scan,
        "scans_per_s": scans / t_scan,
        "points_per_s_with_xyz": points / t_xyz,
        "points_per_s_with_xyz_range_only": points_r / t_xyz_r,
    }))


if __name__ == "__main__":
    main()
