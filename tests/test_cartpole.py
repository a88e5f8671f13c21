"""The cart-pole task, its shared numpy/torch step, the physics-parameter ensemble and the study's --quick run."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import gymnasium
import numpy as np
import pytest
import torch
from gymnasium.envs.classic_control.cartpole import CartPoleEnv
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

from sb3_uduc.control.physics_ensemble import CartpolePhysicsEnsemble
from sb3_uduc.control.physics_trainer import PhysicsEnsembleTrainer
from sb3_uduc.envs.cartpole import (
    THETA_THRESHOLD,
    CartpoleBalanceEnv,
    cartpole_reward,
    cartpole_step,
    cartpole_terminated,
)


# ----------------------------------------------------------------------------------------------- the task
def test_nominal_physics_equal_gymnasium_cartpole() -> None:
    """m = 0.1 and FULL length l = 1.0 is gymnasium's default (half length 0.5); force +-1 -> +-10 N."""
    gym_env = CartPoleEnv()
    gym_env.reset(seed=3)
    state = np.array(gym_env.state, dtype=np.float64)
    for a in [1, 0, 0, 1, 1, 1, 0, 1]:
        ours = cartpole_step(state, np.array([2.0 * a - 1.0]), 0.1, 1.0)
        gym_env.step(a)
        np.testing.assert_allclose(ours, gym_env.state, rtol=0, atol=1e-12)
        state = np.array(gym_env.state, dtype=np.float64)


@pytest.mark.parametrize(("mass", "length"), [(0.1, 1.0), (0.73, 2.3), (9.0, 0.31)])
def test_torch_step_equals_the_env_step_with_the_same_noise(mass: float, length: float) -> None:
    env = CartpoleBalanceEnv(pole_mass=mass, pole_length=length, noise_std=0.01)
    env.reset(seed=1)
    rng = np.random.default_rng(0)
    for _ in range(20):
        state = env.state.copy()
        action = rng.uniform(-1, 1, size=1).astype(np.float32)
        draw = np.random.Generator(np.random.PCG64())
        draw.bit_generator.state = env.np_random.bit_generator.state  # the noise the env is about to draw
        noise = 0.01 * draw.standard_normal(4)
        env.step(action)
        torch_next = cartpole_step(
            torch.tensor(state), torch.tensor(action, dtype=torch.float64), torch.tensor(mass, dtype=torch.float64), torch.tensor(length, dtype=torch.float64),
            torch.tensor(noise),
        )  # fmt: skip
        np.testing.assert_allclose(torch_next.numpy(), env.state, rtol=1e-12, atol=1e-12)


def test_ensemble_predict_is_the_env_step_of_the_chosen_member() -> None:
    masses, lengths = np.array([0.05, 0.4, 3.0]), np.array([0.5, 1.0, 2.5])
    ens = CartpolePhysicsEnsemble(masses, lengths)
    rng = np.random.default_rng(0)
    obs = rng.uniform(-0.1, 0.1, size=(30, 4))
    act = rng.uniform(-1, 1, size=(30, 1))
    idx = torch.tensor(rng.integers(3, size=30))
    with torch.no_grad():
        pred, reward = ens.predict(
            torch.tensor(obs, dtype=torch.float32),
            torch.tensor(act, dtype=torch.float32),
            idx,
            deterministic=True,
        )
    for n in range(30):
        env = CartpoleBalanceEnv(pole_mass=masses[idx[n]], pole_length=lengths[idx[n]], noise_std=0.0)
        env.reset(seed=0)
        env.state = obs[n].copy()
        nxt, r, *_ = env.step(act[n].astype(np.float32))
        np.testing.assert_allclose(pred[n].numpy(), nxt, rtol=1e-5, atol=1e-6)
        assert float(reward[n]) == r
    # all members at all rows broadcast to [B, N, 4]
    assert ens.member_means(torch.tensor(obs[:5], dtype=torch.float32), torch.zeros(5, 1)).shape == (3, 5, 4)


@pytest.mark.filterwarnings("ignore::UserWarning")
def test_env_checkers_pass() -> None:
    sb3_check_env(CartpoleBalanceEnv(render_mode="rgb_array"))
    gym_check_env(CartpoleBalanceEnv(render_mode="rgb_array"), skip_render_check=False)
    frame = CartpoleBalanceEnv(render_mode="rgb_array")
    frame.reset(seed=0)
    assert frame.render().shape == (400, 600, 3)


def test_reward_one_while_upright_and_termination() -> None:
    env = CartpoleBalanceEnv.make(noise_std=0.0)
    env.reset(seed=0)
    env.unwrapped.state = np.array([0.0, 0.0, THETA_THRESHOLD - 1e-3, 2.0])
    _, reward, terminated, truncated, info = env.step(np.array([0.0], dtype=np.float32))
    assert (reward, terminated, truncated, info["upright"]) == (0.0, True, False, False)
    keep_going = CartpoleBalanceEnv(noise_std=0.0, terminate_on_fall=False)
    keep_going.reset(seed=0)
    keep_going.state = np.array([0.0, 0.0, 0.5, 0.0])
    _, reward, terminated, *_ = keep_going.step(np.array([0.0], dtype=np.float32))
    assert (reward, terminated) == (0.0, False)
    states = np.array([[0.0, 0, 0.0, 0], [2.5, 0, 0.0, 0], [0.0, 0, -0.3, 0]])
    np.testing.assert_array_equal(cartpole_terminated(states), [False, True, True])
    np.testing.assert_array_equal(cartpole_reward(torch.tensor(states)).numpy(), [1.0, 0.0, 0.0])


def test_hundred_step_limit_and_seeding() -> None:
    def run(seed: int) -> tuple[list[float], int]:
        env = CartpoleBalanceEnv.make()
        obs, _ = env.reset(seed=seed)
        trace, steps = [float(obs[2])], 0
        for _ in range(200):
            obs, _, terminated, truncated, _ = env.step(
                np.array([-0.5 * obs[2] - 0.1 * obs[3]], dtype=np.float32)
            )
            trace.append(float(obs[2]))
            steps += 1
            if terminated or truncated:
                break
        return trace, steps

    assert run(5) == run(5)
    assert run(5)[0] != run(6)[0]
    assert run(5)[1] <= 100


def test_registered_task_id_builds_this_env() -> None:
    import sb3_uduc

    env = sb3_uduc.make_env("UDUC/CartpoleBalance-v0")
    assert isinstance(env.unwrapped, CartpoleBalanceEnv)
    assert env.spec is not None and env.spec.max_episode_steps == 100
    perturbed = gymnasium.make("UDUC/CartpoleBalance-v0", pole_mass=2.0)
    assert perturbed.unwrapped.pole_mass == 2.0 and perturbed.unwrapped.pole_length == 1.0


@pytest.mark.parametrize(
    "kwargs",
    [
        {"pole_mass": 0.0},
        {"pole_mass": -1.0},
        {"pole_length": 0.0},
        {"pole_length": math.nan},
        {"noise_std": -0.1},
    ],
)
def test_non_physical_parameters_raise(kwargs) -> None:
    with pytest.raises(ValueError):
        CartpoleBalanceEnv(**kwargs)


def test_unsupported_render_mode_raises() -> None:
    with pytest.raises(ValueError, match="rgb_array"):
        CartpoleBalanceEnv(render_mode="human")


# ----------------------------------------------------------------------------------------------- the ensemble
def _random_action_data(n: int = 500, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    env = CartpoleBalanceEnv()
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    o, a, o2 = [], [], []
    for _ in range(n):
        act = rng.uniform(-1, 1, size=1).astype(np.float32)
        nxt, _, terminated, _, _ = env.step(act)
        o.append(obs), a.append(act), o2.append(nxt)
        obs = env.reset()[0] if terminated else nxt
    return np.array(o), np.array(a), np.array(o2)


def test_nll_recovers_the_identifiable_pole_length() -> None:
    o, a, o2 = _random_action_data()
    ens = CartpolePhysicsEnsemble.random_init(5, spread=2.0, seed=0)
    start = ens.numpy_params()[:, 1]
    trainer = PhysicsEnsembleTrainer(ens, loss="nll", epochs=60, seed=0)
    info = trainer.fit(o, a, o2)
    lengths = ens.numpy_params()[:, 1]
    assert np.abs(np.log(start)).max() > 0.2  # started away from the truth ...
    assert np.abs(np.log(lengths)).max() < 0.08  # ... and the length (clearly identifiable) is learned
    assert info["grad_steps"] == 60 * 16 and math.isfinite(info["data_nll"])


@pytest.mark.parametrize("self_regularization", [True, False])
def test_uduc_parameters_stay_positive_and_finite(self_regularization: bool) -> None:
    o, a, o2 = _random_action_data(200)
    ens = CartpolePhysicsEnsemble.random_init(9, seed=1)
    trainer = PhysicsEnsembleTrainer(
        ens, loss="uduc", uduc_tau=0.1, self_regularization=self_regularization, lr=0.05, epochs=30, seed=0
    )
    for _ in range(2):
        info = trainer.fit(o, a, o2)
    for use_target in (False, True):
        params = ens.numpy_params(use_target)
        assert np.all(np.isfinite(params)) and np.all(params > 0)
    assert math.isfinite(info["train_loss"]) and math.isfinite(info["regularizer"])
    # the targets follow the online parameters by Polyak averaging but lag behind
    assert not np.allclose(ens.numpy_params(True), ens.numpy_params(False))


def test_baselines_and_target_update() -> None:
    single = CartpolePhysicsEnsemble.single(9)
    np.testing.assert_allclose(single.numpy_params(), [[0.1, 1.0]] * 9, rtol=1e-6)
    uniform = CartpolePhysicsEnsemble.uniform(9, factor=2.0).numpy_params()
    np.testing.assert_allclose(sorted(set(np.round(uniform[:, 0], 6))), [0.05, 0.1, 0.2], rtol=1e-5)
    np.testing.assert_allclose(np.exp(np.log(uniform).mean(0)), [0.1, 1.0], rtol=1e-5)  # centred
    with pytest.raises(ValueError, match="square"):
        CartpolePhysicsEnsemble.uniform(8)
    with pytest.raises(ValueError, match="fixed"):
        PhysicsEnsembleTrainer(single)
    with pytest.raises(ValueError, match="valid choices"):
        PhysicsEnsembleTrainer(CartpolePhysicsEnsemble.random_init(3), loss="l2")
    ens = CartpolePhysicsEnsemble([0.1], [1.0])
    with torch.no_grad():
        ens.log_mass.fill_(math.log(0.4))
    ens.update_target(0.5)
    assert ens.numpy_params(True)[0, 0] == pytest.approx(0.2, rel=1e-5)  # geometric mean (log space)


# ----------------------------------------------------------------------------------------------- the study
def test_quick_study_writes_all_results(tmp_path: Path) -> None:
    from sb3_uduc.__main__ import main

    out = tmp_path / "cartpole"
    assert main(["cartpole", "--quick", "--out", str(out)]) == 0
    for name in ("learned_params", "testing_curves", "ablations"):
        assert (out / f"{name}.png").stat().st_size > 1000
        assert (out / f"{name}.csv").stat().st_size > 0
    with (out / "robust_auc.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert {r["method"] for r in rows} == {"uduc", "ensemble", "single", "uniform"}
    assert all(0.0 <= float(r["robust_auc"]) <= 1.0 for r in rows)
    with (out / "learned_params.csv").open() as fh:
        params = list(csv.DictReader(fh))
    assert all(float(r["pole_mass"]) > 0 and float(r["pole_length"]) > 0 for r in params)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["config"]["grid_points"] == 3 and summary["wall_seconds"] > 0
    # the default chosen by the regime study: members' std 0.03 on the task's noise 0.01
    assert summary["config"]["model_noise_std"] == 0.03 and summary["config"]["noise_std"] == 0.01
    assert {a["setting"] for a in summary["ablations"]["ensemble_size"]} == {3.0, 9.0}


def test_members_std_defaults_to_the_regime_studys_choice_and_the_cli_overrides_it() -> None:
    from sb3_uduc.experiments.cartpole import StudyConfig
    from sb3_uduc.experiments.cartpole.cli import _parser

    assert StudyConfig().member_std == 0.03 and StudyConfig().noise_std == 0.01
    args = _parser().parse_args(["--model-noise-std", "0.01"])
    assert args.model_noise_std == 0.01
    assert "default: 0.03" in " ".join(_parser().format_help().split())


def test_bad_cli_input_is_refused(tmp_path: Path, capsys) -> None:
    from sb3_uduc.experiments.cartpole import main

    assert main(["--quick", "--grid-points", "1", "--out", str(tmp_path)]) == 2
    assert "grid_points" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["--methods", "bogus"])
