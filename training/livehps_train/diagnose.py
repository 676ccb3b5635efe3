"""What limits a model (issue 17): its error per distance band, per joint and per
points-on-body bin, the global orientation on its own, the training subjects against the test
subjects (under- or over-fitting), and the two reference rows (reference.py) that show what
the network adds. `python -m livehps_train diagnose RUN --data DIR [--onnx FILE]` writes
diagnose.json and diagnose.md beside the run (or to --out)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch

from .batches import Windows
from .config import NUM_JOINTS
from .data import load_split, raw_split
from .evaluate import _frames_points, _select, markdown_table, predict
from .metrics import evaluate_frames, jitter
from .reference import MeanPose, nearest_neighbour_predict, root_errors
from .smpl import BodyModel, full_vertices

# The bands: the near band (2-10 m) and the training distances (2-35 m) in between.
BANDS = [(2.0, 10.0), (10.0, 20.0), (20.0, 35.0), (2.0, 35.0)]
JOINT_NAMES = ["pelvis", "l_hip", "r_hip", "spine1", "l_knee", "r_knee", "spine2", "l_ankle", "r_ankle",
               "spine3", "l_foot", "r_foot", "neck", "l_collar", "r_collar", "head", "l_shoulder",
               "r_shoulder", "l_elbow", "r_elbow", "l_wrist", "r_wrist", "l_hand", "r_hand"]


def frame_distance(true: dict) -> torch.Tensor:
    """Horizontal distance (m) of the true SMPL translation from the sensor (world frame)."""
    return true["trans"][:, :2].norm(dim=-1)


@torch.no_grad()
def breakdown(body: BodyModel, pred: dict, true: dict, pts=None, num=None) -> dict:
    """Main metrics, per distance band, per joint (PST, mm) and the root on its own."""
    stored = true["num_points"] > 0
    out = {"all": evaluate_frames(body, _select(pred, stored), _select(true, stored),
                                  pts[stored] if pts is not None else None, num[stored] if num is not None else None)}
    out["all"]["frames"] = int(stored.sum())
    dist = frame_distance(true)
    for lo, hi in BANDS:
        m = stored & (dist >= lo) & (dist < hi)
        key = f"{lo:g}-{hi:g} m"
        if int(m.sum()) == 0:
            out[key] = {"frames": 0}
            continue
        r = evaluate_frames(body, _select(pred, m), _select(true, m))
        r["frames"] = int(m.sum())
        out[key] = r
    pj, prot, _ = full_vertices(body, pred["rotmats"][stored], pred["betas"][stored], pred["trans"][stored])
    tj, trot, _ = full_vertices(body, true["rotmats"][stored], true["betas"][stored], true["trans"][stored])
    per_joint = ((pj - tj).norm(dim=-1).mean(0) * 1000.0).tolist()
    out["per_joint_PST_mm"] = dict(zip(JOINT_NAMES, per_joint))
    out["root"] = root_errors(prot[:, 0], trot[:, 0])
    return out


def _windows(data: str, split: str, T: int, limit: int | None):
    return Windows(load_split(data, split, limit=limit), T)


def diagnose(model, body: BodyModel, data: str, train_limit: int = 64, test_limit: int | None = None,
             nn_limit: int = 24, baselines: bool = True) -> dict:
    T = model.cfg.T
    test = _windows(data, "test", T, test_limit)
    raw = raw_split(data, "test", limit=test_limit)
    res: dict = {"data": str(data)}
    pred, true, items, t = predict(model, body, test)
    pts, num = _frames_points(*raw, items, t)
    res["model"] = breakdown(body, pred, true, pts, num)
    res["model"]["all"]["jitter"] = jitter(pred["joints_global"], 10.0)
    # Training subjects (a fresh sample of the same motions, shapes and distances) against the
    # test subjects: a gap means over-fitting, no gap and a high error under-fitting.
    train = _windows(data, "train", T, train_limit)
    pr, tr, _, _ = predict(model, body, train)
    res["train_subjects"] = breakdown(body, pr, tr)
    if baselines:
        mean = MeanPose.fit(model.cfg, _windows(data, "train", T, None), body)
        pm, tm, _, _ = predict(mean, body, test)
        res["mean_pose"] = breakdown(body, pm, tm)
        nn_test = _windows(data, "test", T, nn_limit)
        pn, tn = nearest_neighbour_predict(body, train, nn_test)
        res["nearest_neighbour_true_root"] = breakdown(body, pn, tn)
        # The same frames for the model, so the two rows compare like for like.
        pmn, tmn, _, _ = predict(model, body, nn_test)
        res["model_on_nn_frames"] = breakdown(body, pmn, tmn)
    return res


def report(res: dict) -> str:
    rows = {}
    for name, key in [("model", "model"), ("model, training subjects", "train_subjects"),
                      ("constant mean pose", "mean_pose"),
                      ("nearest neighbour given the true root (subset)", "nearest_neighbour_true_root"),
                      ("model on the same subset", "model_on_nn_frames")]:
        if key in res:
            rows[name] = res[key]["all"]
    md = ["### Reference rows (test subjects unless named)", "", markdown_table(rows), ""]
    bands = {}
    for name, key in [("model", "model"), ("constant mean pose", "mean_pose")]:
        if key in res:
            for b in [k for k in res[key] if k.endswith(" m")]:
                bands[f"{name}, {b}"] = res[key][b]
    md += ["### Distance bands (horizontal distance from the sensor)", "", markdown_table(bands), ""]
    md += ["### Global orientation", "", "| rows | median deg | mean deg | heading off > 90 deg |", "|---|---|---|---|"]
    for name, key in [("model", "model"), ("model, training subjects", "train_subjects"), ("constant mean pose", "mean_pose")]:
        if key in res:
            r = res[key]["root"]
            md.append(f"| {name} | {r['root_err_median']:.1f} | {r['root_err_mean']:.1f} | {100 * r['heading_flip_share']:.1f}% |")
    pj = res["model"]["per_joint_PST_mm"]
    md += ["", "### Per joint, J Err(PST) mm (model, test subjects)", "",
           "| " + " | ".join(pj) + " |", "|" + "---|" * len(pj), "| " + " | ".join(f"{v:.0f}" for v in pj.values()) + " |", ""]
    return "\n".join(md)


def write(res: dict, dest: Path) -> str:
    dest.mkdir(parents=True, exist_ok=True)
    (dest / "diagnose.json").write_text(json.dumps(res, indent=1))
    text = report(res)
    (dest / "diagnose.md").write_text(text)
    return text
