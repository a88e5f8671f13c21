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
randomized over the sweep's ``dr_ranges`` (default ``"narrow"``, see :mod:`sb3_uduc.envs.randomized.dr_ranges`); the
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
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from sb3_uduc.evaluation.atomic_files import atomic_write_bytes
from sb3_uduc.evaluation.backends import check_backend, make_backend
from sb3_uduc.evaluation.cell_store import CellStore
from sb3_uduc.evaluation.imported_runs import find_run, import_train_cell, read_runs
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
    import_runs: Sequence[str | Path] = (),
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
    :param import_runs: ``runs.jsonl`` files of the sample-efficiency benchmark: a training cell that one of
        their runs trained already (same class, settings, env, seed, steps) is copied from it instead of
        trained (:mod:`~sb3_uduc.evaluation.imported_runs`; not part of the fingerprint: the cell is the same);
        the files are read again before each training cell starts, so a run that finishes while the sweep runs
        is imported when the sweep reaches its cell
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
    read_runs(import_runs)  # a missing file fails here, before the results folder exists
    if config.model_path:  # once, up front (not once per evaluation cell)
        check_model_env(config.model_path, plan.nominal_env_id)
    out.mkdir(parents=True, exist_ok=True)
    with folder_lock(out):
        for stale in out.glob("models/.*.tmp"):  # a model write cut by a kill
            stale.unlink()
        return _run_locked(
            plan, out, backend, workers, ray_address, max_cells, progress, console, start, import_runs
        )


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
    import_runs: Sequence[str | Path] = (),
) -> SweepResult:
    """The body of :func:`run_sweep` once ``out`` is locked: run the missing cells, then write the report."""
    from rich.markup import escape

    store = CellStore(out / "cells.jsonl")
    if store.repaired:
        console.print(
            f"[yellow]{escape(str(out / 'cells.jsonl'))}: dropped a torn last line (interrupted write)[/yellow]"
        )
    check_folder(out, plan, store)
    runs = read_runs(import_runs) if import_runs else []
    for key in [k for k in plan.train if k not in store and runs]:
        row = _import(plan, out, key, runs, console)
        if row is not None:
            store.append(row)

    todo_train = [k for k in plan.train if k not in store]
    todo_eval = [k for k in plan.evals if k not in store]
    failed: list[tuple[str, str]] = []
    interrupted = False
    n_ran = 0
    if todo_train or todo_eval:
        engine = make_backend(backend, workers, ray_address)
        scheduler = _CellScheduler(plan, out, store, engine, console, import_runs)
        scheduler.run(todo_train, todo_eval, max_cells, progress)
        failed, interrupted, n_ran = scheduler.failed, scheduler.interrupted, scheduler.n_ran
    return _sweep_result(plan, store, out, n_ran, failed, interrupted, start)


def _import(
    plan: SweepPlan, out: Path, key: str, runs: Sequence[Mapping[str, Any]], console: Any
) -> dict[str, Any] | None:
    """The training cell ``key`` copied from the run of ``runs`` that trained it, or ``None`` (none did).

    :param plan: the sweep plan
    :param out: results folder (locked)
    :param key: a training cell of ``plan``
    :param runs: the runs to import from (:func:`~sb3_uduc.evaluation.imported_runs.read_runs`)
    :param console: a :class:`rich.console.Console`
    :return: the cell's row (not stored yet)
    """
    from rich.markup import escape

    run = find_run(runs, plan.train[key])
    if run is None:
        return None
    payload = {**plan.train[key], "model_path": str(out / plan.train[key]["model_relpath"])}
    row = import_train_cell(payload, run)
    console.print(f"imported {key} from {escape(run['runs_file'])} (trained by code {run.get('code')})")
    return row


def _progress_bars(console: Any, progress: bool) -> Any:
    """The rich progress display of the training and evaluation cells (``progress=False``: disabled)."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    return Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        console=console,
        disable=not progress,
        transient=False,
    )


class _CellScheduler:
    """Runs a sweep's unfinished cells on a backend and appends each finished cell's row to the store.

    Training cells go in seed-major order; an evaluation cell waits (``blocked``) until its training cell has
    finished, and a ready evaluation goes before the next training cell, so that an interrupted sweep keeps
    complete cells. At most ``engine.capacity`` cells are in flight.

    :param plan: the sweep plan
    :param out: results folder (locked)
    :param store: the finished cells
    :param engine: the backend (:func:`~sb3_uduc.evaluation.backends.make_backend`)
    :param console: a :class:`rich.console.Console`
    :param import_runs: runs files read again before each training cell starts (``run_sweep``'s
        ``import_runs``): a run that finished since the sweep started is imported, not trained again
    """

    def __init__(
        self,
        plan: SweepPlan,
        out: Path,
        store: CellStore,
        engine: Any,
        console: Any,
        import_runs: Sequence[str | Path] = (),
    ) -> None:
        self.plan = plan
        self.import_runs = list(import_runs)
        self.out = out
        self.store = store
        self.engine = engine
        self.console = console
        self.capacity = engine.capacity
        self.handles: dict[tuple[str, int], Any] = {}  # (algo, seed) -> model handle for remote workers
        self.plan_fp = sweep_fingerprint(plan) if plan.config.model_path else {}
        self.queue_train: list[str] = []
        self.queue_eval: list[str] = []
        self.blocked: list[str] = []
        self.failed: list[tuple[str, str]] = []
        self.interrupted = False
        self.n_ran = 0
        self.bar: Any = None
        self.bar_train: Any = None
        self.bar_eval: Any = None

    def run(self, todo_train: list[str], todo_eval: list[str], max_cells: int | None, progress: bool) -> None:
        """Run the cells until all have finished, ``max_cells`` have finished in this call, or Ctrl-C.

        :param todo_train: the training cells without a row
        :param todo_eval: the evaluation cells without a row
        :param max_cells: stop after this many finished cells (``None``: no limit)
        :param progress: show the progress display
        """
        from rich.markup import escape

        plan = self.plan
        progress_ctx = _progress_bars(self.console, progress)
        try:
            with progress_ctx as bar:
                self.bar = bar
                self.bar_train = bar.add_task(
                    "training cells", total=len(plan.train), completed=len(plan.train) - len(todo_train)
                )
                self.bar_eval = bar.add_task(
                    "evaluation cells", total=len(plan.evals), completed=len(plan.evals) - len(todo_eval)
                )
                self._queue(todo_train, todo_eval)
                self._fill()
                while self.engine.pending():
                    if self._collect(max_cells):
                        break
                    self._fill()
        except KeyboardInterrupt:
            self.interrupted = True
            self.console.print(
                f"[yellow]interrupted: rerun with --out {escape(str(self.out))} to resume[/yellow]"
            )
        finally:
            self.engine.shutdown(cancel=self.interrupted)
        for key in self.blocked:
            if not self.interrupted:
                self.failed.append((key, "its training cell failed"))

    def _queue(self, todo_train: list[str], todo_eval: list[str]) -> None:
        """Order the training cells seed-major and split the evaluation cells into ready and blocked ones."""
        # Seed-major training order, so that a sweep stopped early holds whole seeds of every algorithm.
        order = {k: i for i, k in enumerate(self.plan.train)}
        self.queue_train = sorted(todo_train, key=lambda k: (self.plan.train[k]["seed"], order[k]))
        for key in todo_eval:
            p = self.plan.evals[key]
            (self.queue_eval if self._train_done(p["algo"], p["seed"]) else self.blocked).append(key)

    def _train_done(self, algo: str, seed: int) -> bool:
        return algo == USER_MODEL or f"train/{algo}/{seed}" in self.store

    def _model_source(self, algo: str, seed: int, rel: str) -> tuple[str, Any]:
        """Absolute model path + cache key, and the handle for remote backends."""
        if algo == USER_MODEL:
            path = Path(rel)
            key = self.plan_fp.get("model_sha256", str(path))
        else:
            path = self.out / rel
            key = self.store.rows[f"train/{algo}/{seed}"].get("model_sha256", str(path))
        if self.engine.return_bytes and (algo, seed) not in self.handles:
            self.handles[(algo, seed)] = self.engine.put_model(path.read_bytes())
        return str(path), (key, self.handles.get((algo, seed)))

    def _submit_eval(self, key: str) -> None:
        payload = dict(self.plan.evals[key])
        path, (mkey, handle) = self._model_source(payload["algo"], payload["seed"], payload["model_relpath"])
        payload.update(model_path=path, model_key=mkey)
        self.engine.submit(key, payload, handle)

    def _submit_train(self, key: str) -> None:
        if self.import_runs:
            row = _import(self.plan, self.out, key, read_runs(self.import_runs), self.console)
            if row is not None:
                self._store_training(key, row)
                return
        payload = dict(self.plan.train[key])
        payload.update(
            model_path=str(self.out / payload["model_relpath"]), return_bytes=self.engine.return_bytes
        )
        self.engine.submit(key, payload)

    def _fill(self) -> None:
        """Submit cells up to the backend's capacity, ready evaluations first."""
        # A finished model is evaluated at once, so an interrupted sweep keeps complete cells.
        while (self.queue_eval or self.queue_train) and (
            self.capacity is None or self.engine.pending() < self.capacity
        ):
            if self.queue_eval:
                self._submit_eval(self.queue_eval.pop(0))
            else:
                self._submit_train(self.queue_train.pop(0))

    def _collect(self, max_cells: int | None) -> bool:
        """Store the rows of the cells the backend reports finished.

        :param max_cells: stop after this many finished cells in this call (``None``: no limit)
        :return: whether ``max_cells`` was reached (the rest of this batch is not stored)
        """
        from rich.markup import escape

        for key, row, error in self.engine.wait():
            if error is not None or row is None:
                self.failed.append((key, f"{type(error).__name__}: {error}"))
                self.console.print(
                    f"[red]{escape(f'cell {key} failed: {type(error).__name__}: {error}')}[/red]"
                )
                continue
            if row["kind"] == "train":
                self._store_training(key, row)
            else:
                self.store.append(row)
                self.bar.advance(self.bar_eval)
            self.n_ran += 1
            if max_cells is not None and self.n_ran >= max_cells:
                self.interrupted = True
                return True
        return False

    def _store_training(self, key: str, row: dict[str, Any]) -> None:
        """Save a finished training cell's model and row, and release the evaluations that waited for it."""
        data = row.pop("model_bytes", None)
        if data is not None:
            atomic_write_bytes(self.out / row["model"], data)
            self.handles[(row["algo"], row["seed"])] = self.engine.put_model(data)
        self.store.append(row)
        self.bar.advance(self.bar_train)
        self.console.print(_train_line(key, row))
        ready = [
            k
            for k in self.blocked
            if self.plan.evals[k]["algo"] == row["algo"] and self.plan.evals[k]["seed"] == row["seed"]
        ]
        self.blocked = [k for k in self.blocked if k not in ready]
        self.queue_eval.extend(ready)


def _sweep_result(
    plan: SweepPlan,
    store: CellStore,
    out: Path,
    n_ran: int,
    failed: list[tuple[str, str]],
    interrupted: bool,
    start: float,
) -> SweepResult:
    """Write the report of the finished cells and say what the run did.

    :param plan: the sweep plan
    :param store: the finished cells
    :param out: results folder
    :param n_ran: cells run in this call
    :param failed: ``(cell key, error message)`` of the cells that failed
    :param interrupted: whether the run stopped early
    :param start: :func:`time.perf_counter` at the start of :func:`run_sweep`
    :return: the result
    """
    report = plan_report(plan, store)
    files = write_report(report, out)
    n_done = sum(1 for k in (*plan.train, *plan.evals) if k in store)
    return SweepResult(
        out=out,
        summary=report.summary,
        auc=report.auc,
        labels=plan.labels,
        params=plan.params,
        n_cells=len(plan.train) + len(plan.evals),
        n_done=n_done,
        n_ran=n_ran,
        failed=failed,
        interrupted=interrupted,
        wall_s=time.perf_counter() - start,
        report=report,
        files=[Path(f).name for f in files] + ["cells.jsonl"],
    )
