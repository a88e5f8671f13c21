"""Command line of the regime study: ``python -m sb3_uduc cartpole-regime`` (``make cartpole-regime``)."""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

from sb3_uduc.experiments.cartpole_regime import __doc__ as STUDY_DOC
from sb3_uduc.experiments.cartpole_regime.config import RegimeStudyConfig
from sb3_uduc.experiments.cartpole_regime.runner import run_regime_study

__all__ = ["main"]


def _parser() -> argparse.ArgumentParser:
    d, q = RegimeStudyConfig(), RegimeStudyConfig.quick()
    p = argparse.ArgumentParser(
        prog="python -m sb3_uduc cartpole-regime",
        description=(STUDY_DOC or "").split("\n\n")[0]
        + " Resumable: rerun with the same --out to continue a killed run.",
    )
    p.add_argument("--out", type=Path, default=Path("results/cartpole_regime"), help="results folder")
    p.add_argument("--quick", action="store_true", help="smoke test (about a minute; numbers mean nothing)")
    p.add_argument("--report-only", action="store_true", help="recompute the tables and figures of --out")
    p.add_argument("--sigmas", type=float, nargs="+", help=f"members' std σ (default: {d.sigmas})")
    p.add_argument("--epochs", type=int, nargs="+", help=f"epochs per model update (default: {d.epochs})")
    p.add_argument("--seeds", type=int, nargs="+", help=f"training seeds (default: {d.seeds})")
    p.add_argument("--grid-points", type=int, help=f"tested values per parameter (default: {d.grid_points})")
    p.add_argument(
        "--ablation-regime",
        nargs=2,
        metavar=("SIGMA", "EPOCHS"),
        help=f"the regime of the ablations (default: {d.ablation_regime}; 'none none' skips them)",
    )
    p.add_argument("--ablation-seeds", type=int, nargs="+", help=f"(default: {d.ablation_seeds})")
    p.add_argument(
        "--workers", type=int, help=f"worker processes (default: {d.workers}; --quick: {q.workers})"
    )
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Command line entry point.

    :param argv: arguments without the program name
    :return: exit code
    """
    args = _parser().parse_args(list(sys.argv[1:] if argv is None else argv))
    if args.report_only:
        from sb3_uduc.experiments.cartpole_regime.report import write_report

        write_report(args.out)
        return 0
    cfg = RegimeStudyConfig.quick() if args.quick else RegimeStudyConfig()
    overrides: dict[str, Any] = {}
    for name in ("sigmas", "epochs", "seeds", "ablation_seeds"):
        if getattr(args, name) is not None:
            overrides[name] = tuple(getattr(args, name))
    for name in ("grid_points", "workers"):
        if getattr(args, name) is not None:
            overrides[name] = getattr(args, name)
    if args.ablation_regime is not None:
        s, e = args.ablation_regime
        overrides["ablation_regime"] = None if s.lower() == "none" else (float(s), int(e))
    cfg = replace(cfg, **overrides)
    try:
        cfg.validate()
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    run_regime_study(cfg, args.out)
    return 0
