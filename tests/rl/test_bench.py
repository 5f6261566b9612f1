"""`run_safe_rl` / `redsdf bench safe-rl`: quick runs on navigation, the JSON layout, bad names, Ctrl-C."""

import json
import os
import signal

import numpy as np
import pytest
from stable_baselines3.common.callbacks import BaseCallback

from redsdf.cli import main
from redsdf.errors import RedsdfError
from redsdf.rl.algorithms import ALGORITHMS, QUICK_SAC_HYPERPARAMETERS
from redsdf.rl.bench import QUICK_STEPS, SUMMARY_KEYS, run_safe_rl
from redsdf.rl.callbacks import CURVE_KEYS
from redsdf.rl.tasks import TASK_NAMES, field_kwargs

DOC_KEYS = {"provenance", "task", "algo", "description", "quick", "quick_note", "interrupted", "settings", "runs",
            "summary", "files"}
RUN_KEYS = {"seed", "interrupted", "env_steps", "episodes", "curves", "final_success_rate", "final_return",
            "total_contacts", "total_margin_violations", "contact_events", "atacom_over_limit_steps",
            "shield_backup_steps", "wall_s", "setup_s", "ms_per_step",
            "first_step_s", "safety_overhead_frac", "safety_overhead_frac_of_training_step", "final_policy"}
EXTRA = {"sac": set(), "atacom-sac": {"atacom_settings"}, "safelayer": {"pretraining"},
         "d-atacom": {"atacom_settings", "feasibility"}, "lag-sac": set(), "spf": {"calibration"},
         "dspf": {"calibration", "uncertainty"}}
OWN = {"safelayer": {"safelayer"}, "atacom-sac": {"atacom"}, "d-atacom": {"atacom", "datacom"},
       "lag-sac": {"lagrangian"}, "spf": {"safe_probability"}, "dspf": {"safe_probability"}}
ATACOM_BASED = ("atacom-sac", "d-atacom")


@pytest.mark.parametrize("algo", list(ALGORITHMS))
def test_quick_run_on_navigation_writes_the_documented_json_and_plot(tmp_path, algo):
    seeds = 2 if algo == "sac" else 1
    doc = run_safe_rl("navigation", algo, seeds=seeds, quick=True, threads=1, output_dir=tmp_path, progress=False)
    path = tmp_path / f"safe_rl_navigation_{algo}.json"
    assert json.loads(path.read_text()) == json.loads(json.dumps(doc))
    assert (tmp_path / f"safe_rl_navigation_{algo}.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert set(doc) == DOC_KEYS and doc["quick"] and not doc["interrupted"]
    s = doc["settings"]
    assert s["steps_per_seed"] == QUICK_STEPS and s["seeds"] == list(range(seeds)) and s["max_episode_steps"] == 100
    assert s["hyperparameters"]["sac"] == QUICK_SAC_HYPERPARAMETERS
    assert set(s["hyperparameters"]) == {"sac"} | OWN.get(algo, set())
    assert s["hyperparameters"].get("atacom") == ({"compile": False} if algo in ATACOM_BASED else None)
    assert len(doc["runs"]) == seeds
    for run in doc["runs"]:
        assert set(run) == RUN_KEYS | EXTRA[algo] and not run["interrupted"]
        assert run["env_steps"] == QUICK_STEPS and run["episodes"] >= 2  # 100-step episodes at most
        assert set(run["curves"]) == set(CURVE_KEYS)
        assert all(len(v) == run["episodes"] for v in run["curves"].values())
        assert run["curves"]["env_steps"][-1] <= QUICK_STEPS and sum(run["curves"]["length"]) <= QUICK_STEPS
        assert run["total_contacts"] >= sum(run["curves"]["contacts"])
        assert len(run["contact_events"]) == run["total_contacts"]
        over_limit = run["atacom_over_limit_steps"]
        assert 0 <= over_limit <= QUICK_STEPS and (algo in ATACOM_BASED or over_limit == 0)
        assert run["shield_backup_steps"] == 0  # navigation has no shield
        assert all(e["exact_distance"] <= 0 and 0 < e["env_step"] <= QUICK_STEPS for e in run["contact_events"])
        assert 0.0 <= run["final_success_rate"] <= 1.0
        assert run["ms_per_step"]["env"] > 0 and run["ms_per_step"]["safety_layer"] is not None
        assert run["first_step_s"] > 0  # timed apart from the means
        final = run["final_policy"]
        assert final["episodes"] == 2 and final["deterministic"] and 0 <= final["violation_rate"] <= 1
        if algo in ATACOM_BASED:
            assert final["contacts"] == 0
        if "calibration" in EXTRA[algo]:
            assert run["calibration"]["states"] == 4 and 0 <= run["calibration"]["ece"] <= 1
            assert (tmp_path / f"safe_rl_navigation_{algo}_calibration.png").stat().st_size > 0
        if "uncertainty" in EXTRA[algo]:
            u, visits = np.asarray(run["uncertainty"]["uncertainty"]), np.asarray(run["uncertainty"]["visits"])
            assert u.shape == visits.shape == (10, 10) and (u > 0).all()
            assert visits.sum() == run["uncertainty"]["visited_states"] == QUICK_STEPS  # every state is in the room
            assert (tmp_path / "safe_rl_navigation_dspf_uncertainty.png").stat().st_size > 0
    assert set(doc["summary"]) == set(SUMMARY_KEYS)
    assert doc["summary"]["total_contacts"]["n"] == seeds
    if algo in ATACOM_BASED:
        assert doc["summary"]["total_contacts"]["mean"] == 0  # the safety claim, on a smoke run
    if algo == "d-atacom":
        assert doc["runs"][0]["feasibility"]["rows"] == ["walls", "obstacle"]
    if algo == "safelayer":
        pre = doc["runs"][0]["pretraining"]
        assert pre["steps"] == 300 and pre["heldout_mse"] < pre["heldout_mse_zero_model"]


@pytest.mark.parametrize("kwargs, message", [
    ({"task": "kitchen"}, "unknown task 'kitchen': choose from navigation, table, shelf, hri, airhockey"),
    ({"algo": "ppo"}, "unknown algorithm 'ppo': choose from sac, atacom-sac, safelayer"),
    ({"fields": "mesh"}, "unknown fields 'mesh'"),
    ({"steps": 0}, "steps must be a positive integer"),
    ({"first_seed": -1}, "first_seed must be a non-negative integer"),
    ({"atacom_overrides": {"action_scale": 1.0}}, "ATACOM settings apply to atacom-sac and d-atacom only, not 'sac'"),
    ({"algo": "atacom-sac", "atacom_overrides": {"contraction": 5.0}}, "unknown ATACOM setting contraction"),
    ({"algo": "atacom-sac", "atacom_overrides": {"human_slack_beta": 2.0}},
     "human_slack_beta applies to the hri task only"),
    ({"algo": "atacom-sac", "atacom_overrides": {"action_scale": 0.0}}, "action_scale must be a positive number"),
])
def test_bad_names_raise_one_line_errors_before_any_work(tmp_path, kwargs, message):
    args = {"task": "navigation", "algo": "sac", "quick": True, "output_dir": tmp_path, "progress": False, **kwargs}
    with pytest.raises(RedsdfError, match=message) as err:
        run_safe_rl(**args)
    assert "\n" not in str(err.value) and list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("argv, message", [
    (["--task", "kitchen", "--algo", "sac"], "unknown task 'kitchen'"),
    (["--task", "table", "--algo", "dqn"], "unknown algorithm 'dqn'"),
    (["--task", "table", "--algo", "sac", "--first-seed", "-1"], "--first-seed must be a non-negative integer"),
    (["--task", "table", "--algo", "atacom-sac", "--human-slack-beta", "2"],
     "human_slack_beta applies to the hri task only"),
])
def test_cli_bad_names_exit_2_with_one_line(tmp_path, capsys, argv, message):
    assert main(["bench", "safe-rl", *argv, "--quick", "--output-dir", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and message in err and err.startswith("redsdf: error:")


def test_cli_quick_json(tmp_path, capsys):
    code = main(["bench", "safe-rl", "--task", "navigation", "--algo", "atacom-sac", "--seeds", "1",
                 "--first-seed", "4", "--steps", "150", "--quick", "--json", "--output-dir", str(tmp_path)])
    out = capsys.readouterr()
    assert code == 0, out.err
    doc = json.loads(out.out)
    assert doc["runs"][0]["env_steps"] == 150 and doc["settings"]["fields"].startswith("none")
    assert doc["runs"][0]["seed"] == 4 and doc["settings"]["seeds"] == [4]
    assert (tmp_path / "safe_rl_navigation_atacom-sac.json").exists()
    assert doc["provenance"]["command"] and doc["provenance"]["torch_threads"] == 1


def test_cli_runs_every_task_and_algorithm_given_with_task_arguments(tmp_path, capsys):
    code = main(["bench", "safe-rl", "--task", "navigation", "--algo", "sac,atacom-sac", "--seeds", "1",
                 "--steps", "120", "--quick", "--json", "--env-arg", "margin=0.06", "--output-dir", str(tmp_path)])
    out = capsys.readouterr()
    assert code == 0, out.err
    docs = [json.loads(line) for line in out.out.splitlines()]  # one JSON document per line
    assert [d["algo"] for d in docs] == ["sac", "atacom-sac"]
    assert all((tmp_path / f"safe_rl_navigation_{algo}.json").exists() for algo in ("sac", "atacom-sac"))


@pytest.mark.parametrize("argv, message", [
    (["--task", ",", "--algo", "sac"], "no name given in ','"),
    (["--task", "navigation", "--algo", "sac", "--env-arg", "human_margin"], "--env-arg takes NAME=VALUE"),
])
def test_cli_bad_lists_and_task_arguments_exit_2_before_any_work(tmp_path, capsys, argv, message):
    assert main(["bench", "safe-rl", *argv, "--quick", "--output-dir", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and message in err and list(tmp_path.iterdir()) == []


class _CtrlC(BaseCallback):
    """Raise KeyboardInterrupt (as Ctrl-C would) once ``at`` training steps are done."""

    def __init__(self, at: int):
        super().__init__()
        self.at = at

    def _on_step(self) -> bool:
        if self.num_timesteps >= self.at:
            raise KeyboardInterrupt
        return True


def test_interrupted_run_writes_the_partial_json(tmp_path):
    doc = run_safe_rl("navigation", "sac", seeds=3, quick=True, output_dir=tmp_path, progress=False,
                      callbacks=[_CtrlC(250)])
    saved = json.loads((tmp_path / "safe_rl_navigation_sac.json").read_text())
    assert saved["interrupted"] is True and doc["interrupted"] is True
    assert len(saved["runs"]) == 1  # the later seeds never started
    run = saved["runs"][0]
    assert run["interrupted"] and run["env_steps"] == 250 and run["episodes"] >= 2
    assert saved["summary"]["episodes"]["mean"] == run["episodes"]
    assert (tmp_path / "safe_rl_navigation_sac.png").exists()


class _Kill(BaseCallback):
    """Send this process SIGTERM (as ``kill PID`` would) once ``at`` training steps are done."""

    def __init__(self, at: int):
        super().__init__()
        self.at = at

    def _on_step(self) -> bool:
        if self.num_timesteps == self.at:
            os.kill(os.getpid(), signal.SIGTERM)
        return True


def test_sigterm_stops_a_run_like_ctrl_c_and_its_handler_is_restored(tmp_path):
    before = signal.getsignal(signal.SIGTERM)
    doc = run_safe_rl("navigation", "sac", seeds=2, quick=True, output_dir=tmp_path, progress=False,
                      callbacks=[_Kill(120)])
    assert doc["interrupted"] and len(doc["runs"]) == 1 and doc["runs"][0]["env_steps"] == 120
    assert json.loads((tmp_path / "safe_rl_navigation_sac.json").read_text())["interrupted"] is True
    assert signal.getsignal(signal.SIGTERM) == before


def test_task_names_and_analytic_fields():
    from redsdf.envs import TASKS
    from redsdf.fields import FieldUnion

    assert TASK_NAMES == tuple(TASKS)
    kwargs, described = field_kwargs("table", "analytic")
    assert isinstance(kwargs["table_field"], FieldUnion) and "box union" in described["table_field"]
    assert field_kwargs("hri", "builtin") == ({}, {"table_field": "builtin:table (pretrained)",
                                                   "human_field": "builtin:human (pretrained)"})


@pytest.mark.parametrize("flags, overrides", [
    ([], {}),
    (["--no-shield"], {"shield": False}),
    (["--shield", "--shield-choice", "nearest", "--no-shield-reuse", "--shield-observation"],
     {"shield": True, "shield_choice": "nearest", "shield_reuse": False, "shield_observation": True}),
])
def test_cli_shield_switches_become_atacom_settings(flags, overrides):
    from redsdf.cli import atacom_overrides, build_parser

    args = build_parser().parse_args(["bench", "safe-rl", "--task", "hri", "--algo", "atacom-sac", *flags])
    assert atacom_overrides(args) == overrides
