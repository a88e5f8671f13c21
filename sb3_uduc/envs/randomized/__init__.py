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

Seeding: ``reset(seed=s)`` reseeds the parameter RNG (its own stream, independent of the task's RNG seeded
with the same ``s``) and so reproduces the whole subsequent sequence of draws; the base env is then reset with
the same ``seed``. Physics: the base env's one live ``Physics`` is edited in place (plain model fields for
damping and friction, the geometry arrays of a small recompile for lengths and sizes, attributes for the
cart-pole), so each episode's model equals a fixed-value env's array for array. Recompiled parameters are
drawn on a grid of step :data:`DEFAULT_RESOLUTION` (``resolution=`` overrides it) and their geometry patches
kept in the LRU cache :data:`PATCH_CACHE` (:data:`DEFAULT_CACHE_SIZE` entries). How and why, and what a reset
costs: docs/tasks.md, "How the randomized env works".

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
