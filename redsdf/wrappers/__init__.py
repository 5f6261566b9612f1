"""What speaks gymnasium: safety wrappers over any task that implements :class:`SafeTask`.

* :class:`ATACOMWrapper`: the agent acts in ATACOM's safe action space ``[-1, 1]^U``.
* :class:`BackupShield`: a look-ahead filter on ATACOM's control for moving obstacles (HRI's default).
* :class:`VectorATACOMWrapper`: ATACOM over a vector environment (N at once, one batched call);
  ``ATACOMWrapper(vector_env, ...)`` builds one.
* :class:`FeasibilityLearner`: learns a task's feasibility value online, for D-ATACOM's
  learned constraint (:class:`~redsdf.critics.CVaRConstraint`).
* :class:`SCTWrapper`: the agent acts through a shared control template (:mod:`redsdf.sct`) on a
  tool-twist task (:class:`SCTTask`), with the template's sparse or shaped reward.

Example (a task of :mod:`redsdf.envs`, whose settings :func:`redsdf.envs.atacom_settings` gives)::

    import gymnasium as gym
    from redsdf.envs import atacom_settings
    from redsdf.wrappers import ATACOMWrapper
    env = ATACOMWrapper(gym.make("redsdf/HRI-v0"), **atacom_settings("hri"))  # with HRI's backup shield
"""

from redsdf.wrappers.atacom import ATACOMWrapper
from redsdf.wrappers.feasibility import FeasibilityLearner, FeasibilitySettings
from redsdf.wrappers.sct import SCTTask, SCTWrapper, sct_task
from redsdf.wrappers.shield import BackupShield, ConstantVelocity, ShieldDecision
from redsdf.wrappers.task import SafeTask, safe_task, safe_vector_task
from redsdf.wrappers.vector import VectorATACOMWrapper

__all__ = ["ATACOMWrapper", "BackupShield", "ConstantVelocity", "FeasibilityLearner", "FeasibilitySettings", "SafeTask",
           "SCTTask", "SCTWrapper", "ShieldDecision", "VectorATACOMWrapper", "safe_task", "safe_vector_task",
           "sct_task"]
