"""`run_safe_rl(envs=N)` / `redsdf bench safe-rl --envs N`: SAC with n_envs = N on a native vector task,
and `EpisodeLogger`'s per-environment episodes."""

import json

import pytest

from redsdf.cli import main
from redsdf.errors import RedsdfError
from redsdf.rl.bench import run_safe_rl
from redsdf.rl.callbacks import CURVE_KEYS, EpisodeLogger


def test_quick_vector_run_on_table_logs_every_environment_episode(tmp_path, capsys):
    code = main(["bench", "safe-rl", "--task", "table", "--algo", "atacom-sac", "--envs", "4", "--gradient-steps", "2",
                 "--learning-rate", "1e-3", "--steps", "480", "--seeds", "1", "--quick", "--json",
                 "--output-dir", str(tmp_path)])
    out = capsys.readouterr()
    assert code == 0, out.err
    doc = json.loads(out.out)
    assert json.loads((tmp_path / "safe_rl_table_atacom-sac.json").read_text()) == doc
    s = doc["settings"]
    assert s["envs"] == 4 and s["hyperparameters"]["sac"]["gradient_steps"] == 2 and s["max_episode_steps"] == 100
    assert s["hyperparameters"]["sac"]["learning_rate"] == 1e-3
    run = doc["runs"][0]
    assert run["env_steps"] == 480  # 120 batched steps of 4 environments
    curves = run["curves"]
    # each environment ends its 100-step episode by step 100 at the latest: at least 4 episodes, 1 of each
    assert run["episodes"] >= 4 and all(len(v) == run["episodes"] for v in curves.values()) and set(curves) == set(
        CURVE_KEYS)
    assert curves["env_steps"] == sorted(curves["env_steps"]) and all(e % 4 == 0 for e in curves["env_steps"])
    assert all(1 <= n <= 100 for n in curves["length"]) and sum(curves["length"]) <= 480
    assert run["total_contacts"] == 0 and run["contact_events"] == []
    assert run["ms_per_step"]["env"] > 0 and run["ms_per_step"]["safety_layer"] > 0
    assert run["ms_per_step"]["training"] > 0 and run["first_step_s"] > 0


def _step(logger: EpisodeLogger, rewards: list[float], dones: list[bool], contacts: list[bool]) -> None:
    """One batched step of ``len(rewards)`` environments, as SB3 calls the callback after it."""
    infos = [{"contact": c, "margin_violation": c, "exact_distance": -0.01 if c else 0.2, "success": not c and d,
              "closest_pair": ("panda_link7", "table")} for c, d in zip(contacts, dones)]
    logger.num_timesteps += len(rewards)
    logger.locals = {"infos": infos, "dones": dones, "rewards": rewards}
    logger._on_step()


def test_episode_logger_keeps_each_environment_episode_apart():
    logger = EpisodeLogger(total_steps=100, desc="test", progress=False)
    logger._on_training_start()
    # env 0: episode of rewards 1, 1, 1 (ends at step 3), then 5 (unfinished);
    # env 1: 10, 10 (ends at step 2 with a contact), then 20, 20, 20 (ends at step 5 with success)
    _step(logger, [1.0, 10.0], [False, False], [False, False])
    _step(logger, [1.0, 10.0], [False, True], [False, True])
    _step(logger, [1.0, 20.0], [True, False], [False, False])
    _step(logger, [5.0, 20.0], [False, False], [False, False])
    _step(logger, [5.0, 20.0], [False, True], [False, False])
    logger.close()
    c = logger.curves
    assert c["return"] == [20.0, 3.0, 60.0] and c["length"] == [2, 3, 3]
    assert c["env_steps"] == [4, 6, 10]  # SB3's num_timesteps: steps of both environments
    assert c["contacts"] == [1, 0, 0] and c["margin_violations"] == [1, 0, 0] and c["success"] == [False, True, True]
    assert logger.contacts == logger.margin_violations == 1
    (event,) = logger.contact_events
    assert event["episode"] == 0 and event["env_step"] == 4
    assert [step[0] for step in event["trace"]] == [0.2, -0.01]  # env 1's steps only


def test_a_single_environment_logs_as_before():
    logger = EpisodeLogger(total_steps=10, desc="test", progress=False)
    logger._on_training_start()
    for done in (False, True, False):
        _step(logger, [2.0], [done], [False])
    assert logger.curves["return"] == [4.0] and logger.curves["env_steps"] == [2]


@pytest.mark.parametrize("kwargs, message", [
    ({"envs": 0}, "envs must be a positive integer, got 0"),
    ({"envs": 4, "algo": "safelayer"}, "envs > 1 trains sac and atacom-sac on navigation, table, shelf, hri only, "
                                       "not safelayer on table"),
    ({"envs": 4, "task": "airhockey"}, "not atacom-sac on airhockey"),
    ({"envs": 4, "task": "hri"}, "HRI's backup shield does not run on vector environments"),
    ({"gradient_steps": 0}, "gradient_steps must be a positive integer"),
    ({"learning_rate": 0.0}, "learning_rate must be a positive number"),
    ({"learning_rate": float("nan")}, "learning_rate must be a positive number"),
])
def test_bad_vector_input_raises_one_line_errors_before_any_work(tmp_path, kwargs, message):
    args = {"task": "table", "algo": "atacom-sac", "quick": True, "output_dir": tmp_path, "progress": False, **kwargs}
    with pytest.raises(RedsdfError, match=message) as err:
        run_safe_rl(**args)
    assert "\n" not in str(err.value) and list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("argv, message", [
    (["--envs", "0"], "--envs must be a positive integer"),
    (["--envs", "4", "--algo", "safelayer"], "not safelayer on table"),
])
def test_cli_bad_vector_input_exits_2_with_one_line(tmp_path, capsys, argv, message):
    argv = ["bench", "safe-rl", "--task", "table", "--algo", "atacom-sac", *argv, "--quick",
            "--output-dir", str(tmp_path)]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and message in err and list(tmp_path.iterdir()) == []
