"""CEM-MPC (sb3_uduc.control.cem): optimisation, batching, SB3 policy interface, and control of the cart-pole."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.monitor import Monitor

from sb3_uduc.control.cem import CEMPlanner
from sb3_uduc.control.physics_ensemble import CartpolePhysicsEnsemble
from sb3_uduc.envs.cartpole import CartpoleBalanceEnv, cartpole_terminated


class _TargetModel:
    """Toy 'ensemble': the state does not change and the reward is -|a - obs[0]| (best action = obs[0])."""

    ensemble_size = 1

    def predict(self, obs, actions, member_idx=None, use_target=False, deterministic=False, generator=None):
        return obs, -(actions[:, 0] - obs[:, 0]).abs()


def test_cem_finds_the_optimum_of_a_known_problem() -> None:
    planner = CEMPlanner(_TargetModel(), horizon=3, iterations=5, population=200, particles=1, seed=0)
    action = planner.plan(np.array([0.3, 0.0], dtype=np.float32))
    assert action.shape == (1,)
    assert action[0] == pytest.approx(0.3, abs=0.05)


def test_batched_planning_keeps_one_plan_per_env_and_respects_bounds() -> None:
    planner = CEMPlanner(_TargetModel(), horizon=3, iterations=5, population=200, particles=1, seed=0)
    obs = np.array([[-0.5, 0.0], [0.2, 0.0], [2.0, 0.0]], dtype=np.float32)
    actions, state = planner.predict(obs, episode_start=np.ones(3, dtype=bool))
    assert state is None
    assert actions.shape == (3, 1)
    np.testing.assert_allclose(actions[:2, 0], [-0.5, 0.2], atol=0.05)
    assert actions[2, 0] <= 1.0 and actions[2, 0] > 0.9  # target outside the bounds -> the bound
    assert planner._plans is not None and planner._plans.shape == (3, 3, 1)


def _episode_return(env, policy, seed: int) -> float:
    obs, _ = env.reset(seed=seed)
    total, done = 0.0, False
    while not done:
        obs, reward, terminated, truncated, _ = env.step(policy(obs))
        total += float(reward)
        done = terminated or truncated
    return total


def test_cem_improves_on_random_actions_on_the_nominal_task() -> None:
    torch.manual_seed(0)
    env = CartpoleBalanceEnv.make(max_episode_steps=60)
    rng = np.random.default_rng(0)
    random_returns = [
        _episode_return(env, lambda _obs: rng.uniform(-1, 1, size=1).astype(np.float32), s) for s in range(10)
    ]
    model = CartpolePhysicsEnsemble.single(3)
    planner = CEMPlanner(
        model,
        horizon=10,
        iterations=3,
        population=64,
        particles=4,
        termination_fn=cartpole_terminated,
        seed=0,
    )
    cem_returns = []
    for s in range(2):
        planner.reset()
        cem_returns.append(_episode_return(env, lambda obs: planner.predict(obs)[0], 100 + s))
    assert np.mean(random_returns) < 40
    assert min(cem_returns) == 60.0  # balances the whole (shortened) episode
    assert np.mean(cem_returns) > np.mean(random_returns) + 20


def test_the_nominal_model_balances_short_and_long_poles_but_not_a_heavy_one() -> None:
    """Why the pole length barely matters (docs/cartpole_length.md): a CEM on the NOMINAL model (m = 0.1, l = 1.0, no learning)
    balances the ends of the test length range for the full 100 steps, since the length only rescales the
    pole's time; a 10 kg pole, which needs ten times the holding force, falls."""
    returns = {}
    for key, env_kwargs in (
        ("short", {"pole_length": 0.3}),
        ("long", {"pole_length": 3.0}),
        ("heavy", {"pole_mass": 10.0}),
    ):
        planner = CEMPlanner(
            CartpolePhysicsEnsemble.single(3),
            horizon=15,
            iterations=3,
            population=64,
            particles=3,
            termination_fn=cartpole_terminated,
            seed=0,
        )
        returns[key] = _episode_return(
            CartpoleBalanceEnv.make(**env_kwargs), lambda obs, p=planner: p.predict(obs)[0], 10
        )
    assert returns["short"] == 100.0 and returns["long"] == 100.0
    assert returns["heavy"] < 60.0


def test_sb3_evaluate_policy_runs_the_planner() -> None:
    model = CartpolePhysicsEnsemble.single(3)
    planner = CEMPlanner(
        model, horizon=5, iterations=2, population=32, particles=2, termination_fn=cartpole_terminated, seed=0
    )
    env = Monitor(CartpoleBalanceEnv.make(max_episode_steps=10))
    rewards, lengths = evaluate_policy(planner, env, n_eval_episodes=2, return_episode_rewards=True)
    assert len(rewards) == 2
    assert all(0 <= r <= 10 for r in rewards) and all(1 <= n <= 10 for n in lengths)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"horizon": 0},
        {"population": -1},
        {"particles": 1.5},
        {"elite_ratio": 0.0},
        {"elite_ratio": 1.5},
        {"init_std": 0.0},
        {"action_low": 1.0, "action_high": -1.0},
    ],
)
def test_bad_configuration_raises(kwargs) -> None:
    with pytest.raises(ValueError):
        CEMPlanner(_TargetModel(), **kwargs)


def _loop_returns(model, obs, actions, member_idx, deterministic, terminate):
    """The step-by-step rollout the planner runs without a fused model: predict() once per horizon step."""
    state, returns = obs, torch.zeros(obs.shape[0])
    alive = torch.ones(obs.shape[0], dtype=torch.bool)
    for t in range(actions.shape[1]):
        state, reward = model.predict(
            state, actions[:, t], member_idx=member_idx[t], deterministic=deterministic
        )
        if terminate:
            returns += reward * alive
            alive &= ~cartpole_terminated(state)
        else:
            returns += reward
    return returns, state


@pytest.mark.parametrize("terminate", [True, False])
def test_fused_rollout_equals_the_step_loop_bit_for_bit(terminate: bool) -> None:
    gen = torch.Generator().manual_seed(0)
    model = CartpolePhysicsEnsemble([0.05, 0.1, 0.4, 2.0], [0.3, 0.8, 1.0, 2.5], learnable=False)
    n, horizon = 3000, 12
    obs = (torch.rand((n, 4), generator=gen) - 0.5) * torch.tensor([2.0, 2.0, 0.3, 2.0])
    actions = torch.rand((n, horizon, 1), generator=gen) * 3 - 1.5  # beyond the actuator limit too
    member_idx = torch.randint(4, (horizon, n), generator=gen)
    fused, fused_state = model.sequence_returns(
        obs, actions, deterministic=True, terminate=terminate, member_idx=member_idx
    )
    loop, loop_state = _loop_returns(model, obs, actions, member_idx, deterministic=True, terminate=terminate)
    assert torch.equal(fused_state, loop_state)
    assert torch.equal(fused, loop)
    assert 0 < fused.mean() < horizon  # some particles fall, some stay up: the count is exercised


def test_fused_rollout_samples_the_same_noise_and_members_as_the_loop() -> None:
    # Same generator state -> the same noise draws step by step (members given): equal bit for bit.
    model = CartpolePhysicsEnsemble([0.1, 0.3], [1.0, 1.5], noise_std=0.05, learnable=False)
    n, horizon = 2000, 8
    obs = torch.zeros((n, 4))
    actions = torch.rand((n, horizon, 1), generator=torch.Generator().manual_seed(1)) * 2 - 1
    member_idx = torch.randint(2, (horizon, n), generator=torch.Generator().manual_seed(2))
    _, fused_state = model.sequence_returns(
        obs, actions, member_idx=member_idx, generator=torch.Generator().manual_seed(3)
    )
    gen = torch.Generator().manual_seed(3)
    state = obs
    for t in range(horizon):
        state, _ = model.predict(state, actions[:, t], member_idx=member_idx[t], generator=gen)
    assert torch.equal(fused_state, state)
    # with the members drawn inside, each row and step gets a uniformly random member: one step from rest
    # under a full push lands on one of the two members' next states, each about half of the time
    push = torch.ones((n, 1, 1))
    _, one_step = model.sequence_returns(
        obs, push, deterministic=True, generator=torch.Generator().manual_seed(4)
    )
    first = model.predict(obs[:1], push[:1, 0], member_idx=torch.tensor([0]), deterministic=True)[0]
    second = model.predict(obs[:1], push[:1, 0], member_idx=torch.tensor([1]), deterministic=True)[0]
    is_first = (one_step == first).all(dim=1)
    assert torch.all(is_first | (one_step == second).all(dim=1))
    assert abs(is_first.float().mean().item() - 0.5) < 0.05


def test_planner_uses_the_fused_rollout_only_where_it_is_the_same_computation() -> None:
    model = CartpolePhysicsEnsemble.single(3)
    assert CEMPlanner(model, termination_fn=cartpole_terminated)._fused
    assert CEMPlanner(model)._fused  # no termination: the fused rollout counts every upright step
    assert not CEMPlanner(model, termination_fn=cartpole_terminated, fused=False)._fused
    assert not CEMPlanner(model, termination_fn=lambda s: s[..., 0] > 1.0)._fused  # another region
    assert not CEMPlanner(_TargetModel())._fused  # a model without sequence_returns
    fused = CEMPlanner(model, termination_fn=cartpole_terminated, population=200, particles=4, seed=0)
    loop = CEMPlanner(
        model, termination_fn=cartpole_terminated, population=200, particles=4, seed=0, fused=False
    )
    obs = torch.tensor([[0.0, 0.0, 0.05, 0.0]])
    actions = torch.rand((1, 200, 15, 1), generator=torch.Generator().manual_seed(0)) * 2 - 1
    a, b = fused.evaluate_sequences(obs, actions), loop.evaluate_sequences(obs, actions)
    assert a.shape == b.shape == (1, 200)
    # the same distribution through other draws: the scores of the 200 sequences agree closely
    assert torch.corrcoef(torch.stack([a[0], b[0]]))[0, 1] > 0.9
    assert (a - b).abs().mean() < 0.5
