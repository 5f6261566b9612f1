"""Safe RL on every task: SAC, ATACOM-SAC and SafeLayer, every training step audited exactly.

Runs :func:`redsdf.rl.bench.run_safe_rl` (what ``redsdf bench safe-rl`` runs) for each task and
algorithm; each writes ``benchmarks/results/safe_rl_<task>_<algo>.json`` and ``.png``. Prints
one JSON document ``{task: {algo: summary}}`` (mean ± std over seeds; details in the files).

    python benchmarks/safe_rl.py                                    # all tasks x algorithms, 50k steps, 3 seeds
    python benchmarks/safe_rl.py --tasks navigation --algos sac,atacom-sac --steps 20000
    python benchmarks/safe_rl.py --quick --fields analytic          # smoke run of everything
    python benchmarks/safe_rl.py --tasks hri --algos atacom-sac --env-arg human_margin=0.08
    python benchmarks/safe_rl.py --tasks hri --algos atacom-sac --human-slack-beta 2 --action-scale 1.0

Ctrl-C stops the current training, which still writes what it logged (``"interrupted": true``),
and ends the script.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from redsdf.cli import add_atacom_override_options, atacom_overrides
from redsdf.errors import RedsdfError
from redsdf.rl.algorithms import ALGORITHMS, check_algorithm
from redsdf.rl.bench import run_safe_rl
from redsdf.rl.tasks import TASK_NAMES, check_task

RESULTS = Path(__file__).resolve().parent / "results"


def _names(text: str, check) -> list[str]:
    names = [n.strip() for n in text.split(",") if n.strip()]
    for name in names:
        check(name)
    return names


def _env_args(items: list[str]) -> dict:
    """``NAME=VALUE`` task constructor arguments; a value is read as JSON when it parses (numbers,
    booleans), else kept as a string (e.g. a field file)."""
    out = {}
    for item in items:
        name, sep, text = item.partition("=")
        if not sep or not name:
            raise RedsdfError(f"--env-arg takes NAME=VALUE, e.g. --env-arg human_margin=0.08; got {item!r}")
        try:
            out[name] = json.loads(text)
        except json.JSONDecodeError:
            out[name] = text
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tasks", default=",".join(TASK_NAMES), help=f"comma-separated, of {', '.join(TASK_NAMES)}")
    parser.add_argument("--algos", default=",".join(ALGORITHMS), help=f"comma-separated, of {', '.join(ALGORITHMS)}")
    parser.add_argument("--steps", type=int, default=None, help="training steps per seed (default: run_safe_rl's)")
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--first-seed", type=int, default=0, help="seeds FIRST .. FIRST+SEEDS-1 (default 0)")
    parser.add_argument("--quick", action="store_true", help="smoke-run settings")
    parser.add_argument("--fields", default="builtin", help="builtin (pretrained, default) or analytic")
    parser.add_argument("--threads", type=int, default=1, help="torch threads (default 1)")
    parser.add_argument("--compile", action="store_true", help="torch.compile ATACOM-SAC's ATACOM steps")
    parser.add_argument("--env-arg", action="append", default=[], metavar="NAME=VALUE",
                        help="task constructor argument, repeatable (e.g. human_margin=0.08)")
    add_atacom_override_options(parser)
    parser.add_argument("--output-dir", default=str(RESULTS))
    args = parser.parse_args(argv)
    summaries: dict[str, dict] = {}
    try:
        tasks, algos = _names(args.tasks, check_task), _names(args.algos, check_algorithm)
        env_kwargs = _env_args(args.env_arg)
        for task in tasks:
            for algo in algos:
                doc = run_safe_rl(task, algo, args.steps, args.seeds, args.quick, args.threads, args.output_dir,
                                  fields=args.fields, env_kwargs=env_kwargs, compile_atacom=args.compile, first_seed=args.first_seed,
                                  atacom_overrides=atacom_overrides(args))
                summaries.setdefault(task, {})[algo] = {"interrupted": doc["interrupted"], **doc["summary"]}
                if doc["interrupted"]:
                    raise KeyboardInterrupt
    except RedsdfError as err:
        print(f"safe_rl: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(json.dumps(summaries, indent=2))
        print("safe_rl: interrupted", file=sys.stderr)
        return 130
    print(json.dumps(summaries, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
