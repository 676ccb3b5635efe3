"""Python client for livehps: subscribes to a sensor's humans over iceoryx2 shared memory.

The ctypes structures mirror the Rust types in src/ipc/types.rs (the one source of truth);
tests/e2e_subscribers.rs (python_ctypes_layout_equals_the_rust_layout) checks their sizes and
offsets against `livehps echo --layout`.

    python clients/python/livehps_client.py --sensor default            # text
    python clients/python/livehps_client.py --sensor default --json     # results.jsonl lines
    python clients/python/livehps_client.py --sensor default --json --sensor-frame
    python clients/python/livehps_client.py --sensor default --stats    # one stats sample

Persons are in the frame `HumanFrame.frame` names: FRAME_WORLD (the gravity-aligned world
frame of docs/frames.md, when the daemon knows the sensor's mount) or FRAME_SENSOR (the
level assumption). `sensor_to_world(frame)` is the 4x4 used for that scan and
`to_sensor(frame, points)` takes points back to the sensor frame (p_sensor = R^T (p - t)).

Needs the PyPI package iceoryx2==0.10.0.
"""
from __future__ import annotations

import argparse
import ctypes
import json
import numbers
import signal
import sys
import time

LAYOUT_VERSION = 3
MAX_PERSONS = 32
NUM_JOINTS = 24
NUM_BETAS = 10

# HumanFrame.frame
FRAME_SENSOR = 0
FRAME_WORLD = 1
FRAME_NAMES = {FRAME_SENSOR: "sensor", FRAME_WORLD: "world"}
# HumanFrame.mount_source and Stats.mount_source
MOUNT_SOURCES = ("level", "configured", "imu", "ground", "imu+ground")
STAGES = ("decode", "segment", "track", "infer", "body", "publish")


class LayoutMismatch(RuntimeError):
    """A message of another layout version than this client's (update one of the two)."""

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
        # layout version 3
        ("frame", ctypes.c_uint32),
        ("mount_source", ctypes.c_uint32),
        ("sensor_to_world", ctypes.c_float * 16),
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
        # layout version 3: the mount perception uses and how sure it is
        ("mount_height_m", ctypes.c_float),
        ("mount_pitch_deg", ctypes.c_float),
        ("mount_roll_deg", ctypes.c_float),
        ("mount_source", ctypes.c_uint32),
        ("mount_confident", ctypes.c_uint32),
        ("mount_ground_candidates", ctypes.c_uint32),
        ("mount_ground_inliers", ctypes.c_uint32),
        ("mount_ground_rms_m", ctypes.c_float),
        ("mount_imu_samples", ctypes.c_uint32),
        ("mount_imu_ground_deg", ctypes.c_float),
        ("mount_sensor_to_world", ctypes.c_float * 16),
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


def check_version(msg) -> None:
    """Raises LayoutMismatch unless a HumanFrame or Stats is of this client's layout version."""
    if msg.layout_version != LAYOUT_VERSION:
        raise LayoutMismatch(
            f"{type(msg).__name__} of layout version {msg.layout_version}, this client reads {LAYOUT_VERSION}"
        )


def frame_name(code: int) -> str:
    return FRAME_NAMES.get(code, "unknown")


def mount_source_name(code: int) -> str:
    return MOUNT_SOURCES[code] if 0 <= code < len(MOUNT_SOURCES) else "unknown"


def _matrix4(m) -> list:
    return [[float(m[4 * r + c]) for c in range(4)] for r in range(4)]


def sensor_to_world(f: HumanFrame) -> list:
    """The 4x4 [R t; 0 1] (rows of floats) used for this scan: p_world = R p_sensor + t.
    The identity when the frame is FRAME_SENSOR."""
    return _matrix4(f.sensor_to_world)


def world_to_sensor(f: HumanFrame) -> list:
    """The inverse 4x4 [R^T -R^T t; 0 1]: takes the frame's persons to the sensor frame."""
    m = sensor_to_world(f)
    rt = [[m[c][r] for c in range(3)] for r in range(3)]
    t = [m[r][3] for r in range(3)]
    ti = [-sum(rt[r][k] * t[k] for k in range(3)) for r in range(3)]
    return [rt[0] + [ti[0]], rt[1] + [ti[1]], rt[2] + [ti[2]], [0.0, 0.0, 0.0, 1.0]]


def to_sensor(f: HumanFrame, points) -> list:
    """Points of the frame's persons (joints, translations: an iterable of (x, y, z), or one
    point) in the sensor frame: p_sensor = R^T (p - t). Returns lists of floats, or one list
    for one point."""
    m = sensor_to_world(f)
    pts = list(points)
    one = len(pts) == 3 and all(isinstance(c, numbers.Real) for c in pts)
    if one:
        pts = [pts]
    out = []
    for p in pts:
        d = [float(p[k]) - m[k][3] for k in range(3)]
        out.append([sum(m[k][r] * d[k] for k in range(3)) for r in range(3)])
    return out[0] if one else out


def rotation_to_sensor(f: HumanFrame, rotmat) -> list:
    """A global rotation (row-major 3x3 as 9 numbers or 3 rows, e.g. Person.rotmats[0], the
    global orientation) in the sensor frame: R^T M. Returns 3 rows."""
    m = sensor_to_world(f)
    flat = [float(v) for row in rotmat for v in (row if hasattr(row, "__len__") else [row])]
    mm = [flat[0:3], flat[3:6], flat[6:9]]
    return [[sum(m[k][r] * mm[k][c] for k in range(3)) for c in range(3)] for r in range(3)]


def person_dict(p: Person) -> dict:
    return {
        "track_id": p.track_id,
        "num_points": p.num_points,
        "confidence": p.confidence,
        "pose_aa": [c for v in p.pose_aa for c in v],
        "betas": list(p.betas),
        "translation": list(p.translation),
        "joints": [list(j) for j in p.joints],
    }


def frame_dict(f: HumanFrame, sensor_frame: bool = False) -> dict:
    """A frame as one results.jsonl object (the format `livehps replay --out` writes).

    With sensor_frame, translations and joints are moved to the sensor frame (and "frame"
    says "sensor", "sensor_to_world" is the identity); the pose's axis-angles stay as they
    came (joint 0 still the global orientation in the published frame)."""
    persons = [person_dict(p) for p in f.persons[: min(f.n_persons, MAX_PERSONS)]]
    d = {
        "frame_id": f.frame_id,
        "timestamp_ns": f.timestamp_ns,
        "latency_ns": f.latency_ns,
        "frame": frame_name(f.frame),
        "mount_source": mount_source_name(f.mount_source),
        "sensor_to_world": list(f.sensor_to_world),
        "persons": persons,
    }
    if sensor_frame:
        for q in persons:
            q["translation"] = to_sensor(f, q["translation"])
            q["joints"] = to_sensor(f, q["joints"])
        d["frame"] = "sensor"
        d["sensor_to_world"] = [1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0]
    return d


def mount_dict(s: Stats) -> dict:
    """The mount perception uses and how sure it is (the "mount" of `livehps status --json`)."""
    source = mount_source_name(s.mount_source)
    return {
        "source": source,
        "height_m": s.mount_height_m,
        "pitch_deg": s.mount_pitch_deg,
        "roll_deg": s.mount_roll_deg,
        "sensor_to_world": list(s.mount_sensor_to_world),
        "confident": s.mount_confident != 0,
        "ground_candidates": s.mount_ground_candidates,
        "ground_inliers": s.mount_ground_inliers,
        "ground_rms_m": s.mount_ground_rms_m,
        "imu_samples": s.mount_imu_samples,
        "imu_ground_deg": s.mount_imu_ground_deg if source == "imu+ground" and s.mount_imu_ground_deg >= 0 else None,
    }


def stats_dict(s: Stats) -> dict:
    """Every Stats field by name (arrays as lists), with the mount as `mount_dict` under "mount"."""
    d = {}
    for name, _ in Stats._fields_:
        v = getattr(s, name)
        d[name] = list(v) if hasattr(v, "__len__") else v
    d["latency_us"] = {n: {"p50": s.latency_p50_us[i], "p99": s.latency_p99_us[i]} for i, n in enumerate(STAGES)}
    d["mount"] = mount_dict(s)
    return d


class HumanSubscriber:
    """Subscribes to `livehps/<sensor>/humans` and waits on `livehps/<sensor>/events`."""

    def _service(self, sensor: str, name: str, payload):
        """The daemon's publish-subscribe service livehps/SENSOR/NAME, with the settings the
        Rust side creates it with (src/ipc)."""
        return (
            self.node.service_builder(self._iox.ServiceName.new(f"livehps/{sensor}/{name}"))
            .publish_subscribe(payload)
            .enable_safe_overflow(True)
            .subscriber_max_buffer_size(8)
            .history_size(1)
            .max_subscribers(16)
            .max_publishers(2)
            .open_or_create()
        )

    def __init__(self, sensor: str = "default"):
        import iceoryx2 as iox

        self._iox = iox
        iox.set_log_level_from_env_or(iox.LogLevel.Error)
        self.node = iox.NodeBuilder.new().signal_handling_mode(iox.SignalHandlingMode.Disabled).create(iox.ServiceType.Ipc)
        self.subscriber = self._service(sensor, "humans", HumanFrame).subscriber_builder().buffer_size(8).create()
        self.stats_subscriber = self._service(sensor, "stats", Stats).subscriber_builder().create()
        ev = self.node.service_builder(iox.ServiceName.new(f"livehps/{sensor}/events")).event().open_or_create()
        self.listener = ev.listener_builder().create()

    def close(self) -> None:
        """Drops the listener, the subscribers and the node, in that order, so that the node's
        files under iceoryx2's root (/tmp/iceoryx2/nodes/<id>) are removed now rather than at
        interpreter exit (or never, when the process is killed while holding them)."""
        for name in ("listener", "stats_subscriber", "subscriber", "node"):
            if hasattr(self, name):
                delattr(self, name)

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _drain(self, sub, t):
        while True:
            sample = sub.receive()
            if sample is None:
                return
            msg = t.from_buffer_copy(sample.payload().contents)
            del sample
            check_version(msg)
            yield msg

    def frames(self, timeout_s: float = 0.2):
        """Waits up to timeout_s for an event, then yields every pending frame (a copy).
        Raises LayoutMismatch on a frame of another layout version."""
        self.listener.timed_wait(self._iox.Duration.from_secs_f64(timeout_s))
        yield from self._drain(self.subscriber, HumanFrame)

    def stats(self, timeout_s: float = 0.2):
        """Waits up to timeout_s for an event, then yields every pending Stats (a copy)."""
        self.listener.timed_wait(self._iox.Duration.from_secs_f64(timeout_s))
        yield from self._drain(self.stats_subscriber, Stats)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sensor", default="default")
    ap.add_argument("--json", action="store_true", help="results.jsonl lines")
    ap.add_argument("--count", type=int, help="exit after this many frames")
    ap.add_argument("--idle-timeout", type=float, help="exit after this many seconds without a frame (after the first)")
    ap.add_argument("--sensor-frame", action="store_true", help="translations and joints in the sensor frame")
    ap.add_argument("--stats", action="store_true", help="print one stats sample as JSON and exit")
    ap.add_argument("--timeout", type=float, default=3.0, help="--stats: seconds to wait for a sample")
    ap.add_argument("--layout", action="store_true", help="print the ctypes layout as JSON and exit")
    a = ap.parse_args(argv)
    if a.layout:
        print(json.dumps(layout()))
        return 0
    # SIGTERM (systemd, `kill`) ends the client like Ctrl-C does: exit 0, node removed. Python
    # turns SIGINT into KeyboardInterrupt itself; a wait interrupted by either signal inside
    # iceoryx2 raises ListenerWaitError(InterruptSignal) first, which means the same.
    from iceoryx2 import ListenerWaitError

    signal.signal(signal.SIGTERM, _raise_interrupt)
    try:
        with HumanSubscriber(a.sensor) as sub:
            return _run(sub, a)
    except KeyboardInterrupt:
        return 0
    except ListenerWaitError as e:
        if "InterruptSignal" in str(e.args):
            return 0
        raise


def _raise_interrupt(signum, frame):
    raise KeyboardInterrupt


def _run(sub: HumanSubscriber, a) -> int:
    if a.stats:
        deadline = time.monotonic() + a.timeout
        while time.monotonic() < deadline:
            latest = None
            for s in sub.stats():
                latest = s
            if latest is not None:
                print(json.dumps(stats_dict(latest)), flush=True)
                return 0
        print(f"no stats on livehps/{a.sensor}/stats within {a.timeout} s", file=sys.stderr)
        return 1
    n = 0
    last = time.monotonic()
    while True:
        for f in sub.frames():
            n += 1
            last = time.monotonic()
            if a.json:
                print(json.dumps(frame_dict(f, a.sensor_frame)), flush=True)
            else:
                people = ", ".join(f"#{p.track_id} {p.num_points} pts" for p in f.persons[: f.n_persons])
                print(f"frame {f.frame_id} ({f.n_persons} persons, {frame_name(f.frame)} frame) {people}", flush=True)
            if a.count and n >= a.count:
                return 0
        if n and a.idle_timeout is not None and time.monotonic() - last > a.idle_timeout:
            return 0


if __name__ == "__main__":
    sys.exit(main())
