"""TD3WithModel: MBPO on Stable-Baselines3's TD3.

SB3's :class:`~stable_baselines3.TD3` (its policies, losses and ``train()`` unchanged) with the model-based
wrapper :class:`~sb3_uduc.model_based.ModelBasedMixin`. TD3's actor is deterministic, so the model rollouts add
Gaussian exploration noise (``exploration_noise``, the TD3 paper's 0.1 in the scaled action space), and the
same noise explores the real env unless ``action_noise`` is given (SB3's TD3 alone does not explore without
one).

>>> model = TD3WithModel("UDUC/WalkerStand-v0", zoo_variant="cpu")   # doctest: +SKIP
>>> model.learn()                                                    # doctest: +SKIP
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from typing import Any, ClassVar

import torch as th
from stable_baselines3 import TD3
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.noise import ActionNoise
from stable_baselines3.common.type_aliases import GymEnv, Schedule
from stable_baselines3.td3.policies import TD3Policy

from sb3_uduc.model_based import ModelBasedMixin, compose_docstring, records_passed_arguments
from sb3_uduc.model_based.options import ZOO_OPTIONS, ModelOptions, learner_model_defaults

__all__ = ["TD3WithModel"]

#: TD3WithModel's model options and their defaults.
TD3_MODEL_DEFAULTS: dict[str, Any] = learner_model_defaults("exploration_noise")


class TD3WithModel(ModelBasedMixin, TD3):
    """Twin Delayed DDPG trained on model rollouts of a probabilistic ensemble (MBPO with TD3's update).

    Construction and zoo defaults as for :class:`~sb3_uduc.SACWithModel`: ``TD3WithModel(env)`` or
    ``TD3WithModel(policy, env, **kwargs)``; the bundled zoo config is ``sb3_uduc/zoo_configs/td3_with_model.yml``
    (CPU-sized entries ``UDUC/WalkerStand-v0@cpu``, ``UDUC/CartpoleBalance-v0@cpu`` and ``Pendulum-v1``).
    ``train()`` is TD3's own, sampling mixed real/synthetic batches (see :mod:`sb3_uduc.model_based`).

    The arguments are TD3's (described by :class:`stable_baselines3.TD3`) and the model options:

    :param policy: policy class or name (``"MlpPolicy"``), or the env when ``env`` is omitted
    :param env: env ID, gymnasium env or VecEnv (flat ``Box`` observations and actions)
    """

    policy_aliases: ClassVar = TD3.policy_aliases
    model_defaults: ClassVar[Mapping[str, Any]] = TD3_MODEL_DEFAULTS
    zoo_name: ClassVar[str] = "td3_with_model"
    update_timing_key: ClassVar[str] = "td3_train_s"
    learner_label: ClassVar[str] = "TD3"

    exploration_noise: float | None

    @records_passed_arguments
    def __init__(
        self,
        policy: str | type[TD3Policy] | GymEnv = "MlpPolicy",
        env: GymEnv | str | None = None,
        *,
        learning_rate: float | Schedule = 1e-3,
        buffer_size: int = 1_000_000,
        learning_starts: int = 100,
        batch_size: int = 256,
        tau: float = 0.005,
        gamma: float = 0.99,
        train_freq: int | tuple[int, str] = 1,
        gradient_steps: int = 1,
        action_noise: ActionNoise | None = None,
        replay_buffer_class: type[ReplayBuffer] | None = None,
        replay_buffer_kwargs: dict[str, Any] | None = None,
        optimize_memory_usage: bool = False,
        n_steps: int = 1,
        policy_delay: int = 2,
        target_policy_noise: float = 0.2,
        target_noise_clip: float = 0.5,
        stats_window_size: int = 100,
        tensorboard_log: str | None = None,
        policy_kwargs: dict[str, Any] | None = None,
        verbose: int = 0,
        seed: int | None = None,
        device: th.device | str = "auto",
        model_options: ModelOptions | Mapping[str, Any] | None = None,
        exploration_noise: float | None = 0.1,
        zoo_variant: str | None = "auto",
        zoo_conf: str | os.PathLike[str] | None = None,
        _init_setup_model: bool = True,
        **kwargs: Any,
    ) -> None:
        self._init_model_based(locals(), kwargs)

    # SB3's construction hook (ModelBasedMixin._setup_model); then the exploration noise from exploration_noise
    def _setup_model(self) -> None:
        super()._setup_model()
        if self.action_noise is None and self.exploration_noise:
            from sb3_uduc.learners import normal_action_noise

            self.action_noise = normal_action_noise(float(self.exploration_noise), self.action_space)

    def _check_model_options(self) -> None:
        super()._check_model_options()
        if self.exploration_noise is not None and not float(self.exploration_noise) >= 0:
            raise ValueError(f"exploration_noise must be None or >= 0, got {self.exploration_noise!r}")

    def _rollout_actions(self, obs: th.Tensor) -> th.Tensor:
        """The actor's actions plus ``exploration_noise`` (clipped to ``[-1, 1]``).

        :param obs: observations
        :return: scaled actions
        """
        # BasePolicy._predict: the actor's action on a batch of observation tensors, with no numpy round trip
        actions = self.policy._predict(obs, deterministic=True)
        if not self.exploration_noise:
            return actions
        return (actions + float(self.exploration_noise) * th.randn_like(actions)).clamp(-1.0, 1.0)


TD3WithModel.__doc__ = compose_docstring(
    TD3WithModel, TD3, TD3WithModel.base_kwarg_names(), [*TD3_MODEL_DEFAULTS, *ZOO_OPTIONS]
)
