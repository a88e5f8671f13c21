"""Env arguments of the model-based learners: an env ID, a gymnasium env or a VecEnv."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import gymnasium as gym
from stable_baselines3.common.vec_env import VecEnv

from sb3_uduc.guards import env_id_of

__all__ = ["env_id_of", "is_env_like", "make_env"]


def is_env_like(value: Any, policy_aliases: Mapping[str, Any]) -> bool:
    """Whether a constructor's first argument is the env (``XWithModel(env)``) rather than the policy.

    :param value: the first argument
    :param policy_aliases: the learner's policy names (``"MlpPolicy"``, ...)
    :return: ``True`` for an env, a VecEnv or a string that is not a policy name
    """
    if isinstance(value, (gym.Env, VecEnv)):
        return True
    return isinstance(value, str) and value not in policy_aliases


def make_env(env_id: str) -> gym.Env:
    """:func:`sb3_uduc.envs.make_env` (suite IDs are registered on demand).

    :param env_id: env ID
    :return: the env
    """
    from sb3_uduc.envs import make_env as _make

    return _make(env_id)
