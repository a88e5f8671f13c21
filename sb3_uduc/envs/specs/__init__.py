"""Task and parameter specifications of the perturbed Real-World-RL task suite (paper Table 1).

Nothing here imports MuJoCo or dm_control: the specs, the ID grammar and all input validation are
pure Python/numpy, so a bad ID or value fails with one clear :class:`ValueError` before any physics is
built, and ``import sb3_uduc`` stays cheap.

ID grammar (namespace ``UDUC``)::

    UDUC/<Task>[-<short><value>]...-v0      e.g. UDUC/WalkerWalk-thigh0.3-friction1.2-v0

``<short>`` is a parameter's short name (``thigh``, ``torso``, ``damping``, ``friction``, ``head``,
``mass``, ``length``) and ``<value>`` its value in the canonical format of :func:`format_value`
(at most 5 significant digits, positional notation, no trailing zeros). In canonical IDs the
parameters appear in the order of :attr:`TaskSpec.params`.

Modules: :mod:`~sb3_uduc.envs.specs.errors` (the errors and warnings, "did you mean" suggestions),
:mod:`~sb3_uduc.envs.specs.task_spec` (:class:`ParamSpec`, :class:`TaskSpec`, the naming constants),
:mod:`~sb3_uduc.envs.specs.tasks` (the task table :data:`TASKS`, lookup by name) and
:mod:`~sb3_uduc.envs.specs.env_ids` (formatting and parsing of env IDs).
"""

from __future__ import annotations

from sb3_uduc.envs.specs.env_ids import (
    SIGNIFICANT_DIGITS,
    all_grid_ids,
    canonical_value,
    format_env_id,
    format_value,
    is_uduc_id,
    parse_env_id,
)
from sb3_uduc.envs.specs.errors import (
    EnvSpecError,
    EnvSpecTypeError,
    OutOfTestRangeWarning,
    close_matches,
    did_you_mean,
    require_real,
)
from sb3_uduc.envs.specs.task_spec import (
    DEFAULT_RANGE_CONVENTION,
    GRID_SIZE,
    NAMESPACE,
    RANGE_CONVENTIONS,
    VERSION,
    ParamSpec,
    TaskSpec,
)
from sb3_uduc.envs.specs.tasks import TASK_ALIASES, TASKS, get_task, suggest_tasks, suite_names

__all__ = [
    "DEFAULT_RANGE_CONVENTION",
    "GRID_SIZE",
    "NAMESPACE",
    "RANGE_CONVENTIONS",
    "SIGNIFICANT_DIGITS",
    "TASKS",
    "TASK_ALIASES",
    "VERSION",
    "EnvSpecError",
    "EnvSpecTypeError",
    "OutOfTestRangeWarning",
    "ParamSpec",
    "TaskSpec",
    "all_grid_ids",
    "canonical_value",
    "close_matches",
    "did_you_mean",
    "format_env_id",
    "format_value",
    "get_task",
    "is_uduc_id",
    "parse_env_id",
    "require_real",
    "suggest_tasks",
    "suite_names",
]
