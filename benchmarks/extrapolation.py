"""Extrapolation benchmark: ReDSDF against DeepSDF and ECoMaNN, same data, same budget.

The same code as `redsdf bench extrapolation` (redsdf.evaluation.extrapolation): for each
object (builtin meshes table and shelf, robots panda and human), one dataset, every model
trained for --minutes through `redsdf train`'s code path, evaluated in the four shells of
`redsdf eval` (robots: on held-out configurations), timed for value + gradient queries.

    python benchmarks/extrapolation.py [--objects table,shelf,panda,human] [--minutes 1.5] [--quick] [--threads 2]

Prints one JSON document; writes extrapolation.json, .md and .png to benchmarks/results/
(or --output-dir).
"""

from __future__ import annotations

import sys
from pathlib import Path

from redsdf.cli import main

RESULTS = Path(__file__).parent / "results"

if __name__ == "__main__":
    sys.exit(main(["bench", "extrapolation", "--json", "--output-dir", str(RESULTS), *sys.argv[1:]]))
