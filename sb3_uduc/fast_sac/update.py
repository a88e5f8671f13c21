"""The fast SAC update: SB3's ``SAC.train()`` step sequence with hand-written gradients (see :mod:`sb3_uduc.fast_sac`)."""

from __future__ import annotations

import math

import numpy as np
import torch as th
from stable_baselines3 import SAC
from stable_baselines3.common.utils import polyak_update
from stable_baselines3.sac.policies import LOG_STD_MAX, LOG_STD_MIN
from torch.nn import functional as F

from sb3_uduc.fast_sac.adam import FusedAdamStep, use_fused_adam
from sb3_uduc.fast_sac.networks import Layer, NormCache, mlp_backward, mlp_forward, mlp_layers
from sb3_uduc.fast_sac.support import supports_fast_update

__all__ = ["fast_sac_train", "unchecked_fast_sac_train"]

#: ``log(sqrt(2 * pi))``, the constant of the Gaussian log-density (as ``torch.distributions.Normal`` uses it).
_LOG_SQRT_2PI = math.log(math.sqrt(2 * math.pi))


def fast_sac_train(algo: SAC, gradient_steps: int, batch_size: int) -> None:
    """SB3's ``SAC.train(gradient_steps, batch_size)``, computed with hand-written gradients (see :mod:`sb3_uduc.fast_sac`).

    :param algo: the SAC model (must pass :func:`supports_fast_update`)
    :param gradient_steps: number of gradient steps
    :param batch_size: minibatch size of each step
    :raises ValueError: if the configuration is not supported
    """
    ok, reason = supports_fast_update(algo)
    if not ok:
        raise ValueError(f"fast_sac_train does not support this model: {reason}")
    unchecked_fast_sac_train(algo, gradient_steps, batch_size)


def unchecked_fast_sac_train(algo: SAC, gradient_steps: int, batch_size: int) -> None:
    """The body of :func:`fast_sac_train`, without the support check (for callers that made it, e.g. through
    :func:`~sb3_uduc.fast_sac.support.use_fast_update`).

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
    actor_step, critic_step = FusedAdamStep(actor.optimizer), FusedAdamStep(critic.optimizer)
    ent_coef_step = FusedAdamStep(algo.ent_coef_optimizer) if algo.ent_coef_optimizer is not None else None

    latent = mlp_layers(actor.latent_pi)
    (mu_layer,) = mlp_layers(actor.mu)
    (log_std_layer,) = mlp_layers(actor.log_std)  # type: ignore[arg-type]  # a Parameter only with gSDE
    q_nets = [mlp_layers(q) for q in critic.q_networks]
    q_target_nets = [mlp_layers(q) for q in critic_target.q_networks]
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
    actor_update_interval = int(getattr(algo, "actor_update_interval", 1))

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
            if (algo._n_updates + gradient_step) % actor_update_interval != 0:
                # Critic-only step (Table 4's actor update frequency): the actor only for the TD target
                critic_losses.append(
                    _critic_only_step(
                        algo,
                        data,
                        discounts,
                        actor,
                        latent,
                        mu_layer,
                        log_std_layer,
                        squash_eps,
                        q_nets,
                        q_target_nets,
                        critic_step,
                    )
                )
                ent_coefs.append(th.exp(log_ent_coef) if auto_ent_coef else algo.ent_coef_tensor)  # type: ignore[arg-type]
                if gradient_step % algo.target_update_interval == 0:
                    th._foreach_mul_(target_params, 1 - algo.tau)
                    th._foreach_add_(target_params, critic_params, alpha=algo.tau)
                    polyak_update(algo.batch_norm_stats, algo.batch_norm_stats_target, 1.0)
                continue

            # Actor on observations (rows :n) and next observations (rows n:) at once
            features = actor.extract_features(
                th.cat([data.observations, data.next_observations]), actor.features_extractor
            )
            obs_features, next_features = features[:n], features[n:]
            latent_norms: NormCache = []
            latent_acts = mlp_forward(features, latent, latent_norms)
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
            next_q_values = mlp_forward(target_input, q_target_nets[0])[-1]
            for q_net in q_target_nets[1:]:
                next_q_values = th.minimum(next_q_values, mlp_forward(target_input, q_net)[-1])
            next_q_values = next_q_values - ent_coef * next_log_prob
            target_q_values = data.rewards + (1 - data.dones) * discounts * next_q_values

            # Critic loss 0.5 * sum of MSEs, gradients and step
            critic_input = th.cat([obs_features, data.actions], dim=1)
            critic_losses.append(_critic_update(critic_input, target_q_values, q_nets, critic_step))

            # Actor loss with the updated critic
            actions_pi = actions[:n]
            pi_input = th.cat([obs_features, actions_pi], dim=1)
            pi_norms: list[NormCache] = [[] for _ in q_nets]
            pi_acts = [mlp_forward(pi_input, q_net, c) for q_net, c in zip(q_nets, pi_norms, strict=True)]
            q_values_pi = th.cat([acts[-1] for acts in pi_acts], dim=1)
            min_qf_pi, min_index = th.min(q_values_pi, dim=1, keepdim=True)
            actor_losses.append((ent_coef * log_prob - min_qf_pi).mean())

            # Backward of mean(ent_coef * log_prob - min_qf_pi), as autograd computes it
            grad_mean = 1.0 / n
            grad_q = th.zeros_like(q_values_pi).scatter_(1, min_index, -grad_mean)
            grad_input: th.Tensor | None = None
            for i in range(len(q_nets) - 1, -1, -1):  # autograd accumulates the last critic's first
                g = mlp_backward(
                    grad_q[:, i : i + 1],
                    pi_acts[i],
                    q_nets[i],
                    weight_grads=False,
                    input_grad=True,
                    norms=pi_norms[i],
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
                latent_norms=latent_norms,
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
    if actor_losses:  # none in a call of critic-only steps (actor_update_interval)
        algo.logger.record("train/actor_loss", np.mean(_to_floats(actor_losses)))
    algo.logger.record("train/critic_loss", np.mean(_to_floats(critic_losses)))
    if len(ent_coef_losses) > 0:
        algo.logger.record("train/ent_coef_loss", np.mean(_to_floats(ent_coef_losses)))


def _squashed_sample(
    latent_pi: th.Tensor, mu_layer: Layer, log_std_layer: Layer, squash_eps: float
) -> tuple[th.Tensor, th.Tensor]:
    """Actions sampled from SB3's squashed Gaussian and their log-probabilities (no gradient kept).

    The generator advances as in a full step, which draws the noise of the batch's observations first: a
    critic-only step's TD target is the one a full step would compute.

    :param latent_pi: the actor's latent features
    :param mu_layer: the mean layer
    :param log_std_layer: the log-std layer
    :param squash_eps: the distribution's epsilon of the tanh correction
    :return: ``(actions, log_prob [N, 1])``
    """
    mean_actions = F.linear(latent_pi, mu_layer.weight, mu_layer.bias)
    log_std = F.linear(latent_pi, log_std_layer.weight, log_std_layer.bias).clamp(LOG_STD_MIN, LOG_STD_MAX)
    std = log_std.exp()
    th.empty_like(mean_actions).normal_()  # the observations' noise of a full step, unused
    noise = th.empty_like(mean_actions).normal_()
    gaussian_actions = mean_actions + noise * std
    actions = th.tanh(gaussian_actions)
    log_density = -((gaussian_actions - mean_actions) ** 2) / (2 * std**2) - std.log() - _LOG_SQRT_2PI
    log_prob = log_density.sum(dim=1) - th.log(1 - actions**2 + squash_eps).sum(dim=1)
    return actions, log_prob.reshape(-1, 1)


def _critic_only_step(
    algo: SAC,
    data: object,
    discounts: th.Tensor | float,
    actor: object,
    latent: list[Layer],
    mu_layer: Layer,
    log_std_layer: Layer,
    squash_eps: float,
    q_nets: list[list[Layer]],
    q_target_nets: list[list[Layer]],
    critic_step: FusedAdamStep,
) -> th.Tensor:
    """One critic update without the actor and temperature updates (``actor_update_interval > 1``).

    :param algo: the SAC model
    :param data: the sampled ``ReplayBufferSamples``
    :param discounts: per-row discounts or ``gamma``
    :param actor: the actor (for its features extractor)
    :param latent: the actor's latent layers
    :param mu_layer: the mean layer
    :param log_std_layer: the log-std layer
    :param squash_eps: the tanh correction's epsilon
    :param q_nets: the critics' layers
    :param q_target_nets: the target critics' layers
    :param critic_step: the critic's Adam step
    :return: the critic loss
    """
    obs, next_obs = data.observations, data.next_observations  # type: ignore[attr-defined]
    next_features = actor.extract_features(next_obs, actor.features_extractor)  # type: ignore[attr-defined]
    next_actions, next_log_prob = _squashed_sample(
        mlp_forward(next_features, latent)[-1], mu_layer, log_std_layer, squash_eps
    )
    log_ent_coef = algo.log_ent_coef
    ent_coef = th.exp(log_ent_coef) if log_ent_coef is not None else algo.ent_coef_tensor
    target_input = th.cat([next_features, next_actions], dim=1)
    next_q_values = mlp_forward(target_input, q_target_nets[0])[-1]
    for q_net in q_target_nets[1:]:
        next_q_values = th.minimum(next_q_values, mlp_forward(target_input, q_net)[-1])
    next_q_values = next_q_values - ent_coef * next_log_prob
    target_q_values = data.rewards + (1 - data.dones) * discounts * next_q_values  # type: ignore[attr-defined]
    obs_features = actor.extract_features(obs, actor.features_extractor)  # type: ignore[attr-defined]
    critic_input = th.cat([obs_features, data.actions], dim=1)  # type: ignore[attr-defined]
    return _critic_update(critic_input, target_q_values, q_nets, critic_step)


def _critic_update(
    critic_input: th.Tensor, target_q_values: th.Tensor, q_nets: list[list[Layer]], critic_step: FusedAdamStep
) -> th.Tensor:
    """Critic loss ``0.5 * sum of MSEs``, its gradients (by hand, as autograd orders them) and the Adam step.

    :param critic_input: ``[features, actions]`` of the batch
    :param target_q_values: the TD targets
    :param q_nets: the critics' layers
    :param critic_step: the critic's Adam step
    :return: the critic loss
    """
    mse_norm = 2.0 / target_q_values.numel()
    critic_loss: th.Tensor | None = None
    for q_net in q_nets:
        norms: NormCache = []
        acts = mlp_forward(critic_input, q_net, norms)
        current_q = acts[-1]
        mse = F.mse_loss(current_q, target_q_values)
        critic_loss = mse if critic_loss is None else critic_loss + mse
        # mse_loss backward: norm * (input - target) * grad_output, grad_output = 0.5
        mlp_backward(
            (current_q - target_q_values).mul_(mse_norm).mul_(0.5),
            acts,
            q_net,
            weight_grads=True,
            input_grad=False,
            norms=norms,
        )
    assert critic_loss is not None
    critic_step.step()
    return 0.5 * critic_loss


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
    latent: list[Layer],
    mu_layer: Layer,
    log_std_layer: Layer,
    n: int,
    tensors: tuple[th.Tensor, ...],
    latent_norms: NormCache | None = None,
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
    :param tensors: forward intermediates for all ``2n`` rows, see the call in :func:`unchecked_fast_sac_train`
    :param latent_norms: the LayerNorm intermediates of ``latent_pi``'s forward (all ``2n`` rows)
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
        norms = [None if c is None else (c[0][:n], c[1][:n], c[2][:n]) for c in latent_norms or []]
        mlp_backward(
            grad_latent,
            [a[:n] for a in latent_acts],
            latent,
            weight_grads=True,
            input_grad=False,
            norms=norms or None,
        )
