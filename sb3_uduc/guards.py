"""Guards against non-finite numbers: in real transitions, in the ensemble's weights, in model predictions.

A NaN that enters SAC's replay buffer surfaces thousands of steps later as torch's ``Expected parameter loc
... Real()`` deep inside the actor; a NaN weight in the ensemble silently turns every model rollout into zero
rows. These checks stop at the cause with a message that names it:

* :func:`check_real_transition` (called by :class:`~sb3_uduc.SACWithModel` and :class:`~sb3_uduc.FastSAC` where
  a real transition enters the replay buffer): the array (next observation, terminal observation, reward or
  action), the env step and the first bad index;
* :func:`check_ensemble_finite` (before every model fit and rollout): which parameter tensors hold NaN/inf.

Finite but absurd model predictions (a reward of 1e38) are cut by the rollout bounds of
:class:`~sb3_uduc.model_env.PredictionBounds`, not here.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np
import torch as th

__all__ = [
    "NonFiniteModelError",
    "NonFiniteTransitionError",
    "RealTransitionCheck",
    "check_ensemble_finite",
    "check_real_transition",
]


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


class RealTransitionCheck:
    """Mixin for SB3 off-policy algorithms: :func:`check_real_transition` before every transition is stored.

    Put it before the algorithm in the bases (``class FastSAC(RealTransitionCheck, SAC)``); it overrides
    ``_store_transition`` and then calls the algorithm's own.
    """

    def _store_transition(
        self,
        replay_buffer: Any,
        buffer_action: np.ndarray,
        new_obs: Any,
        reward: np.ndarray,
        dones: np.ndarray,
        infos: list[dict[str, Any]],
    ) -> None:
        step = int(getattr(self, "num_timesteps", 0))
        try:
            check_real_transition(step, new_obs, reward, buffer_action, infos)
        except NonFiniteTransitionError:  # only now look the env's ID up, for the message
            from sb3_uduc.model_based.environment import env_id_of

            env_id = getattr(self, "env_id", None) or env_id_of(getattr(self, "env", None))
            check_real_transition(step, new_obs, reward, buffer_action, infos, env_id)
            raise
        super()._store_transition(replay_buffer, buffer_action, new_obs, reward, dones, infos)  # type: ignore[misc]
