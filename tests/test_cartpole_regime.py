"""The cart-pole regime study: members' noise apart from the task's, the plan, resume, and the paired tables."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from sb3_uduc.evaluation.robust_auc import robust_auc
from sb3_uduc.experiments.cartpole.config import StudyConfig
from sb3_uduc.experiments.cartpole.evaluation import axis_grid
from sb3_uduc.experiments.cartpole.training import build_ensemble
from sb3_uduc.experiments.cartpole_regime.cells import plan_cells, read_cells, run_order
from sb3_uduc.experiments.cartpole_regime.config import RegimeStudyConfig, regime_key
from sb3_uduc.experiments.cartpole_regime.report import compute_tables, markdown
from sb3_uduc.experiments.cartpole_regime.runner import run_regime_study


def _tiny(**kw) -> RegimeStudyConfig:
    """Seconds: 1 regime, uduc + single, 2 seeds, 2-point grids, 12-step episodes, no ablations."""
    base = replace(
        StudyConfig.quick(), episode_steps=12, train_steps=24, model_update_every=12, population=16
    )
    values = {
        "sigmas": (0.05,),
        "epochs": (2,),
        "methods": ("uduc", "single"),
        "seeds": (0, 1),
        "grid_points": 2,
        "ablation_regime": None,
        "base": base,
        "workers": 1,
    }
    return RegimeStudyConfig(**{**values, **kw})


def test_members_std_is_apart_from_the_tasks_noise():
    cfg = replace(StudyConfig.quick(), model_noise_std=0.1)
    assert cfg.member_std == 0.1 and cfg.noise_std == 0.01
    spec = next(s for s in RegimeStudyConfig.quick().ablation_specs()["inv_tau"])[1]
    assert build_ensemble(spec, cfg, 0).noise_std == pytest.approx(0.1)
    assert replace(cfg, model_noise_std=None).member_std == cfg.noise_std
    with pytest.raises(ValueError, match="model_noise_std must be finite and > 0"):
        replace(cfg, model_noise_std=0.0).validate()


def test_the_default_command_resumes_the_committed_study():
    committed = Path(__file__).resolve().parents[1] / "docs" / "results" / "cartpole_regime" / "regime.json"
    assert RegimeStudyConfig().to_dict() == json.loads(committed.read_text())


def test_plan_trains_learned_methods_per_regime_and_fixed_ones_per_sigma():
    cfg = RegimeStudyConfig()
    train, evals = plan_cells(cfg)
    n_main = len(cfg.sigmas) * len(cfg.epochs) * 2 * len(cfg.seeds)  # uduc, ensemble
    # ablations in (0.1, 200): 4 other 1/tau + 4 other B + no self-reg = 9 specs beside the base (main grid's)
    assert len(train) == n_main + 9 * len(cfg.ablation_seeds)
    single = [k for k, c in evals.items() if c["spec"].method == "single"]
    assert len(single) == len(cfg.sigmas) * len(cfg.seeds) * 2 * cfg.grid_points  # not per epochs
    assert all(c["train"] in train for c in evals.values() if c["spec"].trained)
    assert regime_key(0.1, 200) == "sigma0.1-epochs200" and regime_key(0.1, None) == "sigma0.1"
    cell = next(c for c in evals.values() if c["regime"] == "sigma0.03")
    assert cell["cfg"].model_noise_std == 0.03 and cell["cfg"].noise_std == 0.01


def test_run_order_trains_before_evaluating_and_puts_the_ablation_regime_first():
    cfg = RegimeStudyConfig.quick()  # sigmas (0.01, 0.1), ablations at (0.1, 5)
    train, evals = plan_cells(cfg)
    order = run_order(cfg, train, evals)
    assert sorted(order) == sorted([*train, *evals])
    pos = {k: i for i, k in enumerate(order)}
    assert all(pos[c["train"]] < pos[k] for k, c in evals.items() if c["train"] is not None)
    first_main = next(k for k in order if "sigma0.01" in k)
    head = order[: pos[first_main]]
    assert head and all(
        "/sigma0.1" in k for k in head
    )  # the ablation regime's comparison, untrained included
    assert {evals[k]["spec"].method for k in head if k in evals} == set(cfg.methods)
    ablation_only = [k for k in order if "B=3" in k]
    assert ablation_only and min(pos[k] for k in ablation_only) > max(
        pos[k] for k in order if "sigma0.01" in k
    )


def test_config_round_trips_through_its_json():
    cfg = RegimeStudyConfig()
    assert RegimeStudyConfig.from_dict(json.loads(json.dumps(cfg.to_dict()))) == replace(cfg, workers=2)


def test_killed_study_resumes_to_identical_tables(tmp_path):
    ref, cut = tmp_path / "ref", tmp_path / "cut"
    run_regime_study(_tiny(), ref)
    lines = (ref / "cells.jsonl").read_text().splitlines()
    cut.mkdir()
    (cut / "regime.json").write_text((ref / "regime.json").read_text())
    (cut / "cells.jsonl").write_text("\n".join(lines[:3]) + "\n" + lines[3][:20])  # a torn last line
    rows = run_regime_study(_tiny(), cut)
    assert len(rows) == len(lines)
    for name in ("regime.csv", "paired.csv", "regime.md"):
        assert (cut / name).read_text() == (ref / name).read_text(), name
    with pytest.raises(ValueError, match="other settings"):
        run_regime_study(_tiny(seeds=(0, 1, 2)), cut)


def test_tables_pair_seeds_and_compute_robust_auc():
    cfg = _tiny(methods=("uduc", "ensemble"), seeds=(0, 1, 2), grid_points=3)
    _, evals = plan_cells(cfg)
    rewards = {"uduc": [12.0, 9.0, 6.0], "ensemble": [12.0, 6.0, 3.0]}  # per grid value, seed 0
    rows = {}
    for key, c in evals.items():
        j = list(axis_grid(c["axis"], 3)).index(c["value"])
        bonus = c["seed"] if c["spec"].method == "uduc" else 0.0  # uduc - ensemble grows with the seed
        rows[key] = {"key": key, "rewards": [min(12.0, rewards[c["spec"].method][j] + bonus)]}
    tables = compute_tables(cfg, rows)
    values = axis_grid("pole_mass", 3)
    per_seed = {
        m: [
            robust_auc(values, [min(12.0, r + (s if m == "uduc" else 0)) for r in rewards[m]], 12.0)
            for s in range(3)
        ]
        for m in rewards
    }
    row = next(r for r in tables["regime"] if r["method"] == "uduc")
    assert row["pole_mass_auc"] == pytest.approx(np.mean(per_seed["uduc"]))
    assert row["pole_mass_n"] == 3 and not row["pole_mass_partial"]
    pair = next(r for r in tables["paired"] if r["pair"] == "uduc - ensemble" and r["axis"] == "pole_mass")
    diffs = np.subtract(per_seed["uduc"], per_seed["ensemble"])
    assert pair["mean_diff"] == pytest.approx(diffs.mean()) and pair["n_seeds"] == 3
    assert pair["ci_lo"] <= pair["mean_diff"] <= pair["ci_hi"]
    # a missing cell drops that seed from the group and flags it partial
    rows.pop(next(k for k, c in evals.items() if c["spec"].method == "uduc" and c["seed"] == 2))
    partial = compute_tables(cfg, rows)
    assert any(
        (r["method"] == "uduc" and r["pole_mass_partial"]) or r["pole_length_partial"]
        for r in partial["regime"]
    )


def test_ablations_are_paired_per_seed_with_the_base_uduc():
    cfg = _tiny(
        methods=("uduc",),
        seeds=(0, 1, 2),
        ablation_regime=(0.05, 2),
        ablation_seeds=(0, 1, 2),
        ablation_grid_points=3,
        ablation_inv_taus=(1.0, 4.0),
        ablation_sizes=(9,),
    )
    _, evals = plan_cells(cfg)
    rows = {}
    for key, c in evals.items():
        # the tau = 1/4 variant gains 2 reward per seed index, everything else gets 6 everywhere
        bonus = 2.0 * c["seed"] if c["spec"].tau == 0.25 else 0.0
        rows[key] = {"key": key, "rewards": [6.0 + bonus]}
    tables = compute_tables(cfg, rows)
    by_x = {r["x"]: r for r in tables["ablations"] if r["ablation"] == "inv_tau"}
    values = axis_grid("pole_mass", 3)
    gains = [
        robust_auc(values, [6.0 + 2.0 * s] * 3, 12.0) - robust_auc(values, [6.0] * 3, 12.0) for s in range(3)
    ]
    assert by_x[4.0]["pole_mass_diff_vs_base"] == pytest.approx(np.mean(gains))
    assert by_x[4.0]["pole_mass_diff_per_seed"] == " ".join(f"{g:+.3f}" for g in gains)
    assert by_x[4.0]["pole_mass_diff_lo"] <= np.mean(gains) <= by_x[4.0]["pole_mass_diff_hi"]
    assert by_x[1.0]["pole_mass_diff_vs_base"] == 0.0  # the base itself
    assert "mass − base UDUC" in markdown(tables)


def test_a_pair_without_cells_prints_a_dash_not_nan():
    cfg = _tiny(methods=("uduc", "ensemble"))
    _, evals = plan_cells(cfg)
    rows = {k: {"key": k, "rewards": [12.0]} for k, c in evals.items() if c["spec"].method == "ensemble"}
    text = markdown(compute_tables(cfg, rows))
    pair_lines = [line for line in text.splitlines() if "uduc - ensemble" in line]
    assert pair_lines and all("nan" not in line and "| - | - |" in line for line in pair_lines)


def test_read_cells_drops_a_torn_line(tmp_path):
    path = tmp_path / "cells.jsonl"
    path.write_text('{"key": "a", "x": 1}\n{"key": "b"')
    assert list(read_cells(path)) == ["a"]
    assert list(read_cells(path, repair=True)) == ["a"] and path.read_text() == '{"key": "a", "x": 1}\n'
