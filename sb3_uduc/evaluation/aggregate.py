"""From cell rows to the sweep's tables.

Aggregation (paper Fig. 5: "median and 25%-75%-quantile shading by running on 100 episodes"):

* per ``(algo, param, value)`` (``summary.csv``): the episodes of all seeds are pooled; median, 25% and 75%
  quantiles, mean and standard deviation over that pool;
* per ``(algo, param)`` (``robust_auc.csv``): ``robust_auc`` -- **the headline** -- is the Robust-AUC
  (:func:`sb3_uduc.evaluation.robust_auc.robust_auc`) of the plotted curve, i.e. of the pooled median per
  value; its spread over seeds comes from the per-seed Robust-AUC (each seed's own median-over-episodes
  curve, :func:`seed_auc_table`): median, 25%/75% quantiles, min, max, mean and standard deviation
  (``ddof=0``) over seeds. Optionally (``alt_quantile``, e.g. 0.1) also ``robust_auc_alt``: the Robust-AUC
  of the ``alt_quantile`` curve of the same pooled episodes (a third-party reading of the paper's appendix);
* per ``(algo, param)`` against a baseline (``paired.csv``): the paired per-seed differences of
  :mod:`sb3_uduc.evaluation.paired`;
* per training cell (``nominal.csv``, :func:`nominal_table`): the nominal return (median of its
  ``nominal_rewards``) and whether it is below the sweep's ``nominal_threshold`` ("did not learn the nominal
  task"); per algorithm (:func:`nominal_by_algo`) the median over seeds and how many seeds are below;
* per ``(algo, param, value)`` over seeds (``seed_curves.csv``, :func:`seed_curve_table`): median and 25%/75%
  quantiles over seeds of each seed's median episode return -- the spread between policies, where the pooled
  summary mixes it with the spread between episodes;
* per ``(algo, env steps)`` (``training_curves.csv``, :func:`training_curve_table`): median and 25%/75%
  quantiles over seeds of each seed's mean evaluation return during training.

The rows come out sorted (:func:`order_key`); :mod:`sb3_uduc.evaluation.csv_format` writes them with fixed
decimals, so that an interrupted and resumed sweep writes byte-identical files.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np

from sb3_uduc.metrics import robust_auc

__all__ = [
    "aggregate",
    "nominal_by_algo",
    "nominal_table",
    "order_key",
    "robust_auc_table",
    "seed_auc_table",
    "seed_curve_table",
    "summarize",
    "training_curve_table",
]


def summarize(
    eval_rows: Iterable[Mapping[str, Any]], algo_order: Sequence[str] = (), param_order: Sequence[str] = ()
) -> list[dict[str, Any]]:
    """Per-``(algo, param, value)`` statistics over the pooled episodes of all seeds.

    :param eval_rows: evaluation rows (``algo``, ``seed``, ``param``, ``value``, ``env_id``, ``episode_rewards``)
    :param algo_order: order of the algorithms in the output (others follow, alphabetically)
    :param param_order: order of the parameters in the output (others follow, alphabetically)
    :return: one dict per ``(algo, param, value)`` with :data:`~sb3_uduc.evaluation.csv_format.SUMMARY_FIELDS`, sorted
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
    return sorted(out, key=lambda r: (*order_key(r, algo_order, param_order), r["value"]))


def order_key(row: Mapping[str, Any], algo_order: Sequence[str], param_order: Sequence[str]) -> tuple:
    """Sort key of a table row: algorithm, then parameter, each in the given order (others after, by name).

    :param row: a row with ``algo`` and ``param``
    :param algo_order: order of the algorithms
    :param param_order: order of the parameters
    :return: the key
    """
    a, p = row["algo"], row["param"]
    return (
        algo_order.index(a) if a in algo_order else len(algo_order),
        a,
        param_order.index(p) if p in param_order else len(param_order),
        p,
    )


def _by_seed(
    eval_rows: Iterable[Mapping[str, Any]],
) -> dict[tuple[str, str], dict[int, dict[float, np.ndarray]]]:
    """``(algo, param) -> seed -> value -> episode rewards``."""
    data: dict[tuple[str, str], dict[int, dict[float, np.ndarray]]] = defaultdict(lambda: defaultdict(dict))
    for row in eval_rows:
        data[(row["algo"], row["param"])][int(row["seed"])][float(row["value"])] = np.asarray(
            row["episode_rewards"], dtype=np.float64
        )
    return data


def _expected(grid: Mapping[str, Sequence[float]] | None, param: str) -> list[float] | None:
    return None if grid is None or param not in grid else sorted(float(v) for v in grid[param])


def seed_auc_table(
    eval_rows: Iterable[Mapping[str, Any]],
    max_reward: float,
    grid: Mapping[str, Sequence[float]] | None = None,
    algo_order: Sequence[str] = (),
    param_order: Sequence[str] = (),
) -> list[dict[str, Any]]:
    """Per-seed Robust-AUC: each seed's own median-over-episodes curve (the input of the spread and the pairs).

    :param eval_rows: evaluation rows
    :param max_reward: the task's maximum episode reward
    :param grid: expected values per parameter: a seed missing some is ``complete=False`` (``None``: the values
        any seed of the same ``(algo, param)`` has)
    :param algo_order: output order of the algorithms
    :param param_order: output order of the parameters
    :return: one dict per ``(algo, param, seed)`` with :data:`~sb3_uduc.evaluation.csv_format.SEED_AUC_FIELDS` (``robust_auc`` NaN with fewer
        than 2 values), sorted
    """
    out = []
    for (algo, param), by_seed in _by_seed(eval_rows).items():
        expected = _expected(grid, param)
        if expected is None:
            expected = sorted({v for per_value in by_seed.values() for v in per_value})
        for seed, per_value in by_seed.items():
            vs = sorted(per_value)
            auc = (
                robust_auc(vs, [np.median(per_value[v]) for v in vs], max_reward)
                if len(vs) >= 2
                else float("nan")
            )
            out.append(
                {
                    "algo": algo,
                    "param": param,
                    "seed": seed,
                    "n_values": len(vs),
                    "robust_auc": auc,
                    "complete": vs == expected,
                }
            )
    return sorted(out, key=lambda r: (*order_key(r, algo_order, param_order), r["seed"]))


def seed_curve_table(
    eval_rows: Iterable[Mapping[str, Any]], algo_order: Sequence[str] = (), param_order: Sequence[str] = ()
) -> list[dict[str, Any]]:
    """Per-``(algo, param, value)`` statistics over seeds of each seed's median episode return.

    :param eval_rows: evaluation rows
    :param algo_order: order of the algorithms in the output (others follow, alphabetically)
    :param param_order: order of the parameters in the output (others follow, alphabetically)
    :return: one dict per ``(algo, param, value)`` with
        :data:`~sb3_uduc.evaluation.csv_format.SEED_CURVE_FIELDS`, sorted
    """
    groups: dict[tuple[str, str, float], list[float]] = defaultdict(list)
    env_ids: dict[tuple[str, str, float], str] = {}
    for row in eval_rows:
        key = (row["algo"], row["param"], float(row["value"]))
        groups[key].append(float(np.median(np.asarray(row["episode_rewards"], dtype=np.float64))))
        env_ids.setdefault(key, row["env_id"])
    out = [
        {
            "algo": algo,
            "param": param,
            "value": value,
            "env_id": env_ids[(algo, param, value)],
            "n_seeds": len(medians),
            "median": float(np.median(medians)),
            "q25": float(np.quantile(medians, 0.25)),
            "q75": float(np.quantile(medians, 0.75)),
        }
        for (algo, param, value), medians in groups.items()
    ]
    return sorted(out, key=lambda r: (*order_key(r, algo_order, param_order), r["value"]))


def robust_auc_table(
    eval_rows: Iterable[Mapping[str, Any]],
    max_reward: float,
    grid: Mapping[str, Sequence[float]] | None = None,
    algo_order: Sequence[str] = (),
    param_order: Sequence[str] = (),
    alt_quantile: float | None = None,
    nominal: Mapping[str, Mapping[str, Any]] | None = None,
) -> list[dict[str, Any]]:
    """Robust-AUC per ``(algo, param)``: of the pooled median curve (the headline), and its spread over seeds.

    :param eval_rows: evaluation rows
    :param max_reward: the task's maximum episode reward (Robust-AUC normalization)
    :param grid: expected values per parameter; a group missing some of them is marked ``complete=False``
        and computed on the values it has (``None``: every group counts as complete)
    :param algo_order: output order of the algorithms
    :param param_order: output order of the parameters
    :param alt_quantile: also compute ``robust_auc_alt``, the Robust-AUC of this quantile (e.g. 0.1) of the
        pooled episodes per value (``None``: not computed, no :data:`~sb3_uduc.evaluation.csv_format.ALT_AUC_FIELDS`)
    :param nominal: :func:`nominal_by_algo` (``None``: the nominal columns are NaN / 0)
    :return: one dict per ``(algo, param)`` with :data:`~sb3_uduc.evaluation.csv_format.AUC_FIELDS` (and :data:`~sb3_uduc.evaluation.csv_format.ALT_AUC_FIELDS`); AUC fields
        are NaN with < 2 values
    """
    if alt_quantile is not None and not 0.0 <= float(alt_quantile) <= 1.0:
        raise ValueError(f"alt_quantile must be None or in [0, 1], got {alt_quantile!r}")
    rows = list(eval_rows)
    seed_rows = seed_auc_table(rows, max_reward, grid)
    per_seed: dict[tuple[str, str], list[float]] = defaultdict(list)
    for r in seed_rows:
        if not np.isnan(r["robust_auc"]):
            per_seed[(r["algo"], r["param"])].append(r["robust_auc"])
    nan = float("nan")
    out = []
    for (algo, param), by_seed in _by_seed(rows).items():
        values = sorted({v for per_value in by_seed.values() for v in per_value})
        expected = _expected(grid, param)
        complete = all(len(per_value) == len(values) for per_value in by_seed.values())
        if expected is not None:
            complete = complete and values == expected
        nom = (nominal or {}).get(algo, {})
        entry: dict[str, Any] = {
            "algo": algo,
            "param": param,
            "n_values": len(values),
            "value_lo": values[0],
            "value_hi": values[-1],
            "n_seeds": len(by_seed),
            "complete": complete,
            "nominal_median": float(nom.get("median", nan)),
            "nominal_below": int(nom.get("n_below", 0)),
            "nominal_seeds": int(nom.get("n_seeds", 0)),
        }
        spread = ("seed_median", "seed_q25", "seed_q75", "seed_min", "seed_max", "seed_mean", "seed_std")
        if alt_quantile is not None:
            entry.update(alt_quantile=float(alt_quantile), robust_auc_alt=nan)
        if len(values) < 2:
            entry.update(robust_auc=nan, **dict.fromkeys(spread, nan))
        else:
            pooled = [np.concatenate([s[v] for s in by_seed.values() if v in s]) for v in values]
            entry["robust_auc"] = robust_auc(values, [np.median(p) for p in pooled], max_reward)
            if alt_quantile is not None:
                curve = [np.quantile(p, float(alt_quantile)) for p in pooled]
                entry["robust_auc_alt"] = robust_auc(values, curve, max_reward)
            arr = np.asarray(per_seed.get((algo, param), [nan]))
            entry.update(
                seed_median=float(np.median(arr)),
                seed_q25=float(np.quantile(arr, 0.25)),
                seed_q75=float(np.quantile(arr, 0.75)),
                seed_min=float(arr.min()),
                seed_max=float(arr.max()),
                seed_mean=float(arr.mean()),
                seed_std=float(arr.std()),
            )
        out.append(entry)
    return sorted(out, key=lambda r: order_key(r, algo_order, param_order))


def nominal_table(
    train_rows: Iterable[Mapping[str, Any]], threshold: float | None = None, algo_order: Sequence[str] = ()
) -> list[dict[str, Any]]:
    """Nominal return of every training cell that recorded one (``nominal_rewards``).

    :param train_rows: training rows
    :param threshold: the sweep's ``nominal_threshold``; ``below`` is ``median < threshold`` (``None``: no
        threshold, ``below`` is False)
    :param algo_order: output order of the algorithms
    :return: one dict per ``(algo, seed)`` with :data:`~sb3_uduc.evaluation.csv_format.NOMINAL_FIELDS`, sorted
    """
    out = []
    for row in train_rows:
        rewards = np.asarray(row.get("nominal_rewards") or [], dtype=np.float64)
        if rewards.size == 0:
            continue
        median = float(np.median(rewards))
        out.append(
            {
                "algo": row["algo"],
                "seed": int(row["seed"]),
                "n_episodes": int(rewards.size),
                "median": median,
                "q25": float(np.quantile(rewards, 0.25)),
                "q75": float(np.quantile(rewards, 0.75)),
                "mean": float(rewards.mean()),
                "min": float(rewards.min()),
                "max": float(rewards.max()),
                "threshold": float("nan") if threshold is None else float(threshold),
                "below": threshold is not None and median < float(threshold),
            }
        )
    key = {a: i for i, a in enumerate(algo_order)}
    return sorted(out, key=lambda r: (key.get(r["algo"], len(key)), r["algo"], r["seed"]))


def nominal_by_algo(nominal_rows: Iterable[Mapping[str, Any]]) -> dict[str, dict[str, Any]]:
    """Per algorithm: median over seeds of the per-seed nominal median, and how many seeds are below.

    :param nominal_rows: :func:`nominal_table`
    :return: ``{algo: {"median", "min", "max", "n_seeds", "n_below"}}`` in the rows' order
    """
    groups: dict[str, list[Mapping[str, Any]]] = defaultdict(list)
    for r in nominal_rows:
        groups[r["algo"]].append(r)
    out = {}
    for algo, rows in groups.items():
        medians = np.array([r["median"] for r in rows])
        out[algo] = {
            "median": float(np.median(medians)),
            "min": float(medians.min()),
            "max": float(medians.max()),
            "n_seeds": len(rows),
            "n_below": sum(1 for r in rows if r["below"]),
        }
    return out


def training_curve_table(
    train_rows: Iterable[Mapping[str, Any]], algo_order: Sequence[str] = ()
) -> list[dict[str, Any]]:
    """Training curves: per ``(algo, env steps)`` the median and quartiles over seeds of each seed's mean
    evaluation return (the ``train_curve`` of the training rows; rows without one are skipped).

    :param train_rows: training rows
    :param algo_order: output order of the algorithms
    :return: one dict per ``(algo, timesteps)`` with :data:`~sb3_uduc.evaluation.csv_format.CURVE_FIELDS`, sorted
    """
    groups: dict[tuple[str, int], list[float]] = defaultdict(list)
    for row in train_rows:
        curve = row.get("train_curve") or {}
        for t, rewards in zip(curve.get("timesteps", []), curve.get("rewards", []), strict=True):
            groups[(row["algo"], int(t))].append(float(np.mean(rewards)))
    key = {a: i for i, a in enumerate(algo_order)}
    out = [
        {
            "algo": algo,
            "timesteps": t,
            "n_seeds": len(vals),
            "median": float(np.median(vals)),
            "q25": float(np.quantile(vals, 0.25)),
            "q75": float(np.quantile(vals, 0.75)),
        }
        for (algo, t), vals in groups.items()
    ]
    return sorted(out, key=lambda r: (key.get(r["algo"], len(key)), r["algo"], r["timesteps"]))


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
