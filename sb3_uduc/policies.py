"""SB3's SAC policy with optional LayerNorm in the critics and the actor (``policy_kwargs``).

LayerNorm after every hidden ``Linear`` (before the activation) is what RLPD, BRO and SimBa use to keep many
critic updates per env step stable (Ball et al. 2023, https://arxiv.org/abs/2302.02948). The layers come from
SB3's own ``create_mlp(post_linear_modules=[nn.LayerNorm])``; with both options off the policy builds exactly
SB3's ``Actor`` and ``ContinuousCritic``.

>>> SAC(SACPolicy, "Pendulum-v1", policy_kwargs=dict(critic_layer_norm=True))                # doctest: +SKIP
>>> SACWithModel("UDUC/WalkerStand-v0", policy_kwargs=dict(net_arch=[256, 256], critic_layer_norm=True))  # doctest: +SKIP

:class:`~sb3_uduc.FastSAC` and the SAC-based model-based learner take the two keys with ``"MlpPolicy"``
(:func:`layer_norm_policy_class` swaps in this class); the policy and its keys are saved with the model.
"""

from __future__ import annotations

from typing import Any

from stable_baselines3.common.policies import ContinuousCritic
from stable_baselines3.common.preprocessing import get_action_dim
from stable_baselines3.common.torch_layers import create_mlp
from stable_baselines3.sac.policies import Actor
from stable_baselines3.sac.policies import SACPolicy as _SB3SACPolicy
from torch import nn

__all__ = ["LAYER_NORM_KEYS", "LayerNormActor", "LayerNormCritic", "SACPolicy", "layer_norm_policy_class"]

#: The ``policy_kwargs`` keys this module adds to SB3's SAC policy.
LAYER_NORM_KEYS: tuple[str, ...] = ("critic_layer_norm", "actor_layer_norm")


class LayerNormActor(Actor):
    """SB3's SAC ``Actor`` whose hidden layers are ``Linear -> LayerNorm -> activation``.

    The arguments are :class:`stable_baselines3.sac.policies.Actor`'s.
    """

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.latent_pi = nn.Sequential(
            *create_mlp(
                self.features_dim, -1, self.net_arch, self.activation_fn, post_linear_modules=[nn.LayerNorm]
            )
        )


class LayerNormCritic(ContinuousCritic):
    """SB3's ``ContinuousCritic`` whose Q-networks' hidden layers are ``Linear -> LayerNorm -> activation``.

    :param net_arch: hidden sizes
    :param features_dim: features size
    :param activation_fn: activation
    :param kwargs: the other arguments of :class:`stable_baselines3.common.policies.ContinuousCritic`
    """

    def __init__(
        self,
        *args: Any,
        net_arch: list[int],
        features_dim: int,
        activation_fn: type[nn.Module] = nn.ReLU,
        **kwargs: Any,
    ) -> None:
        super().__init__(  # type: ignore[misc]  # SB3's positional order is not ours; all go by keyword
            *args, net_arch=net_arch, features_dim=features_dim, activation_fn=activation_fn, **kwargs
        )
        action_dim = get_action_dim(self.action_space)
        self.q_networks = []
        for idx in range(self.n_critics):
            q_net = nn.Sequential(
                *create_mlp(
                    features_dim + action_dim, 1, net_arch, activation_fn, post_linear_modules=[nn.LayerNorm]
                )
            )
            self.add_module(f"qf{idx}", q_net)  # replaces the plain network of the same name
            self.q_networks.append(q_net)


class SACPolicy(_SB3SACPolicy):
    """SB3's ``SACPolicy`` (``MlpPolicy``) with two more keyword arguments:

    :param critic_layer_norm: LayerNorm after every hidden ``Linear`` of the Q-networks (and their targets)
    :param actor_layer_norm: LayerNorm after every hidden ``Linear`` of the actor
    :param args: :class:`stable_baselines3.sac.policies.SACPolicy`'s arguments
    :param kwargs: :class:`stable_baselines3.sac.policies.SACPolicy`'s keyword arguments
    """

    def __init__(
        self, *args: Any, critic_layer_norm: bool = False, actor_layer_norm: bool = False, **kwargs: Any
    ) -> None:
        for name, value in (("critic_layer_norm", critic_layer_norm), ("actor_layer_norm", actor_layer_norm)):
            if not isinstance(value, bool):
                raise ValueError(f"policy_kwargs {name} must be True or False, got {value!r}")
        # set before SB3's __init__, which builds the networks
        object.__setattr__(self, "critic_layer_norm", critic_layer_norm)
        object.__setattr__(self, "actor_layer_norm", actor_layer_norm)
        super().__init__(*args, **kwargs)

    def make_actor(self, features_extractor: Any = None) -> Actor:
        if not self.actor_layer_norm:
            return super().make_actor(features_extractor)
        actor_kwargs = self._update_features_extractor(self.actor_kwargs, features_extractor)
        return LayerNormActor(**actor_kwargs).to(self.device)

    def make_critic(self, features_extractor: Any = None) -> ContinuousCritic:
        if not self.critic_layer_norm:
            return super().make_critic(features_extractor)
        critic_kwargs = self._update_features_extractor(self.critic_kwargs, features_extractor)
        return LayerNormCritic(**critic_kwargs).to(self.device)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(critic_layer_norm=self.critic_layer_norm, actor_layer_norm=self.actor_layer_norm)
        return data


def layer_norm_policy_class(policy_class: Any, policy_kwargs: dict[str, Any] | None, owner: str) -> Any:
    """The policy class to build: :class:`SACPolicy` when ``policy_kwargs`` has a LayerNorm key and
    ``policy_class`` is SB3's plain SAC ``MlpPolicy``; ``policy_class`` otherwise.

    :param policy_class: the resolved policy class
    :param policy_kwargs: the learner's ``policy_kwargs``
    :param owner: the learner's name, for the error
    :return: the class
    :raises ValueError: for a LayerNorm key with a policy class that cannot take it
    """
    keys = [k for k in LAYER_NORM_KEYS if k in (policy_kwargs or {})]
    if not keys:
        return policy_class
    if policy_class is _SB3SACPolicy:
        return SACPolicy
    if isinstance(policy_class, type) and issubclass(policy_class, SACPolicy):
        return policy_class
    raise ValueError(
        f"{owner}: policy_kwargs {', '.join(keys)} need the SAC MlpPolicy (sb3_uduc.policies.SACPolicy), not "
        f"{getattr(policy_class, '__name__', policy_class)}; LayerNorm is available for SAC, FastSAC and SACWithModel"
    )
