"""The domain-randomization wrapper: :class:`RandomizedEnv` redraws a suite task's physical parameters at every
``reset()`` (see :mod:`sb3_uduc.envs.randomized`)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import gymnasium
import numpy as np

from sb3_uduc.envs.randomized.model_patching import CartpoleSwapper, DMCSwapper
from sb3_uduc.envs.randomized.patch_cache import PATCH_CACHE, ModelPatchCache
from sb3_uduc.envs.randomized.ranges import RandomRange, parse_randomize
from sb3_uduc.envs.registration import make_base_env
from sb3_uduc.envs.specs.env_ids import parse_env_id
from sb3_uduc.envs.specs.errors import EnvSpecError
from sb3_uduc.envs.specs.task_spec import TaskSpec

__all__ = ["RandomizedEnv"]

#: Seed-sequence spawn key of the parameter RNG ("DR").
_SPAWN_KEY = (0x4452,)


def _task_of(env: Any) -> TaskSpec:
    """The task of a built suite env (``DMControlEnv`` or ``CartpoleBalanceEnv``)."""
    from sb3_uduc.envs.specs.tasks import TASKS

    spec = getattr(env, "task_spec", None)
    if isinstance(spec, TaskSpec):
        return spec
    from sb3_uduc.envs.cartpole import CartpoleBalanceEnv

    if isinstance(env, CartpoleBalanceEnv):
        return TASKS["CartpoleBalance"]
    raise EnvSpecError(
        f"RandomizedEnv wraps suite envs only (DMControlEnv, CartpoleBalanceEnv), got {type(env).__name__}; "
        "valid tasks: " + ", ".join(t.base_id for t in TASKS.values())
    )


def _param_rng(seed: int | None) -> np.random.Generator:
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence(seed, spawn_key=_SPAWN_KEY)))


class RandomizedEnv(
    gymnasium.Wrapper[np.ndarray, np.ndarray, np.ndarray, np.ndarray], gymnasium.utils.RecordConstructorArgs
):
    """A suite task whose physical parameters are redrawn at every ``reset()`` (domain randomization).

    Build it with ``make_env(env_id, randomize=...)`` (the canonical form, same arguments). Observation and
    action spaces are those of the base task; ``observation_groups`` passes through (dm_control tasks).
    The drawn values are applied before the base env is reset, so the first observation of an episode is
    already from the new physics. Seeding, the exact in-place edits, the quantization of geometry parameters
    and the bounded patch cache: docs/tasks.md, "How the randomized env works".

    The wrapper records its (canonicalised) arguments, so ``env.spec.make()`` / ``gymnasium.make(env.spec)``
    rebuild the same randomized env.

    :param env: base suite ID (nominal or with fixed perturbations), task name or alias; or an already built
        suite env (what ``gymnasium.make(env.spec)`` passes): its non-nominal parameters count as fixed
    :param randomize: full or short parameter name -> ``(lo, hi)`` or ``(lo, hi, "uniform" | "log")``
    :param resolution: grid step of the draws (one for all, or name -> step; ``0`` = continuous); default
        :data:`DEFAULT_RESOLUTION` for the recompiled geometry parameters, continuous for the others
    :param cache: the patch cache (default: the process-wide :data:`PATCH_CACHE`)
    :param raise_start_height: walker only, see :class:`~sb3_uduc.envs.dmc.DMControlEnv` (default ``True``);
        with an env ID it is forwarded to the base env when given
    :param kwargs: with an env ID only: forwarded to :func:`~sb3_uduc.envs.make_env` for the base env
        (``render_mode``, fixed parameters by keyword, ...)
    """

    def __init__(
        self,
        env: str | gymnasium.Env,
        randomize: Mapping[str, Any],
        *,
        resolution: float | Mapping[str, float] | None = None,
        cache: ModelPatchCache | None = None,
        raise_start_height: bool | None = None,
        **kwargs: Any,
    ) -> None:
        if isinstance(env, str):
            spec, fixed = parse_env_id(env)  # validates the ID (no MuJoCo)
            names = {k for p in spec.params.values() for k in (p.name, p.short)}
            fixed_kw = {spec.param(k).name: v for k, v in kwargs.items() if k in names}
            ranges = parse_randomize(spec, randomize, fixed, resolution)
            for name in ranges:
                if name in fixed_kw:
                    raise EnvSpecError(
                        f"randomize: {name} is also given as a keyword argument ({name}={fixed_kw[name]!r}); "
                        "a parameter is either fixed or randomized, not both"
                    )
            fixed = {**fixed, **spec.validate_params(fixed_kw)}
            if raise_start_height is not None:
                kwargs["raise_start_height"] = raise_start_height
            base_env = make_base_env(env, **kwargs)
        elif isinstance(env, gymnasium.Env):
            if kwargs:
                raise EnvSpecError(
                    f"RandomizedEnv around a built env takes no base-env keyword arguments, got {sorted(kwargs)}; "
                    "pass an env ID instead to build the base env with them"
                )
            spec = _task_of(env.unwrapped)
            fixed = {n: float(v) for n, v in env.unwrapped.params.items() if v != spec.params[n].nominal}  # type: ignore[attr-defined]
            ranges = parse_randomize(spec, randomize, fixed, resolution, fixed_by="the wrapped env")
            base_env = env
        else:
            raise EnvSpecError(f"RandomizedEnv needs a suite env ID or a suite env, got {env!r}")
        rsh = True if raise_start_height is None else bool(raise_start_height)
        gymnasium.utils.RecordConstructorArgs.__init__(
            self,
            randomize={n: (r.lo, r.hi, r.distribution) for n, r in ranges.items()},
            resolution={n: r.resolution for n, r in ranges.items()},
            raise_start_height=rsh,
        )
        gymnasium.Wrapper.__init__(self, base_env)
        base = self.env.unwrapped
        self.task_spec: TaskSpec = spec
        #: full name -> :class:`RandomRange` of the randomized parameters (canonical order)
        self.ranges: dict[str, RandomRange] = ranges
        #: parameters fixed by the ID or keyword arguments (full name -> value)
        self.fixed_params: dict[str, float] = dict(fixed)
        self._base_params: dict[str, float] = {**spec.nominal_params, **self.fixed_params}
        #: every parameter of the current episode (drawn, fixed and nominal), full name -> value
        self.params: dict[str, float] = dict(self._base_params)
        self.cache: ModelPatchCache = PATCH_CACHE if cache is None else cache
        self._swapper: DMCSwapper | CartpoleSwapper
        if spec.domain == "cartpole":
            self._swapper = CartpoleSwapper(base)
        else:
            self._swapper = DMCSwapper(base, spec, rsh, self.cache)
        self._rng = _param_rng(None)

    @property
    def resolution(self) -> dict[str, float]:
        """Grid step in use per randomized parameter (``0``: continuous values)."""
        return {name: r.resolution for name, r in self.ranges.items()}

    @property
    def drawn_params(self) -> dict[str, float]:
        """The randomized parameters' values of the current episode."""
        return {name: self.params[name] for name in self.ranges}

    @property
    def observation_groups(self) -> dict[str, tuple[int, int]]:
        """The base task's ``{observation key: (start, stop)}`` slices (dm_control tasks only)."""
        return self.env.unwrapped.observation_groups  # type: ignore[attr-defined, no-any-return]

    @property
    def physics(self) -> Any:
        """The base task's live dm_control Physics (dm_control tasks only)."""
        return self.env.unwrapped.physics  # type: ignore[attr-defined]

    def sample_params(self) -> dict[str, float]:
        """Draw the next parameter set from the parameter RNG (advances it; does not apply it).

        :return: every parameter of the task, full name -> value
        """
        params = dict(self._base_params)
        for name, r in self.ranges.items():
            params[name] = r.sample(self._rng)
        return params

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Draw new parameters, write them into the physics, then reset the base env.

        :param seed: reseeds the parameter RNG (docs/tasks.md, "How the randomized env works") and the base
            env
        :param options: forwarded to the base env
        :return: ``(obs, info)`` with ``info["params"]``: every parameter of the task this episode
        """
        if seed is not None:
            self._rng = _param_rng(seed)
        params = self.sample_params()
        self._swapper.apply(params, tuple(self.ranges))
        self.params = params
        obs, info = self.env.reset(seed=seed, options=options)
        info = dict(info)
        info["params"] = dict(params)
        return obs, info

    def cache_info(self) -> dict[str, int]:
        """:meth:`ModelPatchCache.info` of the patch cache in use."""
        return self.cache.info()
