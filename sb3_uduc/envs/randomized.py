"""Domain randomization (DR) on the suite's tasks: new physical parameters at every ``reset()``.

Canonical form (the one constructor; :class:`RandomizedEnv` is what it returns)::

    from sb3_uduc.envs import make_env

    env = make_env(
        "UDUC/WalkerStand-v0",
        randomize={"thigh_length": (0.15, 0.4), "joint_damping": (1.0, 10.0, "log")},
    )
    obs, info = env.reset(seed=0)
    info["params"]  # every parameter of the task this episode, drawn and fixed/nominal

* ``randomize`` maps a parameter name (full or short, as in fixed perturbations: ``"thigh_length"`` or
  ``"thigh"``) to ``(lo, hi)`` (uniform) or ``(lo, hi, "uniform" | "log")`` (log-uniform needs ``lo > 0``).
  Bounds are validated like fixed values (:meth:`ParamSpec.validate`): a non-physical bound, an unknown
  name or an inverted range raises one :class:`EnvSpecError` naming the valid choices/range, before MuJoCo
  is touched; a bound outside the paper's test range warns (:class:`OutOfTestRangeWarning`).
* The base may be any suite ID, also a perturbed one: ``make_env("UDUC/WalkerWalk-friction1.2-v0",
  randomize={"thigh": (0.15, 0.4)})`` keeps the friction fixed at 1.2 and draws the thigh length. A
  parameter both fixed (by the ID or a keyword argument) and randomized is refused.
* Other keyword arguments of :func:`~sb3_uduc.envs.make_env` (``render_mode``, ``raise_start_height``, ...)
  are forwarded to the base env. No ``-DR-`` gymnasium IDs are registered: ``randomize=`` is the only form.

Seeding: the parameter RNG is ``np.random.Generator(PCG64(SeedSequence(seed, spawn_key=(0x4452,))))``
(reset by ``reset(seed=seed)``; unseeded resets continue it; before any seeded reset it is seeded from OS
entropy). The spawn key decorrelates it from the task's own RNG seeded with the same ``seed`` (gymnasium's
``np_random`` is ``PCG64(SeedSequence(seed))``: without the key the cart-pole's first parameter draw and its
first initial-state draw would be the same number). One uniform number is drawn per randomized parameter per
reset, in the task's canonical parameter order, so ``reset(seed=s)`` reproduces the whole subsequent
sequence of draws. Then the base env is reset with the same ``seed`` (same initial state as a fixed-value
env reset with that seed).

How the physics is swapped (no new MuJoCo model, no ``Physics.copy`` per reset; the base env keeps its one
live ``Physics`` and its compiled model is edited in place):

* **Exact field edits** (``joint_damping``, ``contact_friction``): these compile to plain model fields
  (``dof_damping``, the first column of ``geom_friction``) that nothing else in the compiled model depends
  on. Which entries a parameter owns is *measured* once per model (compile at nominal and at a sentinel
  value, diff every ``MjModel`` array and ``opt``/``stat``): a parameter counts as exact only when the
  entries that changed hold exactly the sentinel and nothing else changed; otherwise it falls back to the
  recompile path below. Drawn values are continuous and not quantized.
* **Recompiled geometry** (walker ``thigh_length``/``torso_length``, humanoid ``head_size``): lengths and
  sizes move bodies and geoms and change masses, inertias, ``*_invweight0``, ``dof_M0``, ``bvh_aabb``,
  ``stat`` and more. The edited MJCF is compiled with the dm_control skybox/grid textures shrunk to 4x4
  texels (``~1-2 ms`` instead of ``~60-100 ms``: the 800x800 skybox texture is 11.5 MB of the 11.8 MB
  model); such a model equals the full one in every array except ``tex_*``. The arrays that depend on the
  geometry parameters (measured once per model from compiles at the test-range ends) plus ``model.stat``
  are copied into the live model. The result equals, array for array, a fixed-value env built from the
  edited XML (``tests/test_randomized.py`` checks every ``MjModel`` array).
* Cart-pole has no MuJoCo: the pole mass/length attributes of :class:`CartpoleBalanceEnv` are set.

Quantization and cache: recompiled parameters are drawn on a grid of step :data:`DEFAULT_RESOLUTION`
(1 mm) by default: the continuous draw is rounded to the nearest multiple ``k * step`` (written with 12
significant digits, so ``0.237`` is the float ``0.237``) and clamped to the multiples inside ``[lo, hi]``
(the two end points get about half the mass of the others). ``resolution=`` overrides it (one step for all
randomized parameters, or a mapping per parameter; ``0`` = exact continuous values, one small compile per
reset); :attr:`RandomizedEnv.resolution` exposes the steps in use. The copied geometry arrays ("patches",
a few KB each) are kept in one process-wide LRU cache, :data:`PATCH_CACHE`, keyed by (domain, start-height
option, recompiled parameter values) and bounded to :data:`DEFAULT_CACHE_SIZE` entries (LRU eviction;
change with ``PATCH_CACHE.maxsize = n``); :meth:`ModelPatchCache.info` reports its size, hits, misses and
bytes. Entries hold numpy copies only, no MuJoCo model: ~6 KB (walker) to ~7 KB (humanoid) each, so a full
cache of 1024 entries takes ~6-7 MB (``benchmarks/results/randomized_reset.json``).

Reset cost (``benchmarks/randomized_reset.py``): a reset that finds its geometry in the cache (or randomizes
only damping/friction, or the cart-pole) adds ~0.02-0.15 ms to the base reset; a miss adds one small compile
(~1.2 ms walker, ~1.5 ms humanoid on an idle core). With one geometry parameter at the default 1 mm step
the grid has a few hundred values, so after warm-up nearly every reset is a hit. Randomizing several
geometry parameters jointly multiplies the grid (thigh x torso at 1 mm: ~75 000 cells, far more than the
cache): use a coarser ``resolution`` there (0.01 m: 806 cells) or accept a compile per reset.
"""

from __future__ import annotations

import functools
import math
import re
import warnings
from collections import OrderedDict
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import gymnasium
import numpy as np

from sb3_uduc.envs.specs import EnvSpecError, OutOfTestRangeWarning, ParamSpec, TaskSpec, parse_env_id

__all__ = [
    "DEFAULT_CACHE_SIZE",
    "DEFAULT_RESOLUTION",
    "DISTRIBUTIONS",
    "PATCH_CACHE",
    "ModelPatchCache",
    "RandomRange",
    "RandomizedEnv",
    "parse_randomize",
]

#: Distributions of a randomized parameter: ``"uniform"`` (default) or ``"log"`` (log-uniform, ``lo > 0``).
DISTRIBUTIONS = ("uniform", "log")

#: Default grid step (in the parameter's unit: metres) of the parameters that need a recompile.
DEFAULT_RESOLUTION = 1e-3

#: Default maximum number of entries of :data:`PATCH_CACHE`.
DEFAULT_CACHE_SIZE = 1024

#: Parameters that change the geometry (need a compile); the others are edited in place when exact.
_RECOMPILED = {"walker": ("thigh_length", "torso_length"), "humanoid": ("head_size",)}

#: Value used to locate the model entries of an in-place parameter (differs from every stock value).
_SENTINEL = 0.4321

#: Seed-sequence spawn key of the parameter RNG ("DR").
_SPAWN_KEY = (0x4452,)

#: ``model.stat`` fields (all compile-derived); always copied with a geometry patch.
_STAT_FIELDS = ("meaninertia", "meanmass", "meansize", "extent", "center")


# ------------------------------------------------------------------------------------------ ranges


@dataclass(frozen=True)
class RandomRange:
    """How one parameter is drawn at each reset.

    :param name: full parameter name
    :param lo: lower bound (included)
    :param hi: upper bound (included)
    :param distribution: ``"uniform"`` or ``"log"`` (log-uniform)
    :param resolution: grid step the draw is rounded to (``0``: continuous)
    """

    name: str
    lo: float
    hi: float
    distribution: str = "uniform"
    resolution: float = 0.0

    def sample(self, rng: np.random.Generator) -> float:
        """Draw one value (always consumes exactly one ``rng.random()``).

        :param rng: the parameter RNG
        :return: the value, in ``[lo, hi]`` (on the grid when ``resolution > 0``)
        """
        u = float(rng.random())
        if self.lo == self.hi:
            return self.lo
        if self.distribution == "log":
            log_lo, log_hi = math.log(self.lo), math.log(self.hi)
            value = math.exp(log_lo + (log_hi - log_lo) * u)
        else:
            value = self.lo + (self.hi - self.lo) * u
        return self.quantize(min(max(value, self.lo), self.hi))

    def grid_bounds(self) -> tuple[int, int]:
        """Indices ``(kmin, kmax)`` of the first and last grid multiple inside ``[lo, hi]`` (``resolution > 0``)."""
        step = self.resolution
        return math.ceil(self.lo / step - 1e-9), math.floor(self.hi / step + 1e-9)

    def quantize(self, value: float) -> float:
        """Round a value to the nearest grid multiple inside ``[lo, hi]`` (identity when ``resolution == 0``).

        :param value: a value in ``[lo, hi]``
        :return: ``k * resolution`` written with 12 significant digits
        """
        if self.resolution <= 0 or self.lo == self.hi:
            return float(value)
        kmin, kmax = self.grid_bounds()
        k = min(max(round(value / self.resolution), kmin), kmax)
        return float(f"{k * self.resolution:.12g}")


def _physical_text(p: ParamSpec) -> str:
    lo = min([p.test_range[0]] + ([p.rwrl_range[0]] if p.rwrl_range else []))
    hi = max([p.test_range[1]] + ([p.rwrl_range[1]] if p.rwrl_range else []))
    return f"valid range of {p.name}: {'> 0' if p.positive else '>= 0'} (physical), paper test range [{lo}, {hi}]"


def parse_randomize(
    spec: TaskSpec,
    randomize: Mapping[str, Any],
    fixed: Mapping[str, float] | None = None,
    resolution: float | Mapping[str, float] | None = None,
    fixed_by: str = "the env ID",
) -> dict[str, RandomRange]:
    """Validate a ``randomize`` mapping (pure Python: no MuJoCo) and return its ranges in canonical order.

    :param spec: the task
    :param randomize: full or short parameter name -> ``(lo, hi)`` or ``(lo, hi, "uniform" | "log")``
    :param fixed: parameters fixed by the base ID / keyword arguments (full names); randomizing one raises
    :param resolution: grid step for all randomized parameters, or a mapping name -> step; ``None`` (or a
        missing name) means :data:`DEFAULT_RESOLUTION` for recompiled geometry parameters and ``0``
        (continuous) for the others
    :param fixed_by: what fixed the ``fixed`` parameters, for the message
    :return: full name -> :class:`RandomRange`, in the order of :attr:`TaskSpec.params`
    """
    if not isinstance(randomize, Mapping) or not randomize:
        raise EnvSpecError(
            f"randomize must be a non-empty mapping name -> (lo, hi[, distribution]), got {randomize!r}; "
            f"valid parameters of {spec.name}: "
            + ", ".join(f"{p.name} (short '{p.short}')" for p in spec.params.values())
        )
    fixed = dict(fixed or {})
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", OutOfTestRangeWarning)
        ranges = _parse_ranges(spec, randomize, fixed, fixed_by)
    steps = _resolve_resolution(spec, ranges, resolution)
    out: dict[str, RandomRange] = {}
    for name in spec.params:
        if name in ranges:
            r = RandomRange(name, ranges[name].lo, ranges[name].hi, ranges[name].distribution, steps[name])
            if r.resolution > 0 and r.lo < r.hi:
                kmin, kmax = r.grid_bounds()
                if kmin > kmax:
                    raise EnvSpecError(
                        f"randomize[{name!r}]: the range ({r.lo!r}, {r.hi!r}) contains no multiple of the "
                        f"resolution {r.resolution!r}; use a smaller resolution (or 0 for continuous values)"
                    )
            out[name] = r
    for w in caught:  # the fixed-value policy (ParamSpec.validate), once every check has passed
        warnings.warn(w.message, w.category, stacklevel=2)
    return out


def _parse_ranges(
    spec: TaskSpec, randomize: Mapping[str, Any], fixed: Mapping[str, float], fixed_by: str
) -> dict[str, RandomRange]:
    ranges: dict[str, RandomRange] = {}
    for key, bounds in randomize.items():
        try:
            p = spec.param(key)
        except EnvSpecError as exc:
            raise EnvSpecError(f"randomize: {exc}") from None
        where = f"randomize[{key!r}]"
        if p.name in ranges:
            raise EnvSpecError(f"{where}: parameter {p.name} of {spec.name} is randomized twice")
        if p.name in fixed:
            raise EnvSpecError(
                f"{where}: {p.name} is fixed to {fixed[p.name]!r} by {fixed_by}; a parameter is either fixed "
                f"or randomized, not both (randomize it on a base ID that does not fix it, e.g. {spec.base_id!r})"
            )
        if isinstance(bounds, (str, bytes)) or not isinstance(bounds, Sequence) or len(bounds) not in (2, 3):
            raise EnvSpecError(
                f"{where} must be (lo, hi) or (lo, hi, distribution) with distribution in "
                f"{', '.join(repr(d) for d in DISTRIBUTIONS)}, got {bounds!r}"
            )
        distribution = str(bounds[2]) if len(bounds) == 3 else "uniform"
        if distribution not in DISTRIBUTIONS:
            raise EnvSpecError(
                f"{where}: unknown distribution {bounds[2]!r}; valid choices: "
                + ", ".join(repr(d) for d in DISTRIBUTIONS)
            )
        values = []
        for which, raw in (("lower bound", bounds[0]), ("upper bound", bounds[1])):
            try:
                values.append(p.validate(raw, spec.name))
            except EnvSpecError as exc:
                raise EnvSpecError(f"{where} {which}: {exc}; {_physical_text(p)}") from None
        lo, hi = values
        if lo > hi:
            raise EnvSpecError(
                f"{where}: inverted range ({lo!r}, {hi!r}): the lower bound must be <= the upper bound; "
                f"{_physical_text(p)}"
            )
        if distribution == "log" and lo <= 0:
            raise EnvSpecError(f"{where}: a log-uniform range needs lo > 0, got ({lo!r}, {hi!r})")
        ranges[p.name] = RandomRange(p.name, lo, hi, distribution)
    return ranges


def _resolve_resolution(
    spec: TaskSpec, ranges: Mapping[str, RandomRange], resolution: float | Mapping[str, float] | None
) -> dict[str, float]:
    recompiled = _RECOMPILED.get(spec.domain, ())
    steps = {name: (DEFAULT_RESOLUTION if name in recompiled else 0.0) for name in ranges}
    if resolution is None:
        return steps
    if isinstance(resolution, Mapping):
        given: dict[str, object] = {}
        for key, value in resolution.items():
            try:
                name = spec.param(key).name
            except EnvSpecError as exc:
                raise EnvSpecError(f"resolution: {exc}") from None
            if name not in ranges:
                raise EnvSpecError(
                    f"resolution[{key!r}]: {name} is not randomized; randomized parameters: {', '.join(ranges)}"
                )
            given[name] = value
    else:
        given = dict.fromkeys(ranges, resolution)
    for name, raw in given.items():
        try:
            step = float(raw)  # type: ignore[arg-type]
        except (TypeError, ValueError):
            step = float("nan")
        if not (math.isfinite(step) and step >= 0):
            raise EnvSpecError(
                f"resolution of {name} must be a finite number >= 0 (0: continuous), got {raw!r}"
            )
        steps[name] = step
    return steps


# ------------------------------------------------------------------------------------------ cache


@dataclass
class _Patch:
    """Geometry-dependent arrays of one compiled model (copies), to be written into a live model."""

    arrays: dict[str, np.ndarray]
    stat: dict[str, Any]

    @property
    def nbytes(self) -> int:
        return sum(a.nbytes for a in self.arrays.values()) + sum(
            np.asarray(v).nbytes for v in self.stat.values()
        )

    def apply(self, model: Any) -> None:
        for name, array in self.arrays.items():
            np.copyto(getattr(model, name), array)
        stat = model.stat
        for name, value in self.stat.items():
            if isinstance(value, np.ndarray):
                np.copyto(getattr(stat, name), value)
            else:
                setattr(stat, name, value)


class ModelPatchCache:
    """Process-wide LRU cache of geometry patches (numpy arrays only, no MuJoCo objects).

    Bounded to :attr:`maxsize` entries: a hit moves the entry to the most-recent end, a miss builds the
    patch and evicts the least recently used entries beyond :attr:`maxsize`.

    :param maxsize: maximum number of entries (>= 1)
    """

    def __init__(self, maxsize: int = DEFAULT_CACHE_SIZE) -> None:
        self._entries: OrderedDict[Any, _Patch] = OrderedDict()
        self._maxsize = 1
        self.maxsize = maxsize
        self.hits = 0
        self.misses = 0

    @property
    def maxsize(self) -> int:
        """Maximum number of entries; lowering it evicts the least recently used ones at once."""
        return self._maxsize

    @maxsize.setter
    def maxsize(self, value: int) -> None:
        if not isinstance(value, (int, np.integer)) or isinstance(value, bool) or value < 1:
            raise EnvSpecError(f"the patch cache's maxsize must be an integer >= 1, got {value!r}")
        self._maxsize = int(value)
        self._evict()

    def _evict(self) -> None:
        while len(self._entries) > self._maxsize:
            self._entries.popitem(last=False)

    def get(self, key: Any, build: Callable[[], _Patch]) -> _Patch:
        """The cached patch of ``key``, built with ``build()`` on a miss.

        :param key: hashable key
        :param build: factory of the patch
        :return: the patch
        """
        patch = self._entries.get(key)
        if patch is not None:
            self.hits += 1
            self._entries.move_to_end(key)
            return patch
        self.misses += 1
        patch = build()
        self._entries[key] = patch
        self._evict()
        return patch

    def __len__(self) -> int:
        return len(self._entries)

    def info(self) -> dict[str, int]:
        """``{"size", "maxsize", "hits", "misses", "nbytes"}`` (``nbytes``: the numpy data of all entries)."""
        return {
            "size": len(self._entries),
            "maxsize": self._maxsize,
            "hits": self.hits,
            "misses": self.misses,
            "nbytes": sum(p.nbytes for p in self._entries.values()),
        }

    def clear(self) -> None:
        """Drop every entry and reset the counters."""
        self._entries.clear()
        self.hits = 0
        self.misses = 0


#: The process-wide cache used by every :class:`RandomizedEnv`.
PATCH_CACHE = ModelPatchCache(DEFAULT_CACHE_SIZE)


# ------------------------------------------------------------------------------------------ dm_control models


@functools.lru_cache(maxsize=1)
def _small_texture_assets() -> dict[str, bytes]:
    """dm_control's common assets with every builtin texture shrunk to 4x4 (textures do not affect physics)."""
    from dm_control.suite import common

    assets = dict(common.ASSETS)
    for key, xml in assets.items():
        if key.endswith(".xml"):
            assets[key] = re.sub(rb'width="\d+"(\s+)height="\d+"', rb'width="4"\1height="4"', xml)
    return assets


def _compile_small(spec: TaskSpec, params: Mapping[str, float], raise_start_height: bool) -> Any:
    """A raw ``mujoco.MjModel`` of the edited MJCF with tiny textures (equal to the full one except ``tex_*``)."""
    import mujoco

    from sb3_uduc.envs.dmc import model_xml

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", OutOfTestRangeWarning)  # bounds already warned at construction
        xml = model_xml(spec, params, raise_start_height)
    return mujoco.MjModel.from_xml_string(xml, _small_texture_assets())


def model_arrays(model: Any) -> dict[str, np.ndarray]:
    """Every numpy array field of a raw ``mujoco.MjModel`` (``body_mass``, ``geom_size``, ...).

    :param model: a ``mujoco.MjModel`` (``physics.model.ptr``)
    :return: field name -> array (views, not copies)
    """
    out: dict[str, np.ndarray] = {}
    for name in dir(model):
        if name.startswith("_"):
            continue
        value = getattr(model, name, None)
        if isinstance(value, np.ndarray):
            out[name] = value
    return out


def model_structs(model: Any) -> dict[str, Any]:
    """The scalar/array fields of ``model.opt`` and ``model.stat`` as ``{"opt.timestep": ..., ...}``.

    :param model: a ``mujoco.MjModel``
    :return: dotted name -> value (arrays copied)
    """
    out: dict[str, Any] = {}
    for struct_name in ("opt", "stat"):
        struct = getattr(model, struct_name)
        for name in dir(struct):
            if name.startswith("_"):
                continue
            value = getattr(struct, name)
            if isinstance(value, (int, float, np.ndarray)):
                out[f"{struct_name}.{name}"] = np.array(value)
    return out


def _changed(a: Any, b: Any) -> tuple[set[str], set[str]]:
    arrays_a, arrays_b = model_arrays(a), model_arrays(b)
    arrays = {
        n
        for n in arrays_a
        if arrays_a[n].shape != arrays_b[n].shape or not np.array_equal(arrays_a[n], arrays_b[n])
    }
    structs_a, structs_b = model_structs(a), model_structs(b)
    structs = {n for n in structs_a if not np.array_equal(structs_a[n], structs_b[n])}
    return arrays, structs


@dataclass(frozen=True)
class _Layout:
    """Where each parameter of a dm_control model lands in the compiled model (measured, see module docstring)."""

    recompiled: tuple[str, ...]
    #: in-place parameter -> ((field, flat indices, stock values at those indices), ...)
    masks: dict[str, tuple[tuple[str, np.ndarray, np.ndarray], ...]] = field(default_factory=dict)
    #: array fields that depend on the recompiled parameters
    geometry_fields: tuple[str, ...] = ()


@functools.lru_cache(maxsize=8)
def _layout(task_name: str, raise_start_height: bool) -> _Layout:
    from sb3_uduc.envs.specs import TASKS

    spec = TASKS[task_name]
    nominal = _compile_small(spec, {}, raise_start_height)
    recompiled = list(_RECOMPILED[spec.domain])
    masks: dict[str, tuple[tuple[str, np.ndarray, np.ndarray], ...]] = {}
    for name in spec.params:
        if name in recompiled:
            continue
        edited = _compile_small(spec, {name: _SENTINEL}, raise_start_height)
        arrays, structs = _changed(nominal, edited)
        entries = []
        exact = not structs and bool(arrays)
        for field_name in sorted(arrays):
            old = getattr(nominal, field_name).reshape(-1)
            new = getattr(edited, field_name).reshape(-1)
            idx = np.flatnonzero(old != new)
            if old.dtype.kind != "f" or not np.all(new[idx] == _SENTINEL):
                exact = False
                break
            entries.append((field_name, idx, old[idx].copy()))
        if exact:
            masks[name] = tuple(entries)
        else:  # pragma: no cover - only if a future MuJoCo derives something from damping/friction
            recompiled.append(name)
    geometry: set[str] = set()
    samples: list[dict[str, float]] = []
    for name in recompiled:
        p = spec.params[name]
        lo, hi = p.test_range
        samples += [{name: lo}, {name: hi}, {name: 0.5 * (lo + hi)}]
    samples.append({n: spec.params[n].test_range[0] for n in recompiled})
    samples.append({n: spec.params[n].test_range[1] for n in recompiled})
    for sample in samples:
        arrays, structs = _changed(nominal, _compile_small(spec, sample, raise_start_height))
        if any(
            not s.startswith("stat.") for s in structs
        ):  # pragma: no cover - opt never depends on geometry
            raise RuntimeError(f"{spec.name}: model.opt changed with {sample}: {sorted(structs)}")
        geometry |= arrays
    overlap = geometry & {f for entries in masks.values() for f, _, _ in entries}
    if overlap:  # pragma: no cover - the masks are re-applied after a patch, but this would be unexpected
        raise RuntimeError(f"{spec.name}: geometry and in-place parameters share fields {sorted(overlap)}")
    order = tuple(n for n in spec.params if n in recompiled)
    return _Layout(order, masks, tuple(sorted(geometry)))


def _build_patch(spec: TaskSpec, key: tuple[tuple[str, float], ...], raise_start_height: bool) -> _Patch:
    layout = _layout(spec.name, raise_start_height)
    model = _compile_small(spec, dict(key), raise_start_height)
    arrays = {name: np.array(getattr(model, name), copy=True) for name in layout.geometry_fields}
    stat: dict[str, Any] = {}
    for name in _STAT_FIELDS:
        value = getattr(model.stat, name)
        stat[name] = np.array(value, copy=True) if isinstance(value, np.ndarray) else float(value)
    return _Patch(arrays, stat)


class _DMCSwapper:
    """Writes a parameter set into the live model of a :class:`~sb3_uduc.envs.dmc.DMControlEnv`."""

    def __init__(self, base: Any, spec: TaskSpec, raise_start_height: bool, cache: ModelPatchCache) -> None:
        self.base = base
        self.spec = spec
        # the start-height option only matters for the walker (normalised as in dmc.build_physics)
        self.raise_start_height = bool(raise_start_height) if spec.domain == "walker" else True
        self.cache = cache
        self.layout = _layout(spec.name, self.raise_start_height)
        self._key = self._geometry_key(base.params)

    def _geometry_key(self, params: Mapping[str, float]) -> tuple[tuple[str, float], ...]:
        nominal = self.spec.params
        return tuple((n, float(params[n])) for n in self.layout.recompiled if params[n] != nominal[n].nominal)

    def apply(self, params: Mapping[str, float], drawn: Sequence[str]) -> None:
        model = self.base.physics.model.ptr
        key = self._geometry_key(params)
        inplace: Sequence[str] = drawn
        if key != self._key:
            patch = self.cache.get(
                (self.spec.domain, self.raise_start_height, key),
                lambda: _build_patch(self.spec, key, self.raise_start_height),
            )
            patch.apply(model)
            self._key = key
            inplace = tuple(self.layout.masks)  # re-apply every in-place value after a patch
        for name in inplace:
            entries = self.layout.masks.get(name)
            if entries is None:
                continue
            value = float(params[name])
            at_nominal = value == self.spec.params[name].nominal  # nominal is not edited: stock values
            for field_name, idx, stock in entries:
                np.put(getattr(model, field_name), idx, stock if at_nominal else value)
        self.base.params.update(params)


class _CartpoleSwapper:
    """Sets the pole mass/length of a :class:`~sb3_uduc.envs.cartpole.CartpoleBalanceEnv`."""

    def __init__(self, base: Any) -> None:
        self.base = base

    def apply(self, params: Mapping[str, float], drawn: Sequence[str]) -> None:
        for name in drawn:
            setattr(self.base, name, float(params[name]))


# ------------------------------------------------------------------------------------------ env


def _task_of(env: Any) -> TaskSpec:
    """The task of a built suite env (``DMControlEnv`` or ``CartpoleBalanceEnv``)."""
    from sb3_uduc.envs.specs import TASKS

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
    already from the new physics. See the module docstring for seeding, the exact in-place edits, the
    quantization of geometry parameters and the bounded patch cache.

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
            from sb3_uduc.envs import make_env

            base_env = make_env(env, **kwargs)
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
        self._swapper: _DMCSwapper | _CartpoleSwapper
        if spec.domain == "cartpole":
            self._swapper = _CartpoleSwapper(base)
        else:
            self._swapper = _DMCSwapper(base, spec, rsh, self.cache)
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

        :param seed: reseeds the parameter RNG (see the module docstring) and the base env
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
