"""Resume: the synthetic buffer travels with the replay buffer, the schedule continues exactly, clear load errors."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from stable_baselines3 import SAC
from stable_baselines3.common.callbacks import BaseCallback, CheckpointCallback
from test_sac_with_model import _tiny

from sb3_uduc.buffers import ModelReplayBuffer
from sb3_uduc.sac_with_model import SACWithModel, synthetic_buffer_path


class UpdateSteps(BaseCallback):
    """The env steps at which model updates happened, and the buffer sizes after each."""

    def __init__(self, seen: int = 0) -> None:
        super().__init__()
        self.steps: list[int] = []
        self.sizes: list[tuple[int, int]] = []
        self.seen = seen

    def _on_step(self) -> bool:
        if self.model._n_model_updates > self.seen:
            self.seen = self.model._n_model_updates
            self.steps.append(self.model.num_timesteps)
            self.sizes.append((self.model.replay_buffer.size(), self.model.synthetic_buffer.size()))
        return True


def test_synthetic_buffer_path():
    assert synthetic_buffer_path("a/rb.pkl").as_posix() == "a/rb_synthetic.pkl"
    assert synthetic_buffer_path("a/rb").as_posix() == "a/rb_synthetic.pkl"


def test_save_and_load_synthetic_buffer_round_trip(tmp_path):
    model = _tiny()
    model.learn(150)
    model.save_synthetic_buffer(tmp_path / "syn.pkl")
    fresh = _tiny()
    fresh.load_synthetic_buffer(tmp_path / "syn.pkl")
    n = model.synthetic_buffer.size()
    assert isinstance(fresh.synthetic_buffer, ModelReplayBuffer) and fresh.synthetic_buffer.size() == n > 0
    np.testing.assert_array_equal(fresh.synthetic_buffer.rewards[:n], model.synthetic_buffer.rewards[:n])
    model.save_replay_buffer(tmp_path / "real.pkl", synthetic=False)
    with pytest.raises(TypeError, match="does not hold a synthetic buffer"):
        fresh.load_synthetic_buffer(tmp_path / "real.pkl")


def test_checkpoint_resume_continues_the_schedule_and_the_mixed_batches(tmp_path):
    straight = UpdateSteps()
    _tiny().learn(500, callback=straight)

    first = UpdateSteps()
    checkpoint = CheckpointCallback(250, str(tmp_path), save_replay_buffer=True)
    _tiny().learn(250, callback=[first, checkpoint])
    zip_path = tmp_path / "rl_model_250_steps.zip"
    rb_path = tmp_path / "rl_model_replay_buffer_250_steps.pkl"
    assert synthetic_buffer_path(rb_path).exists()  # CheckpointCallback carried the synthetic buffer

    resumed = SACWithModel.load(zip_path, env="Pendulum-v1", device="cpu")
    resumed.load_replay_buffer(rb_path)
    # SAC trains on the saved mixed data right away, not on 100 % real data until the next model update
    assert resumed.synthetic_buffer.size() == first.sizes[-1][1] > 0
    second = UpdateSteps(seen=resumed._n_model_updates)
    resumed.learn(250, callback=second, reset_num_timesteps=False)
    assert first.steps + second.steps == straight.steps == [100, 200, 300, 400, 500]
    # SB3 stores a step's transition after the callbacks ran, so a checkpoint holds one row fewer
    assert [s[1] for s in first.sizes + second.sizes] == [s[1] for s in straight.sizes]
    assert resumed._n_model_updates == 5 and resumed.num_timesteps == 500


def test_load_errors_name_the_path_and_the_cause(tmp_path):
    with pytest.raises(FileNotFoundError, match=r"no saved model at '.*missing\.zip'") as err:
        SACWithModel.load(tmp_path / "missing.zip")
    assert ".zip.zip'" not in str(err.value).split("(nor")[0]
    sac = SAC("MlpPolicy", "Pendulum-v1", policy_kwargs={"net_arch": [8]}, buffer_size=100)
    sac.save(tmp_path / "plain_sac.zip")
    with pytest.raises(ValueError, match=r"holds no dynamics ensemble.*SAC\.load"):
        SACWithModel.load(tmp_path / "plain_sac.zip")
    (tmp_path / "junk.zip").write_text("not a zip")
    with pytest.raises(ValueError, match="not a zip file"):
        SACWithModel.load(tmp_path / "junk.zip")
    model = _tiny()
    with pytest.raises(FileNotFoundError, match="replay buffer file not found"):
        model.load_replay_buffer(tmp_path / "nothing.pkl")


def _train_argv(tmp_path, *extra: str) -> list[str]:
    argv = ["--env", "Pendulum-v1", "-n", "300", "--log-folder", str(tmp_path), "--eval-episodes", "2"]
    argv += ["--no-progress", "--save-freq", "150"]
    argv += ["--hyperparams", "learning_starts=100", "model_max_epochs=2", "rollouts_per_step=5"]
    argv += ["model_train_freq=100", "policy_kwargs=dict(net_arch=[16])", "model_hidden=[16]"]
    return [*argv, *extra]


def test_train_cli_never_overwrites_a_run_and_its_evaluation_is_seeded(tmp_path):
    from sb3_uduc.train.driver import main as train_main

    assert train_main(_train_argv(tmp_path)) == 0
    assert train_main(_train_argv(tmp_path)) == 0
    first = tmp_path / "sac_with_model" / "Pendulum-v1_0"
    second = tmp_path / "sac_with_model" / "Pendulum-v1_0_2"
    assert (first / "model.zip").is_file() and (second / "model.zip").is_file()
    r1, r2 = (json.loads((d / "results.json").read_text()) for d in (first, second))
    assert r1["eval_seed"] == r2["eval_seed"] == 10_000
    # same seed, same training -> identical zips' policies -> identical seeded scores
    assert r1["eval_mean_return"] == r2["eval_mean_return"]
    assert (first / "checkpoint.zip").is_file() and (
        first / "checkpoint_replay_buffer_synthetic.pkl"
    ).is_file()


def test_train_cli_resume_continues_from_the_checkpoint(tmp_path, capsys):
    from sb3_uduc.train.driver import main as train_main

    run = tmp_path / "sac_with_model" / "Pendulum-v1_0"
    # an interrupted run: Ctrl-C right after the checkpoint at step 150 (in-process; tests below use a child)
    from sb3_uduc.train.run_folders import RunCheckpoint

    original = RunCheckpoint._on_step

    def step_then_stop(self):
        original(self)
        if self.num_timesteps == 150:
            raise KeyboardInterrupt
        return True

    RunCheckpoint._on_step = step_then_stop
    try:
        assert train_main(_train_argv(tmp_path)) == 130
    finally:
        RunCheckpoint._on_step = original
    assert json.loads((run / "checkpoint.json").read_text())["num_timesteps"] == 150
    assert not (run / "results.json").exists()
    assert train_main(["--resume", str(run), "--no-progress", "--eval-episodes", "1"]) == 0
    assert "resumed at step 150" in capsys.readouterr().out
    results = json.loads((run / "results.json").read_text())
    assert results["resumed_at"] == 150 and results["n_timesteps"] == 300
    model = SACWithModel.load(run / "model.zip")
    assert model.num_timesteps == 300 and model._n_model_updates == 3  # at 100 (before the stop), 200, 300
    assert not list(run.glob("progress_until_*")) and (run / "progress.csv").is_file()  # one continued log
    # a finished run, a missing folder and a contradicting --env are refused with one line
    assert train_main(["--resume", str(run)]) == 2
    assert "has finished" in capsys.readouterr().err
    assert train_main(["--resume", str(tmp_path / "nope")]) == 2
    assert "no config.yml" in capsys.readouterr().err
    assert train_main([]) == 2
    assert "--env is required" in capsys.readouterr().err


# --------------------------------------------------------------------------- killed and interrupted runs
#: A test-only child: ``python child.py STEP SIGNAL ARGV...`` runs ``train`` and sends itself SIGNAL (``SIGKILL``:
#: kill -9; ``SIGINT``: Ctrl-C) from inside the training loop when the env step reaches STEP, so the kill point is
#: exact (no sleep-and-poll).
_CHILD = """
import os, signal, sys
from sb3_uduc.train.run_folders import RunCheckpoint
step, sig = int(sys.argv[1]), getattr(signal, sys.argv[2])
original = RunCheckpoint._on_step
def on_step(self):
    if self.num_timesteps == step:
        os.kill(os.getpid(), sig)
    return original(self)
RunCheckpoint._on_step = on_step
from sb3_uduc.train.driver import main
sys.exit(main(sys.argv[3:]))
"""


def _child(tmp_path: Path, step: int, sig: str, argv: list[str]) -> subprocess.CompletedProcess[str]:
    script = tmp_path / "child.py"
    script.write_text(_CHILD)
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1]), "OMP_NUM_THREADS": "1"}
    cmd = [sys.executable, str(script), str(step), sig, *argv]
    return subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=600, check=False)


def _csv_rows(path: Path) -> list[dict[str, str]]:
    lines = path.read_text().splitlines()
    return list(csv.DictReader(lines[1:] if lines[0].startswith("#") else lines))


def _steps(path: Path) -> list[int]:
    return [int(float(r["time/total_timesteps"])) for r in _csv_rows(path) if r["time/total_timesteps"]]


def _argv(tmp_path: Path, n: int, save_freq: int, *extra: str) -> list[str]:
    argv = _train_argv(tmp_path, *extra)
    argv[argv.index("-n") + 1], argv[argv.index("--save-freq") + 1] = str(n), str(save_freq)
    return argv


@pytest.mark.slow
def test_a_resumed_run_logs_like_one_uninterrupted_run(tmp_path):
    """kill -9 at step 450 after the checkpoint at 250: the rows of steps 251-450 go, the rest continues."""
    from sb3_uduc.train.driver import main as train_main

    run = tmp_path / "sac_with_model" / "Pendulum-v1_0"
    killed = _child(tmp_path, 450, "SIGKILL", _argv(tmp_path, 600, 250))
    assert killed.returncode == -signal.SIGKILL, killed.stderr[-2000:]
    state = json.loads((run / "checkpoint.json").read_text())
    assert state["num_timesteps"] == 250 and state["monitor_episodes"] == 1 and state["wall_time_s"] > 0
    before = _csv_rows(run / "monitor.csv")
    steps_before = _steps(run / "progress.csv")
    assert [int(r["l"]) for r in before] == [200, 200]  # episodes ended at 200 and 400 (the latter is lost)
    assert any(250 < s <= 450 for s in steps_before)  # rows of the lost work

    assert train_main(["--resume", str(run), "--no-progress", "--eval-episodes", "1"]) == 0
    monitor = _csv_rows(run / "monitor.csv")
    # the episode of part one that ended before the checkpoint, then part two's (its env restarts at step 250)
    assert monitor[0] == before[0] and [int(r["l"]) for r in monitor] == [200, 200]
    times = [float(r["t"]) for r in monitor]
    assert times[1] > times[0] and times[1] >= state["monitor_time_s"]  # one clock over both parts
    steps = _steps(run / "progress.csv")
    assert [s for s in steps if s <= 250] == [s for s in steps_before if s <= 250]
    assert not set(steps) & {s for s in steps_before if 250 < s <= 450}  # the lost rows are gone
    assert steps == sorted(set(steps)) and steps[-1] == 600
    results = json.loads((run / "results.json").read_text())
    assert results["resumed_at"] == 250
    # wall time and its breakdown over the same parts (up to the checkpoint, then from it)
    assert results["wall_time_s"] >= state["wall_time_s"]
    assert results["wall_time_s"] >= sum(results["timings"].values())


@pytest.mark.slow
def test_ctrl_c_writes_a_checkpoint_and_prints_one_line(tmp_path):
    """Ctrl-C before the first checkpoint: one line naming the step and the --resume command, and it resumes."""
    from sb3_uduc.train.driver import main as train_main

    run = tmp_path / "sac_with_model" / "Pendulum-v1_0"
    interrupted = _child(tmp_path, 130, "SIGINT", _argv(tmp_path, 300, 250))
    assert interrupted.returncode == 130, interrupted.stderr[-2000:]
    lines = interrupted.stderr.strip().splitlines()
    assert lines == [
        f"interrupted at step 130: checkpoint written; resume with: python -m sb3_uduc train --resume {run}"
    ]
    assert "Traceback" not in interrupted.stdout
    assert json.loads((run / "checkpoint.json").read_text())["num_timesteps"] == 130
    assert train_main(["--resume", str(run), "--no-progress", "--eval-episodes", "1"]) == 0
    model = SACWithModel.load(run / "model.zip")
    assert model.num_timesteps == 300 and model._n_model_updates == 3  # at 100 (before Ctrl-C), 200, 300


def test_a_damaged_member_is_named_with_the_file(tmp_path):
    import zipfile

    path = tmp_path / "model.zip"
    _tiny().save(path)
    with zipfile.ZipFile(path) as archive:
        info = archive.getinfo("ensemble.pth")
    data = bytearray(path.read_bytes())
    start = (
        info.header_offset
        + 30
        + len(info.filename.encode())
        + int.from_bytes(data[info.header_offset + 28 : info.header_offset + 30], "little")
    )
    middle = start + info.compress_size // 2
    data[middle : middle + 16] = bytes(16)  # corrupt the member's data, not the zip's directory
    path.write_bytes(bytes(data))
    with pytest.raises(ValueError, match=r"model\.zip.*member 'ensemble\.pth' is damaged"):
        SACWithModel.load(path)
