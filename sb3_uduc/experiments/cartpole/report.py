"""The cart-pole study's report: the CSVs, the summary (Robust-AUC per method, learned parameters) and its table."""

from __future__ import annotations

import csv
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np

from sb3_uduc.experiments.cartpole.config import AXES, TEST_RANGES, ModelSpec, StudyConfig
from sb3_uduc.experiments.cartpole.evaluation import auc_stats, mismatch_map
from sb3_uduc.experiments.cartpole.figures import plot_figures

__all__ = ["collect_rewards", "print_summary", "write_outputs"]


def _write_csv(path: Path, rows: Iterable[dict[str, Any]]) -> None:
    rows = list(rows)
    if not rows:
        return
    fields: list[str] = []
    for row in rows:
        fields.extend(k for k in row if k not in fields)
    with path.open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=fields)
        writer.writeheader()
        for row in rows:
            writer.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in row.items()})


def collect_rewards(
    results: list[tuple[Any, Any]],
) -> dict[tuple[ModelSpec, str], dict[float, dict[int, list[float]]]]:
    """Evaluation job results as a table: (spec, axis) -> value -> seed -> episode rewards.

    :param results: ``(job, rewards)`` pairs of the evaluation jobs
    :return: the nested table
    """
    table: dict[tuple[ModelSpec, str], dict[float, dict[int, list[float]]]] = {}
    for job, rewards in results:
        _, spec, _, seed, _, axis, value, _ = job
        table.setdefault((spec, axis), {}).setdefault(float(value), {})[seed] = rewards
    return table


def member_spread(params: np.ndarray) -> dict[str, float]:
    """How far the members of one ensemble lie apart: min/max of each parameter and the std of its log.

    :param params: ``[B, 2]`` members' ``(pole_mass, pole_length)``
    :return: ``mass_min``, ``mass_max``, ``length_min``, ``length_max``, ``log_mass_std``, ``log_length_std``
    """
    return {
        "mass_min": float(params[:, 0].min()),
        "mass_max": float(params[:, 0].max()),
        "length_min": float(params[:, 1].min()),
        "length_max": float(params[:, 1].max()),
        "log_mass_std": float(np.log(params[:, 0]).std()),
        "log_length_std": float(np.log(params[:, 1]).std()),
    }


def write_outputs(
    cfg: StudyConfig,
    out: Path,
    main_specs: list[ModelSpec],
    abl: dict[str, list[tuple[float, ModelSpec]]],
    models: dict[tuple[ModelSpec, int], np.ndarray],
    train_results: list[dict[str, Any]],
    eval_results: list[tuple[Any, Any]],
    abl_results: list[tuple[Any, Any]],
) -> dict[str, Any]:
    """Write every CSV and figure of the study into ``out`` and summarize the results.

    :param cfg: study configuration
    :param out: output folder (exists)
    :param main_specs: the main comparison's models (one per method)
    :param abl: ablation name -> ``(setting, spec)`` pairs
    :param models: ``(spec, seed)`` -> ``[B, 2]`` members' ``(pole_mass, pole_length)``
    :param train_results: :func:`~sb3_uduc.experiments.cartpole.training.train_model` results
    :param eval_results: ``(job, rewards)`` of the main comparison's evaluation jobs
    :param abl_results: ``(job, rewards)`` of the ablations' evaluation jobs
    :return: the summary: ``learned_params`` and ``robust_auc`` per method, ``ablations`` per ablation
    """
    learned_params = _write_learned_params(cfg, out, main_specs, models)
    _write_training(out, train_results)
    m_grid, l_grid, mismatch = _write_mismatch(cfg, out)
    table = collect_rewards(eval_results)
    _write_testing_curves(out, table)
    summary: dict[str, Any] = {
        "learned_params": learned_params,
        "robust_auc": _write_robust_auc(cfg, out, main_specs, table),
        "ablations": _write_ablations(cfg, out, abl, abl_results),
    }
    plot_figures(cfg, out, main_specs, models, m_grid, l_grid, mismatch, table, summary)
    return summary


def _write_learned_params(
    cfg: StudyConfig,
    out: Path,
    main_specs: list[ModelSpec],
    models: dict[tuple[ModelSpec, int], np.ndarray],
) -> dict[str, dict[str, float]]:
    """``learned_params.csv`` (every member of every model) and the members' spread per method.

    :param cfg: study configuration
    :param out: output folder
    :param main_specs: the main comparison's models
    :param models: ``(spec, seed)`` -> ``[B, 2]`` members' ``(pole_mass, pole_length)``
    :return: method -> :func:`member_spread` averaged over seeds, plus ``mass_max_over_seeds``
    """
    rows = []
    for (spec, seed), params in sorted(models.items(), key=lambda kv: (kv[0][0].key, kv[0][1])):
        for b, (mass, length) in enumerate(params):
            rows.append(
                {
                    "model": spec.key,
                    "method": spec.method,
                    "seed": seed,
                    "member": b,
                    "pole_mass": mass,
                    "pole_length": length,
                }
            )
    _write_csv(out / "learned_params.csv", rows)
    learned: dict[str, dict[str, float]] = {}
    for spec in main_specs:
        stats = [member_spread(models[(spec, s)]) for s in cfg.seeds]
        learned[spec.method] = {k: float(np.mean([st[k] for st in stats])) for k in stats[0]} | {
            "mass_max_over_seeds": max(st["mass_max"] for st in stats)
        }
    return learned


def _write_training(out: Path, train_results: list[dict[str, Any]]) -> None:
    """``training_log.csv`` (every model update) and ``training_returns.csv`` (every training episode).

    :param out: output folder
    :param train_results: :func:`~sb3_uduc.experiments.cartpole.training.train_model` results
    """
    _write_csv(out / "training_log.csv", (row for res in train_results for row in res["log"]))
    _write_csv(
        out / "training_returns.csv",
        (
            {
                "model": r["spec"].key,
                "seed": r["seed"],
                "episode": i,
                "return": ret,
                "train_seconds": r["seconds"],
            }
            for r in train_results
            for i, ret in enumerate(r["train_returns"])
        ),
    )


def _write_mismatch(cfg: StudyConfig, out: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``mismatch.csv``: the model mismatch heat map over the test ranges of mass and length.

    :param cfg: study configuration (``heatmap_points``, ``heatmap_samples``)
    :param out: output folder
    :return: ``(mass grid, length grid, mismatch [mass, length])``
    """
    m_grid = np.geomspace(*TEST_RANGES["pole_mass"], cfg.heatmap_points)
    l_grid = np.geomspace(*TEST_RANGES["pole_length"], cfg.heatmap_points)
    mismatch = mismatch_map(m_grid, l_grid, cfg.heatmap_samples)
    _write_csv(
        out / "mismatch.csv",
        (
            {"pole_mass": mass, "pole_length": length, "mismatch": mismatch[i, j]}
            for i, mass in enumerate(m_grid)
            for j, length in enumerate(l_grid)
        ),
    )
    return m_grid, l_grid, mismatch


def _write_testing_curves(
    out: Path, table: dict[tuple[ModelSpec, str], dict[float, dict[int, list[float]]]]
) -> None:
    """``testing_curves.csv``: every test episode's return of the main comparison.

    :param out: output folder
    :param table: :func:`collect_rewards` of the main comparison's evaluation jobs
    """
    _write_csv(
        out / "testing_curves.csv",
        (
            {
                "model": spec.key,
                "method": spec.method,
                "axis": ax,
                "value": v,
                "seed": s,
                "episode": k,
                "return": r,
            }
            for (spec, ax), curves in table.items()
            for v, by_seed in sorted(curves.items())
            for s, rewards in sorted(by_seed.items())
            for k, r in enumerate(rewards)
        ),
    )


def _write_robust_auc(
    cfg: StudyConfig,
    out: Path,
    main_specs: list[ModelSpec],
    table: dict[tuple[ModelSpec, str], dict[float, dict[int, list[float]]]],
) -> dict[str, dict[str, Any]]:
    """``robust_auc.csv``: the Robust-AUC of every method on every axis.

    :param cfg: study configuration
    :param out: output folder
    :param main_specs: the main comparison's models
    :param table: :func:`collect_rewards` of the main comparison's evaluation jobs
    :return: method -> axis -> :func:`~sb3_uduc.experiments.cartpole.evaluation.auc_stats`
    """
    robust_auc: dict[str, dict[str, Any]] = {}
    auc_rows = []
    for spec in main_specs:
        robust_auc[spec.method] = {}
        for ax in AXES:
            st = auc_stats(table[(spec, ax)], cfg.seeds, float(cfg.episode_steps))
            robust_auc[spec.method][ax] = st
            auc_rows.append(
                {"method": spec.method, "axis": ax, **{k: v for k, v in st.items() if k != "per_seed"}}
            )
    _write_csv(out / "robust_auc.csv", auc_rows)
    return robust_auc


def _write_ablations(
    cfg: StudyConfig,
    out: Path,
    abl: dict[str, list[tuple[float, ModelSpec]]],
    abl_results: list[tuple[Any, Any]],
) -> dict[str, list[dict[str, Any]]]:
    """``ablations.csv``: each ablation setting's Robust-AUC per seed, and their means.

    :param cfg: study configuration
    :param out: output folder
    :param abl: ablation name -> ``(setting, spec)`` pairs
    :param abl_results: ``(job, rewards)`` of the ablations' evaluation jobs
    :return: ablation name -> one entry per setting (mean Robust-AUC over the ablation seeds)
    """
    abl_table = collect_rewards(abl_results)
    ablations: dict[str, list[dict[str, Any]]] = {}
    abl_rows = []
    for name, entries in abl.items():
        ablations[name] = []
        for x, spec in entries:
            per_seed = []
            for seed in cfg.ablation_seeds:
                aucs = [
                    auc_stats(
                        {v: {seed: r[seed]} for v, r in abl_table[(spec, ax)].items()},
                        [seed],
                        float(cfg.episode_steps),
                    )["robust_auc"]
                    for ax in AXES
                ]
                per_seed.append(aucs)
                abl_rows.append(
                    {
                        "ablation": name,
                        "setting": x,
                        "model": spec.key,
                        "seed": seed,
                        "auc_mass": aucs[0],
                        "auc_length": aucs[1],
                        "auc_mean": float(np.mean(aucs)),
                    }
                )
            arr = np.array(per_seed)
            ablations[name].append(
                {
                    "setting": x,
                    "model": spec.key,
                    "auc_mass": float(arr[:, 0].mean()),
                    "auc_length": float(arr[:, 1].mean()),
                    "auc_mean": float(arr.mean()),
                }
            )
    _write_csv(out / "ablations.csv", abl_rows)
    return ablations


def print_summary(console: Any, summary: dict[str, Any], out: Path) -> None:
    """Print the Robust-AUC and learned-parameter table of the main comparison.

    :param console: a :class:`rich.console.Console`
    :param summary: the study summary (:func:`write_outputs` plus ``wall_seconds``)
    :param out: the output folder (named in the last line)
    """
    from rich.markup import escape
    from rich.table import Table

    table = Table(title="Cart-pole study: Robust-AUC (mean curve) and learned parameters")
    for col in ("method", "AUC mass", "AUC length", "m range", "l range"):
        table.add_column(col)
    for method, aucs in summary["robust_auc"].items():
        lp = summary["learned_params"][method]
        table.add_row(
            method,
            f"{aucs['pole_mass']['robust_auc']:.3f}",
            f"{aucs['pole_length']['robust_auc']:.3f}",
            f"{lp['mass_min']:.3g}-{lp['mass_max']:.3g}",
            f"{lp['length_min']:.3g}-{lp['length_max']:.3g}",
        )
    console.print(table)
    console.print(f"wall time {summary['wall_seconds']:.0f} s; results in {escape(str(out))}")
