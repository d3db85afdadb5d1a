"""The other process of the DDS tests: ``python tests/ros/ros_peer.py MODE ...``.

``receive-cloud``: take one PointCloud2 (sensor QoS), convert it, save the points to ``--out``.
``publish-costmap``: publish a seeded 1000 x 1000 costmap once (latched QoS), touch
``--ready``, then stay until SIGTERM or ``--timeout-s``.
``publish-cmd-vel``: once a subscriber matched, publish ``--v``, ``--w`` at ``--rate-hz``
until killed or ``--timeout-s`` (a controller to kill); every ``--nan-every``-th command is NaN.
``emulate-servos``: serve the Dynamixel emulator (wheels and transform joints, ``--stall ID``
blocks a joint) on ``--link``; every ``--poll-period-s``,
append each change of a servo's commanded speed (Goal Velocity, or 0 once its torque is off
or its Bus Watchdog tripped) to ``--log`` as a line ``time_s id units`` (CLOCK_MONOTONIC,
shared by the processes), until SIGTERM or ``--timeout-s``. No ROS.
Run it with the DDS environment of the test session (``DdsEnvironment.for_child``).
"""

from __future__ import annotations

import argparse
import json
import math
import signal
import sys
import threading
from pathlib import Path

import numpy as np

from m4bt.clock import WallClock
from m4bt.config import M4Config
from m4bt.types import CostGrid


def expected_costmap(seed: int) -> CostGrid:
    """The costmap that ``publish-costmap --seed SEED`` publishes: world-sized, costs -1..100."""
    config = M4Config().costmap
    cells = round(config.size_m / config.resolution_m)
    data = np.random.default_rng(seed).integers(-1, 101, size=(cells, cells), dtype=np.int8)
    return CostGrid(data, config.resolution_m, config.origin_x_m, config.origin_y_m)


def _receive_cloud(args: argparse.Namespace) -> int:
    from sensor_msgs.msg import PointCloud2

    from m4bt.ros.conversions import pointcloud2_to_xyz
    from m4bt.ros.drops import DropCounter
    from m4bt.ros.qos import sensor_qos
    from m4bt.ros.runtime import RosRuntime

    config = M4Config().ros
    drops = DropCounter("ros_peer", WallClock(), config.drop_warning_period_s)
    received = threading.Event()
    result: dict[str, np.ndarray] = {}

    def on_cloud(msg: PointCloud2) -> None:
        if received.is_set():
            return
        points = pointcloud2_to_xyz(msg, drops)
        if points is not None:
            result["points"] = points
            received.set()

    with RosRuntime("ros_peer_cloud") as ros:
        ros.node.create_subscription(PointCloud2, args.topic, on_cloud, sensor_qos(config))
        if not received.wait(args.timeout_s):
            return 3
    np.savez(args.out, points=result["points"], points_dropped=drops.points_dropped, drops=drops.total)
    return 0


def _publish_costmap(args: argparse.Namespace) -> int:
    from nav_msgs.msg import OccupancyGrid

    from m4bt.ros.conversions import costgrid_to_occupancy_grid
    from m4bt.ros.qos import latched_qos
    from m4bt.ros.runtime import RosRuntime

    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    with RosRuntime("ros_peer_costmap") as ros:
        publisher = ros.node.create_publisher(OccupancyGrid, args.topic, latched_qos())
        stamp = ros.node.get_clock().now().to_msg()
        publisher.publish(costgrid_to_occupancy_grid(expected_costmap(args.seed), "map", stamp))
        args.ready.write_text(json.dumps({"stamp": [stamp.sec, stamp.nanosec]}))
        stop.wait(args.timeout_s)
    return 0


def _publish_cmd_vel(args: argparse.Namespace) -> int:
    import time

    from geometry_msgs.msg import Twist

    from m4bt.ros.qos import command_qos
    from m4bt.ros.runtime import RosRuntime

    clock = WallClock()
    with RosRuntime("ros_peer_cmd_vel") as ros:
        publisher = ros.node.create_publisher(Twist, args.topic, command_qos(M4Config().ros))
        deadline_s = clock.now() + args.timeout_s
        while publisher.get_subscription_count() < 1:
            if clock.now() > deadline_s:
                return 3
            time.sleep(0.01)
        bad = Twist()
        bad.linear.x = math.nan
        command = Twist()
        command.linear.x, command.angular.z = args.v, args.w
        period_s = 1.0 / args.rate_hz
        sent = 0
        while clock.now() < deadline_s:
            sent += 1
            publisher.publish(bad if args.nan_every and sent % args.nan_every == 0 else command)
            time.sleep(period_s)
    return 0


def _emulate_servos(args: argparse.Namespace) -> int:
    from m4bt.hardware.emulator import DynamixelEmulator, FaultKind

    config = M4Config()
    clock = WallClock()
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    logged: dict[int, int | None] = dict.fromkeys(config.drive.motor_ids)
    ids = [*config.drive.motor_ids, *config.morphology.joint_ids]
    with (
        DynamixelEmulator(ids, config=config, link_path=str(args.link)) as emulator,
        args.log.open("w", encoding="utf-8") as log,
    ):
        if args.stall:
            emulator.inject(FaultKind.STALL, ids=args.stall)
        deadline_s = clock.now() + args.timeout_s
        while not stop.wait(args.poll_period_s) and clock.now() < deadline_s:
            for dxl_id in config.drive.motor_ids:
                units = emulator.servo(dxl_id).commanded_velocity_units()
                if units != logged[dxl_id]:
                    log.write(f"{clock.now():.6f} {dxl_id} {units}\n")
                    logged[dxl_id] = units
            log.flush()
    return 0


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="ros_peer.py")
    modes = parser.add_subparsers(dest="mode", required=True)
    cloud = modes.add_parser("receive-cloud")
    cloud.add_argument("--topic", required=True)
    cloud.add_argument("--out", type=Path, required=True)
    cloud.add_argument("--timeout-s", type=float, required=True)
    costmap = modes.add_parser("publish-costmap")
    costmap.add_argument("--topic", required=True)
    costmap.add_argument("--seed", type=int, required=True)
    costmap.add_argument("--ready", type=Path, required=True)
    costmap.add_argument("--timeout-s", type=float, required=True)
    cmd_vel = modes.add_parser("publish-cmd-vel")
    cmd_vel.add_argument("--topic", default="cmd_vel")
    cmd_vel.add_argument("--v", type=float, required=True)
    cmd_vel.add_argument("--w", type=float, required=True)
    cmd_vel.add_argument("--rate-hz", type=float, required=True)
    cmd_vel.add_argument("--nan-every", type=int, default=0)
    cmd_vel.add_argument("--timeout-s", type=float, required=True)
    servos = modes.add_parser("emulate-servos")
    servos.add_argument("--link", type=Path, required=True)
    servos.add_argument("--log", type=Path, required=True)
    servos.add_argument("--poll-period-s", type=float, default=0.002)
    servos.add_argument("--stall", type=int, nargs="*", default=[], help="joint servo IDs that stall")
    servos.add_argument("--timeout-s", type=float, required=True)
    args = parser.parse_args(argv)
    modes_run = {
        "emulate-servos": _emulate_servos,
        "receive-cloud": _receive_cloud,
        "publish-costmap": _publish_costmap,
        "publish-cmd-vel": _publish_cmd_vel,
    }
    return modes_run[args.mode](args)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
