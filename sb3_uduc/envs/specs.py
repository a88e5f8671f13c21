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
"""

from __future__ import annotations

import math
import re
import warnings
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

NAMESPACE = "UDUC"
VERSION = "v0"

#: Number of values per parameter in the paper's test grid (Table 1: ``linspace(lo, hi, 20)``).
GRID_SIZE = 20

#: Significant digits kept in the value of an ID (``format_value``).
SIGNIFICANT_DIGITS = 5

#: Test-range conventions for the humanoid's contact friction and joint damping (see README "Tasks"):
#: ``"paper"`` = Table 1 as printed, ``"rwrl"`` = the RWRL suite's default perturbation ranges.
RANGE_CONVENTIONS = ("paper", "rwrl")
DEFAULT_RANGE_CONVENTION = "paper"


class EnvSpecError(ValueError):
    """A task ID, task name, parameter name or parameter value is not valid (the message lists the valid choices)."""


class OutOfTestRangeWarning(UserWarning):
    """A parameter value lies outside the paper's test range: allowed (users probe beyond it), but flagged."""


@dataclass(frozen=True)
class ParamSpec:
    """One perturbable physical parameter.

    :param name: full name, also the keyword argument of the env (e.g. ``"thigh_length"``)
    :param short: short name used inside env IDs (e.g. ``"thigh"``)
    :param nominal: training value (the stock dm_control / cart-pole value)
    :param test_range: ``(lo, hi)`` of the paper's test grid (Table 1)
    :param positive: ``True`` for lengths, sizes and masses (value must be ``> 0``); ``False`` for
        coefficients (friction, damping: value must be ``>= 0``)
    :param rwrl_range: the RWRL suite's default range where it differs from the paper's (humanoid
        friction/damping), else ``None``
    :param unit: physical unit, for documentation
    :param description: what the parameter edits, for documentation
    """

    name: str
    short: str
    nominal: float
    test_range: tuple[float, float]
    positive: bool = True
    rwrl_range: tuple[float, float] | None = None
    unit: str = ""
    description: str = ""

    def range_for(self, convention: str = DEFAULT_RANGE_CONVENTION) -> tuple[float, float]:
        """The test range under a convention.

        :param convention: ``"paper"`` (Table 1 as printed) or ``"rwrl"`` (RWRL's default range, where
            it differs; identical to ``"paper"`` for every other parameter)
        :return: ``(lo, hi)``
        """
        if convention not in RANGE_CONVENTIONS:
            raise EnvSpecError(
                f"Unknown test-range convention {convention!r}; valid choices: {', '.join(RANGE_CONVENTIONS)}"
            )
        if convention == "rwrl" and self.rwrl_range is not None:
            return self.rwrl_range
        return self.test_range

    def test_grid(self, n: int = GRID_SIZE, convention: str = DEFAULT_RANGE_CONVENTION) -> np.ndarray:
        """The paper's test values ``np.linspace(lo, hi, n)`` (exact floats; IDs round them, see :func:`format_value`).

        :param n: number of values (Table 1 uses 20)
        :param convention: ``"paper"`` or ``"rwrl"`` (see :meth:`range_for`)
        :return: float64 array of shape ``[n]``
        """
        lo, hi = self.range_for(convention)
        return np.linspace(lo, hi, n)

    def validate(self, value: object, task: str = "") -> float:
        """Check a value: non-physical values raise, values outside the test range(s) warn. Never clips.

        :param value: the value to check
        :param task: task name, for the messages
        :return: the value as a float
        """
        where = f"{task}.{self.name}" if task else self.name
        try:
            fvalue = float(value)  # type: ignore[arg-type]
        except (TypeError, ValueError):
            raise EnvSpecError(f"{where} must be a number, got {value!r}") from None
        if not math.isfinite(fvalue):
            raise EnvSpecError(f"{where} must be finite, got {fvalue!r}")
        if self.positive and fvalue <= 0:
            raise EnvSpecError(f"{where} is a length/size/mass and must be > 0, got {fvalue!r}")
        if not self.positive and fvalue < 0:
            raise EnvSpecError(f"{where} is a coefficient and must be >= 0, got {fvalue!r}")
        ranges = [self.test_range] + ([self.rwrl_range] if self.rwrl_range is not None else [])
        lo, hi = min(r[0] for r in ranges), max(r[1] for r in ranges)
        if not lo <= fvalue <= hi:
            warnings.warn(
                f"{where}={fvalue!r} is outside the paper's test range [{lo}, {hi}]; "
                "allowed (not clipped), but results there are extrapolation",
                OutOfTestRangeWarning,
                stacklevel=3,
            )
        return fvalue


@dataclass(frozen=True)
class TaskSpec:
    """One task of the suite.

    :param name: base name, e.g. ``"WalkerStand"``
    :param base_id: gymnasium ID of the nominal task, e.g. ``"UDUC/WalkerStand-v0"``
    :param domain: dm_control domain (``"walker"``, ``"humanoid"``) or ``"cartpole"`` (our own env)
    :param task: dm_control task (``"stand"``, ``"walk"``) or ``"balance"``
    :param obs_dim: flat observation size
    :param act_dim: action size
    :param max_episode_steps: episode length (truncation)
    :param max_episode_reward: best possible return (1 per step)
    :param params: perturbable parameters keyed by full name, in canonical ID order
    :param entry_point: gymnasium entry point
    """

    name: str
    base_id: str
    domain: str
    task: str
    obs_dim: int
    act_dim: int
    max_episode_steps: int
    max_episode_reward: float
    params: dict[str, ParamSpec] = field(default_factory=dict)
    entry_point: str = "sb3_uduc.envs.dmc:DMControlEnv"

    @property
    def alias(self) -> str:
        """Snake-case name used by CLIs, e.g. ``"walker_stand"``."""
        return f"{self.domain}_{self.task}"

    @property
    def nominal_params(self) -> dict[str, float]:
        """Full parameter name -> nominal value."""
        return {name: p.nominal for name, p in self.params.items()}

    def param(self, name: str) -> ParamSpec:
        """Look a parameter up by full or short name.

        :param name: e.g. ``"thigh_length"`` or ``"thigh"``
        :return: its :class:`ParamSpec`
        """
        for p in self.params.values():
            if name in (p.name, p.short):
                return p
        raise EnvSpecError(
            f"Task {self.name} has no parameter {name!r}; valid parameters: "
            + ", ".join(f"{p.name} (short '{p.short}')" for p in self.params.values())
        )

    def validate_params(self, params: Mapping[str, object]) -> dict[str, float]:
        """Validate a parameter mapping (full or short names) and return it keyed by full names, in canonical order.

        :param params: name -> value
        :return: full name -> float value (only the given parameters)
        """
        out: dict[str, float] = {}
        for key, value in params.items():
            p = self.param(key)
            if p.name in out:
                raise EnvSpecError(f"Parameter {p.name} of {self.name} given twice")
            out[p.name] = p.validate(value, self.name)
        return {name: out[name] for name in self.params if name in out}


def _walker_params() -> dict[str, ParamSpec]:
    return {
        "thigh_length": ParamSpec(
            "thigh_length", "thigh", 0.225, (0.1, 0.7), unit="m",
            description="half-length of both thigh capsules (legs re-attached at -(0.25 + 2L))",
        ),
        "torso_length": ParamSpec(
            "torso_length", "torso", 0.3, (0.1, 0.7), unit="m",
            description="half-length of the torso capsule (thighs re-attached at z = -L)",
        ),
        "joint_damping": ParamSpec(
            "joint_damping", "damping", 0.1, (0.1, 10.0), positive=False, unit="N m s/rad",
            description="default joint damping (the 6 hinge joints; root joints keep 0)",
        ),
        "contact_friction": ParamSpec(
            "contact_friction", "friction", 0.7, (0.01, 2.0), positive=False,
            description="sliding friction of the default geom class and of the floor",
        ),
    }  # fmt: skip


def _humanoid_params() -> dict[str, ParamSpec]:
    return {
        "head_size": ParamSpec(
            "head_size", "head", 0.09, (0.01, 0.19), unit="m", description="radius of the head sphere"
        ),
        "contact_friction": ParamSpec(
            "contact_friction", "friction", 1.0, (0.01, 2.5), positive=False, rwrl_range=(0.05, 1.2),
            description="sliding friction of the 'body' geom class and of the floor "
            "(nominal 1.0 = stock effective body-floor friction, max(0.7, 1.0))",
        ),
        "joint_damping": ParamSpec(
            "joint_damping", "damping", 0.2, (0.05, 1.2), positive=False, rwrl_range=(0.01, 2.5),
            unit="N m s/rad",
            description="damping of the 'body' joint class (knees, ankles, shoulders, elbows; "
            "abdomen and hips keep their 'big_joint' damping 5)",
        ),
    }  # fmt: skip


def _cartpole_params() -> dict[str, ParamSpec]:
    return {
        "pole_mass": ParamSpec("pole_mass", "mass", 0.1, (0.05, 10.0), unit="kg", description="pole mass"),
        "pole_length": ParamSpec(
            "pole_length", "length", 1.0, (0.3, 3.0), unit="m", description="FULL pole length"
        ),
    }


def _make_tasks() -> dict[str, TaskSpec]:
    walker = _walker_params()
    tasks = [
        TaskSpec("WalkerStand", f"{NAMESPACE}/WalkerStand-{VERSION}", "walker", "stand", 24, 6, 1000, 1000.0, walker),
        TaskSpec("WalkerWalk", f"{NAMESPACE}/WalkerWalk-{VERSION}", "walker", "walk", 24, 6, 1000, 1000.0, dict(walker)),
        TaskSpec(
            "HumanoidWalk", f"{NAMESPACE}/HumanoidWalk-{VERSION}", "humanoid", "walk", 67, 21, 1000, 1000.0,
            _humanoid_params(),
        ),
        TaskSpec(
            "CartpoleBalance", f"{NAMESPACE}/CartpoleBalance-{VERSION}", "cartpole", "balance", 4, 1, 100, 100.0,
            _cartpole_params(), entry_point="sb3_uduc.envs.cartpole:CartpoleBalanceEnv",
        ),
    ]  # fmt: skip
    return {t.name: t for t in tasks}


#: Base name -> :class:`TaskSpec`.
TASKS: dict[str, TaskSpec] = _make_tasks()

#: Snake-case alias (for CLIs) -> base name, e.g. ``"walker_stand" -> "WalkerStand"``.
TASK_ALIASES: dict[str, str] = {t.alias: t.name for t in TASKS.values()}


def _valid_tasks_msg() -> str:
    return "valid tasks: " + ", ".join(f"{t.base_id} (alias '{t.alias}')" for t in TASKS.values())


def get_task(task: str | TaskSpec) -> TaskSpec:
    """Resolve a task given as a :class:`TaskSpec`, base name, snake-case alias or base ID.

    :param task: e.g. ``"WalkerStand"``, ``"walker_stand"``, ``"UDUC/WalkerStand-v0"``
    :return: the :class:`TaskSpec`
    """
    if isinstance(task, TaskSpec):
        return task
    if isinstance(task, str):
        if task in TASKS:
            return TASKS[task]
        if task in TASK_ALIASES:
            return TASKS[TASK_ALIASES[task]]
        for t in TASKS.values():
            if task == t.base_id:
                return t
    raise EnvSpecError(f"Unknown task {task!r}; {_valid_tasks_msg()}")


def format_value(value: float) -> str:
    """Canonical text of a parameter value inside an ID: 5 significant digits, positional, trimmed.

    ``0.4 -> '0.4'``, ``5.0 -> '5'``, ``10.0 -> '10'``, ``np.linspace(0.1, 0.7, 20)[1] -> '0.13158'``.
    The format is idempotent: ``format_value(float(format_value(v))) == format_value(v)``.

    :param value: the value
    :return: its canonical text
    """
    fvalue = float(value)
    if not math.isfinite(fvalue):
        raise EnvSpecError(f"Parameter values must be finite, got {fvalue!r}")
    rounded = float(f"{fvalue:.{SIGNIFICANT_DIGITS}g}")
    if rounded == 0.0:
        return "0"
    return np.format_float_positional(rounded, trim="-")


def canonical_value(value: float) -> float:
    """The value an ID actually carries: ``float(format_value(value))``.

    :param value: the value
    :return: the value rounded to the ID's canonical precision
    """
    return float(format_value(value))


def format_env_id(task: str | TaskSpec, params: Mapping[str, float] | None = None) -> str:
    """Canonical env ID of a task with perturbed parameters (same function used for registration).

    Parameters are written in the task's canonical order with :func:`format_value`; every given
    parameter is written, even at its nominal value.

    :param task: task name, alias, base ID or :class:`TaskSpec`
    :param params: full or short parameter name -> value (validated: bad names/values raise)
    :return: e.g. ``"UDUC/WalkerWalk-thigh0.3-friction1.2-v0"``
    """
    spec = get_task(task)
    full = spec.validate_params(params or {})
    parts = "".join(f"-{spec.params[name].short}{format_value(v)}" for name, v in full.items())
    return f"{NAMESPACE}/{spec.name}{parts}-{VERSION}"


_NUMBER = r"-?(?:\d+(?:\.\d*)?|\.\d+)(?:[eE][-+]?\d+)?"
_ID_RE = re.compile(rf"^(?:{NAMESPACE}/)?(?P<task>[A-Za-z]+)(?P<params>(?:-[a-z_]+{_NUMBER})*)-{VERSION}$")
_PARAM_RE = re.compile(rf"-(?P<short>[a-z_]+)(?P<value>{_NUMBER})")


def is_uduc_id(env_id: str) -> bool:
    """Whether an ID belongs to this suite (namespace ``UDUC/``, or a task name/alias).

    :param env_id: any gymnasium ID or task name
    :return: ``True`` when :func:`parse_env_id` should handle it
    """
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
            f"e.g. '{NAMESPACE}/WalkerStand-thigh0.4-{VERSION}'; {_valid_tasks_msg()}"
        )
    spec = get_task(match.group("task"))
    raw: dict[str, str] = {}
    for m in _PARAM_RE.finditer(match.group("params")):
        p = spec.param(m.group("short"))
        if p.short != m.group("short"):
            raise EnvSpecError(
                f"Env IDs use short parameter names: write '{p.short}' instead of {m.group('short')!r} in {env_id!r}"
            )
        if p.name in raw:
            raise EnvSpecError(f"Parameter {p.short!r} appears twice in {env_id!r}")
        raw[p.name] = m.group("value")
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
