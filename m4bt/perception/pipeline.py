"""The perception service: one scan in, elevation map -> traversability -> world costmap out.

:class:`PerceptionPipeline` implements the behaviours' ``PerceptionService`` protocol
(``update(frame)``, ``costmap()``). The perception leaf calls :meth:`PerceptionPipeline.update`
in a worker; :meth:`PerceptionPipeline.costmap` and :meth:`PerceptionPipeline.layers` return
immutable snapshots and are safe to call from the ticking thread meanwhile. ``update``
itself is called from one thread at a time.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable

import torch

from m4bt.clock import Clock, WallClock
from m4bt.config import M4Config
from m4bt.hardware.interfaces import PointCloudFrame
from m4bt.perception.costmap import Costmap, CostmapUpdateStats
from m4bt.perception.device import resolve_device
from m4bt.perception.elevation_map import ElevationLayers, ElevationMap, ScanStats
from m4bt.perception.models import TraversabilityModel, build_traversability_model, costmap_prior
from m4bt.perception.steps import CapabilityLimits, judge_steps_where_unjudged
from m4bt.perception.traversability import corrected_for_prior
from m4bt.types import CostGrid


def perception_threads(requested: int) -> int:
    """Intra-op threads for perception: ``requested`` when > 0, else half the CPUs this process
    may run on (its affinity), at least 1 (see ``PerceptionConfig.torch_threads``)."""
    if requested > 0:
        return requested
    return max(1, len(os.sched_getaffinity(0)) // 2)


class PerceptionPipeline:
    """Runs every scan through the elevation map, then the traversability model and the costmap.

    ``config.perception.traversability_period_s`` > 0 refreshes traversability and the costmap
    at most that often (by scan stamps); every accepted scan is fused.

    A scan taken while ``on_ground()`` is False is dropped and counted (:attr:`scans_off_ground`):
    the elevation map reads a scan's heights as heights above the ground under the robot (its
    frame carries a planar pose only), which a flying robot's scan is not; even the first tenths
    of a second of a climb would map a pit under the whole field of view. Every backend gives it
    (:func:`m4bt.stack.build_services`, the ROS perception node); None: the robot never leaves
    the ground. ``device`` overrides
    ``config.perception.device``; ``model`` defaults to the one ``config.traversability.model``
    names (:func:`~m4bt.perception.models.build_traversability_model`); ``timer`` (default:
    the wall clock) only measures :attr:`last_timings`. torch's intra-op threads for the process
    become :func:`perception_threads` of ``config.perception.torch_threads``, and each update
    sets them so again if other code changed them.
    """

    def __init__(
        self,
        config: M4Config,
        device: torch.device | str | None = None,
        model: TraversabilityModel | None = None,
        timer: Clock | None = None,
        on_ground: Callable[[], bool] | None = None,
    ) -> None:
        self.config = config
        self.on_ground = on_ground
        self.scans_off_ground = 0
        """Scans dropped because the robot was off the ground when they came."""
        self.threads = perception_threads(config.perception.torch_threads)
        """torch's intra-op threads while this pipeline runs (set again by :meth:`update` if changed)."""
        torch.set_num_threads(self.threads)
        self.device = resolve_device(device if device is not None else config.perception.device)
        self.elevation_map = ElevationMap(config.elevation_map, self.device)
        self.model = (
            model if model is not None else build_traversability_model(config.traversability, self.device)
        )
        self.world_costmap = Costmap(config.costmap)
        self._prior = costmap_prior(self.model, config.perception)
        """The training prior the costmap's T is corrected to (``perception.prior_correction``),
        None: the model's T as it is."""
        self._wanted: torch.Tensor | None = None
        """The cells of the traversability layer that the costmap reads (built at the first refresh)."""
        self._limits = CapabilityLimits.of(
            config.traversability.capability, config.robot.track_width_m, config.robot.ground_clearance_m
        )
        self.last_step_cells = 0
        """Cells the last refresh judged by the step rule where the model gave no T
        (``perception.step_rule_where_unjudged``)."""
        self._timer = timer or WallClock()
        self._last_refresh_s = -math.inf
        self._layers: ElevationLayers | None = None
        self.last_scan_stats: ScanStats | None = None
        """What the last :meth:`update` did to its scan."""
        self.last_costmap_stats: CostmapUpdateStats | None = None
        """What the last refresh did to the costmap (None before the first)."""
        self.last_timings: dict[str, float] = {}
        """Milliseconds of the last update per stage: fusion_ms, traversability_ms, costmap_ms
        (0 when the stage did not run), total_ms."""

    def update(self, frame: PointCloudFrame) -> None:
        """Fuse one scan; refresh traversability and the costmap when due. Bad scans, and scans
        taken off the ground, are counted and dropped."""
        if self.on_ground is not None and not self.on_ground():
            self.scans_off_ground += 1
            return
        if torch.get_num_threads() != self.threads:
            # torch's count is OpenMP's, which other code in the process may set: numba's OpenMP
            # threading layer (the simulator's LiDAR) sets it to every CPU on its first launch.
            torch.set_num_threads(self.threads)
        start_s = self._timer.now()
        stats = self.elevation_map.update(
            frame.points, frame.sensor_origin, frame.pose, frame.stamp_s, frame.ground_z_m
        )
        self.last_scan_stats = stats
        self._synchronise()
        fused_s = inferred_s = costed_s = self._timer.now()
        accepted = stats.rejected_stamp == 0 and stats.rejected_pose == 0
        period_s = self.config.perception.traversability_period_s
        if accepted and frame.stamp_s - self._last_refresh_s >= period_s:
            self._last_refresh_s = frame.stamp_s
            elevation_map = self.elevation_map
            changed = elevation_map.take_changed()
            wanted = self._wanted_cells()
            if self.config.perception.incremental_traversability:
                traversability = self.model.infer(
                    elevation_map.elevation,
                    elevation_map.valid,
                    changed=changed,
                    previous=elevation_map.traversability,
                    wanted=wanted,
                )
            else:
                traversability = self.model.infer(elevation_map.elevation, elevation_map.valid, wanted=wanted)
            if self.config.perception.step_rule_where_unjudged:
                traversability, self.last_step_cells = judge_steps_where_unjudged(
                    traversability,
                    elevation_map.elevation,
                    elevation_map.valid,
                    elevation_map.resolution_m,
                    self._limits,
                    wanted,
                )
            elevation_map.set_traversability(traversability)
            if self._prior is not None:
                traversability = corrected_for_prior(traversability, self._prior)
            self._synchronise()
            inferred_s = self._timer.now()
            origin_x, origin_y = elevation_map.grid_origin
            self.last_costmap_stats = self.world_costmap.update_from_elevation(
                traversability,
                origin_x,
                origin_y,
                elevation_map.resolution_m,
                (frame.pose.x, frame.pose.y),
            )
            costed_s = self._timer.now()
        if accepted:
            self._layers = self.elevation_map.snapshot()
        end_s = self._timer.now()
        self.last_timings = {
            "fusion_ms": (fused_s - start_s) * 1e3,
            "traversability_ms": (inferred_s - fused_s) * 1e3,
            "costmap_ms": (costed_s - inferred_s) * 1e3,
            "total_ms": (end_s - start_s) * 1e3,
        }

    def _wanted_cells(self) -> torch.Tensor | None:
        """The elevation map's cells whose traversability the costmap reads (its crop), with
        ``perception.traversability_area`` 'crop'; None ('map': every cell)."""
        if self.config.perception.traversability_area == "map":
            return None
        if self._wanted is None:
            cells = self.elevation_map.cells
            rows, cols = self.world_costmap.crop_slices(cells, cells, self.elevation_map.resolution_m)
            self._wanted = torch.zeros((cells, cells), dtype=torch.bool, device=self.device)
            self._wanted[rows, cols] = True
        return self._wanted

    def costmap(self) -> CostGrid:
        """The latest world costmap (read-only snapshot; cheap when unchanged)."""
        return self.world_costmap.grid()

    def clear_around(self, x_m: float, y_m: float, radius_m: float) -> None:
        """Forget the map within ``radius_m`` of (x_m, y_m) (world metres), in the elevation map and
        the costmap alike, so that the next scans observe it afresh (a ground recovery)."""
        self.elevation_map.clear_within(x_m, y_m, radius_m)
        self.world_costmap.clear_within(x_m, y_m, radius_m)

    def layers(self) -> ElevationLayers | None:
        """Copies of the elevation map's layers after the last accepted scan (None before it)."""
        return self._layers

    @property
    def totals(self) -> ScanStats:
        """Sums of the scan counts since the start."""
        return self.elevation_map.totals

    def _synchronise(self) -> None:
        """Wait for queued GPU work so that the stage timings are true."""
        if self.device.type == "cuda":
            torch.cuda.synchronize(self.device)
