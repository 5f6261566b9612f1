"""Random actions through ATACOM on every task, checked against the exact geometry.

For each task: ``--steps`` steps of uniformly random agent actions (each held for ``--hold``
steps, so the robot travels far enough to meet the obstacles) through
:class:`~redsdf.wrappers.ATACOMWrapper` with :func:`redsdf.envs.atacom_settings`; every step
is audited by the task (exact meshes / closed form). Counts exact contacts and margin
violations separately, which obstacle each contact touched, and how many contacts followed a
step on which ATACOM's safety terms alone exceeded the velocity bounds (``--hold`` steps back),
and times the parts of a step on a sample of steps: the ATACOM control,
the environment step (which includes the audit), and the audit alone.

    python -m benchmarks.safety_random                       # 10^5 steps per task, pretrained fields
    python -m benchmarks.safety_random --steps 2000 --fields analytic
    python -m benchmarks.safety_random --tasks table --field table=table.pt
    python -m benchmarks.safety_random --tasks navigation,table,shelf,hri --envs 64   # the vector tasks

``--envs N`` (N > 1) runs the native vector tasks (``gym.make_vec``, one batched ATACOM call per step,
their learned fields screened as by default, HRI without the shield, which vector environments do
not offer) for ``--steps`` environment steps in all, each environment audited every step; the
minimum distance is then over the steps whose distance the audit computed exactly (elsewhere its
screen showed the margin kept, ``info["exact_distance_is_bound"]``).

Prints one JSON document and writes it to benchmarks/results/safety_random.json
(``safety_random_vector.json`` with ``--envs``; or ``--output``).
"""

from __future__ import annotations

import time

import gymnasium as gym
import numpy as np
from tqdm import tqdm

from benchmarks import _common
from redsdf.envs import TASKS, VECTOR_ENTRY_POINTS, atacom_settings
from redsdf.errors import RedsdfError
from redsdf.rl.tasks import FIELD_ARGS, FIELD_MODES
from redsdf.rl.tasks import field_kwargs as task_field_kwargs
from redsdf.wrappers import ATACOMWrapper


def field_kwargs(task: str, mode: str, overrides: dict[str, str]) -> dict:
    """Constructor kwargs: the pretrained fields (``mode="builtin"``) or the analytic stand-ins
    (:func:`redsdf.rl.tasks.field_kwargs`), then the ``--field`` overrides."""
    kwargs = task_field_kwargs(task, mode)[0]
    for name in FIELD_ARGS[task]:
        obj = name.removesuffix("_field")
        if obj in overrides:
            kwargs[name] = overrides[obj]
    return kwargs


def audit_ms(base, repeats: int = 50) -> float:
    """Median ms of the task's exact check at its current state (FK and placement included)."""
    check = base._audit if hasattr(base, "_audit") else base._check
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        check()
        times.append(time.perf_counter() - start)
    return 1e3 * float(np.median(times))


def run_task(task: str, steps: int, hold: int, seed: int, kwargs: dict, compile: bool = False) -> dict:
    env = ATACOMWrapper(gym.make(TASKS[task][0], **kwargs), **atacom_settings(task, compile))
    base = env.unwrapped
    env.action_space.seed(seed)
    env.reset(seed=seed)
    counts = {"contacts": 0, "margin_violations": 0, "episodes": 1, "successes": 0, "atacom_bounds_violated": 0,
              "contacts_after_bounds_violated": 0}
    by_obstacle: dict[str, int] = {}
    last_bounds_violation = -np.inf
    closest, control_s, env_s, audit_samples = np.inf, [], [], []
    started = time.perf_counter()
    for t in tqdm(range(steps), desc=f"{task}: random actions under ATACOM", unit="step", mininterval=2.0):
        if t % hold == 0:
            action = env.action_space.sample()
        t0 = time.perf_counter()
        u = env.action(action)
        t1 = time.perf_counter()
        _, _, terminated, truncated, info = env.env.step(u)
        t2 = time.perf_counter()
        control_s.append(t1 - t0)
        env_s.append(t2 - t1)
        counts["contacts"] += info["contact"]
        counts["margin_violations"] += info["margin_violation"]
        counts["successes"] += info["success"]
        counts["atacom_bounds_violated"] += env._last["atacom_bounds_violated"]
        if env._last["atacom_bounds_violated"]:
            last_bounds_violation = t
        if info["contact"]:
            obstacle = info["closest_pair"][1].split(":")[0]
            by_obstacle[obstacle] = by_obstacle.get(obstacle, 0) + 1
            counts["contacts_after_bounds_violated"] += int(t - last_bounds_violation <= hold)
        closest = min(closest, info["exact_distance"])
        if t % max(1, steps // 20) == 0:
            audit_samples.append(audit_ms(base, 10))
        if terminated or truncated:
            env.reset()
            counts["episodes"] += 1
    wall = time.perf_counter() - started
    control_ms, env_ms = 1e3 * np.median(control_s), 1e3 * np.median(env_s)
    margin = base.audit.margin if hasattr(base, "audit") else base.margin
    return {"steps": steps, **counts, "contacts_by_obstacle": by_obstacle, "min_exact_distance_m": float(closest),
            "declared_margin_m": margin, "wall_s": wall, "ms_per_step": 1e3 * wall / steps,
            "first_atacom_control_s": control_s[0],
            "median_ms": {"atacom_control": control_ms, "env_step_with_audit": env_ms,
                          "audit": float(np.median(audit_samples)),
                          "env_step_without_audit": env_ms - float(np.median(audit_samples))},
            "atacom_overhead_vs_env_step": control_ms / env_ms}


def _this_step(info: dict, key: str) -> np.ndarray:
    """``info[key]`` ``(N,)`` of the step just taken: an environment that ended and reset in it has
    its last step's value in ``info["final_info"]`` (same-step autoreset)."""
    value = np.array(info[key])
    done = info.get("_final_info")
    if done is not None and done.any():
        value[done] = info["final_info"][key][done]
    return value


def run_vector_task(task: str, steps: int, hold: int, seed: int, kwargs: dict, num_envs: int) -> dict:
    """:func:`run_task` through the native vector task of ``num_envs`` environments: ``steps``
    environment steps in all (``steps // num_envs`` batched steps), the same counts per environment
    step, and the median times of a batched step's ATACOM call and environment step."""
    env = ATACOMWrapper(gym.make_vec(TASKS[task][0], num_envs=num_envs, **kwargs),
                        **atacom_settings(task, shield=False))
    base = env.env
    env.action_space.seed(seed)
    env.reset(seed=seed)
    batches = max(1, steps // num_envs)
    counts = {"contacts": 0, "margin_violations": 0, "episodes": num_envs, "successes": 0,
              "atacom_bounds_violated": 0}
    by_obstacle: dict[str, int] = {}
    closest, control_s, env_s = np.inf, [], []
    started = time.perf_counter()
    for t in tqdm(range(batches), desc=f"{task}: random actions under ATACOM, {num_envs} environments",
                  unit="batch", mininterval=2.0):
        if t % hold == 0:
            actions = env.action_space.sample()
        t0 = time.perf_counter()
        controls = env.actions(actions)
        t1 = time.perf_counter()
        bounds_violated = env.diagnostics["atacom_bounds_violated"]
        _, _, terminated, truncated, info = base.step(controls)
        t2 = time.perf_counter()
        control_s.append(t1 - t0)
        env_s.append(t2 - t1)
        contact = _this_step(info, "contact")
        counts["contacts"] += int(contact.sum())
        counts["margin_violations"] += int(_this_step(info, "margin_violation").sum())
        counts["successes"] += int(_this_step(info, "success").sum())
        counts["atacom_bounds_violated"] += int(np.sum(bounds_violated))
        counts["episodes"] += int(np.sum(terminated | truncated))
        if contact.any():  # which obstacle, only for the steps that touched one
            pairs = _this_step(info, "closest_pair")
            for i in np.flatnonzero(contact):
                obstacle = pairs[i][1].split(":")[0]
                by_obstacle[obstacle] = by_obstacle.get(obstacle, 0) + 1
        distance = _this_step(info, "exact_distance")
        if "exact_distance_is_bound" in info:  # where the audit's screen ruled out the margin: a bound, not a distance
            distance = distance[~_this_step(info, "exact_distance_is_bound").astype(bool)]
        closest = min(closest, float(distance.min(initial=np.inf)))
    wall = time.perf_counter() - started
    control_ms, env_ms = 1e3 * np.median(control_s), 1e3 * np.median(env_s)
    task_env = base.template
    return {"steps": batches * num_envs, "num_envs": num_envs, "batched_steps": batches, **counts,
            "contacts_by_obstacle": by_obstacle, "min_exact_distance_m": closest,
            "declared_margin_m": task_env.audit.margin if hasattr(task_env, "audit") else task_env.margin,
            "wall_s": wall, "ms_per_env_step": 1e3 * wall / (batches * num_envs),
            "median_ms_per_batched_step": {"atacom_control": control_ms, "env_step_with_audit": env_ms},
            "atacom_share_of_batched_step": control_ms / (control_ms + env_ms)}


def main(argv: list[str] | None = None) -> int:
    parser = _common.parser(__doc__, "safety_random", threads=1)
    parser.set_defaults(output=None)
    parser.add_argument("--steps", type=int, default=100_000, help="steps per task (default 100000)")
    parser.add_argument("--tasks", default=",".join(TASKS), help=f"comma-separated, of {', '.join(TASKS)}")
    parser.add_argument("--hold", type=int, default=10, help="steps each random action is held (default 10)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--fields", choices=FIELD_MODES, default="builtin",
                        help="builtin:NAME fields (default) or exact box unions / human bounding spheres")
    parser.add_argument("--field", action="append", default=[], metavar="OBJECT=PATH",
                        help="field file for table, shelf or human (repeatable), overriding --fields")
    parser.add_argument("--compile", action="store_true",
                        help="torch.compile each ATACOM step (its first step, which compiles, is timed apart)")
    parser.add_argument("--envs", type=int, default=1,
                        help="N > 1: the native vector tasks, N environments as one batch (default 1)")
    args = parser.parse_args(argv)
    if args.envs < 1:
        raise RedsdfError(f"--envs must be at least 1, got {args.envs}")
    if args.envs > 1 and args.compile:
        raise RedsdfError("--compile is for the single tasks: the vector tasks' screened fields run eager (drop one)")
    name = "safety_random.json" if args.envs == 1 else "safety_random_vector.json"
    json_path, _ = _common.output_paths(str(_common.RESULTS / name) if args.output is None else args.output)
    tasks = _common.names(args.tasks, TASKS, "--tasks")
    overrides = dict(item.split("=", 1) for item in args.field if "=" in item)
    if len(overrides) != len(args.field):
        raise RedsdfError("--field takes OBJECT=PATH, e.g. --field table=table.pt")
    _common.pin_threads(args.threads)
    if args.envs > 1:
        unbatched = [task for task in tasks if TASKS[task][0] not in VECTOR_ENTRY_POINTS]
        if unbatched:
            raise RedsdfError(f"--envs: {', '.join(unbatched)} has no vector version (drop it from --tasks)")
        results = {task: run_vector_task(task, args.steps, args.hold, args.seed,
                                         field_kwargs(task, args.fields, overrides), args.envs)
                   for task in tasks}
    else:
        results = {task: run_task(task, args.steps, args.hold, args.seed, field_kwargs(task, args.fields, overrides),
                                  args.compile)
                   for task in tasks}
    shield = None if args.envs == 1 else False
    doc = {"settings": {"steps": args.steps, "hold": args.hold, "seed": args.seed, "fields": args.fields,
                        "field_files": overrides, "envs": args.envs,
                        "atacom": {t: {k: repr(v) for k, v in atacom_settings(t, args.compile, shield=shield).items()}
                                   for t in tasks}},
           "tasks": results}
    _common.write_json(json_path, doc)
    return 0


if __name__ == "__main__":
    _common.run(main)
