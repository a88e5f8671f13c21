"""The episodes of the sweep's cells: their environments, their seeds and the function that plays them.

All of these episodes are played by :func:`evaluate_episodes` (``evaluate_policy`` on a seeded one-env
``DummyVecEnv``, :func:`make_eval_env`), with seeds that depend on the training seed and the cell but not on
the algorithm (:func:`eval_seed`, :func:`nominal_seed`, :func:`train_curve_seed`): every algorithm meets the
same initial states (common random numbers), and a training curve (:class:`TrainingCurveCallback`) replays the
same initial states at every point. A training cell trains on :func:`make_train_env`: the nominal task or its
domain-randomized version.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from typing import Any

import numpy as np

__all__ = [
    "TrainingCurveCallback",
    "eval_seed",
    "evaluate_episodes",
    "make_eval_env",
    "make_train_env",
    "nominal_seed",
    "train_curve_seed",
]


def eval_seed(base_seed: int, train_seed: int, param_index: int, value_index: int) -> int:
    """Environment seed of one evaluation cell (the same for every algorithm: common random numbers).

    :param base_seed: sweep-wide evaluation seed
    :param train_seed: seed of the trained model
    :param param_index: index of the parameter in the task's parameter list
    :param value_index: index of the value in the parameter's grid
    :return: a 31-bit seed
    """
    seq = np.random.SeedSequence([base_seed, train_seed, param_index, value_index])
    return int(seq.generate_state(1, dtype=np.uint32)[0] >> 1)


def nominal_seed(base_seed: int, train_seed: int) -> int:
    """Environment seed of a training cell's nominal-return episodes (the same for every algorithm).

    :param base_seed: sweep-wide evaluation seed
    :param train_seed: seed of the trained model
    :return: a 31-bit seed, independent of the :func:`eval_seed` stream
    """
    seq = np.random.SeedSequence([base_seed, train_seed], spawn_key=(1,))
    return int(seq.generate_state(1, dtype=np.uint32)[0] >> 1)


def train_curve_seed(base_seed: int, train_seed: int) -> int:
    """Environment seed of a training curve's episodes (the same at every point and for every algorithm).

    :param base_seed: sweep-wide evaluation seed
    :param train_seed: seed of the model being trained
    :return: a 31-bit seed, independent of the :func:`eval_seed` and :func:`nominal_seed` streams
    """
    seq = np.random.SeedSequence([base_seed, train_seed], spawn_key=(2,))
    return int(seq.generate_state(1, dtype=np.uint32)[0] >> 1)


def make_eval_env(env_id: str) -> Any:
    """The evaluation env of :func:`evaluate_episodes`: one monitored env in a ``DummyVecEnv``.

    :param env_id: environment ID
    :return: the vectorized env (close it when done)
    """
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import DummyVecEnv

    from sb3_uduc.envs import make_env

    return DummyVecEnv([lambda: Monitor(make_env(env_id))])


def make_train_env(env_id: str, randomize: Mapping[str, Any] | None = None) -> Any:
    """The training env of a training cell: the nominal task, or its domain-randomized version.

    :param env_id: the (nominal) training environment ID
    :param randomize: ``None`` (train on ``env_id``) or the cell's DR ranges, full parameter name ->
        ``[lo, hi, distribution]`` (:func:`sb3_uduc.envs.randomized.dr_ranges.resolve_dr_ranges`): a
        :class:`~sb3_uduc.envs.randomized.RandomizedEnv` that draws new physics at every reset
    :return: the env wrapped in a ``Monitor`` (close it when done)
    """
    from stable_baselines3.common.monitor import Monitor

    from sb3_uduc.envs import make_env

    if randomize:
        return Monitor(make_env(env_id, randomize={k: tuple(v) for k, v in randomize.items()}))
    return Monitor(make_env(env_id))


def evaluate_episodes(model: Any, vec_env: Any, n_episodes: int, seed: int) -> tuple[list[float], list[int]]:
    """Play deterministic episodes: the env is re-seeded first, so the same seed replays the same starts.

    :param model: an SB3 model (``predict``)
    :param vec_env: a one-env vectorized env (:func:`make_eval_env`)
    :param n_episodes: number of episodes
    :param seed: environment seed
    :return: ``(episode rewards, episode lengths)``
    """
    from stable_baselines3.common.evaluation import evaluate_policy

    vec_env.seed(int(seed))
    rewards, lengths = evaluate_policy(
        model,
        vec_env,
        n_eval_episodes=int(n_episodes),
        deterministic=True,
        return_episode_rewards=True,
        warn=False,
    )
    return [float(r) for r in rewards], [int(n) for n in lengths]  # type: ignore[union-attr]


class TrainingCurveCallback:
    """Records a training curve: every ``freq`` env steps, ``n_episodes`` deterministic seeded episodes.

    Built lazily as a :class:`stable_baselines3.common.callbacks.BaseCallback` by :meth:`callback` (this
    module imports no SB3 at import time). The episodes run on a separate copy of the training env, so the
    training env and its random state are untouched.

    :param env_id: the training environment ID
    :param freq: env steps between two evaluations (> 0)
    :param n_episodes: episodes per evaluation
    :param seed: environment seed of every evaluation (:func:`train_curve_seed`)
    """

    def __init__(self, env_id: str, freq: int, n_episodes: int, seed: int) -> None:
        self.env_id = env_id
        self.freq = int(freq)
        self.n_episodes = int(n_episodes)
        self.seed = int(seed)
        self.timesteps: list[int] = []
        self.rewards: list[list[float]] = []
        self.eval_s = 0.0

    def callback(self) -> Any:
        """The SB3 callback to pass to ``learn``.

        :return: a ``BaseCallback`` that fills :attr:`timesteps` and :attr:`rewards`
        """
        from stable_baselines3.common.callbacks import BaseCallback

        recorder = self

        class _Callback(BaseCallback):
            def _on_training_start(self) -> None:
                self._env = make_eval_env(recorder.env_id)

            def _on_step(self) -> bool:
                if self.num_timesteps % recorder.freq == 0:
                    start = time.perf_counter()
                    rewards, _ = evaluate_episodes(self.model, self._env, recorder.n_episodes, recorder.seed)
                    recorder.timesteps.append(int(self.num_timesteps))
                    recorder.rewards.append(rewards)
                    recorder.eval_s += time.perf_counter() - start
                return True

            def _on_training_end(self) -> None:
                self._env.close()

        return _Callback()

    def record(self) -> dict[str, Any]:
        """The curve as stored in the training row (``train_curve``).

        :return: ``{"freq", "episodes", "seed", "timesteps", "rewards", "eval_s"}``
        """
        return {
            "freq": self.freq,
            "episodes": self.n_episodes,
            "seed": self.seed,
            "timesteps": list(self.timesteps),
            "rewards": [list(r) for r in self.rewards],
            "eval_s": round(self.eval_s, 3),
        }
