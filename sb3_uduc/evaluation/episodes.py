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
    "deterministic_predictor",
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
        deterministic_predictor(model),
        vec_env,
        n_eval_episodes=int(n_episodes),
        deterministic=True,
        return_episode_rewards=True,
        warn=False,
    )
    return [float(r) for r in rewards], [int(n) for n in lengths]  # type: ignore[union-attr]


def deterministic_predictor(model: Any) -> Any:
    """What :func:`evaluate_episodes` plays: ``model``, or the same deterministic actions with less overhead.

    SB3's ``predict`` switches every module to eval mode on each call, and a SAC actor builds a
    ``torch.distributions.Normal`` only to take its mode; on a one-env evaluation that is most of the policy's
    time. For a model whose ``predict`` is SB3's own (:class:`_FastDeterministicPredictor` checks it), the
    predictor switches the mode once and, for SAC's ``Actor`` (and subclasses that keep its forward), computes
    ``tanh(mu(latent_pi(features)))`` directly: the same operations on the same tensors, so the same actions
    to the last bit (``test_fast_predictor_plays_the_same_actions``). Anything else is played as it is.

    :param model: an SB3 model or any ``predict``-er (e.g. a planner)
    :return: an object with SB3's ``predict`` signature
    """
    predictor = _FastDeterministicPredictor.wrap(model)
    return model if predictor is None else predictor


class _FastDeterministicPredictor:
    """SB3's ``BasePolicy.predict(obs, deterministic=True)`` without the per-call mode switch (see
    :func:`deterministic_predictor`).

    :param policy: the model's policy (put in eval mode here, once)
    :param sac_actor: the policy's SAC ``Actor`` when its deterministic action is ``tanh(mu(...))``, else ``None``
    """

    def __init__(self, policy: Any, sac_actor: Any) -> None:
        self.policy = policy
        self.sac_actor = sac_actor
        policy.set_training_mode(False)

    @classmethod
    def wrap(cls, model: Any) -> _FastDeterministicPredictor | None:
        """The fast predictor of ``model``, or ``None`` where its ``predict`` is not SB3's own.

        :param model: the model to play
        :return: the predictor or ``None``
        """
        from gymnasium import spaces
        from stable_baselines3.common.base_class import BaseAlgorithm
        from stable_baselines3.common.policies import BasePolicy
        from stable_baselines3.sac.policies import Actor, SACPolicy

        policy = getattr(model, "policy", None)
        if not (
            isinstance(model, BaseAlgorithm)
            and type(model).predict is BaseAlgorithm.predict
            and isinstance(policy, BasePolicy)
            and type(policy).predict is BasePolicy.predict
            and isinstance(policy.action_space, spaces.Box)
            and not isinstance(policy.observation_space, spaces.Dict)
        ):
            return None
        actor = getattr(policy, "actor", None)
        sac_actor = (
            actor
            if isinstance(policy, SACPolicy)
            and type(policy)._predict is SACPolicy._predict
            and isinstance(actor, Actor)
            and type(actor).forward is Actor.forward
            and type(actor).get_action_dist_params is Actor.get_action_dist_params
            and not actor.use_sde
            and policy.squash_output
            else None
        )
        return cls(policy, sac_actor)

    def predict(
        self,
        observation: np.ndarray,
        state: tuple[np.ndarray, ...] | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, tuple[np.ndarray, ...] | None]:
        """Deterministic actions, as ``BasePolicy.predict(observation, deterministic=True)`` gives them.

        :param observation: a batch of observations (``evaluate_policy`` passes the vec env's)
        :param state: passed through (no recurrent policies here)
        :param episode_start: unused
        :param deterministic: must be ``True``
        :return: ``(actions, state)``
        """
        import torch as th

        if not deterministic:
            raise ValueError("this predictor plays deterministic actions only (deterministic=True)")
        policy = self.policy
        obs_tensor, vectorized_env = policy.obs_to_tensor(observation)
        with th.no_grad():
            if self.sac_actor is None:
                actions_t = policy._predict(obs_tensor, deterministic=True)
            else:
                actor = self.sac_actor
                features = actor.extract_features(obs_tensor, actor.features_extractor)
                actions_t = th.tanh(actor.mu(actor.latent_pi(features)))
        actions = actions_t.cpu().numpy().reshape((-1, *policy.action_space.shape))
        if policy.squash_output:
            actions = policy.unscale_action(actions)
        else:
            actions = np.clip(actions, policy.action_space.low, policy.action_space.high)
        if not vectorized_env:
            actions = actions.squeeze(axis=0)
        return actions, state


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
