"""One mission, two backends: the in-process simulator and the ROS nodes give the same run.

The same mission file runs through :func:`~m4bt.executive.runner.run_mission` on the ``sim``
backend, then through ``m4bt ros sim`` + ``m4bt ros perception`` + ``m4bt ros executive`` on real
DDS. Both build their services with :func:`m4bt.stack.build_services`, so both must end the
same way, with the same trail of reasons, along paths that agree.

Tolerance of the paths (``PATH_TOLERANCE_M``, 0.3 m): the runs differ in what the services are
fed, not in the services. Over ROS the map is built in real time from the scans that the
perception node had time to fuse (it skips scans while busy; the simulator fuses every one), and
it reaches the executive at 2 Hz, so the first plans see less of the floor; the pose comes
through the LiDAR mount from simulated FAST-LIO. A path is planned on 0.1 m cells and pruned
by line of sight, so one cell of difference in what is known near the box moves a waypoint by
up to a cell diagonal (0.14 m) and the pruned segment beside it by about as much again. Beyond
0.3 m the paths would pass the box differently, which a shared service stack must not do.
"""

from __future__ import annotations

import itertools
import json
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from conftest import NodeProcess

from m4bt.executive.backends import resolve_backend
from m4bt.executive.events import EventLog
from m4bt.executive.mission import load_mission
from m4bt.executive.runner import run_mission

WaitFor = Callable[[Callable[[], bool], float, str | Callable[[], str]], None]
StartM4bt = Callable[..., NodeProcess]
MISSION = Path(__file__).resolve().parent / "missions" / "same_mission.yaml"
PATH_TOLERANCE_M = 0.3
RUN_TIMEOUT_S = 150.0


def reason_trail(events: list[dict[str, Any]]) -> list[str]:
    """The reasons that nodes gave, in order, each once where it repeats (SUCCEEDED by the mission)."""
    trail: list[str] = []
    for event in events:
        reason = event.get("reason", "NONE") if event["kind"] in ("status", "mission_end") else "NONE"
        if reason not in ("NONE", "") and (not trail or trail[-1] != reason):
            trail.append(reason)
    return trail


def paths(events: list[dict[str, Any]]) -> list[np.ndarray]:
    return [
        np.asarray(event["value"], dtype=np.float64)
        for event in events
        if event["kind"] == "blackboard" and event["key"] == "/path" and isinstance(event["value"], list)
    ]


def sampled(path: np.ndarray) -> np.ndarray:
    """The path's points every 0.05 m or closer, its vertices included."""
    points = [path[0]]
    for start, end in itertools.pairwise(path):
        steps = max(1, math.ceil(math.dist(start, end) / 0.05))
        points += [start + (end - start) * k / steps for k in range(1, steps + 1)]
    return np.asarray(points)


def farthest_from(a: np.ndarray, b: np.ndarray) -> float:
    """How far the point of path ``a`` farthest from path ``b`` lies from it (m, sampled)."""
    gaps = np.linalg.norm(sampled(a)[:, None, :] - sampled(b)[None, :, :], axis=2)
    return float(gaps.min(axis=1).max())


@pytest.mark.timeout(300)
def test_the_same_mission_runs_alike_in_process_and_over_ros(
    start_m4bt: StartM4bt, wait_for: WaitFor, tmp_path: Path
) -> None:
    mission = load_mission(MISSION)
    backend = resolve_backend(mission.backend)(mission)
    log = EventLog(backend.clock)
    try:
        in_process = run_mission(mission, backend, events=log)
    finally:
        backend.close()
    sim_events = [event.to_json() for event in log.events]
    assert in_process.outcome.value == "SUCCEEDED", reason_trail(sim_events)

    out = tmp_path / "ros-run"
    processes = {
        "sim": start_m4bt("ros", "sim", "--mission", str(MISSION)),
        "perception": start_m4bt("ros", "perception", "--mission", str(MISSION)),
        "executive": start_m4bt(
            "ros", "executive", "--mission", str(MISSION), "--exit-after-mission", "--out", str(out)
        ),
    }

    def outputs() -> str:
        return "\n".join(f"--- {name}\n{node.output()[-2500:]}" for name, node in processes.items())

    executive = processes["executive"].process
    wait_for(lambda: executive.poll() is not None, RUN_TIMEOUT_S, lambda: f"the ROS run's end\n{outputs()}")
    ros_events = [json.loads(line) for line in (out / "events-1.jsonl").read_text().splitlines()]
    assert executive.returncode == 0, outputs()

    # The same outcome and the same trail of reasons ...
    ros_end = next(event for event in ros_events if event["kind"] == "mission_end")
    sim_end = next(event for event in sim_events if event["kind"] == "mission_end")
    assert (ros_end["outcome"], ros_end["reason"]) == (sim_end["outcome"], sim_end["reason"])
    assert reason_trail(ros_events) == reason_trail(sim_events)
    # ... along paths that agree, each ending at the goal: the first paths both ways, and the last
    # ones where they overlap (a kept path is the rest of the one before, from the robot on).
    sim_paths, ros_paths = paths(sim_events), paths(ros_events)
    assert sim_paths and ros_paths
    for path in (sim_paths[0], ros_paths[0], sim_paths[-1], ros_paths[-1]):
        assert path[-1].tolist() == list(mission.goals[0])
    first = max(farthest_from(sim_paths[0], ros_paths[0]), farthest_from(ros_paths[0], sim_paths[0]))
    assert first <= PATH_TOLERANCE_M, (sim_paths[0], ros_paths[0])
    last = min(farthest_from(sim_paths[-1], ros_paths[-1]), farthest_from(ros_paths[-1], sim_paths[-1]))
    assert last <= PATH_TOLERANCE_M, (sim_paths[-1], ros_paths[-1])
