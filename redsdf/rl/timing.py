"""A wrapper that times its inner environment's ``step`` with ``time.perf_counter``.

Stacked twice, around the raw task and around the safety layer, the difference of the two is
the safety layer's own cost per step (its action computation)::

    inner = StepTimer(raw_env); outer = StepTimer(ATACOMWrapper(inner, ...))
    layer_ms = outer.mean_ms() - inner.mean_ms()
"""

from __future__ import annotations

import time

import gymnasium as gym


class StepTimer(gym.Wrapper):
    """Accumulate the wall time (s) and the number of calls of ``env.step``; ``clear()`` starts over."""

    def __init__(self, env: gym.Env):
        super().__init__(env)
        self.clear()

    def clear(self) -> None:
        """Forget the steps timed so far."""
        self.seconds, self.steps = 0.0, 0

    def step(self, action):
        start = time.perf_counter()
        result = self.env.step(action)
        self.seconds += time.perf_counter() - start
        self.steps += 1
        return result

    def mean_ms(self) -> float | None:
        """Mean ms per timed step (``None`` before the first)."""
        return 1e3 * self.seconds / self.steps if self.steps else None
