"""Transitions for the model-level check: collected with a policy in any task ID, or read from a replay buffer.

A check compares ensembles on the SAME data: nominal training and held-out transitions of one policy, and that
policy's transitions in perturbed envs (:func:`collect_transitions`). The policy comes from a saved run's zip
(:func:`policy_from_zip`, any learner of the project or plain SB3) or is uniform random; the nominal training
data may instead be a saved SB3 replay buffer (:func:`buffer_file_transitions`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

__all__ = [
    "Policy",
    "Transitions",
    "buffer_file_transitions",
    "collect_transitions",
    "policy_from_zip",
]

#: ``obs -> action`` (one unbatched observation; the action in the env's own action space).
Policy = Callable[[np.ndarray], np.ndarray]


@dataclass(frozen=True)
class Transitions:
    """Rows of ``(obs, action, next_obs, reward)``, float32.

    :param obs: ``[N, obs_dim]``
    :param actions: ``[N, act_dim]``
    :param next_obs: ``[N, obs_dim]``
    :param rewards: ``[N]``
    """

    obs: np.ndarray
    actions: np.ndarray
    next_obs: np.ndarray
    rewards: np.ndarray

    def __len__(self) -> int:
        return int(self.obs.shape[0])

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """:return: ``(obs, actions, next_obs, rewards)``"""
        return self.obs, self.actions, self.next_obs, self.rewards

    def take(self, index: np.ndarray) -> Transitions:
        """:param index: row indices
        :return: those rows"""
        return Transitions(*(a[index] for a in self.arrays()))

    def save(self, path: str | Path) -> None:
        """Write the rows to an ``.npz`` file.

        :param path: file
        """
        np.savez_compressed(
            Path(path), obs=self.obs, actions=self.actions, next_obs=self.next_obs, rewards=self.rewards
        )

    @classmethod
    def load(cls, path: str | Path) -> Transitions:
        """Read rows written by :meth:`save`.

        :param path: ``.npz`` file
        :return: the rows
        """
        with np.load(Path(path)) as data:
            return cls(data["obs"], data["actions"], data["next_obs"], data["rewards"])


def collect_transitions(
    env_id: str, steps: int, seed: int, policy: Policy | None = None, **env_kwargs: float
) -> Transitions:
    """Transitions of ``env_id`` under ``policy`` (default: uniform random actions in the Box action space).

    Truncated episodes are reset; the stored ``next_obs`` is the true last observation.

    :param env_id: a gymnasium ID (any ``UDUC/`` ID, perturbed or not)
    :param steps: env steps, >= 1
    :param seed: seed of the first reset, of the random actions and of a stochastic policy's samples (torch's
        generator, restored afterwards): the same call gives the same rows
    :param policy: ``obs -> action``; ``None``: uniform random actions
    :param env_kwargs: keyword arguments of :func:`sb3_uduc.envs.make_env` (e.g. ``thigh_length=0.4``)
    :return: ``steps`` rows
    """
    from sb3_uduc.envs import make_env

    if int(steps) < 1:
        raise ValueError(f"steps must be >= 1, got {steps}")
    env = make_env(env_id, randomize=None, **env_kwargs)
    low, high = env.action_space.low, env.action_space.high  # type: ignore[attr-defined]
    rng = np.random.default_rng(int(seed))
    obs_rows, act_rows, next_rows, rew_rows = [], [], [], []
    obs, _ = env.reset(seed=int(seed))
    with torch.random.fork_rng(
        devices=[]
    ):  # a stochastic policy samples from torch's generator: seed it here
        torch.manual_seed(int(seed))
        for _ in range(int(steps)):
            action = (
                rng.uniform(low, high).astype(np.float32)
                if policy is None
                else np.asarray(policy(obs), dtype=np.float32)
            )
            nxt, reward, terminated, truncated, _ = env.step(action)
            obs_rows.append(obs)
            act_rows.append(action)
            next_rows.append(nxt)
            rew_rows.append(float(reward))
            obs = nxt
            if terminated or truncated:
                obs, _ = env.reset()
    env.close()
    return Transitions(
        *(np.asarray(rows, dtype=np.float32) for rows in (obs_rows, act_rows, next_rows, rew_rows))
    )


def policy_from_zip(path: str | Path, deterministic: bool = False) -> Policy:
    """The policy of a saved model (any of the project's learners, FastSAC or a plain SB3 zip).

    :param path: the ``.zip``
    :param deterministic: act with the mean action (``False``: sample, as the policy explores)
    :return: ``obs -> action``
    """
    from sb3_uduc.evaluation.saved_models import detect_class, load_model

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no saved model at {path}")
    model = load_model(detect_class(path), path)
    return lambda obs: model.predict(obs, deterministic=deterministic)[0]


def buffer_file_transitions(path: str | Path) -> Transitions:
    """The transitions of a replay buffer saved with SB3's ``save_replay_buffer`` (``train --save-replay-buffer``).

    :param path: the ``.pkl`` file
    :return: every stored transition
    """
    from stable_baselines3.common.save_util import load_from_pkl

    from sb3_uduc.dynamics.training_data import buffer_transitions

    buffer = load_from_pkl(Path(path))
    return Transitions(*(np.asarray(a, dtype=np.float32) for a in buffer_transitions(buffer)))
