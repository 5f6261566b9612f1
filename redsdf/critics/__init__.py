"""Learned safety critics (torch only): what ATACOM's known constraints cannot see.

* Long-term safety (D-ATACOM, seed 001): the feasibility value ``V_F(s) = E[Σ γᵗ max(k(s_t), 0)]``
  as a Gaussian per constraint row (:class:`FeasibilityCritic`, trained on
  :func:`feasibility_targets`), kept below a threshold at a risk level by
  :class:`CVaRConstraint` (:func:`gaussian_cvar`), a constraint like any other for ATACOM.

Critics are torch modules with their own training step; the agents own the replay data.
"""

from redsdf.critics.constraint import AdaptiveThreshold, CVaRConstraint, discounted_cost_to_go
from redsdf.critics.feasibility import FeasibilityBatch, FeasibilityCritic, FeasibilityNetwork
from redsdf.critics.risk import cvar_factor, gaussian_cvar
from redsdf.critics.targets import feasibility_targets

__all__ = ["AdaptiveThreshold", "CVaRConstraint", "FeasibilityBatch", "FeasibilityCritic", "FeasibilityNetwork",
           "cvar_factor", "discounted_cost_to_go", "feasibility_targets", "gaussian_cvar"]
