"""A :class:`~m4bt.report.RunRecord` as bytes and back, without pickle.

The record is written into ``run.mcap`` as an attachment at the end of the run, so that
``m4bt replay`` can draw ``report.png`` again. Arrays go into an ``.npz`` archive (loaded with
``allow_pickle=False``); everything else goes into one JSON document in the same archive.
Decoding follows the record's type hints, so a field missing from an older file is reported.
"""

from __future__ import annotations

import dataclasses
import enum
import io
import json
import types
import typing
from typing import Any

import numpy as np

from m4bt.report import RunRecord

RECORD_ENTRY = "record.json"
CODEC_VERSION = 1


class RecordDecodeError(ValueError):
    """The attachment does not hold a run record of this version."""


def _encode(value: Any, arrays: dict[str, np.ndarray]) -> Any:
    if isinstance(value, np.ndarray):
        name = f"a{len(arrays)}"
        arrays[name] = value
        return {"__array__": name}
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: _encode(getattr(value, f.name), arrays) for f in dataclasses.fields(value)}
    if isinstance(value, enum.Enum):
        return value.value
    if isinstance(value, dict):
        return {str(key): _encode(item, arrays) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return [_encode(item, arrays) for item in value]
    if isinstance(value, np.generic):
        return value.item()
    return value


def encode_record(record: RunRecord) -> bytes:
    """The record as an ``.npz`` archive: its arrays and one JSON document."""
    arrays: dict[str, np.ndarray] = {}
    document = {"version": CODEC_VERSION, "record": _encode(record, arrays)}
    buffer = io.BytesIO()
    text = np.frombuffer(json.dumps(document).encode("utf-8"), dtype=np.uint8)
    arrays[RECORD_ENTRY] = text
    np.savez_compressed(buffer, **arrays)  # type: ignore[arg-type]
    return buffer.getvalue()


def _decode(hint: Any, data: Any, arrays: Any, where: str) -> Any:
    origin = typing.get_origin(hint)
    if isinstance(data, dict) and "__array__" in data:
        return np.array(arrays[data["__array__"]])
    if dataclasses.is_dataclass(hint) and isinstance(hint, type):
        if not isinstance(data, dict):
            raise RecordDecodeError(f"{where}: expected an object")
        hints = typing.get_type_hints(hint)
        values = {}
        for f in dataclasses.fields(hint):
            if f.name not in data:
                raise RecordDecodeError(f"{where}.{f.name}: missing (a run of another version?)")
            values[f.name] = _decode(hints[f.name], data[f.name], arrays, f"{where}.{f.name}")
        return hint(**values)
    if isinstance(hint, type) and issubclass(hint, enum.Enum):
        return hint(data)
    if origin is tuple:
        args = typing.get_args(hint)
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_decode(args[0], item, arrays, where) for item in data)
        return tuple(_decode(arg, item, arrays, where) for arg, item in zip(args, data, strict=True))
    if origin is list:
        (arg,) = typing.get_args(hint)
        return [_decode(arg, item, arrays, where) for item in data]
    if origin is dict:
        _, arg = typing.get_args(hint)
        return {key: _decode(arg, item, arrays, where) for key, item in data.items()}
    if origin in (typing.Union, types.UnionType):
        return data
    if hint is float:
        return float(data)
    return data


def decode_json(hint: Any, data: Any) -> Any:
    """A value of type ``hint`` (a dataclass, say) from the JSON data :func:`_encode` gives, no arrays."""
    return _decode(hint, data, {}, hint.__name__ if isinstance(hint, type) else "value")


def decode_record(data: bytes) -> RunRecord:
    """The record written by :func:`encode_record`; :class:`RecordDecodeError` if it is not one."""
    try:
        archive = np.load(io.BytesIO(data), allow_pickle=False)
        document = json.loads(bytes(archive[RECORD_ENTRY]).decode("utf-8"))
    except (ValueError, KeyError, OSError) as error:
        raise RecordDecodeError(f"not a run record archive: {error}") from None
    if document.get("version") != CODEC_VERSION:
        raise RecordDecodeError(
            f"run record of codec version {document.get('version')!r}; this m4bt reads {CODEC_VERSION}"
        )
    record: RunRecord = _decode(RunRecord, document["record"], archive, "record")
    return record
