"""``redsdf bench vector``: environment steps per second of the batched tasks, with and without ATACOM.

For one task and each N of ``envs``: the native vector task (``gym.make_vec(ID, num_envs=N)``,
pretrained fields) under :class:`~redsdf.wrappers.ATACOMWrapper`
(``atacom_settings(task, shield=False)``, eager),
driven by random agent actions (each held for ``hold`` steps), ``steps`` timed steps after a few
untimed ones. Each step's ATACOM call (:meth:`~redsdf.wrappers.VectorATACOMWrapper.actions`, one
batched call for all N) and environment step (batched dynamics, kinematics, audit, reward, and the
resets of environments whose episode ended) are timed apart, so the ATACOM share is of the same
steps. Then the same vector task without ATACOM, driven by random controls, is timed alone.
The reference "one environment" is the single task (``gym.make``) under the single
``ATACOMWrapper`` (and alone), timed the same way, in the same run.

Reported per N: environment steps per second (``N × steps / seconds``) with and without ATACOM,
the ATACOM share of the batched step (ATACOM seconds over ATACOM plus environment seconds), and
the ratios to one environment's steps per second. On the arm tasks the vector tasks screen their
learned field beyond :data:`~redsdf.envs.arm.VECTOR_FIELD_SCREEN` (their default), the single
task evaluates it exactly (its default); ``exact_field`` makes the vector tasks exact too.
``profile`` adds a cProfile of ``profile_steps`` ATACOM steps at the largest N up to 64: the
functions with the most time of their own.

Writes ``vector_{task}.json`` and ``.png`` into the output folder (created if missing).
"""

from __future__ import annotations

import cProfile
import pstats
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch

from redsdf._atomic import check_output_path, save_png
from redsdf.envs import TASKS, VECTOR_ENTRY_POINTS, atacom_settings
from redsdf.envs.arm import VECTOR_FIELD_SCREEN, ArmReachEnv
from redsdf.errors import RedsdfError
from redsdf.provenance import started, write_result_json
from redsdf.wrappers import ATACOMWrapper

#: tasks with a native vector version (the keys of ``redsdf.envs.TASKS`` whose id has one)
VECTOR_TASK_NAMES = tuple(name for name, (gym_id, _, _) in TASKS.items() if gym_id in VECTOR_ENTRY_POINTS)


def parse_envs(text: str) -> list[int]:
    """The comma-separated environment counts of ``--envs`` (each a whole number of at least 1)."""
    try:
        counts = [int(item) for item in text.split(",") if item.strip()]
    except ValueError:
        raise RedsdfError(f"envs must be comma-separated whole numbers, e.g. 1,8,64, got {text!r}",
                          params=("envs",)) from None
    if not counts or min(counts) < 1:
        raise RedsdfError(f"envs needs one or more counts of at least 1, got {text!r}", params=("envs",))
    return counts


def _drive(env, steps: int, hold: int, seed: int, safe: bool, reset: bool = True) -> dict[str, float]:
    """Seconds of ``steps`` steps of ``env`` (an ATACOM wrapper when ``safe``, split into ATACOM and
    environment time), after a reset (unless ``reset`` is False) and 3 untimed steps. Works for a
    single and a vector environment."""
    rng = np.random.default_rng(seed)
    space = env.action_space
    base = env.env if safe else env
    to_control = getattr(env, "actions" if isinstance(env, gym.vector.VectorEnv) else "action", None)
    if reset:
        env.reset(seed=seed)
    atacom = stepping = 0.0
    action = None
    for t in range(steps + 3):
        if t % hold == 0:
            action = rng.uniform(space.low, space.high).astype(space.dtype)
        t0 = time.perf_counter()
        control = to_control(action) if safe else action
        t1 = time.perf_counter()
        _, _, terminated, truncated, _ = base.step(control)
        if not isinstance(base, gym.vector.VectorEnv) and (terminated or truncated):
            base.reset()  # the single task has no autoreset; its reset counts as environment time
        t2 = time.perf_counter()
        if t >= 3:
            atacom += t1 - t0
            stepping += t2 - t1
    return {"atacom_s": atacom, "env_s": stepping, "total_s": atacom + stepping}


def _profile(env, steps: int, hold: int, seed: int, top: int = 15) -> list[dict]:
    """The ``top`` functions by own time over ``steps`` ATACOM-wrapped vector steps after a reset (cProfile)."""
    env.reset(seed=seed)
    profiler = cProfile.Profile()
    profiler.enable()
    _drive(env, steps, hold, seed, safe=True, reset=False)
    profiler.disable()
    stats = pstats.Stats(profiler)
    total = sum(row[2] for row in stats.stats.values())
    rows = sorted(stats.stats.items(), key=lambda item: item[1][2], reverse=True)[:top]
    return [{"function": f"{Path(file).name}:{line}({name})", "calls": int(calls), "own_s": own,
             "own_share": own / total, "cumulative_s": cumulative}
            for (file, line, name), (_, calls, own, cumulative, _) in rows]


def plot(doc: dict, path: Path) -> None:
    """Steps per second against N (log-log), with and without ATACOM, and the one-environment lines."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = doc["envs"]
    counts = [row["num_envs"] for row in rows]
    fig, (ax, share) = plt.subplots(1, 2, figsize=(10, 4))
    for key, label in (("steps_per_s_with_atacom", "vector, ATACOM"), ("steps_per_s_without_atacom", "vector alone")):
        ax.plot(counts, [row[key] for row in rows], "o-", label=label)
    single = doc["single"]
    ax.axhline(single["steps_per_s_with_atacom"], color="C0", ls=":", label="one env (gym.make), ATACOM")
    ax.axhline(single["steps_per_s_without_atacom"], color="C1", ls=":", label="one env (gym.make) alone")
    ax.set_xscale("log", base=2)
    ax.set_yscale("log")
    ax.set_xlabel("environments N")
    ax.set_ylabel("environment steps per second")
    ax.set_title(f"{doc['task']}: batched steps ({doc['settings']['threads']} torch threads)")
    ax.legend(fontsize=8)
    share.plot(counts, [100 * row["atacom_share"] for row in rows], "o-", color="C2")
    share.axhline(25, color="grey", ls=":")
    share.set_xscale("log", base=2)
    share.set_ylim(0, 100)
    share.set_xlabel("environments N")
    share.set_ylabel("ATACOM share of the batched step (%)")
    fig.tight_layout()
    save_png(fig, path, dpi=110)


def run_vector_bench(task: str, envs: list[int], steps: int = 200, threads: int = 1, output_dir: str | Path = ".",
                     hold: int = 10, seed: int = 0, profile: bool = True, profile_steps: int = 30,
                     progress: bool = True, exact_field: bool = False) -> dict:
    """Run the benchmark on ``task`` for each N of ``envs``; write ``vector_{task}.json`` / ``.png``
    into ``output_dir`` and return the JSON document.

    Raises:
        RedsdfError: a task without a vector version, no or bad counts, ``steps`` / ``hold`` /
            ``threads`` below 1, ``output_dir`` is a file, or ``exact_field`` on a task without a
            learned field (navigation).
    """
    started()
    if task not in VECTOR_TASK_NAMES:
        raise RedsdfError(f"task {task!r} has no vector version: choose from {', '.join(VECTOR_TASK_NAMES)}")
    for name, value in (("steps", steps), ("hold", hold), ("threads", threads)):
        if value < 1:
            raise RedsdfError(f"{name} must be at least 1, got {value}")
    if not envs or min(envs) < 1:
        raise RedsdfError(f"envs needs one or more counts of at least 1, got {envs}")
    arm = issubclass(TASKS[task][1], ArmReachEnv)
    if exact_field and not arm:
        raise RedsdfError("exact_field is for the arm tasks: navigation's fields are closed-form, never screened")
    vector_kwargs = {"field_screen": None if exact_field else VECTOR_FIELD_SCREEN} if arm else {}
    output_dir = Path(output_dir)
    if output_dir.exists() and not output_dir.is_dir():
        raise RedsdfError(f"output_dir '{output_dir}' is a file: name a folder")
    output_dir.mkdir(parents=True, exist_ok=True)
    json_path = check_output_path(output_dir / f"vector_{task}.json")
    torch.set_num_threads(threads)
    gym_id = TASKS[task][0]

    def log(message: str) -> None:
        if progress:
            print(f"[bench vector] {task}: {message}", file=sys.stderr, flush=True)

    single_safe = ATACOMWrapper(gym.make(gym_id), **atacom_settings(task, shield=False))
    one = _drive(single_safe, steps, hold, seed, safe=True)
    alone = _drive(single_safe.env, steps, hold, seed, safe=False)
    single = {"steps_per_s_with_atacom": steps / one["total_s"], "steps_per_s_without_atacom": steps / alone["total_s"],
              "atacom_share": one["atacom_s"] / one["total_s"], "ms_per_step_with_atacom": 1e3 * one["total_s"] / steps,
              "ms_per_step_without_atacom": 1e3 * alone["total_s"] / steps}
    log(f"one environment: {single['steps_per_s_with_atacom']:.0f} steps/s with ATACOM, "
        f"{single['steps_per_s_without_atacom']:.0f} without")
    rows, profiled = [], None
    for n in envs:
        safe = ATACOMWrapper(gym.make_vec(gym_id, num_envs=n, **vector_kwargs), **atacom_settings(task, shield=False))
        with_atacom = _drive(safe, steps, hold, seed, safe=True)
        without = _drive(safe.env, steps, hold, seed, safe=False)
        row = {"num_envs": n,
               "steps_per_s_with_atacom": n * steps / with_atacom["total_s"],
               "steps_per_s_without_atacom": n * steps / without["total_s"],
               "atacom_share": with_atacom["atacom_s"] / with_atacom["total_s"],
               "ms_per_batched_step": {"atacom": 1e3 * with_atacom["atacom_s"] / steps,
                                       "env_under_atacom": 1e3 * with_atacom["env_s"] / steps,
                                       "env_without_atacom": 1e3 * without["total_s"] / steps}}
        row["ratio_to_one_env_with_atacom"] = row["steps_per_s_with_atacom"] / single["steps_per_s_with_atacom"]
        row["ratio_to_one_env_without_atacom"] = (row["steps_per_s_without_atacom"]
                                                  / single["steps_per_s_without_atacom"])
        rows.append(row)
        log(f"N={n}: {row['steps_per_s_with_atacom']:.0f} steps/s with ATACOM "
            f"({row['ratio_to_one_env_with_atacom']:.1f}x one env, ATACOM {100 * row['atacom_share']:.0f} %), "
            f"{row['steps_per_s_without_atacom']:.0f} without")
        if profile and n <= 64 and (profiled is None or n > profiled[0]):
            profiled = (n, safe)
    doc = {"task": task,
           "settings": {"envs": envs, "steps": steps, "hold": hold, "seed": seed, "threads": threads,
                        "fields": "builtin (pretrained)", **vector_kwargs,
                        "atacom": "atacom_settings(task, shield=False), eager"},
           "single": single, "envs": rows,
           "target": {"num_envs": 64, "ratio_to_one_env_with_atacom_at_least": 20.0, "atacom_share_at_most": 0.25}}
    if profiled is not None:
        log(f"cProfile of {profile_steps} ATACOM steps at N={profiled[0]}")
        doc["profile"] = {"num_envs": profiled[0], "steps": profile_steps,
                          "top_own_time": _profile(profiled[1], profile_steps, hold, seed)}
    doc = write_result_json(json_path, doc)
    plot(doc, json_path.with_suffix(".png"))
    log(f"wrote {json_path} and {json_path.with_suffix('.png')}")
    return doc
