"""``--help`` of the rl_zoo3 launcher and the cart-pole study; the launcher's argument translation (no rl_zoo3 needed)."""

from __future__ import annotations

import inspect
import re
from pathlib import Path

import pytest
import yaml

from sb3_uduc import zoo
from sb3_uduc.config import DEFAULT_CONF


def _help(main, capsys) -> str:
    try:
        code = main(["--help"])
    except SystemExit as exc:  # argparse's own --help
        code = exc.code
    assert code == 0
    return " ".join(capsys.readouterr().out.split())  # undo argparse's line wrapping


def test_zoo_help_documents_progress_tensorboard_and_the_seed_default(capsys):
    text = _help(zoo.main, capsys)
    assert "-P, --progress" in text and "progress bar" in text
    assert "-tb DIR, --tensorboard-log DIR" in text and "tensorboard" in text
    assert "--seed SEED random seed (default: 0;" in text
    assert "--algo ALGO" in text and "(default: sac_with_model" in text
    assert 'pip install -e ".[zoo]"' in text
    assert "sb3-uduc[zoo]" not in text  # not on a package index


@pytest.mark.parametrize("module", ["zoo", "cartpole"])
def test_help_states_each_default_once(module, capsys):
    from sb3_uduc.experiments import cartpole

    text = _help(zoo.main if module == "zoo" else cartpole.main, capsys)
    assert "(default: None)" not in text
    for option_help in re.split(r"\s(?=--?[a-zA-Z])", text):
        assert option_help.count("(default") <= 1, option_help


def test_cartpole_help_calls_quick_a_smoke_test_with_one_time(capsys):
    from sb3_uduc.experiments import cartpole

    text = _help(cartpole.main, capsys)
    quick = text.split("--quick ", 2)[2].split(" --out")[0]
    assert "smoke test" in quick and "mean nothing" in quick and "about 10 s" in quick
    assert "minute" not in text
    assert "(default: results/cartpole)" in text and "(default: 20; --quick: 3)" in text


def test_launcher_defaults_seed_algo_and_conf():
    args, tmp = zoo.build_rl_zoo3_argv(["--env", "Pendulum-v1", "-n", "300", "--eval-freq", "-1"])
    assert tmp is None
    assert args == [
        "--algo", "sac_with_model", "--seed", "0", "--env", "Pendulum-v1", "--conf-file", str(DEFAULT_CONF),
        "-n", "300", "--eval-freq", "-1",
    ]  # fmt: skip


def test_launcher_passes_progress_tensorboard_and_other_options_through(tmp_path):
    args, tmp = zoo.build_rl_zoo3_argv(
        [
            "--seed",
            "-1",
            "-P",
            "-tb",
            str(tmp_path),
            "-params",
            "learning_starts:100",
            "gamma:0.9",
            "--algo",
            "sac",
        ]
    )
    assert tmp is None
    assert args[:4] == ["--algo", "sac", "--seed", "-1"]  # no bundled conf for rl_zoo3's own algorithms
    assert "--conf-file" not in args
    assert args[4:] == [
        "--progress",
        "--tensorboard-log",
        str(tmp_path),
        "-params",
        "learning_starts:100",
        "gamma:0.9",
    ]


def test_launcher_variant_writes_one_entry_under_the_env_id():
    args, tmp = zoo.build_rl_zoo3_argv(["--env", "UDUC/WalkerStand-thigh0.4-v0", "--variant", "cpu"])
    try:
        assert tmp is not None and args[args.index("--conf-file") + 1] == tmp
        assert list(yaml.safe_load(Path(tmp).read_text())) == ["UDUC/WalkerStand-thigh0.4-v0"]
    finally:
        if tmp is not None:
            Path(tmp).unlink()


def test_launcher_errors(capsys):
    with pytest.raises(zoo.LauncherError, match="--variant needs --env"):
        zoo.build_rl_zoo3_argv(["--variant", "cpu"])
    with pytest.raises(zoo.LauncherError, match="valid variants"):
        zoo.build_rl_zoo3_argv(["--env", "UDUC/WalkerStand-v0", "--variant", "gpu"])


def _available_learners() -> list[str]:
    from sb3_uduc.learners import LEARNERS

    return [name for name, learner in LEARNERS.items() if learner.available()]


@pytest.mark.parametrize("algo", _available_learners())
@pytest.mark.parametrize("env_id", ["UDUC/CartpoleBalance-v0", "UDUC/WalkerStand-thigh0.4-v0"])
def test_launcher_model_free_algo_with_a_variant_gets_trains_entry(algo, env_id):
    """``--algo sac --variant cpu`` crashed in SAC (``ent_coef_lr``): the entry must be the one train uses."""
    from sb3_uduc.config import raw_zoo_entry
    from sb3_uduc.learners import get_learner
    from sb3_uduc.train.settings import resolve_hyperparams

    args, tmp = zoo.build_rl_zoo3_argv(["--algo", algo, "--env", env_id, "--variant", "cpu"])
    try:
        assert tmp is not None and args[args.index("--conf-file") + 1] == tmp
        assert args[:2] == ["--algo", algo]
        (entry,) = yaml.safe_load(Path(tmp).read_text()).values()
    finally:
        if tmp is not None:
            Path(tmp).unlink()
    learner = get_learner(algo)
    assert set(entry) <= {*inspect.signature(learner.model_free_class()).parameters, *zoo.RL_ZOO3_KEYS}
    assert "ent_coef_lr" not in entry and "model_loss" not in entry
    train_kwargs, n_timesteps = resolve_hyperparams(env_id, None, "cpu", algo)
    raw = raw_zoo_entry(env_id, variant="cpu", algo=learner.zoo_name)  # the learner's own file
    rl_zoo3_only = {"n_timesteps", "noise_type", "noise_std"}
    assert set(entry) - rl_zoo3_only == set(train_kwargs) - {"exploration_noise"}
    assert entry["n_timesteps"] == raw["n_timesteps"] and int(entry["n_timesteps"]) == n_timesteps
    if "exploration_noise" in raw:  # TD3: rl_zoo3's spelling of train's NormalActionNoise
        assert (entry["noise_type"], entry["noise_std"]) == ("normal", raw["exploration_noise"])
    else:
        assert "noise_type" not in entry


def test_launcher_model_free_algo_on_a_suite_id_uses_the_bundled_entry_without_a_variant():
    args, tmp = zoo.build_rl_zoo3_argv(["--algo", "sac", "--env", "UDUC/WalkerStand-v0"])
    try:
        assert tmp is not None
        (entry,) = yaml.safe_load(Path(tmp).read_text()).values()
        # the paper entry, agent settings only
        assert entry["gradient_steps"] == 20 and "model_loss" not in entry
    finally:
        if tmp is not None:
            Path(tmp).unlink()
    args, tmp = zoo.build_rl_zoo3_argv(["--algo", "sac", "--env", "Pendulum-v1"])
    assert tmp is None and "--conf-file" not in args  # other IDs: rl_zoo3's own tuned files


def test_model_free_zoo_entry_keeps_rl_zoo3_keys_and_an_explicit_noise():
    entry = {"n_timesteps": 10, "normalize": True, "model_loss": "uduc", "exploration_noise": 0.2}
    assert zoo.model_free_zoo_entry("td3", entry) == {
        "n_timesteps": 10, "normalize": True, "noise_type": "normal", "noise_std": 0.2,
    }  # fmt: skip
    entry = {"noise_type": "ornstein-uhlenbeck", "noise_std": 0.3, "exploration_noise": 0.2}
    assert zoo.model_free_zoo_entry("td3", entry) == {"noise_type": "ornstein-uhlenbeck", "noise_std": 0.3}
    with pytest.raises(ValueError, match="valid learners: sac, td3"):
        zoo.model_free_zoo_entry("ppo", entry)


def test_launcher_variant_with_an_algo_without_bundled_entries_is_one_error():
    match = r"--algo 'ppo'.*valid --algo choices with --variant: sac_with_model"
    with pytest.raises(zoo.LauncherError, match=match):
        zoo.build_rl_zoo3_argv(["--algo", "ppo", "--env", "UDUC/CartpoleBalance-v0", "--variant", "cpu"])
