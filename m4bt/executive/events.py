"""The event log of a run: every status transition, blackboard change and leaf event, as JSON Lines.

:class:`EventLog` holds the :class:`Event` s of one run in memory and, given a file, writes
them as ``events.jsonl``; :func:`to_json` turns the values the leaves write into plain JSON data.
"""

from __future__ import annotations

import dataclasses
import enum
import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import numpy as np

from m4bt.clock import Clock
from m4bt.types import ReasonCode

_ARRAY_INLINE_LIMIT = 1024
"""Arrays with at most this many elements go to the event log in full; larger ones as a summary."""


def to_json(value: Any) -> Any:
    """``value`` as plain JSON data: dataclasses as objects, enums by value, arrays as lists.

    Non-finite floats become the strings "nan", "inf" and "-inf" (strict JSON has no such
    numbers). An array of more than 1024 elements is summarised as its shape, dtype, min and max.
    """
    if value is None or isinstance(value, bool | int | str):
        return value
    if isinstance(value, float):
        return value if math.isfinite(value) else str(value)
    if isinstance(value, enum.Enum):
        return to_json(value.value)
    if isinstance(value, np.ndarray):
        if value.size > _ARRAY_INLINE_LIMIT:
            finite = value[np.isfinite(value)] if np.issubdtype(value.dtype, np.floating) else value
            summary: dict[str, Any] = {"shape": list(value.shape), "dtype": str(value.dtype)}
            if finite.size:
                summary |= {"min": to_json(finite.min().item()), "max": to_json(finite.max().item())}
            return summary
        return to_json(value.tolist())
    if isinstance(value, np.generic):
        return to_json(value.item())
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: to_json(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, Mapping):
        return {str(key): to_json(item) for key, item in value.items()}
    if isinstance(value, list | tuple | set | frozenset):
        return [to_json(item) for item in value]
    return repr(value)


@dataclass(frozen=True)
class Event:
    """One line of the event log.

    ``kind`` is ``status`` (``node`` went ``old`` -> ``new``, with the leaf's ``reason``),
    ``blackboard`` (``key`` changed to ``value``, as JSON data), ``mission_start``,
    ``mission_end`` or a leaf's own event (``dropped_scan``, ``detector_fired``, ...) with
    its ``detail``.
    """

    time_s: float
    tick: int
    kind: str
    node: str = ""
    old: str = ""
    new: str = ""
    reason: str = ""
    key: str = ""
    value: Any = None
    detail: dict[str, Any] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        line: dict[str, Any] = {"t": self.time_s, "tick": self.tick, "kind": self.kind}
        if self.kind == "status":
            line |= {"node": self.node, "from": self.old, "to": self.new, "reason": self.reason}
        elif self.kind == "blackboard":
            line |= {"key": self.key, "value": self.value}
        else:
            if self.node:
                line["node"] = self.node
            line |= self.detail
        return line

    def __str__(self) -> str:
        if self.kind == "status":
            reason = f" [{self.reason}]" if self.reason and self.reason != ReasonCode.NONE.value else ""
            return f"tick {self.tick} t={self.time_s:.2f}: {self.node} {self.old} -> {self.new}{reason}"
        if self.kind == "blackboard":
            return f"tick {self.tick} t={self.time_s:.2f}: {self.key} = {json.dumps(self.value)[:120]}"
        return (
            f"tick {self.tick} t={self.time_s:.2f}: {self.kind} {self.node} {json.dumps(self.detail)[:120]}"
        )


class EventLog:
    """The events of one run, in memory and (when given a file) as JSON Lines.

    ``leaf_sink`` is the :data:`~m4bt.behaviours.services.EventSink` to give the leaves.
    """

    def __init__(self, clock: Clock, stream: IO[str] | None = None) -> None:
        self.clock = clock
        self.events: list[Event] = []
        self.tick = 0
        self._stream = stream

    @classmethod
    def to_file(cls, clock: Clock, path: Path) -> EventLog:
        """A log that also writes ``path`` (its folder is created)."""
        path.parent.mkdir(parents=True, exist_ok=True)
        return cls(clock, path.open("w", encoding="utf-8"))

    def append(self, event: Event) -> None:
        self.events.append(event)
        if self._stream is not None:
            self._stream.write(json.dumps(event.to_json()) + "\n")

    def record(self, kind: str, **fields: Any) -> None:
        """Append an event of ``kind`` at the current clock time and tick."""
        self.append(Event(self.clock.now(), self.tick, kind, **fields))

    def leaf_sink(self, kind: str, fields: dict[str, Any]) -> None:
        details = dict(fields)
        node = str(details.pop("node", ""))
        self.record(kind, node=node, detail={key: to_json(value) for key, value in details.items()})

    def close(self) -> None:
        if self._stream is not None:
            self._stream.close()
            self._stream = None
