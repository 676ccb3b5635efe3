#!/usr/bin/env python3
"""Generate Ouster reference data with the official ouster-sdk, for our Rust decoder tests.

For every pcap in the captures folder (paired with its metadata JSON) this writes
<out>/<pcap stem>/ containing:

  info.json      capture-level summary: files used, sdk version, product line, fw, profile,
                 header type, H, W, columns_per_packet, column_window, pixel_shift_by_row,
                 ports, packet counts, CRC statistics, list of arrays written (shape, dtype)
  scans.json     list, one entry per scan the SDK yields (frame_id, W, H, valid columns,
                 measurement ids, packets received/expected, valid pixel counts, ...)
  packets.json   list, one entry per lidar packet (header fields, column ids, CRC)
  imu.json       list, one entry per IMU packet (SDK-decoded: m/s^2, rad/s, timestamps)
  range.npy      S x H x W uint32, STAGGERED (as the SDK LidarScan holds it), first return, mm
  range2.npy     second return (dual profiles only)
  signal.npy, signal2.npy, reflectivity.npy, reflectivity2.npy, nir.npy, flags.npy,
  flags2.npy, window.npy   where the profile has them, SDK dtype, staggered
  status.npy     S x W uint32 column status; measurement_id.npy (uint16), timestamp.npy (uint64)
  xyz.npy        S x H x W x 3 float64, core.XYZLut(info, use_extrinsics=False) on the staggered
                 scan: metres, SENSOR frame (lidar_to_sensor_transform applied, extrinsics not)
  xyz_extrinsics.npy  only when the metadata's extrinsic (sensor_to_body) is not identity
  xyz_lidar.npy  only with --lidar-frame: same LUT with lidar_to_sensor_transform = identity

Plus <out>/index.json listing processed and skipped captures (with reasons).

Usage (from the repo root):
  python3 -m venv .venv && .venv/bin/pip install -r tests/reference/requirements.txt
  .venv/bin/python tests/reference/make_ouster_reference.py \
      --captures ../shared/captures/ouster-sdk --out target/ouster-ref

Output is generated at test time into target/ and never committed.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import time
import traceback
from pathlib import Path

import numpy as np

REPO_ROOT = Path(__file__).resolve().parents[2]
DEFAULT_CAPTURES = REPO_ROOT / ".." / "shared" / "captures" / "ouster-sdk"
DEFAULT_OUT = REPO_ROOT / "target" / "ouster-ref"

# Pairings that the name heuristic below cannot find (pcap file name -> metadata file name).
KNOWN_PAIRS = {
    "OS-1-64_1024x10_fw20.pcap": "OS-1-64_sensor_config_reduced.json",
}

# SDK field name -> output file stem
PIXEL_FIELDS = [
    ("RANGE", "range"),
    ("RANGE2", "range2"),
    ("SIGNAL", "signal"),
    ("SIGNAL2", "signal2"),
    ("REFLECTIVITY", "reflectivity"),
    ("REFLECTIVITY2", "reflectivity2"),
    ("NEAR_IR", "nir"),
    ("FLAGS", "flags"),
    ("FLAGS2", "flags2"),
    ("WINDOW", "window"),
]


def log(msg: str) -> None:
    print(msg, flush=True)


def is_metadata_json(path: Path) -> bool:
    """True for sensor metadata; False for e.g. the *_digest.json test digests."""
    if path.name.endswith("_digest.json"):
        return False
    try:
        doc = json.loads(path.read_text())
    except (OSError, ValueError):
        return False
    if not isinstance(doc, dict) or "packet_hash" in doc:
        return False
    return "beam_intrinsics" in doc or "beam_altitude_angles" in doc


def find_metadata(pcap: Path, jsons: list[Path]) -> Path | None:
    by_name = {j.name: j for j in jsons}
    if pcap.name in KNOWN_PAIRS and KNOWN_PAIRS[pcap.name] in by_name:
        return by_name[KNOWN_PAIRS[pcap.name]]
    # strip trailing "_xxx" / "-xxx" segments until <stem>.json or <stem>_0.json exists
    stem = pcap.stem
    while stem:
        for cand in (stem + ".json", stem + "_0.json"):
            if cand in by_name:
                return by_name[cand]
        cut = max(stem.rfind("_"), stem.rfind("-"))
        if cut <= 0:
            break
        stem = stem[:cut]
    return None


def safe(fn, *args):
    """Call an SDK accessor; None when the packet type does not carry that field."""
    try:
        v = fn(*args)
    except Exception:  # noqa: BLE001 - SDK raises RuntimeError for absent legacy fields
        return None
    if hasattr(v, "value"):  # nanobind enums (ShotLimitingStatus, ...)
        try:
            return int(v.value)
        except Exception:  # noqa: BLE001
            return str(v)
    if isinstance(v, np.generic):
        return v.item()
    return v


def write_records(path: Path, records: list) -> None:
    """A JSON list with one compact record per line."""
    body = ",\n".join(json.dumps(r, separators=(",", ":")) for r in records)
    path.write_text("[\n" + body + "\n]\n" if records else "[]\n")


def hex64(v):
    return None if v is None else f"0x{int(v):016x}"


def enum_name(v) -> str:
    return str(v).split(".")[-1]


def collect_packets(core, pcap_mod, pcap: Path, meta: Path):
    """Lidar packet headers + IMU packets, as decoded by the SDK."""
    src = pcap_mod.PcapPacketSource(str(pcap), meta=[str(meta)])
    info = src.sensor_info[0]
    pf = core.PacketFormat(info)
    lidar, imu = [], []
    for n, item in enumerate(src):
        pkt = item[1] if isinstance(item, tuple) else item
        buf = pkt.buf
        if isinstance(pkt, core.LidarPacket):
            mids = pf.packet_header(core.ColHeader.MEASUREMENT_ID, buf)
            status = pf.packet_header(core.ColHeader.STATUS, buf)
            crc_footer = safe(pkt.crc)
            crc_calc = safe(pkt.calculate_crc) if pf.packet_footer_size else None
            lidar.append({
                "index": n,
                "size": int(len(buf)),
                "host_timestamp": int(pkt.host_timestamp),
                "packet_type": safe(pkt.packet_type),
                "frame_id": safe(pkt.frame_id),
                "init_id": safe(pkt.init_id),
                "prod_sn": safe(pkt.prod_sn),
                "alert_flags": safe(pkt.alert_flags),
                "countdown_thermal_shutdown": safe(pkt.countdown_thermal_shutdown),
                "countdown_shot_limiting": safe(pkt.countdown_shot_limiting),
                "thermal_shutdown": safe(pkt.thermal_shutdown),
                "shot_limiting": safe(pkt.shot_limiting),
                "first_measurement_id": int(mids[0]),
                "last_measurement_id": int(mids[-1]),
                "valid_columns": int(np.count_nonzero(np.asarray(status) & 1)),
                "crc_footer": hex64(crc_footer),  # SDK: None for LEGACY and FUSA
                "crc_calculated": hex64(crc_calc),
                "crc_valid": None if crc_footer is None else bool(crc_footer == crc_calc),
            })
        elif isinstance(pkt, core.ImuPacket):
            rec = {
                "index": n,
                "size": int(len(buf)),
                "host_timestamp": int(pkt.host_timestamp),
                "packet_type": safe(pkt.packet_type),
                "frame_id": safe(pkt.frame_id),
                "init_id": safe(pkt.init_id),
                "prod_sn": safe(pkt.prod_sn),
                "alert_flags": safe(pkt.alert_flags),
                "sys_ts": safe(pkt.sys_ts),
                "accel_ts": safe(pkt.accel_ts),
                "gyro_ts": safe(pkt.gyro_ts),
                "nmea_ts": safe(pkt.nmea_ts),
                "timestamp": [int(x) for x in pkt.timestamp()],
                "measurement_id": [int(x) for x in pkt.measurement_id()],
                "status": [int(x) for x in pkt.status()],
                "accel_m_s2": np.asarray(pkt.accel(), dtype=np.float64).tolist(),
                "gyro_rad_s": np.asarray(pkt.gyro(), dtype=np.float64).tolist(),
                "crc_footer": hex64(safe(pkt.crc)),
            }
            nmea = safe(pkt.nmea_sentence)
            rec["nmea_sentence"] = None if nmea is None else nmea.rstrip("\x00")
            if rec["crc_footer"] is not None:
                calc = safe(pkt.calculate_crc)
                rec["crc_calculated"] = hex64(calc)
                rec["crc_valid"] = int(rec["crc_footer"], 16) == calc
            imu.append(rec)
    extra = {
        "size_error_count": safe(lambda: int(src.size_error_count)),
        "id_error_count": safe(lambda: int(src.id_error_count)),
    }
    src.close()
    return lidar, imu, extra


def process(core, open_source, pcap_mod, pcap: Path, meta: Path, out_dir: Path,
            lidar_frame: bool) -> dict:
    if out_dir.exists():
        shutil.rmtree(out_dir)
    out_dir.mkdir(parents=True)

    src = open_source(str(pcap), meta=[str(meta)])
    info = src.sensor_info[0]
    fmt = info.format
    h, w = int(fmt.pixels_per_column), int(fmt.columns_per_frame)
    s2b = np.asarray(info.sensor_to_body)
    extrinsics_identity = bool(np.allclose(s2b, np.eye(4)))

    summary = {
        "pcap": pcap.name,
        "metadata": meta.name,
        "sdk": "ouster-sdk " + str(core.client_version() if callable(core.client_version)
                                   else core.client_version),
        "prod_line": info.prod_line,
        "fw_rev": info.fw_rev,
        "image_rev": info.image_rev,
        "prod_sn": int(info.sn),
        "init_id": int(info.init_id),
        "udp_profile_lidar": enum_name(fmt.udp_profile_lidar),
        "udp_profile_imu": enum_name(fmt.udp_profile_imu),
        "header_type": enum_name(fmt.header_type),
        "h": h,
        "w": w,
        "columns_per_packet": int(fmt.columns_per_packet),
        "column_window": list(fmt.column_window),
        "fps": int(fmt.fps),
        "imu_measurements_per_packet": int(fmt.imu_measurements_per_packet),
        "imu_packets_per_frame": int(fmt.imu_packets_per_frame),
        "pixel_shift_by_row": [int(x) for x in fmt.pixel_shift_by_row],
        "udp_port_lidar": info.config.udp_port_lidar,
        "udp_port_imu": info.config.udp_port_imu,
        "lidar_origin_to_beam_origin_mm": float(info.lidar_origin_to_beam_origin_mm),
        "beam_to_lidar_transform": np.asarray(info.beam_to_lidar_transform).ravel().tolist(),
        "lidar_to_sensor_transform": np.asarray(info.lidar_to_sensor_transform).ravel().tolist(),
        "extrinsics_identity": extrinsics_identity,
        "xyz_frame": "sensor (XYZLut use_extrinsics=False), metres",
        "range_layout": "staggered",
    }

    lidar_pkts, imu_pkts, pkt_extra = collect_packets(core, pcap_mod, pcap, meta)
    summary.update(pkt_extra)
    summary["lidar_packets"] = len(lidar_pkts)
    summary["imu_packets"] = len(imu_pkts)
    crc_vals = [p["crc_valid"] for p in lidar_pkts if p["crc_valid"] is not None]
    summary["lidar_crc_valid"] = sum(1 for v in crc_vals if v)
    summary["lidar_crc_invalid"] = sum(1 for v in crc_vals if not v)
    summary["lidar_crc_not_reported"] = len(lidar_pkts) - len(crc_vals)
    bad = {}
    for p in lidar_pkts:
        if p["crc_valid"] is False:
            bad[p["crc_footer"]] = bad.get(p["crc_footer"], 0) + 1
    # firmware that does not fill the CRC leaves 0 (v2.2) or 0xdeadbeef0000c0de (v2.3) there
    summary["lidar_crc_invalid_footer_values"] = bad
    write_records(out_dir / "packets.json", lidar_pkts)
    if imu_pkts:
        write_records(out_dir / "imu.json", imu_pkts)

    if fmt.udp_profile_lidar == core.UDPProfileLidar.OFF or not lidar_pkts:
        summary["scans"] = 0
        summary["note"] = ("no lidar data (udp_profile_lidar OFF or no lidar packets): "
                           "IMU/packet reference only")
        (out_dir / "scans.json").write_text("[]")
        (out_dir / "info.json").write_text(json.dumps(summary, indent=1))
        return summary

    lut = core.XYZLut(info, use_extrinsics=False)
    lut_ext = None if extrinsics_identity else core.XYZLut(info, use_extrinsics=True)
    lut_lidar = None
    if lidar_frame:
        info_l = core.SensorInfo(info.to_json_string())
        info_l.lidar_to_sensor_transform = np.eye(4)
        lut_lidar = core.XYZLut(info_l, use_extrinsics=False)

    arrays: dict[str, list[np.ndarray]] = {}
    scans = []

    def add(name, arr):
        arrays.setdefault(name, []).append(np.ascontiguousarray(arr))

    for i, fs in enumerate(src):
        sc = fs if isinstance(fs, core.LidarFrame) else fs[0]
        if sc is None:
            scans.append({"index": i, "missing": True})
            continue
        fields = set(sc.fields)
        rng = sc.field("RANGE")
        status = np.asarray(sc.status)
        mids = np.asarray(sc.measurement_id)
        ts = np.asarray(sc.timestamp)
        valid_cols = (status & 1) != 0
        pkt_ts = np.asarray(sc.packet_timestamp)
        entry = {
            "index": i,
            "pcap": pcap.name,
            "metadata": meta.name,
            "frame_id": int(sc.frame_id),
            "w": int(sc.w),
            "h": int(sc.h),
            "valid_columns": int(valid_cols.sum()),
            "first_valid_measurement_id": int(mids[valid_cols][0]) if valid_cols.any() else None,
            "last_valid_measurement_id": int(mids[valid_cols][-1]) if valid_cols.any() else None,
            "first_valid_timestamp": int(ts[valid_cols][0]) if valid_cols.any() else None,
            "last_valid_timestamp": int(ts[valid_cols][-1]) if valid_cols.any() else None,
            "packets_received": int(np.count_nonzero(pkt_ts)),
            "packets_expected": int(sc.packet_count),
            "complete": bool(sc.complete()),
            "valid_pixels": int(np.count_nonzero(rng)),
            "alert_flags": sorted({int(x) for x in np.asarray(sc.alert_flags)}),
            "thermal_shutdown": safe(sc.thermal_shutdown),
            "shot_limiting": safe(sc.shot_limiting),
            "shutdown_countdown": safe(lambda: int(sc.shutdown_countdown)),
            "shot_limiting_countdown": safe(lambda: int(sc.shot_limiting_countdown)),
            "fields": sorted(fields),
        }
        if "RANGE2" in fields:
            entry["valid_pixels2"] = int(np.count_nonzero(sc.field("RANGE2")))
        scans.append(entry)

        for sdk_name, stem in PIXEL_FIELDS:
            if sdk_name in fields:
                add(stem, sc.field(sdk_name))
        add("status", status)
        add("measurement_id", mids)
        add("timestamp", ts)
        add("xyz", lut(sc))
        if lut_ext is not None:
            add("xyz_extrinsics", lut_ext(sc))
        if lut_lidar is not None:
            add("xyz_lidar", lut_lidar(sc))

    written = {}
    for name, lst in arrays.items():
        arr = np.stack(lst)
        np.save(out_dir / f"{name}.npy", arr)
        written[name] = {"shape": list(arr.shape), "dtype": str(arr.dtype)}
    summary["scans"] = len(scans)
    summary["arrays"] = written
    write_records(out_dir / "scans.json", scans)
    (out_dir / "info.json").write_text(json.dumps(summary, indent=1))
    return summary


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--captures", type=Path, default=DEFAULT_CAPTURES,
                    help="folder with *.pcap and metadata *.json (default: %(default)s)")
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT,
                    help="output folder (default: %(default)s)")
    ap.add_argument("--only", nargs="*", default=None,
                    help="process only these pcap file names (or stems)")
    ap.add_argument("--pair", action="append", default=[], metavar="PCAP=JSON",
                    help="force a pcap/metadata pairing (file names inside --captures)")
    ap.add_argument("--lidar-frame", action="store_true",
                    help="also write xyz_lidar.npy (LUT with lidar_to_sensor_transform = I)")
    args = ap.parse_args(argv)

    try:
        from ouster.sdk import core, open_source
        from ouster.sdk import pcap as pcap_mod
    except ImportError as e:
        log(f"error: cannot import ouster-sdk ({e}); "
            f"install tests/reference/requirements.txt into a venv")
        return 2

    caps = args.captures.resolve()
    if not caps.is_dir():
        log(f"error: captures folder not found: {caps}")
        return 2
    out = args.out.resolve()
    out.mkdir(parents=True, exist_ok=True)

    for p in args.pair:
        k, _, v = p.partition("=")
        KNOWN_PAIRS[Path(k).name] = Path(v).name

    jsons = sorted(j for j in caps.glob("*.json") if is_metadata_json(j))
    pcaps = sorted(caps.glob("*.pcap")) + sorted(caps.glob("*.pcapng"))
    if args.only:
        want = set(args.only)
        pcaps = [p for p in pcaps if p.name in want or p.stem in want]

    t_all = time.perf_counter()
    processed, skipped = [], []
    for pcap in pcaps:
        meta = find_metadata(pcap, jsons)
        if meta is None:
            reason = "no metadata JSON found for this pcap"
            log(f"SKIP {pcap.name}: {reason}")
            skipped.append({"pcap": pcap.name, "reason": reason})
            continue
        t0 = time.perf_counter()
        try:
            s = process(core, open_source, pcap_mod, pcap, meta, out / pcap.stem,
                        args.lidar_frame)
        except Exception as e:  # noqa: BLE001 - report and go on with the next capture
            reason = f"{type(e).__name__}: " + " | ".join(
                x.strip() for x in str(e).splitlines() if x.strip())
            log(f"SKIP {pcap.name} (+ {meta.name}): {reason}")
            if "--verbose" in sys.argv:
                traceback.print_exc()
            skipped.append({"pcap": pcap.name, "metadata": meta.name, "reason": reason})
            continue
        s["seconds"] = round(time.perf_counter() - t0, 3)
        processed.append(s)
        log(f"ok   {pcap.name:<52} {meta.name:<52} {s['udp_profile_lidar']:<28} "
            f"{s['header_type']:<8} {s['h']:>3}x{s['w']:<4} scans={s['scans']} "
            f"lidar_pkts={s['lidar_packets']} imu_pkts={s['imu_packets']} "
            f"crc valid/mismatch/none={s['lidar_crc_valid']}/{s['lidar_crc_invalid']}/"
            f"{s['lidar_crc_not_reported']} ({s['seconds']}s)")

    total = round(time.perf_counter() - t_all, 3)
    index = {
        "captures": str(caps),
        "processed": [{k: s[k] for k in ("pcap", "metadata", "udp_profile_lidar",
                                         "header_type", "h", "w", "scans",
                                         "lidar_packets", "imu_packets")} for s in processed],
        "skipped": skipped,
        "seconds": total,
    }
    (out / "index.json").write_text(json.dumps(index, indent=1))
    log(f"{len(processed)} processed, {len(skipped)} skipped, {total}s -> {out}")
    for s in skipped:
        log(f"  skipped {s['pcap']}: {s['reason']}")
    return 0 if processed else 1


if __name__ == "__main__":
    sys.exit(main())
