"""Guards against non-finite numbers: in real transitions, in the ensemble's weights, in model predictions.

A NaN that enters SAC's replay buffer surfaces thousands of steps later as torch's ``Expected parameter loc
... Real()`` deep inside the actor; a NaN weight in the ensemble silently turns every model rollout into zero
rows. These checks stop at the cause with a message that names it:

* :func:`check_real_transition` (for :class:`~sb3_uduc.SACWithModel`, the other model-based learners and
  :class:`~sb3_uduc.FastSAC`, by :class:`RealTransitionCheck` just before a real transition enters the replay
  buffer): the array (next observation, terminal observation, reward or action), the env step and the first
  bad index;
* :func:`check_ensemble_finite` (before every model fit and rollout): which parameter tensors hold NaN/inf.

Finite but absurd model predictions (a reward of 1e38) are cut by the rollout bounds of
:class:`~sb3_uduc.model_env.PredictionBounds`, not here.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np
import torch as th
from stable_baselines3.common.callbacks import BaseCallback, CallbackList, ConvertCallback
from stable_baselines3.common.type_aliases import MaybeCallback
from stable_baselines3.common.vec_env import VecEnv

__all__ = [
    "CheckedCallbackList",
    "NonFiniteModelError",
    "NonFiniteTransitionError",
    "RealTransitionCheck",
    "check_ensemble_finite",
    "check_real_transition",
    "env_id_of",
]


def env_id_of(env: Any) -> str | None:
    """The gymnasium ID behind a string, an Env or a VecEnv (``None`` when it has no spec).

    :param env: env ID, env or VecEnv
    :return: the ID or ``None``
    """
    if isinstance(env, str):
        return env
    try:
        spec = env.get_attr("spec", [0])[0] if isinstance(env, VecEnv) else getattr(env, "spec", None)
    except Exception:  # pragma: no cover - exotic VecEnvs
        return None
    return getattr(spec, "id", None)


#: The variables of SB3's ``collect_rollouts`` that its callbacks see in ``self.locals`` and the check reads:
#: the step's next observations, rewards, actions as the buffer stores them (scaled), and infos.
ROLLOUT_LOCALS = ("new_obs", "rewards", "buffer_actions", "infos")


class NonFiniteTransitionError(ValueError):
    """A real transition (from the environment) holds NaN or inf."""


class NonFiniteModelError(RuntimeError):
    """The dynamics ensemble's weights hold NaN or inf."""


def _first_bad(arr: np.ndarray) -> str:
    bad = np.argwhere(~np.isfinite(arr))
    index = tuple(int(i) for i in bad[0]) if len(bad) else ()
    value = arr[index] if index else arr
    return f"{int((~np.isfinite(arr)).sum())} non-finite value(s), the first {value!r} at index {list(index)}"


def _arrays(name: str, value: Any) -> Iterable[tuple[str, np.ndarray]]:
    if isinstance(value, Mapping):
        for key, sub in value.items():
            yield f"{name}[{key!r}]", np.asarray(sub)
    else:
        yield name, np.asarray(value)


def check_real_transition(
    num_timesteps: int,
    new_obs: Any,
    reward: Any,
    action: Any,
    infos: Sequence[Mapping[str, Any]] = (),
    env_id: str | None = None,
) -> None:
    """Raise if a real transition about to be stored holds NaN or inf (a few microseconds per step).

    :param num_timesteps: the env step (for the message)
    :param new_obs: next observations of the vectorized env (array or dict of arrays)
    :param reward: rewards
    :param action: the actions as stored in the buffer
    :param infos: the step's infos (their ``terminal_observation`` is stored in place of ``new_obs`` at an
        episode end, so it is checked too)
    :param env_id: env ID for the message
    :raises NonFiniteTransitionError: naming the array, the step and the first bad index
    """
    parts: list[tuple[str, Any]] = [("next observation", new_obs), ("reward", reward), ("action", action)]
    for i, info in enumerate(infos):
        if "terminal_observation" in info:
            parts.append((f"terminal observation of env {i}", info["terminal_observation"]))
    for name, value in parts:
        for label, arr in _arrays(name, value):
            if arr.dtype.kind in "fc" and not np.all(np.isfinite(arr)):
                where = f" of {env_id}" if env_id else ""
                raise NonFiniteTransitionError(
                    f"the environment{where} returned a non-finite {label} at env step {num_timesteps}: "
                    f"{_first_bad(arr)}. It was not stored in the replay buffer (SAC would fail later with "
                    "an unrelated torch error); check the environment or its wrappers"
                )


def check_ensemble_finite(ensemble: th.nn.Module, when: str) -> None:
    """Raise if any parameter or buffer of the ensemble holds NaN or inf.

    :param ensemble: the dynamics model
    :param when: what was about to happen (for the message), e.g. ``"model fit at env step 5000"``
    :raises NonFiniteModelError: naming the tensors
    """
    tensors = [*ensemble.named_parameters(), *ensemble.named_buffers()]
    finite = th.stack([th.isfinite(t).all() for _, t in tensors]) if tensors else th.ones(0, dtype=th.bool)
    if bool(finite.all()):
        return
    names = [name for (name, _), ok in zip(tensors, finite.tolist(), strict=True) if not ok]
    raise NonFiniteModelError(
        f"the dynamics ensemble's weights are non-finite before the {when} (in: {', '.join(names)}); every "
        "model prediction would be NaN. The last model fit diverged: lower model_lr, set "
        "trainer_kwargs={'max_grad_norm': ...}, or check the real data (it is checked for NaN on entry)"
    )


def check_step_transition(algorithm: Any, rollout_locals: Mapping[str, Any]) -> None:
    """:func:`check_real_transition` on the step SB3's ``collect_rollouts`` is about to store.

    :param algorithm: the algorithm (its ``num_timesteps`` and env ID go into the message)
    :param rollout_locals: ``collect_rollouts``' variables, as its callbacks see them (:data:`ROLLOUT_LOCALS`)
    :raises NonFiniteTransitionError: naming the array, the step and the first bad index
    """
    new_obs, reward, action, infos = (rollout_locals[key] for key in ROLLOUT_LOCALS)
    step = int(getattr(algorithm, "num_timesteps", 0))
    try:
        check_real_transition(step, new_obs, reward, action, infos)
    except NonFiniteTransitionError:  # only now look the env's ID up, for the message
        env_id = getattr(algorithm, "env_id", None) or env_id_of(getattr(algorithm, "env", None))
        check_real_transition(step, new_obs, reward, action, infos, env_id)
        raise


class CheckedCallbackList(CallbackList):
    """The learner's callbacks, then the real transition's check: just before SB3 stores the transition.

    SB3's ``collect_rollouts`` steps the env, runs the callbacks and, when they all let training go on, stores
    the transition (``_store_transition``); this list runs the callbacks given and then, in that case only,
    :func:`check_step_transition` on the step's variables (``self.locals``). So the check sees what it always
    saw, at the point it always ran: after every callback of the step (the model update of
    :class:`~sb3_uduc.callbacks.ModelRolloutCallback` included), before the row is stored.

    :param callback: the callbacks of ``learn()`` (a callback, a list, a function or ``None``)
    """

    def __init__(self, callback: MaybeCallback = None) -> None:
        if callback is None:
            callbacks: list[BaseCallback] = []
        elif isinstance(callback, list):
            callbacks = list(callback)
        elif isinstance(callback, BaseCallback):
            callbacks = [callback]
        else:
            callbacks = [ConvertCallback(callback)]
        super().__init__(callbacks)

    def _on_step(self) -> bool:
        if not super()._on_step():
            return False  # SB3 stops before it stores this step's transition: nothing to check
        check_step_transition(self.model, self.locals)
        return True


class RealTransitionCheck:
    """Mixin for SB3 off-policy algorithms: :func:`check_real_transition` before every transition is stored.

    Put it before the algorithm in the bases (``class FastSAC(RealTransitionCheck, SAC)``); its ``learn()`` runs
    the callbacks inside a :class:`CheckedCallbackList`, which checks each step's transition after them (SB3's
    own callback mechanism: no SB3 method is overridden). Transitions collected by calling ``collect_rollouts``
    directly, outside ``learn()``, are not checked.
    """

    def learn(
        self,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int = 4,
        tb_log_name: str = "run",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> Any:
        """The algorithm's ``learn()``, with every real transition checked before it is stored.

        :param total_timesteps: env steps
        :param callback: callback(s), SB3's meaning
        :param log_interval: log every ``log_interval`` episodes
        :param tb_log_name: tensorboard run name
        :param reset_num_timesteps: reset the step counter
        :param progress_bar: show a progress bar (tqdm + rich)
        :return: the algorithm
        """
        return super().learn(  # type: ignore[misc]
            total_timesteps=total_timesteps,
            callback=CheckedCallbackList(callback),
            log_interval=log_interval,
            tb_log_name=tb_log_name,
            reset_num_timesteps=reset_num_timesteps,
            progress_bar=progress_bar,
        )
