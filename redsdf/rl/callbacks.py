"""The Stable-Baselines3 callback that logs every training episode's return and safety record.

Imports Stable-Baselines3 at module level: import it only where an agent is trained.
"""

from __future__ import annotations

import sys
from collections import deque
from dataclasses import dataclass, field

from stable_baselines3.common.callbacks import BaseCallback
from tqdm import tqdm

#: per-episode columns of :attr:`EpisodeLogger.curves`
CURVE_KEYS = ("return", "length", "success", "contacts", "margin_violations", "env_steps")
#: steps before (and with) a contact kept in its event's ``trace``
TRACE_STEPS = 20


@dataclass
class _Running:
    """One environment's unfinished episode: return, length, contact and violation steps, the step
    (of the episode) where ATACOM's safety terms last exceeded the limits, and the trace."""

    ret: float = 0.0
    length: int = 0
    contacts: int = 0
    violations: int = 0
    last_bounds_violation: int | None = None
    trace: deque = field(default_factory=lambda: deque(maxlen=TRACE_STEPS))


class EpisodeLogger(BaseCallback):
    """Per episode (of any of the training environments): return, length, success, exact contacts and margin
    violations.

    ``contacts`` and ``margin_violations`` count the steps whose info has ``contact`` /
    ``margin_violation`` set (the task's exact-geometry audit; a contact ends the episode, so it
    is 0 or 1); ``success`` is the last step's ``info["success"]``; ``env_steps`` the training
    steps done when the episode ended (SB3's ``num_timesteps``: environment steps of all
    environments). With ``n_envs > 1`` each environment has its own running episode; the curves
    hold every finished episode in the order they ended (by environment index within a step).
    :attr:`contacts` / :attr:`margin_violations` count every step of every environment, the
    unfinished last episodes included. :attr:`contact_events` describes each contact:
    the training step, the episode, the exact distance (m, ≤ 0) and the touching pair from the
    audit, and, under ATACOM, how many steps earlier ATACOM last reported that its safety terms
    alone exceeded the control limits (``None``: never in this episode), and ``trace``: the
    episode's last :data:`TRACE_STEPS` steps up to the contact, each ``[exact distance (m),
    closest obstacle, ATACOM's largest violation k + μ, safety terms over the limits]`` (the
    ATACOM entries ``None`` without ATACOM); :attr:`over_limit_steps` counts the steps where
    the safety terms exceeded the limits, :attr:`shield_steps` those where a backup shield sent
    its backup (``info["shield_backup"]``). A tqdm bar over env steps goes to stderr.

    Args:
        total_steps: training steps of the run (the bar's length).
        desc: the bar's label.
        progress: show the bar.
    """

    def __init__(self, total_steps: int, desc: str, progress: bool = True):
        super().__init__()
        self.curves: dict[str, list] = {key: [] for key in CURVE_KEYS}
        self.contacts = self.margin_violations = self.over_limit_steps = self.shield_steps = 0
        self.contact_events: list[dict] = []
        self._running: list[_Running] = []
        self._bar_args = {"total": total_steps, "desc": desc, "unit": "step", "file": sys.stderr,
                          "disable": not progress, "dynamic_ncols": True}
        self._bar: tqdm | None = None

    def _on_training_start(self) -> None:
        self._bar = tqdm(**self._bar_args)

    def _on_step(self) -> bool:
        dones = self.locals["dones"]
        self._running += [_Running() for _ in range(len(dones) - len(self._running))]
        for i, (info, done, reward) in enumerate(zip(self.locals["infos"], dones, self.locals["rewards"])):
            run = self._running[i]
            contact, violation = bool(info.get("contact", False)), bool(info.get("margin_violation", False))
            self.contacts += contact
            self.margin_violations += violation
            run.ret += float(reward)
            run.length += 1
            run.contacts += contact
            run.violations += violation
            pair = info.get("closest_pair")
            run.trace.append([float(info.get("exact_distance", float("nan"))), None if pair is None else pair[1],
                              info.get("atacom_max_violation"), info.get("atacom_bounds_violated")])
            if info.get("atacom_bounds_violated", False):
                run.last_bounds_violation = run.length
                self.over_limit_steps += 1
            self.shield_steps += bool(info.get("shield_backup", False))
            if contact:
                self.contact_events.append(self._contact_event(info, run))
            if done:
                for key, value in zip(CURVE_KEYS, (run.ret, run.length, bool(info.get("success", False)),
                                                   run.contacts, run.violations, self.num_timesteps)):
                    self.curves[key].append(value)
                self._running[i] = _Running()
                self._bar.set_postfix(episodes=len(self.curves["return"]), contacts=self.contacts, refresh=False)
        self._bar.update(len(dones))
        return True

    def _contact_event(self, info: dict, run: _Running) -> dict:
        pair = info.get("closest_pair")
        since = None if run.last_bounds_violation is None else run.length - run.last_bounds_violation
        return {"env_step": self.num_timesteps, "episode": len(self.curves["return"]),
                "exact_distance": float(info.get("exact_distance", 0.0)), "pair": None if pair is None else list(pair),
                "steps_since_atacom_bounds_violated": since, "trace": list(run.trace)}

    def close(self) -> None:
        """Close the progress bar (if training started)."""
        if self._bar is not None:
            self._bar.close()
