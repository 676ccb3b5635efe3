"""Python client for livehps: subscribes to a sensor's humans over iceoryx2 shared memory.

The ctypes structures mirror the Rust types in src/ipc/types.rs (the one source of truth);
tests/e2e_subscribers.rs (python_ctypes_layout_equals_the_rust_layout) checks their sizes and
offsets against `livehps echo --layout`.

    python clients/python/livehps_client.py --sensor default            # text
    python clients/python/livehps_client.py --sensor default --json     # results.jsonl lines

Needs the PyPI package iceoryx2==0.10.0.
"""
from __future__ import annotations

import argparse
import ctypes
import json
import sys
import time

LAYOUT_VERSION = 2
MAX_PERSONS = 32
NUM_JOINTS = 24
NUM_BETAS = 10

Vec3 = ctypes.c_float * 3


class Person(ctypes.Structure):
    _fields_ = [
        ("track_id", ctypes.c_uint32),
        ("num_points", ctypes.c_uint32),
        ("confidence", ctypes.c_float),
        ("window_frames", ctypes.c_uint32),
        ("pose_aa", Vec3 * NUM_JOINTS),
        ("rotmats", (ctypes.c_float * 9) * NUM_JOINTS),
        ("betas", ctypes.c_float * NUM_BETAS),
        ("translation", Vec3),
        ("joints", Vec3 * NUM_JOINTS),
    ]

    @staticmethod
    def type_name() -> str:
        return "livehps::Person"


class HumanFrame(ctypes.Structure):
    _fields_ = [
        ("layout_version", ctypes.c_uint32),
        ("n_persons", ctypes.c_uint32),
        ("sensor_id", ctypes.c_uint64),
        ("frame_id", ctypes.c_uint64),
        ("timestamp_ns", ctypes.c_uint64),
        ("latency_ns", ctypes.c_uint64),
        ("persons", Person * MAX_PERSONS),
    ]

    @staticmethod
    def type_name() -> str:
        return "livehps::HumanFrame"


class TrackPoint(ctypes.Structure):
    _fields_ = [("x", ctypes.c_float), ("y", ctypes.c_float), ("z", ctypes.c_float), ("track_id", ctypes.c_uint32)]

    @staticmethod
    def type_name() -> str:
        return "livehps::TrackPoint"


class Stats(ctypes.Structure):
    _fields_ = [
        ("layout_version", ctypes.c_uint32),
        ("_reserved", ctypes.c_uint32),
        ("sensor_id", ctypes.c_uint64),
        ("time_ns", ctypes.c_uint64),
        ("uptime_ns", ctypes.c_uint64),
        ("lidar_packets", ctypes.c_uint64),
        ("imu_packets", ctypes.c_uint64),
        ("dropped_wrong_size", ctypes.c_uint64),
        ("dropped_bad_crc", ctypes.c_uint64),
        ("dropped_unknown_type", ctypes.c_uint64),
        ("dropped_serial", ctypes.c_uint64),
        ("dropped_init_id", ctypes.c_uint64),
        ("dropped_foreign", ctypes.c_uint64),
        ("dropped_late", ctypes.c_uint64),
        ("kernel_drops", ctypes.c_uint64),
        ("scans_complete", ctypes.c_uint64),
        ("scans_partial", ctypes.c_uint64),
        ("queue_overflows", ctypes.c_uint64),
        ("frames_published", ctypes.c_uint64),
        ("people", ctypes.c_uint64),
        ("latency_p50_us", ctypes.c_float * 6),
        ("latency_p99_us", ctypes.c_float * 6),
        # layout version 2
        ("datagrams", ctypes.c_uint64),
        ("dropped_oversize", ctypes.c_uint64),
        ("dropped_resync", ctypes.c_uint64),
        ("bad_measurement_ids", ctypes.c_uint64),
        ("duplicate_columns", ctypes.c_uint64),
        ("socket_errors", ctypes.c_uint64),
        ("resyncs", ctypes.c_uint64),
        ("mode_changes", ctypes.c_uint64),
        ("metadata_reloads", ctypes.c_uint64),
        ("metadata_failures", ctypes.c_uint64),
        ("silences", ctypes.c_uint64),
        ("publish_failures", ctypes.c_uint64),
        ("pipeline_errors", ctypes.c_uint64),
        ("columns_per_frame", ctypes.c_uint32),
        ("pixels_per_column", ctypes.c_uint32),
        ("frames_per_s", ctypes.c_uint32),
        ("init_id", ctypes.c_uint32),
    ]

    @staticmethod
    def type_name() -> str:
        return "livehps::Stats"


def layout() -> dict:
    """Sizes and offsets in the shape `livehps echo --layout` prints."""
    def offsets(t, names):
        return {n: getattr(t, n).offset for n in names}
    return {
        "layout_version": LAYOUT_VERSION,
        "Person": {"size": ctypes.sizeof(Person), "offsets": offsets(Person, [f[0] for f in Person._fields_])},
        "HumanFrame": {"size": ctypes.sizeof(HumanFrame), "offsets": offsets(HumanFrame, [f[0] for f in HumanFrame._fields_])},
        "TrackPoint": {"size": ctypes.sizeof(TrackPoint), "offsets": offsets(TrackPoint, ["x", "y", "z", "track_id"])},
        "Stats": {"size": ctypes.sizeof(Stats), "offsets": offsets(Stats, [f[0] for f in Stats._fields_])},
        "type_names": {t.__name__: t.type_name() for t in (Person, HumanFrame, TrackPoint, Stats)},
    }


def frame_dict(f: HumanFrame) -> dict:
    """A frame as one results.jsonl object (the format `livehps replay --out` writes)."""
    persons = []
    for p in f.persons[: min(f.n_persons, MAX_PERSONS)]:
        persons.append({
            "track_id": p.track_id,
            "num_points": p.num_points,
            "confidence": p.confidence,
            "pose_aa": [c for v in p.pose_aa for c in v],
            "betas": list(p.betas),
            "translation": list(p.translation),
            "joints": [list(j) for j in p.joints],
        })
    return {"frame_id": f.frame_id, "timestamp_ns": f.timestamp_ns, "latency_ns": f.latency_ns, "persons": persons}


class HumanSubscriber:
    """Subscribes to `livehps/<sensor>/humans` and waits on `livehps/<sensor>/events`."""

    def __init__(self, sensor: str = "default"):
        import iceoryx2 as iox

        self._iox = iox
        iox.set_log_level_from_env_or(iox.LogLevel.Error)
        self.node = iox.NodeBuilder.new().signal_handling_mode(iox.SignalHandlingMode.Disabled).create(iox.ServiceType.Ipc)
        svc = (
            self.node.service_builder(iox.ServiceName.new(f"livehps/{sensor}/humans"))
            .publish_subscribe(HumanFrame)
            .enable_safe_overflow(True)
            .subscriber_max_buffer_size(8)
            .history_size(1)
            .max_subscribers(16)
            .max_publishers(2)
            .open_or_create()
        )
        self.subscriber = svc.subscriber_builder().buffer_size(8).create()
        ev = self.node.service_builder(iox.ServiceName.new(f"livehps/{sensor}/events")).event().open_or_create()
        self.listener = ev.listener_builder().create()

    def frames(self, timeout_s: float = 0.2):
        """Waits up to timeout_s for an event, then yields every pending frame (a copy)."""
        self.listener.timed_wait(self._iox.Duration.from_secs_f64(timeout_s))
        while True:
            sample = self.subscriber.receive()
            if sample is None:
                return
            frame = HumanFrame.from_buffer_copy(sample.payload().contents)
            del sample
            yield frame


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sensor", default="default")
    ap.add_argument("--json", action="store_true", help="results.jsonl lines")
    ap.add_argument("--count", type=int, help="exit after this many frames")
    ap.add_argument("--idle-timeout", type=float, help="exit after this many seconds without a frame (after the first)")
    ap.add_argument("--layout", action="store_true", help="print the ctypes layout as JSON and exit")
    a = ap.parse_args(argv)
    if a.layout:
        print(json.dumps(layout()))
        return 0
    sub = HumanSubscriber(a.sensor)
    n = 0
    last = time.monotonic()
    while True:
        for f in sub.frames():
            n += 1
            last = time.monotonic()
            if a.json:
                print(json.dumps(frame_dict(f)), flush=True)
            else:
                people = ", ".join(f"#{p.track_id} {p.num_points} pts" for p in f.persons[: f.n_persons])
                print(f"frame {f.frame_id} ({f.n_persons} persons) {people}", flush=True)
            if a.count and n >= a.count:
                return 0
        if n and a.idle_timeout is not None and time.monotonic() - last > a.idle_timeout:
            return 0


if __name__ == "__main__":
    sys.exit(main())
