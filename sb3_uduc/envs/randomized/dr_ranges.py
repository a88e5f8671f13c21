"""Domain-randomization (DR) training ranges of the sweep's ``*-dr`` learners and of ``train --randomize``.

A DR learner (``sac-dr``, ``nll-dr``, ``uduc-dr``) is the same learner as its nominal counterpart (``sac``,
``nll``, ``uduc``; same zoo entry, same seeds) trained on
``make_env(<training env>, randomize=<range>)`` (a :class:`~sb3_uduc.envs.randomized.RandomizedEnv`: new
physics drawn at every reset). Its nominal return and training curve are measured on the nominal env and its
evaluation cells on the fixed perturbed envs, exactly as for the nominal learners, so the rows compare
directly.

The range is one setting (:attr:`SweepConfig.dr_ranges <sb3_uduc.evaluation.sweep_config.SweepConfig>`,
``eval --dr-ranges``, ``train --randomize``): a **named range** of :data:`NAMED_DR_RANGES` or an explicit
mapping ``parameter -> (lo, hi)`` / ``(lo, hi, "log")``. Classic DR: every parameter of the task is drawn at
once. Named ranges (U = uniform, logU = log-uniform; "k/10": how many of the sweep's 10-value Robust-AUC
grid values lie inside)::

    task              parameter (nominal)       narrow (the default)         wide (= Table 1's test range)
    walker_stand,     thigh_length (0.225)      U(0.125, 0.325)     3/10     U(0.1, 0.7)
    walker_walk       torso_length (0.3)        U(0.2, 0.4)         3/10     U(0.1, 0.7)
                      joint_damping (0.1)       logU(0.1, 3.4)      4/10     logU(0.1, 10.0)
                      contact_friction (0.7)    U(0.37, 1.03)       3/10     U(0.01, 2.0)
    cartpole_balance  pole_mass (0.1)           logU(0.05, 3.37)    4/10     logU(0.05, 10.0)
                      pole_length (1.0)         U(0.55, 1.45)       3/10     U(0.3, 3.0)

``narrow`` (the default) is a third of each test range around the nominal value, so two thirds of every test
range stay unseen in training and the sweep still measures robustness outside the training distribution;
``wide`` is the whole test range; damping and pole mass are drawn log-uniformly. Why these numbers:
docs/tasks.md, "Why these named ranges".
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from sb3_uduc.envs.randomized.ranges import parse_randomize
from sb3_uduc.envs.specs.env_ids import parse_env_id
from sb3_uduc.envs.specs.errors import EnvSpecError
from sb3_uduc.envs.specs.task_spec import TaskSpec
from sb3_uduc.envs.specs.tasks import TASKS, get_task

__all__ = [
    "DEFAULT_DR_RANGE",
    "DR_RANGE_NAMES",
    "NAMED_DR_RANGES",
    "DRRangeError",
    "describe_dr_ranges",
    "dr_grid_coverage",
    "named_dr_ranges",
    "parse_dr_items",
    "resolve_dr_ranges",
]

#: Names of the named ranges (every domain of :data:`NAMED_DR_RANGES` has both).
DR_RANGE_NAMES: tuple[str, ...] = ("narrow", "wide")

#: The default DR range of the sweep (see the module docstring for why not ``"wide"``).
DEFAULT_DR_RANGE = "narrow"

_Range = tuple[float, float, str]

#: Named DR ranges per task domain: domain -> name -> parameter -> ``(lo, hi, "uniform" | "log")``.
NAMED_DR_RANGES: dict[str, dict[str, dict[str, _Range]]] = {
    "walker": {
        "narrow": {
            "thigh_length": (0.125, 0.325, "uniform"),
            "torso_length": (0.2, 0.4, "uniform"),
            "joint_damping": (0.1, 3.4, "log"),
            "contact_friction": (0.37, 1.03, "uniform"),
        },
        "wide": {
            "thigh_length": (0.1, 0.7, "uniform"),
            "torso_length": (0.1, 0.7, "uniform"),
            "joint_damping": (0.1, 10.0, "log"),
            "contact_friction": (0.01, 2.0, "uniform"),
        },
    },
    "cartpole": {
        "narrow": {"pole_mass": (0.05, 3.37, "log"), "pole_length": (0.55, 1.45, "uniform")},
        "wide": {"pole_mass": (0.05, 10.0, "log"), "pole_length": (0.3, 3.0, "uniform")},
    },
}


class DRRangeError(ValueError):
    """A DR range setting that is not a known name or not a valid mapping (the message lists the choices)."""


def _task(task: str | TaskSpec) -> TaskSpec:
    if isinstance(task, TaskSpec):
        return task
    try:
        return get_task(task)
    except ValueError:
        return parse_env_id(task)[0]


def _domains_text() -> str:
    names = [t.alias for t in TASKS.values() if t.domain in NAMED_DR_RANGES]
    return ", ".join(names)


def named_dr_ranges(task: str | TaskSpec, name: str) -> dict[str, _Range]:
    """One named DR range of a task.

    :param task: task name, alias, (perturbed) suite ID or spec
    :param name: ``"narrow"`` or ``"wide"``
    :return: full parameter name -> ``(lo, hi, distribution)`` (a fresh dict)
    :raises DRRangeError: for an unknown name or a task without named ranges
    """
    spec = _task(task)
    if name not in DR_RANGE_NAMES:
        raise DRRangeError(
            f"unknown DR range name {name!r}; valid names: {', '.join(DR_RANGE_NAMES)} (or an explicit "
            "mapping parameter -> (lo, hi[, 'log']))"
        )
    if spec.domain not in NAMED_DR_RANGES:
        example = next(iter(spec.params.values()))
        raise DRRangeError(
            f"no named DR ranges for {spec.name} (named ranges exist for {_domains_text()}); give the ranges "
            f"explicitly, e.g. {{{example.name!r}: ({example.test_range[0]}, {example.test_range[1]})}}"
        )
    return dict(NAMED_DR_RANGES[spec.domain][name])


def resolve_dr_ranges(
    task: str | TaskSpec,
    value: str | Mapping[str, Any],
    fixed: Mapping[str, float] | None = None,
    where: str = "dr_ranges",
) -> dict[str, list[Any]]:
    """Validate a DR range setting and return its canonical form (pure Python: no MuJoCo is touched).

    Checked with :func:`sb3_uduc.envs.randomized.parse_randomize`, i.e. exactly as ``make_env(...,
    randomize=...)`` will check it: unknown parameters, non-physical or inverted bounds, a log range with
    ``lo <= 0`` and a parameter both fixed and randomized are refused with one message.

    :param task: the training task (name, alias, suite ID or spec)
    :param value: a name of :data:`DR_RANGE_NAMES` or a mapping full/short parameter name -> ``(lo, hi)`` /
        ``(lo, hi, "uniform" | "log")``
    :param fixed: parameters the training env ID fixes (full name -> value)
    :param where: the setting's name, for the messages (``dr_ranges``, ``--randomize``)
    :return: full parameter name -> ``[lo, hi, distribution]`` in the task's parameter order (JSON-ready:
        what ``make_env(..., randomize=...)`` takes, recorded in cells, fingerprints and ``config.yml``)
    :raises DRRangeError: for a bad setting
    """
    spec = _task(task)
    if isinstance(value, str):
        try:
            ranges: Mapping[str, Any] = named_dr_ranges(spec, value)
        except DRRangeError as exc:
            raise DRRangeError(f"{where}: {exc}") from None
    elif isinstance(value, Mapping):
        ranges = value
    else:
        raise DRRangeError(
            f"{where} must be a range name ({', '.join(DR_RANGE_NAMES)}) or a mapping parameter -> "
            f"(lo, hi[, 'log']), got {value!r}"
        )
    try:
        parsed = parse_randomize(spec, ranges, fixed=fixed)
    except EnvSpecError as exc:
        raise DRRangeError(f"{where}: {exc}") from None
    return {name: [float(r.lo), float(r.hi), r.distribution] for name, r in parsed.items()}


def parse_dr_items(items: Sequence[str], where: str = "--randomize") -> str | dict[str, tuple[Any, ...]]:
    """Command-line DR items -> a range name or a mapping (then checked by :func:`resolve_dr_ranges`).

    :param items: ``["narrow"]``, ``["wide"]`` or ``["thigh=0.15:0.4", "damping=0.1:3.4:log", ...]``
    :param where: the option, for the messages
    :return: the name, or parameter -> ``(lo, hi)`` / ``(lo, hi, distribution)``
    :raises DRRangeError: for a malformed item
    """
    items = list(items)
    usage = (
        f"{where} takes a range name ({', '.join(DR_RANGE_NAMES)}) or items PARAM=LO:HI[:log] (e.g. "
        "thigh_length=0.15:0.4 joint_damping=0.1:3.4:log)"
    )
    if not items:
        raise DRRangeError(f"{usage}, got nothing")
    if len(items) == 1 and "=" not in items[0]:
        return items[0].strip()
    out: dict[str, tuple[Any, ...]] = {}
    for item in items:
        key, sep, spec = item.partition("=")
        parts = spec.split(":")
        if not sep or not key.strip() or len(parts) not in (2, 3):
            raise DRRangeError(f"{usage}, got {item!r}")
        try:
            lo, hi = float(parts[0]), float(parts[1])
        except ValueError:
            raise DRRangeError(f"{where} {item!r}: the bounds must be numbers; {usage}") from None
        if key.strip() in out:
            raise DRRangeError(f"{where}: parameter {key.strip()!r} is given twice ({item!r})")
        out[key.strip()] = (lo, hi) if len(parts) == 2 else (lo, hi, parts[2].strip())
    return out


def describe_dr_ranges(ranges: Mapping[str, Sequence[Any]]) -> str:
    """One line describing resolved ranges, e.g. ``"thigh_length U(0.125, 0.325), joint_damping logU(0.1, 3.4)"``.

    :param ranges: :func:`resolve_dr_ranges`
    :return: the text
    """
    parts = []
    for name, r in ranges.items():
        dist = "logU" if len(r) > 2 and r[2] == "log" else "U"
        parts.append(f"{name} {dist}({float(r[0]):g}, {float(r[1]):g})")
    return ", ".join(parts)


def dr_grid_coverage(
    ranges: Mapping[str, Sequence[Any]], grid: Mapping[str, Sequence[float]]
) -> dict[str, int]:
    """How many tested values of each parameter lie inside its DR training range.

    :param ranges: :func:`resolve_dr_ranges`
    :param grid: parameter -> tested values (the sweep's grid)
    :return: parameter -> count (parameters of ``grid`` that are not randomized: 0)
    """
    out = {}
    for name, values in grid.items():
        r = ranges.get(name)
        if r is None:
            out[name] = 0
            continue
        lo, hi = float(r[0]), float(r[1])
        out[name] = sum(
            1 for v in values if lo - 1e-9 * max(1.0, abs(lo)) <= v <= hi + 1e-9 * max(1.0, abs(hi))
        )
    return out
