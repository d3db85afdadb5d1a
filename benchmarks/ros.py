"""ROS 2 figures on real DDS: publishing the 1000 x 1000 costmap to a subscriber in another process.

``costmap_publish_ms``: converting a CostGrid to ``nav_msgs/OccupancyGrid`` and publishing
it (latched QoS) while a subscriber in a second process is matched, median and p95.
``costmap_delivery_ms``: from the start of that conversion until the subscriber holds the
CostGrid again (the clocks agree: both processes read the machine's monotonic clock).
Both processes run in m4bt's local DDS environment (shared memory only, 4 MiB segment,
own domain). The figures of the nodes (``cloud_to_costmap_ms``, ``cmd_vel_latency_ms``,
``executive_tick_jitter_ms``) are measured by :mod:`benchmarks.ros_nodes`, those of the
aerial subtree on the robot (``transform_request_to_done_s``, ``flight_command_latency_ms``,
``failsafes_survived``) by :mod:`benchmarks.ros_robot`; ``--parts``
chooses which run (all by default).

Run as a module (``python -m benchmarks.ros subscribe ...``) it is the subscriber process.
"""

from __future__ import annotations

import argparse
import json
import shutil
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from m4bt.clock import WallClock
from m4bt.config import CostmapConfig, M4Config
from m4bt.types import CostGrid

if TYPE_CHECKING:
    from m4bt.ros.environment import DdsEnvironment

_REPO_ROOT = Path(__file__).resolve().parent.parent
_TOPIC = "m4bt_bench/costmap"
PARTS = ("costmap", "cloud", "cmd_vel", "tick", "transform", "flight")
_IDLE_S = 2.0
"""The subscriber stops once no costmap came for this long."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--messages", type=int, default=60, help="costmaps to publish (default 60)")
    parser.add_argument(
        "--interval-s", type=float, default=0.05, help="time between two costmaps in seconds (default 0.05)"
    )
    parser.add_argument(
        "--timeout-s", type=float, default=60.0, help="bound on every wait in seconds (default 60)"
    )
    parser.add_argument(
        "--parts",
        nargs="+",
        choices=PARTS,
        default=list(PARTS),
        help="which figures to measure (default: all): costmap publishing, cloud to costmap through the "
        "perception node, cmd_vel to the servos through the drive node, the executive's tick timing, "
        "transforms through the drive node, flights and failsafes through the flight node",
    )
    parser.add_argument(
        "--cloud-duration-s", type=float, default=20.0, help="seconds of 10 Hz clouds (default 20)"
    )
    parser.add_argument("--cmd-vel-samples", type=int, default=40, help="commands timed (default 40)")
    parser.add_argument(
        "--tick-duration-s", type=float, default=15.0, help="seconds of a driving mission timed (default 15)"
    )
    parser.add_argument("--transform-samples", type=int, default=6, help="transforms timed (default 6)")
    parser.add_argument("--flight-samples", type=int, default=4, help="short flights timed (default 4)")


def run(args: argparse.Namespace) -> dict[str, Any]:
    from m4bt.ros.environment import dds_environment, session_domain_id  # no rclpy yet

    environment = dds_environment(domain_id=session_domain_id())
    environment.apply()
    try:
        figures = _measure(args, environment) if "costmap" in args.parts else {}
        from benchmarks.ros_nodes import node_figures

        durations = {
            "cloud": args.cloud_duration_s,
            "cmd_vel": args.cmd_vel_samples,
            "tick": args.tick_duration_s,
            "transform": args.transform_samples,
            "flight": args.flight_samples,
        }
        return figures | node_figures(
            environment, [part for part in args.parts if part != "costmap"], durations
        )
    finally:
        shutil.rmtree(environment.ros_home, ignore_errors=True)


def _measure(args: argparse.Namespace, environment: DdsEnvironment) -> dict[str, Any]:
    with tempfile.TemporaryDirectory(prefix="m4bt-bench-ros-") as folder:
        received_path = Path(folder) / "received.json"
        child_environment = environment.for_child()
        child_environment["PYTHONPATH"] = _python_path(child_environment.get("PYTHONPATH"))
        subscriber = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "benchmarks.ros",
                "subscribe",
                "--messages",
                str(args.messages),
                "--out",
                str(received_path),
                "--timeout-s",
                str(args.timeout_s),
            ],
            env=child_environment,
            cwd=_REPO_ROOT,
        )
        try:
            sent_s, publish_ms = _publish_costmaps(args)
            subscriber.wait(timeout=args.timeout_s)
        finally:
            if subscriber.poll() is None:
                subscriber.terminate()
                try:
                    subscriber.wait(timeout=5.0)
                except subprocess.TimeoutExpired:
                    subscriber.kill()
                    subscriber.wait()
        if subscriber.returncode != 0 or not received_path.exists():
            raise RuntimeError(f"the costmap subscriber failed (exit status {subscriber.returncode})")
        received = json.loads(received_path.read_text())
    delivery_ms = [
        (received_s - sent_s[stamp_ns]) * 1e3
        for stamp_ns, received_s in received["arrivals"]
        if stamp_ns in sent_s
    ]
    if not delivery_ms:
        raise RuntimeError("the subscriber received none of the costmaps")
    return {
        "costmap_publish_ms": statistics.median(publish_ms),
        "costmap_publish_p95_ms": _percentile(publish_ms, 95),
        "costmap_delivery_ms": statistics.median(delivery_ms),
        "costmap_delivery_p95_ms": _percentile(delivery_ms, 95),
        "costmaps_published": len(publish_ms),
        "costmaps_received": len(delivery_ms),
        "costmaps_malformed": sum(received["drops"].values()),
        "costmap_cells": received["cells"],
        "dds_scope": "local",
        "dds_profile": environment.variables["FASTRTPS_DEFAULT_PROFILES_FILE"],
    }


def _publish_costmaps(args: argparse.Namespace) -> tuple[dict[int, float], list[float]]:
    """Publish ``args.messages`` costmaps once the subscriber is matched; send times by stamp."""
    from nav_msgs.msg import OccupancyGrid

    from m4bt.ros.conversions import costgrid_to_occupancy_grid
    from m4bt.ros.qos import latched_qos
    from m4bt.ros.runtime import RosRuntime

    clock = WallClock()
    grid = _world_costmap(M4Config().costmap)
    with RosRuntime("m4bt_bench_costmap_publisher") as ros:
        publisher = ros.node.create_publisher(OccupancyGrid, _TOPIC, latched_qos())
        deadline_s = clock.now() + args.timeout_s
        while publisher.get_subscription_count() < 1:
            if clock.now() > deadline_s:
                raise RuntimeError(f"no subscriber matched {_TOPIC} within {args.timeout_s} s")
            time.sleep(0.01)
        sent_s: dict[int, float] = {}
        publish_ms: list[float] = []
        for _ in range(args.messages):
            start_s = clock.now()
            stamp = ros.node.get_clock().now().to_msg()
            publisher.publish(costgrid_to_occupancy_grid(grid, "map", stamp))
            publish_ms.append((clock.now() - start_s) * 1e3)
            sent_s[stamp.sec * 1_000_000_000 + stamp.nanosec] = start_s
            time.sleep(args.interval_s)
        # Keep the publisher alive until the subscriber has the last costmaps.
        time.sleep(_IDLE_S / 2)
    return sent_s, publish_ms


def _subscribe_main(argv: list[str]) -> int:
    """The subscriber process: convert each costmap back to a CostGrid, record when it arrived."""
    parser = argparse.ArgumentParser(prog="python -m benchmarks.ros subscribe")
    parser.add_argument("--messages", type=int, required=True)
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--timeout-s", type=float, required=True)
    args = parser.parse_args(argv)

    from nav_msgs.msg import OccupancyGrid

    from m4bt.ros.conversions import occupancy_grid_to_costgrid
    from m4bt.ros.drops import DropCounter
    from m4bt.ros.qos import latched_qos
    from m4bt.ros.runtime import RosRuntime

    clock = WallClock()
    config = M4Config().ros
    drops = DropCounter("bench subscriber", clock, config.drop_warning_period_s)
    arrivals: list[tuple[int, float]] = []
    cells: list[int] = []
    done = threading.Event()

    def on_costmap(msg: OccupancyGrid) -> None:
        grid = occupancy_grid_to_costgrid(msg, drops)
        if grid is None:
            return
        arrivals.append((msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec, clock.now()))
        cells.append(int(grid.data.size))
        if len(arrivals) >= args.messages:
            done.set()

    with RosRuntime("m4bt_bench_costmap_subscriber") as ros:
        ros.node.create_subscription(OccupancyGrid, _TOPIC, on_costmap, latched_qos())
        deadline_s = clock.now() + args.timeout_s
        # Stop when all costmaps are in, or when they stopped coming (a latched topic of
        # depth 1 drops a costmap that the subscriber had no time to take).
        while not done.wait(0.05) and clock.now() < deadline_s:
            if arrivals and clock.now() - arrivals[-1][1] > _IDLE_S:
                break
    args.out.write_text(
        json.dumps({"arrivals": arrivals, "cells": max(cells, default=0), "drops": drops.counts})
    )
    return 0


def _world_costmap(config: CostmapConfig) -> CostGrid:
    """A costmap of the configured size (1000 x 1000) with random costs -1..100."""
    cells = round(config.size_m / config.resolution_m)
    data = np.random.default_rng(7).integers(-1, 101, size=(cells, cells), dtype=np.int8)
    return CostGrid(data, config.resolution_m, config.origin_x_m, config.origin_y_m)


def _percentile(samples: list[float], percent: float) -> float:
    return float(np.percentile(np.asarray(samples), percent))


def _python_path(existing: str | None) -> str:
    return str(_REPO_ROOT) if not existing else f"{_REPO_ROOT}:{existing}"


if __name__ == "__main__":
    if sys.argv[1:2] != ["subscribe"]:
        sys.exit("usage: python -m benchmarks.ros subscribe --messages N --out FILE --timeout-s S")
    sys.exit(_subscribe_main(sys.argv[2:]))
