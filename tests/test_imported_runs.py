"""Training cells copied from the sample-efficiency benchmark's runs (sweep ``--import-runs``, tune-reg)."""

from __future__ import annotations

import hashlib
import importlib.util
import json
import shutil
from pathlib import Path

import pytest
import torch as th
from tiny_settings import TINY_SWEEP_HYPERPARAMS

from sb3_uduc.evaluation.algorithm_hyperparams import resolve_hyperparams
from sb3_uduc.evaluation.cell_store import CellStore
from sb3_uduc.evaluation.cells import run_train_cell
from sb3_uduc.evaluation.imported_runs import find_run, read_runs, settings_fingerprint
from sb3_uduc.evaluation.plan import make_plan
from sb3_uduc.evaluation.saved_models import load_model
from sb3_uduc.evaluation.sweep import run_sweep
from sb3_uduc.evaluation.sweep_config import make_config
from sb3_uduc.train.settings import resolve_hyperparams as resolve_train

ROOT = Path(__file__).resolve().parents[1]


def _cfg(**kw):
    return make_config(
        "tiny",
        algos=("uduc",),
        seeds=(0,),
        params=("pole_length",),
        zoo_variant="cpu",
        timesteps=300,
        hyperparams=TINY_SWEEP_HYPERPARAMS,
        **kw,
    )


def _state(model) -> dict[str, th.Tensor]:
    """Every learned tensor of a model-based learner: policy and dynamics ensemble."""
    out = {f"policy.{k}": v for k, v in model.policy.state_dict().items()}
    out.update({f"ensemble.{k}": v for k, v in model.ensemble.state_dict().items()})
    return out


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """The tiny model-based sweep, trained: its folder and its training row."""
    out = tmp_path_factory.mktemp("trained")
    result = run_sweep(_cfg(), out, backend="serial", progress=False)
    assert result.complete, result.failed
    store = CellStore(out / "cells.jsonl")
    (row,) = list(store.of_kind("train"))
    return out, row


def _write_runs(folder: Path, train_folder: Path, row: dict, **changes) -> Path:
    """A runs.jsonl as benchmarks/sample_efficiency.py writes it, for the sweep's trained model."""
    (folder / "models").mkdir(parents=True, exist_ok=True)
    shutil.copy(train_folder / row["model"], folder / "models" / "uduc-seed0.zip")
    data = (folder / "models" / "uduc-seed0.zip").read_bytes()
    kwargs = dict(row["kwargs"])
    assert isinstance(kwargs["reg_coef"], dict)  # the zoo's mapping
    kwargs["reg_coef"] = kwargs["reg_coef"]["uduc"]  # the same setting, spelled as the learner uses it
    run = {
        "learner": "uduc",
        "seed": row["seed"],
        "env": row["env_id"],
        "steps": row["timesteps"],
        "timesteps": [150, 300],
        "returns": [[10.0, 12.0], [20.0, 22.0]],
        "wall_s": 12.5,
        "kwargs": kwargs,
        "model": "models/uduc-seed0.zip",
        "model_sha256": hashlib.sha256(data).hexdigest(),
        "class_path": "sb3_uduc.learners.sac:SACWithModel",
        "code": "abc1234",
        "cpu": "test",
    }
    run.update(changes)
    path = folder / "runs.jsonl"
    path.write_text(json.dumps(run) + "\n")
    return path


def test_training_does_not_depend_on_how_it_is_evaluated(tmp_path):
    # the claim the import rests on: a curve evaluated on the way (any episodes, any seeds) or none at all
    # leaves every learned weight as it is
    payload = dict(next(iter(make_plan(_cfg()).train.values())))
    models = []
    for i, (freq, seed) in enumerate([(0, 0), (100, 7), (150, 123)]):
        p = {**payload, "train_eval_freq": freq, "train_eval_episodes": 2, "train_eval_seed": seed}
        p.update(model_path=str(tmp_path / f"m{i}.zip"), model_relpath=f"m{i}.zip", nominal_episodes=0)
        run_train_cell(p)
        models.append(_state(load_model(payload["class_path"], tmp_path / f"m{i}.zip")))
    for other in models[1:]:
        assert other.keys() == models[0].keys()
        for k in models[0]:
            assert th.equal(other[k], models[0][k]), k


def test_fingerprint_makes_one_setting_of_two_spellings():
    env = "UDUC/WalkerStand-v0"
    sweep, _ = resolve_hyperparams("uduc", env, "cpu")
    bench, _ = resolve_train(env, None, "cpu", "sac_with_model", {"model_loss": "uduc"})
    assert isinstance(bench["reg_coef"], dict)  # the zoo's mapping, as the benchmark records it
    assert settings_fingerprint(sweep) == settings_fingerprint(bench)
    coef = bench["reg_coef"]["uduc"]
    tuner, _ = resolve_hyperparams("uduc", env, "cpu", {"reg_coef": coef, "uduc_tau": 1.0})
    assert settings_fingerprint(tuner) == settings_fingerprint(bench)
    other, _ = resolve_hyperparams("uduc", env, "cpu", {"reg_coef": coef * 2})
    assert settings_fingerprint(other) != settings_fingerprint(bench)
    tau, _ = resolve_hyperparams("uduc", env, "cpu", {"uduc_tau": 2.0})
    assert settings_fingerprint(tau) != settings_fingerprint(bench)
    nll, _ = resolve_hyperparams("nll", env, "cpu")
    assert settings_fingerprint(nll) != settings_fingerprint(bench)
    # SB3 writes use_sde into policy_kwargs when it builds a SAC
    sac, _ = resolve_hyperparams("sac", env, "cpu")
    built = {**sac, "policy_kwargs": {**sac["policy_kwargs"], "use_sde": False}}
    assert settings_fingerprint(built) == settings_fingerprint(sac)


@pytest.mark.skipif(
    importlib.util.find_spec("sb3_uduc.sac_with_model") is None, reason="SACWithModel not available"
)
def test_benchmark_records_what_the_sweep_plans(tmp_path):
    spec = importlib.util.spec_from_file_location(
        "sample_efficiency", ROOT / "benchmarks" / "sample_efficiency.py"
    )
    se = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(se)
    import argparse

    args = argparse.Namespace(env="UDUC/WalkerStand-v0", variant="cpu")
    for learner in ("nll", "uduc", "sac"):
        model, settings = se.build(learner, args, seed=0)
        planned, _ = resolve_hyperparams(learner, args.env, "cpu")
        assert settings_fingerprint(settings) == settings_fingerprint(planned), learner
        model.env.close()


def test_find_run_matches_only_the_same_training(tmp_path, trained):
    folder, row = trained
    payload = dict(next(iter(make_plan(_cfg()).train.values())))
    path = _write_runs(tmp_path / "ok", folder, row)
    assert find_run(read_runs([path]), payload) is not None
    assert find_run(read_runs([path.parent]), payload) is not None  # a folder holding runs.jsonl
    for change in ({"seed": 1}, {"steps": 400}, {"env": "UDUC/CartpoleBalance-pole_length1-v0"}):
        bad = _write_runs(tmp_path / str(change).replace(" ", ""), folder, row, **change)
        assert find_run(read_runs([bad]), payload) is None, change
    other = dict(row, kwargs={**row["kwargs"], "reg_coef": {"uduc": 0.123}})
    assert find_run(read_runs([_write_runs(tmp_path / "coef", folder, other)]), payload) is None
    assert (
        find_run(read_runs([path]), {**payload, "class_path": "sb3_uduc.fast_sac.fast_sac:FastSAC"}) is None
    )
    assert find_run(read_runs([path]), {**payload, "randomize": {"x": [0, 1, "uniform"]}}) is None
    with pytest.raises(FileNotFoundError, match=r"runs\.jsonl"):
        read_runs([tmp_path / "nowhere"])


def test_sweep_copies_a_matching_run_and_evaluates_it_the_same(tmp_path, trained):
    folder, row = trained
    runs = _write_runs(tmp_path / "bench", folder, row)
    out = tmp_path / "sweep"
    result = run_sweep(_cfg(), out, backend="serial", progress=False, import_runs=[runs])
    assert result.complete, result.failed
    store = CellStore(out / "cells.jsonl")
    (imported,) = list(store.of_kind("train"))
    assert imported["imported_from"]["code"] == imported["code"] == "abc1234"  # the training's code
    assert imported["model_sha256"] == row["model_sha256"]
    assert (out / imported["model"]).read_bytes() == (folder / row["model"]).read_bytes()
    assert imported["nominal_rewards"] == row["nominal_rewards"]  # the sweep's own seeds, the same policy
    assert imported["train_curve"]["rewards"] == [[10.0, 12.0], [20.0, 22.0]]
    assert all(r["code"] and r["cpu"] for r in store.of_kind("eval"))  # the evaluating code and host
    first = {
        (r["param"], r["value"]): r["episode_rewards"]
        for r in CellStore(folder / "cells.jsonl").of_kind("eval")
    }
    again = {(r["param"], r["value"]): r["episode_rewards"] for r in store.of_kind("eval")}
    assert again == first


def test_sweep_refuses_a_model_file_that_is_not_the_run_s(tmp_path, trained):
    folder, row = trained
    runs = _write_runs(tmp_path / "bench", folder, row, model_sha256="0" * 64)
    with pytest.raises(ValueError, match="SHA-256"):
        run_sweep(_cfg(), tmp_path / "sweep", backend="serial", progress=False, import_runs=[runs])


def test_sweep_sees_runs_that_finish_while_it_runs(tmp_path, trained, monkeypatch):
    # a sweep started while the benchmark still trains: the runs files are read again before each training
    # cell, so seed 1's run, written after the sweep started, is imported when the sweep reaches it
    from sb3_uduc.evaluation import cells, sweep

    def no_training(payload):
        raise AssertionError(f"trained {payload['algo']} seed {payload['seed']} instead of importing it")

    monkeypatch.setattr(cells, "run_train_cell", no_training)
    folder, row = trained
    path = _write_runs(tmp_path / "bench", folder, row)
    seed1 = {**json.loads(path.read_text()), "seed": 1}
    imported = sweep.import_train_cell

    def import_then_finish_seed1(payload, run):  # seed 1's run finishes while the sweep imports seed 0
        out = imported(payload, run)
        with path.open("a") as f:
            f.write(json.dumps(seed1) + "\n")
        return out

    monkeypatch.setattr(sweep, "import_train_cell", import_then_finish_seed1)
    cfg = make_config(
        "tiny",
        algos=("uduc",),
        seeds=(0, 1),
        params=("pole_length",),
        zoo_variant="cpu",
        timesteps=300,
        hyperparams=TINY_SWEEP_HYPERPARAMS,
    )
    result = run_sweep(cfg, tmp_path / "sweep", backend="serial", progress=False, import_runs=[path])
    assert result.complete, result.failed
    rows = list(CellStore(tmp_path / "sweep" / "cells.jsonl").of_kind("train"))
    assert sorted(r["seed"] for r in rows) == [0, 1]
    assert all(r["imported_from"]["code"] == "abc1234" for r in rows)


def test_tune_reg_cell_is_imported_not_trained(tmp_path, trained):
    from sb3_uduc.model_check.check import LossSetting
    from sb3_uduc.model_check.tune import _train_cell

    folder, row = trained
    env = row["env_id"]
    setting = LossSetting("uduc", 0.5, 1.0)
    # a run recorded with exactly the settings the tuner resolves for uduc:0.5 on the CPU entry
    kwargs, steps = resolve_hyperparams("uduc", env, "cpu", {"reg_coef": 0.5})
    runs = read_runs([_write_runs(tmp_path / "bench", folder, row, kwargs=kwargs, steps=steps)])
    cell = _train_cell(setting, env, 0, steps, 2, "cpu", tmp_path / "models", runs=runs)
    assert cell["imported_from"]["code"] == "abc1234"
    assert cell["setting"] == "uduc:0.5" and len(cell["nominal_rewards"]) == 2
    assert (tmp_path / "models" / "uduc_0.5-seed0.zip").read_bytes() == (folder / row["model"]).read_bytes()


def test_tuner_sees_runs_that_finish_while_it_runs(tmp_path, trained, monkeypatch):
    # the tuner runs for hours beside the benchmark: each cell reads the runs files again, so a run written
    # after the tuner started is imported, not trained a second time
    from sb3_uduc.evaluation import cells
    from sb3_uduc.model_check.check import LossSetting
    from sb3_uduc.model_check.tune import confirm

    def no_training(payload):
        raise AssertionError(f"trained {payload['algo']} seed {payload['seed']} instead of importing it")

    monkeypatch.setattr(cells, "run_train_cell", no_training)
    folder, row = trained
    env = row["env_id"]
    path = _write_runs(
        tmp_path / "bench",
        folder,
        row,
        learner="nll",
        seed=0,
        steps=row["timesteps"],
        kwargs=resolve_hyperparams("nll", env, "cpu", {})[0],
    )
    first = json.loads(path.read_text())
    later = [("uduc", 0), ("nll", 1), ("uduc", 1)]

    def on_cell(cell):  # the benchmark finishes the next run while the tuner evaluates this one
        if later:
            learner, seed = later.pop(0)
            overrides = {"reg_coef": 0.5} if learner == "uduc" else {}
            run = {
                **first,
                "learner": learner,
                "seed": seed,
                "kwargs": resolve_hyperparams(learner, env, "cpu", overrides)[0],
            }
            with path.open("a") as f:
                f.write(json.dumps(run) + "\n")

    results, _ = confirm(
        [LossSetting("uduc", 0.5, 1.0)],
        env,
        [0, 1],
        tmp_path / "rl",
        timesteps=row["timesteps"],
        episodes=2,
        on_cell=on_cell,
        import_runs=[path],
    )
    cells_done = [json.loads(line) for line in (tmp_path / "rl" / "rl_cells.jsonl").read_text().splitlines()]
    assert len(cells_done) == 4 and all(c["imported_from"]["code"] == "abc1234" for c in cells_done)
    assert set(results[0].returns) == {0, 1}


def test_sweep_imports_a_tuner_rl_cell_with_its_curve(tmp_path, trained):
    # tune-reg's rl_cells.jsonl holds training rows as the sweep writes them (plus the tuner's setting key)
    folder, row = trained
    rl = tmp_path / "rl"
    (rl / "models").mkdir(parents=True)
    shutil.copy(folder / row["model"], rl / "models" / "uduc_0.001-seed0.zip")
    cell = {**row, "setting": "uduc:0.001", "model": "models/uduc_0.001-seed0.zip", "code": "def5678"}
    (rl / "rl_cells.jsonl").write_text(json.dumps(cell) + "\n")
    (run,) = read_runs([rl])  # the folder: its rl_cells.jsonl
    assert (
        run["env"] == row["env_id"]
        and run["steps"] == row["timesteps"]
        and run["curve"] == row["train_curve"]
    )
    out = tmp_path / "sweep"
    result = run_sweep(_cfg(), out, backend="serial", progress=False, import_runs=[rl / "rl_cells.jsonl"])
    assert result.complete, result.failed
    (imported,) = list(CellStore(out / "cells.jsonl").of_kind("train"))
    assert imported["code"] == "def5678" and imported["train_curve"] == row["train_curve"]
    assert imported["nominal_rewards"] == row["nominal_rewards"]


def test_tuner_cells_record_the_sweep_s_curve():
    from sb3_uduc.evaluation.sweep_config import make_config as config
    from sb3_uduc.model_check import tune

    study = config("study-v2")
    assert (study.train_eval_freq, study.train_eval_episodes) == (tune.RL_CURVE_FREQ, tune.RL_CURVE_EPISODES)
    assert study.eval_seed == 0  # the tuner's curve and nominal seeds are the study's (base seed 0)
