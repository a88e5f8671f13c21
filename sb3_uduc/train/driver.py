"""The training driver of ``python -m sb3_uduc train``: :func:`run` trains and evaluates, :func:`main` is the
entry point."""

from __future__ import annotations

import argparse
import importlib.util
import json
import time
from collections.abc import Sequence
from typing import Any

from sb3_uduc.allocator import tune_malloc_from_env
from sb3_uduc.train.arguments import build_parser, check_args
from sb3_uduc.train.run_folders import RunCheckpoint, resume_run, setup_run

__all__ = ["EVAL_SEED_OFFSET", "TrainConfigError", "main", "run"]


class TrainConfigError(ValueError):
    """The command line, zoo entry or env ID is invalid (raised before training starts)."""


#: The final evaluation's env is seeded with ``EVAL_SEED_OFFSET + --seed`` (apart from the training seeds).
EVAL_SEED_OFFSET = 10_000


def run(args: argparse.Namespace) -> dict[str, Any]:
    """Train and evaluate as configured by parsed ``args``.

    :param args: parsed :func:`build_parser` arguments
    :return: the results written to ``results.json``
    """
    import torch
    from rich.console import Console
    from rich.markup import escape
    from rich.table import Table
    from stable_baselines3.common.evaluation import evaluate_policy
    from stable_baselines3.common.logger import configure
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import DummyVecEnv

    from sb3_uduc.envs import make_env
    from sb3_uduc.evaluation.dr import describe_dr_ranges

    console = Console()
    try:
        check_args(args)
        torch.set_num_threads(int(args.threads))
        model, n_timesteps, run_dir = resume_run(args) if args.resume is not None else setup_run(args)
    except (KeyError, ValueError, TypeError, FileNotFoundError, ImportError) as exc:
        msg = str(exc.args[0]) if isinstance(exc, KeyError) and exc.args else str(exc)
        raise TrainConfigError(msg) from exc
    done = int(model.num_timesteps)
    formats = ["csv"] + (["stdout"] if args.verbose else [])
    has_tb = importlib.util.find_spec("tensorboard") is not None
    if has_tb:
        formats.append("tensorboard")
    model.set_logger(configure(str(run_dir), formats))
    dr_ranges = getattr(args, "dr_ranges", None)
    console.print(
        f"[bold]{args.algo}[/bold] on [cyan]{escape(args.env)}[/cyan] for {n_timesteps} steps "
        + escape(f"(variant {args.variant or 'paper'}, seed {args.seed}) -> {run_dir}")
        + (escape(f"\n  domain randomization: {describe_dr_ranges(dr_ranges)}") if dr_ranges else "")
        + (f"  [yellow]resumed at step {done}[/yellow]" if done else "")
        + ("" if has_tb else "  [dim](tensorboard not installed: csv logs only)[/dim]")
    )
    save_freq = args.save_freq if args.save_freq is not None else max(1000, n_timesteps // 10)
    callback = RunCheckpoint(run_dir, save_freq) if save_freq > 0 else None
    t0 = time.perf_counter()
    model.learn(
        total_timesteps=n_timesteps - done,
        callback=callback,
        log_interval=args.log_interval,
        progress_bar=not args.no_progress,
        reset_num_timesteps=done == 0,
    )
    wall = time.perf_counter() - t0
    model.dump_logs()  # a last row with the final model/* and train/* values
    model.save(run_dir / "model.zip")
    if args.save_replay_buffer:
        model.save_replay_buffer(run_dir / "replay_buffer.pkl")

    timings: dict[str, float] = dict(getattr(model, "timings", {}))
    results: dict[str, Any] = {
        "env": args.env,
        "algo": args.algo,
        "variant": args.variant or "paper",
        "seed": args.seed,
        "n_timesteps": n_timesteps,
        "wall_time_s": wall,
        "timings": timings,
    }
    if dr_ranges:
        results["randomize"] = dr_ranges
    if done:
        results["resumed_at"] = done
    if args.eval_episodes > 0:  # on the nominal env, also after domain randomization
        eval_env = DummyVecEnv([lambda: Monitor(make_env(args.env))])
        eval_env.seed(EVAL_SEED_OFFSET + int(args.seed))
        mean, std = evaluate_policy(model, eval_env, n_eval_episodes=args.eval_episodes, deterministic=True)
        assert isinstance(mean, float) and isinstance(std, float)
        results.update(
            {
                "eval_mean_return": float(mean),
                "eval_std_return": float(std),
                "eval_episodes": args.eval_episodes,
                "eval_seed": EVAL_SEED_OFFSET + int(args.seed),
            }
        )
    (run_dir / "results.json").write_text(json.dumps(results, indent=2))

    table = Table(title=escape(f"{args.algo} on {args.env}"))
    table.add_column("quantity")
    table.add_column("value", justify="right")
    table.add_row("env steps", str(n_timesteps))
    table.add_row("wall time (s)", f"{wall:.1f}")
    for key, value in timings.items():
        table.add_row(f"  {key} (s)", f"{value:.1f}")
    if "eval_mean_return" in results:
        table.add_row(
            f"eval return ({args.eval_episodes} ep.)",
            f"{results['eval_mean_return']:.1f} ± {results['eval_std_return']:.1f}",
        )
    table.add_row("output", escape(str(run_dir)))
    console.print(table)
    return results


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``python -m sb3_uduc train``.

    :param argv: arguments without the program name (default: ``sys.argv[2:]`` via the dispatcher)
    :return: exit code (0 on success, 2 on a configuration error, printed as one line)
    """
    import sys

    args = build_parser().parse_args(None if argv is None else list(argv))
    tune_malloc_from_env()
    try:
        run(args)
    except TrainConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0
