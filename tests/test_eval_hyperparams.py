"""``eval --hyperparams`` runs the experiment asked for.

Overrides merge into the preset's values, unknown keys are refused for every algorithm, the effective
hyperparameters are printed and stored in ``sweep.json``; ``--model`` finds its env in the run's files and a
space mismatch is one error.
"""

from __future__ import annotations

import json
import re
from collections import OrderedDict

import pytest
import yaml

from sb3_uduc.evaluation.algorithm_hyperparams import check_overrides, resolve_hyperparams
from sb3_uduc.evaluation.cli import build_parser, main
from sb3_uduc.evaluation.plan import effective_hyperparams, make_plan
from sb3_uduc.evaluation.presets import PRESETS
from sb3_uduc.evaluation.saved_models import ModelEnvMismatchError, check_model_env, saved_env_id
from sb3_uduc.evaluation.sweep_config import make_config
from sb3_uduc.hyperparams.problems import HyperparameterError

TINY = ["--config", "tiny", "--backend", "serial", "--no-progress"]
CARTPOLE = "UDUC/CartpoleBalance-v0"


def test_overrides_merge_into_the_preset_values():
    cfg = make_config("tiny", hyperparams={"learning_starts": 10})
    assert cfg.hyperparams == {**PRESETS["tiny"]["hyperparams"], "learning_starts": 10}
    kwargs = effective_hyperparams(make_plan(cfg))["sac"]
    assert kwargs["learning_starts"] == 10 and kwargs["batch_size"] == 32
    assert kwargs["policy_kwargs"] == {"net_arch": [16, 16]} and kwargs["n_timesteps"] == 200


def test_yaml_sweep_config_merges_into_its_base(tmp_path):
    path = tmp_path / "sweep.yml"
    path.write_text("base: tiny\nhyperparams:\n  batch_size: '64'\n  learning_rate: 1e-3\n")
    cfg = make_config(str(path), hyperparams={"learning_starts": 20})
    assert cfg.hyperparams == {
        "learning_starts": 20,
        "batch_size": 64,
        "policy_kwargs": {"net_arch": [16, 16]},
        "learning_rate": 1e-3,
    }
    bad = tmp_path / "bad.yml"
    bad.write_text("base: tiny\nhyperparams:\n  gamma: high\n")
    with pytest.raises(
        HyperparameterError, match=rf"sweep config {bad}: invalid hyperparameter gamma='high'"
    ):
        make_config(str(bad))


@pytest.mark.parametrize(
    ("hyperparams", "algos", "message"),
    [
        (
            {"learning_start": 10},
            ("sac",),
            "unknown hyperparameter(s) 'learning_start' (did you mean 'learning_starts'?)",
        ),
        ({"learning_start": 10}, ("nll",), "did you mean 'learning_starts'?"),
        ({"ensemble_size": 2}, ("sac",), "'ensemble_size' apply to none of this sweep's algorithms (sac)"),
        ({"model_loss": "l2"}, ("nll", "uduc"), "'model_loss' is fixed by the algorithm name"),
        ({"seed": 1}, ("sac",), "'seed' (the training seeds are --seeds / --seed-offset)"),
        ({"n_timesteps": 10}, ("sac",), "use --timesteps"),
    ],
)
def test_bad_override_keys_are_refused(hyperparams, algos, message):
    with pytest.raises(ValueError) as info:
        make_config("tiny", algos=algos, zoo_variant="cpu", hyperparams=hyperparams)
    assert message in str(info.value)


def test_model_options_apply_to_model_based_algorithms_only():
    cfg = make_config("tiny", algos=("nll", "sac"), zoo_variant="cpu", hyperparams={"ensemble_size": 2})
    eff = effective_hyperparams(make_plan(cfg))
    assert eff["nll"]["ensemble_size"] == 2 and eff["nll"]["model_loss"] == "nll"
    assert "ensemble_size" not in eff["sac"] and eff["sac"]["batch_size"] == 32


def test_resolve_hyperparams_refuses_typos_for_plain_sac():
    with pytest.raises(ValueError, match="did you mean 'learning_starts'"):
        resolve_hyperparams("sac", CARTPOLE, "cpu", {"learning_start": 10})
    kwargs, _ = resolve_hyperparams("sac", CARTPOLE, "cpu", {"batch_size": "48", "ensemble_size": 2})
    assert kwargs["batch_size"] == 48 and "ensemble_size" not in kwargs
    check_overrides({"ensemble_size": 2})  # some registered algorithm takes it


def test_every_preset_passes_validation():
    for name in PRESETS:
        plan = make_plan(make_config(name))
        assert set(effective_hyperparams(plan)) == set(plan.algos)


def test_cli_typo_is_refused_with_a_suggestion(tmp_path, capsys):
    assert main([*TINY, "--out", str(tmp_path), "--hyperparams", "learning_start=10"]) == 2
    out = " ".join(capsys.readouterr().out.split())
    assert "error:" in out and "did you mean 'learning_starts'?" in out
    assert not (tmp_path / "cells.jsonl").exists()


def test_cli_bad_value_is_refused(tmp_path, capsys):
    assert main([*TINY, "--out", str(tmp_path), "--hyperparams", "gamma=high"]) == 2
    assert "--hyperparams: invalid hyperparameter gamma='high'" in " ".join(capsys.readouterr().out.split())


def test_effective_hyperparams_are_printed_and_stored(tmp_path, capsys):
    argv = [*TINY, "--seeds", "1", "--params", "mass", "--episodes", "1", "--out", str(tmp_path)]
    assert main([*argv, "--hyperparams", "learning_starts=60", "batch_size='16'"]) == 0
    out = capsys.readouterr().out
    assert "effective hyperparameters" in out and "learning_starts *" in out
    meta = json.loads((tmp_path / "sweep.json").read_text())
    sac = meta["hyperparams"]["sac"]
    assert sac["learning_starts"] == 60 and sac["batch_size"] == 16  # converted, merged
    assert sac["policy_kwargs"] == {"net_arch": [16, 16]} and sac["n_timesteps"] == 200  # the preset's
    row = json.loads((tmp_path / "cells.jsonl").read_text().splitlines()[0])
    assert row["kind"] == "train" and row["kwargs"]["learning_starts"] == 60


# ------------------------------------------------------------------ --model: a user's saved model


@pytest.fixture
def cartpole_model(tmp_path):
    from stable_baselines3 import SAC

    from sb3_uduc.envs import make_env

    model = SAC("MlpPolicy", make_env(CARTPOLE), policy_kwargs={"net_arch": [8]}, seed=0)
    run = tmp_path / "run"
    run.mkdir()
    model.save(run / "model.zip")
    return run / "model.zip"


def test_model_env_is_read_from_the_train_cli_files(cartpole_model, tmp_path, capsys):
    (cartpole_model.parent / "config.yml").write_text(yaml.safe_dump({"env": CARTPOLE, "algo": "sac"}))
    out = tmp_path / "res"
    argv = [*TINY, "--model", str(cartpole_model), "--episodes", "1", "--params", "mass", "--out", str(out)]
    assert main(argv) == 0
    text = " ".join(capsys.readouterr().out.split())
    assert f"--env {CARTPOLE} (from" in text and "config.yml" in text
    assert json.loads((out / "sweep.json").read_text())["fingerprint"]["env_id"] == CARTPOLE


def test_saved_env_id_reads_results_rl_zoo3_args_and_sweep_json(tmp_path):
    assert saved_env_id(tmp_path / "model.zip") is None
    (tmp_path / "results.json").write_text(json.dumps({"env": "Pendulum-v1"}))
    assert saved_env_id(tmp_path / "model.zip") == ("Pendulum-v1", tmp_path / "results.json")
    zoo = tmp_path / "zoo" / "Pendulum-v1_1"
    (zoo / "Pendulum-v1").mkdir(parents=True)
    (zoo / "Pendulum-v1" / "args.yml").write_text(
        yaml.dump(OrderedDict([("algo", "sac"), ("env", "Pendulum-v1")]))
    )
    assert saved_env_id(zoo / "Pendulum-v1.zip") == ("Pendulum-v1", zoo / "Pendulum-v1" / "args.yml")
    sweep = tmp_path / "sweep"
    (sweep / "models").mkdir(parents=True)
    (sweep / "sweep.json").write_text(json.dumps({"fingerprint": {"env_id": CARTPOLE}}))
    assert saved_env_id(sweep / "models" / "sac-seed0.zip") == (CARTPOLE, sweep / "sweep.json")


def test_model_without_env_or_run_files_is_one_error(cartpole_model, tmp_path, capsys):
    assert main([*TINY, "--model", str(cartpole_model), "--out", str(tmp_path / "res")]) == 2
    out = " ".join(capsys.readouterr().out.split())
    assert "--model needs --env" in out and "config.yml" in out


def test_space_mismatch_is_reported_once(tmp_path, capsys):
    from stable_baselines3 import SAC

    from sb3_uduc.envs import make_env

    path = tmp_path / "pendulum.zip"
    SAC("MlpPolicy", make_env("Pendulum-v1"), policy_kwargs={"net_arch": [8]}).save(path)
    with pytest.raises(ModelEnvMismatchError, match="observation space"):
        check_model_env(path, CARTPOLE)
    out_dir = tmp_path / "res"
    argv = [*TINY, "--model", str(path), "--env", CARTPOLE, "--episodes", "1", "--out", str(out_dir)]
    assert main(argv) == 2
    out = " ".join(capsys.readouterr().out.split())
    assert out.count(f"was not trained on {CARTPOLE}") == 1 and "Pass the --env it was trained on" in out
    assert "rerun" not in out and "failed" not in out
    assert not (out_dir / "cells.jsonl").exists()


def test_model_with_hyperparams_is_refused(cartpole_model, tmp_path, capsys):
    argv = [*TINY, "--model", str(cartpole_model), "--env", CARTPOLE, "--out", str(tmp_path / "res")]
    assert main([*argv, "--hyperparams", "batch_size=8"]) == 2
    assert "hyperparams are for training" in " ".join(capsys.readouterr().out.split())


def test_eval_help_states_no_empty_defaults():
    text = " ".join(build_parser().format_help().split())
    for empty in ("(default: None)", "(default: ())", "(default: False)"):
        assert empty not in text
    assert "(default: 2)" in text and "(default: local)" in text
    for option_help in re.split(r"\s(?=--?[a-zA-Z])", text):
        assert option_help.count("(default:") <= 1, option_help
