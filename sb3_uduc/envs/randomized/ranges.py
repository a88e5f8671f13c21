"""The ranges of domain randomization: :class:`RandomRange` (how one parameter is drawn) and
:func:`parse_randomize`, which validates a ``randomize`` mapping (pure Python, no MuJoCo)."""

from __future__ import annotations

import math
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from sb3_uduc.envs.specs.errors import EnvSpecError, OutOfTestRangeWarning
from sb3_uduc.envs.specs.task_spec import ParamSpec, TaskSpec

__all__ = ["DEFAULT_RESOLUTION", "DISTRIBUTIONS", "RECOMPILED", "RandomRange", "parse_randomize"]

#: Distributions of a randomized parameter: ``"uniform"`` (default) or ``"log"`` (log-uniform, ``lo > 0``).
DISTRIBUTIONS = ("uniform", "log")

#: Default grid step (in the parameter's unit: metres) of the parameters that need a recompile.
DEFAULT_RESOLUTION = 1e-3

#: Parameters that change the geometry (need a compile); the others are edited in place when exact.
RECOMPILED = {"walker": ("thigh_length", "torso_length"), "humanoid": ("head_size",)}


@dataclass(frozen=True)
class RandomRange:
    """How one parameter is drawn at each reset.

    :param name: full parameter name
    :param lo: lower bound (included)
    :param hi: upper bound (included)
    :param distribution: ``"uniform"`` or ``"log"`` (log-uniform)
    :param resolution: grid step the draw is rounded to (``0``: continuous)
    """

    name: str
    lo: float
    hi: float
    distribution: str = "uniform"
    resolution: float = 0.0

    def sample(self, rng: np.random.Generator) -> float:
        """Draw one value (always consumes exactly one ``rng.random()``).

        :param rng: the parameter RNG
        :return: the value, in ``[lo, hi]`` (on the grid when ``resolution > 0``)
        """
        u = float(rng.random())
        if self.lo == self.hi:
            return self.lo
        if self.distribution == "log":
            log_lo, log_hi = math.log(self.lo), math.log(self.hi)
            value = math.exp(log_lo + (log_hi - log_lo) * u)
        else:
            value = self.lo + (self.hi - self.lo) * u
        return self.quantize(min(max(value, self.lo), self.hi))

    def grid_bounds(self) -> tuple[int, int]:
        """Indices ``(kmin, kmax)`` of the first and last grid multiple inside ``[lo, hi]`` (``resolution > 0``)."""
        step = self.resolution
        return math.ceil(self.lo / step - 1e-9), math.floor(self.hi / step + 1e-9)

    def quantize(self, value: float) -> float:
        """Round a value to the nearest grid multiple inside ``[lo, hi]`` (identity when ``resolution == 0``).

        :param value: a value in ``[lo, hi]``
        :return: ``k * resolution`` written with 12 significant digits
        """
        if self.resolution <= 0 or self.lo == self.hi:
            return float(value)
        kmin, kmax = self.grid_bounds()
        k = min(max(round(value / self.resolution), kmin), kmax)
        return float(f"{k * self.resolution:.12g}")


def _physical_text(p: ParamSpec) -> str:
    lo = min([p.test_range[0]] + ([p.rwrl_range[0]] if p.rwrl_range else []))
    hi = max([p.test_range[1]] + ([p.rwrl_range[1]] if p.rwrl_range else []))
    return f"valid range of {p.name}: {'> 0' if p.positive else '>= 0'} (physical), paper test range [{lo}, {hi}]"


def parse_randomize(
    spec: TaskSpec,
    randomize: Mapping[str, Any],
    fixed: Mapping[str, float] | None = None,
    resolution: float | Mapping[str, float] | None = None,
    fixed_by: str = "the env ID",
) -> dict[str, RandomRange]:
    """Validate a ``randomize`` mapping (pure Python: no MuJoCo) and return its ranges in canonical order.

    :param spec: the task
    :param randomize: full or short parameter name -> ``(lo, hi)`` or ``(lo, hi, "uniform" | "log")``
    :param fixed: parameters fixed by the base ID / keyword arguments (full names); randomizing one raises
    :param resolution: grid step for all randomized parameters, or a mapping name -> step; ``None`` (or a
        missing name) means :data:`DEFAULT_RESOLUTION` for recompiled geometry parameters and ``0``
        (continuous) for the others
    :param fixed_by: what fixed the ``fixed`` parameters, for the message
    :return: full name -> :class:`RandomRange`, in the order of :attr:`TaskSpec.params`
    """
    if not isinstance(randomize, Mapping) or not randomize:
        raise EnvSpecError(
            f"randomize must be a non-empty mapping name -> (lo, hi[, distribution]), got {randomize!r}; "
            f"valid parameters of {spec.name}: "
            + ", ".join(f"{p.name} (short '{p.short}')" for p in spec.params.values())
        )
    fixed = dict(fixed or {})
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", OutOfTestRangeWarning)
        ranges = _parse_ranges(spec, randomize, fixed, fixed_by)
    steps = _resolve_resolution(spec, ranges, resolution)
    out: dict[str, RandomRange] = {}
    for name in spec.params:
        if name in ranges:
            r = RandomRange(name, ranges[name].lo, ranges[name].hi, ranges[name].distribution, steps[name])
            if r.resolution > 0 and r.lo < r.hi:
                kmin, kmax = r.grid_bounds()
                if kmin > kmax:
                    raise EnvSpecError(
                        f"randomize[{name!r}]: the range ({r.lo!r}, {r.hi!r}) contains no multiple of the "
                        f"resolution {r.resolution!r}; use a smaller resolution (or 0 for continuous values)"
                    )
            out[name] = r
    for w in caught:  # the fixed-value policy (ParamSpec.validate), once every check has passed
        warnings.warn(w.message, w.category, stacklevel=2)
    return out


def _parse_ranges(
    spec: TaskSpec, randomize: Mapping[str, Any], fixed: Mapping[str, float], fixed_by: str
) -> dict[str, RandomRange]:
    ranges: dict[str, RandomRange] = {}
    for key, bounds in randomize.items():
        try:
            p = spec.param(key)
        except EnvSpecError as exc:
            raise EnvSpecError(f"randomize: {exc}") from None
        where = f"randomize[{key!r}]"
        if p.name in ranges:
            raise EnvSpecError(f"{where}: parameter {p.name} of {spec.name} is randomized twice")
        if p.name in fixed:
            raise EnvSpecError(
                f"{where}: {p.name} is fixed to {fixed[p.name]!r} by {fixed_by}; a parameter is either fixed "
                f"or randomized, not both (randomize it on a base ID that does not fix it, e.g. {spec.base_id!r})"
            )
        if isinstance(bounds, (str, bytes)) or not isinstance(bounds, Sequence) or len(bounds) not in (2, 3):
            raise EnvSpecError(
                f"{where} must be (lo, hi) or (lo, hi, distribution) with distribution in "
                f"{', '.join(repr(d) for d in DISTRIBUTIONS)}, got {bounds!r}"
            )
        distribution = str(bounds[2]) if len(bounds) == 3 else "uniform"
        if distribution not in DISTRIBUTIONS:
            raise EnvSpecError(
                f"{where}: unknown distribution {bounds[2]!r}; valid choices: "
                + ", ".join(repr(d) for d in DISTRIBUTIONS)
            )
        values = []
        for which, raw in (("lower bound", bounds[0]), ("upper bound", bounds[1])):
            try:
                values.append(p.validate(raw, spec.name))
            except EnvSpecError as exc:
                raise EnvSpecError(f"{where} {which}: {exc}; {_physical_text(p)}") from None
        lo, hi = values
        if lo > hi:
            raise EnvSpecError(
                f"{where}: inverted range ({lo!r}, {hi!r}): the lower bound must be <= the upper bound; "
                f"{_physical_text(p)}"
            )
        if distribution == "log" and lo <= 0:
            raise EnvSpecError(f"{where}: a log-uniform range needs lo > 0, got ({lo!r}, {hi!r})")
        ranges[p.name] = RandomRange(p.name, lo, hi, distribution)
    return ranges


def _resolve_resolution(
    spec: TaskSpec, ranges: Mapping[str, RandomRange], resolution: float | Mapping[str, float] | None
) -> dict[str, float]:
    recompiled = RECOMPILED.get(spec.domain, ())
    steps = {name: (DEFAULT_RESOLUTION if name in recompiled else 0.0) for name in ranges}
    if resolution is None:
        return steps
    if isinstance(resolution, Mapping):
        given: dict[str, object] = {}
        for key, value in resolution.items():
            try:
                name = spec.param(key).name
            except EnvSpecError as exc:
                raise EnvSpecError(f"resolution: {exc}") from None
            if name not in ranges:
                raise EnvSpecError(
                    f"resolution[{key!r}]: {name} is not randomized; randomized parameters: {', '.join(ranges)}"
                )
            given[name] = value
    else:
        given = dict.fromkeys(ranges, resolution)
    for name, raw in given.items():
        try:
            step = float(raw)  # type: ignore[arg-type]
        except (TypeError, ValueError):
            step = float("nan")
        if not (math.isfinite(step) and step >= 0):
            raise EnvSpecError(
                f"resolution of {name} must be a finite number >= 0 (0: continuous), got {raw!r}"
            )
        steps[name] = step
    return steps
