"""The MuJoCo side of domain randomization: where each parameter lands in a compiled model (measured once per
model), geometry patches from small recompiles, and the swappers that write a parameter set into a live env."""

from __future__ import annotations

import functools
import re
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from sb3_uduc.envs.randomized.patch_cache import ModelPatch, ModelPatchCache
from sb3_uduc.envs.randomized.ranges import RECOMPILED
from sb3_uduc.envs.specs.errors import OutOfTestRangeWarning
from sb3_uduc.envs.specs.task_spec import TaskSpec

__all__ = ["CartpoleSwapper", "DMCSwapper", "model_arrays", "model_structs"]

#: Value used to locate the model entries of an in-place parameter (differs from every stock value).
_SENTINEL = 0.4321

#: ``model.stat`` fields (all compile-derived); always copied with a geometry patch.
_STAT_FIELDS = ("meaninertia", "meanmass", "meansize", "extent", "center")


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
    """Where each parameter of a dm_control model lands in the compiled model (measured once per model; how:
    docs/tasks.md, "How the randomized env works")."""

    recompiled: tuple[str, ...]
    #: in-place parameter -> ((field, flat indices, stock values at those indices), ...)
    masks: dict[str, tuple[tuple[str, np.ndarray, np.ndarray], ...]] = field(default_factory=dict)
    #: array fields that depend on the recompiled parameters
    geometry_fields: tuple[str, ...] = ()


@functools.lru_cache(maxsize=8)
def _layout(task_name: str, raise_start_height: bool) -> _Layout:
    from sb3_uduc.envs.specs.tasks import TASKS

    spec = TASKS[task_name]
    nominal = _compile_small(spec, {}, raise_start_height)
    recompiled = list(RECOMPILED[spec.domain])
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


def _build_patch(spec: TaskSpec, key: tuple[tuple[str, float], ...], raise_start_height: bool) -> ModelPatch:
    layout = _layout(spec.name, raise_start_height)
    model = _compile_small(spec, dict(key), raise_start_height)
    arrays = {name: np.array(getattr(model, name), copy=True) for name in layout.geometry_fields}
    stat: dict[str, Any] = {}
    for name in _STAT_FIELDS:
        value = getattr(model.stat, name)
        stat[name] = np.array(value, copy=True) if isinstance(value, np.ndarray) else float(value)
    return ModelPatch(arrays, stat)


class DMCSwapper:
    """Writes a parameter set into the live model of a :class:`~sb3_uduc.envs.dmc.DMControlEnv`.

    :param base: the unwrapped env
    :param spec: its task
    :param raise_start_height: the walker's start-height option (see :class:`~sb3_uduc.envs.dmc.DMControlEnv`)
    :param cache: the patch cache to take geometry patches from
    """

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
        """Write ``params`` into the live model: a geometry patch when the recompiled values changed, then the
        in-place values.

        :param params: every parameter of the task, full name -> value
        :param drawn: the randomized parameters (their in-place values are rewritten)
        """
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


class CartpoleSwapper:
    """Sets the pole mass/length of a :class:`~sb3_uduc.envs.cartpole.CartpoleBalanceEnv`.

    :param base: the unwrapped env
    """

    def __init__(self, base: Any) -> None:
        self.base = base

    def apply(self, params: Mapping[str, float], drawn: Sequence[str]) -> None:
        """Set the randomized attributes.

        :param params: every parameter of the task, full name -> value
        :param drawn: the randomized parameters
        """
        for name in drawn:
            setattr(self.base, name, float(params[name]))
