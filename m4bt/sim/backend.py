"""The ``sim`` backend: a mission's tree drives a simulated M4 in the mission's simulated world.

:func:`create_backend` (the factory of the ``sim`` spec, :mod:`m4bt.sim.spec`) reads the
mission's ``world:`` (:mod:`m4bt.sim.world`), checks its goals against it, and builds the
services of every backend (:func:`m4bt.stack.build_services`: perception, the planning service,
controller, mode selector, with their rules) on a :class:`~m4bt.sim.robot.SimRobot`, the
world's extent as the planner's fence.

Perception and control are wrapped by recorders that pass calls through unchanged, and a
listener of the planning service keeps every plan: what the report needs (plans, timings, the
maps the robot built). Time is simulated: the executive's
``wait_until(t)`` steps the robot (and its world) to ``t``. The leaves' long jobs run inline
on the ticking thread (:attr:`SimBackend.executor`), so simulated time waits for them: every
scan is fused, every plan is computed, however long they take in wall time, and a run is
reproducible. A job's result reaches the tree on the tick after it was started.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import numpy.typing as npt
import torch

from m4bt.behaviours.services import ControllerService, PerceptionService
from m4bt.behaviours.worker import InlineExecutor
from m4bt.clock import Clock, ManualClock, WallClock
from m4bt.config import M4Config
from m4bt.executive.mission import Mission
from m4bt.hardware.interfaces import PointCloudFrame
from m4bt.perception.costmap import traversability_to_cost
from m4bt.perception.models import TraversabilityModel, build_traversability_model, costmap_prior
from m4bt.perception.pipeline import PerceptionPipeline
from m4bt.perception.traversability import corrected_for_prior
from m4bt.planning import raster
from m4bt.planning.energy import COST_MAX, cell_codes, checked_waypoints, world_to_cell_units
from m4bt.planning.service import PlanAttempt
from m4bt.report import ENERGY_MODES, GridLayer, PlanRecord, RunRecord, Timeline, TimelinePhase
from m4bt.sim.robot import SimRobot
from m4bt.sim.terrain import Material
from m4bt.sim.world import World, goal_errors, load_world
from m4bt.stack import build_services
from m4bt.tree import TreeLoadError
from m4bt.types import ControlOutput, CostGrid, Mode, Pose2D, Twist2D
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

    ``source`` is the stack's perception (its costmap has the robot's footprint cleared);
    ``pipeline`` the in-process pipeline behind it, whose timings and layers are recorded. The
    scans the pipeline drops because the robot was off the ground are neither fused nor recorded.
    """

    def __init__(self, source: PerceptionService, pipeline: PerceptionPipeline, mosaic: MapMosaic) -> None:
        self.source = source
        self.pipeline = pipeline
        self.mosaic = mosaic
        self.timings_ms: dict[str, list[float]] = {}
        self.fused_stamps_s: list[float] = []
        self.refresh_stamps_s: list[float] = []

    def update(self, frame: PointCloudFrame) -> None:
        refreshed_before = self.pipeline.last_costmap_stats
        off_ground_before = self.pipeline.scans_off_ground
        self.source.update(frame)
        if self.pipeline.scans_off_ground != off_ground_before:
            return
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
        self.source.clear_around(x_m, y_m, radius_m)

    def costmap(self) -> CostGrid:
        return self.source.costmap()


class PlanRecorder:
    """Keeps a :class:`PlanRecord` of every planning request (a listener of the planning service)."""

    def __init__(self, clock: Clock) -> None:
        self.clock = clock
        self.records: list[PlanRecord] = []

    def __call__(self, attempt: PlanAttempt) -> None:
        chosen = attempt.chosen
        self.records.append(
            PlanRecord(
                stamp_s=self.clock.now(),
                start_xy=attempt.start_xy,
                goal_xy=attempt.goal_xy,
                reason=chosen.reason,
                waypoints=np.asarray(chosen.waypoints, dtype=np.float64),
                length_m=chosen.length_m,
                energy_j=chosen.energy_j,
                terrain_cost=chosen.terrain_cost,
                max_cost=chosen.max_cost,
                planning_ms=attempt.fresh.planning_time_s * 1e3,
            )
        )


class RecordingController:
    """The local controller, recording the time (clock) and wall time of every step."""

    def __init__(self, controller: ControllerService, timer: Clock) -> None:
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


def reference_costmaps(
    world: World, config: M4Config, estimator: TraversabilityModel
) -> tuple[CostGrid, CostGrid]:
    """The costmap the perception would build from perfect data: the traversability network run on
    the world's true heights (every cell known) at the elevation map's resolution, its T corrected
    as the pipeline corrects it (``perception.prior_correction``), with the thesis's T -> C rule;
    and beside it the same map from the network's own T (the two are one map without a
    correction). The terrain cost of a driven path is measured on them, so that runs with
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

    def costmap_of(values: torch.Tensor) -> CostGrid:
        cost = traversability_to_cost(values.cpu().numpy(), config.costmap)
        return CostGrid(np.ascontiguousarray(cost), resolution_m, x_min, y_min)

    own = costmap_of(traversability)
    prior = costmap_prior(estimator, config.perception)
    return (own if prior is None else costmap_of(corrected_for_prior(traversability, prior))), own


MEASURED_COST = np.concatenate([np.arange(COST_MAX + 1, dtype=np.float64), np.zeros(255 - COST_MAX)])
"""Value code (``m4bt.planning.energy.value_codes``) -> cost, for measuring a driven path: every
cost 0..100 counts as itself, an impassable one's too (the planner's table blocks those, and
counted them 0); unknown counts 0."""


def driven_terrain_cost(timeline: Timeline, grid: CostGrid, config: M4Config) -> float:
    """Terrain cost of the ground-phase stretches of the timeline on ``grid``, in the costmap's cell
    units: the line integral of T = C / 100 divided by ``costmap.resolution_m`` (as the planner's),
    with every cell at its own cost, the lethal ones included (``MEASURED_COST``)."""
    on_ground = timeline.phase == TimelinePhase.GROUND
    points = np.stack([timeline.x_m, timeline.y_m], axis=1)
    codes, _ = cell_codes(grid)
    total = 0.0
    change = np.flatnonzero(np.diff(on_ground.astype(np.int8))) + 1
    for stretch, mask in zip(np.split(points, change), np.split(on_ground, change), strict=True):
        if mask[0] and len(stretch) >= 2:
            _, cost_cells, _, _ = raster.polyline_integral(
                codes, MEASURED_COST, world_to_cell_units(grid, checked_waypoints(stretch))
            )
            total += cost_cells / COST_MAX * grid.resolution_m / config.costmap.resolution_m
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
        stack = build_services(config, self.robot, model=estimator, timer=self.wall, world_m=world.extent_m)
        assert stack.pipeline is not None  # the simulator perceives in process
        self.mosaic = MapMosaic(world.extent_m, config.elevation_map.resolution_m)
        self.pipeline = stack.pipeline
        self.perception = RecordingPerception(stack.perception, stack.pipeline, self.mosaic)
        self.planner = stack.planner
        self.plans = PlanRecorder(self.clock)
        self.planner.add_listener(self.plans)
        self.controller = RecordingController(stack.controller, self.wall)
        self.services = dataclasses.replace(
            stack.services, perception=self.perception, controller=self.controller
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
        reference, reference_network_t = reference_costmaps(self.world, self.config, self.estimator)
        costmap = self.perception.costmap()
        config = self.config
        tick_hz = config.executive.tick_rate_hz
        return RunRecord(
            world_name=self.world.name,
            geofence_polygon_m=config.planner.geofence_polygon_m,
            keepout_zones_m=config.planner.keepout_zones_m,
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
            plans=tuple(self.plans.records),
            timeline=timeline,
            energy_by_mode_j=energy,
            distance_by_mode_m={"ground": status.ground_distance_m, "aerial": status.flight_distance_m},
            terrain_cost=driven_terrain_cost(timeline, reference, config),
            terrain_cost_network_t=driven_terrain_cost(timeline, reference_network_t, config),
            lethal_contacts=status.lethal_contacts,
            contact_points=tuple((event.stamp_s, event.x_m, event.y_m) for event in status.contacts),
            perception_ms=self.perception.timings_ms,
            control_ms=self.controller.step_ms,
            stage_stamps_s={
                "scan_fusion": self.perception.fused_stamps_s,
                "traversability": self.perception.refresh_stamps_s,
                "planning": [plan.stamp_s for plan in self.plans.records],
                "control": self.controller.stamps_s,
            },
            counts={
                "scans_fused": len(self.perception.fused_stamps_s),
                "scans_skipped": scans_skipped,
                "scans_off_ground": self.pipeline.scans_off_ground,
                "scans_rejected": self._scans_rejected(),
                "traversability_refreshes": len(self.perception.refresh_stamps_s),
                "plans": len(self.plans.records),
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
                "device": str(self.pipeline.device),
            },
            robot_stopped=stopped,
            stop_time_s=stop_time_s,
            wall_s=wall_s,
        )

    def _scans_rejected(self) -> int:
        totals = self.pipeline.totals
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
