"""Learn a task's feasibility value online from the transitions that pass through (D-ATACOM).

:class:`FeasibilityLearner` sits between a task and :class:`~redsdf.wrappers.ATACOMWrapper`.
Every step it records the transition ``(x, k, x', done)`` with ``x = [s, z]`` the task's state
and external state and ``k`` one cost row per member of the task's constraint set (the
member's largest row: ``k > 0`` where that constraint is violated), keeps the last
``buffer_size`` of them, and after ``learning_starts`` transitions takes one critic step per
transition (:class:`~redsdf.critics.FeasibilityCritic`). At each episode's end the threshold of
:attr:`FeasibilityLearner.constraint` adapts to the cost budget
(:class:`~redsdf.critics.AdaptiveThreshold`). The agent acts through ATACOM, which keeps
:attr:`FeasibilityLearner.constraint` beside the task's known ones::

    learner = FeasibilityLearner(task_env, FeasibilitySettings())
    env = ATACOMWrapper(learner, extra_constraints={"feasibility": learner.constraint}, ...)

A time-limit truncation is stored as the end of the episode (no value beyond it), which
biases ``V_F`` low only within a few ``1 / (1 − γ)`` steps of the limit.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import gymnasium as gym
import numpy as np
import torch

from redsdf.critics import AdaptiveThreshold, CVaRConstraint, FeasibilityBatch, FeasibilityCritic, FeasibilityNetwork
from redsdf.errors import RedsdfError
from redsdf.wrappers.task import safe_task


@dataclass
class FeasibilitySettings:
    """The learned constraint's settings (costs and thresholds in units of k, m for distance rows)."""

    alpha: float = 0.9  # CVaR level
    gamma: float = 0.99  # discount of the feasibility value
    hidden: tuple[int, ...] = (256, 256)
    lr: float = 3e-4
    tau: float = 0.005  # Polyak rate of the target network
    batch_size: int = 256
    buffer_size: int = 100_000
    learning_starts: int = 1000  # transitions before the first critic step
    threshold: float = 0.05  # initial δ
    budget: float = 0.0  # accepted discounted violation cost
    threshold_rate: float = 0.01
    threshold_warmup: int = 10_000  # transitions before δ adapts

    def __post_init__(self):
        for name in ("batch_size", "buffer_size"):
            if not isinstance(getattr(self, name), int) or getattr(self, name) < 1:
                raise RedsdfError(f"{name} must be a positive integer, got {getattr(self, name)!r}")
        if not isinstance(self.learning_starts, int) or self.learning_starts < 0:
            raise RedsdfError(f"learning_starts must be an integer >= 0, got {self.learning_starts!r}")


class FeasibilityLearner(gym.Wrapper):
    """Train a feasibility critic on the wrapped task's transitions; see the module docstring.

    Args:
        env: a task implementing :class:`~redsdf.wrappers.SafeTask`.
        settings: :class:`FeasibilitySettings`.
        seed: seeds the critic's initialisation and the replay sampling.

    Attributes:
        critic: the :class:`~redsdf.critics.FeasibilityCritic` (one row per task constraint).
        constraint: its :class:`~redsdf.critics.CVaRConstraint` over ``[s, z]``.
        transitions: transitions seen so far.
    """

    def __init__(self, env: gym.Env, settings: FeasibilitySettings | None = None, seed: int = 0):
        super().__init__(env)
        self.task = safe_task(env)
        self.settings = settings or FeasibilitySettings()
        s = self.settings
        z = self.task.external_state
        state_dim, external_dim = len(np.asarray(self.task.state)), 0 if z is None else len(np.asarray(z))
        self.rows = self.task.constraints.names
        with torch.random.fork_rng():
            torch.manual_seed(seed)
            network = FeasibilityNetwork(state_dim + external_dim, len(self.rows), hidden=tuple(s.hidden))
        self.critic = FeasibilityCritic(network, s.gamma, s.lr, s.tau)
        self.constraint = CVaRConstraint(self.critic, s.alpha, s.threshold, external_dim=external_dim)
        self.threshold_rule = AdaptiveThreshold(s.budget, s.threshold_rate, s.threshold_warmup)
        width = state_dim + external_dim
        self._x = np.zeros((s.buffer_size, width), dtype=np.float32)
        self._x_next = np.zeros_like(self._x)
        self._k = np.zeros((s.buffer_size, len(self.rows)), dtype=np.float32)
        self._done = np.zeros(s.buffer_size, dtype=bool)
        self._rng = np.random.default_rng(seed)
        self.transitions = 0
        self.updates = 0
        self._episode: tuple[list, list] = ([], [])
        self._now: tuple[np.ndarray, np.ndarray] | None = None

    def _observe(self) -> tuple[np.ndarray, np.ndarray]:
        """``x = [s, z]`` and the cost rows ``k`` ``(N,)`` (each member's largest row) at the task's present state."""
        s = np.asarray(self.task.state, dtype=np.float64)
        z = self.task.external_state
        x = s if z is None else np.concatenate([s, np.asarray(z, dtype=np.float64)])
        constraints = self.task.constraints
        with torch.no_grad():
            k = constraints.value(torch.as_tensor(s)[None], None if z is None else torch.as_tensor(x[len(s):])[None])
        rows = [float(k[0, constraints.rows(name)].max()) for name in self.rows]
        return x, np.asarray(rows)

    def reset(self, **kwargs):
        out = self.env.reset(**kwargs)
        self._episode = ([], [])
        self._now = self._observe()
        return out

    def step(self, action):
        if self._now is None:
            raise RedsdfError("call reset() before step(): the learner records transitions from the episode's start")
        obs, reward, terminated, truncated, info = self.env.step(action)
        x, k = self._now
        self._now = self._observe()
        done = bool(terminated or truncated)
        self._store(x, k, self._now[0], done)
        self._episode[0].append(x)
        self._episode[1].append(k)
        if self.transitions > self.settings.learning_starts:
            self.critic.update(self.sample_batch())
            self.updates += 1
        if done:
            states, costs = (torch.as_tensor(np.stack(v), dtype=torch.float32) for v in self._episode)
            self.threshold_rule.update(self.constraint, states, costs, self.transitions)
            self._episode = ([], [])
        info = {**info, "feasibility_threshold": float(self.constraint.threshold.max())}
        return obs, reward, terminated, truncated, info

    def _store(self, x: np.ndarray, k: np.ndarray, x_next: np.ndarray, done: bool) -> None:
        i = self.transitions % self.settings.buffer_size
        self._x[i], self._k[i], self._x_next[i], self._done[i] = x, k, x_next, done
        self.transitions += 1

    def sample_batch(self) -> FeasibilityBatch:
        """``batch_size`` transitions drawn uniformly, with replacement, from those stored (at least one)."""
        if not self.transitions:
            raise RedsdfError("no transition stored yet: step the environment before sampling a batch")
        filled = min(self.transitions, self.settings.buffer_size)
        i = self._rng.integers(0, filled, self.settings.batch_size)
        return FeasibilityBatch(torch.as_tensor(self._x[i]), torch.as_tensor(self._k[i]),
                                torch.as_tensor(self._x_next[i]), torch.as_tensor(self._done[i]))

    def describe(self) -> dict:
        """The settings and the cost rows learned (one per task constraint), for a result file."""
        return {**asdict(self.settings), "rows": list(self.rows)}
