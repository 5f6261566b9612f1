"""HRI's pinch on purpose: an arm link at the table's margin under a human hand about to come down.

ATACOM-SAC's contacts in HRI training at 10⁵ steps come from one kind of pinch: a link of the
arm near the table's margin while the human's hand comes down on it at about 1.2 m/s. Training
meets such a state about once in 2·10⁵ steps (40 minutes); this benchmark makes it in seconds:

1. The human motion and target of one HRI episode as a training run meets it: ``reset(seed=S)``
   then ``E`` more resets (default: episode 367 of seed 0, where two training runs touched; its
   right hand rises to 1.5 m, then comes down over the table in frames 130-160).
2. ``--samples`` random arm configurations (uniform within the joint limits less 0.1 rad) at
   frame ``--t0`` (the hand at its top), kept where every constraint row is safe by 5 mm, some
   link is within 25 mm of its table margin, the human is at least 50 mm beyond its margin, and
   the hand, were the arm to hold still, would enter the margin of one of those near-table
   links before frame ``--t1`` (at most ``--starts`` kept).
3. From each kept start the arm runs under ATACOM (:func:`redsdf.envs.atacom_settings`) with the
   agent's action 0, the safety terms alone, for ``t1 - t0 + 10`` steps, once per variant of the
   settings (``VARIANTS``). Counted per variant: exact contacts (the task's audit) and their
   pairs, steps below the margin, steps where the safety terms exceeded the speed limits, and
   the closest exact distance per start.
4. For each start the defaults touched: is there a way out at all? ``--escapes`` constant joint
   velocities within the speed limits (a third at the limits' corners) are rolled out over the
   same frames with the hand's coming motion known, and checked by the learned fields at the
   arm's covering spheres (contact: a row beyond its margin); the best one is run through the
   task, whose exact audit confirms it. A start with no contact-free one needed more than a
   single straight move; one with many shows what a controller that knew the hand's coming
   motion could have done.

    python -m benchmarks.hri_pinch                        # about 10 minutes, 1 thread
    python -m benchmarks.hri_pinch --samples 20000 --starts 20 --escapes 200

Prints one JSON document (without the per-start distances) and writes
``benchmarks/results/hri_pinch.{json,png}`` (or ``--output``).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch
from tqdm import tqdm

from benchmarks import _common
from redsdf._atomic import save_png
from redsdf.envs import TASKS, atacom_settings
from redsdf.envs.hri import HRIEnv
from redsdf.errors import RedsdfError
from redsdf.wrappers import ATACOMWrapper

#: variant name -> (HRIEnv keyword arguments, atacom_settings overrides)
VARIANTS = {
    "defaults": ({}, {}),
    "human_slack_beta_2": ({}, {"human_slack_beta": 2.0}),
    "look_ahead_0.15s": ({"look_ahead": 0.15}, {}),
}
SAFE_START = 0.005  # m: every row this far inside its margin at t0
NEAR_TABLE = 0.025  # m: a link this close to its table margin counts as near the table
HUMAN_CLEAR = 0.05  # m: the human this far beyond its margin at t0


def episode(seed: int, index: int, **env_kwargs) -> gym.Env:
    """HRI-v0 at the start of episode ``index`` of a run seeded ``seed`` (``reset(seed)``, then
    ``index`` resets, as a training run's environment meets it)."""
    env = gym.make(TASKS["hri"][0], **env_kwargs)
    env.reset(seed=seed)
    for _ in range(index):
        env.reset()
    return env


def human_configuration(base: HRIEnv, frame: int) -> torch.Tensor:
    """The human's configuration ``(1, 36)`` (rad) at ``frame`` of the episode's motion."""
    configs = base.scene_snapshot()["configs"]
    return torch.as_tensor(configs[min(frame, len(configs) - 1)])[None]


def place(base: HRIEnv, q: np.ndarray, frame: int) -> None:
    """Put the arm at ``q`` (rad) and the human at ``frame`` of the episode's motion."""
    snapshot = base.snapshot()
    base.restore({**snapshot, "state": q, "scene": {**snapshot["scene"], "time": frame}})


def row_blocks(base: HRIEnv) -> tuple[slice, slice]:
    """The table's and the human's rows in ``base.constraints``."""
    return base.constraints.rows("table"), base.constraints.rows("human")


def find_starts(base: HRIEnv, t0: int, t1: int, samples: int, keep: int, rng: np.random.Generator) -> np.ndarray:
    """Arm configurations ``(K, 7)`` (rad) with a link near the table that the hand, coming down
    between frames ``t0`` and ``t1``, would reach were the arm to hold still; see the docstring."""
    constraints = base.constraints
    table, human = row_blocks(base)
    q = torch.as_tensor(rng.uniform(base.lower + 0.1, base.upper - 0.1, (samples, len(base.lower))))
    z = human_configuration(base, t0)
    with torch.no_grad():
        k = torch.cat([constraints.value(chunk, z.expand(len(chunk), -1)) for chunk in q.split(500)])
    near = k[:, table] > -NEAR_TABLE
    candidate = (k.amax(1) < -SAFE_START) & near.any(1) & (k[:, human].amax(1) < -HUMAN_CLEAR)
    q, near = q[candidate], near[candidate]
    reached = torch.zeros_like(near)
    with torch.no_grad():
        for t in range(t0, t1):
            reached |= base.constraints["human"].value(q, human_configuration(base, t).expand(len(q), -1)) > 0
    return q[(reached & near).any(1)][:keep].numpy()


def run_variant(seed: int, index: int, starts: np.ndarray, t0: int, steps: int, env_kwargs: dict,
                overrides: dict) -> dict:
    """Hold still under ATACOM from every start; the contacts, their pairs, margin violations,
    over-limit steps and the closest exact distance per start."""
    env = ATACOMWrapper(episode(seed, index, **env_kwargs), **atacom_settings("hri", shield=False, **overrides))
    base = env.unwrapped
    out = {"contacts": 0, "contact_events": [], "margin_violations": 0, "over_limit_steps": 0, "closest_m": []}
    hold = np.zeros(env.action_space.shape)
    for number, q in enumerate(tqdm(starts, desc="starts", unit="start", leave=False)):
        place(base, q, t0)
        closest = np.inf
        for step in range(steps):
            info = env.step(hold)[-1]
            out["over_limit_steps"] += info["atacom_bounds_violated"]
            closest = min(closest, info["exact_distance"])
            if tally(out, info, number, step):
                break
        out["closest_m"].append(float(closest))
    return out


def tally(out: dict, info: dict, start: int, step: int) -> bool:
    """Count one audited step's margin violation and contact (with its pair) into ``out``; whether
    it was a contact."""
    out["margin_violations"] += info["margin_violation"]
    if info["contact"]:
        out["contacts"] += 1
        out["contact_events"].append({"start": start, "step": step, "pair": list(info["closest_pair"])})
    return bool(info["contact"])


def worst_rows(base: HRIEnv, q0: np.ndarray, u: np.ndarray, offsets: np.ndarray,
               configs: np.ndarray, rows_per_call: int = 512) -> tuple[np.ndarray, np.ndarray]:
    """Hold each constant joint velocity of ``u`` (C, 7) (rad/s) from ``q0`` (7,) for the frame
    ``offsets`` (H,), the human at ``configs`` (H, 36) (rad) then; by the learned fields at the
    arm's covering spheres, per candidate the largest ``k`` over the rows and those frames (C,)
    (m; > 0: inside a margin) and the largest ``k`` less the row's margin (C,) (> 0: contact)."""
    table, human = base.constraints["table"], base.constraints["human"]
    beyond_margin = np.full(len(u), -np.inf)
    beyond_contact = np.full(len(u), -np.inf)
    per_call = max(1, rows_per_call // len(u))
    with torch.no_grad():
        for first in range(0, len(offsets), per_call):
            times = offsets[first:first + per_call]
            q = np.clip(q0 + base.dt * times[:, None, None] * u[None], base.lower, base.upper)
            qt = torch.as_tensor(q.reshape(-1, q.shape[-1]))
            z = torch.as_tensor(np.repeat(configs[first:first + per_call], len(u), axis=0))
            k_table, k_human = table.value(qt), human.value(qt, z)
            margin = torch.maximum(k_table.amax(1), k_human.amax(1)).reshape(len(times), -1).amax(0).numpy()
            contact = torch.maximum((k_table - table.margin).amax(1),
                                    (k_human - human.margin).amax(1)).reshape(len(times), -1).amax(0).numpy()
            beyond_margin, beyond_contact = np.maximum(beyond_margin, margin), np.maximum(beyond_contact, contact)
    return beyond_margin, beyond_contact


def escapes(base: HRIEnv, q0: np.ndarray, t0: int, steps: int, count: int, rng: np.random.Generator) -> dict:
    """Roll out ``count`` constant joint velocities from ``q0`` with the hand's coming frames
    known: how many keep every link out of contact by the learned fields at the covering spheres,
    how many also keep the margins, and the exact audit's closest distance (m) along the one the
    fields rate best (run through the task itself)."""
    limits = base.action_space.high.astype(np.float64)
    u = rng.uniform(-1.0, 1.0, (count, len(limits))) * limits
    u[: count // 3] = np.sign(u[: count // 3]) * limits
    offsets = np.arange(1, steps + 1)
    configs = base.scene_snapshot()["configs"]
    frames = np.minimum(t0 + offsets, len(configs) - 1)
    beyond_margin, beyond_contact = worst_rows(base, q0, u, offsets, configs[frames])
    best = int(np.argmin(beyond_contact))
    place(base, q0, t0)
    exact = min(base.step(u[best])[-1]["exact_distance"] for _ in range(steps))
    return {"contact_free": int((beyond_contact < 0).sum()), "margin_keeping": int((beyond_margin < 0).sum()),
            "best_field_clearance_m": float(-beyond_contact[best]), "best_exact_closest_m": float(exact)}


def plot(results: dict, title: str, path: Path) -> None:
    """Closest exact distance per start, sorted, for each labelled result (label -> counts)."""
    plt = _common.pyplot()
    fig, ax = plt.subplots(figsize=(6, 3.5))
    for name, out in results.items():
        ax.plot(1e3 * np.sort(out["closest_m"]), label=f"{name}: {out['contacts']} contacts")
    ax.axhline(0.0, color="k", lw=0.8)
    ax.set_xlabel("pinch starts, sorted")
    ax.set_ylabel("closest exact distance (mm)")
    ax.set_title(title, fontsize=10)
    ax.legend(fontsize=8)
    fig.tight_layout()
    save_png(fig, path, dpi=120)


def add_start_arguments(parser: argparse.ArgumentParser) -> None:
    """The options that pick the episode and search its pinch starts (also :mod:`benchmarks.hri_shield`'s)."""
    parser.add_argument("--seed", type=int, default=0, help="the training run's seed (default 0)")
    parser.add_argument("--episode", type=int, default=367, help="the episode of that run (default 367)")
    parser.add_argument("--t0", type=int, default=120, help="first frame: the hand at its top (default 120)")
    parser.add_argument("--t1", type=int, default=165, help="frame by which the hand is down (default 165)")
    parser.add_argument("--samples", type=int, default=60_000, help="random configurations searched")
    parser.add_argument("--starts", type=int, default=60, help="most pinch starts kept")


def pinch_starts(args: argparse.Namespace) -> tuple[HRIEnv, np.ndarray]:
    """The episode's environment and its pinch starts ``(K, 7)`` for :func:`add_start_arguments`'
    options; :class:`RedsdfError` for frames out of range or when none is found."""
    if not 0 <= args.t0 < args.t1 < 200:
        raise RedsdfError(f"need 0 <= --t0 < --t1 < 200 frames, got {args.t0} and {args.t1}")
    base = episode(args.seed, args.episode).unwrapped
    starts = find_starts(base, args.t0, args.t1, args.samples, args.starts, np.random.default_rng(0))
    if len(starts) == 0:
        raise RedsdfError("no pinch start found: raise --samples, or pick frames where a hand comes down")
    return base, starts


def printed(doc: dict) -> str:
    """``doc`` as printed: every variant without its per-start closest distances (those stay in the file)."""
    variants = {name: {k: v for k, v in r.items() if k != "closest_m"} for name, r in doc["variants"].items()}
    return json.dumps({**doc, "variants": variants}, indent=2)


def main(argv: list[str] | None = None) -> int:
    parser = _common.parser(__doc__, "hri_pinch", threads=1)
    add_start_arguments(parser)
    parser.add_argument("--escapes", type=int, default=300,
                        help="constant velocities tried per touched start (0: none)")
    args = parser.parse_args(argv)
    json_path, png_path = _common.output_paths(args.output)
    _common.pin_threads(args.threads)
    started = time.perf_counter()
    base, starts = pinch_starts(args)
    steps = args.t1 - args.t0 + 10
    results = {}
    for name, (env_kwargs, overrides) in VARIANTS.items():
        print(f"hri_pinch: {name}", file=sys.stderr)
        results[name] = run_variant(args.seed, args.episode, starts, args.t0, steps, env_kwargs, overrides)
    touched = sorted({e["start"] for e in results["defaults"]["contact_events"]})
    ways_out = {} if args.escapes == 0 else {
        str(i): escapes(base, starts[i], args.t0, steps, args.escapes, np.random.default_rng(i))
        for i in tqdm(touched, desc="escapes from the touched starts", unit="start")}
    doc = {"task": "hri", "seed": args.seed, "episode": args.episode,
           "frames": [args.t0, args.t1], "samples": args.samples, "starts": len(starts), "steps_per_start": steps,
           "agent_action": "0 (the safety terms alone)", "variants": results,
           "escapes_from_defaults_contacts": ways_out, "escapes_tried": args.escapes,
           "wall_s": time.perf_counter() - started}
    plot(results, "arm held still under ATACOM as the hand comes down", png_path)
    print(printed(_common.write_json(json_path, doc, echo=False)))
    return 0


if __name__ == "__main__":
    _common.run(main)
