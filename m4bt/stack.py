"""One service stack for every backend: perception, planner, controller and mode selector with the same rules.

:func:`build_services` is what the simulator (:mod:`m4bt.sim.backend`), the ROS backend
(:mod:`m4bt.ros.backend`) and any later backend call. A backend gives the robot and, where it
has its own, the perception source (a costmap from another node) or the path follower (Nav2);
the rules come from here and apply whatever the backend:

* the perception pipeline drops the scans taken while the robot is off the ground
  (:class:`~m4bt.perception.pipeline.PerceptionPipeline`, ``on_ground``);
* the costmap the leaves see has the robot's footprint cleared
  (:class:`~m4bt.perception.costmap.FootprintClearing`, radius: half the track width);
* the planner fences plans inside the mission area, keeps the current path unless a new one is
  clearly better, and ends every path at the goal (:class:`~m4bt.planning.service.PlanningService`);
* the controller is :class:`~m4bt.planning.controller.LocalController`, which keeps the robot's
  body out of the same mission area; the mode selector is :class:`~m4bt.planning.modes.ModeSelector`.
  (A backend's own path follower, such as Nav2's, keeps to its own costmap's zones.)
"""

from __future__ import annotations

import dataclasses

from m4bt.behaviours.services import ControllerService, PerceptionService, Services
from m4bt.clock import Clock
from m4bt.config import M4Config
from m4bt.hardware.interfaces import PointCloudFrame, Robot
from m4bt.perception.costmap import FootprintClearing
from m4bt.perception.pipeline import PerceptionPipeline, TraversabilityModel
from m4bt.planning.controller import LocalController
from m4bt.planning.geofence import Bounds
from m4bt.planning.modes import ModeSelector
from m4bt.planning.service import PlanningService
from m4bt.types import CostGrid, Mode


class RobotPerception:
    """A perception service whose costmap has the robot's footprint cleared (at the robot's pose now)."""

    def __init__(self, source: PerceptionService, robot: Robot, clearing: FootprintClearing) -> None:
        self.source = source
        self._robot = robot
        self._clearing = clearing

    def update(self, frame: PointCloudFrame) -> None:
        self.source.update(frame)

    def costmap(self) -> CostGrid:
        pose = self._robot.pose()
        return self._clearing.apply(self.source.costmap(), pose.x, pose.y)

    def clear_around(self, x_m: float, y_m: float, radius_m: float) -> None:
        self.source.clear_around(x_m, y_m, radius_m)


@dataclasses.dataclass(frozen=True)
class ServiceStack:
    """What :func:`build_services` built: the leaves' services and the parts a backend may report on."""

    services: Services
    pipeline: PerceptionPipeline | None
    """The in-process perception pipeline (None when the backend gave its own perception source)."""
    perception: RobotPerception
    planner: PlanningService
    controller: ControllerService


def build_services(
    config: M4Config,
    robot: Robot,
    *,
    perception: PerceptionService | None = None,
    controller: ControllerService | None = None,
    model: TraversabilityModel | None = None,
    timer: Clock | None = None,
    world_m: Bounds | None = None,
) -> ServiceStack:
    """The services of a mission with ``config`` on ``robot`` (see the module docstring).

    ``perception`` replaces the in-process pipeline (whose traversability ``model`` defaults to
    the configured one), ``controller`` the built-in controller. ``timer`` measures stage times and
    the planner's time budget (default: the wall clock). ``world_m`` is the world's extent when
    the backend knows it (the simulator): plans stay inside it as inside ``planner.geofence_m``.
    """
    pipeline = None
    if perception is None:
        pipeline = PerceptionPipeline(
            config, model=model, timer=timer, on_ground=lambda: robot.mode() is Mode.GROUND
        )
        perception = pipeline
    view = RobotPerception(perception, robot, FootprintClearing(config.robot.track_width_m / 2.0))
    planner = PlanningService(config, timer=timer, area_m=world_m)
    follower = controller if controller is not None else LocalController.from_config(config, planner.area)
    services = Services(
        robot=robot,
        perception=view,
        planner=planner,
        controller=follower,
        mode_selector=ModeSelector(config.modes, config.energy, config.flight),
    )
    return ServiceStack(services, pipeline, view, planner, follower)
