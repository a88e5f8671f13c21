"""The specification types of the suite: :class:`ParamSpec` (one perturbable parameter) and :class:`TaskSpec`
(one task), with the suite's naming constants and test-range conventions."""

from __future__ import annotations

import math
import warnings
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from sb3_uduc.envs.specs.errors import (
    EnvSpecError,
    OutOfTestRangeWarning,
    close_matches,
    did_you_mean,
    require_real,
)

__all__ = [
    "DEFAULT_RANGE_CONVENTION",
    "GRID_SIZE",
    "NAMESPACE",
    "RANGE_CONVENTIONS",
    "SIGNIFICANT_DIGITS",
    "VERSION",
    "ParamSpec",
    "TaskSpec",
    "canonical_value",
    "format_value",
]

#: Namespace and version of the suite's gymnasium IDs (``UDUC/<Task>...-v0``).
NAMESPACE = "UDUC"
VERSION = "v0"

#: Number of values per parameter in the paper's test grid (Table 1: ``linspace(lo, hi, 20)``).
GRID_SIZE = 20

#: Test-range conventions for the humanoid's contact friction and joint damping (see README "Tasks"):
#: ``"paper"`` = Table 1 as printed, ``"rwrl"`` = the RWRL suite's default perturbation ranges.
RANGE_CONVENTIONS = ("paper", "rwrl")
DEFAULT_RANGE_CONVENTION = "paper"


#: Significant digits kept in the value of an ID (``format_value``).
SIGNIFICANT_DIGITS = 5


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

    def format_id(self, params: Mapping[str, float] | None = None) -> str:
        """Canonical env ID of this task with perturbed parameters (:func:`~sb3_uduc.envs.specs.env_ids.format_env_id`).

        Parameters are written in the task's canonical order with :func:`format_value`; every given parameter
        is written, even at its nominal value.

        :param params: full or short parameter name -> value (validated: bad names/values raise)
        :return: e.g. ``"UDUC/WalkerWalk-thigh0.3-friction1.2-v0"``
        """
        full = self.validate_params(params or {})
        parts = "".join(f"-{self.params[name].short}{format_value(v)}" for name, v in full.items())
        return f"{NAMESPACE}/{self.name}{parts}-{VERSION}"

    def merge_id_params(
        self, params: Mapping[str, object], id_params: Mapping[str, float] | None
    ) -> dict[str, float]:
        """Validate an env's keyword parameters against the parameters its env ID fixes.

        A registered perturbed ID (``UDUC/WalkerStand-thigh0.4-v0``) passes its values to the env both as
        keywords and as ``id_params`` (an out-of-test-range value of the ID warned when the ID was parsed, so it
        does not warn again here); ``gymnasium.make(id, thigh_length=0.3)`` overwrites the keyword but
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
            # a value the ID fixes was warned about when the ID was parsed (registration); warn only once
            fvalue = p.validate(value, self.name, warn_out_of_range=p.name not in fixed)
            if p.name in fixed and canonical_value(fvalue) != fixed[p.name]:
                rest = {k: v for k, v in fixed.items() if k != p.name}
                with warnings.catch_warnings():  # the values were validated (and warned about) already
                    warnings.simplefilter("ignore", OutOfTestRangeWarning)
                    this_id = self.format_id(fixed)
                    in_id = self.format_id({**fixed, p.name: fvalue})
                    free_id = self.format_id(rest)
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
