"""Zoo configs (YAML loader, bundled entries), the ``train`` CLI and the rl_zoo3 launcher."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest
import yaml

from sb3_uduc.config import (
    DEFAULT_CONF,
    ZooConfigError,
    ZooEntryNotFoundError,
    list_zoo_entries,
    load_zoo_config,
    raw_zoo_entry,
)
from sb3_uduc.sac_with_model import SACWithModel
from sb3_uduc.train.arguments import parse_hyperparams
from sb3_uduc.train.driver import main as train_main
from sb3_uduc.train.settings import resolve_hyperparams

REPO = Path(__file__).resolve().parents[1]


def test_top_level_file_is_the_bundled_one():
    top = REPO / "zoo_configs" / "sac_with_model.yml"
    assert top.is_file() and top.resolve() == DEFAULT_CONF.resolve()


def test_every_top_level_config_is_a_link_to_the_bundled_one():
    # an editor (or sed -i) that replaces a link by a copy would leave the packaged config, which the learners
    # read, behind the top-level one that people edit
    files = sorted((REPO / "zoo_configs").glob("*.yml"))
    assert {f.name for f in files} == {f.name for f in DEFAULT_CONF.parent.glob("*.yml")}
    for f in files:
        assert f.is_symlink() and f.resolve() == (DEFAULT_CONF.parent / f.name).resolve(), f.name


def test_paper_entries_follow_tables_4_and_5():
    stand = load_zoo_config("UDUC/WalkerStand-v0")
    assert stand["n_timesteps"] == 200_000 and stand["policy"] == "MlpPolicy"
    assert stand["policy_kwargs"] == {"net_arch": {"pi": [1024, 1024], "qf": [1024, 1024]}}
    assert (stand["gradient_steps"], stand["batch_size"], stand["gamma"], stand["tau"]) == (
        20,
        256,
        0.99,
        0.005,
    )
    assert stand["ent_coef"] == "auto_1.0" and stand["ent_coef_lr"] == 3e-3 and stand["target_entropy"] == -3
    assert (
        stand["ensemble_size"] == 5
        and stand["model_hidden"] == [200] * 4
        and stand["model_train_freq"] == 250
    )
    assert stand["rollouts_per_step"] == 400 and stand["rollout_schedule"] == [20, 150, 1, 1]
    assert stand["retain_epochs"] == 1 and stand["reg_coef"] == {
        "nll": 0.0,
        "l2": 0.1,
        "fdiv": 0.01,
        "uduc": 0.01,
    }
    walk = load_zoo_config("UDUC/WalkerWalk-v0")
    assert walk["reg_coef"] == {"nll": 0.0, "l2": 0.01, "fdiv": 0.001, "uduc": 0.001}
    hum = load_zoo_config("UDUC/HumanoidWalk-v0")
    assert (
        hum["ensemble_size"] == 7
        and hum["rollout_schedule"] == [20, 300, 1, 25]
        and hum["retain_epochs"] == 5
    )
    assert hum["learning_rate"] == 1e-4 and hum["ent_coef_lr"] == 1e-4 and hum["target_entropy"] == -1
    assert hum["reg_coef"] == {"nll": 0.0, "l2": 0.01, "fdiv": 0.0001, "uduc": 0.001}


def test_cpu_variant_and_perturbed_ids():
    cpu = load_zoo_config("UDUC/WalkerStand-v0", variant="cpu")
    assert cpu["policy_kwargs"] == {"net_arch": [256, 256]} and cpu["gradient_steps"] == 10
    assert cpu["n_timesteps"] == 20_000
    assert load_zoo_config("UDUC/WalkerStand-thigh0.4-v0", variant="cpu") == cpu
    assert load_zoo_config("walker_stand") == load_zoo_config("UDUC/WalkerStand-v0")


def test_every_bundled_entry_is_valid():
    entries = list_zoo_entries()
    assert {"UDUC/WalkerStand-v0", "UDUC/WalkerWalk-v0", "UDUC/HumanoidWalk-v0"} <= set(entries)
    assert {"UDUC/WalkerStand-v0@cpu", "UDUC/WalkerWalk-v0@cpu", "UDUC/HumanoidWalk-v0@cpu"} <= set(entries)
    for key in entries:
        env_id, _, variant = key.partition("@")
        cfg = load_zoo_config(env_id, variant=variant or None)
        SACWithModel.check_kwargs({k: v for k, v in cfg.items() if k != "policy"})
        # rl_zoo3 reads the raw entries with yaml.safe_load: policy_kwargs stays a string there
        assert isinstance(raw_zoo_entry(env_id, variant=variant or None).get("policy_kwargs", ""), str)


def test_missing_entries_and_files_fail_clearly(tmp_path):
    with pytest.raises(ZooEntryNotFoundError, match="valid variants: paper, cpu"):
        load_zoo_config("UDUC/WalkerStand-v0", variant="gpu")
    with pytest.raises(KeyError, match=r"valid entries: .*UDUC/WalkerStand-v0"):
        load_zoo_config("CartPole-v1")
    with pytest.raises(FileNotFoundError, match="not found"):
        load_zoo_config("Pendulum-v1", conf=tmp_path / "nope.yml")


def test_bad_yaml_fails_clearly(tmp_path):
    bad_key = tmp_path / "bad_key.yml"
    bad_key.write_text("Pendulum-v1:\n  n_timesteps: 100\n  model_los: nll\n")
    with pytest.raises(
        ZooConfigError,
        match=r"unknown key\(s\) 'model_los' \(did you mean 'model_loss'\?\); valid keys: .*n_timesteps",
    ):
        load_zoo_config("Pendulum-v1", conf=bad_key)
    broken = tmp_path / "broken.yml"
    broken.write_text("Pendulum-v1: [unclosed\n")
    with pytest.raises(ZooConfigError, match="invalid YAML"):
        load_zoo_config("Pendulum-v1", conf=broken)
    flat = tmp_path / "flat.yml"
    flat.write_text("Pendulum-v1: 3\n")
    with pytest.raises(ZooConfigError, match="must be a mapping"):
        load_zoo_config("Pendulum-v1", conf=flat)
    bad_pk = tmp_path / "pk.yml"
    bad_pk.write_text("Pendulum-v1:\n  policy_kwargs: 'dict(net_arch=[64'\n")
    with pytest.raises(ZooConfigError, match="cannot evaluate policy_kwargs"):
        load_zoo_config("Pendulum-v1", conf=bad_pk)


def test_cli_helpers():
    assert parse_hyperparams(["learning_starts=10", "rollout_schedule=[1,5,1,3]", "model_loss=nll"]) == {
        "learning_starts": 10,
        "rollout_schedule": [1, 5, 1, 3],
        "model_loss": "nll",
    }
    with pytest.raises(ValueError, match="key=value"):
        parse_hyperparams(["learning_starts"])
    kwargs, n = resolve_hyperparams("UDUC/WalkerStand-v0", None, "cpu", algo="sac")
    assert (
        n == 20_000
        and "model_loss" not in kwargs
        and "ent_coef_lr" not in kwargs
        and kwargs["gradient_steps"] == 10
    )


def test_train_cli_runs_and_writes_outputs(tmp_path, capsys):
    argv = ["--env", "Pendulum-v1", "-n", "220", "--log-folder", str(tmp_path), "--eval-episodes", "1"]
    argv += [
        "--no-progress",
        "--hyperparams",
        "learning_starts=100",
        "model_max_epochs=2",
        "rollouts_per_step=5",
    ]
    assert train_main(argv) == 0
    run = tmp_path / "sac_with_model" / "Pendulum-v1_0"
    for name in ("model.zip", "config.yml", "monitor.csv", "progress.csv", "results.json"):
        assert (run / name).is_file(), name
    results = json.loads((run / "results.json").read_text())
    assert (
        results["n_timesteps"] == 220
        and "eval_mean_return" in results
        and results["timings"]["rollout_s"] > 0
    )
    assert yaml.safe_load((run / "config.yml").read_text())["rollouts_per_step"] == 5
    assert "model/holdout_mse" in (run / "progress.csv").read_text().splitlines()[0]
    loaded = SACWithModel.load(run / "model.zip")
    assert loaded.rollouts_per_step == 5


def test_train_cli_config_errors_exit_2(capsys):
    assert train_main(["--env", "Pendulum-v1", "--hyperparams", "model_los=nll"]) == 2
    assert "did you mean 'model_loss'" in capsys.readouterr().err
    assert train_main(["--env", "UDUC/WalkerStand-v0", "--variant", "gpu"]) == 2
    assert "valid variants: paper, cpu" in capsys.readouterr().err
    assert train_main(["--env", "UDUC/NoSuchTask-v0"]) == 2
    assert "valid" in capsys.readouterr().err


@pytest.mark.skipif(importlib.util.find_spec("rl_zoo3") is None, reason="rl_zoo3 not installed ([zoo] extra)")
def test_rl_zoo3_launcher_runs_a_few_hundred_steps(tmp_path):
    from sb3_uduc.zoo import main as zoo_main

    argv = ["--env", "UDUC/CartpoleBalance-v0", "--variant", "cpu", "-n", "300", "-f", str(tmp_path)]
    argv += ["--eval-freq", "-1", "--seed", "2", "--verbose", "0"]
    argv += [
        "-params",
        "learning_starts:100",
        "model_train_freq:100",
        "rollouts_per_step:5",
        "model_max_epochs:2",
    ]
    assert zoo_main(argv) == 0
    zips = list((tmp_path / "sac_with_model").rglob("*.zip"))
    assert len(zips) == 1
    model = SACWithModel.load(zips[0])
    assert model.num_timesteps == 300 and model._n_model_updates == 3 and model.rollouts_per_step == 5
    assert model.policy_kwargs["net_arch"] == [64, 64]  # from the @cpu entry


@pytest.mark.skipif(importlib.util.find_spec("rl_zoo3") is None, reason="rl_zoo3 not installed ([zoo] extra)")
@pytest.mark.parametrize("algo", ["sac", "td3"])
def test_rl_zoo3_launcher_runs_a_model_free_algo_with_a_variant(algo, tmp_path):
    from sb3_uduc.zoo import main as zoo_main

    argv = ["--algo", algo, "--env", "UDUC/CartpoleBalance-v0", "--variant", "cpu", "-n", "200"]
    argv += ["-f", str(tmp_path), "--eval-freq", "-1", "--verbose", "0", "-params", "learning_starts:100"]
    # was: TypeError: SAC.__init__() got an unexpected keyword argument 'ent_coef_lr'
    assert zoo_main(argv) == 0
    zips = list((tmp_path / algo).rglob("*.zip"))
    assert len(zips) == 1
