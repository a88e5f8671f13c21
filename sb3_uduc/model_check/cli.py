"""``python -m sb3_uduc model-check``: does my ensemble cover the shifts I care about, and at what nominal cost?

Collects (once, cached in the output folder) nominal training and held-out transitions of a policy (a saved
run's zip, or uniform random actions; the training rows may come from a saved replay buffer instead) and the
same policy's transitions in perturbed envs (``--values`` points over each parameter's Table 1 test range, or
``--param-values``), fits one ensemble per loss setting and seed on the same rows, and writes
``results.csv``, ``summary.csv`` / ``summary.md`` and one figure per parameter. Rerunning the command resumes.

    python -m sb3_uduc model-check --env UDUC/WalkerStand-v0 --model RUN.zip --settings nll uduc:0.01 uduc:1
    python -m sb3_uduc model-check --env walker_stand --random --settings nll fdiv:1 --values 3 --out results/mc
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

__all__ = ["build_parser", "data_recipe", "main", "prepare_data"]

DEFAULT_OUT = Path("results") / "model_check"


def build_parser() -> argparse.ArgumentParser:
    """:return: the ``model-check`` argument parser"""
    from sb3_uduc.train.arguments import DefaultsHelpFormatter

    p = argparse.ArgumentParser(
        prog="python -m sb3_uduc model-check",
        description=__doc__.split("\n\n")[0],
        formatter_class=DefaultsHelpFormatter,
    )
    p.add_argument(
        "--env", required=True, help="nominal task: ID or alias (UDUC/WalkerStand-v0, walker_stand)"
    )
    source = p.add_mutually_exclusive_group(required=True)
    source.add_argument("--model", help="saved model (.zip) whose stochastic policy collects every set")
    source.add_argument("--random", action="store_true", help="collect with uniform random actions")
    p.add_argument(
        "--buffer", help="replay buffer (.pkl, train --save-replay-buffer): the nominal training rows"
    )
    p.add_argument(
        "--trained",
        nargs="+",
        default=None,
        metavar="ZIP",
        help="saved model-based learners: score their own ensembles (no fitting) on the sets, in the nominal "
        "set's units; rows and report in OUT/trained/, each compared with nll's ensemble of the same seed",
    )
    p.add_argument(
        "--settings",
        nargs="+",
        default=None,
        metavar="SETTING",
        help="loss settings LOSS[:COEF][:tau=T][:reduction=mean|sum] (default: nll and the zoo entry's "
        "l2 / fdiv / uduc coefficients); each is compared with nll of the same reduction, which is added",
    )
    p.add_argument("--seeds", type=int, default=2, help="fit seeds per setting (a count, >= 1)")
    p.add_argument("--seed-offset", type=int, default=0, help="first fit seed")
    p.add_argument(
        "--params", nargs="+", default=None, help="perturbed parameters (default: all of the task's)"
    )
    p.add_argument("--values", type=int, default=5, help="values per parameter over its Table 1 test range")
    p.add_argument(
        "--param-values",
        nargs="+",
        default=None,
        metavar="PARAM=V1,V2",
        help="explicit values instead of --values, e.g. thigh_length=0.15,0.4 joint_damping=2",
    )
    p.add_argument("--train-steps", type=int, default=10_000, help="nominal training transitions")
    p.add_argument("--test-steps", type=int, default=2_000, help="nominal held-out transitions")
    p.add_argument("--perturbed-steps", type=int, default=1_500, help="transitions per perturbed set")
    p.add_argument("--data-seed", type=int, default=0, help="seed of the collected episodes")
    p.add_argument("--rounds", type=int, default=15, help="training rounds per fit")
    p.add_argument(
        "--steps-per-round", type=int, default=None, help="gradient steps per round (default: zoo)"
    )
    p.add_argument("--variant", default="cpu", help="zoo entry whose ensemble settings are used")
    p.add_argument("--out", type=Path, default=None, help=f"output folder (default: {DEFAULT_OUT}/<task>)")
    p.add_argument("--report-only", action="store_true", help="only rewrite the tables and figures")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


def _task_values(task: Any, args: argparse.Namespace) -> dict[str, list[float]]:
    if args.param_values:
        out: dict[str, list[float]] = {}
        for item in args.param_values:
            name, eq, values = item.partition("=")
            if not eq or not values:
                raise ValueError(f"--param-values item {item!r}: expected PARAM=V1,V2,...")
            spec = task.param(name)
            try:
                out[spec.name] = [
                    spec.validate(float(v), task.name, warn_out_of_range=False) for v in values.split(",")
                ]
            except ValueError as exc:
                raise ValueError(f"--param-values {item!r}: {exc}") from None
        return out
    if args.values < 1:
        raise ValueError(f"--values must be >= 1 (a count of values per parameter), got {args.values}")
    names = [task.param(n).name for n in args.params] if args.params else list(task.params)
    return {n: [float(v) for v in task.params[n].test_grid(args.values)] for n in names}


def set_name(param: str, value: float) -> str:
    """:return: the name of a perturbed set, e.g. ``"thigh_length=0.4"``"""
    return f"{param}={value:g}"


def data_recipe(args: argparse.Namespace, task: Any) -> dict[str, Any]:
    """What the check's transitions are made of, as ``data/data.json`` records it.

    The policy is named by its path *and* its file's SHA-256: a zip trained again at the same path (on another
    CPU model the same seed gives another policy) must not reuse, or silently replace, the cached sets.

    :param args: the parsed options
    :param task: the task spec
    :return: the recipe (JSON-serializable)
    """
    import hashlib

    policy_sha = None if args.random else hashlib.sha256(Path(args.model).read_bytes()).hexdigest()
    return {
        "env": task.base_id,
        "policy": "random" if args.random else str(Path(args.model).resolve()),
        "policy_sha256": policy_sha,
        "buffer": None if args.buffer is None else str(Path(args.buffer).resolve()),
        "train_steps": args.train_steps,
        "test_steps": args.test_steps,
        "perturbed_steps": args.perturbed_steps,
        "data_seed": args.data_seed,
    }


def prepare_data(
    args: argparse.Namespace, out: Path, task: Any, with_train: bool = True
) -> tuple[Any, dict[str, Any], dict[str, tuple[str, float]]]:
    """Collect (or reuse) the check's transitions.

    :param args: the parsed options
    :param out: the output folder (``data/`` holds the cached sets and ``data.json`` what they are)
    :param task: the task spec
    :param with_train: also the nominal training rows (not needed to score trained ensembles)
    :return: ``(train rows or None, {set name: rows}, {set name: (param, value)})``
    """
    from rich.progress import Progress

    from sb3_uduc.model_check.data import (
        Transitions,
        buffer_file_transitions,
        collect_transitions,
        policy_from_zip,
    )

    values = _task_values(task, args)
    set_params = {set_name(p, v): (p, v) for p, vs in values.items() for v in vs}
    recipe = data_recipe(args, task)
    data_dir = out / "data"
    meta = data_dir / "data.json"
    if meta.is_file():
        old = json.loads(meta.read_text(encoding="utf-8"))
        # a folder written before the policy's hash was recorded is compared on the other keys
        keys = [k for k in recipe if k in old or k != "policy_sha256"]
        if any(old.get(k) != recipe[k] for k in keys):
            diff = {k: (old.get(k), recipe[k]) for k in keys if old.get(k) != recipe[k]}
            raise ValueError(f"{out} holds a check of other data {diff} (old, new); choose another --out")
    policy = None if args.random else policy_from_zip(args.model)
    data_dir.mkdir(parents=True, exist_ok=True)
    jobs: list[tuple[str, dict[str, float], int, int]] = []
    if args.buffer is None and with_train:
        jobs.append(("train", {}, args.train_steps, args.data_seed))
    jobs.append(("nominal", {}, args.test_steps, args.data_seed + 1))
    jobs += [
        (name, {p: v}, args.perturbed_steps, args.data_seed + 2 + i)
        for i, (name, (p, v)) in enumerate(set_params.items())
    ]
    loaded: dict[str, Transitions] = {}
    with Progress(disable=args.no_progress, transient=True) as bar:
        task_id = bar.add_task("collecting transitions", total=len(jobs))
        for name, params, steps, seed in jobs:
            path = data_dir / f"{name}.npz"
            if path.is_file():
                loaded[name] = Transitions.load(path)
            else:
                loaded[name] = collect_transitions(task.base_id, steps, seed, policy, **params)
                loaded[name].save(path)
            bar.advance(task_id)
    meta.write_text(json.dumps(recipe, indent=1) + "\n", encoding="utf-8")
    if not with_train:
        return None, loaded, set_params
    train = buffer_file_transitions(args.buffer) if args.buffer is not None else loaded.pop("train")
    return train, loaded, set_params


def default_settings(env_id: str, variant: str) -> list[str]:
    """``nll`` and the zoo entry's coefficient of each regularized loss.

    :param env_id: the task ID
    :param variant: the zoo variant
    :return: setting strings
    """
    from sb3_uduc.config import load_zoo_config

    coefs = load_zoo_config(env_id, conf=None, variant=variant).get("reg_coef") or {}
    return ["nll", *(f"{loss}:{coefs[loss]:g}" for loss in ("l2", "fdiv", "uduc") if loss in coefs)]


def main(argv: Sequence[str] | None = None) -> int:
    """Run the check.

    :param argv: arguments without the program name
    :return: exit code
    """
    import torch
    from rich.console import Console
    from rich.markup import escape
    from rich.progress import Progress

    from sb3_uduc.envs import get_task
    from sb3_uduc.model_check.check import FitSettings, parse_setting, read_rows, run_check
    from sb3_uduc.model_check.report import markdown_table, summarize, write_report

    parser = build_parser()
    args = parser.parse_args(argv)
    console = Console(stderr=True)
    try:
        task = get_task(args.env)
        if args.seeds < 1:
            raise ValueError(f"--seeds is a count of fit seeds and must be >= 1, got {args.seeds}")
        for name in ("train_steps", "test_steps", "perturbed_steps", "rounds"):
            if getattr(args, name) < 1:
                raise ValueError(f"--{name.replace('_', '-')} must be >= 1, got {getattr(args, name)}")
        texts = args.settings or default_settings(task.base_id, args.variant)
        settings = [parse_setting(t) for t in texts]
        for base in {s.baseline for s in settings}:
            if base not in settings:
                settings.insert(0, base)
        if args.model is not None and not Path(args.model).is_file():
            raise ValueError(f"--model {args.model}: no such file")
        if args.buffer is not None and not Path(args.buffer).is_file():
            raise ValueError(f"--buffer {args.buffer}: no such file")
        missing = [z for z in args.trained or [] if not Path(z).is_file()]
        if missing:
            raise ValueError(f"--trained: no such file(s): {', '.join(missing)}")
        fit_over = {"rounds": args.rounds}
        if args.steps_per_round is not None:
            fit_over["steps_per_round"] = args.steps_per_round
        fit = FitSettings.from_zoo(task.base_id, args.variant, **fit_over)
        _task_values(task, args)  # check the values before anything is written
    except (ValueError, KeyError) as exc:
        console.print(f"[red]error:[/red] {escape(str(exc.args[0] if isinstance(exc, KeyError) else exc))}")
        return 2
    out = args.out or DEFAULT_OUT / task.alias
    rows_path = out / "rows.jsonl"
    nominal = {name: spec.nominal for name, spec in task.params.items()}
    if args.trained is not None:
        return _main_trained(args, out, task, nominal, console)
    if not args.report_only:
        try:
            train, sets, set_params = prepare_data(args, out, task)
        except ValueError as exc:
            console.print(f"[red]error:[/red] {escape(str(exc))}")
            return 2
        torch.set_num_threads(1)
        seeds = range(args.seed_offset, args.seed_offset + args.seeds)
        todo = len(settings) * args.seeds
        with Progress(disable=args.no_progress) as bar:
            task_id = bar.add_task("fitting ensembles", total=todo)
            bar.update(
                task_id,
                completed=len(
                    {
                        (r["setting"], r["seed"])
                        for r in read_rows(rows_path)
                        if r["setting"] in {s.key for s in settings} and r["seed"] in seeds
                    }
                ),
            )
            run_check(
                settings,
                train,
                sets,
                fit,
                seeds,
                rows_path,
                set_params,
                on_row=lambda _row: bar.advance(task_id),
            )
    rows = read_rows(rows_path)
    if not rows:
        console.print(f"[red]error:[/red] no rows in {escape(str(rows_path))}")
        return 2
    files = write_report(rows, out, nominal)
    print(markdown_table(summarize(rows)), end="")
    console.print("Files: " + ", ".join(escape(str(f)) for f in files))
    return 0


def _main_trained(
    args: argparse.Namespace, out: Path, task: Any, nominal: dict[str, float], console: Any
) -> int:
    """``model-check --trained``: score the saved learners' own ensembles (:mod:`sb3_uduc.model_check.trained`).

    :param args: the parsed options
    :param out: the check's folder (its ``data/`` is shared with fits; rows and report go to ``out/trained``)
    :param task: the task spec
    :param nominal: parameter -> nominal value (figures)
    :param console: where errors go
    :return: exit code
    """
    import torch
    from rich.markup import escape
    from rich.progress import Progress

    from sb3_uduc.model_check.check import read_rows
    from sb3_uduc.model_check.report import markdown_table, summarize, write_report
    from sb3_uduc.model_check.trained import check_trained

    folder = out / "trained"
    rows_path = folder / "rows.jsonl"
    if not args.report_only:
        try:
            _, sets, set_params = prepare_data(args, out, task, with_train=False)
        except ValueError as exc:
            console.print(f"[red]error:[/red] {escape(str(exc))}")
            return 2
        torch.set_num_threads(1)
        with Progress(disable=args.no_progress) as bar:
            task_id = bar.add_task("scoring trained ensembles", total=len(args.trained))
            try:
                check_trained(
                    args.trained, sets, rows_path, set_params, on_row=lambda _r: bar.advance(task_id)
                )
            except ValueError as exc:
                console.print(f"[red]error:[/red] {escape(str(exc))}")
                return 2
    rows = read_rows(rows_path)
    if not rows:
        console.print(f"[red]error:[/red] no rows in {escape(str(rows_path))}")
        return 2
    files = write_report(rows, folder, nominal)
    print(markdown_table(summarize(rows)), end="")
    console.print("Files: " + ", ".join(escape(str(f)) for f in files))
    return 0
