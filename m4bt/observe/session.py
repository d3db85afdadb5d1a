"""What ``m4bt run`` (and ``m4bt ros executive``) opens to watch a run: its logs and live monitors."""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from m4bt.behaviours.services import Services
from m4bt.clock import Clock
from m4bt.executive import Mission, TickObserver
from m4bt.observe.groot2 import Groot2Monitor, PortInUseError
from m4bt.observe.mcap_log import MessageSink
from m4bt.observe.observer import RunLogs

__all__ = ["PortInUseError", "Watchers", "open_logs", "open_watchers"]


def open_logs(
    folder: Path | None, mission: Mission, services: Services, clock: Clock, watchers: Watchers
) -> RunLogs | None:
    """``tree.btlog`` and ``run.mcap`` in ``folder`` (None: no files), stamped from now (Unix time),
    their messages also sent to the live view of ``watchers``; None when there is nothing to write."""
    if folder is None and not watchers.sinks:
        return None
    return RunLogs(
        folder,
        services,
        clock,
        mission.config.observe,
        time.time_ns(),
        str(mission.file),
        watchers.sinks,
    )


@dataclass
class Watchers:
    """The live monitors of one run (none when not asked for)."""

    observers: list[TickObserver] = field(default_factory=list)
    sinks: list[MessageSink] = field(default_factory=list)
    closers: list[Any] = field(default_factory=list)

    def close(self) -> None:
        for monitor in self.closers:
            monitor.close()


def open_watchers(
    mission: Mission, clock: Clock, *, monitor_port: int | None, live_port: int | None
) -> Watchers:
    """Bind the Groot2 monitor and the Foxglove live view when asked (a port of -1: the default).

    :class:`PortInUseError` when a port is taken; what was opened before is closed again.
    """
    config = mission.config.observe
    watchers = Watchers()
    try:
        if monitor_port is not None:
            port = config.groot2_port if monitor_port < 0 else monitor_port
            monitor = Groot2Monitor(port, clock, config, time.time_ns() // 1000)
            print(
                f"m4bt: Groot2 monitor on {config.monitor_host}:{monitor.port} (PUB {monitor.port + 1})",
                file=sys.stderr,
            )
            watchers.observers.append(monitor)
            watchers.closers.append(monitor)
        if live_port is not None:
            from m4bt.observe.live import FoxgloveLive

            port = config.foxglove_port if live_port < 0 else live_port
            live = FoxgloveLive(port, config.monitor_host)
            print(f"m4bt: Foxglove live view on ws://{config.monitor_host}:{live.port}", file=sys.stderr)
            watchers.sinks.append(live)
            watchers.closers.append(live)
    except PortInUseError:
        watchers.close()
        raise
    return watchers
