"""``tree.btlog`` and ``run.mcap`` of a real simulated run, read back with the real readers and
checked against ``events.jsonl``."""

from __future__ import annotations

import json
import xml.etree.ElementTree as ElementTree
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from m4bt.observe.btlog import BtlogError, read_btlog
from m4bt.observe.btxml import PY_TREES_STATUS, STATUS_NAMES
from m4bt.observe.mcap_log import FORMAT, METADATA_NAME, RECORD_ATTACHMENT
from m4bt.observe.msgdefs import schema_text
from m4bt.observe.record_codec import decode_record


def events_of(folder: Path) -> list[dict[str, Any]]:
    return [json.loads(line) for line in (folder / "events.jsonl").read_text().splitlines()]


def decoded(folder: Path) -> list[tuple[str, int, Any]]:
    with (folder / "run.mcap").open("rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        return [
            (channel.topic, message.log_time, ros)
            for _, channel, message, ros in reader.iter_decoded_messages()
        ]


def test_btlog_holds_the_tree_and_every_transition_of_the_event_log(run_folder: Path) -> None:
    log = read_btlog(run_folder / "tree.btlog")
    assert log.trailing_bytes == 0
    tree = ElementTree.fromstring(log.xml)
    assert tree.get("BTCPP_format") == "4"
    path_of = {int(node.get("_uid", "0")): node.get("_fullpath") for node in tree.iter() if node.get("_uid")}
    assert sorted(path_of) == list(range(1, len(path_of) + 1))
    models = {model.get("ID") for model in tree.find("TreeNodesModel") or []}
    used = {node.tag for node in tree.find("BehaviorTree").iter()} - {"BehaviorTree"}  # type: ignore[union-attr]
    assert used <= models
    statuses = [event for event in events_of(run_folder) if event["kind"] == "status"]
    logged = [(path_of[t.uid], STATUS_NAMES[t.status], t.offset_us) for t in log.transitions]
    expected = [
        (event["node"], STATUS_NAMES[PY_TREES_STATUS[event["to"]]], round(event["t"] * 1e6))
        for event in statuses
    ]
    assert logged == expected
    assert len(logged) > 100


def test_btlog_reader_refuses_another_format(tmp_path: Path) -> None:
    path = tmp_path / "x.btlog"
    path.write_bytes(b"BTCPP4-FileLogger2\x01" + (10**9).to_bytes(4, "little"))
    with pytest.raises(BtlogError, match="does not fit"):
        read_btlog(path)
    path.write_bytes(b"not a log at all")
    with pytest.raises(BtlogError, match=r"not a BT\.CPP FileLogger2 log"):
        read_btlog(path)


def test_mcap_topics_decode_and_match_the_event_log(run_folder: Path) -> None:
    messages = decoded(run_folder)
    events = events_of(run_folder)
    topics = {topic for topic, _, _ in messages}
    assert {
        "/m4bt/costmap",
        "/m4bt/traversability",
        "/m4bt/elevation",
        "/m4bt/path",
        "/m4bt/trajectory",
        "/odom",
        "/tf",
        "/m4bt/cloud",
        "/cmd_vel",
        "/m4bt/mode",
        "/m4bt/events",
        "/m4bt/blackboard",
        "/m4bt/tree",
    } <= topics
    ticks = max(event["tick"] for event in events)
    assert sum(topic == "/odom" for topic, _, _ in messages) == ticks
    blackboard = [json.loads(ros.data) for topic, _, ros in messages if topic == "/m4bt/blackboard"]
    assert blackboard == [event for event in events if event["kind"] == "blackboard"]
    others = [json.loads(ros.data) for topic, _, ros in messages if topic == "/m4bt/events"]
    assert others == [event for event in events if event["kind"] not in ("status", "blackboard")]
    assert others[0]["kind"] == "mission_start" and others[-1]["kind"] == "mission_end"
    modes = [ros.data for topic, _, ros in messages if topic == "/m4bt/mode"]
    assert modes == [str(e["value"]) for e in events if e["kind"] == "blackboard" and e["key"] == "/mode"]


def test_tree_status_each_tick_is_the_event_logs_state(run_folder: Path) -> None:
    events = events_of(run_folder)
    trees = [json.loads(ros.data) for topic, _, ros in decoded(run_folder) if topic == "/m4bt/tree"]
    state: dict[str, str] = {}
    pending = iter(event for event in events if event["kind"] == "status")
    event = next(pending, None)
    *during, last_tick, halted = trees
    assert halted["halted"] and last_tick["tick"] == halted["tick"]
    for tree in during:
        while event is not None and event["tick"] <= tree["tick"]:
            state[event["node"]] = event["to"]
            event = next(pending, None)
        assert tree["status"] == {node: status for node, status in state.items() if status != "INVALID"}
    for rest in [event, *pending]:
        if rest is not None:
            state[rest["node"]] = rest["to"]
    assert halted["status"] == {node: status for node, status in state.items() if status != "INVALID"}


def test_maps_paths_and_cloud_are_well_formed(run_folder: Path) -> None:
    messages = decoded(run_folder)
    grids = [ros for topic, _, ros in messages if topic == "/m4bt/costmap"]
    grid = grids[-1]
    data = (
        np.frombuffer(bytes(b & 0xFF for b in grid.data), dtype=np.int8)
        if isinstance(grid.data, list)
        else np.frombuffer(grid.data, np.int8)
    )
    assert data.size == grid.info.width * grid.info.height
    assert data.min() >= -1 and data.max() <= 100
    assert grid.header.frame_id == "map"
    record = decode_record(attachment(run_folder))
    assert grid.info.resolution == pytest.approx(0.1, abs=0.2)
    clouds = [ros for topic, _, ros in messages if topic == "/m4bt/cloud"]
    assert clouds and all(c.width * c.point_step == len(c.data) for c in clouds)
    assert all(c.width <= 2000 for c in clouds)
    paths = [ros for topic, _, ros in messages if topic == "/m4bt/path"]
    assert len(paths) == len(record.plans)
    first = paths[0].poses
    np.testing.assert_allclose(
        [[p.pose.position.x, p.pose.position.y] for p in first], record.plans[0].waypoints, atol=1e-9
    )
    driven = [ros for topic, _, ros in messages if topic == "/m4bt/trajectory"][-1]
    end = driven.poses[-1].pose.position
    odom = [ros for topic, _, ros in messages if topic == "/odom"][-1].pose.pose.position
    assert (end.x, end.y) == pytest.approx((odom.x, odom.y), abs=0.06)


def attachment(folder: Path) -> bytes:
    with (folder / "run.mcap").open("rb") as stream:
        reader = make_reader(stream)
        (found,) = [a for a in reader.iter_attachments() if a.name == RECORD_ATTACHMENT]
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
    assert metadata[METADATA_NAME]["format"] == FORMAT
    return bytes(found.data)


def test_the_run_record_attachment_round_trips(run_folder: Path) -> None:
    record = decode_record(attachment(run_folder))
    summary = json.loads((run_folder / "summary.json").read_text())
    assert record.lethal_contacts == summary["lethal_contacts"]
    assert len(record.timeline) > 10
    assert record.world_height.values.shape[0] > 0


def test_schema_text_lists_every_dependency_once() -> None:
    text = schema_text("nav_msgs/Odometry")
    assert text.startswith("std_msgs/Header header\n")
    for dependency in (
        "std_msgs/Header",
        "builtin_interfaces/Time",
        "geometry_msgs/Pose",
        "geometry_msgs/Twist",
    ):
        assert text.count(f"MSG: {dependency}\n") == 1
