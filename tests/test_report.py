"""The run folder: summary figures, reason trail, markers, report.png, run folder names, progress line."""

from __future__ import annotations

import io
import json
import math
from pathlib import Path

import numpy as np
import py_trees
import pytest

from m4bt.clock import ManualClock
from m4bt.config import ReportConfig
from m4bt.executive.events import Event
from m4bt.executive.runner import MissionOutcome, MissionResult
from m4bt.report import (
    GridLayer,
    PlanRecord,
    ProgressLine,
    RunRecord,
    Timeline,
    TimelinePhase,
    build_summary,
    evenly_spaced,
    goal_distance,
    marked_events,
    new_run_folder,
    reason_trail,
    stats_ms,
    summary_text,
    write_run_folder,
)
from m4bt.types import Mode, Pose2D, ReasonCode


def blackboard(t: float, key: str, value: object) -> Event:
    return Event(t, round(t * 10), "blackboard", key=key, value=value)


EVENTS = [
    Event(0.0, 0, "mission_start", detail={"tick_rate_hz": 10.0}),
    blackboard(0.1, "/goal", [8.0, 1.0]),
    blackboard(0.1, "/switch_reason", "NONE"),
    blackboard(4.0, "/switch_reason", "NO_PATH"),
    blackboard(7.0, "/mode", "aerial"),
    blackboard(12.0, "/mode", "ground"),
    blackboard(12.0, "/switch_reason", "NONE"),
    Event(12.1, 121, "mission_end", detail={"outcome": "SUCCEEDED", "reason": "SUCCEEDED"}),
]


def timeline() -> Timeline:
    """A robot driving along x at 0.25 m/s for 4 s, transforming for 3 s, flying 5 s to (8, 1)."""
    t = np.arange(0.0, 12.15, 0.1)
    x = np.clip(0.25 * t, 0.0, 1.0) + np.clip((t - 7.0) / 5.0, 0.0, 1.0) * 7.0
    phase = np.where(t < 4.0, TimelinePhase.GROUND, np.where(t < 7.0, TimelinePhase.TRANSFORMING, 0))
    phase = np.where((t >= 7.0) & (t < 12.0), TimelinePhase.FLYING, phase).astype(np.int8)
    energy = np.stack(
        [np.minimum(t, 4.0) * 40.0, np.clip(t - 4.0, 0.0, 3.0) * 100.0, np.clip(t - 7.0, 0, 5) * 600], 1
    )
    speed = np.gradient(x, t)
    return Timeline(t, x, np.ones_like(t), np.zeros_like(t), speed, phase, energy)


def record(tmp_timeline: Timeline | None = None) -> RunRecord:
    heights = np.zeros((20, 50), dtype=np.float32)
    heights[:, 25:27] = 1.0
    layer = GridLayer(heights, 0.2, 0.0, 0.0)
    costs = np.full((20, 50), np.nan, dtype=np.float32)
    costs[:, :20] = 0.0
    costs[:, 25:27] = 100.0
    plan = PlanRecord(
        1.0,
        (0.5, 1.0),
        (8.0, 1.0),
        ReasonCode.NONE,
        np.array([[0.5, 1.0], [8.0, 1.0]]),
        7.5,
        1125.0,
        0.0,
        0,
        0.8,
    )
    failed = PlanRecord(3.9, (1.0, 1.0), (8.0, 1.0), ReasonCode.NO_PATH, np.zeros((0, 2)), 0, 0, 0, 0, 2.0)
    line = tmp_timeline or timeline()
    return RunRecord(
        world_name="test",
        start=Pose2D(0.0, 1.0, 0.0),
        goals=((8.0, 1.0),),
        world_height=layer,
        obstacle_height_m=0.15,
        loose_ground=GridLayer(np.zeros_like(heights), 0.2, 0.0, 0.0),
        elevation=layer,
        traversability=GridLayer(1.0 - heights, 0.2, 0.0, 0.0),
        costmap=GridLayer(costs, 0.2, 0.0, 0.0),
        plans=(plan, failed),
        timeline=line,
        energy_by_mode_j={"ground": 160.0, "transform": 300.0, "aerial": 3000.0},
        distance_by_mode_m={"ground": 1.0, "aerial": 7.0},
        terrain_cost=0.5,
        terrain_cost_network_t=0.7,
        lethal_contacts=1,
        contact_points=((3.0, 1.2, 0.4),),
        perception_ms={"fusion_ms": [1.0, 2.0, 3.0]},
        control_ms=[0.5] * 10,
        stage_stamps_s={
            "scan_fusion": [0.1 * i for i in range(40)],
            "traversability": [0.5 * i for i in range(8)],
            "planning": [1.0, 3.9],
            "control": [0.05 * i for i in range(10)] + [20.0],
        },
        counts={"scans_fused": 121, "traversability_refreshes": 24, "control_steps": 80},
        fidelity={"lidar_points_per_scan": 20000},
        robot_stopped=True,
        stop_time_s=0.25,
        wall_s=4.0,
    )


RESULT = MissionResult(MissionOutcome.SUCCEEDED, ReasonCode.SUCCEEDED, 12.1, {}, 121)


def test_reason_trail_and_markers() -> None:
    assert reason_trail(EVENTS) == ["NO_PATH", "aerial", "ground", "SUCCEEDED"]
    marks = marked_events(EVENTS)
    assert [(m.t_s, m.kind, m.label, m.reason) for m in marks] == [
        (4.0, "switch", "NO_PATH", ""),
        (7.0, "mode", "aerial", "NO_PATH"),
        (12.0, "mode", "ground", "NO_PATH"),
    ]


def test_summary_figures() -> None:
    summary = build_summary(Path("missions/m.yaml"), RESULT, EVENTS, record())
    assert (summary["outcome"], summary["reason"]) == ("SUCCEEDED", "SUCCEEDED")
    assert summary["mode_switches"] == 2
    assert summary["mode_switch_list"][0] == {
        "t_s": 7.0,
        "to": "aerial",
        "reason": "NO_PATH",
        "xy": [1.0, 1.0],
    }
    assert summary["distance_m"] == {"ground": 1.0, "aerial": 7.0, "total": 8.0}
    assert summary["energy_j"] == {"ground": 160.0, "transform": 300.0, "aerial": 3000.0, "total": 3460.0}
    assert summary["realtime_factor"] == pytest.approx(12.1 / 4.0)
    assert summary["planning"]["plans"] == 2 and summary["planning"]["not_found"] == {"NO_PATH": 1}
    assert summary["perception"]["rate_hz"] == pytest.approx(10.0, abs=0.01)
    assert summary["perception"]["traversability_rate_hz"] == pytest.approx(2.0)
    assert summary["perception"]["fusion_ms"]["p50"] == 2.0
    assert summary["control"]["rate_hz"] == pytest.approx(20.0)  # while it runs; the pause does not count
    assert summary["robot_stopped"] is True
    assert summary["lethal_contacts"] == 1
    assert summary["lethal_contact_list"] == [{"t_s": 3.0, "xy": [1.2, 0.4]}]
    json.dumps(summary)  # plain JSON data


def test_a_controller_abort_says_why_in_the_summary_and_the_report_text() -> None:
    detail = "no safe motion: every arc, the turn towards the path and a reverse would hit an obstacle"
    abort = Event(
        3.5, 35, "controller_aborted",
        detail={"node": "FollowPath", "reason": "CONTROLLER_ABORTED", "detail": detail, "xy": [0.875, 1.0]},
    )  # fmt: skip
    summary = build_summary(Path("missions/m.yaml"), RESULT, [*EVENTS[:3], abort, *EVENTS[3:]], record())
    assert summary["controller_aborts"] == [
        {"t_s": 3.5, "reason": "CONTROLLER_ABORTED", "detail": detail, "xy": [0.88, 1.0]}
    ]
    text = summary_text(summary)
    assert "controller   1 abort, why:" in text
    assert " ".join(text[text.index("t=3.5 s") :].split()) == f"t=3.5 s {detail}"
    assert build_summary(Path("m.yaml"), RESULT, EVENTS, record())["controller_aborts"] == []


def test_summary_without_a_record_has_the_result_and_the_trail() -> None:
    summary = build_summary(Path("m.yaml"), RESULT, EVENTS, None)
    assert summary["reason_trail"] == ["NO_PATH", "aerial", "ground", "SUCCEEDED"]
    assert "energy_j" not in summary


def test_stats_ms() -> None:
    assert stats_ms([]) == {"count": 0, "mean": 0.0, "p50": 0.0, "p95": 0.0, "max": 0.0}
    stats = stats_ms([float(v) for v in range(1, 101)])
    assert (stats["count"], stats["p50"], stats["p95"], stats["max"]) == (100, 50.5, 95.0, 100.0)


def test_goal_distance_follows_the_current_goal() -> None:
    line = timeline()
    distance = goal_distance(line, [(0.1, (8.0, 1.0))])
    assert math.isnan(distance[0]) and distance[-1] == pytest.approx(0.0, abs=1e-9)
    assert distance[20] == pytest.approx(8.0 - line.x_m[20])


def test_run_folder_files(tmp_path: Path) -> None:
    summary = write_run_folder(
        tmp_path / "run", Path("m.yaml"), RESULT, EVENTS, record(), ReportConfig(dpi=40)
    )
    assert json.loads((tmp_path / "run" / "summary.json").read_text()) == summary
    png = (tmp_path / "run" / "report.png").read_bytes()
    assert png.startswith(b"\x89PNG") and len(png) > 20_000


def test_at_most_the_configured_plans_are_drawn_evenly_spaced_and_none_for_zero() -> None:
    items = list(range(100))
    assert evenly_spaced(items, 5) == [0, 25, 50, 74, 99]
    assert len(evenly_spaced(items, 60)) == 60 and evenly_spaced(items, 60)[-1] == 99
    assert evenly_spaced(items[:3], 60) == [0, 1, 2]
    assert evenly_spaced(items, 0) == [] and evenly_spaced([], 4) == []


def test_a_report_drawing_no_plans_is_written(tmp_path: Path) -> None:
    """``report.max_plans_drawn: 0`` once divided by zero while the report was drawn."""
    write_run_folder(
        tmp_path / "run", Path("m.yaml"), RESULT, EVENTS, record(), ReportConfig(dpi=40, max_plans_drawn=0)
    )
    assert (tmp_path / "run" / "report.png").read_bytes().startswith(b"\x89PNG")


def test_new_run_folders_are_numbered(tmp_path: Path) -> None:
    first = new_run_folder(tmp_path, "default")
    second = new_run_folder(tmp_path, "default")
    (tmp_path / "default-notes").mkdir()
    assert (first.name, second.name) == ("default-001", "default-002")
    assert new_run_folder(tmp_path, "default").name == "default-003" and first.is_dir()


def test_progress_line_shows_time_pose_goal_mode_energy_and_leaf() -> None:
    clock, wall = ManualClock(), ManualClock()
    stream = io.StringIO()
    line = ProgressLine(
        stream,
        clock,
        lambda: Pose2D(1.0, 2.0, 0.0),
        lambda: Mode.GROUND,
        lambda: 123.0,
        ReportConfig(),
        wall=wall,
        goal_count=3,
        interactive=True,
        columns=200,
    )
    root = py_trees.composites.Sequence(
        "Root", memory=False, children=[py_trees.behaviours.Running("FollowPath")]
    )
    root.tick_once()
    py_trees.blackboard.Blackboard.set("/goal", (4.0, 6.0))
    py_trees.blackboard.Blackboard.set("/goals", ((9.0, 9.0),))
    line.update(root)
    clock.advance(10.0)
    wall.advance(4.0)
    line.update(root)
    text = stream.getvalue().split("\r")[-1]
    assert (
        text.rstrip()
        == "t 10.0 s (2.5x real time)  goal 2/3 5.00 m  ground  (1.0, 2.0) 0 deg  123 J  FollowPath"
    )
    line.finish()
    assert stream.getvalue().endswith("\n")


def test_progress_line_keeps_within_the_terminal_and_prints_plain_lines_elsewhere() -> None:
    clock, wall = ManualClock(), ManualClock()
    root = py_trees.composites.Sequence(
        "Root", memory=False, children=[py_trees.behaviours.Running("A" * 80)]
    )
    root.tick_once()
    narrow = io.StringIO()
    line = ProgressLine(
        narrow, clock, lambda: Pose2D(1.0, 2.0, 0.0), lambda: Mode.GROUND, None, ReportConfig(),
        wall=wall, interactive=True, columns=60,
    )  # fmt: skip
    line.update(root)
    assert len(narrow.getvalue().split("\r")[-1]) == 59
    piped = io.StringIO()  # not a terminal: plain lines, every progress_log_period_s
    plain = ProgressLine(
        piped, clock, lambda: Pose2D(1.0, 2.0, 0.0), lambda: Mode.GROUND, None, ReportConfig(), wall=wall
    )
    for _ in range(30):
        plain.update(root)
        wall.advance(1.0)
    assert "\r" not in piped.getvalue()
    assert len(piped.getvalue().splitlines()) == 30 // round(ReportConfig().progress_log_period_s)
