"""The errors and warnings of the suite's input validation, and the helpers of their messages.

A bad task ID, task name, parameter name or value raises :class:`EnvSpecError` (a ``ValueError``) naming the
valid choices, with "did you mean" suggestions (:func:`close_matches`, :func:`did_you_mean`).
"""

from __future__ import annotations

import difflib
import numbers
from collections.abc import Iterable

import numpy as np

__all__ = [
    "EnvSpecError",
    "EnvSpecTypeError",
    "OutOfTestRangeWarning",
    "close_matches",
    "did_you_mean",
    "require_real",
]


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
