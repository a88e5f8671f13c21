"""The process-wide LRU cache of geometry patches (:data:`PATCH_CACHE`): numpy copies only, no MuJoCo model."""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from sb3_uduc.envs.specs.errors import EnvSpecError

__all__ = ["DEFAULT_CACHE_SIZE", "PATCH_CACHE", "ModelPatch", "ModelPatchCache"]

#: Default maximum number of entries of :data:`PATCH_CACHE`.
DEFAULT_CACHE_SIZE = 1024


@dataclass
class ModelPatch:
    """Geometry-dependent arrays of one compiled model (copies), to be written into a live model.

    :param arrays: ``MjModel`` field name -> array
    :param stat: ``model.stat`` field name -> value
    """

    arrays: dict[str, np.ndarray]
    stat: dict[str, Any]

    @property
    def nbytes(self) -> int:
        """Bytes of numpy data held."""
        return sum(a.nbytes for a in self.arrays.values()) + sum(
            np.asarray(v).nbytes for v in self.stat.values()
        )

    def apply(self, model: Any) -> None:
        """Copy the arrays and ``stat`` values into a model, in place.

        :param model: a raw ``mujoco.MjModel`` (``physics.model.ptr``)
        """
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
        self._entries: OrderedDict[Any, ModelPatch] = OrderedDict()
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

    def get(self, key: Any, build: Callable[[], ModelPatch]) -> ModelPatch:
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
