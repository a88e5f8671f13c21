"""Tests of the vectorized ProbabilisticEnsemble: equivalence to per-member MLPs, grouped prediction, targets."""

from __future__ import annotations

import io

import pytest
import torch
import torch.nn.functional as F
from torch import nn

from sb3_uduc.dynamics import ProbabilisticEnsemble

OBS, ACT, B = 3, 2, 4


def _ensemble(seed: int = 0, device: str = "cpu", **kwargs: object) -> ProbabilisticEnsemble:
    torch.manual_seed(seed)
    kwargs.setdefault("hidden_sizes", (16, 16))
    ens = ProbabilisticEnsemble(OBS, ACT, ensemble_size=B, device=device, **kwargs)  # type: ignore[arg-type]
    g = torch.Generator().manual_seed(seed + 100)
    with (
        torch.no_grad()
    ):  # non-trivial biases and bounds, so the test sees them (same values on every device)
        for p in ens.ordered_parameters():
            p.add_(0.1 * torch.randn(p.shape, generator=g).to(p.device))
    return ens


def _data(n: int = 50, seed: int = 1) -> tuple[torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    return torch.randn(n, OBS, generator=g), torch.randn(n, ACT, generator=g)


def _member_mlp(ens: ProbabilisticEnsemble, b: int) -> nn.Sequential:
    layers: list[nn.Module] = []
    for i, (w, bias) in enumerate(zip(ens.weights, ens.biases, strict=True)):
        linear = nn.Linear(w.shape[1], w.shape[2], device=w.device)
        with torch.no_grad():
            linear.weight.copy_(w[b].T)
            linear.bias.copy_(bias[b, 0])
        layers.append(linear)
        if i < ens.num_layers - 1:
            layers.append(nn.SiLU())
    return nn.Sequential(*layers)


def test_batched_ensemble_equals_separate_member_mlps(device: str) -> None:
    ens = _ensemble(device=device)
    obs, act = _data()
    x = ens.normalize_inputs(obs, act)
    mean, logvar = ens(x.expand(B, -1, -1).contiguous())
    mean_shared, logvar_shared = ens(x)  # [N, in] shared rows path
    for b in range(B):
        out = _member_mlp(ens, b)(x)
        ref_mean, raw = out[:, : OBS + 1], out[:, OBS + 1 :]
        ref_logvar = ens.max_logvar[b] - F.softplus(ens.max_logvar[b] - raw)
        ref_logvar = ens.min_logvar[b] + F.softplus(ref_logvar - ens.min_logvar[b])
        torch.testing.assert_close(mean[b], ref_mean, rtol=1e-5, atol=1e-5)
        torch.testing.assert_close(logvar[b], ref_logvar, rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(mean_shared, mean, rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(logvar_shared, logvar, rtol=1e-5, atol=1e-6)


def test_logvar_is_softly_bounded(device: str) -> None:
    ens = _ensemble(device=device)
    x = 100.0 * torch.randn(200, OBS + ACT, device=device)
    _, logvar = ens(x)
    # The two softplus bounds overshoot by at most log(1 + exp(-(max - min))) ~ 3e-5 here.
    assert bool((logvar <= ens.max_logvar + 1e-4).all())
    assert bool((logvar >= ens.min_logvar - 1e-4).all())
    penalty = ens.logvar_bound_penalty()
    assert penalty.shape == (B,)
    torch.testing.assert_close(penalty, 0.01 * (ens.max_logvar - ens.min_logvar).sum(dim=(1, 2)))


@pytest.mark.parametrize(("use_target", "n_rows"), [(False, 301), (True, 301), (False, 2 * B * 4096 + 77)])
def test_grouped_predict_equals_full_computation(use_target: bool, n_rows: int, device: str) -> None:
    """Grouped prediction equals the all-member computation (the last case spans several row chunks)."""
    ens = _ensemble(device=device)
    ens.update_target(0.0)
    with torch.no_grad():  # make the targets differ from theta
        for t in ens.target_parameters():
            t.mul_(0.5)
    obs, act = (t.to(device) for t in _data(n_rows))
    member_idx = torch.randint(B, (n_rows,), generator=torch.Generator().manual_seed(3)).to(device)
    next_obs, reward = ens.predict(obs, act, member_idx=member_idx, use_target=use_target, deterministic=True)
    mean, _ = ens.members_distribution(obs, act, use_target=use_target)
    rows = torch.arange(n_rows, device=device)
    torch.testing.assert_close(next_obs, obs + mean[member_idx, rows, :OBS], rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(reward, mean[member_idx, rows, OBS], rtol=1e-5, atol=1e-5)
    # A subset of members (compacted weights) gives the same rows.
    subset = torch.where(member_idx % 2 == 0, 0, 3)
    next_sub, _ = ens.predict(obs, act, member_idx=subset, use_target=use_target, deterministic=True)
    torch.testing.assert_close(next_sub, obs + mean[subset, rows, :OBS], rtol=1e-5, atol=1e-5)


def test_predict_sampling_noise_and_generator(device: str) -> None:
    ens = _ensemble(device=device)
    obs, act = (t.to(device) for t in _data(4000))
    obs = obs[:1].expand(4000, -1).contiguous()  # one (s, a), many samples from member 2
    act = act[:1].expand(4000, -1).contiguous()
    member = torch.full((4000,), 2, device=device)
    a = ens.predict(obs, act, member_idx=member, generator=torch.Generator(device).manual_seed(5))
    b = ens.predict(obs, act, member_idx=member, generator=torch.Generator(device).manual_seed(5))
    c = ens.predict(obs, act, member_idx=member, generator=torch.Generator(device).manual_seed(6))
    assert torch.equal(a[0], b[0]) and torch.equal(a[1], b[1])
    assert not torch.equal(a[0], c[0])
    mean, logvar = ens.members_distribution(obs[:1], act[:1])
    sample = torch.cat([a[0] - obs, a[1][:, None]], dim=1)
    torch.testing.assert_close(
        sample.mean(0), mean[2, 0], atol=0.1 * float(logvar.exp().sqrt().max()), rtol=0
    )
    torch.testing.assert_close(sample.var(0).log(), logvar[2, 0], atol=0.1, rtol=0)


def test_random_member_sampling_uses_elites_only() -> None:
    ens = _ensemble()
    obs, act = _data(64)
    ens.set_elites([1])
    next_obs, _ = ens.predict(obs, act, deterministic=True)
    ref, _ = ens.predict(obs, act, member_idx=torch.ones(64, dtype=torch.long), deterministic=True)
    torch.testing.assert_close(next_obs, ref)
    ens.set_elites(range(B))
    mixed, _ = ens.predict(obs, act, deterministic=True, generator=torch.Generator().manual_seed(0))
    assert not torch.allclose(mixed, ref)
    with pytest.raises(ValueError, match="elite"):
        ens.set_elites([B])


def test_update_target_polyak(device: str) -> None:
    ens = _ensemble(device=device)
    theta = [p.detach().clone() for p in ens.ordered_parameters()]
    assert [t.shape for t in ens.target_parameters()] == [p.shape for p in theta]
    with torch.no_grad():
        for t in ens.target_parameters():
            t.zero_()
    ens.update_target(0.0)
    assert all(float(t.abs().sum()) == 0.0 for t in ens.target_parameters())
    ens.update_target(0.25)
    for t, p in zip(ens.target_parameters(), theta, strict=True):
        torch.testing.assert_close(t, 0.25 * p)
    ens.update_target(1.0)
    for t, p in zip(ens.target_parameters(), theta, strict=True):
        torch.testing.assert_close(t, p)
    with pytest.raises(ValueError, match="rho"):
        ens.update_target(1.5)


def test_gradients_reach_theta_never_theta_bar(device: str) -> None:
    ens = _ensemble(device=device)
    x = torch.randn(10, OBS + ACT, device=device)
    mean, logvar = ens(x)
    t_mean, _ = ens(x, use_target=True)
    (mean.sum() + logvar.sum() + t_mean.sum()).backward()
    assert all(p.grad is not None for p in ens.ordered_parameters())
    assert not any(t.requires_grad for t in ens.target_parameters())


def test_normalizer_mean_std_and_floor() -> None:
    ens = _ensemble(min_std=1e-3)
    obs, act = _data(500)
    obs[:, 1] = 7.0  # constant column
    ens.fit_normalizer(obs, act)
    torch.testing.assert_close(ens.input_mean[:OBS], obs.mean(0))
    assert float(ens.input_std[1]) == pytest.approx(1e-3)
    x = ens.normalize_inputs(obs, act)
    torch.testing.assert_close(x[:, [0, 2, 3, 4]].mean(0), torch.zeros(4), atol=1e-5, rtol=0)
    torch.testing.assert_close(x[:, [0, 2, 3, 4]].std(0), torch.ones(4), atol=1e-4, rtol=0)


def test_state_dict_round_trip_reproduces_predictions(device: str) -> None:
    ens = _ensemble(seed=0, device=device)
    obs, act = (t.to(device) for t in _data(100))
    ens.fit_normalizer(obs * 3 + 1, act)
    with torch.no_grad():
        for t in ens.target_parameters():
            t.mul_(0.9)
    ens.set_elites([0, 2])
    keys = set(ens.state_dict())
    assert {"input_mean", "input_std", "max_logvar", "min_logvar", "elite_mask"} <= keys
    assert {"target_max_logvar", "target_min_logvar", "target_weights_0"} <= keys
    buffer = io.BytesIO()
    torch.save(ens.state_dict(), buffer)
    buffer.seek(0)
    other = _ensemble(seed=7, device=device)
    other.load_state_dict(torch.load(buffer))
    for use_target in (False, True):
        gen_a, gen_b = torch.Generator(device).manual_seed(1), torch.Generator(device).manual_seed(1)
        a = ens.predict(obs, act, use_target=use_target, generator=gen_a)
        b = other.predict(obs, act, use_target=use_target, generator=gen_b)
        assert torch.equal(a[0], b[0]) and torch.equal(a[1], b[1])


def test_shape_errors() -> None:
    ens = _ensemble()
    obs, act = _data(10)
    with pytest.raises(ValueError, match=r"obs must be \[N, obs_dim=3\]"):
        ens.predict(obs[:, :2], act)
    with pytest.raises(ValueError, match=r"actions must be \[N=10, act_dim=2\]"):
        ens.predict(obs, act[:5])
    with pytest.raises(ValueError, match="member_idx"):
        ens.predict(obs, act, member_idx=torch.zeros(9, dtype=torch.long))
    with pytest.raises(ValueError, match=r"\[0, 4\)"):
        ens.predict(obs, act, member_idx=torch.full((10,), 4))
    with pytest.raises(ValueError, match=r"x must be \[B=4, N, in_dim=5\]"):
        ens(torch.zeros(3, 10, 5))
    with pytest.raises(ValueError, match="ensemble_size"):
        ProbabilisticEnsemble(3, 2, ensemble_size=0)
    next_obs, reward = ens.predict(obs[:0], act[:0])
    assert next_obs.shape == (0, OBS) and reward.shape == (0,)


@pytest.mark.parametrize("target", ["delta", "next_obs"])
def test_output_standardization_round_trips_to_original_units(target: str) -> None:
    """predict / members_distribution undo the output standardization the network is trained in."""
    ens = _ensemble(target=target)
    obs, act = _data()
    mean_n, logvar_n = ens(ens.normalize_inputs(obs, act))  # standardized units (identity so far)
    g = torch.Generator().manual_seed(3)
    targets = 5.0 + 3.0 * torch.randn(200, OBS + 1, generator=g)
    ens.fit_output_normalizer(targets)
    assert torch.allclose(ens.output_mean, targets.mean(0)) and torch.allclose(ens.output_std, targets.std(0))
    mean, logvar = ens.members_distribution(obs, act)
    assert torch.allclose(mean, mean_n * ens.output_std + ens.output_mean, atol=1e-5)
    assert torch.allclose(logvar, logvar_n + 2 * torch.log(ens.output_std), atol=1e-5)
    member = torch.arange(len(obs)) % B
    next_obs, reward = ens.predict(obs, act, member_idx=member, deterministic=True)
    picked = mean[member, torch.arange(len(obs))]
    first = picked[:, :OBS] + (obs if target == "delta" else 0.0)
    assert torch.allclose(next_obs, first, atol=1e-5) and torch.allclose(reward, picked[:, OBS], atol=1e-5)
    assert torch.allclose(ens.normalize_targets(targets).mean(0), torch.zeros(OBS + 1), atol=1e-5)
    ens.fit_output_normalizer(None)
    assert torch.equal(ens.output_std, torch.ones(OBS + 1))


def test_targets_follow_the_target_kind_and_bad_kind_is_named() -> None:
    obs, _ = _data()
    nxt, rew = obs + 1.0, torch.arange(len(obs), dtype=torch.float32)
    assert torch.allclose(_ensemble().targets(obs, nxt, rew)[:, :OBS], torch.ones(len(obs), OBS))
    assert torch.allclose(_ensemble(target="next_obs").targets(obs, nxt, rew)[:, :OBS], nxt)
    with pytest.raises(ValueError, match="valid choices: delta, next_obs"):
        _ensemble(target="state")


def test_state_dict_without_output_normalizer_still_loads() -> None:
    """State dicts saved before output standardization existed load as the identity."""
    ens = _ensemble()
    state = {k: v for k, v in ens.state_dict().items() if not k.startswith("output_")}
    other = _ensemble(seed=5)
    other.fit_output_normalizer(torch.randn(20, OBS + 1))
    other.load_state_dict(state)
    assert torch.equal(other.output_mean, torch.zeros(OBS + 1))
    assert torch.equal(other.output_std, torch.ones(OBS + 1))
    obs, act = _data()
    assert torch.allclose(other.members_distribution(obs, act)[0], ens.members_distribution(obs, act)[0])
