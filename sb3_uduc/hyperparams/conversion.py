"""Conversion of hyperparameter values: numeric strings to numbers, integral floats to ints, never bools.

The checkers of :mod:`sb3_uduc.hyperparams.spec` and :mod:`sb3_uduc.hyperparams.option_checks` build on these;
a value that does not fit raises :class:`Reject`, which :func:`~sb3_uduc.hyperparams.validate_hyperparams`
turns into a :class:`~sb3_uduc.hyperparams.HyperparameterError`.
"""

from __future__ import annotations

import math
import numbers
from typing import Any

__all__ = ["NONE_STRINGS", "Reject", "is_bool", "to_integer", "to_number"]


class Reject(Exception):
    """Raised by a checker: the value does not fit.

    :param detail: why, for the message (``""``: the expected text says it all)
    """

    def __init__(self, detail: str = "") -> None:
        super().__init__(detail)
        self.detail = detail


def is_bool(value: Any) -> bool:
    """Whether a value is a bool (also ``numpy.bool_``, recognised without importing numpy).

    :param value: the value
    :return: True for ``True``/``False`` and numpy bools
    """
    return isinstance(value, bool) or type(value).__name__ == "bool_"  # numpy.bool_ without importing numpy


def to_number(value: Any, convert: bool) -> float | int:
    """A finite real number (numeric strings when ``convert``), never a bool.

    :param value: the value
    :param convert: accept numeric strings (``"1e-3"`` -> ``0.001``)
    :return: the number (an ``int`` for an integer string)
    :raises Reject: for anything else
    """
    if is_bool(value):
        raise Reject("a bool is not a number")
    if isinstance(value, str):
        if not convert:
            raise Reject("a string, not a number")
        text = value.strip()
        try:
            out: float | int = int(text)
        except ValueError:
            try:
                out = float(text)
            except ValueError:
                raise Reject() from None
    elif isinstance(value, numbers.Real):
        out = value  # type: ignore[assignment]
    else:
        raise Reject()
    if not math.isfinite(float(out)):
        raise Reject("not finite")
    return out


def to_integer(value: Any, convert: bool) -> int:
    """An integer (integral floats and numeric strings when ``convert``), never a bool.

    :param value: the value
    :param convert: accept integral floats (``1e6``) and numeric strings (``"256"``)
    :return: the integer
    :raises Reject: for anything else
    """
    number = to_number(value, convert)
    if isinstance(number, numbers.Integral):
        return int(number)
    if convert and float(number).is_integer():
        return int(number)
    raise Reject("not an integer")


#: Strings read as ``None`` for options that accept it (``--hyperparams model_max_steps=None``: YAML reads
#: ``None`` as a string, only ``null`` / ``~`` as None).
NONE_STRINGS = ("None", "none", "null", "Null", "NULL", "~")
