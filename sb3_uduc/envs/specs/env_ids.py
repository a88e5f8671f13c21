"""The env ID grammar: formatting (:func:`format_env_id`, :func:`format_value`) and parsing
(:func:`parse_env_id`, :func:`is_uduc_id`) of ``UDUC/<Task>[-<short><value>]...-v0`` IDs, and the test grid's IDs."""

from __future__ import annotations

import re
from collections.abc import Mapping

from sb3_uduc.envs.specs.errors import EnvSpecError, close_matches, did_you_mean
from sb3_uduc.envs.specs.task_spec import (
    DEFAULT_RANGE_CONVENTION,
    NAMESPACE,
    RANGE_CONVENTIONS,
    SIGNIFICANT_DIGITS,
    VERSION,
    TaskSpec,
    canonical_value,
    format_value,
)
from sb3_uduc.envs.specs.tasks import TASK_ALIASES, TASKS, get_task, valid_tasks_text

__all__ = [
    "SIGNIFICANT_DIGITS",
    "all_grid_ids",
    "canonical_value",
    "format_env_id",
    "format_value",
    "is_uduc_id",
    "parse_env_id",
]


def format_env_id(task: str | TaskSpec, params: Mapping[str, float] | None = None) -> str:
    """Canonical env ID of a task with perturbed parameters (same function used for registration).

    Parameters are written in the task's canonical order with :func:`format_value`; every given
    parameter is written, even at its nominal value.

    :param task: task name, alias, base ID or :class:`TaskSpec`
    :param params: full or short parameter name -> value (validated: bad names/values raise)
    :return: e.g. ``"UDUC/WalkerWalk-thigh0.3-friction1.2-v0"``
    """
    return get_task(task).format_id(params)


_NUMBER = r"-?(?:\d+(?:\.\d*)?|\.\d+)(?:[eE][-+]?\d+)?"
_ID_RE = re.compile(rf"^(?:{NAMESPACE}/)?(?P<task>[A-Za-z]+)(?P<params>(?:-[a-z_]+{_NUMBER})*)-{VERSION}$")
_PARAM_RE = re.compile(rf"-(?P<short>[a-z_]+)(?P<value>{_NUMBER})")


def is_uduc_id(env_id: str) -> bool:
    """Whether an ID belongs to this suite (namespace ``UDUC/``, or a task name/alias).

    :param env_id: any gymnasium ID or task name (anything else, e.g. an ``EnvSpec``, gives ``False``)
    :return: ``True`` when :func:`parse_env_id` should handle it
    """
    if not isinstance(env_id, str):
        return False
    if env_id.startswith(f"{NAMESPACE}/") or env_id in TASKS or env_id in TASK_ALIASES:
        return True
    match = _ID_RE.match(env_id)  # a suite ID without its namespace, e.g. "WalkerStand-thigh0.4-v0"
    return match is not None and match.group("task") in TASKS


def parse_env_id(env_id: str) -> tuple[TaskSpec, dict[str, float]]:
    """Parse a suite ID into its task and perturbed parameters (validated before any physics is built).

    Also accepts a bare task name or alias (``"WalkerStand"``, ``"walker_stand"``) and IDs without the
    namespace. Values outside the paper's test range warn (:class:`OutOfTestRangeWarning`).

    :param env_id: e.g. ``"UDUC/WalkerWalk-thigh0.3-friction1.2-v0"``
    :return: ``(task spec, {full param name: value})``, params in canonical order (empty for a base ID)
    """
    if not isinstance(env_id, str):
        raise EnvSpecError(f"An env ID must be a string, got {env_id!r}")
    if env_id in TASKS or env_id in TASK_ALIASES:
        return get_task(env_id), {}
    match = _ID_RE.match(env_id)
    if match is None:
        raise EnvSpecError(
            f"Malformed env ID {env_id!r}; expected '{NAMESPACE}/<Task>[-<param><value>]...-{VERSION}', "
            f"e.g. '{NAMESPACE}/WalkerStand-thigh0.4-{VERSION}'; {valid_tasks_text()}"
        )
    task = match.group("task")
    if task not in TASKS:
        matches = close_matches(task, TASKS)
        suggestions = [env_id.replace(task, m, 1) for m in matches]
        raise EnvSpecError(
            f"Unknown task {task!r} in {env_id!r}{did_you_mean(suggestions)}; {valid_tasks_text()}"
        )
    spec = TASKS[task]
    raw: dict[str, float] = {}
    for m in _PARAM_RE.finditer(match.group("params")):
        p = spec.param(m.group("short"))
        if p.short != m.group("short"):
            raise EnvSpecError(
                f"Env IDs use short parameter names: write '{p.short}' instead of {m.group('short')!r} in {env_id!r}"
            )
        if p.name in raw:
            raise EnvSpecError(f"Parameter {p.short!r} appears twice in {env_id!r}")
        raw[p.name] = float(m.group("value"))  # the regex admits only numbers
    return spec, spec.validate_params(raw)


def all_grid_ids(include_rwrl: bool = True) -> list[str]:
    """Every single-parameter ID of the paper's test grid (Table 1), plus the RWRL-convention grid values.

    :param include_rwrl: also include the grid of the ``"rwrl"`` range convention (humanoid friction/damping)
    :return: canonical IDs (no duplicates, stable order)
    """
    ids: dict[str, None] = {}
    conventions = RANGE_CONVENTIONS if include_rwrl else (DEFAULT_RANGE_CONVENTION,)
    for spec in TASKS.values():
        for p in spec.params.values():
            for convention in conventions:
                for v in p.test_grid(convention=convention):
                    ids[format_env_id(spec, {p.name: float(v)})] = None
    return list(ids)
