"""The benchmark's tasks: names, and the environment with the fields it uses.

``fields="builtin"`` gives the arm tasks their pretrained learned fields (``builtin:table``,
``builtin:shelf``, ``builtin:human``, the tasks' defaults); ``fields="analytic"`` the exact box
unions of the table and shelf and the human's conservative bounding spheres
(:mod:`redsdf.envs.analytic`), for runs without pretrained files. Navigation has no learned
field (planes and a disc), nor has air hockey (planes). :mod:`redsdf.envs` is imported on first use.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym

from redsdf.errors import RedsdfError

#: the keys of :data:`redsdf.envs.TASKS`, here so that the command line needs no environment import
TASK_NAMES = ("navigation", "table", "shelf", "hri", "airhockey")
FIELD_MODES = ("builtin", "analytic")
#: the constructor arguments of each task's fields
FIELD_ARGS = {"navigation": (), "table": ("table_field",), "shelf": ("shelf_field",),
              "hri": ("table_field", "human_field"), "airhockey": ()}


def check_task(task: str) -> str:
    """``task`` if it is a benchmark task, else a one-line :class:`RedsdfError`."""
    if task not in TASK_NAMES:
        raise RedsdfError(f"unknown task '{task}': choose from {', '.join(TASK_NAMES)}")
    return task


def field_kwargs(task: str, fields: str) -> tuple[dict[str, Any], dict[str, str]]:
    """The task's field arguments for ``fields`` (``"builtin"`` or ``"analytic"``) and a description of each.

    Returns ``(kwargs for the task's constructor, {argument: what it is})``.
    """
    if fields not in FIELD_MODES:
        raise RedsdfError(f"unknown fields '{fields}': choose from {', '.join(FIELD_MODES)}")
    names = FIELD_ARGS[check_task(task)]
    if fields == "builtin":
        return {}, {name: f"builtin:{name.removesuffix('_field')} (pretrained)" for name in names}
    from redsdf.envs.analytic import LinkSpheres, shelf_boxes, table_boxes
    from redsdf.kinematics import load_robot

    analytic = {"table_field": (table_boxes, "analytic: exact box union of builtin:table"),
                "shelf_field": (shelf_boxes, "analytic: exact box union of builtin:shelf"),
                "human_field": (lambda: LinkSpheres(load_robot("human")),
                                "analytic: bounding spheres of the human's links")}
    return ({name: analytic[name][0]() for name in names}, {name: analytic[name][1] for name in names})


def make_task(task: str, env_kwargs: dict[str, Any], max_episode_steps: int | None = None,
              num_envs: int | None = None) -> gym.Env | gym.vector.VectorEnv:
    """``gymnasium.make`` of the task with ``env_kwargs`` (``num_envs`` given: ``gymnasium.make_vec``, the
    native vector task of N environments); a missing pretrained field names ``fields='analytic'``."""
    from redsdf.envs import TASKS

    steps = {} if max_episode_steps is None else {"max_episode_steps": max_episode_steps}
    gym_id = TASKS[check_task(task)][0]
    try:
        if num_envs is not None:
            return gym.make_vec(gym_id, num_envs=num_envs, **steps, **env_kwargs)
        return gym.make(gym_id, **steps, **env_kwargs)
    except RedsdfError as err:
        if "pretrained field" not in str(err):
            raise
        raise RedsdfError(f"{err}; or run with fields='analytic'", params=("fields",)) from None
