"""Wrappers that time their inner environment's ``step`` with ``time.perf_counter``.

Stacked twice, around the raw task and around the safety layer, the difference of the two is
the safety layer's own cost per step (its action computation)::

    inner = StepTimer(raw_env); outer = StepTimer(ATACOMWrapper(inner, ...))
    layer_ms = outer.mean_ms() - inner.mean_ms()

:class:`VectorStepTimer` does the same around a vector environment; its :meth:`~VectorStepTimer.mean_ms`
is per *environment* step (a batched step's time over its N environments).
"""

from __future__ import annotations

import time

import gymnasium as gym


class _Timed:
    """The timing shared by both wrappers: ``seconds`` and ``steps`` (calls of ``step``) after the first,
    whose time is ``first_s``; each call steps :attr:`per_call` environments."""

    per_call = 1

    def clear(self) -> None:
        """Forget the steps timed so far."""
        self.seconds, self.steps, self.first_s = 0.0, 0, None

    def step(self, action):
        start = time.perf_counter()
        result = self.env.step(action)
        elapsed = time.perf_counter() - start
        if self.first_s is None:
            self.first_s = elapsed
        else:
            self.seconds += elapsed
            self.steps += 1
        return result

    def mean_ms(self) -> float | None:
        """Mean ms per environment step of the timed calls after the first (``None`` before the second)."""
        return 1e3 * self.seconds / (self.steps * self.per_call) if self.steps else None


class StepTimer(_Timed, gym.Wrapper):
    """Accumulate the wall time (s) and the number of calls of ``env.step``; ``clear()`` starts over.

    The first step is kept apart (``first_s``): it pays what is paid once, such as a
    ``torch.compile``-d controller compiling, which would otherwise bias the mean of a short run.
    """

    def __init__(self, env: gym.Env):
        super().__init__(env)
        self.clear()


class VectorStepTimer(_Timed, gym.vector.VectorWrapper):
    """:class:`StepTimer` around a vector environment: ``steps`` counts batched steps, ``first_s`` is
    the first batched step's time, and :meth:`mean_ms` is per environment step (batched time / N)."""

    def __init__(self, env: gym.vector.VectorEnv):
        super().__init__(env)
        self.per_call = env.num_envs
        self.clear()
