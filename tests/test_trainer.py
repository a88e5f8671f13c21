"""Tests of EnsembleTrainer: regression accuracy, the UDUC mechanism, bootstrap/targets, errors, persistence."""

from __future__ import annotations

import copy
import io

import gymnasium as gym
import numpy as np
import pytest
import torch
from stable_baselines3.common.buffers import ReplayBuffer

from sb3_uduc.dynamics import (
    LOSS_NAMES,
    EnsembleTrainer,
    NonFiniteLossError,
    ProbabilisticEnsemble,
)
from sb3_uduc.envs import DEFAULT_REG_COEF, default_reg_coef


def _toy(n: int, seed: int, noise: float = 0.1, lo: float = -1.0, hi: float = 1.0) -> tuple[np.ndarray, ...]:
    """1-D state, 1-D action: delta = 0.5 sin(2.5 s) (+ noise), reward = 0.3 s (+ noise)."""
    rng = np.random.default_rng(seed)
    obs = rng.uniform(lo, hi, (n, 1)).astype(np.float32)
    act = rng.uniform(-1, 1, (n, 1)).astype(np.float32)
    next_obs = (obs + 0.5 * np.sin(2.5 * obs) + noise * rng.standard_normal((n, 1))).astype(np.float32)
    reward = (0.3 * obs[:, 0] + noise * rng.standard_normal(n)).astype(np.float32)
    return obs, act, next_obs, reward


def _small(
    seed: int = 0, ensemble_size: int = 3, hidden: tuple[int, ...] = (16, 16), device: str = "cpu"
) -> ProbabilisticEnsemble:
    torch.manual_seed(seed)
    return ProbabilisticEnsemble(1, 1, ensemble_size=ensemble_size, hidden_sizes=hidden, device=device)


def test_regression_recovers_mean_and_noise_variance() -> None:
    """Tolerance: RMSE of the ensemble mean < 0.04 (noise std 0.1) and predicted variance within 25% of 0.01."""
    obs, act, next_obs, reward = _toy(1500, seed=0)
    ens = _small(ensemble_size=5, hidden=(32, 32))
    trainer = EnsembleTrainer(ens, loss="nll", lr=3e-3, batch_size=64, max_epochs=150, patience=20, seed=0)
    info = trainer.fit(obs, act, next_obs, reward)
    grid = torch.linspace(-0.9, 0.9, 200)[:, None]
    mean, logvar = ens.members_distribution(grid, torch.zeros_like(grid))
    err_delta = mean[:, :, 0].mean(0) - 0.5 * torch.sin(2.5 * grid[:, 0])
    err_reward = mean[:, :, 1].mean(0) - 0.3 * grid[:, 0]
    rmse = float(torch.cat([err_delta, err_reward]).square().mean().sqrt())
    variance = logvar.exp().mean(dim=(0, 1))
    assert rmse < 0.04, f"RMSE of the mean function {rmse:.4f} (noise std 0.1)"
    assert bool(((variance > 0.0075) & (variance < 0.0125)).all()), (
        f"predicted noise variance {variance} vs 0.01"
    )
    # The holdout MSE is in the standardized units the model fits (target_normalization, the default).
    expected = float((0.01 / ens.output_std.square()).mean())
    assert info["holdout_mse"] == pytest.approx(expected, rel=0.3)
    # R^2 is unit-free: 1 - noise variance / target variance, per dimension.
    assert trainer.last_r2 is not None
    r2_expected = 1.0 - 0.01 / ens.output_std.square()
    assert torch.allclose(trainer.last_r2, r2_expected, atol=0.05), (trainer.last_r2, r2_expected)
    assert info["holdout_r2"] == pytest.approx(float(trainer.last_r2.mean()))
    assert info["epochs"] < 150  # early stopping triggered
    expected = {
        "train_loss",
        "holdout_nll",
        "holdout_mse",
        "regularizer",
        "grad_norm",
        "disagreement",
        "epochs",
    }
    assert expected <= set(info)
    assert all(isinstance(v, float) and np.isfinite(v) for v in info.values())


def test_uduc_members_disagree_more_away_from_the_data() -> None:
    """The paper's mechanism: same data, init, bootstrap and batches; only the loss differs (Eq. 3, lambda = tau = 1).

    Measured on this machine (seed 0): NLL OOD disagreement ~0.34 vs UDUC ~0.80 (2.3x) with in-distribution MSE
    0.00265 for both (noise variance 0.0025). Other seeds and B = 5 give weaker ratios (see docs/model.md,
    "The mechanism, measured").
    """
    rng = np.random.default_rng(0)

    def sample(n: int, lo: float, hi: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        obs = rng.uniform(lo, hi, (n, 1)).astype(np.float32)
        act = rng.uniform(-1, 1, (n, 1)).astype(np.float32)
        return obs, act, (0.5 * np.sin(3 * obs) + 0.2 * act).astype(np.float32)

    obs, act, f = sample(1000, -1.0, 1.0)
    next_obs = obs + f + 0.05 * rng.standard_normal(f.shape).astype(np.float32)
    reward = (obs[:, 0] + 0.05 * rng.standard_normal(1000)).astype(np.float32)
    test_obs, test_act, test_f = sample(2000, -1.0, 1.0)
    test_y = test_f + 0.05 * rng.standard_normal(test_f.shape).astype(np.float32)
    far_obs, far_act, _ = sample(2000, 1.5, 4.0)
    far_obs, far_act = np.concatenate([far_obs, -far_obs]), np.concatenate([far_act, far_act])

    results = {}
    for loss, reg_coef in (("nll", None), ("uduc", 1.0)):
        ens = _small(seed=0, ensemble_size=20, hidden=(64, 64))
        trainer = EnsembleTrainer(
            ens,
            loss=loss,
            reg_coef=reg_coef,
            uduc_tau=1.0,
            lr=2e-3,
            batch_size=64,
            max_epochs=100,
            patience=10**6,
            # Calibrated on raw targets (MBPO's and the paper's setting): standardized targets change the
            # scale UDUC's contrast acts on (measured here: ratio 1.35 instead of 2.3 at the same reg_coef).
            target_normalization=False,
            seed=0,
        )
        trainer.fit(obs, act, next_obs, reward)
        mean, _ = ens.members_distribution(torch.as_tensor(test_obs), torch.as_tensor(test_act))
        in_mse = float((mean[:, :, 0].mean(0) - torch.as_tensor(test_y[:, 0])).square().mean())
        mean, _ = ens.members_distribution(torch.as_tensor(far_obs), torch.as_tensor(far_act))
        results[loss] = (in_mse, float(mean[:, :, 0].std(0).mean()))
    (nll_mse, nll_far), (uduc_mse, uduc_far) = results["nll"], results["uduc"]
    message = (
        f"OOD disagreement (std of member means at |s| in [1.5, 4]): NLL {nll_far:.3f}, UDUC {uduc_far:.3f} "
        f"(ratio {uduc_far / nll_far:.2f}); in-distribution MSE: NLL {nll_mse:.5f}, UDUC {uduc_mse:.5f} "
        f"(ratio {uduc_mse / nll_mse:.2f}; noise variance 0.0025)"
    )
    print(message)
    assert uduc_far > 1.5 * nll_far, message
    assert uduc_mse < 1.25 * nll_mse, message


@pytest.mark.parametrize("loss", LOSS_NAMES)
@pytest.mark.parametrize("bootstrap", ["weights", "resample", "none"])
def test_every_loss_and_bootstrap_mode_trains(loss: str, bootstrap: str) -> None:
    obs, act, next_obs, reward = _toy(300, seed=1)
    ens = _small()
    reg_coef = None if loss == "nll" else 0.1
    # holdout_ratio=0: no early stopping / best-weight restore, so the two epochs' updates are kept.
    trainer = EnsembleTrainer(
        ens, loss=loss, reg_coef=reg_coef, bootstrap=bootstrap, holdout_ratio=0.0, seed=0
    )
    before = [p.detach().clone() for p in ens.ordered_parameters()]
    info = trainer.fit(obs, act, next_obs, reward, max_epochs=2)
    assert all(np.isfinite(v) for v in info.values()), info
    assert info["epochs"] == 2 and info["train_steps"] == 4 and info["n_train"] == 300
    assert any(not torch.equal(a, p) for a, p in zip(before, ens.ordered_parameters(), strict=True))
    if loss != "nll":
        assert info["regularizer"] != 0.0


def test_fdiv_default_keeps_the_fit_where_the_raw_form_runs_away() -> None:
    """Table 5's lambda = 0.01 on a 4-layer ensemble: the raw FDIV form pushes the members' means at the widened
    inputs apart without bound and the fit on the data degrades; the default (tanh-squashed) form stays bounded
    and fits (the walker_stand study's FDIV cell died of the raw form's infinite gradient norm)."""
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(1000, 3)).astype(np.float32)
    act = rng.uniform(-1, 1, (1000, 1)).astype(np.float32)
    next_obs = (obs + 0.1 * np.sin(obs) * act).astype(np.float32)
    reward = np.cos(obs[:, 0]).astype(np.float32)
    result = {}
    for squash in ("none", "tanh"):
        torch.manual_seed(0)
        ens = ProbabilisticEnsemble(3, 1, ensemble_size=5, hidden_sizes=(32, 32, 32, 32), device="cpu")
        trainer = EnsembleTrainer(ens, loss="fdiv", reg_coef=0.01, lr=1e-3, seed=0, fdiv_squash=squash)
        for _ in range(6):
            info = trainer.fit(obs, act, next_obs, reward, max_steps=100)
        result[squash] = info
    assert result["none"]["regularizer"] < -50.0, result  # unbounded below: it keeps paying for distance
    assert result["tanh"]["regularizer"] >= -4.0, result  # bounded below by -max distance (4)
    assert result["tanh"]["holdout_mse"] < 0.5 * result["none"]["holdout_mse"], result
    with pytest.raises(ValueError, match="fdiv_squash"):
        EnsembleTrainer(_small(), loss="fdiv", fdiv_squash="clip")


def test_uduc_without_self_regularization_trains() -> None:
    obs, act, next_obs, reward = _toy(300, seed=1)
    trainer = EnsembleTrainer(_small(), loss="uduc", reg_coef=1.0, self_regularization=False, seed=0)
    info = trainer.fit(obs, act, next_obs, reward, max_epochs=2)
    assert np.isfinite(info["train_loss"])


def test_bootstrap_weights_are_multiplicities() -> None:
    """With bootstrap='weights' a member ignores rows it did not draw: zero-weight rows give no gradient."""
    obs, act, next_obs, reward = _toy(64, seed=2)
    ens = _small(ensemble_size=2)
    trainer = EnsembleTrainer(ens, loss="nll", seed=0)
    x = ens.normalize_inputs(obs, act)
    y = torch.cat([torch.as_tensor(next_obs - obs), torch.as_tensor(reward)[:, None]], dim=1)
    w = torch.zeros(2, 64)
    w[0, :10] = 1.0
    w[1] = 1.0
    total, _ = trainer._loss(x, y, w)
    total.backward()
    grad_member0 = ens.weights[0].grad[0].clone()  # type: ignore[index]
    ens.zero_grad()
    total_sub, _ = trainer._loss(x[:10], y[:10], torch.ones(2, 10))
    total_sub.backward()  # member 0's weights only receive member 0's loss
    torch.testing.assert_close(grad_member0 * 64 / 10, ens.weights[0].grad[0])  # type: ignore[index]


def test_target_update_per_step_and_per_round() -> None:
    obs, act, next_obs, reward = _toy(300, seed=3)
    ens = _small()
    start = [t.clone() for t in ens.target_parameters()]
    EnsembleTrainer(ens, loss="uduc", target_rho=0.0, seed=0).fit(obs, act, next_obs, reward, max_epochs=2)
    assert all(torch.equal(a, t) for a, t in zip(start, ens.target_parameters(), strict=True))
    trainer = EnsembleTrainer(ens, loss="uduc", target_rho=1.0, target_update="round", seed=0)
    trainer.fit(obs, act, next_obs, reward, max_epochs=2)
    for t, p in zip(ens.target_parameters(), ens.ordered_parameters(), strict=True):
        assert torch.equal(t, p.detach())
    ens2 = _small()
    EnsembleTrainer(ens2, loss="nll", target_rho=0.5, seed=0).fit(obs, act, next_obs, reward, max_epochs=1)
    assert any(not torch.equal(a, t) for a, t in zip(start, ens2.target_parameters(), strict=True))


def test_best_weights_are_restored_and_elites_selected() -> None:
    obs, act, next_obs, reward = _toy(400, seed=4)
    ens = _small(ensemble_size=4)
    trainer = EnsembleTrainer(
        ens, loss="nll", lr=1e-2, batch_size=32, max_epochs=15, patience=100, num_elites=2, seed=0
    )
    info = trainer.fit(obs, act, next_obs, reward)
    assert int(ens.elite_mask.sum()) == 2
    assert info["holdout_r2"] > 0.8
    # A second round with a destructive learning rate never beats the starting weights on the holdout set,
    # so every member's starting weights (its best checkpoint) must come back exactly.
    # (reset_best_per_round=False scores the starting weights first, as the reference to beat.)
    good = [p.detach().clone() for p in ens.ordered_parameters()]
    for group in trainer.optimizer.param_groups:
        group["lr"] = 5.0
    trainer.reset_best_per_round = False
    trainer.fit(obs, act, next_obs, reward, max_epochs=3)
    for p, q in zip(good, ens.ordered_parameters(), strict=True):
        assert torch.equal(p, q.detach())
    # MBPO's per-round reset (the default): the round keeps its own best epoch, never the starting weights.
    trainer.reset_best_per_round = True
    for group in trainer.optimizer.param_groups:
        group["lr"] = 1e-3
    trainer.fit(obs, act, next_obs, reward, max_epochs=2)
    assert any(not torch.equal(p, q.detach()) for p, q in zip(good, ens.ordered_parameters(), strict=True))


def test_slow_steady_improvement_is_not_stopped() -> None:
    """A model that gains < ``improvement_threshold`` per epoch but steadily must keep training.

    The threshold is measured against the score at the last significant improvement (MBPO's ``_save_best``),
    not against the running best: with a 1% threshold and a 0.3%-per-epoch gain, the old rule stopped after
    ``patience`` epochs; the fixed rule resets the counter every ~4 epochs and reaches ``max_epochs``.
    """
    obs, act, next_obs, reward = _toy(600, seed=8)
    ens = _small(ensemble_size=2)
    trainer = EnsembleTrainer(ens, loss="nll", batch_size=600, patience=5, max_epochs=40, seed=0)
    scores = iter(1.0 * 0.997 ** np.arange(1000))

    def fake_evaluate(x: torch.Tensor, y: torch.Tensor, chunk: int = 10_000) -> dict[str, torch.Tensor]:
        value = torch.full((2,), float(next(scores)))
        return {"mse": value, "nll": value, "logvar": value, "disagreement": value[0]}

    trainer.evaluate = fake_evaluate  # type: ignore[method-assign]
    info = trainer.fit(obs, act, next_obs, reward)
    assert info["epochs"] == 40, f"stopped after {info['epochs']} epochs of steady 0.3% gains"
    # ... while a model that really stalls still stops after `patience` epochs.
    scores = iter([1.0, 0.9] + [0.9] * 100)
    assert trainer.fit(obs, act, next_obs, reward)["epochs"] == 2 + 5


def test_small_gains_accumulate_over_rounds() -> None:
    """Rounds whose gain is below ``improvement_threshold`` still keep their (better) weights.

    With a tiny learning rate every round improves the holdout MSE by far less than the 50% threshold, so
    each round stops after ``patience`` epochs; the gains must nevertheless add up across rounds (MBPO refits
    the model every 250 env steps, and a round that reverted to its starting weights would never learn).
    """
    obs, act, next_obs, reward = _toy(600, seed=7)
    ens = _small(ensemble_size=3)
    trainer = EnsembleTrainer(
        ens, loss="nll", lr=2e-3, batch_size=64, patience=1, improvement_threshold=0.5, seed=0
    )
    start = trainer.fit(obs, act, next_obs, reward, max_epochs=1)["holdout_mse"]
    mses = [trainer.fit(obs, act, next_obs, reward)["holdout_mse"] for _ in range(8)]
    assert mses[-1] < 0.7 * start, f"holdout MSE {start:.4f} -> {mses}: small gains were thrown away"


def test_non_finite_inputs_are_named() -> None:
    obs, act, next_obs, reward = _toy(50, seed=5)
    trainer = EnsembleTrainer(_small(), loss="nll")
    bad = next_obs.copy()
    bad[3, 0] = np.nan
    with pytest.raises(ValueError, match="next_obs contains 1 non-finite"):
        trainer.fit(obs, act, bad, reward)
    bad_r = reward.copy()
    bad_r[0] = np.inf
    with pytest.raises(ValueError, match="rewards contains 1 non-finite"):
        trainer.fit(obs, act, next_obs, bad_r)


def test_wrong_shapes_state_expected_shapes() -> None:
    obs, act, next_obs, reward = _toy(50, seed=5)
    trainer = EnsembleTrainer(_small(), loss="nll")
    with pytest.raises(
        ValueError, match=r"expected obs \[N, 1\], actions \[N, 1\].*got obs \[50, 1\], actions \[49, 1\]"
    ):
        trainer.fit(obs, act[:49], next_obs, reward)
    with pytest.raises(ValueError, match="rewards"):
        trainer.fit(obs, act, next_obs, reward[:, None, None])


def test_non_finite_loss_refuses_the_step() -> None:
    obs, act, next_obs, reward = _toy(50, seed=6)
    ens = _small()
    # Raw targets: standardization would map the constant 1e30 to 0.
    trainer = EnsembleTrainer(ens, loss="uduc", seed=0, target_normalization=False)
    before = copy.deepcopy(ens.state_dict())
    huge = next_obs * 0 + 1e30  # finite, but its square overflows float32
    with pytest.raises(NonFiniteLossError, match="refused"):
        trainer.fit(obs, act, huge, reward, max_epochs=1)
    after = ens.state_dict()
    for key in ("weights.0", "max_logvar", "target_weights_0"):
        assert torch.equal(before[key], after[key])
    assert all(bool(torch.isfinite(v).all()) for k, v in after.items() if v.is_floating_point())


def test_fit_buffer_uses_sb3_replay_buffer(device: str) -> None:
    obs_space = gym.spaces.Box(-np.inf, np.inf, (1,), np.float32)
    act_space = gym.spaces.Box(-1, 1, (1,), np.float32)
    buffer = ReplayBuffer(400, obs_space, act_space, device=device, n_envs=2)  # 200 per env
    obs, act, next_obs, reward = _toy(240, seed=7)
    for i in range(0, 240, 2):
        buffer.add(
            obs[i : i + 2], next_obs[i : i + 2], act[i : i + 2], reward[i : i + 2], np.zeros(2), [{}, {}]
        )
    trainer = EnsembleTrainer(_small(device=device), loss="l2", seed=0)
    info = trainer.fit_buffer(buffer, max_epochs=1)
    assert info["n_train"] + info["n_holdout"] == 240
    assert np.isfinite(info["train_loss"]) and trainer.ensemble.device.type == device
    with pytest.raises(ValueError, match="optimize_memory_usage"):
        trainer.fit_buffer(ReplayBuffer(10, obs_space, act_space, device="cpu", optimize_memory_usage=True))
    with pytest.raises(ValueError, match="empty"):
        trainer.fit_buffer(ReplayBuffer(10, obs_space, act_space, device="cpu"))


def test_trainer_state_dict_round_trip_continues_identically() -> None:
    obs, act, next_obs, reward = _toy(200, seed=8)
    ens = _small()
    trainer = EnsembleTrainer(ens, loss="uduc", seed=0)
    trainer.fit(obs, act, next_obs, reward, max_epochs=1)
    buffer = io.BytesIO()
    torch.save(trainer.state_dict(), buffer)
    buffer.seek(0)
    clone = EnsembleTrainer(_small(seed=9), loss="uduc", seed=123)
    clone.load_state_dict(torch.load(buffer, weights_only=False))
    assert clone.num_updates == trainer.num_updates and clone.optimizer.state_dict()["state"]
    a = trainer.fit(obs, act, next_obs, reward, max_epochs=1)
    b = clone.fit(obs, act, next_obs, reward, max_epochs=1)
    assert a["train_loss"] == b["train_loss"]
    for p, q in zip(ens.state_dict().values(), clone.ensemble.state_dict().values(), strict=True):
        assert torch.equal(p, q)


def test_loss_selection_and_table5_defaults() -> None:
    assert DEFAULT_REG_COEF["WalkerStand"]["uduc"] == 1e-2
    assert default_reg_coef("walker_walk", "fdiv") == 1e-3
    assert default_reg_coef("UDUC/HumanoidWalk-head0.1-v0", "fdiv") == 1e-4
    # the trainer takes a plain coefficient; the task's Table 5 value is looked up by the caller
    assert (
        EnsembleTrainer(_small(), loss="l2", reg_coef=default_reg_coef("walker_stand", "l2")).reg_coef == 1e-1
    )
    with pytest.raises(TypeError, match="task"):
        EnsembleTrainer(_small(), loss="l2", task="walker_stand")  # type: ignore[call-arg]
    assert EnsembleTrainer(_small(), loss="uduc").reg_coef == 1e-3  # fallback: Table 5's per-loss median
    with pytest.raises(ValueError, match="nll, l2, fdiv, uduc"):
        EnsembleTrainer(_small(), loss="mse")
    with pytest.raises(KeyError, match="WalkerStand"):
        default_reg_coef("cheetah_run", "uduc")
    with pytest.raises(KeyError, match="nll, l2, fdiv, uduc"):
        default_reg_coef("walker_stand", "mse")
    assert tuple(next(iter(DEFAULT_REG_COEF.values()))) == LOSS_NAMES  # Table 5's losses are the registry's
    with pytest.raises(ValueError, match="reg_coef"):
        EnsembleTrainer(_small(), loss="nll", reg_coef=0.1)
    with pytest.raises(ValueError, match="step, round"):
        EnsembleTrainer(_small(), target_update="epoch")
    with pytest.raises(ValueError, match="weights, resample, none"):
        EnsembleTrainer(_small(), bootstrap="bagging")
    with pytest.raises(ValueError, match="mean, sum"):
        EnsembleTrainer(_small(), nll_reduction="max")
