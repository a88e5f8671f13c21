"""``python -m sb3_uduc eval``: the robustness sweep (train on the nominal task, test on perturbed ones).

Examples::

    python -m sb3_uduc eval                                   # the default sweep (make eval), about 50 min
    python -m sb3_uduc eval --quick                           # a smoke test in seconds (--config tiny)
    python -m sb3_uduc eval --config study --out results/eval/study   # the walker_stand study, about 5 h
    python -m sb3_uduc eval --config dr --out results/eval/dr         # + domain randomization, about 5 h
    python -m sb3_uduc eval --config dr --dr-ranges wide --out results/eval/dr-wide
    python -m sb3_uduc eval --quick --algos sac sac-dr --dr-ranges length=0.5:2.0
    python -m sb3_uduc eval --report-only --out results/eval/study    # tables and figures from cells.jsonl
    python -m sb3_uduc eval --task walker_walk --algos nll l2 fdiv uduc --seeds 5 --episodes 100 --config paper
    python -m sb3_uduc eval --model my_sac.zip --env UDUC/WalkerStand-v0 --episodes 10
    python -m sb3_uduc eval --model logs/sac/UDUC_WalkerStand-v0_0/model.zip   # env from the run's config.yml
    python -m sb3_uduc eval --list                            # tasks, parameters, algorithms, presets
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from sb3_uduc.allocator import tune_malloc_from_env

if TYPE_CHECKING:
    from sb3_uduc.evaluation.plan import SweepPlan
    from sb3_uduc.evaluation.sweep import SweepResult
    from sb3_uduc.evaluation.sweep_config import SweepConfig

__all__ = ["build_parser", "main"]


def _default_help() -> str:
    from sb3_uduc.evaluation.presets import PRESET_ESTIMATES

    return (
        "Without options this runs the DEFAULT sweep (--config default; "
        f"{PRESET_ESTIMATES['default']}; not yet timed as one command): walker_stand, algorithms nll (MBPO), "
        "uduc (MBPO+UDUC) and sac (model-free SAC at 1 gradient step per env step), 1 seed, the CPU zoo entry "
        "(UDUC/WalkerStand-v0@cpu: 2x256 SAC nets, 10 updates per step for the model-based learners, 2e4 "
        "steps), all four parameters x 10 values (linspace over Table 1's test ranges) x 10 episodes, nominal "
        "return and a training curve recorded per training cell, nominal threshold 600. --config study is "
        "the CPU reproduction of the paper's Fig. 5: nll l2 fdiv uduc sac, 3 seeds, the same entry and grid, "
        f"10%-quantile Robust-AUC as the alternative reading; {PRESET_ESTIMATES['study']}. --config paper "
        "is the paper's protocol: 20 values, 100 episodes, 5 seeds, nll l2 fdiv uduc, Table 4 "
        "hyperparameters, 2e5 steps (needs a GPU or a cluster: --backend ray). --quick (= --config tiny) is "
        "a smoke test in seconds whose numbers mean nothing. Explicit options override the preset. "
        "Re-running with the same --out resumes; --report-only --out FOLDER recomputes every table and figure "
        "from FOLDER/cells.jsonl. The headline is the Robust-AUC of the median curve; sac-utd (SAC at the "
        "entry's update rate) is available via --algos. --config dr adds domain randomization: sac sac-dr nll "
        "nll-dr uduc uduc-dr (the *-dr learners train on the task with new physics at every episode, drawn from "
        "--dr-ranges, default narrow), 3 seeds, the study's grid; "
        f"{PRESET_ESTIMATES['dr']}."
    )


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``python -m sb3_uduc eval``.

    :return: the parser
    """
    from sb3_uduc.evaluation.backends import BACKENDS
    from sb3_uduc.train import DefaultsHelpFormatter

    p = argparse.ArgumentParser(
        prog="python -m sb3_uduc eval",
        description="Robustness sweep: train each algorithm on the nominal task, evaluate it on perturbed "
        "tasks (Table 1 grids), report Robust-AUC. " + _default_help(),
        formatter_class=DefaultsHelpFormatter,
    )
    what = p.add_argument_group("what to run (unset = the --config preset's value)")
    what.add_argument(
        "--config",
        default="default",
        help="preset (default, study, dr, paper, tiny) or a .yml of SweepConfig fields; default: the default preset",
    )
    what.add_argument(
        "--quick", action="store_true", help="smoke test: --config tiny (seconds; its numbers mean nothing)"
    )
    what.add_argument(
        "--task",
        default=None,
        help="task alias, name or base ID (walker_stand, walker_walk, humanoid_walk, cartpole_balance)",
    )
    what.add_argument(
        "--algos",
        nargs="+",
        default=None,
        help="algorithms: nll l2 fdiv uduc sac sac-utd, and with domain randomization nll-dr uduc-dr sac-dr; "
        "MBPO on another learner: td3-nll ... td3-uduc, tqc-*, crossq-* (tqc and crossq need the [contrib] "
        "extra) and the model-free td3 tqc crossq (--list shows them all)",
    )
    what.add_argument(
        "--dr-ranges",
        nargs="+",
        default=None,
        metavar="RANGE",
        help="training ranges of the *-dr algorithms. RANGE: narrow (a third of each test range around the "
        "nominal value), wide (Table 1's whole test range) or PARAM=LO:HI[:log] items, e.g. thigh=0.15:0.4 "
        "damping=0.1:3.4:log (unlisted parameters stay nominal); default: the preset's, else narrow (numbers: "
        "--list)",
    )
    what.add_argument(
        "--seeds",
        type=int,
        default=None,
        help="number of training seeds (seeds seed_offset..seed_offset+N-1)",
    )
    what.add_argument("--seed-offset", type=int, default=0, help="first training seed")
    what.add_argument(
        "--episodes", type=int, default=None, help="evaluation episodes per (model, parameter value)"
    )
    what.add_argument(
        "--grid-points", type=int, default=None, help="values per parameter (20 = the paper's grid)"
    )
    what.add_argument(
        "--params", nargs="+", default=None, help="perturbed parameters (full or short names; default all)"
    )
    what.add_argument(
        "--timesteps", type=int, default=None, help="training steps (default: the zoo entry's n_timesteps)"
    )
    what.add_argument(
        "--variant", default=None, help="zoo config variant (cpu, paper, ...); default: the preset's"
    )
    what.add_argument(
        "--hyperparams",
        nargs="+",
        default=(),
        metavar="KEY=VALUE",
        help="override hyperparameters (YAML values), e.g. learning_starts=500; merged into the preset's, "
        "each algorithm takes the keys it accepts (model options do not apply to sac)",
    )
    what.add_argument("--eval-seed", type=int, default=None, help="base of the evaluation seeds")
    what.add_argument(
        "--range-convention",
        default=None,
        choices=("paper", "rwrl"),
        help="test ranges of humanoid friction/damping",
    )
    what.add_argument(
        "--nominal-episodes",
        type=int,
        default=None,
        help="deterministic episodes on the training env after training (the nominal return; 0 = none)",
    )
    what.add_argument(
        "--train-eval-freq",
        type=int,
        default=None,
        help="record a training curve every N env steps (0 = none; the walker presets: 2000)",
    )
    what.add_argument(
        "--train-eval-episodes", type=int, default=None, help="episodes per training-curve point"
    )
    rep_group = p.add_argument_group("report (these do not change the cells: may differ between runs)")
    rep_group.add_argument(
        "--nominal-threshold",
        default=None,
        metavar="RETURN|auto|none",
        help="flag training seeds whose nominal median return is below it (did not learn the nominal task); "
        "auto = 600 on walker_stand, none elsewhere",
    )
    rep_group.add_argument(
        "--alt-quantile",
        default=None,
        metavar="Q|none",
        help="also report the Robust-AUC of the Q-quantile curve of the pooled episodes (e.g. 0.1); the median "
        "curve stays the headline (the study preset: 0.1)",
    )
    rep_group.add_argument(
        "--report-only",
        action="store_true",
        help="run nothing: recompute every table and figure of --out from its cells.jsonl (and the report "
        "settings of its sweep.json), print them",
    )
    own = p.add_argument_group("evaluate your own model instead of training")
    own.add_argument("--model", default=None, help="path of a saved SAC / SACWithModel .zip")
    own.add_argument(
        "--env",
        default=None,
        help="the environment the model was trained on (e.g. UDUC/WalkerStand-v0); default: read from the "
        "run's files next to the zip (config.yml / results.json of `train`, rl_zoo3's args.yml, sweep.json)",
    )
    own.add_argument("--model-class", default="auto", help="'auto' (read from the zip) or module:Class")
    run = p.add_argument_group("how to run")
    run.add_argument(
        "--out",
        default=None,
        help="results folder (default: results/eval/<task>-<config>-<hash of the settings>)",
    )
    run.add_argument(
        "--backend", default="local", choices=BACKENDS, help="local process pool, Ray tasks, or in-process"
    )
    run.add_argument(
        "--workers", type=int, default=2, help="cells run at the same time (one torch thread each)"
    )
    run.add_argument("--ray-address", default=None, help="existing Ray cluster (default: start a local one)")
    run.add_argument("--max-cells", type=int, default=None, help="stop after N cells (resume drills)")
    run.add_argument(
        "--import-runs",
        nargs="+",
        default=(),
        metavar="RUNS_JSONL",
        help="sample-efficiency runs (benchmarks/sample_efficiency.py): copy the training cells they trained "
        "already (same class, settings, env, seed, steps) instead of training them",
    )
    run.add_argument("--no-progress", action="store_true", help="no progress bars")
    run.add_argument(
        "--list", action="store_true", help="list tasks, parameters, algorithms and presets, then exit"
    )
    return p


def _list(console: Any) -> None:
    from rich.markup import escape
    from rich.table import Table

    from sb3_uduc.envs import TASKS
    from sb3_uduc.envs.randomized.dr_ranges import (
        DR_RANGE_NAMES,
        NAMED_DR_RANGES,
        describe_dr_ranges,
        resolve_dr_ranges,
    )
    from sb3_uduc.evaluation.algorithms import ALGORITHMS
    from sb3_uduc.evaluation.presets import PRESETS

    t = Table(title="tasks (--task) and perturbed parameters (--params; Table 1)")
    for col in ("task", "parameter", "short", "nominal", "test range"):
        t.add_column(col, no_wrap=True)
    for spec in TASKS.values():
        for p in spec.params.values():
            t.add_row(
                spec.alias, p.name, p.short, f"{p.nominal:g}", f"{p.test_range[0]:g}..{p.test_range[1]:g}"
            )
    console.print(t)
    a = Table(title="algorithms")
    a.add_column("name", no_wrap=True)
    a.add_column("label")
    a.add_column("class", overflow="fold")  # folded, never cut with "…": a class path is read whole
    a.add_column("what")
    for algo in ALGORITHMS.values():
        a.add_row(*(escape(text) for text in (algo.name, algo.label, algo.class_path, algo.description)))
    console.print(a)
    d = Table(title="domain-randomization ranges of the *-dr algorithms (--dr-ranges; U uniform, logU log)")
    for col in ("task", "name", "ranges"):
        d.add_column(col)
    for spec in TASKS.values():
        if spec.domain in NAMED_DR_RANGES:
            for name in DR_RANGE_NAMES:
                d.add_row(spec.alias, name, describe_dr_ranges(resolve_dr_ranges(spec, name)))
    console.print(d)
    console.print(
        "presets (--config): " + "; ".join(f"{k}: {json.dumps(v, default=str)}" for k, v in PRESETS.items())
    )


def _default_out(cfg: Any, fingerprint: dict[str, Any]) -> Path:
    """``results/eval/<task>-<config>-<hash>``; the hash covers the settings and the zoo entry, so a changed
    setting or an edited zoo config starts a new folder, while more seeds or algorithms reuse the folder."""
    from sb3_uduc.envs import get_task
    from sb3_uduc.evaluation.algorithm_hyperparams import zoo_entry
    from sb3_uduc.evaluation.algorithms import get_algorithm
    from sb3_uduc.registry import get_learner

    zoo = zoo_entry(fingerprint["env_id"], cfg.zoo_variant) if not cfg.model_path else None
    content: dict[str, Any] = {"settings": fingerprint, "zoo": zoo}
    learners = sorted({get_algorithm(a).learner for a in cfg.algos} - {"sac"}) if not cfg.model_path else []
    if (
        learners
    ):  # the other learners' zoo files too (absent for SAC-only sweeps: their folders stay the same)
        content["zoo_learners"] = {
            name: zoo_entry(fingerprint["env_id"], cfg.zoo_variant, get_learner(name).zoo_name)
            for name in learners
        }
    blob = json.dumps(content, sort_keys=True, default=str)
    digest = hashlib.sha256(blob.encode()).hexdigest()[:8]
    return Path("results") / "eval" / f"{get_task(cfg.task).alias}-{Path(str(cfg.preset)).stem}-{digest}"


def _report_only(args: argparse.Namespace, console: Any) -> int:
    """``--report-only``: recompute and print the tables of ``--out`` from its ``cells.jsonl``."""
    from rich.markup import escape

    from sb3_uduc.evaluation.report import report_folder
    from sb3_uduc.evaluation.report_tables import print_report

    if args.out is None:
        console.print("[red]error:[/red] --report-only needs --out FOLDER (a sweep's results folder)")
        return 2
    try:
        report, files = report_folder(
            args.out,
            threshold="auto" if args.nominal_threshold is None else args.nominal_threshold,
            alt_quantile="auto" if args.alt_quantile is None else args.alt_quantile,
        )
    except (ValueError, FileNotFoundError) as exc:
        console.print(f"[red]error:[/red] {escape(str(exc))}")
        return 2
    print_report(report, console)
    console.print(
        f"recomputed from {escape(str(Path(args.out) / 'cells.jsonl'))}: " + ", ".join(f.name for f in files)
    )
    return 0


def _env_of_model(args: argparse.Namespace, console: Any) -> str | None:
    """The env ID of the sweep: ``--env``, or for ``--model`` without it the env named in the run's files.

    :param args: the parsed arguments
    :param console: a :class:`rich.console.Console` (says where a found env came from)
    :return: the env ID, or ``None`` (no ``--model``: the sweep trains on ``--task``)
    :raises ValueError: ``--model`` whose env is found nowhere, or ``--env`` without ``--model``
    """
    from rich.markup import escape

    from sb3_uduc.evaluation.saved_models import saved_env_id

    env_id: str | None = args.env
    if args.model is not None and env_id is None:
        found = saved_env_id(args.model)
        if found is None:
            raise ValueError(
                "--model needs --env (the environment it was trained on): no run files next to "
                f"{args.model} name it (config.yml / results.json of `train`, <name>/args.yml of rl_zoo3, "
                "../sweep.json of a sweep)"
            )
        env_id = found[0]
        console.print(escape(f"--env {env_id} (from {found[1]})"))
    if args.env is not None and args.model is None:
        raise ValueError("--env is for --model; to train on a task use --task")
    return env_id


def _config_from_args(args: argparse.Namespace, console: Any) -> tuple[SweepConfig, SweepPlan, Path]:
    """The sweep the command line asks for: its configuration, plan and results folder, all checked.

    :param args: the parsed arguments
    :param console: a :class:`rich.console.Console`
    :return: ``(config, plan, results folder)``
    :raises ValueError: (and the other errors :func:`main` reports with exit code 2) for bad input
    """
    from sb3_uduc.evaluation.backends import check_backend
    from sb3_uduc.evaluation.plan import make_plan, sweep_fingerprint
    from sb3_uduc.evaluation.sweep_config import make_config
    from sb3_uduc.hyperparams import validate_hyperparams
    from sb3_uduc.train import parse_hyperparams

    env_id = _env_of_model(args, console)
    dr_ranges = None
    if args.dr_ranges is not None:
        from sb3_uduc.envs.randomized.dr_ranges import parse_dr_items

        dr_ranges = parse_dr_items(args.dr_ranges, where="--dr-ranges")
    hyperparams = None
    if args.hyperparams:
        hyperparams = validate_hyperparams(parse_hyperparams(args.hyperparams), where="--hyperparams")
    if args.seeds is not None and args.seeds < 1 and args.model is None:
        raise ValueError(
            f"--seeds is the number of training seeds and must be >= 1, got {args.seeds} "
            f"(--seeds 3 trains seeds {args.seed_offset}..{args.seed_offset + 2}; --seed-offset sets the first)"
        )
    seeds = None if args.seeds is None else tuple(range(args.seed_offset, args.seed_offset + args.seeds))
    cfg = make_config(
        args.config,
        task=args.task if env_id is None else env_id,
        algos=args.algos,
        seeds=seeds if args.model is None else (0,),
        episodes=args.episodes,
        grid_points=args.grid_points,
        params=args.params,
        timesteps=args.timesteps,
        zoo_variant=args.variant,
        hyperparams=hyperparams,
        eval_seed=args.eval_seed,
        range_convention=args.range_convention,
        model_path=args.model,
        model_class=args.model_class if args.model else None,
        env_id=env_id,
        nominal_episodes=args.nominal_episodes,
        train_eval_freq=args.train_eval_freq,
        train_eval_episodes=args.train_eval_episodes,
        nominal_threshold=args.nominal_threshold,
        alt_quantile=args.alt_quantile,
        dr_ranges=dr_ranges,
    )
    plan = make_plan(cfg)
    out = Path(args.out) if args.out else _default_out(cfg, sweep_fingerprint(plan))
    if args.workers < 1:
        raise ValueError(f"--workers must be >= 1, got {args.workers}")
    check_backend(args.backend)  # Ray missing: one error, before the results folder exists
    return cfg, plan, out


def _print_plan(args: argparse.Namespace, cfg: SweepConfig, plan: SweepPlan, out: Path, console: Any) -> None:
    """Print what the sweep will do: its size, backend and folder, the hyperparameters and the DR ranges."""
    from rich.markup import escape

    from sb3_uduc.evaluation.plan import effective_hyperparams, hyperparams_rich_table

    what = "your model" if cfg.model_path else f"algos {' '.join(cfg.algos)}, seeds {list(cfg.seeds)}"
    console.print(
        f"[bold]eval sweep[/bold] {cfg.task}: {what}; {cfg.grid_points} values x "
        f"{len(cfg.params) or 'all'} parameter(s), {cfg.episodes} episodes; backend {args.backend} "
        f"({args.workers} workers); results in {escape(str(out))}"
    )
    if plan.train:
        console.print(hyperparams_rich_table(effective_hyperparams(plan), plan.labels, list(cfg.hyperparams)))
    if plan.dr_ranges is not None:
        from sb3_uduc.envs.randomized.dr_ranges import describe_dr_ranges

        console.print(
            f"domain randomization ({' '.join(cfg.randomized_algos)}): trained on {plan.nominal_env_id} with "
            f"new physics at every episode: {describe_dr_ranges(plan.dr_ranges)}; nominal returns, training "
            "curves and tests on the fixed envs"
        )


def _print_outcome(result: SweepResult, out: Path, start: float, console: Any) -> int:
    """Print the report and what finished or failed.

    :param result: what :func:`~sb3_uduc.evaluation.sweep.run_sweep` did
    :param out: the results folder
    :param start: :func:`time.perf_counter` before the sweep
    :param console: a :class:`rich.console.Console`
    :return: the exit code: 0 when every cell finished, else 1
    """
    from rich.markup import escape

    from sb3_uduc.evaluation.report_tables import print_report

    if result.report is not None:
        print_report(result.report, console)
    console.print(
        f"{result.n_done}/{result.n_cells} cells finished ({result.n_ran} in this run), "
        f"wall time {time.perf_counter() - start:.0f} s. Files: {escape(str(out))}/" + ", ".join(result.files)
    )
    if result.failed:
        console.print(
            f"[red]{len(result.failed)} cell(s) failed; rerun the same command to retry them:[/red]"
        )
        for key, msg in result.failed[:10]:
            console.print(escape(f"  {key}: {msg}"))
    if not result.complete:
        console.print(f"[yellow]sweep incomplete: rerun with --out {escape(str(out))} to resume[/yellow]")
        return 1
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Run the sweep from the command line.

    :param argv: arguments without the program name (default: ``sys.argv[1:]``)
    :return: 0 when every cell finished, 1 when some failed or the sweep stopped early, 2 for bad input
    """
    from rich.console import Console
    from rich.markup import escape

    args = build_parser().parse_args(list(sys.argv[1:] if argv is None else argv))
    tune_malloc_from_env()
    console = Console()
    if args.list:
        _list(console)
        return 0
    if args.report_only:
        return _report_only(args, console)
    if args.quick:
        args.config = "tiny"
    from sb3_uduc.evaluation.algorithms import UnknownAlgorithmError
    from sb3_uduc.evaluation.presets import UnknownPresetError
    from sb3_uduc.evaluation.results_folder import SweepLockedError, SweepMismatchError
    from sb3_uduc.evaluation.saved_models import ModelEnvMismatchError
    from sb3_uduc.evaluation.sweep import run_sweep

    try:
        cfg, plan, out = _config_from_args(args, console)
    except (ValueError, UnknownAlgorithmError, UnknownPresetError, FileNotFoundError, ImportError) as exc:
        console.print(f"[red]error:[/red] {escape(str(exc))}")
        return 2
    _print_plan(args, cfg, plan, out, console)
    start = time.perf_counter()
    try:
        result = run_sweep(
            cfg,
            out,
            backend=args.backend,
            workers=args.workers,
            ray_address=args.ray_address,
            max_cells=args.max_cells,
            progress=not args.no_progress,
            console=console,
            import_runs=args.import_runs,
        )
    except (
        SweepMismatchError,
        SweepLockedError,
        ModelEnvMismatchError,
        ImportError,
        FileNotFoundError,
    ) as exc:
        console.print(f"[red]error:[/red] {escape(str(exc))}")
        return 2
    return _print_outcome(result, out, start, console)
