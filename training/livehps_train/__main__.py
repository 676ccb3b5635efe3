"""python -m livehps_train {train,evaluate,export,fixture,compare} ... (see training/README.md)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m livehps_train")
    sub = ap.add_subparsers(dest="cmd", required=True)

    t = sub.add_parser("train", help="train a preset on a livehps-seq-v2 dataset")
    t.add_argument("--data", required=True, help="dataset directory, or several separated by commas")
    t.add_argument("--out", required=True)
    t.add_argument("--preset", default="edge", choices=["paper", "edge", "tiny"])
    t.add_argument("--variant", default="livehps", help="livehps, no-vad, no-cpo, average, average-no-vad, lip")
    t.add_argument("--epochs", type=int, default=30)
    t.add_argument("--steps", type=int, default=0, help="exact optimizer steps (overrides --epochs)")
    t.add_argument("--vad-epochs", type=int, default=3)
    t.add_argument("--encoder-steps", type=int, default=0,
                   help="stage 0: per-frame PointNet pre-training steps (pretrain.py; 0: the paper's recipe)")
    t.add_argument("--encoder-batch", type=int, default=64, help="frames per stage-0 step")
    t.add_argument("--encoder-lr", type=float, default=2e-3)
    t.add_argument("--epoch-steps", type=int, default=0, help="steps per epoch (0: one pass over the data)")
    t.add_argument("--batch", type=int, default=8)
    t.add_argument("--lr", type=float, default=1e-3)
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--threads", type=int, default=1)
    t.add_argument("--max-minutes", type=float, default=0.0)
    t.add_argument("--limit", type=int, default=0, help="first N training sequences only")
    t.add_argument("--T", type=int, default=0, help="window length (0: the preset's)")
    t.add_argument("--no-augment", action="store_true")
    t.add_argument("--no-eval", action="store_true", help="skip the final test-subject tables")
    t.add_argument("--eval-limit", type=int, default=64,
                   help="test sequences in the final tables (0: all; full-mesh metrics cost ~3 ms per frame and variant)")
    t.add_argument("--resume", action="store_true")
    t.add_argument("--init", default="",
                   help="warm start: weights (and the frozen vertex tracker) from this run's checkpoint.pt; "
                        "stages 0 and 1 are skipped, parameters the run lacks start as the model's init")
    t.add_argument("--device", default="cpu", help="cpu, or cuda for the paper preset")
    t.add_argument("--strides", default="1", help="window strides drawn per window, e.g. 1,2 (20 and 10 Hz from 20 Hz data)")
    t.add_argument("--loss-vertices", type=int, default=1723,
                   help="vertex subset of the vertex and SUCD losses (fewer: a cheaper step)")
    t.add_argument("--loss", default="", help="loss weights that differ from the paper's, e.g. l8=100,sucd_points=32")
    t.add_argument("--freeze-encoder", action="store_true",
                   help="stage 2 leaves the stage-0 PointNet as it is (cheaper steps after a long pre-training)")

    e = sub.add_parser("evaluate", help="the paper's tables for a run on the test subjects")
    e.add_argument("run")
    e.add_argument("--data", required=True)
    e.add_argument("--split", default="test")
    e.add_argument("--limit", type=int, default=0)
    e.add_argument("--onnx", help="evaluate this .onnx (f32 or int8) instead of the torch weights")
    e.add_argument("--out", help="directory for final.json/final.md (default: the run, or ONNX_STEM-eval/ beside the .onnx)")

    g = sub.add_parser("diagnose", help="error per distance band, joint and root; fit gap; reference baselines")
    g.add_argument("run")
    g.add_argument("--data", required=True)
    g.add_argument("--onnx", help="diagnose this .onnx instead of the torch weights")
    g.add_argument("--test-limit", type=int, default=0)
    g.add_argument("--train-limit", type=int, default=64)
    g.add_argument("--nn-limit", type=int, default=24, help="test sequences for the nearest-neighbour row")
    g.add_argument("--no-baselines", action="store_true")
    g.add_argument("--out", help="directory for diagnose.json/md (default: the run)")

    c = sub.add_parser("compare", help="one table over several runs (ablations, baselines)")
    c.add_argument("runs", nargs="+", help="NAME=RUN_DIR or RUN_DIR (each with final.json)")

    x = sub.add_parser("export", help="ONNX f32 (+ int8 with --int8)")
    x.add_argument("run")
    x.add_argument("--out", required=True, help="f32 .onnx path")
    x.add_argument("--int8", help="also write a static-int8 (QDQ) model here")
    x.add_argument("--data", help="calibration data (train split) for --int8")
    x.add_argument("--calib", type=int, default=64, help="calibration windows")
    x.add_argument("--split", nargs=2, metavar=("ENCODER", "HEAD"),
                   help="also write the streaming pair: per-frame encoder and newest-frame head")
    x.add_argument("--stream", action="store_true",
                   help="also write the streaming files beside --out where the daemon finds them "
                        "(NAME.encoder.onnx, NAME.head.onnx, NAME.posehead.onnx)")

    f = sub.add_parser("fixture", help="write a tiny dataset in the simulator's format")
    f.add_argument("--out", required=True)
    f.add_argument("--T", type=int, default=16)
    f.add_argument("--train", type=int, default=8)
    f.add_argument("--seed", type=int, default=0)

    lt = sub.add_parser("latency", help="onnxruntime per-window latency of a preset (random weights)")
    lt.add_argument("--preset", default="edge")
    lt.add_argument("--onnx", help="time this file instead of a fresh export")

    cd = sub.add_parser("card", help="write models/README.md from measured runs")
    cd.add_argument("run")
    cd.add_argument("--out", required=True)
    cd.add_argument("--f32-eval", help="final.json of `evaluate --onnx` on the f32 file")
    cd.add_argument("--int8-eval", help="final.json of `evaluate --onnx` on the int8 file")
    cd.add_argument("--other", nargs="*", default=[], help="NAME=RUN_DIR rows (baselines, ablations)")
    cd.add_argument("--file", nargs="*", default=[], help="NAME=DESCRIPTION of shipped files")
    cd.add_argument("--status", help="a short status paragraph shown first (what the numbers mean for a user)")

    a = ap.parse_args(argv)
    import torch

    from .data import DatasetError

    try:
        if a.cmd == "train":
            from .evaluate import evaluate_run, write_report
            from .smpl import load_body
            from .train import TrainConfig, load_model, train

            tc = TrainConfig(data=a.data, out=a.out, preset=a.preset, variant=a.variant, epochs=a.epochs, steps=a.steps,
                             vad_epochs=a.vad_epochs, epoch_steps=a.epoch_steps, batch=a.batch, lr=a.lr, seed=a.seed, threads=a.threads,
                             max_minutes=a.max_minutes, limit=a.limit, augment=not a.no_augment, T=a.T, device=a.device,
                             encoder_steps=a.encoder_steps, encoder_batch=a.encoder_batch, encoder_lr=a.encoder_lr,
                             init=a.init, strides=a.strides, loss=a.loss,
                             loss_vertices=a.loss_vertices, freeze_encoder=a.freeze_encoder)
            out = train(tc, resume=a.resume)
            if not a.no_eval:
                res = evaluate_run(load_model(out), load_body(), tc.data_dirs()[0], limit=a.eval_limit or None)
                print(write_report(res, out, f"{a.preset}/{a.variant}"))
        elif a.cmd == "evaluate":
            from .evaluate import evaluate_run, write_report
            from .smpl import load_body
            from .train import load_model

            torch.set_num_threads(2)
            model = load_model(a.run)
            name = Path(a.run).name
            if a.onnx:
                from .onnx_model import OnnxModel

                model, name = OnnxModel(a.onnx, model.cfg), Path(a.onnx).name
            res = evaluate_run(model, load_body(), a.data, a.split, limit=a.limit or None)
            dest = Path(a.run) if Path(a.run).is_dir() and not a.onnx else Path(a.onnx or a.run).parent
            if a.onnx:
                dest = dest / (Path(a.onnx).stem + "-eval")
            if a.out:
                dest = Path(a.out)
            dest.mkdir(parents=True, exist_ok=True)
            print(write_report(res, dest, name))
        elif a.cmd == "diagnose":
            from .diagnose import diagnose, write
            from .smpl import load_body
            from .train import load_model

            torch.set_num_threads(1)
            model = load_model(a.run)
            if a.onnx:
                from .onnx_model import OnnxModel

                model = OnnxModel(a.onnx, model.cfg)
            res = diagnose(model, load_body(), a.data, a.train_limit, a.test_limit or None, a.nn_limit,
                           not a.no_baselines)
            print(write(res, Path(a.out) if a.out else Path(a.run)))
        elif a.cmd == "compare":
            from .evaluate import markdown_table

            rows = {}
            for r in a.runs:
                name, _, path = r.rpartition("=")
                path = Path(path)
                res = json.loads(((path / "final.json") if path.is_dir() else path).read_text())
                rows[name or path.name] = res["main"]
            print(markdown_table(rows))
        elif a.cmd == "export":
            from .export import export_onnx, quantize_int8
            from .train import load_model

            model = load_model(a.run)
            p = export_onnx(model, a.out)
            print(f"wrote {p} ({p.stat().st_size} bytes)")
            if a.split:
                from .export import export_split

                for q in export_split(model, *a.split):
                    print(f"wrote {q} ({q.stat().st_size} bytes)")
            if a.stream:
                from .export import export_split, stream_paths

                for q in export_split(model, *stream_paths(p)):
                    print(f"wrote {q} ({q.stat().st_size} bytes)")
            if a.int8:
                if not a.data:
                    raise SystemExit("export --int8 needs --data (calibration windows from the train split)")
                from .export import calibration_windows

                q = quantize_int8(p, a.int8, calibration_windows(a.data, model.cfg.T, a.calib))
                print(f"wrote {q} ({q.stat().st_size} bytes)")
        elif a.cmd == "latency":
            from .latency import main as latency

            print(latency(a.preset, a.onnx))
        elif a.cmd == "card":
            from .card import write_card

            opt = lambda v: Path(v) if v else None  # noqa: E731
            others = {k: Path(v) for k, _, v in (o.partition("=") for o in a.other)}
            files = {k: v for k, _, v in (f.partition("=") for f in a.file)}
            print(write_card(Path(a.run), Path(a.out), opt(a.f32_eval), opt(a.int8_eval), others, files, a.status))
        elif a.cmd == "fixture":
            from .fixtures import write_fixture

            p = write_fixture(a.out, {"train": a.train, "val": 2, "test": 2}, T=a.T, seed=a.seed)
            print(f"wrote {p}")
    except DatasetError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
