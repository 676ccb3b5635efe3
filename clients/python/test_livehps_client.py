"""Tests of the Python client's ctypes mirror and helpers (run by scripts/test.sh; the
iceoryx2 round trip skips without the iceoryx2 package). tests/e2e_subscribers.rs checks the
layout against the Rust one and reads frames and stats the Rust daemon side publishes."""
import ctypes
import glob
import math
import os
import signal
import subprocess
import sys
import time

import pytest

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import livehps_client as lc  # noqa: E402


def mount_matrix(h, pitch_deg, roll_deg):
    """docs/frames.md: R = Ry(pitch) Rx(roll), t = (0, 0, h), row-major 4x4."""
    p, r = math.radians(pitch_deg), math.radians(roll_deg)
    sp, cp, sr, cr = math.sin(p), math.cos(p), math.sin(r), math.cos(r)
    return [cp, sp * sr, sp * cr, 0.0, 0.0, cr, -sr, 0.0, -sp, cp * sr, cp * cr, h, 0.0, 0.0, 0.0, 1.0]


def apply(m, p):
    return [sum(m[4 * r + k] * p[k] for k in range(3)) + m[4 * r + 3] for r in range(3)]


def world_frame(h=4.0, pitch=6.0, roll=-2.0):
    f = lc.HumanFrame()
    f.layout_version = lc.LAYOUT_VERSION
    f.frame_id = 7
    f.n_persons = 1
    f.frame = lc.FRAME_WORLD
    f.mount_source = lc.MOUNT_SOURCES.index("imu+ground")
    m = mount_matrix(h, pitch, roll)
    for i, v in enumerate(m):
        f.sensor_to_world[i] = v
    return f, m


def close(a, b, tol=1e-5):
    return all(abs(x - y) <= tol for x, y in zip(a, b))


def test_layout_version_3_appends_frame_and_mount():
    assert lc.LAYOUT_VERSION == 3
    person = ctypes.sizeof(lc.Person)
    end = 40 + lc.MAX_PERSONS * person
    assert lc.HumanFrame.persons.offset == 40
    assert lc.HumanFrame.frame.offset == end
    assert lc.HumanFrame.mount_source.offset == end + 4
    assert lc.HumanFrame.sensor_to_world.offset == end + 8
    assert ctypes.sizeof(lc.HumanFrame) == end + 8 + 64
    v2 = 8 + 18 * 8 + 48 + 13 * 8 + 16
    assert lc.Stats.mount_height_m.offset == v2
    assert lc.Stats.mount_sensor_to_world.offset == v2 + 40
    assert ctypes.sizeof(lc.Stats) == v2 + 40 + 64
    lay = lc.layout()
    assert lay["layout_version"] == 3
    assert len(lay["Stats"]["offsets"]) == 50
    assert len(lay["HumanFrame"]["offsets"]) == 10


def test_world_frame_points_go_back_to_the_sensor_frame():
    f, m = world_frame()
    pelvis, head = [6.0, 0.5, -3.1], [6.1, 0.45, -2.5]
    p = f.persons[0]
    p.track_id = 3
    p.translation[:] = apply(m, pelvis)
    p.joints[0][:] = apply(m, pelvis)
    p.joints[15][:] = apply(m, head)
    s2w = lc.sensor_to_world(f)
    assert close(s2w[2], m[8:12]) and s2w[3] == [0.0, 0.0, 0.0, 1.0]
    assert close(lc.to_sensor(f, p.translation), pelvis)
    back = lc.to_sensor(f, [p.joints[0], p.joints[15]])
    assert close(back[0], pelvis) and close(back[1], head)
    # world_to_sensor is the inverse of sensor_to_world.
    w2s = lc.world_to_sensor(f)
    q = apply([v for row in w2s for v in row], apply(m, head))
    assert close(q, head)
    # The global orientation: R^T R = I.
    r = [m[0:3], m[4:7], m[8:11]]
    rs = lc.rotation_to_sensor(f, r)
    assert close([v for row in rs for v in row], [1, 0, 0, 0, 1, 0, 0, 0, 1])
    d = lc.frame_dict(f)
    assert d["frame"] == "world" and d["mount_source"] == "imu+ground"
    assert close(d["sensor_to_world"], m)
    assert close(d["persons"][0]["translation"], apply(m, pelvis))
    ds = lc.frame_dict(f, sensor_frame=True)
    assert ds["frame"] == "sensor"
    assert ds["sensor_to_world"] == [1.0, 0, 0, 0, 0, 1.0, 0, 0, 0, 0, 1.0, 0, 0, 0, 0, 1.0]
    assert close(ds["persons"][0]["translation"], pelvis)
    assert close(ds["persons"][0]["joints"][15], head)


def test_sensor_frame_is_the_identity():
    f = lc.HumanFrame()
    f.layout_version = lc.LAYOUT_VERSION
    for i in (0, 5, 10, 15):
        f.sensor_to_world[i] = 1.0
    assert lc.frame_name(f.frame) == "sensor"
    assert lc.mount_source_name(f.mount_source) == "level"
    assert lc.to_sensor(f, [1.0, 2.0, 3.0]) == [1.0, 2.0, 3.0]
    assert lc.frame_name(9) == "unknown" and lc.mount_source_name(9) == "unknown"


def test_version_check():
    f = lc.HumanFrame()
    f.layout_version = lc.LAYOUT_VERSION
    lc.check_version(f)
    f.layout_version = 2
    with pytest.raises(lc.LayoutMismatch, match="layout version 2"):
        lc.check_version(f)
    s = lc.Stats()
    with pytest.raises(lc.LayoutMismatch):
        lc.check_version(s)


def test_stats_mount_fields():
    s = lc.Stats()
    s.layout_version = lc.LAYOUT_VERSION
    s.mount_height_m, s.mount_pitch_deg, s.mount_roll_deg = 4.0, 6.0, -2.0
    s.mount_source = lc.MOUNT_SOURCES.index("imu+ground")
    s.mount_confident = 1
    s.mount_ground_candidates, s.mount_ground_inliers = 1500, 1234
    s.mount_ground_rms_m = 0.012
    s.mount_imu_samples = 400
    s.mount_imu_ground_deg = 0.25
    for i, v in enumerate(mount_matrix(4.0, 6.0, -2.0)):
        s.mount_sensor_to_world[i] = v
    m = lc.mount_dict(s)
    assert m["source"] == "imu+ground" and m["confident"] is True
    assert (m["ground_candidates"], m["ground_inliers"], m["imu_samples"]) == (1500, 1234, 400)
    assert abs(m["ground_rms_m"] - 0.012) < 1e-7 and m["imu_ground_deg"] == 0.25
    assert m["height_m"] == 4.0 and m["sensor_to_world"][11] == 4.0
    d = lc.stats_dict(s)
    assert d["mount"] == m and d["mount_ground_inliers"] == 1234
    s.mount_source = 0
    assert lc.mount_dict(s)["imu_ground_deg"] is None


def test_python_publisher_to_client_round_trip():
    pytest.importorskip("iceoryx2")
    sensor = f"pytest-{os.getpid()}"
    sub = lc.HumanSubscriber(sensor)
    pub = sub._service(sensor, "humans", lc.HumanFrame).publisher_builder().create()
    f, m = world_frame()
    f.persons[0].joints[15][:] = apply(m, [6.1, 0.45, -2.5])
    pub.send_copy(f)
    got = list(sub.frames(timeout_s=0.05))
    assert len(got) == 1
    g = got[0]
    assert g.frame == lc.FRAME_WORLD and close(list(g.sensor_to_world), m)
    assert close(lc.to_sensor(g, g.persons[0].joints[15]), [6.1, 0.45, -2.5])


def _node_dirs_of(pid: int) -> list[str]:
    """iceoryx2 node directories whose details name process `pid` (iceoryx2's default root)."""
    found = []
    for details in glob.glob("/tmp/iceoryx2/nodes/*/iox2_node.details"):
        try:
            text = open(details, "rb").read().decode("utf-8", "replace")
        except OSError:
            continue
        if f"process = {pid}\n" in text:
            found.append(os.path.dirname(details))
    return found


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_client_stops_cleanly_on_sigint_and_sigterm(sig):
    """Ctrl-C or `kill` (systemd's stop) ends the client within 1 s with exit 0, no traceback,
    and its iceoryx2 node removed (no stale files for the daemon to clean up)."""
    pytest.importorskip("iceoryx2")
    script = os.path.join(os.path.dirname(__file__), "livehps_client.py")
    p = subprocess.Popen([sys.executable, script, "--sensor", f"pytest-stop-{os.getpid()}"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 20
        while not _node_dirs_of(p.pid):
            assert p.poll() is None, p.stderr.read().decode()
            assert time.monotonic() < deadline, "the client's node never appeared"
            time.sleep(0.05)
        time.sleep(0.3)  # inside its wait loop
        t = time.monotonic()
        p.send_signal(sig)
        rc = p.wait(timeout=5)
        took = time.monotonic() - t
        err = p.stderr.read().decode()
    finally:
        if p.poll() is None:
            p.kill()
    assert rc == 0, err
    assert took < 1.0
    assert "Traceback" not in err and "Error" not in err, err
    assert _node_dirs_of(p.pid) == []
