"""The model env: :class:`ModelEnv`, a batched gymnasium env whose dynamics and reward come from a learned
ensemble (see :mod:`sb3_uduc.model_env`)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
from gymnasium import spaces
from gymnasium.vector.utils import batch_space

from sb3_uduc.model_env.bounds import PredictionBounds
from sb3_uduc.model_env.rollout_batch import RolloutBatch

__all__ = ["ModelEnv", "PolicyFn", "RewardFn", "TerminationFn"]

#: ``fn(next_obs [N, obs_dim]) -> bool [N]`` (numpy or torch in, numpy or torch out).
TerminationFn = Callable[[Any], Any]
#: ``fn(next_obs [N, obs_dim]) -> float [N]`` (replaces the predicted reward when given).
RewardFn = Callable[[Any], Any]
#: ``fn(obs tensor [N, obs_dim]) -> scaled action tensor [N, act_dim]`` in ``[-1, 1]``.
PolicyFn = Callable[[th.Tensor], th.Tensor]


class ModelEnv(gym.Env[np.ndarray, np.ndarray]):
    """Batched gymnasium env whose dynamics and reward come from a :class:`~sb3_uduc.dynamics.ProbabilisticEnsemble`.

    With ``num_rollouts=None`` it is a plain single-rollout env (observations ``[obs_dim]``, float reward,
    bool flags) that passes ``gymnasium.utils.env_checker.check_env``. With ``num_rollouts=N`` every call
    handles ``N`` rows: observations ``[N, obs_dim]``, rewards/flags ``[N]``; a row that has ended stays
    ended (frozen observation, reward 0, its flags stay set) until the next :meth:`reset`.

    ``reset`` takes the start states as ``options={"start_states": array}`` (``[N, obs_dim]``, or
    ``[obs_dim]`` for the single view); without them it samples rows of ``start_states`` given at
    construction (e.g. observations of the real replay buffer).

    A row whose prediction is NaN/inf ends with ``truncated=True``, keeps its last finite observation, gets
    reward 0 and is counted in :attr:`num_nonfinite` (and ``info["nonfinite"]``); a row whose prediction is
    outside ``bounds`` ends the same way and is counted in :attr:`num_out_of_range` (``info["out_of_range"]``).

    :param ensemble: the trained ensemble (``predict(obs, actions, member_idx, use_target, deterministic,
        generator) -> (next_obs, reward)``)
    :param observation_space: the real env's observation space (``Box``)
    :param action_space: the real env's action space (``Box``; actions are scaled from its bounds to ``[-1, 1]``)
    :param num_rollouts: ``None`` for the single-rollout view, else the batch size ``N``
    :param termination_fn: ``fn(next_obs) -> bool[N]`` (``None``: never terminates, e.g. walker/humanoid)
    :param reward_fn: ``fn(next_obs) -> float[N]`` replacing the predicted reward (``None``: use the model's)
    :param horizon: truncate after this many steps (``None``: never)
    :param start_states: pool of start states ``[K, obs_dim]`` for ``reset()`` without options
    :param use_target: predict with the target parameters (Algorithm 1 rolls out with ``theta_bar``)
    :param deterministic: use the predicted mean instead of sampling
    :param bounds: cut predictions outside these bounds (``None``: only non-finite ones); see
        :meth:`set_bounds`
    :param seed: seed of the torch generator (member choice and Gaussian noise) and of ``np_random``
    """

    metadata: dict[str, Any] = {"render_modes": []}

    def __init__(
        self,
        ensemble: th.nn.Module,
        observation_space: spaces.Box,
        action_space: spaces.Box,
        num_rollouts: int | None = None,
        termination_fn: TerminationFn | None = None,
        reward_fn: RewardFn | None = None,
        horizon: int | None = None,
        start_states: np.ndarray | None = None,
        use_target: bool = True,
        deterministic: bool = False,
        bounds: PredictionBounds | None = None,
        seed: int | None = None,
    ) -> None:
        super().__init__()
        if not isinstance(observation_space, spaces.Box) or len(observation_space.shape) != 1:
            raise ValueError(f"ModelEnv needs a flat Box observation space, got {observation_space}")
        if not isinstance(action_space, spaces.Box) or len(action_space.shape) != 1:
            raise ValueError(f"ModelEnv needs a flat Box action space, got {action_space}")
        if not (np.all(np.isfinite(action_space.low)) and np.all(np.isfinite(action_space.high))):
            raise ValueError("ModelEnv needs a bounded action space (actions are scaled to [-1, 1])")
        obs_dim, act_dim = int(observation_space.shape[0]), int(action_space.shape[0])
        for name, want in (("obs_dim", obs_dim), ("act_dim", act_dim)):
            have = getattr(ensemble, name, want)
            if have != want:
                raise ValueError(f"ensemble.{name}={have} does not match the spaces ({name}={want})")
        if num_rollouts is not None and int(num_rollouts) < 1:
            raise ValueError(f"num_rollouts must be None or >= 1, got {num_rollouts!r}")
        if horizon is not None and int(horizon) < 1:
            raise ValueError(f"horizon must be None or >= 1, got {horizon!r}")
        self.ensemble = ensemble
        self.single_observation_space = observation_space
        self.single_action_space = action_space
        self.num_rollouts = None if num_rollouts is None else int(num_rollouts)
        if self.num_rollouts is None:
            self.observation_space = observation_space
            self.action_space = action_space
        else:
            self.observation_space = batch_space(observation_space, self.num_rollouts)  # type: ignore[assignment]
            self.action_space = batch_space(action_space, self.num_rollouts)  # type: ignore[assignment]
        self.obs_dim, self.act_dim = obs_dim, act_dim
        self.termination_fn = termination_fn
        self.reward_fn = reward_fn
        self.horizon = None if horizon is None else int(horizon)
        self.use_target = bool(use_target)
        self.deterministic = bool(deterministic)
        self.start_states = None if start_states is None else self._check_states(start_states, batched=True)
        self._low = np.asarray(action_space.low, dtype=np.float32)
        self._high = np.asarray(action_space.high, dtype=np.float32)
        self.generator = th.Generator(device=self.device)
        if seed is not None:
            self.generator.manual_seed(int(seed))
            self._np_random, self._np_random_seed = gym.utils.seeding.np_random(int(seed))
        #: total rows cut because of non-finite predictions (since construction)
        self.num_nonfinite = 0
        #: total rows cut because their prediction was outside :attr:`bounds` (since construction)
        self.num_out_of_range = 0
        self.bounds: PredictionBounds | None = None
        self._bound_tensors: tuple[th.Tensor, th.Tensor, float, float] | None = None
        self.set_bounds(bounds)
        self._obs: np.ndarray | None = None
        self._done: np.ndarray | None = None
        self._term = np.zeros(0, dtype=bool)
        self._trunc = np.zeros(0, dtype=bool)
        self._t = 0

    # ------------------------------------------------------------------ helpers
    @property
    def device(self) -> th.device:
        """Device of the ensemble."""
        dev = getattr(self.ensemble, "device", None)
        if dev is None:
            dev = next(self.ensemble.parameters()).device
        return th.device(dev)

    def scale_action(self, action: np.ndarray) -> np.ndarray:
        """Env units -> ``[-1, 1]`` (SB3's convention; not clipped).

        :param action: ``[..., act_dim]`` actions within the action space's bounds
        :return: scaled actions (float32)
        """
        return (
            2.0 * (np.asarray(action, dtype=np.float32) - self._low) / (self._high - self._low) - 1.0
        ).astype(np.float32)

    def _check_states(self, states: Any, batched: bool) -> np.ndarray:
        arr = np.asarray(states, dtype=self.single_observation_space.dtype)
        if arr.ndim == 1 and not batched:
            arr = arr[None]
        if arr.ndim != 2 or arr.shape[1] != self.obs_dim:
            raise ValueError(f"start states must have shape [N, {self.obs_dim}], got {arr.shape}")
        if not np.all(np.isfinite(arr)):
            raise ValueError("start states must be finite")
        return arr

    def _terminated(self, next_obs: th.Tensor) -> th.Tensor:
        if self.termination_fn is None:
            return th.zeros(next_obs.shape[0], dtype=th.bool, device=next_obs.device)
        out = self.termination_fn(next_obs)
        return th.as_tensor(
            np.asarray(out) if not isinstance(out, th.Tensor) else out, device=next_obs.device
        ).bool()

    def set_bounds(self, bounds: PredictionBounds | None) -> None:
        """Cut predictions outside ``bounds`` from now on (``None``: cut only non-finite ones).

        :param bounds: the bounds, e.g. :meth:`PredictionBounds.from_data` of the real replay buffer
        """
        if bounds is None:
            self.bounds, self._bound_tensors = None, None
            return
        lo = np.asarray(bounds.obs_low, dtype=np.float32).reshape(-1)
        hi = np.asarray(bounds.obs_high, dtype=np.float32).reshape(-1)
        if lo.shape != (self.obs_dim,) or hi.shape != (self.obs_dim,):
            raise ValueError(
                f"bounds must have obs_dim={self.obs_dim} entries, got {lo.shape[0]} and {hi.shape[0]}"
            )
        if np.any(lo > hi) or bounds.reward_low > bounds.reward_high:
            raise ValueError("bounds need low <= high in every dimension")
        self.bounds = bounds
        self._bound_tensors = (
            th.as_tensor(lo, device=self.device),
            th.as_tensor(hi, device=self.device),
            float(bounds.reward_low),
            float(bounds.reward_high),
        )

    def _in_bounds(self, next_obs: th.Tensor, reward: th.Tensor) -> th.Tensor | None:
        if self._bound_tensors is None:
            return None
        lo, hi, r_lo, r_hi = self._bound_tensors
        inside = ((next_obs >= lo) & (next_obs <= hi)).all(dim=-1)
        return inside & (reward >= r_lo) & (reward <= r_hi)

    # ------------------------------------------------------------------ tensor API (the hot path)
    @th.no_grad()
    def step_tensors(
        self, obs: th.Tensor, actions: th.Tensor
    ) -> tuple[th.Tensor, th.Tensor, th.Tensor, th.Tensor]:
        """One model step for a batch of rows: a random member per row, one grouped forward pass.

        :param obs: ``[N, obs_dim]`` observations (on :attr:`device`)
        :param actions: ``[N, act_dim]`` SCALED actions in ``[-1, 1]``
        :return: ``(next_obs [N, obs_dim], reward [N], terminated [N] bool, keep [N] bool)``; rows with
            ``keep=False`` (a non-finite prediction, or one outside :attr:`bounds`) must be discarded (their
            ``terminated`` is False)
        """
        next_obs, reward, terminated, finite, inside = self._step(obs, actions)
        return next_obs, reward, terminated, finite if inside is None else finite & inside

    def _step(
        self, obs: th.Tensor, actions: th.Tensor
    ) -> tuple[th.Tensor, th.Tensor, th.Tensor, th.Tensor, th.Tensor | None]:
        """:meth:`step_tensors` with ``finite`` and ``inside`` (``None`` without bounds) apart."""
        next_obs, reward = self.ensemble.predict(  # type: ignore[operator]
            obs,
            actions,
            member_idx=None,
            use_target=self.use_target,
            deterministic=self.deterministic,
            generator=self.generator,
        )
        if self.reward_fn is not None:
            reward = th.as_tensor(
                self.reward_fn(next_obs), device=next_obs.device, dtype=next_obs.dtype
            ).reshape(-1)
        finite = th.isfinite(next_obs).all(dim=-1) & th.isfinite(reward)
        inside = self._in_bounds(next_obs, reward)
        keep = finite if inside is None else finite & inside
        terminated = self._terminated(next_obs) & keep
        return next_obs, reward, terminated, finite, inside

    @th.no_grad()
    def rollout(
        self, policy_fn: PolicyFn, start_states: np.ndarray | th.Tensor, horizon: int
    ) -> RolloutBatch:
        """Roll out ``policy_fn`` from every start state for up to ``horizon`` steps (vectorized over rows).

        Each step is one policy forward pass and one ensemble forward pass for all rows still alive. A row
        stops when the termination function fires (that transition is kept with ``done=1``) or when its
        prediction is non-finite or outside :attr:`bounds` (that transition is dropped and counted). Horizon
        ends are not terminal (``done=0``).

        :param policy_fn: ``fn(obs [N, obs_dim] tensor) -> scaled actions [N, act_dim] tensor``
        :param start_states: ``[N, obs_dim]`` start observations (e.g. sampled from the real replay buffer)
        :param horizon: maximum rollout length (>= 1)
        :return: the valid transitions, flattened over steps
        """
        if int(horizon) < 1:
            raise ValueError(f"horizon must be >= 1, got {horizon!r}")
        obs = th.as_tensor(start_states, dtype=th.float32, device=self.device)
        if obs.ndim != 2 or obs.shape[1] != self.obs_dim:
            raise ValueError(f"start states must have shape [N, {self.obs_dim}], got {tuple(obs.shape)}")
        num_starts = int(obs.shape[0])
        parts: list[tuple[th.Tensor, ...]] = []
        n_nonfinite = n_out = n_term = steps = 0
        for _ in range(int(horizon)):
            if obs.shape[0] == 0:
                break
            actions = policy_fn(obs).to(dtype=th.float32)
            next_obs, reward, terminated, finite, inside = self._step(obs, actions)
            keep = finite if inside is None else finite & inside
            steps += 1
            if bool(keep.all()):
                parts.append((obs, actions, next_obs, reward, terminated))
                alive = ~terminated
            else:
                n_nonfinite += int((~finite).sum())
                n_out += int((finite & ~keep).sum())
                parts.append((obs[keep], actions[keep], next_obs[keep], reward[keep], terminated[keep]))
                alive = keep & ~terminated
            n_term += int(terminated.sum())
            obs = next_obs[alive]
        self.num_nonfinite += n_nonfinite
        self.num_out_of_range += n_out
        if parts:
            cat = [th.cat(list(xs), dim=0).cpu().numpy() for xs in zip(*parts, strict=True)]
        else:
            cat = [np.zeros((0, self.obs_dim)), np.zeros((0, self.act_dim)), np.zeros((0, self.obs_dim))]
            cat += [np.zeros(0), np.zeros(0, dtype=bool)]
        return RolloutBatch(
            obs=cat[0].astype(np.float32),
            actions=cat[1].astype(np.float32),
            next_obs=cat[2].astype(np.float32),
            rewards=cat[3].astype(np.float32),
            dones=cat[4].astype(np.float32),
            num_starts=num_starts,
            num_steps=steps,
            num_nonfinite=n_nonfinite,
            num_terminated=n_term,
            num_out_of_range=n_out,
        )

    # ------------------------------------------------------------------ gymnasium API
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict]:
        """Start new rollouts.

        :param seed: reseeds ``np_random`` and the torch generator (deterministic afterwards)
        :param options: ``{"start_states": array}`` -- ``[N, obs_dim]`` (or ``[obs_dim]`` for the single
            view); without it, rows of the ``start_states`` pool are sampled with ``np_random``
        :return: ``(observations, info)``
        """
        super().reset(seed=seed)
        if seed is not None:
            self.generator.manual_seed(int(self.np_random.integers(2**63 - 1)))
        options = options or {}
        unknown = set(options) - {"start_states"}
        if unknown:
            raise ValueError(f"unknown reset option(s) {sorted(unknown)}; valid options: ['start_states']")
        n = 1 if self.num_rollouts is None else self.num_rollouts
        if options.get("start_states") is not None:
            states = self._check_states(options["start_states"], batched=self.num_rollouts is not None)
            if len(states) != n:
                raise ValueError(f"expected {n} start state(s), got {len(states)}")
        elif self.start_states is not None:
            states = self.start_states[self.np_random.integers(0, len(self.start_states), size=n)]
        else:
            raise ValueError(
                "ModelEnv.reset needs start states: pass options={'start_states': ...} or start_states="
            )
        self._obs = states.copy()
        self._done = np.zeros(n, dtype=bool)
        self._term = np.zeros(n, dtype=bool)
        self._trunc = np.zeros(n, dtype=bool)
        self._t = 0
        return self._out(self._obs), {}

    def _out(self, arr: np.ndarray) -> Any:
        out = arr.copy()
        return out[0] if self.num_rollouts is None else out

    def step(self, action: np.ndarray) -> tuple[Any, Any, Any, Any, dict[str, Any]]:
        """Advance every row that has not ended by one model step.

        :param action: ``[N, act_dim]`` (or ``[act_dim]`` for the single view) in the env's units
        :return: ``(obs, reward, terminated, truncated, info)``; ``info["nonfinite"]`` flags rows cut this
            step because of a NaN/inf prediction, ``info["out_of_range"]`` those cut by :attr:`bounds`
        """
        if self._obs is None or self._done is None:
            raise RuntimeError("call reset() before step()")
        n = len(self._obs)
        act = np.asarray(action, dtype=np.float32).reshape(n, self.act_dim)
        rewards = np.zeros(n, dtype=np.float32)
        terminated = np.zeros(n, dtype=bool)
        nonfinite = np.zeros(n, dtype=bool)
        outside = np.zeros(n, dtype=bool)
        alive = ~self._done
        if alive.any():
            obs_t = th.as_tensor(self._obs[alive], dtype=th.float32, device=self.device)
            act_t = th.as_tensor(self.scale_action(act[alive]), device=self.device)
            next_obs, reward, term, finite, inside = self._step(obs_t, act_t)
            finite_np = finite.cpu().numpy()
            keep_np = finite_np if inside is None else finite_np & inside.cpu().numpy()
            keep = th.as_tensor(keep_np, device=next_obs.device)
            idx = np.flatnonzero(alive)
            ok = idx[keep_np]
            self._obs[ok] = next_obs[keep].cpu().numpy()
            rewards[ok] = reward[keep].cpu().numpy()
            terminated[idx] = term.cpu().numpy()
            nonfinite[idx[~finite_np]] = True
            outside[idx[finite_np & ~keep_np]] = True
            self.num_nonfinite += int((~finite_np).sum())
            self.num_out_of_range += int((finite_np & ~keep_np).sum())
        self._t += 1
        truncated = nonfinite | outside
        if self.horizon is not None and self._t >= self.horizon:
            truncated |= alive & ~terminated
        self._term |= terminated
        self._trunc |= truncated
        self._done = self._term | self._trunc
        if self.num_rollouts is None:
            info = {"nonfinite": bool(nonfinite[0]), "out_of_range": bool(outside[0])}
            return self._out(self._obs), float(rewards[0]), bool(self._term[0]), bool(self._trunc[0]), info
        info_n = {"nonfinite": nonfinite, "out_of_range": outside}
        return self._out(self._obs), rewards, self._term.copy(), self._trunc.copy(), info_n
