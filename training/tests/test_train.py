"""Training on the fixture dataset: the loss falls, and --resume continues the same run."""

import json

import numpy as np
import pytest
import torch

from livehps_train.baselines import build_model
from livehps_train.batches import Windows
from livehps_train.config import preset
from livehps_train.data import load_split
from livehps_train.fixtures import ensure_fixture
from livehps_train.losses import LossWeights, livehps_loss
from livehps_train.model import BodyTracker
from livehps_train.pretrain import FrameJointHead, frame_joint_loss
from livehps_train.smpl import SubsetBody, load_body, template_fps
from livehps_train.train import TrainConfig, train, warm_start
from livehps_train.vad import vertex_features

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def fixture_dir(tmp_path_factory):
    return ensure_fixture(tmp_path_factory.getbasetemp() / "fixture")


@pytest.mark.parametrize("arch", ["livehps", "lip"])
def test_tiny_preset_loss_falls(fixture_dir, arch):
    torch.manual_seed(0)
    cfg = preset("tiny", arch=arch)
    body = load_body()
    lb = SubsetBody(body, template_fps(body.v_template.numpy(), 200))
    w = Windows(load_split(fixture_dir, "train"), cfg.T)
    b = w.random_batch(np.random.default_rng(0), 4)
    model = build_model(cfg)
    fv = vertex_features(BodyTracker(cfg), b)
    opt = torch.optim.AdamW(model.parameters(), lr=3e-3)
    losses = []
    for _ in range(25):
        loss, _ = livehps_loss(model(b["points"]), b, lb, LossWeights(), fv)
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(loss.item())
    assert np.isfinite(losses).all()
    assert losses[-1] < 0.5 * losses[0], losses


def test_frame_pretraining_learns_joints(fixture_dir):
    """Stage 0 (pretrain.py): the per-frame loss falls on a fixed batch of frames."""
    torch.manual_seed(0)
    cfg = preset("tiny")
    tracker = BodyTracker(cfg)
    head = FrameJointHead(cfg.pointnet[-1], cfg.tracker_mlp, cfg.point_norm)
    b = Windows(load_split(fixture_dir, "train"), 1).random_batch(np.random.default_rng(0), 16)
    opt = torch.optim.Adam(list(tracker.pointnet.parameters()) + list(head.parameters()), lr=3e-3)
    losses = []
    for _ in range(40):
        loss = frame_joint_loss(tracker, head, b)
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(loss.item())
    assert losses[-1] < 0.5 * losses[0], losses


def _tc(fixture_dir, out, epoch_steps=0, encoder_steps=0):
    return TrainConfig(data=str(fixture_dir), out=str(out), preset="tiny", epochs=2, vad_epochs=1,
                       batch=4, threads=1, val_windows=4, loss_vertices=200, epoch_steps=epoch_steps,
                       steps=4 if epoch_steps else 0, encoder_steps=encoder_steps, encoder_batch=8)


@pytest.mark.parametrize("epoch_steps,encoder_steps", [(0, 0), (2, 0), (2, 6)])
def test_resume_continues_the_same_run(fixture_dir, tmp_path, epoch_steps, encoder_steps):
    a = train(_tc(fixture_dir, tmp_path / "a", epoch_steps, encoder_steps), log=lambda *_: None)
    b = tmp_path / "b"
    train(_tc(fixture_dir, b, epoch_steps, encoder_steps), log=lambda *_: None, stop_after=1)
    assert torch.load(b / "checkpoint.pt", weights_only=False)["epoch"] == 1
    train(_tc(fixture_dir, b, epoch_steps, encoder_steps), resume=True, log=lambda *_: None)
    wa = torch.load(a / "model.pt", weights_only=False)["model"]
    wb = torch.load(b / "model.pt", weights_only=False)["model"]
    for k in wa:
        torch.testing.assert_close(wa[k], wb[k], rtol=0, atol=0, msg=k)
    lines = [json.loads(l) for l in (b / "metrics.jsonl").read_text().splitlines()]
    assert [(r["stage"], r.get("epoch", r.get("step"))) for r in lines] == (
        [("encoder", encoder_steps)] if encoder_steps else []) + [("vertex", 1), ("main", 1), ("main", 2)]
    cfg = json.loads((b / "config.json").read_text())
    assert cfg["model"]["T"] == 8 and cfg["loss"]["l8"] == 1e3


def test_warm_start_keeps_the_model_and_adds_the_new_head(tmp_path):
    """--init: a model with the frame-level pose path, warm-started from a run without it,
    starts out computing exactly what that run computed (the new path starts at zero)."""
    torch.manual_seed(0)
    old = build_model(preset("tiny", pose_mlp=0)).eval()
    vt = BodyTracker(preset("tiny"))
    run = tmp_path / "old"
    run.mkdir()
    torch.save({"model": old.state_dict(), "vtrack": vt.state_dict()}, run / "checkpoint.pt")
    new = build_model(preset("tiny", pose_mlp=16)).eval()
    vt2 = BodyTracker(preset("tiny"))
    added = warm_start(new, vt2, run)
    assert added and all(k.startswith("pose_frame.") for k in added)
    assert torch.equal(vt2.pointnet.net[0].weight, vt.pointnet.net[0].weight)
    x = torch.randn(2, 8, 256, 3) * 0.3
    with torch.no_grad():
        a, b = old(x), new(x)
    for k in ("joints", "pose6d", "betas", "trans_bias"):
        torch.testing.assert_close(a[k], b[k])
    # A checkpoint of another preset is refused with the run named, not half-loaded.
    with pytest.raises(ValueError, match="old"):
        warm_start(build_model(preset("tiny", gru_hidden=8)), None, run)


def test_freeze_encoder_keeps_the_pretrained_pointnet_and_trains_the_rest(fixture_dir, tmp_path):
    """--freeze-encoder: the main stage leaves stage 0's PointNet exactly as pre-trained (no
    update, no weight decay) while the rest of the network still learns."""
    tc = _tc(fixture_dir, tmp_path / "f", epoch_steps=2, encoder_steps=6)
    tc.freeze_encoder = True
    train(tc, log=lambda *_: None, stop_after=0)  # stages 0 and 1 only
    before = torch.load(tmp_path / "f" / "checkpoint.pt", weights_only=False)["model"]
    train(tc, resume=True, log=lambda *_: None)
    after = torch.load(tmp_path / "f" / "model.pt", weights_only=False)["model"]
    pn = [k for k in before if k.startswith("tracker.pointnet.")]
    assert pn
    for k in pn:
        torch.testing.assert_close(after[k], before[k], rtol=0, atol=0, msg=k)
    assert any(not torch.equal(after[k], before[k]) for k in before if k.startswith("pose_block."))
