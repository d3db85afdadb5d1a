"""``m4bt run --live``: a WebSocket client subscribes to the Foxglove server while a simulated
mission runs and decodes what it gets with the ROS 2 schemas the server advertises."""

from __future__ import annotations

import json
import socket
import struct
import threading
import time
from pathlib import Path
from typing import Any

import pytest
import websocket
from mcap.records import Schema
from mcap_ros2.decoder import DecoderFactory
from observe_missions import ROOT, corridor_mission

from m4bt.executive.mission import load_mission
from m4bt.executive.runner import run_mission
from m4bt.observe.live import FoxgloveLive, layout
from m4bt.observe.observer import RunLogs
from m4bt.run import cli_main
from m4bt.sim.backend import create_backend

WATCHED = ("/odom", "/m4bt/tree", "/m4bt/costmap", "/m4bt/cloud")


def test_a_websocket_client_subscribes_and_decodes_the_live_run(tmp_path: Path) -> None:
    mission = load_mission(corridor_mission(tmp_path))
    backend = create_backend(mission)
    live = FoxgloveLive(0, "127.0.0.1")
    logs = RunLogs(None, backend.services, backend.clock, mission.config.observe, 0, "", [live])
    step = backend.wait_until

    def paced(time_s: float) -> None:
        step(time_s)
        time.sleep(0.02)

    backend.wait_until = paced  # type: ignore[method-assign]
    thread = threading.Thread(
        target=run_mission,
        args=(mission, backend),
        kwargs={"observers": logs.observers, "tap_services": logs.tap},
        daemon=True,
    )
    client = websocket.create_connection(
        f"ws://127.0.0.1:{live.port}", subprotocols=["foxglove.sdk.v1", "foxglove.websocket.v1"], timeout=10
    )
    channels: dict[str, dict[str, Any]] = {}
    while not set(WATCHED) <= set(channels):
        frame = client.recv()
        if isinstance(frame, str):
            message = json.loads(frame)
            if message.get("op") == "advertise":
                channels |= {channel["topic"]: channel for channel in message["channels"]}
    for topic in WATCHED:
        assert channels[topic]["encoding"] == "cdr" and channels[topic]["schemaEncoding"] == "ros2msg"
    subscriptions = {index: channels[topic] for index, topic in enumerate(WATCHED, start=1)}
    client.send(
        json.dumps(
            {
                "op": "subscribe",
                "subscriptions": [{"id": i, "channelId": c["id"]} for i, c in subscriptions.items()],
            }
        )
    )
    thread.start()
    received: dict[str, list[Any]] = {topic: [] for topic in WATCHED}
    decoders = DecoderFactory()
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and not all(len(found) >= 2 for found in received.values()):
        frame = client.recv()
        if isinstance(frame, bytes) and frame[0] == 0x01:
            subscription, log_time_ns = struct.unpack_from("<IQ", frame, 1)
            channel = subscriptions[subscription]
            schema = Schema(
                id=channel["id"],
                name=channel["schemaName"],
                encoding="ros2msg",
                data=channel["schema"].encode(),
            )
            decoder = decoders.decoder_for("cdr", schema)
            assert decoder is not None
            received[channel["topic"]].append((log_time_ns, decoder(frame[13:])))
    client.close()
    thread.join(timeout=300)
    logs.close()
    live.close()
    assert all(len(found) >= 2 for found in received.values()), {t: len(f) for t, f in received.items()}
    odometry = received["/odom"][-1][1]
    assert odometry.header.frame_id == "map" and odometry.child_frame_id == "base_link"
    tree = json.loads(received["/m4bt/tree"][-1][1].data)
    assert tree["status"]["/Mission"] in ("RUNNING", "SUCCESS")
    grid = received["/m4bt/costmap"][0][1]
    assert len(grid.data) == grid.info.width * grid.info.height > 0
    cloud = received["/m4bt/cloud"][0][1]
    assert [field.name for field in cloud.fields] == ["x", "y", "z"] and cloud.width > 0
    times = [t for t, _ in received["/odom"]]
    assert times == sorted(times)


def test_a_taken_live_port_is_a_clear_error_with_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        mission = corridor_mission(tmp_path)
        assert cli_main([str(mission), "--out", str(tmp_path / "out"), "--quiet", "--live", str(port)]) == 2
    error = capsys.readouterr().err
    assert f"cannot listen on 127.0.0.1:{port}" in error and "Traceback" not in error


def test_the_shipped_layout_is_the_one_the_code_builds() -> None:
    shipped = json.loads((ROOT / "docs" / "foxglove" / "m4bt-layout.json").read_text())
    assert shipped == json.loads(layout().to_json())
