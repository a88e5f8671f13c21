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

from sb3_uduc.experiments.cartpole_regime.cells import init_worker, plan_cells, read_cells, run_cell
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
    todo_train = [k for k in train if k not in rows]
    todo_eval = [k for k in evals if k not in rows]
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
            completed=len(train) + len(evals) - len(todo_train) - len(todo_eval),
        )

        def ready(key: str) -> bool:
            return evals[key]["train"] is None or evals[key]["train"] in rows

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
            while todo_train or todo_eval or pending:
                # A ready evaluation before the next training cell; at most `workers` cells in flight.
                while (todo_eval or todo_train) and len(pending) < cfg.workers:
                    nxt = next((k for k in todo_eval if ready(k)), None)
                    if nxt is not None:
                        todo_eval.remove(nxt)
                        args: tuple[Any, ...] = (nxt, evals[nxt], params_of(nxt))
                    elif todo_train:
                        nxt = todo_train.pop(0)
                        args = (nxt, train[nxt], None)
                    else:
                        break
                    if pool is None:
                        record(run_cell(*args))
                    else:
                        pending[pool.submit(run_cell, *args)] = nxt
                if not pending:
                    if pool is None and (todo_eval or todo_train):
                        continue
                    break
                done, _ = cf.wait(list(pending), return_when=cf.FIRST_COMPLETED)
                for fut in done:
                    pending.pop(fut)
                    record(fut.result())
    console.print(f"cells done in {time.perf_counter() - start:.0f} s; {len(rows)} rows in {cells_path}")
    write_report(out, console)
    return rows
