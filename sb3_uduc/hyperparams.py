"""Hyperparameter schema: every known option of the learners, checked by key before any env step.

The options of SB3's SAC and TD3, sb3-contrib's TQC and CrossQ, the model-based learners
(:class:`~sb3_uduc.SACWithModel`, ``TD3WithModel``, ``TQCWithModel``, ``CrossQWithModel``) and
:class:`~sb3_uduc.fast_sac.FastSAC`. :func:`validate_hyperparams` is called by every entry point -- keyword
arguments of those classes, zoo YAML entries
(:func:`sb3_uduc.config.load_zoo_config`), ``train --hyperparams`` and the sweep's presets, YAML configs and
``eval --hyperparams``. A bad value gives one :class:`HyperparameterError` naming the key, the value, what is
expected and where the value came from, instead of a traceback from deep inside SB3 or torch after data
collection.

Numeric strings are accepted and converted: YAML 1.1 (PyYAML, which rl_zoo3 uses) reads ``1e-3`` (no dot) as
the *string* ``"1e-3"``, so ``learning_rate: 1e-3`` and ``batch_size: "256"`` become ``0.001`` and ``256``.
Booleans are never accepted as numbers; integer options accept integral floats (``buffer_size: 1e6``).
With ``convert=False`` (used where the caller cannot pass converted values on, e.g. :class:`FastSAC`'s
explicit parameters) such values are refused instead.

>>> validate_hyperparams({"learning_rate": "1e-3", "batch_size": "256"})
{'learning_rate': 0.001, 'batch_size': 256}
"""

from __future__ import annotations

import math
import numbers
import os
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

__all__ = [
    "HYPERPARAMETERS",
    "HyperparameterError",
    "HyperparameterSpec",
    "Problem",
    "validate_hyperparams",
]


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


class _Reject(Exception):
    """Raised by a checker: the value does not fit (``detail`` optional)."""

    def __init__(self, detail: str = "") -> None:
        super().__init__(detail)
        self.detail = detail


#: ``check(value, convert) -> converted value``; raises :class:`_Reject`.
Checker = Callable[[Any, bool], Any]


@dataclass(frozen=True)
class HyperparameterSpec:
    """What one hyperparameter accepts.

    :param expected: human-readable description used in error messages (``"an integer >= 1"``)
    :param check: ``check(value, convert)``: returns the (converted) value or raises an internal rejection
    """

    expected: str
    check: Checker


# ----------------------------------------------------------------------------------------------- numbers
def _is_bool(value: Any) -> bool:
    return isinstance(value, bool) or type(value).__name__ == "bool_"  # numpy.bool_ without importing numpy


def _number(value: Any, convert: bool) -> float | int:
    """A finite real number (numeric strings when ``convert``), never a bool."""
    if _is_bool(value):
        raise _Reject("a bool is not a number")
    if isinstance(value, str):
        if not convert:
            raise _Reject("a string, not a number")
        text = value.strip()
        try:
            out: float | int = int(text)
        except ValueError:
            try:
                out = float(text)
            except ValueError:
                raise _Reject() from None
    elif isinstance(value, numbers.Real):
        out = value  # type: ignore[assignment]
    else:
        raise _Reject()
    if not math.isfinite(float(out)):
        raise _Reject("not finite")
    return out


def _integer(value: Any, convert: bool) -> int:
    """An integer (integral floats and numeric strings when ``convert``), never a bool."""
    number = _number(value, convert)
    if isinstance(number, numbers.Integral):
        return int(number)
    if convert and float(number).is_integer():
        return int(number)
    raise _Reject("not an integer")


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


#: Strings read as ``None`` for options that accept it (``--hyperparams model_max_steps=None``: YAML reads
#: ``None`` as a string, only ``null`` / ``~`` as None).
_NONE_STRINGS = ("None", "none", "null", "Null", "NULL", "~")


def _with_none(text: str, checker: Checker, none: bool, none_means: str = "") -> HyperparameterSpec:
    if not none:
        return HyperparameterSpec(text, checker)

    def check(value: Any, convert: bool) -> Any:
        if value is None or (convert and isinstance(value, str) and value.strip() in _NONE_STRINGS):
            return None
        return checker(value, convert)

    suffix = f" ({none_means})" if none_means else ""
    return HyperparameterSpec(f"{text}, or None{suffix}", check)


def _float(
    lo: float | None = None,
    hi: float | None = None,
    lo_open: bool = False,
    hi_open: bool = False,
    none: bool = False,
    none_means: str = "",
) -> HyperparameterSpec:
    rng = _range_text(lo, hi, lo_open, hi_open)

    def check(value: Any, convert: bool) -> Any:
        x = _number(value, convert)
        if not _in_range(float(x), lo, hi, lo_open, hi_open):
            raise _Reject()
        return float(x) if isinstance(value, str) else value

    return _with_none(f"a number {rng}".strip(), check, none, none_means)


def _int(
    lo: int | None = None,
    also: tuple[int, ...] = (),
    also_means: str = "",
    none: bool = False,
    none_means: str = "",
) -> HyperparameterSpec:
    text = f"an integer {_range_text(lo, None, False, False)}".strip()
    if also:
        text += ", or " + " / ".join(str(a) for a in also) + (f" ({also_means})" if also_means else "")

    def check(value: Any, convert: bool) -> Any:
        n = _integer(value, convert)
        if n in also or lo is None or n >= lo:
            return n
        raise _Reject()

    return _with_none(text, check, none, none_means)


def _bool() -> HyperparameterSpec:
    def check(value: Any, convert: bool) -> Any:
        if not _is_bool(value):
            raise _Reject()
        return bool(value)

    return HyperparameterSpec("a bool (true / false)", check)


def _mapping(none: bool = True) -> HyperparameterSpec:
    def check(value: Any, convert: bool) -> Any:
        if not isinstance(value, Mapping):
            raise _Reject()
        return value

    return _with_none("a mapping (dict) of keyword arguments", check, none)


# ------------------------------------------------------------------------------------- special options
_SAC_POLICIES = ("MlpPolicy", "CnnPolicy", "MultiInputPolicy")


def _loss_names() -> tuple[str, ...]:
    from sb3_uduc.dynamics.losses import LOSS_NAMES

    return tuple(LOSS_NAMES)


def _check_model_loss(value: Any, convert: bool) -> Any:
    names = _loss_names()
    if not isinstance(value, str) or value not in names:
        raise _Reject()
    return value


def _check_learning_rate(value: Any, convert: bool) -> Any:
    if callable(value) and not isinstance(value, str):
        return value
    x = _number(value, convert)
    if x <= 0:
        raise _Reject()
    return float(x) if isinstance(value, str) else value


def _check_ent_coef(value: Any, convert: bool) -> Any:
    if isinstance(value, str) and value.startswith("auto"):
        if value == "auto":
            return value
        head, _, init = value.partition("_")
        if head != "auto" or not init:
            raise _Reject()
        try:
            x = float(init)
        except ValueError:
            raise _Reject(f"{init!r} is not a number") from None
        if not (math.isfinite(x) and x > 0):
            raise _Reject("the initial value must be > 0")
        return value
    x = _number(value, convert)
    if x <= 0:
        raise _Reject()
    return float(x) if isinstance(value, str) else value


def _check_target_entropy(value: Any, convert: bool) -> Any:
    if value == "auto":
        return value
    x = _number(value, convert)
    return float(x) if isinstance(value, str) else value


def _check_train_freq(value: Any, convert: bool) -> Any:
    if isinstance(value, (list, tuple)):
        if len(value) != 2:
            raise _Reject("a pair needs 2 items")
        unit = getattr(value[1], "value", value[1])  # TrainFrequencyUnit enum or its string
        if unit not in ("step", "episode"):
            raise _Reject(f"unit {value[1]!r} is not 'step' or 'episode'")
        n = _integer(value[0], convert)
        if n < 1:
            raise _Reject()
        if isinstance(value, tuple):  # also SB3's TrainFreq
            return value if isinstance(value[0], int) and n == value[0] else (n, value[1])
        if not convert:
            raise _Reject("a list: pass a tuple")
        return (n, value[1])  # rl_zoo3 converts YAML lists the same way
    n = _integer(value, convert)
    if n < 1:
        raise _Reject()
    return n


def _int_list(value: Any, convert: bool) -> list[int]:
    if isinstance(value, (str, bytes)) or not isinstance(value, Sequence):
        raise _Reject("not a list")
    out = [_integer(v, convert) for v in value]
    if any(v < 1 for v in out):
        raise _Reject()
    return out


def _check_model_hidden(value: Any, convert: bool) -> Any:
    out = _int_list(value, convert)
    return tuple(out) if isinstance(value, tuple) else out


def _check_rollout_schedule(value: Any, convert: bool) -> Any:
    if isinstance(value, (str, bytes)) or not isinstance(value, Sequence) or len(value) != 4:
        raise _Reject("needs 4 numbers")
    numbers_ = [_number(v, convert) for v in value]
    epoch_a, epoch_b, len_a, len_b = (float(v) for v in numbers_)
    if epoch_b < epoch_a:
        raise _Reject("epoch_a > epoch_b")
    if min(len_a, len_b) < 1:
        raise _Reject("rollout lengths must be >= 1")
    out = [float(n) if isinstance(v, str) else v for n, v in zip(numbers_, value, strict=True)]
    return tuple(out) if isinstance(value, tuple) else out


def _check_reg_coef(value: Any, convert: bool) -> Any:
    if isinstance(value, Mapping):
        names = _loss_names()
        bad = [k for k in value if k not in names]
        if bad:
            raise _Reject(f"unknown loss(es) {', '.join(map(repr, bad))}; losses: {', '.join(names)}")
        out = {}
        for k, v in value.items():
            x = _number(v, convert)
            if x < 0:
                raise _Reject(f"{k}: {v!r} is negative")
            out[k] = float(x) if isinstance(v, str) else v
        return out
    x = _number(value, convert)
    if x < 0:
        raise _Reject()
    return float(x) if isinstance(value, str) else value


def _check_n_threads(value: Any, convert: bool) -> Any:
    if value == "auto":
        return value
    n = _integer(value, convert)
    if n < 1:
        raise _Reject()
    return n


def _check_termination_fn(value: Any, convert: bool) -> Any:
    if value == "auto" or callable(value):
        return value
    raise _Reject()


def _check_policy(value: Any, convert: bool) -> Any:
    if isinstance(value, type) or (isinstance(value, str) and value in _SAC_POLICIES):
        return value
    raise _Reject()


def _check_policy_kwargs(value: Any, convert: bool) -> Any:
    if isinstance(value, Mapping):
        return value
    if isinstance(value, str) and convert:
        from sb3_uduc.config import parse_policy_kwargs

        try:
            return parse_policy_kwargs(value)
        except ValueError as exc:
            raise _Reject(str(exc)) from None
    raise _Reject()


def _check_device(value: Any, convert: bool) -> Any:
    import torch

    if isinstance(value, torch.device) or value == "auto":
        return value
    if not isinstance(value, str):
        raise _Reject()
    try:
        torch.device(value)
    except (RuntimeError, ValueError):
        raise _Reject() from None
    return value


def _check_path(value: Any, convert: bool) -> Any:
    if isinstance(value, (str, os.PathLike)):
        return value
    raise _Reject()


def _check_class(value: Any, convert: bool) -> Any:
    if isinstance(value, type):
        return value
    raise _Reject()


def _check_action_noise(value: Any, convert: bool) -> Any:
    from stable_baselines3.common.noise import ActionNoise

    if isinstance(value, ActionNoise):
        return value
    raise _Reject()


def _spec(expected: str, check: Checker, none: bool = False, none_means: str = "") -> HyperparameterSpec:
    return _with_none(expected, check, none, none_means)


_POSITIVE_INT = _int(1)

#: The known hyperparameters: the constructor arguments of SB3's SAC and TD3 and sb3-contrib's TQC and CrossQ,
#: the model options (:data:`sb3_uduc.model_based.COMMON_MODEL_DEFAULTS` and the learner-specific ones),
#: FastSAC's extras, and the zoo keys ``policy`` and ``n_timesteps``. Other keys are left to the callers'
#: unknown-key checks.
HYPERPARAMETERS: dict[str, HyperparameterSpec] = {
    # --- zoo meta keys
    "policy": _spec(f"a policy name ({', '.join(_SAC_POLICIES)}) or a policy class", _check_policy),
    "n_timesteps": _int(1, none=True, none_means="the zoo entry's / learn()'s default"),
    # --- SB3 SAC
    "learning_rate": _spec(
        "a number > 0 or a schedule callable (progress_remaining -> rate)", _check_learning_rate
    ),
    "buffer_size": _POSITIVE_INT,
    "learning_starts": _int(0),
    "batch_size": _POSITIVE_INT,
    "tau": _float(0.0, 1.0, lo_open=True),
    "gamma": _float(0.0, 1.0),
    "train_freq": _spec("an integer >= 1, or a pair [n >= 1, 'step' | 'episode']", _check_train_freq),
    "gradient_steps": _int(1, also=(-1,), also_means="as many as env steps collected"),
    "action_noise": _spec("an ActionNoise instance", _check_action_noise, none=True),
    "replay_buffer_class": _spec("a replay buffer class", _check_class, none=True),
    "replay_buffer_kwargs": _mapping(),
    "optimize_memory_usage": _bool(),
    "n_steps": _POSITIVE_INT,
    "ent_coef": _spec(
        "a number > 0, 'auto' or 'auto_<initial value > 0>' (e.g. 'auto_1.0')", _check_ent_coef
    ),
    "target_update_interval": _POSITIVE_INT,
    "target_entropy": _spec("'auto' or a number", _check_target_entropy),
    "use_sde": _bool(),
    "sde_sample_freq": _int(1, also=(-1,), also_means="only at the start of each rollout"),
    "use_sde_at_warmup": _bool(),
    "stats_window_size": _POSITIVE_INT,
    "tensorboard_log": _spec("a folder path", _check_path, none=True),
    "policy_kwargs": _spec(
        "a dict, or a string like 'dict(net_arch=[256, 256])' that evaluates to one",
        _check_policy_kwargs,
        none=True,
    ),
    "verbose": _int(0),
    "seed": _int(0, none=True),
    "device": _spec("a torch device ('auto', 'cpu', 'cuda', 'cuda:0', ...)", _check_device),
    # --- TD3 / CrossQ / TQC
    "policy_delay": _POSITIVE_INT,
    "target_policy_noise": _float(0.0),
    "target_noise_clip": _float(0.0),
    "top_quantiles_to_drop_per_net": _int(0),
    # --- FastSAC / SACWithModel extras
    "ent_coef_lr": _float(0.0, lo_open=True, none=True, none_means="use learning_rate"),
    "fast_update": _bool(),
    "n_threads": _spec("'auto' or an integer >= 1", _check_n_threads, none=True, none_means="leave torch's"),
    "exploration_noise": _float(0.0, none=True, none_means="no exploration noise"),
    # --- SACWithModel model options
    "model_loss": _spec("a model loss name (valid choices: nll, l2, fdiv, uduc)", _check_model_loss),
    "ensemble_size": _POSITIVE_INT,
    "model_hidden": _spec(
        "a list of positive integers (hidden layer widths, e.g. [200, 200])", _check_model_hidden
    ),
    "model_lr": _float(0.0, lo_open=True),
    "model_batch_size": _POSITIVE_INT,
    "model_train_freq": _POSITIVE_INT,
    "model_max_epochs": _int(1, none=True, none_means="holdout early stopping only"),
    "model_max_steps": _int(1, none=True, none_means="no cap"),
    "rollouts_per_step": _POSITIVE_INT,
    "rollout_schedule": _spec(
        "4 numbers [epoch_a, epoch_b, len_a, len_b] with epoch_a <= epoch_b and lengths >= 1",
        _check_rollout_schedule,
    ),
    "epoch_length": _POSITIVE_INT,
    "real_ratio": _float(0.0, 1.0),
    "retain_epochs": _float(0.0, lo_open=True),
    "synthetic_buffer_size": _int(1, none=True, none_means="the retain_epochs rule"),
    "reg_coef": _spec(
        "a number >= 0 or a mapping {loss: number >= 0} (losses nll, l2, fdiv, uduc)",
        _check_reg_coef,
        none=True,
        none_means="Table 5",
    ),
    "uduc_tau": _float(0.0, lo_open=True),
    "target_rho": _float(0.0, 1.0, none=True, none_means="the trainer's default"),
    "self_regularization": _bool(),
    "rollout_use_target": _bool(),
    "rollout_deterministic": _bool(),
    "rollout_bound_margin": _float(0.0, none=True, none_means="cut only non-finite predictions"),
    "termination_fn": _spec("'auto' or a callable fn(next_obs) -> bool[N]", _check_termination_fn, none=True),
    "model_kwargs": _mapping(),
    "trainer_kwargs": _mapping(),
}


def validate_hyperparams(
    kwargs: Mapping[str, Any], where: str = "keyword argument", convert: bool = True
) -> dict[str, Any]:
    """Check every known hyperparameter of ``kwargs`` and return a converted copy.

    Conversions (only with ``convert``): numeric strings -> numbers (``"1e-3"`` -> ``0.001``, ``"256"`` ->
    ``256``), integral floats -> ints for integer options (``1e6`` -> ``1000000``), ``train_freq`` lists ->
    tuples, ``policy_kwargs`` strings evaluated (:func:`sb3_uduc.config.parse_policy_kwargs`). Booleans are never
    numbers. Keys not in :data:`HYPERPARAMETERS` are copied unchanged (the callers check unknown keys).

    :param kwargs: hyperparameters by name
    :param where: where they came from, for the message (``"zoo entry UDUC/WalkerStand-v0@cpu in FILE"``,
        ``"--hyperparams"``, ``"SACWithModel keyword argument"``)
    :param convert: apply the conversions above; ``False`` refuses values that would need one
    :return: a new dict with the same keys
    :raises HyperparameterError: (a ``ValueError``) naming every invalid key, its value and what it accepts
    """
    out = dict(kwargs)
    problems: list[Problem] = []
    for key, value in kwargs.items():
        spec = HYPERPARAMETERS.get(key)
        if spec is None:
            continue
        try:
            out[key] = spec.check(value, convert)
        except _Reject as rej:
            problems.append(Problem(key, value, spec.expected, rej.detail))
    if problems:
        raise HyperparameterError(problems, where)
    return out
