"""``run.mcap``: the run in ROS 2 message encodings (CDR), for Foxglove, ``mcap`` tools and ``ros2 bag``.

:class:`McapRunLog` is a :class:`~m4bt.executive.TickObserver`. It writes, while the run goes:

=========================  ==========================  =============================================
topic                      type                        what
=========================  ==========================  =============================================
``/m4bt/costmap``          nav_msgs/OccupancyGrid      the costmap the leaves read (map frame)
``/m4bt/traversability``   nav_msgs/OccupancyGrid      the traversability layer, 0..100 (100 = best)
``/m4bt/elevation``        sensor_msgs/PointCloud2     mapped cells: x, y, z (height), traversability
``/m4bt/path``             nav_msgs/Path               each path the ground planner returned
``/m4bt/trajectory``       nav_msgs/Path               the driven path so far (pose estimates)
``/odom``                  nav_msgs/Odometry           pose and velocity estimate, every tick
``/tf``                    tf2_msgs/TFMessage          map -> base_link, every tick
``/m4bt/cloud``            sensor_msgs/PointCloud2     the scans perception fused, subsampled (body)
``/cmd_vel``               geometry_msgs/Twist         every velocity command
``/m4bt/mode``             std_msgs/String             the ``/mode`` blackboard key when it changes
``/m4bt/events``           std_msgs/String             JSON: detector firings, mission start/end, ...
``/m4bt/blackboard``       std_msgs/String             JSON: each change of a watched key
``/m4bt/tree``             std_msgs/String             JSON: every node not IDLE, after each tick
                                                       (and once more, ``halted``, after the end)
=========================  ==========================  =============================================

Message times are the Unix time of the run's start plus the clock time since (simulated time
in the simulator). The ``m4bt`` metadata record holds the start, so that a reader converts back.
The schemas are the ROS 2 definitions of :mod:`m4bt.observe.msgdefs`; no rclpy. At the end,
:meth:`McapRunLog.close` attaches the backend's run record, from which ``m4bt replay`` draws
``report.png``. The file is flushed after each tick, so a killed run keeps every finished chunk.
"""

from __future__ import annotations

import json
import math
import struct
import threading
from collections.abc import Callable, Sequence
from dataclasses import replace
from pathlib import Path
from typing import IO, Any, Protocol, cast

import numpy as np
import numpy.typing as npt
from mcap.well_known import SchemaEncoding
from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter
from mcap_ros2._dynamic import serialize_dynamic

from m4bt import __version__
from m4bt.behaviours.services import GroundPlannerService, PerceptionService, Services
from m4bt.clock import Clock
from m4bt.config import ObserveConfig
from m4bt.executive.events import Event
from m4bt.executive.runner import MissionResult, TreeRunner
from m4bt.hardware.interfaces import PointCloudFrame, Robot
from m4bt.observe.msgdefs import schema_text
from m4bt.report import MODE_KEY, RunRecord
from m4bt.tree.controls import status_name
from m4bt.types import CostGrid, PlanResult, Pose2D, Twist2D

MCAP_FILE = "run.mcap"
METADATA_NAME = "m4bt"
RESULT_METADATA = "m4bt_result"
"""Metadata written at the end: the mission result as JSON (``MissionResult.to_json``)."""
RECORD_ATTACHMENT = "run_record.npz"
FORMAT = "m4bt-run-mcap-1"
"""The ``format`` of the metadata record; another value is a run of another version."""

TYPES = (
    "nav_msgs/OccupancyGrid",
    "nav_msgs/Path",
    "nav_msgs/Odometry",
    "sensor_msgs/PointCloud2",
    "geometry_msgs/Twist",
    "std_msgs/String",
    "tf2_msgs/TFMessage",
)

TOPICS: dict[str, str] = {
    "/m4bt/costmap": "nav_msgs/OccupancyGrid",
    "/m4bt/traversability": "nav_msgs/OccupancyGrid",
    "/m4bt/elevation": "sensor_msgs/PointCloud2",
    "/m4bt/path": "nav_msgs/Path",
    "/m4bt/trajectory": "nav_msgs/Path",
    "/odom": "nav_msgs/Odometry",
    "/tf": "tf2_msgs/TFMessage",
    "/m4bt/cloud": "sensor_msgs/PointCloud2",
    "/cmd_vel": "geometry_msgs/Twist",
    "/m4bt/mode": "std_msgs/String",
    "/m4bt/events": "std_msgs/String",
    "/m4bt/blackboard": "std_msgs/String",
    "/m4bt/tree": "std_msgs/String",
}
"""Every topic of the log and its ROS 2 type."""

FLOAT32 = 7
"""``sensor_msgs/PointField.FLOAT32``."""


def quaternion(yaw_rad: float) -> dict[str, float]:
    return {"x": 0.0, "y": 0.0, "z": math.sin(yaw_rad / 2.0), "w": math.cos(yaw_rad / 2.0)}


def pose_message(x: float, y: float, yaw_rad: float, z: float = 0.0) -> dict[str, Any]:
    return {"position": {"x": x, "y": y, "z": z}, "orientation": quaternion(yaw_rad)}


def cloud_message(
    header: dict[str, Any], columns: list[tuple[str, npt.NDArray[np.float32]]]
) -> dict[str, Any]:
    """A ``sensor_msgs/PointCloud2`` of float32 ``columns`` (name, (N,) values), one unorganised row."""
    count = int(columns[0][1].shape[0]) if columns else 0
    packed = np.stack([values.astype(np.float32) for _, values in columns], axis=1) if columns else None
    data = packed.astype("<f4").tobytes() if packed is not None else b""
    step = 4 * len(columns)
    return {
        "header": header,
        "height": 1,
        "width": count,
        "fields": [
            {"name": name, "offset": 4 * index, "datatype": FLOAT32, "count": 1}
            for index, (name, _) in enumerate(columns)
        ],
        "is_bigendian": False,
        "point_step": step,
        "row_step": step * count,
        "data": data,
        "is_dense": True,
    }


class MessageSink(Protocol):
    """Another receiver of the encoded messages (the Foxglove live view)."""

    def active(self, topic: str) -> bool:
        """Whether anyone takes ``topic`` now (a message nobody takes is not even encoded)."""
        ...

    def add(self, topic: str, type_name: str, data: bytes, log_time_ns: int) -> None:
        """One CDR-encoded message of ``type_name`` on ``topic``."""
        ...


class McapRunLog:
    """Writes ``run.mcap`` while a mission runs (see the module docstring for the topics).

    ``path`` None writes no file: the messages go to ``sinks`` only (``--live`` with ``--no-logs``).
    """

    def __init__(
        self,
        path: Path | None,
        services: Services,
        clock: Clock,
        config: ObserveConfig,
        start_unix_ns: int,
        mission_file: str = "",
        sinks: Sequence[MessageSink] = (),
    ) -> None:
        self.path = path
        self.services = services
        self.clock = clock
        self.config = config
        self.start_unix_ns = start_unix_ns
        self.mission_file = mission_file
        self.sinks = list(sinks)
        self._file: IO[bytes] | None = None
        self._writer: McapWriter | None = None
        self._channels: dict[str, int] = {}
        self._schema_ids: dict[str, int] = {}
        if path is not None:
            self._file = path.open("wb")
            self._writer = McapWriter(
                self._file, chunk_size=config.mcap_chunk_bytes, compression=CompressionType.ZSTD
            )
            self._writer.start(profile="ros2", library=f"m4bt {__version__}")
            for name in TYPES:
                self._schema_ids[name] = self._writer.register_schema(
                    name, SchemaEncoding.ROS2, schema_text(name).encode()
                )
        self._encoders: dict[str, Callable[[dict[str, Any]], bytes]] = {}
        self._lock = threading.Lock()
        self.start_clock_s = clock.now()
        self._next_event = 0
        self._last_grid: CostGrid | None = None
        self._last_layers: object | None = None
        self._next_map_s = -math.inf
        self._next_cloud_s = -math.inf
        self._next_trajectory_s = -math.inf
        self._trajectory: list[tuple[float, float, float, float]] = []
        self.messages = 0
        self._closed = False

    # ----------------------------------------------------------------- time and writing

    def unix_ns(self, clock_s: float) -> int:
        """Unix time (ns) of clock time ``clock_s``."""
        return self.start_unix_ns + round((clock_s - self.start_clock_s) * 1e9)

    def header(self, clock_s: float, frame_id: str) -> dict[str, Any]:
        stamp_ns = self.unix_ns(clock_s)
        return {
            "stamp": {"sec": stamp_ns // 1_000_000_000, "nanosec": stamp_ns % 1_000_000_000},
            "frame_id": frame_id,
        }

    def _encoder(self, type_name: str) -> Callable[[dict[str, Any]], bytes]:
        encoder = self._encoders.get(type_name)
        if encoder is None:
            encoder = serialize_dynamic(type_name, schema_text(type_name))[type_name]
            self._encoders[type_name] = encoder
        return encoder

    def _emit(self, topic: str, type_name: str, encode: Callable[[], bytes], clock_s: float) -> None:
        """Encode (only when someone takes it) and hand one message to the file and the sinks."""
        with self._lock:
            if self._closed:
                return
            takers = [sink for sink in self.sinks if sink.active(topic)]
            if self._writer is None and not takers:
                return
            data = encode()
            stamp_ns = self.unix_ns(clock_s)
            if self._writer is not None:
                channel = self._channels.get(topic)
                if channel is None:
                    channel = self._writer.register_channel(topic, "cdr", self._schema_ids[type_name])
                    self._channels[topic] = channel
                self._writer.add_message(
                    channel, log_time=stamp_ns, publish_time=stamp_ns, data=data, sequence=0
                )
            for sink in takers:
                sink.add(topic, type_name, data, stamp_ns)
            self.messages += 1

    def write(self, topic: str, type_name: str, message: dict[str, Any], clock_s: float) -> None:
        self._emit(topic, type_name, lambda: self._encoder(type_name)(message), clock_s)

    def write_text(self, topic: str, text: str, clock_s: float) -> None:
        self.write(topic, "std_msgs/String", {"data": text}, clock_s)

    def write_grid(self, topic: str, values: npt.NDArray[np.int8], grid_like: Any, clock_s: float) -> None:
        """A ``nav_msgs/OccupancyGrid`` of ``values`` (rows from the lower-left corner).

        The CDR of the ``int8[]`` data is appended as bytes: the message is encoded with empty
        data, whose last four bytes are the (zero) length, then the true length and the cells
        follow (little-endian CDR; the data is the last field, so no padding comes after it).
        """
        rows, cols = values.shape
        message = {
            "header": self.header(clock_s, "map"),
            "info": {
                "map_load_time": self.header(clock_s, "")["stamp"],
                "resolution": float(grid_like.resolution_m),
                "width": int(cols),
                "height": int(rows),
                "origin": pose_message(float(grid_like.origin_x_m), float(grid_like.origin_y_m), 0.0),
            },
            "data": [],
        }

        def encode() -> bytes:
            empty = self._encoder("nav_msgs/OccupancyGrid")(message)
            cells = np.ascontiguousarray(values, dtype=np.int8).tobytes()
            return empty[:-4] + struct.pack("<I", values.size) + cells

        self._emit(topic, "nav_msgs/OccupancyGrid", encode, clock_s)

    def flush(self) -> None:
        with self._lock:
            if not self._closed and self._file is not None:
                self._file.flush()

    # ----------------------------------------------------------------- what the leaves send

    def record_cloud(self, frame: PointCloudFrame) -> None:
        if frame.stamp_s < self._next_cloud_s or frame.points.shape[0] == 0:
            return
        self._next_cloud_s = frame.stamp_s + self.config.cloud_period_s
        step = max(1, math.ceil(frame.points.shape[0] / self.config.cloud_max_points))
        points = frame.points[::step]
        columns = [("x", points[:, 0]), ("y", points[:, 1]), ("z", points[:, 2])]
        self.write(
            "/m4bt/cloud",
            "sensor_msgs/PointCloud2",
            cloud_message(self.header(frame.stamp_s, "base_link"), columns),
            frame.stamp_s,
        )

    def record_command(self, twist: Twist2D) -> None:
        now_s = self.clock.now()
        message = {
            "linear": {"x": twist.v_mps, "y": 0.0, "z": 0.0},
            "angular": {"x": 0.0, "y": 0.0, "z": twist.w_rad_s},
        }
        self.write("/cmd_vel", "geometry_msgs/Twist", message, now_s)

    def record_plan(self, plan: PlanResult) -> None:
        now_s = self.clock.now()
        self.write("/m4bt/path", "nav_msgs/Path", self._path_message(plan.waypoints, now_s), now_s)

    def _path_message(self, xy: npt.NDArray[np.float64], clock_s: float) -> dict[str, Any]:
        header = self.header(clock_s, "map")
        points = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        step = np.diff(points, axis=0, append=points[-1:]) if len(points) else np.zeros((0, 2))
        headings = np.arctan2(step[:, 1], step[:, 0])
        poses = [
            {"header": header, "pose": pose_message(float(x), float(y), float(yaw))}
            for (x, y), yaw in zip(points, headings, strict=True)
        ]
        return {"header": header, "poses": poses}

    def tap(self, services: Services) -> Services:
        """``services`` as the leaves get them: scans, commands and plans are logged on their way."""
        return replace(
            services,
            robot=cast(Robot, _RobotTap(services.robot, self)),
            perception=cast(PerceptionService, _PerceptionTap(services.perception, self)),
            planner=cast(GroundPlannerService, _PlannerTap(services.planner, self)),
        )

    # ----------------------------------------------------------------- TickObserver

    def on_start(self, runner: TreeRunner) -> None:
        with self._lock:
            if self._writer is not None:
                self._add_start_metadata(self._writer)
        self._record_events(runner)

    def _add_start_metadata(self, writer: McapWriter) -> None:
        writer.add_metadata(
            METADATA_NAME,
            {
                "format": FORMAT,
                "m4bt_version": __version__,
                "mission": self.mission_file,
                "start_unix_ns": str(self.start_unix_ns),
                "start_clock_s": repr(self.start_clock_s),
            },
        )

    def on_tick(self, runner: TreeRunner) -> None:
        now_s = self.clock.now()
        pose = self.services.robot.pose()
        velocity = self.services.robot.velocity()
        self._record_odometry(pose, velocity, now_s)
        self._record_maps(now_s)
        self._record_trajectory(pose, now_s)
        self._record_tree(runner, now_s)
        self._record_events(runner)
        self.flush()

    def on_end(self, runner: TreeRunner, result: MissionResult) -> None:
        now_s = self.clock.now()
        self._next_trajectory_s = -math.inf
        self._record_trajectory(self.services.robot.pose(), now_s)
        self._record_tree(runner, now_s, halted=True)
        self._record_events(runner)
        with self._lock:
            if not self._closed and self._writer is not None:
                self._writer.add_metadata(RESULT_METADATA, {"result": json.dumps(result.to_json())})
        self.flush()

    def close(self, record: RunRecord | None = None) -> None:
        """Attach the run record (when the backend gives one) and finish the file (its summary)."""
        from m4bt.observe.record_codec import encode_record

        with self._lock:
            if self._closed:
                return
            self._closed = True
            if self._writer is None or self._file is None:
                return
            if record is not None:
                now_ns = self.unix_ns(self.clock.now())
                self._writer.add_attachment(
                    now_ns, now_ns, RECORD_ATTACHMENT, "application/x-npz", encode_record(record)
                )
            self._writer.finish()
            self._file.close()

    # ----------------------------------------------------------------- per tick

    def _record_odometry(self, pose: Pose2D, velocity: Twist2D, now_s: float) -> None:
        header = self.header(now_s, "map")
        self.write(
            "/odom",
            "nav_msgs/Odometry",
            {
                "header": header,
                "child_frame_id": "base_link",
                "pose": {"pose": pose_message(pose.x, pose.y, pose.yaw), "covariance": [0.0] * 36},
                "twist": {
                    "twist": {
                        "linear": {"x": velocity.v_mps, "y": 0.0, "z": 0.0},
                        "angular": {"x": 0.0, "y": 0.0, "z": velocity.w_rad_s},
                    },
                    "covariance": [0.0] * 36,
                },
            },
            now_s,
        )
        transform = {
            "header": header,
            "child_frame_id": "base_link",
            "transform": {
                "translation": {"x": pose.x, "y": pose.y, "z": 0.0},
                "rotation": quaternion(pose.yaw),
            },
        }
        self.write("/tf", "tf2_msgs/TFMessage", {"transforms": [transform]}, now_s)

    def _record_maps(self, now_s: float) -> None:
        if now_s < self._next_map_s:
            return
        grid = self.services.perception.costmap()
        layers = _layers_of(self.services.perception)
        if grid is self._last_grid and layers is self._last_layers:
            return
        self._next_map_s = now_s + self.config.costmap_period_s
        if grid is not self._last_grid:
            self._last_grid = grid
            self.write_grid("/m4bt/costmap", grid.data, grid, now_s)
        if layers is not None and layers is not self._last_layers:
            self._last_layers = layers
            traversability = np.where(
                np.isnan(layers.traversability), -1, np.clip(np.round(layers.traversability * 100.0), 0, 100)
            ).astype(np.int8)
            self.write_grid("/m4bt/traversability", traversability, layers, now_s)
            rows, cols = np.nonzero(layers.valid)
            columns = [
                ("x", (layers.origin_x_m + (cols + 0.5) * layers.resolution_m).astype(np.float32)),
                ("y", (layers.origin_y_m + (rows + 0.5) * layers.resolution_m).astype(np.float32)),
                ("z", layers.elevation_m[rows, cols]),
                ("traversability", np.nan_to_num(layers.traversability[rows, cols], nan=-1.0)),
            ]
            self.write(
                "/m4bt/elevation",
                "sensor_msgs/PointCloud2",
                cloud_message(self.header(now_s, "map"), columns),
                now_s,
            )

    def _record_trajectory(self, pose: Pose2D, now_s: float) -> None:
        last = self._trajectory[-1] if self._trajectory else None
        if last is None or math.hypot(pose.x - last[1], pose.y - last[2]) >= self.config.trajectory_spacing_m:
            self._trajectory.append((now_s, pose.x, pose.y, pose.yaw))
        if now_s < self._next_trajectory_s:
            return
        self._next_trajectory_s = now_s + self.config.trajectory_period_s
        header = self.header(now_s, "map")
        poses = [
            {"header": self.header(t, "map"), "pose": pose_message(x, y, yaw)}
            for t, x, y, yaw in self._trajectory
        ]
        self.write("/m4bt/trajectory", "nav_msgs/Path", {"header": header, "poses": poses}, now_s)

    def _record_tree(self, runner: TreeRunner, now_s: float, halted: bool = False) -> None:
        """Every node not IDLE; ``halted`` marks the state after the end halted the tree."""
        statuses = {runner.paths[id(node)]: status_name(node) for node in runner.root.iterate()}
        shown = {path: status for path, status in statuses.items() if status != "INVALID"}
        line: dict[str, Any] = {"tick": runner.ticks, "t": now_s, "status": shown}
        if halted:
            line["halted"] = True
        self.write_text("/m4bt/tree", json.dumps(line), now_s)

    def _record_events(self, runner: TreeRunner) -> None:
        events: list[Event] = runner.events.events
        for event in events[self._next_event :]:
            if event.kind == "status":
                continue
            text = json.dumps(event.to_json())
            if event.kind == "blackboard":
                self.write_text("/m4bt/blackboard", text, event.time_s)
                if event.key == MODE_KEY:
                    self.write_text("/m4bt/mode", str(event.value), event.time_s)
            else:
                self.write_text("/m4bt/events", text, event.time_s)
        self._next_event = len(events)


def _layers_of(perception: Any) -> Any:
    """The perception's elevation layers when it shows them (the simulator's pipeline does), else None."""
    pipeline = getattr(perception, "pipeline", None)
    layers = getattr(pipeline, "layers", None)
    return layers() if callable(layers) else None


class _Tap:
    """Passes every attribute through to ``inner``; subclasses log some calls on their way."""

    def __init__(self, inner: Any, log: McapRunLog) -> None:
        self._inner = inner
        self._log = log

    def __getattr__(self, name: str) -> Any:
        return getattr(self._inner, name)


class _RobotTap(_Tap):
    def send_velocity(self, twist: Twist2D) -> None:
        self._inner.send_velocity(twist)
        self._log.record_command(twist)


class _PerceptionTap(_Tap):
    def update(self, frame: PointCloudFrame) -> None:
        self._inner.update(frame)
        self._log.record_cloud(frame)


class _PlannerTap(_Tap):
    def plan(self, grid: CostGrid, start_xy: tuple[float, float], goal_xy: tuple[float, float]) -> PlanResult:
        plan: PlanResult = self._inner.plan(grid, start_xy, goal_xy)
        self._log.record_plan(plan)
        return plan
