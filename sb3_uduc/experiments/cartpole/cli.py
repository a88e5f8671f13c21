"""Command line of the cart-pole study (``python -m sb3_uduc cartpole``)."""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

from sb3_uduc.allocator import tune_malloc_from_env
from sb3_uduc.experiments.cartpole.config import METHODS, StudyConfig
from sb3_uduc.experiments.cartpole.runner import run_study

__all__ = ["main"]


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
        help=f"the task's process noise std (default: {d.noise_std:g})",
    )
    p.add_argument(
        "--model-noise-std",
        type=float,
        help=f"the members' std alone (likelihood, UDUC negatives, planner particles; default: "
        f"{d.member_std:g}, chosen by the regime study, RESULTS.md); pass the --noise-std value for members "
        "that match the task's noise (the default before 2026-12-22)",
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
        ("model_noise_std", "model_noise_std"),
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
