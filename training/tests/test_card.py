"""The model card is written from the runs' files: a fine-tuned model's recipe lists every stage."""

import json

from livehps_train.card import write_card
from livehps_train.config import preset

MAIN = {"J_err_P": 1.0, "V_err_P": 2.0, "J_err_PS": 3.0, "V_err_PS": 4.0, "J_err_PST": 5.0,
        "V_err_PST": 6.0, "ang_err": 7.0, "sucd": 8.0, "jitter": 9.0, "frames": 64}


def _run(d, train, main):
    d.mkdir()
    (d / "config.json").write_text(json.dumps({
        "train": train, "model": preset("tiny").to_dict(), "loss": {"l1": 1.0},
        "data": {"seed": 0, "counts": {"train": 8}, "T": 8, "fps": 10.0, "options": {}}}))
    (d / "final.json").write_text(json.dumps({"main": main}))


def test_card_lists_every_stage_of_a_warm_started_recipe(tmp_path):
    _run(tmp_path / "base", {"preset": "tiny", "variant": "livehps", "steps": 5000, "init": ""}, MAIN)
    _run(tmp_path / "tuned", {"preset": "tiny", "variant": "livehps", "steps": 1000,
                              "init": str(tmp_path / "base")}, {**MAIN, "ang_err": 4.5})
    text = write_card(tmp_path / "tuned", tmp_path / "README.md", others={"base": tmp_path / "base"})
    recipe = text.split("## Recipe")[1].split("##")[0]
    assert recipe.index('"steps": 5000') < recipe.index("warm-started") < recipe.index('"steps": 1000')
    assert "| tiny/livehps (torch) | 1.00/2.00 | 3.00/4.00 | 5.00/6.00 | 4.50 |" in text
    assert "| base | 1.00/2.00 | 3.00/4.00 | 5.00/6.00 | 7.00 |" in text
