"""Learning-curve plot of a safe-RL run: return, success, margin violations and contacts against episodes."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from redsdf._atomic import save_png

#: (curve key, y label, cumulative)
PANELS = (("return", "episode return", False), ("success", "success rate", False),
          ("margin_violations", "margin-violation steps per episode", False),
          ("contacts", "cumulative exact contacts", True))


def _smooth(y: np.ndarray, window: int) -> np.ndarray:
    """Trailing moving average over ``window`` episodes (shorter at the start)."""
    csum = np.cumsum(np.insert(y, 0, 0.0))
    idx = np.arange(1, len(y) + 1)
    start = np.maximum(0, idx - window)
    return (csum[idx] - csum[start]) / (idx - start)


def plot_learning_curves(doc: dict, path: str | Path) -> None:
    """Four panels against the episode index: per seed the curves of ``doc["runs"]`` (the first
    ``n`` episodes every seed has), their mean ± std over seeds, smoothed by a trailing moving
    average of ``max(1, n // 20)`` episodes (the contact count is cumulative, not smoothed). PNG."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    runs = [run for run in doc["runs"] if run["episodes"]]
    n = min((run["episodes"] for run in runs), default=0)
    window = max(1, n // 20)
    fig, axes = plt.subplots(1, len(PANELS), figsize=(4.2 * len(PANELS), 3.6), constrained_layout=True)
    episodes = np.arange(1, n + 1)
    for ax, (key, label, cumulative) in zip(axes, PANELS):
        if n:
            curves = np.array([np.asarray(run["curves"][key][:n], dtype=float) for run in runs])
            curves = np.cumsum(curves, axis=1) if cumulative else np.array([_smooth(c, window) for c in curves])
            mean, std = curves.mean(0), curves.std(0)
            ax.plot(episodes, mean, lw=1.5)
            ax.fill_between(episodes, mean - std, mean + std, alpha=0.2)
        else:
            ax.text(0.5, 0.5, "no finished episode", ha="center", va="center", transform=ax.transAxes)
        if key == "success":
            ax.set_ylim(-0.05, 1.05)
        ax.set_xlabel("episode")
        ax.set_ylabel(label)
    title = (f"{doc['task']} / {doc['algo']}{' (--quick)' if doc['quick'] else ''}"
             f"{' (interrupted)' if doc['interrupted'] else ''}: mean ± std over {len(runs)} seed(s), "
             f"moving average of {window} episode(s)")
    fig.suptitle(title, fontsize=10)
    save_png(fig, path)
