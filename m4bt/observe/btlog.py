"""``tree.btlog``: BehaviorTree.CPP's FileLogger2 format, which Groot2 replays.

The layout (BT.CPP 4 ``bt_file_logger_v2.cpp``), all integers little-endian:

- the 18 characters ``BTCPP4-FileLogger2`` and one byte, the format version 1;
- the tree XML's length (int32) and the XML (:meth:`~m4bt.observe.btxml.TreeIndex.to_xml`);
- the start time (int64, microseconds since the Unix epoch);
- one 9-byte record per status transition: the time since the start (the low 6 bytes of a
  uint64, microseconds), the node uid (uint16) and the new status (uint8, BT.CPP codes).

m4bt writes the clock's (simulated) time since the mission's start as the offset, and each
tick's records are flushed when the tick ends, so that a killed run keeps its transitions.
:func:`read_btlog` parses a file (a truncated last record is reported, not raised).
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO

MAGIC = b"BTCPP4-FileLogger2"
FORMAT_VERSION = 1
RECORD_SIZE = 9
MAX_XML_BYTES = 64 * 1024 * 1024
"""A header claiming a larger tree is refused (a file must not exhaust memory)."""


class BtlogError(ValueError):
    """The file is not a FileLogger2 log."""


@dataclass(frozen=True)
class BtlogTransition:
    """One record: ``offset_us`` after the start, node ``uid`` went to ``status`` (BT.CPP code)."""

    offset_us: int
    uid: int
    status: int


@dataclass(frozen=True)
class Btlog:
    """A parsed ``.btlog``: the tree XML, the start time, the transitions, any trailing bytes."""

    xml: str
    start_unix_us: int
    transitions: list[BtlogTransition]
    trailing_bytes: int
    """Bytes after the last whole record (a run killed while writing one)."""


class BtlogWriter:
    """Writes a FileLogger2 log while the run goes (records buffered within a tick, flushed after)."""

    def __init__(self, path: Path, xml: str, start_unix_us: int) -> None:
        self._file: BinaryIO | None = path.open("wb")
        xml_bytes = xml.encode("utf-8")
        self._file.write(MAGIC + bytes([FORMAT_VERSION]))
        self._file.write(struct.pack("<i", len(xml_bytes)) + xml_bytes)
        self._file.write(struct.pack("<q", start_unix_us))
        self._file.flush()
        self._pending = bytearray()
        self.records = 0

    def transition(self, offset_s: float, uid: int, status: int) -> None:
        """Queue one record at ``offset_s`` seconds after the start."""
        offset_us = max(0, round(offset_s * 1e6)) & 0xFFFF_FFFF_FFFF
        self._pending += struct.pack("<Q", offset_us)[:6] + struct.pack("<HB", uid, status)
        self.records += 1

    def flush(self) -> None:
        """Write the queued records to the file."""
        if self._file is not None and self._pending:
            self._file.write(self._pending)
            self._file.flush()
            self._pending.clear()

    def close(self) -> None:
        self.flush()
        if self._file is not None:
            self._file.close()
            self._file = None


def read_btlog(path: Path) -> Btlog:
    """Parse a FileLogger2 file; :class:`BtlogError` when its header is not one."""
    data = path.read_bytes()
    head = len(MAGIC) + 1
    if len(data) < head + 4 or data[: len(MAGIC)] != MAGIC:
        raise BtlogError(f"{path}: not a BT.CPP FileLogger2 log (no '{MAGIC.decode()}' header)")
    if data[len(MAGIC)] != FORMAT_VERSION:
        raise BtlogError(f"{path}: FileLogger2 format version {data[len(MAGIC)]}, expected {FORMAT_VERSION}")
    (xml_size,) = struct.unpack_from("<i", data, head)
    if xml_size < 0 or xml_size > MAX_XML_BYTES or head + 4 + xml_size + 8 > len(data):
        raise BtlogError(f"{path}: tree XML of {xml_size} bytes does not fit the file ({len(data)} bytes)")
    xml = data[head + 4 : head + 4 + xml_size].decode("utf-8", errors="replace")
    offset = head + 4 + xml_size
    (start_us,) = struct.unpack_from("<q", data, offset)
    offset += 8
    whole = (len(data) - offset) // RECORD_SIZE
    transitions = []
    for index in range(whole):
        at = offset + index * RECORD_SIZE
        offset_us = int.from_bytes(data[at : at + 6], "little")
        uid, status = struct.unpack_from("<HB", data, at + 6)
        transitions.append(BtlogTransition(offset_us, uid, status))
    return Btlog(xml, start_us, transitions, (len(data) - offset) % RECORD_SIZE)
