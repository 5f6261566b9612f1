"""What every repository benchmark shares: its command line, thread pinning, plotting and result files.

A benchmark module builds its parser with :func:`parser` (which adds ``--threads`` and
``--output``), calls :func:`pin_threads` before timing anything (oversubscribed threads slow
torch on a small CPU by 10-100x), writes its document with :func:`write_json` (atomically, with
the provenance record) and its figure with ``redsdf._atomic.save_png``, and ends with
``if __name__ == "__main__": run(main)``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from types import ModuleType
from typing import Any, Callable, Sequence

from redsdf._atomic import check_output_path
from redsdf.errors import RedsdfError
from redsdf.provenance import started, write_result_json

RESULTS = Path(__file__).resolve().parent / "results"


def parser(doc: str | None, name: str, threads: int) -> argparse.ArgumentParser:
    """An argument parser titled by the module docstring ``doc``, with the shared options.

    ``--threads`` (torch CPU threads, default ``threads``) and ``--output`` (the result JSON,
    default ``benchmarks/results/NAME.json``; the plot goes beside it as ``.png``).
    """
    p = argparse.ArgumentParser(prog=f"python -m benchmarks.{name}", description=doc,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--threads", type=int, default=threads, help="torch CPU threads (default %(default)s)")
    p.add_argument("--output", default=str(RESULTS / f"{name}.json"),
                   help="result JSON, its folder must exist; the plot goes beside it as .png (default %(default)s)")
    return p


def names(text: str, choices: Sequence[str], option: str) -> list[str]:
    """The comma-separated names in ``text`` (an option's value), each one of ``choices``."""
    picked = [name.strip() for name in text.split(",") if name.strip()]
    if not picked:
        raise RedsdfError(f"{option} is empty: give one or more of {', '.join(choices)}, comma-separated")
    unknown = [name for name in picked if name not in choices]
    if unknown:
        raise RedsdfError(f"unknown {option} value(s) {', '.join(unknown)}: choose from {', '.join(choices)}")
    return picked


def pin_threads(threads: int) -> None:
    """Run torch on ``threads`` CPU threads (recorded in the provenance as ``torch_threads``)."""
    import torch

    if threads < 1:
        raise RedsdfError(f"--threads must be at least 1, got {threads}")
    torch.set_num_threads(threads)


def output_paths(output: str) -> tuple[Path, Path]:
    """``(json, png)``: the result file ``output`` and its plot beside it; raises if their folder is missing."""
    path = check_output_path(output)
    if path.suffix != ".json":
        raise RedsdfError(f"--output must name a .json file, got '{output}'")
    return path, path.with_suffix(".png")


def pyplot() -> ModuleType:
    """``matplotlib.pyplot`` on the non-interactive Agg backend (no display needed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def write_json(path: Path, doc: dict[str, Any], echo: bool = True) -> dict[str, Any]:
    """Write ``doc`` with its provenance to ``path`` atomically; print it to stdout if ``echo``. Returns it."""
    doc = write_result_json(path, doc)
    if echo:
        print(json.dumps(doc, indent=2))
    return doc


def run(main: Callable[[list[str] | None], int]) -> None:
    """Exit with ``main()``'s status; a :class:`RedsdfError` prints one line and exits 2, Ctrl-C exits 130."""
    name = Path(sys.modules[main.__module__].__file__ or "benchmark").stem
    started()
    try:
        code = main(None)
    except RedsdfError as err:
        print(f"{name}: error: {err}", file=sys.stderr)
        code = 2
    except KeyboardInterrupt:
        print(f"{name}: interrupted", file=sys.stderr)
        code = 130
    sys.exit(code)
