"""Default mission tree: load + validate time, and the cost of one tick with substituted leaves.

``tick_us`` is the median time of one executive tick (tree tick, status-transition and
blackboard-change recording) of ``trees/default.yaml`` with every leaf replaced by a
scripted leaf that drives along (no detector fires), so the figure is the tree's own
overhead, not the services'. ``tick_bare_us`` is the same tree ticked without recording.
``tick_conditions_us`` is ``tick_us`` with a ``_skipIf`` condition script on every node.
``load_ms`` is the median time to load, check and build the default tree with its real
leaves (after one warm-up load; imports excluded); ``load_xml_ms`` the same for the tree
converted to BehaviorTree.CPP XML. ``script_eval_us`` is the median time of one evaluation of
a condition with three comparisons, ``&&`` and ``||`` (per condition, in microseconds).
``tick_p99_us`` shows scheduling noise.

``monitor_tick_overhead_us`` is what the Groot2 live monitor adds to a tick while a client
polls it (statuses at 50 Hz, the blackboard at 10 Hz, as a protocol client in a thread): the
median tick with the monitor's ``on_tick`` minus the median without, over interleaved blocks
of ticks so that both see the same load. ``monitor_requests`` counts the requests answered.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

import py_trees
import yaml

from benchmarks.common import median_ms
from m4bt.behaviours.services import LeafContext
from m4bt.clock import ManualClock
from m4bt.executive.events import EventLog
from m4bt.executive.mission import GOALS_KEY
from m4bt.executive.runner import TreeRunner
from m4bt.testing import FAILURE, RUNNING, SUCCESS, Script, script, substitution
from m4bt.tree import load_tree, placeholder_leaf
from m4bt.tree.script import compile_script
from m4bt.tree.xml_export import tree_to_xml, tree_to_yaml
from m4bt.types import Mode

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


SKIP_KEY = "/bench_skip"
"""The key that the ``_skipIf`` of every node reads in the conditioned tree (always false)."""


def _with_conditions(node: dict[str, Any]) -> None:
    """Add ``_skipIf`` to every node of an exported tree (a plain YAML structure), in place."""
    node["_skipIf"] = "@bench_skip"
    for child in [*node.get("children", []), node.get("child"), node.get("condition")]:
        if isinstance(child, dict):
            _with_conditions(child)


def conditioned_tree(folder: Path) -> Path:
    """The default tree with a condition on every node, written to ``folder``."""
    data = yaml.safe_load(tree_to_yaml(load_tree(TREE, leaf_override=placeholder_leaf, check_reads=False)))
    _with_conditions(data["root"])
    data["inputs"][SKIP_KEY.lstrip("/")] = "always false: the condition every node checks"
    path = folder / "default_conditioned.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False), encoding="utf-8")
    return path


def _tick_samples_us(ticks: int, record: bool, tree_file: Path = TREE) -> list[float]:
    py_trees.blackboard.Blackboard.clear()
    clock = ManualClock()
    override, _ = substitution(driving_scripts())
    tree = load_tree(
        tree_file,
        context=LeafContext(clock=clock),
        clock=clock,
        leaf_override=override,
        supplied_keys=[GOALS_KEY],
    )
    initial = tree.initial_values({GOALS_KEY: GOALS, SKIP_KEY: False})
    runner = TreeRunner(tree.root, EventLog(clock), tree.blackboard_keys, initial)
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


def script_eval_samples_us(evaluations: int) -> list[float]:
    """Per-evaluation times of a typical condition, in batches of 100 (timer resolution)."""
    condition = compile_script("battery > 0.2 && mode == GROUND || retries < 3", allow_assignment=False)
    storage = {"/battery": 0.5, "/mode": Mode.AERIAL, "/retries": 1}
    samples = []
    for _ in range(max(1, evaluations // 100)):
        start = time.perf_counter()
        for _ in range(100):
            condition.truth(storage)
        samples.append((time.perf_counter() - start) * 1e6 / 100)
    return samples


def run(args: argparse.Namespace) -> dict[str, Any]:
    def load(tree_file: Path) -> None:
        clock = ManualClock()
        load_tree(tree_file, context=LeafContext(clock=clock), clock=clock, supplied_keys=[GOALS_KEY])

    with tempfile.TemporaryDirectory() as folder:
        xml_file = Path(folder) / "default.xml"
        xml_file.write_text(tree_to_xml(load_tree(TREE, leaf_override=placeholder_leaf)), encoding="utf-8")
        load_ms = median_ms(lambda: load(TREE), repeats=args.loads)
        load_xml_ms = median_ms(lambda: load(xml_file), repeats=args.loads)
        recorded = _tick_samples_us(args.ticks, record=True)
        bare = _tick_samples_us(args.ticks, record=False)
        conditioned = _tick_samples_us(args.ticks, record=True, tree_file=conditioned_tree(Path(folder)))
    overhead_us, requests = _monitor_overhead(args.ticks)
    return {
        "monitor_tick_overhead_us": round(overhead_us, 1),
        "monitor_requests": requests,
        "tick_us": round(statistics.median(recorded), 1),
        "tick_p99_us": round(statistics.quantiles(recorded, n=100)[98], 1),
        "tick_bare_us": round(statistics.median(bare), 1),
        "tick_conditions_us": round(statistics.median(conditioned), 1),
        "load_ms": round(load_ms, 2),
        "load_xml_ms": round(load_xml_ms, 2),
        "script_eval_us": round(statistics.median(script_eval_samples_us(args.ticks * 10)), 2),
        "ticks": args.ticks,
        "tree_nodes": len(load_tree(TREE, leaf_override=placeholder_leaf, supplied_keys=[GOALS_KEY]).nodes),
    }
