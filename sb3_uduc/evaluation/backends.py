"""Where sweep cells run: in-process (``serial``), a local ``spawn`` process pool (``local``) or Ray (``ray``).

Every backend runs the same function, :func:`sb3_uduc.evaluation.cells.run_cell`, and exposes the same three
operations to the driver: :meth:`Backend.submit`, :meth:`Backend.wait` (block until at least one submitted cell
is done) and :meth:`Backend.shutdown`.
"""

from __future__ import annotations

import concurrent.futures as cf
import importlib.util
import multiprocessing as mp
from collections.abc import Mapping
from typing import Any

from sb3_uduc.evaluation.cells import init_worker, run_cell

__all__ = [
    "BACKENDS",
    "RAY_MISSING",
    "Backend",
    "LocalBackend",
    "RayBackend",
    "SerialBackend",
    "check_backend",
    "make_backend",
]

#: Backend names accepted by :func:`make_backend` and ``--backend``.
BACKENDS = ("local", "ray", "serial")

#: The error of ``--backend ray`` without Ray.
RAY_MISSING = "--backend ray needs Ray: in the clone, pip install -e '.[ray]' (or pip install 'ray[default]')"


class Backend:
    """Interface of an execution backend (cells are identified by an opaque ``tag`` chosen by the driver).

    :param workers: number of cells run at the same time
    """

    #: whether training cells should return the model bytes instead of writing the file (remote workers)
    return_bytes = False

    def __init__(self, workers: int) -> None:
        if workers < 1:
            raise ValueError(f"workers must be >= 1, got {workers}")
        self.workers = workers

    @property
    def capacity(self) -> int | None:
        """How many cells the driver keeps submitted at once (``None``: all; the backend schedules them).

        :return: the count
        """
        return self.workers

    def submit(self, tag: str, payload: Mapping[str, Any], model_bytes: Any = None) -> None:
        """Start (or queue) one cell.

        :param tag: the driver's identifier of the cell (returned by :meth:`wait`)
        :param payload: the cell payload
        :param model_bytes: evaluation cells: the model, for backends with :attr:`return_bytes`
        """
        raise NotImplementedError

    def wait(self) -> list[tuple[str, dict[str, Any] | None, BaseException | None]]:
        """Block until at least one submitted cell has finished.

        :return: ``(tag, row, error)`` for every finished cell (``row`` is ``None`` when it raised)
        """
        raise NotImplementedError

    def pending(self) -> int:
        """Number of submitted cells not yet returned by :meth:`wait`.

        :return: the count
        """
        raise NotImplementedError

    def put_model(self, data: bytes) -> Any:
        """Make a model available to remote workers (identity for local backends).

        :param data: the model zip
        :return: a handle to pass as ``model_bytes``
        """
        return data

    def shutdown(self, cancel: bool = False) -> None:
        """Release the workers.

        :param cancel: drop queued cells and do not wait for running ones
        """


class SerialBackend(Backend):
    """Runs each cell in the calling process when it is collected (no parallelism; debugging and tests).

    :param workers: ignored (always 1)
    """

    def __init__(self, workers: int = 1) -> None:
        super().__init__(1)
        self._queue: list[tuple[str, Mapping[str, Any], Any]] = []

    def submit(self, tag: str, payload: Mapping[str, Any], model_bytes: Any = None) -> None:
        self._queue.append((tag, payload, model_bytes))

    def wait(self) -> list[tuple[str, dict[str, Any] | None, BaseException | None]]:
        tag, payload, model_bytes = self._queue.pop(0)
        try:
            return [(tag, run_cell(payload, model_bytes), None)]
        except Exception as exc:
            return [(tag, None, exc)]

    def pending(self) -> int:
        return len(self._queue)

    def shutdown(self, cancel: bool = False) -> None:
        self._queue.clear()


class LocalBackend(Backend):
    """A ``spawn`` process pool of ``workers`` processes, each with one torch thread.

    Two single-thread processes beat one two-thread process for SAC on 2 cores (BENCHMARKS.md, "Threads"),
    hence one thread per worker and one worker per core.

    :param workers: number of worker processes
    """

    def __init__(self, workers: int = 2) -> None:
        super().__init__(workers)
        self._pool = cf.ProcessPoolExecutor(
            max_workers=workers, mp_context=mp.get_context("spawn"), initializer=init_worker, initargs=(True,)
        )
        self._futures: dict[cf.Future, str] = {}

    def submit(self, tag: str, payload: Mapping[str, Any], model_bytes: Any = None) -> None:
        self._futures[self._pool.submit(run_cell, dict(payload), model_bytes)] = tag

    def wait(self) -> list[tuple[str, dict[str, Any] | None, BaseException | None]]:
        done, _ = cf.wait(list(self._futures), return_when=cf.FIRST_COMPLETED)
        out: list[tuple[str, dict[str, Any] | None, BaseException | None]] = []
        for fut in done:
            tag = self._futures.pop(fut)
            exc = fut.exception()
            out.append((tag, None if exc is not None else fut.result(), exc))
        return out

    def pending(self) -> int:
        return len(self._futures)

    def shutdown(self, cancel: bool = False) -> None:
        if cancel:
            # Running cells cannot be cancelled; end the worker processes instead of waiting for them.
            for proc in list(getattr(self._pool, "_processes", {}).values()):
                proc.terminate()
        self._pool.shutdown(wait=True, cancel_futures=cancel)
        self._futures.clear()


class RayBackend(Backend):
    """The same cells as Ray tasks (``num_cpus=1`` each). Needs the ``[ray]`` extra.

    Training cells return the model bytes, which the driver writes into the results folder and hands to the
    evaluation tasks through the Ray object store, so workers on other nodes need no shared filesystem.

    :param workers: CPUs of the local Ray instance started when ``address`` is ``None`` (ignored otherwise)
    :param address: address of an existing cluster (``"auto"`` or ``"ray://host:10001"``); ``None`` starts a
        local instance
    """

    return_bytes = True

    def __init__(self, workers: int = 2, address: str | None = None) -> None:
        super().__init__(workers)
        self._address = address
        try:
            import ray
        except ImportError as exc:
            raise ImportError(RAY_MISSING) from exc
        self._ray = ray
        self._owns = not ray.is_initialized()
        if self._owns:
            init_kwargs: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False}
            if address is None:
                init_kwargs["num_cpus"] = workers
            else:
                init_kwargs["address"] = address
            ray.init(**init_kwargs)
        self._remote = ray.remote(num_cpus=1, max_retries=0)(run_cell)
        self._refs: dict[Any, str] = {}

    @property
    def capacity(self) -> int | None:
        # A cluster's size is Ray's to know: hand it every cell. A local instance has `workers` CPUs.
        return None if self._address is not None else self.workers

    def put_model(self, data: bytes) -> Any:
        return self._ray.put(data)

    def submit(self, tag: str, payload: Mapping[str, Any], model_bytes: Any = None) -> None:
        self._refs[self._remote.remote(dict(payload), model_bytes)] = tag

    def wait(self) -> list[tuple[str, dict[str, Any] | None, BaseException | None]]:
        ready, _ = self._ray.wait(list(self._refs), num_returns=1)
        out: list[tuple[str, dict[str, Any] | None, BaseException | None]] = []
        for ref in ready:
            tag = self._refs.pop(ref)
            try:
                out.append((tag, self._ray.get(ref), None))
            except Exception as exc:
                out.append((tag, None, exc))
        return out

    def pending(self) -> int:
        return len(self._refs)

    def shutdown(self, cancel: bool = False) -> None:
        if cancel:
            for ref in self._refs:
                self._ray.cancel(ref, force=True)
        self._refs.clear()
        if self._owns:
            self._ray.shutdown()


def check_backend(name: str) -> None:
    """Check that a backend exists and its packages are installed, without starting it (no Ray instance).

    :param name: one of :data:`BACKENDS`
    :raises ValueError: for an unknown name
    :raises ImportError: for ``"ray"`` without Ray (:data:`RAY_MISSING`)
    """
    if name not in BACKENDS:
        raise ValueError(f"unknown backend {name!r}; valid backends: {', '.join(BACKENDS)}")
    if name == "ray" and importlib.util.find_spec("ray") is None:
        raise ImportError(RAY_MISSING)


def make_backend(name: str, workers: int = 2, ray_address: str | None = None) -> Backend:
    """Create a backend by name.

    :param name: one of :data:`BACKENDS`
    :param workers: cells run at the same time
    :param ray_address: Ray cluster address (``ray`` only)
    :return: the backend
    :raises ValueError: for an unknown name
    """
    if name == "local":
        return LocalBackend(workers)
    if name == "ray":
        return RayBackend(workers, ray_address)
    if name == "serial":
        return SerialBackend()
    raise ValueError(f"unknown backend {name!r}; valid backends: {', '.join(BACKENDS)}")
