"""Batched tasks: environment steps per second with and without ATACOM, for each number of environments.

The native vector task (``gym.make_vec(ID, num_envs=N)``) under ``ATACOMWrapper`` (one batched
ATACOM call per step for all N), against the single task under the single wrapper, same run;
see :mod:`redsdf.evaluation.vector` for what is timed. Also ``redsdf bench vector``.

    python -m benchmarks.vector --task table                       # N = 1, 8, 64, 256; 200 steps; 1 thread
    python -m benchmarks.vector --task navigation --envs 1,64 --steps 100

Prints one JSON document and writes ``benchmarks/results/vector_TASK.{json,png}`` (or ``--output``).
"""

from __future__ import annotations

import json

from benchmarks import _common
from redsdf.errors import RedsdfError
from redsdf.evaluation.vector import VECTOR_TASK_NAMES, parse_envs, run_vector_bench


def main(argv: list[str] | None = None) -> int:
    parser = _common.parser(__doc__, "vector", threads=1)
    parser.set_defaults(output=None)
    parser.add_argument("--task", required=True, help=f"one of {', '.join(VECTOR_TASK_NAMES)}")
    parser.add_argument("--envs", default="1,8,64,256",
                        help="comma-separated numbers of environments (default %(default)s)")
    parser.add_argument("--steps", type=int, default=200, help="timed steps per number of environments (default 200)")
    parser.add_argument("--hold", type=int, default=10, help="steps each random action is held (default 10)")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    output = _common.RESULTS / f"vector_{args.task}.json" if args.output is None else args.output
    json_path, _ = _common.output_paths(str(output))
    if json_path.name != f"vector_{args.task}.json":
        raise RedsdfError(f"--output must be named vector_{args.task}.json (its folder is yours to choose)")
    _common.pin_threads(args.threads)
    doc = run_vector_bench(args.task, parse_envs(args.envs), args.steps, args.threads, json_path.parent,
                           hold=args.hold, seed=args.seed)
    print(json.dumps(doc, indent=2))
    return 0


if __name__ == "__main__":
    _common.run(main)
