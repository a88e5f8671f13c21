"""The perturbed Real-World-RL task suite as gymnasium IDs (namespace ``UDUC``).

Registration mechanism (gymnasium 1.x has no entry-point plugins):

* :func:`register_envs` (called by ``import sb3_uduc``) registers the four base IDs, every value of the
  paper's test grid (Table 1, ``np.linspace(lo, hi, 20)`` per parameter, one parameter at a time, for both
  humanoid range conventions) and the design's example ``UDUC/WalkerStand-thigh0.4-v0``. So plain
  ``gymnasium.make`` works on all of them.
* Any other value or combination (``UDUC/WalkerWalk-thigh0.3-friction1.2-v0``) is registered on demand by
  :func:`ensure_registered`; :func:`make_env` (used by every project entry point: SACWithModel, the eval
  sweep, the CLIs) calls it before ``gymnasium.make``, and :func:`install_gymnasium_hook` (called by
  :func:`register_envs`) makes plain ``gymnasium.make`` / ``make_vec`` / ``spec`` call it too, so an invalid
  ``UDUC/`` ID gets the suite's own error instead of gymnasium's guess at another registered value.
* Keyword arguments work on every ID: ``gymnasium.make("UDUC/WalkerStand-v0", thigh_length=0.4)``.
* Domain randomization (new parameters at every reset): ``make_env("UDUC/WalkerStand-v0",
  randomize={"thigh_length": (0.15, 0.4)})`` returns a :class:`~sb3_uduc.envs.randomized.RandomizedEnv`
  (see :mod:`sb3_uduc.envs.randomized`).

Registering is cheap (no MuJoCo): dm_control is imported only when an env is built.

Headless rendering: dm_control picks its OpenGL backend once, when it is first imported, and by default
tries GLFW first, which on a machine without a display warns ``GLFWError: X11: The DISPLAY environment
variable is missing`` and then cannot render. So before :mod:`sb3_uduc.envs.dmc` imports dm_control,
:func:`select_render_backend` sets ``MUJOCO_GL`` on a Linux machine without ``DISPLAY``/``WAYLAND_DISPLAY``
when the user has not set it: ``egl`` if an EGL display can be initialised, else ``osmesa`` if libOSMesa
is installed, else ``disabled`` (envs work, ``render()`` raises a clear
:class:`~sb3_uduc.envs.dmc.RenderError`). A ``MUJOCO_GL`` set by the user is never changed.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

import gymnasium
import numpy as np

from sb3_uduc.envs.randomized.randomized_env import RandomizedEnv
from sb3_uduc.envs.registration import (
    EXAMPLE_IDS,
    GYMNASIUM_LOOKUPS,
    ensure_registered,
    install_gymnasium_hook,
    make_base_env,
    register_envs,
)
from sb3_uduc.envs.render_backend import select_render_backend
from sb3_uduc.envs.specs.env_ids import (
    all_grid_ids,
    canonical_value,
    format_env_id,
    format_value,
    is_uduc_id,
    parse_env_id,
)
from sb3_uduc.envs.specs.errors import EnvSpecError, EnvSpecTypeError, OutOfTestRangeWarning
from sb3_uduc.envs.specs.reg_coef import DEFAULT_REG_COEF, default_reg_coef
from sb3_uduc.envs.specs.task_spec import (
    DEFAULT_RANGE_CONVENTION,
    GRID_SIZE,
    NAMESPACE,
    RANGE_CONVENTIONS,
    VERSION,
    ParamSpec,
    TaskSpec,
)
from sb3_uduc.envs.specs.tasks import TASK_ALIASES, TASKS, get_task

__all__ = [
    "DEFAULT_RANGE_CONVENTION",
    "DEFAULT_REG_COEF",
    "EXAMPLE_IDS",
    "GRID_SIZE",
    "GYMNASIUM_LOOKUPS",
    "NAMESPACE",
    "RANGE_CONVENTIONS",
    "TASKS",
    "TASK_ALIASES",
    "VERSION",
    "EnvSpecError",
    "EnvSpecTypeError",
    "OutOfTestRangeWarning",
    "ParamSpec",
    "RandomizedEnv",
    "TaskSpec",
    "all_grid_ids",
    "canonical_value",
    "default_reg_coef",
    "ensure_registered",
    "format_env_id",
    "format_value",
    "get_task",
    "install_gymnasium_hook",
    "is_uduc_id",
    "make_env",
    "parse_env_id",
    "register_envs",
    "select_render_backend",
    "termination_fn",
]


def make_env(env_id: str, *, randomize: Mapping[str, Any] | None = None, **kwargs: Any) -> gymnasium.Env:
    """Build an env from any suite ID (registering it on demand) or any other gymnasium ID.

    :param env_id: a suite ID (``"UDUC/HumanoidWalk-head0.15-v0"``), task name/alias (``"walker_walk"``)
        or any registered gymnasium ID (``"Pendulum-v1"``, passed straight to ``gymnasium.make``)
    :param randomize: domain randomization: parameter name -> ``(lo, hi)`` or ``(lo, hi, "log")``, redrawn
        at every reset; returns a :class:`~sb3_uduc.envs.randomized.RandomizedEnv` around the suite ID
        (``resolution=``/``cache=`` are its own keywords, the rest go to the base env). ``None``: no
        randomization (the plain ``gymnasium.make`` path)
    :param kwargs: forwarded to ``gymnasium.make`` (e.g. ``render_mode="rgb_array"``, ``thigh_length=0.4``).
        Parameter values must be real numbers (``int``/``float``, not ``str`` or ``bool``), and a parameter
        the ID already fixes may only be repeated with the same value
    :return: the env
    :raises EnvSpecError: (a ``ValueError``) for an unknown or malformed suite ID, a name close to a suite
        task or alias (``"walker_stnd"``: the message suggests ``'walker_stand'``), a bad parameter name or
        value, or a keyword that contradicts the ID
    """
    if randomize is not None:
        return RandomizedEnv(env_id, randomize, **kwargs)
    return make_base_env(env_id, **kwargs)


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


def __getattr__(name: str) -> Any:
    if name == "RENDER_BACKEND_NOTE":  # set by select_render_backend after this package is imported
        from sb3_uduc.envs import render_backend

        return render_backend.RENDER_BACKEND_NOTE
    raise AttributeError(f"module 'sb3_uduc.envs' has no attribute {name!r}")
