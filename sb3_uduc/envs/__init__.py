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

import difflib
import functools
import importlib
import os
import sys
from collections.abc import Callable, Mapping
from typing import Any

import gymnasium
import numpy as np

from sb3_uduc.envs.randomized.randomized_env import RandomizedEnv
from sb3_uduc.envs.specs.env_ids import (
    all_grid_ids,
    canonical_value,
    format_env_id,
    format_value,
    is_uduc_id,
    parse_env_id,
)
from sb3_uduc.envs.specs.errors import EnvSpecError, EnvSpecTypeError, OutOfTestRangeWarning, did_you_mean
from sb3_uduc.envs.specs.task_spec import (
    DEFAULT_RANGE_CONVENTION,
    GRID_SIZE,
    NAMESPACE,
    RANGE_CONVENTIONS,
    VERSION,
    ParamSpec,
    TaskSpec,
)
from sb3_uduc.envs.specs.tasks import TASK_ALIASES, TASKS, get_task, suggest_tasks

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
    "EnvSpecTypeError",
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
    "install_gymnasium_hook",
    "is_uduc_id",
    "make_env",
    "parse_env_id",
    "register_envs",
    "select_render_backend",
    "termination_fn",
]

#: Extra IDs registered on import besides the base IDs and the test grid (the design's example).
EXAMPLE_IDS: tuple[str, ...] = (f"{NAMESPACE}/WalkerStand-thigh0.4-{VERSION}",)


def _register(env_id: str, spec: TaskSpec, params: dict[str, float]) -> None:
    if env_id in gymnasium.registry:
        return
    kwargs: dict[str, Any] = dict(params)
    if params:
        # The env compares its keyword parameters with these: gymnasium.make(id, thigh_length=0.3) on an ID
        # that says thigh0.4 overwrites the keyword above but not this copy, and is refused.
        kwargs["id_params"] = dict(params)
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
    """Register the base IDs, the paper's whole test grid and :data:`EXAMPLE_IDS`, and install
    :func:`install_gymnasium_hook` for every other suite ID (idempotent; no MuJoCo)."""
    for spec in TASKS.values():
        _register(spec.base_id, spec, {})
    for env_id in (*all_grid_ids(include_rwrl=True), *EXAMPLE_IDS):
        spec, params = parse_env_id(env_id)
        _register(env_id, spec, params)
    install_gymnasium_hook()


#: The gymnasium functions that look a string ID up in the registry, wrapped by :func:`install_gymnasium_hook`:
#: ``_find_spec`` (behind ``make`` and ``make_vec``) and ``spec`` (also re-exported by ``gymnasium`` and
#: ``gymnasium.envs``). Both call ``registry.get(id)`` first and, on a miss, raise ``NameNotFound`` with
#: gymnasium's "Did you mean" guess.
GYMNASIUM_LOOKUPS: tuple[str, ...] = ("_find_spec", "spec")


def _register_on_demand(env_id: object) -> None:
    """Register an unregistered ``UDUC/`` ID (also in gymnasium's ``"module:ID"`` form); raise its error if invalid."""
    if not isinstance(env_id, str):
        return
    name = env_id.rpartition(":")[2]
    if name.startswith(f"{NAMESPACE}/") and name not in gymnasium.registry:
        ensure_registered(name)


def _on_demand(lookup: Callable[..., Any]) -> Callable[..., Any]:
    @functools.wraps(lookup)
    def lookup_with_suite_ids(env_id: Any, *args: Any, **kwargs: Any) -> Any:
        _register_on_demand(env_id)
        return lookup(env_id, *args, **kwargs)

    lookup_with_suite_ids.__sb3_uduc_on_demand__ = True  # type: ignore[attr-defined]
    return lookup_with_suite_ids


def install_gymnasium_hook() -> None:
    """Make plain ``gymnasium.make`` / ``make_vec`` / ``spec`` accept every suite ID that :func:`make_env` accepts.

    gymnasium has no hook for IDs made up on demand, so this wraps its registry lookups
    (:data:`GYMNASIUM_LOOKUPS` in ``gymnasium.envs.registration``, and the ``spec`` re-exported by ``gymnasium``
    and ``gymnasium.envs``): an unregistered ``UDUC/...`` ID is parsed and registered (:func:`ensure_registered`)
    before gymnasium looks it up, so an invalid one raises :class:`EnvSpecError` (e.g. "must be > 0") instead
    of ``NameNotFound`` with a suggestion of another physics value. Other IDs are passed through untouched.
    Idempotent; a lookup gymnasium no longer has is left alone (``tests/test_envs.py`` checks that the pinned
    gymnasium still has them).
    """
    import gymnasium.envs
    import gymnasium.envs.registration as registration

    for name in GYMNASIUM_LOOKUPS:
        original = getattr(registration, name, None)
        if original is None or getattr(original, "__sb3_uduc_on_demand__", False):
            continue
        wrapped = _on_demand(original)
        for module in (registration, gymnasium.envs, gymnasium):
            if getattr(module, name, None) is original:
                setattr(module, name, wrapped)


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
    if is_uduc_id(env_id):
        env_id = ensure_registered(env_id)
    elif isinstance(env_id, str) and env_id not in gymnasium.registry:
        error = _unknown_id_error(env_id)
        if error is not None:
            raise error
    return gymnasium.make(env_id, **kwargs)


def _best_ratio(name: str, candidates: list[str]) -> float:
    """The highest case-insensitive :class:`difflib.SequenceMatcher` ratio of ``name`` to any candidate."""
    matcher = difflib.SequenceMatcher(b=name.lower())
    best = 0.0
    for candidate in candidates:
        matcher.set_seq1(candidate.lower())
        if matcher.real_quick_ratio() > best and matcher.quick_ratio() > best:
            best = max(best, matcher.ratio())
    return best


def _unknown_id_error(env_id: str) -> EnvSpecError | None:
    """The error for an unregistered ID that looks like a mistyped suite name (``"walker_stnd"``), else ``None``.

    A suite name must be at least as close as the closest other gymnasium ID, so that ``"Walker2d-v9"``
    still gets gymnasium's own answer (``Did you mean ...``).
    """
    suggestions = suggest_tasks(env_id)
    if not suggestions:
        return None
    others = [k for k in gymnasium.registry if not k.startswith(f"{NAMESPACE}/")]
    if _best_ratio(env_id, others) > _best_ratio(env_id, suggestions[:1]):
        return None
    valid = ", ".join(f"{t.base_id} (alias '{t.alias}')" for t in TASKS.values())
    return EnvSpecError(
        f"Unknown env ID {env_id!r}{did_you_mean(suggestions)}; suite tasks: {valid} "
        f"(perturbed: '{NAMESPACE}/<Task>[-<param><value>]...-{VERSION}'); any other registered gymnasium ID "
        "works too"
    )


#: Why :func:`select_render_backend` chose its backend (``None``: it did not choose one), for error messages.
RENDER_BACKEND_NOTE: str | None = None


def select_render_backend() -> str | None:
    """Choose dm_control's OpenGL backend on a headless Linux machine before dm_control is first imported.

    Does nothing when ``MUJOCO_GL`` is set (also to ``""``), when dm_control's renderer is already imported,
    when ``DISPLAY`` or ``WAYLAND_DISPLAY`` is set, or on macOS/Windows. Otherwise it sets ``MUJOCO_GL`` (in
    ``os.environ``, so subprocesses inherit it) to the first of ``egl`` (tried by importing dm_control's
    renderer, which initialises an EGL display) and ``osmesa`` (if libOSMesa is installed) that works, else
    to ``disabled``. Called by :mod:`sb3_uduc.envs.dmc` before it imports dm_control, so dm_control never
    tries GLFW (and never prints GLFW's ``DISPLAY`` warning) where there is no display.

    :return: the backend chosen here (``"egl"``, ``"osmesa"`` or ``"disabled"``), or ``None`` when it left
        the choice to the user / dm_control
    """
    global RENDER_BACKEND_NOTE
    if "MUJOCO_GL" in os.environ or "dm_control._render" in sys.modules:
        return None
    if not sys.platform.startswith("linux") or os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"):
        return None
    pyopengl = os.environ.get("PYOPENGL_PLATFORM")
    tried: list[str] = []
    for backend in ("egl", "osmesa"):
        if pyopengl and pyopengl != backend:
            continue  # dm_control refuses a backend that differs from PYOPENGL_PLATFORM
        if backend == "osmesa":
            import ctypes.util

            if ctypes.util.find_library("OSMesa") is None:
                tried.append("osmesa (libOSMesa not installed)")
                continue
        os.environ["MUJOCO_GL"] = backend
        try:
            importlib.import_module("dm_control._render")
        # ImportError("Cannot initialize a headless EGL display."), RuntimeError (bad MUJOCO_EGL_DEVICE_ID), ...
        except Exception as exc:
            tried.append(f"{backend} ({type(exc).__name__}: {exc})")
            sys.modules.pop("dm_control._render", None)
            del os.environ["MUJOCO_GL"]
            if pyopengl is None:
                os.environ.pop("PYOPENGL_PLATFORM", None)
            else:
                os.environ["PYOPENGL_PLATFORM"] = pyopengl
            if "OpenGL" in sys.modules:
                break  # PyOpenGL fixed its platform when it was imported: no second backend in this process
            continue
        RENDER_BACKEND_NOTE = f"no DISPLAY, so sb3_uduc set MUJOCO_GL={backend}"
        return backend
    os.environ["MUJOCO_GL"] = "disabled"
    RENDER_BACKEND_NOTE = (
        "no DISPLAY and no headless OpenGL backend works here (tried: "
        + ("; ".join(tried) if tried else f"none, PYOPENGL_PLATFORM={pyopengl!r}")
        + "), so sb3_uduc set MUJOCO_GL=disabled"
    )
    return "disabled"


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
