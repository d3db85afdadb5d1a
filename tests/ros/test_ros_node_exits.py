"""How the nodes end: a ``stopped`` line on SIGINT, exit 2 without a traceback for bad input, exit 3
when a callback raises."""

from __future__ import annotations

import json
import signal
import threading
import time
from collections.abc import Callable
from pathlib import Path

import pytest
from conftest import NodeProcess

from m4bt.config import M4Config
from m4bt.exits import EXIT_INTERNAL_ERROR

MISSION = Path(__file__).resolve().parent / "missions" / "ros_executive.yaml"


def events_of(node: NodeProcess) -> list[str]:
    """The ``event`` of each JSON line the node printed."""
    found = []
    for line in node.output().splitlines():
        if line.startswith("{"):
            found.append(json.loads(line).get("event", ""))
    return found


def test_the_executive_prints_stopped_on_sigint(
    start_m4bt: Callable[..., NodeProcess], wait_for: Callable[..., None]
) -> None:
    executive = start_m4bt("ros", "executive", "--mission", str(MISSION), "--wait-for-goal")
    wait_for(lambda: "started" in events_of(executive), 120.0, executive.output)
    executive.process.send_signal(signal.SIGINT)
    assert executive.process.wait(timeout=60) == 0, executive.output()
    assert events_of(executive)[-1] == "stopped"
    assert "Traceback" not in executive.output()


def test_perception_with_a_corrupt_weights_file_exits_2_without_a_traceback(
    start_m4bt: Callable[..., NodeProcess], tmp_path: Path
) -> None:
    weights = tmp_path / "bad.pt"
    weights.write_bytes(b"not a weights file" * 64)
    mission = tmp_path / "m.yaml"
    mission.write_text(_with_weights(MISSION.read_text(), weights))
    perception = start_m4bt("ros", "perception", "--mission", str(mission))
    assert perception.process.wait(timeout=120) == 2, perception.output()
    output = perception.output()
    assert f"m4bt ros perception: cannot read traversability weights {weights}" in output
    assert "Traceback" not in output


def _with_weights(mission_text: str, weights: Path) -> str:
    """The mission, its tree named by absolute path, with ``config.traversability.weights_path`` set."""
    tree = (MISSION.parent / "../../../trees/default.yaml").resolve()
    lines = [f"tree: {tree}" if line.startswith("tree:") else line for line in mission_text.splitlines()]
    text = "\n".join(lines) + "\n"
    assert "\nconfig:\n" in text
    return text.replace("\nconfig:\n", f"\nconfig:\n  traversability: {{weights_path: {weights}}}\n", 1)


def test_a_callback_that_raises_stops_the_node_which_exits_3(capsys: pytest.CaptureFixture[str]) -> None:
    """A bug in a callback must not leave a node running deaf: its stop event is set (so ``serve``
    stops its hardware and returns) and the node exits with the internal-error status."""
    from std_msgs.msg import String

    from m4bt.ros.node_main import run_node
    from m4bt.ros.runtime import RosRuntime

    stopped_by_failure = []

    def serve(ros: RosRuntime, config: M4Config, stop: threading.Event) -> int:
        def on_message(msg: String) -> None:
            raise ValueError(f"cannot handle {msg.data!r}")

        ros.node.create_subscription(String, "m4bt_test/poison", on_message, 10)
        with RosRuntime("test_poison_sender") as sender:
            publisher = sender.node.create_publisher(String, "m4bt_test/poison", 10)
            deadline_s = time.monotonic() + 30.0
            while not stop.is_set() and time.monotonic() < deadline_s:
                publisher.publish(String(data="poison"))
                stop.wait(0.1)
        stopped_by_failure.append(stop.is_set())
        return 0

    handlers = {signum: signal.getsignal(signum) for signum in (signal.SIGINT, signal.SIGTERM)}
    try:  # run_node installs the node's own SIGINT and SIGTERM handlers
        status = run_node("m4bt ros test", "test_poisoned_node", None, [], [], serve)
    finally:
        for signum, handler in handlers.items():
            signal.signal(signum, handler)
    assert stopped_by_failure == [True]
    assert status == EXIT_INTERNAL_ERROR
    assert "m4bt ros test: internal error: ValueError: cannot handle 'poison'" in capsys.readouterr().err
