"""The training driver of ``python -m sb3_uduc train``: :func:`run` trains and evaluates, :func:`main` is the
entry point."""

from __future__ import annotations

import argparse
import importlib.util
import json
import shlex
import signal
import time
from collections.abc import Sequence
from typing import Any

from sb3_uduc.allocator import tune_malloc_from_env
from sb3_uduc.train.arguments import build_parser, check_args
from sb3_uduc.train.run_folders import ContinuedCSVOutputFormat, RunCheckpoint, resume_run, setup_run

__all__ = ["EVAL_SEED_OFFSET", "TrainConfigError", "TrainInterrupted", "main", "run"]


class TrainConfigError(ValueError):
    """The command line, zoo entry or env ID is invalid (raised before training starts)."""


class TrainInterrupted(Exception):
    """Ctrl-C (SIGINT) during training: a checkpoint was written; the message is the one line to print.

    :param step: the env step of the checkpoint
    :param run_dir: the run folder (``--resume`` continues it)
    """

    def __init__(self, step: int, run_dir: Any) -> None:
        self.step = int(step)
        self.run_dir = run_dir
        super().__init__(
            f"interrupted at step {self.step}: checkpoint written; resume with: "
            f"python -m sb3_uduc train --resume {shlex.quote(str(run_dir))}"
        )


def _close_progress_bars() -> None:
    """Close SB3's tqdm/rich progress bar of an interrupted ``learn()`` (it is left open otherwise)."""
    try:
        from tqdm import tqdm
    except ImportError:  # pragma: no cover - the progress bar needs tqdm
        return
    for bar in list(getattr(tqdm, "_instances", [])):
        bar.close()


#: The final evaluation's env is seeded with ``EVAL_SEED_OFFSET + --seed`` (apart from the training seeds).
EVAL_SEED_OFFSET = 10_000


def run(args: argparse.Namespace) -> dict[str, Any]:
    """Train and evaluate as configured by parsed ``args``.

    :param args: parsed :func:`build_parser` arguments
    :return: the results written to ``results.json``
    """
    from rich.console import Console

    console = Console()
    model, n_timesteps, run_dir = _build_run(args)
    done = int(model.num_timesteps)
    has_tb = _set_logger(model, run_dir, args.verbose)
    resume_state: dict[str, Any] = (getattr(args, "resume_state", None) or {}) if done else {}
    dr_ranges = getattr(args, "dr_ranges", None)
    _print_start(console, args, n_timesteps, run_dir, done, dr_ranges, has_tb)
    results, wall = _train_and_save(args, model, n_timesteps, run_dir, done, dr_ranges, resume_state)
    _print_results(console, args, n_timesteps, run_dir, wall, results)
    return results


def _build_run(args: argparse.Namespace) -> tuple[Any, int, Any]:
    """Check the arguments and build the model and run folder (new, or the ``--resume`` one).

    :param args: parsed :func:`build_parser` arguments
    :return: ``(model, env steps of the run, run folder)``
    :raises TrainConfigError: for an invalid command line, zoo entry or env ID
    """
    import torch

    try:
        check_args(args)
        torch.set_num_threads(int(args.threads))
        return resume_run(args) if args.resume is not None else setup_run(args)
    except (KeyError, ValueError, TypeError, FileNotFoundError, ImportError) as exc:
        msg = str(exc.args[0]) if isinstance(exc, KeyError) and exc.args else str(exc)
        raise TrainConfigError(msg) from exc


def _set_logger(model: Any, run_dir: Any, verbose: int) -> bool:
    """Give ``model`` SB3's logger into ``run_dir``: stdout (``verbose``), tensorboard if installed, and csv.

    :param model: the model
    :param run_dir: the run folder
    :param verbose: the ``--verbose`` level
    :return: whether tensorboard is installed (and logged to)
    """
    from stable_baselines3.common.logger import configure

    formats = ["stdout"] if verbose else []
    has_tb = importlib.util.find_spec("tensorboard") is not None
    if has_tb:
        formats.append("tensorboard")
    logger = configure(str(run_dir), formats)
    # progress.csv continues a resumed run's rows (SB3's csv format would truncate them)
    logger.output_formats.append(ContinuedCSVOutputFormat(str(run_dir / "progress.csv")))
    model.set_logger(logger)
    return has_tb


def _print_start(
    console: Any,
    args: argparse.Namespace,
    n_timesteps: int,
    run_dir: Any,
    done: int,
    dr_ranges: Any,
    has_tb: bool,
) -> None:
    """The first line of a run: learner, env, steps, variant, seed, folder, DR ranges, resume step."""
    from rich.markup import escape

    from sb3_uduc.envs.randomized.dr_ranges import describe_dr_ranges

    console.print(
        f"[bold]{args.algo}[/bold] on [cyan]{escape(args.env)}[/cyan] for {n_timesteps} steps "
        + escape(f"(variant {args.variant or 'paper'}, seed {args.seed}) -> {run_dir}")
        + (escape(f"\n  domain randomization: {describe_dr_ranges(dr_ranges)}") if dr_ranges else "")
        + (f"  [yellow]resumed at step {done}[/yellow]" if done else "")
        + ("" if has_tb else "  [dim](tensorboard not installed: csv logs only)[/dim]")
    )


def _train_and_save(
    args: argparse.Namespace,
    model: Any,
    n_timesteps: int,
    run_dir: Any,
    done: int,
    dr_ranges: Any,
    resume_state: dict[str, Any],
) -> tuple[dict[str, Any], float]:
    """Train to ``n_timesteps`` with checkpoints, then save the model (and buffer) and write ``results.json``.

    :param args: parsed :func:`build_parser` arguments
    :param model: the model
    :param n_timesteps: env steps of the run
    :param run_dir: the run folder
    :param done: the step it was resumed at (0: not resumed)
    :param dr_ranges: the domain randomization ranges (``None``: none)
    :param resume_state: the resumed run's saved wall time and monitor episodes (empty: not resumed)
    :return: ``(results, wall time of all parts of the run)``
    :raises TrainInterrupted: on Ctrl-C, after a checkpoint was written
    """
    save_freq = args.save_freq if args.save_freq is not None else max(1000, n_timesteps // 10)
    t0 = time.perf_counter() - float(resume_state.get("wall_time_s", 0.0))  # wall time over all parts
    checkpoint = RunCheckpoint(run_dir, save_freq, t0, int(resume_state.get("monitor_episodes", 0)))
    try:  # Ctrl-C from here until results.json exists: a checkpoint and one line (see TrainInterrupted)
        model.learn(
            total_timesteps=n_timesteps - done,
            callback=checkpoint,
            log_interval=args.log_interval,
            progress_bar=not args.no_progress,
            reset_num_timesteps=done == 0,
        )
        wall = time.perf_counter() - t0
        model.dump_logs()  # a last row with the final model/* and train/* values
        model.save(run_dir / "model.zip")
        if args.save_replay_buffer:
            model.save_replay_buffer(run_dir / "replay_buffer.pkl")
        results = _results(args, model, n_timesteps, wall, done, dr_ranges)
        (run_dir / "results.json").write_text(json.dumps(results, indent=2))
    except KeyboardInterrupt:
        _close_progress_bars()
        previous = signal.signal(signal.SIGINT, signal.SIG_IGN)  # a second Ctrl-C must not cut the save
        try:
            checkpoint.save(model)
        finally:
            signal.signal(signal.SIGINT, previous)
        raise TrainInterrupted(model.num_timesteps, run_dir) from None
    return results, wall


def _print_results(
    console: Any,
    args: argparse.Namespace,
    n_timesteps: int,
    run_dir: Any,
    wall: float,
    results: dict[str, Any],
) -> None:
    """The table at the end of a run: steps, wall time and its parts, the evaluation return, the folder."""
    from rich.markup import escape
    from rich.table import Table

    timings: dict[str, float] = results["timings"]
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


def _results(
    args: argparse.Namespace, model: Any, n_timesteps: int, wall: float, done: int, dr_ranges: Any
) -> dict[str, Any]:
    """The content of ``results.json``: the run, its wall time and timings, and the seeded final evaluation.

    :param args: the parsed arguments
    :param model: the trained model
    :param n_timesteps: env steps of the run
    :param wall: wall time of the run (all parts of a resumed run)
    :param done: the step it was resumed at (0: not resumed)
    :param dr_ranges: the domain randomization ranges (``None``: none)
    :return: the results
    """
    from stable_baselines3.common.evaluation import evaluate_policy
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import DummyVecEnv

    from sb3_uduc.envs import make_env

    timings: dict[str, float] = dict(getattr(model, "timings", {}))
    results: dict[str, Any] = {
        "env": args.env,
        "algo": args.algo,
        "variant": args.variant or "paper",
        "seed": args.seed,
        "n_timesteps": n_timesteps,
        "wall_time_s": wall,  # of all parts of a resumed run, like the timings (lost work excluded)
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
    return results


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``python -m sb3_uduc train``.

    :param argv: arguments without the program name (default: ``sys.argv[2:]`` via the dispatcher)
    :return: exit code (0 on success, 2 on a configuration error, 130 on Ctrl-C; each printed as one line)
    """
    import sys

    args = build_parser().parse_args(None if argv is None else list(argv))
    tune_malloc_from_env()
    try:
        run(args)
    except TrainConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except TrainInterrupted as exc:
        print(exc, file=sys.stderr)
        return 130
    except KeyboardInterrupt:
        print("interrupted before training started: nothing to resume", file=sys.stderr)
        return 130
    return 0
