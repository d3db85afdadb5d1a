"""``m4bt ros executive --monitor``, ``--live`` and ``--out``: the Groot2 monitor serves the ROS
executive's tree, Foxglove gets its topics, each run leaves ``run-N/`` with ``tree.btlog`` and
``run.mcap``, and a taken port exits 2."""

from __future__ import annotations

import json
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import websocket
import zmq
from conftest import REPO_ROOT, child_environment
from mcap.records import Schema
from mcap_ros2.decoder import DecoderFactory

from m4bt.executive.mission import load_mission
from m4bt.executive.runner import MissionResult
from m4bt.observe.btlog import read_btlog
from m4bt.observe.replay import read_run, state_at
from m4bt.observe.session import open_watchers
from m4bt.ros.backend import RosBackend
from m4bt.ros.executive_node import ExecutiveNode

MISSION = Path(__file__).resolve().parent / "missions" / "ros_executive.yaml"


def test_the_ros_executive_is_monitored_and_logs_each_run(tmp_path: Path) -> None:
    mission = load_mission(MISSION)
    backend = RosBackend(mission)
    watchers = open_watchers(mission, backend.clock, monitor_port=0, live_port=0)
    context = zmq.Context()  # destroyed however the test ends: left to the collector, it can hang
    try:
        (monitor,) = watchers.observers
        (live,) = watchers.sinks
        viewer = websocket.create_connection(
            f"ws://127.0.0.1:{live.port}",  # type: ignore[attr-defined]
            subprotocols=["foxglove.sdk.v1", "foxglove.websocket.v1"],
            timeout=10,
        )
        node = ExecutiveNode(backend, tmp_path, watchers)
        results: list[MissionResult] = []
        thread = threading.Thread(target=lambda: results.append(node.run(((4.0, 5.0),))), daemon=True)
        thread.start()
        client = context.socket(zmq.REQ)
        client.setsockopt(zmq.RCVTIMEO, 5000)
        client.connect(f"tcp://127.0.0.1:{monitor.port}")  # type: ignore[attr-defined]
        deadline = time.monotonic() + 30
        reply: list[bytes] = [b"error"]
        while reply[0] == b"error" and time.monotonic() < deadline:
            client.send_multipart([struct.pack("<BBI", 2, ord("T"), 1)])
            reply = client.recv_multipart()
            time.sleep(0.1)
        assert reply[0] != b"error" and b'_fullpath="/Mission"' in reply[1]
        client.send_multipart([struct.pack("<BBI", 2, ord("S"), 2)])
        status = client.recv_multipart()[1]
        assert len(status) % 3 == 0 and status[2] in (1, 2, 3)  # the root (uid 1) has been ticked
        client.close(linger=0)
        odometry = live_odometry(viewer)
        assert odometry.header.frame_id == "map"
        viewer.close()
        node.cancel()
        thread.join(timeout=30)
    finally:
        context.destroy(linger=0)
        watchers.close()
        backend.close()
    assert results and results[0].reason.value == "CANCELED"
    folder = tmp_path / "run-1"
    btlog = read_btlog(folder / "tree.btlog")
    assert len(btlog.transitions) > 5
    log = read_run(folder)
    assert log.cut_at_byte is None and "/odom" in {m.topic for m in log.messages}
    state = state_at(log, log.end_clock_s - 0.01)
    assert state["tick"] > 0 and state["tree"]


def live_odometry(viewer: websocket.WebSocket) -> Any:
    """Subscribe to /odom on the Foxglove server and decode the first message."""
    channel: dict[str, Any] = {}
    while not channel:
        frame = viewer.recv()
        if isinstance(frame, str) and json.loads(frame).get("op") == "advertise":
            channel = next((c for c in json.loads(frame)["channels"] if c["topic"] == "/odom"), {})
    viewer.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": 1, "channelId": channel["id"]}]}))
    while True:
        frame = viewer.recv()
        if isinstance(frame, bytes) and frame[0] == 0x01:
            schema = Schema(
                id=1, name=channel["schemaName"], encoding="ros2msg", data=channel["schema"].encode()
            )
            decoder = DecoderFactory().decoder_for("cdr", schema)
            assert decoder is not None
            return decoder(frame[13:])


def test_a_taken_monitor_port_exits_2(tmp_path: Path) -> None:
    context = zmq.Context()
    taken = context.socket(zmq.REP)
    port = taken.bind_to_random_port("tcp://127.0.0.1", min_port=30000, max_port=50000)
    try:
        done = subprocess.run(
            [
                sys.executable,
                "-m",
                "m4bt",
                "ros",
                "executive",
                "--mission",
                str(MISSION),
                "--monitor",
                str(port),
            ],
            env=child_environment(),
            cwd=REPO_ROOT,
            capture_output=True,
            text=True,
            timeout=60,
        )
    finally:
        context.destroy(linger=0)
    assert done.returncode == 2 and f"port {port} is not free" in done.stderr, done.stderr
    assert "Traceback" not in done.stderr
