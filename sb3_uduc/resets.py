"""Periodic resets of the SAC networks (``reset_interval``): the primacy-bias remedy of SR-SAC.

Every ``reset_interval`` env steps the actor, the critics and their targets get fresh initial weights, their
Adam states and the entropy temperature start over, and the replay buffers (and a model-based learner's
dynamics model) are kept: Nikishin et al. 2022 (https://arxiv.org/abs/2205.07802), D'Oro et al. 2023
(https://openreview.net/forum?id=OpC-9aBBVJe).
"""

from __future__ import annotations

import math

import torch as th
from stable_baselines3 import SAC

__all__ = ["check_reset_interval", "maybe_reset_sac", "reset_sac"]


def check_reset_interval(value: object) -> None:
    """:raises ValueError: unless ``value`` is None or an integer >= 1"""
    if value is not None and (isinstance(value, bool) or not isinstance(value, int) or value < 1):
        raise ValueError(f"reset_interval must be None or an integer >= 1 (env steps), got {value!r}")


def reset_sac(algo: SAC) -> None:
    """Give the actor and critics fresh weights (targets = critics), clear their Adam states, and put the
    temperature and its Adam state back to the start.

    :param algo: a SAC (``FastSAC``, ``SACWithModel``)
    """
    fresh = algo.policy_class(  # type: ignore[operator]
        algo.observation_space, algo.action_space, algo.lr_schedule, **algo.policy_kwargs
    ).to(algo.device)
    algo.policy.load_state_dict(fresh.state_dict())
    for optimizer in (algo.actor.optimizer, algo.critic.optimizer):
        optimizer.state.clear()
    if algo.log_ent_coef is not None and algo.ent_coef_optimizer is not None:
        init = 1.0
        if isinstance(algo.ent_coef, str) and "_" in algo.ent_coef:
            init = float(algo.ent_coef.split("_")[1])
        with th.no_grad():
            algo.log_ent_coef.fill_(math.log(init))
        algo.ent_coef_optimizer.state.clear()


def maybe_reset_sac(algo: SAC) -> bool:
    """Reset (:func:`reset_sac`) when ``algo.num_timesteps`` has passed the next multiple of
    ``algo.reset_interval``; the count is kept in ``algo._n_resets`` (saved with the model).

    :param algo: a SAC with ``reset_interval`` (None: never)
    :return: whether it reset
    """
    interval = getattr(algo, "reset_interval", None)
    if not interval:
        return False
    due = algo.num_timesteps // int(interval)
    if due <= getattr(algo, "_n_resets", 0):
        return False
    reset_sac(algo)
    algo._n_resets = due  # type: ignore[attr-defined]
    algo.logger.record("train/n_resets", due)
    return True
