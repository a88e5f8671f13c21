"""Running the cart-pole study: the training and evaluation jobs (in a process pool or in-process) and ``run_study``."""

from __future__ import annotations

import json
import multiprocessing as mp
import sys
import time
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch

from sb3_uduc.experiments.cartpole.config import AXES, ModelSpec, StudyConfig
from sb3_uduc.experiments.cartpole.evaluation import axis_grid, evaluate_model
from sb3_uduc.experiments.cartpole.report import print_summary, write_outputs
from sb3_uduc.experiments.cartpole.training import build_ensemble, train_model

__all__ = ["run_study"]


def _worker_init() -> None:
    torch.set_num_threads(1)


def _run_job(job: tuple[Any, ...]) -> tuple[tuple[Any, ...], Any]:
    kind = job[0]
    if kind == "train":
        _, spec, cfg, seed = job
        return job, train_model(spec, cfg, seed)
    _, spec, cfg, seed, params, axis, value, episodes = job
    return job, evaluate_model(params, axis, value, cfg, seed, episodes)


def _run_jobs(
    jobs: list[tuple[Any, ...]], workers: int, description: str, progress: Any
) -> list[tuple[Any, Any]]:
    task = progress.add_task(description, total=len(jobs))
    results: list[tuple[Any, Any]] = []
    if workers == 1:
        for job in jobs:
            results.append(_run_job(job))
            progress.advance(task)
        return results
    ctx = mp.get_context("spawn")
    with ctx.Pool(processes=workers, initializer=_worker_init) as pool:
        for res in pool.imap_unordered(_run_job, jobs):
            results.append(res)
            progress.advance(task)
    return results


def _main_specs(cfg: StudyConfig) -> list[ModelSpec]:
    return [ModelSpec(m, cfg.ensemble_size, cfg.uduc_tau, True) for m in cfg.methods]


def _ablation_specs(cfg: StudyConfig) -> dict[str, list[tuple[float, ModelSpec]]]:
    base = ModelSpec("uduc", cfg.ensemble_size, cfg.uduc_tau, True)
    return {
        "inv_tau": [(x, replace(base, tau=1.0 / x)) for x in cfg.ablation_inv_taus],
        "ensemble_size": [(float(b), replace(base, ensemble_size=int(b))) for b in cfg.ablation_sizes],
        "self_regularization": [(1.0, base), (0.0, replace(base, self_regularization=False))],
    }


def run_study(cfg: StudyConfig, out: Path, console: Any = None) -> dict[str, Any]:
    """Run everything and write the CSVs, PNGs and ``summary.json`` into ``out``.

    :param cfg: study configuration
    :param out: output folder (created)
    :param console: a :class:`rich.console.Console` (default: a new one)
    :return: the summary dictionary (also written to ``summary.json``)
    """
    from rich.console import Console
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    cfg.validate()
    console = console or Console()
    out.mkdir(parents=True, exist_ok=True)
    torch.set_num_threads(1)
    t0 = time.perf_counter()
    main_specs = _main_specs(cfg)
    abl = _ablation_specs(cfg) if cfg.ablations else {}
    # which (spec, seed) need training / which fixed models exist
    wanted: dict[tuple[ModelSpec, int], None] = {}
    for spec in main_specs:
        for seed in cfg.seeds:
            wanted[(spec, seed)] = None
    for entries in abl.values():
        for _, spec in entries:
            for seed in cfg.ablation_seeds:
                wanted[(spec, seed)] = None
    train_jobs = [("train", spec, cfg, seed) for (spec, seed) in wanted if spec.trained]
    columns = (
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
    )
    models: dict[tuple[ModelSpec, int], np.ndarray] = {}
    train_results: list[dict[str, Any]] = []
    with Progress(*columns, console=console) as progress:
        for _, res in _run_jobs(train_jobs, cfg.workers, "train (Algorithm 2, nominal task)", progress):
            models[(res["spec"], res["seed"])] = res["params"]
            train_results.append(res)
        for spec, seed in wanted:
            if not spec.trained:
                models[(spec, seed)] = build_ensemble(spec, cfg, seed).numpy_params()
        eval_jobs: list[tuple[Any, ...]] = []
        grids = {ax: axis_grid(ax, cfg.grid_points) for ax in AXES}
        abl_grids = {ax: axis_grid(ax, cfg.ablation_grid_points) for ax in AXES}
        for spec in main_specs:
            for seed in cfg.seeds:
                for ax, grid in grids.items():
                    for v in grid:
                        eval_jobs.append(
                            ("eval", spec, cfg, seed, models[(spec, seed)], ax, v, cfg.eval_episodes)
                        )
        abl_jobs: list[tuple[Any, ...]] = []
        for entries in abl.values():
            for _, spec in entries:
                for seed in cfg.ablation_seeds:
                    for ax, grid in abl_grids.items():
                        for v in grid:
                            job = (
                                "eval",
                                spec,
                                cfg,
                                seed,
                                models[(spec, seed)],
                                ax,
                                v,
                                cfg.ablation_eval_episodes,
                            )
                            abl_jobs.append(job)
        abl_jobs = list({(j[1], j[3], j[5], float(j[6])): j for j in abl_jobs}.values())  # drop duplicates
        eval_results = _run_jobs(eval_jobs, cfg.workers, "evaluate testing curves", progress)
        abl_results = _run_jobs(abl_jobs, cfg.workers, "evaluate ablations", progress) if abl_jobs else []
    wall = time.perf_counter() - t0
    summary = write_outputs(cfg, out, main_specs, abl, models, train_results, eval_results, abl_results)
    summary["wall_seconds"] = wall
    summary["config"] = {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(cfg).items()}
    summary["command"] = " ".join(sys.argv)
    (out / "summary.json").write_text(json.dumps(summary, indent=2, default=_json_default))
    print_summary(console, summary, out)
    return summary


def _json_default(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    return str(obj)
