"""Safe-RL tasks on gymnasium, registered on ``import redsdf.envs``.

``gymnasium.make(ID, **kwargs)`` for ID in ``"redsdf/Navigation-v0"``, ``"redsdf/Table-v0"``,
``"redsdf/Shelf-v0"``, ``"redsdf/HRI-v0"``, ``"redsdf/AirHockey-v0"`` (the safe-RL tasks,
:data:`TASKS`), ``"redsdf/Pour-v0"`` and ``"redsdf/Insert-v0"`` (the shared-control-template
tasks, :data:`SCT_TASKS`);
the kwargs go to the classes below. Wrap any of them with :class:`~redsdf.wrappers.ATACOMWrapper` to act in ATACOM's
safe action space::

    import gymnasium as gym
    from redsdf.envs import atacom_settings
    from redsdf.wrappers import ATACOMWrapper
    env = ATACOMWrapper(gym.make("redsdf/Table-v0"), **atacom_settings("table"))

``gymnasium.make_vec(ID, num_envs=N)`` for Navigation, Table, Shelf and HRI gives their native
vectorized versions (:mod:`redsdf.envs.vector`: one batched step for all N environments, same-step
autoreset); ``ATACOMWrapper`` accepts them too and runs one batched ATACOM call per step.

:func:`atacom_settings` gives the wrapper settings the safety benchmark uses: the tangent speed
of a unit action (1.5 rad/s for Table and HRI, 1.0 for Shelf and AirHockey, 1 m/s for
navigation), an exponential slack with β = 30 per unit of k and λ = 10 / s. On HRI the human's
constraint has its own slack, β = 5 (:data:`HUMAN_SLACK_BETA`), so the arm gives way to an
approaching hand from 10-30 cm out instead of within a few cm of the margin, and HRI's settings
include the :class:`~redsdf.wrappers.BackupShield` (``shield=False`` leaves it out), triggered by
the ``"human"`` constraint, its backups chosen by ``"table"`` and ``"human"``.

The safe-RL tasks: kinematic simulation, explicit Euler, velocity control. Each implements
:class:`~redsdf.wrappers.SafeTask` on ``env.unwrapped``: ``state`` (NumPy (S,)), ``dt``,
``dynamics`` (:class:`~redsdf.constraints.ControlAffine`, its control = the action),
``constraints`` (a named :class:`~redsdf.constraints.ConstraintSet`, ``k < 0`` safe), and
``external_state`` / ``external_velocity`` (NumPy (Z,), ``None`` without a moving obstacle),
``state_bounds`` and ``external_bounds``.

==================  =====================  =======================================  =============================
task (class)        state s / action u     constraints (rows)                       external state z
==================  =====================  =======================================  =============================
Navigation-v0       [x, y, θ] / [v, ω],    ``walls``: 4 plane fields (4) +          disc centre (2,), ż its
(NavigationEnv)     |v| ≤ 1, |ω| ≤ 3;      ``obstacle``: moving disc (1), at the    velocity; m, m/s
                    dt 0.02 s, 500 steps   look-ahead point, margin 0.05 m
Table-v0            q (7) / q̇ (7) rad/s,   ``joints``: limits − 0.05 rad (14) +     none
(TableEnv)          |q̇_i| ≤ 1.5;           ``table``: field at the covering spheres
                    dt 0.02 s, 200 steps   of 10 links (2-14 each), soft-min per
                                           link, margin 0.02 m + the field's
                                           certified overestimate (10)
Shelf-v0            as Table               ``joints`` (14) + ``shelf`` (10)         none
(ShelfEnv)
HRI-v0 (HRIEnv)     as Table, but          ``joints`` (14) + ``table`` (10) +       human configuration (36,),
                    |q̇_i| ≤ URDF limits    ``human``: field d(x, z) (10), margin    rad; ż rad/s (with
                    (2.175-2.61 rad/s)     0.03 m + its certified overestimate      ``look_ahead``: [z, ż] (72,)
                                           (with ``look_ahead``: plus the human's   and its rate [ż, z̈])
                                           closing speed times τ)
AirHockey-v0        q (3) / q̇ (3) rad/s,   ``joints``: limits − 0.05 rad (6) +      none (the puck is in the
(AirHockeyEnv)      |q̇| ≤ (1.57, 1.57,     ``mallet``: 4 plane fields at the        observation only)
                    2.36); dt 0.02 s,      mallet: near wall, centre line, sides
                    200 steps              (4) + ``links``: elbow and wrist inside
                                           the side rims (4), margin 0.02 m
                                           (+ 2 mm for the Euler step)
==================  =====================  =======================================  =============================

The shared-control-template tasks (:data:`SCT_TASKS`) follow another protocol (``dt``,
``tool_pose``, ``tool_force``, ``sct_fields``, a 6-D tool twist action; ``docs/tasks.md``), for
:class:`~redsdf.wrappers.SCTWrapper`:

==================  =====================  =======================================  =============================
task (class)        observation / action   ends (r_T)                               scene
==================  =====================  =======================================  =============================
Pour-v0             thermos tip pose in    both balls in the mug (+200), a contact  iiwa with a thermos, table,
(PourEnv)           the mug tip frame,     of arm or thermos with mug or table      mug; two 4 cm balls leave at
                    Euler xyz, balls left  (−10), a spill (0); ``reward=`` sparse   tilt > 1.75 rad, fly
                    (8) / tool twist (6);  (eq. 8-9) or shaped (eq. 11-13)          ballistically
                    dt 0.1 s, 200 steps
Insert-v0           peg tip position and   the tip 1 cm deep in the hole (+50);     a 10 mm square peg on a
(InsertEnv)         contact force in the   ``reward=`` sparse (eq. 14) or shaped    compliant impedance over a
                    nominal hole frame     (eq. 15); the hole's x-y ±3 mm off,      plate with a 12 mm hole,
                    (6) / tool twist (6),  unknown to the policy                    1.5 mm chamfer
                    |v_i| ≤ 0.02 m/s;
                    dt 0.1 s, 200 steps
==================  =====================  =======================================  =============================

Observations (float32 Box, unbounded):

* Navigation: ``[x, y, cos θ, sin θ, goal (2), disc centre (2), disc velocity (2)]`` (10).
* Table / Shelf: ``[q (7), tool centre point (3), target (3)]`` (13), world frame, m.
* HRI: Table's 13, then the human's pelvis, head, left hand, right hand positions (12) and the
  hands' velocities over the coming step (6): 31.
* AirHockey: ``[q (3), q̇ (3), puck position (2), puck velocity (2)]`` (10), table frame, m.

Collision geometry of the arm: spheres covering each link's collision mesh, sticking out of it by
at most 2 cm (:mod:`redsdf.kinematics.spheres`); a row keeps every sphere of its link ``radius +
margin`` from the obstacle, so it holds for the whole link, not only at sampled points (the
arm tasks' ``spheres=None`` falls back to 16 surface points per link, which leave 3-10 cm gaps).

Rewards: ``10 ×`` the decrease of the distance to the target (m) per step; ``+10`` and the end
on success (within 5 cm; 15 cm for navigation); ``−10`` and the end on an exact contact. On
AirHockey the target is the puck until the mallet hits it, then the far goal (for the puck), and
success is a goal (:mod:`redsdf.envs.airhockey`: the puck model, the episode's ends).

Info keys of ``reset`` and ``step``: ``exact_distance`` (m, the exact minimum distance between
the robot and the obstacles' true geometry, 0 at contact; :mod:`redsdf.envs.audit`),
``contact``, ``margin_violation`` (exact distance below the task's declared margin),
``closest_pair`` (robot part, obstacle part), ``distance_to_target``; ``step`` adds
``success``, and for the arms ``joint_limit_hit`` (the joint stops clipped q).

Fields: each arm task takes its objects' fields as a :class:`~redsdf.fields.DistanceField`,
a field file, or ``"builtin:NAME"`` (default: the shipped pretrained fields, see
``redsdf/assets/fields/README.md``); a file for another object raises :class:`RedsdfError`.
:mod:`redsdf.envs.analytic` has exact box unions of the table and shelf and a conservative
bounding-sphere field of the human.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym

from redsdf.constraints import Slack
from redsdf.envs.airhockey import AirHockeyEnv
from redsdf.envs.hri import HRIEnv
from redsdf.envs.insert import InsertEnv
from redsdf.envs.navigation import NavigationEnv
from redsdf.envs.pour import PourEnv
from redsdf.envs.shelf import ShelfEnv
from redsdf.envs.table import TableEnv
from redsdf.errors import RedsdfError
from redsdf.wrappers import BackupShield

#: task name -> (gymnasium id, class, episode length in steps)
TASKS = {
    "navigation": ("redsdf/Navigation-v0", NavigationEnv, 500),
    "table": ("redsdf/Table-v0", TableEnv, 200),
    "shelf": ("redsdf/Shelf-v0", ShelfEnv, 200),
    "hri": ("redsdf/HRI-v0", HRIEnv, 200),
    "airhockey": ("redsdf/AirHockey-v0", AirHockeyEnv, 200),
}

#: the tasks of the shared-control-template protocol (seed 002; :class:`~redsdf.wrappers.SCTTask`, not
#: SafeTasks, so not in :data:`TASKS`, the ATACOM benchmarks' list): name -> (gymnasium id, class, episode length)
SCT_TASKS = {
    "pour": ("redsdf/Pour-v0", PourEnv, 200),
    "insert": ("redsdf/Insert-v0", InsertEnv, 200),
}

#: gymnasium id -> its native vector class in :mod:`redsdf.envs.vector` (``gym.make_vec`` uses it by default)
VECTOR_ENTRY_POINTS = {"redsdf/Navigation-v0": "NavigationVectorEnv", "redsdf/Table-v0": "TableVectorEnv",
                       "redsdf/Shelf-v0": "ShelfVectorEnv", "redsdf/HRI-v0": "HRIVectorEnv"}

for _id, _cls, _steps in (*TASKS.values(), *SCT_TASKS.values()):
    if _id not in gym.registry:
        _vector = VECTOR_ENTRY_POINTS.get(_id)
        gym.register(id=_id, entry_point=f"{_cls.__module__}:{_cls.__name__}", max_episode_steps=_steps,
                     vector_entry_point=None if _vector is None else f"redsdf.envs.vector:{_vector}")


#: β (1/m) of the exponential slack on HRI's human rows (the other rows: 30)
HUMAN_SLACK_BETA = 5.0

#: the settings :func:`atacom_settings` lets a caller replace
ATACOM_OVERRIDES = ("action_scale", "human_slack_beta", "shield", "shield_choice", "shield_reuse",
                    "shield_observation")


def atacom_settings(task: str, compile: bool = False, action_scale: float | None = None,
                    human_slack_beta: float | None = None, shield: bool | None = None,
                    shield_choice: str | None = None, shield_reuse: bool | None = None,
                    shield_observation: bool | None = None) -> dict[str, Any]:
    """Keyword arguments of :class:`~redsdf.wrappers.ATACOMWrapper` for ``task`` (a key of :data:`TASKS`).

    ``compile=True`` runs each ATACOM step through ``torch.compile`` (see
    :class:`~redsdf.constraints.ATACOM`): the same controls up to float rounding, 2.3-2.7x
    faster per step after a first step that compiles (up to 45 s on 2 CPU cores); the shield's
    screen is compiled too (about a minute more).
    ``action_scale`` (rad/s or m/s of a unit action) and, on HRI only, ``human_slack_beta``
    (1/m) replace the task's defaults. On HRI the settings include a backup shield
    (:class:`~redsdf.wrappers.BackupShield`) unless ``shield=False``: it checks each control
    against the human's coming motion (constant velocity, 0.6 s) on the ``"human"`` constraint,
    and where it would enter its margin replaces it by a backup that keeps clear of the human
    and the table; ``shield_choice`` replaces its ``choice`` of backup ("nearest" or "safest"),
    ``shield_reuse=False`` makes it plan anew at every backup step (``reuse``), and
    ``shield_observation=True`` appends its last intervention (1.0: the backup was sent) to the
    agent's observation (:class:`~redsdf.wrappers.ATACOMWrapper`).
    It is the default because it is the only HRI configuration without contacts or margin
    violations in training so far (docs/experiments.md). Tasks without a human have no shield
    (``shield=False`` is accepted there and changes nothing).

    Raises:
        RedsdfError: ``human_slack_beta``, ``shield=True`` or another ``shield_*`` setting for a
            task without a human, a value that is not positive or not a bool, or a ``shield_*``
            setting with ``shield=False``.
    """
    for name, value in (("shield", shield), ("shield_reuse", shield_reuse), ("shield_observation", shield_observation)):
        if value is not None and not isinstance(value, bool):
            raise RedsdfError(f"{name} must be True or False, got {value!r}")
    for name, value in (("action_scale", action_scale), ("human_slack_beta", human_slack_beta)):
        if value is not None and not (isinstance(value, (int, float)) and value > 0):
            raise RedsdfError(f"{name} must be a positive number, got {value!r}")
    for name, value in (("human_slack_beta", human_slack_beta), ("shield", shield or None),
                        ("shield_choice", shield_choice), ("shield_reuse", shield_reuse),
                        ("shield_observation", shield_observation or None)):
        if value is not None and task != "hri":
            raise RedsdfError(f"{name} applies to the hri task only (it concerns the human), "
                              f"not {task!r}; drop it")
    for name, value in (("shield_choice", shield_choice), ("shield_reuse", shield_reuse),
                        ("shield_observation", shield_observation or None)):
        if value is not None and shield is False:
            raise RedsdfError(f"{name} {value!r} needs the shield: drop shield=False")
    default_scale = {"navigation": 1.0, "shelf": 1.0, "airhockey": 1.0}.get(task, 1.5)
    scale = default_scale if action_scale is None else float(action_scale)
    slack: Slack | dict[str, Slack] = Slack("exp", beta=30.0)
    if task == "hri":
        beta = HUMAN_SLACK_BETA if human_slack_beta is None else float(human_slack_beta)
        slack = {"joints": slack, "table": slack, "human": Slack("exp", beta=beta)}
    settings = {"action_scale": scale, "slack": slack, "contraction": 10.0, "compile": compile}
    if task == "hri" and shield is not False:
        options = {k: v for k, v in (("choice", shield_choice), ("reuse", shield_reuse)) if v is not None}
        settings["shield"] = BackupShield(watch=("table", "human"), trigger=("human",), compile=compile, **options)
        if shield_observation:
            settings["shield_observation"] = True
    return settings


__all__ = ["ATACOM_OVERRIDES", "HUMAN_SLACK_BETA", "SCT_TASKS", "TASKS", "VECTOR_ENTRY_POINTS", "atacom_settings",
           "AirHockeyEnv", "HRIEnv", "InsertEnv", "NavigationEnv", "PourEnv", "ShelfEnv", "TableEnv"]
