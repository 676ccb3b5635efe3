"""Training: stage 1 pre-trains the vertex tracker (VAD), stage 2 trains the network with the
paper's losses against the frozen vertex tracker. Deterministic for a seed (CPU, fixed thread
count). A run directory holds config.json, metrics.jsonl (one line per epoch), checkpoint.pt
(the latest, for --resume), best.pt (best validation J Err(PST)), model.pt (final weights)
and final.json / final.md (the test-subject tables)."""

from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass, asdict
from pathlib import Path

import numpy as np
import torch

from .baselines import VARIANTS, build_model
from .batches import WindowMix, Windows, augment_heading, augment_mirror, canonicalize
from .config import ModelConfig, preset
from .data import load_split, read_manifest
from .evaluate import full_metrics
from .losses import LossWeights, livehps_loss
from .model import BodyTracker, count_parameters
from .pretrain import FrameJointHead, frame_joint_loss
from .smpl import SubsetBody, load_body, template_fps
from .vad import freeze, vertex_features, vertex_tracker_loss


@dataclass
class TrainConfig:
    # One dataset directory, or several separated by commas (e.g. one per sensor kind and
    # frame rate; made with the same clips and seed-independent split, so their subjects
    # agree). Validation uses the first.
    data: str
    out: str
    preset: str = "edge"
    variant: str = "livehps"
    epochs: int = 30
    steps: int = 0  # >0: train exactly this many optimizer steps (overrides epochs)
    vad_epochs: int = 3
    # Stage 0 (pretrain.py): per-frame PointNet pre-training, steps of `encoder_batch` frames
    # each from a different random window; 0 = the paper's recipe.
    encoder_steps: int = 0
    encoder_batch: int = 64
    encoder_lr: float = 2e-3
    # >0: an "epoch" is this many steps of seeded random windows (with replacement) instead of
    # one pass: on a big dataset it bounds the work lost to a kill (checkpoint per epoch).
    epoch_steps: int = 0
    batch: int = 8
    lr: float = 1e-3
    weight_decay: float = 1e-4
    seed: int = 0
    threads: int = 1  # 1: on a shared 2-core box, 2 threads were 3-5x slower (OpenMP waits)
    loss_vertices: int = 1723
    val_windows: int = 32
    max_minutes: float = 0.0  # 0: no limit; else stop (checkpointed) after this wall time
    limit: int = 0  # use only the first N training sequences (0: all)
    augment: bool = True
    T: int = 0  # 0: the preset's
    device: str = "cpu"  # "cuda" for the paper preset (untested here: no GPU was lent)
    # Warm start from another run's checkpoint.pt (a fine-tune, e.g. after adding a head):
    # its model weights where names and shapes match, its frozen vertex tracker; stages 0
    # and 1 are then done. The new parameters keep their init (heads start at zero).
    init: str = ""
    # Window strides drawn per training window, e.g. "1,2" on 20 Hz data trains on 20 and
    # 10 Hz windows (what the daemon sees from 1024x20 and 1024x10 sensors).
    strides: str = "1"
    # Loss weights that differ from the paper's (losses.LossWeights), e.g. "l8=100".
    loss: str = ""
    # Stage 2 leaves the stage-0 PointNet as it is (no gradient through it): a main step costs
    # its backward less (0.26 of 0.85 s for 8 windows of 32 frames on one core), for when the
    # encoder was pre-trained long on cheap per-frame steps.
    freeze_encoder: bool = False

    def data_dirs(self) -> list[str]:
        return [d for d in (x.strip() for x in self.data.split(",")) if d]

    def loss_weights(self) -> LossWeights:
        w = LossWeights()
        for part in (x.strip() for x in self.loss.split(",")):
            if not part:
                continue
            k, _, v = part.partition("=")
            if not hasattr(w, k) or not v:
                raise ValueError(f"--loss: {part!r} is not NAME=VALUE with NAME one of {sorted(w.to_dict())}")
            setattr(w, k, type(getattr(w, k))(float(v)))
        return w

    def stride_list(self) -> tuple[int, ...]:
        try:
            s = tuple(int(x) for x in self.strides.split(",") if x.strip())
        except ValueError:
            s = ()
        if not s or min(s) < 1:
            raise ValueError(f"--strides: {self.strides!r} is not a list of positive integers")
        return s

    def model_config(self) -> ModelConfig:
        over, _ = VARIANTS[self.variant]
        cfg = preset(self.preset, **over)
        if self.T:
            cfg = preset(self.preset, **over, T=self.T)
        return cfg


def _save(path: Path, obj) -> None:
    tmp = path.with_suffix(".tmp")
    torch.save(obj, tmp)
    os.replace(tmp, path)  # atomic: a kill mid-write never leaves a broken checkpoint


def _log(out: Path, rec: dict) -> None:
    with open(out / "metrics.jsonl", "a") as f:
        f.write(json.dumps(rec) + "\n")


def warm_start(model: torch.nn.Module, vtrack: torch.nn.Module | None, run: Path) -> list[str]:
    """Loads RUN/checkpoint.pt's weights into `model` where name and shape match and its vertex
    tracker into `vtrack`; returns the names of the model's tensors it did not have."""
    path = run / "checkpoint.pt"
    if not path.exists():
        raise FileNotFoundError(f"--init {run}: no checkpoint.pt there")
    st = torch.load(path, weights_only=False, map_location="cpu")
    own = model.state_dict()
    take = {k: v for k, v in st["model"].items() if k in own and own[k].shape == v.shape}
    unused = sorted(set(st["model"]) - set(take))
    if unused:
        raise ValueError(f"--init {run}: its tensors {unused[:5]} do not fit this model (other preset or variant?)")
    model.load_state_dict(take, strict=False)
    if vtrack is not None:
        if st.get("vtrack") is None:
            raise ValueError(f"--init {run}: its checkpoint has no vertex tracker (a run without VAD)")
        vtrack.load_state_dict(st["vtrack"])
    return sorted(set(own) - set(take))


def train(tc: TrainConfig, resume: bool = False, log=print, stop_after: int | None = None) -> Path:
    """stop_after: return after that many main epochs of this call, as if killed right after
    a checkpoint (tests use it to check that --resume continues the same run)."""
    torch.set_num_threads(tc.threads)
    torch.manual_seed(tc.seed)
    out = Path(tc.out)
    out.mkdir(parents=True, exist_ok=True)
    cfg = tc.model_config()
    use_vad = VARIANTS[tc.variant][1] and tc.vad_epochs > 0
    weights = tc.loss_weights()
    strides = tc.stride_list()
    dirs = tc.data_dirs()
    manifest = read_manifest(dirs[0])
    others = [read_manifest(d) for d in dirs[1:]]
    for d, m in zip(dirs[1:], others):
        if m.get("subjects") != manifest.get("subjects"):
            raise ValueError(f"{d}: its subject split {m.get('subjects')} differs from {dirs[0]}'s "
                             f"{manifest.get('subjects')}: test subjects would leak into training")

    ckpt_path = out / "checkpoint.pt"
    state = torch.load(ckpt_path, weights_only=False, map_location="cpu") if resume and ckpt_path.exists() else None
    if resume and state is None:
        log(f"{ckpt_path}: no checkpoint, starting fresh")
    if state is None:
        (out / "metrics.jsonl").unlink(missing_ok=True)
    (out / "config.json").write_text(json.dumps({
        "train": asdict(tc), "model": cfg.to_dict(), "loss": weights.to_dict(),
        "data": {"dir": str(tc.data), "seed": manifest.get("seed"), "counts": manifest.get("counts"),
                 "T": manifest.get("T"), "fps": manifest.get("fps"), "options": manifest.get("options"),
                 "others": [{"dir": d, "counts": m.get("counts"), "T": m.get("T"), "fps": m.get("fps"),
                             "options": m.get("options")} for d, m in zip(dirs[1:], others)]},
    }, indent=1))

    body = load_body()
    loss_body = SubsetBody(body, template_fps(body.v_template.numpy(), min(tc.loss_vertices, body.num_vertices)))
    t0 = time.time()
    train_sets = [Windows(load_split(d, "train", limit=tc.limit or None), cfg.T) for d in dirs]
    train_w = train_sets[0] if len(train_sets) == 1 else WindowMix(train_sets)
    val_w = Windows(load_split(dirs[0], "val"), cfg.T)
    log(f"data: {train_w.n} train / {val_w.n} val sequences of {train_w.seq_len} frames "
        f"({train_w.skipped} / {val_w.skipped} without any point skipped) "
        f"(preprocessed in {time.time() - t0:.0f} s)")

    dev = torch.device(tc.device)
    model = build_model(cfg).to(dev)
    vtrack = BodyTracker(cfg).to(dev) if use_vad else None
    loss_body = loss_body.to(dev)
    log(f"model {tc.preset}/{tc.variant}: {count_parameters(model)} parameters")
    opt = torch.optim.AdamW(model.parameters(), lr=tc.lr, weight_decay=tc.weight_decay)
    steps_per_epoch = tc.epoch_steps or train_w.steps_per_epoch(tc.batch)

    def batches():
        if tc.epoch_steps or len(train_sets) > 1 or strides != (1,):
            return (train_w.random_batch(rng, tc.batch, strides) for _ in range(steps_per_epoch))
        return train_w.epoch_batches(rng, tc.batch)

    total_steps = tc.steps or tc.epochs * steps_per_epoch
    epochs = -(-total_steps // steps_per_epoch)
    log(f"{total_steps} steps: {epochs} epochs of {steps_per_epoch} steps, batch {tc.batch}")
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=tc.lr, total_steps=total_steps,
                                                pct_start=0.05, anneal_strategy="cos")
    vopt = torch.optim.AdamW(vtrack.parameters(), lr=tc.lr, weight_decay=tc.weight_decay) if vtrack else None
    # Stage 0's temporary head, optimiser (encoder + head) and schedule.
    ehead = FrameJointHead(cfg.pointnet[-1], cfg.tracker_mlp, cfg.point_norm).to(dev)
    eparams = list(model.tracker.pointnet.parameters()) + list(ehead.parameters())
    eopt = torch.optim.AdamW(eparams, lr=tc.encoder_lr, weight_decay=tc.weight_decay)
    esched = torch.optim.lr_scheduler.OneCycleLR(eopt, max_lr=tc.encoder_lr, total_steps=max(1, tc.encoder_steps),
                                                 pct_start=0.05, anneal_strategy="cos")
    frames_w = WindowMix([Windows(w.d, 1) for w in train_sets]) if tc.encoder_steps else None
    rng = np.random.default_rng(tc.seed)
    epoch, vepoch, step, best, estep = 0, 0, 0, float("inf"), 0
    if state is not None:
        model.load_state_dict(state["model"])
        opt.load_state_dict(state["opt"])
        sched.load_state_dict(state["sched"])
        if vtrack is not None:
            vtrack.load_state_dict(state["vtrack"])
            vopt.load_state_dict(state["vopt"])
        rng.bit_generator.state = state["rng"]
        torch.set_rng_state(state["torch_rng"])
        epoch, vepoch, step, best = state["epoch"], state["vepoch"], state["step"], state["best"]
        estep = state.get("estep", 0)
        if state.get("ehead") is not None:
            ehead.load_state_dict(state["ehead"])
            eopt.load_state_dict(state["eopt"])
            esched.load_state_dict(state["esched"])
        log(f"resumed at encoder step {estep}, vertex epoch {vepoch}, epoch {epoch}, step {step}")
    elif tc.init:
        new = warm_start(model, vtrack, Path(tc.init))
        log(f"warm start from {tc.init}: {len(new)} new tensors ({', '.join(new) or 'none'})")
        estep, vepoch = tc.encoder_steps, tc.vad_epochs

    def checkpoint():
        _save(ckpt_path, {
            "model": model.state_dict(), "opt": opt.state_dict(), "sched": sched.state_dict(),
            "vtrack": vtrack.state_dict() if vtrack else None, "vopt": vopt.state_dict() if vopt else None,
            "rng": rng.bit_generator.state, "torch_rng": torch.get_rng_state(), "epoch": epoch,
            "vepoch": vepoch, "step": step, "best": best, "config": cfg.to_dict(), "estep": estep,
            "ehead": ehead.state_dict() if tc.encoder_steps else None,
            "eopt": eopt.state_dict() if tc.encoder_steps else None,
            "esched": esched.state_dict() if tc.encoder_steps else None,
        })

    start = time.time()

    def out_of_time() -> bool:
        return tc.max_minutes > 0 and time.time() - start > tc.max_minutes * 60

    def prep(b):
        b = augment_heading(augment_mirror(b, body, rng), body, rng) if tc.augment else b
        b = canonicalize(b, body)
        return {k: v.to(dev) for k, v in b.items()}

    # Stage 0: per-frame PointNet pre-training (pretrain.py), checkpointed every 500 steps.
    while frames_w is not None and estep < tc.encoder_steps and not out_of_time():
        model.train()
        te, losses = time.time(), []
        for _ in range(min(500, tc.encoder_steps - estep)):
            loss = frame_joint_loss(model.tracker, ehead, prep(frames_w.random_batch(rng, tc.encoder_batch)))
            eopt.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(eparams, 10.0)
            eopt.step()
            esched.step()
            estep += 1
            losses.append(loss.item())
            if out_of_time():
                break
        rec = {"stage": "encoder", "step": estep, "loss": float(np.mean(losses)),
               "mpjpe_mm": 1000.0 * float(np.sqrt(np.mean(losses) / 24.0)), "seconds": time.time() - te}
        _log(out, rec)
        log(json.dumps(rec))
        checkpoint()

    # Stage 1: the vertex tracker.
    while vtrack is not None and vepoch < tc.vad_epochs and not out_of_time():
        vtrack.train()
        te, losses = time.time(), []
        for b in batches():
            loss = vertex_tracker_loss(vtrack, prep(b))
            vopt.zero_grad()
            loss.backward()
            vopt.step()
            losses.append(loss.item())
        vepoch += 1
        rec = {"stage": "vertex", "epoch": vepoch, "loss": float(np.mean(losses)), "seconds": time.time() - te}
        _log(out, rec)
        log(json.dumps(rec))
        checkpoint()
    if vtrack is not None:
        freeze(vtrack)

    # Stage 2: the network.
    if tc.freeze_encoder:
        # AdamW skips parameters without a gradient (no update, no weight decay).
        for p in model.tracker.pointnet.parameters():
            p.requires_grad_(False)
    done_here = 0
    while epoch < epochs and step < total_steps and not out_of_time():
        if stop_after is not None and done_here >= stop_after:
            return out
        model.train()
        te, terms = time.time(), {}
        for b in batches():
            b = prep(b)
            fv = vertex_features(vtrack, b) if vtrack is not None else None
            loss, parts = livehps_loss(model(b["points"]), b, loss_body, weights, fv)
            opt.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), 10.0)
            opt.step()
            sched.step()
            step += 1
            for k, v in parts.items():
                terms.setdefault(k, []).append(v)
            terms.setdefault("total", []).append(loss.item())
            if out_of_time() or step >= total_steps:
                break
        epoch += 1
        val = full_metrics(model, body, val_w, None, float(manifest.get("fps", 10.0)), limit=tc.val_windows)
        rec = {"stage": "main", "epoch": epoch, "step": step, "lr": sched.get_last_lr()[0],
               "train": {k: float(np.mean(v)) for k, v in terms.items()}, "val": val,
               "seconds": time.time() - te}
        _log(out, rec)
        log(f"epoch {epoch} step {step} loss {rec['train']['total']:.3f} val J_err_PST {val['J_err_PST']:.1f} mm "
            f"ang {val['ang_err']:.1f} deg ({rec['seconds']:.0f} s)")
        if val["J_err_PST"] < best:
            best = val["J_err_PST"]
            _save(out / "best.pt", {"model": model.state_dict(), "config": cfg.to_dict(), "epoch": epoch})
        checkpoint()
        done_here += 1
    _save(out / "model.pt", {"model": model.state_dict(), "config": cfg.to_dict(), "epoch": epoch})
    return out


def load_model(path: str | Path):
    """A run directory (best.pt, else model.pt) or a .pt file -> model in eval mode."""
    p = Path(path)
    if p.is_dir():
        p = p / "best.pt" if (p / "best.pt").exists() else p / "model.pt"
    st = torch.load(p, weights_only=False)
    model = build_model(ModelConfig.from_dict(st["config"]))
    model.load_state_dict(st["model"])
    return model.eval()
