"""Learned safety critics (torch only): what ATACOM's known constraints cannot see.

* Long-term safety (D-ATACOM, seed 001): the feasibility value ``V_F(s) = E[Σ γᵗ max(k(s_t), 0)]``
  as a Gaussian per constraint row (:class:`FeasibilityCritic`, trained on
  :func:`feasibility_targets`), kept below a threshold at a risk level by
  :class:`CVaRConstraint` (:func:`gaussian_cvar`), a constraint like any other for ATACOM.
* Safe probability (SPF, DSPF, seed 001): ``ψ(s, a)``, the chance of staying safe, as a point
  value (:class:`SafeProbabilityCritic`) or a Beta (:class:`BetaSafeProbabilityCritic`) whose
  knowledge uncertainty (:func:`beta_knowledge_uncertainty`) enters the safe upper knowledge
  bound (:func:`sukb`).

Critics are torch modules with their own training step; the agents own the replay data.
"""

from redsdf.critics.constraint import AdaptiveThreshold, CVaRConstraint, discounted_cost_to_go
from redsdf.critics.feasibility import FeasibilityBatch, FeasibilityCritic, FeasibilityNetwork
from redsdf.critics.risk import cvar_factor, gaussian_cvar
from redsdf.critics.safe_probability import (
    BetaSafeProbabilityCritic,
    SafeProbabilityCritic,
    SafeProbabilityNetwork,
    SafetyBatch,
    beta_knowledge_uncertainty,
    safe_probability_from_k,
    safe_probability_targets,
    sukb,
)
from redsdf.critics.targets import feasibility_targets

__all__ = ["AdaptiveThreshold", "BetaSafeProbabilityCritic", "CVaRConstraint", "FeasibilityBatch",
           "FeasibilityCritic", "FeasibilityNetwork", "SafeProbabilityCritic", "SafeProbabilityNetwork", "SafetyBatch",
           "beta_knowledge_uncertainty", "cvar_factor", "discounted_cost_to_go", "feasibility_targets",
           "gaussian_cvar", "safe_probability_from_k", "safe_probability_targets", "sukb"]
