"""Why (or why not) do UDUC's cart-pole members spread? A training-only sensitivity study.

The main study (:mod:`sb3_uduc.experiments.cartpole`) uses one noise level, ``tau = 1`` and the NLL reduction
"mean". With a *fixed* member variance ``sigma^2`` the UDUC loss only sees prediction differences in units of
``sigma`` (and of ``tau``; the "sum" reduction over the 4 state dims multiplies ``L_PE`` by 4: the contrast
then acts as with ``tau / 4`` while the NLL term weighs 4x more), so how far the members can drift apart in
*parameter* space should grow with the noise level. This script measures that directly, without the
(expensive) CEM evaluation:

1. per noise level, collect ``steps`` transitions on the nominal task with CEM-MPC on the true model
   (the same data for every variant);
2. fit NLL and UDUC ensembles (same random initialisation) with Algorithm 2's schedule (a model update
   after every ``update_every`` transitions, ``epochs`` passes each) and report the learned members' range.

Run: ``python -m sb3_uduc.experiments.cartpole_spread`` (about 5 minutes on one core); writes
``spread_study.csv`` into ``--out`` (default ``results/cartpole_spread``).
"""

from __future__ import annotations

import argparse
import csv
import sys
import time
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import torch

from sb3_uduc.control.physics_ensemble import CartpolePhysicsEnsemble
from sb3_uduc.control.physics_trainer import PhysicsEnsembleTrainer
from sb3_uduc.envs.cartpole import NOMINAL_POLE_LENGTH, NOMINAL_POLE_MASS, CartpoleBalanceEnv
from sb3_uduc.experiments.cartpole.config import StudyConfig

__all__ = ["collect_nominal_data", "fit_with_schedule", "main"]


def collect_nominal_data(
    cfg: StudyConfig, steps: int = 500, seed: int = 0
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Transitions of the nominal task under CEM-MPC with the true parameters (``cfg.noise_std`` noise).

    :param cfg: study configuration (noise level, CEM sizes, episode length)
    :param steps: number of transitions
    :param seed: env and planner seed
    :return: ``(obs [steps, 4], actions [steps, 1], next_obs [steps, 4])``
    """
    model = CartpolePhysicsEnsemble.single(cfg.ensemble_size, noise_std=cfg.noise_std)
    planner = cfg.planner(model, seed)
    env = CartpoleBalanceEnv.make(max_episode_steps=cfg.episode_steps, noise_std=cfg.noise_std)
    obs, _ = env.reset(seed=seed)
    o, a, o2 = [], [], []
    for _ in range(steps):
        action = planner.plan(obs)
        nxt, _, terminated, truncated, _ = env.step(action)
        o.append(obs)
        a.append(action)
        o2.append(nxt)
        obs = nxt
        if terminated or truncated:
            obs, _ = env.reset()
            planner.reset()
    return np.array(o), np.array(a), np.array(o2)


def fit_with_schedule(
    data: tuple[np.ndarray, np.ndarray, np.ndarray],
    cfg: StudyConfig,
    loss: str,
    tau: float = 1.0,
    nll_reduction: str = "mean",
    epochs: int = 50,
    seed: int = 0,
) -> np.ndarray:
    """Fit an ensemble on growing prefixes of ``data`` (one update per ``cfg.model_update_every`` rows).

    :param data: ``(obs, actions, next_obs)``
    :param cfg: study configuration (ensemble size, init spread, noise, optimiser settings)
    :param loss: ``"nll"`` or ``"uduc"``
    :param tau: UDUC temperature
    :param nll_reduction: ``"mean"`` or ``"sum"`` over the state dims
    :param epochs: passes over the data per update
    :param seed: init and trainer seed
    :return: ``[B, 2]`` learned (target) ``(pole_mass, pole_length)``
    """
    ens = CartpolePhysicsEnsemble.random_init(
        cfg.ensemble_size, spread=cfg.init_spread, seed=seed, noise_std=cfg.noise_std
    )
    trainer = PhysicsEnsembleTrainer(
        ens,
        loss=loss,
        uduc_tau=tau,
        nll_reduction=nll_reduction,
        target_rho=cfg.target_rho,
        lr=cfg.lr,
        batch_size=cfg.batch_size,
        epochs=epochs,
        bootstrap=cfg.bootstrap,
        seed=seed,
    )
    o, a, o2 = data
    for end in range(cfg.model_update_every, len(o) + 1, cfg.model_update_every):
        trainer.fit(o[:end], a[:end], o2[:end])
    return ens.numpy_params(use_target=True)


def main(argv: Sequence[str] | None = None) -> int:
    """Command line entry point.

    :param argv: arguments without the program name
    :return: exit code
    """
    from rich.console import Console
    from rich.markup import escape
    from rich.progress import Progress
    from rich.table import Table

    p = argparse.ArgumentParser(
        prog="python -m sb3_uduc.experiments.cartpole_spread", description=__doc__.split("\n")[0]
    )
    p.add_argument("--noise-stds", type=float, nargs="+", default=[0.01, 0.03, 0.1])
    p.add_argument("--taus", type=float, nargs="+", default=[1.0, 0.5, 0.25])
    p.add_argument("--reductions", nargs="+", choices=("mean", "sum"), default=["mean", "sum"])
    p.add_argument("--long-epochs", type=int, default=200, help="extra run with this many epochs per update")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, default=Path("results/cartpole_spread"))
    args = p.parse_args(list(sys.argv[1:] if argv is None else argv))
    if any(s <= 0 for s in args.noise_stds) or any(t <= 0 for t in args.taus):
        print("error: noise stds and taus must be > 0", file=sys.stderr)
        return 2
    torch.set_num_threads(1)
    args.out.mkdir(parents=True, exist_ok=True)
    variants: list[tuple[str, float, str, int]] = [("nll", 1.0, r, 50) for r in args.reductions]
    variants += [("uduc", t, r, 50) for t in args.taus for r in args.reductions]
    if args.long_epochs:
        variants += [("nll", 1.0, "mean", args.long_epochs), ("uduc", 1.0, "mean", args.long_epochs)]
    rows: list[dict[str, Any]] = []
    start = time.perf_counter()
    console = Console()
    with Progress(console=console) as progress:
        task = progress.add_task("spread study", total=len(args.noise_stds) * (1 + len(variants)))
        for noise in args.noise_stds:
            cfg = replace(StudyConfig(), noise_std=noise, model_noise_std=None)
            data = collect_nominal_data(cfg, seed=args.seed)
            progress.advance(task)
            for loss, tau, reduction, epochs in variants:
                params = fit_with_schedule(data, cfg, loss, tau, reduction, epochs, args.seed)
                rows.append(
                    {
                        "noise_std": noise,
                        "loss": loss,
                        "tau": tau if loss == "uduc" else "",
                        "nll_reduction": reduction,
                        "epochs": epochs,
                        "seed": args.seed,
                        "mass_min": params[:, 0].min(),
                        "mass_max": params[:, 0].max(),
                        "mass_max_ratio": params[:, 0].max() / NOMINAL_POLE_MASS,
                        "length_min": params[:, 1].min(),
                        "length_max": params[:, 1].max(),
                        "length_max_ratio": params[:, 1].max() / NOMINAL_POLE_LENGTH,
                        "log_mass_std": np.log(params[:, 0]).std(),
                        "log_length_std": np.log(params[:, 1]).std(),
                    }
                )
                progress.advance(task)
    with (args.out / "spread_study.csv").open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
        writer.writeheader()
        for row in rows:
            writer.writerow({k: (f"{v:.4g}" if isinstance(v, float) else v) for k, v in row.items()})
    table = Table(title="Learned member ranges (target parameters, B = 9)")
    for col in ("noise", "loss", "tau", "red.", "epochs", "m range", "l range", "std log m", "std log l"):
        table.add_column(col)
    for r in rows:
        table.add_row(
            f"{r['noise_std']:g}", r["loss"], f"{r['tau']:g}" if r["tau"] != "" else "-", r["nll_reduction"],
            str(r["epochs"]), f"{r['mass_min']:.3g}-{r['mass_max']:.3g}", f"{r['length_min']:.3g}-{r['length_max']:.3g}",
            f"{r['log_mass_std']:.2f}", f"{r['log_length_std']:.2f}",
        )  # fmt: skip
    console.print(table)
    console.print(f"{time.perf_counter() - start:.0f} s; wrote {escape(str(args.out / 'spread_study.csv'))}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
