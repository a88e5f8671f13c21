"""Tests of the loss functions (Eq. 1, Eq. 3, L2, FDIV) on plain [B, N, D] tensors."""

from __future__ import annotations

import math

import pytest
import torch

from sb3_uduc.dynamics.losses import (
    LOSS_NAMES,
    _contrast_gap,
    fdiv_regularizer,
    gaussian_nll,
    l2_penalty,
    uduc_loss,
)


def _inputs(n_members: int = 4, n: int = 6, d: int = 3, seed: int = 0) -> tuple[torch.Tensor, ...]:
    g = torch.Generator().manual_seed(seed)
    mean = torch.randn(n_members, n, d, generator=g, dtype=torch.float64)
    logvar = 0.3 * torch.randn(n_members, n, d, generator=g, dtype=torch.float64)
    target = torch.randn(n, d, generator=g, dtype=torch.float64)
    negatives = torch.randn(n_members, n, d, generator=g, dtype=torch.float64)
    return mean, logvar, target, negatives


def test_loss_names() -> None:
    assert LOSS_NAMES == ("nll", "l2", "fdiv", "uduc")


@pytest.mark.parametrize("reduction", ["mean", "sum"])
def test_gaussian_nll_matches_log_density(reduction: str) -> None:
    mean, logvar, target, _ = _inputs()
    nll = gaussian_nll(mean, logvar, target, reduction)
    log_prob = torch.distributions.Normal(mean, torch.exp(0.5 * logvar)).log_prob(target)
    # Eq. 1 is -2 log p without the log(2 pi) constant.
    per_dim = -2.0 * log_prob - math.log(2 * math.pi)
    expected = per_dim.mean(-1) if reduction == "mean" else per_dim.sum(-1)
    assert nll.shape == (4, 6)
    torch.testing.assert_close(nll, expected)


def test_gaussian_nll_broadcasts_fixed_logvar() -> None:
    """A physics ensemble passes one fixed log-variance [D] for all members and rows."""
    mean, _, target, _ = _inputs()
    fixed = torch.tensor([-1.0, 0.0, 1.0], dtype=torch.float64)
    nll = gaussian_nll(mean, fixed, target)
    torch.testing.assert_close(nll, gaussian_nll(mean, fixed.expand_as(mean), target))


@pytest.mark.parametrize("tau", [0.5, 1.0, 2.0, 7.0])
@pytest.mark.parametrize("reduction", ["mean", "sum"])
def test_three_forms_of_eq3_agree(tau: float, reduction: str) -> None:
    mean, logvar, target, negatives = _inputs()
    total, reg = uduc_loss(mean, logvar, target, negatives, tau=tau, reg_coef=1.0, reduction=reduction)
    l_pos = gaussian_nll(mean, logvar, target, reduction)  # [B, N]
    l_neg = torch.stack([gaussian_nll(mean, logvar, negatives[j], reduction) for j in range(4)])  # [J, B, N]
    logits = -torch.cat([l_pos[None], l_neg]) / tau  # X = {s'} U {x_j}
    # Form 1: (1 - 1/tau) L_PE + InfoNCE, with InfoNCE = -log softmax of the positive.
    info_nce = -torch.log_softmax(logits, dim=0)[0]
    form1 = (1 - 1 / tau) * l_pos + info_nce
    # Form 2: (1 - 1/tau) L_PE - log( exp(-L_PE/tau) / sum exp(-L_PE(x)/tau) ), written out.
    form2 = (1 - 1 / tau) * l_pos - torch.log(torch.exp(-l_pos / tau) / torch.exp(logits).sum(0))
    # Form 3: L_PE + log sum exp(-L_PE(x)/tau).
    form3 = l_pos + torch.log(torch.exp(logits).sum(0))
    torch.testing.assert_close(form1, form3)
    torch.testing.assert_close(form2, form3)
    torch.testing.assert_close(total, form3)
    torch.testing.assert_close(reg, form3 - l_pos)


def test_reg_coef_zero_is_exactly_nll() -> None:
    mean, logvar, target, negatives = _inputs()
    for reduction in ("mean", "sum"):
        total, _ = uduc_loss(mean, logvar, target, negatives, tau=0.3, reg_coef=0.0, reduction=reduction)
        assert torch.equal(total, gaussian_nll(mean, logvar, target, reduction))


def test_reg_coef_scales_regularizer() -> None:
    mean, logvar, target, negatives = _inputs()
    total, reg = uduc_loss(mean, logvar, target, negatives, reg_coef=0.01)
    torch.testing.assert_close(total, gaussian_nll(mean, logvar, target) + 0.01 * reg)


def test_self_regularization_off_drops_own_sample() -> None:
    mean, logvar, target, negatives = _inputs()
    _, reg = uduc_loss(mean, logvar, target, negatives, self_regularization=False)
    l_pos = gaussian_nll(mean, logvar, target)
    for b in range(4):
        others = [gaussian_nll(mean[b], logvar[b], negatives[j]) for j in range(4) if j != b]
        expected = torch.logsumexp(-torch.stack([l_pos[b], *others]), dim=0)
        torch.testing.assert_close(reg[b], expected)
    _, reg_on = uduc_loss(mean, logvar, target, negatives, self_regularization=True)
    assert bool((reg_on > reg).all())  # one more (positive) term inside the log-sum-exp


def test_per_member_negatives_match_shared_ones() -> None:
    mean, logvar, target, negatives = _inputs()
    shared = uduc_loss(mean, logvar, target, negatives, tau=0.7)
    full = uduc_loss(mean, logvar, target.expand(4, 6, 3), negatives[:, None].expand(4, 4, 6, 3), tau=0.7)
    torch.testing.assert_close(shared[0], full[0])
    torch.testing.assert_close(shared[1], full[1])


@pytest.mark.parametrize("n_rows", [1, 7, 12, 40, 256])  # row blocks of 1, 1, 4, 8, 8
def test_contrast_gap_matches_einsum_values_and_gradients(n_rows: int) -> None:
    g = torch.Generator().manual_seed(n_rows)
    u = torch.randn(5, n_rows, 6, generator=g, dtype=torch.float64, requires_grad=True)
    inv_var = torch.rand(5, n_rows, 6, generator=g, dtype=torch.float64, requires_grad=True)
    v = torch.randn(3, n_rows, 6, generator=g, dtype=torch.float64)
    out = _contrast_gap(u, inv_var, v)
    expected = 2.0 * torch.einsum("bnk,jnk->jbn", u, v) - torch.einsum("bnk,jnk->jbn", inv_var, v.square())
    torch.testing.assert_close(out, expected)
    weight = torch.randn(out.shape, generator=g, dtype=torch.float64)
    grads = torch.autograd.grad((out * weight).sum(), (u, inv_var))
    expected_grads = torch.autograd.grad((expected * weight).sum(), (u, inv_var))
    for got, want in zip(grads, expected_grads, strict=True):
        torch.testing.assert_close(got, want)


@pytest.mark.parametrize("n_rows", [9, 64])
def test_shared_row_fast_path_matches_per_member_path_with_gradients(n_rows: int) -> None:
    mean, logvar, target, negatives = _inputs(n_members=5, n=n_rows, d=4, seed=1)
    grads = []
    for shared in (True, False):
        m, lv = mean.clone().requires_grad_(), logvar.clone().requires_grad_()
        if shared:
            total, _ = uduc_loss(m, lv, target, negatives, tau=0.5, reg_coef=0.3)
        else:
            t_full, n_full = target.expand(5, n_rows, 4), negatives[:, None].expand(5, 5, n_rows, 4)
            total, _ = uduc_loss(m, lv, t_full, n_full, tau=0.5, reg_coef=0.3)
        grads.append((total, *torch.autograd.grad(total.sum(), (m, lv))))
    for fast, slow in zip(*grads, strict=True):
        torch.testing.assert_close(fast, slow)


def test_gradients_reach_theta_not_target_network_nor_samples() -> None:
    """Samples come from target parameters theta_bar; the loss must not send gradient into them."""
    g = torch.Generator().manual_seed(1)
    x = torch.randn(8, 2, generator=g)
    theta = torch.randn(3, 2, 2, generator=g, requires_grad=True)  # 3 linear "members"
    theta_bar = theta.detach().clone().requires_grad_(True)
    mean = torch.einsum("ni,bio->bno", x, theta)
    logvar = torch.zeros_like(mean)
    negatives = torch.einsum("ni,bio->bno", x, theta_bar) + torch.randn(3, 8, 2, generator=g)
    negatives.retain_grad()
    total, _ = uduc_loss(mean, logvar, x @ torch.ones(2, 2), negatives, tau=0.5)
    total.sum().backward()
    assert theta.grad is not None and float(theta.grad.abs().sum()) > 0
    assert theta_bar.grad is None
    assert negatives.grad is None


def test_gradient_of_member_b_only_from_its_own_outputs() -> None:
    mean, logvar, target, negatives = _inputs()
    mean.requires_grad_(True)
    logvar.requires_grad_(True)
    total, _ = uduc_loss(mean, logvar, target, negatives)
    total[1].sum().backward()
    assert mean.grad is not None and logvar.grad is not None
    assert float(mean.grad[1].abs().sum()) > 0
    assert float(mean.grad[[0, 2, 3]].abs().sum()) == 0.0
    assert float(logvar.grad[[0, 2, 3]].abs().sum()) == 0.0


def test_uduc_errors() -> None:
    mean, logvar, target, negatives = _inputs()
    with pytest.raises(ValueError, match="tau"):
        uduc_loss(mean, logvar, target, negatives, tau=0.0)
    with pytest.raises(ValueError, match="mean, sum"):
        uduc_loss(mean, logvar, target, negatives, reduction="max")
    with pytest.raises(ValueError, match=r"\[J, N, D\]"):
        uduc_loss(mean, logvar, target, negatives[:, :, :2])
    with pytest.raises(ValueError, match="J == B"):
        uduc_loss(mean, logvar, target, negatives[:2], self_regularization=False)
    with pytest.raises(ValueError, match=r"\[B, N, D\]"):
        uduc_loss(mean[0], logvar[0], target, negatives)


def test_l2_penalty_is_the_norm_not_its_square() -> None:
    a = torch.tensor([[3.0, 0.0], [0.0, 1.0]])
    b = torch.tensor([[4.0], [2.0]])
    assert float(l2_penalty([a, b])) == pytest.approx(math.sqrt(9 + 1 + 16 + 4))
    per_member = l2_penalty([a, b], per_member=True)
    torch.testing.assert_close(per_member, torch.tensor([5.0, math.sqrt(5.0)]))
    with pytest.raises(ValueError):
        l2_penalty([])


@pytest.mark.parametrize("squash", ["none", "tanh"])
def test_fdiv_regularizer_values_and_detached_others(squash: str) -> None:
    g = torch.Generator().manual_seed(2)
    means = torch.randn(3, 5, 2, generator=g, requires_grad=True)
    reg = fdiv_regularizer(means, reduction="sum", squash=squash)
    s = torch.tanh(means) if squash == "tanh" else means
    dist = ((s[:, None] - s[None]) ** 2).sum(-1).mean(-1)  # [k, j]
    for k in range(3):
        others = torch.stack([-dist[k, j] for j in range(3) if j != k])
        torch.testing.assert_close(reg[k], torch.logsumexp(others, dim=0))
    reg_mean = fdiv_regularizer(means, reduction="mean", squash=squash)
    dist_mean = ((s[:, None] - s[None]) ** 2).mean(-1).mean(-1)
    torch.testing.assert_close(reg_mean[0], torch.logsumexp(-dist_mean[0, 1:], dim=0))
    reg[0].backward()
    assert means.grad is not None
    assert float(means.grad[0].abs().sum()) > 0
    assert float(means.grad[1:].abs().sum()) == 0.0  # the other members are constants for member 0
    assert torch.equal(fdiv_regularizer(torch.zeros(1, 4, 2)), torch.zeros(1))


def test_fdiv_regularizer_tanh_is_bounded_and_its_push_fades() -> None:
    """The raw form tends to -min distance (unbounded); the default squashed form stays >= -4 and stops pushing."""
    far = torch.stack([torch.full((4, 3), v) for v in (-1e4, 1e4, 3e4)]).requires_grad_(True)
    raw = fdiv_regularizer(far, squash="none")
    assert float(raw.max()) < -1e8  # the raw regularizer keeps rewarding distance
    bounded = fdiv_regularizer(far, squash="tanh")
    assert torch.isfinite(bounded).all() and float(bounded.min()) >= -4.0
    bounded.sum().backward()
    assert far.grad is not None and float(far.grad.abs().max()) < 1e-6  # saturated: no push left
    with pytest.raises(ValueError, match="valid choices: tanh, none"):
        fdiv_regularizer(far, squash="softmax")


def test_uduc_float32_matches_direct_formula_at_realistic_scales() -> None:
    """The residual form used inside uduc_loss must not lose precision (large means, small variances)."""
    g = torch.Generator().manual_seed(3)
    target = 10.0 * torch.randn(64, 25, generator=g)
    mean = target + 0.01 * torch.randn(5, 64, 25, generator=g)
    logvar = torch.full((5, 64, 25), -9.0) + 0.1 * torch.randn(5, 64, 25, generator=g)
    negatives = target + 0.02 * torch.randn(5, 64, 25, generator=g)
    _, reg = uduc_loss(mean, logvar, target, negatives, tau=1.0)
    m64, lv64, t64, n64 = (a.double() for a in (mean, logvar, target, negatives))
    logits = -torch.cat([gaussian_nll(m64, lv64, t64)[None], gaussian_nll(m64[None], lv64, n64[:, None])])
    torch.testing.assert_close(reg.double(), torch.logsumexp(logits, dim=0), rtol=1e-4, atol=1e-3)
