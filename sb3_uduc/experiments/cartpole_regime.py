"""The cart-pole regime study: where UDUC's members spread, do they buy Robust-AUC? (paper Fig. 6 and 7).

The spread study (:mod:`sb3_uduc.experiments.cartpole_spread`) found UDUC's members far apart from NLL's only
when the members' noise std σ is large (0.1) and the model trains long (200 epochs per update). This study
runs the *evaluation* there: every method of :data:`~sb3_uduc.experiments.cartpole.METHODS` is trained with
Algorithm 2 and tested on the pole-mass and pole-length grids for every σ × epochs regime, over several
seeds, and the Fig. 7 ablations (1/τ, B, self-regularization) run in one chosen regime::

    python -m sb3_uduc.experiments.cartpole_regime --out results/cartpole_regime       # a few hours on 2 cores
    python -m sb3_uduc.experiments.cartpole_regime --quick --out /tmp/regime            # smoke test, ~1 min
    python -m sb3_uduc.experiments.cartpole_regime --report-only --out docs/results/cartpole_regime

σ is the members' std (their Gaussian likelihood, the UDUC negatives and the planner's particles: the
``model_noise_std`` of :class:`~sb3_uduc.experiments.cartpole.StudyConfig`). The task's own process noise
stays at its default 0.01 in every regime: at 0.03 the nominal pole already falls in 2 of 3 episodes with any
model and at 0.1 every controller falls within 7 steps (RESULTS.md, cart-pole), so a Robust-AUC there would
measure nothing. ``single`` and ``uniform`` are not trained; they depend on σ (through the planner) but not on
the epochs, so they are evaluated once per σ.

Every finished training or evaluation cell is appended to ``cells.jsonl`` at once (a finished model is
evaluated before the next model trains), so a killed run resumes where it stopped; the tables and figures
(:mod:`sb3_uduc.experiments.cartpole_regime_report`) are recomputed from that file alone.
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import contextlib
import json
import multiprocessing as mp
import os
import sys
import time
from collections.abc import Iterator, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch

from sb3_uduc.experiments.cartpole.config import AXES, METHODS, ModelSpec, StudyConfig
from sb3_uduc.experiments.cartpole.evaluation import evaluate_model, tested_values
from sb3_uduc.experiments.cartpole.training import build_ensemble, train_model

__all__ = ["RegimeStudyConfig", "main", "plan_cells", "regime_key", "run_regime_study"]


def regime_key(model_noise_std: float, epochs: int | None) -> str:
    """The name of a regime in the cells and tables, e.g. ``"sigma0.1-epochs200"`` (``"sigma0.1"`` untrained).

    :param model_noise_std: the members' std σ
    :param epochs: passes over the data per model update; ``None`` for the untrained methods
    :return: the key
    """
    return f"sigma{model_noise_std:g}" + ("" if epochs is None else f"-epochs{epochs}")


@dataclass(frozen=True)
class RegimeStudyConfig:
    """The grid of the regime study (the CLI flags map onto these fields).

    :param sigmas: the members' std σ of each regime
    :param epochs: passes over the data per model update of each regime
    :param methods: compared methods
    :param seeds: training seeds (the same seeds evaluate every method: common random numbers, paired)
    :param grid_points: tested values per parameter in the main comparison (Table 1's linspace)
    :param eval_episodes: evaluation episodes per seed and tested value
    :param ablation_regime: ``(σ, epochs)`` of the ablations; ``None`` skips them
    :param ablation_seeds: seeds of every ablation configuration
    :param ablation_grid_points: tested values per parameter in the ablations
    :param ablation_inv_taus: the ``1/tau`` values
    :param ablation_sizes: the ensemble sizes B
    :param base: every other setting (Table 6, B = 9, τ = 1, the task's noise 0.01)
    :param workers: worker processes (1 = run in this process)
    """

    sigmas: tuple[float, ...] = (0.01, 0.03, 0.1)
    epochs: tuple[int, ...] = (50, 200)
    methods: tuple[str, ...] = METHODS
    seeds: tuple[int, ...] = (0, 1, 2)
    grid_points: int = 20
    eval_episodes: int = 1
    ablation_regime: tuple[float, int] | None = (0.1, 200)
    ablation_seeds: tuple[int, ...] = (0, 1, 2)
    ablation_grid_points: int = 10
    ablation_inv_taus: tuple[float, ...] = (0.25, 0.5, 1.0, 2.0, 4.0)
    ablation_sizes: tuple[int, ...] = (1, 3, 5, 9, 15)
    base: StudyConfig = field(default_factory=StudyConfig)
    workers: int = 2

    @classmethod
    def quick(cls) -> RegimeStudyConfig:
        """A smoke test (about a minute): the quick :class:`StudyConfig`, 2 regimes, 2 seeds, 3-point grids.

        :return: the config
        """
        return cls(
            sigmas=(0.01, 0.1),
            epochs=(5,),
            seeds=(0, 1),
            grid_points=3,
            ablation_regime=(0.1, 5),
            ablation_seeds=(0, 1),
            ablation_grid_points=2,
            ablation_inv_taus=(0.5, 1.0),
            ablation_sizes=(3, 9),
            base=StudyConfig.quick(),
            workers=1,
        )

    def validate(self) -> None:
        """Raise one clear ``ValueError`` for an invalid configuration."""
        if not self.sigmas or any(not (np.isfinite(s) and s > 0) for s in self.sigmas):
            raise ValueError(f"sigmas must be finite and > 0, got {self.sigmas}")
        if not self.epochs or any(e < 1 for e in self.epochs):
            raise ValueError(f"epochs must be >= 1, got {self.epochs}")
        if len(self.seeds) < 1 or (self.ablation_regime is not None and len(self.ablation_seeds) < 1):
            raise ValueError("need at least one seed for the comparison and for the ablations")
        if self.grid_points < 2 or self.ablation_grid_points < 2:
            raise ValueError("grid_points and ablation_grid_points must be >= 2 (Robust-AUC needs a range)")
        self.main_config(self.sigmas[0], self.epochs[0]).validate()

    def main_config(self, sigma: float, epochs: int) -> StudyConfig:
        """The :class:`StudyConfig` of one regime.

        :param sigma: the members' std
        :param epochs: passes over the data per model update
        :return: the config
        """
        return replace(
            self.base,
            model_noise_std=float(sigma),
            epochs=int(epochs),
            methods=self.methods,
            seeds=self.seeds,
            eval_episodes=self.eval_episodes,
            workers=1,
        )

    def ablation_specs(self) -> dict[str, list[tuple[float, ModelSpec]]]:
        """The Fig. 7 ablations: UDUC with one setting changed from the base (B, τ, self-regularization).

        :return: ablation name -> ``[(x, spec)]``
        """
        base = ModelSpec("uduc", self.base.ensemble_size, self.base.uduc_tau, True)
        return {
            "inv_tau": [(float(x), replace(base, tau=1.0 / x)) for x in self.ablation_inv_taus],
            "ensemble_size": [(float(b), replace(base, ensemble_size=int(b))) for b in self.ablation_sizes],
            "self_regularization": [(1.0, base), (0.0, replace(base, self_regularization=False))],
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> RegimeStudyConfig:
        """The configuration :meth:`to_dict` wrote (e.g. a results folder's ``regime.json``).

        :param data: the settings
        :return: the config
        """

        def tuples(d: dict[str, Any]) -> dict[str, Any]:
            return {k: tuple(v) if isinstance(v, list) else v for k, v in d.items()}

        values = tuples(data)
        values["base"] = StudyConfig(**tuples(data["base"]))
        return cls(**values)

    def to_dict(self) -> dict[str, Any]:
        """JSON-able settings (``workers`` left out: it does not change a number).

        :return: the settings
        """
        out = asdict(self)
        out.pop("workers")
        out["base"].pop("workers", None)
        return json.loads(json.dumps(out))


# ------------------------------------------------------------------------------------------------ the plan
def plan_cells(cfg: RegimeStudyConfig) -> tuple[dict[str, dict[str, Any]], dict[str, dict[str, Any]]]:
    """Every training and evaluation cell of the study, keyed by a stable name.

    A training cell: ``{"regime", "spec", "seed", "cfg"}``; an evaluation cell also has ``"train"`` (the
    key of its training cell, ``None`` for an untrained method), ``"axis"``, ``"value"``, ``"episodes"``.

    :param cfg: the study configuration
    :return: ``(train cells, eval cells)``
    """
    train: dict[str, dict[str, Any]] = {}
    evals: dict[str, dict[str, Any]] = {}
    main = [ModelSpec(m, cfg.base.ensemble_size, cfg.base.uduc_tau, True) for m in cfg.methods]
    groups: list[tuple[float, int, list[ModelSpec], tuple[int, ...], int]] = [
        (s, e, main, cfg.seeds, cfg.grid_points) for s in cfg.sigmas for e in cfg.epochs
    ]
    if cfg.ablation_regime is not None:
        s, e = cfg.ablation_regime
        specs = list({spec: None for entries in cfg.ablation_specs().values() for _, spec in entries})
        groups.append((float(s), int(e), specs, cfg.ablation_seeds, cfg.ablation_grid_points))
    for sigma, epochs, specs, seeds, points in groups:
        run_cfg = cfg.main_config(sigma, epochs)
        for spec in specs:
            regime = regime_key(sigma, epochs if spec.trained else None)
            for seed in seeds:
                tkey = f"train/{regime}/{spec.key}/{seed}" if spec.trained else None
                if tkey is not None:
                    train[tkey] = {"regime": regime, "spec": spec, "seed": seed, "cfg": run_cfg}
                for axis in AXES:
                    for value in tested_values(axis, points):
                        key = f"eval/{regime}/{spec.key}/{seed}/{axis}/{float(value):.6g}"
                        evals[key] = {
                            "regime": regime,
                            "spec": spec,
                            "seed": seed,
                            "cfg": run_cfg,
                            "train": tkey,
                            "axis": axis,
                            "value": float(value),
                            "episodes": cfg.eval_episodes,
                        }
    return train, evals


def _spread(params: np.ndarray) -> dict[str, float]:
    return {
        "mass_min": float(params[:, 0].min()),
        "mass_max": float(params[:, 0].max()),
        "length_min": float(params[:, 1].min()),
        "length_max": float(params[:, 1].max()),
        "log_mass_std": float(np.log(params[:, 0]).std()),
        "log_length_std": float(np.log(params[:, 1]).std()),
    }


def _init_worker() -> None:
    torch.set_num_threads(1)


def run_cell(key: str, cell: dict[str, Any], params: list[list[float]] | None) -> dict[str, Any]:
    """Run one cell (in a worker process) and return its ``cells.jsonl`` row.

    :param key: the cell's key
    :param cell: the cell from :func:`plan_cells`
    :param params: evaluation cells of a trained method: the members' ``(m, l)`` from the training row
    :return: the row
    """
    start = time.perf_counter()
    spec, cfg, seed = cell["spec"], cell["cfg"], cell["seed"]
    row: dict[str, Any] = {"key": key, "regime": cell["regime"], "model": spec.key, "method": spec.method}
    row["seed"] = seed
    if key.startswith("train/"):
        res = train_model(spec, cfg, seed)
        p = np.asarray(res["params"], dtype=np.float64)
        row.update(kind="train", params=p.tolist(), spread=_spread(p), train_returns=res["train_returns"])
    else:
        arr = build_ensemble(spec, cfg, seed).numpy_params() if params is None else np.asarray(params)
        rewards = evaluate_model(arr, cell["axis"], cell["value"], cfg, seed, cell["episodes"])
        row.update(kind="eval", axis=cell["axis"], value=cell["value"], rewards=rewards)
    row["seconds"] = time.perf_counter() - start
    return row


def read_cells(path: Path) -> dict[str, dict[str, Any]]:
    """The rows of a ``cells.jsonl`` by key (a torn last line, from a killed run, is dropped).

    :param path: the file
    :return: key -> row
    """
    rows: dict[str, dict[str, Any]] = {}
    if not path.is_file():
        return rows
    for line in path.read_text().splitlines():
        try:
            row = json.loads(line)
        except json.JSONDecodeError:
            continue
        rows[row["key"]] = row
    return rows


@contextlib.contextmanager
def _executor(workers: int) -> Iterator[Any]:
    """A spawn process pool of ``workers`` single-thread workers, or ``None`` (run in this process) for 1."""
    if workers == 1:
        yield None
        return
    ctx = mp.get_context("spawn")
    with cf.ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_init_worker) as pool:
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

    from sb3_uduc.experiments.cartpole_regime_report import write_report

    cfg.validate()
    console = console or Console()
    out.mkdir(parents=True, exist_ok=True)
    meta = out / "regime.json"
    if meta.is_file() and json.loads(meta.read_text()) != cfg.to_dict():
        raise ValueError(f"{out} holds a regime study with other settings; use a new --out folder")
    meta.write_text(json.dumps(cfg.to_dict(), indent=2, sort_keys=True) + "\n")
    cells_path = out / "cells.jsonl"
    rows = read_cells(cells_path)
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


# ------------------------------------------------------------------------------------------------ command line
def _parser() -> argparse.ArgumentParser:
    d, q = RegimeStudyConfig(), RegimeStudyConfig.quick()
    p = argparse.ArgumentParser(
        prog="python -m sb3_uduc.experiments.cartpole_regime",
        description=(__doc__ or "").split("\n\n")[0]
        + " Resumable: rerun with the same --out to continue a killed run.",
    )
    p.add_argument("--out", type=Path, default=Path("results/cartpole_regime"), help="results folder")
    p.add_argument("--quick", action="store_true", help="smoke test (about a minute; numbers mean nothing)")
    p.add_argument("--report-only", action="store_true", help="recompute the tables and figures of --out")
    p.add_argument("--sigmas", type=float, nargs="+", help=f"members' std σ (default: {d.sigmas})")
    p.add_argument("--epochs", type=int, nargs="+", help=f"epochs per model update (default: {d.epochs})")
    p.add_argument("--seeds", type=int, nargs="+", help=f"training seeds (default: {d.seeds})")
    p.add_argument("--grid-points", type=int, help=f"tested values per parameter (default: {d.grid_points})")
    p.add_argument(
        "--ablation-regime",
        nargs=2,
        metavar=("SIGMA", "EPOCHS"),
        help=f"the regime of the ablations (default: {d.ablation_regime}; 'none none' skips them)",
    )
    p.add_argument("--ablation-seeds", type=int, nargs="+", help=f"(default: {d.ablation_seeds})")
    p.add_argument(
        "--workers", type=int, help=f"worker processes (default: {d.workers}; --quick: {q.workers})"
    )
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Command line entry point.

    :param argv: arguments without the program name
    :return: exit code
    """
    args = _parser().parse_args(list(sys.argv[1:] if argv is None else argv))
    if args.report_only:
        from sb3_uduc.experiments.cartpole_regime_report import write_report

        write_report(args.out)
        return 0
    cfg = RegimeStudyConfig.quick() if args.quick else RegimeStudyConfig()
    overrides: dict[str, Any] = {}
    for name in ("sigmas", "epochs", "seeds", "ablation_seeds"):
        if getattr(args, name) is not None:
            overrides[name] = tuple(getattr(args, name))
    for name in ("grid_points", "workers"):
        if getattr(args, name) is not None:
            overrides[name] = getattr(args, name)
    if args.ablation_regime is not None:
        s, e = args.ablation_regime
        overrides["ablation_regime"] = None if s.lower() == "none" else (float(s), int(e))
    cfg = replace(cfg, **overrides)
    try:
        cfg.validate()
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    run_regime_study(cfg, args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
