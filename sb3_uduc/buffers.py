"""Replay buffers of the model-based learners (:mod:`sb3_uduc.model_based`): the synthetic buffer, mixed sampling.

MBPO keeps two datasets (paper Algorithm 1/3): ``D_env`` (real transitions, SB3's own
``replay_buffer``) and ``D_model`` (model rollouts). Synthetic data lives in a
:class:`ModelReplayBuffer` -- an SB3 :class:`~stable_baselines3.common.buffers.ReplayBuffer` with a
vectorized batch write and a resize that keeps the newest data -- and never enters the real buffer.

The real buffer is a :class:`MixedReplayBuffer` (or :class:`MixedNStepReplayBuffer`, or the mixed-sampling
subclass :func:`mixed_buffer_class` makes of any other ``ReplayBuffer`` subclass): SB3's own storage of real
transitions whose ``sample()`` -- what every SB3 / sb3-contrib off-policy ``train()`` calls -- draws
``int(real_ratio * batch_size)`` rows from itself and the rest from the synthetic buffer, the way SB3's
``HerReplayBuffer`` does its relabelling inside ``sample()``. It stores, fits the model on and saves only real
rows: the file ``save_replay_buffer`` writes is the one SB3 writes for the plain buffer it extends, byte for byte.

Conventions are SB3's: observations raw (unnormalized), actions scaled to ``[-1, 1]``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.buffers import NStepReplayBuffer, ReplayBuffer
from stable_baselines3.common.type_aliases import ReplayBufferSamples
from stable_baselines3.common.vec_env import VecNormalize

__all__ = [
    "MixedNStepReplayBuffer",
    "MixedReplayBuffer",
    "MixedSampling",
    "ModelReplayBuffer",
    "as_mixed",
    "buffer_transitions",
    "concat_samples",
    "mixed_buffer_class",
    "sample_observations",
    "with_discounts",
]


class ModelReplayBuffer(ReplayBuffer):
    """SB3 replay buffer for synthetic (model-generated) transitions.

    A plain :class:`~stable_baselines3.common.buffers.ReplayBuffer` (``n_envs=1``, no timeout handling:
    model rollouts end by termination -- stored as ``done=1`` -- or by the rollout length, which is not
    a terminal state and is stored as ``done=0``), plus :meth:`add_batch` (one vectorized write, no
    per-row ``add``) and :meth:`resize` (MBPO resizes ``D_model`` when the rollout length changes).

    :param buffer_size: capacity in transitions
    :param observation_space: observation space
    :param action_space: action space (actions are stored scaled to ``[-1, 1]``)
    :param device: torch device of the sampled tensors
    """

    def __init__(
        self,
        buffer_size: int,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        device: th.device | str = "auto",
    ) -> None:
        if int(buffer_size) < 1:
            raise ValueError(f"buffer_size must be >= 1, got {buffer_size!r}")
        self._allocate(int(buffer_size), observation_space, action_space, device)
        #: total number of transitions ever written (including overwritten ones)
        self.n_added = 0

    def _allocate(
        self,
        buffer_size: int,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        device: th.device | str,
    ) -> None:
        """Empty storage of ``buffer_size`` rows, built by SB3's own constructor (its arrays, dtypes and checks).

        :param buffer_size: capacity in transitions
        :param observation_space: observation space
        :param action_space: action space
        :param device: torch device of the sampled tensors
        """
        ReplayBuffer.__init__(
            self,
            buffer_size,
            observation_space,
            action_space,
            device=device,
            n_envs=1,
            optimize_memory_usage=False,
            handle_timeout_termination=False,
        )

    def add_batch(
        self,
        obs: np.ndarray,
        next_obs: np.ndarray,
        actions: np.ndarray,
        rewards: np.ndarray,
        dones: np.ndarray,
    ) -> None:
        """Write ``N`` transitions at once (ring buffer: the oldest are overwritten when full).

        :param obs: ``[N, *obs_shape]`` raw observations
        :param next_obs: ``[N, *obs_shape]`` raw next observations
        :param actions: ``[N, action_dim]`` actions scaled to ``[-1, 1]``
        :param rewards: ``[N]`` rewards
        :param dones: ``[N]`` termination flags (1 = terminal state, no bootstrap)
        """
        n = len(obs)
        for name, arr, shape in (
            ("obs", obs, (n, *self.obs_shape)),
            ("next_obs", next_obs, (n, *self.obs_shape)),
            ("actions", actions, (n, self.action_dim)),
            ("rewards", rewards, (n,)),
            ("dones", dones, (n,)),
        ):
            if tuple(np.shape(arr)) != shape:
                raise ValueError(f"add_batch: {name} must have shape {shape}, got {tuple(np.shape(arr))}")
        if n == 0:
            return
        if n > self.buffer_size:  # only the newest `buffer_size` rows can survive
            obs, next_obs, actions = (
                obs[-self.buffer_size :],
                next_obs[-self.buffer_size :],
                actions[-self.buffer_size :],
            )
            rewards, dones = rewards[-self.buffer_size :], dones[-self.buffer_size :]
            self.n_added += n - self.buffer_size
            n = self.buffer_size
        idx = (self.pos + np.arange(n)) % self.buffer_size
        self.observations[idx, 0] = obs
        self.next_observations[idx, 0] = next_obs
        self.actions[idx, 0] = actions
        self.rewards[idx, 0] = rewards
        self.dones[idx, 0] = dones
        self.n_added += n
        if self.pos + n >= self.buffer_size:
            self.full = True
        self.pos = int((self.pos + n) % self.buffer_size)

    def resize(self, buffer_size: int) -> None:
        """Change the capacity in place, keeping the newest ``min(size(), buffer_size)`` transitions.

        :param buffer_size: new capacity in transitions
        """
        buffer_size = int(buffer_size)
        if buffer_size < 1:
            raise ValueError(f"buffer_size must be >= 1, got {buffer_size!r}")
        if buffer_size == self.buffer_size:
            return
        data = buffer_transitions(self)
        keep = min(len(data["obs"]), buffer_size)
        data = {k: v[len(v) - keep :] for k, v in data.items()}
        self._allocate(buffer_size, self.observation_space, self.action_space, self.device)
        n_added = self.n_added
        self.add_batch(data["obs"], data["next_obs"], data["actions"], data["rewards"], data["dones"])
        self.n_added = n_added


def _valid_slots(buffer: ReplayBuffer) -> np.ndarray:
    """Time indices of the stored transitions, oldest first."""
    if buffer.full:
        return (buffer.pos + np.arange(buffer.buffer_size)) % buffer.buffer_size
    return np.arange(buffer.pos)


def buffer_transitions(buffer: ReplayBuffer) -> dict[str, np.ndarray]:
    """All stored transitions of an SB3 replay buffer, flattened over envs, oldest first (copies).

    :param buffer: an SB3 :class:`~stable_baselines3.common.buffers.ReplayBuffer` (not memory-optimized)
    :return: dict with ``obs``, ``next_obs`` ``[N, *obs_shape]``, ``actions`` ``[N, action_dim]``,
        ``rewards`` and ``dones`` ``[N]`` (``dones`` already excludes time-limit truncations, as SB3's
        sampling does)
    """
    if buffer.optimize_memory_usage:
        raise ValueError("buffer_transitions does not support optimize_memory_usage=True buffers")
    t = _valid_slots(buffer)
    dones = buffer.dones[t] * (1.0 - buffer.timeouts[t])

    def flat(arr: np.ndarray) -> np.ndarray:
        return arr.reshape(-1, *arr.shape[2:])

    return {
        "obs": flat(buffer.observations[t]),
        "next_obs": flat(buffer.next_observations[t]),
        "actions": flat(buffer.actions[t]),
        "rewards": buffer.rewards[t].reshape(-1),
        "dones": dones.reshape(-1),
    }


def sample_observations(buffer: ReplayBuffer, n: int, rng: np.random.Generator | None = None) -> np.ndarray:
    """Draw ``n`` stored observations uniformly (with replacement): the start states of model rollouts.

    :param buffer: an SB3 replay buffer holding at least one transition
    :param n: number of observations
    :param rng: numpy generator (default: SB3's convention, the global ``np.random`` state)
    :return: ``[n, *obs_shape]`` raw observations (a copy)
    """
    size = buffer.size()
    if size == 0:
        raise ValueError("cannot sample start states from an empty replay buffer")
    randint = np.random.randint if rng is None else rng.integers
    t = randint(0, size, size=n)  # when full, every slot is valid; otherwise slots [0, pos)
    env_idx = randint(0, buffer.n_envs, size=n)
    return np.array(buffer.observations[t, env_idx])


if TYPE_CHECKING:
    _BufferBase = ReplayBuffer
else:
    _BufferBase = object

#: Attributes of the mixing itself: never pickled (:meth:`MixedSampling.real_buffer`).
_MIXING_ATTRIBUTES = frozenset({"synthetic_buffer", "real_ratio", "synthetic_discount", "last_counts"})


class MixedSampling(_BufferBase):
    """Mixed real/synthetic sampling for an SB3 replay buffer class; first in the bases (``MixedReplayBuffer``).

    The buffer stores real transitions exactly as its SB3 class does (``add``, ``size``, the arrays: what the
    model is fit on and rollouts start from). :meth:`sample` -- what SB3's ``train()`` calls -- draws
    ``n_real = int(real_ratio * batch_size)`` rows from that storage (its class's own ``sample``: n-step
    returns included) and ``batch_size - n_real`` from the attached synthetic buffer (MBPO's convention,
    floor), then concatenates them, real rows first. Without a synthetic buffer, or while it is empty, every row
    is real; while the real storage is empty, every row is synthetic.

    With n-step real rows (``NStepReplayBuffer``) the real rows carry their bootstrap ``discounts``
    (``gamma ** k``, k <= n); the synthetic rows are one-step model transitions, so their discount is
    ``synthetic_discount`` (the learner's ``gamma``): each row's TD target is then its own k-step target.

    ``save_replay_buffer`` pickles :meth:`real_buffer`: the plain :attr:`real_buffer_class` buffer (SB3's file,
    byte for byte); :func:`as_mixed` turns such a buffer back into the mixed one. A pickle or a copy of the mixed
    buffer itself holds the real rows and no mixing (no synthetic buffer) either.
    """

    #: the SB3 buffer class whose storage and pickled form this is
    real_buffer_class: ClassVar[type[ReplayBuffer]] = ReplayBuffer
    #: the synthetic buffer (``D_model``), ``None``: every row real
    synthetic_buffer: ReplayBuffer | None
    #: fraction of each batch drawn from the real storage, in ``[0, 1]``
    real_ratio: float
    #: one-step discount of the synthetic rows when the real rows carry ``discounts`` (``None``: refused)
    synthetic_discount: float | None
    #: rows drawn from the real and the synthetic buffer by the last :meth:`sample`
    last_counts: tuple[int, int]

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.set_mixing(None, 1.0)

    def set_mixing(
        self, synthetic_buffer: ReplayBuffer | None, real_ratio: float, gamma: float | None = None
    ) -> None:
        """Attach the synthetic buffer and set the real fraction of each batch.

        :param synthetic_buffer: the model buffer (``D_model``); ``None``: every row real
        :param real_ratio: fraction of each batch drawn from the real storage, in ``[0, 1]``
        :param gamma: the one-step discount of the synthetic rows when the real rows carry ``discounts``
            (``None``: mixing n-step real rows with synthetic rows is an error)
        :raises ValueError: for a ``real_ratio`` outside ``[0, 1]``
        """
        if not 0.0 <= float(real_ratio) <= 1.0:
            raise ValueError(f"real_ratio must be in [0, 1], got {real_ratio!r}")
        self.synthetic_buffer = synthetic_buffer
        self.real_ratio = float(real_ratio)
        self.synthetic_discount = None if gamma is None else float(gamma)
        self.last_counts = getattr(self, "last_counts", (0, 0))

    def split(self, batch_size: int) -> tuple[int, int]:
        """How many rows of a batch come from each buffer right now.

        :param batch_size: batch size
        :return: ``(n_real, n_synthetic)``
        """
        synthetic = self.synthetic_buffer
        if synthetic is None or synthetic.size() == 0:
            return batch_size, 0
        if self.size() == 0:
            return 0, batch_size
        n_real = int(self.real_ratio * batch_size)
        return n_real, batch_size - n_real

    def sample_real(self, batch_size: int, env: VecNormalize | None = None) -> ReplayBufferSamples:
        """Sample real rows only (the SB3 class's own ``sample``).

        :param batch_size: number of transitions
        :param env: the ``VecNormalize`` wrapper, if any
        :return: SB3 ``ReplayBufferSamples``
        """
        return super().sample(batch_size, env=env)

    def sample(self, batch_size: int, env: VecNormalize | None = None) -> ReplayBufferSamples:
        """Sample a mixed batch: the real rows first (drawn first), then the synthetic ones.

        :param batch_size: number of transitions
        :param env: the ``VecNormalize`` wrapper, if any (normalizes observations/rewards of both parts)
        :return: SB3 ``ReplayBufferSamples`` with ``batch_size`` rows
        """
        n_real, n_syn = self.split(batch_size)
        self.last_counts = (n_real, n_syn)
        parts = []
        if n_real > 0:
            parts.append(self.sample_real(n_real, env=env))
        if n_syn > 0:
            assert self.synthetic_buffer is not None
            parts.append(self.synthetic_buffer.sample(n_syn, env=env))
        if len(parts) == 1:
            return parts[0]
        gamma = self.synthetic_discount
        if gamma is not None and parts[0].discounts is not None and parts[1].discounts is None:
            parts[1] = with_discounts(parts[1], gamma)
        return concat_samples(parts)

    def real_buffer(self) -> ReplayBuffer:
        """The real buffer as its plain SB3 class, over the same storage (no copy): what ``save_replay_buffer`` pickles.

        :return: a :attr:`real_buffer_class` instance with this buffer's state minus the mixing settings (its
            pickle is the one SB3 writes for such a buffer, byte for byte)
        """
        plain = object.__new__(self.real_buffer_class)
        plain.__dict__.update(self._storage_state())
        return plain

    def _storage_state(self) -> dict[str, Any]:
        return {k: v for k, v in self.__dict__.items() if k not in _MIXING_ATTRIBUTES}

    def __reduce_ex__(self, protocol: Any) -> tuple[Any, ...]:
        # a pickle or a copy holds the real rows only (not the synthetic buffer), and needs no import path for the
        # classes that mixed_buffer_class() makes
        return _mixed_from_state, (self.real_buffer_class, self._storage_state())


def _mixed_from_state(real_buffer_class: type[ReplayBuffer], state: dict[str, Any]) -> MixedSampling:
    plain = object.__new__(real_buffer_class)
    plain.__dict__.update(state)
    return as_mixed(plain)


class MixedReplayBuffer(MixedSampling, ReplayBuffer):
    """SB3's :class:`~stable_baselines3.common.buffers.ReplayBuffer` with mixed sampling (:class:`MixedSampling`).

    The constructor's arguments are ``ReplayBuffer``'s; :meth:`~MixedSampling.set_mixing` attaches the
    synthetic buffer.
    """

    real_buffer_class = ReplayBuffer


class MixedNStepReplayBuffer(MixedSampling, NStepReplayBuffer):
    """SB3's :class:`~stable_baselines3.common.buffers.NStepReplayBuffer` with mixed sampling: n-step real rows,
    one-step synthetic rows (:class:`MixedSampling`).

    The constructor's arguments are ``NStepReplayBuffer``'s; :meth:`~MixedSampling.set_mixing` attaches the
    synthetic buffer.
    """

    real_buffer_class = NStepReplayBuffer


_MIXED_CLASSES: dict[type[ReplayBuffer], type[ReplayBuffer]] = {
    ReplayBuffer: MixedReplayBuffer,
    NStepReplayBuffer: MixedNStepReplayBuffer,
}


def mixed_buffer_class(buffer_class: type[ReplayBuffer]) -> type[ReplayBuffer]:
    """The mixed-sampling subclass of an SB3 replay buffer class.

    :param buffer_class: ``ReplayBuffer``, ``NStepReplayBuffer`` or another subclass of ``ReplayBuffer``
        (a :class:`MixedSampling` class is its own)
    :return: :class:`MixedReplayBuffer`, :class:`MixedNStepReplayBuffer`, or ``Mixed<Name>`` made once per
        class (it pickles as ``buffer_class``, so it needs no import path of its own)
    """
    if issubclass(buffer_class, MixedSampling):
        return buffer_class
    if buffer_class not in _MIXED_CLASSES:
        name = f"Mixed{buffer_class.__name__}"
        namespace = {"real_buffer_class": buffer_class, "__module__": __name__, "__qualname__": name}
        _MIXED_CLASSES[buffer_class] = type(name, (MixedSampling, buffer_class), namespace)
    return _MIXED_CLASSES[buffer_class]


def as_mixed(buffer: ReplayBuffer) -> MixedSampling:
    """The buffer with mixed sampling: an instance of :func:`mixed_buffer_class` of its class over the same storage.

    The new object shares the buffer's arrays and state (no copy), so its real rows are the buffer's; use it in
    place of the buffer from then on (the learners do: on the buffer SB3 builds in ``_setup_model`` and on one
    loaded by ``load_replay_buffer``). A buffer that already mixes is returned as it is.

    :param buffer: an SB3 replay buffer
    :return: the mixed buffer (no mixing until :meth:`MixedSampling.set_mixing`)
    """
    if isinstance(buffer, MixedSampling):
        return buffer
    mixed: MixedSampling = object.__new__(mixed_buffer_class(type(buffer)))  # type: ignore[assignment]
    mixed.__dict__.update(buffer.__dict__)  # same attribute order: the same pickle as the buffer's
    mixed.set_mixing(None, 1.0)
    return mixed


def with_discounts(samples: ReplayBufferSamples, gamma: float) -> ReplayBufferSamples:
    """One-step samples with their bootstrap discount made explicit (``discounts = gamma`` per row).

    :param samples: samples without ``discounts``
    :param gamma: the discount factor
    :return: the same samples with ``discounts`` of shape ``[batch, 1]``
    """
    discounts = th.full_like(samples.rewards, float(gamma))
    return samples._replace(discounts=discounts)


def concat_samples(parts: list[ReplayBufferSamples]) -> ReplayBufferSamples:
    """Concatenate SB3 replay samples along the batch axis.

    ``discounts`` (n-step buffers) is kept only when every part has it; mixing parts with and without
    it is rejected (the missing discounts cannot be inferred here: see :func:`with_discounts`).

    :param parts: samples to join
    :return: one ``ReplayBufferSamples``
    """
    has_disc = [p.discounts is not None for p in parts]
    if any(has_disc) and not all(has_disc):
        raise ValueError("cannot mix n-step samples (with discounts) and 1-step samples")

    def cat(name: str) -> th.Tensor:
        return th.cat([getattr(p, name) for p in parts], dim=0)

    return ReplayBufferSamples(
        observations=cat("observations"),
        actions=cat("actions"),
        next_observations=cat("next_observations"),
        dones=cat("dones"),
        rewards=cat("rewards"),
        discounts=cat("discounts") if all(has_disc) else None,
    )
