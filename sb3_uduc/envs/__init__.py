"""The perturbed Real-World-RL task suite as gymnasium IDs (namespace ``UDUC``).

Registration mechanism (gymnasium 1.x has no entry-point plugins):

* :func:`register_envs` (called by ``import sb3_uduc``) registers the four base IDs, every value of the
  paper's test grid (Table 1, ``np.linspace(lo, hi, 20)`` per parameter, one parameter at a time, for both
  humanoid range conventions) and the design's example ``UDUC/WalkerStand-thigh0.4-v0``. So plain
  ``gymnasium.make`` works on all of them.
* Any other value or combination (``UDUC/WalkerWalk-thigh0.3-friction1.2-v0``) is registered on demand by
  :func:`ensure_registered`; :func:`make_env` (used by every project entry point: SACWithModel, the eval
  sweep, the CLIs) calls it before ``gymnasium.make``.
* Keyword arguments work on every ID: ``gymnasium.make("UDUC/WalkerStand-v0", thigh_length=0.4)``.
* Domain randomization (new parameters at every reset): ``make_env("UDUC/WalkerStand-v0",
  randomize={"thigh_length": (0.15, 0.4)})`` returns a :class:`~sb3_uduc.envs.randomized.RandomizedEnv`
  (see :mod:`sb3_uduc.envs.randomized`).

Registering is cheap (no MuJoCo): dm_control is imported only when an env is built.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

import gymnasium
import numpy as np

from sb3_uduc.envs.randomized import RandomizedEnv
from sb3_uduc.envs.specs import (
    DEFAULT_RANGE_CONVENTION,
    GRID_SIZE,
    NAMESPACE,
    RANGE_CONVENTIONS,
    TASK_ALIASES,
    TASKS,
    VERSION,
    EnvSpecError,
    OutOfTestRangeWarning,
    ParamSpec,
    TaskSpec,
    all_grid_ids,
    canonical_value,
    format_env_id,
    format_value,
    get_task,
    is_uduc_id,
    parse_env_id,
)

__all__ = [
    "DEFAULT_RANGE_CONVENTION",
    "EXAMPLE_IDS",
    "GRID_SIZE",
    "NAMESPACE",
    "RANGE_CONVENTIONS",
    "TASKS",
    "TASK_ALIASES",
    "VERSION",
    "EnvSpecError",
    "OutOfTestRangeWarning",
    "ParamSpec",
    "RandomizedEnv",
    "TaskSpec",
    "all_grid_ids",
    "canonical_value",
    "ensure_registered",
    "format_env_id",
    "format_value",
    "get_task",
    "is_uduc_id",
    "make_env",
    "parse_env_id",
    "register_envs",
    "termination_fn",
]

#: Extra IDs registered on import besides the base IDs and the test grid (the design's example).
EXAMPLE_IDS: tuple[str, ...] = (f"{NAMESPACE}/WalkerStand-thigh0.4-{VERSION}",)


def _register(env_id: str, spec: TaskSpec, params: dict[str, float]) -> None:
    if env_id in gymnasium.registry:
        return
    kwargs: dict[str, Any] = dict(params)
    if spec.domain != "cartpole":
        kwargs = {"task": spec.name, **kwargs}
    gymnasium.register(
        id=env_id,
        entry_point=spec.entry_point,
        max_episode_steps=spec.max_episode_steps,
        kwargs=kwargs,
    )


def ensure_registered(env_id: str) -> str:
    """Register a suite ID on demand (any valid value or combination of parameters) and return it.

    The ID is validated first (unknown task/parameter or a non-physical value raises
    :class:`EnvSpecError`, a ``ValueError``; out-of-test-range values warn). A bare task name or alias
    (``"walker_stand"``) is turned into its base ID.

    :param env_id: e.g. ``"UDUC/WalkerWalk-thigh0.3-friction1.2-v0"``
    :return: the registered gymnasium ID (``env_id`` itself, or the base ID for a task name/alias)
    """
    spec, params = parse_env_id(env_id)
    if env_id in TASKS or env_id in TASK_ALIASES:
        env_id = spec.base_id
    if not env_id.startswith(f"{NAMESPACE}/"):
        env_id = f"{NAMESPACE}/{env_id}"
    _register(env_id, spec, params)
    return env_id


def register_envs() -> None:
    """Register the base IDs, the paper's whole test grid and :data:`EXAMPLE_IDS` (idempotent; no MuJoCo)."""
    for spec in TASKS.values():
        _register(spec.base_id, spec, {})
    for env_id in (*all_grid_ids(include_rwrl=True), *EXAMPLE_IDS):
        spec, params = parse_env_id(env_id)
        _register(env_id, spec, params)


def make_env(env_id: str, *, randomize: Mapping[str, Any] | None = None, **kwargs: Any) -> gymnasium.Env:
    """Build an env from any suite ID (registering it on demand) or any other gymnasium ID.

    :param env_id: a suite ID (``"UDUC/HumanoidWalk-head0.15-v0"``), task name/alias (``"walker_walk"``)
        or any registered gymnasium ID (``"Pendulum-v1"``, passed straight to ``gymnasium.make``)
    :param randomize: domain randomization: parameter name -> ``(lo, hi)`` or ``(lo, hi, "log")``, redrawn
        at every reset; returns a :class:`~sb3_uduc.envs.randomized.RandomizedEnv` around the suite ID
        (``resolution=``/``cache=`` are its own keywords, the rest go to the base env). ``None``: no
        randomization (the plain ``gymnasium.make`` path)
    :param kwargs: forwarded to ``gymnasium.make`` (e.g. ``render_mode="rgb_array"``, ``thigh_length=0.4``)
    :return: the env
    """
    if randomize is not None:
        return RandomizedEnv(env_id, randomize, **kwargs)
    if is_uduc_id(env_id):
        env_id = ensure_registered(env_id)
    return gymnasium.make(env_id, **kwargs)


def _never_terminate(obs: Any) -> np.ndarray:
    return np.zeros(np.shape(obs)[:-1], dtype=bool)


#: Gymnasium IDs outside the suite known never to terminate (no warning from :func:`termination_fn`).
_NON_TERMINATING_GYM_IDS = frozenset({"Pendulum-v1"})


def termination_fn(env_id: str) -> Callable[[Any], np.ndarray]:
    """Vectorized termination function of a task, for model rollouts (ModelEnv).

    Walker and humanoid never terminate (they truncate at 1000 steps); cart-pole delegates to
    :func:`sb3_uduc.envs.cartpole.cartpole_terminated` (upright limits). Other gymnasium IDs get the
    never-terminate function (with a warning unless known to be non-terminating, e.g. Pendulum-v1).

    :param env_id: suite ID, task name/alias or other gymnasium ID
    :return: ``fn(next_obs[..., obs_dim]) -> bool array[...]``
    """
    if is_uduc_id(env_id):
        spec, _ = parse_env_id(env_id)
        if spec.domain == "cartpole":
            from sb3_uduc.envs.cartpole import cartpole_terminated

            return cartpole_terminated  # works on numpy arrays (and torch tensors)
        return _never_terminate
    if env_id not in _NON_TERMINATING_GYM_IDS:
        import warnings

        warnings.warn(
            f"termination_fn: {env_id!r} is not a suite ID; assuming it never terminates",
            UserWarning,
            stacklevel=2,
        )
    return _never_terminate
