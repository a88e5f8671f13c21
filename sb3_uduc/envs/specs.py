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

import difflib
import math
import numbers
import re
import warnings
from collections.abc import Iterable, Mapping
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


class EnvSpecTypeError(EnvSpecError, TypeError):
    """A parameter value is not a real number (a ``str``, a ``bool``, ...): both a ``ValueError`` (like every
    :class:`EnvSpecError`) and a ``TypeError``."""


class OutOfTestRangeWarning(UserWarning):
    """A parameter value lies outside the paper's test range: allowed (users probe beyond it), but flagged."""


def close_matches(name: str, candidates: Iterable[str], n: int = 3, cutoff: float = 0.7) -> list[str]:
    """The candidates closest to a (mistyped) name, best first, compared case-insensitively.

    :param name: the name that was not found
    :param candidates: the valid names
    :param n: at most this many matches
    :param cutoff: minimum :class:`difflib.SequenceMatcher` ratio (0..1)
    :return: matching candidates in their original spelling (possibly empty)
    """
    by_lower: dict[str, str] = {}
    for c in candidates:
        by_lower.setdefault(c.lower(), c)
    return [by_lower[m] for m in difflib.get_close_matches(name.lower(), list(by_lower), n=n, cutoff=cutoff)]


def did_you_mean(matches: Iterable[str]) -> str:
    """``"; did you mean 'a' or 'b'?"`` for a list of suggestions, ``""`` for none.

    :param matches: suggestions, best first
    :return: the text to append to an error message
    """
    quoted = [repr(m) for m in matches]
    if not quoted:
        return ""
    return "; did you mean " + " or ".join(quoted) + "?"


def require_real(value: object, where: str, valid: str = "") -> float:
    """Check that a parameter value is a real number (``int``, ``float`` or a numpy number; not ``bool``, not
    ``str``) and return it as a float. Does not check its range.

    :param value: the value
    :param where: the parameter's name, for the message (e.g. ``"WalkerStand.thigh_length"``)
    :param valid: text describing the valid values, appended to the message
    :return: ``float(value)``
    :raises EnvSpecTypeError: (a ``TypeError`` and ``ValueError``) for any other type
    """
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        hint = " (write the number itself, not a string)" if isinstance(value, (str, bytes)) else ""
        raise EnvSpecTypeError(
            f"{where} must be a real number (int or float), got {value!r} of type {type(value).__name__}{hint}"
            + (f"; {valid}" if valid else "")
        )
    return float(value)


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

    @property
    def full_range(self) -> tuple[float, float]:
        """``(lo, hi)`` covering the test ranges of both conventions (the range outside which values warn)."""
        ranges = [self.test_range] + ([self.rwrl_range] if self.rwrl_range is not None else [])
        return min(r[0] for r in ranges), max(r[1] for r in ranges)

    def valid_text(self) -> str:
        """One line describing the valid values, for error messages.

        :return: e.g. ``"valid values of thigh_length: > 0 (a length/size/mass), paper test range [0.1, 0.7]"``
        """
        lo, hi = self.full_range
        kind = "> 0 (a length/size/mass)" if self.positive else ">= 0 (a coefficient)"
        return f"valid values of {self.name}: {kind}, paper test range [{lo}, {hi}]"

    def validate(self, value: object, task: str = "", warn_out_of_range: bool = True) -> float:
        """Check a value: a non-number (``str``, ``bool``, ...) or a non-physical value raises, a value outside
        the test range(s) warns. Never clips.

        :param value: the value to check: an ``int``, ``float`` or numpy number (not ``bool``, not ``str``:
            IDs are parsed to floats before they get here)
        :param task: task name, for the messages
        :param warn_out_of_range: emit :class:`OutOfTestRangeWarning` outside the test range(s)
        :return: the value as a float
        :raises EnvSpecTypeError: for a value that is not a real number
        :raises EnvSpecError: for a non-finite or non-physical value
        """
        where = f"{task}.{self.name}" if task else self.name
        fvalue = require_real(value, where, self.valid_text())
        if not math.isfinite(fvalue):
            raise EnvSpecError(f"{where} must be finite, got {fvalue!r}")
        if self.positive and fvalue <= 0:
            raise EnvSpecError(f"{where} is a length/size/mass and must be > 0, got {fvalue!r}")
        if not self.positive and fvalue < 0:
            raise EnvSpecError(f"{where} is a coefficient and must be >= 0, got {fvalue!r}")
        lo, hi = self.full_range
        if warn_out_of_range and not lo <= fvalue <= hi:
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
        names = [n for p in self.params.values() for n in (p.name, p.short)]
        hint = did_you_mean(close_matches(name, names, cutoff=0.6)) if isinstance(name, str) else ""
        raise EnvSpecError(
            f"Task {self.name} has no parameter {name!r}{hint}; valid parameters: "
            + ", ".join(f"{p.name} (short '{p.short}')" for p in self.params.values())
        )

    def validate_params(self, params: Mapping[str, object]) -> dict[str, float]:
        """Validate a parameter mapping (full or short names) and return it keyed by full names, in canonical order.

        :param params: name -> value (real numbers: ``int``, ``float`` or numpy numbers, not ``bool`` or ``str``)
        :return: full name -> float value (only the given parameters)
        """
        out: dict[str, float] = {}
        for key, value in params.items():
            p = self.param(key)
            if p.name in out:
                raise EnvSpecError(f"Parameter {p.name} of {self.name} given twice")
            out[p.name] = p.validate(value, self.name)
        return {name: out[name] for name in self.params if name in out}

    def merge_id_params(
        self, params: Mapping[str, object], id_params: Mapping[str, float] | None
    ) -> dict[str, float]:
        """Validate an env's keyword parameters against the parameters its env ID fixes.

        A registered perturbed ID (``UDUC/WalkerStand-thigh0.4-v0``) passes its values to the env both as
        keywords and as ``id_params``; ``gymnasium.make(id, thigh_length=0.3)`` overwrites the keyword but
        not ``id_params``, so the contradiction is seen here and refused (the env would otherwise simulate
        0.3 under an ID that says 0.4). A keyword equal to the ID's value (at the ID's 5-digit precision,
        :func:`canonical_value`) is accepted and the ID's value is used. The same parameter given twice (full
        and short name) must have one value.

        :param params: keyword parameters (full or short names) -> value
        :param id_params: full name -> value of the parameters written in the env ID (``None``: no ID)
        :return: full name -> float value of every given or ID-fixed parameter, in canonical order
        :raises EnvSpecError: for a contradiction, a bad name or a bad value
        """
        fixed = {self.param(k).name: float(v) for k, v in (id_params or {}).items()}
        out: dict[str, float] = {}
        for key, value in params.items():
            p = self.param(key)
            fvalue = p.validate(value, self.name)
            if p.name in fixed and canonical_value(fvalue) != fixed[p.name]:
                rest = {k: v for k, v in fixed.items() if k != p.name}
                with warnings.catch_warnings():  # the values were validated (and warned about) already
                    warnings.simplefilter("ignore", OutOfTestRangeWarning)
                    this_id = format_env_id(self, fixed)
                    in_id = format_env_id(self, {**fixed, p.name: fvalue})
                    free_id = format_env_id(self, rest)
                raise EnvSpecError(
                    f"{this_id} fixes {p.name}={format_value(fixed[p.name])}, but the keyword argument "
                    f"{key}={value!r} contradicts it; give the value once: in the ID ({in_id!r}) or as a "
                    f"keyword on an ID that leaves {p.name} free ({free_id!r}, {p.name}={value!r})"
                )
            if p.name in out and out[p.name] != fvalue:
                raise EnvSpecError(
                    f"Parameter {p.name} of {self.name} given twice with different values "
                    f"({out[p.name]!r} and {key}={value!r}); give it once"
                )
            out[p.name] = fvalue
        out.update(fixed)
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
    hint = did_you_mean(suggest_tasks(task)) if isinstance(task, str) else ""
    raise EnvSpecError(f"Unknown task {task!r}{hint}; {_valid_tasks_msg()}")


def suite_names() -> list[str]:
    """Every name that resolves to a task: base IDs, base names and snake-case aliases.

    :return: e.g. ``["UDUC/WalkerStand-v0", "WalkerStand", "walker_stand", ...]``
    """
    return [n for t in TASKS.values() for n in (t.base_id, t.name, t.alias)]


def suggest_tasks(name: str, n: int = 3, cutoff: float = 0.7) -> list[str]:
    """Suite names close to a mistyped task name or ID, at most one per task, best first.

    :param name: e.g. ``"walker_stnd"``
    :param n: at most this many suggestions
    :param cutoff: minimum similarity (see :func:`close_matches`)
    :return: e.g. ``["walker_stand"]`` (the closest spelling of each task: base ID, name or alias)
    """
    seen: set[str] = set()
    out: list[str] = []
    for match in close_matches(name, suite_names(), n=3 * len(TASKS), cutoff=cutoff):
        task = get_task(match).name
        if task not in seen:
            seen.add(task)
            out.append(match)
    return out[:n]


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
            f"e.g. '{NAMESPACE}/WalkerStand-thigh0.4-{VERSION}'; {_valid_tasks_msg()}"
        )
    task = match.group("task")
    if task not in TASKS:
        matches = close_matches(task, TASKS)
        suggestions = [env_id.replace(task, m, 1) for m in matches]
        raise EnvSpecError(
            f"Unknown task {task!r} in {env_id!r}{did_you_mean(suggestions)}; {_valid_tasks_msg()}"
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
