"""Configuration of the cart-pole study: the compared methods, one model's spec and the study's sizes.

:class:`StudyConfig` holds every size and hyperparameter (the CLI flags map onto its fields) and builds the
CEM-MPC controller of Table 6 (:meth:`StudyConfig.planner`); :class:`ModelSpec` names one trained or fixed
ensemble configuration.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

from sb3_uduc.control.cem import CEMPlanner
from sb3_uduc.control.physics_ensemble import CartpolePhysicsEnsemble
from sb3_uduc.dynamics.losses import NLL, UDUC, Loss
from sb3_uduc.envs.cartpole import (
    MAX_EPISODE_STEPS,
    NOISE_STD,
    NOMINAL_POLE_LENGTH,
    NOMINAL_POLE_MASS,
    cartpole_terminated,
)

__all__ = ["AXES", "METHODS", "MODEL_NOISE_STD", "NOMINAL", "TEST_RANGES", "ModelSpec", "StudyConfig"]


#: The compared methods of Fig. 6 (``ensemble`` = NLL-trained).
METHODS: tuple[str, ...] = ("uduc", "ensemble", "single", "uniform")
#: The two perturbed parameters and their axis labels.
AXES: dict[str, str] = {"pole_mass": "pole mass m (kg)", "pole_length": "pole length l (m, full length)"}
NOMINAL: dict[str, float] = {"pole_mass": NOMINAL_POLE_MASS, "pole_length": NOMINAL_POLE_LENGTH}
TEST_RANGES: dict[str, tuple[float, float]] = {"pole_mass": (0.05, 10.0), "pole_length": (0.3, 3.0)}
#: The members' default std (``StudyConfig.model_noise_std``): chosen by the cart-pole regime study, where it
#: gave every method its best Robust-AUC (RESULTS.md, "Cart-pole study"; docs/cartpole.md, "The regime study").
MODEL_NOISE_STD: float = 0.03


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

    def loss(self, nll_reduction: str = "mean") -> Loss:
        """The loss a trained method's ensemble is fitted with: Eq. 3 exactly (coefficient 1), or the NLL.

        :param nll_reduction: NLL reduction over the state dims, ``"mean"`` or ``"sum"``
        :return: ``UDUC(coef=1.0, tau=..., self_regularization=...)`` for ``"uduc"``, ``NLL()`` for ``"ensemble"``
        :raises ValueError: for a fixed method (``"single"``, ``"uniform"``)
        """
        if self.method == "uduc":
            return UDUC(
                coef=1.0, tau=self.tau, self_regularization=self.self_regularization, reduction=nll_reduction
            )
        if self.method == "ensemble":
            return NLL(reduction=nll_reduction)
        raise ValueError(f"{self.method!r} is a fixed ensemble; it is not trained with a loss")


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
    :param noise_std: the task's fixed process noise (also the members' std when ``model_noise_std`` is ``None``)
    :param model_noise_std: the members' std (their Gaussian likelihood, the UDUC negatives and the planner's
        particles); ``None`` = ``noise_std``. Default :data:`MODEL_NOISE_STD` = 0.03, three times the task's
        noise: the regime study (``sb3_uduc.experiments.cartpole_regime``, RESULTS.md) found it the best
        Robust-AUC of every method (mass 0.88 against 0.585 at 0.01 and 0.50 at 0.1)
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
    model_noise_std: float | None = MODEL_NOISE_STD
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
        for name in ("noise_std", "model_noise_std"):
            value = getattr(self, name)
            if value is not None and not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be finite and > 0, got {value!r}")
        if any(t <= 0 for t in self.ablation_inv_taus) or any(b < 1 for b in self.ablation_sizes):
            raise ValueError("ablation 1/tau values must be > 0 and ensemble sizes >= 1")

    @property
    def member_std(self) -> float:
        """The members' std: ``model_noise_std``, else the task's ``noise_std``."""
        return self.noise_std if self.model_noise_std is None else float(self.model_noise_std)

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
