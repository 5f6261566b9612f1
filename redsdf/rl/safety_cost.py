"""What safety costs per SAC training step on every task: env step, ATACOM, HRI's shield and a gradient step.

For each task, in the same run: one environment (pretrained fields) under
:class:`~redsdf.wrappers.ATACOMWrapper` with ``atacom_settings(task, compile=True)`` (on HRI
with its default :class:`~redsdf.wrappers.BackupShield`, its screen compiled too), driven by
random agent actions held ``hold`` steps. Each step times:

* ``env_step``: the bare environment step with the safe control (kinematic simulation and the
  exact-geometry audit), without ATACOM;
* ``atacom``: ATACOM's control (the wrapper's ``action`` less the shield's call);
* ``shield``: the shield's call (HRI; 0 elsewhere).

The first control (which compiles) is left out and timed apart. Then a Stable-Baselines3 SAC with
:data:`~redsdf.rl.algorithms.SAC_HYPERPARAMETERS` (256 x 256 networks, batch 256) on that task's
observation and action spaces, its replay buffer filled with the transitions just taken, times
``train(gradient_steps=1, batch_size=256)`` (``gradient``) ``sac_steps`` times after one warm-up.

A SAC training step is defined as ``env_step + atacom + shield + gradient`` (means, ms: the
shield's backups are rare and slow, so the mean is what a run pays); the safety share is
``(atacom + shield) / training step``, and each part's share is reported too. Not counted: the
policy's forward pass that picks the action and the replay buffer's insertion, both far below a
gradient step.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import torch

from redsdf._atomic import check_output_path, save_png
from redsdf.errors import RedsdfError
from redsdf.provenance import write_result_json

#: the parts of a training step, in plot order: (key, label)
PARTS = (("env_step", "env step (simulation + audit)"), ("atacom", "ATACOM (compiled)"),
         ("shield", "backup shield (HRI)"), ("gradient", "SAC gradient step"))


class TimedShield:
    """A shield that records each call of the wrapped one: ``(seconds, backup, screened, reused)``."""

    def __init__(self, shield):
        self.shield = shield
        self.calls: list[tuple[float, bool, bool, bool]] = []

    def check(self, constraints) -> None:
        self.shield.check(constraints)

    def __call__(self, task, proposal, limits):
        started = time.perf_counter()
        control, decision = self.shield(task, proposal, limits)
        self.calls.append((time.perf_counter() - started, decision.backup, decision.screened, decision.reused))
        return control, decision

    def reset(self, observed=None) -> None:
        self.shield.reset(observed)


def _ms(seconds: Sequence[float]) -> dict[str, float]:
    values = 1e3 * np.asarray(seconds, dtype=float)
    return {"mean": float(values.mean()), "median": float(np.median(values))}


def gradient_step_seconds(env, transitions: list[tuple], sac_steps: int, seed: int) -> list[float]:
    """Seconds of each of ``sac_steps`` SB3 SAC ``train(gradient_steps=1, batch_size=256)`` calls on
    ``env``'s spaces, after one warm-up call, the buffer filled with ``transitions`` (cycled up to a
    batch) of ``(obs, next_obs, action, reward, done)``."""
    from stable_baselines3.common.logger import configure

    from redsdf.rl.algorithms import SAC_HYPERPARAMETERS, make_sac

    hp = SAC_HYPERPARAMETERS
    model = make_sac(env, hp, seed)
    model.set_logger(configure(None, []))
    for i in range(max(len(transitions), hp["batch_size"])):
        obs, next_obs, action, reward, done = transitions[i % len(transitions)]
        model.replay_buffer.add(obs[None], next_obs[None], action[None], np.array([reward]), np.array([done]), [{}])
    model.train(gradient_steps=1, batch_size=hp["batch_size"])
    spans = []
    for _ in range(sac_steps):
        started = time.perf_counter()
        model.train(gradient_steps=1, batch_size=hp["batch_size"])
        spans.append(time.perf_counter() - started)
    return spans


def run_task(task: str, steps: int, hold: int, seed: int, sac_steps: int, compile: bool = True) -> dict[str, Any]:
    """The timings (ms) of ``task``'s training-step parts and their shares; see the module docstring
    (``compile=False``: ATACOM and the shield's screen eager, for quick checks)."""
    import gymnasium as gym

    from redsdf.envs import TASKS, atacom_settings
    from redsdf.wrappers import ATACOMWrapper

    settings = atacom_settings(task, compile=compile)
    shield = TimedShield(settings.pop("shield")) if "shield" in settings else None
    env = ATACOMWrapper(gym.make(TASKS[task][0]), shield=shield, **settings)
    env.action_space.seed(seed)
    obs, _ = env.reset(seed=seed)
    started = time.perf_counter()
    env.action(env.action_space.sample())  # compiles
    first_call_s = time.perf_counter() - started
    if shield is not None:
        shield.calls.clear()
    times: dict[str, list[float]] = {"env_step": [], "atacom": [], "shield": []}
    transitions = []
    for t in range(steps):
        if t % hold == 0:
            action = env.action_space.sample()
        started = time.perf_counter()
        u = env.action(action)
        control_s = time.perf_counter() - started
        shield_s = shield.calls[-1][0] if shield is not None else 0.0
        started = time.perf_counter()
        next_obs, reward, terminated, truncated, _ = env.env.step(u)
        times["env_step"].append(time.perf_counter() - started)
        times["atacom"].append(control_s - shield_s)
        times["shield"].append(shield_s)
        transitions.append((np.asarray(obs, np.float32), np.asarray(next_obs, np.float32),
                            np.asarray(action, np.float32), float(reward), float(terminated)))
        obs = env.reset()[0] if terminated or truncated else next_obs
    times["gradient"] = gradient_step_seconds(env, transitions, sac_steps, seed)
    ms = {key: _ms(spans) for key, spans in times.items()}
    training = sum(ms[key]["mean"] for key, _ in PARTS)
    out = {"steps": steps, "sac_steps": sac_steps, "first_call_s": first_call_s,
           "obs_dim": int(env.observation_space.shape[0]), "action_dim": int(env.action_space.shape[0]),
           "ms": ms, "training_step_ms": training,
           "share_of_training_step": {key: ms[key]["mean"] / training for key, _ in PARTS},
           "safety_share": (ms["atacom"]["mean"] + ms["shield"]["mean"]) / training}
    if shield is not None:
        _, backup, screened, reused = (np.asarray(column) for column in zip(*shield.calls))
        out["shield"] = {"settings": repr(shield.shield), "backup_share": float(backup.mean()),
                         "screened_share": float(screened.mean()), "reused_backups": int(reused.sum())}
    return out


def plot(results: dict[str, dict], path: Path) -> None:
    """Stacked bars of each task's mean training-step parts (ms), the safety share above each bar."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tasks = list(results)
    x = np.arange(len(tasks))
    fig, ax = plt.subplots(figsize=(1.6 * len(tasks) + 3, 4))
    bottom = np.zeros(len(tasks))
    for key, label in PARTS:
        values = np.array([results[t]["ms"][key]["mean"] for t in tasks])
        ax.bar(x, values, 0.6, bottom=bottom, label=label)
        bottom += values
    for i, task in enumerate(tasks):
        ax.annotate(f"safety {100 * results[task]['safety_share']:.0f} %", (x[i], bottom[i]),
                    ha="center", va="bottom", fontsize=8)
    ax.set_xticks(x, tasks)
    ax.set_ylabel(f"mean ms per training step ({torch.get_num_threads()} torch threads)")
    ax.set_title("ATACOM and the shield against a SAC training step")
    ax.legend(fontsize=8)
    fig.tight_layout()
    save_png(fig, path, dpi=120)


def run_safety_cost(tasks: Sequence[str], steps: int = 300, hold: int = 10, seed: int = 0, sac_steps: int = 50,
                    threads: int = 1, json_path: str | Path = "benchmarks/results/safety_cost.json",
                    compile: bool = True) -> dict:
    """Time every task of ``tasks`` on ``threads`` torch threads (see the module docstring); write
    the JSON document at ``json_path`` (its folder must exist) and its plot beside it (``.png``);
    return the document. ``compile=False`` times ATACOM eager (quick checks, not the benchmark)."""
    from redsdf.rl.algorithms import require_sb3
    from redsdf.rl.tasks import check_task

    if not tasks:
        raise RedsdfError("safety-cost needs at least one task, e.g. [\"hri\"]")
    tasks = [check_task(t) for t in tasks]
    for name, value in (("steps", steps), ("hold", hold), ("sac_steps", sac_steps), ("threads", threads)):
        if not isinstance(value, int) or value < 1:
            raise RedsdfError(f"safety-cost {name} must be an integer of at least 1, got {value!r}")
    json_path = check_output_path(json_path)
    if json_path.suffix != ".json":
        raise RedsdfError(f"safety-cost writes a .json file, got '{json_path}'")
    require_sb3()
    torch.set_num_threads(threads)
    started = time.perf_counter()
    results = {task: run_task(task, steps, hold, seed, sac_steps, compile) for task in tasks}
    doc = {"settings": {"steps": steps, "hold": hold, "seed": seed, "sac_steps": sac_steps, "compile": compile,
                        "torch_threads": torch.get_num_threads(), "fields": "builtin (pretrained)",
                        "training_step": "env_step + atacom + shield + gradient (means, ms)",
                        "safety_share": "(atacom + shield) / training step"},
           "tasks": results, "wall_s": time.perf_counter() - started}
    doc = write_result_json(json_path, doc)
    plot(results, json_path.with_suffix(".png"))
    return doc


def summary_table(doc: dict) -> str:
    """A Markdown table of each task's mean ms per part, the training step and the safety share."""
    head = "| task | " + " | ".join(label for _, label in PARTS) + " | training step | safety share |"
    lines = [head, "|" + "---|" * (len(PARTS) + 3)]
    for task, r in doc["tasks"].items():
        parts = " | ".join(f"{r['ms'][key]['mean']:.2f}" for key, _ in PARTS)
        lines.append(f"| {task} | {parts} | {r['training_step_ms']:.2f} | {100 * r['safety_share']:.1f} % |")
    return "\n".join(lines) + "\n"
