"""SACWithModel: synthetic buffer filling, real/synthetic separation, mixed batches, save/load, seeding, options."""

from __future__ import annotations

import zipfile

import numpy as np
import pytest
import torch as th
from stable_baselines3 import SAC
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.callbacks import BaseCallback, CallbackList

from sb3_uduc.buffers import MixedReplayBuffer, ModelReplayBuffer, as_mixed
from sb3_uduc.callbacks import ModelRolloutCallback, rollout_length
from sb3_uduc.dynamics.losses import NLL
from sb3_uduc.envs.cartpole import cartpole_terminated
from sb3_uduc.sac_with_model import SACWithModel, UnknownOptionError

#: tiny settings: small nets, model every 100 steps, 10 rollouts per step (1000 starts), length 2
TINY = {
    "learning_starts": 100,
    "batch_size": 32,
    "policy_kwargs": {"net_arch": [16, 16]},
    "ensemble_size": 3,
    "model_hidden": [16, 16],
    "model_batch_size": 32,
    "model_train_freq": 100,
    "model_max_epochs": 2,
    "rollouts_per_step": 10,
    "rollout_schedule": [1, 2, 2, 2],
    "epoch_length": 100,
    "retain_epochs": 2,
    "zoo_variant": None,
}


def _tiny(env_id: str = "Pendulum-v1", **kw) -> SACWithModel:
    return SACWithModel("MlpPolicy", env_id, **{**TINY, "seed": 0, **kw})


def test_learns_on_each_device(device):
    """Ensemble, rollouts, both buffers and the SAC update on ``device`` (``make test-gpu``: on CUDA)."""
    model = _tiny(device=device)
    model.learn(250)
    assert model._n_model_updates == 2 and model.synthetic_buffer.size() > 0
    assert model.ensemble.device.type == device and model.device.type == device
    batch = model.synthetic_buffer.sample(8)
    assert batch.observations.device.type == device
    assert all(bool(th.isfinite(p).all()) for p in model.policy.parameters())


def test_rollout_length_schedule():
    assert [rollout_length(e, [20, 150, 1, 1]) for e in (0, 50, 500)] == [1, 1, 1]
    assert [rollout_length(e, [20, 300, 1, 25]) for e in (0, 20, 160, 300, 400)] == [1, 1, 13, 25, 25]
    with pytest.raises(ValueError, match="epoch_a, epoch_b, len_a, len_b"):
        rollout_length(0, [1, 2, 3])


def test_pendulum_fills_synthetic_buffer_and_keeps_real_buffer_real():
    model = _tiny()
    model.learn(350)
    # model updates at steps 100, 200, 300; each starts 10 * 100 rollouts of length 2 (Pendulum never ends)
    assert model._n_model_updates == 3
    syn = model.synthetic_buffer
    assert isinstance(syn, ModelReplayBuffer)
    assert syn.buffer_size == 2 * 100 * 10 * 2  # retain_epochs * epoch_length * rollouts_per_step * length
    assert syn.n_added == 3 * 1000 * 2 and syn.size() == syn.buffer_size
    assert syn.observations.shape == (4000, 1, 3) and syn.actions.shape == (4000, 1, 1)
    assert np.abs(syn.actions).max() <= 1.0  # SB3's scaled action convention
    assert syn.dones.sum() == 0
    # the real buffer holds exactly the env steps, and they obey Pendulum's physics (cos^2 + sin^2 = 1),
    # which the (tiny, barely trained) model's predictions do not
    real = model.replay_buffer
    assert real.size() == 350
    radius = real.next_observations[:350, 0, 0] ** 2 + real.next_observations[:350, 0, 1] ** 2
    np.testing.assert_allclose(radius, 1.0, atol=1e-5)
    syn_radius = syn.next_observations[:, 0, 0] ** 2 + syn.next_observations[:, 0, 1] ** 2
    assert np.abs(syn_radius - 1.0).max() > 1e-3
    logged = model.logger.name_to_value
    for key in ("model/holdout_mse", "model/synthetic_size", "model/rollout_length", "model/rollout_time_s"):
        assert key in logged
    assert (
        model.timings["model_train_s"] > 0
        and model.timings["rollout_s"] > 0
        and model.timings["sac_train_s"] > 0
    )


def test_uduc_cartpole_terminations_reach_the_synthetic_buffer():
    model = _tiny("UDUC/CartpoleBalance-v0", rollout_schedule=[1, 2, 3, 3], retain_epochs=1)
    model.learn(250)
    assert model._n_model_updates == 2
    syn, logged = model.synthetic_buffer, model.logger.name_to_value
    n = syn.size()
    assert syn.observations.shape[-1] == 4 and syn.actions.shape[-1] == 1
    # 2 updates x 1000 starts, each row kept for 1..3 steps (it stops when it leaves the upright limits)
    assert 2 * 1000 - logged["model/nonfinite"] <= syn.n_added <= 2 * 1000 * 3
    assert model.model_env.termination_fn is cartpole_terminated
    # rows end through the upright limits: every stored done=1 row's next_obs is outside them
    dones = syn.dones[:n, 0] > 0
    assert dones.any()  # the barely trained model drifts out of the limits (seeded run)
    nxt = syn.next_observations[:n, 0][dones]
    assert np.all((np.abs(nxt[:, 0]) > 2.4) | (np.abs(nxt[:, 2]) > 12 * 2 * np.pi / 360))
    assert model.replay_buffer.size() == 250


def test_mixed_batches_have_the_requested_real_fraction():
    model = _tiny(real_ratio=0.25)
    model.learn(200)
    buffer = model.replay_buffer
    assert isinstance(buffer, MixedReplayBuffer) and buffer.synthetic_buffer is model.synthetic_buffer
    assert model.replay_buffer_class is ReplayBuffer  # SB3's choice, as recorded in the zip, is unchanged
    calls = {"real": 0, "syn": 0}
    real_sample, syn_sample = buffer.sample_real, model.synthetic_buffer.sample

    def count(name, fn):
        def wrapped(n, env=None):
            calls[name] += n
            return fn(n, env=env)

        return wrapped

    buffer.sample_real = count("real", real_sample)
    model.synthetic_buffer.sample = count("syn", syn_sample)
    model.train(gradient_steps=3, batch_size=40)
    assert calls == {"real": 3 * 10, "syn": 3 * 30} and buffer.last_counts == (10, 30)
    assert model.replay_buffer is buffer and buffer.size() == 200  # it holds the real rows only
    model.real_ratio = 0.5  # the learner's option is read at every train()
    model.train(gradient_steps=1, batch_size=40)
    assert buffer.last_counts == (20, 20)

    # the buffer itself, with marked data: real rewards +1, synthetic -1
    real = MixedReplayBuffer(50, model.observation_space, model.action_space, device="cpu")
    for _ in range(50):
        real.add(np.zeros((1, 3)), np.zeros((1, 3)), np.zeros((1, 1)), np.ones(1), np.zeros(1), [{}])
    assert int((real.sample(64).rewards > 0).sum()) == 64  # nothing attached: every row real
    syn = ModelReplayBuffer(50, model.observation_space, model.action_space, device="cpu")
    syn.add_batch(np.zeros((50, 3)), np.zeros((50, 3)), np.zeros((50, 1)), -np.ones(50), np.zeros(50))
    real.set_mixing(syn, real_ratio=0.05)
    batch = real.sample(256)
    assert batch.rewards.shape == (256, 1) and int((batch.rewards > 0).sum()) == int(0.05 * 256)
    empty = ModelReplayBuffer(5, model.observation_space, model.action_space, device="cpu")
    real.set_mixing(empty, 0.05)
    assert int((real.sample(64).rewards > 0).sum()) == 64
    with pytest.raises(ValueError, match="real_ratio"):
        real.set_mixing(syn, 1.5)


def test_the_real_buffer_saves_as_sb3s_plain_buffer(tmp_path):
    """``save_replay_buffer`` writes SB3's file for the plain buffer (no synthetic rows): byte for byte what SB3
    writes for it, loadable by a model-free SAC; loading it back mixes again."""
    import pickle

    model = _tiny()
    model.learn(150)
    model.save_replay_buffer(tmp_path / "rb.pkl")
    plain = pickle.loads((tmp_path / "rb.pkl").read_bytes())
    assert type(plain) is ReplayBuffer and plain.size() == 150 and not hasattr(plain, "synthetic_buffer")
    sac = SAC("MlpPolicy", "Pendulum-v1", policy_kwargs={"net_arch": [8]}, buffer_size=10)
    sac.load_replay_buffer(tmp_path / "rb.pkl")
    np.testing.assert_array_equal(sac.replay_buffer.observations, model.replay_buffer.observations)
    sac.save_replay_buffer(tmp_path / "sb3.pkl")
    assert (tmp_path / "sb3.pkl").read_bytes() == (tmp_path / "rb.pkl").read_bytes()
    fresh = _tiny()
    fresh.load_replay_buffer(tmp_path / "rb.pkl")
    assert isinstance(fresh.replay_buffer, MixedReplayBuffer) and fresh.replay_buffer.size() == 150
    assert fresh.replay_buffer.synthetic_buffer is fresh.synthetic_buffer
    assert fresh.synthetic_buffer.size() == model.synthetic_buffer.size() > 0  # the file beside it
    # a pickle or a copy of the mixed buffer itself holds no synthetic buffer either
    again = pickle.loads(pickle.dumps(model.replay_buffer))
    assert type(again) is MixedReplayBuffer and again.synthetic_buffer is None and again.size() == 150
    assert as_mixed(again) is again


def test_the_model_update_of_step_k_sees_the_k_minus_1_rows_before_it():
    """The seam of the schedule (docs/ARCHITECTURE.md, "The env step"): the update runs in a callback, after the
    env step and before SB3 stores its transition, and before the user's callbacks of the same step."""
    seen = []

    class Seen(BaseCallback):
        def _on_step(self) -> bool:
            if self.model._n_model_updates > len(seen):
                seen.append((self.num_timesteps, self.model._last_model_step))
            return True

    model = _tiny()
    fit = model.trainer.fit_buffer
    sizes = []
    model.trainer.fit_buffer = lambda buffer, **kw: (sizes.append(buffer.size()), fit(buffer, **kw))[1]
    model.learn(210, callback=Seen())
    assert sizes == [99, 199] and seen == [(100, 100), (200, 200)]


def test_save_load_round_trip(tmp_path):
    model = _tiny()
    model.learn(250)
    path = tmp_path / "swm.zip"
    model.save(path)
    with zipfile.ZipFile(path) as zf:
        names = zf.namelist()
    assert "ensemble.pth" in names and "trainer.optimizer.pth" in names
    loaded = SACWithModel.load(path, env="Pendulum-v1", device="cpu")
    obs = model.replay_buffer.observations[:64, 0]
    np.testing.assert_array_equal(
        model.predict(obs, deterministic=True)[0], loaded.predict(obs, deterministic=True)[0]
    )
    o = th.as_tensor(obs)
    a = th.as_tensor(model.replay_buffer.actions[:64, 0])
    idx = th.arange(64) % 3
    for use_target in (False, True):
        p1 = model.ensemble.predict(o, a, member_idx=idx, use_target=use_target, deterministic=True)
        p2 = loaded.ensemble.predict(o, a, member_idx=idx, use_target=use_target, deterministic=True)
        th.testing.assert_close(p1, p2, rtol=0, atol=0)
    th.testing.assert_close(model.ensemble.input_mean, loaded.ensemble.input_mean)
    s1, s2 = model.trainer.optimizer.state_dict(), loaded.trainer.optimizer.state_dict()
    th.testing.assert_close(s1["state"][0]["exp_avg"], s2["state"][0]["exp_avg"])
    assert loaded.trainer.num_rounds == model.trainer.num_rounds == 2
    assert loaded.synthetic_buffer.size() == 0  # not saved
    assert loaded.model_loss == "uduc" and loaded._last_model_step == model._last_model_step
    loaded.learn(120, reset_num_timesteps=False)
    assert loaded._n_model_updates == 3 and loaded.synthetic_buffer.size() > 0


def test_save_replay_buffer_holds_only_real_data(tmp_path):
    model = _tiny()
    model.learn(210)
    model.save_replay_buffer(tmp_path / "rb.pkl")
    fresh = _tiny()
    fresh.load_replay_buffer(tmp_path / "rb.pkl")
    assert fresh.replay_buffer.size() == 210 and not isinstance(fresh.replay_buffer, ModelReplayBuffer)


def test_same_seed_same_results():
    runs = []
    for _ in range(2):
        model = _tiny(seed=3)
        model.learn(220)
        runs.append(model)
    a, b = runs
    for pa, pb in zip(a.policy.parameters(), b.policy.parameters(), strict=True):
        th.testing.assert_close(pa, pb, rtol=0, atol=0)
    np.testing.assert_array_equal(a.synthetic_buffer.next_observations, b.synthetic_buffer.next_observations)
    c = _tiny(seed=4)
    c.learn(220)
    assert not np.array_equal(a.synthetic_buffer.next_observations, c.synthetic_buffer.next_observations)


def test_callback_with_progress_bar_and_callback_list():
    class Counter(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.steps = 0

        def _on_step(self) -> bool:
            self.steps += 1
            return True

    counter, other = Counter(), Counter()
    model = _tiny()
    model.learn(210, callback=CallbackList([counter, other]), progress_bar=True)
    assert counter.steps == other.steps == 210 and model._n_model_updates == 2
    model2 = _tiny()
    model2.learn(110, callback=[Counter()], progress_bar=True)
    assert model2._n_model_updates == 1
    # the callback refuses algorithms without the model hooks
    sac = SAC("MlpPolicy", "Pendulum-v1", learning_starts=10, policy_kwargs={"net_arch": [8]})
    with pytest.raises(TypeError, match="train_model"):
        sac.learn(5, callback=ModelRolloutCallback())


def test_learn_without_timesteps_uses_n_timesteps_and_zoo_defaults():
    model = _tiny(n_timesteps=130)
    model.learn()
    assert model.num_timesteps == 130
    with pytest.raises(ValueError, match="total_timesteps"):
        _tiny().learn()
    # nothing but the env (and neutral options): the bundled zoo entry supplies the defaults
    auto = SACWithModel("Pendulum-v1", seed=1)
    assert auto.ensemble_size == 3 and auto.n_timesteps == 2000 and auto.rollouts_per_step == 20
    assert auto.policy_kwargs["net_arch"] == [64, 64]
    # any real option switches the zoo defaults off
    with pytest.warns(UserWarning, match=r"does not use the zoo entry 'Pendulum-v1'.*from_zoo"):
        manual = SACWithModel("Pendulum-v1", learning_starts=10)
    assert manual.ensemble_size == 5 and manual.n_timesteps is None


def test_paper_defaults_for_a_suite_id():
    model = SACWithModel("UDUC/WalkerStand-v0", buffer_size=1000, zoo_variant="paper")
    assert model.gradient_steps == 20 and model.target_update_interval == 4 and model.batch_size == 256
    assert model.policy_kwargs["net_arch"] == {"pi": [1024, 1024], "qf": [1024, 1024]}
    assert model.target_entropy == -3.0 and model.model_train_freq == 250 and model.rollouts_per_step == 400
    assert model.trainer.reg_coef == pytest.approx(0.01) and model.trainer.loss_name == "uduc"
    assert model.ent_coef_optimizer.param_groups[0]["lr"] == pytest.approx(3e-3)
    assert model.synthetic_buffer.buffer_size == 400 * 1000  # retain 1 epoch of 1000 steps x 400 rollouts x 1
    nll = SACWithModel("UDUC/WalkerStand-v0", model_loss="nll", buffer_size=1000, zoo_variant="cpu")
    assert nll.trainer.loss == NLL() and nll.trainer.reg_coef == 0.0 and nll.gradient_steps == 10


def test_ent_coef_lr_survives_train():
    model = _tiny(ent_coef_lr=1e-2, learning_rate=1e-4)
    model.learn(130)
    assert model.ent_coef_optimizer.param_groups[0]["lr"] == pytest.approx(1e-2)
    assert model.actor.optimizer.param_groups[0]["lr"] == pytest.approx(1e-4)


def test_unknown_and_invalid_options_fail_clearly():
    with pytest.raises(
        UnknownOptionError, match=r"'model_los' \(did you mean 'model_loss'\?\); valid options: .*real_ratio"
    ):
        SACWithModel("Pendulum-v1", model_los="nll")
    assert issubclass(UnknownOptionError, TypeError) and issubclass(UnknownOptionError, ValueError)
    with pytest.raises(ValueError, match="valid choices: nll, l2, fdiv, uduc"):
        _tiny(model_loss="mse")
    with pytest.raises(ValueError, match="real_ratio"):
        _tiny(real_ratio=2.0)
    with pytest.raises(ValueError, match="an entry for model_loss='fdiv'"):
        _tiny(model_loss="fdiv", reg_coef={"uduc": 0.1})
    with pytest.raises(ValueError, match="needs an environment"):
        SACWithModel("MlpPolicy")


def test_model_updates_log_holdout_r2_per_observation_group():
    """Every model update reports held-out R^2, overall and per dm_control observation group."""
    from stable_baselines3.common.logger import configure

    model = SACWithModel(
        "MlpPolicy", "UDUC/WalkerStand-v0", **{**TINY, "seed": 0, "gradient_steps": 1, "model_max_steps": 20}
    )
    model.set_logger(configure(None, []))
    model.learn(250)
    stats = model.last_model_stats
    for key in ("holdout_r2", "holdout_r2_orientations", "holdout_r2_height", "holdout_r2_velocity"):
        assert key in stats and np.isfinite(stats[key]), (key, stats)
    assert "holdout_r2_reward" in stats
    assert model.logger.name_to_value["model/holdout_r2"] == stats["holdout_r2"]
    assert stats["holdout_r2"] <= 1.0


def test_zip_without_the_learner_candidate_options_loads(tmp_path):
    """A zip written before ``actor_update_interval``, ``reset_interval`` and the LayerNorm policy existed (its
    data has none of their keys) loads with their defaults and trains as before."""
    import json
    import zipfile

    model = _tiny()
    model.learn(60)
    path = tmp_path / "new.zip"
    model.save(path)
    old = tmp_path / "old.zip"
    with zipfile.ZipFile(path) as src, zipfile.ZipFile(old, "w") as dst:
        for item in src.infolist():
            raw = src.read(item.filename)
            if item.filename == "data":
                data = json.loads(raw)
                for key in ("actor_update_interval", "reset_interval", "_n_resets"):
                    data.pop(key, None)
                raw = json.dumps(data).encode()
            dst.writestr(item, raw)
    loaded = SACWithModel.load(old)
    assert loaded.actor_update_interval == 1 and loaded.reset_interval is None
    assert type(loaded.policy).__module__ == "stable_baselines3.sac.policies"
    obs = np.zeros((1, 3), np.float32)
    np.testing.assert_array_equal(
        loaded.predict(obs, deterministic=True)[0], model.predict(obs, deterministic=True)[0]
    )
    loaded.set_env(model.get_env())
    loaded.learn(10, reset_num_timesteps=False)
