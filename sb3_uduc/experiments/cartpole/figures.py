"""The cart-pole study's figures: learned parameters over the mismatch map, testing curves, ablations."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from sb3_uduc.envs.cartpole import NOMINAL_POLE_LENGTH, NOMINAL_POLE_MASS
from sb3_uduc.experiments.cartpole.config import AXES, NOMINAL, ModelSpec, StudyConfig

__all__ = ["plot_figures"]


def plot_figures(
    cfg: StudyConfig,
    out: Path,
    main_specs: list[ModelSpec],
    models: dict[tuple[ModelSpec, int], np.ndarray],
    m_grid: np.ndarray,
    l_grid: np.ndarray,
    mismatch: np.ndarray,
    table: dict[tuple[ModelSpec, str], dict[float, dict[int, list[float]]]],
    summary: dict[str, Any],
) -> None:
    """Draw ``learned_params.png``, ``testing_curves.png`` and (with ablations) ``ablations.png`` into ``out``.

    :param cfg: study configuration
    :param out: output folder
    :param main_specs: the main comparison's models (one per method)
    :param models: ``(spec, seed)`` -> ``[B, 2]`` members' ``(pole_mass, pole_length)``
    :param m_grid: pole masses of the mismatch map
    :param l_grid: pole lengths of the mismatch map
    :param mismatch: ``[n_m, n_l]`` mismatch map (:func:`~sb3_uduc.experiments.cartpole.evaluation.mismatch_map`)
    :param table: (spec, axis) -> value -> seed -> episode rewards
    :param summary: the summary of :func:`~sb3_uduc.experiments.cartpole.report.write_outputs` (Robust-AUCs, ablations)
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import LogNorm

    colors = {"uduc": "tab:red", "ensemble": "tab:blue", "single": "tab:green", "uniform": "tab:purple"}
    markers = {"uduc": "o", "ensemble": "s", "single": "^", "uniform": "D"}
    # learned parameters over the mismatch heat map
    fig, ax = plt.subplots(figsize=(7, 5.5))
    mesh = ax.pcolormesh(
        m_grid, l_grid, np.maximum(mismatch.T, 1e-12), norm=LogNorm(), cmap="Greys", shading="auto"
    )
    fig.colorbar(mesh, ax=ax, label="prediction mismatch E||f(train) - f(m, l)||²")
    for spec in main_specs:
        pts = np.concatenate([models[(spec, s)] for s in cfg.seeds])
        ax.scatter(
            pts[:, 0], pts[:, 1], s=28, c=colors[spec.method], marker=markers[spec.method], alpha=0.75,
            edgecolors="k", linewidths=0.4, label=f"{spec.method} ({len(cfg.seeds)} seeds x {spec.ensemble_size})",
        )  # fmt: skip
    ax.scatter(
        [NOMINAL_POLE_MASS],
        [NOMINAL_POLE_LENGTH],
        marker="*",
        s=260,
        c="gold",
        edgecolors="k",
        zorder=5,
        label="training",
    )
    ax.set(xscale="log", yscale="log", xlabel=AXES["pole_mass"], ylabel=AXES["pole_length"])
    ax.set_title("Learned physics parameters (target copies) over the prediction mismatch")
    ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "learned_params.png", dpi=120)
    plt.close(fig)
    # testing curves
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.5))
    for ax, axis in zip(axes, AXES, strict=True):
        for spec in main_specs:
            curves = table[(spec, axis)]
            values = np.array(sorted(curves))
            rewards = np.array([[r for s in cfg.seeds for r in curves[v][s]] for v in values])
            q25, q50, q75 = np.quantile(rewards, [0.25, 0.5, 0.75], axis=1)
            auc = summary["robust_auc"][spec.method][axis]["robust_auc"]
            ax.plot(
                values,
                q50,
                color=colors[spec.method],
                marker=markers[spec.method],
                ms=4,
                label=f"{spec.method} ({auc:.3f})",
            )
            ax.fill_between(values, q25, q75, color=colors[spec.method], alpha=0.15)
        ax.axvline(NOMINAL[axis], color="k", ls="--", lw=1)
        ax.set(
            xlabel=AXES[axis],
            ylabel="episode reward",
            ylim=(-0.03 * cfg.episode_steps, 1.03 * cfg.episode_steps),
        )
        ax.legend(title="method (Robust-AUC)", fontsize=8)
    n = len(cfg.seeds) * cfg.eval_episodes
    fig.suptitle(f"Cart-pole testing curves: median and 25-75% over {n} episodes ({len(cfg.seeds)} seeds)")
    fig.tight_layout()
    fig.savefig(out / "testing_curves.png", dpi=120)
    plt.close(fig)
    # ablations
    abl = summary["ablations"]
    if abl:
        fig, axes = plt.subplots(1, 3, figsize=(13, 4))
        titles = {
            "inv_tau": "1 / tau",
            "ensemble_size": "number of members B",
            "self_regularization": "self-regularization",
        }
        for ax, name in zip(axes, ("inv_tau", "ensemble_size", "self_regularization"), strict=True):
            entries = abl[name]
            xs = [e["setting"] for e in entries]
            if name == "self_regularization":
                ax.bar(
                    ["with" if x else "without" for x in xs],
                    [e["auc_mean"] for e in entries],
                    color=["tab:red", "tab:gray"],
                )
            else:
                for key, style in (("auc_mean", "-o"), ("auc_mass", ":s"), ("auc_length", ":^")):
                    ax.plot(xs, [e[key] for e in entries], style, label=key.replace("auc_", ""))
                ax.legend(fontsize=8)
                if name == "inv_tau":
                    ax.set_xscale("log", base=2)
            ax.set(xlabel=titles[name], ylabel="Robust-AUC", ylim=(0, 1))
        fig.suptitle(
            f"UDUC ablations (Robust-AUC, {len(cfg.ablation_seeds)} seed(s), {cfg.ablation_grid_points} values per parameter)"
        )
        fig.tight_layout()
        fig.savefig(out / "ablations.png", dpi=120)
        plt.close(fig)
