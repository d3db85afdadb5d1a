"""The ``ros`` backend of the executive: m4bt's services on a robot reached over ROS 2 topics.

``backend: ros`` in a mission (``m4bt run``) and ``m4bt ros executive`` use it. It holds one
node in a :class:`~m4bt.ros.runtime.RosRuntime` that the *caller's* thread spins: the tree
ticks when the tick timer (a ROS timer at ``executive.tick_rate_hz``) has fired, and between
ticks :meth:`RosBackend.wait_until` runs the node's callbacks in the same thread, so the
subscriptions, the timer and the tree never run at once and need no locks.

* :class:`RosRobot` (the Robot protocol): the pose from FAST-LIO's ``/Odometry`` through the
  LiDAR mount (:mod:`m4bt.ros.mount`); the velocity from the hardware
  :class:`~m4bt.hardware.estimation.StateEstimator` fed by ``/odom`` (wheels) and ``/Odometry``;
  scans from ``/cloud_registered_body`` (in-process perception only); ``send_velocity`` ->
  ``/cmd_vel``; transforms and flights through :mod:`m4bt.ros.robot_commands`.
* Perception: in-process (:class:`~m4bt.perception.pipeline.PerceptionPipeline`) or
  :class:`RemoteCostmap`, the latest ``/m4bt/costmap`` of a perception node
  (``ros.executive_perception``).
* Perception, planner, controller and mode selector from :func:`m4bt.stack.build_services`,
  as on the simulator (the same rules: scans off the ground dropped, the robot's footprint
  cleared from the costmap, plans fenced in ``planner.geofence_m`` and ending at the goal);
  the planner's chosen path goes to ``/m4bt/path``. With ``ros.executive_controller: nav2``
  the path is followed by Nav2's controller server instead (:mod:`m4bt.ros.nav2`, untested here).
"""

from __future__ import annotations

import dataclasses
import math
from collections import deque
from collections.abc import Callable, Sequence
from concurrent.futures import Future

import numpy as np
import numpy.typing as npt
from geometry_msgs.msg import Twist
from nav_msgs.msg import OccupancyGrid, Odometry, Path
from sensor_msgs.msg import PointCloud2

from m4bt.behaviours.services import ControllerService
from m4bt.config import ConfigError, M4Config
from m4bt.executive.mission import Mission
from m4bt.hardware.estimation import StateEstimator
from m4bt.hardware.interfaces import PointCloudFrame
from m4bt.planning.service import PlanAttempt
from m4bt.ros import topics
from m4bt.ros.clock import RosClock
from m4bt.ros.conversions import (
    occupancy_grid_to_costgrid,
    odometry_to_2d,
    path_message,
    twist2d_to_twist,
)
from m4bt.ros.drops import DropCounter
from m4bt.ros.mount import LidarMount, lidar_mount
from m4bt.ros.parameters import declare_config_parameters
from m4bt.ros.qos import command_qos, latched_qos, sensor_qos, state_qos
from m4bt.ros.robot_commands import RobotCommandClient
from m4bt.ros.runtime import RosRuntime
from m4bt.ros.scans import LioScans
from m4bt.ros.spec import config_problems
from m4bt.ros.tf import map_to_odom, planar_transform, tf_publisher
from m4bt.stack import build_services
from m4bt.types import CostGrid, Mode, Pose2D, Twist2D
from m4bt.warmup import warm_up_kernels

NOT_YET = Pose2D(math.nan, math.nan, math.nan)
"""The pose and velocity before the first measurement: not finite, so ReadOdometry waits."""


def world_costmap(config: M4Config) -> CostGrid:
    """The costmap before any scan: the configured world grid, every cell ``initial_cost``."""
    costmap = config.costmap
    cells = round(costmap.size_m / costmap.resolution_m)
    data = np.full((cells, cells), costmap.initial_cost, dtype=np.int8)
    return CostGrid(data, costmap.resolution_m, costmap.origin_x_m, costmap.origin_y_m)


class RosRobot:
    """The Robot protocol over ROS topics (see the module docstring); callbacks run in the node's thread.

    ``receive_clouds`` subscribes the scans (for in-process perception); without it
    :meth:`point_cloud` is always None.
    """

    def __init__(
        self,
        runtime: RosRuntime,
        config: M4Config,
        clock: RosClock,
        mount: LidarMount,
        commands: RobotCommandClient,
        receive_clouds: bool,
    ) -> None:
        node = runtime.node
        self._config = config
        self._clock = clock
        self._commands = commands
        self.drops = DropCounter(f"{node.get_name()} robot", clock, config.ros.drop_warning_period_s)
        self.estimator = StateEstimator(config.estimation, config.drive, config.robot)
        self._scans = LioScans(mount, config.ros, self.drops)
        self._measured = False
        self.commands_sent = 0
        self.external_driver: Callable[[], bool] = lambda: False
        """While this returns True another node commands the wheels (Nav2): commands are not sent."""
        self._cmd_vel = node.create_publisher(Twist, topics.CMD_VEL, command_qos(config.ros))
        self._tf = tf_publisher(node, config.ros)
        """map -> odom on ``/tf`` at each LIO pose, with tf2_msgs (:mod:`m4bt.ros.tf`)."""
        self._odom_pose: Pose2D | None = None
        node.create_subscription(Odometry, topics.LIO_ODOMETRY, self._on_lio, sensor_qos(config.ros))
        node.create_subscription(Odometry, topics.ODOM, self._on_wheels, state_qos(config.ros))
        if receive_clouds:
            node.create_subscription(PointCloud2, topics.CLOUD, self._scans.add_cloud, sensor_qos(config.ros))

    # -- subscriptions ---------------------------------------------------------------------
    def _on_lio(self, msg: Odometry) -> None:
        pose = self._scans.add_lio(msg)
        if pose is not None:
            self._measured = True
            self.estimator.add_lio_pose(self._scans.pose_stamp_s, pose)
            if self._tf is not None and self._odom_pose is not None:
                ros = self._config.ros
                correction = map_to_odom(pose, self._odom_pose)
                self._tf.publish(
                    planar_transform(ros.map_frame, ros.odom_frame, msg.header.stamp, correction)
                )

    def _on_wheels(self, msg: Odometry) -> None:
        odometry = odometry_to_2d(msg, self.drops, self._config.ros.quaternion_norm_tolerance)
        if odometry is None:
            return
        self._measured = True
        self._odom_pose = odometry.pose
        self.estimator.add_wheel_odometry(odometry.stamp_s, odometry.twist.v_mps, odometry.twist.w_rad_s)

    # -- the Robot protocol ---------------------------------------------------------------
    def pose(self) -> Pose2D:
        return self._scans.pose or NOT_YET

    def velocity(self) -> Twist2D:
        if not self._measured:
            return Twist2D(math.nan, math.nan)
        return self.estimator.estimate(self._clock.now()).twist

    def point_cloud(self) -> PointCloudFrame | None:
        return self._scans.take()

    def send_velocity(self, twist: Twist2D) -> None:
        if self.external_driver():
            return
        self._cmd_vel.publish(twist2d_to_twist(twist))
        self.commands_sent += 1

    def mode(self) -> Mode:
        return self._commands.mode()

    def busy(self) -> bool:
        """True while a transform or flight request is in progress on the robot."""
        return self._commands.busy()

    def transform(self, to_mode: Mode) -> Future[bool]:
        return self._commands.transform(to_mode)

    def fly_to(self, x: float, y: float) -> Future[bool]:
        return self._commands.fly_to(x, y)

    def measured_flight_energy_j(self) -> float | None:
        """Energy the flights have drawn so far, as the flight node measures it (BATTERY_STATUS), J.

        None without a flight node (the simulator, or none heard yet): the energy model stands.
        """
        return self._commands.measured_flight_energy_j()


class RemoteCostmap:
    """The PerceptionService of an executive whose perception runs in another node: ``/m4bt/costmap``.

    :meth:`costmap` is the latest costmap received (the all-``initial_cost`` world grid before
    the first). The robot gives this executive no scans, so :meth:`update` is never called by
    the tree; it raises if it is.
    """

    def __init__(self, runtime: RosRuntime, config: M4Config, clock: RosClock) -> None:
        node = runtime.node
        self._grid = world_costmap(config)
        self._initial_cost = config.costmap.initial_cost
        self._tolerance = config.ros.quaternion_norm_tolerance
        self.drops = DropCounter(
            f"{node.get_name()} {topics.COSTMAP}", clock, config.ros.drop_warning_period_s
        )
        self.received = 0
        self._detail: CostGrid | None = None
        node.create_subscription(OccupancyGrid, topics.COSTMAP, self._on_costmap, latched_qos())
        node.create_subscription(OccupancyGrid, topics.COSTMAP_DETAIL, self._on_detail, latched_qos())

    def _on_costmap(self, msg: OccupancyGrid) -> None:
        grid = occupancy_grid_to_costgrid(msg, self.drops, self._tolerance)
        if grid is not None:
            self._grid = dataclasses.replace(grid, detail=self._detail)
            self.received += 1

    def _on_detail(self, msg: OccupancyGrid) -> None:
        """The fine detail round the robot: carried by the costmap from now on."""
        detail = occupancy_grid_to_costgrid(msg, self.drops, self._tolerance)
        if detail is not None:
            self._detail = detail
            self._grid = dataclasses.replace(self._grid, detail=detail)

    def update(self, frame: PointCloudFrame) -> None:
        raise RuntimeError(
            "this executive takes its costmap from /m4bt/costmap (ros.executive_perception: remote); "
            "it does not fuse scans"
        )

    def costmap(self) -> CostGrid:
        return self._grid

    def clear_around(self, x_m: float, y_m: float, radius_m: float) -> None:
        """Clear this executive's copy within ``radius_m`` of (x_m, y_m) to the initial cost (its
        detail to unseen). The perception node owns the map: its next ``/m4bt/costmap`` (2 Hz)
        replaces the copy, so the clearing lasts until then (the recovery's replan runs on the
        cleared copy)."""
        if self._detail is not None:
            self._detail = _cleared(self._detail, x_m, y_m, radius_m, -1)
        cleared = _cleared(self._grid, x_m, y_m, radius_m, self._initial_cost)
        self._grid = dataclasses.replace(cleared, detail=self._detail)


def _cleared(grid: CostGrid, x_m: float, y_m: float, radius_m: float, value: int) -> CostGrid:
    """A copy of ``grid`` with the cells whose centre lies within ``radius_m`` of (x_m, y_m) set to
    ``value``."""
    rows, cols, inside = grid.cells_within(x_m, y_m, radius_m)
    data = np.array(grid.data, copy=True)
    data[rows, cols][inside] = value
    return CostGrid(data, grid.resolution_m, grid.origin_x_m, grid.origin_y_m)


class PathPublisher:
    """Publishes each path the planner chooses on ``/m4bt/path`` (a listener of the planning service).

    Each found path that differs from the one before is published (latched, so a late RViz gets
    it). Called in the leaves' worker thread; rclpy's ``publish`` is thread-safe.
    """

    def __init__(self, runtime: RosRuntime, config: M4Config) -> None:
        self._frame = config.ros.map_frame
        self._clock = RosClock(runtime.node.get_clock())
        self._publisher = runtime.node.create_publisher(Path, topics.PATH, latched_qos())
        self._published: npt.NDArray[np.float64] | None = None
        self.paths_published = 0

    def __call__(self, attempt: PlanAttempt) -> None:
        chosen = attempt.chosen
        if chosen.found and (
            self._published is None or not np.array_equal(self._published, chosen.waypoints)
        ):
            self._published = np.array(chosen.waypoints, dtype=np.float64, copy=True)
            self._publisher.publish(path_message(self._published, self._frame, self._clock.now()))
            self.paths_published += 1


class RosBackend:
    """Services over ROS for a mission (see the module docstring); the Backend of the executive.

    ``ros_arguments`` (a ``--ros-args`` section) remap topics and override the mission's
    configuration as ROS parameters (:mod:`m4bt.ros.parameters`); :attr:`mission` carries the
    result. Raises :class:`~m4bt.config.ConfigError` for a bad parameter.
    """

    def __init__(
        self, mission: Mission, ros_arguments: Sequence[str] = (), node_name: str = "m4bt_executive"
    ):
        self.runtime = RosRuntime(node_name, arguments=list(ros_arguments), spin_in_background=False)
        try:
            self._build(mission)
        except BaseException:
            self.runtime.close()
            raise

    def _build(self, mission: Mission) -> None:
        node = self.runtime.node
        sections = [item.name for item in dataclasses.fields(mission.config)]
        config = declare_config_parameters(node, mission.config, sections)
        problems = config_problems(config)  # the ROS parameters may have changed the mission's choices
        if problems:
            raise ConfigError("; ".join(problems))
        self.mission = dataclasses.replace(mission, config=config)
        self.config = config
        warm_up_kernels(config)  # the first plan must not spend its 1 s budget compiling
        self.clock = RosClock(node.get_clock())
        commands = RobotCommandClient(node, config.ros)
        in_process = config.ros.executive_perception == "in_process"
        self.robot = RosRobot(self.runtime, config, self.clock, lidar_mount(config), commands, in_process)
        remote = None if in_process else RemoteCostmap(self.runtime, config, self.clock)
        follower: ControllerService | None = None
        if config.ros.executive_controller == "nav2":
            from m4bt.ros.nav2 import Nav2FollowPath

            nav2 = Nav2FollowPath(self.runtime, config, self.clock)
            self.robot.external_driver = nav2.driving
            follower = nav2
        stack = build_services(config, self.robot, perception=remote, controller=follower)
        self.remote_costmap = remote
        """The costmap of the perception node (None with in-process perception)."""
        self.pipeline = stack.pipeline
        """The in-process perception pipeline (None with a perception node)."""
        self.path_publisher = PathPublisher(self.runtime, config)
        stack.planner.add_listener(self.path_publisher)
        self.services = stack.services
        self._timer_fired = False
        self._tick_period_s = 1.0 / config.executive.tick_rate_hz
        self._tick_timer = node.create_timer(self._tick_period_s, self._on_tick_timer)
        self.tick_starts_s: deque[float] = deque(maxlen=1000)
        """Clock times at which :meth:`wait_until` let the tree tick (the newest 1000)."""

    def _on_tick_timer(self) -> None:
        self._timer_fired = True

    def restart_ticking(self) -> None:
        """Restart the tick timer's period from now (call when a mission starts)."""
        self._tick_timer.reset()
        self._timer_fired = False

    def wait_until(self, time_s: float) -> None:
        """Spin the node in this thread until the tick timer has fired and the clock reads ``time_s``."""
        while True:
            remaining_s = time_s - self.clock.now()
            if self._timer_fired and remaining_s <= 0.0:
                break
            self.runtime.spin_once(
                min(self._tick_period_s, remaining_s) if self._timer_fired else self._tick_period_s
            )
        self._timer_fired = False
        self.tick_starts_s.append(self.clock.now())

    def spin_for(self, duration_s: float, until: Callable[[], bool] = lambda: False) -> None:
        """Run callbacks for ``duration_s`` of clock time, or until ``until()`` is true."""
        end_s = self.clock.now() + duration_s
        while not until() and (remaining_s := end_s - self.clock.now()) > 0:
            self.runtime.spin_once(remaining_s)

    def close(self) -> None:
        self.runtime.close()


def create_backend(mission: Mission) -> RosBackend:
    """The ``ros`` backend of ``m4bt run``: the services over ROS (DDS as set in the environment)."""
    return RosBackend(mission)
