"""The evaluation episodes' fast deterministic predictor plays SB3's own actions to the last bit."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
import torch as th
from stable_baselines3 import SAC, TD3
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.sac.policies import Actor

from sb3_uduc.evaluation.episodes import deterministic_predictor, evaluate_episodes, make_eval_env
from sb3_uduc.fast_sac.fast_sac import FastSAC

ENV = "UDUC/CartpoleBalance-v0"


def _models() -> dict[str, Any]:
    from sb3_contrib import TQC, CrossQ

    env = make_eval_env(ENV)

    def small(**extra: Any) -> dict[str, Any]:  # a new dict each: SB3 adds its own keys to it
        return {"net_arch": [32, 32], **extra}

    return {
        "sac": SAC("MlpPolicy", env, policy_kwargs=small(), seed=1, device="cpu"),
        "fast-sac-layernorm": FastSAC(
            "MlpPolicy", env, policy_kwargs=small(actor_layer_norm=True), seed=2, device="cpu"
        ),
        "td3": TD3("MlpPolicy", env, policy_kwargs=small(), seed=3, device="cpu"),
        "tqc": TQC("MlpPolicy", env, policy_kwargs=small(), seed=4, device="cpu"),
        "crossq": CrossQ("MlpPolicy", env, policy_kwargs=small(), seed=5, device="cpu"),
    }


def _perturb_weights(model: Any, seed: int) -> None:
    # SB3 initializes the action head small; larger weights make the actions reach tanh's flat part too
    gen = th.Generator().manual_seed(seed)
    with th.no_grad():
        for p in model.policy.parameters():
            p.add_(th.randn(p.shape, generator=gen) * 0.5)


@pytest.fixture(scope="module")
def models() -> dict[str, Any]:
    built = _models()
    for i, model in enumerate(built.values()):
        _perturb_weights(model, i)
    return built


@pytest.mark.parametrize("name", ["sac", "fast-sac-layernorm", "td3", "tqc", "crossq"])
def test_fast_predictor_plays_the_same_actions(models: dict[str, Any], name: str) -> None:
    model = models[name]
    predictor = deterministic_predictor(model)
    assert predictor is not model
    rng = np.random.default_rng(0)
    space = model.observation_space
    for batch in (1, 1, 7):
        obs = (rng.standard_normal((batch, *space.shape)) * 3).astype(space.dtype)
        expected, _ = model.predict(obs, deterministic=True)
        got, _ = predictor.predict(obs, deterministic=True)
        assert got.dtype == expected.dtype and got.shape == expected.shape
        np.testing.assert_array_equal(got, expected)
    one = (rng.standard_normal(space.shape) * 3).astype(space.dtype)  # not vectorized: no batch dimension
    np.testing.assert_array_equal(predictor.predict(one)[0], model.predict(one, deterministic=True)[0])


def test_sac_actors_take_the_direct_path_and_others_the_policy(models: dict[str, Any]) -> None:
    assert deterministic_predictor(models["sac"]).sac_actor is models["sac"].policy.actor
    layer_norm_actor = deterministic_predictor(models["fast-sac-layernorm"]).sac_actor
    assert isinstance(layer_norm_actor, Actor)
    assert any(isinstance(m, th.nn.LayerNorm) for m in layer_norm_actor.latent_pi)
    for name in ("td3", "tqc", "crossq"):
        assert deterministic_predictor(models[name]).sac_actor is None


def test_predictor_switches_to_eval_mode_once(models: dict[str, Any]) -> None:
    model = models["crossq"]  # BatchNorm: the mode changes the actions
    model.policy.set_training_mode(True)
    predictor = deterministic_predictor(model)
    assert not model.policy.training
    obs = np.zeros((1, *model.observation_space.shape), dtype=np.float32)
    np.testing.assert_array_equal(predictor.predict(obs)[0], model.predict(obs, deterministic=True)[0])


def test_stochastic_actions_are_refused(models: dict[str, Any]) -> None:
    obs = np.zeros((1, *models["sac"].observation_space.shape), dtype=np.float32)
    with pytest.raises(ValueError, match="deterministic"):
        deterministic_predictor(models["sac"]).predict(obs, deterministic=False)


def test_other_predictors_are_played_as_they_are(models: dict[str, Any]) -> None:
    class Planner:
        def predict(
            self, obs: Any, state: Any = None, episode_start: Any = None, deterministic: bool = False
        ):
            return np.zeros((len(obs), 1)), state

    planner = Planner()
    assert deterministic_predictor(planner) is planner

    class OwnPredict(SAC):
        def predict(self, *args: Any, **kwargs: Any) -> Any:
            return super().predict(*args, **kwargs)

    own = OwnPredict("MlpPolicy", make_eval_env(ENV), policy_kwargs={"net_arch": [8]}, device="cpu")
    assert deterministic_predictor(own) is own


def test_evaluate_episodes_gives_evaluate_policys_returns(models: dict[str, Any]) -> None:
    model = models["sac"]
    env = make_eval_env(ENV)
    try:
        rewards, lengths = evaluate_episodes(model, env, 2, seed=11)
        env.seed(11)
        expected, expected_lengths = evaluate_policy(
            model, env, n_eval_episodes=2, deterministic=True, return_episode_rewards=True, warn=False
        )
    finally:
        env.close()
    assert rewards == [float(r) for r in expected]  # type: ignore[union-attr]
    assert lengths == [int(n) for n in expected_lengths]  # type: ignore[union-attr]
