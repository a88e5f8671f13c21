"""The error a bad hyperparameter value raises: one :class:`HyperparameterError` listing every :class:`Problem`."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, NamedTuple

__all__ = ["HyperparameterError", "Problem"]


class Problem(NamedTuple):
    """One invalid hyperparameter.

    :param key: the hyperparameter name
    :param value: the value given
    :param expected: what the key accepts (``"a number in [0, 1]"``)
    :param detail: extra explanation (``""`` when none)
    """

    key: str
    value: Any
    expected: str
    detail: str = ""

    def describe(self) -> str:
        """``gamma='high': expected a number in [0, 1]``.

        :return: the one-line description
        """
        text = f"{self.key}={self.value!r}: expected {self.expected}"
        return f"{text} ({self.detail})" if self.detail else text


class HyperparameterError(ValueError):
    """Invalid hyperparameter value(s): the message names each key, its value and what is expected.

    :param problems: the invalid hyperparameters (at least one)
    :param where: where the values came from (``"zoo entry UDUC/WalkerStand-v0@cpu in FILE"``)
    """

    def __init__(self, problems: Sequence[Problem], where: str) -> None:
        self.problems = list(problems)
        self.where = where
        if len(self.problems) == 1:
            msg = f"{where}: invalid hyperparameter {self.problems[0].describe()}"
        else:
            msg = f"{where}: invalid hyperparameters " + "; ".join(p.describe() for p in self.problems)
        super().__init__(msg)

    @property
    def key(self) -> str:
        """Name of the first invalid hyperparameter."""
        return self.problems[0].key
