"""Evaluation on held-out subjects: the paper's main metrics, its generalization table (error
against input length and against points on the body), and a comparison table over runs
(LiveHPS, ablations, LIP baseline)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import torch

from .batches import canonicalize, outputs_to_sensor, Windows
from .data import load_split, raw_split
from .metrics import evaluate_frames, jitter
from .smpl import BodyModel, sixd_to_matrix

LENGTHS = [1, 4, 8, 16, 32]
POINT_BINS = [(0, 100), (100, 200), (200, 300), (300, 1000), (1000, None)]


@torch.no_grad()
def predict(model, body, windows: Windows, T: int | None = None, batch: int = 16, limit: int | None = None):
    """Runs the model over non-overlapping windows; returns per-frame predictions and truth
    (flattened over windows and frames), the (seq, start) of each window and window length."""
    model.eval()
    P = {"rotmats": [], "betas": [], "trans": [], "joints_global": []}
    G = {"rotmats": [], "betas": [], "trans": [], "num_points": [], "true_points": []}
    items = []
    dev = next(model.parameters()).device if isinstance(model, torch.nn.Module) else torch.device("cpu")
    for b, chunk in windows.eval_windows(batch, T, limit):
        # The network works in each window's canonical heading frame (batches.canonicalize);
        # its outputs go back to the sensor frame, where the truth and raw points are.
        cb = canonicalize(b, None)
        out = {k: v.cpu() for k, v in model(cb["points"].to(dev)).items()}
        out = outputs_to_sensor(out, cb["heading"], body)
        B, t = b["trans"].shape[:2]
        P["rotmats"].append(sixd_to_matrix(out["pose6d"]).reshape(B * t, 24, 3, 3))
        P["betas"].append(out["betas"][:, None].expand(B, t, -1).reshape(B * t, -1))
        tr = b["loc"] + out["trans_bias"]
        P["trans"].append(tr.reshape(B * t, 3))
        P["joints_global"].append((out["joints"] + tr[:, :, None]).reshape(B, t, 24, 3))
        G["rotmats"].append(b["rotmats"].reshape(B * t, 24, 3, 3))
        G["betas"].append(b["betas"][:, None].expand(B, t, -1).reshape(B * t, -1))
        G["trans"].append(b["trans"].reshape(B * t, 3))
        G["num_points"].append(b["num_points"].reshape(B * t))
        G["true_points"].append(b["true_points"].reshape(B * t))
        items.append(chunk)
    cat = lambda d: {k: torch.cat(v) for k, v in d.items()}  # noqa: E731
    return cat(P), cat(G), np.concatenate(items), t


def _frames_points(raw_pts, raw_num, items, t):
    seq = np.repeat(items[:, 0], t)
    fr = (items[:, 1][:, None] + np.arange(t)[None]).reshape(-1)
    return torch.from_numpy(raw_pts[seq, fr]), torch.from_numpy(raw_num[seq, fr])


def _select(d: dict, mask: torch.Tensor) -> dict:
    return {k: d[k][mask] for k in ("rotmats", "betas", "trans")}


def full_metrics(model, body: BodyModel, windows: Windows, raw, fps: float, T=None, limit=None) -> dict:
    pred, true, items, t = predict(model, body, windows, T, limit=limit)
    pts, num = _frames_points(*raw, items, t) if raw is not None else (None, None)
    res = evaluate_frames(body, pred, true, pts, num)
    res["jitter"] = jitter(pred["joints_global"], fps)
    res["frames"] = int(pred["trans"].shape[0])
    return res


def points_table(model, body, windows, raw, limit=None) -> dict:
    pred, true, items, t = predict(model, body, windows, limit=limit)
    pts, num = _frames_points(*raw, items, t)
    out = {}
    # Binned by the returns on the person (simulator's true_points: after occlusion, before the
    # subsample to max_points), as the paper's "points on human"; frames with no stored point
    # are left out (the model saw nothing).
    stored = true["num_points"] > 0
    for lo, hi in POINT_BINS:
        n = true["true_points"]
        m = (n >= lo) & (n < hi) if hi is not None else (n >= lo)
        m = m & stored
        name = f"{lo}-{hi}" if hi is not None else f">{lo}"
        if int(m.sum()) == 0:
            out[name] = {"frames": 0}
            continue
        r = evaluate_frames(body, _select(pred, m), _select(true, m), pts[m], num[m])
        r["frames"] = int(m.sum())
        out[name] = r
    return out


def evaluate_run(model, body, data_dir, split="test", limit=None, tables=True) -> dict:
    d = load_split(data_dir, split, limit=limit)
    raw = raw_split(data_dir, split, limit=limit)
    T = model.cfg.T
    w = Windows(d, T)
    fps = float(d["fps"])
    res = {"split": split, "main": full_metrics(model, body, w, raw, fps), "skipped_empty_sequences": w.skipped}
    if tables:
        # An exported model has T fixed in its graph: only the torch model runs shorter windows.
        lengths = [L for L in LENGTHS if L <= T] if isinstance(model, torch.nn.Module) else [T]
        # Shorter windows tile the same frames; 32 sequences keep this table to minutes on CPU.
        short = Windows({k: v[:32] if np.ndim(v) else v for k, v in d.items()}, T)
        res["lengths"] = {str(L): full_metrics(model, body, short, raw, fps, T=L) for L in lengths}
        res["points"] = points_table(model, body, w, raw)
    return res


COLS = [("J_err_P", "J/V Err(P)", "V_err_P"), ("J_err_PS", "J/V Err(PS)", "V_err_PS"),
        ("J_err_PST", "J/V Err(PST)", "V_err_PST"), ("ang_err", "Ang Err", None),
        ("sucd", "SUCD", None), ("jitter", "Jitter", None)]


def _cell(r: dict, key: str, vkey: str | None) -> str:
    if key not in r or r[key] is None or (isinstance(r[key], float) and math.isnan(r[key])):
        return "-"
    return f"{r[key]:.2f}/{r[vkey]:.2f}" if vkey else f"{r[key]:.2f}"


def markdown_table(rows: dict[str, dict]) -> str:
    head = "| model | " + " | ".join(c[1] for c in COLS) + " | frames |"
    sep = "|" + "---|" * (len(COLS) + 2)
    lines = [head, sep]
    for name, r in rows.items():
        lines.append(f"| {name} | " + " | ".join(_cell(r, k, v) for k, _, v in COLS) + f" | {r.get('frames', '-')} |")
    return "\n".join(lines)


def write_report(res: dict, out: Path, name: str) -> str:
    md = [f"## {name} on the {res['split']} subjects\n", markdown_table({name: res["main"]})]
    if "lengths" in res:
        md += ["\n### Input length (frames)\n", markdown_table({f"T={k}": v for k, v in res["lengths"].items()})]
        md += ["\n### Points on the body per frame\n", markdown_table({k: v for k, v in res["points"].items()})]
    text = "\n".join(md) + "\n"
    (out / "final.json").write_text(json.dumps(res, indent=1))
    (out / "final.md").write_text(text)
    return text
