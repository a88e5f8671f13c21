"""Evaluation of the cart-pole study: CEM-MPC episodes on perturbed tasks, Robust-AUC, the mismatch map."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from sb3_uduc.control.physics_ensemble import CartpolePhysicsEnsemble
from sb3_uduc.envs.cartpole import (
    NOMINAL_POLE_LENGTH,
    NOMINAL_POLE_MASS,
    THETA_THRESHOLD,
    X_THRESHOLD,
    CartpoleBalanceEnv,
    cartpole_step,
)
from sb3_uduc.experiments.cartpole.config import AXES, NOMINAL, TEST_RANGES, StudyConfig
from sb3_uduc.metrics import robust_auc

__all__ = ["auc_stats", "axis_grid", "evaluate_model", "mismatch_map"]


def evaluate_model(
    params: np.ndarray, axis: str, value: float, cfg: StudyConfig, seed: int, episodes: int
) -> list[float]:
    """Episode rewards of CEM-MPC with the (fixed) ensemble ``params`` on a perturbed task.

    Runs :func:`stable_baselines3.common.evaluation.evaluate_policy` with the planner as the policy.

    :param params: ``[B, 2]`` members' ``(pole_mass, pole_length)``
    :param axis: ``"pole_mass"`` or ``"pole_length"`` (the other parameter stays nominal)
    :param value: the tested value
    :param cfg: study configuration
    :param seed: seed of the environment and planner
    :param episodes: number of episodes
    :return: the episode rewards
    """
    from stable_baselines3.common.evaluation import evaluate_policy
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import DummyVecEnv

    if axis not in AXES:
        raise ValueError(f"unknown axis {axis!r}; valid choices: {', '.join(AXES)}")
    ensemble = CartpolePhysicsEnsemble(params[:, 0], params[:, 1], noise_std=cfg.member_std, learnable=False)
    planner = cfg.planner(ensemble, seed)
    env_kwargs = {**NOMINAL, axis: float(value)}
    env = DummyVecEnv(
        [lambda: Monitor(CartpoleBalanceEnv.make(cfg.episode_steps, noise_std=cfg.noise_std, **env_kwargs))]
    )
    env.seed(seed)
    rewards, _ = evaluate_policy(planner, env, n_eval_episodes=episodes, return_episode_rewards=True)
    env.close()
    assert isinstance(rewards, list)
    return [float(r) for r in rewards]


def mismatch_map(masses: np.ndarray, lengths: np.ndarray, n_samples: int = 256, seed: int = 0) -> np.ndarray:
    """``E_{s,a} ||f(s,a; m_train, l_train) - f(s,a; m, l)||^2`` on a grid (mean next states, no noise).

    ``(s, a)`` are uniform in the upright box ``|x| <= 2.4, |x_dot| <= 2, |theta| <= 12 deg,
    |theta_dot| <= 2, |a| <= 1``.

    :param masses: ``[n_m]`` pole masses
    :param lengths: ``[n_l]`` full pole lengths
    :param n_samples: random ``(s, a)`` pairs
    :param seed: numpy seed of the samples
    :return: ``[n_m, n_l]`` mean squared distance of the next states
    """
    rng = np.random.default_rng(seed)
    high = np.array([X_THRESHOLD, 2.0, THETA_THRESHOLD, 2.0])
    s = rng.uniform(-high, high, size=(n_samples, 4))
    a = rng.uniform(-1.0, 1.0, size=(n_samples, 1))
    ref = cartpole_step(s, a, NOMINAL_POLE_MASS, NOMINAL_POLE_LENGTH)
    mass = np.asarray(masses, dtype=np.float64)[:, None, None]
    length = np.asarray(lengths, dtype=np.float64)[None, :, None]
    out = cartpole_step(s[None, None], a[None, None], mass, length)  # [n_m, n_l, S, 4]
    return ((out - ref) ** 2).sum(axis=-1).mean(axis=-1)


def axis_grid(axis: str, n: int) -> np.ndarray:
    """The ``n`` tested values of a parameter: the task suite's test grid (else evenly spaced in its range).

    :param axis: ``"pole_mass"`` or ``"pole_length"``
    :param n: number of values
    :return: ``[n]`` float64 values
    """
    try:
        from sb3_uduc.envs.specs.tasks import TASKS

        return np.asarray(TASKS["CartpoleBalance"].params[axis].test_grid(n), dtype=np.float64)
    except (ImportError, KeyError):  # pragma: no cover - the task suite is always there in a full checkout
        lo, hi = TEST_RANGES[axis]
        return np.linspace(lo, hi, n)


def auc_stats(
    curves: dict[float, dict[int, list[float]]], seeds: Sequence[int], max_reward: float
) -> dict[str, float]:
    """Robust-AUC of one testing curve: of the mean over seeds x episodes, of the median, and its spread over seeds.

    :param curves: tested value -> seed -> episode rewards
    :param seeds: the seeds to pool
    :param max_reward: the largest possible episode reward (the episode length)
    :return: ``robust_auc``, ``robust_auc_median``, ``robust_auc_seed_std`` and ``per_seed`` (one AUC per seed)
    """
    values = np.array(sorted(curves))
    all_rewards = np.array([[r for s in seeds for r in curves[v][s]] for v in values])  # [n_values, S * K]
    per_seed = [robust_auc(values, np.array([curves[v][s] for v in values]), max_reward) for s in seeds]
    return {
        "robust_auc": robust_auc(values, all_rewards, max_reward),
        "robust_auc_median": robust_auc(values, all_rewards, max_reward, quantile=0.5),
        "robust_auc_seed_std": float(np.std(per_seed)),
        "per_seed": per_seed,  # type: ignore[dict-item]
    }
