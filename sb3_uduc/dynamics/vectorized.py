"""Vectorized ensemble layers: ``B`` members' MLPs held as ``[B, in, out]`` weights and run with batched matmuls.

Every layer of :class:`~sb3_uduc.dynamics.ensemble.ProbabilisticEnsemble` stores one weight ``[B, in, out]`` and
one bias ``[B, 1, out]`` per layer and is applied with one ``torch.baddbmm`` over ``[B, N, in]`` activations,
so there is no Python loop over members. :func:`grouped_forward` evaluates each row with one chosen member only
(rows grouped by member and padded), which is what trajectory sampling needs.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Sequence

import torch
import torch.nn.functional as F
from torch import Tensor, nn

#: Rows per member per forward pass in :func:`grouped_forward` (grouped rows are chunked).
PREDICT_CHUNK_ROWS = 4096

#: ``(x, weights, biases, max_logvar, min_logvar) -> (mean, logvar)``: one member-batched forward pass.
MemberForward = Callable[[Tensor, list[Tensor], list[Tensor], Tensor, Tensor], tuple[Tensor, Tensor]]


def member_layers(sizes: Sequence[int], n_members: int) -> tuple[nn.ParameterList, nn.ParameterList]:
    """Weights ``[B, fan_in, fan_out]`` and biases ``[B, 1, fan_out]`` of every layer, freshly initialised.

    MBPO / mbrl-lib initialisation: truncated normal weights with std ``1 / (2 sqrt(fan_in))`` (cut at two
    std), zero biases.

    :param sizes: layer widths, input first and output last.
    :param n_members: number of members ``B``.
    :return: ``(weights, biases)``, one entry per linear layer.
    """
    weights = nn.ParameterList()
    biases = nn.ParameterList()
    for fan_in, fan_out in itertools.pairwise(sizes):
        weight = torch.empty(n_members, fan_in, fan_out)
        std = 1.0 / (2.0 * math.sqrt(fan_in))
        nn.init.trunc_normal_(weight, std=std, a=-2.0 * std, b=2.0 * std)
        weights.append(nn.Parameter(weight))
        biases.append(nn.Parameter(torch.zeros(n_members, 1, fan_out)))
    return weights, biases


def mlp_forward(
    x: Tensor,
    weights: list[Tensor],
    biases: list[Tensor],
    max_logvar: Tensor,
    min_logvar: Tensor,
    activation: Callable[[Tensor], Tensor],
) -> tuple[Tensor, Tensor]:
    """Every member's Gaussian head: the MLP, then the mean and the softly bounded log-variance.

    The log-variance is bounded as in PETS (Chua et al. 2018)::

        logvar = max_logvar - softplus(max_logvar - raw)
        logvar = min_logvar + softplus(logvar - min_logvar)

    :param x: inputs ``[B, N, in]`` (member ``b`` sees ``x[b]``) or ``[N, in]`` (shared by all members).
    :param weights: per-layer weights ``[B, in, out]``.
    :param biases: per-layer biases ``[B, 1, out]``.
    :param max_logvar: upper log-variance bounds ``[B, 1, D]``.
    :param min_logvar: lower log-variance bounds ``[B, 1, D]``.
    :param activation: hidden activation.
    :return: ``(mean, logvar)``, each ``[B, N, D]`` with ``D`` half the output layer's width.
    """
    n_members = weights[0].shape[0]
    if x.dim() == 2:
        # Shared rows: the first layer broadcasts one [N, in] input to every member.
        h = torch.matmul(x, weights[0]) + biases[0]
    else:
        h = torch.baddbmm(biases[0], x, weights[0])
    for weight, bias in zip(weights[1:], biases[1:], strict=True):
        h = torch.baddbmm(bias, activation(h), weight)
    assert h.shape[0] == n_members
    mean, raw_logvar = h.split(max_logvar.shape[-1], dim=-1)
    logvar = max_logvar - F.softplus(max_logvar - raw_logvar)
    logvar = min_logvar + F.softplus(logvar - min_logvar)
    return mean, logvar


def grouped_forward(
    x: Tensor,
    member_idx: Tensor,
    weights: list[Tensor],
    biases: list[Tensor],
    max_logvar: Tensor,
    min_logvar: Tensor,
    forward: MemberForward,
) -> tuple[Tensor, Tensor]:
    """Evaluate row ``n`` with member ``member_idx[n]`` only (rows grouped by member, padded, one bmm).

    :param x: inputs ``[N, in]``.
    :param member_idx: member of each row ``[N]`` (long, in ``[0, B)``).
    :param weights: per-layer weights ``[B, in, out]`` of all ``B`` members.
    :param biases: per-layer biases ``[B, 1, out]``.
    :param max_logvar: upper log-variance bounds ``[B, 1, D]``.
    :param min_logvar: lower log-variance bounds ``[B, 1, D]``.
    :param forward: the member-batched forward pass (e.g. :func:`mlp_forward` with an activation).
    :return: ``(mean, logvar)``, each ``[N, D]``.
    """
    ensemble_size = weights[0].shape[0]
    n_rows = x.shape[0]
    counts = torch.bincount(member_idx, minlength=ensemble_size)
    present = torch.nonzero(counts, as_tuple=False).flatten()
    if present.numel() < ensemble_size:
        # Compact to the members actually used (e.g. elites only): gather their weights.
        weights = [w.index_select(0, present) for w in weights]
        biases = [b.index_select(0, present) for b in biases]
        max_logvar, min_logvar = max_logvar.index_select(0, present), min_logvar.index_select(0, present)
        slot = torch.full((ensemble_size,), -1, dtype=torch.long, device=x.device)
        slot[present] = torch.arange(present.numel(), device=x.device)
        group = slot[member_idx]
        counts = counts.index_select(0, present)
    else:
        group = member_idx
    order = torch.argsort(group, stable=True)
    sorted_group = group[order]
    starts = torch.cumsum(counts, dim=0) - counts
    position = torch.arange(n_rows, device=x.device) - starts[sorted_group]
    max_count = int(counts.max())
    padded = x.new_zeros(present.numel(), max_count, x.shape[1])
    padded[sorted_group, position] = x.index_select(0, order)
    if max_count <= PREDICT_CHUNK_ROWS:
        mean_p, logvar_p = forward(padded, weights, biases, max_logvar, min_logvar)
    else:
        # Row chunks keep the [B, chunk, 200] activations in cache: on 2 CPU cores, 100k rows at B = 5 take
        # ~0.45 s in chunks of 4096 against ~0.6 s in one pass.
        parts = [
            forward(p, weights, biases, max_logvar, min_logvar) for p in padded.split(PREDICT_CHUNK_ROWS, 1)
        ]
        mean_p = torch.cat([m for m, _ in parts], dim=1)
        logvar_p = torch.cat([lv for _, lv in parts], dim=1)
    mean = torch.empty(n_rows, mean_p.shape[-1], device=x.device, dtype=x.dtype)
    logvar = torch.empty_like(mean)
    mean[order] = mean_p[sorted_group, position]
    logvar[order] = logvar_p[sorted_group, position]
    return mean, logvar
