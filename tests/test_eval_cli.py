"""``python -m sb3_uduc eval``: options, errors, a user's own model, resume from the command line."""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import pytest

from sb3_uduc.evaluation.cli import build_parser, main

ROOT = Path(__file__).resolve().parents[1]
TINY = ["--config", "tiny", "--backend", "serial", "--no-progress"]


def test_help_states_the_default_sweep():
    text = build_parser().format_help()
    for word in ("walker_stand", "nll", "uduc", "sac", "--config paper", "--backend", "--model", "--out"):
        assert word in text


def test_dispatcher_reaches_eval_help():
    proc = subprocess.run(
        [sys.executable, "-m", "sb3_uduc", "eval", "--help"],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=120,
    )
    assert proc.returncode == 0 and "Robust-AUC" in proc.stdout


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--task", "walker_run"], "valid tasks"),
        (["--params", "pole_width"], "valid parameters"),
        (["--algos", "sac", "ppo"], "valid algorithms: nll, l2, fdiv, uduc, sac"),
        (["--config", "big"], "valid configs: default, paper, tiny"),
        (["--hyperparams", "oops"], "key=value"),
        (["--model", "missing.zip", "--env", "UDUC/CartpoleBalance-v0"], "no such file"),
        (["--env", "UDUC/CartpoleBalance-v0"], "--env is for --model"),
        (["--seeds", "-1"], "--seeds is the number of training seeds and must be >= 1, got -1"),
        (["--seeds", "0"], "must be >= 1, got 0"),
        (["--task", "walker_stnd"], "did you mean 'walker_stand'?"),
        (["--task", "UDUC/WalkerStnd-thigh0.4-v0"], "did you mean 'UDUC/WalkerStand-thigh0.4-v0'?"),
    ],
)
def test_bad_input_is_one_clear_error(argv, message, capsys, tmp_path):
    folder = tmp_path / "out"
    assert main([*TINY, "--out", str(folder), *argv]) == 2
    out = " ".join(capsys.readouterr().out.split())
    assert "error:" in out and message in out
    assert not folder.exists()  # no results folder for a command that did not run


@pytest.mark.skipif(importlib.util.find_spec("ray") is not None, reason="Ray is installed")
def test_ray_backend_without_ray_keeps_the_extra_in_its_message_and_creates_no_folder(capsys, tmp_path):
    folder = tmp_path / "X"
    assert main([*TINY, "--backend", "ray", "--out", str(folder)]) == 2
    out = " ".join(capsys.readouterr().out.split())
    assert "pip install -e '.[ray]' (or pip install 'ray[default]')" in out  # rich read [ray] as markup
    assert not folder.exists()


def test_error_text_in_square_brackets_is_printed_as_is(capsys, tmp_path):
    model = str(tmp_path / "m[red][ray].zip")
    assert main([*TINY, "--model", model, "--env", "UDUC/CartpoleBalance-v0"]) == 2
    out = "".join(capsys.readouterr().out.split())  # undo rich's wrapping of the long path
    assert "m[red][ray].zip" in out and "nosuchfile" in out


def test_a_model_of_another_env_is_refused_before_the_folder_exists(capsys, tmp_path):
    from stable_baselines3 import SAC

    path = tmp_path / "pendulum.zip"
    SAC("MlpPolicy", "Pendulum-v1", policy_kwargs={"net_arch": [8]}, seed=0).save(path)
    folder = tmp_path / "out"
    argv = [*TINY, "--model", str(path), "--env", "UDUC/WalkerStand-v0", "--out", str(folder)]
    assert main(argv) == 2
    assert "error:" in capsys.readouterr().out
    assert not folder.exists()


def test_list_shows_tasks_params_algorithms(capsys):
    assert main(["--list"]) == 0
    out = capsys.readouterr().out
    for word in ("walker_stand", "joint_damping", "head_size", "MBPO+UDUC", "tiny"):
        assert word in out
    assert "…" not in out  # at rich's 80 columns (not a terminal) no cell is cut, the class paths fold
    assert max(len(line) for line in out.splitlines()) <= 80


def test_stopped_sweep_returns_1_and_resumes(tmp_path, capsys):
    argv = [*TINY, "--seeds", "1", "--params", "mass", "--out", str(tmp_path)]
    assert main([*argv, "--max-cells", "2"]) == 1
    assert "rerun with --out" in " ".join(capsys.readouterr().out.split())
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert "Robust-AUC" in out and "SAC" in out
    rows = [json.loads(x) for x in (tmp_path / "cells.jsonl").read_text().splitlines()]
    assert len(rows) == 1 + 2  # 1 training cell + 2 grid values, each once
    assert (tmp_path / "robust_auc.csv").read_text().splitlines()[1].startswith("sac,pole_mass,2,")


def test_own_model_is_evaluated_without_training(tmp_path, capsys):
    from stable_baselines3 import SAC

    from sb3_uduc.envs import make_env

    model = SAC("MlpPolicy", make_env("UDUC/CartpoleBalance-v0"), policy_kwargs={"net_arch": [8]}, seed=0)
    path = tmp_path / "my_policy.zip"
    model.save(path)
    out = tmp_path / "res"
    argv = [
        *TINY,
        "--model",
        str(path),
        "--env",
        "UDUC/CartpoleBalance-v0",
        "--episodes",
        "1",
        "--out",
        str(out),
    ]
    assert main(argv) == 0
    printed = " ".join(capsys.readouterr().out.split())
    assert "my_policy" in printed
    files = printed.split("Files: ")[1].split(", ")
    assert "curves.png" in files and "robust_auc.csv" in files
    assert "training_curves.png" not in printed and not (out / "training_curves.png").exists()
    assert all((out / name.split("/")[-1]).is_file() for name in files)  # lists only what it wrote
    assert not (out / "models").exists()
    auc = (out / "robust_auc.csv").read_text().splitlines()
    assert [line.split(",")[:2] for line in auc[1:]] == [["model", "pole_mass"], ["model", "pole_length"]]
    assert (out / "curves.png").is_file()


def test_default_out_folder_depends_on_settings(tmp_path, monkeypatch):
    from sb3_uduc.evaluation.cli import _default_out
    from sb3_uduc.evaluation.plan import make_plan, sweep_fingerprint
    from sb3_uduc.evaluation.sweep_config import make_config

    a = make_config("tiny")
    b = make_config("tiny", episodes=5)
    c = make_config("tiny", algos=("sac",), seeds=(0, 1, 2))  # more seeds: same folder (cells are added)
    out = {
        name: _default_out(cfg, sweep_fingerprint(make_plan(cfg)))
        for name, cfg in {"a": a, "b": b, "c": c}.items()
    }
    assert out["a"] != out["b"] and out["a"] == out["c"]
    assert out["a"].parts[:2] == ("results", "eval") and out["a"].name.startswith("cartpole_balance-tiny-")
