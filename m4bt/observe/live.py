"""``m4bt run --live [PORT]``: the running mission served to Foxglove over WebSocket (foxglove-sdk).

:class:`FoxgloveLive` is a :class:`~m4bt.observe.mcap_log.MessageSink` of the run's
recorder: it advertises every topic of ``run.mcap`` (:data:`~m4bt.observe.mcap_log.TOPICS`)
with its ROS 2 schema (``ros2msg``) and CDR encoding, and forwards the very bytes written to
the file. A topic that no client subscribes to is not even encoded, so an unwatched live view
costs nothing per tick. Open it in Foxglove with *Open connection -> Foxglove WebSocket ->
ws://HOST:PORT* and import the layout ``docs/foxglove/m4bt-layout.json`` (:func:`layout`).
"""

from __future__ import annotations

from typing import Any

import foxglove
import foxglove.layouts as fl

from m4bt.observe.groot2 import PortInUseError
from m4bt.observe.mcap_log import TOPICS
from m4bt.observe.msgdefs import schema_text


class FoxgloveLive:
    """A Foxglove WebSocket server with one channel per recorded topic."""

    def __init__(self, port: int, host: str) -> None:
        self.context = foxglove.Context()
        try:
            self.server = foxglove.start_server(name="m4bt", host=host, port=port, context=self.context)
        except Exception as error:  # the SDK raises its own error type for a failed bind
            raise PortInUseError(
                f"the Foxglove live view cannot listen on {host}:{port} ({error}); "
                "give another with --live PORT, or --live 0 for any"
            ) from None
        self.port = self.server.port
        self.channels = {
            topic: foxglove.Channel(
                topic,
                schema=foxglove.Schema(
                    name=type_name, encoding="ros2msg", data=schema_text(type_name).encode()
                ),
                message_encoding="cdr",
                context=self.context,
            )
            for topic, type_name in TOPICS.items()
        }
        self.sent = 0

    def active(self, topic: str) -> bool:
        channel = self.channels.get(topic)
        return channel is not None and channel.has_sinks()

    def add(self, topic: str, type_name: str, data: bytes, log_time_ns: int) -> None:
        self.channels[topic].log(data, log_time=log_time_ns)
        self.sent += 1

    def close(self) -> None:
        self.server.stop()


def layout() -> Any:
    """The Foxglove layout of ``docs/foxglove/m4bt-layout.json``: the 3D scene, the tree, the events."""
    scene = fl.ThreeDeePanel(
        title="m4bt",
        config=fl.ThreeDeeConfig(
            follow_tf="base_link",
            topics={
                "/m4bt/costmap": fl.BaseRendererRosOccupancyGridTopicSettings(
                    visible=True, color_mode="costmap"
                ),
                "/m4bt/traversability": fl.BaseRendererRosOccupancyGridTopicSettings(visible=False),
                "/m4bt/elevation": fl.BaseRendererPointCloudTopicSettings(visible=True, point_size=3.0),
                "/m4bt/cloud": fl.BaseRendererPointCloudTopicSettings(visible=True, point_size=2.0),
                "/m4bt/path": fl.BaseRendererPosesTopicSettings(visible=True),
                "/m4bt/trajectory": fl.BaseRendererPosesTopicSettings(visible=True),
                "/odom": fl.BaseRendererPoseTopicSettings(visible=True),
            },
        ),
    )
    side = fl.SplitContainer(
        direction="column",
        items=[
            fl.SplitItem(
                content=fl.RawMessagesPanel(
                    title="tree", config=fl.RawMessagesConfig(topic_path="/m4bt/tree")
                )
            ),
            fl.SplitItem(
                content=fl.RawMessagesPanel(
                    title="mode", config=fl.RawMessagesConfig(topic_path="/m4bt/mode")
                )
            ),
            fl.SplitItem(
                content=fl.RawMessagesPanel(
                    title="events", config=fl.RawMessagesConfig(topic_path="/m4bt/events")
                )
            ),
        ],
    )
    return fl.Layout(
        content=fl.SplitContainer(
            direction="row",
            items=[fl.SplitItem(proportion=2, content=scene), fl.SplitItem(proportion=1, content=side)],
        )
    )
