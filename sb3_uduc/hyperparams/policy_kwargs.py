"""``policy_kwargs`` as rl_zoo3 writes it (:func:`parse_policy_kwargs`), shared by the zoo configs
(:mod:`sb3_uduc.config`, which re-exports both names) and the hyperparameter checks."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

__all__ = ["ZooConfigError", "parse_policy_kwargs"]


class ZooConfigError(ValueError):
    """A config file that cannot be read, or an entry with an unknown key or a malformed value."""


def parse_policy_kwargs(value: str | Mapping[str, Any] | None) -> dict[str, Any]:
    """``policy_kwargs`` as rl_zoo3 writes it (a Python expression string) or as a mapping -> a dict.

    The string is evaluated with no builtins and only ``dict``, ``list``, ``tuple``, ``nn``/``th``/``torch``
    in scope (e.g. ``"dict(net_arch=[256, 256], activation_fn=nn.ReLU)"``).

    :param value: the raw value
    :return: policy keyword arguments
    :raises ZooConfigError: when the string does not evaluate to a mapping
    """
    if value is None:
        return {}
    if isinstance(value, Mapping):
        return dict(value)
    if not isinstance(value, str):
        raise ZooConfigError(
            f"policy_kwargs must be a mapping or a string like 'dict(net_arch=[256, 256])', got {value!r}"
        )
    import torch

    scope = {"dict": dict, "list": list, "tuple": tuple, "nn": torch.nn, "th": torch, "torch": torch}
    try:
        out = eval(value, {"__builtins__": {}}, scope)
    except Exception as exc:
        raise ZooConfigError(f"cannot evaluate policy_kwargs {value!r}: {exc}") from exc
    if not isinstance(out, Mapping):
        raise ZooConfigError(f"policy_kwargs {value!r} must evaluate to a dict, got {type(out).__name__}")
    return dict(out)
