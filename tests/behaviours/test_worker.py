"""The worker helper on a real thread pool: start, poll, errors, cancel."""

from __future__ import annotations

import threading
from concurrent.futures import ThreadPoolExecutor

import pytest

from m4bt.behaviours.worker import InlineExecutor, Worker


@pytest.fixture
def pool() -> ThreadPoolExecutor:
    with ThreadPoolExecutor(max_workers=2) as executor:
        yield executor


def test_poll_returns_the_outcome_once(pool: ThreadPoolExecutor) -> None:
    release = threading.Event()
    worker: Worker[int] = Worker(pool)
    worker.start(lambda: release.wait(5) and 42)
    assert worker.poll() is None and worker.busy and not worker.idle
    release.set()
    pool.submit(lambda: None).result()  # let the job finish
    for _ in range(100):
        outcome = worker.poll()
        if outcome is not None:
            break
        threading.Event().wait(0.01)
    assert outcome is not None and outcome.ok and outcome.value == 42
    assert worker.poll() is None and worker.idle


def test_an_exception_comes_back_as_the_outcome() -> None:
    worker: Worker[None] = Worker(InlineExecutor())

    def broken() -> None:
        raise ValueError("bad scan")

    worker.start(broken)
    outcome = worker.poll()
    assert outcome is not None and not outcome.ok and isinstance(outcome.error, ValueError)


def test_start_refuses_a_second_job(pool: ThreadPoolExecutor) -> None:
    release = threading.Event()
    worker: Worker[bool] = Worker(pool)
    worker.start(release.wait, 5)
    with pytest.raises(RuntimeError, match="still running"):
        worker.start(release.wait, 5)
    release.set()


def test_cancel_discards_a_running_job_and_waits_for_it_before_the_next(pool: ThreadPoolExecutor) -> None:
    release = threading.Event()
    started = threading.Event()
    worker: Worker[str] = Worker(pool)

    def slow() -> str:
        started.set()
        release.wait(5)
        return "late"

    worker.start(slow)
    started.wait(5)
    worker.cancel()
    assert not worker.busy
    assert not worker.idle  # the cancelled job still runs: no second call into the service
    release.set()
    for _ in range(200):
        if worker.idle:
            break
        threading.Event().wait(0.01)
    assert worker.idle
    assert worker.poll() is None  # the late outcome is never returned
    worker.start(lambda: "next")
    for _ in range(200):
        outcome = worker.poll()
        if outcome is not None:
            break
        threading.Event().wait(0.01)
    assert outcome is not None and outcome.value == "next"


def test_cancel_before_start_never_runs_the_job() -> None:
    with ThreadPoolExecutor(max_workers=1) as single:
        blocker = threading.Event()
        single.submit(blocker.wait, 5)  # occupy the only thread
        ran = []
        worker: Worker[None] = Worker(single)
        worker.start(lambda: ran.append(1))
        worker.cancel()
        assert worker.idle
        blocker.set()
    assert ran == []


def test_default_executor_is_the_shared_pool() -> None:
    worker: Worker[int] = Worker()
    worker.start(lambda: 7)
    for _ in range(200):
        outcome = worker.poll()
        if outcome is not None:
            break
        threading.Event().wait(0.01)
    assert outcome is not None and outcome.value == 7
