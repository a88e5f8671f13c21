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
  call ``step()``, see :class:`~sb3_uduc.fast_sac.adam.FusedAdamStep`);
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
parameters drift apart at the 1e-8 level (docs/learners.md, "Fast SAC update"; ``tests/test_fast_sac.py``
checks 1e-5 after 10 updates). One visible difference: SB3 leaves the last step's gradients in the
parameters' ``.grad`` (the critic's polluted by the actor loss); here ``.grad`` is None after ``train()``.

Speed: the gain is the overhead removed around the 16 matrix products, so it grows for smaller networks and
shrinks when another process competes for the core; ``benchmarks/sac_update.py`` measures it (numbers:
BENCHMARKS.md, "Fast SAC update").

Supported: :class:`~stable_baselines3.sac.policies.SACPolicy` (``MlpPolicy``) with SB3's ``Actor`` and
``ContinuousCritic`` (or their LayerNorm versions of :mod:`sb3_uduc.policies`), a parameter-free
:class:`~stable_baselines3.common.torch_layers.FlattenExtractor` (``share_features_extractor`` either way),
Linear(/LayerNorm)/ReLU networks of any depth and width, any ``n_critics``, ``actor_update_interval``,
``use_sde=False``, automatic or fixed ``ent_coef``, and replay buffers whose
``sample(batch_size, env=algo._vec_normalize_env)`` returns ``ReplayBufferSamples``. :func:`supports_fast_update`
says why anything else (gSDE, CNN or other extractors with parameters, other activations) is not supported;
:class:`FastSAC` then falls back to SB3's ``train()``.

Modules: :mod:`~sb3_uduc.fast_sac.networks` (SB3's Linear/ReLU MLPs as layer lists, forward and backward by
hand), :mod:`~sb3_uduc.fast_sac.adam` (the fused Adam switch and step), :mod:`~sb3_uduc.fast_sac.support`
(which models the fast update supports), :mod:`~sb3_uduc.fast_sac.update` (the update step,
:func:`fast_sac_train`) and :mod:`~sb3_uduc.fast_sac.fast_sac` (the algorithm, :class:`FastSAC`).
"""

from __future__ import annotations

from sb3_uduc.fast_sac.adam import use_fused_adam
from sb3_uduc.fast_sac.fast_sac import FastSAC
from sb3_uduc.fast_sac.support import supports_fast_update, use_fast_update
from sb3_uduc.fast_sac.update import fast_sac_train

__all__ = ["FastSAC", "fast_sac_train", "supports_fast_update", "use_fast_update", "use_fused_adam"]
