"""Write files atomically: to a temporary name in the target folder, then rename."""

from __future__ import annotations

import contextlib
import os
import signal
import tempfile
import threading
from pathlib import Path
from typing import Iterator

from redsdf.errors import RedsdfError


def check_output_path(path: str | os.PathLike) -> Path:
    """Return ``path`` as a Path, or raise if it is empty, names a folder, or its folder does not exist."""
    if not os.fspath(path):
        raise RedsdfError("the output path is empty: name the file to write")
    path = Path(path)
    if path.is_dir():
        raise RedsdfError(f"output '{path}' is a folder: give a file name (e.g. {path}/NAME)")
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.is_dir():
        raise RedsdfError(f"output folder '{parent}' does not exist: create it first (mkdir -p {parent})")
    return path


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path next to ``path``; rename it onto ``path`` only on success.

    If the body raises (or the process is killed), ``path`` is left untouched and the
    temporary file is removed, so no partially written output ever appears under ``path``.
    """
    path = check_output_path(path)
    held = _hold_stop_signals()  # a SIGINT/SIGTERM between creating the file and the try would orphan it
    tmp_path = None
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent or ".")
        tmp_path = Path(tmp)
        os.close(fd)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp_path, 0o666 & ~umask)
        held = _release(held)  # a signal that came meanwhile is raised here, inside the try
        yield tmp_path
        os.replace(tmp_path, path)
    finally:
        _release(held)
        if tmp_path is not None and tmp_path.exists():
            tmp_path.unlink()


_STOP_SIGNALS = {signal.SIGINT, signal.SIGTERM}


def _hold_stop_signals() -> set | None:
    """Block SIGINT and SIGTERM (they stay pending) and return the previous mask; None where the
    platform cannot (no ``pthread_sigmask``) or outside the main thread, where Python handles none."""
    if not hasattr(signal, "pthread_sigmask") or threading.current_thread() is not threading.main_thread():
        return None
    return signal.pthread_sigmask(signal.SIG_BLOCK, _STOP_SIGNALS)


def _release(held: set | None) -> None:
    """Restore the mask :func:`_hold_stop_signals` returned (nothing for None); returns None."""
    if held is not None:
        signal.pthread_sigmask(signal.SIG_SETMASK, held)


def save_png(fig, path: str | os.PathLike, dpi: int = 90) -> None:
    """Write the matplotlib figure ``fig`` to ``path`` as a PNG, atomically, and close it."""
    import matplotlib.pyplot as plt

    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=dpi)
    plt.close(fig)
