"""ModelEnv: batched model rollouts, termination, horizon, NaN cutting, gymnasium API (check_env)."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from gymnasium.utils.env_checker import check_env

from sb3_uduc.buffers import ModelReplayBuffer
from sb3_uduc.dynamics import ProbabilisticEnsemble
from sb3_uduc.model_env.model_env import ModelEnv

OBS_DIM, ACT_DIM = 4, 2
OBS_SPACE = spaces.Box(-np.inf, np.inf, (OBS_DIM,), np.float32)
ACT_SPACE = spaces.Box(-2.0, 2.0, (ACT_DIM,), np.float32)


class FakeEnsemble(th.nn.Module):
    """Deterministic stand-in: next_obs = obs + 0.1 * sum(actions), reward = obs[:, 0]; records every call."""

    def __init__(self, nan_rows_above: float | None = None) -> None:
        super().__init__()
        self.obs_dim, self.act_dim, self.ensemble_size = OBS_DIM, ACT_DIM, 3
        self.dummy = th.nn.Parameter(th.zeros(1))
        self.calls: list[dict] = []
        self.nan_rows_above = nan_rows_above

    @property
    def device(self) -> th.device:
        return self.dummy.device

    def predict(self, obs, actions, member_idx=None, use_target=False, deterministic=False, generator=None):
        self.calls.append({"n": obs.shape[0], "actions": actions.clone(), "use_target": use_target})
        next_obs = obs + 0.1 * actions.sum(dim=1, keepdim=True)
        reward = obs[:, 0].clone()
        if self.nan_rows_above is not None:
            bad = obs[:, 1] > self.nan_rows_above
            next_obs[bad] = float("nan")
        return next_obs, reward


def _zero_policy(obs: th.Tensor) -> th.Tensor:
    return th.zeros(obs.shape[0], ACT_DIM)


def _one_policy(obs: th.Tensor) -> th.Tensor:
    return th.ones(obs.shape[0], ACT_DIM)


def test_rollout_one_forward_per_step_and_shapes():
    ens = FakeEnsemble()
    env = ModelEnv(ens, OBS_SPACE, ACT_SPACE)
    starts = np.zeros((50, OBS_DIM), dtype=np.float32)
    batch = env.rollout(_one_policy, starts, horizon=3)
    assert len(ens.calls) == 3 and all(c["n"] == 50 for c in ens.calls)
    assert batch.obs.shape == (150, OBS_DIM) and batch.next_obs.shape == (150, OBS_DIM)
    assert (
        batch.actions.shape == (150, ACT_DIM)
        and batch.rewards.shape == (150,)
        and batch.dones.shape == (150,)
    )
    assert batch.num_steps == 3 and batch.mean_length == 3.0 and batch.dones.sum() == 0
    # step t's next_obs is step t+1's obs: 0 -> 0.2 -> 0.4 -> 0.6 (actions sum to 2, times 0.1)
    np.testing.assert_allclose(batch.next_obs[100:], 0.6, atol=1e-6)
    assert ens.calls[0]["use_target"] is True  # Algorithm 1 rolls out with theta_bar by default


def test_termination_stops_rows_and_marks_done():
    ens = FakeEnsemble()
    env = ModelEnv(ens, OBS_SPACE, ACT_SPACE, termination_fn=lambda o: o[:, 0] > 0.25)
    starts = np.zeros((10, OBS_DIM), dtype=np.float32)
    starts[:4, 0] = 0.2  # these cross 0.25 at the first step
    batch = env.rollout(_one_policy, starts, horizon=5)
    assert batch.num_terminated == 10  # the others cross at step 2 (0.0 -> 0.2 -> 0.4)
    assert len(batch) == 4 * 1 + 6 * 2
    assert batch.dones.sum() == 10
    assert batch.num_steps == 2  # everything ended: no further forward pass
    assert len(ens.calls) == 2


def test_nonfinite_rows_are_cut_and_counted():
    ens = FakeEnsemble(nan_rows_above=0.5)
    env = ModelEnv(ens, OBS_SPACE, ACT_SPACE)
    starts = np.zeros((20, OBS_DIM), dtype=np.float32)
    starts[:7, 1] = 1.0
    batch = env.rollout(_zero_policy, starts, horizon=4)
    assert batch.num_nonfinite == 7 and env.num_nonfinite == 7
    assert len(batch) == 13 * 4
    for arr in (batch.obs, batch.next_obs, batch.rewards, batch.actions):
        assert np.isfinite(arr).all()


def test_gym_step_cuts_nan_rows_with_truncation():
    ens = FakeEnsemble(nan_rows_above=0.5)
    env = ModelEnv(ens, OBS_SPACE, ACT_SPACE, num_rollouts=3)
    starts = np.zeros((3, OBS_DIM), dtype=np.float32)
    starts[1, 1] = 1.0
    env.reset(options={"start_states": starts})
    obs2, rew, term, trunc, info = env.step(np.zeros((3, ACT_DIM), dtype=np.float32))
    assert np.isfinite(obs2).all() and np.isfinite(rew).all()
    assert info["nonfinite"].tolist() == [False, True, False]
    assert trunc.tolist() == [False, True, False] and not term.any()
    np.testing.assert_array_equal(obs2[1], starts[1])  # kept its last finite observation
    # the cut row stays ended: it is not stepped again
    assert ens.calls[-1]["n"] == 3
    env.step(np.zeros((3, ACT_DIM), dtype=np.float32))
    assert ens.calls[-1]["n"] == 2
    assert env.num_nonfinite == 1


def test_gym_step_scales_actions_and_truncates_at_horizon():
    ens = FakeEnsemble()
    env = ModelEnv(ens, OBS_SPACE, ACT_SPACE, num_rollouts=2, horizon=2)
    env.reset(options={"start_states": np.zeros((2, OBS_DIM), dtype=np.float32)})
    _, _, _, trunc, _ = env.step(np.array([[2.0, -2.0], [0.0, 1.0]], dtype=np.float32))
    np.testing.assert_allclose(
        ens.calls[-1]["actions"].numpy(), [[1.0, -1.0], [0.0, 0.5]]
    )  # [-2, 2] -> [-1, 1]
    assert not trunc.any()
    _, _, _, trunc, _ = env.step(np.zeros((2, ACT_DIM), dtype=np.float32))
    assert trunc.all()


def test_reset_validates_start_states_and_options():
    env = ModelEnv(FakeEnsemble(), OBS_SPACE, ACT_SPACE, num_rollouts=2)
    with pytest.raises(ValueError, match="needs start states"):
        env.reset()
    with pytest.raises(ValueError, match=r"shape \[N, 4\]"):
        env.reset(options={"start_states": np.zeros((2, 3))})
    with pytest.raises(ValueError, match="expected 2 start state"):
        env.reset(options={"start_states": np.zeros((5, OBS_DIM))})
    with pytest.raises(ValueError, match="valid options"):
        env.reset(options={"starts": np.zeros((2, OBS_DIM))})
    with pytest.raises(ValueError, match="obs_dim"):
        ModelEnv(FakeEnsemble(), spaces.Box(-1, 1, (5,), np.float32), ACT_SPACE)


@pytest.mark.parametrize("obs_space", [OBS_SPACE, spaces.Box(-8.0, 8.0, (OBS_DIM,), np.float32)])
def test_single_rollout_view_passes_check_env(obs_space):
    th.manual_seed(0)
    ens = ProbabilisticEnsemble(OBS_DIM, ACT_DIM, ensemble_size=3, hidden_sizes=(16, 16), device="cpu")
    pool = np.random.default_rng(0).uniform(-1, 1, size=(32, OBS_DIM)).astype(np.float32)
    env = ModelEnv(ens, obs_space, ACT_SPACE, start_states=pool, horizon=10, seed=0)
    check_env(env, skip_render_check=True)
    obs, _ = env.reset(seed=3)
    assert obs.shape == (OBS_DIM,)
    obs, rew, term, trunc, _ = env.step(ACT_SPACE.sample())
    assert (
        obs.shape == (OBS_DIM,)
        and isinstance(rew, float)
        and isinstance(term, bool)
        and isinstance(trunc, bool)
    )


def test_real_ensemble_rollout_is_seeded_and_random_member():
    ens = ProbabilisticEnsemble(OBS_DIM, ACT_DIM, ensemble_size=5, hidden_sizes=(16,), device="cpu")
    starts = np.random.default_rng(1).normal(size=(200, OBS_DIM)).astype(np.float32)
    a = ModelEnv(ens, OBS_SPACE, ACT_SPACE, seed=7, deterministic=True).rollout(_one_policy, starts, 1)
    b = ModelEnv(ens, OBS_SPACE, ACT_SPACE, seed=7, deterministic=True).rollout(_one_policy, starts, 1)
    np.testing.assert_array_equal(a.next_obs, b.next_obs)
    # deterministic means per member: a random member per row gives >1 distinct prediction for identical rows
    same = np.repeat(starts[:1], 200, axis=0)
    c = ModelEnv(ens, OBS_SPACE, ACT_SPACE, seed=7, deterministic=True).rollout(_one_policy, same, 1)
    assert len(np.unique(c.next_obs[:, 0].round(6))) > 1


def test_model_replay_buffer_batch_write_wraps_and_resizes(device):
    buf = ModelReplayBuffer(10, OBS_SPACE, ACT_SPACE, device=device)
    n = 14
    obs = np.arange(n * OBS_DIM, dtype=np.float32).reshape(n, OBS_DIM)
    buf.add_batch(obs, obs + 1, np.zeros((n, ACT_DIM)), np.arange(n, dtype=np.float32), np.zeros(n))
    assert buf.size() == 10 and buf.full and buf.n_added == 14
    assert sorted(buf.rewards[:, 0].tolist()) == list(range(4, 14))  # the newest 10 survive
    batch = buf.sample(4)
    assert batch.observations.device.type == device and batch.observations.shape == (4, OBS_DIM)
    buf.resize(6)
    assert buf.size() == 6 and sorted(buf.rewards[: buf.size(), 0].tolist()) == list(range(8, 14))
    buf.resize(20)
    assert buf.size() == 6 and not buf.full and buf.pos == 6
    with pytest.raises(ValueError, match="must have shape"):
        buf.add_batch(obs[:2], obs[:2], np.zeros((2, 3)), np.zeros(2), np.zeros(2))
