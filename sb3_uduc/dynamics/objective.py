"""The loss of :class:`~sb3_uduc.dynamics.trainer.EnsembleTrainer`: built from flat options, one mini-batch's value.

:func:`build_loss` turns the flat keyword options users pass today (``loss="uduc"``, ``reg_coef=...`` as a
number or a ``{loss: coef}`` mapping, ``uduc_tau=...``, ``nll_reduction=...``, ``fdiv_squash=...``, ...) into
one of the loss objects of :mod:`sb3_uduc.dynamics.losses`; :func:`split_loss_options` separates those options
from a trainer's other keyword arguments. :func:`minibatch_loss` evaluates a loss object on the neural ensemble
(through :class:`NetworkLossModel`) and adds the log-variance bound penalty every member's loss carries.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any

import torch
from torch import Tensor

from sb3_uduc.dynamics.ensemble import ProbabilisticEnsemble
from sb3_uduc.dynamics.losses import LOSSES, Loss, LossSettingError, loss_class

__all__ = ["NetworkLossModel", "build_loss", "flat_loss_options", "minibatch_loss", "split_loss_options"]


def flat_loss_options() -> frozenset[str]:
    """The flat keyword options that set a loss: every registered loss's.

    :return: ``{"reg_coef", "nll_reduction", "uduc_tau", "self_regularization", "fdiv_noise_scale", ...}``
    """
    return frozenset().union(*(cls.flat_options for cls in LOSSES.values()))


def split_loss_options(kwargs: Mapping[str, Any]) -> tuple[dict[str, Any], dict[str, Any]]:
    """Split keyword arguments into the flat loss options (:func:`flat_loss_options`) and the rest.

    :param kwargs: e.g. a learner's ``trainer_kwargs`` (``{"nll_reduction": "sum", "patience": 3}``)
    :return: ``(loss options, other arguments)``; ``loss`` itself stays with the other arguments
    """
    names = flat_loss_options()
    return {k: v for k, v in kwargs.items() if k in names}, {
        k: v for k, v in kwargs.items() if k not in names
    }


def build_loss(
    loss: str | Loss = "uduc",
    *,
    reg_coef: float | Mapping[str, float] | None = None,
    **options: Any,
) -> Loss:
    """A loss object from the flat keyword options (``build_loss("uduc", reg_coef=0.01, uduc_tau=2.0)``).

    ``None`` means "not given" (the loss's default). An option of another loss is ignored (``uduc_tau`` for
    ``"l2"``), as :class:`~sb3_uduc.dynamics.trainer.EnsembleTrainer` always did, so that a learner can pass
    all of its options whatever ``model_loss`` is.

    :param loss: a name of :data:`~sb3_uduc.dynamics.losses.LOSSES`, or a loss object (returned as it is;
        its settings are then given in it, not here)
    :param reg_coef: the coefficient, a mapping ``{loss: coef}`` (how the zoo configs hold Table 5), or
        ``None``: the loss class's default (:data:`~sb3_uduc.dynamics.losses.FALLBACK_REG_COEF`). A task's
        Table 5 value is the caller's to look up (:func:`sb3_uduc.envs.default_reg_coef`; the model-based
        learners do it for their env)
    :param options: the other flat options of the losses (``nll_reduction``, ``uduc_tau``,
        ``self_regularization``, ``fdiv_noise_scale``, ``fdiv_squash``)
    :return: the loss object
    :raises ValueError: for an unknown loss or option, an invalid setting (the message names the flat
        option and its valid values), or options given with a loss object
    """
    valid = flat_loss_options()
    unknown = sorted(set(options) - valid)
    if unknown:
        raise ValueError(f"unknown loss option(s) {', '.join(unknown)}; valid: {', '.join(sorted(valid))}")
    if isinstance(loss, Loss):
        given = [k for k, v in {"reg_coef": reg_coef, **options}.items() if v is not None]
        if given:
            raise ValueError(
                f"loss is the loss object {loss!r}: give {', '.join(given)} in it (dataclasses.replace(loss, ...)), "
                "not as flat options"
            )
        return loss
    cls = loss_class(loss)
    if isinstance(reg_coef, Mapping):
        if cls.name not in reg_coef:
            raise ValueError(
                f"reg_coef mapping has no entry for loss {cls.name!r}; it has: {', '.join(map(str, reg_coef))}"
            )
        reg_coef = reg_coef[cls.name]
    settings = {f: options[flat] for flat, f in cls.flat_options.items() if options.get(flat) is not None}
    if reg_coef is not None:
        settings["coef"] = reg_coef
    try:
        return cls(**settings)
    except LossSettingError as exc:
        flat = {f: flat for flat, f in cls.flat_options.items()}.get(exc.field, exc.field)
        raise LossSettingError(exc.field, f"{flat}: {exc}") from None


class NetworkLossModel:
    """The :class:`~sb3_uduc.dynamics.losses.LossModel` of a neural ensemble, on normalized input tensors.

    :param ensemble: the ensemble being trained
    """

    __slots__ = ("ensemble",)

    def __init__(self, ensemble: ProbabilisticEnsemble) -> None:
        self.ensemble = ensemble

    def member_predictions(self, inputs: Tensor) -> tuple[Tensor, Tensor]:
        """Every member's mean and log-variance.

        :param inputs: ``[N, in]`` (shared by all members) or ``[B, N, in]`` (each member its rows)
        :return: ``([B, N, D], [B, N, D])``
        """
        return self.ensemble(inputs)

    def target_samples(self, inputs: Tensor, generator: torch.Generator) -> Tensor:
        """One sample of every target network at the rows (every target at every member's rows).

        :param inputs: ``[N, in]`` or ``[B, N, in]``
        :param generator: random generator of the samples
        :return: ``[J=B, N, D]`` or ``[J, B, N, D]``
        """
        ens = self.ensemble
        with torch.no_grad():
            if inputs.dim() == 2:
                t_mean, t_logvar = ens(inputs, use_target=True)  # [J=B, N, D]
            else:
                flat = inputs.reshape(-1, inputs.shape[-1])  # every target on every member's rows
                t_mean, t_logvar = ens(flat, use_target=True)
                t_mean = t_mean.reshape(ens.ensemble_size, *inputs.shape[:2], -1)
                t_logvar = t_logvar.reshape_as(t_mean)
            noise = torch.randn(t_mean.shape, device=t_mean.device, generator=generator)
            return torch.addcmul(t_mean, torch.exp(0.5 * t_logvar), noise)

    def member_parameters(self) -> Iterable[Tensor]:
        """The MLP weights and biases (member first).

        :return: the ensemble's network parameters
        """
        return self.ensemble.network_parameters()

    def probe_means(self, inputs: Tensor, scale: float, generator: torch.Generator) -> Tensor:
        """Means at as many ``N(0, scale^2)`` normalized inputs as the mini-batch has rows per member.

        :param inputs: ``[N, in]`` or ``[B, N, in]`` (their row count and device)
        :param scale: std of the random inputs
        :param generator: random generator of the inputs
        :return: ``[B, N, D]``
        """
        shape = (inputs.shape[-2], self.ensemble.in_dim)
        x_tilde = scale * torch.randn(shape, device=inputs.device, generator=generator)
        return self.ensemble(x_tilde)[0]


def minibatch_loss(
    ensemble: ProbabilisticEnsemble,
    x: Tensor,
    y: Tensor,
    w: Tensor,
    *,
    loss: Loss,
    generator: torch.Generator,
) -> tuple[Tensor, dict[str, Tensor]]:
    """Total loss (summed over members) of one mini-batch, and its per-member parts for logging.

    :param ensemble: the ensemble being trained.
    :param x: normalized inputs, ``[N, in]`` (shared by all members) or ``[B, N, in]`` (each member its rows).
    :param y: targets in the ensemble's (standardized) output units, ``[N, D]`` or ``[B, N, D]``.
    :param w: per-member row weights ``[B, N]`` (bootstrap multiplicities).
    :param loss: the loss object (:func:`build_loss`).
    :param generator: random generator of the UDUC target samples and the FDIV inputs.
    :return: ``(total, stats)``: the scalar to minimize and ``[B]`` tensors ``loss``, ``nll``, ``regularizer``.
    """
    terms = loss.terms(NetworkLossModel(ensemble), x, y, generator)
    reg = terms.regularizer
    if reg is None:
        reg_value = torch.zeros(ensemble.ensemble_size, device=x.device)
    elif reg.dim() == 2:  # per row: weighted like the rows
        reg_value = (w * reg).mean(dim=1)
    else:
        reg_value = reg
    member_loss = (w * terms.per_row).mean(dim=1) + terms.member_term + ensemble.logvar_bound_penalty()
    stats = {"loss": member_loss.detach(), "nll": (w * terms.nll).mean(dim=1), "regularizer": reg_value}
    return member_loss.sum(), stats
