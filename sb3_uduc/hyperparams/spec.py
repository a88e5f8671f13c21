"""What one hyperparameter accepts (:class:`HyperparameterSpec`) and the builders of the common kinds.

Numbers in a range, integers (with extra allowed values), bools, mappings, each optionally also ``None``.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

from sb3_uduc.hyperparams.conversion import NONE_STRINGS, Reject, is_bool, to_integer, to_number

__all__ = [
    "Checker",
    "HyperparameterSpec",
    "bool_spec",
    "float_spec",
    "int_spec",
    "mapping_spec",
    "option_spec",
    "with_none",
]

#: ``check(value, convert) -> converted value``; raises :class:`Reject`.
Checker = Callable[[Any, bool], Any]


@dataclass(frozen=True)
class HyperparameterSpec:
    """What one hyperparameter accepts.

    :param expected: human-readable description used in error messages (``"an integer >= 1"``)
    :param check: ``check(value, convert)``: returns the (converted) value or raises an internal rejection
    """

    expected: str
    check: Checker


def _range_text(lo: float | None, hi: float | None, lo_open: bool, hi_open: bool) -> str:
    if lo is not None and hi is not None:
        return f"in {'(' if lo_open else '['}{lo:g}, {hi:g}{')' if hi_open else ']'}"
    if lo is not None:
        return f"{'>' if lo_open else '>='} {lo:g}"
    if hi is not None:
        return f"{'<' if hi_open else '<='} {hi:g}"
    return ""


def _in_range(x: float, lo: float | None, hi: float | None, lo_open: bool, hi_open: bool) -> bool:
    if lo is not None and (x <= lo if lo_open else x < lo):
        return False
    return not (hi is not None and (x >= hi if hi_open else x > hi))


def with_none(text: str, checker: Checker, none: bool, none_means: str = "") -> HyperparameterSpec:
    """A spec from a description and a checker, optionally also accepting ``None`` (and, with conversion, the
    strings of :data:`~sb3_uduc.hyperparams.conversion.NONE_STRINGS`).

    :param text: what the values accept (``"a number >= 0"``)
    :param checker: ``check(value, convert) -> converted value``
    :param none: also accept ``None``
    :param none_means: what ``None`` means, appended to the description
    :return: the spec
    """
    if not none:
        return HyperparameterSpec(text, checker)

    def check(value: Any, convert: bool) -> Any:
        if value is None or (convert and isinstance(value, str) and value.strip() in NONE_STRINGS):
            return None
        return checker(value, convert)

    suffix = f" ({none_means})" if none_means else ""
    return HyperparameterSpec(f"{text}, or None{suffix}", check)


def float_spec(
    lo: float | None = None,
    hi: float | None = None,
    lo_open: bool = False,
    hi_open: bool = False,
    none: bool = False,
    none_means: str = "",
) -> HyperparameterSpec:
    """A real number in a range (numeric strings become floats when converting).

    :param lo: lower bound (``None``: none)
    :param hi: upper bound (``None``: none)
    :param lo_open: exclude ``lo``
    :param hi_open: exclude ``hi``
    :param none: also accept ``None``
    :param none_means: what ``None`` means
    :return: the spec
    """
    rng = _range_text(lo, hi, lo_open, hi_open)

    def check(value: Any, convert: bool) -> Any:
        x = to_number(value, convert)
        if not _in_range(float(x), lo, hi, lo_open, hi_open):
            raise Reject()
        return float(x) if isinstance(value, str) else value

    return with_none(f"a number {rng}".strip(), check, none, none_means)


def int_spec(
    lo: int | None = None,
    also: tuple[int, ...] = (),
    also_means: str = "",
    none: bool = False,
    none_means: str = "",
) -> HyperparameterSpec:
    """An integer >= ``lo`` (integral floats and numeric strings become ints when converting).

    :param lo: lowest accepted value (``None``: no bound)
    :param also: other accepted values (``-1``)
    :param also_means: what they mean
    :param none: also accept ``None``
    :param none_means: what ``None`` means
    :return: the spec
    """
    text = f"an integer {_range_text(lo, None, False, False)}".strip()
    if also:
        text += ", or " + " / ".join(str(a) for a in also) + (f" ({also_means})" if also_means else "")

    def check(value: Any, convert: bool) -> Any:
        n = to_integer(value, convert)
        if n in also or lo is None or n >= lo:
            return n
        raise Reject()

    return with_none(text, check, none, none_means)


def bool_spec() -> HyperparameterSpec:
    """A bool (never a number or a string).

    :return: the spec
    """

    def check(value: Any, convert: bool) -> Any:
        if not is_bool(value):
            raise Reject()
        return bool(value)

    return HyperparameterSpec("a bool (true / false)", check)


def mapping_spec(none: bool = True) -> HyperparameterSpec:
    """A mapping of keyword arguments.

    :param none: also accept ``None``
    :return: the spec
    """

    def check(value: Any, convert: bool) -> Any:
        if not isinstance(value, Mapping):
            raise Reject()
        return value

    return with_none("a mapping (dict) of keyword arguments", check, none)


def option_spec(
    expected: str, check: Checker, none: bool = False, none_means: str = ""
) -> HyperparameterSpec:
    """:func:`with_none` for an option with its own checker (:mod:`sb3_uduc.hyperparams.option_checks`).

    :param expected: what the option accepts
    :param check: its checker
    :param none: also accept ``None``
    :param none_means: what ``None`` means
    :return: the spec
    """
    return with_none(expected, check, none, none_means)
