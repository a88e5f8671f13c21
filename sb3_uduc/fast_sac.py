"""A faster, numerically equivalent ``SAC.train()``: hand-written gradients for SB3's ReLU MLPs.

:func:`fast_sac_train` is a drop-in replacement for :meth:`stable_baselines3.SAC.train` and
:class:`FastSAC` is SB3's :class:`~stable_baselines3.SAC` whose ``train()`` uses it. The policy, its actor and
critic modules, their parameters and optimizers are SB3's own, so ``predict()``, ``save()``/``load()``, callbacks
and the logger work unchanged; only the update is computed differently.

Why it is faster. At SAC's usual size (2x256 MLPs, batch 256) on one CPU thread, SB3's update spends more than
half its time outside the matrix products: autograd bookkeeping, the ``torch.distributions`` objects, the
for-loop Adam, the parameter-by-parameter Polyak update, and the critic weight gradients that the actor loss's
``backward()`` computes and the next critic ``zero_grad()`` throws away (18 matrix products of size
``batch x 256 x 256`` per step where 16 are needed). Here each step runs under ``torch.inference_mode()``
(buffer sampling and optimizer steps excepted) and the gradients are written out by hand for the Linear/ReLU
layers, so that

* the critic weight gradients of the actor loss are never computed (only the gradient w.r.t. the action);
* the actor runs once on ``observations`` and ``next_observations`` stacked (one batch of ``2 * batch_size``);
* ReLU backward is the kernel autograd itself uses (``threshold_backward``), with no masks or type casts;
* Adam runs its fused kernel: the ``torch.optim.Adam`` objects of the actor, the critic and the entropy
  coefficient are switched in place to ``fused=True`` (same objects, same state and learning rates; see
  :func:`use_fused_adam`), which ``save()``/``load()`` keep, and stepped by calling that kernel on their own
  state, without ``Optimizer.step()``'s Python overhead (bit for bit the same; hooks or anything unusual make it
  call ``step()``, see :class:`_FusedAdamStep`);
* the Polyak update is two ``torch._foreach_*`` calls with SB3's formula ``target * (1 - tau) + tau * param``;
* losses and the entropy coefficient are kept as tensors and converted once per ``train()`` call.

Why it is still SB3's SAC. The step sequence is SB3's: entropy-coefficient loss and step (with the
coefficient taken before that step), the TD target under ``no_grad`` with ``critic_target`` and
``replay_data.discounts`` (or ``gamma``), the critic loss ``0.5 * sum(MSE)`` and step, the actor loss with the
*updated* critic and step, and the Polyak update (and batch-norm statistics copy) every
``target_update_interval`` gradient steps. The forward values are computed with SB3's formulas, op for op
(the squashed Gaussian's ``log_prob`` as ``torch.distributions.Normal`` and
:class:`~stable_baselines3.common.distributions.SquashedDiagGaussianDistribution` compute it), and the backward
pass repeats the operations autograd performs for that graph, in the same order, including the analytically
cancelling terms of the Gaussian log-density. The Gaussian noise is drawn as ``rsample()`` draws it, first for
``observations`` and then for ``next_observations``, so that with the same global torch seed the noise is the
same. What remains is floating-point rounding: from identical weights the gradients of a step come out bit for
bit equal to SB3's, but the fused Adam kernel rounds differently from the for-loop one in the last bit, so the
parameters drift apart at the 1e-8 level (about 5e-8 after 100 updates; ``tests/test_fast_sac.py`` checks 1e-5
after 10). One visible difference: SB3 leaves the last step's gradients in the parameters' ``.grad`` (the
critic's polluted by the actor loss); here ``.grad`` is None after ``train()``.

Speed (``benchmarks/sac_update.py``, median of per-round ratios, 2x256, batch 256, obs 24, act 6, one thread
on the shared 2-vCPU development VM, load average 1.5-1.9): 1.53x (quartiles 1.49-1.65); the 16 matrix
products are then about 60 % of a step, so the ratio shrinks when a neighbouring process competes for the core
and grows for smaller networks (over 2x at 2x16).

Supported: :class:`~stable_baselines3.sac.policies.SACPolicy` (``MlpPolicy``) with SB3's ``Actor`` and
``ContinuousCritic``, a parameter-free :class:`~stable_baselines3.common.torch_layers.FlattenExtractor`
(``share_features_extractor`` either way), Linear/ReLU networks of any depth and width, any ``n_critics``,
``use_sde=False``, automatic or fixed ``ent_coef``, and replay buffers whose
``sample(batch_size, env=algo._vec_normalize_env)`` returns ``ReplayBufferSamples``. :func:`supports_fast_update`
says why anything else (gSDE, CNN or other extractors with parameters, other activations) is not supported;
:class:`FastSAC` then falls back to SB3's ``train()``.
"""

from __future__ import annotations

import inspect
import math
import warnings
from typing import Any, NamedTuple, TypeVar

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3 import SAC
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.distributions import SquashedDiagGaussianDistribution
from stable_baselines3.common.noise import ActionNoise
from stable_baselines3.common.policies import ContinuousCritic
from stable_baselines3.common.torch_layers import FlattenExtractor
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback, Schedule
from stable_baselines3.common.utils import polyak_update, update_learning_rate
from stable_baselines3.sac.policies import LOG_STD_MAX, LOG_STD_MIN, Actor, SACPolicy
from torch import nn
from torch.nn import functional as F

from sb3_uduc.cpu import resolve_threads, torch_threads
from sb3_uduc.guards import RealTransitionCheck

__all__ = ["FastSAC", "fast_sac_train", "supports_fast_update", "use_fast_update", "use_fused_adam"]

SelfFastSAC = TypeVar("SelfFastSAC", bound="FastSAC")

#: ``log(sqrt(2 * pi))``, the constant of the Gaussian log-density (as ``torch.distributions.Normal`` uses it).
_LOG_SQRT_2PI = math.log(math.sqrt(2 * math.pi))

try:
    from torch.utils._foreach_utils import _get_fused_kernels_supported_devices

    _FUSED_DEVICES = frozenset(_get_fused_kernels_supported_devices())
except ImportError:  # pragma: no cover - older/newer torch
    _FUSED_DEVICES = frozenset({"cpu", "cuda"})


class _Layer(NamedTuple):
    """One ``nn.Linear`` of an MLP, and whether a ReLU follows it."""

    weight: th.Tensor
    bias: th.Tensor
    relu: bool


def _relu_mlp_layers(net: nn.Module) -> list[_Layer] | None:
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
    layers: list[_Layer] = []
    i = 0
    while i < len(modules):
        linear = modules[i]
        if type(linear) is not nn.Linear or linear.bias is None:
            return None
        relu = i + 1 < len(modules) and type(modules[i + 1]) is nn.ReLU
        layers.append(_Layer(linear.weight, linear.bias, relu))
        i += 2 if relu else 1
    return layers


def _layers(net: nn.Module) -> list[_Layer]:
    """:func:`_relu_mlp_layers` for a network already checked by :func:`supports_fast_update`.

    :param net: the network
    :return: its layers
    """
    layers = _relu_mlp_layers(net)
    if layers is None:
        raise ValueError(f"not a Linear/ReLU MLP: {net}")
    return layers


def _forward(x: th.Tensor, layers: list[_Layer]) -> list[th.Tensor]:
    """Forward pass of a Linear/ReLU MLP, keeping the activations for :func:`_backward`.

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


def _backward(
    grad: th.Tensor, acts: list[th.Tensor], layers: list[_Layer], weight_grads: bool, input_grad: bool
) -> th.Tensor | None:
    """Backward pass of a Linear/ReLU MLP, with the operations autograd uses for ``F.linear`` and ``relu``.

    :param grad: gradient w.r.t. the MLP's output (``acts[-1]``)
    :param acts: the activations returned by :func:`_forward` (or row slices of them)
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


def use_fused_adam(optimizer: th.optim.Optimizer) -> bool:
    """Switch a ``torch.optim.Adam`` to its fused kernel, in place (same object, state and param groups).

    Only the ``fused``/``foreach`` flags of its param groups (and defaults) change, so the learning-rate
    schedule, ``state_dict()`` and ``load_state_dict()`` keep working; a saved state dict carries
    ``fused=True`` along. Idempotent. Optimizers of other types (including Adam subclasses), differentiable
    ones and parameters on devices or of dtypes without a fused kernel are left as they are.

    :param optimizer: the optimizer
    :return: whether the optimizer now uses the fused kernel
    """
    if type(optimizer) is not th.optim.Adam:
        return False
    groups = optimizer.param_groups
    if all(group.get("fused") for group in groups):
        return True
    for group in groups:
        if group.get("differentiable"):
            return False
        for param in group["params"]:
            if param.device.type not in _FUSED_DEVICES or not param.is_floating_point():
                return False
    for group in groups:
        group["fused"] = True
        group["foreach"] = False
    optimizer.defaults["fused"] = True
    optimizer.defaults["foreach"] = False
    return True


def supports_fast_update(algo: SAC) -> tuple[bool, str]:
    """Whether :func:`fast_sac_train` can train this SAC, and if not, why.

    :param algo: the SAC model
    :return: ``(True, "")`` or ``(False, reason)``
    """
    policy = algo.policy
    if not isinstance(policy, SACPolicy):
        return False, f"policy {type(policy).__name__} is not a SACPolicy"
    if algo.use_sde or policy.actor.use_sde:
        return False, "gSDE (use_sde=True) is not supported"
    if not isinstance(algo.action_space, spaces.Box):
        return False, f"action space {type(algo.action_space).__name__} is not a Box"
    if isinstance(algo.observation_space, spaces.Dict):
        return False, "Dict observation spaces are not supported"
    actor, critic, critic_target = policy.actor, policy.critic, policy.critic_target
    if type(actor) is not Actor:
        return False, f"actor {type(actor).__name__} is not SB3's Actor"
    for name, net in (("critic", critic), ("critic_target", critic_target)):
        if type(net) is not ContinuousCritic:
            return False, f"{name} {type(net).__name__} is not SB3's ContinuousCritic"
    if type(actor.action_dist) is not SquashedDiagGaussianDistribution:
        return False, f"action distribution {type(actor.action_dist).__name__} is not SquashedDiagGaussian"
    for name, net in (("actor", actor), ("critic", critic), ("critic_target", critic_target)):
        extractor = net.features_extractor
        if type(extractor) is not FlattenExtractor or any(True for _ in extractor.parameters()):
            return (
                False,
                f"{name} features extractor {type(extractor).__name__} is not a parameter-free FlattenExtractor",
            )
    if critic.normalize_images != actor.normalize_images:
        return False, "actor and critic preprocess observations differently (normalize_images)"
    nets: list[tuple[str, nn.Module]] = [
        ("actor.latent_pi", actor.latent_pi),
        ("actor.mu", actor.mu),
        ("actor.log_std", actor.log_std),
    ]
    nets += [(f"critic.qf{i}", q) for i, q in enumerate(critic.q_networks)]
    nets += [(f"critic_target.qf{i}", q) for i, q in enumerate(critic_target.q_networks)]
    for name, net in nets:
        if _relu_mlp_layers(net) is None:
            return False, f"{name} is not a Linear/ReLU MLP"
    for name, head in (("actor.mu", actor.mu), ("actor.log_std", actor.log_std)):
        if type(head) is not nn.Linear:
            return False, f"{name} is not an nn.Linear"
    shapes = [p.shape for p in critic.parameters()]
    if len(critic.q_networks) == 0 or shapes != [p.shape for p in critic_target.parameters()]:
        return False, "critic and critic_target differ in architecture"
    if any(p.dtype != th.float32 for p in policy.parameters()):
        return False, "only float32 parameters are supported"
    return True, ""


def fast_sac_train(algo: SAC, gradient_steps: int, batch_size: int) -> None:
    """SB3's ``SAC.train(gradient_steps, batch_size)``, computed with hand-written gradients (see module doc).

    :param algo: the SAC model (must pass :func:`supports_fast_update`)
    :param gradient_steps: number of gradient steps
    :param batch_size: minibatch size of each step
    :raises ValueError: if the configuration is not supported
    """
    ok, reason = supports_fast_update(algo)
    if not ok:
        raise ValueError(f"fast_sac_train does not support this model: {reason}")
    _train(algo, gradient_steps, batch_size)


def _train(algo: SAC, gradient_steps: int, batch_size: int) -> None:
    """The body of :func:`fast_sac_train`, without the support check.

    :param algo: the SAC model
    :param gradient_steps: number of gradient steps
    :param batch_size: minibatch size of each step
    """
    policy, actor, critic, critic_target = algo.policy, algo.actor, algo.critic, algo.critic_target
    policy.set_training_mode(True)
    optimizers = [actor.optimizer, critic.optimizer]
    if algo.ent_coef_optimizer is not None:
        optimizers += [algo.ent_coef_optimizer]
    for optimizer in optimizers:
        use_fused_adam(optimizer)
    algo._update_learning_rate(optimizers)
    actor_step, critic_step = _FusedAdamStep(actor.optimizer), _FusedAdamStep(critic.optimizer)
    ent_coef_step = _FusedAdamStep(algo.ent_coef_optimizer) if algo.ent_coef_optimizer is not None else None

    latent = _layers(actor.latent_pi)
    (mu_layer,) = _layers(actor.mu)
    (log_std_layer,) = _layers(actor.log_std)  # type: ignore[arg-type]  # a Parameter only with gSDE
    q_nets = [_layers(q) for q in critic.q_networks]
    q_target_nets = [_layers(q) for q in critic_target.q_networks]
    critic_params: list[th.Tensor] = list(critic.parameters())
    target_params: list[th.Tensor] = list(critic_target.parameters())
    squash_eps = actor.action_dist.epsilon
    log_ent_coef = algo.log_ent_coef
    ent_coef_optimizer = algo.ent_coef_optimizer
    auto_ent_coef = ent_coef_optimizer is not None and log_ent_coef is not None
    target_entropy = algo.target_entropy
    assert not auto_ent_coef or isinstance(target_entropy, float)
    replay_buffer = algo.replay_buffer
    assert replay_buffer is not None

    ent_coefs: list[th.Tensor] = []
    ent_coef_losses: list[th.Tensor] = []
    actor_losses: list[th.Tensor] = []
    critic_losses: list[th.Tensor] = []

    # inference_mode: like no_grad, without autograd's version and view tracking for the new tensors
    with th.inference_mode():
        for gradient_step in range(gradient_steps):
            with th.inference_mode(False):  # the buffer's own code runs as in SB3
                data = replay_buffer.sample(batch_size, env=algo._vec_normalize_env)
            discounts = data.discounts if data.discounts is not None else algo.gamma
            n = data.observations.shape[0]

            # Actor on observations (rows :n) and next observations (rows n:) at once
            features = actor.extract_features(
                th.cat([data.observations, data.next_observations]), actor.features_extractor
            )
            obs_features, next_features = features[:n], features[n:]
            latent_acts = _forward(features, latent)
            latent_pi = latent_acts[-1]
            mean_actions = F.linear(latent_pi, mu_layer.weight, mu_layer.bias)
            log_std_raw = F.linear(latent_pi, log_std_layer.weight, log_std_layer.bias)
            log_std = log_std_raw.clamp(LOG_STD_MIN, LOG_STD_MAX)
            # SB3: action_std = ones_like(mean) * log_std.exp(); x * 1 == x
            std = log_std.exp()
            # rsample(): the noise for observations first, then for next observations
            noise = th.empty_like(mean_actions)
            noise[:n].normal_()
            noise[n:].normal_()
            gaussian_actions = mean_actions + noise * std
            actions = th.tanh(gaussian_actions)
            # Normal.log_prob, summed over the action dimensions, and the tanh correction
            var = std**2
            two_var = 2 * var
            diff = gaussian_actions - mean_actions
            neg_sq = -(diff**2)
            log_scale = std.log()
            log_density = neg_sq / two_var - log_scale - _LOG_SQRT_2PI
            one_minus_a2 = 1 - actions**2
            squash_arg = one_minus_a2 + squash_eps
            log_prob_all = log_density.sum(dim=1) - th.log(squash_arg).sum(dim=1)
            log_prob_all = log_prob_all.reshape(-1, 1)
            log_prob, next_log_prob = log_prob_all[:n], log_prob_all[n:]

            # Entropy coefficient: loss and step, with the coefficient from before the step
            if auto_ent_coef:
                assert log_ent_coef is not None and ent_coef_optimizer is not None
                ent_coef = th.exp(log_ent_coef)
                ent_target = log_prob + target_entropy  # type: ignore[operator]
                ent_coef_losses.append(-(log_ent_coef * ent_target).mean())
                log_ent_coef.grad = (ent_target * -(1.0 / n)).sum(dim=0)
                assert ent_coef_step is not None
                ent_coef_step.step()
            else:
                ent_coef = algo.ent_coef_tensor
            ent_coefs.append(ent_coef)

            # TD target with the target critics
            next_actions = actions[n:]
            target_input = th.cat([next_features, next_actions], dim=1)
            next_q_values = _forward(target_input, q_target_nets[0])[-1]
            for q_net in q_target_nets[1:]:
                next_q_values = th.minimum(next_q_values, _forward(target_input, q_net)[-1])
            next_q_values = next_q_values - ent_coef * next_log_prob
            target_q_values = data.rewards + (1 - data.dones) * discounts * next_q_values

            # Critic loss 0.5 * sum of MSEs, gradients and step
            critic_input = th.cat([obs_features, data.actions], dim=1)
            mse_norm = 2.0 / target_q_values.numel()
            critic_loss: th.Tensor | None = None
            for q_net in q_nets:
                acts = _forward(critic_input, q_net)
                current_q = acts[-1]
                mse = F.mse_loss(current_q, target_q_values)
                critic_loss = mse if critic_loss is None else critic_loss + mse
                # mse_loss backward: norm * (input - target) * grad_output, grad_output = 0.5
                _backward(
                    (current_q - target_q_values).mul_(mse_norm).mul_(0.5),
                    acts,
                    q_net,
                    weight_grads=True,
                    input_grad=False,
                )
            assert critic_loss is not None
            critic_losses.append(0.5 * critic_loss)
            critic_step.step()

            # Actor loss with the updated critic
            actions_pi = actions[:n]
            pi_input = th.cat([obs_features, actions_pi], dim=1)
            pi_acts = [_forward(pi_input, q_net) for q_net in q_nets]
            q_values_pi = th.cat([acts[-1] for acts in pi_acts], dim=1)
            min_qf_pi, min_index = th.min(q_values_pi, dim=1, keepdim=True)
            actor_losses.append((ent_coef * log_prob - min_qf_pi).mean())

            # Backward of mean(ent_coef * log_prob - min_qf_pi), as autograd computes it
            grad_mean = 1.0 / n
            grad_q = th.zeros_like(q_values_pi).scatter_(1, min_index, -grad_mean)
            grad_input: th.Tensor | None = None
            for i in range(len(q_nets) - 1, -1, -1):  # autograd accumulates the last critic's first
                g = _backward(
                    grad_q[:, i : i + 1], pi_acts[i], q_nets[i], weight_grads=False, input_grad=True
                )
                assert g is not None
                grad_input = g if grad_input is None else grad_input + g
            assert grad_input is not None
            grad_actions = grad_input[:, obs_features.shape[1] :]
            grad_log_prob = (ent_coef * grad_mean).expand(n, 1)
            _actor_backward(
                grad_log_prob,
                grad_actions,
                latent_acts,
                latent,
                mu_layer,
                log_std_layer,
                n,
                tensors=(
                    log_std_raw,
                    std,
                    noise,
                    actions,
                    two_var,
                    diff,
                    neg_sq,
                    squash_arg,
                ),
            )
            actor_step.step()

            # Target networks
            if gradient_step % algo.target_update_interval == 0:
                th._foreach_mul_(target_params, 1 - algo.tau)
                th._foreach_add_(target_params, critic_params, alpha=algo.tau)
                polyak_update(algo.batch_norm_stats, algo.batch_norm_stats_target, 1.0)

    # The gradients are inference tensors: drop them (as zero_grad(set_to_none=True) would), so that a later
    # autograd backward() never accumulates into them
    for optimizer in optimizers:
        for group in optimizer.param_groups:
            for param in group["params"]:
                param.grad = None

    algo._n_updates += gradient_steps
    algo.logger.record("train/n_updates", algo._n_updates, exclude="tensorboard")
    algo.logger.record("train/ent_coef", np.mean(_to_floats(ent_coefs)))
    algo.logger.record("train/actor_loss", np.mean(_to_floats(actor_losses)))
    algo.logger.record("train/critic_loss", np.mean(_to_floats(critic_losses)))
    if len(ent_coef_losses) > 0:
        algo.logger.record("train/ent_coef_loss", np.mean(_to_floats(ent_coef_losses)))


class _FusedAdamStep:
    """``optimizer.step()``, for a fused ``torch.optim.Adam`` without the Python overhead of ``Optimizer.step()``.

    Once the optimizer's state exists (after its first ordinary step), a step does what ``Adam.step()`` does for
    fused param groups on one device and dtype: ``state["step"] += 1`` and one ``torch._fused_adam_`` call
    (``_fused_adamw_`` with ``decoupled_weight_decay``) on the optimizer's own state tensors, with the group's
    current hyper-parameters, so the result is bit for bit that of ``optimizer.step()``. Whatever this does not
    cover (another optimizer type, unfused, capturable or differentiable groups, step hooks, a wrapped ``step``,
    gradient scaling, several devices or dtypes, a tensor learning rate, a missing gradient) goes through
    ``optimizer.step()``. Steps always run outside inference mode, so that the state consists of normal tensors.
    At 2x256 this saves about 7 % of a SAC update.

    :param optimizer: the optimizer (the lists are taken once: make a new instance per ``train()`` call)
    """

    def __init__(self, optimizer: th.optim.Optimizer) -> None:
        self.optimizer = optimizer
        self.direct = _direct_fused_adam_possible(optimizer)
        self.groups: list[tuple[dict[str, Any], list[th.Tensor], list[list[th.Tensor]]]] | None = None

    def _state_lists(self) -> list[tuple[dict[str, Any], list[th.Tensor], list[list[th.Tensor]]]] | None:
        """The tensors of a direct step, or None where it is not possible (yet).

        :return: per param group, the group, its parameters and the lists of their ``exp_avg``, ``exp_avg_sq``,
            ``max_exp_avg_sq`` (empty without amsgrad) and ``step`` state tensors
        """
        groups = []
        for group in self.optimizer.param_groups:
            params = list(group["params"])
            keys = ["exp_avg", "exp_avg_sq", "max_exp_avg_sq", "step"]
            if not group["amsgrad"]:
                keys.remove("max_exp_avg_sq")
            states = [self.optimizer.state.get(p) for p in params]
            if any(state is None or any(k not in state for k in keys) for state in states):
                return None  # state not created yet: the first step goes through optimizer.step()
            tensors = [[state[k] for state in states] for k in keys]  # type: ignore[index]
            if not group["amsgrad"]:
                tensors.insert(2, [])
            if (
                not params
                or isinstance(group["lr"], th.Tensor)
                or len({(t.device, t.dtype) for t in params}) > 1
            ):
                return None
            groups.append((group, params, tensors))
        return groups

    def step(self) -> None:
        """One optimizer step with the gradients in the parameters' ``.grad``."""
        with th.inference_mode(False):
            if self.direct and self.groups is None:
                self.groups = self._state_lists()
            if self.groups is None or not self._direct_step(self.groups):
                self.optimizer.step()

    @staticmethod
    def _direct_step(groups: list[tuple[dict[str, Any], list[th.Tensor], list[list[th.Tensor]]]]) -> bool:
        """Step all groups with the fused kernel, unless a gradient is missing (then nothing changes).

        :param groups: from :meth:`_state_lists`
        :return: whether the step was done
        """
        grads_per_group = [[p.grad for p in params] for _, params, _ in groups]
        if any(g is None for grads in grads_per_group for g in grads):
            return False
        for (group, params, (exp_avgs, exp_avg_sqs, max_exp_avg_sqs, steps)), grads in zip(
            groups, grads_per_group, strict=True
        ):
            th._foreach_add_(steps, 1)
            kernel = th._fused_adamw_ if group.get("decoupled_weight_decay") else th._fused_adam_
            beta1, beta2 = group["betas"]
            kernel(
                params,
                grads,  # type: ignore[arg-type]
                exp_avgs,
                exp_avg_sqs,
                max_exp_avg_sqs,
                steps,
                amsgrad=group["amsgrad"],
                lr=group["lr"],
                beta1=float(beta1),
                beta2=float(beta2),
                weight_decay=group["weight_decay"],
                eps=group["eps"],
                maximize=group["maximize"],
                grad_scale=None,
                found_inf=None,
            )
        return True


def _direct_fused_adam_possible(optimizer: th.optim.Optimizer) -> bool:
    """Whether :class:`_FusedAdamStep` may bypass ``optimizer.step()`` (see there).

    :param optimizer: the optimizer
    :return: True if it is a plain fused Adam without hooks, wrappers or gradient scaling
    """
    from torch.optim import optimizer as optimizer_module

    if type(optimizer) is not th.optim.Adam or "step" in optimizer.__dict__:
        return False
    if not hasattr(th, "_fused_adam_") or not hasattr(th, "_fused_adamw_"):
        return False
    hooks = (
        getattr(optimizer, "_optimizer_step_pre_hooks", None),
        getattr(optimizer, "_optimizer_step_post_hooks", None),
        getattr(optimizer_module, "_global_optimizer_pre_hooks", None),
        getattr(optimizer_module, "_global_optimizer_post_hooks", None),
    )
    if any(h is None or len(h) > 0 for h in hooks):
        return False
    if (
        getattr(optimizer, "grad_scale", None) is not None
        or getattr(optimizer, "found_inf", None) is not None
    ):
        return False
    return all(
        group.get("fused") and not group.get("capturable") and not group.get("differentiable")
        for group in optimizer.param_groups
    )


def _to_floats(values: list[th.Tensor]) -> list[float]:
    """The Python floats SB3's ``.item()`` calls would give, with one device synchronisation.

    :param values: one-element tensors
    :return: their values
    """
    if not values:
        return []
    return th.stack([v.reshape(()) for v in values]).tolist()


def _actor_backward(
    grad_log_prob: th.Tensor,
    grad_actions: th.Tensor,
    latent_acts: list[th.Tensor],
    latent: list[_Layer],
    mu_layer: _Layer,
    log_std_layer: _Layer,
    n: int,
    tensors: tuple[th.Tensor, ...],
) -> None:
    """Gradients of the actor loss w.r.t. the actor's parameters, stored in their ``.grad``.

    Repeats autograd's backward pass through SB3's squashed Gaussian (``Normal.rsample``/``log_prob`` and the
    tanh correction), operation by operation and in autograd's accumulation order, on the first ``n`` rows.

    :param grad_log_prob: d loss / d log_prob, shape ``(n, 1)``
    :param grad_actions: d loss / d actions through the critics, shape ``(n, action_dim)``
    :param latent_acts: activations of ``latent_pi`` for all ``2n`` rows
    :param latent: the layers of ``latent_pi``
    :param mu_layer: the mean layer
    :param log_std_layer: the log-std layer
    :param n: number of rows that the loss depends on (the ``observations`` part)
    :param tensors: forward intermediates for all ``2n`` rows, see the call in :func:`_train`
    """
    log_std_raw, std, noise, actions, two_var, diff, neg_sq, squash_arg = (t[:n] for t in tensors)
    # log_prob = sum(log_density) - sum(log(squash_arg)); both sums expand the gradient
    grad_density = grad_log_prob.expand_as(std)
    grad_log_squash = (-grad_log_prob).expand_as(std)
    # log_density = neg_sq / two_var - log_scale - c
    grad_neg_sq = grad_density / two_var
    grad_two_var = -grad_density * ((neg_sq / two_var) / two_var)
    grad_log_scale = -grad_density
    grad_diff = (-grad_neg_sq) * (2.0 * diff)
    grad_var = grad_two_var * 2
    # tanh correction: log(1 - a**2 + eps)
    grad_a2 = -(grad_log_squash / squash_arg)
    grad_a = grad_actions + grad_a2 * (2.0 * actions)
    grad_gaussian = th.ops.aten.tanh_backward(grad_a, actions) + grad_diff
    # rsample: gaussian = mean + noise * std; diff = gaussian - mean
    grad_mean = grad_gaussian + (-grad_diff)
    # std: from log(), from std**2 and from rsample, in autograd's order
    grad_std = grad_log_scale / std + grad_var * (2.0 * std) + grad_gaussian * noise
    grad_log_std = grad_std * std
    grad_log_std = th.where((log_std_raw >= LOG_STD_MIN) & (log_std_raw <= LOG_STD_MAX), grad_log_std, 0.0)

    latent_pi = latent_acts[-1][:n]
    mu_layer.weight.grad = grad_mean.t().mm(latent_pi)
    mu_layer.bias.grad = grad_mean.sum(0)
    log_std_layer.weight.grad = grad_log_std.t().mm(latent_pi)
    log_std_layer.bias.grad = grad_log_std.sum(0)
    if latent:
        grad_latent = grad_mean.mm(mu_layer.weight) + grad_log_std.mm(log_std_layer.weight)
        _backward(grad_latent, [a[:n] for a in latent_acts], latent, weight_grads=True, input_grad=False)


def use_fast_update(algo: SAC) -> bool:
    """Whether ``algo.train()`` should run :func:`fast_sac_train`: its ``fast_update`` flag is on and
    :func:`supports_fast_update` agrees. The first refusal warns once (``RuntimeWarning``, naming the reason).

    :param algo: a SAC (``FastSAC``, ``SACWithModel``, ...) with a ``fast_update`` attribute
    :return: True to use the fast update, False for SB3's ``SAC.train()``
    """
    if not getattr(algo, "fast_update", False):
        return False
    ok, reason = supports_fast_update(algo)
    if not ok and not getattr(algo, "_fast_update_warned", False):
        warnings.warn(
            f"{type(algo).__name__}: falling back to SB3's SAC.train(): {reason}",
            RuntimeWarning,
            stacklevel=3,
        )
        algo._fast_update_warned = True  # type: ignore[attr-defined]
    return ok


class FastSAC(RealTransitionCheck, SAC):
    """SB3's SAC whose ``train()`` is :func:`fast_sac_train`: the same updates, faster on small MLPs.

    Unsupported configurations (see :func:`supports_fast_update`) fall back to SB3's ``SAC.train()``, with a
    one-time warning that names the reason. The parameters are SAC's (see :class:`stable_baselines3.SAC`), plus:

    :param fast_update: use :func:`fast_sac_train` (True) or always SB3's ``train()`` (False); saved with the
        model
    :param ent_coef_lr: learning rate of the entropy temperature (the paper's Table 4 "temperature learning
        rate"; :class:`~sb3_uduc.SACWithModel` has the same option); ``None``: SB3's behaviour
        (``learning_rate``)
    :param n_threads: torch intra-op threads during :meth:`learn`, restored afterwards: ``"auto"`` (1 on a CPU
        device, unchanged on a GPU), an int, or ``None`` (leave torch's setting); see :mod:`sb3_uduc.cpu`

    Real transitions are checked for NaN/inf before they enter the replay buffer
    (:class:`~sb3_uduc.guards.RealTransitionCheck`).
    """

    def __init__(
        self,
        policy: str | type[SACPolicy],
        env: GymEnv | str,
        learning_rate: float | Schedule = 3e-4,
        buffer_size: int = 1_000_000,
        learning_starts: int = 100,
        batch_size: int = 256,
        tau: float = 0.005,
        gamma: float = 0.99,
        train_freq: int | tuple[int, str] = 1,
        gradient_steps: int = 1,
        action_noise: ActionNoise | None = None,
        replay_buffer_class: type[ReplayBuffer] | None = None,
        replay_buffer_kwargs: dict[str, Any] | None = None,
        optimize_memory_usage: bool = False,
        n_steps: int = 1,
        ent_coef: str | float = "auto",
        target_update_interval: int = 1,
        target_entropy: str | float = "auto",
        use_sde: bool = False,
        sde_sample_freq: int = -1,
        use_sde_at_warmup: bool = False,
        stats_window_size: int = 100,
        tensorboard_log: str | None = None,
        policy_kwargs: dict[str, Any] | None = None,
        verbose: int = 0,
        seed: int | None = None,
        device: th.device | str = "auto",
        _init_setup_model: bool = True,
        fast_update: bool = True,
        ent_coef_lr: float | None = None,
        n_threads: int | str | None = "auto",
    ) -> None:
        from sb3_uduc.hyperparams import validate_hyperparams

        validate_hyperparams(locals(), "FastSAC keyword argument", convert=False)
        self.fast_update = fast_update
        self.ent_coef_lr = ent_coef_lr
        resolve_threads(n_threads, "cpu")  # validates
        self.n_threads = n_threads
        self._fast_update_warned = False
        super().__init__(
            policy,
            env,
            learning_rate=learning_rate,
            buffer_size=buffer_size,
            learning_starts=learning_starts,
            batch_size=batch_size,
            tau=tau,
            gamma=gamma,
            train_freq=train_freq,
            gradient_steps=gradient_steps,
            action_noise=action_noise,
            replay_buffer_class=replay_buffer_class,
            replay_buffer_kwargs=replay_buffer_kwargs,
            optimize_memory_usage=optimize_memory_usage,
            n_steps=n_steps,
            ent_coef=ent_coef,
            target_update_interval=target_update_interval,
            target_entropy=target_entropy,
            use_sde=use_sde,
            sde_sample_freq=sde_sample_freq,
            use_sde_at_warmup=use_sde_at_warmup,
            stats_window_size=stats_window_size,
            tensorboard_log=tensorboard_log,
            policy_kwargs=policy_kwargs,
            verbose=verbose,
            seed=seed,
            device=device,
            _init_setup_model=_init_setup_model,
        )

    def train(self, gradient_steps: int, batch_size: int = 64) -> None:
        """Sample the replay buffer and do ``gradient_steps`` SAC updates (:func:`fast_sac_train` if supported).

        :param gradient_steps: number of gradient steps
        :param batch_size: minibatch size of each step
        """
        if use_fast_update(self):
            _train(self, gradient_steps, batch_size)
        else:
            super().train(gradient_steps, batch_size)

    def learn(  # type: ignore[override]
        self: SelfFastSAC,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int = 4,
        tb_log_name: str = "SAC",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SelfFastSAC:
        """SB3's ``learn()``, with ``n_threads`` torch threads (default on a CPU: 1) and restored afterwards.

        :param total_timesteps: env steps
        :param callback: callback(s), SB3's meaning
        :param log_interval: log every ``log_interval`` episodes
        :param tb_log_name: tensorboard run name
        :param reset_num_timesteps: reset the step counter
        :param progress_bar: show a progress bar (tqdm + rich)
        :return: self
        """
        with torch_threads(resolve_threads(getattr(self, "n_threads", "auto"), self.device)):
            return super().learn(
                total_timesteps=total_timesteps,
                callback=callback,
                log_interval=log_interval,
                tb_log_name=tb_log_name,
                reset_num_timesteps=reset_num_timesteps,
                progress_bar=progress_bar,
            )

    @classmethod
    def valid_kwargs(cls) -> list[str]:
        """The constructor's keyword arguments (SAC's plus ``fast_update``, ``ent_coef_lr``, ``n_threads``).

        :return: names
        """
        skip = {"self", "policy", "env", "_init_setup_model"}
        return [p for p in inspect.signature(cls.__init__).parameters if p not in skip]

    def _setup_model(self) -> None:
        super()._setup_model()
        if self.ent_coef_lr is not None and self.ent_coef_optimizer is not None:
            update_learning_rate(self.ent_coef_optimizer, float(self.ent_coef_lr))

    def _update_learning_rate(self, optimizers: list[th.optim.Optimizer] | th.optim.Optimizer) -> None:
        super()._update_learning_rate(optimizers)
        ent_coef_lr = getattr(self, "ent_coef_lr", None)
        if ent_coef_lr is not None and self.ent_coef_optimizer is not None:
            update_learning_rate(self.ent_coef_optimizer, float(ent_coef_lr))

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "_fast_update_warned"]
