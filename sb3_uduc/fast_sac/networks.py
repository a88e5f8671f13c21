"""SB3's Linear/ReLU MLPs as layer lists, with forward and backward passes written out by hand.

The fast SAC update (:mod:`sb3_uduc.fast_sac.update`) runs the actor's and the critics' networks through
:func:`mlp_forward` and :func:`mlp_backward`, which repeat the operations autograd performs for ``F.linear``
and ``relu``, in the same order.
"""

from __future__ import annotations

from typing import NamedTuple

import torch as th
from torch import nn
from torch.nn import functional as F

__all__ = ["Layer", "mlp_backward", "mlp_forward", "mlp_layers", "relu_mlp_layers"]


class Layer(NamedTuple):
    """One ``nn.Linear`` of an MLP, and whether a ReLU follows it.

    :param weight: the layer's weight
    :param bias: its bias
    :param relu: whether an ``nn.ReLU`` follows it
    """

    weight: th.Tensor
    bias: th.Tensor
    relu: bool


def relu_mlp_layers(net: nn.Module) -> list[Layer] | None:
    """The layers of an ``nn.Sequential`` of ``nn.Linear`` (with bias), each optionally followed by ``nn.ReLU``.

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
        relu = i + 1 < len(modules) and type(modules[i + 1]) is nn.ReLU
        layers.append(Layer(linear.weight, linear.bias, relu))
        i += 2 if relu else 1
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


def mlp_forward(x: th.Tensor, layers: list[Layer]) -> list[th.Tensor]:
    """Forward pass of a Linear/ReLU MLP, keeping the activations for :func:`mlp_backward`.

    :param x: input batch
    :param layers: the MLP's layers
    :return: ``[x, out_1, ..., out_L]``, each layer's output after its ReLU (if any)
    """
    acts = [x]
    for layer in layers:
        x = F.linear(x, layer.weight, layer.bias)
        if layer.relu:
            x = x.relu_()
        acts.append(x)
    return acts


def mlp_backward(
    grad: th.Tensor, acts: list[th.Tensor], layers: list[Layer], weight_grads: bool, input_grad: bool
) -> th.Tensor | None:
    """Backward pass of a Linear/ReLU MLP, with the operations autograd uses for ``F.linear`` and ``relu``.

    :param grad: gradient w.r.t. the MLP's output (``acts[-1]``)
    :param acts: the activations returned by :func:`mlp_forward` (or row slices of them)
    :param layers: the MLP's layers
    :param weight_grads: whether to store the weight and bias gradients in the parameters' ``.grad``
        (replacing what was there, like ``zero_grad(set_to_none=True)`` followed by ``backward()``)
    :param input_grad: whether to compute the gradient w.r.t. the input
    :return: the gradient w.r.t. the input, or None if ``input_grad`` is False
    """
    for i in range(len(layers) - 1, -1, -1):
        layer = layers[i]
        if layer.relu:
            grad = th.ops.aten.threshold_backward(grad, acts[i + 1], 0)
        if weight_grads:
            layer.weight.grad = grad.t().mm(acts[i])
            layer.bias.grad = grad.sum(0)
        if i > 0 or input_grad:
            grad = grad.mm(layer.weight)
    return grad if input_grad else None
