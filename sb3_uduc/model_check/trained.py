"""The model-level check on the ensembles of trained learners (``model-check --trained``), without fitting.

Each saved model-based learner's own ensemble is scored on one common set of transitions (the check's
nominal held-out and perturbed sets, collected with one data policy), in one common unit (the nominal set's
per-dimension target mean and std), so the ensembles of a study's learners and seeds compare directly: does
a robustness difference between policies come with a difference in their models? Rows have the fit rows'
form (``setting`` from the learner's loss, ``seed`` its training seed), so :func:`~sb3_uduc.model_check.
report.write_report` pairs each regularized ensemble with ``nll``'s of the same seed.
"""

from __future__ import annotations

import hashlib
import json
import os
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import torch

from sb3_uduc.model_check.check import LossSetting, host_record, read_rows
from sb3_uduc.model_check.data import Transitions
from sb3_uduc.model_check.metrics import ensemble_metrics

__all__ = ["check_trained", "common_scale", "trained_setting"]


def common_scale(data: Transitions, target: str = "delta") -> tuple[torch.Tensor, torch.Tensor]:
    """Per-dimension mean and std of ``data``'s regression targets (``[delta obs | next obs, reward]``).

    :param data: the reference transitions (the check's nominal held-out set)
    :param target: the ensembles' target (``"delta"`` or ``"next_obs"``)
    :return: ``(mean, std)`` in original units, std floored at 1e-6
    """
    obs, _, nxt, rew = (torch.as_tensor(a) for a in data.arrays())
    first = nxt - obs if target == "delta" else nxt
    y = torch.cat([first, rew.reshape(-1, 1)], dim=-1)
    return y.mean(dim=0), y.std(dim=0).clamp_min(1e-6)


def trained_setting(model: Any) -> LossSetting:
    """The loss setting a trained learner's ensemble was fitted with (its trainer's loss object).

    :param model: a loaded model-based learner (``SACWithModel``, ``TD3WithModel``, ...)
    :return: the setting
    :raises ValueError: for a model without a dynamics ensemble
    """
    trainer = getattr(model, "trainer", None)
    if trainer is None or getattr(model, "ensemble", None) is None:
        raise ValueError(f"{type(model).__name__} has no dynamics ensemble: pass model-based learners' zips")
    loss = trainer.loss
    name = trainer.loss_name
    return LossSetting(
        name,
        reg_coef=0.0 if name == "nll" else float(getattr(loss, "coef", 0.0)),
        uduc_tau=float(getattr(loss, "tau", 1.0)) if name == "uduc" else 1.0,
        nll_reduction=str(getattr(loss, "reduction", "mean")),
    )


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with path.open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def check_trained(
    models: Sequence[str | Path],
    sets: Mapping[str, Transitions],
    rows_path: str | Path,
    set_params: Mapping[str, tuple[str, float]] | None = None,
    on_row: Callable[[dict[str, Any]], None] | None = None,
) -> list[dict[str, Any]]:
    """Score every saved learner's ensemble on every set (models already in ``rows_path`` are skipped).

    :param models: saved model-based learners (``.zip``)
    :param sets: set name -> transitions (``"nominal"`` must be among them: it sets the common unit)
    :param rows_path: ``rows.jsonl`` to append to (and to resume from)
    :param set_params: set name -> ``(parameter, value)`` of the perturbed sets, recorded in the rows
    :param on_row: called with each new row (progress)
    :return: every row of ``rows_path``
    :raises ValueError: without a ``"nominal"`` set, or for a zip that is not a model-based learner
    """
    from sb3_uduc.evaluation.saved_models import load_model

    if "nominal" not in sets:
        raise ValueError(f"the sets must include 'nominal' (the common unit); got {sorted(sets)}")
    rows_path = Path(rows_path)
    rows_path.parent.mkdir(parents=True, exist_ok=True)
    host = host_record()
    for path in map(Path, models):
        digest = _sha256(path)
        if digest in {r.get("model_sha256") for r in read_rows(rows_path)}:
            continue
        t0 = time.perf_counter()
        model: Any = load_model("auto", path)
        setting = trained_setting(model)
        ens = model.ensemble
        scale = common_scale(sets["nominal"], ens.target)
        row: dict[str, Any] = {
            "setting": setting.key,
            "loss": setting.loss,
            "reg_coef": setting.reg_coef,
            "uduc_tau": setting.uduc_tau,
            "nll_reduction": setting.nll_reduction,
            "seed": int(model.seed) if model.seed is not None else -1,
            "model": str(path),
            "model_sha256": digest,
            "num_timesteps": int(model.num_timesteps),
            "sets": {},
        }
        for name, data in sets.items():
            fields = {}
            if set_params is not None and name in set_params:
                fields = {"param": set_params[name][0], "value": float(set_params[name][1])}
            row["sets"][name] = {**ensemble_metrics(ens, data, scale=scale), **fields}
        row.update(fit_s=round(time.perf_counter() - t0, 2), **host)
        with rows_path.open("a", encoding="utf-8") as f:
            f.write(json.dumps(row) + "\n")
            f.flush()
            os.fsync(f.fileno())
        if on_row is not None:
            on_row(row)
    return read_rows(rows_path)
