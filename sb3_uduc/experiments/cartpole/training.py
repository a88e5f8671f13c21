"""The methods' models: the initial ensembles (uduc / ensemble / single / uniform) and Algorithm 2's training.

Training collects its own data: CEM-MPC on the current model acts on the nominal task, and the model is
refitted on all transitions so far every ``model_update_every`` steps.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
import torch

from sb3_uduc.control.physics_ensemble import CartpolePhysicsEnsemble
from sb3_uduc.control.physics_trainer import PhysicsEnsembleTrainer
from sb3_uduc.envs.cartpole import CartpoleBalanceEnv
from sb3_uduc.experiments.cartpole.config import ModelSpec, StudyConfig

__all__ = ["build_ensemble", "train_model"]


def build_ensemble(spec: ModelSpec, cfg: StudyConfig, seed: int) -> CartpolePhysicsEnsemble:
    """The initial ensemble of a method (random init for learned ones, the fixed baselines otherwise).

    :param spec: model configuration
    :param cfg: study configuration
    :param seed: seed of the random initialisation
    :return: the ensemble
    """
    if spec.method == "single":
        return CartpolePhysicsEnsemble.single(spec.ensemble_size, noise_std=cfg.member_std)
    if spec.method == "uniform":
        return CartpolePhysicsEnsemble.uniform(
            spec.ensemble_size, factor=cfg.uniform_factor, noise_std=cfg.member_std
        )
    return CartpolePhysicsEnsemble.random_init(
        spec.ensemble_size, spread=cfg.init_spread, seed=seed, noise_std=cfg.member_std
    )


def train_model(spec: ModelSpec, cfg: StudyConfig, seed: int) -> dict[str, Any]:
    """Algorithm 2 on the nominal task: CEM-MPC on the current model, model updates every ``model_update_every``.

    :param spec: a learned model configuration (``uduc`` or ``ensemble``)
    :param cfg: study configuration
    :param seed: seed of init, trainer, planner and environment
    :return: ``{"spec", "seed", "params" [B, 2] (target), "online_params", "log" (per-update rows),
        "train_returns", "seconds"}``
    """
    torch.manual_seed(seed)
    start = time.perf_counter()
    ensemble = build_ensemble(spec, cfg, seed)
    trainer = PhysicsEnsembleTrainer(
        ensemble,
        loss=spec.loss(cfg.nll_reduction),
        target_rho=cfg.target_rho,
        lr=cfg.lr,
        batch_size=cfg.batch_size,
        epochs=cfg.epochs,
        bootstrap=cfg.bootstrap,
        seed=seed,
    )
    planner = cfg.planner(ensemble, seed)
    env = CartpoleBalanceEnv.make(max_episode_steps=cfg.episode_steps, noise_std=cfg.noise_std)
    obs, _ = env.reset(seed=seed)
    data_o, data_a, data_o2 = [], [], []
    returns: list[float] = []
    episode_return = 0.0
    log: list[dict[str, Any]] = []
    for step in range(1, cfg.train_steps + 1):
        action = planner.plan(obs)
        next_obs, reward, terminated, truncated, _ = env.step(action)
        data_o.append(obs)
        data_a.append(action)
        data_o2.append(next_obs)
        episode_return += float(reward)
        obs = next_obs
        if terminated or truncated:
            returns.append(episode_return)
            episode_return = 0.0
            obs, _ = env.reset()
            planner.reset()
        if step % cfg.model_update_every == 0:
            info = trainer.fit(np.array(data_o), np.array(data_a), np.array(data_o2))
            params = ensemble.numpy_params(use_target=True)
            log.append(
                {
                    "model": spec.key,
                    "seed": seed,
                    "env_steps": step,
                    **info,
                    "mass_min": params[:, 0].min(),
                    "mass_max": params[:, 0].max(),
                    "length_min": params[:, 1].min(),
                    "length_max": params[:, 1].max(),
                }
            )
    return {
        "spec": spec,
        "seed": seed,
        "params": ensemble.numpy_params(use_target=True),
        "online_params": ensemble.numpy_params(use_target=False),
        "log": log,
        "train_returns": returns,
        "seconds": time.perf_counter() - start,
    }
