"""CrossQWithModel: MBPO on sb3-contrib's CrossQ (needs the optional ``[contrib]`` extra).

sb3-contrib's :class:`~sb3_contrib.CrossQ` (batch-normalized critics without target networks; its policies,
losses and ``train()`` unchanged: the critic's joint forward pass of observations and next observations
takes the mixed batch as it takes a real one) with the model-based wrapper :class:`~sb3_uduc.model_based.ModelBasedMixin`. Without sb3-contrib,
importing this module raises one :class:`ImportError` naming the extra.

>>> model = CrossQWithModel("UDUC/WalkerStand-v0", zoo_variant="cpu")   # doctest: +SKIP
>>> model.learn()                                                    # doctest: +SKIP
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from typing import Any, ClassVar

import torch as th
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.noise import ActionNoise
from stable_baselines3.common.type_aliases import GymEnv, Schedule

from sb3_uduc.learners import contrib_missing
from sb3_uduc.model_based import ModelBasedMixin, compose_docstring, records_passed_arguments
from sb3_uduc.model_based.options import ZOO_OPTIONS, ModelOptions, learner_model_defaults

try:
    from sb3_contrib import CrossQ
    from sb3_contrib.crossq.policies import CrossQPolicy
except ImportError as exc:  # the optional [contrib] extra is not installed
    raise ImportError(contrib_missing("CrossQWithModel")) from exc

__all__ = ["CrossQWithModel"]

#: CrossQWithModel's model options and their defaults.
CROSSQ_MODEL_DEFAULTS: dict[str, Any] = learner_model_defaults("ent_coef_lr")


class CrossQWithModel(ModelBasedMixin, CrossQ):
    """CrossQ trained on model rollouts of a probabilistic ensemble (MBPO with CrossQ's update).

    Construction and zoo defaults as for :class:`~sb3_uduc.SACWithModel`: ``CrossQWithModel(env)`` or
    ``CrossQWithModel(policy, env, **kwargs)``; the bundled zoo config is ``sb3_uduc/zoo_configs/crossq_with_model.yml``
    (CPU-sized entries ``UDUC/WalkerStand-v0@cpu``, ``UDUC/CartpoleBalance-v0@cpu`` and ``Pendulum-v1``).
    ``train()`` is CrossQ's own, sampling mixed real/synthetic batches (see :mod:`sb3_uduc.model_based`).

    The arguments are CrossQ's (described by :class:`sb3_contrib.CrossQ`) and the model options:

    :param policy: policy class or name (``"MlpPolicy"``), or the env when ``env`` is omitted
    :param env: env ID, gymnasium env or VecEnv (flat ``Box`` observations and actions)
    """

    policy_aliases: ClassVar = CrossQ.policy_aliases
    model_defaults: ClassVar[Mapping[str, Any]] = CROSSQ_MODEL_DEFAULTS
    zoo_name: ClassVar[str] = "crossq_with_model"
    update_timing_key: ClassVar[str] = "crossq_train_s"
    learner_label: ClassVar[str] = "CrossQ"

    ent_coef_lr: float | None

    @records_passed_arguments
    def __init__(
        self,
        policy: str | type[CrossQPolicy] | GymEnv = "MlpPolicy",
        env: GymEnv | str | None = None,
        *,
        learning_rate: float | Schedule = 1e-3,
        buffer_size: int = 1_000_000,
        learning_starts: int = 100,
        batch_size: int = 256,
        gamma: float = 0.99,
        train_freq: int | tuple[int, str] = 1,
        gradient_steps: int = 1,
        action_noise: ActionNoise | None = None,
        replay_buffer_class: type[ReplayBuffer] | None = None,
        replay_buffer_kwargs: dict[str, Any] | None = None,
        optimize_memory_usage: bool = False,
        n_steps: int = 1,
        ent_coef: str | float = "auto",
        target_entropy: str | float = "auto",
        policy_delay: int = 3,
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
        zoo_variant: str | None = "auto",
        zoo_conf: str | os.PathLike[str] | None = None,
        _init_setup_model: bool = True,
        **kwargs: Any,
    ) -> None:
        self._init_model_based(locals(), kwargs)


CrossQWithModel.__doc__ = compose_docstring(
    CrossQWithModel, CrossQ, CrossQWithModel.base_kwarg_names(), [*CROSSQ_MODEL_DEFAULTS, *ZOO_OPTIONS]
)
