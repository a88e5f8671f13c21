"""The cells of the regime study: the plan, running one cell, and the ``cells.jsonl`` store."""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from sb3_uduc.experiments.cartpole.config import AXES, ModelSpec
from sb3_uduc.experiments.cartpole.evaluation import axis_grid, evaluate_model
from sb3_uduc.experiments.cartpole.report import member_spread
from sb3_uduc.experiments.cartpole.training import build_ensemble, train_model
from sb3_uduc.experiments.cartpole_regime.config import RegimeStudyConfig, regime_key

__all__ = ["init_worker", "plan_cells", "read_cells", "run_cell", "run_order"]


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
                    for value in axis_grid(axis, points):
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


def run_order(
    cfg: RegimeStudyConfig, train: dict[str, dict[str, Any]], evals: dict[str, dict[str, Any]]
) -> list[str]:
    """The order the runner takes cells in, so that a partial run holds whole comparisons.

    Regime by regime, the ablation regime's main comparison first (σ = 0.1, 200 epochs by default: where the
    members spread, the study's headline), then the other regimes in the config's order, the ablations
    last; within a regime, method by method and seed by seed, each training cell just before its
    evaluations. The untrained methods of a σ come with the first regime of that σ.

    :param cfg: the study configuration
    :param train: the training cells of :func:`plan_cells`
    :param evals: the evaluation cells of :func:`plan_cells`
    :return: every key of ``train`` and ``evals`` once
    """
    groups = [regime_key(s, e) for s in cfg.sigmas for e in cfg.epochs]
    if cfg.ablation_regime is not None and regime_key(*cfg.ablation_regime) in groups:
        groups.insert(0, groups.pop(groups.index(regime_key(*cfg.ablation_regime))))
    main_keys = {ModelSpec(m, cfg.base.ensemble_size, cfg.base.uduc_tau, True).key for m in cfg.methods}

    def rank(key: str) -> tuple[int, int]:
        cell = evals.get(key) or train[key]
        spec = cell["spec"]
        if spec.key not in main_keys:
            return len(groups), 0  # the ablations
        method = cfg.methods.index(spec.method)
        if spec.trained:
            return (groups.index(cell["regime"]), method) if cell["regime"] in groups else (len(groups), 0)
        sigma = cell["cfg"].model_noise_std  # untrained: with the first regime of its σ in this order
        return min(i for i, g in enumerate(groups) if g.startswith(regime_key(sigma, None) + "-")), method

    order: list[str] = []
    seen: set[str] = set()
    for key in evals:
        tkey = evals[key]["train"]
        if tkey is not None and tkey not in seen:
            seen.add(tkey)
            order.append(tkey)
        order.append(key)
    order += [k for k in train if k not in seen]
    return sorted(order, key=rank)  # stable: plan order (seed by seed, training first) within a method


def init_worker() -> None:
    """Worker process set-up: one torch thread."""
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
        row.update(
            kind="train", params=p.tolist(), spread=member_spread(p), train_returns=res["train_returns"]
        )
    else:
        arr = build_ensemble(spec, cfg, seed).numpy_params() if params is None else np.asarray(params)
        rewards = evaluate_model(arr, cell["axis"], cell["value"], cfg, seed, cell["episodes"])
        row.update(kind="eval", axis=cell["axis"], value=cell["value"], rewards=rewards)
    row["seconds"] = time.perf_counter() - start
    return row


def read_cells(path: Path, repair: bool = False) -> dict[str, dict[str, Any]]:
    """The rows of a ``cells.jsonl`` by key (a torn last line, from a killed run, is dropped).

    :param path: the file
    :param repair: also cut a torn last line off the file, so that rows appended next start on a line of their own
    :return: key -> row
    """
    rows: dict[str, dict[str, Any]] = {}
    if not path.is_file():
        return rows
    text = path.read_text()
    for line in text.splitlines():
        try:
            row = json.loads(line)
        except json.JSONDecodeError:
            continue
        rows[row["key"]] = row
    if repair and text and not text.endswith("\n"):
        path.write_text(text[: text.rfind("\n") + 1])
    return rows
