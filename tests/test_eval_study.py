"""The walker_stand study of the sweep: the SAC references, nominal competence, the default and
study presets, paired statistics, the 10%-quantile reading, training curves and ``--report-only``."""

from __future__ import annotations

import importlib.metadata
import io
import json
import shutil

import numpy as np
import pytest
from tiny_settings import TINY_SWEEP_HYPERPARAMS

from sb3_uduc.evaluation.aggregate import (
    nominal_by_algo,
    nominal_table,
    robust_auc_table,
    seed_auc_table,
    seed_curve_table,
    summarize,
    training_curve_table,
)
from sb3_uduc.evaluation.algorithm_hyperparams import resolve_hyperparams, zoo_entry
from sb3_uduc.evaluation.algorithms import ALGORITHMS
from sb3_uduc.evaluation.cells import VERSIONED_PACKAGES
from sb3_uduc.evaluation.cli import build_parser, main
from sb3_uduc.evaluation.paired import bootstrap_mean_ci, paired_differences
from sb3_uduc.evaluation.plan import effective_hyperparams, make_plan
from sb3_uduc.evaluation.presets import PRESETS
from sb3_uduc.evaluation.report import compute_report, report_folder
from sb3_uduc.evaluation.report_context import context_from_rows, resolve_alt_quantile, resolve_threshold
from sb3_uduc.evaluation.report_tables import markdown_report
from sb3_uduc.evaluation.saved_models import detect_class, load_model
from sb3_uduc.evaluation.sweep import run_sweep
from sb3_uduc.evaluation.sweep_config import make_config

WALKER = "UDUC/WalkerStand-v0"
CARTPOLE = "UDUC/CartpoleBalance-v0"
REPORT_FILES = (
    "summary.csv",
    "robust_auc.csv",
    "robust_auc_seeds.csv",
    "seed_curves.csv",
    "paired.csv",
    "paired_standing.csv",
    "nominal.csv",
    "robust_auc.md",
    "training_curves.csv",
    "curves.png",
    "curves_seeds.png",
    "training_curves.png",
)
# A tiny model-based + SAC sweep on the cart-pole: 2 seeds of nll and sac, one parameter, 200 steps.
TINY_MB = {
    "algos": ("nll", "sac"),
    "params": ("pole_length",),
    "zoo_variant": "cpu",
    "timesteps": 200,
    "nominal_threshold": 30.0,
    "alt_quantile": 0.1,
    "hyperparams": TINY_SWEEP_HYPERPARAMS,
}


def _eval_rows(values, reward_fn, seeds=(0, 1, 2), episodes=4, algo="a", param="p"):
    """Hand-made evaluation rows: reward_fn(value, seed, episode) -> reward."""
    return [
        {
            "kind": "eval",
            "algo": algo,
            "seed": s,
            "param": param,
            "value": float(v),
            "env_id": f"X-{param}{v}",
            "episode_rewards": [float(reward_fn(v, s, e)) for e in range(episodes)],
        }
        for s in seeds
        for v in values
    ]


def _train_row(algo, seed, nominal=None, curve=None):
    row = {"kind": "train", "algo": algo, "seed": seed, "env_id": CARTPOLE}
    if nominal is not None:
        row["nominal_rewards"] = list(nominal)
    if curve is not None:
        row["train_curve"] = {"timesteps": list(curve), "rewards": [list(r) for r in curve.values()]}
    return row


# --------------------------------------------------------------- registry: the SAC references


def test_sac_is_fastsac_at_one_update_and_sac_utd_at_the_entrys():
    assert ALGORITHMS["sac"].class_path == ALGORITHMS["sac-utd"].class_path == "sb3_uduc.fast_sac:FastSAC"
    assert ALGORITHMS["sac"].label == "SAC" and not ALGORITHMS["sac"].model_based
    zoo = zoo_entry(WALKER, "cpu")
    sac, steps = resolve_hyperparams("sac", WALKER, "cpu")
    utd, _ = resolve_hyperparams("sac-utd", WALKER, "cpu")
    assert sac["gradient_steps"] == 1 and utd["gradient_steps"] == zoo["gradient_steps"] == 10
    for kwargs in (sac, utd):
        assert kwargs["ent_coef_lr"] == zoo["ent_coef_lr"]  # FastSAC keeps the temperature learning rate
        assert "model_loss" not in kwargs and "ensemble_size" not in kwargs
        assert kwargs["policy_kwargs"] == zoo["policy_kwargs"]
    assert steps == zoo["n_timesteps"]


def test_gradient_steps_override_applies_to_the_algorithms_that_take_it():
    cfg = make_config(
        "tiny", algos=("nll", "sac", "sac-utd"), zoo_variant="cpu", hyperparams={"gradient_steps": 3}
    )
    eff = effective_hyperparams(make_plan(cfg))
    assert eff["nll"]["gradient_steps"] == 3 and eff["sac-utd"]["gradient_steps"] == 3
    assert eff["sac"]["gradient_steps"] == 1  # fixed by the name
    with pytest.raises(ValueError, match="'gradient_steps' is fixed by the algorithm name"):
        make_config("tiny", algos=("sac",), hyperparams={"gradient_steps": 3})


def test_old_sb3_sac_zips_and_fastsac_zips_both_load():
    from stable_baselines3 import SAC

    from sb3_uduc.envs import make_env
    from sb3_uduc.fast_sac.fast_sac import FastSAC

    env = make_env(CARTPOLE)
    blobs = {}
    for cls in (SAC, FastSAC):
        stream = io.BytesIO()
        cls("MlpPolicy", env, policy_kwargs={"net_arch": [8]}, seed=0).save(stream)
        blobs[cls.__name__] = stream.getvalue()
    assert detect_class(blobs["SAC"]) == "stable_baselines3:SAC"
    assert detect_class(blobs["FastSAC"]) == "sb3_uduc.fast_sac:FastSAC"
    assert type(load_model("auto", blobs["FastSAC"])).__name__ == "FastSAC"
    old = load_model("sb3_uduc.fast_sac:FastSAC", blobs["SAC"])  # an older sweep's sac model, new registry
    obs, _ = env.reset(seed=0)
    ref = SAC.load(io.BytesIO(blobs["SAC"]), device="cpu")
    np.testing.assert_array_equal(
        old.predict(obs, deterministic=True)[0], ref.predict(obs, deterministic=True)[0]
    )


# ------------------------------------------------------------------------------- presets (points 2 and 3)


def test_default_preset_is_the_cpu_protocol_on_all_walker_parameters():
    cfg = make_config("default")
    plan = make_plan(cfg)
    assert cfg.algos == ("nll", "uduc", "sac") and cfg.zoo_variant == "cpu" and cfg.nominal_threshold == 600.0
    assert plan.params == ["thigh_length", "torso_length", "joint_damping", "contact_friction"]
    assert all(len(v) == cfg.grid_points for v in plan.grid.values())
    assert {p["timesteps"] for p in plan.train.values()} == {zoo_entry(WALKER, "cpu")["n_timesteps"]}
    assert cfg.train_eval_freq > 0 and cfg.nominal_episodes == 10


def test_default_cells_are_the_study_seed0_cells():
    # RESULTS.md and docs/sweep.md time the default by the study's seed-0 cells: that holds only while the
    # default's payloads are exactly the study's (same training and evaluation settings).
    default, study = make_plan(make_config("default")), make_plan(make_config("study"))
    assert set(default.train) == {"train/nll/0", "train/uduc/0", "train/sac/0"}
    for cells, study_cells in ((default.train, study.train), (default.evals, study.evals)):
        for key, payload in cells.items():
            assert json.dumps(payload, sort_keys=True, default=str) == json.dumps(
                study_cells[key], sort_keys=True, default=str
            ), key


def test_study_preset():
    cfg = make_config("study")
    plan = make_plan(cfg)
    assert cfg.algos == ("nll", "l2", "fdiv", "uduc", "sac") and cfg.seeds == (0, 1, 2)
    assert cfg.grid_points == 10 and cfg.episodes == 10 and cfg.zoo_variant == "cpu"
    assert cfg.nominal_threshold == 600.0 and cfg.alt_quantile == 0.1
    assert len(plan.train) == 15 and len(plan.evals) == 15 * 4 * 10
    assert plan.grid["joint_damping"][0] == pytest.approx(0.1) and plan.grid["joint_damping"][-1] == 10.0


def test_help_states_the_estimates_and_the_new_paths():
    text = " ".join(build_parser().format_help().split())
    for word in (
        "--config study",
        "about 50 min",
        "about 2.5 h",
        "about 5 h",
        "about 16 h",
        "estimate",
        "--report-only",
        "--quick",
        "headline",
    ):
        assert word in text, word
    assert set(PRESETS) >= {"default", "study", "paper", "tiny"}


# ---------------------------------------------- nominal competence: seeds that did not learn the task


def test_threshold_setting_resolves_per_task():
    assert resolve_threshold("auto", "walker_stand") == 600.0
    assert resolve_threshold("auto", "cartpole_balance") is None
    assert (
        resolve_threshold("none", "walker_stand") is None and resolve_threshold(250, "walker_walk") == 250.0
    )
    with pytest.raises(ValueError, match="nominal_threshold must be a return >= 0, 'auto'"):
        resolve_threshold("high", "walker_stand")
    assert make_config("tiny").nominal_threshold is None
    assert make_config("tiny", nominal_threshold=50).nominal_threshold == 50.0
    assert make_config("study", nominal_threshold="none").nominal_threshold is None


def test_yaml_config_sets_or_clears_the_threshold(tmp_path):
    path = tmp_path / "sweep.yml"
    path.write_text("base: default\nnominal_threshold: null\nalt_quantile: 0.1\n")
    cfg = make_config(str(path))
    assert cfg.nominal_threshold is None and cfg.alt_quantile == 0.1
    path.write_text("base: tiny\nnominal_threshold: 45\n")
    assert make_config(str(path)).nominal_threshold == 45.0


def test_flags_seeds_whose_nominal_median_is_below_the_threshold():
    rows = [
        _train_row("nll", 0, [700, 650, 10]),  # median 650: learned
        _train_row("nll", 1, [500, 590, 800]),  # median 590: below 600
        _train_row("sac", 0, [100, 100]),
        _train_row("uduc", 0),  # an older row without a nominal return: skipped
    ]
    table = nominal_table(rows, threshold=600.0, algo_order=["nll", "sac"])
    assert [(r["algo"], r["seed"], r["median"], r["below"]) for r in table] == [
        ("nll", 0, 650.0, False),
        ("nll", 1, 590.0, True),
        ("sac", 0, 100.0, True),
    ]
    by = nominal_by_algo(table)
    assert by["nll"] == {"median": 620.0, "min": 590.0, "max": 650.0, "n_seeds": 2, "n_below": 1}
    assert not any(r["below"] for r in nominal_table(rows, threshold=None))


def test_flag_appears_in_the_table_with_a_footnote():
    evals = _eval_rows([0.1, 0.7], lambda v, s, e: 500.0, seeds=(0, 1), algo="nll", param="thigh_length")
    evals = [{**r, "env_id": f"UDUC/WalkerStand-thigh{r['value']}-v0"} for r in evals]
    trains = [
        {**_train_row("nll", 0, [700.0] * 3), "env_id": WALKER},
        {**_train_row("nll", 1, [100.0] * 3), "env_id": WALKER},
    ]
    report = compute_report(evals + trains, context_from_rows(evals + trains))
    assert report.context.threshold == 600.0  # walker_stand's default
    assert report.auc[0]["nominal_below"] == 1 and report.auc[0]["nominal_seeds"] == 2
    md = markdown_report(report)
    assert "| MBPO | 400 (100-700) † 1/2 |" in md and "did not learn the nominal task" in md
    clean = compute_report(evals + trains, context_from_rows(evals + trains, threshold="none"))
    assert "†" not in markdown_report(clean)


# ------------------------------------------------------------- statistics: paired differences, quantiles


def test_bootstrap_is_deterministic_given_its_seed():
    d = np.random.default_rng(3).normal(size=5)
    assert bootstrap_mean_ci(d, 2000, seed=7) == bootstrap_mean_ci(d, 2000, seed=7)
    lo, hi = bootstrap_mean_ci(d, 2000, seed=7)
    assert lo < d.mean() < hi
    # two values: resample means are 0, 0.5, 1 with probabilities 1/4, 1/2, 1/4
    assert bootstrap_mean_ci([0.0, 1.0], 10_000, seed=0) == (0.0, 1.0)
    with pytest.raises(ValueError, match=">= 2 finite differences"):
        bootstrap_mean_ci([0.5])


def _seed_rows(aucs: dict[str, list[float]], param="p"):
    return [
        {"algo": a, "param": param, "seed": s, "n_values": 5, "robust_auc": v, "complete": True}
        for a, vals in aucs.items()
        for s, v in enumerate(vals)
    ]


def test_identical_seeds_give_a_zero_width_interval_at_zero():
    rows = _seed_rows({"nll": [0.31, 0.52, 0.44], "uduc": [0.31, 0.52, 0.44]})
    (r,) = paired_differences(rows, "nll", n_resamples=1000, seed=0)
    assert (r["algo"], r["baseline"], r["n_pairs"]) == ("uduc", "nll", 3)
    assert r["diff_mean"] == 0.0 and r["ci_lo"] == 0.0 and r["ci_hi"] == 0.0


def test_a_constant_shift_gives_that_shift():
    base = [0.31, 0.52, 0.44]
    rows = _seed_rows({"nll": base, "l2": [b + 0.05 for b in base], "sac": [b - 0.1 for b in base]})
    by = {r["algo"]: r for r in paired_differences(rows, "nll", n_resamples=1000, seed=0)}
    assert by["l2"]["diff_mean"] == pytest.approx(0.05)
    assert by["l2"]["ci_lo"] == pytest.approx(0.05) and by["l2"]["ci_hi"] == pytest.approx(0.05)
    assert by["sac"]["ci_lo"] == pytest.approx(-0.1) and by["sac"]["ci_hi"] == pytest.approx(-0.1)


def test_pairs_are_the_shared_seeds_and_one_pair_has_no_interval():
    rows = _seed_rows({"nll": [0.2, 0.4, 0.6], "uduc": [0.3]})  # uduc has seed 0 only
    (r,) = paired_differences(rows, "nll")
    assert r["n_pairs"] == 1 and r["diff_mean"] == pytest.approx(0.1) and np.isnan(r["ci_lo"])
    # the result of a group does not depend on the other groups
    mine = _seed_rows({"nll": [0.2, 0.4, 0.6], "l2": [0.25, 0.3, 0.9]})
    other = _seed_rows({"nll": [0.1, 0.2], "l2": [0.2, 0.5]}, param="q")
    (alone,) = paired_differences(mine, "nll")
    both = paired_differences(other + mine, "nll")
    assert [x for x in both if x["param"] == "p"] == [alone] and alone["ci_lo"] < alone["ci_hi"]


def test_spread_over_seeds_is_median_iqr_and_range_of_the_per_seed_auc():
    rows = _eval_rows([0.0, 1.0], lambda v, s, e: 100.0 * (s + 1), seeds=(0, 1, 2))  # per seed 0.1 0.2 0.3
    seed_rows = seed_auc_table(rows, 1000.0)
    assert [r["robust_auc"] for r in seed_rows] == pytest.approx([0.1, 0.2, 0.3])
    (r,) = robust_auc_table(rows, 1000.0)
    assert r["seed_median"] == pytest.approx(0.2) and r["seed_q25"] == pytest.approx(0.15)
    assert r["seed_q75"] == pytest.approx(0.25) and (r["seed_min"], r["seed_max"]) == pytest.approx(
        (0.1, 0.3)
    )


def test_quantile_option_uses_the_pooled_episodes():
    # 2 seeds x 5 episodes pooled per value: returns 0, 10, ..., 90; 10% quantile 9, median 45
    rows = _eval_rows([0.0, 1.0], lambda v, s, e: 10.0 * (5 * s + e), seeds=(0, 1), episodes=5)
    (r,) = robust_auc_table(rows, 100.0, alt_quantile=0.1)
    assert r["robust_auc"] == pytest.approx(0.45)  # the headline stays the median curve
    assert r["alt_quantile"] == 0.1 and r["robust_auc_alt"] == pytest.approx(0.09)
    assert "robust_auc_alt" not in robust_auc_table(rows, 100.0)[0]
    assert resolve_alt_quantile("none") is None
    with pytest.raises(ValueError, match=r"alt_quantile must be a quantile in \(0, 1\)"):
        resolve_alt_quantile(10)


def test_seed_curve_table_is_median_and_iqr_over_seeds_of_each_seeds_median():
    # seed s at value v: episodes [v + 10 s, v + 10 s, 1000]: each seed's median is v + 10 s, while the pooled
    # episodes' 75 % quantile is 1000 (the outlier episodes), not a seed's
    rows = _eval_rows([1.0, 2.0], lambda v, s, e: 1000.0 if e == 2 else v + 10.0 * s, episodes=3)
    table = seed_curve_table(rows)
    assert [(r["value"], r["n_seeds"], r["median"]) for r in table] == [(1.0, 3, 11.0), (2.0, 3, 12.0)]
    assert table[0]["q25"] == pytest.approx(6.0) and table[0]["q75"] == pytest.approx(16.0)
    assert summarize(rows)[0]["q75"] == pytest.approx(1000.0)


def test_training_curve_table_is_median_and_iqr_over_seeds_of_the_mean_return():
    rows = [
        _train_row("nll", s, curve={1000: [10.0 * s, 10.0 * s + 2.0], 2000: [100.0 + s, 100.0 + s]})
        for s in range(3)
    ]
    table = training_curve_table(rows)
    assert [(r["timesteps"], r["n_seeds"], r["median"]) for r in table] == [(1000, 3, 11.0), (2000, 3, 101.0)]
    assert table[0]["q25"] == pytest.approx(6.0) and table[0]["q75"] == pytest.approx(16.0)


# ------------------------------------------------------------------------ a tiny sweep, end to end (6, 7)


@pytest.fixture(scope="module")
def tiny_sweep(tmp_path_factory):
    out = tmp_path_factory.mktemp("study")
    cfg = make_config("tiny", **TINY_MB)
    result = run_sweep(cfg, out, backend="serial", progress=False)
    assert result.complete, result.failed
    return cfg, out, result


def test_training_cells_record_nominal_return_and_curve(tiny_sweep):
    cfg, out, _ = tiny_sweep
    rows = [json.loads(x) for x in (out / "cells.jsonl").read_text().splitlines()]
    trains = {(r["algo"], r["seed"]): r for r in rows if r["kind"] == "train"}
    assert set(trains) == {("nll", 0), ("nll", 1), ("sac", 0), ("sac", 1)}
    for row in trains.values():
        assert len(row["nominal_rewards"]) == cfg.nominal_episodes
        curve = row["train_curve"]
        assert curve["timesteps"] == [100, 200] and [len(r) for r in curve["rewards"]] == [1, 1]
        assert 0.0 <= row["eval_s"] <= row["wall_s"]
        versions = row["versions"]  # the install that computed it (cells of one study span sessions)
        assert set(versions) == set(VERSIONED_PACKAGES)
        assert versions["mujoco"] == importlib.metadata.version("mujoco") and versions["sb3-uduc"]
    # common random numbers: the same seeds for every algorithm of a training seed, other seeds per seed
    assert trains[("nll", 0)]["nominal_seed"] == trains[("sac", 0)]["nominal_seed"]
    assert trains[("nll", 0)]["train_curve"]["seed"] == trains[("sac", 0)]["train_curve"]["seed"]
    assert trains[("nll", 0)]["nominal_seed"] != trains[("nll", 1)]["nominal_seed"]
    assert trains[("sac", 0)]["kwargs"]["gradient_steps"] == 1


def test_sweep_writes_paired_nominal_and_curve_outputs(tiny_sweep):
    _, out, result = tiny_sweep
    for name in REPORT_FILES:
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    paired = (out / "paired.csv").read_text().splitlines()
    assert paired[0].startswith("algo,baseline,param,n_pairs,diff_mean") and paired[1].startswith(
        "sac,nll,pole_length,2,"
    )
    assert result.report is not None and {r["algo"] for r in result.report.nominal} == {"nll", "sac"}
    standing = (out / "paired_standing.csv").read_text().splitlines()
    assert standing[0].startswith("algo,baseline,param,threshold,n_standing_algo") and standing[1].startswith(
        "sac,nll,pole_length,30,"
    )
    header = (out / "robust_auc.csv").read_text().splitlines()[0].split(",")
    assert {"nominal_median", "nominal_below", "seed_median", "robust_auc_alt"} <= set(header)
    md = (out / "robust_auc.md").read_text()
    assert "Paired Robust-AUC difference to MBPO" in md and "10% quantile curve" in md and "coarse" in md


def test_report_from_cells_jsonl_alone_matches_the_sweep(tiny_sweep, tmp_path):
    cfg, out, _ = tiny_sweep
    shutil.copy(out / "cells.jsonl", tmp_path / "cells.jsonl")  # no sweep.json, no models
    report, files = report_folder(tmp_path, threshold=cfg.nominal_threshold, alt_quantile=cfg.alt_quantile)
    optional = {"rliable.csv", "performance_profile.png"}  # with the [stats] extra
    assert sorted(f.name for f in files if f.name not in optional) == sorted(REPORT_FILES)
    assert report.context.threshold == 30.0
    for name in REPORT_FILES:
        assert (tmp_path / name).read_bytes() == (out / name).read_bytes(), name
    # with the folder's sweep.json the report settings come from it: the same files again
    before = {name: (out / name).read_bytes() for name in REPORT_FILES}
    report_folder(out)
    assert {name: (out / name).read_bytes() for name in REPORT_FILES} == before


def test_report_only_cli(tiny_sweep, tmp_path, capsys):
    _, out, _ = tiny_sweep
    before = (out / "robust_auc.csv").read_bytes()
    assert main(["--report-only", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert (
        "Robust-AUC" in text and "paired Robust-AUC difference to MBPO" in text and "recomputed from" in text
    )
    assert (out / "robust_auc.csv").read_bytes() == before
    assert main(["--report-only"]) == 2 and "needs --out" in capsys.readouterr().out
    assert main(["--report-only", "--out", str(tmp_path)]) == 2
    assert "no such file" in " ".join(capsys.readouterr().out.split())


def test_old_results_without_nominal_rows_still_report(tmp_path):
    rows = _eval_rows([0.3, 3.0], lambda v, s, e: 50.0, seeds=(0,), algo="sac", param="pole_length")
    rows = [{**r, "env_id": f"{CARTPOLE[:-3]}-length{r['value']:g}-v0"} for r in rows]
    rows.append(
        {"kind": "train", "algo": "sac", "seed": 0, "env_id": CARTPOLE, "kwargs": {}, "timesteps": 10}
    )
    (tmp_path / "cells.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    report, files = report_folder(tmp_path)
    assert report.auc[0]["robust_auc"] == pytest.approx(0.5) and not report.nominal and not report.curves
    assert "training_curves.png" not in {f.name for f in files}
    assert "| SAC | - | **0.500** |" in (tmp_path / "robust_auc.md").read_text()


def test_quick_is_the_tiny_smoke_test(tmp_path, capsys):
    argv = ["--quick", "--backend", "serial", "--no-progress", "--seeds", "1", "--params", "mass"]
    assert main([*argv, "--episodes", "1", "--out", str(tmp_path)]) == 0
    assert json.loads((tmp_path / "sweep.json").read_text())["config"]["preset"] == "tiny"
    assert "nominal return" in capsys.readouterr().out


def test_flagged_algorithms_are_marked_in_the_testing_curves(tmp_path, monkeypatch):
    from sb3_uduc.evaluation import plots

    figures = []
    monkeypatch.setattr(plots, "_save", lambda fig, path: figures.append(fig) or path)
    summary = [
        {"algo": a, "param": "p", "value": v, "median": 50.0, "q25": 40.0, "q75": 60.0}
        for a in ("nll", "uduc", "sac")
        for v in (0.0, 1.0)
    ]
    auc = [
        {"algo": "nll", "param": "p", "robust_auc": 0.5, "nominal_below": 0, "nominal_seeds": 3},
        {"algo": "uduc", "param": "p", "robust_auc": 0.5, "nominal_below": 1, "nominal_seeds": 3},
        {"algo": "sac", "param": "p", "robust_auc": 0.5, "nominal_below": 3, "nominal_seeds": 3},
    ]
    plots.plot_testing_curves(summary, auc, tmp_path / "c.png", nominal={"p": 0.5}, threshold=600.0)
    (fig,) = figures
    lines = fig.axes[0].get_lines()[:3]
    labels = [line.get_label() for line in lines]
    assert labels[0] == "nll (0.500)"
    assert "did not learn the nominal task (1/3 seeds < 600)" in labels[1]
    assert "(3/3 seeds < 600)" in labels[2]
    assert [line.get_linestyle() for line in lines] == ["-", "--", ":"]
    assert any("did not learn the nominal task" in " ".join(t.get_text().split()) for t in fig.texts)


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--nominal-threshold", "high"], "nominal_threshold must be a return >= 0"),
        (["--alt-quantile", "2"], "alt_quantile must be a quantile in (0, 1)"),
        (["--train-eval-freq", "-5"], "train_eval_freq must be an integer >= 0"),
    ],
)
def test_bad_report_settings_are_one_clear_error(argv, message, tmp_path, capsys):
    assert main(["--quick", "--backend", "serial", "--no-progress", "--out", str(tmp_path), *argv]) == 2
    out = " ".join(capsys.readouterr().out.split())
    assert "error:" in out and message in out
    assert not (tmp_path / "cells.jsonl").exists()
