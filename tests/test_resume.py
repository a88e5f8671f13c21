"""Resume: the synthetic buffer travels with the replay buffer, the schedule continues exactly, clear load errors."""

from __future__ import annotations

import json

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
    # an interrupted run: stop right after the checkpoint at step 150
    with pytest.raises(KeyboardInterrupt):
        from sb3_uduc.train.run_folders import RunCheckpoint

        original = RunCheckpoint.save

        def save_then_stop(self):
            original(self)
            raise KeyboardInterrupt

        RunCheckpoint.save = save_then_stop
        try:
            train_main(_train_argv(tmp_path))
        finally:
            RunCheckpoint.save = original
    assert json.loads((run / "checkpoint.json").read_text())["num_timesteps"] == 150
    assert not (run / "results.json").exists()
    assert train_main(["--resume", str(run), "--no-progress", "--eval-episodes", "1"]) == 0
    assert "resumed at step 150" in capsys.readouterr().out
    results = json.loads((run / "results.json").read_text())
    assert results["resumed_at"] == 150 and results["n_timesteps"] == 300
    model = SACWithModel.load(run / "model.zip")
    assert model.num_timesteps == 300 and model._n_model_updates == 3  # at 100 (before the stop), 200, 300
    assert (run / "progress_until_150.csv").is_file() and (run / "progress.csv").is_file()
    # a finished run, a missing folder and a contradicting --env are refused with one line
    assert train_main(["--resume", str(run)]) == 2
    assert "has finished" in capsys.readouterr().err
    assert train_main(["--resume", str(tmp_path / "nope")]) == 2
    assert "no config.yml" in capsys.readouterr().err
    assert train_main([]) == 2
    assert "--env is required" in capsys.readouterr().err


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
