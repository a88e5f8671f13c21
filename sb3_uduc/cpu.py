"""Training on a CPU: one torch thread per process during ``learn()``, and a warning before a days-long run.

Threads. SAC at SB3's usual size (2x256 MLPs, batch 256) runs many small matrix products; torch's default
of one intra-op thread per core makes each of them wait for the other threads, and on a busy machine (or when
two training processes share the cores) that is several times slower than a single thread (BENCHMARKS.md
"Threads").
The model-based learners (:class:`~sb3_uduc.SACWithModel`, ``TD3WithModel``, ...) and
:class:`~sb3_uduc.FastSAC` therefore take ``n_threads="auto"``: on a CPU
device ``learn()`` runs with ONE torch thread and restores the caller's setting afterwards
(:func:`torch_threads`); an int asks for that many threads, ``None`` leaves torch's setting alone. To use
several cores, run several single-threaded processes (the sweep does).

Duration. The paper's entries (2x1024 networks, 20 SAC updates per env step, 2e5 steps) are GPU-sized: on a
laptop CPU they take days. Before the first env step, :func:`slow_run_warning` times a few forward/backward
passes of the actual actor and critics at the actual batch size (a copy, so training is not touched), turns
that into an estimate of the SAC updates' time for the requested run, and warns once when it exceeds
:data:`SLOW_RUN_WARNING_S`, naming the CPU-sized zoo entry (``zoo_variant="cpu"``) when there is one.
"""

from __future__ import annotations

import contextlib
import copy
import time
import warnings
from collections.abc import Iterator
from typing import Any

import torch as th

__all__ = [
    "SLOW_RUN_WARNING_S",
    "estimate_update_seconds",
    "resolve_threads",
    "slow_run_warning",
    "torch_threads",
]

#: A CPU run whose SAC updates are estimated to take longer than this (seconds) gets a warning. Three hours:
#: the quick estimate can read a few times too high on a busy machine, while a GPU-sized entry on a CPU is
#: estimated at hundreds of hours, so the threshold separates the two (measurements: BENCHMARKS.md, "The
#: slow-run estimate of learn()").
SLOW_RUN_WARNING_S = 3 * 3600.0

#: Ratio of one SAC update to one forward+backward of the actor plus one of the critics at the same batch size
#: (the update also runs the target critics, the actor on the next observations and the critics again for the
#: actor loss, and three optimizer steps), for the fast update (:func:`sb3_uduc.fast_sac.fast_sac_train`) and
#: for SB3's ``SAC.train()``; rounded from the ratios in BENCHMARKS.md, "The slow-run estimate of learn()".
#: The estimate is a rough guide, not a promise.
UPDATE_COST_FACTOR = {"fast": 3.0, "sb3": 4.5}


def resolve_threads(n_threads: int | str | None, device: th.device | str) -> int | None:
    """The torch thread count ``learn()`` should use (``None``: leave torch's setting).

    :param n_threads: ``"auto"`` (1 on a CPU device, ``None`` otherwise), an int >= 1, or ``None``
    :param device: the algorithm's device
    :return: threads to set, or ``None``
    :raises ValueError: for anything else
    """
    if n_threads is None:
        return None
    if isinstance(n_threads, str):
        if n_threads != "auto":
            raise ValueError(f"n_threads must be 'auto', None or an int >= 1, got {n_threads!r}")
        return 1 if th.device(device).type == "cpu" else None
    if isinstance(n_threads, bool) or not isinstance(n_threads, int) or n_threads < 1:
        raise ValueError(f"n_threads must be 'auto', None or an int >= 1, got {n_threads!r}")
    return int(n_threads)


@contextlib.contextmanager
def torch_threads(n: int | None) -> Iterator[None]:
    """Run the block with ``n`` torch intra-op threads, then restore the previous number.

    :param n: threads (``None``: do nothing)
    """
    if n is None or n == th.get_num_threads():
        yield
        return
    before = th.get_num_threads()
    th.set_num_threads(int(n))
    try:
        yield
    finally:
        th.set_num_threads(before)


def copy_for_timing(module: th.nn.Module) -> th.nn.Module:
    """A deep copy of a policy network that leaves out what its last training step left in the autograd graph.

    SB3's stochastic actors keep their last ``Normal`` and squashed Gaussian actions in ``action_dist``; after
    a gradient step (e.g. CrossQ's delayed actor update, the last thing its ``train()`` does) these tensors
    belong to the autograd graph, and ``copy.deepcopy`` refuses non-leaf tensors. They are rebuilt at every
    forward pass, so the copy gets an ``action_dist`` without them and detached copies of any other non-leaf
    tensor attribute; the original is not touched.

    :param module: the actor or the critic
    :return: the copy
    """
    memo: dict[int, Any] = {}
    for sub in module.modules():
        for value in vars(sub).values():
            if isinstance(value, th.Tensor) and not value.is_leaf:
                memo[id(value)] = value.detach().clone()
        dist = getattr(sub, "action_dist", None)
        if dist is not None and id(dist) not in memo:
            clean = copy.copy(dist)
            for name, value in vars(dist).items():
                if isinstance(value, th.distributions.Distribution) or (
                    isinstance(value, th.Tensor) and not value.is_leaf
                ):
                    setattr(clean, name, None)
            memo[id(dist)] = clean
    return copy.deepcopy(module, memo)


def estimate_update_seconds(
    policy: Any, batch_size: int, fast: bool = True, repeats: int = 20, budget_s: float = 0.25
) -> float:
    """Rough wall time of one gradient step of ``policy`` at ``batch_size`` on the current device.

    Times up to ``repeats`` forward+backward passes (at least 3, and no more once ``budget_s`` has passed) of
    a deep copy of the actor and of the critics on random inputs, takes the fastest (the least disturbed by
    other processes), after one warm-up, and scales it by :data:`UPDATE_COST_FACTOR` (measured for SAC; for
    TD3, TQC and CrossQ, whose updates have a similar structure, it is a rougher guide).

    :param policy: an SB3 / sb3-contrib actor-critic policy (``actor``, ``critic``, ``observation_space``,
        ``action_space``): SAC's, TD3's, TQC's or CrossQ's
    :param batch_size: SAC batch size
    :param fast: the update is :func:`~sb3_uduc.fast_sac.fast_sac_train` (else SB3's ``SAC.train()``)
    :param repeats: most timed repetitions
    :param budget_s: stop repeating after this many seconds
    :return: seconds per gradient step
    """
    actor: Any = copy_for_timing(policy.actor)
    critic: Any = copy_for_timing(policy.critic)
    device = next(actor.parameters()).device
    obs_shape = tuple(policy.observation_space.shape)
    act_shape = tuple(policy.action_space.shape)
    obs = th.randn((int(batch_size), *obs_shape), device=device)
    act = th.rand((int(batch_size), *act_shape), device=device) * 2 - 1
    best = float("inf")
    start = time.perf_counter()
    for i in range(int(repeats) + 1):
        t0 = time.perf_counter()
        if hasattr(actor, "get_action_dist_params"):  # stochastic actors (SAC, TQC, CrossQ): no sampling
            mean, log_std, _ = actor.get_action_dist_params(obs)
            (mean.sum() + log_std.sum()).backward()
        else:  # TD3's deterministic actor
            actor(obs).sum().backward()
        values = critic(obs, act)  # a tuple of Q-values, or TQC's quantile tensor
        (
            values.sum() if isinstance(values, th.Tensor) else th.stack([q.sum() for q in values]).sum()
        ).backward()
        if i:
            best = min(best, time.perf_counter() - t0)
        if i >= 3 and time.perf_counter() - start > budget_s:
            break
    return best * UPDATE_COST_FACTOR["fast" if fast else "sb3"]


def _hours(seconds: float) -> str:
    return f"{seconds / 3600:.1f} h" if seconds >= 3600 else f"{seconds / 60:.0f} min"


def slow_run_warning(
    algo: Any, total_timesteps: int, cpu_entry: str | None = None, *, fast: bool | None = None
) -> str | None:
    """Warn once when the run's gradient updates alone are estimated to exceed :data:`SLOW_RUN_WARNING_S`.

    Only on a CPU device; the estimate is :func:`estimate_update_seconds` times the gradient steps the run
    will take (``gradient_steps`` per ``train_freq`` env steps after ``learning_starts``).

    :param algo: an SB3 off-policy algorithm (after ``_setup_model``)
    :param total_timesteps: env steps of this ``learn()`` call
    :param cpu_entry: the one-line call that gives a CPU-sized run (named in the warning), or ``None``
    :param fast: whether its updates are :func:`~sb3_uduc.fast_sac.fast_sac_train` (the caller knows:
        :func:`sb3_uduc.fast_sac.support.fast_update_applies`); ``None``: its ``fast_update`` flag
    :return: the warning text when one was issued, else ``None``
    """
    if th.device(algo.device).type != "cpu" or getattr(algo, "_slow_run_warned", False):
        return None
    train_freq = getattr(algo.train_freq, "frequency", 1)
    gradient_steps = int(algo.gradient_steps) if int(algo.gradient_steps) > 0 else int(train_freq)
    steps_left = max(0, int(total_timesteps) - max(0, int(algo.learning_starts) - int(algo.num_timesteps)))
    n_updates = steps_left / max(1, int(train_freq)) * gradient_steps
    if fast is None:
        fast = bool(getattr(algo, "fast_update", False))
    per_update = estimate_update_seconds(algo.policy, int(algo.batch_size), fast=fast)
    estimate = n_updates * per_update
    if estimate <= SLOW_RUN_WARNING_S:
        return None
    algo._slow_run_warned = True
    text = (
        f"{type(algo).__name__}: on this CPU, learn({int(total_timesteps)}) is estimated to take about "
        f"{_hours(estimate)} for its {getattr(algo, 'learner_label', '') or 'SAC'} updates alone ({int(n_updates)} gradient steps at "
        f"{per_update * 1e3:.0f} ms each, measured just now; {gradient_steps} per env step, batch "
        f"{int(algo.batch_size)})."
    )
    if cpu_entry:
        text += f" For a CPU-sized run: {cpu_entry}"
    warnings.warn(text, UserWarning, stacklevel=3)
    return text
