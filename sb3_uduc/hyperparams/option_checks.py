"""Checkers of the options that are more than a number or a bool (learning rate, ``ent_coef``, ``train_freq``, ...).

Each is ``check(value, convert) -> converted value`` and raises :class:`~sb3_uduc.hyperparams.conversion.Reject`
when the value does not fit (see :class:`~sb3_uduc.hyperparams.spec.HyperparameterSpec`).
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from typing import Any

from sb3_uduc.hyperparams.conversion import Reject, to_integer, to_number

__all__ = [
    "SAC_POLICIES",
    "check_action_noise",
    "check_class",
    "check_device",
    "check_ent_coef",
    "check_learning_rate",
    "check_model_hidden",
    "check_model_loss",
    "check_n_threads",
    "check_path",
    "check_policy",
    "check_policy_kwargs",
    "check_reg_coef",
    "check_rollout_schedule",
    "check_target_entropy",
    "check_termination_fn",
    "check_train_freq",
]

#: The policy names SB3's SAC accepts.
SAC_POLICIES = ("MlpPolicy", "CnnPolicy", "MultiInputPolicy")


def _loss_names() -> tuple[str, ...]:
    """The model loss names (imported on first use: the losses module needs torch)."""
    from sb3_uduc.dynamics.losses import LOSS_NAMES

    return tuple(LOSS_NAMES)


def check_model_loss(value: Any, convert: bool) -> Any:
    """A model loss name (:data:`sb3_uduc.dynamics.losses.LOSS_NAMES`).

    :param value: the value given
    :param convert: accept values that need a conversion (numeric strings, lists for tuples)
    :return: the (converted) value
    :raises Reject: when the value does not fit
    """
    names = _loss_names()
    if not isinstance(value, str) or value not in names:
        raise Reject(f"valid choices: {', '.join(names)}")
    return value


def check_learning_rate(value: Any, convert: bool) -> Any:
    """A number > 0, or a schedule callable (``progress_remaining -> rate``).

    :param value: the value given
    :param convert: accept values that need a conversion (numeric strings, lists for tuples)
    :return: the (converted) value
    :raises Reject: when the value does not fit
    """
    if callable(value) and not isinstance(value, str):
        return value
    x = to_number(value, convert)
    if x <= 0:
        raise Reject()
    return float(x) if isinstance(value, str) else value


def check_ent_coef(value: Any, convert: bool) -> Any:
    """A number > 0, ``'auto'`` or ``'auto_<initial value > 0>'``.

    :param value: the value given
    :param convert: accept values that need a conversion (numeric strings, lists for tuples)
    :return: the (converted) value
    :raises Reject: when the value does not fit
    """
    if isinstance(value, str) and value.startswith("auto"):
        if value == "auto":
            return value
        head, _, init = value.partition("_")
        if head != "auto" or not init:
            raise Reject()
        try:
            x = float(init)
        except ValueError:
            raise Reject(f"{init!r} is not a number") from None
        if not (math.isfinite(x) and x > 0):
            raise Reject("the initial value must be > 0")
        return value
    x = to_number(value, convert)
    if x <= 0:
        raise Reject()
    return float(x) if isinstance(value, str) else value


def check_target_entropy(value: Any, convert: bool) -> Any:
    """``'auto'`` or a number.

    :param value: the value given
    :param convert: accept values that need a conversion (numeric strings, lists for tuples)
    :return: the (converted) value
    :raises Reject: when the value does not fit
    """
    if value == "auto":
        return value
    x = to_number(value, convert)
    return float(x) if isinstance(value, str) else value


def check_train_freq(value: Any, convert: bool) -> Any:
    """An integer >= 1, or a pair ``(n >= 1, 'step' | 'episode')`` (also SB3's ``TrainFreq``).

    :param value: the value given
    :param convert: accept values that need a conversion (numeric strings, lists for tuples)
    :return: the (converted) value
    :raises Reject: when the value does not fit
    """
    if isinstance(value, (list, tuple)):
        if len(value) != 2:
            raise Reject("a pair needs 2 items")
        unit = getattr(value[1], "value", value[1])  # TrainFrequencyUnit enum or its string
        if unit not in ("step", "episode"):
            raise Reject(f"unit {value[1]!r} is not 'step' or 'episode'")
        n = to_integer(value[0], convert)
        if n < 1:
            raise Reject()
        if isinstance(value, tuple):  # also SB3's TrainFreq
            return value if isinstance(value[0], int) and n == value[0] else (n, value[1])
        if not convert:
            raise Reject("a list: pass a tuple")
        return (n, value[1])  # rl_zoo3 converts YAML lists the same way
    n = to_integer(value, convert)
    if n < 1:
        raise Reject()
    return n


def _int_list(value: Any, convert: bool) -> list[int]:
    """A list (or tuple) of integers >= 1."""
    if isinstance(value, (str, bytes)) or not isinstance(value, Sequence):
        raise Reject("not a list")
    out = [to_integer(v, convert) for v in value]
    if any(v < 1 for v in out):
        raise Reject()
    return out


def check_model_hidden(value: Any, convert: bool) -> Any:
    """A list (or tuple) of positive integers: the hidden layer widths.

    :param value: the value given
    :param convert: accept values that need a conversion (numeric strings, lists for tuples)
    :return: the (converted) value
    :raises Reject: when the value does not fit
    """
    out = _int_list(value, convert)
    return tuple(out) if isinstance(value, tuple) else out


def check_rollout_schedule(value: Any, convert: bool) -> Any:
    """4 numbers ``[epoch_a, epoch_b, len_a, len_b]``, ``epoch_a <= epoch_b``, lengths >= 1.

    :param value: the value given
    :param convert: accept values that need a conversion (numeric strings, lists for tuples)
    :return: the (converted) value
    :raises Reject: when the value does not fit
    """
    if isinstance(value, (str, bytes)) or not isinstance(value, Sequence) or len(value) != 4:
        raise Reject("needs 4 numbers")
    numbers_ = [to_number(v, convert) for v in value]
    epoch_a, epoch_b, len_a, len_b = (float(v) for v in numbers_)
    if epoch_b < epoch_a:
        raise Reject("epoch_a > epoch_b")
    if min(len_a, len_b) < 1:
        raise Reject("rollout lengths must be >= 1")
    out = [float(n) if isinstance(v, str) else v for n, v in zip(numbers_, value, strict=True)]
    return tuple(out) if isinstance(value, tuple) else out


def check_reg_coef(value: Any, convert: bool) -> Any:
    """A number >= 0, or a mapping ``{loss name: number >= 0}``.

    :param value: the value given
    :param convert: accept values that need a conversion (numeric strings, lists for tuples)
    :return: the (converted) value
    :raises Reject: when the value does not fit
    """
    if isinstance(value, Mapping):
        names = _loss_names()
        bad = [k for k in value if k not in names]
        if bad:
            raise Reject(f"unknown loss(es) {', '.join(map(repr, bad))}; losses: {', '.join(names)}")
        out = {}
        for k, v in value.items():
            x = to_number(v, convert)
            if x < 0:
                raise Reject(f"{k}: {v!r} is negative")
            out[k] = float(x) if isinstance(v, str) else v
        return out
    x = to_number(value, convert)
    if x < 0:
        raise Reject()
    return float(x) if isinstance(value, str) else value


def check_n_threads(value: Any, convert: bool) -> Any:
    """``'auto'`` or an integer >= 1.

    :param value: the value given
    :param convert: accept values that need a conversion (numeric strings, lists for tuples)
    :return: the (converted) value
    :raises Reject: when the value does not fit
    """
    if value == "auto":
        return value
    n = to_integer(value, convert)
    if n < 1:
        raise Reject()
    return n


def check_termination_fn(value: Any, convert: bool) -> Any:
    """``'auto'`` or a callable ``fn(next_obs) -> bool[N]``.

    :param value: the value given
    :param convert: accept values that need a conversion (numeric strings, lists for tuples)
    :return: the (converted) value
    :raises Reject: when the value does not fit
    """
    if value == "auto" or callable(value):
        return value
    raise Reject()


def check_policy(value: Any, convert: bool) -> Any:
    """A policy name (:data:`SAC_POLICIES`) or a policy class.

    :param value: the value given
    :param convert: accept values that need a conversion (numeric strings, lists for tuples)
    :return: the (converted) value
    :raises Reject: when the value does not fit
    """
    if isinstance(value, type) or (isinstance(value, str) and value in SAC_POLICIES):
        return value
    raise Reject()


def check_policy_kwargs(value: Any, convert: bool) -> Any:
    """A mapping, or (with ``convert``) a string that evaluates to one (``'dict(net_arch=[256, 256])'``).

    :param value: the value given
    :param convert: accept values that need a conversion (numeric strings, lists for tuples)
    :return: the (converted) value
    :raises Reject: when the value does not fit
    """
    if isinstance(value, Mapping):
        return value
    if isinstance(value, str) and convert:
        from sb3_uduc.hyperparams.policy_kwargs import parse_policy_kwargs

        try:
            return parse_policy_kwargs(value)
        except ValueError as exc:
            raise Reject(str(exc)) from None
    raise Reject()


def check_device(value: Any, convert: bool) -> Any:
    """A torch device, ``'auto'`` or a string torch accepts as a device.

    :param value: the value given
    :param convert: accept values that need a conversion (numeric strings, lists for tuples)
    :return: the (converted) value
    :raises Reject: when the value does not fit
    """
    import torch

    if isinstance(value, torch.device) or value == "auto":
        return value
    if not isinstance(value, str):
        raise Reject()
    try:
        torch.device(value)
    except (RuntimeError, ValueError):
        raise Reject() from None
    return value


def check_path(value: Any, convert: bool) -> Any:
    """A folder path (``str`` or ``os.PathLike``).

    :param value: the value given
    :param convert: accept values that need a conversion (numeric strings, lists for tuples)
    :return: the (converted) value
    :raises Reject: when the value does not fit
    """
    if isinstance(value, (str, os.PathLike)):
        return value
    raise Reject()


def check_class(value: Any, convert: bool) -> Any:
    """A class.

    :param value: the value given
    :param convert: accept values that need a conversion (numeric strings, lists for tuples)
    :return: the (converted) value
    :raises Reject: when the value does not fit
    """
    if isinstance(value, type):
        return value
    raise Reject()


def check_action_noise(value: Any, convert: bool) -> Any:
    """An SB3 ``ActionNoise`` instance.

    :param value: the value given
    :param convert: accept values that need a conversion (numeric strings, lists for tuples)
    :return: the (converted) value
    :raises Reject: when the value does not fit
    """
    from stable_baselines3.common.noise import ActionNoise

    if isinstance(value, ActionNoise):
        return value
    raise Reject()
