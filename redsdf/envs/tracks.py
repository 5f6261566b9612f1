"""A moving obstacle's precomputed track (one entry per step), read at the current step: one environment or N."""

from __future__ import annotations

import numpy as np


def track_at(track: np.ndarray, time) -> np.ndarray:
    """``track`` ``(T, ...)`` at step ``time`` (int), or tracks ``(N, T, ...)`` at steps ``time`` ``(N,)``;
    past the end, the last entry (the obstacle stays where its track ends)."""
    if np.ndim(time) == 0:
        return track[min(int(time), len(track) - 1)]
    return track[np.arange(len(track)), np.minimum(time, track.shape[1] - 1)]


def track_rate(track: np.ndarray, time, dt: float) -> np.ndarray:
    """The rate of ``track`` over the step from ``time`` (``(entry at time + 1 - entry at time) / dt``),
    shapes as :func:`track_at`; 0 past the end."""
    return (track_at(track, np.add(time, 1)) - track_at(track, time)) / dt
