"""The one helper for work that must not block a tick: run a callable elsewhere, poll it.

A leaf starts a job in :meth:`Worker.start`, returns RUNNING, and calls :meth:`Worker.poll`
on later ticks until the outcome is in. :meth:`Worker.cancel` (from ``terminate()``) drops
the job: a job that has not started never runs, and a running one finishes in the
background but its outcome is thrown away. A worker runs one job at a time, and it does
not start a new one while a cancelled job is still finishing, so a service never sees two
calls from the same leaf at once.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from concurrent.futures import Executor, Future, ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any, Generic, TypeVar

T = TypeVar("T")

_shared_pool: ThreadPoolExecutor | None = None
_shared_pool_lock = threading.Lock()
_SHARED_POOL_THREADS = 4
"""Threads of the process-wide pool: one per concurrently working leaf of the default tree."""


def shared_executor() -> Executor:
    """The process-wide thread pool that workers use when given no executor."""
    global _shared_pool
    with _shared_pool_lock:
        if _shared_pool is None:
            _shared_pool = ThreadPoolExecutor(
                max_workers=_SHARED_POOL_THREADS, thread_name_prefix="m4bt-worker"
            )
        return _shared_pool


class InlineExecutor(Executor):
    """Runs each submitted job at once, on the calling thread: workers finish within the tick.

    Gives a leaf's worker a deterministic outcome on the next poll: the simulator runs the
    leaves' jobs so, so that simulated time waits for them, and so do unit tests.
    """

    def submit(self, fn: Callable[..., Any], /, *args: Any, **kwargs: Any) -> Future[Any]:
        future: Future[Any] = Future()
        future.set_running_or_notify_cancel()
        try:
            future.set_result(fn(*args, **kwargs))
        except BaseException as error:
            future.set_exception(error)
        return future


@dataclass(frozen=True)
class JobOutcome(Generic[T]):
    """How a job ended: its return ``value``, or the exception it raised as ``error``."""

    value: T | None
    error: BaseException | None = None

    @property
    def ok(self) -> bool:
        return self.error is None


class Worker(Generic[T]):
    """Runs one callable at a time on an executor; the owning leaf polls it every tick."""

    def __init__(self, executor: Executor | None = None) -> None:
        self._executor = executor
        self._future: Future[T] | None = None
        self._cancelled = False

    @property
    def idle(self) -> bool:
        """True when a new job may start: none is running, and no cancelled one is finishing."""
        if self._future is None:
            return True
        if self._cancelled and self._future.done():
            self._future = None
            return True
        return False

    @property
    def busy(self) -> bool:
        """True while a job that has not been cancelled is running or waiting for its outcome to be polled."""
        return self._future is not None and not self._cancelled

    def start(self, function: Callable[..., T], *args: Any) -> None:
        """Run ``function(*args)`` on the executor; the worker must be idle."""
        if not self.idle:
            raise RuntimeError("Worker.start: a job is still running; poll() or cancel() it first")
        executor = self._executor if self._executor is not None else shared_executor()
        self._cancelled = False
        self._future = executor.submit(function, *args)

    def poll(self) -> JobOutcome[T] | None:
        """The outcome of the job once it has finished (returned once), else None."""
        future = self._future
        if future is None or self._cancelled or not future.done():
            return None
        self._future = None
        error = future.exception()
        if error is not None:
            return JobOutcome(None, error)
        return JobOutcome(future.result())

    def cancel(self) -> None:
        """Drop the current job; its outcome will never be returned."""
        if self._future is None:
            return
        if self._future.cancel() or self._future.done():
            self._future = None
        else:
            self._cancelled = True
