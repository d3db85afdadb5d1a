"""A safe YAML loader that remembers where every value came from and refuses duplicate keys.

PyYAML's ``safe_load`` forgets line numbers and silently keeps the last of two equal keys.
:class:`LineLoader` is a :class:`yaml.SafeLoader` (the same safe tags, nothing else) that
builds :class:`YamlMap` and :class:`YamlList` containers recording the location of each
key and value, and reports duplicate keys with both lines.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import yaml

from m4bt.tree.errors import Location, TreeError, TreeLoadError
from m4bt.tree.names import bounded_repr

MAX_FILE_BYTES = 1024 * 1024
"""The largest tree, mission or world file that is read, in bytes (the shipped ones are a few kB)."""
MAX_NESTING_DEPTH = 64
"""The deepest nesting of mappings and sequences in a file, in levels."""
MAX_ALIAS_EXPANSION_NODES = 10_000
"""How many values anchors and aliases (``&a``, ``*a``) may add to a file when expanded."""
MAX_INTEGER_DIGITS = 30
"""The most digits an integer in a file may have (Python refuses 4300; no parameter needs 30)."""


class YamlLimitError(yaml.YAMLError):
    """A file goes beyond one of the limits above; ``where`` is where."""

    def __init__(self, where: Location, message: str, expected: str) -> None:
        super().__init__(message)
        self.error = TreeError.at(where, message, expected=expected)


class YamlMap(dict[Any, Any]):
    """A YAML mapping that knows where it, each key and each value start."""

    def __init__(self, loc: Location) -> None:
        super().__init__()
        self.loc = loc
        self.key_locs: dict[Any, Location] = {}
        self.value_locs: dict[Any, Location] = {}

    def key_loc(self, key: Any) -> Location:
        """Where ``key`` is written (the mapping's start if it is absent)."""
        return self.key_locs.get(key, self.loc)

    def value_loc(self, key: Any) -> Location:
        """Where the value of ``key`` starts (the mapping's start if it is absent)."""
        return self.value_locs.get(key, self.loc)


class YamlList(list[Any]):
    """A YAML sequence that knows where it and each item start."""

    def __init__(self, loc: Location) -> None:
        super().__init__()
        self.loc = loc
        self.item_locs: list[Location] = []

    def item_loc(self, index: int) -> Location:
        return self.item_locs[index] if index < len(self.item_locs) else self.loc


def display_path(path: Path) -> str:
    """``path`` as errors print it: relative to the working directory when it lies below it."""
    absolute = Path(os.path.abspath(path))
    try:
        return str(absolute.relative_to(Path.cwd()))
    except ValueError:
        return str(absolute)


class LineLoader(yaml.SafeLoader):
    """SafeLoader that builds located containers and collects duplicate-key errors."""

    def __init__(self, stream: str, display_name: str) -> None:
        super().__init__(stream)
        self.display_name = display_name
        self.errors: list[TreeError] = []
        self.depth = 0
        self.first_alias: Any = None  # the yaml.Mark of the first alias

    def location(self, node: yaml.Node) -> Location:
        return self.mark_location(node.start_mark)

    def mark_location(self, mark: yaml.Mark) -> Location:
        return Location(self.display_name, mark.line + 1, mark.column + 1)

    def compose_node(self, parent: yaml.Node | None, index: Any) -> yaml.Node:
        """Compose as PyYAML does, refusing nesting deeper than :data:`MAX_NESTING_DEPTH`."""
        event = self.peek_event()
        if isinstance(event, yaml.AliasEvent) and self.first_alias is None:
            self.first_alias = event.start_mark
        self.depth += 1
        try:
            if self.depth > MAX_NESTING_DEPTH:
                raise YamlLimitError(
                    self.mark_location(event.start_mark),
                    f"nested deeper than {MAX_NESTING_DEPTH} levels",
                    expected=f"at most {MAX_NESTING_DEPTH} levels of nested mappings and lists",
                )
            node: yaml.Node | None = super().compose_node(parent, index)  # older stubs: may be None
            if node is None:  # PyYAML composes a node for every event it is asked for here
                raise yaml.composer.ComposerError(None, None, "no node composed", event.start_mark)
            return node
        finally:
            self.depth -= 1

    def get_single_data(self) -> Any:
        """The document's data, after checking what its aliases would expand to."""
        node = self.get_single_node()
        if node is None:
            return None
        self._check_alias_expansion(node)
        return self.construct_document(node)

    def _check_alias_expansion(self, root: yaml.Node) -> None:
        """Refuse a file whose aliases, expanded, add more than :data:`MAX_ALIAS_EXPANSION_NODES`."""
        if self.first_alias is None:
            return
        expanded: dict[int, int] = {}

        def size(node: yaml.Node) -> int:  # the depth is bounded by MAX_NESTING_DEPTH
            if id(node) not in expanded:
                total = 1
                if isinstance(node, yaml.SequenceNode):
                    total += sum(size(item) for item in node.value)
                elif isinstance(node, yaml.MappingNode):
                    total += sum(size(key) + size(value) for key, value in node.value)
                expanded[id(node)] = total
            return expanded[id(node)]

        added = size(root) - len(expanded)
        if added > MAX_ALIAS_EXPANSION_NODES:
            raise YamlLimitError(
                self.mark_location(self.first_alias),
                f"aliases expand this file by more than {MAX_ALIAS_EXPANSION_NODES} values",
                expected=f"anchors and aliases that add at most {MAX_ALIAS_EXPANSION_NODES} values",
            )

    def construct_bounded_int(self, node: yaml.ScalarNode) -> Any:
        """An integer, refused beyond :data:`MAX_INTEGER_DIGITS` digits."""
        digits = sum(char.isalnum() for char in str(node.value))
        if digits > MAX_INTEGER_DIGITS:
            raise YamlLimitError(
                self.location(node),
                f"an integer of {digits} digits",
                expected=f"an integer of at most {MAX_INTEGER_DIGITS} digits",
            )
        return self.construct_yaml_int(node)

    def construct_located_mapping(self, node: yaml.MappingNode) -> YamlMap:
        self._check_duplicate_keys(node)
        self.flatten_mapping(node)  # resolve '<<' merge keys first, as SafeLoader does
        result = YamlMap(self.location(node))
        for key_node, value_node in node.value:
            key = self.construct_object(key_node, deep=True)
            try:
                hash(key)
            except TypeError:
                self.errors.append(
                    TreeError.at(
                        self.location(key_node),
                        "a mapping key must be a plain scalar",
                        found=bounded_repr(key),
                    )
                )
                continue
            result[key] = self.construct_object(value_node, deep=True)
            result.key_locs[key] = self.location(key_node)
            result.value_locs[key] = self.location(value_node)
        return result

    def construct_located_sequence(self, node: yaml.SequenceNode) -> YamlList:
        result = YamlList(self.location(node))
        for item_node in node.value:
            result.append(self.construct_object(item_node, deep=True))
            result.item_locs.append(self.location(item_node))
        return result

    def _check_duplicate_keys(self, node: yaml.MappingNode) -> None:
        first_seen: dict[Any, yaml.Node] = {}
        for key_node, _ in node.value:
            if not isinstance(key_node, yaml.ScalarNode) or key_node.tag == "tag:yaml.org,2002:merge":
                continue
            key = self.construct_object(key_node)
            if key in first_seen:
                first_line = first_seen[key].start_mark.line + 1
                self.errors.append(
                    TreeError.at(
                        self.location(key_node),
                        f"duplicate key {bounded_repr(key)} (first at line {first_line})",
                        expected="each key once per mapping (YAML would silently keep only the last)",
                        found=bounded_repr(key),
                    )
                )
            else:
                first_seen[key] = key_node


LineLoader.add_constructor("tag:yaml.org,2002:map", LineLoader.construct_located_mapping)
LineLoader.add_constructor("tag:yaml.org,2002:seq", LineLoader.construct_located_sequence)
LineLoader.add_constructor("tag:yaml.org,2002:int", LineLoader.construct_bounded_int)


def _first_tab_in_indentation(text: str, display_name: str) -> TreeError | None:
    lines = text.splitlines()
    tab_lines = [
        number for number, line in enumerate(lines, start=1) if "\t" in line[: len(line) - len(line.lstrip())]
    ]
    if not tab_lines:
        return None
    first = tab_lines[0]
    line = lines[first - 1]
    more = f" (and {len(tab_lines) - 1} more lines)" if len(tab_lines) > 1 else ""
    return TreeError.at(
        Location(display_name, first, line.index("\t") + 1),
        f"tab character in indentation{more}",
        expected="spaces (YAML does not allow tabs for indentation)",
        found="tab",
    )


def parse_yaml(text: str, display_name: str) -> tuple[Any, list[TreeError]]:
    """Parse ``text``; returns the located data and the errors (tabs, syntax, duplicate keys)."""
    tab_error = _first_tab_in_indentation(text, display_name)
    if tab_error is not None:
        return None, [tab_error]
    loader = LineLoader(text, display_name)
    try:
        data = loader.get_single_data()
    except YamlLimitError as error:
        return None, [error.error]
    except yaml.MarkedYAMLError as error:
        mark = error.problem_mark or error.context_mark
        where = Location(display_name, mark.line + 1, mark.column + 1) if mark else Location(display_name)
        problem = error.problem or ""
        if error.context:
            started = f" at line {error.context_mark.line + 1}" if error.context_mark else ""
            problem += f", {error.context}{started}"
        if isinstance(error, yaml.constructor.ConstructorError):
            return None, [
                TreeError.at(where, f"YAML error: {problem}", expected="plain YAML (only the safe tags)")
            ]
        return None, [TreeError.at(where, f"YAML syntax error: {problem}")]
    except yaml.YAMLError as error:
        return None, [TreeError.at(Location(display_name), f"YAML error: {error}")]
    finally:
        loader.dispose()
    return data, loader.errors


def load_yaml_file(path: Path, *, what: str = "tree file") -> YamlMap:
    """Read ``path`` as a located YAML mapping; raises :class:`TreeLoadError` with every problem.

    An unreadable file, a YAML syntax error, a tab in indentation, an empty file and a root
    that is not a mapping each give one error; duplicate keys give one error each.
    """
    display_name = display_path(path)
    try:
        with path.open("rb") as stream:
            content = stream.read(MAX_FILE_BYTES + 1)  # never more, whatever the file is
        if len(content) > MAX_FILE_BYTES:
            raise TreeLoadError(
                [
                    TreeError.at(
                        Location(display_name),
                        f"{what} too large: more than {MAX_FILE_BYTES} bytes",
                        expected=f"at most {MAX_FILE_BYTES} bytes",
                    )
                ]
            )
        text = content.decode("utf-8")
    except FileNotFoundError:
        raise TreeLoadError([TreeError.at(Location(display_name), f"{what} not found")]) from None
    except (OSError, UnicodeDecodeError) as error:
        raise TreeLoadError([TreeError.at(Location(display_name), f"cannot read {what}: {error}")]) from None
    data, errors = parse_yaml(text, display_name)
    if errors:
        raise TreeLoadError(errors)
    if data is None:
        raise TreeLoadError(
            [
                TreeError.at(
                    Location(display_name), f"empty {what}", expected="a YAML mapping at the top level"
                )
            ]
        )
    if not isinstance(data, YamlMap):
        raise TreeLoadError(
            [
                TreeError.at(
                    Location(display_name),
                    f"the top level of a {what} must be a mapping",
                    expected="a YAML mapping (key: value lines)",
                    found=type(data).__name__,
                )
            ]
        )
    return data
