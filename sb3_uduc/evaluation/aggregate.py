"""From evaluation rows to the sweep's tables: per-value quantiles (``summary.csv``) and Robust-AUC (``robust_auc.csv``).

Aggregation (paper Fig. 5: "median and 25%-75%-quantile shading by running on 100 episodes"):

* per ``(algo, param, value)``: the episodes of all seeds are pooled; median, 25% and 75% quantiles, mean and
  standard deviation over that pool;
* per ``(algo, param)``: ``robust_auc`` is the Robust-AUC (:func:`sb3_uduc.evaluation.robust_auc.robust_auc`,
  ``quantile=0.5``) of the plotted curve, i.e. of the pooled median per value; its spread over seeds comes from
  the per-seed Robust-AUC (each seed's own median-over-episodes curve): mean, standard deviation (``ddof=0``),
  min and max over seeds.

The CSV writers sort rows and format floats with a fixed number of decimals so that an interrupted and
resumed sweep writes byte-identical files.
"""

from __future__ import annotations

import csv
import io
import os
from collections import defaultdict
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from sb3_uduc.evaluation.robust_auc import robust_auc

__all__ = [
    "AUC_FIELDS",
    "SUMMARY_FIELDS",
    "aggregate",
    "atomic_write_text",
    "format_csv",
    "robust_auc_table",
    "summarize",
]

SUMMARY_FIELDS = (
    "algo", "param", "value", "env_id", "n_seeds", "n_episodes", "median", "q25", "q75", "mean", "std", "min", "max",
)  # fmt: skip
AUC_FIELDS = (
    "algo", "param", "n_values", "value_lo", "value_hi", "n_seeds", "robust_auc",
    "seed_mean", "seed_std", "seed_min", "seed_max", "complete",
)  # fmt: skip


def summarize(
    eval_rows: Iterable[Mapping[str, Any]], algo_order: Sequence[str] = (), param_order: Sequence[str] = ()
) -> list[dict[str, Any]]:
    """Per-``(algo, param, value)`` statistics over the pooled episodes of all seeds.

    :param eval_rows: evaluation rows (``algo``, ``seed``, ``param``, ``value``, ``env_id``, ``episode_rewards``)
    :param algo_order: order of the algorithms in the output (others follow, alphabetically)
    :param param_order: order of the parameters in the output (others follow, alphabetically)
    :return: one dict per ``(algo, param, value)`` with :data:`SUMMARY_FIELDS`, sorted
    """
    groups: dict[tuple[str, str, float], list[Mapping[str, Any]]] = defaultdict(list)
    for row in eval_rows:
        groups[(row["algo"], row["param"], float(row["value"]))].append(row)
    out = []
    for (algo, param, value), rows in groups.items():
        rewards = np.concatenate([np.asarray(r["episode_rewards"], dtype=np.float64) for r in rows])
        out.append(
            {
                "algo": algo,
                "param": param,
                "value": value,
                "env_id": rows[0]["env_id"],
                "n_seeds": len({int(r["seed"]) for r in rows}),
                "n_episodes": int(rewards.size),
                "median": float(np.median(rewards)),
                "q25": float(np.quantile(rewards, 0.25)),
                "q75": float(np.quantile(rewards, 0.75)),
                "mean": float(rewards.mean()),
                "std": float(rewards.std()),
                "min": float(rewards.min()),
                "max": float(rewards.max()),
            }
        )
    return sorted(out, key=lambda r: (*_order_key(r, algo_order, param_order), r["value"]))


def _order_key(row: Mapping[str, Any], algo_order: Sequence[str], param_order: Sequence[str]) -> tuple:
    a, p = row["algo"], row["param"]
    return (
        algo_order.index(a) if a in algo_order else len(algo_order),
        a,
        param_order.index(p) if p in param_order else len(param_order),
        p,
    )


def robust_auc_table(
    eval_rows: Iterable[Mapping[str, Any]],
    max_reward: float,
    grid: Mapping[str, Sequence[float]] | None = None,
    algo_order: Sequence[str] = (),
    param_order: Sequence[str] = (),
) -> list[dict[str, Any]]:
    """Robust-AUC per ``(algo, param)``: of the pooled median curve, and its spread over seeds.

    :param eval_rows: evaluation rows
    :param max_reward: the task's maximum episode reward (Robust-AUC normalization)
    :param grid: expected values per parameter; a group missing some of them is marked ``complete=False``
        and computed on the values it has (``None``: every group counts as complete)
    :param algo_order: output order of the algorithms
    :param param_order: output order of the parameters
    :return: one dict per ``(algo, param)`` with :data:`AUC_FIELDS`; AUC fields are NaN with < 2 values
    """
    # (algo, param) -> seed -> value -> rewards
    data: dict[tuple[str, str], dict[int, dict[float, np.ndarray]]] = defaultdict(lambda: defaultdict(dict))
    for row in eval_rows:
        data[(row["algo"], row["param"])][int(row["seed"])][float(row["value"])] = np.asarray(
            row["episode_rewards"], dtype=np.float64
        )
    out = []
    for (algo, param), by_seed in data.items():
        values = sorted({v for per_value in by_seed.values() for v in per_value})
        expected = None if grid is None or param not in grid else sorted(float(v) for v in grid[param])
        complete = all(len(per_value) == len(values) for per_value in by_seed.values())
        if expected is not None:
            complete = complete and values == expected
        entry: dict[str, Any] = {
            "algo": algo,
            "param": param,
            "n_values": len(values),
            "value_lo": values[0],
            "value_hi": values[-1],
            "n_seeds": len(by_seed),
            "complete": complete,
        }
        nan = float("nan")
        if len(values) < 2:
            entry.update(robust_auc=nan, seed_mean=nan, seed_std=nan, seed_min=nan, seed_max=nan)
        else:
            pooled = [np.concatenate([s[v] for s in by_seed.values() if v in s]) for v in values]
            medians = np.array([np.median(p) for p in pooled])
            entry["robust_auc"] = robust_auc(values, medians, max_reward)
            seed_aucs = []
            for per_value in by_seed.values():
                vs = sorted(per_value)
                if len(vs) >= 2:
                    seed_aucs.append(robust_auc(vs, [np.median(per_value[v]) for v in vs], max_reward))
            arr = np.asarray(seed_aucs)
            entry.update(
                seed_mean=float(arr.mean()),
                seed_std=float(arr.std()),
                seed_min=float(arr.min()),
                seed_max=float(arr.max()),
            )
        out.append(entry)
    return sorted(out, key=lambda r: _order_key(r, algo_order, param_order))


def aggregate(
    eval_rows: Sequence[Mapping[str, Any]],
    max_reward: float,
    grid: Mapping[str, Sequence[float]] | None = None,
    algo_order: Sequence[str] = (),
    param_order: Sequence[str] = (),
) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """Both tables at once.

    :param eval_rows: evaluation rows
    :param max_reward: the task's maximum episode reward
    :param grid: expected values per parameter (see :func:`robust_auc_table`)
    :param algo_order: output order of the algorithms
    :param param_order: output order of the parameters
    :return: ``(summary rows, robust-AUC rows)``
    """
    return (
        summarize(eval_rows, algo_order, param_order),
        robust_auc_table(eval_rows, max_reward, grid, algo_order, param_order),
    )


def _fmt(value: Any, field: str) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    if isinstance(value, (float, np.floating)):
        if np.isnan(value):
            return "nan"
        if field in ("value", "value_lo", "value_hi"):
            return f"{float(value):.6g}"
        if field in ("robust_auc", "seed_mean", "seed_std", "seed_min", "seed_max"):
            return f"{float(value):.4f}"
        return f"{float(value):.2f}"
    return str(value)


def format_csv(rows: Iterable[Mapping[str, Any]], fields: Sequence[str]) -> str:
    """CSV text with fixed float formatting (rewards 2 decimals, Robust-AUC 4, parameter values 6 digits).

    :param rows: the rows
    :param fields: column names, in order
    :return: the CSV text (``\\n`` line endings)
    """
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(fields)
    for row in rows:
        writer.writerow([_fmt(row[f], f) for f in fields])
    return buf.getvalue()


def atomic_write_text(path: str | Path, text: str) -> None:
    """Write a text file atomically (temporary file in the same folder, fsync, ``os.replace``).

    :param path: destination
    :param text: content
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with open(tmp, "w", encoding="utf-8", newline="") as fh:
        fh.write(text)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)
