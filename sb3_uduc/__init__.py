"""sb3-uduc: robust model-based RL for Stable-Baselines3 (the UDUC loss, MBPO for SAC/TD3/TQC/CrossQ, perturbed RWRL tasks).

Importing the package registers the ``UDUC/...`` gymnasium task IDs (gymnasium 1.x has no entry-point
plugins, so registration happens on import). Heavier parts (torch models, SACWithModel, evaluation) are
imported lazily on first attribute access so that ``import sb3_uduc`` stays cheap; ``TQCWithModel`` and
``CrossQWithModel`` need the optional ``[contrib]`` extra (sb3-contrib), imported only when they are used.
"""

from __future__ import annotations

import importlib
from typing import Any

from sb3_uduc.registry import model_based_class_names
from sb3_uduc.version import __version__

# Public name -> module that defines it (resolved lazily, see ``__getattr__``).
_LAZY: dict[str, str] = {
    "make_env": "sb3_uduc.envs",
    "parse_env_id": "sb3_uduc.envs",
    "TASKS": "sb3_uduc.envs",
    "ProbabilisticEnsemble": "sb3_uduc.dynamics",
    "EnsembleTrainer": "sb3_uduc.dynamics",
    "ModelEnv": "sb3_uduc.model_env",
    "ModelRolloutCallback": "sb3_uduc.callbacks",
    **model_based_class_names(),  # SACWithModel, TD3WithModel, TQCWithModel, CrossQWithModel (sb3_uduc.registry)
    "ModelBasedMixin": "sb3_uduc.model_based",
    "ModelOptions": "sb3_uduc.hyperparams.model_options",
    "FastSAC": "sb3_uduc.fast_sac",
    "robust_auc": "sb3_uduc.metrics",
    "tune_malloc": "sb3_uduc.allocator",
}

__all__ = ["__version__", *_LAZY]


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'sb3_uduc' has no attribute {name!r}")


def _register() -> None:
    try:
        from sb3_uduc.envs import register_envs
    except ImportError:  # pragma: no cover - only while the envs package is being written
        return
    register_envs()


_register()
