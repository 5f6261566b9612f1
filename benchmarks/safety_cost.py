"""What ATACOM and HRI's shield cost against a SAC training step, on every task in the same run.

:mod:`redsdf.rl.safety_cost` times, per task, the bare environment step, ATACOM's compiled
control, the backup shield (HRI) and one SB3 SAC gradient step (``train(gradient_steps=1,
batch_size=256)``, buffer filled); a SAC training step is their sum (means), and the safety
share is ``(ATACOM + shield) / training step``. The same as ``redsdf bench safety-cost``.

    python -m benchmarks.safety_cost                       # 300 steps per task, 1 thread, about 5 minutes
    python -m benchmarks.safety_cost --tasks hri --steps 1000

Prints one JSON document and writes ``benchmarks/results/safety_cost.{json,png}`` (or ``--output``).
"""

from __future__ import annotations

from benchmarks import _common
from redsdf.envs import TASKS
from redsdf.rl.safety_cost import run_safety_cost, summary_table


def main(argv: list[str] | None = None) -> int:
    parser = _common.parser(__doc__, "safety_cost", threads=1)
    parser.add_argument("--tasks", default=",".join(TASKS), help=f"comma-separated, of {', '.join(TASKS)}")
    parser.add_argument("--steps", type=int, default=300, help="timed steps per task (default 300)")
    parser.add_argument("--hold", type=int, default=10, help="steps each random action is held (default 10)")
    parser.add_argument("--sac-steps", type=int, default=50, help="timed SAC gradient steps per task (default 50)")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    json_path, _ = _common.output_paths(args.output)
    tasks = _common.names(args.tasks, TASKS, "--tasks")
    _common.pin_threads(args.threads)
    doc = run_safety_cost(tasks, args.steps, args.hold, args.seed, args.sac_steps, args.threads, json_path)
    print(summary_table(doc), end="")
    return 0


if __name__ == "__main__":
    _common.run(main)
