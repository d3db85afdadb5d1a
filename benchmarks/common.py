"""Helpers shared by the benchmark suites: timing, load and process memory."""

from __future__ import annotations

import os
import resource
import statistics
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager


def median_ms(function: Callable[[], object], repeats: int, warmup: int = 1) -> float:
    """Median wall time of ``function()`` in milliseconds over ``repeats`` calls."""
    for _ in range(warmup):
        function()
    samples = []
    for _ in range(repeats):
        start = time.perf_counter()
        function()
        samples.append((time.perf_counter() - start) * 1e3)
    return statistics.median(samples)


def peak_rss_mb() -> float:
    """Peak resident set size of this process in MiB."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


@contextmanager
def busy_process() -> Iterator[int]:
    """One other process spinning on the last CPU this process may use, for figures under load.

    Yields its pid; it is killed on exit. On a one-CPU machine it shares that CPU.
    """
    cpus = sorted(os.sched_getaffinity(0))
    spinner = subprocess.Popen([sys.executable, "-c", "while True: pass"])
    try:
        if len(cpus) > 1:
            os.sched_setaffinity(spinner.pid, {cpus[-1]})
        time.sleep(0.3)  # let it start spinning
        yield spinner.pid
    finally:
        spinner.kill()
        spinner.wait()


def interleaved_medians(functions: dict[str, Callable[[], object]], repeats: int) -> dict[str, float]:
    """Median wall time in milliseconds of each function, called in turn ``repeats`` times after
    one warm-up each, so that a change of load affects every one alike."""
    for function in functions.values():
        function()
    samples: dict[str, list[float]] = {name: [] for name in functions}
    for _ in range(repeats):
        for name, function in functions.items():
            start = time.perf_counter()
            function()
            samples[name].append((time.perf_counter() - start) * 1e3)
    return {name: statistics.median(values) for name, values in samples.items()}
