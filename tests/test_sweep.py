"""The robustness sweep: aggregation, JSONL store, errors, end-to-end runs, resume, backends."""

from __future__ import annotations

import importlib.util
import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from tiny_settings import TINY_SWEEP_HYPERPARAMS

from sb3_uduc.envs import EnvSpecError
from sb3_uduc.evaluation.aggregate import aggregate, robust_auc_table, summarize
from sb3_uduc.evaluation.algorithm_hyperparams import resolve_hyperparams, zoo_entry
from sb3_uduc.evaluation.algorithms import ALGORITHMS, UnknownAlgorithmError
from sb3_uduc.evaluation.cell_store import CellStore, cell_key
from sb3_uduc.evaluation.csv_format import format_csv
from sb3_uduc.evaluation.episodes import eval_seed
from sb3_uduc.evaluation.plan import make_plan
from sb3_uduc.evaluation.presets import UnknownPresetError
from sb3_uduc.evaluation.results_folder import SweepLockedError, SweepMismatchError
from sb3_uduc.evaluation.sweep import run_sweep
from sb3_uduc.evaluation.sweep_config import make_config

OUTPUT_FILES = ("summary.csv", "robust_auc.csv", "curves.png")


def _rows(values, reward_fn, seeds=(0, 1), episodes=3, algo="a", param="p"):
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


# ----------------------------------------------------------------------------------------- aggregation


def test_constant_curve_gives_its_normalized_value():
    values = np.linspace(0.1, 0.7, 7)
    _, auc = aggregate(_rows(values, lambda v, s, e: 250.0), max_reward=1000.0)
    (row,) = auc
    assert row["robust_auc"] == pytest.approx(0.25)
    assert row["seed_mean"] == pytest.approx(0.25) and row["seed_std"] == pytest.approx(0.0)
    assert row["complete"] and row["n_values"] == 7 and row["n_seeds"] == 2


def test_linear_curve_gives_known_area():
    lo, hi, slope = 0.1, 10.0, 80.0
    values = np.linspace(lo, hi, 5)
    _, auc = aggregate(_rows(values, lambda v, s, e: slope * v), max_reward=1000.0)
    # area under slope*v over [lo, hi] / (width * max_reward); trapezoid is exact for a line
    expected = slope * (hi**2 - lo**2) / 2 / ((hi - lo) * 1000.0)
    assert auc[0]["robust_auc"] == pytest.approx(expected)


def test_median_pools_episodes_of_all_seeds_and_spread_is_over_seeds():
    values = [0.0, 1.0]
    # seed 0 always 100, seed 1 always 300 -> pooled median 200 at both values; per-seed AUCs 0.1 and 0.3
    rows = _rows(values, lambda v, s, e: 100.0 + 200.0 * s, episodes=4)
    summary, auc = aggregate(rows, max_reward=1000.0)
    assert [r["median"] for r in summary] == [200.0, 200.0]
    assert summary[0]["q25"] == pytest.approx(100.0) and summary[0]["q75"] == pytest.approx(300.0)
    assert summary[0]["n_episodes"] == 8 and summary[0]["n_seeds"] == 2
    assert auc[0]["robust_auc"] == pytest.approx(0.2)
    assert auc[0]["seed_min"] == pytest.approx(0.1) and auc[0]["seed_max"] == pytest.approx(0.3)
    assert auc[0]["seed_std"] == pytest.approx(0.1)


def test_median_is_robust_to_one_outlier_episode():
    rows = _rows([0.0, 1.0], lambda v, s, e: 1000.0 if e == 0 else 0.0, seeds=(0,), episodes=5)
    assert robust_auc_table(rows, max_reward=1000.0)[0]["robust_auc"] == pytest.approx(0.0)


def test_incomplete_group_is_flagged():
    rows = _rows([0.0, 1.0], lambda v, s, e: 10.0)
    auc = robust_auc_table(rows, 100.0, grid={"p": [0.0, 0.5, 1.0]})
    assert not auc[0]["complete"]
    assert robust_auc_table(rows, 100.0, grid={"p": [0.0, 1.0]})[0]["complete"]


def test_tables_are_sorted_and_formatted_deterministically():
    rows = _rows([1.0, 0.0], lambda v, s, e: 10.0 * v + e, algo="b") + _rows([0.0, 1.0], lambda v, s, e: 5.0)
    shuffled = list(reversed(rows))
    a = format_csv(summarize(rows, algo_order=["b", "a"]), ["algo", "value", "median"])
    b = format_csv(summarize(shuffled, algo_order=["b", "a"]), ["algo", "value", "median"])
    assert a == b
    assert a.splitlines() == ["algo,value,median", "b,0,1.00", "b,1,11.00", "a,0,5.00", "a,1,5.00"]


def test_eval_seed_is_shared_across_algorithms_and_differs_across_cells():
    seeds = {eval_seed(0, s, p, v) for s in range(2) for p in range(3) for v in range(5)}
    assert len(seeds) == 30
    assert eval_seed(0, 1, 2, 3) == eval_seed(0, 1, 2, 3)


# ------------------------------------------------------------------------------------------------ store


def test_cell_store_drops_torn_last_line_and_ignores_duplicates(tmp_path):
    path = tmp_path / "cells.jsonl"
    store = CellStore(path)
    row = {"kind": "train", "algo": "sac", "seed": 0, "x": 1}
    store.append(row)
    store.append({**row, "x": 2})  # same key: ignored
    with open(path, "a") as fh:
        fh.write('{"kind": "eval", "algo": "sac", "se')  # a write cut by a kill
    reopened = CellStore(path)
    assert reopened.repaired
    assert len(reopened) == 1 and reopened.rows[cell_key(row)]["x"] == 1
    assert path.read_text().endswith("\n")
    reopened.append({"kind": "train", "algo": "sac", "seed": 1})
    assert len(CellStore(path)) == 2 and not CellStore(path).repaired


# ------------------------------------------------------------------------------------------------ errors


def test_unknown_task_lists_valid_tasks():
    with pytest.raises(EnvSpecError, match=r"valid tasks:.*walker_stand"):
        make_config("tiny", task="walker_run")


def test_unknown_param_lists_valid_params():
    with pytest.raises(EnvSpecError, match=r"valid parameters:.*pole_mass"):
        make_config("tiny", params=("pole_width",))


def test_unknown_algorithm_lists_valid_algorithms():
    with pytest.raises(UnknownAlgorithmError, match="valid algorithms: nll, l2, fdiv, uduc, sac"):
        make_config("tiny", algos=("mbpo",))


def test_unknown_preset_lists_presets():
    with pytest.raises(UnknownPresetError, match="valid configs: default, paper, tiny"):
        make_config("huge")


def test_bad_counts_are_rejected():
    with pytest.raises(ValueError, match="grid_points must be >= 2"):
        make_config("tiny", grid_points=1)
    with pytest.raises(ValueError, match="episodes must be >= 1"):
        make_config("tiny", episodes=0)


def test_plan_covers_table1_grid_and_presets():
    paper = make_config("paper")
    plan = make_plan(replace_algos(paper, ("sac",)))  # sac: no SACWithModel needed to plan
    assert plan.params == ["thigh_length", "torso_length", "joint_damping", "contact_friction"]
    assert all(len(v) == 20 for v in plan.grid.values())
    assert plan.grid["joint_damping"][0] == pytest.approx(0.1) and plan.grid["joint_damping"][
        -1
    ] == pytest.approx(10.0)
    assert len(plan.train) == 5 and len(plan.evals) == 5 * 4 * 20
    assert "UDUC/WalkerStand-thigh0.13158-v0" in {p["env_id"] for p in plan.evals.values()}
    default = make_config("default")
    assert default.task == "WalkerStand" and default.zoo_variant == "cpu"


def replace_algos(cfg, algos):
    from dataclasses import replace

    return replace(cfg, algos=algos)


def test_sac_reference_gets_only_sac_kwargs():
    if importlib.util.find_spec("sb3_uduc.sac_with_model") is None:
        pytest.skip("SACWithModel not available yet")
    kwargs, steps = resolve_hyperparams("sac", "UDUC/WalkerStand-v0", variant="cpu")
    assert "model_loss" not in kwargs and "ensemble_size" not in kwargs
    zoo = zoo_entry("UDUC/WalkerStand-v0", "cpu")
    assert kwargs["policy_kwargs"] == zoo["policy_kwargs"] and kwargs["learning_rate"] == zoo["learning_rate"]
    assert steps == zoo["n_timesteps"]
    mb, _ = resolve_hyperparams("uduc", "UDUC/WalkerStand-v0", variant="cpu")
    assert mb["model_loss"] == "uduc" and ALGORITHMS["uduc"].model_based


# ------------------------------------------------------------------------------------------- end to end


def _tiny(**kw):
    return make_config("tiny", **kw)


@pytest.fixture(scope="module")
def local_run(tmp_path_factory):
    """The tiny sweep, uninterrupted, on the local spawn pool with 2 workers."""
    out = tmp_path_factory.mktemp("local")
    result = run_sweep(_tiny(), out, backend="local", workers=2, progress=False)
    return out, result


def test_end_to_end_writes_all_files(local_run):
    out, result = local_run
    assert result.complete and not result.failed and not result.interrupted
    plan = make_plan(_tiny())
    assert result.n_cells == len(plan.train) + len(plan.evals) == 2 + 2 * 2 * 2
    for name in (*OUTPUT_FILES, "cells.jsonl", "sweep.json", "models/sac-seed0.zip", "models/sac-seed1.zip"):
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    lines = (out / "cells.jsonl").read_text().splitlines()
    assert len(lines) == result.n_cells
    evals = [json.loads(x) for x in lines if json.loads(x)["kind"] == "eval"]
    assert all(len(r["episode_rewards"]) == 2 for r in evals)
    summary = (out / "summary.csv").read_text().splitlines()
    assert summary[0].startswith("algo,param,value,env_id") and len(summary) == 1 + 2 * 2
    auc = (out / "robust_auc.csv").read_text().splitlines()
    assert len(auc) == 1 + 2
    for r in result.auc:
        assert 0.0 <= r["robust_auc"] <= 1.0 and r["complete"] and r["n_seeds"] == 2
    assert (out / "curves.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_killed_sweep_resumes_to_identical_files(local_run, tmp_path):
    ref, _ = local_run
    cfg = _tiny()
    first = run_sweep(cfg, tmp_path, backend="serial", max_cells=3, progress=False)
    assert first.interrupted and first.n_done == 3 and not first.complete
    second = run_sweep(cfg, tmp_path, backend="serial", progress=False)
    assert second.complete and second.n_ran == second.n_cells - 3  # nothing repeated
    keys = [cell_key(json.loads(x)) for x in (tmp_path / "cells.jsonl").read_text().splitlines()]
    assert len(keys) == len(set(keys)) == second.n_cells
    for name in OUTPUT_FILES:
        assert (tmp_path / name).read_bytes() == (ref / name).read_bytes(), name
    third = run_sweep(cfg, tmp_path, backend="serial", progress=False)  # finished: runs nothing
    assert third.n_ran == 0 and third.complete


def test_finished_model_is_evaluated_before_the_next_training_cell(tmp_path):
    """Seed-major training, and a model's evaluations run before the next training cell starts.

    An interrupted sweep therefore keeps whole seeds with their evaluations (not 15 models and no evaluation).
    """
    cfg = _tiny(algos=("sac", "sac-utd"), seeds=(0, 1), grid_points=2, timesteps=120)
    run_sweep(cfg, tmp_path, backend="serial", progress=False)
    rows = [json.loads(x) for x in (tmp_path / "cells.jsonl").read_text().splitlines()]
    trains = [(r["seed"], r["algo"]) for r in rows if r["kind"] == "train"]
    assert trains == [(0, "sac"), (0, "sac-utd"), (1, "sac"), (1, "sac-utd")]
    for i, r in enumerate(rows):
        if r["kind"] == "train":  # every model trained before this one is fully evaluated already
            done = {(x["algo"], x["seed"]) for x in rows[:i] if x["kind"] == "train"}
            n_eval = sum(1 for x in rows[:i] if x["kind"] == "eval")
            assert n_eval == len(done) * 2 * 2


#: A test-only child: ``python child.py N ARGV...`` runs the ``eval`` CLI and sends itself SIGKILL right after the
#: N-th cell row is written (an exact kill point, no sleep-and-poll).
_KILL_CHILD = """
import os, signal, sys
from sb3_uduc.evaluation.cell_store import CellStore
after, original, count = int(sys.argv[1]), CellStore.append, [0]
def append(self, row):
    original(self, row)
    count[0] += 1
    if count[0] == after:
        os.kill(os.getpid(), signal.SIGKILL)
CellStore.append = append
from sb3_uduc.__main__ import main
sys.exit(main(sys.argv[2:]))
"""


def test_sigkilled_process_resumes_to_identical_files(local_run, tmp_path):
    """A real ``kill -9`` of the CLI after its 3rd cell, then a rerun on the same folder."""
    ref, _ = local_run
    script = tmp_path / "child.py"
    script.write_text(_KILL_CHILD)
    out = tmp_path / "out"
    argv = ["eval", "--config", "tiny", "--backend", "serial", "--no-progress", "--out", str(out)]
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])}
    proc = subprocess.run(
        [sys.executable, str(script), "3", *argv], env=env, capture_output=True, timeout=600, check=False
    )
    assert proc.returncode == -signal.SIGKILL, proc.stderr[-2000:]
    jsonl = out / "cells.jsonl"
    assert len(CellStore(jsonl)) == 3
    with open(jsonl, "a") as fh:  # as if the kill had cut a write
        fh.write('{"kind": "eval", "al')
    result = run_sweep(_tiny(), out, backend="serial", progress=False)
    assert result.complete and result.n_ran == result.n_cells - 3
    for name in OUTPUT_FILES:
        assert (out / name).read_bytes() == (ref / name).read_bytes(), name


def test_second_driver_on_the_same_folder_is_refused(tmp_path):
    import fcntl

    with open(tmp_path / ".lock", "w") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        with pytest.raises(SweepLockedError, match="another sweep is running"):
            run_sweep(_tiny(), tmp_path, backend="serial", progress=False)


def test_failed_cell_is_retried_on_rerun(tmp_path, monkeypatch):
    cfg = _tiny(seeds=(0,), params=("pole_mass",))
    bad = cell_key(next(p for p in make_plan(cfg).evals.values()))
    monkeypatch.setenv("SB3_UDUC_FAIL_CELL", bad)
    first = run_sweep(cfg, tmp_path, backend="serial", progress=False)
    assert [k for k, _ in first.failed] == [bad] and first.n_done == first.n_cells - 1
    monkeypatch.delenv("SB3_UDUC_FAIL_CELL")
    second = run_sweep(cfg, tmp_path, backend="serial", progress=False)
    assert second.complete and second.n_ran == 1


def test_folder_restored_from_committed_cells_resumes_without_the_finished_models(local_run, tmp_path):
    """``cells.jsonl`` + ``sweep.json`` without the model zips (a committed ``docs/results/`` copy): models whose
    evaluations are all recorded are not needed; a model that still has evaluations to run is."""
    ref, _ = local_run
    cfg = _tiny()
    for name in ("cells.jsonl", "sweep.json"):
        (tmp_path / name).write_bytes((ref / name).read_bytes())
    again = run_sweep(cfg, tmp_path, backend="serial", progress=False)  # no models/ folder at all
    assert again.complete and again.n_ran == 0
    for name in OUTPUT_FILES:
        assert (tmp_path / name).read_bytes() == (ref / name).read_bytes(), name
    rows = (tmp_path / "cells.jsonl").read_text().splitlines()
    dropped = next(i for i, x in enumerate(rows) if json.loads(x)["kind"] == "eval")
    (tmp_path / "cells.jsonl").write_text("".join(x + "\n" for i, x in enumerate(rows) if i != dropped))
    with pytest.raises(SweepMismatchError, match="is missing and some of its evaluation cells are not"):
        run_sweep(cfg, tmp_path, backend="serial", progress=False)


def test_resuming_with_other_settings_is_refused(local_run, tmp_path):
    cfg = _tiny(seeds=(0,), params=("pole_mass",))
    run_sweep(cfg, tmp_path, backend="serial", max_cells=1, progress=False)
    with pytest.raises(SweepMismatchError, match="episodes"):
        run_sweep(
            _tiny(seeds=(0,), params=("pole_mass",), episodes=3), tmp_path, backend="serial", progress=False
        )
    with pytest.raises(SweepMismatchError, match="timesteps: folder has 200, now 150"):
        run_sweep(
            _tiny(seeds=(0,), params=("pole_mass",), timesteps=150),
            tmp_path,
            backend="serial",
            progress=False,
        )
    # a zoo config edited between two runs: the recorded training row no longer matches
    path = tmp_path / "cells.jsonl"
    row = json.loads(path.read_text().splitlines()[0])
    row["kwargs"]["batch_size"] = 99
    path.write_text(json.dumps(row) + "\n")
    with pytest.raises(SweepMismatchError, match="other hyperparameters"):
        run_sweep(cfg, tmp_path, backend="serial", progress=False)


@pytest.mark.skipif(importlib.util.find_spec("ray") is None, reason="ray is not installed (the [ray] extra)")
def test_ray_backend_gives_the_same_files(local_run, tmp_path):
    ref, _ = local_run
    result = run_sweep(_tiny(), tmp_path, backend="ray", workers=2, progress=False)
    assert result.complete and not result.failed
    for name in OUTPUT_FILES:
        assert (tmp_path / name).read_bytes() == (ref / name).read_bytes(), name


@pytest.mark.skipif(
    importlib.util.find_spec("sb3_uduc.sac_with_model") is None, reason="SACWithModel not available"
)
def test_model_based_variants_run_end_to_end(tmp_path):
    cfg = make_config(
        "tiny",
        algos=("nll", "uduc"),
        seeds=(0,),
        params=("pole_length",),
        zoo_variant="cpu",
        timesteps=300,
        hyperparams=TINY_SWEEP_HYPERPARAMS,
    )
    result = run_sweep(cfg, tmp_path, backend="serial", progress=False)
    assert result.complete, result.failed
    assert {r["algo"] for r in result.auc} == {"nll", "uduc"}
    assert Path(tmp_path / "models" / "uduc-seed0.zip").is_file()
