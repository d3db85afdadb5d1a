"""``m4bt replay``: report.png again, the state at T, cut logs (a killed run), other versions."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from matplotlib.image import imread
from mcap.writer import Writer
from observe_missions import ROOT, corridor_mission

from m4bt.observe.btlog import read_btlog
from m4bt.observe.replay import read_run
from m4bt.replay import cli_main


def read_run_paths(xml: str) -> list[str]:
    import xml.etree.ElementTree as ElementTree

    return [node.get("_fullpath", "") for node in ElementTree.fromstring(xml).iter() if node.get("_uid")]


def events_of(folder: Path) -> list[dict[str, Any]]:
    return [json.loads(line) for line in (folder / "events.jsonl").read_text().splitlines()]


def test_replay_draws_the_same_report_again(run_folder: Path, tmp_path: Path) -> None:
    output = tmp_path / "again.png"
    assert cli_main([str(run_folder), "--output", str(output)]) == 0
    first, again = imread(run_folder / "report.png"), imread(output)
    assert first.shape == again.shape
    assert float(np.mean(np.abs(first - again))) < 0.01


def test_the_state_at_t_is_the_event_logs(run_folder: Path, capsys: pytest.CaptureFixture[str]) -> None:
    events = events_of(run_folder)
    at_s = 4.0
    assert cli_main([str(run_folder), "--at", str(at_s), "--json"]) == 0
    state = json.loads(capsys.readouterr().out)
    last_tick = max(e["tick"] for e in events if e["t"] <= at_s and e["kind"] != "mission_end")
    tree: dict[str, str] = {}
    board: dict[str, Any] = {}
    for event in events:
        if event["tick"] > last_tick:
            break
        if event["kind"] == "status":
            tree[event["node"]] = event["to"]
        elif event["kind"] == "blackboard":
            board[event["key"]] = event["value"]
    assert state["tick"] == last_tick
    assert {path: s for path, s in state["tree"].items() if s != "IDLE"} == {
        path: s for path, s in tree.items() if s != "INVALID"
    }
    assert next(iter(state["tree"])) == "/Mission" and len(state["tree"]) > 20
    assert state["blackboard"] == board
    assert state["mode"] == board.get("/mode", "ground")


def test_a_cut_log_replays_what_it_has_and_says_where_it_ends(
    run_folder: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    cut = tmp_path / "cut"
    shutil.copytree(run_folder, cut)
    data = (run_folder / "run.mcap").read_bytes()
    (cut / "run.mcap").write_bytes(data[: len(data) * 6 // 10])
    log = read_run(cut)
    full = read_run(run_folder)
    assert log.cut_at_byte is not None and 0 < len(log.messages) < len(full.messages)
    assert [m.data for m in log.messages] == [m.data for m in full.messages[: len(log.messages)]]
    assert cli_main([str(cut), "--at", "1.0"]) == 1
    captured = capsys.readouterr()
    assert "cut at byte" in captured.err and "tree:" in captured.out
    assert cli_main([str(cut)]) == 1
    assert "no run record" in capsys.readouterr().err


def test_a_killed_run_keeps_its_logs(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    mission = corridor_mission(tmp_path / "mission")
    out = tmp_path / "out"
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    process = subprocess.Popen(
        [sys.executable, "-m", "m4bt", "run", str(mission), "--out", str(out), "--quiet"],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        deadline = time.monotonic() + 120
        while not (out / "run.mcap").exists() or (out / "run.mcap").stat().st_size < 300_000:
            assert process.poll() is None, "the run ended before it could be killed"
            assert time.monotonic() < deadline
            time.sleep(0.05)
        process.send_signal(signal.SIGKILL)
    finally:
        process.wait(timeout=30)
    statuses = [e for e in events_of(out) if e["kind"] == "status"]
    btlog = read_btlog(out / "tree.btlog")
    assert len(btlog.transitions) > 10 and btlog.trailing_bytes == 0
    # tree.btlog is flushed after every tick; events.jsonl is written through a buffer, which
    # mostly lags, but may flush when full in the middle of a tick. So the two agree on what
    # both hold, and events.jsonl is ahead by at most the start of the tick the kill cut short.
    uid_paths = {i + 1: p for i, p in enumerate(read_run_paths(btlog.xml))}
    logged = [(uid_paths[t.uid], round(t.offset_us / 1e6, 6)) for t in btlog.transitions]
    expected = [(e["node"], round(e["t"], 6)) for e in statuses]
    common = min(len(logged), len(expected))
    assert common > 10 and logged[:common] == expected[:common]
    assert len({stamp for _, stamp in expected[len(logged) :]}) <= 1
    log = read_run(out)
    assert log.cut_at_byte is not None and len(log.messages) > 10
    assert cli_main([str(out), "--at", "0.5", "--json"]) == 1
    assert json.loads(capsys.readouterr().out)["tick"] > 0


def test_a_folder_of_another_version_is_refused(
    run_folder: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    old = tmp_path / "old"
    old.mkdir()
    (old / "events.jsonl").write_text("")
    assert cli_main([str(old)]) == 2
    assert "no run.mcap" in capsys.readouterr().err
    with (old / "run.mcap").open("wb") as stream:
        writer = Writer(stream)
        writer.start(profile="ros2")
        writer.add_metadata("m4bt", {"format": "m4bt-run-mcap-0", "m4bt_version": "0.0.1"})
        writer.finish()
    assert cli_main([str(old), "--at", "1"]) == 2
    error = capsys.readouterr().err
    assert "format 'm4bt-run-mcap-0' (m4bt 0.0.1)" in error and "Traceback" not in error
    (old / "run.mcap").write_bytes(b"garbage, not an mcap file at all")
    assert cli_main([str(old)]) == 2


def test_a_bad_rate_is_refused(run_folder: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert cli_main([str(run_folder), "--ros", "--rate", "0"]) == 2
    assert "--rate must be above 0" in capsys.readouterr().err
