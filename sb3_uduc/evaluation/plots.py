"""Testing curves in the style of the paper's Fig. 5.

One panel per perturbed parameter; per algorithm the median episode reward over the pooled episodes of all
seeds with a 25-75% quantile band; a dashed vertical line at the nominal (training) value; the Robust-AUC in
brackets after each legend label.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

__all__ = ["plot_testing_curves"]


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
) -> Path:
    """Draw the testing curves and save them as a PNG (no timestamp metadata: reruns give the same file).

    :param summary: rows of :func:`sb3_uduc.evaluation.aggregate.summarize`
    :param auc: rows of :func:`sb3_uduc.evaluation.aggregate.robust_auc_table`
    :param path: output ``.png``
    :param nominal: parameter -> nominal (training) value, drawn as a dashed vertical line
    :param labels: algorithm -> legend label (default: the algorithm name)
    :param title: figure title (e.g. the task)
    :param max_reward: upper y-limit (the task's maximum episode reward); ``None`` = automatic
    :param param_order: panel order (default: order of appearance)
    :param algo_order: line order (default: order of appearance)
    :return: the written path
    """
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    labels = dict(labels or {})
    params = list(param_order) if param_order else list(dict.fromkeys(r["param"] for r in summary))
    algos = list(algo_order) if algo_order else list(dict.fromkeys(r["algo"] for r in summary))
    auc_of = {(r["algo"], r["param"]): r["robust_auc"] for r in auc}
    ncols = min(4, max(1, len(params)))
    nrows = math.ceil(max(1, len(params)) / ncols)
    fig, axes = plt.subplots(nrows, ncols, figsize=(4.2 * ncols, 3.4 * nrows), squeeze=False)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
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
            value = auc_of.get((algo, param), float("nan"))
            label = (
                f"{labels.get(algo, algo)} ({value:.3f})" if not math.isnan(value) else labels.get(algo, algo)
            )
            ax.plot(x, [r["median"] for r in rows], color=color, marker="o", markersize=3, label=label)
            ax.fill_between(x, [r["q25"] for r in rows], [r["q75"] for r in rows], color=color, alpha=0.2)
        if param in nominal:
            ax.axvline(nominal[param], color="black", linestyle="--", linewidth=1.0)
        ax.set_xlabel(param.replace("_", " "))
        if i % ncols == 0:
            ax.set_ylabel("episode reward")
        if max_reward is not None:
            ax.set_ylim(0.0, max_reward * 1.02)
        ax.grid(alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7, loc="best")
    for k in range(len(params), nrows * ncols):
        axes[k // ncols][k % ncols].set_visible(False)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.tmp.png")
    fig.savefig(tmp, dpi=110, metadata={"Software": None})
    plt.close(fig)
    tmp.replace(path)
    return path
