"""Figures of a sweep: testing curves in the style of the paper's Fig. 5 and training curves as in its Fig. 4.

Testing curves (:func:`plot_testing_curves`): one panel per perturbed parameter; per algorithm the median
episode reward over the pooled episodes of all seeds with a 25-75% quantile band; a dashed vertical line at the
nominal (training) value; the Robust-AUC in brackets after each legend label. An algorithm some of whose
training seeds did not learn the nominal task (nominal median return below the sweep's ``nominal_threshold``)
is drawn dotted and pale (every seed) or dashed (some seeds), and its legend label says so.

With domain-randomization learners in the sweep, the DR training range of each parameter is shaded grey.

Training curves (:func:`plot_training_curves`): evaluation return on the nominal task vs env steps, median and
25-75% band over seeds of each seed's mean return, with the threshold as a dotted horizontal line.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

__all__ = ["flag_note", "plot_testing_curves", "plot_training_curves"]


def flag_note(n_below: int, n_seeds: int, threshold: float | None) -> str:
    """The legend / table note of an algorithm whose seeds did not learn the nominal task.

    :param n_below: seeds whose nominal median return is below ``threshold``
    :param n_seeds: seeds with a nominal return
    :param threshold: the sweep's ``nominal_threshold``
    :return: e.g. ``"did not learn the nominal task (2/3 seeds < 600)"``; ``""`` when ``n_below`` is 0
    """
    if n_below <= 0 or threshold is None:
        return ""
    return f"did not learn the nominal task ({n_below}/{n_seeds} seeds < {threshold:g})"


def _style(n_below: int, n_seeds: int) -> dict[str, Any]:
    if n_below <= 0:
        return {"linestyle": "-", "alpha": 1.0}
    if n_below >= n_seeds:
        return {"linestyle": ":", "alpha": 0.45}
    return {"linestyle": "--", "alpha": 0.8}


def _save(fig: Any, path: str | Path) -> Path:
    import matplotlib.pyplot as plt

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.tmp.png")
    fig.savefig(tmp, dpi=110, metadata={"Software": None})
    plt.close(fig)
    tmp.replace(path)
    return path


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def plot_testing_curves(
    summary: Sequence[Mapping[str, Any]],
    auc: Sequence[Mapping[str, Any]],
    path: str | Path,
    nominal: Mapping[str, float],
    labels: Mapping[str, str] | None = None,
    title: str = "",
    max_reward: float | None = None,
    param_order: Sequence[str] | None = None,
    algo_order: Sequence[str] | None = None,
    threshold: float | None = None,
    train_ranges: Mapping[str, Sequence[Any]] | None = None,
) -> Path:
    """Draw the testing curves and save them as a PNG (no timestamp metadata: reruns give the same file).

    :param summary: rows of :func:`sb3_uduc.evaluation.aggregate.summarize`
    :param auc: rows of :func:`sb3_uduc.evaluation.aggregate.robust_auc_table` (their ``nominal_below`` /
        ``nominal_seeds`` mark the algorithms that did not learn the nominal task)
    :param path: output ``.png``
    :param nominal: parameter -> nominal (training) value, drawn as a dashed vertical line
    :param labels: algorithm -> legend label (default: the algorithm name)
    :param title: figure title (e.g. the task)
    :param max_reward: upper y-limit (the task's maximum episode reward); ``None`` = automatic
    :param param_order: panel order (default: order of appearance)
    :param algo_order: line order (default: order of appearance)
    :param threshold: the sweep's ``nominal_threshold`` (for the legend notes; ``None``: no marks)
    :param train_ranges: parameter -> ``(lo, hi, ...)``: the domain-randomization training range, shaded grey
        (``None``: no DR learners)
    :return: the written path
    """
    plt = _pyplot()
    labels = dict(labels or {})
    params = list(param_order) if param_order else list(dict.fromkeys(r["param"] for r in summary))
    algos = list(algo_order) if algo_order else list(dict.fromkeys(r["algo"] for r in summary))
    auc_of = {(r["algo"], r["param"]): r for r in auc}
    ncols = min(4, max(1, len(params)))
    nrows = math.ceil(max(1, len(params)) / ncols)
    # More than four learners (e.g. a DR comparison): each legend goes under its plot instead of over the curves.
    below = len(algos) > 4
    height = 3.4 + (0.32 * len(algos) + 0.3 if below else 0.0)
    fig, axes = plt.subplots(nrows, ncols, figsize=(4.2 * ncols, height * nrows), squeeze=False)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    any_flag = False
    for i, param in enumerate(params):
        ax = axes[i // ncols][i % ncols]
        for j, algo in enumerate(algos):
            rows = sorted(
                (r for r in summary if r["algo"] == algo and r["param"] == param), key=lambda r: r["value"]
            )
            if not rows:
                continue
            x = [r["value"] for r in rows]
            color = colors[j % len(colors)]
            entry = auc_of.get((algo, param), {})
            value = float(entry.get("robust_auc", float("nan")))
            label = labels.get(algo, algo)
            if not math.isnan(value):
                label += f" ({value:.3f})"
            n_below, n_seeds = int(entry.get("nominal_below", 0)), int(entry.get("nominal_seeds", 0))
            note = flag_note(n_below, n_seeds, threshold)
            style = _style(n_below if note else 0, n_seeds)
            if note:
                any_flag = True
                label += f"\n  {note}"
            ax.plot(
                x, [r["median"] for r in rows], color=color, marker="o", markersize=3, label=label, **style
            )
            ax.fill_between(
                x,
                [r["q25"] for r in rows],
                [r["q75"] for r in rows],
                color=color,
                alpha=0.2 * style["alpha"],
                hatch="//" if note else None,
            )
        if param in nominal:
            ax.axvline(nominal[param], color="black", linestyle="--", linewidth=1.0)
        if train_ranges and param in train_ranges:
            lo, hi = (float(v) for v in train_ranges[param][:2])
            ax.axvspan(lo, hi, color="grey", alpha=0.12, linewidth=0, label="DR training range")
        ax.set_xlabel(param.replace("_", " "))
        if i % ncols == 0:
            ax.set_ylabel("episode reward")
        if max_reward is not None:
            ax.set_ylim(0.0, max_reward * 1.02)
        ax.grid(alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            if below:
                ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.2), frameon=False)
            else:
                ax.legend(fontsize=7, loc="best")
    for k in range(len(params), nrows * ncols):
        axes[k // ncols][k % ncols].set_visible(False)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    if any_flag:
        import textwrap

        width_in, height_in = fig.get_size_inches()
        note = textwrap.fill(
            f"hatched band, dashed line: some training seeds did not learn the nominal task (nominal median "
            f"return < {threshold:g}); dotted pale line: no seed did. Their robustness numbers measure nothing.",
            width=int(17 * width_in),
        )
        n_lines = note.count("\n") + 1
        fig.subplots_adjust(bottom=fig.subplotpars.bottom + (0.02 + 0.12 * n_lines) / height_in)
        fig.text(0.5, 0.01, note, ha="center", va="bottom", fontsize=7)
    return _save(fig, path)


def plot_training_curves(
    curves: Sequence[Mapping[str, Any]],
    path: str | Path,
    labels: Mapping[str, str] | None = None,
    title: str = "",
    max_reward: float | None = None,
    algo_order: Sequence[str] | None = None,
    threshold: float | None = None,
) -> Path:
    """Draw the training curves (return on the nominal task vs env steps, median and IQR over seeds).

    :param curves: rows of :func:`sb3_uduc.evaluation.aggregate.training_curve_table`
    :param path: output ``.png``
    :param labels: algorithm -> legend label (default: the algorithm name)
    :param title: figure title
    :param max_reward: upper y-limit; ``None`` = automatic
    :param algo_order: line order (default: order of appearance)
    :param threshold: ``nominal_threshold``, drawn as a dotted horizontal line (``None``: none)
    :return: the written path
    """
    plt = _pyplot()
    labels = dict(labels or {})
    algos = list(algo_order) if algo_order else list(dict.fromkeys(r["algo"] for r in curves))
    fig, ax = plt.subplots(figsize=(6.5, 4.0))
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for j, algo in enumerate(algos):
        rows = sorted((r for r in curves if r["algo"] == algo), key=lambda r: r["timesteps"])
        if not rows:
            continue
        t = [r["timesteps"] for r in rows]
        n = max(r["n_seeds"] for r in rows)
        color = colors[j % len(colors)]
        ax.plot(
            t,
            [r["median"] for r in rows],
            color=color,
            marker="o",
            ms=3,
            label=f"{labels.get(algo, algo)} (n={n})",
        )
        ax.fill_between(t, [r["q25"] for r in rows], [r["q75"] for r in rows], color=color, alpha=0.2)
    if threshold is not None:
        ax.axhline(threshold, color="black", linestyle=":", linewidth=1.0, label=f"threshold {threshold:g}")
    ax.set_xlabel("env steps")
    ax.set_ylabel("evaluation return (median, IQR over seeds)")
    if max_reward is not None:
        ax.set_ylim(0.0, max_reward * 1.02)
    ax.grid(alpha=0.3)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=8, loc="best")
    if title:
        ax.set_title(title, fontsize=10)
    fig.tight_layout()
    return _save(fig, path)
