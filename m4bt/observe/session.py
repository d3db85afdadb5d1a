"""What ``m4bt run`` (and ``m4bt ros executive``) opens to watch a run: its logs and live monitors."""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from m4bt.behaviours.services import Services
from m4bt.clock import Clock
from m4bt.executive.events import EventLog
from m4bt.executive.mission import Mission
from m4bt.executive.runner import TickObserver
from m4bt.observe.groot2 import Groot2Monitor, PortInUseError
from m4bt.observe.mcap_log import MessageSink
from m4bt.observe.observer import RunLogs

__all__ = [
    "PortInUseError",
    "RunLogging",
    "Watchers",
    "add_watch_arguments",
    "open_logs",
    "open_run_logs",
    "open_watchers",
    "watchers_from_arguments",
]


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


def add_watch_arguments(parser: argparse.ArgumentParser, subject: str) -> None:
    """``--monitor [PORT]`` and ``--live [PORT]`` (a port of -1 when given bare: the default)."""
    parser.add_argument(
        "--monitor",
        nargs="?",
        type=int,
        const=-1,
        default=None,
        metavar="PORT",
        help=f"serve {subject} to the Groot2 live monitor on PORT (default 1667) and PORT+1 "
        "(docs/observability.md)",
    )
    parser.add_argument(
        "--live",
        nargs="?",
        type=int,
        const=-1,
        default=None,
        metavar="PORT",
        help=f"serve {subject} to Foxglove over WebSocket on PORT (default 8765)",
    )


def watchers_from_arguments(
    prog: str, mission: Mission, clock: Clock, args: argparse.Namespace
) -> Watchers | None:
    """The watchers that ``args`` (of :func:`add_watch_arguments`) ask for; None, with the reason
    printed to stderr after ``prog``, when a port is taken."""
    try:
        return open_watchers(mission, clock, monitor_port=args.monitor, live_port=args.live)
    except PortInUseError as error:
        print(f"{prog}: {error}", file=sys.stderr)
        return None


@dataclass
class RunLogging:
    """What one run is recorded with: its event log, its files (None: none), who watches its ticks."""

    events: EventLog
    logs: RunLogs | None
    observers: list[TickObserver]

    @property
    def tap_services(self) -> Callable[[Services], Services] | None:
        """What wraps the leaves' services so that the logs see what they send (None: nothing)."""
        return self.logs.tap if self.logs is not None else None


def open_run_logs(
    events_file: Path | None,
    logs_folder: Path | None,
    mission: Mission,
    services: Services,
    clock: Clock,
    watchers: Watchers,
) -> RunLogging:
    """The event log (written to ``events_file`` when given), ``tree.btlog`` and ``run.mcap`` in
    ``logs_folder`` (:func:`open_logs`), and the observers of both and of ``watchers``."""
    events = EventLog.to_file(clock, events_file) if events_file is not None else EventLog(clock)
    logs = open_logs(logs_folder, mission, services, clock, watchers)
    observers = [*(logs.observers if logs is not None else []), *watchers.observers]
    return RunLogging(events, logs, observers)
