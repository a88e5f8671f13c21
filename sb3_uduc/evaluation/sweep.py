"""The robustness sweep (paper Sections 4.1-4.2): train on the nominal task, test on perturbed ones, Robust-AUC.

A sweep is a set of **cells** (see :mod:`sb3_uduc.evaluation.cells`), planned by
:func:`~sb3_uduc.evaluation.plan.make_plan` from a :class:`~sb3_uduc.evaluation.sweep_config.SweepConfig`
(:func:`~sb3_uduc.evaluation.sweep_config.make_config`):

* training cells ``(algo, seed)``: train one model on the nominal task (zoo config), save ``models/<algo>-seed<seed>.zip``;
* evaluation cells ``(algo, seed, param, value)``: ``episodes`` deterministic episodes on the perturbed ID.

Training cells also record the model's nominal return (``nominal_episodes`` deterministic episodes on the
training env) and, with ``train_eval_freq > 0``, a training curve; the report flags algorithms whose seeds
stay below ``nominal_threshold`` on the nominal task ("did not learn": their robustness means nothing).

The driver (:func:`run_sweep`) submits every cell whose inputs exist to a backend (``local`` process pool,
``ray`` or ``serial``), appends one JSON line per finished cell to ``cells.jsonl``, and finally writes the
tables and figures of :mod:`sb3_uduc.evaluation.report` (``summary.csv``, ``robust_auc.csv``, ``paired.csv``,
``nominal.csv``, ``robust_auc.md``, ``curves.png``, ``training_curves.png``, ...), all computed from the rows
alone (``--report-only`` recomputes them from ``cells.jsonl``). Run again on the same folder, it skips every
cell that has a row, so an interrupted sweep resumes where it stopped and ends with the same files as an
uninterrupted one (every cell has its own seeds; tables are sorted and formatted with fixed decimals); a
folder of other settings, or one another driver is using, is refused (:mod:`sb3_uduc.evaluation.results_folder`).

Domain randomization: the ``*-dr`` algorithms (``sac-dr``, ``nll-dr``, ``uduc-dr``) train on the task
randomized over the sweep's ``dr_ranges`` (default ``"narrow"``, see :mod:`sb3_uduc.evaluation.dr`); the
resolved ranges are part of the fingerprint and recorded in their training rows and payloads.

Presets (:data:`sb3_uduc.evaluation.presets.PRESETS`) are the named configurations of ``--config``:
``default`` (``make eval``: MBPO, MBPO+UDUC and SAC on walker_stand, about 50 min on 2 cores, estimated),
``study`` (the CPU reproduction of the paper's Fig. 5 on walker_stand: 5 algorithms x 3 seeds, about 5 h on 2
cores, estimated), ``dr`` (SAC, MBPO and MBPO+UDUC each without and with domain randomization on
walker_stand, 3 seeds, the study's grid: about 5 h on 2 cores, estimated), ``paper`` (the paper's protocol,
for a GPU or a cluster) and ``tiny`` (a smoke test in seconds).
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from sb3_uduc.evaluation.atomic_files import atomic_write_bytes
from sb3_uduc.evaluation.backends import check_backend, make_backend
from sb3_uduc.evaluation.cell_store import CellStore
from sb3_uduc.evaluation.plan import USER_MODEL, SweepPlan, make_plan, sweep_fingerprint
from sb3_uduc.evaluation.report import Report, compute_report, write_report
from sb3_uduc.evaluation.report_context import context_from_plan
from sb3_uduc.evaluation.results_folder import check_folder, folder_lock
from sb3_uduc.evaluation.saved_models import check_model_env
from sb3_uduc.evaluation.sweep_config import SweepConfig

__all__ = ["SweepResult", "plan_report", "run_sweep", "write_outputs"]


@dataclass
class SweepResult:
    """What :func:`run_sweep` did.

    :param out: results folder
    :param summary: summary rows (``summary.csv``)
    :param auc: Robust-AUC rows (``robust_auc.csv``)
    :param labels: algorithm -> legend label
    :param params: perturbed parameters
    :param n_cells: cells of the sweep
    :param n_done: cells finished (before and during this run)
    :param n_ran: cells run in this call
    :param failed: ``(cell key, error message)`` of cells that raised (rerun to retry)
    :param interrupted: stopped early (``max_cells`` or Ctrl-C)
    :param wall_s: duration of this call
    :param report: every table of the sweep (:class:`sb3_uduc.evaluation.report.Report`)
    :param files: names of the files written into ``out`` (the report's tables and figures, ``cells.jsonl``)
    """

    out: Path
    summary: list[dict[str, Any]]
    auc: list[dict[str, Any]]
    labels: dict[str, str]
    params: list[str]
    n_cells: int
    n_done: int
    n_ran: int
    failed: list[tuple[str, str]]
    interrupted: bool
    wall_s: float
    report: Report | None = None
    files: list[str] = field(default_factory=list)

    @property
    def complete(self) -> bool:
        """Whether every cell of the sweep has finished."""
        return self.n_done == self.n_cells


def plan_report(plan: SweepPlan, store: CellStore) -> Report:
    """Every table of a sweep, from the finished cells of its plan.

    Only the cells of ``plan`` are used (a folder may hold more, from a larger earlier sweep).

    :param plan: the sweep plan
    :param store: the finished cells
    :return: the report
    """
    keys = sorted(plan.train) + sorted(plan.evals)
    return compute_report([store.rows[k] for k in keys if k in store], context_from_plan(plan))


def write_outputs(
    plan: SweepPlan, store: CellStore, out: Path
) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """Write every table and figure (:func:`sb3_uduc.evaluation.report.write_report`) of the finished cells.

    :param plan: the sweep plan
    :param store: the finished cells
    :param out: results folder
    :return: ``(summary rows, robust-AUC rows)``
    """
    report = plan_report(plan, store)
    write_report(report, out)
    return report.summary, report.auc


def _train_line(key: str, row: Mapping[str, Any]) -> str:
    """The console line of a finished training cell (time, evaluation time, nominal return)."""
    import numpy as np

    last = row.get("last_train_reward")
    parts = [f"last training episode reward {'-' if last is None else format(last, '.1f')}"]
    if row.get("nominal_rewards"):
        parts.append(f"nominal median return {float(np.median(row['nominal_rewards'])):.1f}")
    if row.get("eval_s"):
        parts.append(f"{row['eval_s']:.0f} s of it evaluating")
    return f"trained {key} in {row['wall_s']:.0f} s ({'; '.join(parts)})"


def run_sweep(
    config: SweepConfig,
    out: str | Path,
    backend: str = "local",
    workers: int = 2,
    ray_address: str | None = None,
    max_cells: int | None = None,
    progress: bool = True,
    console: Any = None,
) -> SweepResult:
    """Run (or resume) a sweep into ``out``.

    :param config: the configuration (:func:`~sb3_uduc.evaluation.sweep_config.make_config`)
    :param out: results folder (created; reuse it to resume)
    :param backend: ``"local"`` (spawn process pool), ``"ray"`` or ``"serial"`` (in-process)
    :param workers: cells run at the same time (local pool size / local Ray CPUs)
    :param ray_address: address of an existing Ray cluster (``ray`` backend)
    :param max_cells: stop after this many cells have finished in this call (resume drills, tests)
    :param progress: show a rich progress display
    :param console: a :class:`rich.console.Console` (default: a new one)
    :return: what happened; the tables are also in ``out``; ``out/sweep.json`` records the settings and the
        effective hyperparameters of every algorithm
    :raises sb3_uduc.evaluation.saved_models.ModelEnvMismatchError: a user model (``model_path``) whose spaces
        are not the environment's
    :raises ImportError: ``backend="ray"`` without Ray (:func:`~sb3_uduc.evaluation.backends.check_backend`)

    Every input error is raised before ``out`` is created.
    """
    from rich.console import Console

    start = time.perf_counter()
    console = console or Console()
    out = Path(out).resolve()
    check_backend(backend)  # every input error before the results folder exists
    plan = make_plan(config)
    if config.model_path:  # once, up front (not once per evaluation cell)
        check_model_env(config.model_path, plan.nominal_env_id)
    out.mkdir(parents=True, exist_ok=True)
    with folder_lock(out):
        for stale in out.glob("models/.*.tmp"):  # a model write cut by a kill
            stale.unlink()
        return _run_locked(plan, out, backend, workers, ray_address, max_cells, progress, console, start)


def _run_locked(
    plan: SweepPlan,
    out: Path,
    backend: str,
    workers: int,
    ray_address: str | None,
    max_cells: int | None,
    progress: bool,
    console: Any,
    start: float,
) -> SweepResult:
    from rich.markup import escape
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    config = plan.config
    store = CellStore(out / "cells.jsonl")
    if store.repaired:
        console.print(
            f"[yellow]{escape(str(out / 'cells.jsonl'))}: dropped a torn last line (interrupted write)[/yellow]"
        )
    check_folder(out, plan, store)

    todo_train = [k for k in plan.train if k not in store]
    todo_eval = [k for k in plan.evals if k not in store]
    n_cells = len(plan.train) + len(plan.evals)
    failed: list[tuple[str, str]] = []
    interrupted = False
    n_ran = 0
    if todo_train or todo_eval:
        engine = make_backend(backend, workers, ray_address)
        capacity = engine.capacity
        handles: dict[tuple[str, int], Any] = {}  # (algo, seed) -> model handle for remote workers

        def model_source(algo: str, seed: int, rel: str) -> tuple[str, Any]:
            """Absolute model path + cache key, and the handle for remote backends."""
            if algo == USER_MODEL:
                path = Path(rel)
                key = plan_fp.get("model_sha256", str(path))
            else:
                path = out / rel
                key = store.rows[f"train/{algo}/{seed}"].get("model_sha256", str(path))
            if engine.return_bytes and (algo, seed) not in handles:
                handles[(algo, seed)] = engine.put_model(path.read_bytes())
            return str(path), (key, handles.get((algo, seed)))

        plan_fp = sweep_fingerprint(plan) if config.model_path else {}

        def submit_eval(key: str) -> None:
            payload = dict(plan.evals[key])
            path, (mkey, handle) = model_source(payload["algo"], payload["seed"], payload["model_relpath"])
            payload.update(model_path=path, model_key=mkey)
            engine.submit(key, payload, handle)

        def train_done(algo: str, seed: int) -> bool:
            return algo == USER_MODEL or f"train/{algo}/{seed}" in store

        blocked: list[str] = []
        progress_ctx = Progress(
            TextColumn("{task.description}"),
            BarColumn(),
            MofNCompleteColumn(),
            TimeElapsedColumn(),
            console=console,
            disable=not progress,
            transient=False,
        )
        try:
            with progress_ctx as bar:
                bar_train = bar.add_task(
                    "training cells", total=len(plan.train), completed=len(plan.train) - len(todo_train)
                )
                bar_eval = bar.add_task(
                    "evaluation cells", total=len(plan.evals), completed=len(plan.evals) - len(todo_eval)
                )
                # Seed-major training order, so that a sweep stopped early holds whole seeds of every algorithm.
                order = {k: i for i, k in enumerate(plan.train)}
                queue_train = sorted(todo_train, key=lambda k: (plan.train[k]["seed"], order[k]))
                queue_eval: list[str] = []
                for key in todo_eval:
                    p = plan.evals[key]
                    (queue_eval if train_done(p["algo"], p["seed"]) else blocked).append(key)

                def fill() -> None:
                    # At most `capacity` cells in flight, a ready evaluation before the next training cell:
                    # a finished model is evaluated at once, so an interrupted sweep keeps complete cells.
                    while (queue_eval or queue_train) and (capacity is None or engine.pending() < capacity):
                        if queue_eval:
                            submit_eval(queue_eval.pop(0))
                            continue
                        key = queue_train.pop(0)
                        payload = dict(plan.train[key])
                        payload.update(
                            model_path=str(out / payload["model_relpath"]), return_bytes=engine.return_bytes
                        )
                        engine.submit(key, payload)

                fill()
                while engine.pending():
                    for key, row, error in engine.wait():
                        if error is not None or row is None:
                            failed.append((key, f"{type(error).__name__}: {error}"))
                            console.print(
                                f"[red]{escape(f'cell {key} failed: {type(error).__name__}: {error}')}[/red]"
                            )
                            continue
                        if row["kind"] == "train":
                            data = row.pop("model_bytes", None)
                            if data is not None:
                                atomic_write_bytes(out / row["model"], data)
                                handles[(row["algo"], row["seed"])] = engine.put_model(data)
                            store.append(row)
                            bar.advance(bar_train)
                            console.print(_train_line(key, row))
                            ready = [
                                k
                                for k in blocked
                                if plan.evals[k]["algo"] == row["algo"]
                                and plan.evals[k]["seed"] == row["seed"]
                            ]
                            blocked = [k for k in blocked if k not in ready]
                            queue_eval.extend(ready)
                        else:
                            store.append(row)
                            bar.advance(bar_eval)
                        n_ran += 1
                        if max_cells is not None and n_ran >= max_cells:
                            interrupted = True
                            break
                    if interrupted:
                        break
                    fill()
        except KeyboardInterrupt:
            interrupted = True
            console.print(f"[yellow]interrupted: rerun with --out {escape(str(out))} to resume[/yellow]")
        finally:
            engine.shutdown(cancel=interrupted)
        for key in blocked:
            if not interrupted:
                failed.append((key, "its training cell failed"))
    report = plan_report(plan, store)
    files = write_report(report, out)
    n_done = sum(1 for k in (*plan.train, *plan.evals) if k in store)
    return SweepResult(
        out=out,
        summary=report.summary,
        auc=report.auc,
        labels=plan.labels,
        params=plan.params,
        n_cells=n_cells,
        n_done=n_done,
        n_ran=n_ran,
        failed=failed,
        interrupted=interrupted,
        wall_s=time.perf_counter() - start,
        report=report,
        files=[Path(f).name for f in files] + ["cells.jsonl"],
    )
