"""The simulated M4: a :class:`~m4bt.hardware.interfaces.Robot` backend in a :class:`World`.

The caller owns a :class:`~m4bt.clock.ManualClock` and moves the simulation with
:meth:`SimRobot.step`, which integrates the physics in substeps at the drive loop rate
(``DriveConfig.loop_rate_hz``) and sets the clock to each substep's end, so that command
timeouts, sensor stamps and the futures of :meth:`SimRobot.transform` and
:meth:`SimRobot.fly_to` all fall at simulated times.

Ground mode runs behind the real drive rules (:class:`~m4bt.hardware.kinematics.DriveLogic`):
command limits, the motors' speed limit with the curvature kept, the deadband and the
300 ms command timeout. Then, each substep:

* each wheel pair's ground speed moves towards its command by at most
  ``SimConfig.wheel_accel_limit_mps2``; the encoders turn with the wheels;
* on cloth and rubble part of a wheel's travel is lost (slip) and the yaw rate takes a random
  disturbance (seeded), so the body moves less, and differently, than the wheels say;
* the body's next pose is checked against the height field (:class:`GroundContact`): a wheel
  whose contact height would jump by more than the ground clearance (a step, a wall, a drop),
  or ground between the wheels above the clearance, stops the body while the wheels keep
  turning; an uphill pitch above ``SimConfig.slope_stall_rad`` stalls it the same way; when the
  full motion is refused the turn alone is tried;
* touching an impassable cell of the world counts one lethal contact per contact;
* drive power is integrated: P = C_d * (|v_L| + |v_R|) / 2 over the wheels' speeds, with the
  planner's C_d = P_d / v_d = 150 J/m (:func:`m4bt.planning.energy.drive_energy_per_m`; 45 W at
  0.3 m/s). Spinning wheels draw power; slip costs energy.

Aerial mode: :meth:`SimRobot.transform` takes ``SimConfig.transform_duration_s`` and
``EnergyConfig.transform_energy_j``; :meth:`SimRobot.fly_to` climbs vertically to
``FlightConfig.clearance_m`` above the highest ground under the line, flies straight at
``flight_speed_mps`` and lands, drawing ``flight_power_w`` all the while.
"""

from __future__ import annotations

import enum
import math
from collections import Counter
from concurrent.futures import Future
from dataclasses import dataclass, replace

import numpy as np
import numpy.typing as npt

from m4bt.clock import ManualClock
from m4bt.config import EnergyConfig, M4Config, RobotConfig, SimConfig
from m4bt.hardware.estimation import StateEstimate, StateEstimator
from m4bt.hardware.interfaces import PointCloudFrame, RequestCanceledError, RequestRefusedError
from m4bt.hardware.kinematics import DriveLogic, OdometryEstimate, WheelOdometry, wrap_angle
from m4bt.planning.energy import drive_energy_per_m
from m4bt.sim.lidar import BodyAttitude, Mid360, level_frame
from m4bt.sim.localization import LioPose, SimulatedEncoders, SimulatedLio
from m4bt.sim.terrain import Material
from m4bt.sim.world import World
from m4bt.types import Mode, Pose2D, ReasonCode, Twist2D

_WHEEL_OFFSETS = np.array([[0.5, 0.5], [0.5, -0.5], [-0.5, 0.5], [-0.5, -0.5]])
"""Wheel centres as fractions of (wheelbase, track): front-left, front-right, back-left, back-right."""
_LEFT = np.array([True, False, True, False])
_FRONT = np.array([True, True, False, False])
_TIME_EPSILON_S = 1e-9


class Motion(enum.Enum):
    """What the ground let the body do in one substep."""

    FREE = "free"
    BLOCKED = "blocked"
    """An edge higher than the clearance (or the world's edge) is in the way."""
    STALLED = "stalled"
    """Uphill beyond the slope limit."""


@dataclass(frozen=True)
class ContactCheck:
    """The ground under a candidate pose."""

    motion: Motion
    wheel_heights_m: npt.NDArray[np.float64]
    """Contact height of each wheel (FL, FR, BL, BR), m."""
    touches_impassable: bool


class GroundContact:
    """Samples the height field under the footprint and decides whether a pose can be reached.

    Samples are fixed in the body frame: each wheel's contact patch and the footprint's outline
    at the terrain's resolution, and the inside of the footprint on a coarser grid. Ground can
    only get under the body across the outline, which moves less than a cell per substep, so
    the coarse inside grid misses nothing that the outline would not catch first. A check is a
    handful of vectorised look-ups on about 200 points.
    """

    def __init__(self, world: World, clearance_m: float, slope_stall_rad: float) -> None:
        self._world = world
        self._clearance_m = clearance_m
        self._tan_stall = math.tan(slope_stall_rad)
        terrain = world.terrain
        self._height = terrain.height_m.astype(np.float64)
        self._material = terrain.material
        self._impassable = world.impassable
        self._origin_x, self._origin_y = terrain.origin_x_m, terrain.origin_y_m
        self._resolution = terrain.resolution_m
        self._rows, self._cols = terrain.shape
        fp = world.footprint
        self.footprint = fp
        self.wheel_centres = _WHEEL_OFFSETS * np.array([fp.wheelbase_m, fp.track_width_m])
        res = terrain.resolution_m

        def axis(half_m: float, spacing_m: float) -> npt.NDArray[np.float64]:
            return np.linspace(-half_m, half_m, max(3, math.ceil(2.0 * half_m / spacing_m) + 1))

        patch = np.stack(
            np.meshgrid(axis(fp.wheel_radius_m, res), axis(fp.wheel_width_m / 2.0, res), indexing="ij"),
            axis=-1,
        ).reshape(-1, 2)
        self._patch_size = patch.shape[0]
        self._wheel_samples = (self.wheel_centres[:, None, :] + patch[None, :, :]).reshape(-1, 2)
        half_length, half_width = fp.length_m / 2.0, fp.width_m / 2.0
        along, across = axis(half_length, res), axis(half_width, res)
        outline = np.concatenate(
            [
                np.stack([along, np.full_like(along, -half_width)], axis=1),
                np.stack([along, np.full_like(along, half_width)], axis=1),
                np.stack([np.full_like(across, -half_length), across], axis=1),
                np.stack([np.full_like(across, half_length), across], axis=1),
            ]
        )
        inside_spacing = max(res, 0.1)
        inner = np.stack(
            np.meshgrid(axis(half_length, inside_spacing), axis(half_width, inside_spacing), indexing="ij"),
            axis=-1,
        ).reshape(-1, 2)
        self._body_samples = np.concatenate([outline, inner])
        self._last_wheel_pose: tuple[float, float, float] | None = None
        self._last_wheel_cells = self._cells(self._wheel_samples, 0.0, 0.0, 0.0)

    def _cells(
        self, body_points: npt.NDArray[np.float64], x: float, y: float, yaw: float
    ) -> tuple[npt.NDArray[np.intp], npt.NDArray[np.intp], bool]:
        """Grid row and column of body-frame points at pose (x, y, yaw), and whether all are inside."""
        c, s = math.cos(yaw), math.sin(yaw)
        scale = 1.0 / self._resolution
        bx, by = body_points[:, 0], body_points[:, 1]
        col = np.floor((x - self._origin_x + c * bx - s * by) * scale).astype(np.intp)
        row = np.floor((y - self._origin_y + s * bx + c * by) * scale).astype(np.intp)
        inside = bool(col.min() >= 0 and col.max() < self._cols and row.min() >= 0 and row.max() < self._rows)
        if not inside:
            np.clip(col, 0, self._cols - 1, out=col)
            np.clip(row, 0, self._rows - 1, out=row)
        return row, col, inside

    def _wheel_cells(
        self, x: float, y: float, yaw: float
    ) -> tuple[npt.NDArray[np.intp], npt.NDArray[np.intp], bool]:
        """Cells under the wheel patches at a pose; the last pose's are kept, since the pose a check
        accepts is looked up again for its materials."""
        if self._last_wheel_pose != (x, y, yaw):
            self._last_wheel_pose = (x, y, yaw)
            self._last_wheel_cells = self._cells(self._wheel_samples, x, y, yaw)
        return self._last_wheel_cells

    def wheel_heights(self, x: float, y: float, yaw: float) -> tuple[npt.NDArray[np.float64], bool]:
        """Contact height of each wheel (the highest ground under its patch) and whether every patch
        lies inside the world."""
        row, col, inside = self._wheel_cells(x, y, yaw)
        heights = self._height[row, col].reshape(4, self._patch_size).max(axis=1)
        return heights, inside

    def patch_materials(self, x: float, y: float, yaw: float) -> npt.NDArray[np.uint8]:
        """Material under each sample of each wheel's contact patch, shape (4, samples per patch)."""
        row, col, _ = self._wheel_cells(x, y, yaw)
        material: npt.NDArray[np.uint8] = self._material[row, col].reshape(4, self._patch_size)
        return material

    @staticmethod
    def slopes(wheel_heights: npt.NDArray[np.float64], fp: RobotConfig) -> tuple[float, float]:
        """Rise per metre forward and to the left of the plane through the wheel contacts."""
        fl, fr, bl, br = (float(h) for h in wheel_heights)
        return (fl + fr - bl - br) / (2.0 * fp.wheelbase_m), (fl + bl - fr - br) / (2.0 * fp.track_width_m)

    @staticmethod
    def attitude(wheel_heights: npt.NDArray[np.float64], fp: RobotConfig) -> tuple[float, float, float]:
        """Body height (m), roll and pitch (rad, REP-103: pitch > 0 is nose down) from wheel heights."""
        forward, left = GroundContact.slopes(wheel_heights, fp)
        return float(wheel_heights.mean()), math.atan(left), -math.atan(forward)

    def check(
        self, x: float, y: float, yaw: float, current_wheel_heights: npt.NDArray[np.float64], forward_m: float
    ) -> ContactCheck:
        """Can the body move to (x, y, yaw) from a pose whose wheels stand at ``current_wheel_heights``,
        travelling ``forward_m`` along its heading?"""
        heights, wheels_inside = self.wheel_heights(x, y, yaw)
        row, col, body_inside = self._cells(self._body_samples, x, y, yaw)
        if not (wheels_inside and body_inside):
            return ContactCheck(Motion.BLOCKED, heights, True)
        touches = bool(self._impassable[row, col].any())
        if np.abs(heights - current_wheel_heights).max() > self._clearance_m:
            return ContactCheck(Motion.BLOCKED, heights, True)
        forward_slope, left_slope = self.slopes(heights, self.footprint)
        plane = (
            float(heights.mean())
            + forward_slope * self._body_samples[:, 0]
            + left_slope * self._body_samples[:, 1]
        )
        if (self._height[row, col] - plane).max() > self._clearance_m:
            return ContactCheck(Motion.BLOCKED, heights, True)
        if (forward_m > 0.0 and forward_slope > self._tan_stall) or (
            forward_m < 0.0 and forward_slope < -self._tan_stall
        ):
            return ContactCheck(Motion.STALLED, heights, touches)
        return ContactCheck(Motion.FREE, heights, touches)


@dataclass(frozen=True)
class TrajectorySample:
    """Ground truth at ``stamp_s``: planar pose, body height above the world's zero (m), mode."""

    stamp_s: float
    pose: Pose2D
    z_m: float
    mode: Mode


@dataclass(frozen=True)
class SimStatus:
    """Flags and counters of the simulated robot, for reports and tests."""

    blocked: bool
    """The last substep's motion was refused by an edge: the wheels turn, the body stays."""
    stalled: bool
    """The last substep's climb was refused by the slope limit."""
    slipping: bool
    """A wheel stands (partly) on cloth or rubble: driving there slips."""
    in_contact: bool
    """The footprint touches an impassable cell (or pushes against an edge) now."""
    lethal_contacts: int
    """Contacts begun with impassable ground since the start."""
    contacts: tuple[ContactEvent, ...]
    """Where and when each of those contacts began."""
    blocked_time_s: float
    stalled_time_s: float
    ground_distance_m: float
    """Path length of the body on the ground (ground truth)."""
    wheel_distance_m: float
    """Path length the wheels' mean travel adds up to (includes slip and spinning)."""
    flight_distance_m: float
    transforms: int
    flights: int
    refused: dict[str, int]
    """Requests refused, by reason (commands outside ground mode, a transform or flight while busy ...)."""


@dataclass(frozen=True)
class ContactEvent:
    """The start of one lethal contact: sim time (s), the body's true pose, and what was touched."""

    stamp_s: float
    x_m: float
    y_m: float
    yaw_rad: float
    pushing: bool
    """True when the motion was refused by an edge (the robot pushes against it), False when the
    footprint only brushes impassable ground."""


@dataclass(frozen=True)
class FlightProfile:
    """One straight flight as the simulator flies it: climb to the cruise altitude, cruise, descend."""

    cruise_z_m: float
    """Cruise altitude, m: the highest true ground under the flight line plus the flight clearance."""
    climb_s: float
    cruise_s: float
    descend_s: float

    @property
    def duration_s(self) -> float:
        """Take-off to touch-down, s."""
        return self.climb_s + self.cruise_s + self.descend_s

    def energy_j(self, energy: EnergyConfig) -> float:
        """Energy of the flight, J: the flight power over its whole duration (no transform)."""
        return energy.flight_power_w * self.duration_s


@dataclass
class _Activity:
    """A transform or a flight in progress; its future resolves True at ``end_s``."""

    kind: str
    start_s: float
    end_s: float
    future: Future[bool]
    target_mode: Mode | None = None
    start_xyz: tuple[float, float, float] = (0.0, 0.0, 0.0)
    end_xyz: tuple[float, float, float] = (0.0, 0.0, 0.0)
    flight: FlightProfile | None = None
    """The flight's climb, cruise and descent (flights only)."""
    canceled: bool = False
    """A flight cut short by :meth:`SimRobot.cancel_flight`: it lands below where it was."""


def _loose_material_table(cloth: float, rubble: float) -> npt.NDArray[np.float64]:
    """A value per ``Material`` code: ``cloth`` and ``rubble`` for the loose materials, 0 for the rest."""
    table = np.zeros(256)
    table[Material.CLOTH] = cloth
    table[Material.RUBBLE] = rubble
    return table


def slip_fractions(sim: SimConfig) -> npt.NDArray[np.float64]:
    """The mean slip fraction of a wheel on each material, indexed by its ``Material`` code
    (0: full grip; 1: the wheel turns without moving the body)."""
    return _loose_material_table(sim.cloth_slip_fraction, sim.rubble_slip_fraction)


def flight_profile(
    world: World,
    start_xyz: tuple[float, float, float],
    end_xyz: tuple[float, float, float],
    config: M4Config,
) -> FlightProfile:
    """How the simulated robot flies from ``start_xyz`` to land at ``end_xyz`` (m, world frame).

    It climbs at ``flight.vertical_speed_mps`` to ``flight.clearance_m`` above the highest
    true ground under the straight line, cruises at ``energy.flight_speed_mps`` and descends.
    """
    (x0, y0, z0), (x1, y1, z1) = start_xyz, end_xyz
    flight = config.flight
    distance = math.hypot(x1 - x0, y1 - y0)
    samples = max(2, math.ceil(distance / world.terrain.resolution_m) + 1)
    line = np.linspace(0.0, 1.0, samples)
    under = world.terrain.height_at(x0 + line * (x1 - x0), y0 + line * (y1 - y0))
    cruise_z = float(np.nanmax(under)) + flight.clearance_m
    return FlightProfile(
        cruise_z_m=cruise_z,
        climb_s=max(0.0, cruise_z - z0) / flight.vertical_speed_mps,
        cruise_s=distance / config.energy.flight_speed_mps,
        descend_s=max(0.0, cruise_z - z1) / flight.vertical_speed_mps,
    )


def _resolved(value: bool) -> Future[bool]:
    future: Future[bool] = Future()
    future.set_result(value)
    return future


class SimRobot:
    """M4 simulated in a :class:`World`, implementing the ``Robot`` protocol.

    ``pose()`` and ``velocity()`` come from the same state estimator as on the robot
    (:class:`~m4bt.hardware.estimation.StateEstimator`), fed with the simulated encoders' wheel
    odometry and the simulated LIO poses; :meth:`truth` is the ground truth. Not thread-safe: call
    it from the thread that calls :meth:`step`.
    """

    def __init__(
        self,
        world: World,
        clock: ManualClock,
        config: M4Config | None = None,
        lidar: Mid360 | None = None,
    ) -> None:
        self.config = config = config or M4Config()
        sim, robot = config.sim, config.robot
        if world.footprint != robot or world.clearance_m != robot.ground_clearance_m:
            raise ValueError(
                "the world was built for another robot (footprint or ground clearance differ from this "
                "configuration): build it with the same M4Config"
            )
        self.world = world
        self._clock = clock
        self._rng = np.random.default_rng(sim.seed)
        self._drive = DriveLogic(config.drive, robot)
        self._kinematics = self._drive.kinematics
        self._dt_s = 1.0 / config.drive.loop_rate_hz
        self._contact = GroundContact(world, robot.ground_clearance_m, sim.slope_stall_rad)
        self._footprint = world.footprint
        self._lidar = lidar or Mid360(sim, robot, seed=sim.seed)
        self._lio = SimulatedLio(sim, np.random.default_rng([sim.seed, 1]))
        self._encoders = SimulatedEncoders(config.drive, robot)
        start = world.start
        self._odometry = WheelOdometry(config.drive, robot, start)
        self._estimator = StateEstimator(config.estimation, config.drive, robot)
        self._time_s = clock.now()
        self._x, self._y, self._yaw = start.x, start.y, wrap_angle(start.yaw)
        self._wheel_heights, _ = self._contact.wheel_heights(self._x, self._y, self._yaw)
        self._z, self._roll, self._pitch = GroundContact.attitude(self._wheel_heights, self._footprint)
        self._wheel_mps = np.zeros(2)
        """Ground speed of the left and right wheel pairs (the wheels' surface, not the body)."""
        self._mode = Mode.GROUND
        self._activity: _Activity | None = None
        self._energy_j = {"ground": 0.0, "transform": 0.0, "aerial": 0.0}
        self._slip_mean = slip_fractions(sim)
        self._yaw_noise = _loose_material_table(sim.cloth_yaw_noise_rad_s, sim.rubble_yaw_noise_rad_s)
        self._drive_j_per_m = drive_energy_per_m(config.energy)
        self._blocked = self._stalled = self._slipping = self._in_contact = False
        self._wheel_slip = np.zeros(4)
        self._wheel_yaw_noise = np.zeros(4)
        self._update_ground_under_wheels()
        self._contacts: list[ContactEvent] = []
        self._blocked_time_s = self._stalled_time_s = 0.0
        self._ground_distance_m = self._wheel_distance_m = self._flight_distance_m = 0.0
        self._transforms = self._flights = 0
        self._refused: Counter[str] = Counter()
        self._trajectory: list[TrajectorySample] = []
        self._start_s = self._time_s
        self._lio_count = self._scan_count = self._sample_count = 0
        self._lio_pose: LioPose | None = None
        self._pending_scan: tuple[float, Pose2D, float, float, float, Pose2D] | None = None
        self.scans_skipped = 0
        """Scans replaced by a newer one before :meth:`point_cloud` asked (never ray-cast)."""
        self._sample_sensors()

    # ------------------------------------------------------------------ Robot protocol

    def pose(self) -> Pose2D:
        """The state estimator's pose now (map frame): wheel odometry fused with the LIO poses."""
        return self.estimate().pose

    def velocity(self) -> Twist2D:
        """The state estimator's body twist now: what the spin and stuck detectors read. It follows
        the body, not the wheels, wherever the LIO poses show that the two part."""
        return self.estimate().twist

    def estimate(self) -> StateEstimate:
        """The full state estimate now (pose, twist, slip, stale flags, counters)."""
        return self._estimator.estimate(self._clock.now())

    def point_cloud(self) -> PointCloudFrame | None:
        """The newest scan not yet returned, ray-cast now against the world, in the level frame of
        its pose (as the robot's ``LioScans`` gives it); None when there is none.

        The frame's ``pose`` is the LIO pose of the same instant, as FAST-LIO pairs
        ``/cloud_registered_body`` with its ``/Odometry``; the levelling uses the body's true roll,
        pitch and height (FAST-LIO's attitude and height, which gravity and the IMU keep true to
        well under a degree and a centimetre over a mission, are not drifted by ``SimulatedLio``).
        """
        scan = self.body_point_cloud()
        if scan is None:
            return None
        frame, attitude = scan
        return level_frame(frame, attitude)

    def body_point_cloud(self) -> tuple[PointCloudFrame, BodyAttitude] | None:
        """The newest scan not yet returned in the *body* frame (FAST-LIO's ``/cloud_registered_body``)
        with the body's attitude at its instant; None when there is none (the ROS simulator node
        publishes these, and the robot's side levels them)."""
        if self._pending_scan is None:
            return None
        stamp_s, truth, z, roll, pitch, reported = self._pending_scan
        self._pending_scan = None
        frame = self._lidar.scan(
            self.world.terrain, truth, stamp_s, base_z_m=z, roll_rad=roll, pitch_rad=pitch
        )
        return replace(frame, pose=reported), BodyAttitude(roll, pitch, z)

    def truth_attitude(self) -> BodyAttitude:
        """Ground-truth roll, pitch (rad, REP-103) and height (m) of the body now."""
        return BodyAttitude(self._roll, self._pitch, self._z)

    def send_velocity(self, twist: Twist2D) -> None:
        """Command a ground velocity, stamped now; refused (and counted) outside ground mode."""
        if self._mode is not Mode.GROUND or self._activity is not None:
            self._refused["velocity_outside_ground_mode"] += 1
            return
        now = self._clock.now()
        if not self._drive.submit(twist, now, now):
            self._refused["velocity_rejected_by_drive"] += 1

    def mode(self) -> Mode:
        return self._mode

    def transform(self, to_mode: Mode) -> Future[bool]:
        """Fold into ``to_mode``; the future resolves True after ``transform_duration_s`` of sim time.

        Already in ``to_mode``: True at once. While another transform or a flight runs: refused at once
        (:class:`RequestRefusedError`, TRANSFORM_REFUSED).
        The wheels are commanded to stop first.
        """
        if self._activity is not None:
            busy = "a transform or flight runs"
            return self._refusal(ReasonCode.TRANSFORM_REFUSED, "transform_while_busy", busy)
        if to_mode is self._mode:
            return _resolved(True)
        self._drive.gate.clear()
        now = self._clock.now()
        future: Future[bool] = Future()
        future.set_running_or_notify_cancel()
        self._activity = _Activity(
            "transform", now, now + self.config.sim.transform_duration_s, future, target_mode=to_mode
        )
        return future

    def _refusal(self, reason: ReasonCode, kind: str, why: str) -> Future[bool]:
        """A request refused at once: counted by ``kind``, and a future failed with
        :class:`RequestRefusedError` (``"kind: why"``)."""
        self._refused[kind] += 1
        future: Future[bool] = Future()
        future.set_exception(RequestRefusedError(reason, f"{kind}: {why}"))
        return future

    def fly_to(self, x: float, y: float) -> Future[bool]:
        """Take off, fly straight to (x, y) at a safe altitude and land; True once landed.

        Refused at once (counted; :class:`RequestRefusedError`, FLIGHT_REFUSED) when not in aerial mode,
        while busy, or when (x, y) lies outside the world or is not free ground for the footprint.
        """
        refusal = None
        if self._mode is not Mode.AERIAL:
            refusal = ("flight_outside_aerial_mode", "the robot is not in aerial mode")
        elif self._activity is not None:
            refusal = ("flight_while_busy", "a transform or flight runs")
        elif not (math.isfinite(x) and math.isfinite(y)) or not self.world.contains(x, y):
            refusal = ("landing_outside_world", f"({x:.2f}, {y:.2f}) is outside the world")
        elif not self.world.is_free(x, y):
            refusal = ("landing_not_free", f"({x:.2f}, {y:.2f}) is not free ground for the footprint")
        if refusal is not None:
            return self._refusal(ReasonCode.FLIGHT_REFUSED, *refusal)
        land_heights, _ = self._contact.wheel_heights(x, y, self._yaw)
        land_z = float(land_heights.mean())
        start_xyz, end_xyz = (self._x, self._y, self._z), (x, y, land_z)
        profile = flight_profile(self.world, start_xyz, end_xyz, self.config)
        now = self._clock.now()
        future: Future[bool] = Future()  # pending: cancelling it lands here (see cancel_flight)
        future.add_done_callback(lambda done: self.cancel_flight() if done.cancelled() else None)
        self._activity = _Activity(
            "flight",
            now,
            now + profile.duration_s,
            future,
            start_xyz=start_xyz,
            end_xyz=end_xyz,
            flight=profile,
        )
        return future

    def cancel_flight(self) -> bool:
        """Land at once below the robot, from where it is in its flight: it descends at
        ``flight.vertical_speed_mps`` and the flight's future fails with
        :class:`RequestCanceledError` on touch-down (unless it was cancelled itself). Where the
        ground below is not free for the footprint, the robot flies on and lands at its target.
        Returns whether a flight was cut short (False: no flight, or already descending to land).
        """
        activity = self._activity
        if activity is None or activity.kind != "flight" or activity.canceled:
            return False
        if not self.world.is_free(self._x, self._y):
            self._refused["flight_cancel_not_over_free_ground"] += 1
            return False
        land_heights, _ = self._contact.wheel_heights(self._x, self._y, self._yaw)
        land_z = float(land_heights.mean())
        descend_s = max(0.0, self._z - land_z) / self.config.flight.vertical_speed_mps
        now = self._time_s
        self._activity = replace(
            activity,
            start_s=now,
            end_s=now + descend_s,
            start_xyz=(self._x, self._y, self._z),
            end_xyz=(self._x, self._y, land_z),
            flight=FlightProfile(cruise_z_m=self._z, climb_s=0.0, cruise_s=0.0, descend_s=descend_s),
            canceled=True,
        )
        return True

    # ------------------------------------------------------------------ simulation

    def step(self, dt_s: float) -> None:
        """Simulate ``dt_s`` seconds from the clock's present time, in substeps of the drive loop period.

        The clock is set to the end of each substep; a substep also ends where a transform or a
        flight ends, so that its future resolves at its exact simulated time. If the caller moved
        the clock since the last step, that time is simulated first, so the robot always catches
        up with the clock.
        """
        if not (math.isfinite(dt_s) and dt_s >= 0.0):
            raise ValueError(f"dt_s must be a finite, non-negative number of seconds, found {dt_s!r}")
        end_s = self._clock.now() + dt_s
        while self._time_s < end_s - _TIME_EPSILON_S:
            sub_s = min(self._dt_s, end_s - self._time_s)
            if self._activity is not None:  # end the substep where the transform or flight ends
                sub_s = min(sub_s, max(self._activity.end_s - self._time_s, _TIME_EPSILON_S))
            self._substep(sub_s)

    def truth(self) -> Pose2D:
        """Ground-truth pose in the map frame."""
        return Pose2D(self._x, self._y, self._yaw)

    def truth_z_m(self) -> float:
        """Ground-truth height of the body origin (on the ground, or in the air while flying), m."""
        return self._z

    def energy_by_mode_j(self) -> dict[str, float]:
        """Energy used so far, J, by what used it: 'ground' driving, 'transform', 'aerial' flight."""
        return dict(self._energy_j)

    def energy_j(self) -> float:
        """Total energy used so far, J."""
        return sum(self._energy_j.values())

    @property
    def trajectory(self) -> list[TrajectorySample]:
        """Ground-truth samples every ``SimConfig.trajectory_period_s`` since the start (a copy)."""
        return list(self._trajectory)

    def wheel_odometry(self) -> OdometryEstimate | None:
        """The latest wheel odometry (odom frame), from the simulated encoders."""
        return self._odometry.estimate()

    def lio_pose(self) -> LioPose | None:
        """The latest simulated FAST-LIO pose."""
        return self._lio_pose

    def wheel_speeds_mps(self) -> tuple[float, float]:
        """Ground speed of the left and right wheels' surface now, m/s."""
        return float(self._wheel_mps[0]), float(self._wheel_mps[1])

    def status(self) -> SimStatus:
        return SimStatus(
            blocked=self._blocked,
            stalled=self._stalled,
            slipping=self._slipping,
            in_contact=self._in_contact,
            lethal_contacts=len(self._contacts),
            contacts=tuple(self._contacts),
            blocked_time_s=self._blocked_time_s,
            stalled_time_s=self._stalled_time_s,
            ground_distance_m=self._ground_distance_m,
            wheel_distance_m=self._wheel_distance_m,
            flight_distance_m=self._flight_distance_m,
            transforms=self._transforms,
            flights=self._flights,
            refused=dict(self._refused),
        )

    # ------------------------------------------------------------------ internals

    def _substep(self, dt_s: float) -> None:
        start_s = self._time_s
        if self._activity is not None and self._activity.kind == "flight":
            self._fly(dt_s)
        else:
            self._drive_on_ground(start_s, dt_s)
            if self._activity is not None:
                self._energy_j["transform"] += (
                    self.config.energy.transform_energy_j / self.config.sim.transform_duration_s * dt_s
                )
        self._time_s = start_s + dt_s
        if self._clock.now() < self._time_s:
            self._clock.set(self._time_s)
        self._sample_sensors()
        self._finish_activity()

    def _drive_on_ground(self, now_s: float, dt_s: float) -> None:
        sim = self.config.sim
        if self._mode is Mode.GROUND and self._activity is None:
            wheels = self._drive.wheel_speeds(now_s)
            target = np.array(
                [self._kinematics.rpm_to_mps(wheels.left_rpm), self._kinematics.rpm_to_mps(wheels.right_rpm)]
            )
        else:
            target = np.zeros(2)
        previous = self._wheel_mps
        max_change = sim.wheel_accel_limit_mps2 * dt_s
        self._wheel_mps = previous + np.clip(target - previous, -max_change, max_change)
        mean_speed = 0.5 * (previous + self._wheel_mps)
        travel = mean_speed * dt_s
        self._energy_j["ground"] += self._drive_j_per_m * 0.5 * float(np.abs(travel).sum())
        self._encoders.advance(
            float(travel[0]), float(travel[1]), float(self._wheel_mps[0]), float(self._wheel_mps[1])
        )
        self._wheel_distance_m += abs(0.5 * float(travel.sum()))
        if not travel.any():
            self._blocked = self._stalled = False
            return
        ground_travel, yaw_noise = self._traction(travel, dt_s)
        track = self.config.robot.track_width_m
        forward = 0.5 * float(ground_travel.sum())
        turn = float(ground_travel[1] - ground_travel[0]) / track + yaw_noise
        heading = self._yaw + 0.5 * turn
        x_new, y_new = self._x + forward * math.cos(heading), self._y + forward * math.sin(heading)
        yaw_new = wrap_angle(self._yaw + turn)
        attempt = self._contact.check(x_new, y_new, yaw_new, self._wheel_heights, forward)
        self._count_contact(attempt)
        self._blocked = attempt.motion is Motion.BLOCKED
        self._stalled = attempt.motion is Motion.STALLED
        if attempt.motion is Motion.FREE:
            self._move_to(x_new, y_new, yaw_new, attempt.wheel_heights_m)
            return
        if self._blocked:
            self._blocked_time_s += dt_s
        else:
            self._stalled_time_s += dt_s
        if turn != 0.0:
            turn_only = self._contact.check(self._x, self._y, yaw_new, self._wheel_heights, 0.0)
            if turn_only.motion is Motion.FREE:
                self._move_to(self._x, self._y, yaw_new, turn_only.wheel_heights_m)

    def _traction(
        self, travel: npt.NDArray[np.float64], dt_s: float
    ) -> tuple[npt.NDArray[np.float64], float]:
        """Each side's ground travel after slip, and the yaw disturbance (rad) of this substep."""
        if not self._slipping:
            return travel, 0.0
        sim = self.config.sim
        draws = self._rng.standard_normal(5)
        loose = self._wheel_slip > 0.0
        slip = np.clip(self._wheel_slip + sim.slip_fraction_std * draws[:4] * loose, 0.0, 1.0)
        side_slip = np.array([slip[_LEFT].mean(), slip[~_LEFT].mean()])
        speed_ratio = float(np.abs(travel).mean()) / dt_s / self.config.energy.drive_speed_mps
        yaw_noise = float(self._wheel_yaw_noise.mean() * speed_ratio * draws[4] * dt_s)
        return travel * (1.0 - side_slip), yaw_noise

    def _update_ground_under_wheels(self) -> None:
        """Slip fraction and yaw noise of each wheel: those of the loosest material its patch touches
        (a wheel on a stone or a fold of cloth slips as a whole)."""
        materials = self._contact.patch_materials(self._x, self._y, self._yaw)
        self._wheel_slip = self._slip_mean[materials].max(axis=1)
        self._wheel_yaw_noise = self._yaw_noise[materials].max(axis=1)
        self._slipping = bool(self._wheel_slip.any())

    def _count_contact(self, attempt: ContactCheck) -> None:
        touching = attempt.touches_impassable or attempt.motion is Motion.BLOCKED
        if touching and not self._in_contact:
            self._contacts.append(
                ContactEvent(
                    self._time_s, self._x, self._y, self._yaw, pushing=attempt.motion is Motion.BLOCKED
                )
            )
        self._in_contact = touching

    def _move_to(self, x: float, y: float, yaw: float, wheel_heights: npt.NDArray[np.float64]) -> None:
        self._ground_distance_m += math.hypot(x - self._x, y - self._y)
        self._x, self._y, self._yaw = x, y, yaw
        self._wheel_heights = wheel_heights
        self._z, self._roll, self._pitch = GroundContact.attitude(wheel_heights, self._footprint)
        self._update_ground_under_wheels()

    def _fly(self, dt_s: float) -> None:
        activity = self._activity
        assert activity is not None and activity.flight is not None
        flight = activity.flight
        self._energy_j["aerial"] += self.config.energy.flight_power_w * dt_s
        elapsed = min(self._time_s + dt_s, activity.end_s) - activity.start_s
        (x0, y0, z0), (x1, y1, z1) = activity.start_xyz, activity.end_xyz
        if elapsed <= flight.climb_s:
            fraction, z = (
                0.0,
                z0 + (flight.cruise_z_m - z0) * elapsed / max(flight.climb_s, _TIME_EPSILON_S),
            )
        elif elapsed <= flight.climb_s + flight.cruise_s:
            fraction, z = (elapsed - flight.climb_s) / flight.cruise_s, flight.cruise_z_m
        else:
            done = (elapsed - flight.climb_s - flight.cruise_s) / max(flight.descend_s, _TIME_EPSILON_S)
            fraction, z = 1.0, flight.cruise_z_m + (z1 - flight.cruise_z_m) * min(done, 1.0)
        x_new, y_new = x0 + fraction * (x1 - x0), y0 + fraction * (y1 - y0)
        self._flight_distance_m += math.hypot(x_new - self._x, y_new - self._y)
        self._x, self._y, self._z = x_new, y_new, z
        self._roll = self._pitch = 0.0

    def _finish_activity(self) -> None:
        activity = self._activity
        if activity is None or self._time_s < activity.end_s - _TIME_EPSILON_S:
            return
        self._activity = None
        if activity.kind == "transform":
            assert activity.target_mode is not None
            self._mode = activity.target_mode
            self._transforms += 1
            self._drive.gate.clear()
        else:
            x, y, _ = activity.end_xyz
            self._x, self._y = x, y
            heights, _ = self._contact.wheel_heights(x, y, self._yaw)
            self._wheel_heights = heights
            self._z, self._roll, self._pitch = GroundContact.attitude(heights, self._footprint)
            self._update_ground_under_wheels()
            self._in_contact = False
            self._flights += 1
        if activity.future.done():  # a flight whose future was cancelled: landed all the same
            return
        if activity.canceled:
            x, y, _ = activity.end_xyz
            landed = RequestCanceledError(f"flight canceled: landed at ({x:.2f}, {y:.2f})")
            activity.future.set_exception(landed)
        else:
            activity.future.set_result(True)

    def _sample_sensors(self) -> None:
        """Wheel odometry every substep; LIO, scans and trajectory samples when they fall due."""
        now = self._time_s
        odometry = self._odometry.update(
            self._encoders.positions_pulse(), self._encoders.velocities_units(), now
        )
        flying = self._activity is not None and self._activity.kind == "flight"
        if odometry is not None and not flying:
            self._estimator.add_wheel_speeds(now, odometry.wheels)
        truth = self.truth()
        sim = self.config.sim
        if self._due(now, self._lio_count, self._lio.period_s):
            self._lio_pose = self._lio.measure(truth, now)
            self._estimator.add_lio_pose(now, self._lio_pose.pose, self._lio_pose.covariance)
            self._lio_count += 1
        if self._due(now, self._scan_count, 1.0 / sim.lidar_scan_rate_hz):
            if self._pending_scan is not None:
                self.scans_skipped += 1
            assert self._lio_pose is not None
            self._pending_scan = (now, truth, self._z, self._roll, self._pitch, self._lio_pose.pose)
            self._scan_count += 1
        if self._due(now, self._sample_count, sim.trajectory_period_s):
            self._trajectory.append(TrajectorySample(now, truth, self._z, self._mode))
            self._sample_count += 1

    def _due(self, now_s: float, count: int, period_s: float) -> bool:
        """True when the ``count``-th event of a stream with ``period_s`` (from the start) is due."""
        return now_s >= self._start_s + count * period_s - _TIME_EPSILON_S
