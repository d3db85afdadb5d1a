"""The Groot2 live monitor with real clients while a simulated mission runs: a protocol client
written here from BT.CPP's groot2_protocol.h, ``btview`` from PyPI, and clients that misbehave."""

from __future__ import annotations

import contextlib
import dataclasses
import json
import shutil
import struct
import subprocess
import sys
import threading
import time
import xml.etree.ElementTree as ElementTree
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import msgpack
import pytest
import zmq
from observe_missions import corridor_mission

from m4bt.executive.events import EventLog
from m4bt.executive.mission import load_mission
from m4bt.executive.runner import MissionOutcome, MissionResult, run_mission
from m4bt.observe.groot2 import Groot2Monitor
from m4bt.run import cli_main
from m4bt.sim.backend import create_backend

BTVIEW = shutil.which("btview") or str(Path(sys.executable).parent / "btview")


class PacedMission:
    """The corridor mission in a thread, its simulated time paced to about real time."""

    def __init__(self, folder: Path, monitor_port: int | None = 0) -> None:
        self.mission = load_mission(corridor_mission(folder))
        self.backend = create_backend(self.mission)
        self.events = EventLog(self.backend.clock)
        self.monitor = (
            None
            if monitor_port is None
            else Groot2Monitor(monitor_port, self.backend.clock, self.mission.config.observe, 0)
        )
        self.result: MissionResult | None = None
        self._step = self.backend.wait_until
        self.thread = threading.Thread(target=self._run, daemon=True)

    def _paced_wait(self, time_s: float) -> None:
        self._step(time_s)
        time.sleep(0.02)

    def _run(self) -> None:
        self.backend.wait_until = self._paced_wait  # type: ignore[method-assign]
        self.result = run_mission(
            self.mission, self.backend, events=self.events, observers=[self.monitor] if self.monitor else []
        )

    def __enter__(self) -> PacedMission:
        self.thread.start()
        return self

    def __exit__(self, *exc: Any) -> None:
        self.thread.join(timeout=300)
        if self.monitor is not None:
            self.monitor.close()

    def statuses(self) -> list[tuple[int, str, str]]:
        return [(e.tick, e.node, e.new) for e in self.events.events if e.kind == "status"]


@pytest.fixture
def context() -> Iterator[zmq.Context[zmq.Socket[bytes]]]:
    """A ZMQ context for the test's clients, destroyed with them however the test ends.

    A context left to the garbage collector with open sockets hangs the whole session in
    ``zmq_ctx_term``, inside whichever later test the collection happens to run.
    """
    made: zmq.Context[zmq.Socket[bytes]] = zmq.Context()
    yield made
    made.destroy(linger=0)


class Client:
    """A Groot2 protocol client: 6-byte request header, multipart replies with a 22-byte header."""

    def __init__(self, context: zmq.Context[zmq.Socket[bytes]], port: int) -> None:
        self.socket = context.socket(zmq.REQ)
        self.socket.setsockopt(zmq.RCVTIMEO, 3000)
        self.socket.setsockopt(zmq.LINGER, 0)
        self.socket.connect(f"tcp://127.0.0.1:{port}")
        self.request_id = 7

    def ask(self, kind: str, payload: bytes | None = None) -> list[bytes]:
        self.request_id += 1
        frames = [struct.pack("<BBI", 2, ord(kind), self.request_id)]
        if payload is not None:
            frames.append(payload)
        self.socket.send_multipart(frames)
        reply = self.socket.recv_multipart()
        assert reply[0] != b"error", reply
        protocol, echoed, request_id = struct.unpack("<BBI", reply[0][:6])
        assert (protocol, chr(echoed), request_id, len(reply[0])) == (2, kind, self.request_id, 22)
        return reply[1:]

    def raw(self, frames: list[bytes]) -> list[bytes]:
        self.socket.send_multipart(frames)
        return self.socket.recv_multipart()

    def close(self) -> None:
        self.socket.close(linger=0)


def wait_started(monitor: Groot2Monitor) -> None:
    deadline = time.monotonic() + 60
    while monitor.index is None:
        assert time.monotonic() < deadline, "the mission did not start"
        time.sleep(0.05)


def test_a_protocol_client_sees_the_tree_statuses_and_blackboard_change(
    tmp_path: Path, context: zmq.Context[zmq.Socket[bytes]]
) -> None:
    with PacedMission(tmp_path) as run:
        assert run.monitor is not None
        wait_started(run.monitor)
        client = Client(context, run.monitor.port)
        (xml,) = client.ask("T")
        tree = ElementTree.fromstring(xml)
        uids = {int(n.get("_uid", "0")): n.get("_fullpath") for n in tree.iter() if n.get("_uid")}
        assert uids[1] == "/Mission"
        assert all(path and path.startswith("/Mission") for path in uids.values())
        buffers: set[bytes] = set()
        boards: list[dict[str, Any]] = []
        while run.thread.is_alive() and len(buffers) < 5:
            (status,) = client.ask("S")
            records = [struct.unpack_from("<HB", status, at) for at in range(0, len(status), 3)]
            assert sorted(uid for uid, _ in records) == sorted(uids)
            assert all(code in (0, 1, 2, 3, 11, 12, 13) for _, code in records)
            buffers.add(status)
            (board,) = client.ask("B", b"MainTree")
            boards.append(msgpack.unpackb(board)["MainTree"])
            time.sleep(0.1)
        client.close()
    assert len(buffers) >= 5, "the statuses did not change while the mission ran"
    assert "/goal" in boards[-1] and any(board != boards[0] for board in boards)
    assert run.result is not None and run.result.outcome == MissionOutcome.SUCCEEDED


def test_btview_snapshots_the_running_tree_and_its_blackboard(tmp_path: Path) -> None:
    with PacedMission(tmp_path) as run:
        assert run.monitor is not None
        wait_started(run.monitor)
        port = str(run.monitor.port)
        snapshot = subprocess.run(
            [BTVIEW, "snapshot", "-p", port, "--no-color", "--ascii", "--uid"],
            capture_output=True,
            text=True,
            timeout=60,
            check=False,
        )
        board = subprocess.run(
            [BTVIEW, "blackboard", "-p", port, "--json", "MainTree"],
            capture_output=True,
            text=True,
            timeout=60,
            check=False,
        )
        every = subprocess.run(
            [BTVIEW, "blackboard", "-p", port, "--json"],
            capture_output=True,
            text=True,
            timeout=60,
            check=False,
        )
        alive = run.thread.is_alive()
    assert alive, "the mission ended before btview read it (the test needs it running)"
    assert snapshot.returncode == 0, snapshot.stderr
    for name in ("Mission", "Perception", "Navigate", "FollowPath"):
        assert name in snapshot.stdout
    assert board.returncode == 0, board.stderr
    values = json.loads(board.stdout)
    assert "/goal" in values["MainTree"] and "pose" in values["MainTree"]["/odometry"]
    assert json.loads(every.stdout).keys() == {"MainTree"}


def test_bad_clients_get_errors_and_change_nothing_in_the_mission(
    tmp_path: Path, context: zmq.Context[zmq.Socket[bytes]]
) -> None:
    with PacedMission(tmp_path / "plain", monitor_port=None) as plain:
        pass
    with PacedMission(tmp_path / "watched") as run:
        assert run.monitor is not None
        wait_started(run.monitor)
        port = run.monitor.port
        client = Client(context, port)
        for frames, expected in (
            ([b"xyz"], b"wrong request header"),
            ([struct.pack("<BBI", 9, ord("T"), 1)], b"protocol 9 not supported"),
            ([struct.pack("<BBI", 2, ord("Q"), 1)], b"Request not recognized"),
            ([struct.pack("<BBI", 2, ord("B"), 1)], b"must be 2 parts message"),
            ([struct.pack("<BBI", 2, ord("I"), 1), b'{"uid": 3, "position": 0}'], b"breakpoints"),
        ):
            reply = client.raw(frames)
            assert reply[0] == b"error" and expected in reply[1]
        quitter = context.socket(zmq.REQ)
        quitter.connect(f"tcp://127.0.0.1:{port}")
        quitter.send(struct.pack("<BBI", 2, ord("T"), 5))
        quitter.close(linger=0)  # disconnects before its reply
        flood = context.socket(zmq.DEALER)
        flood.setsockopt(zmq.LINGER, 0)
        flood.setsockopt(zmq.SNDTIMEO, 10_000)  # the first send waits for the connection
        flood.connect(f"tcp://127.0.0.1:{port}")
        flooded = 0
        with contextlib.suppress(zmq.Again):  # the rest until the queues are full
            for request_id in range(2000):
                flags = zmq.NOBLOCK if request_id else 0
                flood.send_multipart([b"", struct.pack("<BBI", 2, ord("S"), request_id)], flags)
                flooded += 1
        assert flooded >= 500
        big = context.socket(zmq.REQ)
        big.setsockopt(zmq.LINGER, 0)
        big.connect(f"tcp://127.0.0.1:{port}")
        big.send_multipart([struct.pack("<BBI", 2, ord("B"), 1), b"x" * 1_000_000])
        time.sleep(0.5)
        fresh = Client(context, port)
        assert fresh.ask("T")[0].startswith(b"<?xml")
    assert run.monitor.errors >= 5
    assert run.result is not None and plain.result is not None
    assert (run.result.outcome, run.result.reason) == (plain.result.outcome, plain.result.reason)
    assert run.statuses() == plain.statuses()


def test_a_taken_port_is_a_clear_error_with_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], context: zmq.Context[zmq.Socket[bytes]]
) -> None:
    taken = context.socket(zmq.REP)
    port = taken.bind_to_random_port("tcp://127.0.0.1", min_port=30000, max_port=50000)
    mission = corridor_mission(tmp_path)
    assert cli_main([str(mission), "--out", str(tmp_path / "out"), "--quiet", "--monitor", str(port)]) == 2
    error = capsys.readouterr().err
    assert f"port {port} is not free" in error and "--monitor 0" in error
    assert "Traceback" not in error
    taken_next = port - 1
    assert (
        cli_main([str(mission), "--out", str(tmp_path / "o2"), "--quiet", "--monitor", str(taken_next)]) == 2
    )
    assert f"port {port} is not free" in capsys.readouterr().err


def test_port_zero_picks_two_free_ports(tmp_path: Path, context: zmq.Context[zmq.Socket[bytes]]) -> None:
    mission = load_mission(corridor_mission(tmp_path))
    backend = create_backend(mission)
    monitor = Groot2Monitor(0, backend.clock, mission.config.observe, 0)
    try:
        probe = context.socket(zmq.REP)
        with pytest.raises(zmq.ZMQError):
            probe.bind(f"tcp://127.0.0.1:{monitor.port + 1}")
    finally:
        monitor.close()


def test_any_request_is_the_heartbeat(tmp_path: Path, context: zmq.Context[zmq.Socket[bytes]]) -> None:
    mission = load_mission(corridor_mission(tmp_path))
    backend = create_backend(mission)
    config = dataclasses.replace(mission.config.observe, groot2_heartbeat_timeout_s=0.3)
    monitor = Groot2Monitor(0, backend.clock, config, 0)
    try:
        assert not monitor.client_connected
        client = Client(context, monitor.port)
        reply = client.raw([struct.pack("<BBI", 2, ord("T"), 1)])
        assert reply == [b"error", b"the tree has not started yet"]
        assert monitor.client_connected
        time.sleep(0.5)
        assert not monitor.client_connected
    finally:
        monitor.close()
