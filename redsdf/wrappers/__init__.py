"""What speaks gymnasium: safety wrappers over any task that implements :class:`SafeTask`.

* :class:`ATACOMWrapper`: the agent acts in ATACOM's safe action space ``[-1, 1]^U``.
* :class:`BackupShield`: a look-ahead filter on ATACOM's control for moving obstacles (HRI's default).
* :class:`FeasibilityLearner`: learns a task's feasibility value online, for D-ATACOM's
  learned constraint (:class:`~redsdf.critics.CVaRConstraint`).

Example (a task of :mod:`redsdf.envs`, whose settings :func:`redsdf.envs.atacom_settings` gives)::

    import gymnasium as gym
    from redsdf.envs import atacom_settings
    from redsdf.wrappers import ATACOMWrapper
    env = ATACOMWrapper(gym.make("redsdf/HRI-v0"), **atacom_settings("hri"))  # with HRI's backup shield
"""

from redsdf.wrappers.atacom import ATACOMWrapper
from redsdf.wrappers.feasibility import FeasibilityLearner, FeasibilitySettings
from redsdf.wrappers.shield import BackupShield, ConstantVelocity, ShieldDecision
from redsdf.wrappers.task import SafeTask, safe_task

__all__ = ["ATACOMWrapper", "BackupShield", "ConstantVelocity", "FeasibilityLearner", "FeasibilitySettings", "SafeTask",
           "ShieldDecision", "safe_task"]
