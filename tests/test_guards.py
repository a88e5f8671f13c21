"""Guards: NaN in real transitions, non-finite ensemble weights, absurd model predictions cut by bounds."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from test_model_env import ACT_DIM, ACT_SPACE, OBS_DIM, OBS_SPACE, FakeEnsemble, _zero_policy
from test_sac_with_model import _tiny

from sb3_uduc.fast_sac.fast_sac import FastSAC
from sb3_uduc.guards import NonFiniteModelError, NonFiniteTransitionError, check_real_transition
from sb3_uduc.model_env.bounds import PredictionBounds
from sb3_uduc.model_env.model_env import ModelEnv


class NaNAt(gym.Wrapper):
    """Pendulum whose observation at the ``step``-th env step (counted from construction) is NaN."""

    def __init__(self, step: int, what: str = "obs") -> None:
        super().__init__(gym.make("Pendulum-v1"))
        self.at, self.what, self.t = step, what, 0

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        self.t += 1
        if self.t == self.at:
            if self.what == "obs":
                obs = obs.copy()
                obs[1] = np.nan
            else:
                reward = float("inf")
        return obs, reward, terminated, truncated, info


@pytest.mark.parametrize("what, label", [("obs", "next observation"), ("reward", "reward")])
def test_nan_in_a_real_transition_stops_at_the_step_with_the_array_named(what, label):
    model = _tiny(env_id=NaNAt(37, what))
    with pytest.raises(NonFiniteTransitionError, match=rf"non-finite {label} at env step 37") as err:
        model.learn(60)
    assert "index" in str(err.value)
    assert model.replay_buffer.size() == 36  # the bad row was not stored


def test_the_check_runs_after_the_callbacks_and_only_when_the_transition_is_stored():
    """Where ``_store_transition`` ran it: after every callback of the step (the model update included), and not
    at all when a callback stops training at that step (SB3 then stores nothing)."""
    from stable_baselines3.common.callbacks import BaseCallback

    from sb3_uduc.guards import RealTransitionCheck

    assert "_store_transition" not in vars(RealTransitionCheck)  # no SB3 method overridden for it
    seen = []

    class Last(BaseCallback):
        def _on_step(self) -> bool:
            seen.append(self.num_timesteps)
            return self.num_timesteps < 37  # stop at the bad step

    model = _tiny(env_id=NaNAt(37))
    model.learn(60, callback=Last())  # no error: the bad row is never stored
    assert seen[-1] == 37 and model.replay_buffer.size() == 36


def test_fast_sac_checks_real_transitions_too():
    model = FastSAC("MlpPolicy", NaNAt(12), learning_starts=5, batch_size=8, policy_kwargs={"net_arch": [8]})
    with pytest.raises(NonFiniteTransitionError, match="at env step 12"):
        model.learn(30)


def test_terminal_observation_is_checked():
    infos = [{"terminal_observation": np.array([0.0, np.nan])}]
    with pytest.raises(NonFiniteTransitionError, match="terminal observation of env 0"):
        check_real_transition(5, np.zeros((1, 2)), np.zeros(1), np.zeros((1, 1)), infos)
    check_real_transition(5, np.zeros((1, 2)), np.zeros(1), np.zeros((1, 1)), [{}])  # finite: no error


def test_nonfinite_ensemble_weights_are_named_before_fit_and_rollout():
    model = _tiny()
    model.learn(150)  # one model update at step 100
    size = model.synthetic_buffer.size()
    with th.no_grad():
        next(model.ensemble.parameters()).view(-1)[0] = float("nan")
    with pytest.raises(
        NonFiniteModelError, match="weights are non-finite before the model rollout at env step 150"
    ):
        model.rollout_model()
    with pytest.raises(NonFiniteModelError, match="model fit") as err:
        model.train_model()
    assert next(iter(dict(model.ensemble.named_parameters()))) in str(err.value)
    assert model.synthetic_buffer.size() == size


class AbsurdEnsemble(FakeEnsemble):
    """FakeEnsemble whose reward is 1e38 for rows with obs[:, 1] > 0.5."""

    def predict(self, obs, actions, **kw):
        next_obs, reward = super().predict(obs, actions, **kw)
        reward[obs[:, 1] > 0.5] = 1e38
        return next_obs, reward


def test_bounds_cut_absurd_predictions_and_count_them():
    data = np.random.default_rng(0).uniform(-1, 1, (100, OBS_DIM))
    bounds = PredictionBounds.from_data(data, np.linspace(-1, 1, 100), margin=0.5)
    np.testing.assert_allclose(bounds.obs_low, data.min(0) - 0.5 * (data.max(0) - data.min(0)), rtol=1e-6)
    assert bounds.reward_low == pytest.approx(-2.0) and bounds.reward_high == pytest.approx(2.0)
    env = ModelEnv(AbsurdEnsemble(), OBS_SPACE, ACT_SPACE, bounds=bounds)
    starts = np.zeros((20, OBS_DIM), dtype=np.float32)
    starts[:6, 1] = 0.9
    batch = env.rollout(_zero_policy, starts, horizon=3)
    assert batch.num_out_of_range == 6 and batch.num_nonfinite == 0 and env.num_out_of_range == 6
    assert len(batch) == 14 * 3 and np.abs(batch.rewards).max() < 2.0
    env.set_bounds(None)  # without bounds, the absurd rows are kept
    assert env.rollout(_zero_policy, starts, horizon=1).num_out_of_range == 0


def test_gym_step_flags_out_of_range_rows():
    bounds = PredictionBounds.from_data(np.zeros((2, OBS_DIM)), np.array([-1.0, 1.0]), margin=1.0)
    env = ModelEnv(AbsurdEnsemble(), OBS_SPACE, ACT_SPACE, num_rollouts=2, bounds=bounds)
    starts = np.zeros((2, OBS_DIM), dtype=np.float32)
    starts[0, 1] = 0.0005  # within the margin times the constant dimensions' width 1e-3 * (1 + 0)
    starts[1, 1] = 0.9
    env.reset(options={"start_states": starts})
    _, rew, _, trunc, info = env.step(np.zeros((2, ACT_DIM), dtype=np.float32))
    assert info["out_of_range"].tolist() == [False, True] and trunc.tolist() == [False, True]
    assert rew[1] == 0.0


def test_bad_bounds_are_refused():
    with pytest.raises(ValueError, match="margin must be >= 0"):
        PredictionBounds.from_data(np.zeros((3, 2)), np.zeros(3), margin=-1)
    env = ModelEnv(FakeEnsemble(), OBS_SPACE, ACT_SPACE)
    with pytest.raises(ValueError, match="obs_dim=4"):
        env.set_bounds(PredictionBounds(np.zeros(3), np.ones(3), 0.0, 1.0))


def test_sac_with_model_cuts_and_logs_out_of_range_rollouts():
    model = _tiny()
    model.learn(150)
    size = model.synthetic_buffer.size()
    predict = model.ensemble.predict

    def absurd(obs, actions, **kw):
        next_obs, reward = predict(obs, actions, **kw)
        return next_obs, th.full_like(reward, 1e38)

    model.ensemble.predict = absurd
    stats = model.rollout_model()
    assert stats["rollout_out_of_range"] == stats["num_starts"] and stats["num_added"] == 0
    assert model.synthetic_buffer.size() == size  # nothing absurd reached SAC's buffer
    assert model.last_model_stats["rollout_out_of_range"] == stats["num_starts"]
    model.rollout_bound_margin = None  # the guard off: the rows go in
    assert model.rollout_model()["num_added"] > 0


def test_rollout_bound_margin_is_validated():
    with pytest.raises(ValueError, match="rollout_bound_margin"):
        _tiny(rollout_bound_margin=-0.5)
