"""Where a result came from: the record every benchmark writes under its JSON's ``"provenance"`` key.

A published number is only as good as the knowledge of what produced it, so every result file
names the code (commit and whether the work tree had uncommitted changes), the exact command
line, the versions of the libraries that ran it, the torch thread count and the machine's core
count (CPU timings depend on both), the platform and the time it was written.

    from redsdf.provenance import provenance, write_result_json
    write_result_json("out/kinematics.json", report)   # report gains report["provenance"]
"""

from __future__ import annotations

import datetime
import importlib.metadata
import json
import math
import os
import platform
import shlex
import subprocess
import sys
from pathlib import Path
from typing import Any

from redsdf._atomic import atomic_path

UNKNOWN = "unknown"
FIELDS = ("commit", "dirty", "command", "versions", "torch_threads", "cpu_count", "platform", "utc")
# distributions recorded whenever their module was imported by the run (besides the core ones)
OPTIONAL_PACKAGES = {"gymnasium": "gymnasium", "stable_baselines3": "stable-baselines3"}
CORE_PACKAGES = ("redsdf", "torch", "numpy")


def _git(*args: str) -> str | None:
    """Output of ``git ARGS`` run in the folder of this package's source, or None outside a clone."""
    try:
        done = subprocess.run(["git", *args], cwd=Path(__file__).resolve().parent, capture_output=True,
                              text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None
    return done.stdout.strip() if done.returncode == 0 else None


def git_state() -> tuple[str, bool | str]:
    """``(commit, dirty)`` of the clone the library is imported from; ``("unknown", "unknown")`` outside one.

    ``dirty`` is True when tracked files differ from the commit (untracked files are ignored:
    result files written by the run itself must not mark it dirty).
    """
    commit = _git("rev-parse", "HEAD")
    if not commit:
        return UNKNOWN, UNKNOWN
    status = _git("status", "--porcelain", "--untracked-files=no")
    return commit, UNKNOWN if status is None else bool(status)


def _version(distribution: str) -> str:
    try:
        return importlib.metadata.version(distribution)
    except importlib.metadata.PackageNotFoundError:
        return UNKNOWN


def library_versions() -> dict[str, str]:
    """Versions of python, redsdf, torch and numpy, and of gymnasium / stable-baselines3 if the run imported them."""
    versions = {"python": platform.python_version()}
    versions.update({name: _version(name) for name in CORE_PACKAGES})
    versions.update({dist: _version(dist) for module, dist in OPTIONAL_PACKAGES.items() if module in sys.modules})
    return versions


def code_state() -> tuple[str, bool | str]:
    """``(commit, dirty)`` of the code this process runs: the clone's state when it first asked
    (a benchmark asks as it starts, :func:`redsdf.provenance.started`), so that commits made while
    a long run goes on are not credited to it."""
    global _CODE_STATE
    if _CODE_STATE is None:
        _CODE_STATE = git_state()
    return _CODE_STATE


def started() -> None:
    """Record the clone's state now, as the code this run executes (call it before the run's work)."""
    code_state()


_CODE_STATE: tuple[str, bool | str] | None = None


def provenance(argv: list[str] | None = None) -> dict[str, Any]:
    """The provenance record of the running process.

    ``argv`` defaults to ``sys.argv``; the command is that list quoted for a POSIX shell, with
    ``python -m`` restored for a module run (``sys.argv[0]`` is then the module's file). The commit
    and dirty flag are those of :func:`code_state`.
    """
    import torch

    if argv is None:
        argv = list(sys.argv)
        main = sys.modules.get("__main__")
        spec = getattr(main, "__spec__", None)
        if spec is not None and spec.name and argv:
            argv = [Path(sys.executable).name, "-m", spec.name.removesuffix(".__main__"), *argv[1:]]
    commit, dirty = code_state()
    return {
        "commit": commit,
        "dirty": dirty,
        "command": shlex.join(argv),
        "versions": library_versions(),
        "torch_threads": torch.get_num_threads(),
        "cpu_count": os.cpu_count(),
        "platform": platform.platform(),
        "utc": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
    }


def write_result_json(path: str | os.PathLike, doc: dict[str, Any], argv: list[str] | None = None) -> dict[str, Any]:
    """Write ``doc`` to ``path`` atomically as indented JSON, with ``doc["provenance"]`` set (first key).

    Non-finite numbers are written as ``null`` (JSON has no NaN; a reader's parser would choke on
    the token or take it for a number). Returns the document as written. The folder of ``path``
    must exist.
    """
    doc = _finite({"provenance": provenance(argv), **{k: v for k, v in doc.items() if k != "provenance"}})
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(doc, indent=2, allow_nan=False) + "\n")
    return doc


def _finite(value: Any) -> Any:
    """``value`` with every non-finite float in its dicts, lists and tuples replaced by ``None``."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite(v) for v in value]
    return value
