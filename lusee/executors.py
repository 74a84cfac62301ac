"""Pluggable executors for trade studies: serial, local processes, or Dask.

Every executor has one method, ``map(fn, items) -> list``: it applies ``fn``
to every item and returns the results in the order of ``items``. With
``broadcast=obj`` every call is ``fn(item, obj)``, and ``obj`` (e.g. a
lookup table of 10 MB) travels to each worker once, not with every task:
Dask scatters it to every worker (``Client.scatter(broadcast=True)``), the
local pool hands it to each worker process once through the pool's
initializer (a new pool per broadcast object), the serial executor passes
it as is. ``progress`` (a callable) is called with 1 as each task finishes.
A failure
is re-raised as :class:`TaskError`, which names the failing item (its
``label`` if it has one) and chains the original exception. Executors are
context managers; leaving the ``with`` block shuts the workers down.

* ``serial``: a plain loop in this process (for debugging and profiling).
* ``local``: :class:`concurrent.futures.ProcessPoolExecutor` with the
  ``spawn`` start method (safe with threads, embree and BLAS pools). ``fn``
  must be a module-level function and the items must be picklable.
* ``dask``: a :class:`distributed.Client` connected to ``scheduler`` (an
  address such as ``tcp://host:8786``; an unreachable one is an
  :class:`~lusee_geom.errors.InputError` after :data:`CONNECT_TIMEOUT_S`), or,
  with no address, to an in-process ``LocalCluster(processes=False)`` bound to
  127.0.0.1 with the dashboard off (threads in this process: no pickling, the
  same numbers as the other executors). ``distributed`` is imported only here.

The cases of a trade are pure functions of their inputs, so the three give
bit-identical results.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable
from typing import Any, Literal

__all__ = [
    "DaskExecutor",
    "Executor",
    "LocalExecutor",
    "SerialExecutor",
    "TaskError",
    "get_executor",
]

EXECUTOR_KINDS = ("local", "dask", "serial")

#: Seconds to wait for a remote Dask scheduler before giving up.
CONNECT_TIMEOUT_S: float = 8.0


class TaskError(RuntimeError):
    """A task of :meth:`Executor.map` failed; ``item`` and ``index`` say which."""

    def __init__(self, index: int, item: Any, exc: BaseException) -> None:
        self.index = index
        self.item = item
        self.label = _label(item)
        super().__init__(f"task {index} ({self.label}) failed: {type(exc).__name__}: {exc}")


def _label(item: Any) -> str:
    label = getattr(item, "label", None)
    if label is None and isinstance(item, dict):
        label = item.get("label")
    if label is not None:
        return str(label)
    text = repr(item)
    return text if len(text) <= 200 else text[:197] + "..."


class Executor:
    """Base class: ``map`` plus context-manager shutdown."""

    kind = "base"

    def map(
        self,
        fn: Callable[..., Any],
        items: Iterable[Any],
        *,
        broadcast: Any = None,
        progress: Callable[[int], Any] | None = None,
    ) -> list[Any]:
        """``[fn(item) for item in items]`` (``fn(item, broadcast)`` with ``broadcast``),
        in item order; a failure is a :class:`TaskError` naming the item."""
        raise NotImplementedError

    def close(self) -> None:
        """Release the workers (idempotent)."""

    def __enter__(self) -> Executor:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"{type(self).__name__}()"


class SerialExecutor(Executor):
    """Run every task in this process, in order."""

    kind = "serial"

    def map(
        self,
        fn: Callable[..., Any],
        items: Iterable[Any],
        *,
        broadcast: Any = None,
        progress: Callable[[int], Any] | None = None,
    ) -> list[Any]:
        extra = () if broadcast is None else (broadcast,)
        out = []
        for i, item in enumerate(items):
            try:
                out.append(fn(item, *extra))
            except Exception as exc:
                raise TaskError(i, item, exc) from exc
            if progress is not None:
                progress(1)
        return out


def _results(
    items: list[Any], futures: list[Any], progress: Callable[[int], Any] | None = None
) -> list[Any]:
    """The futures' results in item order; the first failure as a :class:`TaskError`."""
    out = []
    for i, (item, fut) in enumerate(zip(items, futures, strict=True)):
        try:
            out.append(fut.result())
        except Exception as exc:
            raise TaskError(i, item, exc) from exc
        if progress is not None:
            progress(1)
    return out


#: The object a local worker process received once (:class:`LocalExecutor`).
_WORKER_BROADCAST: Any = None


def _set_worker_broadcast(obj: Any) -> None:
    global _WORKER_BROADCAST
    _WORKER_BROADCAST = obj


def _call_with_broadcast(fn: Callable[..., Any], item: Any) -> Any:
    return fn(item, _WORKER_BROADCAST)


class LocalExecutor(Executor):
    """A spawn-based process pool on this machine (``workers`` default: CPU count)."""

    kind = "local"

    def __init__(self, workers: int | None = None) -> None:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        self.workers = workers or os.cpu_count() or 1
        self._new_pool = lambda *init: ProcessPoolExecutor(
            max_workers=self.workers,
            mp_context=multiprocessing.get_context("spawn"),
            initializer=_set_worker_broadcast if init else None,
            initargs=init,
        )
        self._pool: Any = self._new_pool()
        self._closed = False

    def map(
        self,
        fn: Callable[..., Any],
        items: Iterable[Any],
        *,
        broadcast: Any = None,
        progress: Callable[[int], Any] | None = None,
    ) -> list[Any]:
        if self._closed:
            raise RuntimeError("executor is closed")
        items = list(items)
        pool = self._pool
        if broadcast is not None:
            # a pool of its own, whose workers receive the object once at start-up
            pool = self._new_pool(broadcast)
        try:
            if broadcast is None:
                futures = [pool.submit(fn, item) for item in items]
            else:
                futures = [pool.submit(_call_with_broadcast, fn, item) for item in items]
            try:
                return _results(items, futures, progress)
            except BaseException:
                for fut in futures:
                    fut.cancel()
                raise
        finally:
            if pool is not self._pool:
                pool.shutdown(wait=True, cancel_futures=True)

    def close(self) -> None:
        self._closed = True
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None

    def __repr__(self) -> str:
        return f"LocalExecutor(workers={self.workers})"


class DaskExecutor(Executor):
    """A Dask ``distributed`` client: to ``scheduler``, or to an in-process cluster."""

    kind = "dask"

    def __init__(self, scheduler: str | None = None, workers: int | None = None) -> None:
        from distributed import Client, LocalCluster

        self.scheduler = scheduler
        self._cluster: Any = None
        if scheduler:
            try:
                self._client: Any = Client(scheduler, timeout=f"{CONNECT_TIMEOUT_S}s")
            except (OSError, ValueError, TypeError) as exc:
                from lusee_geom.errors import InputError

                raise InputError(
                    f"cannot reach the Dask scheduler {scheduler!r} within "
                    f"{CONNECT_TIMEOUT_S:g} s ({type(exc).__name__}: "
                    f"{' '.join(str(exc).split())[:200]}); expected a running scheduler "
                    "address such as tcp://host:8786",
                    source="--scheduler",
                ) from None
        else:
            # no dashboard, and the HTTP endpoints Dask always opens (health, info) on
            # 127.0.0.1 only: nothing listens on other interfaces (comms are in-process)
            self._cluster = LocalCluster(
                processes=False,
                n_workers=1,
                threads_per_worker=workers or os.cpu_count() or 1,
                dashboard_address=None,
                scheduler_kwargs={"dashboard_address": "127.0.0.1:0"},
                worker_dashboard_address="127.0.0.1:0",
            )
            self._client = Client(self._cluster)

    @property
    def client(self) -> Any:
        """The :class:`distributed.Client`."""
        return self._client

    def map(
        self,
        fn: Callable[..., Any],
        items: Iterable[Any],
        *,
        broadcast: Any = None,
        progress: Callable[[int], Any] | None = None,
    ) -> list[Any]:
        if self._client is None:
            raise RuntimeError("executor is closed")
        items = list(items)
        if not items:
            return []
        import warnings

        extra: list[Any] = []
        if broadcast is not None:
            # one copy on every worker; the tasks name it by its future
            extra = [self._client.scatter(broadcast, broadcast=True, hash=False)]
        # pure=False: never merge equal-looking tasks; every item is run once, by position.
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message="Sending large graph")
            futures = self._client.map(fn, items, *[[e] * len(items) for e in extra], pure=False)
        try:
            return _results(items, futures, progress)
        finally:
            self._client.cancel(futures)
            if extra:
                self._client.cancel(extra)

    def close(self) -> None:
        if self._client is not None:
            self._client.close()
            self._client = None
        if self._cluster is not None:
            self._cluster.close()
            self._cluster = None

    def __repr__(self) -> str:
        where = self.scheduler or "in-process LocalCluster"
        return f"DaskExecutor({where})"


def get_executor(
    kind: Literal["local", "dask", "serial"] = "local",
    *,
    scheduler: str | None = None,
    workers: int | None = None,
) -> Executor:
    """Make an executor.

    Parameters
    ----------
    kind : {"local", "dask", "serial"}
    scheduler : str, optional
        Dask scheduler address (``kind="dask"`` only); None starts an
        in-process ``LocalCluster(processes=False)``.
    workers : int, optional
        Worker processes (local) or threads (in-process Dask); default the
        CPU count. Ignored by ``serial`` and by a remote scheduler.

    Raises
    ------
    lusee_geom.errors.InputError
        Unknown kind, a scheduler for a non-Dask executor, or workers < 1.
    """
    from lusee_geom.errors import InputError

    if kind not in EXECUTOR_KINDS:
        raise InputError(
            f"expected one of {', '.join(EXECUTOR_KINDS)}, got {kind!r}", field="executor"
        )
    if scheduler and kind != "dask":
        raise InputError(
            f"a scheduler address needs the dask executor, got executor {kind!r}",
            field="scheduler",
        )
    if workers is not None and (isinstance(workers, bool) or int(workers) < 1):
        raise InputError(
            f"expected a positive number of workers, got {workers!r}", field="workers"
        )
    if kind == "serial":
        return SerialExecutor()
    if kind == "local":
        return LocalExecutor(workers)
    return DaskExecutor(scheduler, workers)
