"""``python -m sb3_uduc tune-reg``: the paper's coefficient protocol for one loss, automated and resumable.

Runs the model-level check (:mod:`~sb3_uduc.model_check.cli`; same data options, same output folder, so the
losses of one task share data and NLL's fits) over a coefficient grid, screens the coefficients
(:func:`~sb3_uduc.model_check.tune.screen`), confirms the candidates with RL runs against MBPO
(:func:`~sb3_uduc.model_check.tune.confirm`) and writes the decision to ``tune-<loss>.json``.

    python -m sb3_uduc tune-reg --env walker_stand --loss uduc --model RUN.zip --out results/tune/walker_stand
    python -m sb3_uduc tune-reg --env walker_stand --loss uduc --model RUN.zip --tau 2 --screen-only
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence

__all__ = ["DEFAULT_GRID", "main"]

#: The paper's grid {1e-6, ..., 1e0}, extended beyond 1 (where UDUC's effect starts at our scale).
DEFAULT_GRID: tuple[float, ...] = (1e-6, 1e-5, 1e-4, 1e-3, 1e-2, 1e-1, 1.0, 3.0, 10.0)


def build_parser() -> argparse.ArgumentParser:
    """:return: the ``tune-reg`` parser (the ``model-check`` options plus the tuner's)"""
    from sb3_uduc.model_check.cli import build_parser as check_parser

    p = check_parser()
    p.prog = "python -m sb3_uduc tune-reg"
    p.description = __doc__.split("\n\n")[0]
    p.add_argument("--loss", required=True, choices=("l2", "fdiv", "uduc"), help="the regularized loss")
    p.add_argument("--grid", nargs="+", type=float, default=list(DEFAULT_GRID), help="coefficients to screen")
    p.add_argument("--tau", type=float, default=1.0, help="UDUC's temperature")
    p.add_argument("--reduction", choices=("mean", "sum"), default="mean", help="NLL reduction over dims")
    p.add_argument("--r2-tolerance", type=float, default=0.02, help="largest accepted drop of nominal R^2")
    p.add_argument(
        "--min-effect", type=float, default=0.05, help="smallest relative change that is not inert"
    )
    p.add_argument("--screen-only", action="store_true", help="stop after the screen")
    p.add_argument("--rl-seeds", type=int, default=3, help="training seeds of the RL confirmation (>= 2)")
    p.add_argument(
        "--rl-steps", type=int, default=None, help="env steps per RL run (default: the zoo entry's)"
    )
    p.add_argument("--rl-episodes", type=int, default=10, help="deterministic nominal episodes per RL run")
    p.add_argument(
        "--import-runs",
        nargs="+",
        default=(),
        metavar="RUNS_JSONL",
        help="sample-efficiency runs (benchmarks/sample_efficiency.py): an RL cell one of them trained already "
        "(same settings, seed, steps) is copied and evaluated instead of trained",
    )
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Run the protocol.

    :param argv: arguments without the program name
    :return: exit code
    """
    from rich.console import Console
    from rich.markup import escape

    from sb3_uduc.config import load_zoo_config
    from sb3_uduc.envs import get_task
    from sb3_uduc.model_check import cli as check_cli
    from sb3_uduc.model_check.check import LossSetting, read_rows
    from sb3_uduc.model_check.tune import RLResult, confirm, decision_record, screen

    args = build_parser().parse_args(argv)
    console = Console(stderr=True)
    try:
        if args.settings:
            raise ValueError(
                "tune-reg builds its settings from --loss/--grid/--tau/--reduction; drop --settings"
            )
        if args.rl_seeds < 2:
            raise ValueError(f"--rl-seeds is a count of training seeds and must be >= 2, got {args.rl_seeds}")
        tau = {"uduc_tau": args.tau} if args.loss == "uduc" else {}
        if args.loss != "uduc" and args.tau != 1.0:
            raise ValueError("--tau is a UDUC setting")
        settings = [
            LossSetting(args.loss, c, uduc_tau=args.tau if tau else 1.0, nll_reduction=args.reduction)
            for c in args.grid
        ]
        task = get_task(args.env)
    except (ValueError, KeyError) as exc:
        console.print(f"[red]error:[/red] {escape(str(exc))}")
        return 2
    check_argv = list(sys.argv[1:] if argv is None else argv)
    check_argv = [*_check_args(check_argv), "--settings", *(s.key for s in settings)]
    if args.reduction != "mean":
        check_argv.append(LossSetting("nll", nll_reduction=args.reduction).key)
    code = check_cli.main(check_argv)
    if code:
        return code
    out = args.out or check_cli.DEFAULT_OUT / task.alias
    screened = screen(
        read_rows(out / "rows.jsonl"), args.loss, args.tau, args.reduction, args.r2_tolerance, args.min_effect
    )
    screened = [s for s in screened if s.setting in {x.key for x in settings}]
    for s in screened:
        console.print(
            f"{s.setting:<24} {s.verdict:<9} disagreement x{s.disagreement_ratio:.3f} "
            f"best member x{s.best_member_mse_ratio:.3f} (thresholds {s.threshold_disagreement:.3f}, "
            f"{s.threshold_best_member:.3f})  d R2 {s.d_nominal_r2:+.4f}"
        )
    results: list[RLResult] = []
    chosen: LossSetting | None = None
    candidates = [
        LossSetting(args.loss, s.reg_coef, **tau, nll_reduction=args.reduction)
        for s in screened
        if s.candidate
    ]
    if not args.screen_only and candidates:
        steps = args.rl_steps or int(
            load_zoo_config(task.base_id, conf=None, variant=args.variant)["n_timesteps"]
        )
        results, chosen = confirm(
            candidates,
            task.base_id,
            list(range(args.rl_seeds)),
            out / "rl",
            timesteps=steps,
            episodes=args.rl_episodes,
            variant=args.variant,
            import_runs=args.import_runs,
            on_cell=lambda r: console.print(
                f"RL cell {r['setting']} seed {r['seed']}: nominal {r['nominal_median']:.0f}"
            ),
        )
    record = decision_record(args.loss, screened, results, chosen)
    record["screen_only"] = bool(args.screen_only)
    path = (
        out
        / f"tune-{args.loss}{'' if args.tau == 1.0 else f'-tau{args.tau:g}'}{'' if args.reduction == 'mean' else '-sum'}.json"
    )
    path.write_text(json.dumps(record, indent=1) + "\n", encoding="utf-8")
    if args.screen_only:
        console.print(f"screen only: candidates {[c.key for c in candidates]}; written {escape(str(path))}")
    else:
        console.print(f"chosen: {record['chosen']}; written {escape(str(path))}")
    return 0


_TUNER_FLAGS = {
    "--loss": 1,
    "--grid": "+",
    "--tau": 1,
    "--reduction": 1,
    "--r2-tolerance": 1,
    "--min-effect": 1,
    "--screen-only": 0,
    "--rl-seeds": 1,
    "--rl-steps": 1,
    "--rl-episodes": 1,
    "--import-runs": "+",
}


def _check_args(argv: Sequence[str]) -> list[str]:
    """``argv`` without the tuner's own options (what the model-check parser takes)."""
    out: list[str] = []
    skip_values = False
    for arg in argv:
        flag = arg.split("=", 1)[0]
        if flag in _TUNER_FLAGS:
            skip_values = _TUNER_FLAGS[flag] != 0 and "=" not in arg
            continue
        if skip_values and not arg.startswith("--"):
            continue
        skip_values = False
        out.append(arg)
    return out
