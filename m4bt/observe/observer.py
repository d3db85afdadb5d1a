"""The logs every run writes beside ``events.jsonl``: ``tree.btlog`` and ``run.mcap``.

:class:`BtlogObserver` turns the status transitions of the event log into FileLogger2
records; :class:`RunLogs` opens both logs in a run folder and gives the executive its
observers and the service tap of :class:`~m4bt.observe.mcap_log.McapRunLog`.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from m4bt.behaviours.services import Services
from m4bt.clock import Clock
from m4bt.config import ObserveConfig
from m4bt.executive.runner import MissionResult, TickObserver, TreeRunner
from m4bt.observe.btlog import BtlogWriter
from m4bt.observe.btxml import PY_TREES_STATUS, TreeIndex
from m4bt.observe.mcap_log import MCAP_FILE, McapRunLog, MessageSink
from m4bt.report import RunRecord

BTLOG_FILE = "tree.btlog"


class BtlogObserver:
    """Writes ``tree.btlog``: the tree's XML at the start, then every status transition."""

    def __init__(self, path: Path, clock: Clock, start_unix_us: int) -> None:
        self.path = path
        self.clock = clock
        self.start_unix_us = start_unix_us
        self.index: TreeIndex | None = None
        self._writer: BtlogWriter | None = None
        self._start_s = 0.0
        self._next_event = 0

    def on_start(self, runner: TreeRunner) -> None:
        self.index = TreeIndex(runner.root, runner.paths)
        self._start_s = self.clock.now()
        self._writer = BtlogWriter(self.path, self.index.to_xml(), self.start_unix_us)
        self._next_event = len(runner.events.events)

    def on_tick(self, runner: TreeRunner) -> None:
        if self._writer is None or self.index is None:
            return
        events = runner.events.events
        for event in events[self._next_event :]:
            if event.kind == "status":
                uid = self.index.uid_of_path[event.node]
                self._writer.transition(event.time_s - self._start_s, uid, PY_TREES_STATUS[event.new])
        self._next_event = len(events)
        self._writer.flush()

    def on_end(self, runner: TreeRunner, result: MissionResult) -> None:
        self.on_tick(runner)
        if self._writer is not None:
            self._writer.close()


class RunLogs:
    """``tree.btlog`` and ``run.mcap`` of one run in ``folder`` (none when it is None), and the
    live ``sinks`` that get the messages of ``run.mcap`` too."""

    def __init__(
        self,
        folder: Path | None,
        services: Services,
        clock: Clock,
        config: ObserveConfig,
        start_unix_ns: int,
        mission_file: str = "",
        sinks: Sequence[MessageSink] = (),
    ) -> None:
        self.btlog: BtlogObserver | None = None
        if folder is not None:
            folder.mkdir(parents=True, exist_ok=True)
            self.btlog = BtlogObserver(folder / BTLOG_FILE, clock, start_unix_ns // 1000)
        mcap_path = folder / MCAP_FILE if folder is not None else None
        self.mcap = McapRunLog(mcap_path, services, clock, config, start_unix_ns, mission_file, sinks)

    @property
    def observers(self) -> list[TickObserver]:
        return [self.btlog, self.mcap] if self.btlog is not None else [self.mcap]

    def tap(self, services: Services) -> Services:
        return self.mcap.tap(services)

    def close(self, record: RunRecord | None = None) -> None:
        """Finish ``run.mcap`` (with the run record, when there is one)."""
        self.mcap.close(record)
