"""``m4bt replay RUN_FOLDER``: a run again, from its ``run.mcap``.

- no option: draw ``report.png`` again (into the folder, or ``--output``) from the run record
  attached at the end of the run, the mission result and the events of the log;
- ``--at T``: print the tree (every node's status), the blackboard and the mode at clock time T
  (seconds since the mission's start, simulated time in the simulator);
- ``--ros`` (:mod:`m4bt.ros.replay`): publish the recorded topics over ROS 2.

A killed run's ``run.mcap`` ends without its summary: :func:`read_run` reads every whole record
up to the cut and says where it ends. A folder from another m4bt version (a ``format`` other
than :data:`~m4bt.observe.mcap_log.FORMAT`, or no ``run.mcap``) is refused with exit status 2.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mcap.records import Attachment, Channel, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap_ros2.decoder import DecoderFactory

from m4bt.executive.events import Event
from m4bt.executive.runner import MissionResult
from m4bt.observe.btlog import BtlogError, read_btlog
from m4bt.observe.mcap_log import FORMAT, MCAP_FILE, METADATA_NAME, RECORD_ATTACHMENT, RESULT_METADATA
from m4bt.observe.observer import BTLOG_FILE

EXIT_OK, EXIT_INCOMPLETE, EXIT_BAD_FOLDER = 0, 1, 2


class ReplayError(ValueError):
    """The folder holds no run this m4bt can replay."""


class IncompleteRunError(ReplayError):
    """The log lacks what was asked for (a killed run has no run record)."""


@dataclass
class RecordedMessage:
    """One message of the log: topic, schema name, clock time (s since the start), CDR bytes."""

    topic: str
    schema: str
    clock_s: float
    log_time_ns: int
    data: bytes


@dataclass
class RunLog:
    """What ``run.mcap`` holds, up to where it ends."""

    path: Path
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    messages: list[RecordedMessage] = field(default_factory=list)
    schemas: dict[str, Schema] = field(default_factory=dict)
    attachments: dict[str, bytes] = field(default_factory=dict)
    cut_at_byte: int | None = None
    """Where the file stops being readable (None when it ends with its footer)."""
    cut_reason: str = ""

    @property
    def start_unix_ns(self) -> int:
        return int(self.metadata[METADATA_NAME]["start_unix_ns"])

    @property
    def end_clock_s(self) -> float:
        return self.messages[-1].clock_s if self.messages else 0.0

    def texts(self, topic: str) -> list[tuple[float, str]]:
        """(clock s, text) of each ``std_msgs/String`` on ``topic``."""
        decoder = self._decoder("std_msgs/String")
        return [(m.clock_s, decoder(m.data).data) for m in self.messages if m.topic == topic]

    def decoded(self, topic: str) -> list[tuple[float, Any]]:
        found = [m for m in self.messages if m.topic == topic]
        if not found:
            return []
        decoder = self._decoder(found[0].schema)
        return [(m.clock_s, decoder(m.data)) for m in found]

    def _decoder(self, schema_name: str) -> Any:
        schema = self.schemas[schema_name]
        decoder = DecoderFactory().decoder_for("cdr", schema)
        if decoder is None:
            raise ReplayError(f"{self.path}: no decoder for {schema_name}")
        return decoder

    def events(self) -> list[Event]:
        """The non-status events of the run (blackboard changes, mission start/end, leaf events)."""
        lines = [json.loads(text) for _, text in self.texts("/m4bt/blackboard") + self.texts("/m4bt/events")]
        lines.sort(key=lambda line: (line["t"], line["tick"]))
        return [event_from_json(line) for line in lines]


def event_from_json(line: dict[str, Any]) -> Event:
    """An :class:`~m4bt.executive.Event` from its ``events.jsonl`` line."""
    rest = {key: value for key, value in line.items() if key not in ("t", "tick", "kind")}
    kind = line["kind"]
    if kind == "status":
        return Event(
            line["t"], line["tick"], kind, rest["node"], rest["from"], rest["to"], rest.get("reason", "")
        )
    if kind == "blackboard":
        return Event(line["t"], line["tick"], kind, key=rest["key"], value=rest["value"])
    node = str(rest.pop("node", ""))
    return Event(line["t"], line["tick"], kind, node=node, detail=rest)


def read_run(folder: Path) -> RunLog:
    """Read ``folder/run.mcap`` as far as it goes; :class:`ReplayError` if it is not an m4bt run log."""
    path = folder / MCAP_FILE
    if not path.is_file():
        raise ReplayError(
            f"{folder}: no {MCAP_FILE} (a run folder of an m4bt before the logs, or run with --no-logs)"
        )
    log = RunLog(path)
    channels: dict[int, Channel] = {}
    schemas_by_id: dict[int, Schema] = {}
    start_ns: int | None = None
    with path.open("rb") as stream:
        try:
            for record in StreamReader(stream, skip_magic=False).records:
                if isinstance(record, Schema):
                    schemas_by_id[record.id] = record
                    log.schemas[record.name] = record
                elif isinstance(record, Channel):
                    channels[record.id] = record
                elif isinstance(record, Metadata):
                    log.metadata[record.name] = dict(record.metadata)
                    if record.name == METADATA_NAME:
                        check_format(folder, log.metadata[METADATA_NAME])
                        start_ns = int(record.metadata["start_unix_ns"])
                elif isinstance(record, Attachment):
                    log.attachments[record.name] = bytes(record.data)
                elif isinstance(record, Message):
                    channel = channels[record.channel_id]
                    origin = start_ns if start_ns is not None else record.log_time
                    log.messages.append(
                        RecordedMessage(
                            channel.topic,
                            schemas_by_id[channel.schema_id].name,
                            (record.log_time - origin) / 1e9,
                            record.log_time,
                            bytes(record.data),
                        )
                    )
        except ReplayError:
            raise
        except Exception as error:  # a cut file ends in a partial record or chunk, whatever its kind
            log.cut_at_byte = stream.tell()
            log.cut_reason = f"{type(error).__name__}: {error}"
    if METADATA_NAME not in log.metadata:
        if log.cut_at_byte is not None and not log.messages:
            raise ReplayError(f"{path}: cut before its first chunk ({log.cut_reason}); nothing to replay")
        raise ReplayError(f"{path}: no '{METADATA_NAME}' metadata: not a run log of m4bt (another version?)")
    log.messages.sort(key=lambda message: message.log_time_ns)
    return log


def check_format(folder: Path, metadata: dict[str, str]) -> None:
    found = metadata.get("format", "")
    if found != FORMAT:
        version = metadata.get("m4bt_version", "unknown")
        raise ReplayError(
            f"{folder}: run log format '{found}' (m4bt {version}); this m4bt replays '{FORMAT}' only"
        )


def describe_end(log: RunLog) -> str:
    """Where the log ends, in words."""
    count = len(log.messages)
    if log.cut_at_byte is None:
        return f"{log.path}: {count} messages, complete, up to t={log.end_clock_s:.2f} s"
    return (
        f"{log.path}: cut at byte {log.cut_at_byte} ({log.cut_reason}); read {count} messages, "
        f"up to t={log.end_clock_s:.2f} s (the run was stopped before it closed its log)"
    )


# --------------------------------------------------------------------------- --at T


def state_at(log: RunLog, at_s: float, order: Sequence[str] = ()) -> dict[str, Any]:
    """The tree (node path -> status), the blackboard, the mode and the pose at clock time ``at_s``."""
    tree: dict[str, Any] = {}
    tick = 0
    for clock_s, text in log.texts("/m4bt/tree"):
        if clock_s > at_s:
            break
        line = json.loads(text)
        tree, tick = line["status"], line["tick"]
    board: dict[str, Any] = {}
    for clock_s, text in log.texts("/m4bt/blackboard"):
        if clock_s > at_s:
            break
        line = json.loads(text)
        board[line["key"]] = line["value"]
    mode = "ground"
    for clock_s, text in log.texts("/m4bt/mode"):
        if clock_s <= at_s:
            mode = text
    pose: dict[str, float] = {}
    for clock_s, odometry in log.decoded("/odom"):
        if clock_s > at_s:
            break
        position, orientation = odometry.pose.pose.position, odometry.pose.pose.orientation
        pose = {"x": position.x, "y": position.y, "qz": orientation.z, "qw": orientation.w}
    paths = list(order) or sorted(tree)
    statuses = {path: tree.get(path, "IDLE") for path in paths}
    return {"t": at_s, "tick": tick, "tree": statuses, "blackboard": board, "mode": mode, "pose": pose}


def tree_order(folder: Path) -> list[str]:
    """The node paths in tree order, from ``tree.btlog``'s XML (empty when there is none)."""
    import xml.etree.ElementTree as ElementTree

    try:
        xml = read_btlog(folder / BTLOG_FILE).xml
        return [node.get("_fullpath", "") for node in ElementTree.fromstring(xml).iter() if node.get("_uid")]
    except (OSError, BtlogError, ElementTree.ParseError):
        return []


def print_state(state: dict[str, Any]) -> None:
    print(f"t = {state['t']:.2f} s (tick {state['tick']}), mode {state['mode']}")
    if state["pose"]:
        print(f"pose x={state['pose']['x']:.2f} m, y={state['pose']['y']:.2f} m")
    print("tree:")
    for path, status in state["tree"].items():
        depth = path.count("/") - 1
        print(f"  {'  ' * depth}{path.rsplit('/', 1)[-1]}: {status}")
    print("blackboard:")
    for key, value in sorted(state["blackboard"].items()):
        print(f"  {key} = {json.dumps(value)[:160]}")


# --------------------------------------------------------------------------- report.png


def render_again(folder: Path, log: RunLog, output: Path) -> None:
    """Draw ``report.png`` from the log's run record, result and events."""
    from m4bt.config import ReportConfig
    from m4bt.observe.record_codec import decode_json, decode_record
    from m4bt.report import build_summary, render_report

    if RECORD_ATTACHMENT not in log.attachments or RESULT_METADATA not in log.metadata:
        raise IncompleteRunError(
            f"{log.path}: no run record (the run did not reach its end, or its backend keeps none): "
            "report.png needs it; --at T shows what the log has"
        )
    record = decode_record(log.attachments[RECORD_ATTACHMENT])
    result: MissionResult = decode_json(MissionResult, json.loads(log.metadata[RESULT_METADATA]["result"]))
    events = log.events()
    mission_file = Path(log.metadata[METADATA_NAME].get("mission", folder.name))
    summary = build_summary(mission_file, result, events, record)
    title = f"{mission_file.stem}: {result.outcome.value} ({result.reason.value})"
    render_report(output, title, summary, events, record, ReportConfig())
