"""Errors of the tree builder: how a problem is recorded, and the words messages are made of.

The builder (:mod:`m4bt.tree.builder`) never stops at the first problem: each is recorded
with :meth:`ErrorRecorder.error` as a :class:`~m4bt.tree.errors.TreeError`, and the node that
has it is left out, so that one load reports everything that is wrong.
"""

from __future__ import annotations

import difflib
from collections.abc import Iterable
from typing import Any

from m4bt.tree.errors import Location, TreeError


def sorted_unique(errors: Iterable[TreeError]) -> list[TreeError]:
    unique = list(dict.fromkeys(errors))
    return sorted(unique, key=lambda error: (error.file, error.line, error.column))


def with_article(noun: str) -> str:
    """``noun`` with its indefinite article: 'a sequence', 'an inverter'."""
    return f"{'an' if noun[:1] in 'aeiou' else 'a'} {noun}"


def one_of(names: Iterable[str], when_empty: str) -> str:
    listed = ", ".join(names)
    return f"one of {listed}" if listed else when_empty


def suggest(name: object, candidates: Iterable[str]) -> list[str]:
    return difflib.get_close_matches(str(name), list(candidates), n=3, cutoff=0.6)


def plain(value: Any) -> Any:
    """``value`` with located YAML containers turned into plain dicts and lists."""
    if isinstance(value, dict):
        return {key: plain(item) for key, item in value.items()}
    if isinstance(value, list):
        return [plain(item) for item in value]
    return value


def shown(value: Any) -> str:
    """``value`` as a tree file writes it: ``true``, ``null``, ``'fast'``, ``[1, 2]``."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if value is None:
        return "null"
    return repr(plain(value))


def type_name(expected: type) -> str:
    return {bool: "a boolean", int: "an integer", float: "a number", str: "a string"}.get(
        expected, f"a {expected.__name__}"
    )


class ErrorRecorder:
    """Collects the errors of one load."""

    def __init__(self) -> None:
        self.errors: list[TreeError] = []

    def error(self, loc: Location, message: str, node_path: str = "", **details: Any) -> None:
        self.errors.append(TreeError.at(loc, message, node_path=node_path, **details))
