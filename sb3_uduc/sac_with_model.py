"""SACWithModel: MBPO on Stable-Baselines3's SAC -- kept here so that existing imports keep working.

The class lives in :mod:`sb3_uduc.learners.sac`, the model-based machinery it shares with ``TD3WithModel``,
``TQCWithModel`` and ``CrossQWithModel`` in :mod:`sb3_uduc.model_based`.

>>> from sb3_uduc.sac_with_model import SACWithModel, MODEL_DEFAULTS, UnknownOptionError, synthetic_buffer_path
"""

from __future__ import annotations

import inspect
import io
import pathlib

from stable_baselines3 import SAC

from sb3_uduc.learners.sac import MODEL_DEFAULTS, SACWithModel
from sb3_uduc.model_based.environment import env_id_of as _env_id_of
from sb3_uduc.model_based.environment import is_env_like as _is_env_like
from sb3_uduc.model_based.environment import make_env as _make_env
from sb3_uduc.model_based.options import NEUTRAL_KWARGS as _NEUTRAL_KWARGS
from sb3_uduc.model_based.options import ZOO_OPTIONS as _ZOO_OPTIONS
from sb3_uduc.model_based.options import UnknownOptionError
from sb3_uduc.model_based.persistence import check_saved_zip, synthetic_buffer_path
from sb3_uduc.model_based.rollouts import _POLICY_CHUNK_ROWS

__all__ = ["MODEL_DEFAULTS", "SACWithModel", "UnknownOptionError", "synthetic_buffer_path"]

_private = (_POLICY_CHUNK_ROWS, _env_id_of, _is_env_like, _make_env, _NEUTRAL_KWARGS, _ZOO_OPTIONS)


def _sac_kwarg_names() -> list[str]:
    """SB3 SAC's keyword arguments (without ``policy``, ``env``, ``_init_setup_model``)."""
    params = inspect.signature(SAC.__init__).parameters
    return [p for p in params if p not in {"self", "policy", "env", "_init_setup_model"}]


def _check_saved_zip(path: str | pathlib.Path | io.BufferedIOBase) -> None:
    """:func:`sb3_uduc.model_based.check_saved_zip` for SACWithModel."""
    check_saved_zip(path, SACWithModel)
