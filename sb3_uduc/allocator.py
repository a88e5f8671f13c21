"""Keep freed CPU memory in the process: glibc ``malloc`` settings for PyTorch training on the CPU.

PyTorch's CPU tensors come straight from ``malloc``. Every training step of the ensemble allocates and frees the
same few megabytes of activations and gradients, and with glibc's defaults the freed memory goes back to the
kernel (the heap top is trimmed; blocks above the dynamic mmap threshold are unmapped), so the next step takes a
page fault on every 4 KiB page it touches again: a noticeable share of a small ensemble step on the CPU
(measured: BENCHMARKS.md, "Dynamics ensemble", *malloc tuned*).

:func:`tune_malloc` raises the trim and mmap thresholds with ``mallopt`` so that freed memory is kept for
reuse, as PyTorch's CUDA caching allocator does on GPUs (the usual CPU advice is to preload jemalloc or
tcmalloc, which this avoids). The cost is that the process keeps up to ``trim_threshold`` bytes of free heap.
The settings are process-wide, so the library never applies them on import: the command-line tools
(``python -m sb3_uduc ...``, the sweep's worker processes) call :func:`tune_malloc_from_env`, which the
environment variable ``SB3_UDUC_TUNE_MALLOC=0`` turns off, and library users may call :func:`tune_malloc`
themselves.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os

#: ``mallopt`` parameter numbers from glibc's ``<malloc.h>``.
M_TRIM_THRESHOLD = -1
M_TOP_PAD = -2
M_MMAP_THRESHOLD = -3
#: glibc's upper limit for ``M_MMAP_THRESHOLD`` on 64-bit systems (``4 MiB * sizeof(long)``).
MAX_MMAP_THRESHOLD = 32 * 1024 * 1024

#: Environment variable read by :func:`tune_malloc_from_env` (``"0"``, ``"false"``, ``"no"``, ``"off"``: off).
ENV_VAR = "SB3_UDUC_TUNE_MALLOC"

_applied: dict[str, int] | None = None


def _glibc() -> ctypes.CDLL | None:
    name = ctypes.util.find_library("c")
    if name is None:
        return None
    try:
        libc = ctypes.CDLL(name)
    except OSError:
        return None
    if not hasattr(libc, "gnu_get_libc_version") or not hasattr(libc, "mallopt"):
        return None  # musl, macOS, Windows: nothing to tune here
    return libc


def tune_malloc(
    trim_threshold: int = 1 << 30,
    mmap_threshold: int = MAX_MMAP_THRESHOLD,
    top_pad: int = 64 << 20,
) -> bool:
    """Make glibc keep freed memory for reuse instead of returning it to the kernel (process-wide).

    :param trim_threshold: free bytes at the top of the heap before ``malloc`` returns memory to the kernel
        (``M_TRIM_THRESHOLD``; glibc's default is 128 KiB, adjusted upwards at run time).
    :param mmap_threshold: allocations at least this large get their own ``mmap`` (unmapped again on free);
        ``M_MMAP_THRESHOLD``, at most :data:`MAX_MMAP_THRESHOLD` (32 MiB).
    :param top_pad: extra bytes requested from the kernel whenever the heap grows (``M_TOP_PAD``).
    :return: True if the settings were applied; False where the C library is not glibc (nothing changed).
    """
    global _applied
    for name, value in (("trim_threshold", trim_threshold), ("top_pad", top_pad)):
        if int(value) != value or value < 0:
            raise ValueError(f"{name} must be a non-negative integer, got {value!r}")
    if int(mmap_threshold) != mmap_threshold or not 0 < mmap_threshold <= MAX_MMAP_THRESHOLD:
        raise ValueError(
            f"mmap_threshold must be an integer in (0, {MAX_MMAP_THRESHOLD}] (glibc's limit), got {mmap_threshold!r}"
        )
    libc = _glibc()
    if libc is None:
        return False
    settings = {M_TRIM_THRESHOLD: trim_threshold, M_MMAP_THRESHOLD: mmap_threshold, M_TOP_PAD: top_pad}
    ok = all(
        libc.mallopt(ctypes.c_int(param), ctypes.c_int(int(value))) == 1 for param, value in settings.items()
    )
    if ok:
        _applied = {"trim_threshold": trim_threshold, "mmap_threshold": mmap_threshold, "top_pad": top_pad}
    return ok


def tune_malloc_from_env() -> bool:
    """Call :func:`tune_malloc` with its defaults unless ``SB3_UDUC_TUNE_MALLOC`` says no.

    :return: whether the settings were applied.
    """
    if os.environ.get(ENV_VAR, "1").strip().lower() in ("0", "false", "no", "off"):
        return False
    return tune_malloc()


def applied_settings() -> dict[str, int] | None:
    """The settings of the last successful :func:`tune_malloc` in this process (None if never applied).

    :return: a dict with ``trim_threshold``, ``mmap_threshold`` and ``top_pad``, or None.
    """
    return None if _applied is None else dict(_applied)
