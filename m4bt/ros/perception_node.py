"""``m4bt ros perception``: the perception pipeline as a ROS 2 node (on the GPU laptop in the thesis).

Subscribes FAST-LIO's ``/cloud_registered_body`` and ``/Odometry`` (sensor-data QoS), turns
them into ``base_link`` scans with their ``map`` poses through the LiDAR mount
(:mod:`m4bt.ros.scans`), and runs each through the
:class:`~m4bt.perception.pipeline.PerceptionPipeline` (elevation map -> CNN traversability ->
world costmap) in a worker thread. The newest scan waits while one is processed; a scan
replaced before its turn is counted as ``scans_skipped`` (the map runs at the pipeline's rate,
not the LiDAR's).

The pipeline has the rules it has in the executive and on the simulator: a scan taken while the
robot is off the ground (the mode it last reported on ``/m4bt/robot/feedback``,
:class:`~m4bt.ros.robot_commands.RobotModeListener`) is dropped and counted
(``scans_off_ground``). The executive clears the robot's footprint from the costmap it receives
(:func:`m4bt.stack.build_services`).

Publishes, every ``1 / costmap.publish_rate_hz`` (2 Hz):

* ``/m4bt/costmap``: ``nav_msgs/OccupancyGrid``, the persistent 1000 x 1000 world costmap,
  transient-local so that a late RViz gets it, stamped with the newest scan fused into it;
* ``/m4bt/costmap/detail``: ``nav_msgs/OccupancyGrid``, the costmap's fine detail (0.04 m) in a
  square of ``costmap.detail_publish_m`` round the newest scan's pose, which the executive's
  controller reads its footprint check from (``m4bt.types.CostGrid.detail``);
* ``/m4bt/elevation``: ``sensor_msgs/PointCloud2`` with float32 fields x, y, z (the cell centre
  and its elevation, map frame), ``variance`` (m^2) and ``traversability`` (0..1, NaN where
  not yet inferred), one point per known cell of the elevation map, for RViz's PointCloud2
  display (colour by a field); published when the map has changed;

and, every ``ros.health_period_s``, ``/m4bt/perception/timings`` (JSON: the stage times of the
last update and the median and p95 of the recent ones, scan counts, drops).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import statistics
import threading
from collections import deque
from typing import Any

import numpy as np
from nav_msgs.msg import OccupancyGrid, Odometry
from rclpy.node import Node
from sensor_msgs.msg import PointCloud2
from std_msgs.msg import String

from m4bt.config import M4Config
from m4bt.perception.pipeline import PerceptionPipeline
from m4bt.ros import topics
from m4bt.ros.clock import RosClock
from m4bt.ros.conversions import costgrid_to_occupancy_grid, seconds_to_stamp, xyz_to_pointcloud2
from m4bt.ros.drops import DropCounter
from m4bt.ros.mount import lidar_mount
from m4bt.ros.node_main import add_node_arguments, run_node, split_ros_arguments
from m4bt.ros.qos import latched_qos, sensor_qos, state_qos
from m4bt.ros.robot_commands import RobotModeListener
from m4bt.ros.runtime import RosRuntime
from m4bt.ros.scans import LioScans

log = logging.getLogger(__name__)

CONFIG_SECTIONS = ("perception", "elevation_map", "traversability", "costmap", "robot", "ros")
"""Configuration sections that the perception node declares as ROS parameters (``robot``: the mount)."""
_TIMINGS_KEPT = 100
"""Updates over which the timing medians and p95 are taken."""


class PerceptionNode:
    """Feeds ``pipeline`` from FAST-LIO's topics and publishes its maps (see the module docstring).

    Subscriptions and timers run in the node's executor thread; :meth:`process` runs the
    pipeline in the caller's thread (:func:`main` gives it one of its own).
    """

    def __init__(self, node: Node, pipeline: PerceptionPipeline, config: M4Config) -> None:
        self._node = node
        self._pipeline = pipeline
        self._config = config
        self.drops = DropCounter(
            f"{node.get_name()} scans", RosClock(node.get_clock()), config.ros.drop_warning_period_s
        )
        self._scans = LioScans(lidar_mount(config), config.ros, self.drops)
        self._lock = threading.Condition()
        self._next: Any = None
        self.scans_received = 0
        self.scans_skipped = 0
        self.updates = 0
        self.failed_updates = 0
        self._newest_stamp_s: float | None = None
        self._published_layers_s: float | None = None
        self._timings: deque[dict[str, float]] = deque(maxlen=_TIMINGS_KEPT)
        self.costmaps_published = 0
        self._costmap_publisher = node.create_publisher(OccupancyGrid, topics.COSTMAP, latched_qos())
        self._detail_publisher = node.create_publisher(OccupancyGrid, topics.COSTMAP_DETAIL, latched_qos())
        self._newest_xy: tuple[float, float] | None = None
        self._elevation_publisher = node.create_publisher(
            PointCloud2, topics.ELEVATION, state_qos(config.ros)
        )
        self._timings_publisher = node.create_publisher(
            String, topics.PERCEPTION_TIMINGS, state_qos(config.ros)
        )
        node.create_subscription(Odometry, topics.LIO_ODOMETRY, self._on_lio, sensor_qos(config.ros))
        node.create_subscription(PointCloud2, topics.CLOUD, self._on_cloud, sensor_qos(config.ros))
        node.create_timer(1.0 / config.costmap.publish_rate_hz, self.publish_maps)
        node.create_timer(config.ros.health_period_s, self.publish_timings)

    # -- input (executor thread) -------------------------------------------------------------
    def _on_lio(self, msg: Odometry) -> None:
        self._scans.add_lio(msg)
        self._hand_over()

    def _on_cloud(self, msg: PointCloud2) -> None:
        self.scans_received += 1
        self._scans.add_cloud(msg)
        self._hand_over()

    def _hand_over(self) -> None:
        frame = self._scans.take()
        if frame is None:
            return
        with self._lock:
            if self._next is not None:
                self.scans_skipped += 1
            self._next = frame
            self._lock.notify()

    # -- processing (worker thread) ------------------------------------------------------------
    def process(self, stop: threading.Event) -> None:
        """Run the pipeline on the newest scan, one after the other, until ``stop`` is set."""
        while not stop.is_set():
            with self._lock:
                if self._next is None:
                    self._lock.wait(0.1)
                    continue
                frame, self._next = self._next, None
            off_ground = self._pipeline.scans_off_ground
            try:
                self._pipeline.update(frame)
            except Exception:  # a bad scan or a bug must not stop the map: count, log, go on
                self.failed_updates += 1
                log.exception("perception update failed")
                continue
            if self._pipeline.scans_off_ground != off_ground:
                continue  # taken off the ground: dropped (and counted) by the pipeline
            self.updates += 1
            self._timings.append(dict(self._pipeline.last_timings))
            self._newest_stamp_s = frame.stamp_s
            self._newest_xy = (frame.pose.x, frame.pose.y)

    # -- output (executor thread) --------------------------------------------------------------
    def publish_maps(self) -> None:
        """Publish the costmap (every period) and the elevation layers (when they changed)."""
        stamp_s = self._newest_stamp_s
        stamp = seconds_to_stamp(stamp_s) if stamp_s is not None else self._node.get_clock().now().to_msg()
        frame_id = self._config.ros.map_frame
        costmap = self._pipeline.costmap()
        self._costmap_publisher.publish(costgrid_to_occupancy_grid(costmap, frame_id, stamp))
        self.costmaps_published += 1
        if costmap.detail is not None and self._newest_xy is not None:
            detail = costmap.detail.window(*self._newest_xy, self._config.costmap.detail_publish_m / 2.0)
            self._detail_publisher.publish(costgrid_to_occupancy_grid(detail, frame_id, stamp))
        layers = self._pipeline.layers()
        if layers is None or layers.stamp_s == self._published_layers_s:
            return
        self._published_layers_s = layers.stamp_s
        rows, cols = np.nonzero(layers.valid)
        xs = layers.origin_x_m + (cols + 0.5) * layers.resolution_m
        ys = layers.origin_y_m + (rows + 0.5) * layers.resolution_m
        points = np.stack([xs, ys, layers.elevation_m[rows, cols]], axis=1)
        channels = {
            "variance": layers.variance_m2[rows, cols],
            "traversability": layers.traversability[rows, cols],
        }
        self._elevation_publisher.publish(
            xyz_to_pointcloud2(points, frame_id, seconds_to_stamp(layers.stamp_s), channels)
        )

    def timings(self) -> dict[str, Any]:
        """Stage times (ms) of the last update, median and p95 of the recent ones, counts, as JSON data."""
        recent = list(self._timings)
        totals = [timing["total_ms"] for timing in recent]
        return {
            "last_ms": recent[-1] if recent else None,
            "total_median_ms": statistics.median(totals) if totals else None,
            "total_p95_ms": float(np.percentile(totals, 95)) if totals else None,
            "updates": self.updates,
            "failed_updates": self.failed_updates,
            "scans_received": self.scans_received,
            "scans_skipped": self.scans_skipped,
            "scans_off_ground": self._pipeline.scans_off_ground,
            "costmaps_published": self.costmaps_published,
            "dropped": self.drops.counts,
            "points_dropped": self.drops.points_dropped,
            "device": str(self._pipeline.device),
            "scan_totals": dataclasses.asdict(self._pipeline.totals),
        }

    def publish_timings(self) -> None:
        self._timings_publisher.publish(String(data=json.dumps(self.timings())))


def main(argv: list[str]) -> int:
    """``m4bt ros perception``: map FAST-LIO's scans until SIGINT or SIGTERM; returns the exit status."""
    own, ros_arguments = split_ros_arguments(argv)
    parser = argparse.ArgumentParser(
        prog="m4bt ros perception",
        description="The perception pipeline as a ROS 2 node: /cloud_registered_body and /Odometry in, "
        "/m4bt/costmap and /m4bt/costmap/detail (OccupancyGrid, 2 Hz, transient local), "
        "/m4bt/elevation (PointCloud2: x, y, z, variance, traversability) and /m4bt/perception/timings out.",
    )
    add_node_arguments(parser)
    args = parser.parse_args(own)
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")

    def serve(ros: RosRuntime, config: M4Config, stop: threading.Event) -> int:
        robot_mode = RobotModeListener(ros.node, config.ros)
        pipeline = PerceptionPipeline(config, on_ground=robot_mode.on_ground)
        node = PerceptionNode(ros.node, pipeline, config)
        worker = threading.Thread(target=node.process, args=(stop,), name="perception", daemon=True)
        worker.start()
        print(json.dumps({"event": "started", "device": str(pipeline.device)}), flush=True)
        while not stop.wait(0.5):
            pass
        worker.join(timeout=5.0)
        return 0

    return run_node(
        "m4bt ros perception", "m4bt_perception", args.mission, ros_arguments, CONFIG_SECTIONS, serve
    )
