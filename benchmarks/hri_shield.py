"""A backup shield over ATACOM on HRI's pinch starts: does anticipating the hand get the arm out?

ATACOM reacts to the constraints one step at a time, and in HRI's pinch (an arm link at the
table's margin under a descending hand; :mod:`benchmarks.hri_pinch`) no control that meets both
rows' barrier conditions is left once the room is short. This benchmark runs the library's
:class:`~redsdf.wrappers.BackupShield` (``atacom_settings("hri")``'s,
with this benchmark's options) from the same starts as ``hri_pinch``, so its contacts compare
with that benchmark's rows:

1. Each step ATACOM proposes its control (the agent's action 0, the safety terms alone).
2. The human's configuration is predicted ``--horizon`` seconds ahead at constant joint
   velocity, estimated causally from the last two frames (``(z_t - z_{t-1}) / dt``, what a
   tracker gives; ATACOM's own drift term uses the coming step's), clipped to the joint limits.
3. The proposal, held constant, is rolled out against that prediction (every ``--stride``
   frames), and checked by the learned human field (``--trigger table-and-human``: and the
   table's) at the arm's covering spheres (screened beyond ``--cutoff``). If every row stays
   outside its margin, it is sent.
4. Otherwise ``--candidates`` constant joint velocities within the speed limits (a third at the
   limits' corners, a third near the proposal), the proposal, half of it, the previous backup
   and standing still are rolled out the same way against the table's and human's rows. With
   ``--choice safest`` the one whose worst row over the horizon is smallest is sent instead;
   with ``--choice nearest`` the one nearest the proposal among those that stay outside every
   margin (the safest if none does). With ``--reuse`` (the default), while the proposal keeps
   calling for a backup, the previous backup is sent again if, checked against the newest
   prediction, it keeps every margin and has lost none of its room.

Counted as in ``hri_pinch`` (exact contacts and their pairs, steps below the margin, the
closest exact distance per start), plus the steps where the backup replaced ATACOM's control
(and those where it was the previous step's, reused) and the time a step's control (ATACOM's
step, the check and any plan) took.

    python -m benchmarks.hri_shield --pinch benchmarks/results/hri_pinch.json   # about 5 minutes, 1 thread
    python -m benchmarks.hri_shield --seed 7 --episode 130 --t0 115 --t1 155 \\
        --pinch benchmarks/results/hri_pinch_seed7.json --output benchmarks/results/hri_shield_seed7.json

Prints one JSON document (without the per-start distances) and writes
``benchmarks/results/hri_shield.{json,png}`` (or ``--output``).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from benchmarks import _common
from benchmarks.hri_pinch import add_start_arguments, episode, pinch_starts, place, plot, tally
from redsdf.envs import atacom_settings
from redsdf.errors import RedsdfError
from redsdf.wrappers import ATACOMWrapper, BackupShield


def run_shield(seed: int, index: int, starts: np.ndarray, t0: int, steps: int, shield: BackupShield) -> dict:
    """Hold still under ATACOM with the backup shield from every start (see the module docstring)."""
    env = ATACOMWrapper(episode(seed, index), shield=shield, **atacom_settings("hri", shield=False))
    base = env.unwrapped
    hold = np.zeros(env.action_space.shape)
    configs = base.scene_snapshot()["configs"]
    out = {"contacts": 0, "contact_events": [], "margin_violations": 0, "backup_steps": 0, "reused_steps": 0,
           "closest_m": [], "plan_ms": []}
    for number, q in enumerate(tqdm(starts, desc="shielded starts", unit="start")):
        place(base, q, t0)
        shield.reset(observed=configs[max(t0 - 1, 0)])  # the tracker has seen the frame before
        closest = np.inf
        for step in range(steps):
            started = time.perf_counter()
            u = env.action(hold)
            out["plan_ms"].append(1e3 * (time.perf_counter() - started))
            out["backup_steps"] += env.diagnostics["shield_backup"]
            out["reused_steps"] += env.diagnostics["shield_reused"]
            info = base.step(u)[-1]
            closest = min(closest, info["exact_distance"])
            if tally(out, info, number, step):
                break
        out["closest_m"].append(float(closest))
    return out


def pinch_defaults(path: Path, args: argparse.Namespace) -> dict:
    """ATACOM's defaults variant from the ``hri_pinch`` JSON at ``path``, which must be for the
    same episode, frames and start search as ``args``."""
    try:
        doc = json.loads(path.read_text())
        ran = (doc["seed"], doc["episode"], doc["frames"], doc["samples"])
        defaults = doc["variants"]["defaults"]
    except (OSError, ValueError, KeyError, TypeError) as err:
        raise RedsdfError(f"--pinch {path}: not a readable hri_pinch JSON ({err}); "
                          "run python -m benchmarks.hri_pinch for that episode first") from err
    wanted = (args.seed, args.episode, [args.t0, args.t1], args.samples)
    if ran != wanted:
        raise RedsdfError(f"--pinch {path} is for seed, episode, frames, samples {ran}, not {wanted}: "
                          "pass the matching file")
    return defaults


def main(argv: list[str] | None = None) -> int:
    parser = _common.parser(__doc__, "hri_shield", threads=1)
    add_start_arguments(parser)
    parser.add_argument("--horizon", type=float, default=0.6, help="seconds predicted ahead (default 0.6)")
    parser.add_argument("--stride", type=int, default=2, help="frames between checked times (default 2)")
    parser.add_argument("--candidates", type=int, default=32, help="backup velocities sampled per plan (default 32)")
    parser.add_argument("--trigger", choices=("human", "table-and-human"), default="human",
                        help="the rows whose predicted entry calls for a backup (default human, as "
                             "atacom_settings('hri', shield=True))")
    parser.add_argument("--choice", choices=BackupShield.CHOICES, default="safest",
                        help="which backup is sent (default safest, as atacom_settings('hri', shield=True))")
    parser.add_argument("--reuse", action=argparse.BooleanOptionalAction, default=True,
                        help="send the previous backup again while it keeps its room (default on, as "
                             "atacom_settings('hri')'s shield)")
    parser.add_argument("--cutoff", type=float, default=0.2,
                        help="screening distance (m) of the fields over the horizon (default 0.2)")
    parser.add_argument("--pinch", default=None,
                        help="hri_pinch's JSON for the same episode, to plot its defaults beside (optional)")
    args = parser.parse_args(argv)
    json_path, png_path = _common.output_paths(args.output)
    _common.pin_threads(args.threads)
    started = time.perf_counter()
    trigger = {"human": ("human",), "table-and-human": ("table", "human")}[args.trigger]
    backup = BackupShield(watch=("table", "human"), trigger=trigger, horizon=args.horizon, stride=args.stride,
                          candidates=args.candidates, cutoff=args.cutoff, choice=args.choice, reuse=args.reuse)
    pinch = None if args.pinch is None else pinch_defaults(Path(args.pinch), args)
    _, starts = pinch_starts(args)
    steps = args.t1 - args.t0 + 10
    shield = run_shield(args.seed, args.episode, starts, args.t0, steps, backup)
    plan_ms = np.asarray(shield.pop("plan_ms"))
    doc = {"task": "hri", "seed": args.seed, "episode": args.episode,
           "frames": [args.t0, args.t1], "samples": args.samples, "starts": len(starts), "steps_per_start": steps,
           "agent_action": "0 (the safety terms alone)", "horizon_s": args.horizon, "stride_frames": args.stride,
           "candidates": args.candidates, "cutoff_m": args.cutoff,
           "predictor": "constant joint velocity of the last two frames", "shield_settings": repr(backup),
           "shield": shield, "plan_ms": {"median": float(np.median(plan_ms)), "p95": float(np.percentile(plan_ms, 95)),
                                         "max": float(plan_ms.max())},
           "wall_s": time.perf_counter() - started}
    curves = {} if pinch is None else {"ATACOM alone (hri_pinch's defaults)": pinch}
    plot(curves | {"ATACOM with the backup shield": shield}, "agent action 0 as the hand comes down", png_path)
    doc = _common.write_json(json_path, doc, echo=False)
    print(json.dumps({**doc, "shield": {k: v for k, v in shield.items() if k != "closest_m"}}, indent=2))
    return 0


if __name__ == "__main__":
    _common.run(main)
