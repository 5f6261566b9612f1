"""Safe reinforcement learning on the :mod:`redsdf.envs` tasks: SAC, ATACOM-SAC and SafeLayer.

* :mod:`redsdf.rl.safelayer`: the safety layer of Dalal et al. (2018) for several constraints
  (a learned linear cost model per constraint, closed-form or QP action correction).
* :mod:`redsdf.rl.pretrain`: its random-action data collection and the fit of the cost model.
* :mod:`redsdf.rl.algorithms`: the registry ``"sac"``, ``"atacom-sac"``, ``"safelayer"`` and the
  hyper-parameters they share.
* :mod:`redsdf.rl.vector`: :class:`~redsdf.rl.vector.SB3VectorEnv`, SB3's ``VecEnv`` over a native
  vector task (``gym.make_vec``), for agents with ``n_envs = N``.
* :mod:`redsdf.rl.bench`: :func:`~redsdf.rl.bench.run_safe_rl`, the benchmark behind
  ``redsdf bench safe-rl``.

Stable-Baselines3 (the ``rl`` extra: ``pip install 'redsdf[rl]'``) is imported only when an
agent is built, so importing this package stays light.
"""
