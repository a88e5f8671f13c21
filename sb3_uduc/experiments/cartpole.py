"""The cart-pole study of the paper (Sec. 4.3, Fig. 6 and 7): physics-parameter ensembles driving CEM-MPC.

One command reproduces the three results and writes PNGs + CSVs into ``--out`` (default ``results/cartpole``)::

    python -m sb3_uduc cartpole            # default size (about 20 min on 2 idle cores)
    python -m sb3_uduc cartpole --quick    # smoke test, ~10 s: checks that everything runs, numbers meaningless

1. **Learned parameters** (``learned_params.png/.csv``, ``mismatch.csv``): the B = 9 learned ``(m_b, l_b)`` of
   every method and seed over a heat map of the prediction mismatch
   ``E_{s,a} ||f(s,a; m_train, l_train) - f(s,a; m, l)||^2`` (mean next states, ``(s, a)`` uniform in the upright
   box ``|x| <= 2.4, |x_dot| <= 2, |theta| <= 12 deg, |theta_dot| <= 2, |a| <= 1``).
2. **Testing curves** (``testing_curves.png/.csv``, ``robust_auc.csv``): episode reward vs pole mass in
   [0.05, 10] and vs pole length in [0.3, 3] (the other parameter nominal), median and 25-75 % band over seeds x
   episodes, dashed line at the training value, Robust-AUC (:mod:`sb3_uduc.evaluation.robust_auc`, mean curve)
   in the legend.
3. **Ablations** (``ablations.png/.csv``): UDUC's Robust-AUC (mean of the mass and length AUCs) vs ``1/tau``,
   vs the number of members B, and with vs without self-regularization.

Training follows Algorithm 2 / Table 6: 500 steps on the nominal task (m = 0.1, l = 1.0) with CEM-MPC on the
current model (target parameters), a model update every 100 steps (``epochs`` passes of batch-32 Adam steps,
lr 1e-3, see :class:`~sb3_uduc.dynamics.physics_trainer.PhysicsEnsembleTrainer`). Methods: ``uduc`` (UDUC loss),
``ensemble`` (NLL), ``single`` (all members = training parameters), ``uniform`` (3 x 3 log-grid around them).
"""

from __future__ import annotations

import argparse
import csv
import json
import multiprocessing as mp
import os
import sys
import time
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch

from sb3_uduc.allocator import tune_malloc_from_env
from sb3_uduc.control.cem import CEMPlanner
from sb3_uduc.envs.cartpole import (
    MAX_EPISODE_STEPS,
    NOISE_STD,
    NOMINAL_POLE_LENGTH,
    NOMINAL_POLE_MASS,
    THETA_THRESHOLD,
    X_THRESHOLD,
    CartpoleBalanceEnv,
    cartpole_step,
    cartpole_terminated,
)
from sb3_uduc.evaluation.robust_auc import robust_auc
from sb3_uduc.dynamics.physics_ensemble import CartpolePhysicsEnsemble
from sb3_uduc.dynamics.physics_trainer import PhysicsEnsembleTrainer

__all__ = [
    "METHODS",
    "ModelSpec",
    "StudyConfig",
    "evaluate_model",
    "main",
    "mismatch_map",
    "run_study",
    "train_model",
]

#: The compared methods of Fig. 6 (``ensemble`` = NLL-trained).
METHODS: tuple[str, ...] = ("uduc", "ensemble", "single", "uniform")
#: The two perturbed parameters and their axis labels.
AXES: dict[str, str] = {"pole_mass": "pole mass m (kg)", "pole_length": "pole length l (m, full length)"}
NOMINAL: dict[str, float] = {"pole_mass": NOMINAL_POLE_MASS, "pole_length": NOMINAL_POLE_LENGTH}
TEST_RANGES: dict[str, tuple[float, float]] = {"pole_mass": (0.05, 10.0), "pole_length": (0.3, 3.0)}


@dataclass(frozen=True)
class ModelSpec:
    """One trained (or fixed) ensemble configuration.

    :param method: ``"uduc"``, ``"ensemble"``, ``"single"`` or ``"uniform"``
    :param ensemble_size: B
    :param tau: UDUC temperature
    :param self_regularization: UDUC self-regularization
    """

    method: str
    ensemble_size: int = 9
    tau: float = 1.0
    self_regularization: bool = True

    @property
    def trained(self) -> bool:
        """Whether the parameters are learned (uduc/ensemble) rather than fixed (single/uniform)."""
        return self.method in ("uduc", "ensemble")

    @property
    def key(self) -> str:
        """Readable unique name, e.g. ``uduc[B=9,tau=1,self=1]``."""
        if self.method != "uduc":
            return f"{self.method}[B={self.ensemble_size}]"
        return f"uduc[B={self.ensemble_size},tau={self.tau:g},self={int(self.self_regularization)}]"


@dataclass(frozen=True)
class StudyConfig:
    """All sizes and hyperparameters of the study (the CLI flags map onto these fields).

    :param seeds: training seeds (each seed: its own ensemble init, data, CEM and evaluation episodes)
    :param eval_episodes: evaluation episodes per seed and tested value
    :param grid_points: tested values per parameter (Table 1: 20)
    :param methods: compared methods (subset of :data:`METHODS`)
    :param ensemble_size: B (paper: 9)
    :param uduc_tau: UDUC temperature of the main comparison (paper: 1)
    :param train_steps: environment steps on the nominal task (Table 6: 500)
    :param model_update_every: model update frequency in steps (Table 6: 100)
    :param epochs: passes over the data per model update
    :param batch_size: model minibatch size (Table 6: 32)
    :param lr: model learning rate (Table 6: 1e-3)
    :param target_rho: Polyak rate of the target parameters per gradient step
    :param nll_reduction: NLL reduction over the state dims (``"mean"`` or ``"sum"``)
    :param bootstrap: one bootstrap resample of the data per member
    :param init_spread: learned members start log-uniform in ``[nominal / s, nominal * s]``
    :param uniform_factor: the ``uniform`` baseline's grid spans ``[nominal / f, nominal * f]``
    :param noise_std: the task's fixed process noise (also the members' std)
    :param episode_steps: episode length (paper: 100)
    :param horizon: CEM planning horizon (Table 6: 15)
    :param iterations: CEM iterations (Table 6: 5)
    :param population: CEM population (Table 6: 500)
    :param elite_ratio: CEM elite ratio (Table 6: 0.1)
    :param particles: CEM particles (Table 6: 20)
    :param ablations: run the Fig. 7 ablations
    :param ablation_seeds: seeds of every ablation configuration
    :param ablation_grid_points: tested values per parameter in the ablations
    :param ablation_eval_episodes: episodes per seed and value in the ablations
    :param ablation_inv_taus: the ``1/tau`` values
    :param ablation_sizes: the ensemble sizes B
    :param heatmap_points: heat-map resolution per axis (log-spaced)
    :param heatmap_samples: random ``(s, a)`` pairs averaged in the mismatch
    :param workers: worker processes (1 = run in this process)
    """

    seeds: tuple[int, ...] = (0, 1)
    eval_episodes: int = 1
    grid_points: int = 20
    methods: tuple[str, ...] = METHODS
    ensemble_size: int = 9
    uduc_tau: float = 1.0
    train_steps: int = 500
    model_update_every: int = 100
    epochs: int = 50
    batch_size: int = 32
    lr: float = 1e-3
    target_rho: float = 0.01
    nll_reduction: str = "mean"
    bootstrap: bool = True
    init_spread: float = 2.0
    uniform_factor: float = 2.0
    noise_std: float = NOISE_STD
    episode_steps: int = MAX_EPISODE_STEPS
    horizon: int = 15
    iterations: int = 5
    population: int = 500
    elite_ratio: float = 0.1
    particles: int = 20
    ablations: bool = True
    ablation_seeds: tuple[int, ...] = (0,)
    ablation_grid_points: int = 8
    ablation_eval_episodes: int = 1
    ablation_inv_taus: tuple[float, ...] = (0.25, 0.5, 1.0, 2.0, 4.0)
    ablation_sizes: tuple[int, ...] = (1, 3, 5, 9, 15)
    heatmap_points: int = 40
    heatmap_samples: int = 256
    workers: int = 2

    @classmethod
    def quick(cls, **overrides: Any) -> StudyConfig:
        """A smoke-test configuration (~10 s on 2 cores: tiny CEM, 15-step episodes, 3-point grids).

        It checks that the whole study runs and writes every output; its numbers mean nothing: 15-step
        (0.3 s) episodes are too short to tell the methods apart, every method gets Robust-AUC 1.000.

        :param overrides: fields to change
        :return: the config
        """
        base = cls(
            seeds=(0,),
            grid_points=3,
            train_steps=40,
            model_update_every=20,
            epochs=5,
            episode_steps=15,
            horizon=6,
            iterations=2,
            population=32,
            particles=2,
            ablation_grid_points=2,
            ablation_inv_taus=(0.5, 1.0),
            ablation_sizes=(3, 9),
            heatmap_points=8,
            heatmap_samples=32,
            workers=1,
        )
        return replace(base, **overrides)

    def validate(self) -> None:
        """Raise one clear ``ValueError`` for an invalid configuration."""
        bad = [m for m in self.methods if m not in METHODS]
        if bad or not self.methods:
            raise ValueError(f"unknown method(s) {bad}; valid choices: {', '.join(METHODS)}")
        if not self.seeds:
            raise ValueError("need at least one seed")
        for name in ("eval_episodes", "grid_points", "train_steps", "model_update_every", "episode_steps"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.grid_points < 2 or (self.ablations and self.ablation_grid_points < 2):
            raise ValueError("grid_points and ablation_grid_points must be >= 2 (Robust-AUC needs a range)")
        if self.workers < 1:
            raise ValueError(f"workers must be >= 1, got {self.workers}")
        if any(t <= 0 for t in self.ablation_inv_taus) or any(b < 1 for b in self.ablation_sizes):
            raise ValueError("ablation 1/tau values must be > 0 and ensemble sizes >= 1")

    def planner(self, ensemble: CartpolePhysicsEnsemble, seed: int) -> CEMPlanner:
        """The CEM-MPC controller of Table 6 on ``ensemble``.

        :param ensemble: the model (its target parameters are planned with)
        :param seed: planner seed
        :return: the planner
        """
        return CEMPlanner(
            ensemble,
            action_dim=1,
            horizon=self.horizon,
            iterations=self.iterations,
            population=self.population,
            elite_ratio=self.elite_ratio,
            particles=self.particles,
            termination_fn=cartpole_terminated,
            use_target=True,
            seed=seed,
        )


# --------------------------------------------------------------------------------------------- building models
def build_ensemble(spec: ModelSpec, cfg: StudyConfig, seed: int) -> CartpolePhysicsEnsemble:
    """The initial ensemble of a method (random init for learned ones, the fixed baselines otherwise).

    :param spec: model configuration
    :param cfg: study configuration
    :param seed: seed of the random initialisation
    :return: the ensemble
    """
    if spec.method == "single":
        return CartpolePhysicsEnsemble.single(spec.ensemble_size, noise_std=cfg.noise_std)
    if spec.method == "uniform":
        return CartpolePhysicsEnsemble.uniform(
            spec.ensemble_size, factor=cfg.uniform_factor, noise_std=cfg.noise_std
        )
    return CartpolePhysicsEnsemble.random_init(
        spec.ensemble_size, spread=cfg.init_spread, seed=seed, noise_std=cfg.noise_std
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
        loss="uduc" if spec.method == "uduc" else "nll",
        uduc_tau=spec.tau,
        self_regularization=spec.self_regularization,
        nll_reduction=cfg.nll_reduction,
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


# --------------------------------------------------------------------------------------------- evaluation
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
    ensemble = CartpolePhysicsEnsemble(params[:, 0], params[:, 1], noise_std=cfg.noise_std, learnable=False)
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


# --------------------------------------------------------------------------------------------- job running
def _worker_init() -> None:
    torch.set_num_threads(1)


def _run_job(job: tuple[Any, ...]) -> tuple[tuple[Any, ...], Any]:
    kind = job[0]
    if kind == "train":
        _, spec, cfg, seed = job
        return job, train_model(spec, cfg, seed)
    _, spec, cfg, seed, params, axis, value, episodes = job
    return job, evaluate_model(params, axis, value, cfg, seed, episodes)


def _run_jobs(
    jobs: list[tuple[Any, ...]], workers: int, description: str, progress: Any
) -> list[tuple[Any, Any]]:
    task = progress.add_task(description, total=len(jobs))
    results: list[tuple[Any, Any]] = []
    if workers == 1:
        for job in jobs:
            results.append(_run_job(job))
            progress.advance(task)
        return results
    ctx = mp.get_context("spawn")
    with ctx.Pool(processes=workers, initializer=_worker_init) as pool:
        for res in pool.imap_unordered(_run_job, jobs):
            results.append(res)
            progress.advance(task)
    return results


def _main_specs(cfg: StudyConfig) -> list[ModelSpec]:
    return [ModelSpec(m, cfg.ensemble_size, cfg.uduc_tau, True) for m in cfg.methods]


def _ablation_specs(cfg: StudyConfig) -> dict[str, list[tuple[float, ModelSpec]]]:
    base = ModelSpec("uduc", cfg.ensemble_size, cfg.uduc_tau, True)
    return {
        "inv_tau": [(x, replace(base, tau=1.0 / x)) for x in cfg.ablation_inv_taus],
        "ensemble_size": [(float(b), replace(base, ensemble_size=int(b))) for b in cfg.ablation_sizes],
        "self_regularization": [(1.0, base), (0.0, replace(base, self_regularization=False))],
    }


def run_study(cfg: StudyConfig, out: Path, console: Any = None) -> dict[str, Any]:
    """Run everything and write the CSVs, PNGs and ``summary.json`` into ``out``.

    :param cfg: study configuration
    :param out: output folder (created)
    :param console: a :class:`rich.console.Console` (default: a new one)
    :return: the summary dictionary (also written to ``summary.json``)
    """
    from rich.console import Console
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    cfg.validate()
    console = console or Console()
    out.mkdir(parents=True, exist_ok=True)
    torch.set_num_threads(1)
    t0 = time.perf_counter()
    main_specs = _main_specs(cfg)
    abl = _ablation_specs(cfg) if cfg.ablations else {}
    # which (spec, seed) need training / which fixed models exist
    wanted: dict[tuple[ModelSpec, int], None] = {}
    for spec in main_specs:
        for seed in cfg.seeds:
            wanted[(spec, seed)] = None
    for entries in abl.values():
        for _, spec in entries:
            for seed in cfg.ablation_seeds:
                wanted[(spec, seed)] = None
    train_jobs = [("train", spec, cfg, seed) for (spec, seed) in wanted if spec.trained]
    columns = (
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
    )
    models: dict[tuple[ModelSpec, int], np.ndarray] = {}
    train_results: list[dict[str, Any]] = []
    with Progress(*columns, console=console) as progress:
        for _, res in _run_jobs(train_jobs, cfg.workers, "train (Algorithm 2, nominal task)", progress):
            models[(res["spec"], res["seed"])] = res["params"]
            train_results.append(res)
        for spec, seed in wanted:
            if not spec.trained:
                models[(spec, seed)] = build_ensemble(spec, cfg, seed).numpy_params()
        eval_jobs: list[tuple[Any, ...]] = []
        grids = {ax: _grid(ax, cfg.grid_points) for ax in AXES}
        abl_grids = {ax: _grid(ax, cfg.ablation_grid_points) for ax in AXES}
        for spec in main_specs:
            for seed in cfg.seeds:
                for ax, grid in grids.items():
                    for v in grid:
                        eval_jobs.append(
                            ("eval", spec, cfg, seed, models[(spec, seed)], ax, v, cfg.eval_episodes)
                        )
        abl_jobs: list[tuple[Any, ...]] = []
        for entries in abl.values():
            for _, spec in entries:
                for seed in cfg.ablation_seeds:
                    for ax, grid in abl_grids.items():
                        for v in grid:
                            job = (
                                "eval",
                                spec,
                                cfg,
                                seed,
                                models[(spec, seed)],
                                ax,
                                v,
                                cfg.ablation_eval_episodes,
                            )
                            abl_jobs.append(job)
        abl_jobs = list({(j[1], j[3], j[5], float(j[6])): j for j in abl_jobs}.values())  # drop duplicates
        eval_results = _run_jobs(eval_jobs, cfg.workers, "evaluate testing curves", progress)
        abl_results = _run_jobs(abl_jobs, cfg.workers, "evaluate ablations", progress) if abl_jobs else []
    wall = time.perf_counter() - t0
    summary = _write_outputs(cfg, out, main_specs, abl, models, train_results, eval_results, abl_results)
    summary["wall_seconds"] = wall
    summary["config"] = {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(cfg).items()}
    summary["command"] = " ".join(sys.argv)
    (out / "summary.json").write_text(json.dumps(summary, indent=2, default=_json_default))
    _print_summary(console, summary, out)
    return summary


def _grid(axis: str, n: int) -> np.ndarray:
    try:
        from sb3_uduc.envs.specs import TASKS

        return np.asarray(TASKS["CartpoleBalance"].params[axis].test_grid(n), dtype=np.float64)
    except (ImportError, KeyError):  # pragma: no cover - the task suite is always there in a full checkout
        lo, hi = TEST_RANGES[axis]
        return np.linspace(lo, hi, n)


def _json_default(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    return str(obj)


def _write_csv(path: Path, rows: Iterable[dict[str, Any]]) -> None:
    rows = list(rows)
    if not rows:
        return
    fields: list[str] = []
    for row in rows:
        fields.extend(k for k in row if k not in fields)
    with path.open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=fields)
        writer.writeheader()
        for row in rows:
            writer.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in row.items()})


def _collect(
    results: list[tuple[Any, Any]],
) -> dict[tuple[ModelSpec, str], dict[float, dict[int, list[float]]]]:
    """(spec, axis) -> value -> seed -> episode rewards."""
    table: dict[tuple[ModelSpec, str], dict[float, dict[int, list[float]]]] = {}
    for job, rewards in results:
        _, spec, _, seed, _, axis, value, _ = job
        table.setdefault((spec, axis), {}).setdefault(float(value), {})[seed] = rewards
    return table


def _auc_stats(
    curves: dict[float, dict[int, list[float]]], seeds: Sequence[int], max_reward: float
) -> dict[str, float]:
    values = np.array(sorted(curves))
    all_rewards = np.array([[r for s in seeds for r in curves[v][s]] for v in values])  # [n_values, S * K]
    per_seed = [robust_auc(values, np.array([curves[v][s] for v in values]), max_reward) for s in seeds]
    return {
        "robust_auc": robust_auc(values, all_rewards, max_reward),
        "robust_auc_median": robust_auc(values, all_rewards, max_reward, quantile=0.5),
        "robust_auc_seed_std": float(np.std(per_seed)),
        "per_seed": per_seed,  # type: ignore[dict-item]
    }


def _spread(params: np.ndarray) -> dict[str, float]:
    return {
        "mass_min": float(params[:, 0].min()),
        "mass_max": float(params[:, 0].max()),
        "length_min": float(params[:, 1].min()),
        "length_max": float(params[:, 1].max()),
        "log_mass_std": float(np.log(params[:, 0]).std()),
        "log_length_std": float(np.log(params[:, 1]).std()),
    }


def _write_outputs(
    cfg: StudyConfig,
    out: Path,
    main_specs: list[ModelSpec],
    abl: dict[str, list[tuple[float, ModelSpec]]],
    models: dict[tuple[ModelSpec, int], np.ndarray],
    train_results: list[dict[str, Any]],
    eval_results: list[tuple[Any, Any]],
    abl_results: list[tuple[Any, Any]],
) -> dict[str, Any]:
    summary: dict[str, Any] = {"learned_params": {}, "robust_auc": {}, "ablations": {}}
    # 1. learned parameters + mismatch heat map
    rows = []
    for (spec, seed), params in sorted(models.items(), key=lambda kv: (kv[0][0].key, kv[0][1])):
        for b, (mass, length) in enumerate(params):
            rows.append(
                {
                    "model": spec.key,
                    "method": spec.method,
                    "seed": seed,
                    "member": b,
                    "pole_mass": mass,
                    "pole_length": length,
                }
            )
    _write_csv(out / "learned_params.csv", rows)
    for spec in main_specs:
        stats = [_spread(models[(spec, s)]) for s in cfg.seeds]
        summary["learned_params"][spec.method] = {
            k: float(np.mean([st[k] for st in stats])) for k in stats[0]
        } | {"mass_max_over_seeds": max(st["mass_max"] for st in stats)}
    _write_csv(out / "training_log.csv", (row for res in train_results for row in res["log"]))
    _write_csv(
        out / "training_returns.csv",
        (
            {
                "model": r["spec"].key,
                "seed": r["seed"],
                "episode": i,
                "return": ret,
                "train_seconds": r["seconds"],
            }
            for r in train_results
            for i, ret in enumerate(r["train_returns"])
        ),
    )
    m_grid = np.geomspace(*TEST_RANGES["pole_mass"], cfg.heatmap_points)
    l_grid = np.geomspace(*TEST_RANGES["pole_length"], cfg.heatmap_points)
    mismatch = mismatch_map(m_grid, l_grid, cfg.heatmap_samples)
    _write_csv(
        out / "mismatch.csv",
        (
            {"pole_mass": mass, "pole_length": length, "mismatch": mismatch[i, j]}
            for i, mass in enumerate(m_grid)
            for j, length in enumerate(l_grid)
        ),
    )
    # 2. testing curves
    table = _collect(eval_results)
    _write_csv(
        out / "testing_curves.csv",
        (
            {
                "model": spec.key,
                "method": spec.method,
                "axis": ax,
                "value": v,
                "seed": s,
                "episode": k,
                "return": r,
            }
            for (spec, ax), curves in table.items()
            for v, by_seed in sorted(curves.items())
            for s, rewards in sorted(by_seed.items())
            for k, r in enumerate(rewards)
        ),
    )
    auc_rows = []
    for spec in main_specs:
        summary["robust_auc"][spec.method] = {}
        for ax in AXES:
            st = _auc_stats(table[(spec, ax)], cfg.seeds, float(cfg.episode_steps))
            summary["robust_auc"][spec.method][ax] = st
            auc_rows.append(
                {"method": spec.method, "axis": ax, **{k: v for k, v in st.items() if k != "per_seed"}}
            )
    _write_csv(out / "robust_auc.csv", auc_rows)
    # 3. ablations
    abl_table = _collect(abl_results)
    abl_rows = []
    for name, entries in abl.items():
        summary["ablations"][name] = []
        for x, spec in entries:
            per_seed = []
            for seed in cfg.ablation_seeds:
                aucs = [
                    _auc_stats(
                        {v: {seed: r[seed]} for v, r in abl_table[(spec, ax)].items()},
                        [seed],
                        float(cfg.episode_steps),
                    )["robust_auc"]
                    for ax in AXES
                ]
                per_seed.append(aucs)
                abl_rows.append(
                    {
                        "ablation": name,
                        "setting": x,
                        "model": spec.key,
                        "seed": seed,
                        "auc_mass": aucs[0],
                        "auc_length": aucs[1],
                        "auc_mean": float(np.mean(aucs)),
                    }
                )
            arr = np.array(per_seed)
            summary["ablations"][name].append(
                {
                    "setting": x,
                    "model": spec.key,
                    "auc_mass": float(arr[:, 0].mean()),
                    "auc_length": float(arr[:, 1].mean()),
                    "auc_mean": float(arr.mean()),
                }
            )
    _write_csv(out / "ablations.csv", abl_rows)
    _plots(cfg, out, main_specs, models, m_grid, l_grid, mismatch, table, summary)
    return summary


def _plots(
    cfg: StudyConfig,
    out: Path,
    main_specs: list[ModelSpec],
    models: dict[tuple[ModelSpec, int], np.ndarray],
    m_grid: np.ndarray,
    l_grid: np.ndarray,
    mismatch: np.ndarray,
    table: dict[tuple[ModelSpec, str], dict[float, dict[int, list[float]]]],
    summary: dict[str, Any],
) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import LogNorm

    colors = {"uduc": "tab:red", "ensemble": "tab:blue", "single": "tab:green", "uniform": "tab:purple"}
    markers = {"uduc": "o", "ensemble": "s", "single": "^", "uniform": "D"}
    # learned parameters over the mismatch heat map
    fig, ax = plt.subplots(figsize=(7, 5.5))
    mesh = ax.pcolormesh(
        m_grid, l_grid, np.maximum(mismatch.T, 1e-12), norm=LogNorm(), cmap="Greys", shading="auto"
    )
    fig.colorbar(mesh, ax=ax, label="prediction mismatch E||f(train) - f(m, l)||²")
    for spec in main_specs:
        pts = np.concatenate([models[(spec, s)] for s in cfg.seeds])
        ax.scatter(
            pts[:, 0], pts[:, 1], s=28, c=colors[spec.method], marker=markers[spec.method], alpha=0.75,
            edgecolors="k", linewidths=0.4, label=f"{spec.method} ({len(cfg.seeds)} seeds x {spec.ensemble_size})",
        )  # fmt: skip
    ax.scatter(
        [NOMINAL_POLE_MASS],
        [NOMINAL_POLE_LENGTH],
        marker="*",
        s=260,
        c="gold",
        edgecolors="k",
        zorder=5,
        label="training",
    )
    ax.set(xscale="log", yscale="log", xlabel=AXES["pole_mass"], ylabel=AXES["pole_length"])
    ax.set_title("Learned physics parameters (target copies) over the prediction mismatch")
    ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "learned_params.png", dpi=120)
    plt.close(fig)
    # testing curves
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.5))
    for ax, axis in zip(axes, AXES, strict=True):
        for spec in main_specs:
            curves = table[(spec, axis)]
            values = np.array(sorted(curves))
            rewards = np.array([[r for s in cfg.seeds for r in curves[v][s]] for v in values])
            q25, q50, q75 = np.quantile(rewards, [0.25, 0.5, 0.75], axis=1)
            auc = summary["robust_auc"][spec.method][axis]["robust_auc"]
            ax.plot(
                values,
                q50,
                color=colors[spec.method],
                marker=markers[spec.method],
                ms=4,
                label=f"{spec.method} ({auc:.3f})",
            )
            ax.fill_between(values, q25, q75, color=colors[spec.method], alpha=0.15)
        ax.axvline(NOMINAL[axis], color="k", ls="--", lw=1)
        ax.set(
            xlabel=AXES[axis],
            ylabel="episode reward",
            ylim=(-0.03 * cfg.episode_steps, 1.03 * cfg.episode_steps),
        )
        ax.legend(title="method (Robust-AUC)", fontsize=8)
    n = len(cfg.seeds) * cfg.eval_episodes
    fig.suptitle(f"Cart-pole testing curves: median and 25-75% over {n} episodes ({len(cfg.seeds)} seeds)")
    fig.tight_layout()
    fig.savefig(out / "testing_curves.png", dpi=120)
    plt.close(fig)
    # ablations
    abl = summary["ablations"]
    if abl:
        fig, axes = plt.subplots(1, 3, figsize=(13, 4))
        titles = {
            "inv_tau": "1 / tau",
            "ensemble_size": "number of members B",
            "self_regularization": "self-regularization",
        }
        for ax, name in zip(axes, ("inv_tau", "ensemble_size", "self_regularization"), strict=True):
            entries = abl[name]
            xs = [e["setting"] for e in entries]
            if name == "self_regularization":
                ax.bar(
                    ["with" if x else "without" for x in xs],
                    [e["auc_mean"] for e in entries],
                    color=["tab:red", "tab:gray"],
                )
            else:
                for key, style in (("auc_mean", "-o"), ("auc_mass", ":s"), ("auc_length", ":^")):
                    ax.plot(xs, [e[key] for e in entries], style, label=key.replace("auc_", ""))
                ax.legend(fontsize=8)
                if name == "inv_tau":
                    ax.set_xscale("log", base=2)
            ax.set(xlabel=titles[name], ylabel="Robust-AUC", ylim=(0, 1))
        fig.suptitle(
            f"UDUC ablations (Robust-AUC, {len(cfg.ablation_seeds)} seed(s), {cfg.ablation_grid_points} values per parameter)"
        )
        fig.tight_layout()
        fig.savefig(out / "ablations.png", dpi=120)
        plt.close(fig)


def _print_summary(console: Any, summary: dict[str, Any], out: Path) -> None:
    from rich.table import Table

    table = Table(title="Cart-pole study: Robust-AUC (mean curve) and learned parameters")
    for col in ("method", "AUC mass", "AUC length", "m range", "l range"):
        table.add_column(col)
    for method, aucs in summary["robust_auc"].items():
        lp = summary["learned_params"][method]
        table.add_row(
            method,
            f"{aucs['pole_mass']['robust_auc']:.3f}",
            f"{aucs['pole_length']['robust_auc']:.3f}",
            f"{lp['mass_min']:.3g}-{lp['mass_max']:.3g}",
            f"{lp['length_min']:.3g}-{lp['length_max']:.3g}",
        )
    console.print(table)
    console.print(f"wall time {summary['wall_seconds']:.0f} s; results in {out}")


# --------------------------------------------------------------------------------------------- CLI
def _parser() -> argparse.ArgumentParser:
    d, q = StudyConfig(), StudyConfig.quick()

    def ints(values: Sequence[int]) -> str:
        return " ".join(str(v) for v in values)

    p = argparse.ArgumentParser(
        prog="python -m sb3_uduc cartpole",
        description="The paper's cart-pole study (Fig. 6 and 7): physics-parameter ensembles + CEM-MPC. "
        "The default size takes about 20 min on 2 idle cores; defaults below are those of the full study, "
        "with the --quick value where it differs.",
    )
    p.add_argument(
        "--quick",
        action="store_true",
        help=f"smoke test, not a result: {len(q.seeds)} seed, {q.grid_points} tested values per parameter, "
        f"{q.train_steps} training steps, {q.episode_steps}-step episodes, a tiny CEM; checks in about 10 s that "
        f"the study runs and writes every output. Its Robust-AUCs mean nothing: {q.episode_steps}-step "
        "episodes are too short to tell the methods apart (every method gets 1.000)",
    )
    p.add_argument(
        "--out", type=Path, default=Path("results/cartpole"), help="output folder (default: %(default)s)"
    )
    p.add_argument(
        "--seeds",
        type=int,
        nargs="+",
        help=f"training seeds (default: {ints(d.seeds)}; --quick: {ints(q.seeds)}; RESULTS.md also has 0 1 2)",
    )
    p.add_argument(
        "--episodes",
        type=int,
        help=f"evaluation episodes per seed and tested value (default: {d.eval_episodes})",
    )
    p.add_argument(
        "--grid-points",
        type=int,
        help=f"tested values per parameter (default: {d.grid_points}; --quick: {q.grid_points})",
    )
    p.add_argument(
        "--methods",
        nargs="+",
        choices=METHODS,
        help=f"compared methods (default: all: {' '.join(d.methods)})",
    )
    p.add_argument(
        "--tau", type=float, help=f"UDUC temperature of the main comparison (default: {d.uduc_tau:g})"
    )
    p.add_argument(
        "--epochs",
        type=int,
        help=f"passes over the data per model update (default: {d.epochs}; --quick: {q.epochs})",
    )
    p.add_argument(
        "--noise-std",
        type=float,
        help=f"process noise std of the task and the model (default: {d.noise_std:g})",
    )
    p.add_argument(
        "--nll-reduction",
        choices=("mean", "sum"),
        help=f"NLL reduction over the state dims (default: {d.nll_reduction})",
    )
    p.add_argument("--no-ablations", action="store_true", help="skip the Fig. 7 ablations")
    p.add_argument(
        "--ablation-seeds",
        type=int,
        nargs="+",
        help=f"seeds of the ablations (default: {ints(d.ablation_seeds)})",
    )
    p.add_argument(
        "--workers",
        type=int,
        help=f"worker processes (default: {d.workers}; --quick: {q.workers}; 1 = no pool)",
    )
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Command line entry point (``python -m sb3_uduc cartpole``).

    :param argv: arguments without the program name
    :return: exit code
    """
    args = _parser().parse_args(list(sys.argv[1:] if argv is None else argv))
    tune_malloc_from_env()
    cfg = StudyConfig.quick() if args.quick else StudyConfig()
    overrides: dict[str, Any] = {}
    for flag, fld in (
        ("seeds", "seeds"),
        ("episodes", "eval_episodes"),
        ("grid_points", "grid_points"),
        ("methods", "methods"),
        ("tau", "uduc_tau"),
        ("epochs", "epochs"),
        ("noise_std", "noise_std"),
        ("nll_reduction", "nll_reduction"),
        ("ablation_seeds", "ablation_seeds"),
        ("workers", "workers"),
    ):
        value = getattr(args, flag)
        if value is not None:
            overrides[fld] = tuple(value) if isinstance(value, list) else value
    if args.no_ablations:
        overrides["ablations"] = False
    cfg = replace(cfg, **overrides)
    try:
        cfg.validate()
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    run_study(cfg, args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
