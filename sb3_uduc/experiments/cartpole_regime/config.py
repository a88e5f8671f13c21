"""The grid of the cart-pole regime study: regimes (σ, epochs), seeds, grids and the Fig. 7 ablations."""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field, replace
from typing import Any

import numpy as np

from sb3_uduc.experiments.cartpole.config import METHODS, ModelSpec, StudyConfig

__all__ = ["RegimeStudyConfig", "regime_key"]


def regime_key(model_noise_std: float, epochs: int | None) -> str:
    """The name of a regime in the cells and tables, e.g. ``"sigma0.1-epochs200"`` (``"sigma0.1"`` untrained).

    :param model_noise_std: the members' std σ
    :param epochs: passes over the data per model update; ``None`` for the untrained methods
    :return: the key
    """
    return f"sigma{model_noise_std:g}" + ("" if epochs is None else f"-epochs{epochs}")


@dataclass(frozen=True)
class RegimeStudyConfig:
    """The grid of the regime study (the CLI flags map onto these fields).

    :param sigmas: the members' std σ of each regime
    :param epochs: passes over the data per model update of each regime
    :param methods: compared methods
    :param seeds: training seeds (the same seeds evaluate every method: common random numbers, paired)
    :param grid_points: tested values per parameter in the main comparison (Table 1's linspace)
    :param eval_episodes: evaluation episodes per seed and tested value
    :param ablation_regime: ``(σ, epochs)`` of the ablations; ``None`` skips them
    :param ablation_seeds: seeds of every ablation configuration
    :param ablation_grid_points: tested values per parameter in the ablations
    :param ablation_inv_taus: the ``1/tau`` values
    :param ablation_sizes: the ensemble sizes B
    :param base: every other setting (Table 6, B = 9, τ = 1, the task's noise 0.01); its ``model_noise_std`` is
        unused (each regime sets its own σ) and kept ``None`` so the committed ``regime.json`` stays valid
    :param workers: worker processes (1 = run in this process)
    """

    sigmas: tuple[float, ...] = (0.01, 0.03, 0.1)
    epochs: tuple[int, ...] = (50, 200)
    methods: tuple[str, ...] = METHODS
    seeds: tuple[int, ...] = (0, 1, 2)
    grid_points: int = 20
    eval_episodes: int = 1
    ablation_regime: tuple[float, int] | None = (0.1, 200)
    ablation_seeds: tuple[int, ...] = (0, 1, 2)
    ablation_grid_points: int = 10
    ablation_inv_taus: tuple[float, ...] = (0.25, 0.5, 1.0, 2.0, 4.0)
    ablation_sizes: tuple[int, ...] = (1, 3, 5, 9, 15)
    base: StudyConfig = field(default_factory=lambda: StudyConfig(model_noise_std=None))
    workers: int = 2

    @classmethod
    def quick(cls) -> RegimeStudyConfig:
        """A smoke test (about a minute): the quick :class:`StudyConfig`, 2 regimes, 2 seeds, 3-point grids.

        :return: the config
        """
        return cls(
            sigmas=(0.01, 0.1),
            epochs=(5,),
            seeds=(0, 1),
            grid_points=3,
            ablation_regime=(0.1, 5),
            ablation_seeds=(0, 1),
            ablation_grid_points=2,
            ablation_inv_taus=(0.5, 1.0),
            ablation_sizes=(3, 9),
            base=StudyConfig.quick(model_noise_std=None),
            workers=1,
        )

    def validate(self) -> None:
        """Raise one clear ``ValueError`` for an invalid configuration."""
        if not self.sigmas or any(not (np.isfinite(s) and s > 0) for s in self.sigmas):
            raise ValueError(f"sigmas must be finite and > 0, got {self.sigmas}")
        if not self.epochs or any(e < 1 for e in self.epochs):
            raise ValueError(f"epochs must be >= 1, got {self.epochs}")
        if len(self.seeds) < 1 or (self.ablation_regime is not None and len(self.ablation_seeds) < 1):
            raise ValueError("need at least one seed for the comparison and for the ablations")
        if self.grid_points < 2 or self.ablation_grid_points < 2:
            raise ValueError("grid_points and ablation_grid_points must be >= 2 (Robust-AUC needs a range)")
        self.main_config(self.sigmas[0], self.epochs[0]).validate()

    def main_config(self, sigma: float, epochs: int) -> StudyConfig:
        """The :class:`StudyConfig` of one regime.

        :param sigma: the members' std
        :param epochs: passes over the data per model update
        :return: the config
        """
        return replace(
            self.base,
            model_noise_std=float(sigma),
            epochs=int(epochs),
            methods=self.methods,
            seeds=self.seeds,
            eval_episodes=self.eval_episodes,
            workers=1,
        )

    def ablation_specs(self) -> dict[str, list[tuple[float, ModelSpec]]]:
        """The Fig. 7 ablations: UDUC with one setting changed from the base (B, τ, self-regularization).

        :return: ablation name -> ``[(x, spec)]``
        """
        base = ModelSpec("uduc", self.base.ensemble_size, self.base.uduc_tau, True)
        return {
            "inv_tau": [(float(x), replace(base, tau=1.0 / x)) for x in self.ablation_inv_taus],
            "ensemble_size": [(float(b), replace(base, ensemble_size=int(b))) for b in self.ablation_sizes],
            "self_regularization": [(1.0, base), (0.0, replace(base, self_regularization=False))],
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> RegimeStudyConfig:
        """The configuration :meth:`to_dict` wrote (e.g. a results folder's ``regime.json``).

        :param data: the settings
        :return: the config
        """

        def tuples(d: dict[str, Any]) -> dict[str, Any]:
            return {k: tuple(v) if isinstance(v, list) else v for k, v in d.items()}

        values = tuples(data)
        values["base"] = StudyConfig(**tuples(data["base"]))
        return cls(**values)

    def to_dict(self) -> dict[str, Any]:
        """JSON-able settings (``workers`` left out: it does not change a number).

        :return: the settings
        """
        out = asdict(self)
        out.pop("workers")
        out["base"].pop("workers", None)
        return json.loads(json.dumps(out))
