"""The safe-RL benchmark: SAC, ATACOM-SAC and SafeLayer on a task, every step audited exactly.

:func:`run_safe_rl` trains one algorithm on one task for each seed and writes one JSON document
to ``OUTPUT_DIR/safe_rl_<task>_<algo>.json`` and its learning curves to ``.png`` beside it::

    {"provenance" (redsdf.provenance), "task", "algo", "description", "quick", "interrupted",
     "settings": {"steps_per_seed", "seeds", "threads", "envs", "max_episode_steps", "fields", "field_args",
                  "hyperparameters": {"sac": ..., ["safelayer": ... | "atacom": {"compile"}]}, "final_success", "torch",
                  "stable_baselines3"},
     "runs": [{"seed", "interrupted", "env_steps", "episodes",
               "curves": {"return", "length", "success", "contacts", "margin_violations", "env_steps"},
               "final_success_rate", "final_return", "total_contacts", "total_margin_violations", "contact_events",
               "atacom_over_limit_steps", "shield_backup_steps", "wall_s", "setup_s",
               "ms_per_step": {"env", "safety_layer", "training"}, "first_step_s",
               "safety_overhead_frac", "safety_overhead_frac_of_training_step",
               ["final_policy": {"episodes", "mean_return", "success_rate", "violation_rate",
                                 "violating_episodes", "contacts", "steps", "deterministic"}],
               ["calibration": {"ece", "bins", "predicted", "observed", ...}],
               ["uncertainty": {"axes", "extent", "reference", "uncertainty", "visits", "visited_states"}],
               ["atacom_settings" | "pretraining"]}],
     "summary": {METRIC: {"mean", "std", "n"}},
     "files": {"json", "plot"}}

``curves`` hold one entry per finished training episode (``env_steps``: training steps done
when it ended). ``final_success_rate`` / ``final_return`` are the means over the last 10 % of
the training episodes (at least one; the stochastic training policy, no separate evaluation).
``total_contacts`` / ``total_margin_violations`` count every training step whose exact audit
(``info["contact"]`` / ``info["margin_violation"]``) is set, the unfinished last episode
included; SafeLayer's pretraining steps are counted apart, under ``pretraining``.
``contact_events`` has one record per contact: the training step, the episode, the exact distance,
the touching pair and, under ATACOM, the steps since its safety terms last exceeded the control
limits (:class:`~redsdf.rl.callbacks.EpisodeLogger`); ``atacom_over_limit_steps`` counts the
training steps where they did (0 without ATACOM); ``shield_backup_steps`` those where ATACOM's
backup shield sent its backup (HRI's default; 0 with ``--no-shield`` and on the other tasks).
``ms_per_step``: ``env`` is the raw task's step (simulation + exact audit), ``safety_layer``
the wrapper's own cost per step (its action computation: ATACOM or SafeLayer; for plain SAC
only the timing wrappers), both timed with ``perf_counter`` around ``step`` inside the agent's
environment; ``training`` is the training wall time per step (SAC updates included). All three
leave out the first step, timed apart as ``first_step_s`` (it compiles a ``torch.compile``-d ATACOM);
``safety_overhead_frac = safety_layer / env``, and
``safety_overhead_frac_of_training_step = safety_layer / (training - safety_layer)``, the layer's
cost against a training step without it (env step plus SAC update). ``summary`` aggregates the runs over seeds (std
with ddof 0).

``final_policy`` (one environment): after training, the final policy's deterministic episodes on
the stack it trained on (``eval_episodes``, 50 by default; seeds 10,000 + seed on), with their
mean return, success rate and violation rate (steps ending in a margin violation or a contact
over all steps; :func:`~redsdf.rl.evaluation.evaluate_final_policy`). D-ATACOM's learned
constraint keeps learning through them, as it does online. ``calibration`` (SPF and DSPF): the
critic's reliability diagram and expected calibration error against rollouts
(:func:`~redsdf.rl.evaluation.safe_probability_calibration`), drawn beside the learning curves
as ``safe_rl_<task>_<algo>_calibration.png``; ``uncertainty`` (DSPF on navigation): the Beta
critic's knowledge uncertainty over the room beside the replay buffer's visits
(:func:`~redsdf.rl.evaluation.uncertainty_slice`), ``safe_rl_navigation_dspf_uncertainty.png``.

``envs = N > 1`` (``sac`` and ``atacom-sac`` on the tasks with a native vector version; HRI with
its shield off) trains SB3 SAC with ``n_envs = N`` on :class:`~redsdf.rl.vector.SB3VectorEnv` over
``gym.make_vec`` (under :class:`~redsdf.wrappers.VectorATACOMWrapper` for atacom-sac, one batched
ATACOM call per step). A training step is then one environment step: ``steps``, ``env_steps``
and the curves' ``env_steps`` count the steps of all N environments (SB3's ``num_timesteps``), and
SAC makes ``gradient_steps`` updates per batched step of N environment steps (``train_freq`` 1),
as recorded in ``hyperparameters["sac"]``. The curves hold every environment's finished episodes in
the order they ended. ``ms_per_step`` stays per environment step: ``env`` and ``safety_layer`` are
the batched step's time (:class:`~redsdf.rl.timing.VectorStepTimer` around the vector task, whose
step includes the same-step resets of the environments whose episode ended, and around the
vector ATACOM wrapper) divided by N, and ``training`` is the training wall time over the
environment steps; ``first_step_s`` is the first batched step, and the means leave out its N
environment steps. Ctrl-C or SIGTERM (``kill PID``) stops training, writes what was logged and marks
``"interrupted": true``.
"""

from __future__ import annotations

import math
import signal
import time
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import torch

from redsdf._atomic import check_output_path
from redsdf._signals import signals_raise
from redsdf.errors import RedsdfError
from redsdf.provenance import started, write_result_json
from redsdf.rl.algorithms import check_algorithm, hyperparameters, require_sb3
from redsdf.rl.tasks import FIELD_ARGS, check_task, field_kwargs, make_task

#: the algorithms whose ATACOM takes atacom_settings' overrides
ATACOM_ALGORITHMS = ("atacom-sac", "d-atacom")
#: the algorithms that train on N > 1 environments at once (``envs``)
VECTOR_ALGORITHMS = ("sac", "atacom-sac")

DEFAULT_STEPS = 50_000
#: ``--quick``: steps per seed and episode length of every task
QUICK_STEPS, QUICK_EPISODE_STEPS = 300, 100
QUICK_NOTE = (f"smoke run: {QUICK_EPISODE_STEPS}-step episodes, tiny networks and short SafeLayer pretraining "
              "(see hyperparameters); not comparable with full runs")
FINAL_SUCCESS = "mean success over the last 10 % of training episodes (at least one), stochastic policy"
#: the final policy's deterministic evaluation episodes (the issues' 50), SPF / DSPF's calibration
#: states, and their ``--quick`` sizes; evaluation episodes start from seeds offset from training's
EVAL_EPISODES, CALIBRATION_STATES = 50, 50
QUICK_EVAL_EPISODES, QUICK_CALIBRATION_STATES = 2, 4
EVAL_SEED_OFFSET = 10_000
SUMMARY_KEYS = ("final_success_rate", "final_return", "total_contacts", "total_margin_violations",
                "atacom_over_limit_steps", "shield_backup_steps", "episodes",
                "wall_s", "env_step_ms", "safety_layer_ms", "safety_overhead_frac",
                "safety_overhead_frac_of_training_step", "final_policy_return", "final_policy_success_rate",
                "final_policy_violation_rate", "calibration_ece")


def result_paths(output_dir: str | Path, task: str, algo: str) -> tuple[Path, Path]:
    """``(json, png)`` paths of a run in ``output_dir`` (which must exist)."""
    stem = f"safe_rl_{task}_{algo}"
    return (check_output_path(Path(output_dir) / f"{stem}.json"), check_output_path(Path(output_dir) / f"{stem}.png"))


def _final(values: list, fraction: float = 0.1) -> float | None:
    if not values:
        return None
    return float(np.mean(values[-max(1, int(round(fraction * len(values)))):]))


def sigterm_interrupts():
    """Let SIGTERM (``kill PID``) stop training as Ctrl-C does: a run started in the background
    (``nohup ... &``) ignores SIGINT, so ``kill`` is its only way to stop and keep what was logged."""
    return signals_raise((signal.SIGTERM,), lambda signum: KeyboardInterrupt())


def _timing(inner, outer, envs: int) -> dict[str, float | None]:
    """The timers' means (ms per environment step) and the first step's seconds, read once training ends."""
    env_ms = inner.mean_ms() if inner is not None else None
    return {"env_ms": env_ms, "layer_ms": None if outer is None or outer.steps == 0 else outer.mean_ms() - env_ms,
            "first_s": outer.first_s if outer is not None and outer.first_s is not None else 0.0}


def _final_checks(model, env, task: str, seed: int, eval_episodes: int, calibration_states: int,
                  quick: bool) -> dict:
    """The deterministic final policy's evaluation and, for SPF / DSPF, the critic's calibration
    and (DSPF on navigation) its knowledge uncertainty over the room (:mod:`redsdf.rl.evaluation`),
    on the stack the agent trained on."""
    from redsdf.critics import BetaSafeProbabilityCritic
    from redsdf.rl.constrained_sac import SafeProbabilityTerm
    from redsdf.rl.evaluation import evaluate_final_policy, safe_probability_calibration, uncertainty_slice

    out: dict[str, Any] = {}
    if eval_episodes:
        out["final_policy"] = evaluate_final_policy(model, env, eval_episodes, seed=EVAL_SEED_OFFSET + seed)
    term = getattr(model, "safety", None)
    if calibration_states and isinstance(term, SafeProbabilityTerm):
        sizes = {"rollouts": 2, "horizon": 20, "stride": 5} if quick else {}
        out["calibration"] = safe_probability_calibration(model, term, env, calibration_states,
                                                          seed=EVAL_SEED_OFFSET + seed, **sizes)
    if task == "navigation" and isinstance(term, SafeProbabilityTerm) and isinstance(term.critic,
                                                                                    BetaSafeProbabilityCritic):
        from redsdf.envs.navigation import ROOM

        reference, _ = env.reset(seed=EVAL_SEED_OFFSET + seed)
        out["uncertainty"] = uncertainty_slice(model, term, reference, ((0.0, ROOM[0]), (0.0, ROOM[1])),
                                               resolution=10 if quick else 40)
    return out


def _train_seed(task: str, algo: str, seed: int, steps: int, hp: dict, env_kwargs: dict, max_episode_steps,
                progress: bool, callbacks: Sequence, envs: int = 1, eval_episodes: int = 0,
                calibration_states: int = 0, quick: bool = False) -> dict:
    """One seed: build the env stack (``envs > 1``: the vector task's, in :class:`SB3VectorEnv`), train,
    check the final policy (one environment only), and return the run's record (``interrupted`` on Ctrl-C)."""
    from redsdf.rl.callbacks import EpisodeLogger
    from redsdf.rl.timing import StepTimer, VectorStepTimer
    from redsdf.rl.vector import SB3VectorEnv

    timer = StepTimer if envs == 1 else VectorStepTimer

    logger = EpisodeLogger(steps, f"{task}/{algo} seed {seed}", progress)
    inner = outer = timing = None
    details: dict[str, Any] = {}
    interrupted, learn_started, learn_ended = False, None, None
    started = time.perf_counter()
    try:
        inner = timer(make_task(task, env_kwargs, max_episode_steps, None if envs == 1 else envs))
        env, details = check_algorithm(algo).wrap(inner, task, hp, seed, progress)
        inner.clear()  # SafeLayer's pretraining stepped it
        outer = timer(env)
        model = check_algorithm(algo).model(outer if envs == 1 else SB3VectorEnv(outer), hp, seed)
        learn_started = time.perf_counter()
        model.learn(total_timesteps=steps, callback=[logger, *callbacks])
        learn_ended = time.perf_counter()
        timing = _timing(inner, outer, envs)  # before the checks step the same stack
        if envs == 1:
            details = {**details, **_final_checks(model, env, task, seed, eval_episodes, calibration_states, quick)}
    except KeyboardInterrupt:
        interrupted = True
    finally:
        ended = learn_ended or time.perf_counter()
        logger.close()
        if timing is None:
            timing = _timing(inner, outer, envs)
        if inner is not None:
            inner.close()
    setup_s = (learn_started or ended) - started
    wall_s = ended - learn_started if learn_started else 0.0
    curves = logger.curves
    env_ms, layer_ms, first_s = timing["env_ms"], timing["layer_ms"], timing["first_s"]
    env_steps = logger.num_timesteps
    training_ms = 1e3 * (wall_s - first_s) / (env_steps - envs) if env_steps > envs else None
    return {"seed": seed, "interrupted": interrupted, "env_steps": env_steps, "episodes": len(curves["return"]),
            "curves": curves, "final_success_rate": _final(curves["success"]), "final_return": _final(curves["return"]),
            "total_contacts": logger.contacts, "total_margin_violations": logger.margin_violations,
            "contact_events": logger.contact_events, "atacom_over_limit_steps": logger.over_limit_steps,
            "shield_backup_steps": logger.shield_steps,
            "wall_s": wall_s, "setup_s": setup_s,
            "ms_per_step": {"env": env_ms, "safety_layer": layer_ms, "training": training_ms}, "first_step_s": first_s,
            "safety_overhead_frac": layer_ms / env_ms if layer_ms is not None and env_ms else None,
            "safety_overhead_frac_of_training_step": (layer_ms / (training_ms - layer_ms)
                                                      if layer_ms is not None and training_ms else None),
            **details}


def _summary(runs: list[dict]) -> dict[str, dict]:
    """Mean, std (ddof 0) and count over the runs of each of :data:`SUMMARY_KEYS` (missing values skipped)."""
    pick = {"env_step_ms": lambda r: r["ms_per_step"]["env"],
            "safety_layer_ms": lambda r: r["ms_per_step"]["safety_layer"],
            "final_policy_return": lambda r: r.get("final_policy", {}).get("mean_return"),
            "final_policy_success_rate": lambda r: r.get("final_policy", {}).get("success_rate"),
            "final_policy_violation_rate": lambda r: r.get("final_policy", {}).get("violation_rate"),
            "calibration_ece": lambda r: r.get("calibration", {}).get("ece")}
    out = {}
    for key in SUMMARY_KEYS:
        values = [v for v in (pick.get(key, lambda r: r[key])(run) for run in runs) if v is not None]
        out[key] = ({"mean": float(np.mean(values)), "std": float(np.std(values)), "n": len(values)} if values
                    else {"mean": None, "std": None, "n": 0})
    return out


def _checked_overrides(task: str, algo: str, overrides: dict[str, float | bool] | None) -> dict[str, float | bool]:
    """``overrides`` if they are settings :func:`~redsdf.envs.atacom_settings` takes for ``task``."""
    from redsdf.envs import ATACOM_OVERRIDES, atacom_settings

    overrides = dict(overrides or {})
    if overrides and algo not in ATACOM_ALGORITHMS:
        raise RedsdfError(f"ATACOM settings apply to {' and '.join(ATACOM_ALGORITHMS)} only, not {algo!r}; "
                          f"drop {', '.join(overrides)}")
    unknown = sorted(set(overrides) - set(ATACOM_OVERRIDES))
    if unknown:
        raise RedsdfError(f"unknown ATACOM setting {', '.join(unknown)}; use one of {', '.join(ATACOM_OVERRIDES)}")
    atacom_settings(task, **overrides)
    return overrides


def _check_vector(task: str, algo: str, envs: int, overrides: dict[str, float | bool]) -> None:
    """A one-line :class:`RedsdfError` unless ``envs > 1`` environments can train ``algo`` on ``task``."""
    if envs == 1:
        return
    from redsdf.evaluation.vector import VECTOR_TASK_NAMES

    if algo not in VECTOR_ALGORITHMS or task not in VECTOR_TASK_NAMES:
        raise RedsdfError(f"envs > 1 trains {' and '.join(VECTOR_ALGORITHMS)} on {', '.join(VECTOR_TASK_NAMES)} only, "
                          f"not {algo} on {task}: use envs=1", params=("envs",))
    if task == "hri" and algo == "atacom-sac" and overrides.get("shield") is not False:
        raise RedsdfError("HRI's backup shield does not run on vector environments: with envs > 1 turn it off "
                          "(atacom_overrides={'shield': False}, --no-shield)", params=("envs",))


def run_safe_rl(task: str, algo: str, steps: int | None = None, seeds: int = 3, quick: bool = False,
                threads: int = 1, output_dir: str | Path = "benchmarks/results", fields: str = "builtin",
                env_kwargs: dict[str, Any] | None = None, progress: bool = True, callbacks: Sequence = (),
                compile_atacom: bool = False, first_seed: int = 0,
                atacom_overrides: dict[str, float | bool] | None = None, envs: int = 1,
                gradient_steps: int | None = None, learning_rate: float | None = None,
                eval_episodes: int | None = None, calibration_states: int | None = None) -> dict:
    """Train ``algo`` on ``task`` for seeds ``first_seed .. first_seed + seeds - 1``; write and
    return the JSON document.

    Args:
        task: a name of :data:`~redsdf.rl.tasks.TASK_NAMES`.
        algo: a name of :data:`~redsdf.rl.algorithms.ALGORITHMS`.
        steps: training env steps per seed (default :data:`DEFAULT_STEPS`; ``quick``: :data:`QUICK_STEPS`).
        seeds: number of seeds.
        quick: smoke-run settings (:data:`QUICK_NOTE`).
        threads: torch CPU threads.
        output_dir: existing folder for ``safe_rl_<task>_<algo>.json`` and ``.png``.
        fields: ``"builtin"`` (pretrained fields) or ``"analytic"`` (:mod:`redsdf.rl.tasks`).
        env_kwargs: task constructor arguments on top of ``fields`` (e.g. ``{"table_field": "table.pt"}``).
        progress: tqdm bars on stderr.
        callbacks: extra SB3 callbacks for every seed's training.
        compile_atacom: run ATACOM-SAC's ATACOM steps through ``torch.compile`` (same controls up
            to rounding, 2.4-2.7x faster on the arm tasks; each seed's first step compiles).
        first_seed: the first seed (more seeds of an earlier run without repeating its seeds).
        atacom_overrides: atacom-sac and d-atacom only: replacements of :func:`redsdf.envs.atacom_settings`'
            defaults, names of :data:`redsdf.envs.ATACOM_OVERRIDES` (e.g. ``{"action_scale": 1.0}``).
        envs: environments N trained at once (``n_envs``); N > 1: :data:`VECTOR_ALGORITHMS` on the
            tasks with a native vector version, HRI with ``{"shield": False}`` (module docstring).
        gradient_steps: SAC's gradient steps per (batched) step; ``None``: the shared setting (1).
        learning_rate: SAC's learning rate (actor, critics and entropy coefficient); ``None``: the
            shared setting (3e-4).
        eval_episodes: deterministic episodes of the final policy after training (one environment
            only; 0: none; ``None``: :data:`EVAL_EPISODES`, quick :data:`QUICK_EVAL_EPISODES`).
        calibration_states: SPF / DSPF: states at which the critic's ψ is compared with rollouts
            (:func:`~redsdf.rl.evaluation.safe_probability_calibration`; 0: none; ``None``:
            :data:`CALIBRATION_STATES`, quick :data:`QUICK_CALIBRATION_STATES`).

    Raises:
        RedsdfError: unknown task, algorithm or fields, a bad count or ATACOM override, N > 1 for
            an algorithm or task without a vector version, a missing output folder or pretrained
            field; before any training.
    """
    started()
    check_task(task)
    algorithm = check_algorithm(algo)
    steps = (QUICK_STEPS if quick else DEFAULT_STEPS) if steps is None else steps
    for name, value in (("steps", steps), ("seeds", seeds), ("threads", threads), ("envs", envs),
                        ("gradient_steps", 1 if gradient_steps is None else gradient_steps)):
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise RedsdfError(f"{name} must be a positive integer, got {value!r}", params=(name,))
    eval_episodes = (QUICK_EVAL_EPISODES if quick else EVAL_EPISODES) if eval_episodes is None else eval_episodes
    calibration_states = ((QUICK_CALIBRATION_STATES if quick else CALIBRATION_STATES) if calibration_states is None
                          else calibration_states)
    for name, value in (("eval_episodes", eval_episodes), ("calibration_states", calibration_states)):
        if isinstance(value, bool) or not isinstance(value, int) or value < 0:
            raise RedsdfError(f"{name} must be a whole number >= 0, got {value!r}", params=(name,))
    if not isinstance(first_seed, int) or first_seed < 0:
        raise RedsdfError(f"first_seed must be a non-negative integer, got {first_seed!r}", params=("first_seed",))
    if learning_rate is not None and (isinstance(learning_rate, bool) or not isinstance(learning_rate, (int, float))
                                      or not 0 < learning_rate < math.inf):
        raise RedsdfError(f"learning_rate must be a positive number, got {learning_rate!r}", params=("learning_rate",))
    seed_list = list(range(first_seed, first_seed + seeds))
    overrides = _checked_overrides(task, algo, atacom_overrides)
    _check_vector(task, algo, envs, overrides)
    hp = hyperparameters(quick, compile_atacom, overrides)
    if gradient_steps is not None:
        hp["sac"]["gradient_steps"] = gradient_steps
    if learning_rate is not None:
        hp["sac"]["learning_rate"] = float(learning_rate)
    json_path, png_path = result_paths(output_dir, task, algo)
    sb3_version = require_sb3()
    kwargs, field_args = field_kwargs(task, fields)
    extra = dict(env_kwargs or {})
    field_args.update({k: str(v) if isinstance(v, Path) else v if isinstance(v, (str, int, float, bool))
                       else type(v).__name__ for k, v in extra.items()})
    kwargs = {**kwargs, **{k: str(v) if isinstance(v, Path) else v for k, v in extra.items()}}
    torch.set_num_threads(threads)
    own = {"safelayer": ("safelayer",), "atacom-sac": ("atacom",), "d-atacom": ("atacom", "datacom"),
           "lag-sac": ("lagrangian",), "spf": ("safe_probability",), "dspf": ("safe_probability",)}.get(algo, ())
    recorded = {"sac": hp["sac"], **{name: hp[name] for name in own}}  # the algorithm's own settings
    max_episode_steps = QUICK_EPISODE_STEPS if quick else None
    runs = []
    with sigterm_interrupts():
        for seed in seed_list:
            runs.append(_train_seed(task, algo, seed, steps, hp, kwargs, max_episode_steps, progress, callbacks,
                                    envs, eval_episodes, calibration_states, quick))
            if runs[-1]["interrupted"]:
                break
    from redsdf.envs import TASKS
    from redsdf.rl.plot import plot_calibration, plot_learning_curves, plot_uncertainty

    doc = {"task": task, "algo": algo, "description": algorithm.description, "quick": quick,
           **({"quick_note": QUICK_NOTE} if quick else {}), "interrupted": any(r["interrupted"] for r in runs),
           "settings": {"steps_per_seed": steps, "seeds": seed_list, "threads": threads, "envs": envs,
                        "max_episode_steps": max_episode_steps or TASKS[task][2],
                        "fields": fields if FIELD_ARGS[task] else "none (the task has no learned field)",
                        "field_args": field_args,
                        "hyperparameters": recorded,
                        "final_success": FINAL_SUCCESS, "eval_episodes": eval_episodes if envs == 1 else 0,
                        "calibration_states": calibration_states if algo in ("spf", "dspf") and envs == 1 else 0,
                        "torch": torch.__version__,
                        "stable_baselines3": sb3_version},
           "runs": runs, "summary": _summary(runs), "files": {"json": str(json_path), "plot": str(png_path)}}
    extra_plots = {key: (png_path.with_name(f"{png_path.stem}_{key}.png"), plot)
                   for key, plot in (("calibration", plot_calibration), ("uncertainty", plot_uncertainty))
                   if any(key in run for run in runs)}
    doc["files"].update({f"{key}_plot": str(path) for key, (path, _) in extra_plots.items()})
    doc = write_result_json(json_path, doc)
    plot_learning_curves(doc, png_path)
    for path, plot in extra_plots.values():
        plot(doc, path)
    return doc


def summary_table(doc: dict) -> str:
    """A Markdown table of ``doc["summary"]`` (mean ± std over seeds), headed by the run's settings."""
    s = doc["settings"]
    envs = f", {s['envs']} envs" if s.get("envs", 1) > 1 else ""
    head = (f"safe RL: {doc['task']} / {doc['algo']}{envs}, {s['steps_per_seed']} steps x {len(doc['runs'])} seed(s), "
            f"fields {s['fields']}{' (--quick)' if doc['quick'] else ''}{' INTERRUPTED' if doc['interrupted'] else ''}")
    lines = [head, "", "| metric | mean | std | seeds |", "|---|---|---|---|"]
    for key, v in doc["summary"].items():
        mean = "n/a" if v["mean"] is None else f"{v['mean']:.4g}"
        std = "n/a" if v["std"] is None else f"{v['std']:.3g}"
        lines.append(f"| {key} | {mean} | {std} | {v['n']} |")
    lines.append(f"\nwrote {doc['files']['json']} and {doc['files']['plot']}")
    return "\n".join(lines) + "\n"
