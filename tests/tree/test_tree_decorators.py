"""Each decorator and the guard, built from YAML, ticked on a manual clock."""

from __future__ import annotations

from pathlib import Path

import pytest
from py_trees.common import Status

from m4bt.clock import ManualClock
from m4bt.tree import LoadedTree, load_tree
from tests.tree.tree_testing import REGISTRY, RecordingLeaf, write


def decorated(
    tmp_path: Path, kind: str, script: list[str], args: str = "", clock: ManualClock | None = None
) -> LoadedTree:
    """A tree whose root is ``kind`` (with ``args`` lines) over a Scripted leaf named Child."""
    text = f"root:\n  {kind}: D\n{args}  child:\n    behaviour: Scripted\n    name: Child\n"
    text += f"    params: {{script: [{', '.join(script)}]}}\n"
    return load_tree(write(tmp_path, "t.yaml", text), registry=REGISTRY, clock=clock or ManualClock())


def child_of(tree: LoadedTree) -> RecordingLeaf:
    child = tree.nodes["/D/Child"].behaviour
    assert isinstance(child, RecordingLeaf)
    return child


def tick(tree: LoadedTree, times: int = 1) -> list[Status]:
    statuses = []
    for _ in range(times):
        tree.root.tick_once()
        statuses.append(tree.root.status)
    return statuses


def test_inverter(tmp_path: Path) -> None:
    tree = decorated(tmp_path, "inverter", ["SUCCESS", "FAILURE", "RUNNING"])
    assert tick(tree, 3) == [Status.FAILURE, Status.SUCCESS, Status.RUNNING]


def test_retry_ticks_again_after_failures_up_to_attempts(tmp_path: Path) -> None:
    tree = decorated(tmp_path, "retry", ["FAILURE", "FAILURE", "SUCCESS"], "  attempts: 3\n")
    assert tick(tree, 3) == [Status.RUNNING, Status.RUNNING, Status.SUCCESS]
    gives_up = decorated(tmp_path, "retry", ["FAILURE"], "  attempts: 2\n")
    assert tick(gives_up, 2) == [Status.RUNNING, Status.FAILURE]
    assert child_of(gives_up).ticks == 2


def test_repeat_until_times_successes(tmp_path: Path) -> None:
    tree = decorated(tmp_path, "repeat", ["SUCCESS"], "  times: 3\n")
    assert tick(tree, 3) == [Status.RUNNING, Status.RUNNING, Status.SUCCESS]
    failing = decorated(tmp_path, "repeat", ["SUCCESS", "FAILURE"], "  times: 3\n")
    assert tick(failing, 2) == [Status.RUNNING, Status.FAILURE]


def test_timeout_fails_and_halts_the_child_at_the_deadline(tmp_path: Path) -> None:
    clock = ManualClock()
    tree = decorated(tmp_path, "timeout", ["RUNNING"], "  seconds: 1.0\n", clock)
    child = child_of(tree)
    assert tick(tree) == [Status.RUNNING]
    clock.advance(0.99)
    assert tick(tree) == [Status.RUNNING]
    clock.advance(0.01)
    assert tick(tree) == [Status.FAILURE]
    assert child.ticks == 2, "the child is not ticked again once the deadline has passed"
    assert child.halts == 1 and child.status == Status.INVALID
    assert tree.root.feedback_message == "timed out after 1 s"
    clock.advance(5.0)
    assert tick(tree) == [Status.RUNNING], "a new run starts a new deadline"


def test_timeout_passes_a_finished_child_through(tmp_path: Path) -> None:
    clock = ManualClock()
    tree = decorated(tmp_path, "timeout", ["RUNNING", "SUCCESS"], "  seconds: 2\n", clock)
    assert tick(tree) == [Status.RUNNING]
    clock.advance(1.5)
    assert tick(tree) == [Status.SUCCESS]


def test_oneshot_on_completion_keeps_the_first_result(tmp_path: Path) -> None:
    tree = decorated(tmp_path, "oneshot", ["FAILURE", "SUCCESS"])
    assert tick(tree, 3) == [Status.FAILURE] * 3
    assert child_of(tree).ticks == 1


def test_oneshot_on_success_retries_failures(tmp_path: Path) -> None:
    tree = decorated(tmp_path, "oneshot", ["FAILURE", "SUCCESS", "FAILURE"], "  policy: on_success\n")
    assert tick(tree, 4) == [Status.FAILURE, Status.SUCCESS, Status.SUCCESS, Status.SUCCESS]
    assert child_of(tree).ticks == 2


@pytest.mark.parametrize(
    ("kind", "child", "expected"),
    [
        ("failure_is_success", "FAILURE", Status.SUCCESS),
        ("failure_is_running", "FAILURE", Status.RUNNING),
        ("success_is_failure", "SUCCESS", Status.FAILURE),
        ("success_is_running", "SUCCESS", Status.RUNNING),
        ("running_is_failure", "RUNNING", Status.FAILURE),
        ("running_is_success", "RUNNING", Status.SUCCESS),
    ],
)
def test_status_converters(tmp_path: Path, kind: str, child: str, expected: Status) -> None:
    assert tick(decorated(tmp_path, kind, [child])) == [expected]


@pytest.mark.parametrize(
    ("kind", "unchanged"),
    [("failure_is_success", "SUCCESS"), ("success_is_failure", "FAILURE"), ("running_is_failure", "SUCCESS")],
)
def test_status_converters_leave_other_statuses(tmp_path: Path, kind: str, unchanged: str) -> None:
    assert tick(decorated(tmp_path, kind, [unchanged])) == [Status[unchanged]]


def test_guard_halts_the_child_when_the_condition_fails(tmp_path: Path) -> None:
    text = """
    root:
      guard: G
      condition:
        behaviour: Scripted
        name: Ok
        params: {script: [SUCCESS, SUCCESS, FAILURE, SUCCESS]}
      child:
        behaviour: Scripted
        name: Work
        params: {script: [RUNNING]}
    """
    tree = load_tree(write(tmp_path, "t.yaml", text), registry=REGISTRY)
    work = tree.nodes["/G/Work"].behaviour
    assert isinstance(work, RecordingLeaf)
    assert tick(tree, 2) == [Status.RUNNING, Status.RUNNING]
    assert tick(tree) == [Status.FAILURE]
    assert work.halts == 1 and work.ticks == 2
    assert tick(tree) == [Status.RUNNING]
    assert work.ticks == 3


def test_rate_limiter_ticks_the_child_at_most_hz(tmp_path: Path) -> None:
    clock = ManualClock()
    tree = decorated(tmp_path, "rate_limiter", ["SUCCESS"], "  hz: 2\n", clock)
    statuses = []
    for _ in range(11):  # 0.0 .. 1.0 s at 10 Hz
        statuses += tick(tree)
        clock.advance(0.1)
    assert child_of(tree).ticks == 3  # at 0.0, 0.5 and 1.0 s
    assert statuses == [Status.SUCCESS] * 11  # the last result, between child ticks


def test_rate_limiter_between_running_as_nav2(tmp_path: Path) -> None:
    clock = ManualClock()
    tree = decorated(tmp_path, "rate_limiter", ["FAILURE"], "  hz: 5\n  between: running\n", clock)
    assert tick(tree) == [Status.FAILURE]
    clock.advance(0.1)
    assert tick(tree) == [Status.RUNNING]
    clock.advance(0.1)
    assert tick(tree) == [Status.FAILURE]
    assert child_of(tree).ticks == 2


def test_rate_limiter_ticks_a_running_child_every_tick(tmp_path: Path) -> None:
    clock = ManualClock()
    tree = decorated(
        tmp_path, "rate_limiter", ["RUNNING", "RUNNING", "SUCCESS", "SUCCESS"], "  hz: 1\n", clock
    )
    for _ in range(4):
        tick(tree)
        clock.advance(0.1)
    assert child_of(tree).ticks == 3  # RUNNING, RUNNING, SUCCESS; then it waits for the period
    assert tree.root.status == Status.SUCCESS


def test_rate_limiter_restarts_a_child_interrupted_while_running(tmp_path: Path) -> None:
    clock = ManualClock()
    tree = decorated(tmp_path, "rate_limiter", ["SUCCESS", "RUNNING"], "  hz: 1\n", clock)
    tick(tree)
    clock.advance(1.0)
    assert tick(tree) == [Status.RUNNING]
    tree.root.stop(Status.INVALID)  # a higher-priority branch took over
    clock.advance(0.1)
    tick(tree)
    assert child_of(tree).ticks == 3, "halted while RUNNING: the child starts again at once"


def test_rate_limiter_ticks_the_child_again_after_a_halt(tmp_path: Path) -> None:
    # A patrol leg: Plan succeeded, the leg was halted, the next leg starts within 1/hz.
    clock = ManualClock()
    tree = decorated(tmp_path, "rate_limiter", ["SUCCESS", "FAILURE"], "  hz: 1\n", clock)
    assert tick(tree) == [Status.SUCCESS]
    tree.root.stop(Status.INVALID)
    clock.advance(0.1)
    assert tick(tree) == [Status.FAILURE], "re-entered after a halt: the child is ticked, not the cache"
    assert child_of(tree).ticks == 2


def test_retry_around_rate_limiter_ticks_the_child_on_every_attempt(tmp_path: Path) -> None:
    text = """
    root:
      retry: R
      attempts: 3
      child:
        rate_limiter: Limit
        hz: 1
        child:
          behaviour: Scripted
          name: Plan
          params: {script: [FAILURE, SUCCESS]}
    """
    clock = ManualClock()
    tree = load_tree(write(tmp_path, "t.yaml", text), registry=REGISTRY, clock=clock)
    plan = tree.nodes["/R/Limit/Plan"].behaviour
    assert isinstance(plan, RecordingLeaf)
    statuses = []
    for _ in range(2):
        statuses += tick(tree)
        clock.advance(0.1)
    assert statuses == [Status.RUNNING, Status.SUCCESS]
    assert plan.ticks == 2, "a cached failure is not an attempt"


@pytest.mark.parametrize("seconds", [1.0, 7.0])
def test_timeout_fires_on_the_tick_of_its_deadline(tmp_path: Path, seconds: float) -> None:
    clock = ManualClock()
    tree = decorated(tmp_path, "timeout", ["RUNNING"], f"  seconds: {seconds}\n", clock)
    ticks = 0
    while tick(tree) == [Status.RUNNING]:
        ticks += 1
        clock.advance(0.1)  # 10 Hz: the steps add up to slightly less than the deadline
    assert ticks == round(seconds * 10)


def test_a_fired_timeout_has_the_timeout_reason(tmp_path: Path) -> None:
    from m4bt.executive.runner import failure_reason
    from m4bt.types import ReasonCode

    clock = ManualClock()
    tree = decorated(tmp_path, "timeout", ["RUNNING"], "  seconds: 1\n", clock)
    tick(tree)
    clock.advance(1.0)
    assert tick(tree) == [Status.FAILURE]
    assert failure_reason(tree.root) == ReasonCode.TIMEOUT
    clock.advance(0.1)
    assert tick(tree) == [Status.RUNNING]
    assert tree.root.reason == ReasonCode.NONE, "a new run clears the reason"
