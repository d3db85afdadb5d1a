"""``m4bt ros perception`` fed by the simulated robot's FAST-LIO topics, over real DDS."""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from conftest import NodeProcess
from nav_msgs.msg import OccupancyGrid
from sensor_msgs.msg import PointCloud2, PointField
from std_msgs.msg import String

from m4bt.clock import ManualClock
from m4bt.config import M4Config
from m4bt.ros import topics
from m4bt.ros.conversions import occupancy_grid_to_costgrid, pointcloud2_to_xyz
from m4bt.ros.drops import DropCounter, DropReason
from m4bt.ros.qos import latched_qos, sensor_qos, state_qos
from m4bt.ros.runtime import RosRuntime

WaitFor = Callable[[Callable[[], bool], float, str | Callable[[], str]], None]
StartM4bt = Callable[..., NodeProcess]
WORLD = Path(__file__).resolve().parent / "missions" / "system_world.yaml"
START_TIMEOUT_S = 60.0
RATE_WINDOW_S = 4.0


@pytest.mark.timeout(180)
def test_perception_maps_the_simulated_scans_into_a_2_hz_costmap_and_counts_bad_clouds(
    start_m4bt: StartM4bt, wait_for: WaitFor
) -> None:
    config = M4Config()
    drops = DropCounter("test", ManualClock(), config.ros.drop_warning_period_s)
    costmaps: list[tuple[float, Any]] = []
    details: list[OccupancyGrid] = []
    elevation: list[PointCloud2] = []
    timings: list[dict[str, Any]] = []
    sim = start_m4bt("ros", "sim", "--world", str(WORLD))
    perception = start_m4bt("ros", "perception")

    def outputs() -> str:
        return f"--- sim\n{sim.output()[-2000:]}\n--- perception\n{perception.output()[-3000:]}"

    with RosRuntime("test_perception_observer") as ros:
        node = ros.node
        node.create_subscription(
            OccupancyGrid, topics.COSTMAP, lambda msg: costmaps.append((time.monotonic(), msg)), latched_qos()
        )
        node.create_subscription(OccupancyGrid, topics.COSTMAP_DETAIL, details.append, latched_qos())
        node.create_subscription(PointCloud2, topics.ELEVATION, elevation.append, state_qos(config.ros))
        node.create_subscription(
            String,
            topics.PERCEPTION_TIMINGS,
            lambda msg: timings.append(json.loads(msg.data)),
            state_qos(config.ros),
        )
        wait_for(
            lambda: bool(timings) and timings[-1]["updates"] >= config.costmap.warmup_updates + 2,
            START_TIMEOUT_S + 60.0,
            lambda: f"the map past its warm-up ({timings[-1:]})\n{outputs()}",
        )
        # The costmap arrives at 2 Hz with the world grid's metadata ...
        window_start = time.monotonic()
        time.sleep(RATE_WINDOW_S)
        arrivals = [t for t, _ in costmaps if t >= window_start]
        rate_hz = (len(arrivals) - 1) / (arrivals[-1] - arrivals[0])
        assert abs(rate_hz - config.costmap.publish_rate_hz) <= 0.5, (rate_hz, arrivals)
        grid = occupancy_grid_to_costgrid(costmaps[-1][1], drops)
        assert grid is not None and grid.shape == (1000, 1000) and grid.resolution_m == 0.1
        assert (grid.origin_x_m, grid.origin_y_m) == (-50.0, -50.0) and costmaps[-1][
            1
        ].header.frame_id == "map"
        # ... and holds the floor around the robot's start (2, 5) as known, mostly cheap ground
        # (50 is the initial cost of unknown cells; the sensor has a blind patch below it).
        row, col = grid.world_to_cell(2.0, 5.0)
        around = grid.data[row - 15 : row + 16, col - 15 : col + 16]
        known = around[around != config.costmap.initial_cost]
        assert known.size > 0.3 * around.size and np.median(known) < 20, around
        # With it, the costmap's fine detail (0.04 m) in the 8 m square round the robot, aligned
        # with the world grid, for the executive's footprint check. The costmap's cell takes the
        # highest of its fine cells, so a fine cell is hardly ever dearer than its costmap cell (at
        # the crop's edge, the costmap writes only cells wholly inside it).
        detail = occupancy_grid_to_costgrid(details[-1], drops)
        assert detail is not None and detail.resolution_m == pytest.approx(0.04)
        assert detail.shape[0] == detail.shape[1] == 2 * math.ceil(4.0 / 0.04) + 1
        assert math.dist(detail.cell_to_world(*np.array(detail.shape) // 2), (2.0, 5.0)) < 0.5
        assert (detail.origin_x_m + 50.0) / 0.04 == pytest.approx(round((detail.origin_x_m + 50.0) / 0.04))
        seen = np.argwhere(detail.data >= 0)
        assert len(seen) > 1000
        dearer = 0
        sampled = seen[:: max(1, len(seen) // 200)]
        for fine_row, fine_col in sampled:
            x, y = detail.cell_to_world(int(fine_row), int(fine_col))
            dearer += int(grid.data[grid.world_to_cell(x, y)] < detail.data[fine_row, fine_col])
        assert dearer <= 0.1 * len(sampled), (dearer, len(sampled))

        # The elevation layers for RViz: x, y, z, variance, traversability, in the map frame.
        cloud = elevation[-1]
        assert [field.name for field in cloud.fields] == ["x", "y", "z", "variance", "traversability"]
        points = pointcloud2_to_xyz(cloud, drops)
        assert points is not None and len(points) > 100 and cloud.header.frame_id == "map"
        assert math.dist(np.median(points[:, :2], axis=0), (2.0, 5.0)) < 1.5

        # A cloud without a z field is dropped and counted; the map goes on.
        bad = PointCloud2(height=1, width=1, point_step=8, row_step=8)
        bad.fields = [
            PointField(name=name, offset=4 * i, datatype=PointField.FLOAT32, count=1)
            for i, name in enumerate("xy")
        ]
        bad.data = bytes(8)
        publisher = node.create_publisher(PointCloud2, topics.CLOUD, sensor_qos(config.ros))
        wait_for(
            lambda: publisher.get_subscription_count() > 0, START_TIMEOUT_S, "the perception's subscription"
        )
        for _ in range(3):
            publisher.publish(bad)
            time.sleep(0.1)
        wait_for(
            lambda: timings[-1]["dropped"].get(DropReason.MISSING_XYZ_FIELDS.value, 0) > 0,
            3 * config.ros.health_period_s,
            lambda: f"the bad cloud counted ({timings[-1]})",
        )
        updates = timings[-1]["updates"]
        wait_for(lambda: timings[-1]["updates"] > updates, 10.0, "more updates after the bad cloud")
        assert timings[-1]["failed_updates"] == 0 and perception.process.poll() is None, outputs()

        # While the robot reports aerial mode (the feedback of a transform), scans are dropped and
        # counted as taken off the ground; back in ground mode, the map is fed again.
        feedback = node.create_publisher(String, topics.ROBOT_FEEDBACK, state_qos(config.ros))
        wait_for(lambda: feedback.get_subscription_count() > 0, START_TIMEOUT_S, "the perception's feedback")
        feedback.publish(String(data=json.dumps({"id": 1, "ok": True, "mode": "aerial", "error": ""})))
        wait_for(
            lambda: timings[-1]["scans_off_ground"] >= 3,
            10.0,
            lambda: f"scans dropped off the ground ({timings[-1]})",
        )
        updates, off_ground = timings[-1]["updates"], timings[-1]["scans_off_ground"]
        wait_for(lambda: timings[-1]["scans_off_ground"] >= off_ground + 3, 10.0, "more scans off the ground")
        assert timings[-1]["updates"] == updates, timings[-1]  # none of them reached the map
        feedback.publish(String(data=json.dumps({"id": 2, "ok": True, "mode": "ground", "error": ""})))
        wait_for(lambda: timings[-1]["updates"] > updates + 3, 10.0, "updates again on the ground")
        settled, updates = timings[-1]["scans_off_ground"], timings[-1]["updates"]
        wait_for(lambda: timings[-1]["updates"] > updates + 3, 10.0, "more updates on the ground")
        assert timings[-1]["scans_off_ground"] == settled, timings[-1]
