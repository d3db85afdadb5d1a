"""The Groot2 live monitor: BehaviorTree.CPP's Groot2 protocol (version 2) for any m4bt tree.

As BT.CPP's ``Groot2Publisher`` does, :class:`Groot2Monitor` binds a ZMQ REP socket on its
port and a PUB socket on the next one. Every request is a multipart message whose first frame
is a 6-byte header (protocol 2, request type, uint32 request id, little-endian); the reply's
first frame echoes it followed by the tree's 16-byte UUID, the second frame carries the answer:

- ``T`` (full tree): the tree as BT.CPP XML with ``_uid`` and ``_fullpath``
  (:mod:`m4bt.observe.btxml`);
- ``S`` (status): 3 bytes per node, uid (uint16) and status (0 idle, 1 running, 2 success,
  3 failure; 10 + the previous status once a node went idle again);
- ``B`` (blackboard, second frame ``MainTree``, names separated by ``;``): MessagePack of
  ``{"MainTree": {key: value}}`` for the keys the tree declares (an empty name list, which BT.CPP
  answers with ``{}``, gets every blackboard: there is one);
- ``r`` / ``t``: recording of transitions (``start`` answers the start time in Unix µs) and
  9-byte transition records (6 bytes µs since that start, uid, status);
- ``D`` (hooks dump) answers ``[]``, ``A`` and ``X`` have nothing to do. Breakpoints and node
  replacement (``I``, ``R``, ``U``) are refused: m4bt's monitor only watches.

A bad request gets a two-frame ``error`` reply, as BT.CPP gives. Any request is the heartbeat:
while one came in the last ``groot2_heartbeat_timeout_s`` the client counts as connected, and
only then does a tick copy the blackboard for it (BT.CPP uses the heartbeat to drop the hooks
of a client gone; m4bt has no hooks).

The tick thread never waits on the server: after each tick it swaps in a new status buffer
and a shallow copy of the watched blackboard values (both only read by the server thread);
the server thread encodes replies and is throttled to ``groot2_max_requests_per_s``.
"""

from __future__ import annotations

import collections
import json
import logging
import secrets
import struct
import threading
import time
from typing import Any

import msgpack
import py_trees
import zmq

from m4bt.clock import Clock
from m4bt.config import ObserveConfig
from m4bt.executive.events import to_json
from m4bt.executive.runner import MissionResult, TreeRunner
from m4bt.observe.btxml import PY_TREES_STATUS, TREE_ID, TreeIndex

log = logging.getLogger(__name__)
PROTOCOL_ID = 2
HEADER = struct.Struct("<BBI")
TRANSITIONS_KEPT = 1000
"""Recorded transitions kept for ``t`` (BT.CPP keeps 1000)."""
CLOSE_TIMEOUT_S = 30.0
"""How long :meth:`Groot2Monitor.close` waits for the server thread (s); it ends within ~1 s."""


class PortInUseError(RuntimeError):
    """The monitor's port (or the next one) is taken."""


def _error(message: str) -> list[bytes]:
    return [b"error", message.encode("utf-8")]


class Groot2Monitor:
    """Serves one run's tree to Groot2-protocol clients; a :class:`~m4bt.executive.TickObserver`.

    ``port`` 0 picks two free consecutive ports (see :attr:`port`). Binding happens here, so a
    taken port fails before the mission starts (:class:`PortInUseError`).
    """

    def __init__(self, port: int, clock: Clock, config: ObserveConfig, start_unix_us: int) -> None:
        self.config = config
        self.clock = clock
        self.start_unix_us = start_unix_us
        self._context = zmq.Context()
        self._server = self._context.socket(zmq.REP)
        self._publisher = self._context.socket(zmq.PUB)
        for socket in (self._server, self._publisher):
            socket.setsockopt(zmq.LINGER, 0)
            socket.setsockopt(zmq.SNDTIMEO, 1000)
        self._server.setsockopt(zmq.MAXMSGSIZE, config.groot2_max_request_bytes)
        self.port = self._bind(port, config.monitor_host)
        self.uuid = secrets.token_bytes(16)
        self.index: TreeIndex | None = None
        self._xml = b""
        self._start_clock_s = 0.0
        self._status = bytearray()
        self._status_offset: dict[str, int] = {}
        self._status_snapshot = b""
        self._watched: list[str] = []
        self._blackboard: dict[str, Any] = {}
        self._next_event = 0
        self._recording_since_us: int | None = None
        self._transitions: collections.deque[bytes] = collections.deque(maxlen=TRANSITIONS_KEPT)
        self._lock = threading.Lock()
        self._last_request_s = -float("inf")
        self.requests = 0
        self.errors = 0
        self._running = True
        self._thread = threading.Thread(target=self._serve, name="groot2-monitor", daemon=True)
        self._thread.start()

    def _bind(self, port: int, host: str) -> int:
        if port == 0:
            for _ in range(20):
                chosen = self._server.bind_to_random_port(f"tcp://{host}", min_port=20000, max_port=60000)
                try:
                    self._publisher.bind(f"tcp://{host}:{chosen + 1}")
                    return chosen
                except zmq.ZMQError:
                    self._server.unbind(f"tcp://{host}:{chosen}")
            raise PortInUseError("found no two free consecutive ports for the Groot2 monitor")
        for bound, socket in enumerate((self._server, self._publisher)):
            try:
                socket.bind(f"tcp://{host}:{port + bound}")
            except zmq.ZMQError as error:
                self._context.destroy(linger=0)
                raise PortInUseError(
                    f"the Groot2 monitor needs ports {port} and {port + 1} on {host}: port {port + bound} "
                    f"is not free ({error}); give another with --monitor PORT, or --monitor 0 for any"
                ) from None
        return port

    # ----------------------------------------------------------------- tick thread

    @property
    def client_connected(self) -> bool:
        """A request came in within the heartbeat timeout."""
        return time.monotonic() - self._last_request_s < self.config.groot2_heartbeat_timeout_s

    def on_start(self, runner: TreeRunner) -> None:
        index = TreeIndex(runner.root, runner.paths)
        status = bytearray()
        offsets = {}
        for entry in index.nodes:
            status += struct.pack("<HB", entry.uid, 0)
            offsets[entry.path] = len(status) - 1
        with self._lock:
            self.index = index
            self._xml = index.to_xml().encode("utf-8")
            self._status = status
            self._status_offset = offsets
            self._watched = list(runner.watched_keys)
            self._start_clock_s = self.clock.now()
        self._next_event = len(runner.events.events)
        self.on_tick(runner)

    def on_tick(self, runner: TreeRunner) -> None:
        events = runner.events.events
        recording = self._recording_since_us
        for event in events[self._next_event :]:
            if event.kind != "status":
                continue
            offset = self._status_offset.get(event.node)
            if offset is None:
                continue
            code = PY_TREES_STATUS[event.new]
            self._status[offset] = 10 + PY_TREES_STATUS[event.old] if code == 0 else code
            if recording is not None:
                at_us = self.start_unix_us + round((event.time_s - self._start_clock_s) * 1e6) - recording
                uid = struct.unpack_from("<H", self._status, offset - 2)[0]
                self._transitions.append(struct.pack("<Q", max(at_us, 0))[:6] + struct.pack("<HB", uid, code))
        self._next_event = len(events)
        storage = py_trees.blackboard.Blackboard.storage
        self._status_snapshot = bytes(self._status)
        if self.client_connected or not self._blackboard:
            self._blackboard = {key: storage[key] for key in self._watched if key in storage}

    def on_end(self, runner: TreeRunner, result: MissionResult) -> None:
        self.on_tick(runner)

    def close(self) -> None:
        """Stop serving and release both ports.

        The server thread closes its own socket as it ends (a ZMQ socket must not be closed from
        another thread while it is used); each of its loops ends within about a second (poll
        100 ms, send timeout 1 s), so the join waits for it.
        """
        self._running = False
        self._thread.join(timeout=CLOSE_TIMEOUT_S)
        if self._thread.is_alive():
            # Closing the context now would close the socket under the thread; the thread is a
            # daemon and closes its socket when it ends.
            log.warning("the Groot2 monitor's server thread did not end within %s s", CLOSE_TIMEOUT_S)
            return
        self._context.destroy(linger=0)

    # ----------------------------------------------------------------- server thread

    def _serve(self) -> None:
        poller = zmq.Poller()
        poller.register(self._server, zmq.POLLIN)
        budget_period_s = 1.0 / self.config.groot2_max_requests_per_s
        try:
            self._serve_until_closed(poller, budget_period_s)
        finally:
            self._server.close(linger=0)

    def _serve_until_closed(self, poller: zmq.Poller, budget_period_s: float) -> None:
        while self._running:
            try:
                if not poller.poll(100):
                    continue
                frames = self._server.recv_multipart(zmq.NOBLOCK)
            except zmq.ZMQError:
                continue
            started_s = time.monotonic()
            self._last_request_s = started_s
            self.requests += 1
            reply = self.answer(frames)
            if reply[0] == b"error":
                self.errors += 1
            try:
                self._server.send_multipart(reply)
            except zmq.ZMQError:
                continue
            rest_s = budget_period_s - (time.monotonic() - started_s)
            if rest_s > 0:
                time.sleep(rest_s)

    def answer(self, frames: list[bytes]) -> list[bytes]:
        """The reply frames to one request (errors as BT.CPP sends them)."""
        if not frames or len(frames[0]) != HEADER.size:
            return _error("wrong request header")
        protocol, kind, request_id = HEADER.unpack(frames[0])
        if protocol != PROTOCOL_ID:
            return _error(f"protocol {protocol} not supported (this server speaks {PROTOCOL_ID})")
        if self.index is None:
            return _error("the tree has not started yet")
        header = HEADER.pack(PROTOCOL_ID, kind, request_id) + self.uuid
        request = chr(kind)
        if request == "T":
            return [header, self._xml]
        if request == "S":
            return [header, self._status_snapshot]
        if request == "B":
            if len(frames) != 2:
                return _error("must be 2 parts message")
            names = frames[1].decode("utf-8", errors="replace").split(";")
            dump: dict[str, Any] = {}
            if TREE_ID in names or names == [""]:
                values = self._blackboard
                dump[TREE_ID] = {key: to_json(value) for key, value in values.items()}
            return [header, msgpack.packb(dump, use_bin_type=True)]
        if request == "r":
            if len(frames) != 2:
                return _error("must be 2 parts message")
            command = frames[1]
            if command == b"start":
                now_us = self.start_unix_us + round((self.clock.now() - self._start_clock_s) * 1e6)
                self._transitions.clear()
                self._recording_since_us = now_us
                return [header, str(now_us).encode()]
            if command == b"stop":
                self._recording_since_us = None
                return [header]
            return _error("recording command must be 'start' or 'stop'")
        if request == "t":
            records = bytearray()
            while self._transitions:
                records += self._transitions.popleft()
            return [header, bytes(records)]
        if request == "D":
            return [header, json.dumps([]).encode()]
        if request in ("A", "X"):
            return [header]
        if request in ("I", "R", "U"):
            return _error("breakpoints and node replacement are off: this m4bt monitor only watches")
        return _error("Request not recognized")
