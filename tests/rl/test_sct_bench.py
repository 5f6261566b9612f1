"""The SCT benchmark: a quick run writes its JSON and figures; convergence is counted as the paper counts it."""

import dataclasses
import json

import pytest

from redsdf.errors import RedsdfError
from redsdf.rl.sct_bench import CONVERGENCE, episodes_to_converge, run_sct
from redsdf.sct import builtin_template, loads_template, save_template


def test_episodes_to_converge_counts_until_the_first_run_of_successes_ends():
    assert episodes_to_converge([True] * CONVERGENCE) == CONVERGENCE
    assert episodes_to_converge([False, True, False] + [True] * CONVERGENCE + [False]) == 3 + CONVERGENCE
    assert episodes_to_converge([True] * (CONVERGENCE - 1) + [False]) is None


def test_a_quick_insertion_run_records_every_episode(tmp_path):
    doc = run_sct("insert", ["rl-sct-shaped"], ["sac"], seeds=1, quick=True, output_dir=tmp_path, progress=False)
    run = doc["runs"][0]
    assert run["episodes"] == 3 and len(run["curves"]["success"]) == 3
    assert run["env_steps"] == sum(run["curves"]["length"]) and run["ms_per_step"]["sct"] > 0
    assert json.loads((tmp_path / "sct_insert.json").read_text())["summary"]["rl-sct-shaped/sac"]
    assert (tmp_path / "sct_insert_curves.png").stat().st_size > 0 and (tmp_path / "sct_insert_boxes.png").exists()


def test_a_template_file_replaces_the_built_in_one_and_is_recorded(tmp_path):
    template = dataclasses.replace(builtin_template("insert"), k=3e5)
    save_template(template, tmp_path / "insert_mm.toml")
    doc = run_sct("insert", ["rl-sct-shaped"], ["sac"], seeds=1, quick=True, output_dir=tmp_path, progress=False,
                  template=tmp_path / "insert_mm.toml")
    recorded = doc["settings"]["template"]
    assert recorded["path"].endswith("insert_mm.toml") and loads_template(recorded["toml"]) == template
    with pytest.raises(RedsdfError, match="cannot read the template"):
        run_sct("insert", ["rl-sct-shaped"], quick=True, output_dir=tmp_path, template=tmp_path / "none.toml")


@pytest.mark.parametrize("kwargs, message", [
    ({"task": "juggle"}, "unknown SCT task"),
    ({"task": "insert", "settings": ["rl-magic"]}, "unknown setting"),
    ({"task": "insert", "algos": ["ppo"]}, "unknown algorithm"),
    ({"task": "insert", "seeds": 0}, "seeds must be a positive integer"),
])
def test_bad_benchmark_arguments_fail_before_training(tmp_path, kwargs, message):
    with pytest.raises(RedsdfError, match=message):
        run_sct(**{"output_dir": tmp_path, "quick": True, **kwargs})


def test_the_cli_runs_a_quick_benchmark_and_refuses_an_unknown_setting(tmp_path, capsys):
    from redsdf.cli import main

    assert main(["bench", "sct", "--task", "insert", "--settings", "rl-sct-shaped", "--seeds", "1", "--quick",
                 "--output-dir", str(tmp_path)]) == 0
    assert "rl-sct-shaped/sac" in capsys.readouterr().out
    assert main(["bench", "sct", "--task", "insert", "--settings", "rl-magic", "--output-dir", str(tmp_path)]) == 2
    assert "unknown setting 'rl-magic'" in capsys.readouterr().err
