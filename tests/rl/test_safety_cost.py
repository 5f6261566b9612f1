"""`redsdf bench safety-cost` / run_safety_cost: the shares of a training step, the files, bad input."""

import json

import pytest

from redsdf.cli import main
from redsdf.errors import RedsdfError
from redsdf.rl.safety_cost import PARTS, run_safety_cost


def test_a_quick_run_writes_the_documented_shares_and_plot(tmp_path):
    doc = run_safety_cost(["navigation"], steps=12, hold=3, sac_steps=2, json_path=tmp_path / "cost.json",
                          compile=False)
    assert json.loads((tmp_path / "cost.json").read_text()) == json.loads(json.dumps(doc))
    assert (tmp_path / "cost.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    r = doc["tasks"]["navigation"]
    means = {key: r["ms"][key]["mean"] for key, _ in PARTS}
    assert means["shield"] == 0 and all(means[key] > 0 for key in ("env_step", "atacom", "gradient"))
    assert r["training_step_ms"] == pytest.approx(sum(means.values()))
    assert sum(r["share_of_training_step"].values()) == pytest.approx(1.0)
    assert r["safety_share"] == pytest.approx((means["atacom"] + means["shield"]) / r["training_step_ms"])
    assert (r["obs_dim"], r["action_dim"]) == (10, 2) and "shield" not in r


def test_bad_input_fails_in_one_line(tmp_path, capsys):
    with pytest.raises(RedsdfError, match="unknown task 'pong'"):
        run_safety_cost(["pong"], json_path=tmp_path / "c.json")
    with pytest.raises(RedsdfError, match="steps must be an integer of at least 1"):
        run_safety_cost(["table"], steps=0, json_path=tmp_path / "c.json")
    with pytest.raises(RedsdfError, match="a .json file"):
        run_safety_cost(["table"], json_path=tmp_path / "c.txt")
    assert main(["bench", "safety-cost", "--tasks", "table,pong", "--output-dir", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert "unknown task 'pong'" in err and len(err.splitlines()) == 1
