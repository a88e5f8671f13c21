"""Run the regime study: every missing cell on a process pool, resuming ``cells.jsonl``, then the report."""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import json
import multiprocessing as mp
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from sb3_uduc.experiments.cartpole_regime.cells import (
    init_worker,
    plan_cells,
    read_cells,
    run_cell,
    run_order,
)
from sb3_uduc.experiments.cartpole_regime.config import RegimeStudyConfig

__all__ = ["run_regime_study"]


@contextlib.contextmanager
def _executor(workers: int) -> Iterator[Any]:
    """A spawn process pool of ``workers`` single-thread workers, or ``None`` (run in this process) for 1."""
    if workers == 1:
        yield None
        return
    ctx = mp.get_context("spawn")
    with cf.ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=init_worker) as pool:
        yield pool


def run_regime_study(cfg: RegimeStudyConfig, out: Path, console: Any = None) -> dict[str, dict[str, Any]]:
    """Run every missing cell (resuming ``out/cells.jsonl``), then write the report.

    :param cfg: the study configuration
    :param out: the results folder
    :param console: a :class:`rich.console.Console` (default: a new one)
    :return: every row by key
    :raises ValueError: when ``out`` holds a study with other settings
    """
    from rich.console import Console
    from rich.markup import escape
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from sb3_uduc.experiments.cartpole_regime.report import write_report

    cfg.validate()
    console = console or Console()
    out.mkdir(parents=True, exist_ok=True)
    meta = out / "regime.json"
    if meta.is_file() and json.loads(meta.read_text()) != cfg.to_dict():
        raise ValueError(f"{out} holds a regime study with other settings; use a new --out folder")
    meta.write_text(json.dumps(cfg.to_dict(), indent=2, sort_keys=True) + "\n")
    cells_path = out / "cells.jsonl"
    rows = read_cells(cells_path, repair=True)
    train, evals = plan_cells(cfg)
    todo = [k for k in run_order(cfg, train, evals) if k not in rows]
    start = time.perf_counter()
    with (
        Progress(
            TextColumn("{task.description}"),
            BarColumn(),
            MofNCompleteColumn(),
            TimeElapsedColumn(),
            console=console,
        ) as bar,
        cells_path.open("a") as fh,
    ):
        task = bar.add_task(
            "cart-pole regime cells",
            total=len(train) + len(evals),
            completed=len(train) + len(evals) - len(todo),
        )

        def ready(key: str) -> bool:
            return key in train or evals[key]["train"] is None or evals[key]["train"] in rows

        def params_of(key: str) -> list[list[float]] | None:
            tkey = evals[key]["train"]
            return None if tkey is None else rows[tkey]["params"]

        def record(row: dict[str, Any]) -> None:
            rows[row["key"]] = row
            fh.write(json.dumps(row) + "\n")
            fh.flush()
            bar.advance(task)

        with _executor(cfg.workers) as pool:
            pending: dict[Any, str] = {}
            while todo or pending:
                # The first ready cell in run_order (a regime's training, then its evaluations); at most
                # `workers` cells in flight.
                while todo and len(pending) < cfg.workers:
                    nxt = next((k for k in todo if ready(k)), None)
                    if nxt is None:
                        break
                    todo.remove(nxt)
                    cell = train[nxt] if nxt in train else evals[nxt]
                    args: tuple[Any, ...] = (nxt, cell, None if nxt in train else params_of(nxt))
                    if pool is None:
                        record(run_cell(*args))
                    else:
                        pending[pool.submit(run_cell, *args)] = nxt
                if not pending:  # everything ran (in this process, or nothing is left to submit)
                    break
                done, _ = cf.wait(list(pending), return_when=cf.FIRST_COMPLETED)
                for fut in done:
                    pending.pop(fut)
                    record(fut.result())
    console.print(
        f"cells done in {time.perf_counter() - start:.0f} s; {len(rows)} rows in {escape(str(cells_path))}"
    )
    write_report(out, console)
    return rows
