"""Make the pretrained fields shipped as ``builtin:NAME`` (redsdf/assets/fields/NAME.pt).

Runs, for each object, the `redsdf generate`, `redsdf train` (10 minutes, then `--resume` to
20) and `redsdf eval --certify` commands recorded in redsdf/assets/fields/README.md (keep the
two in step). Datasets, checkpoints and logs go to build/fields/; only the field files land in
the package, each with its certificate (the measured overestimate, docs/fields.md). 20 minutes
of training per field on one thread (100 in all), 1-7 minutes of labelling and 1-37 minutes of
certification (the human's two configuration sets 37, TIAGo's 66 links 13); `--only` runs of two
fields side by side fit a 2-core machine.

    python -m benchmarks.pretrained                 # all five
    python -m benchmarks.pretrained --only table    # one
    python -m benchmarks.pretrained --dry-run       # print the commands

It writes no result JSON: each field file records its own training metadata.
"""

from __future__ import annotations

import argparse
import shlex
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
BUILD = "build/fields"
ASSETS = "redsdf/assets/fields"

TRAIN = "--seed 0 --threads 1"
#: minutes of training per field: a first run, then ``--resume`` up to the second budget (the
#: learning rate's cosine restarts over the longer budget; docs/experiments.md)
MINUTES = (10, 20)
#: the certificates are measured on held-out points and configurations (eval's seed, not training's 0)
OBJECTS = {
    "table": ("builtin:table", "--mesh builtin:table"),
    "shelf": ("builtin:shelf", "--mesh builtin:shelf"),
    "panda": ("--robot panda_arm --configs 10000", "--robot panda_arm --configs 200"),
    "human": ("--robot human --motion reach --configs 2000", "--robot human --motion reach --configs 100"),
    "tiago": ("--robot tiago --configs 10000", "--robot tiago --configs 100"),
}


def recipe(name: str) -> list[tuple[str, str]]:
    """``[(verb, arguments)]`` of the `redsdf` commands that make ``builtin:NAME``, in order."""
    source, against = OBJECTS[name]
    data, field, run = f"{BUILD}/{name}.h5", f"{ASSETS}/{name}.pt", f"--run-dir {BUILD}/{name}_run"
    first, total = MINUTES
    return [("generate", f"{source} -o {data} --seed 0"),
            ("train", f"{data} -o {field} --max-minutes {first} {TRAIN} {run}"),
            ("train", f"{data} -o {field} --resume --max-minutes {total} {TRAIN} {run}"),
            ("eval", f"{field} {against} --certify")]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.pretrained", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--only", action="append", choices=list(OBJECTS), help="make only this field (repeatable)")
    parser.add_argument("--dry-run", action="store_true", help="print the commands without running them")
    args = parser.parse_args(argv)
    redsdf = str(Path(sys.executable).with_name("redsdf"))
    (ROOT / BUILD).mkdir(parents=True, exist_ok=True)
    for name in args.only or list(OBJECTS):
        for verb, rest in recipe(name):
            command = [redsdf, verb, *shlex.split(rest)]
            print("$ redsdf", verb, rest, flush=True)
            if not args.dry_run and subprocess.run(command, cwd=ROOT).returncode != 0:
                print(f"pretrained: making '{name}' failed at `redsdf {verb}`", file=sys.stderr)
                return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
