"""The shipped missions, end to end on the simulator: outcome and reason trail from the event log.

Each mission runs once per session (the real tree, perception at full fidelity, planning,
control and the simulated robot), faster than real time; the tests read its events and
record. Bad input: a goal outside the world, a time limit that is too short, SIGINT.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from benchmarks.oracle import true_flight_energy_j
from m4bt.executive.events import EventLog
from m4bt.executive.mission import load_mission
from m4bt.executive.runner import MissionOutcome, MissionResult, run_mission
from m4bt.report import RunRecord, TimelinePhase, build_summary
from m4bt.run import cli_main
from m4bt.sim.backend import SimBackend, create_backend
from m4bt.testing import event_matches
from m4bt.types import Mode

ROOT = Path(__file__).parents[2]
MISSIONS = ROOT / "missions"


@dataclass
class Run:
    result: MissionResult
    events: EventLog
    record: RunRecord
    backend: SimBackend
    summary: dict[str, Any]

    def fired(self, pattern: str) -> bool:
        return any(event_matches(event, pattern) for event in self.events.events)


_RUNS: dict[str, Run] = {}


def mission_run(name: str) -> Run:
    """Run ``missions/<name>.yaml`` once per session."""
    if name not in _RUNS:
        mission = load_mission(MISSIONS / f"{name}.yaml")
        backend = create_backend(mission)
        events = EventLog(backend.clock)
        result = run_mission(mission, backend, events=events)
        record = backend.run_record()
        _RUNS[name] = Run(
            result, events, record, backend, build_summary(mission.file, result, events.events, record)
        )
    return _RUNS[name]


def ground_samples_on_loose_ground(run: Run) -> int:
    """Timeline samples on the ground whose position lies on loose ground (cloth, rubble)."""
    layer = run.record.loose_ground
    line = run.record.timeline
    cols = ((line.x_m - layer.origin_x_m) / layer.resolution_m).astype(int)
    rows = ((line.y_m - layer.origin_y_m) / layer.resolution_m).astype(int)
    on = layer.values[rows, cols] > 0.5
    return int(np.count_nonzero(on & (line.phase == TimelinePhase.GROUND)))


def assert_clean_ground_run(run: Run) -> None:
    assert (run.result.outcome, run.summary["reason_trail"]) == (MissionOutcome.SUCCEEDED, ["SUCCEEDED"])
    assert run.summary["lethal_contacts"] == 0 and run.summary["mode_switches"] == 0
    assert run.record.counts["flights"] == 0 and run.summary["robot_stopped"]


def test_highbay_cloth_routes_around_the_cloth() -> None:
    run = mission_run("highbay_cloth")
    assert_clean_ground_run(run)
    assert ground_samples_on_loose_ground(run) == 0
    # The cloth spans y = 3.3 .. 6.7 at x = 6.4 .. 7.6: the robot passed one of its ends.
    line = run.record.timeline
    beside = (line.x_m > 6.4) & (line.x_m < 7.6)
    assert beside.any() and np.all((line.y_m[beside] < 3.3) | (line.y_m[beside] > 6.7))
    assert run.summary["terrain_cost"] < 1.0


def test_narrow_passage_drives_through_the_gap() -> None:
    run = mission_run("narrow_passage")
    assert_clean_ground_run(run)
    line = run.record.timeline
    in_gap = (line.y_m > 6.0) & (line.y_m < 6.5)
    assert in_gap.any() and np.all((line.x_m[in_gap] > 11.2) & (line.x_m[in_gap] < 12.3))


def test_blocked_goal_flies_after_no_path_twice() -> None:
    run = mission_run("blocked_goal")
    assert run.result.outcome == MissionOutcome.SUCCEEDED
    # Landed at the goal, the robot folds back into ground mode before the mission ends.
    assert run.summary["reason_trail"] == ["NO_PATH", "aerial", "ground", "SUCCEEDED"]
    assert run.fired("*/NoPathTwice:SUCCESS") and run.fired("*/ToAerial:SUCCESS")
    assert run.fired("*/ToGround:SUCCESS")
    assert run.record.counts["flights"] == 1 and run.record.counts["transforms"] == 2
    assert run.backend.robot.mode() is Mode.GROUND
    assert run.summary["planning"]["not_found"].get("NO_PATH", 0) >= 2
    assert run.summary["lethal_contacts"] == 0
    assert run.record.energy_by_mode_j["aerial"] > 0 and run.record.energy_by_mode_j["transform"] > 0


def test_stuck_on_rubble_flies_when_the_wheels_find_no_grip() -> None:
    run = mission_run("stuck_on_rubble")
    assert run.result.outcome == MissionOutcome.SUCCEEDED
    assert run.summary["reason_trail"] == ["STUCK", "aerial", "ground", "SUCCEEDED"]
    switch_s = run.summary["detectors_fired"][0]["t_s"]
    line = run.record.timeline
    stalled = (line.t_s > switch_s - 9.0) & (line.t_s <= switch_s)
    assert np.ptp(line.x_m[stalled]) < 0.1  # no progress for the 9 s before the switch
    assert line.x_m[stalled].max() > 2.6  # at the rubble's edge (its stones begin at x = 3)
    assert run.record.counts["flights"] == 1 and run.summary["lethal_contacts"] == 0


def test_long_detour_is_driven_because_the_hop_costs_more_than_the_detour() -> None:
    """Driving back along the bay and round it beats hopping over its end wall, once the hop is
    priced as the simulator flies it (climb to the flight clearance above the walls, descent)."""
    run = mission_run("long_detour")
    assert_clean_ground_run(run)
    assert run.summary["detectors_fired"] == []
    line = run.record.timeline
    assert line.x_m.min() < 2.0  # left the bay (x = 2 .. 8) by its open end
    robot = run.backend.robot
    start = robot.world.start
    goal_x, goal_y = run.summary["goals"][0]
    hop_j = true_flight_energy_j(robot.world, robot.config, (start.x, start.y), (goal_x, goal_y))
    assert run.record.energy_by_mode_j["ground"] < 0.5 * hop_j


def test_patrol_visits_every_goal_in_order() -> None:
    run = mission_run("patrol")
    assert_clean_ground_run(run)
    goals = [
        event.value for event in run.events.events if event.kind == "blackboard" and event.key == "/goal"
    ]
    assert goals == [[4.5, 4.2], [5.5, 2.5], [8.5, 2.2]]
    line = run.record.timeline
    for gx, gy in goals:
        assert np.hypot(line.x_m - gx, line.y_m - gy).min() < 0.3


def test_goal_behind_turns_on_the_spot_and_drives() -> None:
    """The goal lies behind a robot at rest: it turns round where it stands (a commanded turn, so
    no SPIN), the ring of unseen ground round it is not IMPASSABLE, and it drives there."""
    run = mission_run("goal_behind")
    assert_clean_ground_run(run)
    assert run.summary["detectors_fired"] == []
    line = run.record.timeline
    facing_goal = np.flatnonzero(np.cos(line.yaw_rad) < -0.7)
    assert facing_goal.size > 0
    turned_at = int(facing_goal[0])
    assert np.hypot(line.x_m[turned_at] - 5.5, line.y_m[turned_at] - 2.0) < 0.3  # turned on the spot


def test_box_beside_the_route_is_passed_on_the_ground() -> None:
    run = mission_run("box_beside_route")
    assert_clean_ground_run(run)
    line = run.record.timeline
    beside = (line.x_m > 1.85) & (line.x_m < 2.55)  # the box spans x 1.85 .. 2.55, y 2.05 .. 2.75
    assert beside.any() and np.all(line.y_m[beside] < 2.05 - 0.265)  # its right, the body clear of it


def test_a_keepout_zone_is_driven_round_with_the_body_outside() -> None:
    """Nothing in the world marks the zone: only the mission's planner.keepout_zones_m keeps the
    robot out, as it would on the robot: the planner's paths and the controller's motions."""
    from m4bt.planning.shape import Footprint
    from tests.planning.test_geofence import body_outline, depth_in_zone_m

    run = mission_run("keepout_zone")
    assert_clean_ground_run(run)
    config = run.backend.mission.config
    (zone,) = config.planner.keepout_zones_m
    line = run.record.timeline
    poses = np.stack([line.x_m, line.y_m, line.yaw_rad], axis=1)
    assert depth_in_zone_m(zone, body_outline(poses, Footprint.from_config(config))) == 0.0
    assert ((line.x_m > 3.5) & (line.x_m < 4.5)).any()  # it passed the zone, not round the room
    assert run.record.keepout_zones_m == (zone,)  # drawn in the report


def test_a_detour_round_rubble_is_not_called_stuck() -> None:
    run = mission_run("detour_round_rubble")
    assert_clean_ground_run(run)
    assert not run.fired("*/Stuck:SUCCESS")
    assert ground_samples_on_loose_ground(run) == 0
    line = run.record.timeline
    at_bank = (line.x_m > 4.0) & (line.x_m < 5.0)
    assert at_bank.any() and np.all(line.y_m[at_bank] < 2.0)  # round the bank's southern end


def test_two_narrow_ways_that_close_when_seen_from_near_are_not_tried_again() -> None:
    """The robot drives into the channel, sees both narrow ways closed from beside them, and
    leaves by the way it came, round by the south wall, instead of turning between them until
    Stuck fires (as it did when the last view of a cell won)."""
    run = mission_run("two_narrow_ways")
    assert_clean_ground_run(run)
    assert not run.fired("*/Stuck:SUCCESS")
    line = run.record.timeline
    in_channel = (np.abs(line.x_m - 5.8) < 0.25) & (line.y_m > 3.0) & (line.y_m < 4.0)
    assert in_channel.any()  # it did go and look
    assert line.y_m.min() < 1.0  # and drove round by the south


def test_missions_run_at_full_fidelity() -> None:
    run = mission_run("highbay_cloth")
    summary = run.summary
    assert summary["fidelity"]["lidar_points_per_scan"] == 20_000
    assert summary["perception"]["rate_hz"] == pytest.approx(10.0, rel=0.01)
    assert run.record.counts["scans_skipped"] == 0
    assert summary["perception"]["traversability_rate_hz"] >= 2.0 - 1e-6
    assert summary["planning"]["rate_hz"] == pytest.approx(5.0, rel=0.01)
    assert summary["control"]["rate_hz"] == pytest.approx(20.0, rel=0.01)


# --------------------------------------------------------------------------- bad input


def short_mission(tmp_path: Path, limit: float = 3.0, goal: tuple[float, float] | None = None) -> Path:
    """blocked_goal with another time limit (and goal), written to ``tmp_path``."""
    data = yaml.safe_load((MISSIONS / "blocked_goal.yaml").read_text())
    data |= {"tree": str(ROOT / "trees" / "default.yaml"), "time_limit_s": limit}
    if goal is not None:
        data["goals"] = [list(goal)]
    path = tmp_path / "short.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def test_validate_checks_a_simulated_missions_world_and_goals(tmp_path: Path) -> None:
    """``m4bt validate`` reports what the run would refuse, with file:line, without running it."""
    from m4bt.executive.mission import validate_mission

    assert validate_mission(MISSIONS / "blocked_goal.yaml") == []
    outside = [str(error) for error in validate_mission(short_mission(tmp_path, goal=(12.0, 1.5)))]
    assert len(outside) == 1 and "goal 1 (12, 1.5) lies outside the world" in outside[0]
    data = yaml.safe_load((MISSIONS / "blocked_goal.yaml").read_text())
    data["tree"] = str(ROOT / "trees" / "default.yaml")
    data["world"]["features"] = [{"type": "trampoline", "x": 1.0, "y": 1.0}]
    path = tmp_path / "bad_world.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    errors = [str(error) for error in validate_mission(path)]
    assert len(errors) == 1 and errors[0].startswith(f"{path}:")
    assert "unknown feature type 'trampoline'" in errors[0]


def test_a_goal_outside_the_world_fails_before_the_run(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = short_mission(tmp_path, goal=(12.0, 1.5))
    assert cli_main([str(path), "--output", str(tmp_path / "out"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert f"{path}:" in err and "goal 1 (12, 1.5) lies outside the world" in err
    assert not (tmp_path / "out").exists()


def test_a_mission_over_its_time_limit_is_canceled_with_its_reason(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "out"
    assert cli_main([str(short_mission(tmp_path)), "--output", str(out), "--quiet", "--json"]) == 1
    captured = capsys.readouterr()
    assert "mission CANCELED: MISSION_TIMEOUT" in captured.err
    summary = json.loads((out / "summary.json").read_text())
    assert (summary["outcome"], summary["reason"]) == ("CANCELED", "MISSION_TIMEOUT")
    assert summary["time_s"] == pytest.approx(3.0, abs=0.06) and summary["robot_stopped"]
    assert (out / "report.png").stat().st_size > 0 and (out / "events.jsonl").stat().st_size > 0
    assert json.loads(captured.out)["reason"] == "MISSION_TIMEOUT"


def test_sigint_during_a_run_writes_the_report_and_stops_the_robot(tmp_path: Path) -> None:
    out = tmp_path / "out"
    process = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "m4bt",
            "run",
            str(short_mission(tmp_path, limit=120)),
            "--output",
            str(out),
            "--json",
        ],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=os.environ | {"PYTHONPATH": str(ROOT)},
    )
    events = out / "events.jsonl"
    deadline = time.monotonic() + 120.0
    while time.monotonic() < deadline and process.poll() is None:
        if (
            events.exists()
            and '"kind": "status"' in events.read_text()
            and "FollowPath" in events.read_text()
        ):
            break
        time.sleep(0.2)
    process.send_signal(signal.SIGINT)
    stdout, stderr = process.communicate(timeout=120)
    assert process.returncode == 1, stderr
    assert "mission CANCELED: CANCELED" in stderr and json.loads(stdout)["outcome"] == "CANCELED"
    summary = json.loads((out / "summary.json").read_text())
    assert (summary["outcome"], summary["reason"]) == ("CANCELED", "CANCELED")
    assert summary["robot_stopped"] is True and summary["stop_time_s"] < 1.0
    assert (out / "report.png").stat().st_size > 0
    lines = [json.loads(line) for line in events.read_text().splitlines()]
    assert lines[-1]["kind"] == "mission_end" and lines[-1]["reason"] == "CANCELED"
    assert any(line.get("node", "").endswith("FollowPath") and line.get("to") == "INVALID" for line in lines)
