"""Typed parameters of m4bt, every default from the thesis in one place.

Each section is a frozen dataclass. A field's unit is in its name (``_m``, ``_s``,
``_hz``, ``_w``, ``_j``, ``_mps``, ``_rad_s``) or in its docstring, and every field but a flag
declares its unit and valid values next to its default (:func:`number`, :func:`choice`,
:func:`text`, :func:`file_path`). Missions override fields with a nested mapping
(:func:`apply_overrides`, :func:`override_problems`), checked against those declarations when the
file loads; values that are each valid but cannot work together (a minimum above its maximum, a
map too large to allocate) are :func:`relation_problems`. A section is checked whenever it is
made, an :class:`M4Config`'s relations too, so a configuration built in code obeys the same rules;
code never repeats a number or a range.

Where the thesis contradicts itself (marked [!] in ``m4_thesis.md``), the choice made
here is documented on the field.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

T = typing.TypeVar("T")

BOUNDS = "m4bt.bounds"
"""The key of a field's :class:`Bounds` in its ``dataclasses.field`` metadata."""

MAX_COSTMAP_CELLS_PER_SIDE = 4096
"""The world costmap holds at most this many cells per side (16.8 M cells: the planner keeps a few
arrays of that size, under a gigabyte); 1000 by default."""
MAX_COSTMAP_DETAIL_CELLS_PER_SIDE = 10240
"""The costmap's fine detail (its extent at the elevation map's resolution) holds at most this many
cells per side (105 MB of int8, copied once per snapshot); 2500 by default."""
MAX_ELEVATION_MAP_CELLS_PER_SIDE = 1024
"""The elevation map holds at most this many cells per side: the traversability network's dense
activations take about 640 bytes a cell (0.7 GB at the limit); 125 by default."""
MAX_TRAINING_TERRAIN_CELLS_PER_SIDE = 4096
"""A generated training terrain holds at most this many cells per side (350 by default)."""
MAX_TRAJECTORY_STEPS = 1000
"""The controller's sampled trajectories have at most this many steps (sim_time_s / trajectory_step_s, 17)."""
MAX_REPORT_WIDTH_PX = 30_000
"""``report.png`` is at most this many pixels wide (dpi x figure_width_in, 1800 by default)."""


@dataclass(frozen=True)
class Bounds:
    """A field's unit and valid values, declared next to its default (:func:`number`, :func:`choice`,
    :func:`text`, :func:`file_path`). Every number must be finite; a tuple's items each obey the bounds."""

    unit: str
    """The unit ('m', 's', 'Hz', '1' for a pure number, 'count', 'cost' for 0..100 costmap values);
    'choice', 'text' or 'file' for strings."""
    above: float | None = None
    at_least: float | None = None
    below: float | None = None
    at_most: float | None = None
    one_of: tuple[Any, ...] = ()
    """When not empty: the only values allowed."""

    def describe(self) -> str:
        """The valid values in words, e.g. 'a number > 0 (Hz)'."""
        if self.one_of:
            return "one of " + ", ".join(repr(v) for v in self.one_of)
        if self.unit == "text":
            return "a non-empty string"
        if self.unit == "file":
            return "an existing file, or '' for the default"
        low = f"> {self.above:g}" if self.above is not None else None
        low = f">= {self.at_least:g}" if self.at_least is not None else low
        high = f"< {self.below:g}" if self.below is not None else None
        high = f"<= {self.at_most:g}" if self.at_most is not None else high
        where = " and ".join(part for part in (low, high) if part) or "finite"
        return f"a number {where} ({self.unit})"

    def holds(self, value: Any) -> bool:
        """Whether ``value`` (each item of a tuple) is valid, existence of a file aside."""
        if isinstance(value, tuple):
            return all(self.holds(item) for item in value)
        if self.one_of:
            return value in self.one_of
        if isinstance(value, str):
            return bool(value) or self.unit == "file"
        if isinstance(value, bool) or not isinstance(value, int | float):
            return True
        return (
            math.isfinite(value)
            and (self.above is None or value > self.above)
            and (self.at_least is None or value >= self.at_least)
            and (self.below is None or value < self.below)
            and (self.at_most is None or value <= self.at_most)
        )


def number(
    default: T,
    unit: str,
    *,
    gt: float | None = None,
    ge: float | None = None,
    lt: float | None = None,
    le: float | None = None,
    one_of: tuple[Any, ...] = (),
) -> T:
    """A numeric field (or tuple of numbers) in ``unit``, finite and within the given bounds."""
    bounds = Bounds(unit, above=gt, at_least=ge, below=lt, at_most=le, one_of=one_of)
    return field(default=default, metadata={BOUNDS: bounds})


def choice(default: str, among: tuple[str, ...]) -> str:
    """A string field that must be one of ``among``."""
    return field(default=default, metadata={BOUNDS: Bounds("choice", one_of=among)})


def text(default: str) -> str:
    """A free string field (a device, a host, a frame name) that must not be empty."""
    return field(default=default, metadata={BOUNDS: Bounds("text")})


def file_path(default: str) -> str:
    """A path field: empty for the default, else a file that must exist when a mission names it."""
    return field(default=default, metadata={BOUNDS: Bounds("file")})


def bounds_of(section: Any, name: str) -> Bounds | None:
    """The declared :class:`Bounds` of field ``name`` of the dataclass ``section`` (None for a flag)."""
    for item in dataclasses.fields(section):
        if item.name == name:
            bounds: Bounds | None = item.metadata.get(BOUNDS)
            return bounds
    return None


class _Checked:
    """Base of every section: a section built in code is checked against its declarations too."""

    def __post_init__(self) -> None:
        for item in dataclasses.fields(typing.cast(Any, self)):
            bounds: Bounds | None = item.metadata.get(BOUNDS)
            value = getattr(self, item.name)
            if bounds is not None and not bounds.holds(value):
                raise ConfigError(
                    f"'{type(self).__name__}.{item.name}': expected {bounds.describe()}, found {value!r}"
                )


@dataclass(frozen=True)
class ExecutiveConfig(_Checked):
    """How the mission tree is ticked."""

    tick_rate_hz: float = number(10.0, "Hz", gt=0, le=1000)
    """Tree tick rate (DESIGN.md: 10 Hz)."""
    mission_timeout_s: float = number(600.0, "s", gt=0)
    """A mission still running after this much clock time is CANCELED with MISSION_TIMEOUT."""


@dataclass(frozen=True)
class DetectorConfig(_Checked):
    """Thresholds of the failure detectors that switch to aerial mode (thesis, Multimodal decision)."""

    spin_yaw_rate_rad_s: float = number(0.3, "rad/s", ge=0)
    """Spin: |w_z| above this ..."""
    spin_forward_speed_mps: float = number(0.05, "m/s", ge=0)
    """... while |v_x| is below this ..."""
    spin_duration_s: float = number(1.0, "s", ge=0)
    """... for longer than this ..."""
    spin_occurrences: int = number(2, "count", ge=1)
    """... seen this many times. The thesis does not define "seen": here a sighting is a stretch of
    continuous spinning longer than ``spin_duration_s``; one long spin can count twice
    (``m4bt.behaviours.detectors.SpinMonitor``, docs/behaviours.md)."""
    stuck_progress_m: float = number(0.1, "m", ge=0)
    """Stuck: the distance to the goal changes by less than this ..."""
    stuck_window_s: float = number(10.0, "s", gt=0)
    """... within this window."""
    stuck_no_gain_window_s: float = number(30.0, "s", gt=0)
    """Stuck also fires when, for this long, the robot has come no closer to the goal (straight)
    than ``stuck_progress_m`` beyond its best and has entered no ground it had not been on for
    this goal (cells of ``stuck_new_ground_cell_m``), however it moved along its paths: a robot
    sent back and forth between two ways round an obstacle as the map fills in progresses along
    each new path but never towards the goal. [!] Without it, generated world 24 of the missions
    bench drove to and fro across one 2 m stretch for the whole 150 s time limit. Without the new
    ground, it ended a 30 s detour out of a dead end and round a cloth heap (world 23), on which
    the goal first grew 1 m farther."""
    stuck_new_ground_cell_m: float = number(0.5, "m", gt=0)
    """Cell size of the ground the robot has been on, for ``stuck_no_gain_window_s``."""
    retry_aborts: int = number(2, "count", ge=1)
    """Retry loop: this many aborts of ground navigation (failed plans or controller aborts) ..."""
    retry_window_s: float = number(20.0, "s", gt=0)
    """... within this window."""
    no_path_count: int = number(2, "count", ge=1)
    """No path: A* returns no path this many times in a row."""


@dataclass(frozen=True)
class RecoveryConfig(_Checked):
    """Ground recoveries tried before a controller abort counts (the default tree's GroundRecovery,
    like Nav2's recovery branch): clear the map round the robot, back up, turn to face the goal,
    replan. [!] The thesis switches to aerial at once on a controller abort; ``max_attempts`` 0
    keeps that behaviour (the abort reaches the detectors directly)."""

    max_attempts: int = number(2, "count", ge=0)
    """Recoveries per goal (and per detector reset) before a controller abort reaches the
    ControllerAborted and RetryLoop detectors."""
    time_budget_s: float = number(30.0, "s", ge=0)
    """Recoveries are allowed only within this time (s) from the first one for the goal."""
    clear_radius_m: float = number(1.0, "m", ge=0)
    """The map within this distance (m) of the robot is forgotten and observed afresh."""
    backup_distance_m: float = number(0.3, "m", ge=0)
    """Reverse this far (m), where the footprint stays clear of obstacles (less where it would not)."""
    backup_speed_mps: float = number(0.1, "m/s", gt=0)
    motion_timeout_s: float = number(8.0, "s", gt=0)
    """A recovery move that has not finished in this time (s) ends (the robot is stopped)."""
    observe_wait_s: float = number(1.0, "s", ge=0)
    """A recovery move that is not safe at its start waits, standing, up to this long (s) for the
    ground round the robot to be seen again, then fails: unseen ground counts as an obstacle to
    these moves, and after ClearCostmapAroundRobot every cell within ``clear_radius_m`` is unseen
    until the next costmap updates (every scan by default, every 0.45 s in the simulated missions'
    ``perception.traversability_period_s``: two of them in 1 s)."""
    turn_rate_rad_s: float = number(0.6, "rad/s", gt=0)
    """Yaw rate (rad/s) of the turn on the spot towards the goal."""
    face_goal_tolerance_rad: float = number(0.2, "rad", gt=0, le=math.pi)
    """The turn ends within this angle (rad) of the goal's bearing."""


@dataclass(frozen=True)
class ModeConfig(_Checked):
    """Ground-versus-aerial decision (thesis, Multimodal decision).

    [!] The thesis's C_ground = sum d * c / 2 is not an energy. Both sides are compared in
    joules: C_ground is the drive energy of the remaining ground path (its length at
    C_d = P_d / v_d, plus ``terrain_energy_weight`` on costly cells), C_aerial the direct hop
    d * P_f / v_f + 2 * C_t, plus the climb and the descent (``count_climb``; ``docs/planning.md``).
    """

    hysteresis_gamma: float = number(0.8, "1", gt=0, le=1)
    """Back to ground only when C_ground < gamma * C_aerial."""
    impassable_cost: int = number(80, "cost", ge=0, le=100)
    """Impassable: the maximum costmap value along the path exceeds this (0..100)."""
    terrain_energy_weight: float | None = number(1.0, "1", ge=0)
    """w_e, dimensionless: the decision's ground energy per metre is C_d * (1 + w_e * C / 100), so
    a metre of the dearest passable ground costs (1 + w_e) times the drive energy of free floor
    (slip, climbing). The planner's w_t (``energy.terrain_weight``, 20) is a preference for smooth
    ground, which buys the thesis's terrain-cost cut with a longer path; counted as energy it
    prices a route past clutter above a flight. None: the decision compares the plan's own
    objective (w_t), the thesis's rule."""
    unknown_ground_cost: int = number(-1, "cost", ge=-1, le=100)
    """Cost (0..100) of unseen cells in the ground energy that the decision compares with flight;
    -1: the planner's ``unknown_cost``, the plan's own energy (the thesis's rule, and the
    simulated missions'). 0 judges unseen ground as free floor, the least it can cost, so the
    robot flies only when even that loses to flying; the planner still prefers seen ground, and
    what the unseen ground turns out to be reaches the detectors (NO_PATH, STUCK)."""
    count_climb: bool = True
    """C_aerial counts the climb to ``flight.clearance_m`` and the descent from it, each at
    ``energy.flight_power_w`` for clearance / ``flight.vertical_speed_mps`` (2 x 1,200 J with
    the defaults), as every flight spends them; False: the thesis's d * P_f / v_f + 2 * C_t,
    which prices a flight that much below what it costs."""


@dataclass(frozen=True)
class EnergyConfig(_Checked):
    """Power and speed figures of both modes (thesis, Energy-aware A* and Multimodal decision).

    [!] The thesis's edge cost d * (1 + w_t * T + C_d) adds metres to joules per metre, and
    C_d = 150 J/m drowns the terrain term. Chosen instead (``docs/planning.md``): ground energy
    per metre e(C) = (P_d / v_d) * (1 + w_t * C / 100), so 150 J/m on free floor and
    (1 + w_t) times that on the worst passable ground; the planner minimises this energy in J.
    """

    drive_power_w: float = number(45.0, "W", gt=0)
    """P_d, electrical power while driving on free floor."""
    drive_speed_mps: float = number(0.3, "m/s", gt=0)
    """v_d, nominal ground speed; P_d / v_d = 150 J/m on free floor."""
    flight_power_w: float = number(600.0, "W", gt=0)
    """P_f, power in flight."""
    flight_speed_mps: float = number(1.5, "m/s", gt=0)
    """v_f, cruise speed in flight; P_f / v_f = 400 J/m."""
    transform_energy_j: float = number(300.0, "J", ge=0)
    """C_t, energy of one transformation (takeoff or landing counts one each)."""
    terrain_weight: float = number(20.0, "1", ge=0)
    """w_t, dimensionless: ground energy per metre is (P_d / v_d) * (1 + w_t * C / 100).

    20 on the robot, 8 in the thesis's offline tests; 0 gives the occupancy-only planner."""


@dataclass(frozen=True)
class PlannerConfig(_Checked):
    """Global A* planner on the costmap."""

    lethal_cost: int = number(100, "cost", ge=1, le=100)
    """Cells with cost >= this are never entered."""
    unknown_policy: str = choice("cost", among=("cost", "lethal"))
    """Unknown cells (-1): 'cost' treats them as ``unknown_cost``; 'lethal' never enters them."""
    unknown_cost: int = number(50, "cost", ge=0, le=100)
    """Cost given to unknown cells under the 'cost' policy (the thesis's optimistic map)."""
    timeout_s: float = number(1.0, "s", gt=0)
    """Search time budget; beyond it the result is TIMEOUT."""
    replan_rate_hz: float = number(5.0, "Hz", gt=0, le=1000)
    """Replanning rate of the ComputeGroundPath leaf."""
    incremental_replanning: bool = True
    """A planner asked again for the same goal on a grid of the same geometry repairs its last
    search (D* Lite, ``m4bt/planning/dstar_lite.py``) instead of searching anew: the same cost,
    exactly. False runs a fresh A* every time."""
    replan_hysteresis: float = number(0.05, "1", ge=0)
    """Keep the current path unless a new one is cheaper by more than this fraction."""
    replan_reversal_hysteresis: float = number(0.25, "1", ge=0)
    """The same, for a new path that leaves the robot more than 90 degrees away from the kept one
    (measured over their first ``replan_heading_distance_m``): turning round costs the way back,
    and between two near-equal detours on either side of an obstacle, costs that flicker by a few
    per cent as the map is refined made the robot swing from one to the other until its progress
    check aborted. A path that is blocked is still dropped at once."""
    replan_reversal_commit_m: float = number(1.0, "m", ge=0)
    """After a new path turned the robot round, no other turn round until the robot has moved this
    far (m, straight) from where it turned, unless the path it follows is blocked. [!] Without it,
    a narrow way between a box and a wall that the network's labels closed and opened again
    every few scans turned the robot back and forth on the spot, between that way and the long
    way round, until Stuck fired (generated world 3 of the missions bench)."""
    replan_heading_distance_m: float = number(0.5, "m", gt=0)
    """Length (m) of the start of a path over which its direction away from the robot is taken."""
    goal_snap_radius_m: float = number(0.0, "m", ge=0)
    """Snap a lethal goal to the nearest free cell within this radius (0 disables)."""
    prune_path: bool = True
    """Shorten the A* cell path by cost-aware line-of-sight pruning (never raises any cost)."""
    expansions_per_clock_check: int = number(16384, "count", ge=1)
    """The compiled search reads no clock: it runs in chunks of this many expansions, and the
    clock is read between chunks to enforce ``timeout_s`` (a chunk takes a few ms)."""
    replan_max_deviation_m: float = number(0.5, "m", ge=0)
    """Replanning drops the current path when the robot is farther than this from it."""
    inflation_radius_m: float = number(0.0, "m", ge=0)
    """Cells within this distance of an impassable cell cost more to the search, so that paths
    keep off obstacles (``m4bt/planning/inflation.py``; not in the thesis, 0 turns it off)."""
    inflation_cost: int = number(40, "cost", ge=0, le=100)
    """Cost the search gives a cell next to an impassable one (below ``lethal_cost``)."""
    inflation_decay_per_m: float = number(8.0, "1/m", ge=0)
    """The inflation cost falls as exp(-this * (d - one cell)) with the distance d (m)."""
    footprint_search: bool = False
    """Plan with the robot's footprint (``m4bt.planning.footprint.FootprintSearch``): cells whose
    centre lies within the padded half-width (0.285 m) of the controller's obstacle estimate are
    impassable for the search, so that every path can be followed by a controller that checks
    the rectangle (False: the thesis's point planner, and the simulated missions': it closed the
    Highbay's 1.1 m passage, docs/missions.md)."""
    open_passages: bool = True
    """Give the search back the lethal cells of the costmap that hold a fine cell (its 0.04 m
    ``detail``) below the controller's ``obstacle_band_cost``, where the robot centred there fits
    (``m4bt.planning.passages``): the 0.1 m max-pooling closes ways whose free band for the
    robot's centre is narrower than about two cells. False: the coarse costmap as it is (the
    thesis)."""
    geofence_m: tuple[float, ...] = number((), "m")
    """The mission area, ``(x_min, x_max, y_min, y_max)`` in metres (map frame): every cell whose
    centre lies outside is lethal to the search, so that no path leaves it (beyond the mapped
    ground the costmap stays unknown, and an optimistic planner would route round walls through
    it). Empty: no fence of the mission's own; the simulator always fences at its world's edge."""
    geofence_polygon_m: tuple[tuple[float, float], ...] = number((), "m")
    """A mission area of any shape: a simple polygon's vertices ``[[x, y], ...]`` in metres (map
    frame), in order round it; cells whose centre lies outside are lethal to the search, as for
    ``geofence_m`` (both may be given: plans stay inside each). Empty: no polygon."""
    keepout_zones_m: tuple[tuple[tuple[float, float], ...], ...] = number((), "m")
    """Areas that plans stay out of (as Nav2's keep-out filter): a list of simple polygons, each
    ``[[x, y], ...]`` in metres (map frame); cells whose centre lies inside one are lethal to the
    search. Empty: none."""


@dataclass(frozen=True)
class ControllerConfig(_Checked):
    """DWB-style local controller (thesis, Local controller)."""

    rate_hz: float = number(20.0, "Hz", gt=0, le=1000)
    """Control rate; the dynamic window spans one period of acceleration."""
    max_speed_mps: float = number(0.5, "m/s", gt=0)
    """v_max; clamped at run time to what the drive can do (DriveConfig.motor_max_rpm)."""
    min_speed_mps: float = number(0.0, "m/s", ge=0)
    """v_min of the dynamic window (0: the controller never reverses)."""
    max_yaw_rate_rad_s: float = number(1.0, "rad/s", gt=0)
    max_accel_mps2: float = number(1.0, "m/s^2", gt=0)
    """Linear acceleration limit of the dynamic window (not given by the thesis)."""
    max_yaw_accel_rad_s2: float = number(2.0, "rad/s^2", gt=0)
    """Angular acceleration limit of the dynamic window (not given by the thesis)."""
    obstacle_band_cost: int = number(33, "cost", ge=0, le=100)
    """Cells of the costmap's fine ``detail`` at or above this cost form the bands that the
    footprint check's obstacle estimate is eroded from (``m4bt.planning.footprint.obstacle_mask``):
    the traversability labels' edge, where the network's T crosses 0.5, its decision boundary
    (the thesis's rule gives floor(100 - 80 * 0.5 / 0.6) = 33). [!] Eroded from the lethal cells
    instead (T < 0.14), which lie 0.05-0.07 m inside that edge, the estimate sat that far inside
    the obstacles, and the lethal tongue round a box's corner stayed an obstacle of its own across
    a 0.75 m way (generated world 2 of the missions bench)."""
    footprint_padding_m: float = number(0.02, "m", ge=0)
    """Added on every side of the robot's rectangle when trajectories are checked against the
    obstacle estimate (``m4bt.planning.footprint``; Nav2's footprint_padding is 0.01 m)."""
    min_check_distance_m: float = number(0.15, "m", ge=0)
    """Each arc is checked for collisions over at least this much travel of the footprint's corners
    (a slow arc over a longer time than ``sim_time_s``), so that creeping towards an obstacle is
    no valid way to wait."""
    rotate_to_heading_angle_rad: float = number(0.785, "rad", ge=0, le=math.pi)
    """Rotation shim (Nav2's RotationShimController angular_dist_threshold): when the path's
    direction differs from the heading by more than this, the robot turns on the spot first."""
    rotate_to_heading_lookahead_m: float = number(0.5, "m", gt=0)
    """The path's direction for the rotation shim: towards the path point this far along the path
    from the point nearest to the robot (Nav2's forward_sampling_distance)."""
    slowdown_distance_m: float = number(0.3, "m", gt=0)
    """Within this distance of the obstacle estimate (footprint to obstacle), the highest speed
    falls in proportion to the distance ..."""
    slowdown_min_speed_mps: float = number(0.15, "m/s", ge=0)
    """... but not below this speed."""
    backup_speed_mps: float = number(0.1, "m/s", ge=0)
    """Speed of a short reverse when no forward arc and no rotation on the spot is safe."""
    backup_distance_m: float = number(0.3, "m", ge=0)
    """Longest reverse (m) before the robot must have moved forward again."""
    lookahead_m: float = number(2.0, "m", gt=0)
    """Length of the global path ahead of the robot that the critics look at."""
    goal_tolerance_m: float = number(0.25, "m", gt=0)
    """The path's last point within this distance: SUCCEEDED (not given by the thesis)."""
    linear_samples: int = number(20, "count", ge=1, le=1000)
    """Speeds sampled across the dynamic window (Nav2 DWB vx_samples)."""
    angular_samples: int = number(20, "count", ge=1, le=1000)
    """Yaw rates sampled across the dynamic window (Nav2 DWB vtheta_samples)."""
    sim_time_s: float = number(1.7, "s", gt=0)
    """Horizon of each sampled trajectory (Nav2 DWB sim_time)."""
    trajectory_step_s: float = number(0.1, "s", gt=0)
    """Time step of the sampled trajectories."""
    path_distance_weight: float = number(2.0, "1", ge=0)
    """Critic weight: trajectory end to the nearest point of the path ahead (per lookahead)."""
    goal_distance_weight: float = number(1.0, "1", ge=0)
    """Critic weight: trajectory end to the lookahead point (per lookahead)."""
    path_distance_tolerance_m: float = number(0.05, "m", ge=0)
    """The path distance and goal distance critics count a trajectory's end this much closer to the
    path than it is: the global path is a chain of grid cell centres (0.1 m cells), whose steps
    say nothing about where the robot should be to within half a cell. [!] Counted in full, a path that
    left the robot's cell with one straight step before its diagonal made every forward arc cost
    more in path distance (weight 2) than it gained along the path (weight 1): the robot stood
    turning by hundredths of a radian until Stuck fired (generated worlds 15, 23 and 29 of the
    missions bench)."""
    alignment_weight: float = number(0.3, "1", ge=0)
    """Critic weight: |heading at the end - bearing to the alignment point| (per pi)."""
    alignment_distance_m: float = number(0.3, "m", gt=0)
    """The alignment critic's target: the path point this far along the path past the point
    nearest to the trajectory's end (Nav2's forward_point_distance is 0.325 m). [!] Aiming at the
    lookahead point instead (2 m on) stalled the robot at every sharp corner of the path: turned
    towards the far point, any forward arc left the path's next leg and cost more than standing."""
    obstacle_weight: float = number(0.5, "1", ge=0)
    """Critic weight: the maximum costmap value along the trajectory (per 100)."""
    progress_radius_m: float = number(0.5, "m", ge=0)
    """Progress checker: the robot must move this far ... (Nav2 required_movement_radius)."""
    progress_timeout_s: float = number(10.0, "s", gt=0)
    """... within this time, else ABORTED with CONTROLLER_ABORTED (Nav2 movement_time_allowance)."""
    progress_angle_rad: float = number(0.5, "rad", gt=0, le=math.pi)
    """... or turn this far (Nav2's PoseProgressChecker required_movement_angle): turning round on
    the spot onto a new route is progress. With translation alone, a robot whose path was replaced
    twice by routes on the other side of an obstacle (each turn taking 3 s) was aborted while it
    drove off along the third."""


@dataclass(frozen=True)
class ElevationMapConfig(_Checked):
    """Robot-centric 2.5D elevation map (after Miki et al. 2022), see ``docs/perception-mapping.md``.

    Frames: points arrive in the level frame of the robot's pose (x forward, y left along the
    yaw, z up along gravity from the map's zero; ``m4bt.hardware.interfaces.PointCloudFrame``);
    the pose is planar, so a point maps to the map frame by the yaw rotation and the (x, y)
    translation, and its z is its height in the map.
    """

    length_m: float = number(5.0, "m", gt=0)
    """Side of the square map; ``round(length_m / resolution_m)`` cells (125)."""
    resolution_m: float = number(0.04, "m", gt=0)
    """Cell side."""
    sensor_noise_factor: float = number(0.002, "1", gt=0)
    """alpha_d in sigma_p^2 = alpha_d * d^2 (dimensionless; d in metres)."""
    mahalanobis_threshold: float = number(2.5, "1", gt=0)
    """A point with |z - h| / sqrt(sigma_h^2 + sigma_p^2) above this is an outlier."""
    outlier_variance_m2: float = number(0.02, "m^2", ge=0)
    """Added to a cell's variance per outlier point (m^2), so that a real change, such as an
    obstacle that moved in, widens the gate and wins within a few scans (not in the thesis).
    With it, one outlier opens the gate to a 0.3 m change seen from 1-2 m
    (2.5 sqrt(0.02 + 0.003) = 0.38 m); half of it needs two."""
    time_variance_m2_per_s: float = number(0.01, "m^2/s", ge=0)
    """sigma_t^2 of the time-based variance inflation."""
    variance_inflation_rate_hz: float = number(0.1, "Hz", gt=0, le=1000)
    """How often the time-based inflation sigma^2 += sigma_t^2 * dt is applied (scan stamps)."""
    min_height_m: float = number(-1.0, "m")
    """Points lower than this (m, relative to the ground under the robot) are dropped."""
    max_height_m: float = number(1.0, "m")
    """Points higher than this are dropped (ceilings and overhangs above the 2.5D map's reach)."""
    min_point_distance_m: float = number(0.1, "m", gt=0)
    """Points closer than this to the sensor are dropped (the robot's own body; also keeps
    sigma_p^2 above zero, so that no point has an infinite weight)."""
    robot_ground_radius_m: float = number(0.0, "m", ge=0)
    """When > 0, each scan marks the cells within this distance of the robot's centre as ground
    at the robot's own height (the frame's ``ground_z_m``, with ``robot_ground_variance_m2``): the
    robot stands there. The LiDAR sees that ground only steeply and sparsely, if at all, and a
    standing robot otherwise maps a noisy blind patch that the CNN reads as rough ground all
    round it (docs/perception-mapping.md). 0.3 m is about the footprint's half width (0.265 m),
    less than its corners (0.37 m). Off by default, as in elevation_mapping_cupy and the thesis."""
    robot_ground_variance_m2: float = number(1e-4, "m^2", gt=0)
    """Variance given to the cells under the robot (m^2; 1 cm standard deviation)."""
    robot_ground_inner_radius_m: float = number(0.25, "m", ge=0)
    """Within this distance of the robot's centre, every cell of the ground disc is set; about the
    footprint's inscribed half-width (0.256 m half length over the wheels, 0.265 m half width),
    ground the body stands on in any heading."""
    robot_ground_obstacle_m: float = number(0.15, "m", gt=0)
    """Between ``robot_ground_inner_radius_m`` and ``robot_ground_radius_m``, a cell that the map
    holds more than this above the disc's ground plane keeps its height: the body clears 0.15 m
    (``RobotConfig.ground_clearance_m``), so nothing that high stands under it, and the cell is an
    obstacle beside the robot seen before it came close. [!] Overwritten, the foot of a wall 0.34 m
    from a robot standing beside it left a hole in the controller's obstacle estimate, and a
    recovery's turn on the spot swept a corner into the wall (generated world 2 of the missions
    bench, one lethal contact)."""
    voxel_size_m: float = number(0.0, "m", ge=0)
    """Voxel filter edge, body frame; 0 disables it (the default). [!] The thesis's 0.5 m
    would leave most 0.04 m cells empty; any voxel smaller than a cell only thins the
    points that the information-form fusion already weighs correctly (n points in a cell
    count as n measurements), and fusion stays within budget without it, so it is off."""
    max_points_per_scan: int = number(100_000, "count", ge=1, le=10_000_000)
    """Larger clouds are subsampled with a fixed stride to at most this many points (five
    MID-360 scans), so that a 2 M-point cloud costs bounded time; the cut is counted."""
    fusion_backend: str = choice("auto", among=("auto", "numba", "torch"))
    """'auto': a compiled (numba) kernel on CPU maps, torch ops on CUDA; 'torch' or 'numba' force one."""


@dataclass(frozen=True)
class CapabilityConfig(_Checked):
    """What M4 drives over in ground mode: the model that makes the CNN's training labels.

    A cell is traversable when the robot, centred on it in any heading, finds under its
    footprint no edge, slope, roughness or loose covering beyond these limits
    (see ``docs/perception.md``). The thesis gives the 0.15 m clearance
    (``RobotConfig.ground_clearance_m``) and the 0.47 m track (``RobotConfig.track_width_m``);
    the other limits are choices, documented here.
    """

    footprint_margin_m: float = number(0.05, "m", ge=0)
    """The footprint is a disc of radius ``track_width_m / 2`` plus this (wheel half-width and
    body overhang), 0.285 m by default, since the label holds for every heading."""
    step_limit_m: float = number(0.075, "m", gt=0)
    """Highest edge a wheel climbs or descends: about the wheel radius (0.076 m). Below the
    0.15 m clearance, so edges that the body could clear still stop the wheels."""
    step_run_m: float = number(0.04, "m", gt=0)
    """An edge is a height change within this horizontal distance (a 20 deg ramp rises 1.5 cm)."""
    slope_limit_rad: float = number(math.radians(20.0), "rad", gt=0, lt=math.pi / 2)
    """Steepest slope of the footprint's least-squares plane that the skid-steer drive climbs."""
    roughness_limit_m: float = number(0.02, "m", gt=0)
    """Largest RMS of the heights about the footprint's plane (rubble beyond it shakes and
    catches the wheels)."""


@dataclass(frozen=True)
class TraversabilityTrainingConfig(_Checked):
    """``m4bt train traversability``: procedurally generated terrains, simulated scans, labels."""

    seed: int = number(0, "1", ge=0)
    """Base seed: training terrains use seeds ``seed * 1_000_000 + i``, held-out terrains
    ``seed * 1_000_000 + 500_000 + i`` with the held-out recipe (never seen in training)."""
    train_terrains: int = number(200, "count", ge=1, le=100_000)
    """Number of training terrains (one fused map each)."""
    held_out_terrains: int = number(40, "count", ge=1, le=100_000)
    """Number of held-out terrains, from ``m4bt.sim.terrain.HELD_OUT_RECIPE``."""
    terrain_size_m: float = number(7.0, "m", gt=0)
    """Side of each square terrain; the 5 m map around the robot stays inside it."""
    terrain_resolution_m: float = number(0.02, "m", gt=0)
    """Height-field cell side (half a map cell, so that edges stay sharp)."""
    scans_per_map: tuple[int, int] = number((6, 16), "count", ge=1, le=1000)
    """Each training map fuses a number of scans drawn from this range (inclusive)."""
    robot_travel_m: tuple[float, float] = number((0.3, 1.5), "m", ge=0)
    """While scanning, the robot drives a distance drawn from this range on a straight line
    through the terrain centre, at ``EnergyConfig.drive_speed_mps``."""
    steps: int = number(1600, "count", ge=1)
    """Optimiser steps (AdamW with a one-cycle learning-rate schedule)."""
    batch_crops: int = number(8, "count", ge=1, le=4096)
    """Crops per step, each from a randomly chosen, rotated and mirrored training map."""
    crop_cells: int = number(32, "cells", ge=1, le=1024)
    """Side of a crop in map cells; the dense network trains on all its labelled cells at once."""
    learning_rate: float = number(2e-3, "1", gt=0)
    """Peak learning rate of the one-cycle schedule."""
    weight_decay: float = number(1e-4, "1", ge=0)
    """AdamW's decoupled weight decay."""


@dataclass(frozen=True)
class TraversabilityConfig(_Checked):
    """The thesis's CNN: a 48 x 48 elevation patch -> T in [0, 1], see ``docs/perception.md``.

    [!] The thesis gives no pooling or padding. Here: valid 3 x 3 convolutions, each followed
    by ReLU and ``pool_cells`` x ``pool_cells`` max pooling (48 -> 46 -> 23 -> 21 -> 10 -> 8
    -> 4, so 4 x 4 x 64 features, about 11 M multiply-adds per patch). Valid convolutions
    keep the per-patch network equal to the dense (a trous) form; the floor of the second
    pooling means the network reads 46 x 46 of the 48 x 48 patch.
    """

    patch_cells: int = number(48, "cells", ge=1, le=512)
    """Side of the input patch; the patch of cell (i, j) is rows i-23 .. i+24 (the cell at
    index 23), so that the 46 x 46 cells the network reads are centred on it to half a cell."""
    conv_channels: tuple[int, int, int] = number((32, 64, 64), "count", ge=1, le=1024)
    """Filters of the three 3 x 3 convolutions (thesis)."""
    fc_units: tuple[int, int] = number((128, 64), "count", ge=1, le=4096)
    """Units of the two fully connected layers before the sigmoid output (thesis)."""
    dropout: float = number(0.5, "1", ge=0, lt=1)
    """Dropout probability after each fully connected layer in training (thesis)."""
    pool_cells: int = number(2, "cells", ge=1, le=8)
    """Max pooling window and stride after each convolution."""
    height_scale_m: float = number(0.1, "m", gt=0)
    """Heights relative to the centre cell are divided by this before the network."""
    min_known_fraction: float = number(0.5, "1", ge=0, le=1)
    """A cell whose 48 x 48 patch has fewer known cells than this fraction, or which is
    unknown itself, gets NaN (unknown) instead of a guess."""
    fill_windows_cells: tuple[int, int, int] = number((5, 15, 45), "cells", ge=1, le=512)
    """Unknown cells inside the patch take the mean of the known cells in the smallest of these
    square windows that holds one (the network also sees a known/unknown channel)."""
    model: str = text("cnn")
    """Which traversability model perception runs, by its registered name
    (``m4bt.perception.models``): 'cnn', the network described here, is the one shipped."""
    weights_path: str = file_path("")
    """Trained weights (``torch.load(..., weights_only=True)``); empty: the file shipped in
    ``m4bt/data``."""
    runtime: str = choice("auto", among=("auto", "torch", "onnxruntime"))
    """What runs the dense network: 'torch', 'onnxruntime' (CPU only, single-threaded sessions in
    bands, see ``onnx_bands``: the same graph built from the weights, run by ONNX Runtime,
    faster than torch on one thread here), or
    'auto' (onnxruntime on CPU when perception runs one intra-op thread, else torch). Both give
    the same result to float rounding."""
    precision: str = choice("float32", among=("float32", "bfloat16"))
    """The network's arithmetic: 'float32', the exact network; or 'bfloat16', a reduced-precision
    variant beside it, run by torch under bfloat16 autocast (whatever ``runtime`` says: ONNX
    Runtime runs float32 only). On a CPU with AVX512-BF16 or AMX the network alone is 1.6 to 2.5
    times faster than torch's float32 on one thread (this machine's EPYC, bench map: 24 ms against
    40 ms among the bench's variants, 11 against 28 ms alone), so one thread does about what the
    exact estimator does on two cores with ONNX Runtime; without them it is slower. T differs by
    up to about 0.05; ``m4bt bench perception`` gives the held-out ROC-AUC of both
    (``cnn_bf16_roc_auc_delta``; docs/perception.md)."""
    onnx_bands: int = number(0, "count", ge=0, le=64)
    """With ONNX Runtime: the rows to compute are cut into this many bands (each with the rows
    its cells read above and below), run side by side, one single-threaded session and thread
    each; 0 picks the CPUs this process may run on. A band has at least 16 rows, so a small
    area takes fewer. The result is one band's, to float rounding (to the bit on this CPU)."""
    capability: CapabilityConfig = field(default_factory=CapabilityConfig)
    training: TraversabilityTrainingConfig = field(default_factory=TraversabilityTrainingConfig)


@dataclass(frozen=True)
class CostmapConfig(_Checked):
    """Persistent world-fixed costmap with OccupancyGrid semantics, see ``docs/perception-mapping.md``."""

    size_m: float = number(100.0, "m", gt=0)
    """Side of the square world grid; ``round(size_m / resolution_m)`` cells (1000)."""
    resolution_m: float = number(0.1, "m", gt=0)
    origin_x_m: float = number(-50.0, "m")
    """World x of the grid's lower-left corner."""
    origin_y_m: float = number(-50.0, "m")
    """World y of the grid's lower-left corner."""
    initial_cost: int = number(50, "cost", ge=-1, le=100)
    """Unknown ground is assumed traversable."""
    traversable_threshold: float = number(0.85, "1", gt=0, le=1)
    """T_high: T at or above it costs 0."""
    critical_threshold: float = number(0.6, "1", gt=0, lt=1)
    """T_crit: below it the cost rises from ``critical_cost`` to ``max_cost``."""
    critical_cost: int = number(20, "cost", ge=0, le=100)
    """C at T = T_crit (the thesis's formula: C = floor(20 (T_high - T) / (T_high - T_crit)))."""
    max_cost: int = number(100, "cost", ge=0, le=100)
    """C at T = 0 (the thesis's formula: C = floor(100 - 80 T / T_crit))."""
    crop_m: float = number(6.0, "m", gt=0)
    """Side of the central part of the elevation map that updates the costmap. [!] The
    thesis's 6 m cannot apply to a 5 m map: the crop is clipped to the map's side, so by
    default the whole 5 m map minus ``edge_buffer_m`` on each side, a central 3 m x 3 m,
    is trusted. The 1 m buffer also covers the CNN's half patch (24 cells = 0.96 m), so
    every cell written has its full 48 x 48 patch inside the map."""
    edge_buffer_m: float = number(1.0, "m", ge=0)
    """Removed from each side of the crop."""
    warmup_updates: int = number(20, "count", ge=0)
    """The first elevation updates are discarded."""
    nearer_view_slack_m: float = number(0.0, "m", ge=0)
    """A cell's cost is replaced only by a view from no farther than the view it was written
    from, plus this, unless the new cost is an obstacle's (``max_cost``): the nearest view of a
    cell wins (``docs/perception-mapping.md``). A large value (100 m, the grid's side) restores
    the thesis's rule that the last view wins. [!] 0.25 m let the farther views that reopen a
    narrow way win often enough that the robot still turned back and forth (world 14 of the
    missions bench)."""
    publish_rate_hz: float = number(2.0, "Hz", gt=0, le=1000)
    detail_publish_m: float = number(8.0, "m", gt=0, le=100)
    """Side of the square of the costmap's fine detail (the traversability layer's own cells, which
    the controller's footprint check reads) that the ROS perception node publishes round the robot
    with each costmap on ``/m4bt/costmap/detail`` (8 m at 0.04 m: 200 x 200 cells, 40 kB)."""


@dataclass(frozen=True)
class PerceptionConfig(_Checked):
    """The perception pipeline: elevation map -> traversability -> costmap."""

    device: str = text("auto")
    """Torch device of the map layers and the CNN: 'auto' picks CUDA when available, else CPU;
    or any torch device string ('cpu', 'cuda', 'cuda:1')."""
    traversability_period_s: float = number(0.0, "s", ge=0)
    """Least time (scan stamps) between two traversability + costmap refreshes; 0 refreshes
    on every accepted scan (the thesis runs the CNN at the map rate). Every scan is fused."""
    torch_threads: int = number(0, "count", ge=0, le=1024)
    """torch's intra-op threads for perception (set for the whole process when the pipeline
    starts, and again at each update if other code changed them); 0 picks half the CPUs this
    process may run on, at least 1 (1 on two cores): perception runs beside other processes, and
    on a busy core a thread that is descheduled makes every other thread of the operation wait
    for it. With ONNX Runtime the network runs in ``traversability.onnx_bands`` single-threaded
    sessions instead, which do not wait for each other."""
    incremental_traversability: bool = True
    """Run the traversability model only where the map changed since its last run (the cells
    whose inputs reach a changed cell) and keep its earlier values elsewhere: the same result
    as a full run, see ``docs/perception-mapping.md``. False runs it on the whole map every time."""
    step_rule_where_unjudged: bool = True
    """Where the traversability model gives no T at a cell the elevation map knows (its patch too
    little known, as at a wall with nothing seen behind it), judge the cell by the capability
    model's step rule from the known heights: T = 0 when its label disc reaches an edge above
    the step limit, else still unknown (``m4bt.perception.steps``). False: such cells stay
    unknown, and a wall at the world's edge is known only by the band in front of it."""
    prior_correction: bool = False
    """Write the costmap from the traversability model's T corrected to the prior of its training
    maps, where the model reports one (``traversable_prior``; the shipped CNN: the traversable
    fraction of its 200 training maps, 0.863). The CNN is trained with both classes weighted
    equally, which makes its T the probability under a 50 % prior; the correction multiplies the
    odds T / (1 - T) by prior / (1 - prior), which calibrates T on the held-out maps
    (``m4bt.perception.traversability.corrected_for_prior``, ``docs/perception.md``). The
    elevation map's layer keeps the model's own T. Off by default: with it the missions bench
    flew nowhere, but the robot drove across a cloth that the missions' lethal cost no longer
    closed (generated world 28). False: the costmap takes the model's T as it is."""
    traversability_area: str = choice("crop", among=("crop", "map"))
    """Where the traversability model runs: 'crop', on the cells that the costmap reads (its
    trusted crop, ``costmap.crop_m`` less ``costmap.edge_buffer_m``; about half the work on the
    5 m map), leaving the layer NaN elsewhere; 'map', on every cell of the elevation map (the
    thesis's layer, for a display of the whole map). The costmap is the same either way."""


@dataclass(frozen=True)
class RobotConfig(_Checked):
    """M4's geometry, one robot for every backend: the simulator, the planner's and the controller's
    footprint, the traversability labels, the drive's kinematics and the LiDAR mount on the robot.

    The footprint is the rectangle over the four wheels: :attr:`length_m` (wheelbase + 2 wheel
    radii) by :attr:`width_m` (track + wheel width), 0.512 m x 0.53 m.
    """

    track_width_m: float = number(0.47, "m", gt=0)
    """Distance between the left and right wheels' centres (thesis)."""
    wheel_radius_m: float = number(0.076, "m", gt=0)
    """Wheel radius (thesis)."""
    wheel_width_m: float = number(0.06, "m", gt=0)
    """Width of a wheel's contact patch (not in the thesis)."""
    wheelbase_m: float = number(0.36, "m", gt=0)
    """Distance between the front and back axles (not in the thesis)."""
    ground_clearance_m: float = number(0.15, "m", gt=0)
    """Height of the body's underside above flat ground (thesis)."""
    lidar_tilt_from_inverted_vertical_rad: float = number(math.radians(30.0), "rad", ge=-math.pi, le=math.pi)
    """The MID-360 is mounted 30 deg from the inverted vertical (60 deg from horizontal)."""
    lidar_tilt_direction_rad: float = number(0.0, "rad")
    """Body-frame azimuth toward which the inverted sensor's axis leans from straight down:
    0 leans it forward, so the dense part of its field sweeps the ground ahead (not in the
    thesis)."""
    lidar_mount_xyz_m: tuple[float, float, float] = number((0.0, 0.0, 0.35), "m")
    """MID-360 origin in the body frame (origin on the ground under the robot; not in the thesis)."""

    @property
    def length_m(self) -> float:
        """Length of the footprint rectangle: wheelbase + 2 wheel radii (m)."""
        return self.wheelbase_m + 2.0 * self.wheel_radius_m

    @property
    def width_m(self) -> float:
        """Width of the footprint rectangle: track + wheel width (m)."""
        return self.track_width_m + self.wheel_width_m

    @property
    def circumradius_m(self) -> float:
        """Distance from the centre to a corner of the footprint: it fits in this disc in any heading (m)."""
        return 0.5 * math.hypot(self.length_m, self.width_m)


@dataclass(frozen=True)
class DriveConfig(_Checked):
    """Skid-steer ground drive on four Dynamixel XM540-W270-R servos (the ``dyn4wd_gs`` node)."""

    gear_ratio: float = number(1.0, "1", gt=0)
    """G in RPM = 60 v / (2 pi r G): wheel revolutions per servo revolution."""
    motor_ids: tuple[int, int, int, int] = number((9, 10, 11, 12), "id", ge=0, le=252)
    """Front-left, front-right, back-left, back-right."""
    motor_directions: tuple[int, int, int, int] = number((-1, 1, -1, 1), "sign", one_of=(-1, 1))
    """Sign (+1 or -1) from a wheel's forward speed to its servo's positive (CCW) direction, in
    ``motor_ids`` order. The left servos are mounted mirrored, so forward is clockwise for them."""
    loop_rate_hz: float = number(50.0, "Hz", gt=0, le=1000)
    max_speed_mps: float = number(1.0, "m/s", gt=0)
    """Command limit on v."""
    max_yaw_rate_rad_s: float = number(1.0, "rad/s", gt=0)
    """Command limit on w."""
    motor_max_rpm: float = number(30.0, "rev/min", gt=0)
    """Servo speed limit in rev/min: the XM540-W270's no-load speed at 12 V (37 at 14.8 V).
    [!] The command limits exceed it (1.0 m/s needs 126 rev/min at r = 0.076 m): wheel speeds are
    scaled together down to min(this, the Velocity Limit register) so that curvature is kept, and
    the local controller keeps every command's wheel speeds within it."""
    command_timeout_s: float = number(0.3, "s", gt=0)
    """A command older than this stops the wheels."""
    rpm_deadband: float = number(1.0, "rev/min", ge=0)
    """Wheel speeds below this (rev/min) are sent as zero."""
    port: str = text("/dev/ttyUSB0")
    baud_rate: int = number(1_000_000, "baud", gt=0)
    model_number: int = number(1120, "id", ge=0, le=65535)
    """Model Number register value of the XM540-W270 (checked at start-up)."""
    velocity_unit_rpm: float = number(0.229, "rev/min", gt=0)
    """Goal/Present Velocity and Velocity Limit register unit, rev/min per unit (XM540 e-manual)."""
    encoder_pulses_per_rev: int = number(4096, "count", ge=1)
    """Present Position register unit: pulses per servo revolution (XM540 e-manual)."""
    bus_watchdog_ms: int = number(100, "ms", ge=20, le=2540)
    """Bus Watchdog period armed on every wheel servo (multiple of 20 ms, 20..2540): the servos stop
    by themselves when no packet arrives for this long (dead process, cut cable). Not in the thesis."""
    read_timeout_ms: float = number(10.0, "ms", gt=0)
    """Time allowed for all status packets of one sync read. The SDK's own default is 2 x 16 ms
    USB latency + 2 ms; set the FTDI latency timer to 1 ms on the robot. Not in the thesis."""
    write_timeout_ms: float = number(100.0, "ms", gt=0)
    """A serial write not done within this fails (a wedged adapter must not block the loop)."""
    startup_attempts: int = number(3, "count", ge=1)
    """Tries of each start-up transaction before a servo counts as missing (timeouts, bad CRC)."""
    max_consecutive_failures: int = number(5, "count", ge=1)
    """After this many failed bus cycles in a row the drive enters FAULT (zero command, bus retried)."""
    fault_retry_period_s: float = number(0.5, "s", gt=0)
    """How often a drive in FAULT probes the bus for recovery."""
    state_check_period_s: float = number(0.2, "s", gt=0)
    """How often the loop checks that every servo still has torque on and its watchdog armed
    (a stall longer than the watchdog, or a brown-out, stops a servo behind the drive's back)."""
    odom_wheel_variance_m2_per_m: float = number(1e-4, "m^2/m", ge=0)
    """Variance added to a wheel's travelled distance per metre travelled (odometry covariance;
    not given by the thesis)."""
    odom_wheel_speed_variance_m2_s2: float = number(1e-4, "m^2/s^2", ge=0)
    """Variance of a wheel's measured ground speed (twist covariance; not given by the thesis)."""
    odom_max_wheel_rpm: float = number(60.0, "rev/min", gt=0)
    """An encoder step that implies a faster wheel than this (rev/min) is a discontinuity (a reboot
    re-bases Present Position within one turn) and is dropped and counted, not integrated."""


@dataclass(frozen=True)
class MorphologyConfig(_Checked):
    """Appendage joints that fold the wheels into propeller shrouds.

    The thesis gives no joint IDs, angles or speeds: the defaults below are placeholders to be
    set per robot (positions use the servo's 0..360 deg Position Control Mode range).
    """

    transform_timeout_s: float = number(10.0, "s", gt=0)
    """A transform not finished within this fails with TRANSFORM_TIMEOUT."""
    joint_ids: tuple[int, ...] = number((13, 14, 15, 16), "id", ge=0, le=252)
    """Servo IDs of the appendage joints (front-left, front-right, back-left, back-right)."""
    ground_angles_deg: tuple[float, ...] = number((180.0, 180.0, 180.0, 180.0), "deg", ge=0, lt=360)
    """Goal angle of each joint in ground mode, degrees in 0..360 (joint_ids order)."""
    aerial_angles_deg: tuple[float, ...] = number((270.0, 90.0, 270.0, 90.0), "deg", ge=0, lt=360)
    """Goal angle of each joint in aerial mode, degrees in 0..360 (joint_ids order)."""
    profile_velocity_rpm: float = number(10.0, "rev/min", gt=0)
    """Profile Velocity of the joints while folding, rev/min."""
    position_tolerance_deg: float = number(2.0, "deg", gt=0)
    """A joint within this angle of its goal, and not Moving, has arrived."""
    startup_attempts: int = number(3, "count", ge=1)
    """Tries of each start-up transaction before a joint servo counts as missing."""
    poll_period_s: float = number(0.05, "s", gt=0)
    """How often a transform in progress reads the joints' Moving flag and Present Position."""
    wheel_settle_s: float = number(0.5, "s", ge=0)
    """A transform asked while the wheels still turn (just stopped) waits this long for them to come to
    rest before it is refused (TRANSFORM_REFUSED); not in the thesis."""
    joint_model_number: int = number(1120, "id", ge=0, le=65535)
    """Model Number expected on every joint servo (XM540-W270 assumed)."""
    joint_velocity_unit_rpm: float = number(0.229, "rev/min", gt=0)
    """Profile Velocity register unit of the joint servos, rev/min per unit."""
    joint_pulses_per_rev: int = number(4096, "count", ge=1)
    """Goal/Present Position register unit of the joint servos: pulses per revolution."""


@dataclass(frozen=True)
class EstimationConfig(_Checked):
    """Wheel-odometry + LiDAR-inertial fusion for the detectors' velocity estimates."""

    accel_noise_density: float = number(0.01161, "m/s^2/sqrt(Hz)", ge=0)
    """m/s^2/sqrt(Hz) (Allan variance study, Ouster REV3 IMU)."""
    accel_random_walk: float = number(2.15e-4, "m/s^3/sqrt(Hz)", ge=0)
    """m/s^3/sqrt(Hz)."""
    gyro_noise_density: float = number(4.05e-4, "rad/s/sqrt(Hz)", ge=0)
    """rad/s/sqrt(Hz)."""
    gyro_random_walk: float = number(1.26e-5, "rad/s^2/sqrt(Hz)", ge=0)
    """rad/s^2/sqrt(Hz).

    The four IMU figures above configure FAST-LIO (which fuses the IMU); the wheel + LIO
    filter below never sees raw IMU data. The figures below are not given by the thesis:
    they are this project's choices, explained in ``docs/hardware.md`` (State estimation).
    The wheel-speed noise and the plausible wheel-speed limit are ``DriveConfig``'s
    ``odom_wheel_speed_variance_m2_s2`` and ``odom_max_wheel_rpm``.
    """

    lio_position_std_m: float = number(0.02, "m", gt=0)
    """LIO x, y noise, m (1 sigma), used when a pose arrives without covariance."""
    lio_yaw_std_rad: float = number(0.01, "rad", gt=0)
    """LIO yaw noise, rad (1 sigma), used when a pose arrives without covariance."""
    lio_min_position_std_m: float = number(0.005, "m", ge=0)
    """Added in quadrature to a reported LIO x, y covariance, m, so that an over-confident
    (even all-zero) FAST-LIO covariance cannot freeze the filter."""
    lio_min_yaw_std_rad: float = number(0.002, "rad", ge=0)
    """Added in quadrature to a reported LIO yaw variance, rad."""
    lio_gate_chi2: float = number(36.0, "1", gt=0)
    """Innovation gate: a LIO pose whose squared Mahalanobis distance (3 degrees of freedom)
    exceeds this (6 sigma; chi-square tail probability below 1e-6) is rejected and counted.
    Loose on purpose: in the slip tests the onset of slip pushes honest poses up to about 23;
    gating those would leave the filter believing the wheels."""
    lio_reset_after_rejections: int = number(10, "count", ge=1)
    """After this many LIO poses rejected in a row (1 s at 10 Hz) the LIO is taken to have
    relocalised: the pose is re-initialised on the newest one and the reset is counted."""
    lio_stale_timeout_s: float = number(0.5, "s", gt=0)
    """``lio_stale`` is set when no LIO pose was fused for longer than this, s."""
    wheel_stale_timeout_s: float = number(0.2, "s", gt=0)
    """``wheel_stale`` is set when no wheel odometry was fused for longer than this, s
    (10 periods of the 50 Hz drive loop)."""
    speed_process_noise_density: float = number(0.1, "m/s^2/sqrt(Hz)", ge=0)
    """White forward acceleration driving v, m/s^2/sqrt(Hz): Q_vv = density^2 * dt."""
    yaw_rate_process_noise_density: float = number(0.2, "rad/s^2/sqrt(Hz)", ge=0)
    """White yaw acceleration driving w, rad/s^2/sqrt(Hz): Q_ww = density^2 * dt."""
    position_process_noise_density: float = number(0.02, "m/sqrt(s)", ge=0)
    """Unmodelled planar motion (sideways skid), m/sqrt(s): Q_xx = Q_yy = density^2 * dt."""
    yaw_process_noise_density: float = number(0.01, "rad/sqrt(s)", ge=0)
    """Unmodelled yaw motion, rad/sqrt(s): Q_yaw = density^2 * dt."""
    slip_speed_noise_density: float = number(0.03, "m/s/sqrt(s)", ge=0)
    """Random change of the forward wheel slip (wheel speed minus body speed), m/s/sqrt(s),
    while wheels and LIO agree; inflated when they do not (see ``slip_adaptation_*``)."""
    slip_yaw_rate_noise_density: float = number(0.03, "rad/s/sqrt(s)", ge=0)
    """Random change of the yaw-rate slip (wheel minus body yaw rate), rad/s/sqrt(s)."""
    slip_time_constant_s: float = number(30.0, "s", gt=0)
    """Each slip is a first-order Gauss-Markov process with this correlation time, s: in a LIO
    dropout the slip estimate decays and the filter returns to trusting the wheels."""
    slip_adaptation_time_constant_s: float = number(0.3, "s", gt=0)
    """Time constant, s, of the running mean of the whitened LIO innovations, which stays
    near zero while the wheels and the LIO agree with the slip estimate."""
    slip_adaptation_threshold: float = number(7.81, "1", ge=0)
    """When that mean's squared norm, scaled to unit variance, exceeds this (the chi-square
    0.95 quantile for 3 degrees of freedom), slip has started or ended: the slip process
    noise is inflated ..."""
    slip_adaptation_gain: float = number(10.0, "1", ge=0)
    """... by the factor 1 + gain * (statistic - threshold) (dimensionless), so the slip
    estimate follows a sudden change quickly and stays smooth otherwise."""
    replay_window_s: float = number(0.5, "s", ge=0)
    """Measurements up to this much older than the newest one are fused in stamp order by
    rewinding and replaying (FAST-LIO poses arrive after the wheel odometry of the same
    instant); older ones are dropped and counted."""


@dataclass(frozen=True)
class SimConfig(_Checked):
    """The embedded simulator: robot, LiDAR and localisation."""

    lidar_points_per_scan: int = number(20_000, "count", ge=1, le=2_000_000)
    lidar_scan_rate_hz: float = number(10.0, "Hz", gt=0, le=100)
    lidar_range_noise_m: float = number(0.02, "m", ge=0)
    lidar_elevation_min_rad: float = number(math.radians(-7.0), "rad", ge=-math.pi / 2, le=math.pi / 2)
    """Lowest beam elevation in the sensor's own frame (MID-360 datasheet: -7 to 52 deg)."""
    lidar_elevation_max_rad: float = number(math.radians(52.0), "rad", ge=-math.pi / 2, le=math.pi / 2)
    lidar_min_range_m: float = number(0.1, "m", ge=0)
    """Returns closer than this are lost (MID-360 datasheet: 0.1 m blind zone)."""
    lidar_max_range_m: float = number(40.0, "m", gt=0)
    """Returns farther than this are lost (MID-360 datasheet: 40 m at 10 % reflectivity)."""
    seed: int = number(0, "1", ge=0)
    """Seed of every random process of the simulated robot (slip, yaw noise, LIO noise and drift,
    LiDAR range noise): the same seed and commands give the same run."""
    wheel_accel_limit_mps2: float = number(1.0, "m/s^2", gt=0)
    """Largest change of a wheel's ground speed per second that the servos deliver under load
    (not in the thesis; the speed limit is ``DriveConfig.motor_max_rpm``)."""
    slope_stall_rad: float = number(math.radians(25.0), "rad", gt=0, le=math.pi / 2)
    """Uphill pitch beyond which the wheels spin without climbing (not in the thesis)."""
    cloth_slip_fraction: float = number(0.3, "1", ge=0, le=1)
    """Mean fraction of a wheel's travel lost on cloth (the wheels turn, the body moves less)."""
    rubble_slip_fraction: float = number(0.4, "1", ge=0, le=1)
    """Mean fraction of a wheel's travel lost on rubble."""
    slip_fraction_std: float = number(0.15, "1", ge=0)
    """Spread (1 sigma) of a wheel's slip fraction on loose ground, drawn every physics step."""
    cloth_yaw_noise_rad_s: float = number(0.3, "rad/s", ge=0)
    """Yaw-rate disturbance (1 sigma, per physics step) on cloth at ``EnergyConfig.drive_speed_mps``
    of wheel speed; it scales with the wheels' speed, so a robot at rest does not turn."""
    rubble_yaw_noise_rad_s: float = number(0.5, "rad/s", ge=0)
    """Yaw-rate disturbance on rubble, as ``cloth_yaw_noise_rad_s``."""
    transform_duration_s: float = number(3.0, "s", gt=0)
    """Time to fold the appendages between wheels and propeller shrouds (not in the thesis; must stay
    below ``MorphologyConfig.transform_timeout_s``). Costs ``EnergyConfig.transform_energy_j``."""
    lio_rate_hz: float = number(10.0, "Hz", gt=0, le=1000)
    """Rate of the simulated FAST-LIO ``/Odometry`` poses: one per 10 Hz scan, as FAST-LIO publishes
    after each scan's update. (The thesis's "100+ Hz" is its IMU-propagated map->odom transform.)"""
    lio_position_noise_m: float = number(0.01, "m", ge=0)
    """White noise on each LIO x and y (1 sigma)."""
    lio_yaw_noise_rad: float = number(0.005, "rad", ge=0)
    """White noise on each LIO yaw (1 sigma)."""
    lio_drift_m_per_sqrt_m: float = number(0.01, "m/sqrt(m)", ge=0)
    """LIO position drift: a random walk in x and y whose spread grows by this per square root of
    metre driven (1 cm after 1 m, about 3 cm after 10 m)."""
    lio_yaw_drift_rad_per_sqrt_m: float = number(0.002, "rad/sqrt(m)", ge=0)
    """LIO yaw drift: a random walk whose spread grows by this per square root of metre driven."""
    trajectory_period_s: float = number(0.1, "s", ge=0.001)
    """Ground-truth trajectory samples for reports are taken this often."""


@dataclass(frozen=True)
class RosConfig(_Checked):
    """ROS 2 message handling (the thesis gives none of these; they follow ROS conventions)."""

    sensor_queue_depth: int = number(5, "count", ge=1, le=10_000)
    """Depth of best-effort sensor subscriptions (clouds, LIO odometry), as rclpy's sensor-data QoS."""
    fast_lio_queue_depth: int = number(20, "count", ge=1, le=10_000)
    """Depth of the simulated FAST-LIO publishers (``/Odometry``, ``/cloud_registered_body``): reliable,
    volatile, keep last 20, as FAST-LIO's ROS 2 port publishes them (``create_publisher(topic, 20)``)."""
    command_queue_depth: int = number(1, "count", ge=1, le=10_000)
    """Depth of reliable velocity-command topics: only the newest command counts."""
    settle_timeout_s: float = number(120.0, "s", ge=0)
    """After a run ends during a transform or a flight (a new goal preempted it), the executive waits
    at most this long (clock seconds) for the robot to finish, land and fold back to ground mode
    before the next run starts."""
    state_queue_depth: int = number(10, "count", ge=1, le=10_000)
    """Depth of reliable state topics (odometry, path, tree snapshots, timings)."""
    drop_warning_period_s: float = number(5.0, "s", ge=0)
    """At most one warning per drop reason within this period; every drop is still counted."""
    quaternion_norm_tolerance: float = number(1e-3, "1", gt=0, lt=1)
    """A quaternion whose norm differs from 1 by more than this is malformed and dropped."""
    map_frame: str = text("map")
    """REP-105 world frame: the costmap, the path, goals and the LIO pose are in it."""
    odom_frame: str = text("odom")
    """REP-105 odometry frame of the wheel odometry (``/odom``)."""
    base_frame: str = text("base_link")
    """REP-105 body frame of the robot."""
    health_period_s: float = number(1.0, "s", gt=0)
    """How often a node publishes its health and timings (JSON in ``std_msgs/String``)."""
    cmd_vel_age_from_source_stamp: bool = True
    """The drive dates each ``/cmd_vel`` command by its DDS source timestamp (``geometry_msgs/Twist``
    has no header), so a command delivered late (after a stall of the drive process, a
    retransmission) counts as old as it is and cannot extend the 300 ms timeout. Needs the
    machines' clocks synchronised (NTP, chrony) when the command source runs on another machine:
    set False there to date commands on arrival."""
    executive_perception: str = choice("remote", among=("remote", "in_process"))
    """Where the ROS executive's costmap comes from: 'remote' subscribes ``/m4bt/costmap`` from a
    perception node (on the GPU laptop, as in the thesis); 'in_process' runs the perception
    pipeline inside the executive on ``/cloud_registered_body`` and ``/Odometry``."""
    executive_controller: str = choice("builtin", among=("builtin", "nav2"))
    """What follows the path: 'builtin' (m4bt.planning's local controller, publishing ``/cmd_vel``)
    or 'nav2' (Nav2's controller server through its FollowPath action; needs nav2_msgs)."""
    cloud_pose_tolerance_s: float = number(0.05, "s", ge=0)
    """A scan is paired with the LIO pose whose stamp is nearest to its own, if within this (s);
    FAST-LIO stamps both with the scan's time."""
    robot_request_retry_s: float = number(1.0, "s", gt=0)
    """A transform or flight request without feedback is sent again after this (DDS discovery is not
    symmetric: the first copy can be lost); the robot side carries each request out once."""
    robot_discovery_timeout_s: float = number(5.0, "s", gt=0)
    """A request made while no robot node listens on ``/m4bt/robot/command`` (not started, or not
    yet discovered) waits this long (clock seconds) for one; then it fails, and the leaf reports
    TRANSFORM_TIMEOUT or FLIGHT_FAILED. Shorter than ``morphology.transform_timeout_s``."""
    flight_status_period_s: float = number(0.5, "s", gt=0)
    """How often ``m4bt ros flight`` publishes its status (``/m4bt/flight/status``, JSON)."""
    flight_status_timeout_s: float = number(3.0, "s", gt=0)
    """A flight request whose flight node has sent no status for this long fails (FLIGHT_LINK_LOST):
    the node died in flight, and the autopilot's own failsafe lands."""


@dataclass(frozen=True)
class DxlEmulatorConfig(_Checked):
    """The Protocol 2.0 servo emulator (``m4bt dxl-emulator``): a model for tests and bench runs.

    None of these figures comes from the thesis; the servo's units, limits and speed come from
    ``drive`` and ``morphology``.
    """

    velocity_time_constant_s: float = number(0.05, "s", gt=0)
    """First-order time constant of an emulated servo's speed response."""
    delayed_reply_s: float = number(0.015, "s", ge=0)
    """Extra delay of each status packet under the DELAYED_REPLY fault: beyond drive.read_timeout_ms
    and short of one loop period, so the late packets land between two cycles."""
    injected_hardware_error: int = number(0x20, "bits", ge=0, le=255)
    """Hardware Error Status bits set by the HARDWARE_ERROR fault (0x20: overload, a Shutdown cause)."""
    firmware_version: int = number(48, "id", ge=0, le=255)
    """Firmware Version reported by PING and register 6."""
    input_voltage_v: float = number(12.0, "V", ge=0)
    """Present Input Voltage reported by every servo."""
    temperature_c: int = number(30, "degC", ge=0, le=255)
    """Present Temperature reported by every servo."""


@dataclass(frozen=True)
class FlightConfig(_Checked):
    """The flight bridge to a MAVLink autopilot (``m4bt ros flight``; ``docs/hardware.md``, Flight).

    The thesis left flight to future work: none of these figures comes from it. The local-frame
    origin, geofence and battery threshold are placeholders to be set per robot and site.
    """

    connection: str = text("udpin:127.0.0.1:14550")
    """pymavlink connection: ``udpin:HOST:PORT`` (listen), ``udpout:HOST:PORT``, or a serial device path."""
    baud_rate: int = number(921600, "baud", gt=0)
    """Serial baud rate (ignored for UDP)."""
    autopilot_system_id: int = number(1, "id", ge=1, le=255)
    """MAVLink system id of the autopilot; messages from other systems are ignored and counted."""
    own_system_id: int = number(245, "id", ge=1, le=255)
    """MAVLink system id that the bridge sends as (an onboard computer's)."""
    heartbeat_timeout_s: float = number(3.0, "s", gt=0)
    """No autopilot heartbeat within this, before a flight: FLIGHT_NO_HEARTBEAT."""
    link_timeout_s: float = number(2.0, "s", gt=0)
    """No message from the autopilot for this long in flight: FLIGHT_LINK_LOST."""
    command_timeout_s: float = number(2.0, "s", gt=0)
    """A mode change or arming not confirmed (ACK and heartbeat) within this has failed."""
    command_retry_s: float = number(0.5, "s", gt=0)
    """A COMMAND_LONG without COMMAND_ACK is sent again after this (a lost or corrupted packet)."""
    takeoff_timeout_s: float = number(15.0, "s", gt=0)
    """Take-off to the clearance not reached within this: landed, FLIGHT_FAILED."""
    landing_timeout_s: float = number(30.0, "s", gt=0)
    """EXTENDED_SYS_STATE not ON_GROUND within this after the land command: FLIGHT_FAILED."""
    cruise_timeout_margin_s: float = number(20.0, "s", ge=0)
    """The cruise may take distance / ``energy.flight_speed_mps`` plus this before it has failed."""
    setpoint_rate_hz: float = number(10.0, "Hz", gt=0, le=1000)
    """SET_POSITION_TARGET_LOCAL_NED stream rate (PX4 offboard needs more than 2 Hz)."""
    clearance_m: float = number(1.0, "m", gt=0)
    """Take-off and cruise height above the take-off point, m (the bridge's NAV_TAKEOFF). The
    simulator flies it above the highest ground under the straight line, and the mode selector's
    aerial energy counts the climb to it and the descent (``modes.count_climb``)."""
    vertical_speed_mps: float = number(0.5, "m/s", gt=0)
    """Climb and descent speed of the flights, m/s: the simulator's, and the mode selector's model
    of the autopilot's (set it to the autopilot's own, e.g. ArduCopter's WPNAV_SPEED_UP). Climbing
    and descending draw ``energy.flight_power_w``."""
    arrival_tolerance_m: float = number(0.3, "m", gt=0)
    """Horizontal distance to the target under which the cruise has arrived, m."""
    guided_mode: int = number(4, "id", ge=0)
    """Custom mode of position control from the bridge (ArduCopter GUIDED = 4)."""
    land_mode: int = number(9, "id", ge=0)
    """Custom mode that lands in place (ArduCopter LAND = 9)."""
    local_origin_x_m: float = number(0.0, "m")
    """Map-frame x of the autopilot's local NED origin, m (placeholder: set per site)."""
    local_origin_y_m: float = number(0.0, "m")
    """Map-frame y of the autopilot's local NED origin, m (placeholder)."""
    local_north_yaw_rad: float = number(math.pi / 2, "rad")
    """Map-frame (ENU) heading of local north, rad: pi/2 when map x is east and map y is north."""
    geofence_radius_m: float = number(30.0, "m", gt=0)
    """Targets farther than this from the local origin are refused (FLIGHT_GEOFENCE), m (placeholder)."""
    low_battery_percent: float = number(20.0, "%", ge=0, le=100)
    """Below this battery_remaining a flight is refused, or lands at once in the air (FLIGHT_LOW_BATTERY)."""


@dataclass(frozen=True)
class MavlinkEmulatorConfig(_Checked):
    """The MAVLink autopilot emulator (``m4bt mavlink-emulator``): an ArduCopter-like point mass for tests.

    Its speed and power are ``energy.flight_speed_mps`` and ``energy.flight_power_w``; nothing here
    comes from the thesis.
    """

    vertical_speed_mps: float = number(0.5, "m/s", gt=0)
    """Climb and descent speed of the point mass."""
    battery_capacity_j: float = number(360_000.0, "J", gt=0)
    """Usable battery energy (100 Wh), J."""
    battery_voltage_v: float = number(14.8, "V", gt=0)
    """Pack voltage reported in BATTERY_STATUS (4S)."""
    low_battery_remaining_percent: int = number(10, "%", ge=0, le=100)
    """battery_remaining after the LOW_BATTERY fault."""
    gcs_failsafe_s: float = number(5.0, "s", gt=0)
    """In the air, no heartbeat from the bridge for this long: the emulator lands by itself (LAND), as
    ArduCopter's GCS failsafe (FS_GCS_TIMEOUT, 5 s by default)."""
    auto_disarm_s: float = number(2.0, "s", ge=0)
    """Landed in LAND mode for this long: the emulator disarms by itself (ArduCopter's DISARM_DELAY)."""
    physics_rate_hz: float = number(50.0, "Hz", gt=0, le=1000)
    """Point-mass integration and receive rate."""


@dataclass(frozen=True)
class ReportConfig(_Checked):
    """The run folder and live progress line of ``m4bt run`` (docs/missions.md; not in the thesis)."""

    progress_period_s: float = number(0.5, "s", ge=0)
    """The live progress line is redrawn at most this often (wall-clock seconds)."""
    progress_log_period_s: float = number(5.0, "s", ge=0)
    """When stderr is not a terminal (a pipe, a file, CI), a plain progress line is printed at most
    this often instead of the redrawn one (wall-clock seconds)."""
    dpi: int = number(100, "dpi", ge=10, le=600)
    """Resolution of ``report.png`` (dots per inch)."""
    figure_width_in: float = number(18.0, "in", gt=0, le=100)
    """Width of ``report.png`` in inches; its height follows the world's aspect ratio."""
    max_plans_drawn: int = number(60, "count", ge=0)
    """At most this many of the replanned paths are drawn (evenly spaced over the run)."""
    max_labels_drawn: int = number(30, "count", ge=0)
    """At most this many goals, and this many detector and mode-switch events, are labelled on
    ``report.png`` (every one is still marked): a mission of 10,000 goals draws in seconds."""
    zoom_margin_m: float = number(1.0, "m", ge=0)
    """The costmap panel shows what the robot mapped and where it went, plus this margin."""
    stop_check_s: float = number(10.0, "s", ge=0)
    """After the mission ends the simulation runs on until the robot rests (wheels still, no landing
    or transform in progress), at most this long (sim seconds): the report says whether, and how
    fast, the robot stopped."""


@dataclass(frozen=True)
class ObserveConfig(_Checked):
    """The run's logs (``tree.btlog``, ``run.mcap``) and live monitors (docs/observability.md; not in
    the thesis)."""

    mcap_chunk_bytes: int = number(262144, "bytes", ge=1024, le=64 * 1024 * 1024)
    """``run.mcap`` is written in zstd chunks of about this many bytes; a killed run loses at most the
    last chunk (its file is flushed after each tick)."""
    cloud_max_points: int = number(2000, "count", ge=1)
    """The LiDAR cloud in ``run.mcap`` keeps at most this many points of each scan (evenly subsampled)."""
    cloud_period_s: float = number(0.5, "s", ge=0)
    """At most one LiDAR cloud per this many clock seconds."""
    costmap_period_s: float = number(1.0, "s", ge=0)
    """The costmap (and the elevation and traversability layers) at most once per this many clock seconds."""
    trajectory_period_s: float = number(1.0, "s", ge=0)
    """The driven path is published once per this many clock seconds."""
    trajectory_spacing_m: float = number(0.05, "m", ge=0)
    """The driven path keeps a pose when the robot has moved this far (m) since the last kept one."""
    groot2_port: int = number(1667, "port", ge=1, le=65534)
    """Default ZMQ REP port of ``--monitor`` (Groot2's default); its PUB socket is on the next port."""
    groot2_heartbeat_timeout_s: float = number(5.0, "s", gt=0)
    """A Groot2 client silent for this long (wall seconds) is taken as gone (BT.CPP's 5000 ms)."""
    groot2_max_requests_per_s: float = number(200.0, "1/s", gt=0)
    """The monitor answers at most this many requests a second (a flooding client waits, the ticks do not)."""
    groot2_max_request_bytes: int = number(65536, "bytes", ge=1)
    """A request frame larger than this drops its client (ZMQ_MAXMSGSIZE): a request is a few bytes."""
    monitor_host: str = text("127.0.0.1")
    """Address the monitors (Groot2, Foxglove) bind; 0.0.0.0 lets another machine connect."""
    foxglove_port: int = number(8765, "port", ge=1, le=65535)
    """Default WebSocket port of ``--live`` (Foxglove's default)."""


@dataclass(frozen=True)
class M4Config:
    """Every parameter of m4bt, grouped by the service that uses it."""

    executive: ExecutiveConfig = field(default_factory=ExecutiveConfig)
    detectors: DetectorConfig = field(default_factory=DetectorConfig)
    recovery: RecoveryConfig = field(default_factory=RecoveryConfig)
    modes: ModeConfig = field(default_factory=ModeConfig)
    energy: EnergyConfig = field(default_factory=EnergyConfig)
    planner: PlannerConfig = field(default_factory=PlannerConfig)
    controller: ControllerConfig = field(default_factory=ControllerConfig)
    elevation_map: ElevationMapConfig = field(default_factory=ElevationMapConfig)
    traversability: TraversabilityConfig = field(default_factory=TraversabilityConfig)
    costmap: CostmapConfig = field(default_factory=CostmapConfig)
    robot: RobotConfig = field(default_factory=RobotConfig)
    drive: DriveConfig = field(default_factory=DriveConfig)
    morphology: MorphologyConfig = field(default_factory=MorphologyConfig)
    estimation: EstimationConfig = field(default_factory=EstimationConfig)
    sim: SimConfig = field(default_factory=SimConfig)
    ros: RosConfig = field(default_factory=RosConfig)
    dxl_emulator: DxlEmulatorConfig = field(default_factory=DxlEmulatorConfig)
    flight: FlightConfig = field(default_factory=FlightConfig)
    mavlink_emulator: MavlinkEmulatorConfig = field(default_factory=MavlinkEmulatorConfig)
    perception: PerceptionConfig = field(default_factory=PerceptionConfig)
    report: ReportConfig = field(default_factory=ReportConfig)
    observe: ObserveConfig = field(default_factory=ObserveConfig)

    def __post_init__(self) -> None:
        problems = tuple(relation_problems(self))
        if problems:
            raise ConfigError("; ".join(problem.message for problem in problems), problems)


@dataclass(frozen=True)
class ConfigProblem:
    """One bad entry of a configuration: the dotted paths of the fields involved (the first is the
    one to blame) and what is wrong."""

    paths: tuple[str, ...]
    message: str
    unknown_key: bool = False
    """The first path names no parameter (the key, not its value, is wrong)."""


class ConfigError(ValueError):
    """An override names an unknown parameter, or gives a value of the wrong type or out of range, or
    values that cannot work together; :attr:`problems` holds each with its dotted paths."""

    def __init__(self, message: str, problems: tuple[ConfigProblem, ...] = ()) -> None:
        super().__init__(message)
        self.problems = problems or (ConfigProblem((), message),)


def apply_overrides(config: Any, overrides: Mapping[str, Any], path: str = "") -> Any:
    """Return a copy of the dataclass ``config`` with nested ``overrides`` applied.

    Unknown keys, values of the wrong type and values outside a field's declared bounds raise
    :class:`ConfigError` naming the dotted parameter path; so do values that cannot work together
    (:func:`relation_problems`, when the result is a whole :class:`M4Config`). Integers are
    accepted for float fields; lists for tuples. A ``file_path`` field names an existing file.
    """
    if not isinstance(overrides, Mapping):
        raise ConfigError(f"{path or 'config'}: expected a mapping, found {type(overrides).__name__}")
    fields = {f.name: f for f in dataclasses.fields(config)}
    hints = typing.get_type_hints(type(config))
    changes: dict[str, Any] = {}
    for key, value in overrides.items():
        dotted = f"{path}.{key}" if path else str(key)
        if key not in fields:
            message = f"unknown parameter '{dotted}' (known: {', '.join(sorted(fields))})"
            raise ConfigError(message, (ConfigProblem((dotted,), message, unknown_key=True),))
        current = getattr(config, key)
        if dataclasses.is_dataclass(current):
            changes[key] = apply_overrides(current, value, dotted)
        else:
            changes[key] = _checked_value(fields[key], hints[key], value, dotted)
    return dataclasses.replace(config, **changes)


def override_problems(overrides: Mapping[str, Any]) -> tuple[M4Config, list[ConfigProblem]]:
    """The configuration that a mission's ``config:`` mapping gives, and every problem of it: each
    bad entry on its own (unknown, wrong type, out of bounds), else the relations that fail."""
    problems: list[ConfigProblem] = []

    def walk(section: Any, entries: Mapping[str, Any], prefix: str) -> None:
        fields = {f.name: f for f in dataclasses.fields(section)}
        hints = typing.get_type_hints(type(section))
        for key, value in entries.items():
            dotted = f"{prefix}.{key}" if prefix else str(key)
            current = getattr(section, key) if key in fields else None
            try:
                if key not in fields:
                    apply_overrides(section, {key: value}, prefix)
                elif dataclasses.is_dataclass(current):
                    if not isinstance(value, Mapping):
                        raise ConfigError(f"{dotted}: expected a mapping, found {type(value).__name__}")
                    walk(current, value, dotted)
                else:
                    _checked_value(fields[key], hints[key], value, dotted)
            except ConfigError as error:
                problems.extend(p if p.paths else ConfigProblem((dotted,), p.message) for p in error.problems)

    walk(M4Config(), overrides, "")
    if problems:
        return M4Config(), problems
    try:
        return apply_overrides(M4Config(), overrides), []
    except ConfigError as error:
        return M4Config(), list(error.problems)


def _checked_value(item: dataclasses.Field[Any], hint: Any, value: Any, dotted: str) -> Any:
    """``value`` converted to the field's type, within its declared bounds (else :class:`ConfigError`)."""
    value = _coerce(hint, value, dotted)
    bounds: Bounds | None = item.metadata.get(BOUNDS)
    if bounds is None:
        return value
    if not bounds.holds(value):
        raise ConfigError(f"'{dotted}': expected {bounds.describe()}, found {value!r}")
    if bounds.unit == "file" and value and not Path(value).is_file():
        raise ConfigError(f"'{dotted}': no such file: {value}")
    return value


def relation_problems(config: M4Config) -> Iterator[ConfigProblem]:
    """The values of ``config`` that are each valid but do not work together: ones the code divides
    by, loops over or allocates from. Checked whenever an :class:`M4Config` is made."""

    def problem(*paths: str, message: str) -> ConfigProblem:
        return ConfigProblem(paths, f"'{paths[0]}': {message}")

    controller, planner, elevation, costmap = (
        config.controller,
        config.planner,
        config.elevation_map,
        config.costmap,
    )
    if controller.min_speed_mps > controller.max_speed_mps:
        yield problem(
            "controller.min_speed_mps",
            "controller.max_speed_mps",
            message=f"{controller.min_speed_mps:g} m/s is above controller.max_speed_mps "
            f"({controller.max_speed_mps:g})",
        )
    steps = round(controller.sim_time_s / controller.trajectory_step_s)
    if steps > MAX_TRAJECTORY_STEPS:
        yield problem(
            "controller.trajectory_step_s",
            "controller.sim_time_s",
            message=f"{steps} steps per trajectory (sim_time_s / trajectory_step_s); "
            f"at most {MAX_TRAJECTORY_STEPS}",
        )
    for name in ("unknown_cost", "inflation_cost"):
        if getattr(planner, name) >= planner.lethal_cost:
            yield problem(
                f"planner.{name}",
                "planner.lethal_cost",
                message=f"{getattr(planner, name)} must be below planner.lethal_cost ({planner.lethal_cost})",
            )
    if elevation.resolution_m > elevation.length_m:
        yield problem(
            "elevation_map.resolution_m",
            "elevation_map.length_m",
            message=f"{elevation.resolution_m:g} m cells do not fit in a {elevation.length_m:g} m map",
        )
    elevation_cells = elevation.length_m / elevation.resolution_m
    if elevation_cells > MAX_ELEVATION_MAP_CELLS_PER_SIDE:
        yield problem(
            "elevation_map.length_m",
            "elevation_map.resolution_m",
            message=f"{elevation_cells:.3g} cells per side (length_m / resolution_m); "
            f"at most {MAX_ELEVATION_MAP_CELLS_PER_SIDE}",
        )
    if elevation.min_height_m >= elevation.max_height_m:
        yield problem(
            "elevation_map.min_height_m",
            "elevation_map.max_height_m",
            message=f"{elevation.min_height_m:g} m must be below elevation_map.max_height_m "
            f"({elevation.max_height_m:g})",
        )
    costmap_cells = costmap.size_m / costmap.resolution_m
    if costmap_cells > MAX_COSTMAP_CELLS_PER_SIDE:
        yield problem(
            "costmap.size_m",
            "costmap.resolution_m",
            message=f"{costmap_cells:.3g} cells per side (size_m / resolution_m); "
            f"at most {MAX_COSTMAP_CELLS_PER_SIDE}",
        )
    detail_cells = costmap.size_m / elevation.resolution_m
    if detail_cells > MAX_COSTMAP_DETAIL_CELLS_PER_SIDE:
        yield problem(
            "costmap.size_m",
            "elevation_map.resolution_m",
            message=f"{detail_cells:.3g} cells per side of the costmap's detail "
            f"(costmap.size_m / elevation_map.resolution_m); at most {MAX_COSTMAP_DETAIL_CELLS_PER_SIDE}",
        )
    if costmap.critical_threshold >= costmap.traversable_threshold:
        yield problem(
            "costmap.critical_threshold",
            "costmap.traversable_threshold",
            message=f"{costmap.critical_threshold:g} must be below costmap.traversable_threshold "
            f"({costmap.traversable_threshold:g})",
        )
    trusted_m = min(costmap.crop_m, elevation.length_m) - 2.0 * costmap.edge_buffer_m
    if round(trusted_m / elevation.resolution_m) <= 0:
        yield problem(
            "costmap.edge_buffer_m",
            "costmap.crop_m",
            "elevation_map.length_m",
            message=f"two edge buffers of {costmap.edge_buffer_m:g} m leave nothing of the "
            f"{min(costmap.crop_m, elevation.length_m):g} m crop",
        )
    yield from _network_problems(config.traversability)
    yield from _hardware_problems(config)
    sim = config.sim
    if sim.lidar_elevation_min_rad >= sim.lidar_elevation_max_rad:
        yield problem(
            "sim.lidar_elevation_min_rad",
            "sim.lidar_elevation_max_rad",
            message="must be below sim.lidar_elevation_max_rad",
        )
    if sim.lidar_min_range_m >= sim.lidar_max_range_m:
        yield problem(
            "sim.lidar_min_range_m", "sim.lidar_max_range_m", message="must be below sim.lidar_max_range_m"
        )
    width_px = config.report.dpi * config.report.figure_width_in
    if width_px > MAX_REPORT_WIDTH_PX:
        yield problem(
            "report.figure_width_in",
            "report.dpi",
            message=f"report.png would be {width_px:.0f} px wide (dpi x figure_width_in); "
            f"at most {MAX_REPORT_WIDTH_PX}",
        )


def _network_problems(traversability: TraversabilityConfig) -> Iterator[ConfigProblem]:
    """The traversability network's shape and its training's ranges."""
    side = traversability.patch_cells
    for _ in traversability.conv_channels:
        side = (side - 2) // traversability.pool_cells
    if side < 1:
        yield ConfigProblem(
            ("traversability.patch_cells", "traversability.pool_cells"),
            f"'traversability.patch_cells': {traversability.patch_cells} cells vanish in the network's "
            f"{len(traversability.conv_channels)} 3 x 3 convolutions and "
            f"{traversability.pool_cells}-cell poolings",
        )
    if traversability.precision == "bfloat16" and traversability.runtime == "onnxruntime":
        yield ConfigProblem(
            ("traversability.precision", "traversability.runtime"),
            "'traversability.precision': 'bfloat16' runs in torch; traversability.runtime "
            "'onnxruntime' runs float32 only (use 'auto' or 'torch')",
        )
    training = traversability.training
    for name in ("scans_per_map", "robot_travel_m"):
        low, high = getattr(training, name)
        if low > high:
            yield ConfigProblem(
                (f"traversability.training.{name}",),
                f"'traversability.training.{name}': [{low}, {high}] is not [low, high]",
            )
    cells = training.terrain_size_m / training.terrain_resolution_m
    if cells > MAX_TRAINING_TERRAIN_CELLS_PER_SIDE:
        yield ConfigProblem(
            ("traversability.training.terrain_size_m", "traversability.training.terrain_resolution_m"),
            f"'traversability.training.terrain_size_m': {cells:.3g} cells per side "
            f"(terrain_size_m / terrain_resolution_m); at most {MAX_TRAINING_TERRAIN_CELLS_PER_SIDE}",
        )


def _hardware_problems(config: M4Config) -> Iterator[ConfigProblem]:
    """The servo IDs, the bus watchdog against the drive loop, and one angle per appendage joint."""
    drive, morphology = config.drive, config.morphology
    if len(set(drive.motor_ids)) != len(drive.motor_ids):
        yield ConfigProblem(
            ("drive.motor_ids",), f"'drive.motor_ids': {drive.motor_ids} are not four distinct IDs"
        )
    if not morphology.joint_ids or len(set(morphology.joint_ids)) != len(morphology.joint_ids):
        yield ConfigProblem(
            ("morphology.joint_ids",), f"'morphology.joint_ids': {morphology.joint_ids} are not distinct IDs"
        )
    for name in ("ground_angles_deg", "aerial_angles_deg"):
        angles = getattr(morphology, name)
        if len(angles) != len(morphology.joint_ids):
            yield ConfigProblem(
                (f"morphology.{name}", "morphology.joint_ids"),
                f"'morphology.{name}': {len(angles)} angles for {len(morphology.joint_ids)} joints "
                "(one each)",
            )
    if drive.bus_watchdog_ms % 20:
        yield ConfigProblem(
            ("drive.bus_watchdog_ms",),
            f"'drive.bus_watchdog_ms': {drive.bus_watchdog_ms} is not a multiple of 20",
        )
    period_ms = 1000.0 / drive.loop_rate_hz
    if drive.bus_watchdog_ms <= period_ms:
        yield ConfigProblem(
            ("drive.bus_watchdog_ms", "drive.loop_rate_hz"),
            f"'drive.bus_watchdog_ms': {drive.bus_watchdog_ms} ms must exceed one loop period "
            f"({period_ms:.1f} ms), or the servos stop between cycles",
        )


def _coerce(hint: Any, value: Any, dotted: str) -> Any:
    """Check ``value`` against the field type ``hint`` and convert lists and ints."""
    origin = typing.get_origin(hint)
    if hint is float and isinstance(value, int | float) and not isinstance(value, bool):
        return float(value)
    if hint in (int, str, bool) and type(value) is hint:
        return value
    if origin is tuple and isinstance(value, list | tuple):
        item_types = typing.get_args(hint)
        if len(item_types) == 2 and item_types[1] is Ellipsis:
            item_types = (item_types[0],) * len(value)
        if len(item_types) != len(value):
            raise ConfigError(f"'{dotted}': expected {len(item_types)} values, found {len(value)}")
        return tuple(
            _coerce(t, v, f"{dotted}[{i}]") for i, (t, v) in enumerate(zip(item_types, value, strict=True))
        )
    if origin in (typing.Union, types.UnionType) and value is None and type(None) in typing.get_args(hint):
        return None
    expected = getattr(hint, "__name__", str(hint))
    raise ConfigError(f"'{dotted}': expected {expected}, found {type(value).__name__} {value!r}")
