"""Tables and figures of the cart-pole regime study, recomputed from its ``cells.jsonl`` alone.

Files written into the results folder (:func:`write_report`):

* ``regime.csv`` -- per regime (σ, epochs) and method: Robust-AUC on pole mass and pole length (mean over the
  seeds of each seed's curve, std and min-max over seeds), and the learned members' spread (mean over seeds of
  the largest mass / 0.1, of the largest length / 1.0, and of the std of log m and log l);
* ``paired.csv`` -- per regime and axis: the paired per-seed differences ``uduc - ensemble``,
  ``uduc - single`` and ``uduc - uniform`` (the seeds share the evaluation episodes: common random numbers)
  with a 95 % percentile-bootstrap interval of their mean over seeds;
* ``ablations.csv`` -- UDUC's Robust-AUC per ablation setting (1/τ, B, self-regularization), mean and std
  over seeds, and the paired per-seed difference to the base UDUC (B = 9, τ = 1, self-regularization on: the
  same seeds and episodes) with its 95 % bootstrap interval;
* ``regime.md`` -- the three tables in markdown (what RESULTS.md quotes);
* ``regime.png`` and ``ablations.png`` -- Robust-AUC vs σ per method and epochs, and the ablations.

Robust-AUC is :func:`sb3_uduc.evaluation.robust_auc.robust_auc` of a seed's curve (mean over its episodes per
tested value) on Table 1's grid, with the episode length (100) as the maximum reward. A group with a missing
cell is reported over the seeds it has complete, and flagged ``partial``.
"""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path
from typing import Any

import numpy as np

from sb3_uduc.evaluation.paired import bootstrap_mean_ci
from sb3_uduc.experiments.cartpole.config import AXES, NOMINAL, ModelSpec
from sb3_uduc.experiments.cartpole.evaluation import axis_grid
from sb3_uduc.experiments.cartpole_regime.cells import read_cells
from sb3_uduc.experiments.cartpole_regime.config import RegimeStudyConfig, regime_key
from sb3_uduc.metrics import robust_auc

__all__ = ["compute_tables", "write_report"]

#: The methods UDUC is paired with.
PAIRED_BASELINES = ("ensemble", "single", "uniform")


def _seed_aucs(
    rows: dict[str, dict[str, Any]],
    regime: str,
    spec: ModelSpec,
    seeds: tuple[int, ...],
    points: int,
    top: float,
) -> dict[str, dict[int, float]]:
    """axis -> seed -> Robust-AUC of that seed's curve (seeds with a missing cell left out)."""
    out: dict[str, dict[int, float]] = {}
    for axis in AXES:
        values = axis_grid(axis, points)
        out[axis] = {}
        for seed in seeds:
            keys = [f"eval/{regime}/{spec.key}/{seed}/{axis}/{float(v):.6g}" for v in values]
            if all(k in rows for k in keys):
                curve = [float(np.mean(rows[k]["rewards"])) for k in keys]
                out[axis][seed] = robust_auc(values, curve, top)
    return out


def _stats(per_seed: dict[int, float], n_expected: int) -> dict[str, Any]:
    vals = np.array(list(per_seed.values()), dtype=np.float64)
    if vals.size == 0:
        return {"auc": float("nan"), "std": float("nan"), "min": float("nan"), "max": float("nan"), "n": 0}
    return {
        "auc": float(vals.mean()),
        "std": float(vals.std()),
        "min": float(vals.min()),
        "max": float(vals.max()),
        "n": int(vals.size),
        "partial": vals.size < n_expected,
    }


def _spread_of_seeds(
    rows: dict[str, dict[str, Any]], regime: str, spec: ModelSpec, seeds: tuple[int, ...]
) -> dict[str, float]:
    found = [rows[k]["spread"] for s in seeds if (k := f"train/{regime}/{spec.key}/{s}") in rows]
    if not found:
        return {}
    return {
        "max_mass_ratio": float(np.mean([f["mass_max"] for f in found]) / NOMINAL["pole_mass"]),
        "max_length_ratio": float(np.mean([f["length_max"] for f in found]) / NOMINAL["pole_length"]),
        "log_mass_std": float(np.mean([f["log_mass_std"] for f in found])),
        "log_length_std": float(np.mean([f["log_length_std"] for f in found])),
    }


def _paired(a: dict[int, float], b: dict[int, float]) -> dict[str, Any]:
    """The paired per-seed difference ``a - b`` over the seeds both have: mean, bootstrap interval, values.

    :param a: Robust-AUC per seed
    :param b: Robust-AUC per seed of the reference
    :return: ``mean_diff``, ``ci_lo``, ``ci_hi`` (NaN below 2 seeds), ``n_seeds``, ``per_seed`` (text)
    """
    diffs = [a[s] - b[s] for s in sorted(set(a) & set(b))]
    lo, hi = bootstrap_mean_ci(diffs) if len(diffs) >= 2 else (float("nan"), float("nan"))
    return {
        "mean_diff": float(np.mean(diffs)) if diffs else float("nan"),
        "ci_lo": lo,
        "ci_hi": hi,
        "n_seeds": len(diffs),
        "per_seed": " ".join(f"{d:+.3f}" for d in diffs),
    }


def compute_tables(
    cfg: RegimeStudyConfig, rows: dict[str, dict[str, Any]]
) -> dict[str, list[dict[str, Any]]]:
    """The ``regime``, ``paired`` and ``ablations`` tables (lists of flat rows).

    :param cfg: the study's configuration (its ``regime.json``)
    :param rows: the cells by key (:func:`~sb3_uduc.experiments.cartpole_regime.read_cells`)
    :return: table name -> rows
    """
    top = float(cfg.base.episode_steps)
    base = cfg.base
    regime_rows: list[dict[str, Any]] = []
    paired_rows: list[dict[str, Any]] = []
    for sigma in cfg.sigmas:
        for epochs in cfg.epochs:
            aucs: dict[str, dict[str, dict[int, float]]] = {}
            for method in cfg.methods:
                spec = ModelSpec(method, base.ensemble_size, base.uduc_tau, True)
                regime = regime_key(sigma, epochs if spec.trained else None)
                aucs[method] = _seed_aucs(rows, regime, spec, cfg.seeds, cfg.grid_points, top)
                row: dict[str, Any] = {"sigma": sigma, "epochs": epochs, "method": method}
                for axis in AXES:
                    st = _stats(aucs[method][axis], len(cfg.seeds))
                    row.update({f"{axis}_{k}": v for k, v in st.items()})
                row.update(_spread_of_seeds(rows, regime, spec, cfg.seeds) if spec.trained else {})
                regime_rows.append(row)
            if "uduc" not in aucs:
                continue
            for other in (m for m in PAIRED_BASELINES if m in aucs):
                for axis in AXES:
                    paired_rows.append(
                        {
                            "sigma": sigma,
                            "epochs": epochs,
                            "pair": f"uduc - {other}",
                            "axis": axis,
                            **_paired(aucs["uduc"][axis], aucs[other][axis]),
                        }
                    )
    ablation_rows: list[dict[str, Any]] = []
    if cfg.ablation_regime is not None:
        sigma, epochs = cfg.ablation_regime
        regime = regime_key(sigma, epochs)
        base_spec = ModelSpec("uduc", base.ensemble_size, base.uduc_tau, True)
        base_aucs = _seed_aucs(rows, regime, base_spec, cfg.ablation_seeds, cfg.ablation_grid_points, top)
        for name, entries in cfg.ablation_specs().items():
            for x, spec in entries:
                seed_aucs = _seed_aucs(rows, regime, spec, cfg.ablation_seeds, cfg.ablation_grid_points, top)
                row = {"ablation": name, "x": x, "model": spec.key}
                for axis in AXES:
                    st = _stats(seed_aucs[axis], len(cfg.ablation_seeds))
                    row.update({f"{axis}_{k}": v for k, v in st.items()})
                    # paired per seed against the base UDUC (common random numbers: the same episodes)
                    d = _paired(seed_aucs[axis], base_aucs[axis])
                    row.update(
                        {
                            f"{axis}_diff_vs_base": d["mean_diff"],
                            f"{axis}_diff_lo": d["ci_lo"],
                            f"{axis}_diff_hi": d["ci_hi"],
                            f"{axis}_diff_per_seed": d["per_seed"],
                        }
                    )
                row.update(_spread_of_seeds(rows, regime, spec, cfg.ablation_seeds))
                ablation_rows.append(row)
    return {"regime": regime_rows, "paired": paired_rows, "ablations": ablation_rows}


def _csv(rows: list[dict[str, Any]]) -> str:
    if not rows:
        return ""
    fields: list[str] = []
    for row in rows:
        fields.extend(k for k in row if k not in fields)
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=fields, lineterminator="\n")
    writer.writeheader()
    for row in rows:
        writer.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in row.items()})
    return buf.getvalue()


def _auc_cell(row: dict[str, Any], axis: str) -> str:
    if not row.get(f"{axis}_n"):
        return "-"
    text = f"{row[f'{axis}_auc']:.3f} ± {row[f'{axis}_std']:.3f}"
    return text + (" (partial)" if row.get(f"{axis}_partial") else "")


def _diff_cell(row: dict[str, Any], axis: str) -> str:
    mean = row.get(f"{axis}_diff_vs_base", float("nan"))
    if np.isnan(mean):
        return "-"
    lo, hi = row[f"{axis}_diff_lo"], row[f"{axis}_diff_hi"]
    ci = "" if np.isnan(lo) else f" [{lo:+.3f}, {hi:+.3f}]"
    return f"{mean:+.3f}{ci} ({row[f'{axis}_diff_per_seed']})"


def markdown(tables: dict[str, list[dict[str, Any]]]) -> str:
    """The tables as markdown (the text RESULTS.md quotes).

    :param tables: from :func:`compute_tables`
    :return: markdown
    """
    lines = [
        "| σ (members) | epochs | method | Robust-AUC mass | Robust-AUC length | max m / 0.1 | max l / 1.0 | "
        "std log m | std log l |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in tables["regime"]:
        spread = [
            f"{r[k]:.2f}" if k in r else "-"
            for k in ("max_mass_ratio", "max_length_ratio", "log_mass_std", "log_length_std")
        ]
        lines.append(
            f"| {r['sigma']:g} | {r['epochs']} | {r['method']} | {_auc_cell(r, 'pole_mass')} | "
            f"{_auc_cell(r, 'pole_length')} | " + " | ".join(spread) + " |"
        )
    lines += [
        "",
        "| σ | epochs | pair | axis | mean diff | 95 % CI | seeds (per seed) |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in tables["paired"]:
        ci = "-" if np.isnan(r["ci_lo"]) else f"[{r['ci_lo']:+.3f}, {r['ci_hi']:+.3f}]"
        mean = "-" if np.isnan(r["mean_diff"]) else f"{r['mean_diff']:+.3f}"
        lines.append(
            f"| {r['sigma']:g} | {r['epochs']} | {r['pair']} | {r['axis']} | {mean} | "
            f"{ci} | {r['n_seeds']} ({r['per_seed']}) |"
        )
    if tables["ablations"]:
        lines += [
            "",
            "| ablation | x | Robust-AUC mass | Robust-AUC length | mass − base UDUC [95 % CI] (per seed) | "
            "max m / 0.1 | std log m |",
            "|---|---|---|---|---|---|---|",
        ]
        for r in tables["ablations"]:
            spread = [f"{r[k]:.2f}" if k in r else "-" for k in ("max_mass_ratio", "log_mass_std")]
            lines.append(
                f"| {r['ablation']} | {r['x']:g} | {_auc_cell(r, 'pole_mass')} | "
                f"{_auc_cell(r, 'pole_length')} | {_diff_cell(r, 'pole_mass')} | " + " | ".join(spread) + " |"
            )
    return "\n".join(lines) + "\n"


def _plots(cfg: RegimeStudyConfig, tables: dict[str, list[dict[str, Any]]], out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(AXES), figsize=(5 * len(AXES), 3.6), squeeze=False)
    for ax, axis in zip(axes[0], AXES, strict=True):
        for method in cfg.methods:
            for j, epochs in enumerate(cfg.epochs):
                rs = [r for r in tables["regime"] if r["method"] == method and r["epochs"] == epochs]
                if not rs or (j > 0 and method in ("single", "uniform")):
                    continue  # untrained methods do not depend on the epochs: one line
                mean = [r[f"{axis}_auc"] for r in rs]
                std = [r[f"{axis}_std"] for r in rs]
                label = method if method in ("single", "uniform") else f"{method}, {epochs} epochs"
                ax.errorbar(
                    [r["sigma"] for r in rs],
                    mean,
                    yerr=std,
                    capsize=3,
                    marker="o",
                    linestyle="-" if j == 0 else "--",
                    label=label,
                )
        ax.set_xscale("log")
        ax.set_xlabel("members' noise std σ")
        ax.set_ylabel(f"Robust-AUC ({axis})")
        ax.grid(alpha=0.3)
    axes[0][0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out / "regime.png", dpi=120)
    plt.close(fig)
    if not tables["ablations"]:
        return
    names = list(dict.fromkeys(r["ablation"] for r in tables["ablations"]))
    fig, axes = plt.subplots(1, len(names), figsize=(4.2 * len(names), 3.4), squeeze=False)
    for ax, name in zip(axes[0], names, strict=True):
        rs = [r for r in tables["ablations"] if r["ablation"] == name]
        for axis in AXES:
            ax.errorbar(
                [r["x"] for r in rs],
                [r[f"{axis}_auc"] for r in rs],
                yerr=[r[f"{axis}_std"] for r in rs],
                capsize=3,
                marker="o",
                label=axis,
            )
        ax.set_xlabel(
            {"inv_tau": "1/τ", "ensemble_size": "B", "self_regularization": "self-reg. (1 = on)"}[name]
        )
        ax.set_ylabel("Robust-AUC")
        ax.grid(alpha=0.3)
    axes[0][0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out / "ablations.png", dpi=120)
    plt.close(fig)


def write_report(out: Path, console: Any = None) -> dict[str, list[dict[str, Any]]]:
    """Recompute and write every table and figure of a results folder from ``cells.jsonl`` + ``regime.json``.

    :param out: the results folder
    :param console: a :class:`rich.console.Console` to print the markdown to (default: a new one)
    :return: the tables
    :raises FileNotFoundError: when the folder has no ``regime.json``
    """
    from rich.console import Console

    out = Path(out)
    meta = out / "regime.json"
    if not meta.is_file():
        raise FileNotFoundError(f"{meta}: no such file (not a cart-pole regime study folder)")
    cfg = RegimeStudyConfig.from_dict(json.loads(meta.read_text()))
    tables = compute_tables(cfg, read_cells(out / "cells.jsonl"))
    for name in ("regime", "paired", "ablations"):
        (out / f"{name}.csv").write_text(_csv(tables[name]))
    text = markdown(tables)
    (out / "regime.md").write_text(text)
    _plots(cfg, tables, out)
    (console or Console()).print(text, markup=False)  # markdown, not rich markup
    return tables
