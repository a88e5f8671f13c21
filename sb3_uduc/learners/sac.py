"""SACWithModel: MBPO on Stable-Baselines3's SAC (paper Algorithm 1 / Appendix Algorithm 3).

SB3's :class:`~stable_baselines3.SAC` with the model-based wrapper :class:`~sb3_uduc.model_based.ModelBasedMixin`
(ensemble, synthetic buffer, model rollouts, mixed batches); SAC's gradient steps run through the fast update
:func:`sb3_uduc.fast_sac.fast_sac_train` (``fast_update=True``, SB3's update with hand-written gradients).

>>> model = SACWithModel("UDUC/WalkerStand-v0", zoo_variant="cpu")   # doctest: +SKIP
>>> model.learn()                                                    # doctest: +SKIP
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from typing import Any, ClassVar

import torch as th
from stable_baselines3 import SAC
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.noise import ActionNoise
from stable_baselines3.common.type_aliases import GymEnv, Schedule
from stable_baselines3.sac.policies import SACPolicy

from sb3_uduc.fast_sac.support import check_actor_update_interval, use_fast_update
from sb3_uduc.fast_sac.update import fast_sac_train
from sb3_uduc.model_based import ModelBasedMixin, compose_docstring, records_passed_arguments
from sb3_uduc.model_based.options import ZOO_OPTIONS, ModelOptions, learner_model_defaults
from sb3_uduc.resets import check_reset_interval, maybe_reset_sac

__all__ = ["MODEL_DEFAULTS", "SACWithModel"]

#: SACWithModel's model-side keyword arguments and their defaults (Table 4 of the paper where it gives a value).
MODEL_DEFAULTS: dict[str, Any] = learner_model_defaults(
    "ent_coef_lr", "fast_update", "actor_update_interval", "reset_interval"
)


class SACWithModel(ModelBasedMixin, SAC):
    """Soft Actor-Critic trained on model rollouts of a probabilistic ensemble (MBPO; UDUC paper Alg. 1 / 3).

    Construction: ``SACWithModel(env)`` (policy ``"MlpPolicy"``) or ``SACWithModel(policy, env, **kwargs)``.
    ``env`` may be an env ID (suite IDs such as ``"UDUC/WalkerWalk-damping5-v0"`` are registered on demand),
    a gymnasium env or a VecEnv. When the env ID has an entry in the bundled zoo config
    (``sb3_uduc/zoo_configs/sac_with_model.yml``) and nothing but ``verbose``/``seed``/``device``/
    ``tensorboard_log``/``stats_window_size`` is passed, that entry (the paper's Table 4/5 settings) supplies the
    defaults and ``learn()`` without ``total_timesteps`` uses its ``n_timesteps``. ``zoo_variant="cpu"`` picks
    the CPU-sized entry (explicit arguments still override).

    It adds to SAC a :class:`~sb3_uduc.dynamics.ProbabilisticEnsemble` and its trainer (loss ``nll`` = plain
    MBPO, ``l2``, ``fdiv`` or ``uduc``), a separate synthetic buffer filled by model rollouts
    (:class:`~sb3_uduc.callbacks.ModelRolloutCallback`, added to ``learn()``) and mixed sampling: SAC's
    ``self.replay_buffer`` is a :class:`~sb3_uduc.buffers.MixedReplayBuffer`, which stores the real transitions
    and whose ``sample()`` draws ``real_ratio`` real rows and the rest synthetic, so ``save_replay_buffer`` and
    the model fit only ever see real data (see :mod:`sb3_uduc.model_based`).
    Real transitions are checked for NaN/inf before they are stored (:class:`~sb3_uduc.guards.RealTransitionCheck`).

    The arguments are SAC's (described by :class:`stable_baselines3.SAC`) and the model options:

    :param policy: policy class or name (``"MlpPolicy"``), or the env when ``env`` is omitted
    :param env: env ID, gymnasium env or VecEnv (flat ``Box`` observations and actions)
    """

    policy_aliases: ClassVar = SAC.policy_aliases
    model_defaults: ClassVar[Mapping[str, Any]] = MODEL_DEFAULTS
    zoo_name: ClassVar[str] = "sac_with_model"
    update_timing_key: ClassVar[str] = "sac_train_s"
    learner_label: ClassVar[str] = "SAC"

    ent_coef_lr: float | None
    fast_update: bool
    actor_update_interval: int
    reset_interval: int | None

    @records_passed_arguments
    def __init__(
        self,
        policy: str | type[SACPolicy] | GymEnv = "MlpPolicy",
        env: GymEnv | str | None = None,
        *,
        learning_rate: float | Schedule = 3e-4,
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
        ent_coef: str | float = "auto",
        target_update_interval: int = 1,
        target_entropy: str | float = "auto",
        use_sde: bool = False,
        sde_sample_freq: int = -1,
        use_sde_at_warmup: bool = False,
        stats_window_size: int = 100,
        tensorboard_log: str | None = None,
        policy_kwargs: dict[str, Any] | None = None,
        verbose: int = 0,
        seed: int | None = None,
        device: th.device | str = "auto",
        model_options: ModelOptions | Mapping[str, Any] | None = None,
        ent_coef_lr: float | None = None,
        fast_update: bool = True,
        actor_update_interval: int = 1,
        reset_interval: int | None = None,
        zoo_variant: str | None = "auto",
        zoo_conf: str | os.PathLike[str] | None = None,
        _init_setup_model: bool = True,
        **kwargs: Any,
    ) -> None:
        self._init_model_based(locals(), kwargs)

    # SB3's construction hook (ModelBasedMixin._setup_model); then the SAC-only option checks
    def _setup_model(self) -> None:
        super()._setup_model()
        check_actor_update_interval(self)
        check_reset_interval(self.reset_interval)

    def _learner_train(self, gradient_steps: int, batch_size: int) -> None:
        """SAC's gradient steps: :func:`~sb3_uduc.fast_sac.fast_sac_train` where it applies, else SB3's.

        :param gradient_steps: number of gradient steps
        :param batch_size: SAC batch size
        """
        maybe_reset_sac(self)
        if use_fast_update(self):
            fast_sac_train(self, gradient_steps, batch_size)
        else:
            super()._learner_train(gradient_steps, batch_size)


SACWithModel.__doc__ = compose_docstring(
    SACWithModel, SAC, SACWithModel.base_kwarg_names(), [*MODEL_DEFAULTS, *ZOO_OPTIONS]
)
