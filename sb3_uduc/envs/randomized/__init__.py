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

Modules: :mod:`~sb3_uduc.envs.randomized.ranges` (:class:`RandomRange`, :func:`parse_randomize`),
:mod:`~sb3_uduc.envs.randomized.patch_cache` (:class:`ModelPatchCache`, :data:`PATCH_CACHE`),
:mod:`~sb3_uduc.envs.randomized.model_patching` (the measured model layouts, geometry patches and the
swappers that write parameters into a live env) and :mod:`~sb3_uduc.envs.randomized.randomized_env`
(:class:`RandomizedEnv`).
"""

from __future__ import annotations

from sb3_uduc.envs.randomized.model_patching import model_arrays, model_structs
from sb3_uduc.envs.randomized.patch_cache import DEFAULT_CACHE_SIZE, PATCH_CACHE, ModelPatchCache
from sb3_uduc.envs.randomized.randomized_env import RandomizedEnv
from sb3_uduc.envs.randomized.ranges import DEFAULT_RESOLUTION, DISTRIBUTIONS, RandomRange, parse_randomize

__all__ = [
    "DEFAULT_CACHE_SIZE",
    "DEFAULT_RESOLUTION",
    "DISTRIBUTIONS",
    "PATCH_CACHE",
    "ModelPatchCache",
    "RandomRange",
    "RandomizedEnv",
    "model_arrays",
    "model_structs",
    "parse_randomize",
]
