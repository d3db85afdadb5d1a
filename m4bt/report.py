"""The run folder of ``m4bt run``: ``summary.json``, ``events.jsonl`` and ``report.png``.

A backend that can describe its run (the simulator) returns a :class:`RunRecord`: the
world, the maps the robot built, the plans it made, a timeline of its truth and energy,
and the timings of its services. :func:`build_summary` folds the record, the mission
result and the event log into the figures of ``summary.json``; :func:`render_report`
draws ``report.png``: the world, the mapped elevation, the traversability and the
costmap with the planned paths, the driven trajectory and markers where detectors fired
and modes switched, and two timelines (distance to the goal and speed; energy by mode).

:class:`ProgressLine` is the live line ``m4bt run`` keeps on the terminal while a mission runs.
"""

from __future__ import annotations

import json
import math
import shutil
import statistics
import textwrap
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any, Protocol, TypeVar, runtime_checkable

import numpy as np
import numpy.typing as npt

from m4bt.clock import Clock, WallClock
from m4bt.config import M4Config, ReportConfig
from m4bt.types import Mode, Pose2D, ReasonCode

if TYPE_CHECKING:
    from matplotlib.artist import Artist
    from matplotlib.axes import Axes
    from py_trees.behaviour import Behaviour

    from m4bt.executive.backends import Backend
    from m4bt.executive.events import Event
    from m4bt.executive.runner import MissionResult

Point2D = tuple[float, float]
FloatArray = npt.NDArray[np.float64]

SUMMARY_FILE = "summary.json"
EVENTS_FILE = "events.jsonl"
REPORT_FILE = "report.png"

SWITCH_REASON_KEY = "/switch_reason"
MODE_KEY = "/mode"
GOAL_KEY = "/goal"
GOALS_KEY = "/goals"
"""The goals not yet started (what the executive writes: ``m4bt.executive.GOALS_KEY``)."""


# --------------------------------------------------------------------------- the record


@dataclass(frozen=True)
class GridLayer:
    """A raster aligned with the map frame: ``values`` (rows, cols), row = y from the lower-left corner.

    Cell (r, c) covers x in [origin_x_m + c * resolution_m, ... + resolution_m), likewise y;
    NaN marks unknown cells.
    """

    values: npt.NDArray[np.floating[Any]]
    resolution_m: float
    origin_x_m: float
    origin_y_m: float

    @property
    def extent_m(self) -> tuple[float, float, float, float]:
        """(x_min, x_max, y_min, y_max) in metres, as matplotlib's ``imshow(extent=...)`` takes it."""
        rows, cols = self.values.shape
        return (
            self.origin_x_m,
            self.origin_x_m + cols * self.resolution_m,
            self.origin_y_m,
            self.origin_y_m + rows * self.resolution_m,
        )


@dataclass(frozen=True)
class PlanRecord:
    """One ground-planner result as the backend returned it to the tree."""

    stamp_s: float
    start_xy: Point2D
    goal_xy: Point2D
    reason: ReasonCode
    waypoints: FloatArray
    """(K, 2) map-frame x, y in metres (empty when no path)."""
    length_m: float
    energy_j: float
    terrain_cost: float
    max_cost: int
    planning_ms: float

    @property
    def found(self) -> bool:
        return self.reason is ReasonCode.NONE


class TimelinePhase:
    """Codes of :attr:`Timeline.phase`: what the robot was doing at a sample."""

    GROUND = 0
    TRANSFORMING = 1
    FLYING = 2
    NAMES = ("ground", "transforming", "flying")


@dataclass(frozen=True)
class Timeline:
    """Samples of the robot's ground truth, taken once per executive tick.

    Every field is an array of one value per sample. ``phase`` holds :class:`TimelinePhase`
    codes; ``energy_j`` is (N, 3): the energy used so far by ground driving, transforms and
    flight, in joules.
    """

    t_s: FloatArray
    x_m: FloatArray
    y_m: FloatArray
    yaw_rad: FloatArray
    speed_mps: FloatArray
    """Ground-truth body speed (m/s) over the previous sample interval."""
    phase: npt.NDArray[np.int8]
    energy_j: FloatArray

    def __len__(self) -> int:
        return int(self.t_s.shape[0])

    def position_at(self, t_s: float) -> Point2D:
        """The robot's ground-truth (x, y) at clock time ``t_s`` (linear between samples)."""
        if len(self) == 0:
            return (math.nan, math.nan)
        return (float(np.interp(t_s, self.t_s, self.x_m)), float(np.interp(t_s, self.t_s, self.y_m)))


ENERGY_MODES = ("ground", "transform", "aerial")
"""The columns of :attr:`Timeline.energy_j` and the keys of the energy figures."""


@dataclass(frozen=True)
class RunRecord:
    """What a backend observed during one run: the material of ``summary.json`` and ``report.png``."""

    world_name: str
    start: Pose2D
    goals: tuple[Point2D, ...]
    world_height: GridLayer
    """The world's true ground heights (m)."""
    obstacle_height_m: float
    """Ground higher than this is outlined as an obstacle in the report (the ground clearance)."""
    loose_ground: GridLayer
    """1 where the world's ground is cloth or rubble (wheels slip), else 0."""
    elevation: GridLayer
    """What the robot mapped: the elevation map's trusted crops stitched over the world (m, NaN unseen)."""
    traversability: GridLayer
    """The traversability estimates (0..1) of those crops, NaN where never estimated."""
    costmap: GridLayer
    """The costmap at the end of the run (0..100, NaN unknown), cut to the world."""
    plans: tuple[PlanRecord, ...]
    timeline: Timeline
    energy_by_mode_j: dict[str, float]
    distance_by_mode_m: dict[str, float]
    """Ground truth: 'ground' driven, 'aerial' flown."""
    terrain_cost: float
    """Terrain cost of the driven ground path on the reference costmap (see docs/missions.md)."""
    terrain_cost_network_t: float
    """The same on the reference costmap from the network's own T, without the pipeline's prior
    correction (``perception.prior_correction``); equal to ``terrain_cost`` when none applies."""
    lethal_contacts: int
    contact_points: tuple[tuple[float, float, float], ...]
    """(sim time s, x m, y m) where each lethal contact began (ground truth)."""
    perception_ms: dict[str, list[float]]
    """Per-update stage timings (ms) of the perception service: fusion_ms, traversability_ms, ..."""
    control_ms: list[float]
    stage_stamps_s: dict[str, list[float]]
    """Clock times at which each stage ran: scan_fusion (scan stamps), traversability, planning, control."""
    counts: dict[str, int]
    """Scans produced, fused and skipped, traversability refreshes, plans, control steps, ..."""
    fidelity: dict[str, Any]
    """The configured rates and sizes the run used (points per scan, Hz of each stage)."""
    robot_stopped: bool
    """The wheels came to rest after the mission ended (the robot was stopped)."""
    stop_time_s: float
    """How long the wheels took to come to rest after the end (s)."""
    wall_s: float
    """Wall-clock seconds of the run (loop only, not the set-up)."""
    geofence_polygon_m: tuple[Point2D, ...] = ()
    """The mission's polygonal fence (``planner.geofence_polygon_m``; empty: none), drawn dashed."""
    keepout_zones_m: tuple[tuple[Point2D, ...], ...] = ()
    """The mission's keep-out zones (``planner.keepout_zones_m``), drawn hatched."""


@runtime_checkable
class RecordingBackend(Protocol):
    """A backend that can describe its run for the report (the simulator does)."""

    def run_record(self) -> RunRecord:
        """Everything observed since the start, taken after the mission ended."""
        ...

    def energy_used_j(self) -> float:
        """Energy used so far (J), for the progress line."""
        ...


# --------------------------------------------------------------------------- summary


def stats_ms(samples: Sequence[float]) -> dict[str, float]:
    """count, mean, p50, p95 and max of timing samples in milliseconds (zeros when empty)."""
    if not samples:
        return {"count": 0, "mean": 0.0, "p50": 0.0, "p95": 0.0, "max": 0.0}
    ordered = sorted(samples)
    p95 = ordered[min(len(ordered) - 1, math.ceil(0.95 * len(ordered)) - 1)]
    return {
        "count": len(ordered),
        "mean": round(statistics.fmean(ordered), 3),
        "p50": round(statistics.median(ordered), 3),
        "p95": round(p95, 3),
        "max": round(ordered[-1], 3),
    }


@dataclass(frozen=True)
class MarkedEvent:
    """A point of the run worth a marker: a detector firing (kind 'switch') or a new mode ('mode')."""

    t_s: float
    kind: str
    label: str
    """The reason code (kind 'switch') or the new mode (kind 'mode')."""
    reason: str = ""
    """For kind 'mode': the switch reason in force when the transform finished."""


def marked_events(events: Iterable[Event]) -> list[MarkedEvent]:
    """Detector firings (``/switch_reason`` set) and mode changes (``/mode`` written) in time order."""
    marks: list[MarkedEvent] = []
    reason = ReasonCode.NONE.value
    mode = Mode.GROUND.value
    for event in events:
        if event.kind != "blackboard":
            continue
        if event.key == SWITCH_REASON_KEY and isinstance(event.value, str):
            reason = event.value
            if reason != ReasonCode.NONE.value:
                marks.append(MarkedEvent(event.time_s, "switch", reason))
        elif event.key == MODE_KEY and isinstance(event.value, str) and event.value != mode:
            mode = event.value
            marks.append(MarkedEvent(event.time_s, "mode", mode, reason))
    return marks


def reason_trail(events: Iterable[Event]) -> list[str]:
    """The story of a run in words: every switch reason, every new mode, and how it ended.

    For instance ``["NO_PATH", "aerial", "ground", "SUCCEEDED"]``.
    """
    trail: list[str] = []
    events = list(events)
    for mark in marked_events(events):
        trail.append(mark.label)
    for event in events:
        if event.kind == "mission_end":
            trail.append(str(event.detail.get("reason", "")))
    return trail


def goal_changes(events: Iterable[Event]) -> list[tuple[float, Point2D]]:
    """(clock time, goal) each time the current goal changed."""
    changes: list[tuple[float, Point2D]] = []
    for event in events:
        if event.kind == "blackboard" and event.key == GOAL_KEY and isinstance(event.value, list):
            changes.append((event.time_s, (float(event.value[0]), float(event.value[1]))))
    return changes


def goal_distance(timeline: Timeline, goals: Sequence[tuple[float, Point2D]]) -> FloatArray:
    """Distance (m) from the robot to its current goal at each timeline sample (NaN before the first goal)."""
    distance = np.full(len(timeline), math.nan)
    for index, (since_s, (gx, gy)) in enumerate(goals):
        until_s = goals[index + 1][0] if index + 1 < len(goals) else math.inf
        mask = (timeline.t_s >= since_s) & (timeline.t_s < until_s)
        distance[mask] = np.hypot(timeline.x_m[mask] - gx, timeline.y_m[mask] - gy)
    return distance


def active_rate_hz(stamps_s: Sequence[float]) -> float:
    """1 / the median interval between consecutive stamps: a stage's rate while it runs (0 if < 2).

    Perception pauses in flight and the controller runs only while a path is followed, so a
    count over the whole mission would understate their rates.
    """
    if len(stamps_s) < 2:
        return 0.0
    interval_s = statistics.median(np.diff(np.asarray(stamps_s, dtype=np.float64)).tolist())
    return round(1.0 / interval_s, 3) if interval_s > 0 else 0.0


def outcome_text(outcome: str, reason: str) -> str:
    """``SUCCEEDED``, or ``FAILED (NO_PATH)``: the reason only when it says more than the outcome."""
    return outcome if reason in (outcome, "NONE", "") else f"{outcome} ({reason})"


def controller_aborts(events: Iterable[Event]) -> list[dict[str, Any]]:
    """Each time the local controller gave up (FollowPath's ``controller_aborted`` events): when,
    where, its reason code and why in words."""
    aborts = []
    for event in events:
        if event.kind != "controller_aborted":
            continue
        xy = event.detail.get("xy")
        entry: dict[str, Any] = {
            "t_s": round(event.time_s, 2),
            "reason": str(event.detail.get("reason", "")),
            "detail": str(event.detail.get("detail", "")),
        }
        if isinstance(xy, list | tuple) and len(xy) == 2:
            entry["xy"] = [round(float(xy[0]), 2), round(float(xy[1]), 2)]
        aborts.append(entry)
    return aborts


def goals_reached(result: MissionResult, events: Sequence[Event]) -> int:
    """How many goals the robot reached: every goal before the one it was on, and that one when
    the mission succeeded (the tree moves to the next goal only once a goal is reached)."""
    started = len(goal_changes(events))
    return max(0, started - 1) + (1 if result.outcome.value == "SUCCEEDED" and started else 0)


def summary_line(summary: dict[str, Any], folder: Path) -> str:
    """One line for a person: ``SUCCEEDED in 83.6 s, 3/3 goals, 16.6 m, 6,048 J; report: .../report.png``."""
    parts = [f"{outcome_text(summary['outcome'], summary['reason'])} in {summary['time_s']:.1f} s"]
    if "goals" in summary:
        parts.append(f"{summary['goals_reached']}/{len(summary['goals'])} goals")
        parts.append(f"{summary['distance_m']['total']:.1f} m")
        parts.append(f"{summary['energy_j']['total']:,.0f} J")
    files = summary.get("files", {})
    where = f"report: {folder / files['report']}" if "report" in files else f"run folder: {folder}"
    return ", ".join(parts) + f"; {where}"


def build_summary(
    mission_file: Path,
    result: MissionResult,
    events: Sequence[Event],
    record: RunRecord | None,
) -> dict[str, Any]:
    """The figures of ``summary.json`` (see docs/missions.md for each field)."""
    marks = marked_events(events)
    switches: list[dict[str, Any]] = [
        {"t_s": round(m.t_s, 2), "to": m.label, "reason": m.reason} for m in marks if m.kind == "mode"
    ]
    summary: dict[str, Any] = {
        "mission": str(mission_file),
        "outcome": result.outcome.value,
        "reason": result.reason.value,
        "reason_trail": reason_trail(events),
        "time_s": round(result.duration_s, 3),
        "ticks": result.ticks,
        "mode_switches": len(switches),
        "mode_switch_list": switches,
        "detectors_fired": [{"t_s": round(m.t_s, 2), "reason": m.label} for m in marks if m.kind == "switch"],
        "controller_aborts": controller_aborts(events),
    }
    if record is None:
        return summary
    duration_s = result.duration_s
    for switch in switches:
        x, y = record.timeline.position_at(switch["t_s"])
        switch["xy"] = [round(x, 2), round(y, 2)]
    plans = record.plans
    found = [plan for plan in plans if plan.found]
    energy = {mode: round(record.energy_by_mode_j.get(mode, 0.0), 1) for mode in ENERGY_MODES}
    distance = {mode: round(value, 3) for mode, value in record.distance_by_mode_m.items()}
    summary |= {
        "world": record.world_name,
        "goals": [list(goal) for goal in record.goals],
        "goals_started": len(goal_changes(events)),
        "goals_reached": goals_reached(result, events),
        "wall_s": round(record.wall_s, 3),
        "realtime_factor": round(duration_s / record.wall_s, 3) if record.wall_s > 0 else 0.0,
        "distance_m": distance | {"total": round(sum(record.distance_by_mode_m.values()), 3)},
        "energy_j": energy | {"total": round(sum(energy.values()), 1)},
        "terrain_cost": round(record.terrain_cost, 3),
        "terrain_cost_network_t": round(record.terrain_cost_network_t, 3),
        "lethal_contacts": record.lethal_contacts,
        "lethal_contact_list": [
            {"t_s": round(t_s, 2), "xy": [round(x, 2), round(y, 2)]} for t_s, x, y in record.contact_points
        ],
        "robot_stopped": record.robot_stopped,
        "stop_time_s": round(record.stop_time_s, 3),
        "planning": {
            "plans": len(plans),
            "found": len(found),
            "not_found": {
                reason: sum(1 for plan in plans if plan.reason.value == reason)
                for reason in sorted({plan.reason.value for plan in plans if not plan.found})
            },
            "rate_hz": active_rate_hz(record.stage_stamps_s.get("planning", [])),
            "time_ms": stats_ms([plan.planning_ms for plan in plans]),
        },
        "perception": {
            "rate_hz": active_rate_hz(record.stage_stamps_s.get("scan_fusion", [])),
            "traversability_rate_hz": active_rate_hz(record.stage_stamps_s.get("traversability", [])),
        }
        | {stage: stats_ms(samples) for stage, samples in record.perception_ms.items()},
        "control": {
            "rate_hz": active_rate_hz(record.stage_stamps_s.get("control", [])),
            "time_ms": stats_ms(record.control_ms),
        },
        "counts": dict(record.counts),
        "fidelity": dict(record.fidelity),
    }
    return summary


# --------------------------------------------------------------------------- report.png

_UNKNOWN_COLOUR = "#d5dde8"
"""Cells never seen or estimated, in every map panel."""
_PHASE_COLOURS = ("none", "#bbbbbb", "#9ecae1")
_ENERGY_COLOURS = ("#238b45", "#525252", "#08519c")
"""Energy areas (ground, transform, aerial): darker than the timeline bands, so they stand out."""
"""Timeline bands: nothing for ground, grey while transforming, light blue while flying."""


def render_report(
    path: Path,
    title: str,
    summary: dict[str, Any],
    events: Sequence[Event],
    record: RunRecord,
    config: ReportConfig,
) -> None:
    """Draw ``report.png``: four maps, the costmap with the run on it, and two timelines."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib import pyplot as plt
    from matplotlib.colors import ListedColormap
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    marks = marked_events(events)
    goals = goal_changes(events)
    world_x0, world_x1, world_y0, world_y1 = record.world_height.extent_m
    aspect = (world_y1 - world_y0) / max(world_x1 - world_x0, 1e-9)
    map_w = config.figure_width_in / 3.0
    map_h = max(2.5, map_w * aspect)
    big_h = 2.0 * map_h
    timeline_h = 2.2
    fig = plt.figure(
        figsize=(config.figure_width_in, map_h + big_h + 2 * timeline_h + 1.6), layout="constrained"
    )
    grid = fig.add_gridspec(4, 3, height_ratios=[map_h, big_h, timeline_h, timeline_h])
    ax_world = fig.add_subplot(grid[0, 0])
    ax_elev = fig.add_subplot(grid[0, 1], sharex=ax_world, sharey=ax_world)
    ax_trav = fig.add_subplot(grid[0, 2], sharex=ax_world, sharey=ax_world)
    ax_cost = fig.add_subplot(grid[1, 0:2])
    ax_text = fig.add_subplot(grid[1, 2])
    ax_dist = fig.add_subplot(grid[2, :])
    ax_energy = fig.add_subplot(grid[3, :], sharex=ax_dist)
    fig.suptitle(title, fontsize=15, fontweight="bold")

    def show(ax: Axes, layer: GridLayer, cmap: Any, vmin: float, vmax: float, label: str) -> None:
        shown = ax.imshow(
            layer.values, origin="lower", extent=layer.extent_m, cmap=cmap, vmin=vmin, vmax=vmax,
            interpolation="nearest",
        )  # fmt: skip
        fig.colorbar(shown, ax=ax, shrink=0.85, label=label)

    height = record.world_height.values
    low, high = float(np.nanmin(height)), float(np.nanmax(height))
    terrain_cmap = matplotlib.colormaps["Greys"].with_extremes(bad=_UNKNOWN_COLOUR)
    show(ax_world, record.world_height, terrain_cmap, low, max(high, low + 0.05), "true height (m)")
    loose = np.where(record.loose_ground.values > 0.5, 1.0, np.nan)
    ax_world.imshow(
        loose, origin="lower", extent=record.loose_ground.extent_m,
        cmap=ListedColormap(["#7b3294"]), alpha=0.55, interpolation="nearest",
    )  # fmt: skip
    ax_world.set_title("World (truth): heights; purple: cloth and rubble")
    mapped = record.elevation.values[np.isfinite(record.elevation.values)]
    # The mapped heights' own range (2nd to 98th percentile): the truth's full range washes them out.
    mapped_low, mapped_high = (
        (float(np.percentile(mapped, 2)), float(np.percentile(mapped, 98))) if mapped.size else (low, high)
    )
    show(
        ax_elev, record.elevation, terrain_cmap, mapped_low, max(mapped_high, mapped_low + 0.02),
        "mapped height (m)",
    )  # fmt: skip
    ax_elev.set_title("Elevation mapped by the robot")
    trav_cmap = matplotlib.colormaps["RdYlGn"].with_extremes(bad=_UNKNOWN_COLOUR)
    show(ax_trav, record.traversability, trav_cmap, 0.0, 1.0, "traversability T")
    ax_trav.set_title("Traversability (CNN); outlines: true obstacles")

    cost_cmap = matplotlib.colormaps["YlOrRd"].with_extremes(bad=_UNKNOWN_COLOUR, over="black")
    show(ax_cost, record.costmap, cost_cmap, 0.0, 99.5, "cost (0..100; black: lethal; blue-grey: unknown)")
    outline = record.world_height
    xs = outline.origin_x_m + (np.arange(outline.values.shape[1]) + 0.5) * outline.resolution_m
    ys = outline.origin_y_m + (np.arange(outline.values.shape[0]) + 0.5) * outline.resolution_m
    for ax in (ax_trav, ax_cost):
        ax.contour(
            xs, ys, outline.values, levels=[record.obstacle_height_m], colors="#525252", linewidths=0.7
        )
    ax_cost.set_title("Costmap, planned paths and the driven trajectory")

    for ax in (ax_world, ax_elev, ax_trav, ax_cost):
        ax.set_xlim(world_x0, world_x1)
        ax.set_ylim(world_y0, world_y1)
        ax.set_aspect("equal")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
    x_low, x_high, y_low, y_high = region_of_interest(record, config.zoom_margin_m)
    ax_cost.set_xlim(x_low, x_high)
    ax_cost.set_ylim(y_low, y_high)
    if (x_low, x_high, y_low, y_high) != (world_x0, world_x1, world_y0, world_y1):
        from matplotlib.patches import Rectangle

        ax_world.add_patch(
            Rectangle(
                (x_low, y_low), x_high - x_low, y_high - y_low, fill=False, ls="--", lw=1.2, ec="#08519c"
            )
        )
        ax_cost.set_title("Costmap, planned paths and the driven trajectory (the dashed box of the world)")

    found = [plan for plan in record.plans if plan.found and len(plan.waypoints) > 1]
    for plan in evenly_spaced(found, config.max_plans_drawn):
        ax_cost.plot(plan.waypoints[:, 0], plan.waypoints[:, 1], color="#3182bd", alpha=0.25, lw=0.8)
    first_paths: dict[Point2D, PlanRecord] = {}
    for plan in found:
        first_paths.setdefault(plan.goal_xy, plan)
    for plan in first_paths.values():
        ax_cost.plot(plan.waypoints[:, 0], plan.waypoints[:, 1], color="#08519c", lw=1.6, ls=":")

    for ax in (ax_world, ax_cost):
        _draw_fences(ax, record)
    timeline = record.timeline
    phase = timeline.phase
    for ax in (ax_world, ax_cost):
        _draw_trajectory(ax, timeline)
    goal_xy = np.asarray(record.goals, dtype=np.float64).reshape(-1, 2)
    for ax in (ax_world, ax_elev, ax_trav, ax_cost):
        ax.plot(record.start.x, record.start.y, "o", color="#31a354", ms=9, mec="black")
        ax.plot(goal_xy[:, 0], goal_xy[:, 1], "*", color="gold", ms=16, mec="black", ls="")
        for index, (gx, gy) in enumerate(goal_xy[: config.max_labels_drawn]):
            ax.annotate(
                f"goal {index + 1}",
                (gx, gy),
                xytext=(-8, 8),
                textcoords="offset points",
                fontsize=9,
                ha="right",
            )  # left of the star: mode and detector labels go to its right
    unlabelled = np.array([timeline.position_at(mark.t_s) for mark in marks[config.max_labels_drawn :]])
    if len(unlabelled):  # beyond the labels: one small marker each, drawn at once
        ax_cost.plot(unlabelled[:, 0], unlabelled[:, 1], "d", color="#6baed6", ms=6, mec="black", ls="")
    for mark in marks[: config.max_labels_drawn]:
        x, y = timeline.position_at(mark.t_s)
        if mark.kind == "switch":
            ax_cost.plot(x, y, "X", color="red", ms=12, mec="black")
            ax_cost.annotate(
                mark.label, (x, y), xytext=(8, -14), textcoords="offset points", color="red",
                fontsize=10, fontweight="bold",
            )  # fmt: skip
        else:
            symbol = "^" if mark.label == Mode.AERIAL.value else "v"
            ax_cost.plot(x, y, symbol, color="#6baed6", ms=12, mec="black")
            ax_cost.annotate(
                switch_label(mark.label, mark.reason), (x, y), xytext=(8, 6), textcoords="offset points",
                color="#08519c",
                fontsize=10,
            )  # fmt: skip
    for _, x, y in record.contact_points:
        ax_cost.plot(x, y, "P", color="#ff7f00", ms=12, mec="black")
    abort_xy = np.array([abort["xy"] for abort in summary.get("controller_aborts", []) if "xy" in abort])
    if len(abort_xy):
        ax_cost.plot(abort_xy[:, 0], abort_xy[:, 1], "s", color="#984ea3", ms=9, mec="black", ls="")
    legend: list[Artist] = [
        Line2D([], [], color="black", lw=2, label="driven (ground)"),
        Line2D([], [], color="#2171b5", lw=2, ls="--", label="flown"),
        Line2D([], [], color="#3182bd", alpha=0.4, label="replanned paths"),
        Line2D([], [], color="#08519c", ls=":", lw=1.6, label="first path to each goal"),
        Line2D([], [], marker="o", ls="", color="#31a354", mec="black", label="start"),
        Line2D([], [], marker="*", ls="", color="gold", mec="black", ms=12, label="goal"),
        Line2D([], [], marker="X", ls="", color="red", mec="black", ms=9, label="detector fired"),
        Line2D([], [], marker="^", ls="", color="#6baed6", mec="black", ms=9, label="mode switch"),
        Line2D([], [], marker="P", ls="", color="#ff7f00", mec="black", ms=9, label="lethal contact"),
        Line2D([], [], marker="s", ls="", color="#984ea3", mec="black", ms=8, label="controller aborted"),
    ]
    if record.geofence_polygon_m:
        legend.append(Line2D([], [], color=FENCE_COLOUR, lw=1.4, ls="-.", label="geofence"))
    if record.keepout_zones_m:
        legend.append(Patch(fc="none", ec=FENCE_COLOUR, hatch="//", label="keep-out zone"))
    ax_cost.legend(handles=legend, loc="upper left", fontsize=8, framealpha=0.85, ncols=2)

    ax_text.axis("off")
    ax_text.text(
        0.0, 1.0, summary_text(summary, config.max_labels_drawn), va="top", ha="left", family="monospace",
        fontsize=9.5,
    )  # fmt: skip

    t = timeline.t_s
    for ax in (ax_dist, ax_energy):
        _shade_phases(ax, t, phase)
        for kind, colour in (("switch", "red"), ("mode", "#2171b5")):
            times = [mark.t_s for mark in marks if (mark.kind == "switch") == (kind == "switch")]
            ax.vlines(times, 0, 1, transform=ax.get_xaxis_transform(), colors=colour, lw=1, ls="--")
    distance = goal_distance(timeline, goals)
    ax_dist.plot(t, distance, color="black", label="distance to the current goal (m)")
    ax_dist.vlines(
        [since_s for since_s, _ in goals], 0, 1, transform=ax_dist.get_xaxis_transform(),
        colors="#31a354", lw=0.8, ls=":",
    )  # fmt: skip
    ax_dist.set_ylabel("distance to goal (m)")
    ax_speed = ax_dist.twinx()
    ax_speed.plot(t, timeline.speed_mps, color="#e6550d", lw=0.8, alpha=0.8)
    ax_speed.set_ylabel("speed (m/s)", color="#e6550d")
    for mark in marks[: config.max_labels_drawn]:
        if mark.kind == "switch":
            ax_dist.annotate(
                mark.label, (mark.t_s, 1.0), xycoords=("data", "axes fraction"), xytext=(3, -12),
                textcoords="offset points", color="red", fontsize=9, fontweight="bold",
            )  # fmt: skip
    ax_dist.set_title("Distance to the goal (black), speed (orange); grey: transforming, blue: flying")
    ax_energy.stackplot(
        t, *(timeline.energy_j[:, i] for i in range(len(ENERGY_MODES))), labels=ENERGY_MODES,
        colors=_ENERGY_COLOURS, alpha=0.9,
    )  # fmt: skip
    ax_energy.set_ylabel("energy used (J)")
    ax_energy.set_xlabel("mission time (s)")
    ax_energy.legend(loc="upper left", fontsize=8)
    ax_energy.set_title("Energy by mode")
    if len(t):
        ax_dist.set_xlim(float(t[0]), float(t[-1]))
    fig.savefig(path, dpi=config.dpi)
    plt.close(fig)


T = TypeVar("T")


def evenly_spaced(items: Sequence[T], count: int) -> list[T]:
    """At most ``count`` of ``items``, evenly spaced from the first to the last (none for 0)."""
    if count <= 0 or not items:
        return []
    if len(items) <= count:
        return list(items)
    picks = np.unique(np.linspace(0, len(items) - 1, count).round().astype(np.int64))
    return [items[int(k)] for k in picks]


def region_of_interest(record: RunRecord, margin_m: float) -> tuple[float, float, float, float]:
    """(x_min, x_max, y_min, y_max): the known costmap, the trajectory, start and goals, plus a
    margin, within the world; the costmap panel shows this part of the world."""
    cost = record.costmap
    rows, cols = np.nonzero(np.isfinite(cost.values))
    xs = [record.start.x, *(goal[0] for goal in record.goals), *record.timeline.x_m.tolist()]
    ys = [record.start.y, *(goal[1] for goal in record.goals), *record.timeline.y_m.tolist()]
    if rows.size:
        xs += [
            cost.origin_x_m + cols.min() * cost.resolution_m,
            cost.origin_x_m + (cols.max() + 1) * cost.resolution_m,
        ]
        ys += [
            cost.origin_y_m + rows.min() * cost.resolution_m,
            cost.origin_y_m + (rows.max() + 1) * cost.resolution_m,
        ]
    x0, x1, y0, y1 = record.world_height.extent_m
    return (
        max(x0, min(xs) - margin_m),
        min(x1, max(xs) + margin_m),
        max(y0, min(ys) - margin_m),
        min(y1, max(ys) + margin_m),
    )


FENCE_COLOUR = "#54278f"
"""The mission's geofence polygon and keep-out zones in the report."""


def _draw_fences(ax: Axes, record: RunRecord) -> None:
    """The mission's polygonal geofence (dash-dotted) and keep-out zones (hatched) on ``ax``."""
    from matplotlib.patches import Polygon as PolygonPatch

    if record.geofence_polygon_m:
        fence = record.geofence_polygon_m
        ax.add_patch(PolygonPatch(fence, closed=True, fill=False, ec=FENCE_COLOUR, lw=1.4, ls="-."))
    for zone in record.keepout_zones_m:
        ax.add_patch(PolygonPatch(zone, closed=True, fill=False, ec=FENCE_COLOUR, lw=1.2, hatch="//"))


def _draw_trajectory(ax: Axes, timeline: Timeline) -> None:
    """The driven path solid black, the flown one dashed blue (ground truth)."""
    flying = timeline.phase == TimelinePhase.FLYING
    x, y = timeline.x_m, timeline.y_m
    ground_x = np.where(flying, np.nan, x)
    ground_y = np.where(flying, np.nan, y)
    ax.plot(ground_x, ground_y, color="black", lw=2)
    # A flight segment includes its neighbours on the ground so that it joins the driven path.
    edges = flying | np.roll(flying, 1) | np.roll(flying, -1)
    ax.plot(np.where(edges, x, np.nan), np.where(edges, y, np.nan), color="#2171b5", lw=2, ls="--")


def _shade_phases(ax: Axes, t: FloatArray, phase: npt.NDArray[np.int8]) -> None:
    """Shade the time spans spent transforming and flying."""
    if len(t) == 0:
        return
    change = np.flatnonzero(np.diff(phase)) + 1
    starts = np.concatenate(([0], change))
    ends = np.concatenate((change, [len(t) - 1]))
    for first, last in zip(starts, ends, strict=True):
        code = int(phase[first])
        if code != TimelinePhase.GROUND:
            ax.axvspan(float(t[first]), float(t[last]), color=_PHASE_COLOURS[code], alpha=0.6, lw=0)


def switch_label(to_mode: str, reason: str) -> str:
    """``-> aerial (NO_PATH)``; a switch back to the ground says it ends the detour that ``reason`` began."""
    if to_mode == Mode.GROUND.value:
        return f"-> ground (back, the {reason} detour done)" if reason not in ("", "NONE") else "-> ground"
    return f"-> {to_mode} ({reason})" if reason not in ("", "NONE") else f"-> {to_mode}"


_TEXT_WIDTH = 56
"""Characters per line of the report's summary panel (the abort reasons wrap at it)."""


def summary_text(summary: dict[str, Any], max_items: int = 30) -> str:
    """The summary as a few aligned lines for the report; the reason trail and the mode switches
    show at most ``max_items`` entries each."""
    trail = summary["reason_trail"]
    trail_text = " -> ".join(trail[:max_items]) + (
        f" ... ({len(trail) - max_items} more)" if len(trail) > max_items else ""
    )
    lines = [
        f"outcome      {outcome_text(summary['outcome'], summary['reason'])}",
        f"trail        {trail_text}",
        f"time         {summary['time_s']:.1f} s sim, {summary.get('wall_s', 0):.1f} s wall "
        f"(x{summary.get('realtime_factor', 0):.2f})",
    ]
    if "distance_m" in summary:
        distance, energy = summary["distance_m"], summary["energy_j"]
        lines += [
            f"distance     {distance['total']:.2f} m  (ground {distance.get('ground', 0):.2f}, "
            f"air {distance.get('aerial', 0):.2f})",
            f"energy       {energy['total']:.0f} J",
            *(f"  {mode:<11}{energy[mode]:.0f} J" for mode in ENERGY_MODES),
            f"terrain cost {summary['terrain_cost']:.2f} (driven, reference map)",
            f"lethal       {summary['lethal_contacts']} contacts",
            f"switches     {summary['mode_switches']}",
            f"goals        {summary['goals_reached']} of {len(summary['goals'])} reached",
            f"plans        {summary['planning']['plans']} ({summary['planning']['found']} found), "
            f"{summary['planning']['rate_hz']:.1f} Hz, p95 {summary['planning']['time_ms']['p95']:.1f} ms",
            f"perception   {summary['perception']['rate_hz']:.1f} Hz fused, "
            f"{summary['perception']['traversability_rate_hz']:.1f} Hz CNN",
            f"control      {summary['control']['rate_hz']:.1f} Hz",
            "stopped      "
            + (
                f"yes, in {max(0.0, summary['stop_time_s']):.2f} s"
                if summary["robot_stopped"]
                else "no: still moving at the end of the stop check"
            ),
        ]
    switches = summary["mode_switch_list"]
    for switch in switches[:max_items]:
        lines.append(f"  t={switch['t_s']:7.1f} s  {switch_label(switch['to'], switch['reason'])}")
    if len(switches) > max_items:
        lines.append(f"  ... and {len(switches) - max_items} more switches (summary.json)")
    aborts = summary.get("controller_aborts", [])
    if aborts:
        lines.append(f"controller   {len(aborts)} abort{'' if len(aborts) == 1 else 's'}, why:")
    for abort in aborts[:max_items]:
        lines += textwrap.wrap(
            f"t={abort['t_s']:.1f} s {abort['detail'] or abort['reason']}",
            width=_TEXT_WIDTH,
            initial_indent="  ",
            subsequent_indent="      ",
        )
    if len(aborts) > max_items:
        lines.append(f"  ... and {len(aborts) - max_items} more aborts (summary.json)")
    return "\n".join(lines)


# --------------------------------------------------------------------------- the run folder


def new_run_folder(parent: Path, name: str) -> Path:
    """A folder ``parent/<name>-NNN`` that does not exist yet (the lowest free number from 001)."""
    parent.mkdir(parents=True, exist_ok=True)
    used = {
        int(entry.name.rsplit("-", 1)[1])
        for entry in parent.glob(f"{name}-*")
        if entry.name.rsplit("-", 1)[1].isdigit()
    }
    number = next(n for n in range(1, len(used) + 2) if n not in used)
    folder = parent / f"{name}-{number:03d}"
    folder.mkdir()
    return folder


def write_run_folder(
    folder: Path,
    mission_file: Path,
    result: MissionResult,
    events: Sequence[Event],
    record: RunRecord | None,
    config: ReportConfig,
    after_summary: Callable[[], None] | None = None,
) -> dict[str, Any]:
    """Write ``summary.json`` and, with a record, ``report.png`` into ``folder``; return the summary.

    ``events.jsonl`` is written during the run by the executive's event log. ``after_summary`` is
    called once ``summary.json`` is written, before the report is drawn (an interrupt may stop there).
    """
    folder.mkdir(parents=True, exist_ok=True)
    summary = build_summary(mission_file, result, events, record)
    summary["files"] = {"summary": SUMMARY_FILE, "events": EVENTS_FILE}
    if record is not None:
        summary["files"]["report"] = REPORT_FILE
    (folder / SUMMARY_FILE).write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")
    if after_summary is not None:
        after_summary()
    if record is not None:
        title = f"{mission_file.stem}: {outcome_text(result.outcome.value, result.reason.value)}"
        render_report(folder / REPORT_FILE, title, summary, events, record, config)
    return summary


# --------------------------------------------------------------------------- progress line


def active_leaf(root: Behaviour) -> str:
    """Name of the deepest running node on the navigation side of the tree ('' when none).

    The tip of the tree (py_trees' ``tip()``), or, when the tip is a perception leaf, the
    last running leaf in tree order.
    """
    running = [
        node.name
        for node in root.iterate()
        if not node.children and node.status.name == "RUNNING" and "Perception" not in node.name
    ]
    if running:
        return running[-1]
    tip = root.tip()
    return tip.name if tip is not None else ""


@dataclass
class ProgressLine:
    """The live status line of ``m4bt run`` on ``stream``.

    ``update(root)`` is called after every tick. On a terminal the line is redrawn in place at
    most every ``config.progress_period_s`` of wall time, cut to the terminal's width; otherwise
    (a pipe, a file) a plain line is printed every ``config.progress_log_period_s``. It shows sim
    time, the real-time factor, the goal index and the distance to it, mode, pose, energy and
    the active leaf.
    """

    stream: IO[str]
    clock: Clock
    pose: Callable[[], Pose2D]
    mode: Callable[[], Mode]
    energy_j: Callable[[], float] | None
    config: ReportConfig
    wall: Clock = field(default_factory=WallClock)
    goal_count: int = 0
    """How many goals the mission has (0: the index is not shown)."""
    interactive: bool | None = None
    """Redraw in place (a terminal) or print plain lines; None: whether ``stream`` is a terminal."""
    columns: int | None = None
    """Width to keep the redrawn line within; None: the terminal's width."""
    _wall_start_s: float = math.nan
    _sim_start_s: float = math.nan
    _last_draw_s: float = -math.inf
    _width: int = 0

    def __post_init__(self) -> None:
        if self.interactive is None:
            self.interactive = bool(getattr(self.stream, "isatty", lambda: False)())

    @classmethod
    def for_backend(
        cls, stream: IO[str], backend: Backend, config: M4Config, goal_count: int = 0
    ) -> ProgressLine:
        """A line that shows ``backend``'s robot (and its energy, when the backend reports it)."""
        robot = backend.services.robot
        energy = backend.energy_used_j if isinstance(backend, RecordingBackend) else None
        return cls(
            stream, backend.clock, robot.pose, robot.mode, energy, config.report, goal_count=goal_count
        )

    def update(self, root: Behaviour) -> None:
        wall_s = self.wall.now()
        if math.isnan(self._wall_start_s):
            self._wall_start_s, self._sim_start_s = wall_s, self.clock.now()
        period_s = self.config.progress_period_s if self.interactive else self.config.progress_log_period_s
        if wall_s - self._last_draw_s < period_s:
            return
        self._last_draw_s = wall_s
        self.draw(self.text(root, wall_s))

    def text(self, root: Behaviour, wall_s: float) -> str:
        import py_trees

        storage = py_trees.blackboard.Blackboard.storage
        sim_s = self.clock.now() - self._sim_start_s
        elapsed_s = wall_s - self._wall_start_s
        factor = sim_s / elapsed_s if elapsed_s > 0 else 0.0
        pose = self.pose()
        goal = storage.get(GOAL_KEY)
        to_goal = f"{pose.distance_to(goal[0], goal[1]):.2f} m" if goal is not None else "-"
        index = ""
        if self.goal_count and goal is not None:
            not_started = storage.get(GOALS_KEY) or ()
            index = f" {self.goal_count - len(not_started)}/{self.goal_count}"
        energy = f"  {self.energy_j():.0f} J" if self.energy_j is not None else ""
        return (
            f"t {sim_s:.1f} s ({factor:.1f}x real time)  goal{index} {to_goal}  {self.mode().value}  "
            f"({pose.x:.1f}, {pose.y:.1f}) {round(math.degrees(pose.yaw))} deg{energy}  {active_leaf(root)}"
        )

    def draw(self, text: str) -> None:
        if not self.interactive:
            self.stream.write(text + "\n")
            self.stream.flush()
            return
        columns = self.columns if self.columns is not None else shutil.get_terminal_size().columns
        text = text[: max(1, columns - 1)]  # the last column would wrap on some terminals
        self.stream.write("\r" + text.ljust(self._width))
        self.stream.flush()
        self._width = len(text)

    def finish(self) -> None:
        """End the line (so that what is printed next starts on a new one)."""
        if self._width:
            self.stream.write("\n")
            self.stream.flush()
            self._width = 0
