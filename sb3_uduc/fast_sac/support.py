"""Which SAC models the fast update supports (:func:`supports_fast_update`) and whether a model uses it."""

from __future__ import annotations

import warnings
from typing import Any

import torch as th
from gymnasium import spaces
from stable_baselines3 import SAC
from stable_baselines3.common.distributions import SquashedDiagGaussianDistribution
from stable_baselines3.common.policies import ContinuousCritic
from stable_baselines3.common.torch_layers import FlattenExtractor
from stable_baselines3.sac.policies import Actor, SACPolicy
from torch import nn

from sb3_uduc.fast_sac.networks import relu_mlp_layers
from sb3_uduc.policies import LayerNormActor, LayerNormCritic

__all__ = ["check_actor_update_interval", "fast_update_applies", "supports_fast_update", "use_fast_update"]


def supports_fast_update(algo: SAC) -> tuple[bool, str]:
    """Whether :func:`~sb3_uduc.fast_sac.update.fast_sac_train` can train this SAC, and if not, why.

    :param algo: the SAC model
    :return: ``(True, "")`` or ``(False, reason)``
    """
    policy = algo.policy
    if not isinstance(policy, SACPolicy):
        return False, f"policy {type(policy).__name__} is not a SACPolicy"
    if algo.use_sde or policy.actor.use_sde:
        return False, "gSDE (use_sde=True) is not supported"
    if not isinstance(algo.action_space, spaces.Box):
        return False, f"action space {type(algo.action_space).__name__} is not a Box"
    if isinstance(algo.observation_space, spaces.Dict):
        return False, "Dict observation spaces are not supported"
    actor, critic, critic_target = policy.actor, policy.critic, policy.critic_target
    if type(actor) not in (Actor, LayerNormActor):
        return False, f"actor {type(actor).__name__} is not SB3's Actor"
    for name, net in (("critic", critic), ("critic_target", critic_target)):
        if type(net) not in (ContinuousCritic, LayerNormCritic):
            return False, f"{name} {type(net).__name__} is not SB3's ContinuousCritic"
    if type(actor.action_dist) is not SquashedDiagGaussianDistribution:
        return False, f"action distribution {type(actor.action_dist).__name__} is not SquashedDiagGaussian"
    for name, net in (("actor", actor), ("critic", critic), ("critic_target", critic_target)):
        extractor = net.features_extractor
        if type(extractor) is not FlattenExtractor or any(True for _ in extractor.parameters()):
            return (
                False,
                f"{name} features extractor {type(extractor).__name__} is not a parameter-free FlattenExtractor",
            )
    if critic.normalize_images != actor.normalize_images:
        return False, "actor and critic preprocess observations differently (normalize_images)"
    nets: list[tuple[str, nn.Module]] = [
        ("actor.latent_pi", actor.latent_pi),
        ("actor.mu", actor.mu),
        ("actor.log_std", actor.log_std),
    ]
    nets += [(f"critic.qf{i}", q) for i, q in enumerate(critic.q_networks)]
    nets += [(f"critic_target.qf{i}", q) for i, q in enumerate(critic_target.q_networks)]
    for name, net in nets:
        if relu_mlp_layers(net) is None:
            return False, f"{name} is not a Linear/ReLU MLP (LayerNorm optional)"
    for name, head in (("actor.mu", actor.mu), ("actor.log_std", actor.log_std)):
        if type(head) is not nn.Linear:
            return False, f"{name} is not an nn.Linear"
    shapes = [p.shape for p in critic.parameters()]
    if len(critic.q_networks) == 0 or shapes != [p.shape for p in critic_target.parameters()]:
        return False, "critic and critic_target differ in architecture"
    if any(p.dtype != th.float32 for p in policy.parameters()):
        return False, "only float32 parameters are supported"
    return True, ""


def fast_update_applies(algo: Any) -> bool:
    """Whether ``algo``'s gradient steps are the fast update: its ``fast_update`` flag is on and
    :func:`supports_fast_update` agrees (no warning; :func:`use_fast_update` is the one that warns).

    :param algo: any SB3 algorithm (``False`` without a ``fast_update`` attribute)
    :return: whether the fast update runs
    """
    return bool(getattr(algo, "fast_update", False)) and supports_fast_update(algo)[0]


def use_fast_update(algo: SAC) -> bool:
    """Whether ``algo.train()`` should run :func:`~sb3_uduc.fast_sac.update.fast_sac_train`: its ``fast_update`` flag is on and
    :func:`supports_fast_update` agrees. The first refusal warns once (``RuntimeWarning``, naming the reason).

    :param algo: a SAC (``FastSAC``, ``SACWithModel``, ...) with a ``fast_update`` attribute
    :return: True to use the fast update, False for SB3's ``SAC.train()``
    """
    if not getattr(algo, "fast_update", False):
        return False
    ok, reason = supports_fast_update(algo)
    if not ok and not getattr(algo, "_fast_update_warned", False):
        warnings.warn(
            f"{type(algo).__name__}: falling back to SB3's SAC.train(): {reason}",
            RuntimeWarning,
            stacklevel=3,
        )
        algo._fast_update_warned = True  # type: ignore[attr-defined]
    return ok


def check_actor_update_interval(algo: SAC) -> None:
    """Refuse ``actor_update_interval > 1`` where the fast update does not run (SB3's ``SAC.train()`` updates
    the actor at every gradient step and cannot skip it).

    :param algo: a SAC with an ``actor_update_interval`` attribute (default 1)
    :raises ValueError: for an interval that is not a positive int, or one > 1 without the fast update
    """
    interval = getattr(algo, "actor_update_interval", 1)
    if isinstance(interval, bool) or not isinstance(interval, int) or interval < 1:
        raise ValueError(f"actor_update_interval must be an integer >= 1, got {interval!r}")
    if interval == 1:
        return
    if not getattr(algo, "fast_update", False):
        raise ValueError(
            f"actor_update_interval={interval} needs the fast update (fast_update=True); SB3's SAC.train() "
            "updates the actor at every gradient step"
        )
    ok, reason = supports_fast_update(algo)
    if not ok:
        raise ValueError(
            f"actor_update_interval={interval} needs the fast update, which does not support this model: {reason}"
        )
