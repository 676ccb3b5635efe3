"""models/README.md (the model card) written from a run's measured results only: its
config.json and final.json, the evaluations of the exported f32 and int8 files, and any
baseline/ablation runs. Nothing is typed in by hand, so the card cannot drift from the runs."""

from __future__ import annotations

import json
from pathlib import Path

from .baselines import build_model
from .config import ModelConfig
from .evaluate import markdown_table
from .model import count_parameters

LIMITS = """- Trained on simulated sequences of CMU/ACCAD motions only (no real captures); the test
  subjects are held out, the sensor model is not.
- Static people: with little motion in the window the global orientation can flip front/back
  (the paper's own limitation).
- Frames with very few points (far or occluded people) are much worse; see the points table.
- Windows are a fixed T frames; the daemon must pad a young track's window."""


def _load(p: Path) -> dict:
    return json.loads(p.read_text())


def _stages(run: Path) -> list[tuple[Path, dict]]:
    """The run and the runs it was warm-started from (--init), oldest first: a fine-tuned
    model's recipe is all of them."""
    chain, p = [], run
    while p is not None and len(chain) < 16:
        t = _load(p / "config.json")["train"]
        chain.append((p, t))
        init = t.get("init")
        if not init:
            break
        q = Path(init)
        p = q if (q / "config.json").exists() else run.parent / q.name
    return chain[::-1]


def write_card(run: Path, out: Path, f32_eval: Path | None = None, int8_eval: Path | None = None,
               others: dict[str, Path] | None = None, files: dict[str, str] | None = None,
               status: str | None = None) -> str:
    cfg = _load(run / "config.json")
    final = _load(run / "final.json")
    model_cfg = ModelConfig.from_dict(cfg["model"])
    params = count_parameters(build_model(model_cfg))
    t, d = cfg["train"], cfg["data"]
    rows = {f"{t['preset']}/{t['variant']} (torch)": final["main"]}
    if f32_eval:
        rows["f32 ONNX"] = _load(f32_eval)["main"]
    if int8_eval:
        rows["int8 ONNX (QDQ)"] = _load(int8_eval)["main"]
    for name, p in (others or {}).items():
        rows[name] = _load(p / "final.json" if p.is_dir() else p)["main"]
    lines = [
        "# livehps models", "",
        "Written by `python -m livehps_train card` from measured runs.", "",
    ]
    if status:  # the one hand-written part: what the numbers below mean for a user
        lines += [f"**Status:** {status}", ""]
    lines += ["## Files", ""]
    for name, what in (files or {}).items():
        lines.append(f"- `{name}`: {what}")
    lines += [
        "", "Interface (SYSTEM.md, Files: Model): input `points [B,T,256,3]` f32, each frame centred on",
        "its point mean (training/README.md, Preprocessing); outputs `joints [B,T,24,3]`",
        "root-relative, `pose6d [B,T,24,6]` (first two rows of each local rotation), `betas [B,10]`,",
        "`trans_bias [B,T,3]` (SMPL translation = bias + the frame's point mean); the streaming files split the same weights.",
        "", "## Model", "",
        f"- preset `{t['preset']}`, variant `{t['variant']}`, T = {model_cfg.T}, {params} parameters",
        f"- widths: `{json.dumps(cfg['model'])}`",
        "", "## Data", "",
        f"- `livehps simulate --dataset`, seed {d.get('seed')}, counts {d.get('counts')}, T {d.get('T')}, fps {d.get('fps')}",
        f"- options: `{json.dumps(d.get('options'))}`",
        *(f"- and `{o.get('dir')}`: counts {o.get('counts')}, T {o.get('T')}, fps {o.get('fps')}, options "
          f"`{json.dumps(o.get('options'))}`" for o in d.get("others", [])),
        "", "## Recipe", "",
        *(f"- {'then, warm-started from the above: ' if i else ''}`{json.dumps(st)}`"
          for i, (_, st) in enumerate(_stages(run))),
        f"- loss weights: `{json.dumps(cfg['loss'])}`",
        "", f"## Metrics on the test subjects ({final['main'].get('frames')} frames)", "",
        markdown_table(rows), "",
        "J/V Err in mm, Ang Err in degrees, SUCD in m^2 x 1e3, jitter in m/s^3 (training/README.md, Metrics).",
    ]
    if f32_eval and int8_eval:
        a, b = _load(f32_eval)["main"], _load(int8_eval)["main"]
        lines.append(f"\nint8 - f32 J Err(PST): {b['J_err_PST'] - a['J_err_PST']:+.2f} mm.")
    if "lengths" in final:
        lines += ["", "### Input length (frames)", "", markdown_table({f"T={k}": v for k, v in final["lengths"].items()})]
    if "points" in final:
        lines += ["", "### Points on the body per frame", "", markdown_table(final["points"])]
    if (run / "diagnose.md").exists():  # python -m livehps_train diagnose RUN
        lines += ["", "## Diagnosis (`python -m livehps_train diagnose`)", "", (run / "diagnose.md").read_text().strip()]
    lines += ["", "## Known limits", "", LIMITS, ""]
    text = "\n".join(lines)
    out.write_text(text)
    return text
