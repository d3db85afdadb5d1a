"""ROS 2 tests on real DDS, kept on this machine.

Before any test module imports rclpy, this file gives the session m4bt's local DDS
environment: localhost discovery, Fast DDS over shared memory only, a fresh ROS_HOME and
a domain id of its own (from the pid), which peer processes inherit. At the end of the
session it removes the ROS_HOME and the Fast DDS shared-memory files that the session
left behind (only those created during the session and held by no live process).
Every test here carries the ``ros`` marker. Without ROS 2 installed, none is collected.
"""

from __future__ import annotations

import importlib.util
import os
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parents[2]
PEER_SCRIPT = Path(__file__).resolve().parent / "ros_peer.py"
ROS_TEST_TIMEOUT_S = 60
"""pytest-timeout bound of each ROS test (they take seconds)."""

_missing = [
    name
    for name in ("rclpy", "nav_msgs", "sensor_msgs", "geometry_msgs")
    if not importlib.util.find_spec(name)
]
if _missing:
    collect_ignore_glob = ["test_*.py"]
else:
    from m4bt.ros.environment import dds_environment, fastdds_shm_entries, session_domain_id

    SHM_BEFORE_SESSION = fastdds_shm_entries()
    SESSION_ENVIRONMENT = dds_environment(domain_id=session_domain_id())
    SESSION_ENVIRONMENT.apply()


def pytest_terminal_summary(terminalreporter: pytest.TerminalReporter) -> None:
    if _missing:
        terminalreporter.write_line(f"ROS 2 tests (tests/ros) not collected: {', '.join(_missing)} missing")


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    here = Path(__file__).resolve().parent
    for item in items:
        if here in Path(str(item.fspath)).resolve().parents:
            item.add_marker(pytest.mark.ros)
            if item.get_closest_marker("timeout") is None:  # a test that builds may give its own
                item.add_marker(pytest.mark.timeout(ROS_TEST_TIMEOUT_S))


def pytest_sessionfinish() -> None:
    if _missing:
        return
    from m4bt.ros.environment import remove_abandoned_fastdds_files

    remove_abandoned_fastdds_files(fastdds_shm_entries() - SHM_BEFORE_SESSION)
    shutil.rmtree(SESSION_ENVIRONMENT.ros_home, ignore_errors=True)


def wait_until(predicate: Callable[[], bool], timeout_s: float, what: str | Callable[[], str]) -> None:
    """Poll ``predicate`` every 10 ms; fail the test naming ``what`` after ``timeout_s``.

    ``what`` may be a function, called on timeout (to describe the state at that moment).
    """
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            pytest.fail(
                f"timed out after {timeout_s} s waiting for {what if isinstance(what, str) else what()}"
            )
        time.sleep(0.01)


@pytest.fixture
def wait_for() -> Callable[[Callable[[], bool], float, str | Callable[[], str]], None]:
    """``wait_for(predicate, timeout_s, what)``: a bounded wait that fails the test on timeout."""
    return wait_until


class NodeProcess:
    """A process started by :func:`start_m4bt`: the ``Popen`` and the file with its output."""

    def __init__(self, process: subprocess.Popen[bytes], log_path: Path) -> None:
        self.process = process
        self.log_path = log_path

    def output(self) -> str:
        """What the process printed so far (stdout and stderr), for a failing assertion's message."""
        return self.log_path.read_text(errors="replace") if self.log_path.exists() else ""


def child_environment() -> dict[str, str]:
    """The session's DDS environment, with this checkout first on PYTHONPATH."""
    environment = SESSION_ENVIRONMENT.for_child()
    python_path = environment.get("PYTHONPATH")
    environment["PYTHONPATH"] = f"{REPO_ROOT}{os.pathsep}{python_path}" if python_path else str(REPO_ROOT)
    return environment


def stop_process(process: subprocess.Popen[bytes]) -> None:
    """SIGTERM, 5 s to exit, then SIGKILL."""
    if process.poll() is None:
        process.send_signal(signal.SIGTERM)
        try:
            process.wait(timeout=5.0)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait(timeout=5.0)


@pytest.fixture
def start_m4bt(tmp_path: Path) -> Iterator[Callable[..., NodeProcess]]:
    """Start ``python -m m4bt ARGS...`` in the session's DDS environment; stopped at teardown.

    Its output goes to a log file in ``tmp_path`` (a pipe nobody reads could block it).
    Teardown sends SIGTERM, waits 5 s, then SIGKILLs; only processes started here.
    """
    started: list[NodeProcess] = []

    def start(*arguments: str) -> NodeProcess:
        log_path = tmp_path / f"{len(started)}-{'-'.join(arguments[:2])}.log"
        with log_path.open("wb") as log:
            process = subprocess.Popen(
                [sys.executable, "-m", "m4bt", *arguments],
                env=child_environment(),
                cwd=REPO_ROOT,
                stdout=log,
                stderr=subprocess.STDOUT,
            )
        started.append(NodeProcess(process, log_path))
        return started[-1]

    yield start
    for node in started:
        stop_process(node.process)


@pytest.fixture
def start_peer() -> Iterator[Callable[..., subprocess.Popen[bytes]]]:
    """Start ``ros_peer.py`` with arguments in the session's DDS environment; stopped at teardown.

    Teardown sends SIGTERM, waits 5 s, then SIGKILLs; only processes started here.
    """
    started: list[subprocess.Popen[bytes]] = []

    def start(*arguments: str) -> subprocess.Popen[bytes]:
        process = subprocess.Popen(
            [sys.executable, str(PEER_SCRIPT), *arguments],
            env=child_environment(),
            cwd=REPO_ROOT,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
        )
        started.append(process)
        return process

    yield start
    for process in started:
        stop_process(process)
        if process.stdout is not None:
            process.stdout.close()
