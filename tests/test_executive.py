"""The executive: ticking, stopping, results, the event log, mission files, backends, ``m4bt run``."""

from __future__ import annotations

import json
import signal
import threading
import time
from pathlib import Path

import numpy as np
import py_trees
import pytest
from py_trees.common import Status

from m4bt.clock import ManualClock, WallClock
from m4bt.config import ExecutiveConfig, M4Config
from m4bt.executive.backends import BackendSpec, BackendUnavailableError, registry, resolve_backend
from m4bt.executive.events import EventLog, to_json
from m4bt.executive.mission import Mission, load_mission, validate_mission
from m4bt.executive.runner import Executive, MissionOutcome, TreeRunner, failure_reason, run_mission
from m4bt.run import cli_main
from m4bt.testing import FAILURE, RUNNING, SUCCESS, script, step
from m4bt.tree import Location, TreeError, TreeLoadError, load_yaml_file
from m4bt.types import ZERO_TWIST, Mode, Pose2D, ReasonCode
from tests.behaviours.fakes import FakeBackend, create_backend, found_plan, with_factory

ROOT = Path(__file__).parents[1]
DEFAULT_MISSION = ROOT / "missions" / "default.yaml"


def small_tree(*, second=None) -> py_trees.behaviour.Behaviour:
    first = script(RUNNING, RUNNING, SUCCESS).leaf("Drive")
    second = second if second is not None else script(SUCCESS).leaf("Check")
    return py_trees.composites.Sequence("Mission", memory=True, children=[first, second])


def executive_for(root, clock=None, config=None, **kwargs) -> Executive:
    clock = clock if clock is not None else ManualClock()
    runner = TreeRunner(
        root, EventLog(clock), kwargs.pop("watched_keys", ()), kwargs.pop("initial_values", None)
    )
    return Executive(runner, clock=clock, config=config or M4Config(), wait_until=clock.set, **kwargs)


def test_success_result_with_duration_and_node_statistics() -> None:
    executive = executive_for(small_tree())
    result = executive.run()
    assert (result.outcome, result.reason) == (MissionOutcome.SUCCEEDED, ReasonCode.SUCCEEDED)
    assert result.ticks == 3 and result.duration_s == pytest.approx(0.2)  # 10 Hz
    assert result.node_stats["/Mission/Drive"].statuses == {"RUNNING": 2, "SUCCESS": 1}
    assert result.node_stats["/Mission/Check"].ticks == 1
    assert result.node_stats["/Mission"].ticks == 3
    drive = [
        (e.time_s, e.new)
        for e in executive.events.events
        if e.kind == "status" and e.node == "/Mission/Drive"
    ]
    assert drive == [
        (0.0, "RUNNING"),
        (pytest.approx(0.2), "SUCCESS"),
        (pytest.approx(0.2), "INVALID"),
    ]  # halted at the end


def test_tick_rate_comes_from_the_config() -> None:
    config = M4Config(executive=ExecutiveConfig(tick_rate_hz=20.0))
    result = executive_for(small_tree(), config=config).run()
    assert result.duration_s == pytest.approx(0.1)


def test_failure_reason_comes_from_the_failing_leaf() -> None:
    failing = script(step(FAILURE, reason=ReasonCode.FLIGHT_FAILED)).leaf("Fly")
    result = executive_for(small_tree(second=failing)).run()
    assert (result.outcome, result.reason) == (MissionOutcome.FAILED, ReasonCode.FLIGHT_FAILED)


def test_failure_without_a_reason_is_tree_failed() -> None:
    result = executive_for(small_tree(second=script(FAILURE).leaf("Check"))).run()
    assert (result.outcome, result.reason) == (MissionOutcome.FAILED, ReasonCode.TREE_FAILED)


def test_failure_reason_follows_the_failure_path_not_earlier_failures() -> None:
    quiet = script(FAILURE).leaf("Quiet")
    loud = script(step(FAILURE, reason=ReasonCode.TRANSFORM_TIMEOUT)).leaf("Loud")
    selector = py_trees.composites.Selector("Try", memory=False, children=[quiet, loud])
    selector.tick_once()
    assert failure_reason(selector) == ReasonCode.TRANSFORM_TIMEOUT


def test_mission_timeout_cancels_and_halts() -> None:
    forever = script(RUNNING).leaf("Forever")
    config = M4Config(executive=ExecutiveConfig(mission_timeout_s=2.0))
    executive = executive_for(
        py_trees.composites.Sequence("Mission", memory=True, children=[forever]), config=config
    )
    result = executive.run()
    assert (result.outcome, result.reason) == (MissionOutcome.CANCELED, ReasonCode.MISSION_TIMEOUT)
    assert result.duration_s == pytest.approx(2.0)
    assert forever.terminated == [Status.INVALID]


def test_cancel_from_another_thread_on_the_wall_clock() -> None:
    forever = script(RUNNING).leaf("Forever")
    runner = TreeRunner(forever, EventLog(WallClock()))
    executive = Executive(runner, clock=WallClock(), config=M4Config())  # real-time waits, woken by cancel
    threading.Timer(0.05, executive.cancel).start()
    started = time.perf_counter()
    result = executive.run()
    assert (result.outcome, result.reason) == (MissionOutcome.CANCELED, ReasonCode.CANCELED)
    assert time.perf_counter() - started < 1.0
    assert forever.terminated == [Status.INVALID]


class Exploding(py_trees.behaviour.Behaviour):
    def update(self) -> Status:
        raise ZeroDivisionError("leaf bug")


def test_an_exception_in_a_tick_fails_the_mission_and_stops_the_robot() -> None:
    backend = create_backend(None)
    forever = script(RUNNING).leaf("Forever")
    root = py_trees.composites.Parallel(
        "Mission", policy=py_trees.common.ParallelPolicy.SuccessOnAll(), children=[forever, Exploding("Bad")]
    )
    executive = executive_for(root, services=backend.services)
    result = executive.run()
    assert (result.outcome, result.reason) == (MissionOutcome.FAILED, ReasonCode.TREE_FAILED)
    assert forever.terminated == [Status.INVALID]  # halted
    assert backend.services.robot.commands == [ZERO_TWIST]
    errors = [e for e in executive.events.events if e.kind == "tick_error"]
    assert errors and "ZeroDivisionError: leaf bug" in errors[0].detail["error"]


def test_show_tree_gets_a_snapshot_per_tick() -> None:
    snapshots: list[str] = []
    executive_for(small_tree(), show_tree=snapshots.append).run()
    assert len(snapshots) == 3 and "Drive" in snapshots[0] and "Mission" in snapshots[0]


def test_blackboard_changes_are_logged_once_per_change() -> None:
    writer = script(
        step(RUNNING, writes={"/goal": (1.0, 2.0)}),
        step(RUNNING, writes={"/goal": (1.0, 2.0)}),  # same value again: no event
        step(SUCCESS, writes={"/goal": (3.0, 4.0), "/mode": Mode.AERIAL}),
    ).leaf("Writer")
    executive = executive_for(
        writer, watched_keys={"/goal", "/mode"}, initial_values={"/goals": ((1.0, 2.0),)}
    )
    executive.run()
    changes = [(e.tick, e.key, e.value) for e in executive.events.events if e.kind == "blackboard"]
    assert changes == [
        (0, "/goals", [[1.0, 2.0]]),
        (1, "/goal", [1.0, 2.0]),
        (3, "/goal", [3.0, 4.0]),
        (3, "/mode", "aerial"),
    ]


def test_to_json_is_plain_json() -> None:
    plan = found_plan([[0.0, 0.0], [1.0, float("nan")]])
    data = to_json({"plan": plan, "reason": ReasonCode.NO_PATH, "pose": Pose2D(1, 2, 3), "n": np.int64(4)})
    assert data["plan"]["waypoints"] == [[0.0, 0.0], [1.0, "nan"]]
    assert data["plan"]["reason"] == "NONE" and data["reason"] == "NO_PATH"
    assert data["pose"] == {"x": 1, "y": 2, "yaw": 3} and data["n"] == 4
    big = to_json(np.arange(2000, dtype=np.float32).reshape(40, 50))
    assert big == {"shape": [40, 50], "dtype": "float32", "min": 0.0, "max": 1999.0}
    json.dumps(data, allow_nan=False)


def test_event_log_file_has_one_json_object_per_line(tmp_path: Path) -> None:
    clock = ManualClock()
    log = EventLog.to_file(clock, tmp_path / "run" / "events.jsonl")
    writer = script(step(SUCCESS, writes={"/path": np.zeros((3, 2))})).leaf("Plan")
    executive = Executive(
        TreeRunner(writer, log, {"/path"}), clock=clock, config=M4Config(), wait_until=clock.set
    )
    executive.run()
    log.close()
    lines = [json.loads(line) for line in (tmp_path / "run" / "events.jsonl").read_text().splitlines()]
    kinds = [line["kind"] for line in lines]
    assert kinds[0] == "mission_start" and kinds[-1] == "mission_end"
    assert {
        "t": 0.0,
        "tick": 1,
        "kind": "status",
        "node": "/Plan",
        "from": "INVALID",
        "to": "SUCCESS",
        "reason": "NONE",
    } in lines
    assert {"t": 0.0, "tick": 1, "kind": "blackboard", "key": "/path", "value": [[0.0, 0.0]] * 3} in lines


def test_a_tree_takes_one_runner() -> None:
    root = script(SUCCESS).leaf("Only")
    TreeRunner(root, EventLog(ManualClock()))
    with pytest.raises(ValueError, match="already has a TreeRunner"):
        TreeRunner(root, EventLog(ManualClock()))


# --------------------------------------------------------------------------- mission files


def write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


def mission_text(**keys: str) -> str:
    fields = {
        "tree": f"{ROOT / 'trees' / 'default.yaml'}",
        "goals": "[[1.0, 0.0]]",
        **keys,
    }
    return "".join(f"{key}: {value}\n" for key, value in fields.items() if value)


def test_default_mission_is_valid() -> None:
    assert validate_mission(DEFAULT_MISSION) == []
    mission = load_mission(DEFAULT_MISSION)
    assert mission.goals == ((9.0, 5.0), (11.75, 4.2), (11.75, 8.1))
    assert mission.backend == "sim" and mission.config.executive.mission_timeout_s == 300.0
    assert mission.initial_values() == {"/goals": ((9.0, 5.0), (11.75, 4.2), (11.75, 8.1))}


def test_mission_overrides_and_time_limit(tmp_path: Path) -> None:
    path = write(
        tmp_path / "m.yaml",
        mission_text(
            config="{detectors: {no_path_count: 3}, executive: {tick_rate_hz: 20}}", time_limit_s="42"
        ),
    )
    mission = load_mission(path)
    assert mission.config.detectors.no_path_count == 3
    assert mission.config.executive.tick_rate_hz == 20.0
    assert mission.config.executive.mission_timeout_s == 42.0


def errors_of(path: Path) -> list[str]:
    with pytest.raises(TreeLoadError) as raised:
        load_mission(path)
    return [str(error) for error in raised.value.errors]


def test_every_mission_error_is_reported_with_its_line(tmp_path: Path) -> None:
    text = (
        "tree: missing.yaml\n"  # line 1
        "goal: [[1, 2]]\n"  # line 2: typo
        "config:\n"
        "  planner:\n"
        "    replan_rate_hz: fast\n"  # line 5
        "  detector: {spin_duration_s: 1.0}\n"  # line 6
        "plugins: [no_such_plugin_module]\n"  # line 7
        "backend: simm\n"  # line 8
    )
    errors = errors_of(write(tmp_path / "bad.yaml", text))
    joined = "\n".join(errors)
    assert "bad.yaml:1:7: tree file 'missing.yaml' not found" in joined
    assert "bad.yaml:2:1: unknown mission key 'goal'" in joined and "did you mean goals?" in joined
    assert "bad.yaml:5:21: config: 'planner.replan_rate_hz': expected float, found str 'fast'" in joined
    assert "bad.yaml:6:3: config: unknown parameter 'detector'" in joined
    assert "bad.yaml:7:11: plugin module 'no_such_plugin_module' not found" in joined
    assert "bad.yaml:8:10: unknown backend 'simm'" in joined and "did you mean sim?" in joined
    assert "a mission needs goals" in joined


@pytest.mark.parametrize(
    ("goals", "message"),
    [
        ("[]", "a mission needs goals"),
        ("[[1, 2], [3]]", "goal 2 is not [x, y]"),
        ("[[1, .nan]]", "goal 1 is not"),
    ],
)
def test_bad_goals(tmp_path: Path, goals: str, message: str) -> None:
    assert any(message in error for error in errors_of(write(tmp_path / "m.yaml", mission_text(goals=goals))))


def test_time_limit_must_be_positive_and_given_once(tmp_path: Path) -> None:
    bad = write(tmp_path / "a.yaml", mission_text(time_limit_s="-1"))
    assert any("positive number" in error for error in errors_of(bad))
    twice = write(
        tmp_path / "b.yaml", mission_text(time_limit_s="10", config="{executive: {mission_timeout_s: 5}}")
    )
    assert any("given twice" in error for error in errors_of(twice))


def test_mission_syntax_errors_and_duplicate_keys(tmp_path: Path) -> None:
    assert any("YAML syntax error" in e for e in errors_of(write(tmp_path / "a.yaml", "tree: [unclosed\n")))
    duplicate = write(tmp_path / "b.yaml", mission_text() + "goals: [[2, 2]]\n")
    assert any("duplicate key 'goals'" in e for e in errors_of(duplicate))
    assert any("empty mission file" in e for e in errors_of(write(tmp_path / "c.yaml", "")))


def test_a_backend_registers_its_keys_and_checks_them(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    specs = registry()
    lane = BackendSpec(
        name="lane",
        factory="tests.behaviours.fakes:create_backend",
        mission_keys={"lane": "a lane width, m"},
        check="tests.test_executive:lane_check",
    )
    monkeypatch.setitem(specs, "lane", lane)
    path = write(tmp_path / "m.yaml", mission_text(backend="lane", lane="0.5"))
    assert load_mission(path).backend == "lane" and validate_mission(path) == []
    narrow = write(tmp_path / "n.yaml", mission_text(backend="lane", lane="-1"))
    (error,) = validate_mission(narrow)
    assert "lane: expected a positive width" in str(error) and str(error).startswith(str(narrow))
    # A key that no registered backend declares is unknown, as before.
    monkeypatch.delitem(specs, "lane")
    with pytest.raises(TreeLoadError, match="unknown mission key 'lane'"):
        load_mission(path)


def lane_check(mission: Mission) -> list[TreeError]:
    """The ``lane`` backend's check (the test above): its ``lane:`` must be positive."""
    width = load_yaml_file(mission.file, what="mission file").get("lane")
    if isinstance(width, int | float) and width > 0:
        return []
    return [TreeError.at(Location(str(mission.file)), f"lane: expected a positive width, found {width!r}")]


def test_validate_mission_reports_tree_errors(tmp_path: Path) -> None:
    path = write(tmp_path / "m.yaml", mission_text(parameters="{no_such_parameter: 1}"))
    errors = validate_mission(path)
    assert errors and any("no_such_parameter" in str(error) for error in errors)


# --------------------------------------------------------------------------- backends and m4bt run


def test_a_backend_without_its_module_is_not_available(monkeypatch: pytest.MonkeyPatch) -> None:
    with_factory(monkeypatch, "sim", "m4bt.no_such_backend:create_backend")
    with pytest.raises(BackendUnavailableError, match="no 'sim' backend is available yet"):
        resolve_backend("sim")
    with pytest.raises(BackendUnavailableError, match="unknown backend"):
        resolve_backend("nope")


def test_a_backend_plugs_in_through_the_table(monkeypatch: pytest.MonkeyPatch) -> None:
    with_factory(monkeypatch, "sim", "tests.behaviours.fakes:create_backend")
    assert resolve_backend("sim") is create_backend


def test_m4bt_run_says_no_backend_is_available(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    with_factory(monkeypatch, "sim", "m4bt.no_such_backend:create_backend")
    assert cli_main([str(DEFAULT_MISSION)]) == 3
    err = capsys.readouterr().err
    assert "no 'sim' backend is available yet" in err and "nothing was run" in err


def test_m4bt_run_rejects_a_bad_mission_without_a_traceback(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert cli_main([str(write(tmp_path / "m.yaml", "tree: x.yaml\n"))]) == 2
    err = capsys.readouterr().err
    assert "m.yaml:1:7: tree file 'x.yaml' not found" in err and "Traceback" not in err


def test_m4bt_run_help() -> None:
    with pytest.raises(SystemExit) as raised:
        cli_main(["--help"])
    assert raised.value.code == 0


def stop_tree_mission(tmp_path: Path) -> Path:
    tree = write(
        tmp_path / "tree.yaml",
        "inputs: {goals: the goals}\n"
        "root:\n"
        "  sequence: Mission\n"
        "  memory: true\n"
        "  children:\n"
        "    - behaviour: NextGoal\n"
        "    - behaviour: StopRobot\n",
    )
    return write(tmp_path / "m.yaml", f"tree: {tree.name}\ngoals: [[1, 2]]\n")


def test_run_mission_on_a_backend_writes_events(tmp_path: Path) -> None:
    mission = load_mission(stop_tree_mission(tmp_path))
    backend = create_backend(mission)
    events = EventLog.to_file(backend.clock, tmp_path / "events.jsonl")
    result = run_mission(mission, backend, events=events)
    events.close()
    assert result.outcome == MissionOutcome.SUCCEEDED
    lines = [json.loads(line) for line in (tmp_path / "events.jsonl").read_text().splitlines()]
    assert {"key": "/goal", "value": [1.0, 2.0]}.items() <= next(
        line for line in lines if line.get("key") == "/goal"
    ).items()
    assert backend.services.robot.commands == [
        ZERO_TWIST,
        ZERO_TWIST,
    ]  # StopRobot, then the end of the mission


def test_m4bt_run_with_a_backend(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    with_factory(monkeypatch, "sim", "tests.behaviours.fakes:create_backend")
    assert cli_main([str(stop_tree_mission(tmp_path)), "--out", str(tmp_path / "out"), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["outcome"] == "SUCCEEDED" and summary["reason"] == "SUCCEEDED"
    assert (tmp_path / "out" / "events.jsonl").is_file()


def test_sigint_cancels_a_running_mission(tmp_path: Path) -> None:
    # FollowPath waits for a path that never comes: RUNNING until interrupted
    write(tmp_path / "tree.yaml", "inputs: {path: p, odometry: o}\nroot:\n  behaviour: FollowPath\n")
    mission = load_mission(write(tmp_path / "m.yaml", "tree: tree.yaml\ngoals: [[1, 2]]\n"))
    backend = create_backend(mission)
    ticks = []

    def wait_and_interrupt(time_s: float) -> None:
        FakeBackend.wait_until(backend, time_s)
        ticks.append(time_s)
        if len(ticks) == 3:
            signal.raise_signal(signal.SIGINT)

    backend.wait_until = wait_and_interrupt  # type: ignore[method-assign]
    before = signal.getsignal(signal.SIGINT)
    result = run_mission(mission, backend, install_sigint=True)
    assert (result.outcome, result.reason) == (MissionOutcome.CANCELED, ReasonCode.CANCELED)
    assert result.ticks == 3
    assert signal.getsignal(signal.SIGINT) is before
