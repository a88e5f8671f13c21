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

from sb3_uduc.hyperparams.problems import HyperparameterError, Problem
from sb3_uduc.hyperparams.schema import HYPERPARAMETERS, validate_hyperparams
from sb3_uduc.hyperparams.spec import Checker, HyperparameterSpec

__all__ = [
    "HYPERPARAMETERS",
    "Checker",
    "HyperparameterError",
    "HyperparameterSpec",
    "Problem",
    "validate_hyperparams",
]
