"""Domain-randomization learners of the sweep (sac-dr, nll-dr, uduc-dr): their ranges, training, report rows."""

from __future__ import annotations

import json
import math
import shutil

import numpy as np
import pytest

from sb3_uduc.envs import RandomizedEnv, get_task
from sb3_uduc.envs.randomized.dr_ranges import (
    DR_RANGE_NAMES,
    NAMED_DR_RANGES,
    DRRangeError,
    dr_grid_coverage,
    parse_dr_items,
    resolve_dr_ranges,
)
from sb3_uduc.evaluation.algorithm_hyperparams import resolve_hyperparams
from sb3_uduc.evaluation.algorithms import ALGORITHMS, RANDOMIZED_ALGORITHMS
from sb3_uduc.evaluation.cli import main
from sb3_uduc.evaluation.episodes import make_eval_env, make_train_env
from sb3_uduc.evaluation.plan import make_plan, sweep_fingerprint
from sb3_uduc.evaluation.presets import PRESET_ESTIMATES, PRESETS
from sb3_uduc.evaluation.report import compute_report, report_folder
from sb3_uduc.evaluation.report_context import (
    EXTRA_PAIRS,
    ReportContext,
    context_from_rows,
    paired_baseline,
    task_grid,
)
from sb3_uduc.evaluation.report_tables import markdown_report
from sb3_uduc.evaluation.results_folder import SweepMismatchError
from sb3_uduc.evaluation.sweep import run_sweep
from sb3_uduc.evaluation.sweep_config import make_config

WALKER = "UDUC/WalkerStand-v0"
CARTPOLE = "UDUC/CartpoleBalance-v0"
CARTPOLE_NARROW = {"pole_mass": [0.05, 3.37, "log"], "pole_length": [0.55, 1.45, "uniform"]}
# A seconds-long sweep: SAC and SAC+DR on the cart-pole, one parameter, 200 steps.
TINY_DR = {"algos": ("sac", "sac-dr"), "params": ("pole_length",), "seeds": (0,), "episodes": 1}


# ------------------------------------------------------------------------------------------ registry


@pytest.mark.parametrize(
    ("name", "twin", "label"),
    [("sac-dr", "sac", "SAC+DR"), ("nll-dr", "nll", "MBPO+DR"), ("uduc-dr", "uduc", "MBPO+UDUC+DR")],
)
def test_dr_algorithms_are_their_twins_trained_on_the_randomized_task(name, twin, label):
    spec, base = ALGORITHMS[name], ALGORITHMS[twin]
    assert spec.label == label and spec.randomized and not base.randomized
    assert (spec.class_path, dict(spec.fixed_kwargs), spec.model_based) == (
        base.class_path,
        dict(base.fixed_kwargs),
        base.model_based,
    )
    # the same zoo entry (no new hyperparameters)
    assert resolve_hyperparams(name, WALKER, "cpu") == resolve_hyperparams(twin, WALKER, "cpu")
    assert name in RANDOMIZED_ALGORITHMS


def test_dr_algorithms_are_listed_and_accepted_on_the_command_line(capsys):
    assert main(["--list"]) == 0
    text = capsys.readouterr().out
    for word in ("sac-dr", "nll-dr", "uduc-dr", "MBPO+UDUC+DR", "logU(0.1, 3.4)", "U(0.125, 0.325)"):
        assert word in text, word
    assert main(["--algos", "sac", "ppo-dr"]) == 2
    assert "sac-dr" in capsys.readouterr().out  # the valid names list them


# ------------------------------------------------------------------------------------------ named ranges


@pytest.mark.parametrize("task", ["walker_stand", "walker_walk", "cartpole_balance"])
def test_named_ranges_randomize_every_parameter_narrow_around_nominal_wide_is_table_1(task):
    spec = get_task(task)
    narrow, wide = (resolve_dr_ranges(spec, n) for n in DR_RANGE_NAMES)
    assert list(narrow) == list(wide) == list(spec.params)  # classic DR: all parameters at once
    for name, p in spec.params.items():
        lo, hi, dist = narrow[name]
        t_lo, t_hi = p.test_range
        assert t_lo <= lo <= p.nominal <= hi <= t_hi
        assert (hi - lo) / (t_hi - t_lo) == pytest.approx(1 / 3, abs=0.02)  # a third of the test range
        assert wide[name][:2] == [t_lo, t_hi] and wide[name][2] == dist
    log = {n for n, r in narrow.items() if r[2] == "log"}
    assert log == ({"joint_damping"} if spec.domain == "walker" else {"pole_mass"})


def test_the_documented_narrow_numbers_and_their_grid_coverage():
    walker = get_task("walker_stand")
    assert resolve_dr_ranges(walker, "narrow") == {
        "thigh_length": [0.125, 0.325, "uniform"],
        "torso_length": [0.2, 0.4, "uniform"],
        "joint_damping": [0.1, 3.4, "log"],
        "contact_friction": [0.37, 1.03, "uniform"],
    }
    grid = task_grid(walker, [], 10)
    assert dr_grid_coverage(resolve_dr_ranges(walker, "narrow"), grid) == {
        "thigh_length": 3,
        "torso_length": 3,
        "joint_damping": 4,
        "contact_friction": 3,
    }
    assert set(dr_grid_coverage(resolve_dr_ranges(walker, "wide"), grid).values()) == {10}
    assert resolve_dr_ranges("cartpole_balance", "narrow") == CARTPOLE_NARROW
    assert set(NAMED_DR_RANGES) == {"walker", "cartpole"}


@pytest.mark.parametrize(
    ("value", "message"),
    [
        ("medium", "unknown DR range name 'medium'; valid names: narrow, wide"),
        ({"thigh": (0.4, 0.2)}, "inverted range"),
        ({"thig": (0.1, 0.2)}, "did you mean 'thigh'?; valid parameters: thigh_length"),
        ({"damping": (0.0, 1.0, "log")}, "log-uniform range needs lo > 0"),
        ({"friction": (0.1, 1.0, "normal")}, "unknown distribution 'normal'"),
        ({"thigh": (-0.1, 0.2)}, "must be > 0"),
        (3, "must be a range name (narrow, wide) or a mapping"),
    ],
)
def test_bad_ranges_are_one_clear_error(value, message):
    with pytest.raises(DRRangeError, match="dr_ranges") as info:
        resolve_dr_ranges("walker_stand", value)
    assert message in str(info.value)


def test_tasks_without_named_ranges_need_explicit_ones():
    with pytest.raises(DRRangeError, match=r"no named DR ranges for HumanoidWalk.*walker_stand"):
        resolve_dr_ranges("humanoid_walk", "narrow")
    assert resolve_dr_ranges("humanoid_walk", {"head": (0.05, 0.13)}) == {
        "head_size": [0.05, 0.13, "uniform"]
    }


def test_command_line_items():
    assert parse_dr_items(["wide"]) == "wide"
    assert parse_dr_items(["thigh=0.15:0.4", "damping=0.1:3.4:log"]) == {
        "thigh": (0.15, 0.4),
        "damping": (0.1, 3.4, "log"),
    }
    for bad, message in (
        (["thigh=0.1"], "PARAM=LO:HI"),
        (["thigh=a:b"], "must be numbers"),
        (["thigh=0.1:0.2", "thigh=0.1:0.3"], "given twice"),
        (["narrow", "thigh=0.1:0.2"], "PARAM=LO:HI"),
    ):
        with pytest.raises(DRRangeError, match=message):
            parse_dr_items(bad)


# ------------------------------------------------------------------------------------------ the setting


def test_dr_preset_and_its_estimate():
    cfg = make_config("dr")
    assert cfg.algos == ("sac", "sac-dr", "nll", "nll-dr", "uduc", "uduc-dr") and cfg.seeds == (0, 1, 2)
    assert cfg.dr_ranges == "narrow" and cfg.randomized_algos == ("sac-dr", "nll-dr", "uduc-dr")
    study = PRESETS["study"]
    for key in ("task", "episodes", "grid_points", "zoo_variant", "train_eval_freq", "train_eval_episodes"):
        assert PRESETS["dr"][key] == study[key], key
    assert "about 5 h" in PRESET_ESTIMATES["dr"] and "estimate" in PRESET_ESTIMATES["dr"]


def test_setting_is_checked_before_anything_runs(tmp_path, capsys):
    with pytest.raises(DRRangeError, match="unknown DR range name"):
        make_config("tiny", algos=("sac",), dr_ranges="medium")  # a typo, even when unused
    with pytest.raises(DRRangeError, match="inverted range"):
        make_config("tiny", algos=("sac-dr",), dr_ranges={"length": (2.0, 1.0)})
    with pytest.raises(DRRangeError, match="no named DR ranges for HumanoidWalk"):
        make_config("tiny", task="humanoid_walk", algos=("sac-dr",))
    assert make_config("tiny", task="humanoid_walk", algos=("sac",)).dr_ranges == "narrow"  # unused: fine
    out = tmp_path / "never"
    assert main(["--quick", "--algos", "sac-dr", "--dr-ranges", "length=3:1", "--out", str(out)]) == 2
    assert "inverted range" in capsys.readouterr().out and not out.exists()


def test_a_sweep_config_file_sets_the_ranges(tmp_path):
    path = tmp_path / "dr.yml"
    path.write_text("base: dr\ndr_ranges:\n  thigh: [0.15, 0.4]\n  joint_damping: [0.1, 3.4, log]\n")
    cfg = make_config(str(path))
    assert cfg.algos == PRESETS["dr"]["algos"]
    assert cfg.dr_ranges == {"thigh_length": [0.15, 0.4, "uniform"], "joint_damping": [0.1, 3.4, "log"]}
    path.write_text("base: dr\ndr_ranges: wide\n")
    assert make_plan(make_config(str(path))).dr_ranges == resolve_dr_ranges("walker_stand", "wide")


def test_fingerprint_has_the_resolved_ranges_only_with_dr_algorithms():
    nominal = sweep_fingerprint(make_plan(make_config("tiny", algos=("sac",))))
    assert "dr_ranges" not in nominal  # unchanged fingerprints (and default folders) of existing sweeps
    narrow = sweep_fingerprint(make_plan(make_config("tiny", algos=("sac", "sac-dr"))))
    assert narrow == {**nominal, "dr_ranges": CARTPOLE_NARROW}
    wide = sweep_fingerprint(make_plan(make_config("tiny", algos=("sac-dr",), dr_ranges="wide")))
    assert wide["dr_ranges"] != narrow["dr_ranges"]
    # the same numbers given explicitly (short names, tuples) are the same setting
    explicit = make_config(
        "tiny", algos=("sac-dr",), dr_ranges={"length": (0.55, 1.45), "mass": (0.05, 3.37, "log")}
    )
    assert explicit.dr_ranges == CARTPOLE_NARROW
    assert sweep_fingerprint(make_plan(explicit)) == narrow


def test_plan_trains_dr_algorithms_randomized_and_tests_every_algorithm_alike():
    plan = make_plan(make_config("tiny", algos=("sac", "sac-dr")))
    assert plan.dr_ranges == CARTPOLE_NARROW
    sac, dr = plan.train["train/sac/0"], plan.train["train/sac-dr/0"]
    assert "randomize" not in sac and dr["randomize"] == CARTPOLE_NARROW
    assert dr["env_id"] == sac["env_id"] == CARTPOLE  # nominal return and curve on the nominal env
    assert {k: v for k, v in dr.items() if k not in ("algo", "randomize", "model_relpath")} == {
        k: v for k, v in sac.items() if k not in ("algo", "model_relpath")
    }
    for key, payload in plan.evals.items():
        if payload["algo"] == "sac-dr":
            twin = plan.evals[key.replace("/sac-dr/", "/sac/")]
            assert (payload["env_id"], payload["eval_seed"]) == (twin["env_id"], twin["eval_seed"])


def test_dr_training_env_is_randomized_and_evaluation_env_is_not():
    ranges = resolve_dr_ranges("walker_stand", "narrow")
    env = make_train_env(WALKER, ranges)
    try:
        assert isinstance(env.env, RandomizedEnv)
        assert {n: [r.lo, r.hi, r.distribution] for n, r in env.env.ranges.items()} == ranges
        _, info = env.reset(seed=0)
        assert all(ranges[n][0] <= info["params"][n] <= ranges[n][1] for n in ranges)
    finally:
        env.close()
    for vec in (make_eval_env(WALKER), make_train_env(WALKER)):
        try:
            inner = vec.envs[0] if hasattr(vec, "envs") else vec
            assert not isinstance(inner.env, RandomizedEnv) and not isinstance(inner, RandomizedEnv)
        finally:
            vec.close()


# ------------------------------------------------------------------------------------------ a tiny sweep


@pytest.fixture(scope="module")
def dr_sweep(tmp_path_factory):
    """The tiny SAC + SAC+DR sweep, with every ``make_env`` call of the cells recorded."""
    import sb3_uduc.envs as envs

    calls: list[tuple[str, object]] = []
    original = envs.make_env
    depth = [0]

    def spy(env_id, *, randomize=None, **kwargs):
        if depth[0] == 0:  # not the base env a RandomizedEnv builds
            calls.append((env_id, randomize))
        depth[0] += 1
        try:
            return original(env_id, randomize=randomize, **kwargs)
        finally:
            depth[0] -= 1

    envs.make_env = spy
    try:
        out = tmp_path_factory.mktemp("dr")
        cfg = make_config("tiny", **TINY_DR)
        result = run_sweep(cfg, out, backend="serial", progress=False)
    finally:
        envs.make_env = original
    assert result.complete, result.failed
    return cfg, out, result, calls


def test_only_the_dr_training_env_is_randomized(dr_sweep):
    _, _, _, calls = dr_sweep
    randomized = [c for c in calls if c[1] is not None]
    # one training env of sac-dr; sac's training env, both nominal evaluations, both training curves and
    # every evaluation cell are plain envs
    assert len(randomized) == 1 and randomized[0][0] == CARTPOLE
    assert {k: tuple(v) for k, v in CARTPOLE_NARROW.items()} == randomized[0][1]
    assert len(calls) - 1 == 1 + 2 + 2 + 2 * 2  # sac train, nominal x2, curves x2, 2 values x 2 models


def test_cells_record_the_dr_range(dr_sweep):
    _, out, result, _ = dr_sweep
    rows = [json.loads(x) for x in (out / "cells.jsonl").read_text().splitlines()]
    trains = {r["algo"]: r for r in rows if r["kind"] == "train"}
    assert trains["sac-dr"]["randomize"] == CARTPOLE_NARROW and "randomize" not in trains["sac"]
    assert trains["sac-dr"]["env_id"] == CARTPOLE and len(trains["sac-dr"]["nominal_rewards"]) == 2
    assert trains["sac-dr"]["train_curve"]["timesteps"] == [100, 200]
    assert json.loads((out / "sweep.json").read_text())["fingerprint"]["dr_ranges"] == CARTPOLE_NARROW
    md = (out / "robust_auc.md").read_text()
    assert "| SAC+DR |" in md and "pole_mass logU(0.05, 3.37), pole_length U(0.55, 1.45)" in md
    assert result.labels["sac-dr"] == "SAC+DR"


def test_report_from_the_cells_alone_matches(dr_sweep, tmp_path):
    cfg, out, _, _ = dr_sweep
    shutil.copy(out / "cells.jsonl", tmp_path / "cells.jsonl")
    _, files = report_folder(tmp_path, threshold=cfg.nominal_threshold, alt_quantile="none")
    for f in files:
        assert f.read_bytes() == (out / f.name).read_bytes(), f.name


def test_folder_refuses_other_dr_ranges_but_accepts_dr_cells_next_to_nominal_ones(dr_sweep, tmp_path):
    _, out, _, _ = dr_sweep
    with pytest.raises(SweepMismatchError, match="dr_ranges"):
        run_sweep(make_config("tiny", **TINY_DR, dr_ranges="wide"), out, backend="serial", progress=False)
    # a folder with nominal cells only (e.g. a finished study) takes DR learners: its cells are reused
    folder = tmp_path / "nominal"
    folder.mkdir()
    (folder / "models").mkdir()
    lines = [x for x in (out / "cells.jsonl").read_text().splitlines() if '"algo":"sac"' in x]
    (folder / "cells.jsonl").write_text("\n".join(lines) + "\n")
    shutil.copy(out / "models" / "sac-seed0.zip", folder / "models")
    meta = json.loads((out / "sweep.json").read_text())
    del meta["fingerprint"]["dr_ranges"]
    (folder / "sweep.json").write_text(json.dumps(meta))
    wide = make_config("tiny", **{**TINY_DR, "algos": ("sac", "sac-dr")}, dr_ranges="wide")
    result = run_sweep(wide, folder, backend="serial", progress=False)
    assert result.complete and result.n_ran == 1 + 2  # sac-dr training + its 2 evaluation cells only
    assert json.loads((folder / "sweep.json").read_text())["fingerprint"]["dr_ranges"]["pole_mass"] == [
        0.05,
        10.0,
        "log",
    ]
    # a later sweep without DR learners keeps the folder's ranges on record
    run_sweep(make_config("tiny", **{**TINY_DR, "algos": ("sac",)}), folder, backend="serial", progress=False)
    assert "dr_ranges" in json.loads((folder / "sweep.json").read_text())["fingerprint"]


# ------------------------------------------------------------------------------------------ paired report


def _rows(aucs: dict[str, list[float]]):
    """Eval rows on two cart-pole lengths whose per-seed Robust-AUC is ``aucs[algo][seed]`` (flat curves)."""
    task = get_task("cartpole_balance")
    rows = []
    for algo, per_seed in aucs.items():
        for seed, auc in enumerate(per_seed):
            for value in (0.3, 3.0):
                rows.append(
                    {
                        "kind": "eval",
                        "algo": algo,
                        "seed": seed,
                        "param": "pole_length",
                        "value": value,
                        "env_id": f"UDUC/CartpoleBalance-length{value:g}-v0",
                        "episode_rewards": [auc * task.max_episode_reward] * 2,
                    }
                )
    return task, rows


def test_paired_report_adds_the_dr_comparison_pairs():
    aucs = {
        "nll": [0.5, 0.5, 0.5],
        "uduc": [0.6, 0.7, 0.8],
        "sac-dr": [0.4, 0.4, 0.4],
        "nll-dr": [0.55, 0.55, 0.55],
        "uduc-dr": [0.75, 0.75, 0.75],
    }
    task, rows = _rows(aucs)
    algos = ["nll", "uduc", "nll-dr", "uduc-dr", "sac-dr"]
    ctx = ReportContext(
        task=task,
        nominal={"pole_length": 1.0},
        grid={"pole_length": [0.3, 3.0]},
        labels={a: ALGORITHMS[a].label for a in algos},
        algos=algos,
        params=["pole_length"],
        n_resamples=200,
        dr_ranges=CARTPOLE_NARROW,
    )
    report = compute_report(rows, ctx)
    diffs = {(r["algo"], r["baseline"]): r["diff_mean"] for r in report.paired}
    expected = {
        ("uduc", "nll"): 0.2,
        ("nll-dr", "nll"): 0.05,
        ("uduc-dr", "nll"): 0.25,
        ("sac-dr", "nll"): -0.1,
        ("uduc-dr", "nll-dr"): 0.2,
        ("uduc-dr", "sac-dr"): 0.35,
        ("uduc", "nll-dr"): 0.15,
        ("uduc", "sac-dr"): 0.3,
        ("uduc-dr", "uduc"): 0.05,
    }
    dr_pairs = {(a, b) for a, b in EXTRA_PAIRS if a in algos and b in algos and "-dr" in a + b}
    assert diffs.keys() == expected.keys() and dr_pairs <= diffs.keys()  # no l2 / fdiv here: no uduc - l2
    for key, value in expected.items():
        assert math.isclose(diffs[key], value, abs_tol=1e-3), key
    md = markdown_report(report)
    assert "### Paired Robust-AUC difference to MBPO" in md
    assert "### Further paired Robust-AUC differences (UDUC against L2 / FDIV, domain randomization)" in md
    assert "| MBPO+UDUC+DR - MBPO+DR | +0.200" in md and "| MBPO+UDUC - SAC+DR | +0.300" in md


def test_pairs_need_both_algorithms():
    task, rows = _rows({"nll": [0.5, 0.5], "uduc": [0.6, 0.6]})
    ctx = ReportContext(
        task, {"pole_length": 1.0}, None, {}, ["nll", "uduc"], ["pole_length"], n_resamples=50
    )
    report = compute_report(rows, ctx)
    assert [(r["algo"], r["baseline"]) for r in report.paired] == [("uduc", "nll")]
    assert np.isclose(report.paired[0]["diff_mean"], 0.1)


def test_other_learners_are_paired_with_their_own_mbpo():
    aucs = {
        "nll": [0.5, 0.5],
        "uduc": [0.6, 0.7],
        "sac": [0.4, 0.4],
        "uduc-dr": [0.55, 0.55],
        "td3-nll": [0.3, 0.4],
        "td3-uduc": [0.45, 0.45],
        "td3": [0.2, 0.2],
        "tqc-nll": [0.6, 0.6],
        "tqc-fdiv": [0.7, 0.7],
    }
    _, rows = _rows(aucs)
    report = compute_report(rows, context_from_rows(rows))
    diffs = {(r["algo"], r["baseline"]): r["diff_mean"] for r in report.paired}
    expected = {
        ("uduc", "nll"): 0.15,
        ("sac", "nll"): -0.1,
        ("uduc-dr", "nll"): 0.05,  # the DR learners are SAC-based: against MBPO, as before
        ("td3-uduc", "td3-nll"): 0.1,
        ("td3", "td3-nll"): -0.15,
        ("tqc-fdiv", "tqc-nll"): 0.1,
        ("uduc-dr", "uduc"): -0.1,  # a further pair: what DR does for MBPO+UDUC
    }
    assert diffs.keys() == expected.keys()  # no td3-nll - nll: each learner's MBPO is its own reference
    for key, value in expected.items():
        assert math.isclose(diffs[key], value, abs_tol=1e-9), key
    md = markdown_report(report)
    assert "### Paired Robust-AUC difference to the same learner's MBPO\n" in md
    assert "| MBPO-TD3+UDUC - MBPO-TD3 | +0.100" in md and "| TD3 - MBPO-TD3 | -0.150" in md
    assert "| MBPO-TQC+FDIV - MBPO-TQC | +0.100" in md and "| MBPO+UDUC - MBPO | +0.150" in md
    # a sweep of one other learner names its MBPO
    td3 = [r for r in rows if r["algo"].startswith("td3")]
    assert "### Paired Robust-AUC difference to MBPO-TD3\n" in markdown_report(
        compute_report(td3, context_from_rows(td3))
    )
    # without its own learner's MBPO an algorithm has no paired difference (not one to SAC's MBPO)
    no_td3_nll = [r for r in rows if r["algo"] != "td3-nll"]
    report = compute_report(no_td3_nll, context_from_rows(no_td3_nll))
    assert {r["algo"] for r in report.paired} == {"uduc", "sac", "uduc-dr", "tqc-fdiv"}
    assert paired_baseline("crossq-l2") == "crossq-nll" and paired_baseline("crossq") == "crossq-nll"
    assert paired_baseline("sac-dr") == paired_baseline("sac-utd") == paired_baseline("model") == "nll"
