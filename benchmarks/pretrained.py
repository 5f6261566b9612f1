"""Make the pretrained fields shipped as ``builtin:NAME`` (redsdf/assets/fields/NAME.pt).

Runs, for each object, the `redsdf generate`, `redsdf train` and `redsdf eval --certify`
commands recorded in redsdf/assets/fields/README.md (keep the two in step). Datasets,
checkpoints and logs go to build/fields/; only the field files land in the package, each with
its certificate (the measured overestimate, docs/fields.md). 10 minutes of training per field
on one thread (40 in all) and 2-8 minutes of certification; `--only` runs of two fields side by
side fit a 2-core machine.

    python -m benchmarks.pretrained                 # all four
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

TRAIN = "--max-minutes 10 --seed 0 --threads 1"
#: object -> (generate, train, eval arguments); run from the repository root. The certificates
#: are measured on held-out points and configurations (eval's seed 12345, training's 0).
COMMANDS = {
    "table": (f"builtin:table -o {BUILD}/table.h5 --seed 0",
              f"{BUILD}/table.h5 -o {ASSETS}/table.pt {TRAIN} --run-dir {BUILD}/table_run",
              f"{ASSETS}/table.pt --mesh builtin:table --certify"),
    "shelf": (f"builtin:shelf -o {BUILD}/shelf.h5 --seed 0",
              f"{BUILD}/shelf.h5 -o {ASSETS}/shelf.pt {TRAIN} --run-dir {BUILD}/shelf_run",
              f"{ASSETS}/shelf.pt --mesh builtin:shelf --certify"),
    "panda": (f"--robot panda_arm --configs 10000 -o {BUILD}/panda.h5 --seed 0",
              f"{BUILD}/panda.h5 -o {ASSETS}/panda.pt {TRAIN} --run-dir {BUILD}/panda_run",
              f"{ASSETS}/panda.pt --robot panda_arm --configs 200 --certify"),
    "human": (f"--robot human --motion reach --configs 2000 -o {BUILD}/human.h5 --seed 0",
              f"{BUILD}/human.h5 -o {ASSETS}/human.pt {TRAIN} --run-dir {BUILD}/human_run",
              f"{ASSETS}/human.pt --robot human --motion reach --configs 100 --certify"),
}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.pretrained", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--only", action="append", choices=list(COMMANDS), help="make only this field (repeatable)")
    parser.add_argument("--dry-run", action="store_true", help="print the commands without running them")
    args = parser.parse_args(argv)
    redsdf = str(Path(sys.executable).with_name("redsdf"))
    (ROOT / BUILD).mkdir(parents=True, exist_ok=True)
    for name in args.only or list(COMMANDS):
        for verb, rest in zip(("generate", "train", "eval"), COMMANDS[name]):
            command = [redsdf, verb, *shlex.split(rest)]
            print("$ redsdf", verb, rest, flush=True)
            if not args.dry_run and subprocess.run(command, cwd=ROOT).returncode != 0:
                print(f"pretrained: making '{name}' failed at `redsdf {verb}`", file=sys.stderr)
                return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
