"""Load-time errors of tree and mission files: each names file, line, column and node path."""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field

from m4bt.tree.names import escaped


@dataclass(frozen=True)
class Location:
    """A place in a source file; ``line`` and ``column`` count from 1."""

    file: str
    line: int = 1
    column: int = 1

    def __str__(self) -> str:
        return f"{self.file}:{self.line}:{self.column}"


@dataclass(frozen=True)
class TreeError:
    """One problem in a tree or mission file.

    ``message`` says what is wrong (and quotes what was found), ``expected`` what would be
    right, ``suggestions`` close matches for an unknown name. ``node_path`` is the path of
    the node in the built tree (``/Mission/Navigate/Plan``), empty when the problem is not
    inside a node.
    """

    file: str
    line: int
    column: int
    message: str
    node_path: str = ""
    expected: str = ""
    found: str = ""
    suggestions: tuple[str, ...] = field(default_factory=tuple)

    @classmethod
    def at(
        cls,
        where: Location,
        message: str,
        *,
        node_path: str = "",
        expected: str = "",
        found: str = "",
        suggestions: Iterable[str] = (),
    ) -> TreeError:
        """An error at ``where``."""
        return cls(
            file=where.file,
            line=where.line,
            column=where.column,
            message=message,
            node_path=node_path,
            expected=expected,
            found=found,
            suggestions=tuple(suggestions),
        )

    @property
    def location(self) -> Location:
        return Location(self.file, self.line, self.column)

    def __str__(self) -> str:
        text = f"{self.file}:{self.line}:{self.column}: "
        if self.node_path:
            text += f"{self.node_path}: "
        text += self.message
        hints = []
        if self.expected:
            hints.append(f"expected {self.expected}")
        if self.suggestions:
            hints.append(f"did you mean {' or '.join(self.suggestions)}?")
        if hints:
            text += f" ({'; '.join(hints)})"
        return escaped(text)  # a name with a newline or a control character cannot forge a line


class TreeLoadError(Exception):
    """A tree or mission file could not be loaded; ``errors`` lists every problem found."""

    def __init__(self, errors: Iterable[TreeError]) -> None:
        self.errors: list[TreeError] = list(errors)
        super().__init__("\n".join(str(error) for error in self.errors))
