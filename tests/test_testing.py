"""The public test harness: scripts, substitution, ticking, event patterns and assertions."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import py_trees
import pytest
from py_trees.common import Status

from m4bt import testing
from m4bt.executive.events import Event
from m4bt.testing import (
    FAILURE,
    RUNNING,
    SUCCESS,
    InlineExecutor,
    ScriptedLeaf,
    TreeHarness,
    as_status,
    event_matches,
    script,
    step,
)
from m4bt.types import ReasonCode

ROOT = Path(__file__).parents[1]
TREE = ROOT / "trees" / "default.yaml"
SUBTREE = ROOT / "trees" / "transform_to_aerial.yaml"
BYPASS = {
    "StopRobot": script(SUCCESS),
    "ToAerial": script(RUNNING, SUCCESS),
    "FlyToTarget": script(RUNNING, SUCCESS),
    "ToGround": script(SUCCESS),
    "ResetDetectors": script(SUCCESS),
}


def test_script_plays_steps_then_repeats() -> None:
    played = script(RUNNING, step(FAILURE, times=2), "success")
    assert [played.at(i).status for i in range(6)] == [RUNNING, FAILURE, FAILURE, SUCCESS, SUCCESS, SUCCESS]
    then = script(RUNNING, then=FAILURE)
    assert [then.at(i).status for i in range(3)] == [RUNNING, FAILURE, FAILURE]


def test_bad_scripts_are_refused() -> None:
    with pytest.raises(ValueError, match="at least one step"):
        script()
    with pytest.raises(ValueError, match="not a status"):
        script("DONE")
    with pytest.raises(ValueError, match="times must be >= 1"):
        step(SUCCESS, times=0)
    assert as_status("running") is Status.RUNNING


def test_scripted_leaf_writes_through_its_ports_and_absolute_keys() -> None:
    py_trees.blackboard.Blackboard.clear()
    leaf = script(step(SUCCESS, writes={"path": [1, 2], "/note": "x"}, reason=ReasonCode.NO_PATH)).leaf(
        "Plan", {"path": "/ground/path"}
    )
    leaf.tick_once()
    assert py_trees.blackboard.Blackboard.storage["/ground/path"] == [1, 2]
    assert py_trees.blackboard.Blackboard.storage["/note"] == "x"
    assert leaf.reason == ReasonCode.NO_PATH and leaf.ticks == 1 and leaf.initialised == 1
    with pytest.raises(KeyError, match="neither one of its ports"):
        script(step(SUCCESS, writes={"paht": 1})).leaf("Plan", {"path": "/p"})


def test_substitution_by_name_path_and_behaviour_first_match_wins() -> None:
    tree = testing.load(
        SUBTREE,
        substitute={
            "ToGround": script(FAILURE),  # a node name
            "*/TransformToAerial/StopRobot": script(SUCCESS),  # a path glob
            "TransformTo": script(SUCCESS),  # a behaviour name: ToAerial (ToGround matched first)
            "Fly*": script(SUCCESS),
            "ResetDetectors": script(SUCCESS),
        },
        inputs={"/target": (1.0, 1.0)},
    )
    assert all(isinstance(node, ScriptedLeaf) for node in tree.root.children)
    assert tree.tick() == FAILURE
    tree.assert_order("ToAerial:SUCCESS", "ToGround:FAILURE", "TransformToAerial:FAILURE")


def test_a_pattern_that_matches_nothing_is_an_error() -> None:
    with pytest.raises(ValueError, match="matched no leaf: \\['NoSuchLeaf'\\]"):
        testing.load(
            SUBTREE, substitute={**BYPASS, "NoSuchLeaf": script(SUCCESS)}, inputs={"/target": (0, 0)}
        )


def test_a_subtree_file_and_a_named_subtree_load_alone() -> None:
    alone = testing.load(SUBTREE, substitute=BYPASS, inputs={"/target": (1.0, 1.0)})
    assert alone.tick_until(SUCCESS, max_ticks=5) == 3
    named = testing.load(TREE, subtree="TransformToAerial", substitute=BYPASS, inputs={"/target": (1.0, 1.0)})
    assert named.root.name == "TransformToAerial"
    assert named.tick_until("FlyToTarget:SUCCESS", max_ticks=5) == 3


def test_unsubstituted_leaves_are_real_and_run_on_the_manual_clock() -> None:
    tree = testing.load(
        SUBTREE,
        substitute={name: make for name, make in BYPASS.items() if name != "ResetDetectors"},
        inputs={"/target": (1.0, 1.0)},
    )
    tree.clock.set(7.5)
    tree.tick_until(SUCCESS, max_ticks=5)
    assert tree.blackboard("/detector_reset_s") == pytest.approx(7.7)  # the third tick
    assert tree.blackboard("/nothing", "default") == "default"


def test_tick_until_a_predicate_and_its_failure_message() -> None:
    tree = testing.load(
        SUBTREE, substitute={**BYPASS, "FlyToTarget": script(RUNNING)}, inputs={"/target": (0, 0)}
    )
    assert tree.tick_until(lambda harness: harness.clock.now() >= 0.5, max_ticks=10) == 5
    with pytest.raises(AssertionError, match="did not hold within 3 ticks; root is RUNNING") as raised:
        tree.tick_until(SUCCESS, max_ticks=3)
    assert "FlyToTarget" in str(raised.value)


def test_assert_order_and_assert_never_explain_failures() -> None:
    tree = testing.load(SUBTREE, substitute=BYPASS, inputs={"/target": (0, 0)})
    tree.tick_until(SUCCESS)
    matched = tree.assert_order(
        "StopRobot:SUCCESS", "FlyToTarget:RUNNING->SUCCESS", "TransformToAerial:SUCCESS"
    )
    assert [event.node.rsplit("/", 1)[1] for event in matched] == [
        "StopRobot",
        "FlyToTarget",
        "TransformToAerial",
    ]
    with pytest.raises(AssertionError, match="no event matches 'StopRobot:SUCCESS' after"):
        tree.assert_order("FlyToTarget:SUCCESS", "StopRobot:SUCCESS")
    tree.assert_never("*:FAILURE")
    with pytest.raises(AssertionError, match="matched 1 events"):
        tree.assert_never("ToGround:SUCCESS")


def status_event(node: str, old: str, new: str, reason: str = "NONE") -> Event:
    return Event(0.0, 1, "status", node=node, old=old, new=new, reason=reason)


def test_event_patterns() -> None:
    event = status_event("/Mission/Navigate/AerialNeeded/Spin", "FAILURE", "SUCCESS", "SPIN")
    for pattern in (
        "Spin:SUCCESS",
        "*/AerialNeeded/Spin:SUCCESS",
        "AerialNeeded/Spin:*",
        "Sp?n:FAILURE->SUCCESS",
    ):
        assert event_matches(event, pattern), pattern
    assert event_matches(event, "Spin:SUCCESS[SPIN]") and event_matches(event, "Spin:SUCCESS[*]")
    for pattern in (
        "Spin:FAILURE",
        "Spin:RUNNING->SUCCESS",
        "Spin:SUCCESS[STUCK]",
        "Spinning:SUCCESS",
        "pin:SUCCESS",
    ):
        assert not event_matches(event, pattern), pattern
    key = Event(0.0, 1, "blackboard", key="/switch_reason", value="NO_PATH")
    assert event_matches(key, "/switch_reason") and event_matches(key, "/switch_reason=NO_PATH")
    assert not event_matches(key, "/switch_reason=SPIN") and not event_matches(key, "Spin:SUCCESS")
    goal = Event(0.0, 1, "blackboard", key="/goal", value=[1.0, 2.0])
    assert event_matches(goal, "/goal=[1.0,2.0]")
    fired = Event(0.0, 1, "detector_fired", node="Spin", detail={"reason": "SPIN"})
    assert event_matches(fired, "detector_fired:Spin") and event_matches(fired, "detector_fired")
    assert not event_matches(fired, "detector_fired:Stuck")


def test_a_hand_built_tree_in_the_harness() -> None:
    leaves = [script(RUNNING, SUCCESS).leaf("A"), script(SUCCESS).leaf("B")]
    root = py_trees.composites.Sequence("Root", memory=True, children=leaves)
    tree = TreeHarness(root, clock=testing.ManualClock(), period_s=0.5)
    assert tree.tick(2) == SUCCESS and tree.clock.now() == 1.0
    assert tree.transitions()[:3] == [
        (1, "/Root/A", "INVALID", "RUNNING"),
        (1, "/Root", "INVALID", "RUNNING"),
        (2, "/Root/A", "RUNNING", "SUCCESS"),
    ]
    assert tree.node_stats()["/Root/A"].ticks == 2
    with pytest.raises(KeyError, match="0 nodes match"):
        tree.node("C")


def test_inline_executor_runs_at_once_and_keeps_errors() -> None:
    executor = InlineExecutor()
    assert executor.submit(lambda x: x * 2, 21).result() == 42

    def broken() -> None:
        raise OSError("nope")

    assert isinstance(executor.submit(broken).exception(), OSError)


def test_the_harness_needs_no_ros() -> None:
    code = "import sys, m4bt.testing, m4bt.executive, m4bt.behaviours; print('rclpy' in sys.modules)"
    completed = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT
    )
    assert completed.stdout.strip() == "False"


def test_patterns_with_a_full_node_path_match_that_node() -> None:
    tree = testing.load(
        SUBTREE, substitute={**BYPASS, "FlyToTarget": script(RUNNING)}, inputs={"/target": (0, 0)}
    )
    tree.tick(4)
    assert tree.find("/TransformToAerial/FlyToTarget:RUNNING")
    with pytest.raises(AssertionError, match="matched 1 events"):
        tree.assert_never("/TransformToAerial/FlyToTarget:RUNNING")
    assert event_matches(status_event("/A/B", "RUNNING", "SUCCESS"), "/A/B:SUCCESS")
    assert not event_matches(status_event("/A/B", "RUNNING", "SUCCESS"), "/A/C:SUCCESS")


@pytest.mark.parametrize(
    "pattern",
    [
        "/Mission/Navigate/FollowPath:RUNNING",  # a path that is not in this tree
        "FlyToTraget:RUNNING",  # a typo
        "/no_such_key",
        "/no_such_key=1",
        "detector_fired:NoSuchNode",
    ],
)
def test_a_pattern_that_can_match_nothing_is_an_error(pattern: str) -> None:
    tree = testing.load(SUBTREE, substitute=BYPASS, inputs={"/target": (0, 0)})
    tree.tick_until(SUCCESS)
    for check in (tree.assert_never, tree.find, tree.assert_order, tree.tick_until):
        with pytest.raises(ValueError, match=r"names blackboard key|matches no node"):
            check(pattern)


def test_a_fired_timeout_ends_the_mission_with_reason_timeout(tmp_path: Path) -> None:
    tree_file = tmp_path / "t.yaml"
    tree_file.write_text(
        "root:\n  timeout: Deadline\n  seconds: 1.0\n  child:\n    behaviour: StopRobot\n", encoding="utf-8"
    )
    tree = testing.load(tree_file, substitute={"StopRobot": script(RUNNING)})
    result = tree.executive().run()
    assert result.reason == ReasonCode.TIMEOUT
    tree.assert_order("/Deadline:RUNNING->FAILURE[TIMEOUT]")
