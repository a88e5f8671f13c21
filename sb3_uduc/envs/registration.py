"""Registration of the suite's gymnasium IDs (the base IDs, the test grid, any other ID on demand) and the
plain ``gymnasium.make`` path of :func:`~sb3_uduc.envs.make_env` (:func:`make_base_env`)."""

from __future__ import annotations

import difflib
import functools
from collections.abc import Callable
from typing import Any

import gymnasium

from sb3_uduc.envs.specs.env_ids import all_grid_ids, is_uduc_id, parse_env_id
from sb3_uduc.envs.specs.errors import EnvSpecError, did_you_mean
from sb3_uduc.envs.specs.task_spec import NAMESPACE, VERSION, TaskSpec
from sb3_uduc.envs.specs.tasks import TASK_ALIASES, TASKS, suggest_tasks

__all__ = [
    "EXAMPLE_IDS",
    "GYMNASIUM_LOOKUPS",
    "ensure_registered",
    "install_gymnasium_hook",
    "make_base_env",
    "register_envs",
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


def make_base_env(env_id: str, **kwargs: Any) -> gymnasium.Env:
    """:func:`~sb3_uduc.envs.make_env` without ``randomize``: a suite ID registered on demand, or any other
    gymnasium ID, built by ``gymnasium.make`` (the errors of :func:`~sb3_uduc.envs.make_env`).

    :param env_id: suite ID, task name/alias or other registered gymnasium ID
    :param kwargs: forwarded to ``gymnasium.make``
    :return: the env
    """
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
