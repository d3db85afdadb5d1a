"""DWB-style local controller with the robot's oriented footprint (thesis, Local controller; after
Nav2's DWB, its footprint critics and its rotation shim).

Each step (at ``ControllerConfig.rate_hz``):

1. **Rotation shim.** When the path's direction (towards the point
   ``rotate_to_heading_lookahead_m`` along it) differs from the heading by more than
   ``rotate_to_heading_angle_rad``, the robot brakes and turns on the spot towards it, as far as
   the window allows, provided the footprint sweeps no obstacle while it turns. A skid-steer can
   do that; arcs that all leave the path would only stall it (a goal behind the robot).
2. **The dynamic window**: the speeds and yaw rates reachable within one control period from
   the measured velocity, within [v_min, v_lim] and [-w_max, w_max]. v_max and w_max are clamped
   to what the drive can do: no wheel may exceed ``DriveConfig.motor_max_rpm``, so samples
   (v, w) with |v| + |w| L / 2 above the wheel speed limit are dropped; when the measured
   velocity is so far outside that none is left, the samples are scaled down to the limit with
   their curvature kept (the drive's own saturation). v_lim slows the robot near obstacles:
   v_max times (footprint clearance / ``slowdown_distance_m``), at least
   ``slowdown_min_speed_mps``. The braking trajectory (decelerating at the limits to a stop) is
   always one of the candidates.
3. ``linear_samples x angular_samples`` constant-velocity arcs over ``sim_time_s``, all
   simulated in one vectorised pass.
4. **Footprint check** (:mod:`m4bt.planning.footprint`): an arc is invalid when, at one of its
   poses, the padded rectangle of the robot holds an obstacle cell (the costmap's lethal cells
   eroded by the traversability labels' radius less a cell). A robot whose footprint already
   holds some (the map changed under it) may only take arcs on which it never holds more than at
   the pose before and fewer at the end, so that it backs or drives out. A slow arc is checked
   over at least ``min_check_distance_m`` of travel of the rectangle's corners, so that creeping
   is no way to wait. The mission area (the planner's geofence and keep-out zones,
   :mod:`m4bt.planning.geofence`) is part of the window: its fenced cells are lethal, so the
   estimate holds a keep-out zone's own cells and no motion takes the rectangle into it. The valid
   ones are scored J = w_p * path distance + w_g * goal distance + w_a * alignment + w_o *
   obstacle, where the path distance is from the arc's end to the closest point of the global
   path ahead (the next ``lookahead_m``; on the polyline, not only at its points), less
   ``path_distance_tolerance_m`` (the path is a chain of grid cells), the goal distance from the
   arc's end to the lookahead point *along the path* (path distance plus the path length left
   from that closest point, as Nav2's GoalDist measures it on the grid rather than straight,
   which keeps the robot from stalling before a corner), the alignment |heading at the end -
   bearing to the path point ``alignment_distance_m`` past the end's closest one| (the local
   direction of the path), and
   obstacle the highest cost along the arc's centre line. Distances are divided by the
   lookahead, the angle by pi, the cost by 100. The lowest J wins.
5. **No valid arc**: turn on the spot towards the path if that is safe; else reverse
   (``backup_speed_mps``, at most ``backup_distance_m`` each time the progress checker sees the
   robot move on) if that is safe; else brake while still moving. A robot at rest with none of
   these safe searches the arcs of the window it has from a standstill (the measured velocity's
   window holds only what one step reaches, so a slow turn's residue can leave only arcs that
   turn one way); only when none of those is safe either is it ABORTED with CONTROLLER_ABORTED.

**Blind**: while no cell of the costmap round the robot (the window the arcs are checked in)
has been observed, the robot is held at rest (RUNNING, zero command): the perception's first
costmap comes seconds after the start (warm-up, the first traversability pass), and an arc
checked on an empty map would drive into whatever stands there. The hold does not count against
the progress checker.

The last path point within ``goal_tolerance_m``: SUCCEEDED. A progress checker aborts
(CONTROLLER_ABORTED) when the robot has not moved ``progress_radius_m`` within
``progress_timeout_s``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy import ndimage

from m4bt.config import ControllerConfig, DriveConfig, M4Config, PlannerConfig, RobotConfig
from m4bt.planning import geometry
from m4bt.planning.energy import COST_MAX, cost_table, value_codes
from m4bt.planning.footprint import (
    footprint_clearance_m,
    footprint_hits,
    obstacle_mask,
)
from m4bt.planning.geofence import MissionArea
from m4bt.planning.raster import UNKNOWN_CODE
from m4bt.planning.shape import Footprint, label_radius_m
from m4bt.types import ZERO_TWIST, ControlOutput, ControlStatus, CostGrid, Pose2D, ReasonCode, Twist2D


def wheel_speed_limit_mps(drive: DriveConfig, robot: RobotConfig) -> float:
    """Highest wheel rim speed (m/s) the motors allow: RPM = 60 v / (2 pi r G) solved for v."""
    return drive.motor_max_rpm * 2.0 * math.pi * robot.wheel_radius_m * drive.gear_ratio / 60.0


def escaping(hits: npt.NDArray[np.int32], hits_now: int) -> npt.NDArray[np.bool_]:
    """Which trajectories (rows of obstacle counts per pose) are safe from a pose holding ``hits_now``
    obstacle cells: none ever when it holds none; else never more than at the pose before, and
    fewer at the end (it backs or drives out)."""
    if hits_now == 0:
        return np.asarray(hits.max(axis=1) == 0)
    before = np.concatenate([np.full((hits.shape[0], 1), hits_now), hits[:, :-1]], axis=1)
    return np.asarray((hits <= before).all(axis=1) & (hits[:, -1] < hits_now))


@dataclass(frozen=True)
class _ArcSearch:
    """What one control step's arc search checks and scores against (world frame, m)."""

    pose: Pose2D
    hits_now: int
    clearance_m: float
    window: _LocalWindow
    ahead_xy: npt.NDArray[np.float64]
    along_m: npt.NDArray[np.float64]


class LocalController:
    """Follows a global path with DWB-style sampling and the oriented footprint; see the module docstring.

    ``planner`` gives the lethal threshold and the unknown-cell policy of the costmap (the
    defaults when None); pass the mission's planner section so both read the map alike.
    ``footprint`` is the robot's rectangle and ``label_radius`` the traversability labels' disc
    radius (m), ``robot`` the track and wheels; all default to those of the default configuration
    (:meth:`from_config` takes a mission's). ``area``, the planner's mission area, fences the
    controller's window too: its fenced cells are lethal there (see the module docstring).
    """

    def __init__(
        self,
        controller: ControllerConfig,
        drive: DriveConfig,
        planner: PlannerConfig | None = None,
        footprint: Footprint | None = None,
        label_radius: float | None = None,
        robot: RobotConfig | None = None,
        area: MissionArea | None = None,
    ) -> None:
        defaults = M4Config()
        self._config = controller
        self._area = area
        self.footprint = footprint or Footprint.from_config(defaults)
        """The padded rectangle the trajectories are checked with."""
        self.label_radius_m = label_radius_m(defaults) if label_radius is None else label_radius
        robot = robot or defaults.robot
        self._half_track_m = robot.track_width_m / 2.0
        self._wheel_limit_mps = wheel_speed_limit_mps(drive, robot)
        self.max_speed_mps = min(controller.max_speed_mps, drive.max_speed_mps, self._wheel_limit_mps)
        """v_max actually used: the configured one clamped to the drive's limits."""
        self.max_yaw_rate_rad_s = min(
            controller.max_yaw_rate_rad_s,
            drive.max_yaw_rate_rad_s,
            self._wheel_limit_mps / self._half_track_m,
        )
        """w_max actually used: the configured one clamped to the drive's limits."""
        self._table = cost_table(planner or PlannerConfig())
        steps = max(1, round(controller.sim_time_s / controller.trajectory_step_s))
        self._times_s = controller.trajectory_step_s * np.arange(1, steps + 1)
        self.reset()

    @classmethod
    def from_config(cls, config: M4Config, area: MissionArea | None = None) -> LocalController:
        """The controller of a mission's configuration (its footprint and label radius included),
        fenced by ``area`` (the planning service's mission area) when given."""
        return cls(
            config.controller,
            config.drive,
            config.planner,
            footprint=Footprint.from_config(config),
            label_radius=label_radius_m(config),
            robot=config.robot,
            area=area,
        )

    def reset(self) -> None:
        """Forget the progress checker's reference, the progress along the last path and the reverse."""
        self._progress_pose: Pose2D | None = None
        self._progress_since_s = 0.0
        self._path: npt.NDArray[np.float64] | None = None
        self._path_segment = 0
        self._reversed_m = 0.0
        self._last_pose: Pose2D | None = None

    def compute(
        self,
        pose: Pose2D,
        velocity: Twist2D,
        path_xy: npt.NDArray[np.float64],
        grid: CostGrid,
        now_s: float,
    ) -> ControlOutput:
        """One control step: the command to send and how following goes.

        An empty, malformed or non-finite path gives ABORTED with NO_PATH; a non-finite pose
        or time ABORTED with CONTROLLER_ABORTED; a non-finite velocity is read as standstill.
        """
        path = np.asarray(path_xy, dtype=np.float64)
        if path.ndim != 2 or path.shape[1:] != (2,) or len(path) == 0 or not np.all(np.isfinite(path)):
            return _aborted(ReasonCode.NO_PATH, "the path is empty or not finite")
        if not (pose.is_finite() and math.isfinite(now_s)):
            return _aborted(ReasonCode.CONTROLLER_ABORTED, "the pose or the time is not finite")
        if pose.distance_to(*path[-1]) <= self._config.goal_tolerance_m:
            self.reset()
            return ControlOutput(ZERO_TWIST, ControlStatus.SUCCEEDED)
        if not self._progressing(pose, now_s):
            config = self._config
            return _aborted(
                ReasonCode.CONTROLLER_ABORTED,
                f"no progress: within {config.progress_radius_m:g} m and "
                f"{math.degrees(config.progress_angle_rad):.0f} deg for {config.progress_timeout_s:g} s",
            )
        self._track_reverse(pose)
        v_now = velocity.v_mps if math.isfinite(velocity.v_mps) else 0.0
        w_now = velocity.w_rad_s if math.isfinite(velocity.w_rad_s) else 0.0

        ahead, along_m = self._path_ahead(path, pose, grid.resolution_m)
        reach_m = max(self.max_speed_mps, abs(v_now)) * float(self._times_s[-1]) + 0.5
        window = _LocalWindow(
            grid,
            pose,
            reach_m + self.footprint.circumscribed_radius_m,
            self._table,
            self.label_radius_m,
            self._config.obstacle_band_cost,
            self._area,
        )
        if not window.observed:
            # Held at rest: waiting for the first map is no failure to progress, so the progress
            # checker's window starts when the robot may move.
            self._progress_pose, self._progress_since_s = pose, now_s
            return ControlOutput(ZERO_TWIST, ControlStatus.RUNNING)
        obstacles = window.obstacles_xy
        hits_now = int(footprint_hits(self.footprint, pose.x, pose.y, pose.yaw, obstacles))

        heading_error = self._heading_error(pose, path)
        if abs(heading_error) > self._config.rotate_to_heading_angle_rad:
            turn = self._rotation(pose, v_now, w_now, heading_error, obstacles, hits_now)
            if turn is not None:
                return ControlOutput(turn, ControlStatus.RUNNING)

        clearance_m = footprint_clearance_m(self.footprint, pose.x, pose.y, pose.yaw, obstacles)
        search = _ArcSearch(pose, hits_now, clearance_m, window, ahead, along_m)
        best, braking_valid = self._best_arc(search, v_now, w_now)
        if best is not None:
            return ControlOutput(best, ControlStatus.RUNNING)
        output = self._fallback(pose, v_now, w_now, heading_error, obstacles, hits_now, braking_valid)
        if output.status is ControlStatus.ABORTED and self._near_rest(v_now, w_now):
            # The window round the measured velocity holds only the arcs one step can reach; a robot
            # at rest reaches any other in a few steps. [!] Settling from a slow right turn beside a
            # box's corner, every arc of the window turned right into it while a straight one was
            # safe, and the robot was aborted (generated world 10 of the missions bench).
            from_rest, _ = self._best_arc(search, 0.0, 0.0)
            if from_rest is not None:
                return ControlOutput(from_rest, ControlStatus.RUNNING)
        return output

    def _near_rest(self, v_now: float, w_now: float) -> bool:
        """Whether the robot is within one control step's linear acceleration and two steps' yaw
        acceleration of a standstill (the wheels settling from a slow turn)."""
        dt = 1.0 / self._config.rate_hz
        return (
            abs(v_now) <= self._config.max_accel_mps2 * dt
            and abs(w_now) <= 2.0 * self._config.max_yaw_accel_rad_s2 * dt
        )

    def _best_arc(self, search: _ArcSearch, v_now: float, w_now: float) -> tuple[Twist2D | None, bool]:
        """The best-scoring safe moving arc of the dynamic window round (v_now, w_now), or None, and
        whether braking from (v_now, w_now) is safe."""
        pose, obstacles, hits_now = search.pose, search.window.obstacles_xy, search.hits_now
        v, w = self._samples(v_now, w_now, self._speed_limit(search.clearance_m))
        x, y, yaw = self._trajectories(pose, v, w)
        # Slow arcs are checked over at least min_check_distance_m of travel of the rectangle's
        # corners: creeping towards an obstacle is no safe way to wait. A robot that holds
        # obstacle cells looks one footprint length ahead for the way out.
        corner_speed = np.abs(v) + np.abs(w) * self.footprint.circumscribed_radius_m
        travel_m = corner_speed * float(self._times_s[-1])
        check_m = self._config.min_check_distance_m if hits_now == 0 else 2.0 * self.footprint.half_length_m
        stretch = np.maximum(1.0, check_m / np.maximum(travel_m, 1e-6))
        cx, cy, cyaw = self._trajectories(pose, v, w, stretch)
        brake_v, brake_w = self._braking(v_now, w_now)
        bx, by, byaw = self._braking_trajectory(pose, v_now, w_now)
        v, w = np.append(v, brake_v), np.append(w, brake_w)
        x, y, yaw = np.vstack([x, bx]), np.vstack([y, by]), np.vstack([yaw, byaw])
        hits = footprint_hits(
            self.footprint, np.vstack([cx, bx]), np.vstack([cy, by]), np.vstack([cyaw, byaw]), obstacles
        )
        valid = escaping(hits, hits_now)
        moving = (np.abs(v) > 1e-6) | (np.abs(w) > 1e-6)
        if not (valid & moving).any():
            return None, bool(valid[-1])

        config = self._config
        ahead, along_m = search.ahead_xy, search.along_m
        end = np.stack([x[:, -1], y[:, -1]], axis=1)
        progress_m, off_path_m = geometry.project_onto(ahead, end, along_m)
        path_distance = np.maximum(off_path_m - config.path_distance_tolerance_m, 0.0)
        goal_distance = along_m[-1] - progress_m + path_distance
        aim = np.minimum(np.searchsorted(along_m, progress_m + config.alignment_distance_m), len(ahead) - 1)
        bearing = np.arctan2(ahead[aim, 1] - end[:, 1], ahead[aim, 0] - end[:, 0])
        alignment = np.abs(np.angle(np.exp(1j * (yaw[:, -1] - bearing))))
        obstacle = search.window.cost_at(x, y).max(axis=1) / COST_MAX
        score = (
            config.path_distance_weight * path_distance / config.lookahead_m
            + config.goal_distance_weight * goal_distance / config.lookahead_m
            + config.alignment_weight * alignment / math.pi
            + config.obstacle_weight * obstacle
        )
        best = int(np.argmin(np.where(valid & moving, score, np.inf)))
        return Twist2D(float(v[best]), float(w[best])), bool(valid[-1])

    def motion_is_safe(self, pose: Pose2D, grid: CostGrid, forward_m: float, turn_rad: float) -> bool:
        """Whether the footprint can move ``forward_m`` straight (negative: reverse) and then turn
        ``turn_rad`` on the spot from ``pose`` without holding more obstacle cells than it does
        now, and without reaching any unseen cell that it does not hold now, checked every 2 cm
        and 0.05 rad (for the recovery moves of the tree).

        Unseen cells count as obstacles here, as Nav2's collision checker counts NO_INFORMATION
        with ``track_unknown_space``: a recovery move has no path to follow, so it goes only over
        ground the map has seen. [!] Counted as free, a BackUp planned in the tick after
        ClearCostmapAroundRobot forgot the map round the robot reversed blind into a box (generated
        world 11 of the missions bench, two lethal contacts). [!] Counted with the obstacles, as
        "no more than now", they let the same move through whenever the cleared ground under the
        robot was unseen too: the footprint held as many unseen cells before the reverse as after
        it, and it reversed blind into the world's wall (generated world 2, one lethal contact)."""
        if not (pose.is_finite() and math.isfinite(forward_m) and math.isfinite(turn_rad)):
            return False
        reach_m = abs(forward_m) + self.footprint.circumscribed_radius_m + 0.2
        window = _LocalWindow(
            grid, pose, reach_m, self._table, self.label_radius_m, self._config.obstacle_band_cost, self._area
        )
        unseen = window.unseen_xy()
        unseen_beyond = unseen[~self.footprint.holds(pose.x, pose.y, pose.yaw, unseen)]
        steps = np.linspace(0.0, forward_m, max(2, math.ceil(abs(forward_m) / 0.02) + 1))
        turns = np.linspace(0.0, turn_rad, max(2, math.ceil(abs(turn_rad) / 0.05) + 1))
        x = np.concatenate([pose.x + steps * math.cos(pose.yaw), np.full(len(turns), pose.x)])
        y = np.concatenate([pose.y + steps * math.sin(pose.yaw), np.full(len(turns), pose.y)])
        x[len(steps) :] = x[len(steps) - 1]
        y[len(steps) :] = y[len(steps) - 1]
        yaw = np.concatenate([np.full(len(steps), pose.yaw), pose.yaw + turns])
        obstacles = window.obstacles_xy
        hits = footprint_hits(self.footprint, x, y, yaw, obstacles)
        hits_now = int(footprint_hits(self.footprint, pose.x, pose.y, pose.yaw, obstacles))
        unseen_reached = footprint_hits(self.footprint, x, y, yaw, unseen_beyond)
        return bool(hits.max() <= hits_now and unseen_reached.max() == 0)

    # ----------------------------------------------------------------- motions besides the arcs

    def _heading_error(self, pose: Pose2D, path: npt.NDArray[np.float64]) -> float:
        """Signed angle (rad) from the heading to the path's direction near the robot (0 for a
        one-point path or a path point under the robot)."""
        if len(path) < 2:
            target = path[-1]
        else:
            segment, closest, _ = geometry.closest_point(path, np.array([pose.x, pose.y]), self._path_segment)
            arcs = geometry.arc_lengths(path)
            s = arcs[segment] + math.dist(path[segment], closest) + self._config.rotate_to_heading_lookahead_m
            target = np.array([np.interp(s, arcs, path[:, 0]), np.interp(s, arcs, path[:, 1])])
        dx, dy = float(target[0]) - pose.x, float(target[1]) - pose.y
        if math.hypot(dx, dy) < 1e-6:
            return 0.0
        return math.remainder(math.atan2(dy, dx) - pose.yaw, math.tau)

    def _rotation(
        self,
        pose: Pose2D,
        v_now: float,
        w_now: float,
        heading_error: float,
        obstacles: npt.NDArray[np.float64],
        hits_now: int,
    ) -> Twist2D | None:
        """The command that brakes and turns towards ``heading_error`` on the spot, or None when the
        footprint would sweep an obstacle on the way (checked every 0.05 rad up to the heading)."""
        config = self._config
        dt = 1.0 / config.rate_hz
        sweep = np.linspace(0.0, heading_error, max(2, math.ceil(abs(heading_error) / 0.05) + 1))
        xs, ys = np.full_like(sweep, pose.x), np.full_like(sweep, pose.y)
        hits = footprint_hits(self.footprint, xs, ys, pose.yaw + sweep, obstacles)
        if not escaping(hits[None, :], hits_now)[0]:
            return None
        # Turn no faster than lets the robot stop at the heading (w^2 = 2 a |error|).
        stopping_w = math.sqrt(2.0 * config.max_yaw_accel_rad_s2 * abs(heading_error))
        target_w = math.copysign(min(self.max_yaw_rate_rad_s, stopping_w), heading_error)
        w_step = config.max_yaw_accel_rad_s2 * dt
        w = min(max(target_w, w_now - w_step), w_now + w_step)
        v = math.copysign(max(abs(v_now) - config.max_accel_mps2 * dt, 0.0), v_now)
        return self._within_wheel_limit(v, w)

    def _fallback(
        self,
        pose: Pose2D,
        v_now: float,
        w_now: float,
        heading_error: float,
        obstacles: npt.NDArray[np.float64],
        hits_now: int,
        braking_valid: bool,
    ) -> ControlOutput:
        """No safe arc: turn towards the path, else reverse a little, else brake; ABORTED at rest."""
        config = self._config
        turn_tried = abs(heading_error) > config.rotate_to_heading_angle_rad / 4.0
        if turn_tried:
            turn = self._rotation(pose, v_now, w_now, heading_error, obstacles, hits_now)
            if turn is not None:
                return ControlOutput(turn, ControlStatus.RUNNING)
        if config.backup_speed_mps > 0 and self._reversed_m < config.backup_distance_m:
            reverse_m = config.backup_distance_m - self._reversed_m
            steps = np.linspace(0.0, -reverse_m, max(2, math.ceil(reverse_m / 0.02) + 1))
            xs = pose.x + steps * math.cos(pose.yaw)
            ys = pose.y + steps * math.sin(pose.yaw)
            hits = footprint_hits(self.footprint, xs, ys, np.full_like(xs, pose.yaw), obstacles)
            if escaping(hits[None, :], hits_now)[0]:
                dt = 1.0 / config.rate_hz
                v = max(-config.backup_speed_mps, v_now - config.max_accel_mps2 * dt)
                w = math.copysign(max(abs(w_now) - config.max_yaw_accel_rad_s2 * dt, 0.0), w_now)
                return ControlOutput(self._within_wheel_limit(v, w), ControlStatus.RUNNING)
        if braking_valid and (abs(v_now) > 1e-3 or abs(w_now) > 1e-3):
            brake_v, brake_w = self._braking(v_now, w_now)
            return ControlOutput(Twist2D(brake_v, brake_w), ControlStatus.RUNNING)
        tried = "every arc" + (", the turn towards the path" if turn_tried else "")
        if config.backup_speed_mps <= 0:
            moves = f"{tried} would hit an obstacle, and reversing is off"
        elif self._reversed_m >= config.backup_distance_m:
            used = f"the {config.backup_distance_m:g} m reverse is used up"
            moves = f"{tried} would hit an obstacle, and {used}"
        else:
            moves = f"{tried} and a reverse would hit an obstacle"
        inside = f"; the footprint already covers {hits_now} obstacle points" if hits_now else ""
        return _aborted(ReasonCode.CONTROLLER_ABORTED, f"no safe motion: {moves}{inside}")

    def _track_reverse(self, pose: Pose2D) -> None:
        """Add the distance moved backwards since the last step (the progress checker's reference
        moving on clears it)."""
        last, self._last_pose = self._last_pose, pose
        if last is None:
            return
        moved = (pose.x - last.x) * math.cos(last.yaw) + (pose.y - last.y) * math.sin(last.yaw)
        if moved < 0.0:
            self._reversed_m -= moved

    def _speed_limit(self, clearance_m: float) -> float:
        """v_lim (m/s): the highest speed, lowered near obstacles (footprint clearance in m)."""
        config = self._config
        fraction = min(1.0, clearance_m / config.slowdown_distance_m)
        return min(self.max_speed_mps, max(config.slowdown_min_speed_mps, self.max_speed_mps * fraction))

    def _braking(self, v_now: float, w_now: float) -> tuple[float, float]:
        """The command one period into braking at the window's limits."""
        config = self._config
        dt = 1.0 / config.rate_hz
        v = math.copysign(max(abs(v_now) - config.max_accel_mps2 * dt, 0.0), v_now)
        w = math.copysign(max(abs(w_now) - config.max_yaw_accel_rad_s2 * dt, 0.0), w_now)
        return v, w

    def _braking_trajectory(
        self, pose: Pose2D, v_now: float, w_now: float
    ) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64], npt.NDArray[np.float64]]:
        """x, y, yaw (1, T) of braking to a stop at the acceleration limits from (v_now, w_now)."""
        config = self._config
        dt = config.trajectory_step_s
        speeds = np.sign(v_now) * np.maximum(abs(v_now) - config.max_accel_mps2 * self._times_s, 0.0)
        rates = np.sign(w_now) * np.maximum(abs(w_now) - config.max_yaw_accel_rad_s2 * self._times_s, 0.0)
        yaw = pose.yaw + np.cumsum(rates) * dt
        x = pose.x + np.cumsum(speeds * np.cos(yaw)) * dt
        y = pose.y + np.cumsum(speeds * np.sin(yaw)) * dt
        return x[None, :], y[None, :], yaw[None, :]

    def _within_wheel_limit(self, v: float, w: float) -> Twist2D:
        """(v, w) scaled down, curvature kept, so that no wheel exceeds the motors' limit."""
        wheel = abs(v) + abs(w) * self._half_track_m
        scale = min(1.0, self._wheel_limit_mps / wheel) if wheel > 0 else 1.0
        return Twist2D(v * scale, w * scale)

    # ----------------------------------------------------------------- the arcs

    def _progressing(self, pose: Pose2D, now_s: float) -> bool:
        """Progress checker: False once the robot has stayed within the radius, and within the
        angle of its heading, for too long."""
        reference = self._progress_pose
        moved = (
            reference is None
            or pose.distance_to(reference.x, reference.y) > self._config.progress_radius_m
            or abs(math.remainder(pose.yaw - reference.yaw, math.tau)) > self._config.progress_angle_rad
        )
        if moved or now_s < self._progress_since_s:
            self._progress_pose = pose
            self._progress_since_s = now_s
            self._reversed_m = 0.0
            return True
        return now_s - self._progress_since_s <= self._config.progress_timeout_s

    def _path_ahead(
        self, path: npt.NDArray[np.float64], pose: Pose2D, spacing_m: float
    ) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
        """Points (P, 2) every ``spacing_m`` along the path from the robot's closest point up to the
        lookahead, and their distance (P,) along the path from the first."""
        if len(path) == 1:
            return path, np.zeros(1)
        same_path = (
            self._path is not None and self._path.shape == path.shape and np.array_equal(self._path, path)
        )
        if not same_path:
            self._path = path.copy()
            self._path_segment = 0
        robot = np.array([pose.x, pose.y])
        segment, closest, _ = geometry.closest_point(path, robot, self._path_segment)
        self._path_segment = segment
        arcs = geometry.arc_lengths(path)
        start = arcs[segment] + math.dist(path[segment], closest)
        stop = min(start + self._config.lookahead_m, arcs[-1])
        s = np.append(np.arange(start, stop, spacing_m), stop)
        points = np.stack([np.interp(s, arcs, path[:, 0]), np.interp(s, arcs, path[:, 1])], axis=1)
        return points, s - start

    def _samples(
        self, v_now: float, w_now: float, speed_limit_mps: float
    ) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
        """(v, w) samples of the dynamic window, each of shape (S,), within the drive's limits and
        ``speed_limit_mps``."""
        config = self._config
        dt = 1.0 / config.rate_hz
        v_lo, v_hi = (
            np.clip(
                v_now + sign * config.max_accel_mps2 * dt,
                min(config.min_speed_mps, speed_limit_mps),
                speed_limit_mps,
            )
            for sign in (-1.0, 1.0)
        )
        w_lo, w_hi = (
            np.clip(
                w_now + sign * config.max_yaw_accel_rad_s2 * dt,
                -self.max_yaw_rate_rad_s,
                self.max_yaw_rate_rad_s,
            )
            for sign in (-1.0, 1.0)
        )
        v_grid, w_grid = np.meshgrid(
            np.linspace(v_lo, v_hi, config.linear_samples), np.linspace(w_lo, w_hi, config.angular_samples)
        )
        v, w = v_grid.ravel(), w_grid.ravel()
        wheel = np.abs(v) + np.abs(w) * self._half_track_m
        feasible = wheel <= self._wheel_limit_mps
        if feasible.any():
            return v[feasible], w[feasible]
        scale = self._wheel_limit_mps / wheel
        return v * scale, w * scale

    def _trajectories(
        self,
        pose: Pose2D,
        v: npt.NDArray[np.float64],
        w: npt.NDArray[np.float64],
        time_scale: npt.NDArray[np.float64] | None = None,
    ) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64], npt.NDArray[np.float64]]:
        """x, y, yaw of every sample's arc at the trajectory times (each stretched by the sample's
        ``time_scale``), each (S, T)."""
        t = self._times_s[None, :] * (1.0 if time_scale is None else time_scale[:, None])
        v, w = v[:, None], w[:, None]
        yaw = pose.yaw + w * t
        turning = np.abs(w) > 1e-9
        safe_w = np.where(turning, w, 1.0)
        x = pose.x + np.where(
            turning, v / safe_w * (np.sin(yaw) - math.sin(pose.yaw)), v * t * math.cos(pose.yaw)
        )
        y = pose.y + np.where(
            turning, -v / safe_w * (np.cos(yaw) - math.cos(pose.yaw)), v * t * math.sin(pose.yaw)
        )
        return x, y, yaw


class _LocalWindow:
    """The costmap around the robot as the controller reads it: the cost of each cell (0..100,
    negative where impassable) and the obstacle estimate's cell centres, both from the grid's finer
    ``detail`` where it has one (the obstacle critic and the footprint check then see where a band
    really ends, not where the max-pooled 0.1 m cell does), else from the grid itself. The cells
    that ``area`` fences are lethal."""

    def __init__(
        self,
        grid: CostGrid,
        pose: Pose2D,
        half_m: float,
        table: npt.NDArray[np.float64],
        label_radius: float,
        band_cost: int,
        area: MissionArea | None = None,
    ) -> None:
        coarse, row0, col0 = _window(grid, pose, half_m)
        self.observed = not bool((coarse == UNKNOWN_CODE).all())
        """Whether any cell of the window has been observed (is not unknown)."""
        self._grid = grid if grid.detail is None else grid.detail
        if grid.detail is None:
            window, self.row0, self.col0 = coarse, row0, col0
            _fence(window, grid, self.row0, self.col0, area)
            self.cost = table[window]
            self._unseen = window == UNKNOWN_CODE
            estimate = obstacle_mask(self.cost < 0, grid.resolution_m, label_radius, self._unseen)
        else:
            # The labels' radius more, so that the erosion near the window's edge sees beyond it.
            window, self.row0, self.col0 = _window(grid.detail, pose, half_m + label_radius)
            _fence(window, grid.detail, self.row0, self.col0, area)
            self.cost = table[window]
            band = (window >= band_cost) & (window <= COST_MAX)
            self._unseen = window == UNKNOWN_CODE
            estimate = obstacle_mask(
                self.cost < 0, grid.detail.resolution_m, label_radius, self._unseen, band
            )
            # A footprint that reaches an obstacle's inside crosses its outline first.
            estimate &= ~ndimage.binary_erosion(estimate, border_value=1)
        self.obstacles_xy = self._centres(estimate)
        """(K, 2) world x, y (m) of the obstacle estimate's cells in the window (of its outline
        only, on the detail); on the detail its core is eroded from the cells at or above
        ``band_cost``, the labels' edge (see ``obstacle_mask``)."""

    def unseen_xy(self) -> npt.NDArray[np.float64]:
        """(K, 2) world x, y (m) of the window's unseen cells (beyond the grid included)."""
        return self._centres(self._unseen)

    def _centres(self, cells: npt.NDArray[np.bool_]) -> npt.NDArray[np.float64]:
        rows, cols = np.nonzero(cells)
        res = self._grid.resolution_m
        return np.stack(
            [
                self._grid.origin_x_m + (cols + self.col0 + 0.5) * res,
                self._grid.origin_y_m + (rows + self.row0 + 0.5) * res,
            ],
            axis=1,
        )

    def cost_at(self, x: npt.NDArray[np.float64], y: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        """Cost (0..100) at world points; an impassable cell reads 100 (the centre may stand on the
        lethal band's edge, the footprint check keeps it off the obstacles, but it costs the most)."""
        grid = self._grid
        r = np.floor((y - grid.origin_y_m) / grid.resolution_m).astype(np.int64) - self.row0
        c = np.floor((x - grid.origin_x_m) / grid.resolution_m).astype(np.int64) - self.col0
        r = np.clip(r, 0, self.cost.shape[0] - 1)
        c = np.clip(c, 0, self.cost.shape[1] - 1)
        cost = self.cost[r, c]
        return np.where(cost < 0.0, float(COST_MAX), cost)


def _window(grid: CostGrid, pose: Pose2D, half_m: float) -> tuple[npt.NDArray[np.uint8], int, int]:
    """The value codes (``m4bt.planning.energy.value_codes``) of the square of ``grid`` within
    ``half_m`` (plus two cells) of the pose, unknown beyond the grid, and the grid cell (row, col)
    of the square's cell (0, 0)."""
    res = grid.resolution_m
    half = math.ceil(half_m / res) + 2
    row, col = grid.world_to_cell(pose.x, pose.y)
    row0, col0 = row - half, col - half
    size = 2 * half + 1
    window = np.full((size, size), UNKNOWN_CODE, dtype=np.uint8)
    rows, cols = grid.shape
    r_lo, r_hi = max(row0, 0), min(row0 + size, rows)
    c_lo, c_hi = max(col0, 0), min(col0 + size, cols)
    if r_lo < r_hi and c_lo < c_hi:
        codes, _ = value_codes(np.asarray(grid.data[r_lo:r_hi, c_lo:c_hi]))
        window[r_lo - row0 : r_hi - row0, c_lo - col0 : c_hi - col0] = codes
    return window, row0, col0


def _fence(
    window: npt.NDArray[np.uint8], grid: CostGrid, row0: int, col0: int, area: MissionArea | None
) -> None:
    """Make the cells of ``window`` (value codes; its cell (0, 0) is ``grid``'s (row0, col0)) that
    ``area`` fences lethal, in place."""
    if area is not None:
        window[area.fenced_block(grid, row0, col0, (window.shape[0], window.shape[1]))] = COST_MAX


def _aborted(reason: ReasonCode, detail: str) -> ControlOutput:
    """ABORTED at rest, with ``reason`` and why in words."""
    return ControlOutput(ZERO_TWIST, ControlStatus.ABORTED, reason, detail)
