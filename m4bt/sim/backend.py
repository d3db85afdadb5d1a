"""The ``sim`` backend: a mission's tree drives a simulated M4 in the mission's simulated world.

:func:`create_backend` (named by ``m4bt.executive.BACKENDS``) reads the mission's ``world:``
(:mod:`m4bt.sim.world`), checks its goals against it, and builds the real services on a
:class:`~m4bt.sim.robot.SimRobot`:

* perception: :class:`~m4bt.perception.pipeline.PerceptionPipeline` (every scan fused,
  traversability and costmap every ``perception.traversability_period_s``);
* planning: :class:`~m4bt.planning.astar.GroundPlanner` behind the replanning policy
  :class:`~m4bt.planning.replanning.PathKeeper`;
* control: :class:`~m4bt.planning.controller.LocalController`;
* mode decision: :class:`~m4bt.planning.modes.ModeSelector`.

Each service is wrapped by a recorder that passes calls through unchanged and keeps what the
report needs (plans, timings, the maps the robot built). Time is simulated: the executive's
``wait_until(t)`` steps the robot (and its world) to ``t``. The leaves' long jobs run inline
on the ticking thread (:attr:`SimBackend.executor`), so simulated time waits for them: every
scan is fused, every plan is computed, however long they take in wall time, and a run is
reproducible. A job's result reaches the tree on the tick after it was started.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable

import numpy as np
import numpy.typing as npt
import torch

from m4bt.behaviours.services import Services
from m4bt.clock import Clock, ManualClock, WallClock
from m4bt.config import M4Config
from m4bt.executive import Mission
from m4bt.hardware.interfaces import PointCloudFrame
from m4bt.perception.costmap import traversability_to_cost
from m4bt.perception.models import TraversabilityModel, build_traversability_model
from m4bt.perception.pipeline import PerceptionPipeline
from m4bt.planning.astar import GroundPlanner
from m4bt.planning.controller import LocalController
from m4bt.planning.energy import path_metrics
from m4bt.planning.footprint import FootprintSearch
from m4bt.planning.modes import ModeSelector
from m4bt.planning.replanning import PathKeeper
from m4bt.report import ENERGY_MODES, GridLayer, PlanRecord, RunRecord, Timeline, TimelinePhase
from m4bt.sim.robot import SimRobot
from m4bt.sim.terrain import Material
from m4bt.sim.world import World, goal_errors, load_world
from m4bt.testing import InlineExecutor
from m4bt.tree import TreeLoadError
from m4bt.types import ControlOutput, CostGrid, Mode, PlanResult, Pose2D, Twist2D
from m4bt.warmup import warm_up_kernels

FloatArray = npt.NDArray[np.float64]


# --------------------------------------------------------------------------- recorders


class MapMosaic:
    """The elevation map's layers stitched over the world as the robot moves (for the report).

    World-aligned grids at the elevation map's resolution covering ``extent_m``; each
    :meth:`add` writes the known cells of one snapshot (newer estimates replace older ones).
    """

    def __init__(self, extent_m: tuple[float, float, float, float], resolution_m: float) -> None:
        x_min, x_max, y_min, y_max = extent_m
        self.resolution_m = resolution_m
        self.col0 = math.floor(x_min / resolution_m + 1e-9)
        self.row0 = math.floor(y_min / resolution_m + 1e-9)
        cols = math.ceil(x_max / resolution_m - 1e-9) - self.col0
        rows = math.ceil(y_max / resolution_m - 1e-9) - self.row0
        self.elevation = np.full((rows, cols), np.nan, dtype=np.float32)
        self.traversability = np.full((rows, cols), np.nan, dtype=np.float32)

    def add(
        self,
        elevation_m: npt.NDArray[np.float32],
        traversability: npt.NDArray[np.float32],
        origin_x_m: float,
        origin_y_m: float,
    ) -> None:
        """Write the known cells of one snapshot whose cell (0, 0) has its lower-left corner at the origin."""
        rows, cols = self.elevation.shape
        first_row = round(origin_y_m / self.resolution_m) - self.row0
        first_col = round(origin_x_m / self.resolution_m) - self.col0
        r0, c0 = max(0, first_row), max(0, first_col)
        r1 = min(rows, first_row + elevation_m.shape[0])
        c1 = min(cols, first_col + elevation_m.shape[1])
        if r0 >= r1 or c0 >= c1:
            return
        source = np.s_[r0 - first_row : r1 - first_row, c0 - first_col : c1 - first_col]
        for mosaic, layer in ((self.elevation, elevation_m), (self.traversability, traversability)):
            values = layer[source]
            known = np.isfinite(values)
            mosaic[r0:r1, c0:c1][known] = values[known]

    def layer(self, values: npt.NDArray[np.float32]) -> GridLayer:
        return GridLayer(
            values, self.resolution_m, self.col0 * self.resolution_m, self.row0 * self.resolution_m
        )


class RecordingPerception:
    """The perception service, recording stage timings and feeding a :class:`MapMosaic`.

    Scans taken while ``on_ground()`` is False are dropped and counted: the elevation map reads
    a scan's heights as heights above the ground under the robot (its frame carries a planar
    pose only), which a flying robot's scan is not; even the first tenths of a second of a climb
    would map a pit under the whole field of view.

    ``costmap()`` clears the robot's footprint, as Nav2's costmap does: the cells whose centres
    lie within ``footprint_radius_m`` of ``robot_pose()`` read 0, since the robot stands on them.
    The LiDAR sees little right under the robot, and a false obstacle there would leave the
    planner without a start (START_LETHAL) and the controller without a valid arc.
    """

    def __init__(
        self,
        pipeline: PerceptionPipeline,
        mosaic: MapMosaic,
        on_ground: Callable[[], bool],
        robot_pose: Callable[[], Pose2D],
        footprint_radius_m: float,
    ) -> None:
        self.pipeline = pipeline
        self.mosaic = mosaic
        self.on_ground = on_ground
        self.robot_pose = robot_pose
        self.footprint_radius_m = footprint_radius_m
        self._cleared: tuple[CostGrid, tuple[int, int], CostGrid] | None = None
        self.timings_ms: dict[str, list[float]] = {}
        self.fused_stamps_s: list[float] = []
        self.refresh_stamps_s: list[float] = []
        self.scans_off_ground = 0

    def update(self, frame: PointCloudFrame) -> None:
        if not self.on_ground():
            self.scans_off_ground += 1
            return
        refreshed_before = self.pipeline.last_costmap_stats
        self.pipeline.update(frame)
        self.fused_stamps_s.append(frame.stamp_s)
        for stage, value in self.pipeline.last_timings.items():
            self.timings_ms.setdefault(stage, []).append(value)
        if self.pipeline.last_costmap_stats is not refreshed_before:
            self.refresh_stamps_s.append(frame.stamp_s)
            layers = self.pipeline.layers()
            if layers is not None:
                self.mosaic.add(
                    layers.elevation_m, layers.traversability, layers.origin_x_m, layers.origin_y_m
                )

    def clear_around(self, x_m: float, y_m: float, radius_m: float) -> None:
        self.pipeline.clear_around(x_m, y_m, radius_m)

    def costmap(self) -> CostGrid:
        grid = self.pipeline.costmap()
        pose = self.robot_pose()
        cell = grid.world_to_cell(pose.x, pose.y)
        if self._cleared is not None and self._cleared[0] is grid and self._cleared[1] == cell:
            return self._cleared[2]
        reach = math.ceil(self.footprint_radius_m / grid.resolution_m)
        rows, cols = grid.shape
        r0, r1 = max(cell[0] - reach, 0), min(cell[0] + reach + 1, rows)
        c0, c1 = max(cell[1] - reach, 0), min(cell[1] + reach + 1, cols)
        cleared = grid
        if r0 < r1 and c0 < c1:
            centre_y = grid.origin_y_m + (np.arange(r0, r1) + 0.5) * grid.resolution_m
            centre_x = grid.origin_x_m + (np.arange(c0, c1) + 0.5) * grid.resolution_m
            under = (
                np.hypot(centre_x[None, :] - pose.x, centre_y[:, None] - pose.y) <= self.footprint_radius_m
            )
            window = grid.data[r0:r1, c0:c1]
            if np.any(window[under] > 0):
                data = grid.data.copy()
                data[r0:r1, c0:c1][under] = 0
                data.flags.writeable = False
                cleared = CostGrid(data, grid.resolution_m, grid.origin_x_m, grid.origin_y_m)
        self._cleared = (grid, cell, cleared)
        return cleared


class KeepingPlanner:
    """The ground planner behind the replanning policy and a geofence, recording every result.

    Each request plans afresh on the grid with every cell outside ``fence_m`` (x_min, x_max,
    y_min, y_max; the simulated world) made lethal (``fence_cost``): the mission area ends at
    the world's edge, where the LiDAR sees nothing and the costmap would stay unknown, so an
    optimistic planner would route round walls through the void. :class:`PathKeeper` then keeps
    the current path to the same goal unless the new one is clearly better or the current one
    is no longer valid.

    With ``footprint_search`` the grid is then made the search's (the robot's footprint against
    the controller's obstacle estimate, :class:`~m4bt.planning.footprint.FootprintSearch`).

    A found path ends at the goal itself: the planner's waypoints end at the centre of the goal's
    cell, up to 0.07 m from the goal, while the controller stops within its goal tolerance of the
    path's end and GoalReached asks for that tolerance from the goal, so the robot could stop
    where the tree does not count the goal reached. The added last segment lies inside the goal's
    cell (its few joules are not added to the plan's energy).
    """

    def __init__(
        self,
        planner: GroundPlanner,
        keeper: PathKeeper,
        clock: Clock,
        fence_m: tuple[float, float, float, float] | None = None,
        fence_cost: int = 100,
        footprint_search: FootprintSearch | None = None,
    ) -> None:
        self.planner = planner
        self.keeper = keeper
        self.clock = clock
        self.fence_m = fence_m
        self.fence_cost = fence_cost
        self.footprint_search = footprint_search
        self.records: list[PlanRecord] = []
        self._current: PlanResult | None = None
        self._current_goal: tuple[float, float] | None = None

    def fenced(self, grid: CostGrid) -> CostGrid:
        """``grid`` with the cells outside the fence set to ``fence_cost`` (a copy; ``grid`` itself
        when there is no fence)."""
        if self.fence_m is None:
            return grid
        x_min, x_max, y_min, y_max = self.fence_m
        rows, cols = grid.shape
        centre_x = grid.origin_x_m + (np.arange(cols) + 0.5) * grid.resolution_m
        centre_y = grid.origin_y_m + (np.arange(rows) + 0.5) * grid.resolution_m
        outside = ((centre_y < y_min) | (centre_y > y_max))[:, None] | (
            (centre_x < x_min) | (centre_x > x_max)
        )[None, :]
        data = grid.data.copy()
        data[outside] = self.fence_cost
        return CostGrid(data, grid.resolution_m, grid.origin_x_m, grid.origin_y_m)

    def plan(self, grid: CostGrid, start_xy: tuple[float, float], goal_xy: tuple[float, float]) -> PlanResult:
        grid = self.fenced(grid)
        if self.footprint_search is not None:
            grid = self.footprint_search.apply(grid, start_xy)
        fresh = self.planner.plan(grid, start_xy, goal_xy)
        current = self._current if goal_xy == self._current_goal else None
        chosen = _ending_at(self.keeper.choose(current, fresh, grid), goal_xy)
        self._current, self._current_goal = (chosen, goal_xy) if chosen.found else (None, None)
        self.records.append(
            PlanRecord(
                stamp_s=self.clock.now(),
                start_xy=(float(start_xy[0]), float(start_xy[1])),
                goal_xy=(float(goal_xy[0]), float(goal_xy[1])),
                reason=chosen.reason,
                waypoints=np.asarray(chosen.waypoints, dtype=np.float64),
                length_m=chosen.length_m,
                energy_j=chosen.energy_j,
                terrain_cost=chosen.terrain_cost,
                max_cost=chosen.max_cost,
                planning_ms=fresh.planning_time_s * 1e3,
            )
        )
        return chosen


def _ending_at(plan: PlanResult, goal_xy: tuple[float, float]) -> PlanResult:
    """``plan`` with ``goal_xy`` appended to its waypoints when it is found and does not end there."""
    if not plan.found or len(plan.waypoints) == 0 or math.dist(plan.waypoints[-1], goal_xy) == 0.0:
        return plan
    waypoints = np.vstack([plan.waypoints, np.asarray(goal_xy, dtype=np.float64)])
    extra_m = math.dist(plan.waypoints[-1], goal_xy)
    return dataclasses.replace(plan, waypoints=waypoints, length_m=plan.length_m + extra_m)


class RecordingController:
    """The local controller, recording the time (clock) and wall time of every step."""

    def __init__(self, controller: LocalController, timer: Clock) -> None:
        self.controller = controller
        self.timer = timer
        self.step_ms: list[float] = []
        self.stamps_s: list[float] = []

    def reset(self) -> None:
        self.controller.reset()

    def motion_is_safe(self, pose: Pose2D, grid: CostGrid, forward_m: float, turn_rad: float) -> bool:
        return self.controller.motion_is_safe(pose, grid, forward_m, turn_rad)

    def compute(
        self, pose: Pose2D, velocity: Twist2D, path_xy: FloatArray, grid: CostGrid, now_s: float
    ) -> ControlOutput:
        started_s = self.timer.now()
        output = self.controller.compute(pose, velocity, path_xy, grid, now_s)
        self.step_ms.append((self.timer.now() - started_s) * 1e3)
        self.stamps_s.append(now_s)
        return output


# --------------------------------------------------------------------------- reference map


def reference_costmap(world: World, config: M4Config, estimator: TraversabilityModel) -> CostGrid:
    """The costmap the perception would build from perfect data: the traversability network run on
    the world's true heights (every cell known) at the elevation map's resolution, with the
    thesis's T -> C rule. The terrain cost of a driven path is measured on it, so that runs with
    different planners over the same world are scored alike (docs/missions.md)."""
    resolution_m = config.elevation_map.resolution_m
    x_min, x_max, y_min, y_max = world.extent_m
    xs = np.arange(x_min + resolution_m / 2.0, x_max, resolution_m)
    ys = np.arange(y_min + resolution_m / 2.0, y_max, resolution_m)
    heights = world.terrain.height_at(*np.meshgrid(xs, ys)).astype(np.float32)
    device = estimator.device
    traversability = estimator.infer(
        torch.from_numpy(heights).to(device), torch.ones(heights.shape, dtype=torch.bool, device=device)
    )
    cost = traversability_to_cost(traversability.cpu().numpy(), config.costmap)
    return CostGrid(np.ascontiguousarray(cost), resolution_m, x_min, y_min)


def driven_terrain_cost(timeline: Timeline, grid: CostGrid, config: M4Config) -> float:
    """Terrain cost of the ground-phase stretches of the timeline on ``grid``, in the costmap's cell
    units: the line integral of T = C / 100 divided by ``costmap.resolution_m`` (as the planner's)."""
    on_ground = timeline.phase == TimelinePhase.GROUND
    points = np.stack([timeline.x_m, timeline.y_m], axis=1)
    total = 0.0
    change = np.flatnonzero(np.diff(on_ground.astype(np.int8))) + 1
    for stretch, mask in zip(np.split(points, change), np.split(on_ground, change), strict=True):
        if mask[0] and len(stretch) >= 2:
            metrics = path_metrics(grid, stretch, config.energy, config.planner)
            total += metrics.terrain_cost * grid.resolution_m / config.costmap.resolution_m
    return total


# --------------------------------------------------------------------------- the backend


class SimBackend:
    """Services on a simulated robot, a simulated clock, and the record of the run.

    ``executor`` runs the leaves' jobs inline, so that simulated time waits for them.
    """

    def __init__(self, mission: Mission, world: World, wall: Clock | None = None) -> None:
        config = mission.config
        self.mission = mission
        self.config = config
        self.world = world
        self.wall: Clock = wall if wall is not None else WallClock()
        sim_clock = ManualClock()
        self.clock: Clock = sim_clock
        """Simulated time: the robot moves it as it steps."""
        self.executor = InlineExecutor()
        self.robot = SimRobot(world, sim_clock, config)
        estimator = build_traversability_model(config.traversability, config.perception.device)
        self.estimator = estimator
        pipeline = PerceptionPipeline(config, model=estimator, timer=self.wall)
        self.mosaic = MapMosaic(world.extent_m, config.elevation_map.resolution_m)
        self.perception = RecordingPerception(
            pipeline,
            self.mosaic,
            self.robot_on_ground,
            self.robot.pose,
            footprint_radius_m=config.robot.track_width_m / 2.0,
        )
        self.planner = KeepingPlanner(
            GroundPlanner(config.planner, config.energy, clock=self.wall),
            PathKeeper(config.planner, config.energy),
            self.clock,
            fence_m=world.extent_m,
            fence_cost=config.planner.lethal_cost,
            footprint_search=FootprintSearch.from_config(config) if config.planner.footprint_search else None,
        )
        self.controller = RecordingController(LocalController.from_config(config), self.wall)
        self.services = Services(
            robot=self.robot,
            perception=self.perception,
            planner=self.planner,
            controller=self.controller,
            mode_selector=ModeSelector(config.modes, config.energy),
        )
        self.warmup_s = warm_up_kernels(config, self.wall)
        """Wall seconds spent compiling (or loading) the numba kernels before the mission's clock."""
        self._samples: list[tuple[float, ...]] = []
        self._wall_start_s = math.nan
        self._wall_end_s = math.nan
        self._sample()

    # ----------------------------------------------------------------- Backend protocol

    def wait_until(self, time_s: float) -> None:
        """Step the simulated robot and world to ``time_s`` and sample the timeline."""
        if math.isnan(self._wall_start_s):
            self._wall_start_s = self.wall.now()
        dt_s = time_s - self.clock.now()
        if dt_s > 0.0:
            self.robot.step(dt_s)
        self._sample()
        self._wall_end_s = self.wall.now()

    def close(self) -> None:
        """Nothing to release: the simulation lives in this process and its threads are the caller's."""

    # ----------------------------------------------------------------- reporting

    def energy_used_j(self) -> float:
        return self.robot.energy_j()

    def robot_on_ground(self) -> bool:
        """True while the robot is in ground mode (a transform to aerial, which keeps it on its wheels,
        included): from the end of a transform to aerial to the end of the transform back, it may
        be in the air."""
        return self.robot.mode() is Mode.GROUND

    def _sample(self) -> None:
        """One timeline row: time, truth pose, phase, energy by mode."""
        truth = self.robot.truth()
        energy = self.robot.energy_by_mode_j()
        phase = TimelinePhase.GROUND
        if self._samples:
            last = self._samples[-1]
            if energy["aerial"] > last[5 + ENERGY_MODES.index("aerial")]:
                phase = TimelinePhase.FLYING
            elif energy["transform"] > last[5 + ENERGY_MODES.index("transform")]:
                phase = TimelinePhase.TRANSFORMING
        self._samples.append(
            (self.clock.now(), truth.x, truth.y, truth.yaw, phase, *(energy[mode] for mode in ENERGY_MODES))
        )

    def timeline(self) -> Timeline:
        rows = np.asarray(self._samples, dtype=np.float64)
        t, x, y = rows[:, 0], rows[:, 1], rows[:, 2]
        step_m = np.hypot(np.diff(x, prepend=x[0]), np.diff(y, prepend=y[0]))
        step_s = np.diff(t, prepend=t[0])
        speed = np.divide(step_m, step_s, out=np.zeros_like(step_m), where=step_s > 0)
        return Timeline(
            t_s=t,
            x_m=x,
            y_m=y,
            yaw_rad=rows[:, 3],
            speed_mps=speed,
            phase=rows[:, 4].astype(np.int8),
            energy_j=rows[:, 5:],
        )

    def settle(self) -> tuple[bool, float]:
        """Run the simulation on (at most ``report.stop_check_s``) until the robot rests: wheels
        still, no transform or flight drawing energy (a mission can end during a landing, when
        the robot is over its goal).

        Returns whether it came to rest and how long it took (s). Called after the mission
        ended, when the executive has commanded the robot to stop.
        """
        start_s = self.clock.now()
        period_s = 1.0 / self.config.drive.loop_rate_hz
        while True:
            before = self.robot.energy_by_mode_j()
            resting = not any(self.robot.wheel_speeds_mps())
            if self.clock.now() - start_s >= self.config.report.stop_check_s:
                return resting, self.clock.now() - start_s
            self.robot.step(period_s)
            after = self.robot.energy_by_mode_j()
            if resting and after["aerial"] == before["aerial"] and after["transform"] == before["transform"]:
                return True, self.clock.now() - start_s - period_s

    def run_record(self) -> RunRecord:
        """Everything the run showed, for ``summary.json`` and ``report.png`` (call once, at the end)."""
        wall_s = self._wall_end_s - self._wall_start_s if not math.isnan(self._wall_start_s) else 0.0
        timeline = self.timeline()
        scans_skipped = self.robot.scans_skipped
        stopped, stop_time_s = self.settle()
        status = self.robot.status()
        energy = self.robot.energy_by_mode_j()
        terrain = self.world.terrain
        loose = np.isin(terrain.material, (Material.CLOTH, Material.RUBBLE)).astype(np.float32)
        reference = reference_costmap(self.world, self.config, self.estimator)
        costmap = self.perception.costmap()
        config = self.config
        tick_hz = config.executive.tick_rate_hz
        return RunRecord(
            world_name=self.world.name,
            start=self.world.start,
            goals=self.mission.goals,
            obstacle_height_m=config.robot.ground_clearance_m,
            world_height=GridLayer(
                terrain.height_m, terrain.resolution_m, terrain.origin_x_m, terrain.origin_y_m
            ),
            loose_ground=GridLayer(loose, terrain.resolution_m, terrain.origin_x_m, terrain.origin_y_m),
            elevation=self.mosaic.layer(self.mosaic.elevation),
            traversability=self.mosaic.layer(self.mosaic.traversability),
            costmap=world_costmap(costmap, self.world.extent_m),
            plans=tuple(self.planner.records),
            timeline=timeline,
            energy_by_mode_j=energy,
            distance_by_mode_m={"ground": status.ground_distance_m, "aerial": status.flight_distance_m},
            terrain_cost=driven_terrain_cost(timeline, reference, config),
            lethal_contacts=status.lethal_contacts,
            contact_points=tuple((event.stamp_s, event.x_m, event.y_m) for event in status.contacts),
            perception_ms=self.perception.timings_ms,
            control_ms=self.controller.step_ms,
            stage_stamps_s={
                "scan_fusion": self.perception.fused_stamps_s,
                "traversability": self.perception.refresh_stamps_s,
                "planning": [plan.stamp_s for plan in self.planner.records],
                "control": self.controller.stamps_s,
            },
            counts={
                "scans_fused": len(self.perception.fused_stamps_s),
                "scans_skipped": scans_skipped,
                "scans_off_ground": self.perception.scans_off_ground,
                "scans_rejected": self._scans_rejected(),
                "traversability_refreshes": len(self.perception.refresh_stamps_s),
                "plans": len(self.planner.records),
                "control_steps": len(self.controller.stamps_s),
                "transforms": status.transforms,
                "flights": status.flights,
                "refused_requests": sum(status.refused.values()),
            },
            fidelity={
                "lidar_points_per_scan": config.sim.lidar_points_per_scan,
                "scan_rate_hz": config.sim.lidar_scan_rate_hz,
                "traversability_max_rate_hz": _rate(config.perception.traversability_period_s, tick_hz),
                "planning_max_rate_hz": min(config.planner.replan_rate_hz, tick_hz),
                "control_max_rate_hz": min(config.controller.rate_hz, tick_hz),
                "tick_rate_hz": tick_hz,
                "device": str(self.perception.pipeline.device),
            },
            robot_stopped=stopped,
            stop_time_s=stop_time_s,
            wall_s=wall_s,
        )

    def _scans_rejected(self) -> int:
        totals = self.perception.pipeline.totals
        return int(totals.rejected_stamp + totals.rejected_pose)


def _rate(period_s: float, tick_hz: float) -> float:
    """The most refreshes per second a period allows (0: one per scan, bounded by the tick rate)."""
    return tick_hz if period_s <= 0 else min(1.0 / period_s, tick_hz)


def world_costmap(grid: CostGrid, extent_m: tuple[float, float, float, float]) -> GridLayer:
    """The part of ``grid`` over the world, as a float layer with NaN for unknown cells."""
    x_min, x_max, y_min, y_max = extent_m
    r0, c0 = grid.world_to_cell(x_min, y_min)
    r1, c1 = grid.world_to_cell(x_max - 1e-9, y_max - 1e-9)
    rows, cols = grid.shape
    r0, c0 = max(r0, 0), max(c0, 0)
    r1, c1 = min(r1 + 1, rows), min(c1 + 1, cols)
    values = grid.data[r0:r1, c0:c1].astype(np.float32)
    values[values < 0] = np.nan
    x0, y0 = grid.origin_x_m + c0 * grid.resolution_m, grid.origin_y_m + r0 * grid.resolution_m
    return GridLayer(values, grid.resolution_m, x0, y0)


# --------------------------------------------------------------------------- factory


def create_backend(mission: Mission) -> SimBackend:
    """The simulator for ``mission``: its ``world:`` (every problem as a TreeLoadError with
    file:line), goals checked against it, the real services on a simulated robot."""
    world = load_world(mission.file, mission.config)
    errors = goal_errors(mission.file, mission.goals, world)
    if errors:
        raise TreeLoadError(errors)
    return SimBackend(mission, world)
