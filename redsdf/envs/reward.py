"""The reaching reward every task shares, on one environment or a batch of them."""

from __future__ import annotations

import numpy as np


def reach_reward(task, previous: np.ndarray, distance: np.ndarray,
                 contact: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Reward and success of a step (arrays of one shape: scalars for one environment, ``(N,)`` for N).

    ``task.progress_gain`` times the decrease of the distance to the target (``previous -
    distance``, m), ``+task.success_bonus`` on success (within ``task.success_radius`` without
    a contact), ``-task.collision_penalty`` on an exact contact.
    """
    distance, contact = np.asarray(distance), np.asarray(contact, dtype=bool)
    success = (distance < task.success_radius) & np.logical_not(contact)
    reward = (task.progress_gain * (previous - distance) + task.success_bonus * success
              - task.collision_penalty * contact)
    return reward, success
