"""Hyperparameters validated by key, up front, for every entry point."""

from __future__ import annotations

import re

import pytest

from sb3_uduc.config import (
    ZooConfigError,
    ZooHyperparameterError,
    list_zoo_entries,
    load_zoo_config,
)
from sb3_uduc.hyperparams.problems import HyperparameterError
from sb3_uduc.hyperparams.schema import HYPERPARAMETERS, validate_hyperparams
from sb3_uduc.train.arguments import build_parser
from sb3_uduc.train.driver import main as train_main

# ------------------------------------------------------------------------------------------- validator


@pytest.mark.parametrize(
    ("kwargs", "expected"),
    [
        ({"learning_rate": "1e-3", "model_lr": "1e-3"}, {"learning_rate": 1e-3, "model_lr": 1e-3}),
        ({"batch_size": "256", "buffer_size": "1e6"}, {"batch_size": 256, "buffer_size": 1_000_000}),
        ({"n_timesteps": 2e5, "gradient_steps": -1}, {"n_timesteps": 200_000, "gradient_steps": -1}),
        ({"train_freq": [4, "episode"]}, {"train_freq": (4, "episode")}),
        ({"ent_coef": "auto_0.1", "target_entropy": "-3"}, {"ent_coef": "auto_0.1", "target_entropy": -3.0}),
        ({"reg_coef": {"uduc": "1e-3", "nll": 0}}, {"reg_coef": {"uduc": 1e-3, "nll": 0}}),
        ({"rollout_schedule": [20, "150", 1, 1]}, {"rollout_schedule": [20, 150.0, 1, 1]}),
        ({"model_hidden": ["64", 64.0]}, {"model_hidden": [64, 64]}),
        ({"model_max_steps": None, "model_max_epochs": 3}, {"model_max_steps": None, "model_max_epochs": 3}),
        ({"model_max_steps": "None", "reg_coef": "null"}, {"model_max_steps": None, "reg_coef": None}),
        ({"policy_kwargs": "dict(net_arch=[8])"}, {"policy_kwargs": {"net_arch": [8]}}),
        ({"not_a_known_key": "x"}, {"not_a_known_key": "x"}),  # left to the unknown-key checks
    ],
)
def test_valid_values_are_converted(kwargs, expected):
    out = validate_hyperparams(kwargs)
    assert out == expected
    assert [type(v) for v in out.values()] == [type(v) for v in expected.values()]


@pytest.mark.parametrize(
    ("key", "value", "expected"),
    [
        ("gamma", "high", "a number in [0, 1]"),
        ("gamma", 1.5, "a number in [0, 1]"),
        ("tau", 0, "a number in (0, 1]"),
        ("ensemble_size", "five", "an integer >= 1"),
        ("ensemble_size", 2.5, "an integer >= 1"),
        ("batch_size", True, "an integer >= 1"),  # bools are not numbers
        ("learning_starts", -1, "an integer >= 0"),
        ("gradient_steps", 0, "an integer >= 1, or -1"),
        ("model_hidden", 200, "a list of positive integers"),
        ("model_hidden", [200, 0], "a list of positive integers"),
        ("model_max_steps", 0, "an integer >= 1, or None"),
        ("model_max_epochs", 0, "an integer >= 1, or None"),
        ("model_loss", "mse", "valid choices: nll, l2, fdiv, uduc"),
        ("real_ratio", 2, "a number in [0, 1]"),
        ("learning_rate", 0, "a number > 0 or a schedule callable"),
        ("learning_rate", "lin_3e-4", "a number > 0 or a schedule callable"),
        ("ent_coef", "auto_x", "'auto_<initial value > 0>'"),
        ("rollout_schedule", [20, 10, 1, 1], "epoch_a <= epoch_b"),
        ("reg_coef", {"mse": 0.1}, "a mapping {model loss name: number >= 0}"),
        ("train_freq", [1, "hour"], "'step' | 'episode'"),
        ("self_regularization", "yes", "a bool"),
        ("gamma", "nan", "a number in [0, 1]"),
    ],
)
def test_invalid_values_name_key_value_and_expectation(key, value, expected):
    with pytest.raises(HyperparameterError) as info:
        validate_hyperparams({key: value}, where="my source")
    msg = str(info.value)
    assert msg.startswith("my source: invalid hyperparameter ")
    assert f"{key}={value!r}" in msg and expected in msg
    assert info.value.key == key and isinstance(info.value, ValueError)


def test_several_invalid_values_are_one_error():
    with pytest.raises(HyperparameterError) as info:
        validate_hyperparams({"gamma": "high", "batch_size": 0, "tau": 0.5})
    assert [p.key for p in info.value.problems] == ["gamma", "batch_size"]
    assert "gamma='high'" in str(info.value) and "batch_size=0" in str(info.value)


def test_without_conversion_strings_and_floats_are_refused():
    assert validate_hyperparams({"batch_size": 256}, convert=False) == {"batch_size": 256}
    for kwargs in ({"batch_size": "256"}, {"batch_size": 256.0}, {"train_freq": [1, "step"]}):
        with pytest.raises(HyperparameterError, match=next(iter(kwargs))):
            validate_hyperparams(kwargs, convert=False)


def test_schema_covers_every_constructor_option():
    from sb3_uduc.dynamics.losses import LOSS_NAMES
    from sb3_uduc.fast_sac.fast_sac import FastSAC
    from sb3_uduc.sac_with_model import SACWithModel

    assert set(SACWithModel.valid_kwargs()) - set(HYPERPARAMETERS) == {"zoo_variant", "zoo_conf"}
    assert set(FastSAC.valid_kwargs()) <= set(HYPERPARAMETERS)
    with pytest.raises(HyperparameterError, match=rf"\(valid choices: {', '.join(LOSS_NAMES)}\)"):
        validate_hyperparams({"model_loss": "mse"})


# -------------------------------------------------------------------------------------------- zoo YAML


def _zoo(tmp_path, body: str):
    path = tmp_path / "zoo.yml"
    path.write_text("Pendulum-v1:\n  n_timesteps: !!float 2e3\n" + body)
    return path


def test_yaml_numeric_strings_are_converted(tmp_path):
    # YAML 1.1 reads 1e-3 (no dot) as a string: learning_rate and model_lr are treated the same
    conf = _zoo(
        tmp_path, "  learning_rate: 1e-3\n  model_lr: 1e-3\n  batch_size: '256'\n  buffer_size: 1e5\n"
    )
    cfg = load_zoo_config("Pendulum-v1", conf=conf)
    assert cfg["learning_rate"] == cfg["model_lr"] == 1e-3 and isinstance(cfg["learning_rate"], float)
    assert cfg["batch_size"] == 256 and cfg["buffer_size"] == 100_000 and cfg["n_timesteps"] == 2000


@pytest.mark.parametrize(
    ("line", "key"),
    [
        ("gamma: high", "gamma"),
        ("ensemble_size: five", "ensemble_size"),
        ("model_max_steps: 0", "model_max_steps"),
    ],
)
def test_yaml_bad_value_names_key_entry_and_file(tmp_path, line, key):
    conf = _zoo(tmp_path, f"  {line}\n")
    with pytest.raises(ZooHyperparameterError) as info:
        load_zoo_config("Pendulum-v1", conf=conf)
    msg = str(info.value)
    assert f"zoo entry Pendulum-v1 in {conf}" in msg and f"invalid hyperparameter {key}=" in msg
    assert isinstance(info.value, ZooConfigError) and isinstance(info.value, HyperparameterError)


def test_every_bundled_entry_passes_the_schema():
    for key in list_zoo_entries():
        env_id, _, variant = key.partition("@")
        cfg = load_zoo_config(env_id, variant=variant or None)
        assert validate_hyperparams(cfg, convert=False) == cfg  # already converted


# ------------------------------------------------------------------------------- keyword arguments


def test_sac_with_model_kwargs_are_checked_before_the_env_is_built(monkeypatch):
    import sb3_uduc.sac_with_model as swm

    def no_env(env_id):
        raise AssertionError("the env must not be built for an invalid configuration")

    monkeypatch.setattr(swm, "_make_env", no_env)
    with pytest.raises(HyperparameterError, match=r"SACWithModel keyword argument: .*model_hidden=200"):
        swm.SACWithModel("Pendulum-v1", model_hidden=200)
    with pytest.raises(HyperparameterError, match=r"batch_size='x'"):
        swm.SACWithModel("Pendulum-v1", batch_size="x")


def test_sac_with_model_converts_numeric_strings_and_still_loads(tmp_path):
    from sb3_uduc.sac_with_model import SACWithModel

    model = SACWithModel(
        "Pendulum-v1",
        zoo_variant=None,
        learning_rate="1e-3",
        batch_size="32",
        ensemble_size=2,
        model_hidden=[8],
        policy_kwargs={"net_arch": [8]},
    )
    assert model.learning_rate == 1e-3 and model.batch_size == 32
    model.save(tmp_path / "m.zip")
    loaded = SACWithModel.load(tmp_path / "m.zip")
    assert loaded.batch_size == 32 and loaded.ensemble_size == 2


def test_fast_sac_refuses_invalid_explicit_arguments():
    from sb3_uduc.envs import make_env
    from sb3_uduc.fast_sac.fast_sac import FastSAC

    env = make_env("Pendulum-v1")
    with pytest.raises(HyperparameterError, match=r"FastSAC keyword argument: .*gamma='high'"):
        FastSAC("MlpPolicy", env, gamma="high")
    with pytest.raises(HyperparameterError, match=r"learning_rate='1e-3'.*a string, not a number"):
        FastSAC("MlpPolicy", env, learning_rate="1e-3")
    assert FastSAC("MlpPolicy", env, policy_kwargs={"net_arch": [8]}).gamma == 0.99


# ------------------------------------------------------------------------------------------- train CLI


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["-n", "-5"], "-n/--n-timesteps must be an integer >= 1, got -5"),
        (["--threads", "0"], "--threads must be an integer >= 1, got 0"),
        (
            ["--algo", "sac", "--model-loss", "nll"],
            "--model-loss nll needs --algo sac_with_model (--algo sac has no dynamics model); "
            "--model-loss accepts a model loss name (valid choices: nll, l2, fdiv, uduc)",
        ),
        (
            ["--model-loss", "mse"],
            "--model-loss: invalid hyperparameter model_loss='mse': expected a model loss name",
        ),
        (["--hyperparams", "gamma=high"], "--hyperparams: invalid hyperparameter gamma='high'"),
        (["--hyperparams", "ensemble_size=five"], "ensemble_size='five': expected an integer >= 1"),
        (["--hyperparams", "model_hidden=200"], "model_hidden=200: expected a list of positive integers"),
        (["--hyperparams", "model_max_steps=0"], "model_max_steps=0: expected an integer >= 1, or None"),
        (["--algo", "sac", "--hyperparams", "ensemble_size=2"], "does not take 'ensemble_size'"),
        (["--hyperparams", "seed=3"], "--hyperparams must not set 'seed' (use --seed)"),
    ],
)
def test_train_cli_refuses_bad_options_before_any_env_step(argv, message, tmp_path, capsys):
    assert train_main(["--env", "Pendulum-v1", "--log-folder", str(tmp_path / "logs"), *argv]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and message in err and "Traceback" not in err
    assert not (tmp_path / "logs").exists()  # nothing was set up


def test_train_cli_accepts_quoted_numbers(tmp_path):
    from sb3_uduc.train.settings import resolve_hyperparams

    kwargs, _ = resolve_hyperparams(
        "Pendulum-v1", None, None, overrides={"batch_size": "256", "model_lr": "1e-3"}
    )
    assert kwargs["batch_size"] == 256 and kwargs["model_lr"] == 1e-3


def test_train_help_states_no_empty_defaults():
    text = " ".join(build_parser().format_help().split())
    for empty in ("(default: None)", "(default: [])", "(default: False)"):
        assert empty not in text
    assert "(default: 0)" in text and "(default: the entry's n_timesteps)" in text
    for option_help in re.split(r"\s(?=--?[a-zA-Z])", text):
        assert option_help.count("(default:") <= 1, option_help
