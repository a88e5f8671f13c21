"""SB3's Linear/ReLU MLPs (optionally with LayerNorm) as layer lists, with forward and backward passes
written out by hand.

The fast SAC update (:mod:`sb3_uduc.fast_sac.update`) runs the actor's and the critics' networks through
:func:`mlp_forward` and :func:`mlp_backward`, which repeat the operations autograd performs for ``F.linear``,
``layer_norm`` (``aten.native_layer_norm`` and its backward) and ``relu``, in the same order.
"""

from __future__ import annotations

from typing import NamedTuple

import torch as th
from torch import nn
from torch.nn import functional as F

__all__ = ["Layer", "NormCache", "mlp_backward", "mlp_forward", "mlp_layers", "relu_mlp_layers"]


class Layer(NamedTuple):
    """One ``nn.Linear`` of an MLP, the ``nn.LayerNorm`` that may follow it, and whether a ReLU follows.

    :param weight: the layer's weight
    :param bias: its bias
    :param relu: whether an ``nn.ReLU`` follows it (after the LayerNorm, if any)
    :param norm: the LayerNorm's ``(weight, bias, eps)``, or None
    """

    weight: th.Tensor
    bias: th.Tensor
    relu: bool
    norm: tuple[th.Tensor, th.Tensor, float] | None = None


#: Per layer of a forward pass with LayerNorm: ``(pre-norm input, mean, rstd)`` for the backward, or None.
NormCache = list[tuple[th.Tensor, th.Tensor, th.Tensor] | None]


def relu_mlp_layers(net: nn.Module) -> list[Layer] | None:
    """The layers of an ``nn.Sequential`` of ``nn.Linear`` (with bias), each optionally followed by an
    ``nn.LayerNorm`` (affine, with bias, over the last dimension) and then optionally by ``nn.ReLU``.

    :param net: the network (SB3's ``create_mlp`` output wrapped in ``nn.Sequential``, or one ``nn.Linear``)
    :return: its layers, or None if it has any other structure
    """
    if type(net) is nn.Linear:
        modules: list[nn.Module] = [net]
    elif type(net) is nn.Sequential:
        modules = list(net)
    else:
        return None
    layers: list[Layer] = []
    i = 0
    while i < len(modules):
        linear = modules[i]
        if type(linear) is not nn.Linear or linear.bias is None:
            return None
        i += 1
        norm = None
        ln = modules[i] if i < len(modules) else None
        if isinstance(ln, nn.LayerNorm) and type(ln) is nn.LayerNorm:
            if ln.weight is None or ln.bias is None or tuple(ln.normalized_shape) != (linear.out_features,):
                return None
            norm = (ln.weight, ln.bias, float(ln.eps))
            i += 1
        relu = i < len(modules) and type(modules[i]) is nn.ReLU
        i += 1 if relu else 0
        layers.append(Layer(linear.weight, linear.bias, relu, norm))
    return layers


def mlp_layers(net: nn.Module) -> list[Layer]:
    """:func:`relu_mlp_layers` for a network already checked by :func:`supports_fast_update`.

    :param net: the network
    :return: its layers
    """
    layers = relu_mlp_layers(net)
    if layers is None:
        raise ValueError(f"not a Linear/ReLU MLP: {net}")
    return layers


def mlp_forward(x: th.Tensor, layers: list[Layer], norms: NormCache | None = None) -> list[th.Tensor]:
    """Forward pass of a Linear(/LayerNorm)/ReLU MLP, keeping the activations for :func:`mlp_backward`.

    :param x: input batch
    :param layers: the MLP's layers
    :param norms: where the LayerNorm intermediates go (one entry per layer), for :func:`mlp_backward`
    :return: ``[x, out_1, ..., out_L]``, each layer's output after its ReLU (if any)
    """
    acts = [x]
    for layer in layers:
        x = F.linear(x, layer.weight, layer.bias)
        if layer.norm is not None:
            weight, bias, eps = layer.norm
            y = x
            x, mean, rstd = th.native_layer_norm(y, [y.shape[-1]], weight, bias, eps)
            if norms is not None:
                norms.append((y, mean, rstd))
        elif norms is not None:
            norms.append(None)
        if layer.relu:
            x = x.relu_()
        acts.append(x)
    return acts


def mlp_backward(
    grad: th.Tensor,
    acts: list[th.Tensor],
    layers: list[Layer],
    weight_grads: bool,
    input_grad: bool,
    norms: NormCache | None = None,
) -> th.Tensor | None:
    """Backward pass of a Linear(/LayerNorm)/ReLU MLP, with the operations autograd uses for ``F.linear``,
    ``native_layer_norm`` and ``relu``.

    :param grad: gradient w.r.t. the MLP's output (``acts[-1]``)
    :param acts: the activations returned by :func:`mlp_forward` (or row slices of them)
    :param layers: the MLP's layers
    :param weight_grads: whether to store the weight and bias gradients in the parameters' ``.grad``
        (replacing what was there, like ``zero_grad(set_to_none=True)`` followed by ``backward()``)
    :param input_grad: whether to compute the gradient w.r.t. the input
    :param norms: the LayerNorm intermediates :func:`mlp_forward` stored (needed when a layer has one)
    :return: the gradient w.r.t. the input, or None if ``input_grad`` is False
    """
    for i in range(len(layers) - 1, -1, -1):
        layer = layers[i]
        if layer.relu:
            grad = th.ops.aten.threshold_backward(grad, acts[i + 1], 0)
        if layer.norm is not None:
            assert norms is not None and norms[i] is not None, (
                "mlp_backward needs the forward's LayerNorm cache"
            )
            y, mean, rstd = norms[i]  # type: ignore[misc]
            weight, bias, _ = layer.norm
            grad, grad_w, grad_b = th.ops.aten.native_layer_norm_backward(
                grad, y, [y.shape[-1]], mean, rstd, weight, bias, [True, weight_grads, weight_grads]
            )
            if weight_grads:
                weight.grad, bias.grad = grad_w, grad_b
        if weight_grads:
            layer.weight.grad = grad.t().mm(acts[i])
            layer.bias.grad = grad.sum(0)
        if i > 0 or input_grad:
            grad = grad.mm(layer.weight)
    return grad if input_grad else None
