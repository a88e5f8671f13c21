"""``python -m sb3_uduc train --randomize``: domain randomization from the command line."""

from __future__ import annotations

import json

import pytest
import yaml

from sb3_uduc.envs import RandomizedEnv

CARTPOLE = "UDUC/CartpoleBalance-v0"
NARROW = {"pole_mass": [0.05, 3.37, "log"], "pole_length": [0.55, 1.45, "uniform"]}


def _argv(tmp_path, *extra: str, algo: str = "sac_with_model") -> list[str]:
    argv = ["--env", CARTPOLE, "--variant", "cpu", "--algo", algo, "-n", "300", "--log-folder", str(tmp_path)]
    argv += ["--eval-episodes", "2", "--no-progress", "--save-freq", "150", "--hyperparams"]
    argv += ["learning_starts=100", "policy_kwargs=dict(net_arch=[16])"]
    if algo == "sac_with_model":
        argv += ["model_max_epochs=2", "rollouts_per_step=5", "model_train_freq=100", "model_hidden=[16]"]
        argv += ["ensemble_size=2"]
    return [*argv, *extra]


@pytest.fixture
def env_calls(monkeypatch):
    """Every top-level ``make_env`` call: ``(env_id, returned a RandomizedEnv)``."""
    import sb3_uduc.envs as envs

    calls: list[tuple[str, bool]] = []
    original = envs.make_env
    depth = [0]

    def spy(env_id, *, randomize=None, **kwargs):
        depth[0] += 1
        try:
            env = original(env_id, randomize=randomize, **kwargs)
        finally:
            depth[0] -= 1
        if depth[0] == 0:
            calls.append((env_id, isinstance(env, RandomizedEnv)))
        return env

    monkeypatch.setattr(envs, "make_env", spy)
    return calls


def test_randomize_trains_on_the_randomized_env_and_evaluates_on_the_nominal_one(tmp_path, env_calls):
    from sb3_uduc.train.driver import main

    assert main(_argv(tmp_path, "--randomize", "narrow")) == 0
    run = tmp_path / "sac_with_model" / "UDUC_CartpoleBalance-v0-dr_0"
    config = yaml.safe_load((run / "config.yml").read_text())
    assert config["env"] == CARTPOLE and config["randomize"] == NARROW
    results = json.loads((run / "results.json").read_text())
    assert results["randomize"] == NARROW and results["env"] == CARTPOLE and results["eval_episodes"] == 2
    assert env_calls == [(CARTPOLE, True), (CARTPOLE, False)]  # training env, final evaluation env


def test_explicit_ranges_and_plain_sac(tmp_path):
    from sb3_uduc.train.driver import main

    assert main(_argv(tmp_path, "--randomize", "length=0.5:2", "mass=0.05:1:log", algo="sac")) == 0
    config = yaml.safe_load((tmp_path / "sac" / "UDUC_CartpoleBalance-v0-dr_0" / "config.yml").read_text())
    assert config["randomize"] == {"pole_mass": [0.05, 1.0, "log"], "pole_length": [0.5, 2.0, "uniform"]}


def test_resume_rebuilds_the_same_randomized_env(tmp_path, env_calls, capsys):
    from sb3_uduc.train.driver import main
    from sb3_uduc.train.run_folders import RunCheckpoint

    run = tmp_path / "sac_with_model" / "UDUC_CartpoleBalance-v0-dr_0"
    original = RunCheckpoint._on_step

    def step_then_stop(self):  # Ctrl-C right after the checkpoint at step 150
        original(self)
        if self.num_timesteps == 150:
            raise KeyboardInterrupt
        return True

    RunCheckpoint._on_step = step_then_stop
    try:
        assert main(_argv(tmp_path, "--randomize", "narrow")) == 130
    finally:
        RunCheckpoint._on_step = original
    assert json.loads((run / "checkpoint.json").read_text())["num_timesteps"] == 150
    env_calls.clear()
    # --randomize that contradicts the run's ranges is refused; the same ranges (or none) are the run's
    assert main(["--resume", str(run), "--randomize", "wide"]) == 2
    assert "contradicts the run's ranges" in capsys.readouterr().err
    assert main(["--resume", str(run), "--no-progress", "--eval-episodes", "1"]) == 0
    assert "resumed at step 150" in capsys.readouterr().out
    assert env_calls == [(CARTPOLE, True), (CARTPOLE, False)]
    results = json.loads((run / "results.json").read_text())
    assert results["resumed_at"] == 150 and results["randomize"] == NARROW


@pytest.mark.parametrize(
    ("env", "items", "message"),
    [
        ("Pendulum-v1", ["narrow"], "--randomize needs a suite env ID"),
        (CARTPOLE, ["medium"], "unknown DR range name 'medium'; valid names: narrow, wide"),
        (CARTPOLE, ["length=2:1"], "inverted range"),
        (CARTPOLE, ["length=1"], "PARAM=LO:HI[:log]"),
        ("UDUC/CartpoleBalance-length2-v0", ["narrow"], "fixed to 2.0 by the env ID"),
    ],
)
def test_bad_randomize_is_one_line_before_anything_is_written(tmp_path, capsys, env, items, message):
    from sb3_uduc.train.driver import main

    argv = ["--env", env, "-n", "10", "--log-folder", str(tmp_path / "logs"), "--randomize", *items]
    if env != "Pendulum-v1":
        argv += ["--variant", "cpu"]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1
    assert not (tmp_path / "logs").exists()
