"""FastSAC: SB3's SAC whose ``train()`` is the fast update of :mod:`sb3_uduc.fast_sac.update`."""

from __future__ import annotations

import inspect
from typing import Any, TypeVar

import torch as th
from stable_baselines3 import SAC
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.noise import ActionNoise
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback, Schedule
from stable_baselines3.common.utils import update_learning_rate
from stable_baselines3.sac.policies import SACPolicy

from sb3_uduc.cpu import resolve_threads, torch_threads
from sb3_uduc.fast_sac.support import check_actor_update_interval, use_fast_update
from sb3_uduc.fast_sac.update import unchecked_fast_sac_train
from sb3_uduc.guards import RealTransitionCheck
from sb3_uduc.policies import layer_norm_policy_class
from sb3_uduc.resets import check_reset_interval, maybe_reset_sac

__all__ = ["FastSAC"]

SelfFastSAC = TypeVar("SelfFastSAC", bound="FastSAC")


class FastSAC(RealTransitionCheck, SAC):
    """SB3's SAC whose ``train()`` is :func:`~sb3_uduc.fast_sac.update.fast_sac_train`: the same updates, faster on small MLPs.

    Unsupported configurations (see :func:`supports_fast_update`) fall back to SB3's ``SAC.train()``, with a
    one-time warning that names the reason. The parameters are SAC's (see :class:`stable_baselines3.SAC`), plus:

    :param fast_update: use :func:`~sb3_uduc.fast_sac.update.fast_sac_train` (True) or always SB3's ``train()`` (False); saved with the
        model
    :param ent_coef_lr: learning rate of the entropy temperature (the paper's Table 4 "temperature learning
        rate"; :class:`~sb3_uduc.SACWithModel` has the same option); ``None``: SB3's behaviour
        (``learning_rate``)
    :param n_threads: torch intra-op threads during :meth:`learn`, restored afterwards: ``"auto"`` (1 on a CPU
        device, unchanged on a GPU), an int, or ``None`` (leave torch's setting); see :mod:`sb3_uduc.cpu`
    :param actor_update_interval: update the actor and the temperature on every k-th gradient step only (Table
        4's "actor update frequency"; needs the fast update)
    :param reset_interval: env steps between resets of the actor, critics, targets, Adam states and temperature
        (SR-SAC's primacy-bias remedy, :mod:`sb3_uduc.resets`); ``None``: never

    Real transitions are checked for NaN/inf before they enter the replay buffer
    (:class:`~sb3_uduc.guards.RealTransitionCheck`).
    """

    def __init__(
        self,
        policy: str | type[SACPolicy],
        env: GymEnv | str,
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
        _init_setup_model: bool = True,
        fast_update: bool = True,
        ent_coef_lr: float | None = None,
        n_threads: int | str | None = "auto",
        actor_update_interval: int = 1,
        reset_interval: int | None = None,
    ) -> None:
        from sb3_uduc.hyperparams.schema import validate_hyperparams

        validate_hyperparams(locals(), "FastSAC keyword argument", convert=False)
        self.fast_update = fast_update
        self.ent_coef_lr = ent_coef_lr
        self.actor_update_interval = actor_update_interval
        check_reset_interval(reset_interval)
        self.reset_interval = reset_interval
        self._n_resets = 0
        resolve_threads(n_threads, "cpu")  # validates
        self.n_threads = n_threads
        self._fast_update_warned = False
        super().__init__(
            policy,
            env,
            learning_rate=learning_rate,
            buffer_size=buffer_size,
            learning_starts=learning_starts,
            batch_size=batch_size,
            tau=tau,
            gamma=gamma,
            train_freq=train_freq,
            gradient_steps=gradient_steps,
            action_noise=action_noise,
            replay_buffer_class=replay_buffer_class,
            replay_buffer_kwargs=replay_buffer_kwargs,
            optimize_memory_usage=optimize_memory_usage,
            n_steps=n_steps,
            ent_coef=ent_coef,
            target_update_interval=target_update_interval,
            target_entropy=target_entropy,
            use_sde=use_sde,
            sde_sample_freq=sde_sample_freq,
            use_sde_at_warmup=use_sde_at_warmup,
            stats_window_size=stats_window_size,
            tensorboard_log=tensorboard_log,
            policy_kwargs=policy_kwargs,
            verbose=verbose,
            seed=seed,
            device=device,
            _init_setup_model=_init_setup_model,
        )

    def train(self, gradient_steps: int, batch_size: int = 64) -> None:
        """Sample the replay buffer and do ``gradient_steps`` SAC updates (:func:`~sb3_uduc.fast_sac.update.fast_sac_train` if supported).

        :param gradient_steps: number of gradient steps
        :param batch_size: minibatch size of each step
        """
        maybe_reset_sac(self)
        if use_fast_update(self):
            unchecked_fast_sac_train(self, gradient_steps, batch_size)
        else:
            super().train(gradient_steps, batch_size)

    def learn(  # type: ignore[override]
        self: SelfFastSAC,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int = 4,
        tb_log_name: str = "SAC",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SelfFastSAC:
        """SB3's ``learn()``, with ``n_threads`` torch threads (default on a CPU: 1) and restored afterwards.

        :param total_timesteps: env steps
        :param callback: callback(s), SB3's meaning
        :param log_interval: log every ``log_interval`` episodes
        :param tb_log_name: tensorboard run name
        :param reset_num_timesteps: reset the step counter
        :param progress_bar: show a progress bar (tqdm + rich)
        :return: self
        """
        with torch_threads(resolve_threads(getattr(self, "n_threads", "auto"), self.device)):
            return super().learn(
                total_timesteps=total_timesteps,
                callback=callback,
                log_interval=log_interval,
                tb_log_name=tb_log_name,
                reset_num_timesteps=reset_num_timesteps,
                progress_bar=progress_bar,
            )

    @classmethod
    def valid_kwargs(cls) -> list[str]:
        """The constructor's keyword arguments (SAC's plus ``fast_update``, ``ent_coef_lr``, ``n_threads``, ``actor_update_interval``, ``reset_interval``).

        :return: names
        """
        skip = {"self", "policy", "env", "_init_setup_model"}
        return [p for p in inspect.signature(cls.__init__).parameters if p not in skip]

    def _setup_model(self) -> None:
        self.policy_class = layer_norm_policy_class(
            self.policy_class, self.policy_kwargs, type(self).__name__
        )
        super()._setup_model()
        check_actor_update_interval(self)
        if self.ent_coef_lr is not None and self.ent_coef_optimizer is not None:
            update_learning_rate(self.ent_coef_optimizer, float(self.ent_coef_lr))

    def _update_learning_rate(self, optimizers: list[th.optim.Optimizer] | th.optim.Optimizer) -> None:
        super()._update_learning_rate(optimizers)
        ent_coef_lr = getattr(self, "ent_coef_lr", None)
        if ent_coef_lr is not None and self.ent_coef_optimizer is not None:
            update_learning_rate(self.ent_coef_optimizer, float(ent_coef_lr))

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "_fast_update_warned"]
