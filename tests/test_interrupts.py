"""Ctrl-C in ``m4bt run``, sent as real SIGINTs to a real process, and the report of a huge mission."""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from m4bt.config import ReportConfig
from m4bt.executive.events import Event
from m4bt.executive.runner import MissionOutcome, MissionResult
from m4bt.report import write_run_folder
from m4bt.types import ReasonCode
from tests.test_report import EVENTS, blackboard, record

ROOT = Path(__file__).resolve().parents[1]


def long_mission(tmp_path: Path) -> Path:
    """blocked_goal with room for a long run (it is interrupted long before its end)."""
    data = yaml.safe_load((ROOT / "missions" / "blocked_goal.yaml").read_text())
    data |= {"tree": str(ROOT / "trees" / "default.yaml"), "time_limit_s": 300}
    path = tmp_path / "long.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def start_run(tmp_path: Path, out: Path) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "m4bt", "run", str(long_mission(tmp_path)), "--output", str(out)],
        cwd=tmp_path,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=os.environ | {"PYTHONPATH": str(ROOT)},
    )


def wait_for_ticks(process: subprocess.Popen[str], events: Path, timeout_s: float = 150.0) -> None:
    """Return once the mission's tree is ticking (its event log has a status change)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and process.poll() is None:
        if events.exists() and '"kind": "status"' in events.read_text():
            return
        time.sleep(0.2)
    raise AssertionError("the mission never started ticking")


@pytest.mark.slow
def test_ctrl_c_during_start_up_prints_one_line_and_no_traceback(tmp_path: Path) -> None:
    process = start_run(tmp_path, tmp_path / "out")
    # Once numpy is loaded the process runs m4bt's imports (Python's own start-up is done); the
    # mission starts many seconds later (torch, the world, the kernels' warm-up).
    maps = Path(f"/proc/{process.pid}/maps")
    deadline = time.monotonic() + 60.0
    while time.monotonic() < deadline and "numpy" not in maps.read_text():
        time.sleep(0.05)
    process.send_signal(signal.SIGINT)
    _, stderr = process.communicate(timeout=120)
    assert "Traceback" not in stderr, stderr
    assert process.returncode == 130
    assert stderr.strip().splitlines()[-1] == "m4bt run: interrupted"


@pytest.mark.slow
def test_ctrl_c_says_it_is_cancelling_and_writes_the_whole_report(tmp_path: Path) -> None:
    out = tmp_path / "out"
    process = start_run(tmp_path, out)
    wait_for_ticks(process, out / "events.jsonl")
    process.send_signal(signal.SIGINT)
    stdout, stderr = process.communicate(timeout=180)
    assert process.returncode == 1, stderr
    assert "m4bt run: cancelling, writing the report…" in stderr
    assert "Traceback" not in stderr
    assert (out / "report.png").stat().st_size > 0
    assert stdout.startswith("CANCELED in ") and f"report: {out / 'report.png'}" in stdout


@pytest.mark.slow
def test_a_second_ctrl_c_still_writes_the_summary_then_stops(tmp_path: Path) -> None:
    out = tmp_path / "out"
    process = start_run(tmp_path, out)
    wait_for_ticks(process, out / "events.jsonl")
    process.send_signal(signal.SIGINT)
    time.sleep(0.05)
    process.send_signal(signal.SIGINT)
    _, stderr = process.communicate(timeout=180)
    assert "Traceback" not in stderr, stderr
    assert process.returncode == 130
    assert "m4bt run: cancelling, writing the report…" in stderr
    assert (
        stderr.strip().splitlines()[-1]
        == f"m4bt run: interrupted: wrote {out / 'summary.json'}, not the report"
    )
    summary = json.loads((out / "summary.json").read_text())
    assert summary["outcome"] == "CANCELED" and summary["robot_stopped"] is True
    assert not (out / "report.png").exists()


@pytest.mark.timeout(120)
def test_the_report_of_a_mission_of_10000_goals_is_written(tmp_path: Path) -> None:
    """The labels are capped (ReportConfig.max_labels_drawn): 10,000 goals and 2,000 mode switches
    draw in seconds, not minutes (the pytest timeout above guards it)."""
    goals = tuple((1.0 + (i % 80) * 0.1, 1.0 + (i // 80) * 0.01) for i in range(10_000))
    events = [EVENTS[0]] + [blackboard(0.001 * i, "/goal", list(goal)) for i, goal in enumerate(goals)]
    events += [blackboard(0.1 + 0.001 * i, "/mode", "aerial" if i % 2 else "ground") for i in range(2000)]
    events.append(Event(12.1, 121, "mission_end", detail={"outcome": "SUCCEEDED", "reason": "SUCCEEDED"}))
    result = MissionResult(MissionOutcome.SUCCEEDED, ReasonCode.SUCCEEDED, 12.1, {}, 121)
    summary = write_run_folder(
        tmp_path, Path("m.yaml"), result, events, dataclasses.replace(record(), goals=goals), ReportConfig()
    )
    assert (tmp_path / "report.png").stat().st_size > 0
    assert summary["goals_reached"] == 10_000 and len(summary["goals"]) == 10_000
    assert summary["mode_switches"] == 1999  # the first "ground" is where the robot already was
