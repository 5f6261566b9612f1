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


def plot_calibration(doc: dict, path: str | Path) -> None:
    """SPF / DSPF's reliability diagram: per seed, the mean observed ``1 − γ^τ`` against the mean
    predicted ψ in each bin of ``run["calibration"]`` (marker area ∝ states), with the diagonal. PNG."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(4.6, 4.4), constrained_layout=True)
    ax.plot([0, 1], [0, 1], color="0.6", lw=1, ls="--", label="calibrated")
    for run in doc["runs"]:
        cal = run.get("calibration")
        if not cal:
            continue
        rows = [b for b in cal["bins"] if b["count"]]
        ax.plot([b["mean_predicted"] for b in rows], [b["mean_observed"] for b in rows], marker="o", lw=1,
                label=f"seed {run['seed']}: ECE {cal['ece']:.3f}")
        ax.scatter([b["mean_predicted"] for b in rows], [b["mean_observed"] for b in rows],
                   s=[12 + 200 * b["count"] / cal["states"] for b in rows], alpha=0.3)
    ax.set_xlim(-0.02, 1.02)
    ax.set_ylim(-0.02, 1.02)
    ax.set_xlabel("predicted safe probability ψ(s, a)")
    ax.set_ylabel("observed 1 − γ^τ over rollouts")
    ax.set_title(f"{doc['task']} / {doc['algo']}: calibration of ψ", fontsize=10)
    ax.legend(fontsize=7)
    save_png(fig, path)


def plot_uncertainty(doc: dict, path: str | Path) -> None:
    """DSPF's knowledge uncertainty over the slice of ``run["uncertainty"]`` beside the replay
    buffer's visits of it, one row per seed. PNG."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    runs = [run for run in doc["runs"] if run.get("uncertainty")]
    fig, axes = plt.subplots(len(runs), 2, figsize=(9, 4 * len(runs)), squeeze=False, constrained_layout=True)
    for (ax_u, ax_v), run in zip(axes, runs):
        sl = run["uncertainty"]
        box = [*sl["extent"][0], *sl["extent"][1]]
        image = ax_u.imshow(np.asarray(sl["uncertainty"]), origin="lower", extent=box, cmap="magma")
        fig.colorbar(image, ax=ax_u, label="knowledge uncertainty U (nats)")
        visits = np.asarray(sl["visits"], dtype=float)
        image = ax_v.imshow(np.log10(1.0 + visits), origin="lower", extent=box, cmap="viridis")
        fig.colorbar(image, ax=ax_v, label="log10(1 + replay states per cell)")
        for ax in (ax_u, ax_v):
            ax.set_xlabel(f"observation {sl['axes'][0]} (m)")
            ax.set_ylabel(f"observation {sl['axes'][1]} (m)")
        ax_u.set_title(f"seed {run['seed']}: U of the Beta critic, policy's action", fontsize=9)
        ax_v.set_title(f"visits ({sl['visited_states']} states)", fontsize=9)
    fig.suptitle(f"{doc['task']} / {doc['algo']}: where the critic knows, where the agent has been", fontsize=10)
    save_png(fig, path)


def _groups(doc: dict) -> dict[str, list[dict]]:
    """The runs of an SCT benchmark document by ``setting/algo``, in the document's order."""
    groups: dict[str, list[dict]] = {}
    for run in doc["runs"]:
        groups.setdefault(f"{run['setting']}/{run['algo']}", []).append(run)
    return groups


#: (curve key, y label) of the SCT learning curves; ``mean_force`` only where a task has contact forces
SCT_PANELS = (("success", "success rate"), ("spill", "spill rate"), ("collision", "collision rate"),
              ("mean_force", "mean contact force (N)"))


def plot_sct_curves(doc: dict, path: str | Path) -> None:
    """The paper's Fig. 6 (seed 002): per setting and algorithm the success, spill and collision
    rates (and, where forces occur, the mean contact force) against the episode, mean ± std over
    seeds of a trailing moving average of ``max(1, n // 20)`` episodes (``n``: the episodes every
    run of the group has). PNG."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    groups = _groups(doc)
    forces = any(any(run["curves"]["mean_force"]) for run in doc["runs"])
    panels = [p for p in SCT_PANELS if p[0] != "mean_force" or forces]
    fig, axes = plt.subplots(1, len(panels), figsize=(4.2 * len(panels), 3.6), constrained_layout=True)
    for name, runs in groups.items():
        n = min(run["episodes"] for run in runs)
        if not n:
            continue
        window = max(1, n // 20)
        for ax, (key, _) in zip(axes, panels):
            curves = np.array([_smooth(np.asarray(run["curves"][key][:n], dtype=float), window) for run in runs])
            mean, std = curves.mean(0), curves.std(0)
            ax.plot(np.arange(1, n + 1), mean, lw=1.5, label=name)
            ax.fill_between(np.arange(1, n + 1), mean - std, mean + std, alpha=0.15)
    for ax, (key, label) in zip(axes, panels):
        ax.set_xlabel("episode")
        ax.set_ylabel(label)
        if key != "mean_force":
            ax.set_ylim(-0.05, 1.05)
    axes[0].legend(fontsize=8)
    fig.suptitle(f"{doc['task']}{' (--quick)' if doc['quick'] else ''}: mean ± std over seeds, "
                 f"trailing moving average", fontsize=10)
    save_png(fig, path)


def plot_sct_boxes(doc: dict, path: str | Path) -> None:
    """The paper's Fig. 9 (seed 002): per setting and algorithm, box plots over seeds of the
    episodes until convergence (a run that never converged is drawn at its episode count, with the count of
    converged runs over the box), % spills and % collisions. PNG."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    groups = _groups(doc)
    names = list(groups)
    fig, axes = plt.subplots(1, 3, figsize=(4.6 * 3, 3.8), constrained_layout=True)
    columns = (("episodes_to_converge", "# episodes until convergence"), ("spill_pct", "% spills"),
               ("collision_pct", "% collisions"))
    for ax, (key, label) in zip(axes, columns):
        data = [[(run[key] if run[key] is not None else run["episodes"]) if key == "episodes_to_converge"
                 else (run[key] or 0.0) for run in groups[name]] for name in names]
        ax.boxplot(data)
        ax.set_xticks(range(1, len(names) + 1), names, rotation=30, ha="right", fontsize=8)
        ax.set_ylabel(label)
        if key == "episodes_to_converge":
            for i, name in enumerate(names, start=1):
                done = sum(run[key] is not None for run in groups[name])
                ax.annotate(f"{done}/{len(groups[name])} converged", (i, 0.98), ha="center", va="top", fontsize=7,
                            xycoords=("data", "axes fraction"))
    fig.suptitle(f"{doc['task']}{' (--quick)' if doc['quick'] else ''}: {len(doc['settings']['seeds'])} seed(s) "
                 f"per setting; converged = {doc['settings']['convergence']}", fontsize=10)
    save_png(fig, path)
