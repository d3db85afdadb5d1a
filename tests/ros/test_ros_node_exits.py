"""How the nodes end: a ``stopped`` line on SIGINT, exit 2 without a traceback for bad input."""

from __future__ import annotations

import json
import signal
from collections.abc import Callable
from pathlib import Path

from conftest import NodeProcess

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
