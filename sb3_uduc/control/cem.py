"""Cross-entropy-method MPC with a probabilistic ensemble (the paper's Appendix Algorithm 2, Table 6).

Every control step, for each environment in the batch: ``iterations`` rounds of sampling ``population``
action sequences of length ``horizon`` from a diagonal Gaussian, scoring each by the mean predicted return
over ``particles`` trajectories (trajectory sampling: every particle draws a *random ensemble member at every
step* and samples the next state from that member's Gaussian), and refitting the Gaussian to the top
``elite_ratio`` fraction; the executed action is the first step of the final mean (Algorithm 2 line 15).
Everything is one batched torch computation over ``envs x population x particles`` (no Python loop over
candidates or particles). A model may also offer a fused ``sequence_returns`` (the whole horizon in one call;
the cart-pole physics ensemble does: BENCHMARKS.md, "CEM-MPC rollout"); the planner then uses it (``fused``).

Choices where Algorithm 2 is silent (all constructor options):

* samples are clipped to the action bounds (the actuator limit) before scoring and refitting;
* between control steps the mean is warm-started by shifting it one step (last step set to the middle of
  the action range) and the std is reset to ``init_std`` (otherwise the elite variance of the previous step
  would collapse the search);
* with a ``termination_fn`` a particle's rewards after it first leaves the valid region count 0 (the
  environment terminates there), so the cart-pole score is the number of predicted upright steps;
* scores are compared through the mean return (sorting by ``exp(-return)`` as in Algorithm 2 is the same
  order).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Protocol

import numpy as np
import torch

__all__ = ["CEMPlanner", "EnsembleDynamics"]


class EnsembleDynamics(Protocol):
    """What the planner needs from a model (the ``ProbabilisticEnsemble.predict`` contract of docs/ARCHITECTURE.md)."""

    @property
    def ensemble_size(self) -> int:
        """Number of members."""
        ...

    def predict(
        self,
        obs: torch.Tensor,
        actions: torch.Tensor,
        member_idx: torch.Tensor | None = None,
        use_target: bool = False,
        deterministic: bool = False,
        generator: torch.Generator | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Next observations ``[N, obs_dim]`` and rewards ``[N]`` for a random (or given) member per row."""
        ...


class CEMPlanner:
    """CEM model-predictive controller over an ensemble model, usable as an SB3-style policy.

    ``predict(obs)`` accepts one observation ``[obs_dim]`` or a batch ``[n_envs, obs_dim]`` (a VecEnv), so
    :func:`stable_baselines3.common.evaluation.evaluate_policy` can run it; every env in the batch keeps its
    own warm-started plan.

    :param model: ensemble with ``predict(obs, actions, member_idx=None, use_target=..., deterministic=...,
        generator=...) -> (next_obs, reward)`` (a random member per row when ``member_idx`` is None)
    :param action_dim: action dimension
    :param horizon: planning horizon H (Table 6: 15)
    :param iterations: CEM iterations per control step (Table 6: 5)
    :param population: candidate action sequences per iteration N (Table 6: 500)
    :param elite_ratio: fraction of the population kept as elites (Table 6: 0.1)
    :param particles: trajectories per candidate (Table 6: 20)
    :param action_low: lower action bound (scalar or ``[action_dim]``)
    :param action_high: upper action bound
    :param init_std: std of the sampling distribution at the start of each control step (Algorithm 2: I)
    :param termination_fn: ``next_obs -> bool tensor``; rewards after a particle terminates count 0
    :param use_target: plan with the model's target parameters (the paper rolls out ``f(s'|s,a; theta_bar)``)
    :param deterministic_model: use the members' means instead of sampling their Gaussians
    :param warm_start: shift the previous mean as the next step's initial mean (else restart from the middle)
    :param seed: seed of the planner's own torch generator (sampling of actions, members and noise)
    :param fused: score the sequences with the model's fused ``sequence_returns(obs, actions, use_target,
        deterministic, generator, terminate)`` when it has one (the cart-pole physics ensemble does) and
        ``termination_fn`` is ``None`` or the model's own ``termination_fn``; else (or with ``False``) step
        ``predict`` once per horizon step. Both sample the same distribution; the draws come in another
        order, so a seed gives other (equally valid) plans on the two paths.
    """

    def __init__(
        self,
        model: EnsembleDynamics,
        action_dim: int = 1,
        horizon: int = 15,
        iterations: int = 5,
        population: int = 500,
        elite_ratio: float = 0.1,
        particles: int = 20,
        action_low: float | np.ndarray = -1.0,
        action_high: float | np.ndarray = 1.0,
        init_std: float = 1.0,
        termination_fn: Callable[[torch.Tensor], torch.Tensor] | None = None,
        use_target: bool = True,
        deterministic_model: bool = False,
        warm_start: bool = True,
        seed: int | None = None,
        fused: bool = True,
    ) -> None:
        for name, value in (
            ("action_dim", action_dim),
            ("horizon", horizon),
            ("iterations", iterations),
            ("population", population),
            ("particles", particles),
        ):
            if int(value) != value or value < 1:
                raise ValueError(f"{name} must be a positive integer, got {value!r}")
        if not 0.0 < elite_ratio <= 1.0:
            raise ValueError(f"elite_ratio must be in (0, 1], got {elite_ratio!r}")
        if not init_std > 0:
            raise ValueError(f"init_std must be > 0, got {init_std!r}")
        self.model = model
        self.action_dim = int(action_dim)
        self.horizon = int(horizon)
        self.iterations = int(iterations)
        self.population = int(population)
        self.particles = int(particles)
        self.elite_ratio = float(elite_ratio)
        self.n_elites = max(1, round(self.elite_ratio * self.population))
        self.low = torch.tensor(np.broadcast_to(action_low, (self.action_dim,)), dtype=torch.float32)
        self.high = torch.tensor(np.broadcast_to(action_high, (self.action_dim,)), dtype=torch.float32)
        if not torch.all(self.high > self.low):
            raise ValueError(f"action_high must exceed action_low, got {action_low!r} and {action_high!r}")
        self.init_std = float(init_std)
        self.termination_fn = termination_fn
        self.use_target = bool(use_target)
        self.deterministic_model = bool(deterministic_model)
        self.warm_start = bool(warm_start)
        self.generator = torch.Generator()
        if seed is None:
            self.generator.seed()  # non-deterministic, without touching torch's global RNG
        else:
            self.generator.manual_seed(int(seed))
        self._plans: torch.Tensor | None = None  # [n_envs, H, A] warm-start means
        # The model's fused rollout, where it computes exactly what the step loop would: same termination.
        self._fused = bool(fused) and callable(getattr(model, "sequence_returns", None))
        if self._fused and termination_fn is not None:
            self._fused = termination_fn is getattr(model, "termination_fn", None)

    def reset(self, env_indices: np.ndarray | None = None) -> None:
        """Forget the warm-start plans (all, or those of ``env_indices``).

        :param env_indices: indices of the envs whose episode starts; ``None`` resets all
        """
        if env_indices is None or self._plans is None:
            self._plans = None
        else:
            self._plans[torch.as_tensor(env_indices, dtype=torch.long)] = (self.low + self.high) / 2

    def _initial_means(self, n_envs: int) -> torch.Tensor:
        if self._plans is None or self._plans.shape[0] != n_envs:
            self._plans = ((self.low + self.high) / 2).expand(n_envs, self.horizon, self.action_dim).clone()
        return self._plans

    @torch.no_grad()
    def evaluate_sequences(self, obs: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """Mean predicted return of action sequences, over ``particles`` trajectory-sampled rollouts.

        :param obs: ``[E, obs_dim]`` start observations
        :param actions: ``[E, N, H, A]`` action sequences
        :return: ``[E, N]`` mean return over particles
        """
        n_envs, n_cand, horizon, act_dim = actions.shape
        p = self.particles
        state = obs[:, None, None, :].expand(n_envs, n_cand, p, obs.shape[-1]).reshape(-1, obs.shape[-1])
        acts = actions[:, :, None].expand(n_envs, n_cand, p, horizon, act_dim).reshape(-1, horizon, act_dim)
        if self._fused:
            returns, _ = self.model.sequence_returns(  # type: ignore[attr-defined]
                state,
                acts,
                use_target=self.use_target,
                deterministic=self.deterministic_model,
                generator=self.generator,
                terminate=self.termination_fn is not None,
            )
            return returns.view(n_envs, n_cand, p).mean(dim=-1)
        returns = torch.zeros(state.shape[0])
        alive = torch.ones(state.shape[0], dtype=torch.bool)
        for t in range(horizon):  # the horizon is sequential; everything else is batched
            state, reward = self.model.predict(
                state,
                acts[:, t],
                member_idx=None,
                use_target=self.use_target,
                deterministic=self.deterministic_model,
                generator=self.generator,
            )
            if self.termination_fn is not None:
                returns += reward * alive
                alive &= ~self.termination_fn(state)
            else:
                returns += reward
        return returns.view(n_envs, n_cand, p).mean(dim=-1)

    @torch.no_grad()
    def plan(self, obs: np.ndarray | torch.Tensor, env_indices: np.ndarray | None = None) -> np.ndarray:
        """Run CEM from each observation and return the first action of each optimised mean.

        :param obs: ``[obs_dim]`` or ``[E, obs_dim]`` current observations
        :param env_indices: which warm-start slots (of ``n_envs`` kept plans) these rows use; default ``0..E-1``
        :return: ``[E, action_dim]`` (or ``[action_dim]`` for a single observation) float32 actions
        """
        obs_t = torch.as_tensor(np.asarray(obs), dtype=torch.float32)
        single = obs_t.ndim == 1
        obs_t = obs_t.reshape(1, -1) if single else obs_t
        n = obs_t.shape[0]
        if env_indices is None:
            plans = self._initial_means(n)
            idx = torch.arange(n)
        else:
            idx = torch.as_tensor(env_indices, dtype=torch.long)
            if self._plans is None or self._plans.shape[0] <= int(idx.max()):
                self._initial_means(int(idx.max()) + 1)
            assert self._plans is not None
            plans = self._plans
        mean = plans[idx].clone()
        std = torch.full_like(mean, self.init_std)
        low, high = self.low, self.high
        for _ in range(self.iterations):
            noise = torch.randn((n, self.population, self.horizon, self.action_dim), generator=self.generator)
            samples = torch.maximum(torch.minimum(mean[:, None] + std[:, None] * noise, high), low)
            scores = self.evaluate_sequences(obs_t, samples)
            elite_idx = scores.topk(self.n_elites, dim=1).indices
            elites = torch.gather(
                samples, 1, elite_idx[:, :, None, None].expand(-1, -1, self.horizon, self.action_dim)
            )
            mean = elites.mean(dim=1)
            std = elites.std(dim=1, unbiased=False)
        action = mean[:, 0].clone()
        if self.warm_start:
            shifted = torch.cat([mean[:, 1:], ((low + high) / 2).expand(n, 1, self.action_dim)], dim=1)
            plans[idx] = shifted
        out = action.numpy().astype(np.float32)
        return out[0] if single else out

    def predict(
        self,
        observation: np.ndarray | dict[str, np.ndarray],
        state: tuple[np.ndarray, ...] | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, tuple[np.ndarray, ...] | None]:
        """SB3 ``PolicyPredictor`` interface (``evaluate_policy`` runs it).

        :param observation: ``[obs_dim]`` or ``[n_envs, obs_dim]``
        :param state: unused (no recurrent state; the warm-start plans live in the planner)
        :param episode_start: ``[n_envs]`` bools; those envs' warm-start plans are reset first
        :param deterministic: unused (CEM returns the optimised mean; its sampling is seeded by ``seed``)
        :return: ``(actions, None)``
        """
        if isinstance(observation, dict):
            raise TypeError("CEMPlanner needs flat array observations, got a dict observation")
        obs = np.asarray(observation, dtype=np.float32)
        if episode_start is not None and self._plans is not None:
            starts = np.flatnonzero(np.asarray(episode_start, dtype=bool).reshape(-1))
            if starts.size and self._plans.shape[0] == (1 if obs.ndim == 1 else obs.shape[0]):
                self.reset(starts)
        return self.plan(obs), None

    def __repr__(self) -> str:
        cfg: dict[str, Any] = {
            "horizon": self.horizon,
            "iterations": self.iterations,
            "population": self.population,
            "elite_ratio": self.elite_ratio,
            "particles": self.particles,
        }
        return "CEMPlanner(" + ", ".join(f"{k}={v}" for k, v in cfg.items()) + ")"
