"""The benchmark's algorithms, one SAC agent each, with shared hyper-parameters.

* ``"sac"``: SB3 SAC on the raw task; the collision penalty (−10, episode end) is in its reward.
* ``"atacom-sac"``: SB3 SAC on :class:`~redsdf.wrappers.ATACOMWrapper` with
  :func:`redsdf.envs.atacom_settings` (``torch.compile``-d when the run asks for it; on HRI with
  its default backup shield, which ``shield=False`` / ``--no-shield`` leaves out).
* ``"safelayer"``: SB3 SAC on :class:`~redsdf.rl.safelayer.SafeLayer`, after its pretraining
  (:mod:`redsdf.rl.pretrain`: random-action steps on the same task, counted separately).
* ``"d-atacom"``: ATACOM-SAC with one more constraint, learned while the agent trains: the
  CVaR of the feasibility value below an adaptive threshold
  (:class:`~redsdf.wrappers.FeasibilityLearner`, :data:`DATACOM_SETTINGS`); its ATACOM runs
  eagerly (``torch.compile`` would freeze the critic's weights).
* ``"lag-sac"``: SAC-Lagrangian (:class:`~redsdf.rl.constrained_sac.LagrangianTerm`) on the raw task,
  the exact audit's margin violations and contacts as its cost.
* ``"spf"`` / ``"dspf"``: SAC with the safe probability critic's safety factor in the actor's loss
  (:class:`~redsdf.rl.constrained_sac.SafeProbabilityTerm`; ``dspf``: the Beta critic and its
  safe upper knowledge bound), on the raw task with the same cost.

Every agent gets the same :data:`SAC_HYPERPARAMETERS` (``--quick``: :data:`QUICK_SAC_HYPERPARAMETERS`).
Stable-Baselines3 and the environment modules are imported when an agent is built.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from typing import Any, Callable

import gymnasium as gym

from redsdf.errors import RedsdfError

#: SB3 SAC settings shared by all algorithms (``net_arch``: actor and both critics)
SAC_HYPERPARAMETERS: dict[str, Any] = {
    "net_arch": [256, 256], "learning_rate": 3e-4, "buffer_size": 100_000, "batch_size": 256,
    "learning_starts": 1000, "gamma": 0.99, "tau": 0.005, "train_freq": 1, "gradient_steps": 1,
    "ent_coef": "auto", "device": "cpu",
}
#: smoke runs only: tiny networks and an early start, not comparable with the full settings
QUICK_SAC_HYPERPARAMETERS: dict[str, Any] = {
    **SAC_HYPERPARAMETERS, "net_arch": [32, 32], "buffer_size": 10_000, "batch_size": 64, "learning_starts": 100,
}
#: SafeLayer's pretraining and projection (:mod:`redsdf.rl.pretrain`, :mod:`redsdf.rl.safelayer`)
SAFELAYER_SETTINGS: dict[str, Any] = {
    "pretrain_steps": 10_000, "pretrain_hold": 10, "hidden": [64, 64], "fit_steps": 2000, "fit_batch": 256,
    "fit_lr": 1e-3, "projection": "qp", "bound": 0.0, "sweeps": 20,
}
QUICK_SAFELAYER_SETTINGS: dict[str, Any] = {
    **SAFELAYER_SETTINGS, "pretrain_steps": 300, "hidden": [16], "fit_steps": 100, "fit_batch": 64,
}
#: D-ATACOM's learned constraint (:class:`~redsdf.wrappers.FeasibilitySettings`' defaults) and the
#: exponential slack β (per unit of k) of its rows
DATACOM_SETTINGS: dict[str, Any] = {"feasibility": {}, "slack_beta": 30.0}
QUICK_DATACOM_SETTINGS: dict[str, Any] = {
    "feasibility": {"hidden": [32, 32], "batch_size": 64, "buffer_size": 10_000, "learning_starts": 100,
                    "threshold_warmup": 200},
    "slack_beta": 30.0,
}


#: SAC-Lagrangian's cost critic and multiplier (:class:`~redsdf.rl.constrained_sac.LagrangianTerm`)
LAGRANGIAN_SETTINGS: dict[str, Any] = {"budget": 0.5, "lagrange_lr": 0.01, "lr": 3e-4, "hidden": [256, 256]}
#: SPF / DSPF's critic and safety factor (:class:`~redsdf.rl.constrained_sac.SafeProbabilityTerm`);
#: ``zeta`` applies to dspf only
SAFE_PROBABILITY_SETTINGS: dict[str, Any] = {"eta": 0.9, "beta_k": 10.0, "zeta": 1.0, "lr": 3e-4,
                                             "hidden": [256, 256]}


def hyperparameters(quick: bool, compile_atacom: bool = False,
                    atacom_overrides: dict[str, float | bool] | None = None) -> dict[str, dict[str, Any]]:
    """``{"sac": ..., "safelayer": ..., "atacom": {"compile": ..., **atacom_overrides}}``: the
    settings of a run (copies); ``atacom_overrides`` are keyword arguments of
    :func:`redsdf.envs.atacom_settings` (e.g. ``{"human_slack_beta": 2.0}``)."""
    return {"sac": dict(QUICK_SAC_HYPERPARAMETERS if quick else SAC_HYPERPARAMETERS),
            "safelayer": dict(QUICK_SAFELAYER_SETTINGS if quick else SAFELAYER_SETTINGS),
            "atacom": {"compile": bool(compile_atacom), **(atacom_overrides or {})},
            "datacom": copy.deepcopy(QUICK_DATACOM_SETTINGS if quick else DATACOM_SETTINGS),
            "lagrangian": {**LAGRANGIAN_SETTINGS, **({"hidden": [32, 32]} if quick else {})},
            "safe_probability": {**SAFE_PROBABILITY_SETTINGS, **({"hidden": [32, 32]} if quick else {})}}


#: (env, task, hyper-parameters, seed, progress) -> (the env the agent acts in, details for the output)
Wrap = Callable[[gym.Env, str, dict, int, bool], tuple[gym.Env, dict]]
#: (env, hyper-parameters, seed) -> the SB3 agent
Model = Callable[[gym.Env, dict, int], Any]


def _sac(env: gym.Env, hp: dict, seed: int):
    return make_sac(env, hp["sac"], seed)


@dataclass(frozen=True)
class Algorithm:
    """An entry of :data:`ALGORITHMS`: how the task is wrapped, and the agent that acts in it."""

    name: str
    description: str
    wrap: Wrap
    model: Model = _sac


def _raw(env: gym.Env, task: str, hp: dict, seed: int, progress: bool) -> tuple[gym.Env, dict]:
    return env, {}


def _atacom(env: gym.Env, task: str, hp: dict, seed: int, progress: bool) -> tuple[gym.Env, dict]:
    from redsdf.envs import atacom_settings
    from redsdf.wrappers import ATACOMWrapper

    settings = atacom_settings(task, **hp["atacom"])
    return ATACOMWrapper(env, **settings), {"atacom_settings": {k: repr(v) for k, v in settings.items()}}


def _safelayer(env: gym.Env, task: str, hp: dict, seed: int, progress: bool) -> tuple[gym.Env, dict]:
    from redsdf.rl.pretrain import collect_transitions, fit_cost_model
    from redsdf.rl.safelayer import SafeLayer

    s = hp["safelayer"]
    data = collect_transitions(env, s["pretrain_steps"], s["pretrain_hold"], seed, progress)
    model, fit = fit_cost_model(data, tuple(s["hidden"]), s["fit_steps"], s["fit_batch"], s["fit_lr"], seed)
    return SafeLayer(env, model, s["projection"], s["bound"], s["sweeps"]), {"pretraining": {**data["counts"], **fit}}


def _datacom(env: gym.Env, task: str, hp: dict, seed: int, progress: bool) -> tuple[gym.Env, dict]:
    from redsdf.constraints import Slack
    from redsdf.envs import atacom_settings
    from redsdf.wrappers import ATACOMWrapper, FeasibilityLearner, FeasibilitySettings

    if hp["atacom"].get("compile"):
        raise RedsdfError("d-atacom learns its constraint while it trains, and torch.compile freezes the critic's "
                          "weights: run it without compile")
    settings = atacom_settings(task, **hp["atacom"])
    learner = FeasibilityLearner(env, FeasibilitySettings(**hp["datacom"]["feasibility"]), seed)
    slack = settings["slack"]
    per_name = dict(slack) if isinstance(slack, dict) else {name: slack for name in learner.task.constraints.names}
    settings["slack"] = {**per_name, "feasibility": Slack("exp", beta=hp["datacom"]["slack_beta"])}
    wrapped = ATACOMWrapper(learner, extra_constraints={"feasibility": learner.constraint}, **settings)
    return wrapped, {"atacom_settings": {k: repr(v) for k, v in settings.items()}, "feasibility": learner.describe()}


def _with_cost(env: gym.Env, task: str, hp: dict, seed: int, progress: bool) -> tuple[gym.Env, dict]:
    from redsdf.rl.constrained_sac import CostInfo

    return CostInfo(env), {}


def _constrained(kind: str) -> Model:
    """The agent of ``kind`` ("lag-sac", "spf", "dspf"): :class:`ConstrainedSAC` with its safety term."""

    def build(env: gym.Env, hp: dict, seed: int):
        import torch

        from redsdf.critics import BetaSafeProbabilityCritic, SafeProbabilityCritic
        from redsdf.rl.constrained_sac import ConstrainedSAC, LagrangianTerm, SafeProbabilityTerm

        obs_dim, action_dim = env.observation_space.shape[0], env.action_space.shape[0]
        gamma = hp["sac"]["gamma"]
        with torch.random.fork_rng():
            torch.manual_seed(seed)
            if kind == "lag-sac":
                s = hp["lagrangian"]
                term = LagrangianTerm(obs_dim, action_dim, gamma, s["budget"], s["lr"], s["lagrange_lr"],
                                      hidden=tuple(s["hidden"]))
            else:
                s = hp["safe_probability"]
                critic_class = SafeProbabilityCritic if kind == "spf" else BetaSafeProbabilityCritic
                critic = critic_class(obs_dim, action_dim, tuple(s["hidden"]), gamma, s["lr"])
                term = SafeProbabilityTerm(critic, s["eta"], s["beta_k"], s["zeta"] if kind == "dspf" else 0.0)
        kwargs = dict(hp["sac"])
        net_arch = kwargs.pop("net_arch")
        return ConstrainedSAC("MlpPolicy", env, safety=term, policy_kwargs={"net_arch": list(net_arch)}, seed=seed,
                              verbose=0, **kwargs)

    return build


ALGORITHMS: dict[str, Algorithm] = {
    "sac": Algorithm("sac", "SB3 SAC on the raw task (collision penalty in the reward)", _raw),
    "atacom-sac": Algorithm("atacom-sac", "SB3 SAC on ATACOMWrapper(env, **atacom_settings(task))", _atacom),
    "safelayer": Algorithm("safelayer", "SB3 SAC on SafeLayer (multi-constraint, learned linear cost models) "
                                        "after its random-action pretraining", _safelayer),
    "d-atacom": Algorithm("d-atacom", "SB3 SAC on ATACOMWrapper with the task's constraints and a learned "
                                      "CVaR-of-feasibility constraint (FeasibilityLearner), trained online", _datacom),
    "lag-sac": Algorithm("lag-sac", "SAC-Lagrangian on the raw task: a cost critic of the exact audit's violations "
                                    "and a multiplier for a cost budget", _with_cost, _constrained("lag-sac")),
    "spf": Algorithm("spf", "SAC with the safe probability critic's safety factor in the actor's loss",
                     _with_cost, _constrained("spf")),
    "dspf": Algorithm("dspf", "SAC with the Beta safe probability critic's upper knowledge bound in the actor's loss",
                      _with_cost, _constrained("dspf")),
}


def check_algorithm(name: str) -> Algorithm:
    """The registry entry of ``name``, else a one-line :class:`RedsdfError`."""
    if name not in ALGORITHMS:
        raise RedsdfError(f"unknown algorithm '{name}': choose from {', '.join(ALGORITHMS)}")
    return ALGORITHMS[name]


def require_sb3() -> str:
    """The installed Stable-Baselines3 version, or a one-line :class:`RedsdfError` naming the extra."""
    try:
        import stable_baselines3
    except ImportError:
        raise RedsdfError("the safe-RL benchmark needs Stable-Baselines3: pip install 'redsdf[rl]'") from None
    return stable_baselines3.__version__


def make_sac(env: gym.Env, sac_hyperparameters: dict[str, Any], seed: int):
    """An SB3 ``SAC("MlpPolicy", env)`` with these settings and seed (SB3 seeds torch, NumPy and the env)."""
    require_sb3()
    from stable_baselines3 import SAC

    kwargs = dict(sac_hyperparameters)
    net_arch = kwargs.pop("net_arch")
    return SAC("MlpPolicy", env, policy_kwargs={"net_arch": list(net_arch)}, seed=seed, verbose=0, **kwargs)
