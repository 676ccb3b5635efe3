"""Times Ouster's SDK (ouster-sdk from PyPI, its C++ core) on the same captures as
`cargo bench --bench decode`: pcap -> scans, and pcap -> scans -> XYZ.

Usage: ouster_sdk_rate.py PCAP JSON [--min-seconds S]
Prints one JSON object: packets, scans, points per pass and the best rates seen.
"""
import argparse
import json
import time

from ouster.sdk import core, open_source


def one_pass(pcap, meta, xyz):
    src = open_source(pcap, meta=[meta])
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


def rate(pcap, meta, xyz, min_seconds):
    best = None
    total = 0.0
    passes = 0
    scans = points = 0
    while total < min_seconds or passes < 3:
        # CPU time of the process (all its threads): comparable with the Rust side's thread CPU
        # time on a shared machine.
        t0 = time.process_time()
        scans, points = one_pass(pcap, meta, xyz)
        dt = time.process_time() - t0
        total += dt
        passes += 1
        best = dt if best is None else min(best, dt)
    return best, scans, points, passes


def batcher_rate(pcap, meta, min_seconds):
    """Packets held in memory -> ScanBatcher, the SDK's own decode path without pcap reading."""
    import warnings

    from ouster.sdk import pcap as opcap

    warnings.simplefilter("ignore")
    info = core.SensorInfo(open(meta).read())
    packets = [p for _, p in opcap.PcapPacketSource(pcap, sensor_info=[info])]
    best = None
    total = 0.0
    passes = 0
    while total < min_seconds or passes < 3:
        batcher = core.ScanBatcher(info)
        scan = core.LidarScan(info)
        t0 = time.process_time()
        for p in packets:
            batcher(p, scan)
        dt = time.process_time() - t0
        total += dt
        passes += 1
        best = dt if best is None else min(best, dt)
    return len(packets) / best


def batcher_rate(pcap, meta, min_seconds):
    """Packets held in memory -> ScanBatcher, the SDK's own decode path without pcap reading."""
    import warnings

    from ouster.sdk import pcap as opcap

    warnings.simplefilter("ignore")
    info = core.SensorInfo(open(meta).read())
    packets = [p for _, p in opcap.PcapPacketSource(pcap, sensor_info=[info])]
    best = None
    total = 0.0
    passes = 0
    while total < min_seconds or passes < 3:
        batcher = core.ScanBatcher(info)
        scan = core.LidarScan(info)
        t0 = time.process_time()
        for p in packets:
            batcher(p, scan)
        dt = time.process_time() - t0
        total += dt
        passes += 1
        best = dt if best is None else min(best, dt)
    return len(packets) / best


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("pcap")
    ap.add_argument("json")
    ap.add_argument("--packets", type=int, required=True, help="lidar packets in the capture")
    ap.add_argument("--min-seconds", type=float, default=1.0)
    a = ap.parse_args()
    t_scan, scans, _, n1 = rate(a.pcap, a.json, False, a.min_seconds)
    t_xyz, _, points, n2 = rate(a.pcap, a.json, True, a.min_seconds)
    decode = batcher_rate(a.pcap, a.json, a.min_seconds)
    decode = batcher_rate(a.pcap, a.json, a.min_seconds)
    print(json.dumps({
        "scans": scans,
        "decode_packets_per_s": decode,
        "decode_packets_per_s": decode,
        "packets_per_s": a.packets / t_scan,
        "scans_per_s": scans / t_scan,
        "points_per_s_with_xyz": points / t_xyz,
        "seconds_per_pass": t_scan,
        "passes": n1 + n2,
    }))


if __name__ == "__main__":
    main()
