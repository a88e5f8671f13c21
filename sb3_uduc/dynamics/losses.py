"""Training losses for probabilistic ensembles: Gaussian NLL (Eq. 1), UDUC (Eq. 3), and the L2 / FDIV baselines.

Every function works on plain tensors shaped ``[B, N, D]`` (ensemble member, row, output dimension), so any
ensemble can use them: the neural :class:`~sb3_uduc.dynamics.ensemble.ProbabilisticEnsemble` as well as a
physics-parameter ensemble with a fixed log-variance (the cart-pole study). Nothing here reduces over the
member axis: the caller decides how per-member losses are combined (the trainer sums them, so each member's
gradient does not depend on the ensemble size).

The loss objects (:class:`NLL`, :class:`L2`, :class:`FDIV`, :class:`UDUC`) hold a loss's settings, check
them, and compute its terms on any model that provides the small :class:`LossModel` protocol; :data:`LOSSES`
maps the names used in YAML and on the command line to them. Adding a loss is one class and one
:data:`LOSSES` entry here.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from typing import Any, ClassVar, Protocol, TypeVar

import torch
from torch import Tensor

#: Accepted values of the ``reduction`` argument (reduction over the output dimension ``D``).
REDUCTIONS: tuple[str, ...] = ("mean", "sum")

#: Accepted values of ``fdiv_regularizer(squash=...)``: the map applied to the means before their distance.
FDIV_SQUASHES: tuple[str, ...] = ("tanh", "none")


def _check_reduction(reduction: str) -> None:
    if reduction not in REDUCTIONS:
        raise ValueError(f"Unknown reduction {reduction!r}; valid choices: {', '.join(REDUCTIONS)}")


def _reduce(values: Tensor, reduction: str) -> Tensor:
    _check_reduction(reduction)
    return values.mean(dim=-1) if reduction == "mean" else values.sum(dim=-1)


#: Rows per block in :func:`_contrast_gap` (one GEMM per block of rows).
_ROW_BLOCK = 8


def _row_blocks(t: Tensor, k: int) -> Tensor:
    """``[M, N, K]`` -> ``[N / k, M k, K]``: block ``i`` stacks rows ``i k .. i k + k - 1`` of every ``m``."""
    m, n, width = t.shape
    return t.reshape(m, n // k, k, width).transpose(0, 1).reshape(n // k, m * k, width)


def _contrast_gap(u: Tensor, inv_var: Tensor, v: Tensor) -> Tensor:
    """``gap[j, b, n] = 2 <u[b, n], v[j, n]> - <inv_var[b, n], v[j, n]^2>`` for shared rows.

    Per row ``n`` this is a ``[B, D] x [D, J]`` product. A bmm batched over the ``N`` rows dispatches ``N``
    tiny GEMMs (slow on CPU) and a ``[J, B, N, D]`` broadcast moves ``J`` times the memory. Instead the rows
    are taken in blocks of ``k``: one ``[B k, D] x [D, J k]`` GEMM per block gives every (member row, sample
    row) pair of the block, and the ``k`` matching pairs are read off its block diagonal (``k`` times the tiny
    FLOPs, ``N / k`` GEMMs), which makes the UDUC loss faster on the CPU (BENCHMARKS.md, "Dynamics ensemble",
    "Why the UDUC step got cheaper").

    :param u: ``[B, N, D]``.
    :param inv_var: ``[B, N, D]``.
    :param v: ``[J, N, D]``.
    :return: ``[J, B, N]``.
    """
    n_members, n_rows, _ = u.shape
    n_samples = v.shape[0]
    k = _ROW_BLOCK
    while n_rows % k:
        k //= 2
    v_blocks = _row_blocks(v, k)
    pairs = torch.bmm(_row_blocks(u, k), v_blocks.transpose(1, 2))
    pairs = torch.baddbmm(
        pairs, _row_blocks(inv_var, k), v_blocks.square().transpose(1, 2), beta=2.0, alpha=-1.0
    )
    diagonal = torch.diagonal(pairs.view(n_rows // k, n_members, k, n_samples, k), dim1=2, dim2=4)
    return diagonal.permute(2, 1, 0, 3).reshape(n_samples, n_members, n_rows)


def gaussian_nll(mean: Tensor, logvar: Tensor, target: Tensor, reduction: str = "mean") -> Tensor:
    """Negative log-likelihood of a diagonal Gaussian without constants (Eq. 1 of the paper).

    ``(mu - y)^T Sigma^-1 (mu - y) + log det Sigma`` with ``Sigma = diag(exp(logvar))``. Note that Eq. 1 (and
    hence this function) omits the usual factor 1/2 and the ``log(2 pi)`` constant.

    :param mean: predicted means, ``[..., D]`` (typically ``[B, N, D]``).
    :param logvar: predicted log-variances, broadcastable to ``mean`` (e.g. a fixed ``[D]`` log-variance).
    :param target: targets, broadcastable to ``mean`` (e.g. ``[N, D]`` shared by all members).
    :param reduction: how the ``D`` per-dimension terms are combined: ``"mean"`` (average, as mbrl-lib does)
        or ``"sum"`` (the literal Eq. 1, a full log-density).
    :return: the loss with the last dimension reduced, e.g. ``[B, N]``.
    """
    _check_reduction(reduction)
    diff = mean - target
    per_dim = (
        diff * torch.exp(-logvar) * diff + logvar
    )  # same op order as in uduc_loss (bit-equal at lambda=0)
    return _reduce(per_dim, reduction)


def uduc_loss(
    mean: Tensor,
    logvar: Tensor,
    target: Tensor,
    negatives: Tensor,
    tau: float = 1.0,
    reg_coef: float = 1.0,
    self_regularization: bool = True,
    reduction: str = "mean",
) -> tuple[Tensor, Tensor]:
    """UDUC loss (Eq. 3): the Gaussian NLL plus a contrastive log-sum-exp regularizer.

    For member ``b`` and row ``n``::

        L = L_PE(theta_b; s') + reg_coef * log sum_{x in X} exp(-L_PE(theta_b; x) / tau)

    where ``X = {s'} U {x_j}``: the real target ``s'`` and one sample ``x_j`` from every member's target network
    (``j = 1..J``). With ``self_regularization=False`` member ``b``'s own sample ``x_b`` is left out of its set
    (this needs ``J == B``). With ``reg_coef = 1`` this is exactly Eq. 3, which equals
    ``(1 - 1/tau) L_PE + InfoNCE``; ``reg_coef = 0`` gives exactly the NLL. Table 5's "regularization
    coefficient" is ``reg_coef``.

    The samples are treated as constants (detached here): the gradient reaches ``theta_b`` only through member
    ``b``'s own ``mean`` and ``logvar`` evaluated at every element of ``X``.

    :param mean: member means ``[B, N, D]``.
    :param logvar: member log-variances, broadcastable to ``[B, N, D]``.
    :param target: real targets, ``[B, N, D]`` (each member its own rows) or ``[N, D]`` (shared rows).
    :param negatives: target-network samples. ``[J, N, D]`` when all members use the same rows (row ``n`` of
        every member is the same input), or ``[J, B, N, D]`` with ``negatives[j, b]`` drawn from target ``j`` at
        member ``b``'s rows.
    :param tau: temperature ``tau > 0``.
    :param reg_coef: coefficient ``lambda`` of the log-sum-exp term.
    :param self_regularization: include each member's own target sample in its contrast set.
    :param reduction: reduction of the NLL over ``D`` (``"mean"`` or ``"sum"``); it sets the scale of
        ``L_PE`` and therefore the effective temperature.
    :return: ``(total, regularizer)``, both ``[B, N]``; ``regularizer`` is the log-sum-exp term (without
        ``reg_coef``).
    """
    _check_reduction(reduction)
    if tau <= 0:
        raise ValueError(f"tau must be > 0, got {tau}")
    if mean.dim() != 3:
        raise ValueError(f"mean must be [B, N, D], got shape {tuple(mean.shape)}")
    n_members, n_rows, n_dims = mean.shape
    shape = tuple(negatives.shape)
    ok = (len(shape) == 3 and shape[1:] == (n_rows, n_dims)) or (
        len(shape) == 4 and shape[1:] == (n_members, n_rows, n_dims)
    )
    if not ok:
        raise ValueError(
            f"negatives must be [J, N, D] = [J, {n_rows}, {n_dims}] (shared rows) or "
            f"[J, B, N, D] = [J, {n_members}, {n_rows}, {n_dims}]; got {shape}"
        )
    negatives = negatives.detach()
    if negatives.dim() == 3:
        negatives = negatives.unsqueeze(1)  # the same samples for every member
    n_neg = negatives.shape[0]

    # L_PE(theta_b; x_j) = L_PE(theta_b; s') - scale * (2 <u_b, v_j> - <ivar_b, v_j^2>) with the residuals
    # u_b = (mu_b - s') / var_b and v_j = x_j - s' (both small, so no cancellation). The log-sum-exp then works on
    # (L_PE(s') - L_PE(x_j)) / tau.
    inv_var = torch.exp(-logvar).expand_as(mean)
    residual = mean - target
    u = residual * inv_var  # [B, N, D]
    positive = _reduce(u * residual + logvar, reduction)  # L_PE(theta_b; s'), as gaussian_nll: [B, N]
    if negatives.shape[1] == 1 and target.dim() == 2:
        v = negatives.squeeze(1) - target  # [J, N, D]
        gap = _contrast_gap(u, inv_var, v)  # [J, B, N]
    else:
        v = negatives - target  # [J, B, N, D]
        gap = (2.0 * u.unsqueeze(0) * v - inv_var.unsqueeze(0) * v.square()).sum(dim=-1)
    scale = 1.0 / n_dims if reduction == "mean" else 1.0
    relative = gap * (scale / tau)  # (L_PE(s') - L_PE(x_j)) / tau: [J, B, N]
    logits = torch.cat([relative.new_zeros(1, n_members, n_rows), relative], dim=0)  # [1 + J, B, N]
    if not self_regularization:
        if n_neg != n_members:
            raise ValueError(
                "self_regularization=False needs one negative per member (J == B) to know which sample is the "
                f"member's own; got J={n_neg}, B={n_members}"
            )
        own = torch.eye(n_members, dtype=torch.bool, device=mean.device)  # [J, B]
        mask = torch.cat([torch.zeros(1, n_members, dtype=torch.bool, device=mean.device), own], dim=0)
        logits = logits.masked_fill(mask.unsqueeze(-1), float("-inf"))
    regularizer = torch.logsumexp(logits, dim=0) - positive / tau  # [B, N]
    return positive + reg_coef * regularizer, regularizer


def l2_penalty(params: Iterable[Tensor], per_member: bool = False) -> Tensor:
    """Euclidean norm of the parameters, ``sqrt(theta^T theta)`` (the norm, not its square).

    :param params: parameter tensors.
    :param per_member: if True every tensor's leading dimension indexes the ensemble member and one norm per
        member is returned (shape ``[B]``), so that member ``b``'s penalty only involves ``theta_b``.
    :return: a scalar tensor, or ``[B]`` with ``per_member=True``.
    """
    params = list(params)
    if not params:
        raise ValueError("l2_penalty needs at least one parameter tensor")
    if per_member:
        squares = sum(p.square().reshape(p.shape[0], -1).sum(dim=1) for p in params)
    else:
        squares = sum(p.square().sum() for p in params)
    assert isinstance(squares, Tensor)
    return squares.sqrt()


def fdiv_regularizer(means: Tensor, reduction: str = "mean", squash: str = "tanh") -> Tensor:
    """Diversity regularizer of the FDIV baseline (Tiulpin & Blaschko 2022), on mean predictions.

    For member ``k``: ``log sum_{j != k} exp(-mean_m ||s(mu_k(x_m)) - s(mu_j(x_m))||^2)`` with the other members'
    means detached (member ``k`` is pushed away from the others, not the other way round). Minimizing it
    increases the distance between member ``k``'s function and its closest other members on the points ``x_m``
    (in the FDIV baseline: inputs drawn from a widened Gaussian around the data).

    ``s`` is ``squash``. The original is a classifier's term: it compares *softmax probabilities*, so its
    distances are bounded (at most 2) and so is the regularizer. On a regression model's raw means the same
    formula has no lower bound: ``logsumexp(-d)`` tends to ``-min_j d`` and its gradient grows with the distance,
    so minimizing it drives the members' means at the widened inputs apart without limit (what that did on
    walker_stand: docs/model.md, "Losses"; BENCHMARKS.md, "FDIV on raw vs squashed means"). The default
    ``"tanh"`` is this project's translation of the softmax to regression: it compares ``tanh`` of the
    (standardized) means, so every distance is at most 4 with ``reduction="mean"``, the regularizer is bounded
    below, and the push fades once members disagree by more than a few target stds.

    :param means: member means at the same ``M`` points, ``[B, M, D]``.
    :param reduction: how the squared difference is combined over ``D``: ``"sum"`` (the squared Euclidean norm)
        or ``"mean"`` (per-dimension average, the same scale as the NLL with ``reduction="mean"``).
    :param squash: ``"tanh"`` (bounded, the default) or ``"none"`` (the raw means: unbounded, kept to reproduce
        the failure).
    :return: ``[B]``; zeros for a single-member ensemble (no other member to differ from).
    """
    _check_reduction(reduction)
    if squash not in FDIV_SQUASHES:
        raise ValueError(f"Unknown FDIV squash {squash!r}; valid choices: {', '.join(FDIV_SQUASHES)}")
    if means.dim() != 3:
        raise ValueError(f"means must be [B, M, D], got shape {tuple(means.shape)}")
    n_members = means.shape[0]
    if n_members < 2:
        return means.new_zeros(n_members)
    if squash == "tanh":
        means = torch.tanh(means)
    diff = means.unsqueeze(1) - means.detach().unsqueeze(0)  # [k, j, M, D]
    dist = _reduce(diff.square(), reduction).mean(dim=-1)  # [k, j]
    eye = torch.eye(n_members, dtype=torch.bool, device=means.device)
    return torch.logsumexp((-dist).masked_fill(eye, float("-inf")), dim=1)


# ---------------------------------------------------------------------- loss objects
_In_contra = TypeVar("_In_contra", contravariant=True)
_In = TypeVar("_In")


class LossModel(Protocol[_In_contra]):
    """What a loss object needs from the model it trains, on the model's own kind of inputs.

    The neural ensemble's inputs are normalized ``[N, in]`` or ``[B, N, in]`` tensors
    (:class:`~sb3_uduc.dynamics.objective.NetworkLossModel`), the cart-pole physics ensemble's are
    ``(obs, actions)`` pairs (:class:`~sb3_uduc.control.physics_trainer.PhysicsLossModel`). A model needs only
    the methods of the losses it is trained with: every loss calls :meth:`member_predictions`, UDUC
    :meth:`target_samples`, L2 :meth:`member_parameters`, FDIV :meth:`probe_means`.
    """

    def member_predictions(self, inputs: _In_contra) -> tuple[Tensor, Tensor]:
        """Every member's mean ``[B, N, D]`` and log-variance (broadcastable to it) at the rows.

        :param inputs: the mini-batch's inputs
        :return: ``(mean, logvar)``, with gradient
        """
        ...

    def target_samples(self, inputs: _In_contra, generator: torch.Generator) -> Tensor:
        """One sample of every target member at the rows, without gradient (UDUC's negatives).

        :param inputs: the mini-batch's inputs
        :param generator: random generator of the samples
        :return: ``[J, N, D]`` (rows shared by all members) or ``[J, B, N, D]`` (each member its rows)
        """
        ...

    def member_parameters(self) -> Iterable[Tensor]:
        """The weights the L2 penalty measures.

        :return: tensors with the member on their leading dimension
        """
        ...

    def probe_means(self, inputs: _In_contra, scale: float, generator: torch.Generator) -> Tensor:
        """Every member's means at random inputs of the given scale (FDIV's points, as many as the rows).

        :param inputs: the mini-batch's inputs (their number of rows and device)
        :param scale: std of the random inputs, in the model's normalized input units
        :param generator: random generator of the inputs
        :return: ``[B, M, D]``
        """
        ...


@dataclass(frozen=True)
class LossTerms:
    """One mini-batch's loss terms per member; the trainer reduces them over rows and members.

    :param per_row: the row-wise loss ``[B, N]`` (with gradient), averaged over rows by the trainer
    :param nll: its Gaussian-NLL part ``L_PE(s')`` ``[B, N]``, detached (logged)
    :param member_term: a per-member addend ``[B]`` after the row average (``coef`` times the L2 or FDIV
        regularizer), or ``0.0``
    :param regularizer: the regularizer without ``coef``, detached: per row ``[B, N]`` (UDUC), per member
        ``[B]`` (L2, FDIV) or ``None`` (NLL)
    """

    per_row: Tensor
    nll: Tensor
    member_term: Tensor | float = 0.0
    regularizer: Tensor | None = None


class LossSettingError(ValueError):
    """An invalid loss setting; :attr:`field` names it, so that a builder can name the flat option instead.

    :param field: the loss object's field (``"coef"``, ``"tau"``, ...)
    :param message: what is wrong, with the valid values
    """

    def __init__(self, field: str, message: str) -> None:
        super().__init__(message)
        self.field = field


@dataclass(frozen=True, kw_only=True)
class Loss:
    """A training loss of a probabilistic ensemble with its settings (base class of the :data:`LOSSES`).

    A subclass sets :attr:`name`, declares its settings as fields with defaults (``UDUC()`` is a valid loss),
    maps the flat keyword options that set them in :attr:`flat_options`, checks them in :meth:`check` and
    computes its terms in :meth:`terms`. Instances are frozen and compare by value.

    :param coef: regularization coefficient ``lambda`` (finite, >= 0); each class's default is Table 5's
        per-loss median (:data:`FALLBACK_REG_COEF`)
    :param reduction: reduction of the NLL over output dims, ``"mean"`` (default) or ``"sum"`` (Eq. 1
        literally); it sets the scale of ``L_PE`` (and so UDUC's effective temperature)
    """

    #: the name in YAML, on the command line and in :data:`LOSSES`
    name: ClassVar[str] = ""
    #: flat keyword option (the spelling of ``EnsembleTrainer``, the learners and YAML) -> field
    flat_options: ClassVar[Mapping[str, str]] = {"reg_coef": "coef", "nll_reduction": "reduction"}

    coef: float = 0.0
    reduction: str = "mean"

    def __post_init__(self) -> None:
        self.check()

    def check(self) -> None:
        """Check (and convert to float or bool) the settings; a subclass extends it.

        :raises LossSettingError: naming the field and its valid values
        """
        self._number("coef", lambda v: v >= 0, "a finite number >= 0")
        if self.reduction not in REDUCTIONS:
            raise LossSettingError(
                "reduction", f"unknown reduction {self.reduction!r}; valid choices: {', '.join(REDUCTIONS)}"
            )

    def _number(self, field: str, ok: Callable[[float], bool], expected: str) -> None:
        """Check a numeric field with ``ok`` and store it as a float (numpy and torch scalars are accepted)."""
        value = getattr(self, field)
        try:
            number = math.nan if isinstance(value, (bool, str)) else float(value)
        except (TypeError, ValueError):
            number = math.nan
        if not (math.isfinite(number) and ok(number)):
            raise LossSettingError(field, f"{self.name} {field} must be {expected}, got {value!r}")
        object.__setattr__(self, field, number)

    def terms(
        self, model: LossModel[_In], inputs: _In, target: Tensor, generator: torch.Generator
    ) -> LossTerms:
        """The loss terms of one mini-batch.

        :param model: the model being trained (see :class:`LossModel`)
        :param inputs: the mini-batch's inputs, as ``model`` takes them
        :param target: targets ``[B, N, D]`` or ``[N, D]`` (shared by all members), in the model's output units
        :param generator: random generator of the loss's samples (UDUC's negatives, FDIV's inputs)
        :return: the terms
        """
        raise NotImplementedError

    def options(self) -> dict[str, Any]:
        """The flat keyword options that build this loss again (``build_loss(**loss.options())``).

        :return: ``{"loss": name, "reg_coef": ..., "nll_reduction": ..., ...}``
        """
        return {"loss": self.name, **{flat: getattr(self, f) for flat, f in self.flat_options.items()}}

    def _nll(self, model: LossModel[_In], inputs: _In, target: Tensor) -> Tensor:
        mean, logvar = model.member_predictions(inputs)
        return gaussian_nll(mean, logvar, target, self.reduction)


@dataclass(frozen=True, kw_only=True)
class NLL(Loss):
    """Plain MBPO: the Gaussian NLL of Eq. 1 alone.

    :param coef: must be 0 (there is no regularizer; the field lets a flat ``reg_coef=0`` apply to every loss)
    :param reduction: see :class:`Loss`
    """

    name: ClassVar[str] = "nll"

    def check(self) -> None:
        """See :meth:`Loss.check`; the coefficient must be 0."""
        super().check()
        if self.coef != 0:
            raise LossSettingError(
                "coef", f"'nll' has no regularizer; its coefficient must be 0, got {self.coef}"
            )

    def terms(
        self, model: LossModel[_In], inputs: _In, target: Tensor, generator: torch.Generator
    ) -> LossTerms:
        """See :meth:`Loss.terms` (the generator is not used)."""
        per_row = self._nll(model, inputs, target)
        return LossTerms(per_row, per_row.detach())


@dataclass(frozen=True, kw_only=True)
class L2(Loss):
    """NLL + ``coef * ||theta_b||``: the Euclidean norm (not its square) of member ``b``'s weights and biases.

    :param coef: see :class:`Loss` (default 1e-2)
    :param reduction: see :class:`Loss`
    """

    name: ClassVar[str] = "l2"

    coef: float = 1e-2

    def terms(
        self, model: LossModel[_In], inputs: _In, target: Tensor, generator: torch.Generator
    ) -> LossTerms:
        """See :meth:`Loss.terms` (the generator is not used)."""
        per_row = self._nll(model, inputs, target)
        reg = l2_penalty(model.member_parameters(), per_member=True)
        return LossTerms(per_row, per_row.detach(), self.coef * reg, reg.detach())


@dataclass(frozen=True, kw_only=True)
class FDIV(Loss):
    """NLL + ``coef * fdiv_regularizer`` on the members' means at widened random inputs (Tiulpin & Blaschko).

    :param coef: see :class:`Loss` (default 1e-3)
    :param reduction: see :class:`Loss` (also the reduction of FDIV's distance over output dims)
    :param noise_scale: the inputs are drawn from ``N(0, noise_scale^2)`` in normalized units, i.e. around the
        data's mean with ``noise_scale`` times its std (finite, >= 0)
    :param squash: map applied to the (standardized) means before the distance: ``"tanh"`` (bounded, the
        default) or ``"none"`` (the raw means; unbounded below, see :func:`fdiv_regularizer`)
    """

    name: ClassVar[str] = "fdiv"
    flat_options: ClassVar[Mapping[str, str]] = {
        **Loss.flat_options,
        "fdiv_noise_scale": "noise_scale",
        "fdiv_squash": "squash",
    }

    coef: float = 1e-3
    noise_scale: float = 5.0
    squash: str = "tanh"

    def check(self) -> None:
        """See :meth:`Loss.check`."""
        super().check()
        self._number("noise_scale", lambda v: v >= 0, "a finite number >= 0")
        if self.squash not in FDIV_SQUASHES:
            raise LossSettingError(
                "squash", f"unknown FDIV squash {self.squash!r}; valid choices: {', '.join(FDIV_SQUASHES)}"
            )

    def terms(
        self, model: LossModel[_In], inputs: _In, target: Tensor, generator: torch.Generator
    ) -> LossTerms:
        """See :meth:`Loss.terms`."""
        per_row = self._nll(model, inputs, target)
        means = model.probe_means(inputs, self.noise_scale, generator)
        reg = fdiv_regularizer(means, reduction=self.reduction, squash=self.squash)
        return LossTerms(per_row, per_row.detach(), self.coef * reg, reg.detach())


@dataclass(frozen=True, kw_only=True)
class UDUC(Loss):
    """Eq. 3: ``L_PE(s') + coef * log sum_{x in X} exp(-L_PE(x) / tau)`` with one target sample per member.

    :param coef: see :class:`Loss` (default 1e-3; 1 is Eq. 3 exactly)
    :param reduction: see :class:`Loss`
    :param tau: temperature (finite, > 0)
    :param self_regularization: include each member's own target sample in its contrast set
    """

    name: ClassVar[str] = "uduc"
    flat_options: ClassVar[Mapping[str, str]] = {
        **Loss.flat_options,
        "uduc_tau": "tau",
        "self_regularization": "self_regularization",
    }

    coef: float = 1e-3
    tau: float = 1.0
    self_regularization: bool = True

    def check(self) -> None:
        """See :meth:`Loss.check`."""
        super().check()
        self._number("tau", lambda v: v > 0, "a finite number > 0")
        if self.self_regularization not in (True, False):
            raise LossSettingError(
                "self_regularization",
                f"self_regularization must be True or False, got {self.self_regularization!r}",
            )
        object.__setattr__(self, "self_regularization", bool(self.self_regularization))

    def terms(
        self, model: LossModel[_In], inputs: _In, target: Tensor, generator: torch.Generator
    ) -> LossTerms:
        """See :meth:`Loss.terms`."""
        mean, logvar = model.member_predictions(inputs)
        negatives = model.target_samples(inputs, generator)
        per_row, reg = uduc_loss(
            mean,
            logvar,
            target,
            negatives,
            tau=self.tau,
            reg_coef=self.coef,
            self_regularization=self.self_regularization,
            reduction=self.reduction,
        )
        return LossTerms(per_row, (per_row - self.coef * reg).detach(), regularizer=reg.detach())


#: The loss classes by name (``loss=``, ``model_loss=``, YAML, the command line). A new loss is one class above
#: and one entry here.
LOSSES: dict[str, type[Loss]] = {cls.name: cls for cls in (NLL, L2, FDIV, UDUC)}

#: Names accepted by :class:`~sb3_uduc.dynamics.trainer.EnsembleTrainer` (``loss=...``): the keys of :data:`LOSSES`.
LOSS_NAMES: tuple[str, ...] = tuple(LOSSES)

#: Each loss class's default coefficient (used when no ``reg_coef`` is given): the per-loss median over the
#: paper's Table 5 (:data:`sb3_uduc.envs.DEFAULT_REG_COEF`, the walker_walk row): nll 0, l2 1e-2, fdiv 1e-3,
#: uduc 1e-3.
FALLBACK_REG_COEF: dict[str, float] = {name: cls().coef for name, cls in LOSSES.items()}


def loss_class(name: str) -> type[Loss]:
    """The loss class registered under a name.

    :param name: one of :data:`LOSS_NAMES`
    :return: the class
    :raises ValueError: for an unknown name, listing the valid ones
    """
    cls = LOSSES.get(name) if isinstance(name, str) else None
    if cls is None:
        raise ValueError(f"Unknown loss {name!r}; valid choices: {', '.join(LOSSES)}")
    return cls
