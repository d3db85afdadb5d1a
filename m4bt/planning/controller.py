"""DWB-style local controller (thesis, Local controller; after Nav2's DWB).

Each step (at ``ControllerConfig.rate_hz``):

1. The dynamic window: the speeds and yaw rates reachable within one control period from the
   measured velocity, within [v_min, v_max] and [-w_max, w_max]. v_max and w_max are clamped
   to what the drive can do: no wheel may exceed ``DriveConfig.motor_max_rpm``, so samples
   (v, w) with |v| + |w| L / 2 above the wheel speed limit are dropped; when the measured
   velocity is so far outside that none is left, the samples are scaled down to the limit with
   their curvature kept (the drive's own saturation).
2. ``linear_samples x angular_samples`` constant-velocity arcs over ``sim_time_s``, all
   simulated in one vectorised pass.
3. An arc is invalid when one of its points comes closer than ``min_obstacle_clearance_m``
   (cell-centre distance) to an impassable cell; a robot that is already closer may only take
   arcs that come no closer than it is, so that it can back away; a robot on an impassable
   cell gets no valid arc. The valid ones are scored
   J = w_p * path distance + w_g * goal distance + w_a * alignment + w_o * obstacle, where the
   path distance is from the arc's end to the nearest point of the global path ahead (the next
   ``lookahead_m``), the goal distance from the arc's end to the lookahead point *along the
   path* (path distance plus the path length left from that nearest point, as Nav2's GoalDist
   measures it on the grid rather than straight, which keeps the robot from stalling before a
   corner), the alignment |heading at the end - bearing to the path point
   ``alignment_distance_m`` past the end's nearest one| (the local direction of the path), and obstacle
   the highest cost along the arc. Distances are divided by the lookahead, the angle by pi,
   the cost by 100.
4. The lowest J wins. No valid arc: ABORTED with CONTROLLER_ABORTED. The last path point
   within ``goal_tolerance_m``: SUCCEEDED. A progress checker aborts (CONTROLLER_ABORTED)
   when the robot has not moved ``progress_radius_m`` within ``progress_timeout_s``.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt
from scipy import ndimage

from m4bt.config import ControllerConfig, DriveConfig, PlannerConfig
from m4bt.planning import geometry
from m4bt.planning.energy import COST_MAX, cost_table, value_codes
from m4bt.planning.raster import UNKNOWN_CODE
from m4bt.types import ZERO_TWIST, ControlOutput, ControlStatus, CostGrid, Pose2D, ReasonCode, Twist2D


def wheel_speed_limit_mps(drive: DriveConfig) -> float:
    """Highest wheel rim speed (m/s) the motors allow: RPM = 60 v / (2 pi r G) solved for v."""
    return drive.motor_max_rpm * 2.0 * math.pi * drive.wheel_radius_m * drive.gear_ratio / 60.0


class LocalController:
    """Follows a global path with DWB-style sampling; see the module docstring.

    ``planner`` gives the lethal threshold and the unknown-cell policy of the costmap (the
    defaults when None); pass the mission's planner section so both read the map alike.
    """

    def __init__(
        self, controller: ControllerConfig, drive: DriveConfig, planner: PlannerConfig | None = None
    ) -> None:
        positive = {
            "rate_hz": controller.rate_hz,
            "max_speed_mps": controller.max_speed_mps,
            "max_yaw_rate_rad_s": controller.max_yaw_rate_rad_s,
            "lookahead_m": controller.lookahead_m,
            "alignment_distance_m": controller.alignment_distance_m,
            "sim_time_s": controller.sim_time_s,
            "trajectory_step_s": controller.trajectory_step_s,
            "linear_samples": controller.linear_samples,
            "angular_samples": controller.angular_samples,
        }
        for name, value in positive.items():
            if not value > 0:
                raise ValueError(f"controller.{name} must be positive, found {value}")
        if not 0 <= controller.min_speed_mps <= controller.max_speed_mps:
            raise ValueError(
                f"controller.min_speed_mps must be in [0, max_speed_mps], found {controller.min_speed_mps}"
            )
        self._config = controller
        self._half_track_m = drive.track_width_m / 2.0
        self._wheel_limit_mps = wheel_speed_limit_mps(drive)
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

    def reset(self) -> None:
        """Forget the progress checker's reference and the progress along the last path."""
        self._progress_xy: tuple[float, float] | None = None
        self._progress_since_s = 0.0
        self._path: npt.NDArray[np.float64] | None = None
        self._path_segment = 0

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
            return ControlOutput(ZERO_TWIST, ControlStatus.ABORTED, ReasonCode.NO_PATH)
        if not (pose.is_finite() and math.isfinite(now_s)):
            return ControlOutput(ZERO_TWIST, ControlStatus.ABORTED, ReasonCode.CONTROLLER_ABORTED)
        if pose.distance_to(*path[-1]) <= self._config.goal_tolerance_m:
            self.reset()
            return ControlOutput(ZERO_TWIST, ControlStatus.SUCCEEDED)
        if not self._progressing(pose, now_s):
            return ControlOutput(ZERO_TWIST, ControlStatus.ABORTED, ReasonCode.CONTROLLER_ABORTED)

        ahead, along_m = self._path_ahead(path, pose, grid.resolution_m)
        v, w = self._samples(velocity)
        x, y, yaw = self._trajectories(pose, v, w)
        cost, clearance_m, robot_clearance_m = self._local_costs(grid, pose, x, y)
        required_m = min(self._config.min_obstacle_clearance_m, robot_clearance_m)
        valid = (clearance_m.min(axis=1) >= required_m) & (robot_clearance_m > 0.0)
        if not valid.any():
            return ControlOutput(ZERO_TWIST, ControlStatus.ABORTED, ReasonCode.CONTROLLER_ABORTED)

        config = self._config
        end = np.stack([x[:, -1], y[:, -1]], axis=1)
        to_path = np.hypot(*(end[:, None, :] - ahead[None, :, :]).transpose(2, 0, 1))
        nearest = np.argmin(to_path, axis=1)
        path_distance = to_path[np.arange(len(end)), nearest]
        goal_distance = along_m[-1] - along_m[nearest] + path_distance
        aim = np.minimum(
            np.searchsorted(along_m, along_m[nearest] + config.alignment_distance_m), len(ahead) - 1
        )
        bearing = np.arctan2(ahead[aim, 1] - end[:, 1], ahead[aim, 0] - end[:, 0])
        alignment = np.abs(np.angle(np.exp(1j * (yaw[:, -1] - bearing))))
        obstacle = cost.max(axis=1) / COST_MAX
        score = (
            config.path_distance_weight * path_distance / config.lookahead_m
            + config.goal_distance_weight * goal_distance / config.lookahead_m
            + config.alignment_weight * alignment / math.pi
            + config.obstacle_weight * obstacle
        )
        best = int(np.argmin(np.where(valid, score, np.inf)))
        return ControlOutput(Twist2D(float(v[best]), float(w[best])), ControlStatus.RUNNING)

    def _progressing(self, pose: Pose2D, now_s: float) -> bool:
        """Progress checker: False once the robot has stayed within the radius for too long."""
        moved = (
            self._progress_xy is None or pose.distance_to(*self._progress_xy) > self._config.progress_radius_m
        )
        if moved or now_s < self._progress_since_s:
            self._progress_xy = (pose.x, pose.y)
            self._progress_since_s = now_s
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

    def _samples(self, velocity: Twist2D) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
        """(v, w) samples of the dynamic window, each of shape (S,), within the drive's limits."""
        config = self._config
        dt = 1.0 / config.rate_hz
        v_now = velocity.v_mps if math.isfinite(velocity.v_mps) else 0.0
        w_now = velocity.w_rad_s if math.isfinite(velocity.w_rad_s) else 0.0
        v_lo, v_hi = (
            np.clip(v_now + sign * config.max_accel_mps2 * dt, config.min_speed_mps, self.max_speed_mps)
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
        self, pose: Pose2D, v: npt.NDArray[np.float64], w: npt.NDArray[np.float64]
    ) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64], npt.NDArray[np.float64]]:
        """x, y, yaw of every sample's arc at the trajectory times, each (S, T)."""
        t = self._times_s[None, :]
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

    def _local_costs(
        self, grid: CostGrid, pose: Pose2D, x: npt.NDArray[np.float64], y: npt.NDArray[np.float64]
    ) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64], float]:
        """Cost (0..100) and distance (m) to the nearest impassable cell at each arc point, each
        (S, T), and that distance at the robot. Distances beyond the local window are not needed
        and read as the window's extent."""
        res = grid.resolution_m
        reach_m = float(np.max(np.hypot(x - pose.x, y - pose.y)))
        half = math.ceil((reach_m + self._config.min_obstacle_clearance_m) / res) + 2
        row0, col0 = grid.world_to_cell(pose.x, pose.y)
        row0, col0 = row0 - half, col0 - half
        size = 2 * half + 1
        data = np.asarray(grid.data)
        window = np.full((size, size), UNKNOWN_CODE, dtype=np.uint8)
        rows, cols = data.shape
        r_lo, r_hi = max(row0, 0), min(row0 + size, rows)
        c_lo, c_hi = max(col0, 0), min(col0 + size, cols)
        if r_lo < r_hi and c_lo < c_hi:
            codes, _ = value_codes(data[r_lo:r_hi, c_lo:c_hi])
            window[r_lo - row0 : r_hi - row0, c_lo - col0 : c_hi - col0] = codes
        cost = self._table[window]
        passable = cost >= 0
        if passable.all():
            distance_m = np.full(window.shape, size * res)
        else:
            distance_m = ndimage.distance_transform_edt(passable) * res
        r = np.floor((y - grid.origin_y_m) / res).astype(np.int64) - row0
        c = np.floor((x - grid.origin_x_m) / res).astype(np.int64) - col0
        return np.maximum(cost[r, c], 0.0), distance_m[r, c], float(distance_m[half, half])
