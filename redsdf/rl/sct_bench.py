"""The shared-control-template benchmark: RL against RL-SCT, sparse against shaped rewards.

:func:`run_sct` trains SAC or TQC (sb3-contrib) on ``redsdf/Pour-v0`` or ``redsdf/Insert-v0`` in
the paper's settings (seed 002, Sect. 5) for each seed and writes one JSON document to
``OUTPUT_DIR/sct_<task>.json`` with two figures beside it, ``sct_<task>_curves.png`` (the paper's
Fig. 6: success, spills and collisions against episodes) and ``sct_<task>_boxes.png`` (Fig. 9:
episodes until convergence, % spills, % collisions per setting)::

    {"provenance", "task", "quick", "interrupted",
     "settings": {"episodes", "seeds", "threads", "algos", "settings", "template", "hyperparameters",
                  "convergence", "torch", "stable_baselines3", "sb3_contrib"},
     "runs": [{"setting", "algo", "seed", "interrupted", "episodes", "env_steps",
               "curves": {"return", "length", "success", "spill", "collision", "mean_force"},
               "episodes_to_converge", "spill_pct", "collision_pct", "final_success_rate",
               "mean_force", "wall_s", "ms_per_step": {"env", "sct"}, "sct_overhead_frac"}],
     "summary": {SETTING/ALGO: {METRIC: {"mean", "std", "n", ["converged"]}}},
     "files": {"json", "curves", "boxes"}}

The settings (:data:`SETTINGS`): ``rl-sparse`` and ``rl-shaped`` act in the task's 6-D tool twist
with the task's own sparse or hand-designed shaped reward; ``rl-sct-sparse`` and ``rl-sct-shaped``
act through :class:`~redsdf.wrappers.SCTWrapper` with the task's built-in template and the reward
it derives (eq. 5-7); ``rl-sct-shaped-no-force`` is ``rl-sct-shaped`` without the force cost
(``R_f = 0``), the insertion's comparison of Fig. 11-12.

Per episode: return, length, success (the last step's ``info["success"]``), spill and collision
(any step's ``info["spill"]`` / ``info["collision"]``) and the mean contact force norm (N, from
the task's ``tool_force``). Per run: ``episodes_to_converge``, the number of episodes until the
first run of :data:`CONVERGENCE` successive successes ends (``None``: not within the run), and
the percentages of episodes with a spill or a collision. ``ms_per_step``: ``env`` the task's own
step, ``sct`` the wrapper's cost on top (0 without an SCT), timed as in :mod:`redsdf.rl.timing`.
Ctrl-C or SIGTERM stops training, writes what was logged and marks ``"interrupted": true``.
"""

from __future__ import annotations

import dataclasses
import itertools
import time
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import torch

from redsdf._atomic import check_output_path
from redsdf.errors import RedsdfError
from redsdf.provenance import started, write_result_json
from redsdf.rl.algorithms import require_sb3
from redsdf.rl.bench import sigterm_interrupts
from redsdf.sct import SharedControlTemplate, dumps_template, load_template

#: the tasks (:data:`redsdf.envs.SCT_TASKS`' names)
SCT_TASK_NAMES = ("pour", "insert")
#: setting -> (through the SCT, reward, force cost kept)
SETTINGS = {
    "rl-sparse": (False, "sparse", True),
    "rl-shaped": (False, "shaped", True),
    "rl-sct-sparse": (True, "sparse", True),
    "rl-sct-shaped": (True, "shaped", True),
    "rl-sct-shaped-no-force": (True, "shaped", False),
}
#: the settings each task runs by default (the paper's Fig. 6 / 9 and Fig. 11-12)
DEFAULT_SETTINGS = {"pour": ("rl-sparse", "rl-shaped", "rl-sct-sparse", "rl-sct-shaped"),
                    "insert": ("rl-sct-shaped", "rl-sct-shaped-no-force")}
ALGOS = ("sac", "tqc")
#: successive successes that count as converged (the paper's "# until convergence")
CONVERGENCE = 10
#: episodes per run: the paper's 1400 for pouring; insertion converges within 100 on the real robot
DEFAULT_EPISODES = {"pour": 1400, "insert": 200}
QUICK_EPISODES = 3
#: the paper's appendix A: the iiwa simulation (pouring) and the real SARA robot (grid clamp)
HYPERPARAMETERS = {
    "pour": {"learning_rate": 8e-4, "buffer_size": 1_000_000, "gamma": 0.95, "tau": 0.02, "train_freq": 8,
             "gradient_steps": 8, "learning_starts": 1000, "batch_size": 256, "net_arch": (256, 256)},
    "insert": {"learning_rate": 1e-3, "buffer_size": 1_000_000, "gamma": 0.98, "tau": 0.02, "train_freq": 8,
               "gradient_steps": 8, "learning_starts": 1000, "batch_size": 256, "net_arch": (256, 256)},
}
QUICK_HYPERPARAMETERS = {"buffer_size": 10_000, "learning_starts": 20, "batch_size": 32, "net_arch": (32, 32)}
QUICK_EPISODE_STEPS = 30
CURVE_KEYS = ("return", "length", "success", "spill", "collision", "mean_force")


def _check_names(kind: str, names: Sequence[str], allowed: Sequence[str]) -> list[str]:
    names = list(names)
    unknown = [n for n in names if n not in allowed]
    if unknown or not names:
        raise RedsdfError(f"unknown {kind} {', '.join(map(repr, unknown)) or '(none given)'}: choose from "
                          f"{', '.join(allowed)}")
    return names


def require_sb3_contrib() -> str:
    """The installed sb3-contrib version (TQC), or a one-line :class:`RedsdfError` naming the extra."""
    try:
        import sb3_contrib
    except ImportError:
        raise RedsdfError("TQC needs sb3-contrib: pip install 'redsdf[rl]'") from None
    return sb3_contrib.__version__


def episodes_to_converge(success: Sequence[bool], run: int = CONVERGENCE) -> int | None:
    """The number of episodes until the first ``run`` successive successes end, ``None`` if never."""
    streak = 0
    for i, ok in enumerate(success):
        streak = streak + 1 if ok else 0
        if streak == run:
            return i + 1
    return None


def make_sct_env(task: str, setting: str, max_episode_steps: int | None = None,
                 template: SharedControlTemplate | None = None):
    """The environment stack of one setting: ``(timed task, agent env)``, both timed with
    :class:`~redsdf.rl.timing.StepTimer` (the agent env's time less the task's is the SCT's cost).
    ``template`` replaces the task's built-in one in the RL-SCT settings."""
    import gymnasium as gym

    from redsdf.envs import SCT_TASKS
    from redsdf.rl.timing import StepTimer
    from redsdf.sct import builtin_template
    from redsdf.wrappers import SCTWrapper

    through_sct, reward, force_cost = SETTINGS[setting]
    limit = {} if max_episode_steps is None else {"max_episode_steps": max_episode_steps}
    inner = StepTimer(gym.make(SCT_TASKS[task][0], reward=reward, **limit))
    if not through_sct:
        return inner, inner
    template = builtin_template(task) if template is None else template
    if not force_cost:
        template = dataclasses.replace(template, force_cost=0.0)
    return inner, StepTimer(SCTWrapper(inner, template, reward=reward))


def _model(algo: str, env, hp: dict, seed: int):
    """An SB3 SAC or sb3-contrib TQC ``("MlpPolicy", env)`` with these settings and seed."""
    kwargs = dict(hp)
    net_arch = list(kwargs.pop("net_arch"))
    if algo == "tqc":
        from sb3_contrib import TQC as Algo
    else:
        from stable_baselines3 import SAC as Algo
    return Algo("MlpPolicy", env, policy_kwargs={"net_arch": net_arch}, seed=seed, verbose=0, **kwargs)


def _episode_logger(episodes: int, desc: str, progress: bool):
    """An SB3 callback recording :data:`CURVE_KEYS` per episode and stopping after ``episodes``."""
    import sys

    from stable_baselines3.common.callbacks import BaseCallback
    from tqdm import tqdm

    class SCTEpisodeLogger(BaseCallback):
        def __init__(self):
            super().__init__()
            self.curves: dict[str, list] = {key: [] for key in CURVE_KEYS}
            self._open()
            self.bar = tqdm(total=episodes, desc=desc, unit="episode", file=sys.stderr, disable=not progress,
                            dynamic_ncols=True)

        def _open(self) -> None:
            self._return, self._length, self._spill, self._collision, self._force = 0.0, 0, False, False, 0.0

        def _on_step(self) -> bool:
            info, done = self.locals["infos"][0], bool(self.locals["dones"][0])
            self._return += float(self.locals["rewards"][0])
            self._length += 1
            self._spill |= bool(info.get("spill", False))
            self._collision |= bool(info.get("collision", False))
            self._force += float(np.linalg.norm(self.training_env.envs[0].unwrapped.tool_force))
            if done:
                for key, value in zip(CURVE_KEYS, (self._return, self._length, bool(info.get("success", False)),
                                                   self._spill, self._collision, self._force / self._length)):
                    self.curves[key].append(value)
                self._open()
                self.bar.update(1)
            return len(self.curves["return"]) < episodes

    return SCTEpisodeLogger()


def _train(task: str, setting: str, algo: str, seed: int, episodes: int, hp: dict,
           max_episode_steps: int | None, progress: bool, template: SharedControlTemplate | None = None) -> dict:
    """One run; its record (``interrupted`` on Ctrl-C)."""
    logger = _episode_logger(episodes, f"{task}/{setting}/{algo} seed {seed}", progress)
    inner, outer = make_sct_env(task, setting, max_episode_steps, template)
    interrupted, started_at = False, time.perf_counter()
    try:
        model = _model(algo, outer, hp, seed)
        model.learn(total_timesteps=10**9, callback=logger)
    except KeyboardInterrupt:
        interrupted = True
    finally:
        wall_s = time.perf_counter() - started_at
        logger.bar.close()
        outer.close()
    curves = logger.curves
    n = len(curves["return"])
    env_ms, outer_ms = inner.mean_ms(), outer.mean_ms()
    sct_ms = 0.0 if outer is inner or outer_ms is None or env_ms is None else outer_ms - env_ms
    tail = curves["success"][-max(1, n // 10):]
    return {"setting": setting, "algo": algo, "seed": seed, "interrupted": interrupted, "episodes": n,
            "env_steps": int(sum(curves["length"])), "curves": curves,
            "episodes_to_converge": episodes_to_converge(curves["success"]),
            "spill_pct": 100.0 * float(np.mean(curves["spill"])) if n else None,
            "collision_pct": 100.0 * float(np.mean(curves["collision"])) if n else None,
            "final_success_rate": float(np.mean(tail)) if n else None,
            "mean_force": float(np.mean(curves["mean_force"])) if n else None,
            "wall_s": wall_s, "ms_per_step": {"env": env_ms, "sct": sct_ms},
            "sct_overhead_frac": sct_ms / env_ms if env_ms else None}


def _summary(runs: list[dict]) -> dict:
    """Per ``setting/algo``: mean, std (ddof 0) and count of the runs' metrics; for
    ``episodes_to_converge`` over the converged runs, with ``converged`` = how many did."""
    out: dict[str, dict] = {}
    for key in dict.fromkeys(f"{r['setting']}/{r['algo']}" for r in runs):
        group = [r for r in runs if f"{r['setting']}/{r['algo']}" == key]
        metrics = {}
        for metric in ("episodes_to_converge", "spill_pct", "collision_pct", "final_success_rate", "mean_force",
                       "sct_overhead_frac", "wall_s"):
            values = [r[metric] for r in group if r[metric] is not None]
            metrics[metric] = {"mean": float(np.mean(values)) if values else None,
                               "std": float(np.std(values)) if values else None, "n": len(values)}
        metrics["episodes_to_converge"]["converged"] = f"{metrics['episodes_to_converge']['n']}/{len(group)}"
        out[key] = metrics
    return out


def run_sct(task: str, settings: Sequence[str] | None = None, algos: Sequence[str] = ("sac",), seeds: int = 5,
            episodes: int | None = None, quick: bool = False, threads: int = 1,
            output_dir: str | Path = "benchmarks/results", first_seed: int = 0, progress: bool = True,
            template: str | Path | None = None) -> dict:
    """Train every ``algo`` in every setting on ``task`` for ``seeds`` seeds; write and return the JSON.

    Args:
        task: ``"pour"`` or ``"insert"``.
        settings: names of :data:`SETTINGS` (default :data:`DEFAULT_SETTINGS` of the task).
        algos: ``"sac"`` and / or ``"tqc"``.
        seeds: seeds ``first_seed .. first_seed + seeds - 1`` per setting and algorithm.
        episodes: training episodes per run (default :data:`DEFAULT_EPISODES`; quick: 3).
        quick: smoke run (short episodes, tiny networks, early learning start); not comparable.
        threads: torch CPU threads.
        output_dir: existing folder for ``sct_<task>.json`` and its two PNGs.
        template: a TOML template file (:func:`redsdf.sct.load_template`) for the RL-SCT settings in
            place of the task's built-in one; the result records its path and its text.

    Raises:
        RedsdfError: an unknown task, setting or algorithm, a bad count, a missing output folder, a
            template that does not load.
    """
    started()
    if task not in SCT_TASK_NAMES:
        raise RedsdfError(f"unknown SCT task {task!r}: choose from {', '.join(SCT_TASK_NAMES)}")
    settings = _check_names("setting", DEFAULT_SETTINGS[task] if settings is None else settings, tuple(SETTINGS))
    algos = _check_names("algorithm", algos, ALGOS)
    episodes = (QUICK_EPISODES if quick else DEFAULT_EPISODES[task]) if episodes is None else episodes
    for name, value in (("episodes", episodes), ("seeds", seeds), ("threads", threads)):
        if not isinstance(value, int) or value < 1:
            raise RedsdfError(f"{name} must be a positive integer, got {value!r}", params=(name,))
    paths = {kind: check_output_path(Path(output_dir) / f"sct_{task}{suffix}")
             for kind, suffix in (("json", ".json"), ("curves", "_curves.png"), ("boxes", "_boxes.png"))}
    versions = {"stable_baselines3": require_sb3(), "sb3_contrib": require_sb3_contrib() if "tqc" in algos else None}
    hp = {**HYPERPARAMETERS[task], **(QUICK_HYPERPARAMETERS if quick else {})}
    custom = None if template is None else load_template(template)
    torch.set_num_threads(threads)
    runs: list[dict[str, Any]] = []
    with sigterm_interrupts():
        for setting, algo, seed in itertools.product(settings, algos, range(first_seed, first_seed + seeds)):
            runs.append(_train(task, setting, algo, seed, episodes, hp, QUICK_EPISODE_STEPS if quick else None,
                               progress, custom))
            if runs[-1]["interrupted"]:
                break
    doc = {"task": task, "quick": quick, "interrupted": any(r["interrupted"] for r in runs),
           "settings": {"episodes": episodes, "seeds": list(range(first_seed, first_seed + seeds)),
                        "threads": threads, "algos": algos, "settings": settings,
                        "template": "built-in" if custom is None else {"path": str(template),
                                                                       "toml": dumps_template(custom)},
                        "hyperparameters": {k: list(v) if isinstance(v, tuple) else v for k, v in hp.items()},
                        "convergence": f"episodes until {CONVERGENCE} successive successes",
                        "max_episode_steps": QUICK_EPISODE_STEPS if quick else "the task's own",
                        "torch": torch.__version__, **versions},
           "runs": runs, "summary": _summary(runs), "files": {k: str(v) for k, v in paths.items()}}
    doc = write_result_json(paths["json"], doc)
    from redsdf.rl.plot import plot_sct_boxes, plot_sct_curves

    plot_sct_curves(doc, paths["curves"])
    plot_sct_boxes(doc, paths["boxes"])
    return doc


def sct_summary_table(doc: dict) -> str:
    """A Markdown table of ``doc["summary"]``: one row per setting and algorithm."""
    s = doc["settings"]
    lines = [f"SCT benchmark: {doc['task']}, {s['episodes']} episodes x {len(s['seeds'])} seed(s)"
             f"{' (--quick)' if doc['quick'] else ''}{' INTERRUPTED' if doc['interrupted'] else ''}", "",
             "| setting / algo | converged | episodes to converge | % spills | % collisions | final success "
             "| mean force (N) | SCT overhead |", "|---|---|---|---|---|---|---|---|"]

    def cell(v: dict, fmt: str = ".3g") -> str:
        return "n/a" if v["mean"] is None else f"{v['mean']:{fmt}} ± {v['std']:.2g}"

    for key, m in doc["summary"].items():
        lines.append(f"| {key} | {m['episodes_to_converge']['converged']} | {cell(m['episodes_to_converge'])} | "
                     f"{cell(m['spill_pct'])} | {cell(m['collision_pct'])} | {cell(m['final_success_rate'])} | "
                     f"{cell(m['mean_force'])} | {cell(m['sct_overhead_frac'], '.1%')} |")
    lines.append(f"\nwrote {doc['files']['json']}, {doc['files']['curves']} and {doc['files']['boxes']}")
    return "\n".join(lines) + "\n"
