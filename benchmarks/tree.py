"""Default mission tree: load + validate time, and the cost of one tick with substituted leaves.

``tick_us`` is the median time of one executive tick (tree tick, status-transition and
blackboard-change recording) of ``trees/default.yaml`` with every leaf replaced by a
scripted leaf that drives along (no detector fires), so the figure is the tree's own
overhead, not the services'. ``tick_bare_us`` is the same tree ticked without recording.
``load_ms`` is the median time to load, check and build the default tree with its real
leaves (after one warm-up load; imports excluded). ``tick_p99_us`` shows scheduling noise.

``monitor_tick_overhead_us`` is what the Groot2 live monitor adds to a tick while a client
polls it (statuses at 50 Hz, the blackboard at 10 Hz, as a protocol client in a thread): the
median tick with the monitor's ``on_tick`` minus the median without, over interleaved blocks
of ticks so that both see the same load. ``monitor_requests`` counts the requests answered.
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path
from typing import Any

import py_trees

from benchmarks.common import median_ms
from m4bt.behaviours.services import LeafContext
from m4bt.clock import ManualClock
from m4bt.executive import GOALS_KEY, EventLog, TreeRunner
from m4bt.testing import FAILURE, RUNNING, SUCCESS, Script, script, substitution
from m4bt.tree import load_tree, placeholder_leaf

TREE = Path(__file__).parents[1] / "trees" / "default.yaml"
GOALS = ((4.0, 0.0), (4.0, 3.0))


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--ticks", type=int, default=3000, help="ticks timed for tick_us (default 3000)")
    parser.add_argument("--loads", type=int, default=20, help="loads timed for load_ms (default 20)")


def driving_scripts() -> dict[str, Script]:
    """Every leaf of the default tree scripted: perceiving, following a path, nothing wrong."""
    return {
        "ReadOdometry": script(SUCCESS),
        "UpdatePerception": script(RUNNING, SUCCESS),
        "AllGoalsReached": script(FAILURE),
        "NextGoal": script(SUCCESS),
        "*Detector": script(FAILURE),
        "AerialCheaper": script(FAILURE),
        "ComputeGroundPath": script(SUCCESS),
        "FollowPath": script(RUNNING),
        "GoalReached": script(FAILURE),
        "StopRobot": script(SUCCESS),
        "TransformTo": script(SUCCESS),
        "FlyTo": script(SUCCESS),
        "ResetDetectors": script(SUCCESS),
    }


def _tick_samples_us(ticks: int, record: bool) -> list[float]:
    py_trees.blackboard.Blackboard.clear()
    clock = ManualClock()
    override, _ = substitution(driving_scripts())
    tree = load_tree(
        TREE, context=LeafContext(clock=clock), clock=clock, leaf_override=override, supplied_keys=[GOALS_KEY]
    )
    runner = TreeRunner(tree.root, EventLog(clock), tree.blackboard_keys, {GOALS_KEY: GOALS})
    runner.start()
    step_s = 0.1
    samples = []
    for _ in range(ticks):
        start = time.perf_counter()
        if record:
            runner.tick()
        else:
            tree.root.tick_once()
        samples.append((time.perf_counter() - start) * 1e6)
        clock.advance(step_s)
    return samples


def _monitor_overhead(ticks: int) -> tuple[float, int]:
    """(median monitored tick - median plain tick in µs, requests answered), a client polling."""
    import struct
    import threading

    import zmq

    from m4bt.config import ObserveConfig
    from m4bt.observe.groot2 import Groot2Monitor

    py_trees.blackboard.Blackboard.clear()
    clock = ManualClock()
    override, _ = substitution(driving_scripts())
    tree = load_tree(
        TREE, context=LeafContext(clock=clock), clock=clock, leaf_override=override, supplied_keys=[GOALS_KEY]
    )
    runner = TreeRunner(tree.root, EventLog(clock), tree.blackboard_keys, {GOALS_KEY: GOALS})
    runner.start()
    monitor = Groot2Monitor(0, clock, ObserveConfig(), 0)
    monitor.on_start(runner)
    polling = threading.Event()
    polling.set()

    def poll() -> None:
        context = zmq.Context()
        socket = context.socket(zmq.REQ)
        socket.setsockopt(zmq.RCVTIMEO, 2000)
        socket.connect(f"tcp://127.0.0.1:{monitor.port}")
        count = 0
        while polling.is_set():
            count += 1
            socket.send_multipart([struct.pack("<BBI", 2, ord("S"), count)])
            socket.recv_multipart()
            if count % 5 == 0:
                socket.send_multipart([struct.pack("<BBI", 2, ord("B"), count), b"MainTree"])
                socket.recv_multipart()
            time.sleep(0.02)
        context.destroy(linger=0)

    client = threading.Thread(target=poll, daemon=True)
    client.start()
    plain: list[float] = []
    monitored: list[float] = []
    block = max(1, min(100, ticks // 10))
    try:
        for index in range(2 * max(1, ticks // block)):
            with_monitor = index % 2 == 1
            for _ in range(block):
                start = time.perf_counter()
                runner.tick()
                if with_monitor:
                    monitor.on_tick(runner)
                (monitored if with_monitor else plain).append((time.perf_counter() - start) * 1e6)
                clock.advance(0.1)
    finally:
        polling.clear()
        client.join(timeout=5)
        monitor.close()
    return statistics.median(monitored) - statistics.median(plain), monitor.requests


def run(args: argparse.Namespace) -> dict[str, Any]:
    def load() -> None:
        clock = ManualClock()
        load_tree(TREE, context=LeafContext(clock=clock), clock=clock, supplied_keys=[GOALS_KEY])

    load_ms = median_ms(load, repeats=args.loads)
    recorded = _tick_samples_us(args.ticks, record=True)
    bare = _tick_samples_us(args.ticks, record=False)
    overhead_us, requests = _monitor_overhead(args.ticks)
    return {
        "monitor_tick_overhead_us": round(overhead_us, 1),
        "monitor_requests": requests,
        "tick_us": round(statistics.median(recorded), 1),
        "tick_p99_us": round(statistics.quantiles(recorded, n=100)[98], 1),
        "tick_bare_us": round(statistics.median(bare), 1),
        "load_ms": round(load_ms, 2),
        "ticks": args.ticks,
        "tree_nodes": len(load_tree(TREE, leaf_override=placeholder_leaf, supplied_keys=[GOALS_KEY]).nodes),
    }
