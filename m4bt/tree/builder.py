"""The tree builder behind :func:`m4bt.tree.load_tree`: checks a tree file and builds its nodes.

It walks the located YAML of a tree file (and of the files it includes), checks every node
against the grammar and the registry, and builds py_trees behaviours. It never stops at
the first problem: each is recorded as a :class:`~m4bt.tree.errors.TreeError`, and the
node that has it is left out, so that one load reports everything that is wrong.
"""

from __future__ import annotations

import difflib
import re
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import py_trees
from py_trees.behaviour import Behaviour

from m4bt.clock import Clock
from m4bt.tree.btcpp import suggestion_for
from m4bt.tree.controls import attach_conditions
from m4bt.tree.decorators import Guard
from m4bt.tree.errors import Location, TreeError, TreeLoadError
from m4bt.tree.grammar import (
    ACTIONS,
    COMPOSITES,
    CONDITION_KEYS,
    DECORATORS,
    INSTANCE_KEYS,
    LEAF_KEYS,
    NODE_KINDS,
    SUBTREE_KEYS,
    TREE_FILE_KEYS,
    ArgSpec,
    CompositeKind,
)
from m4bt.tree.model import LeafOverride, LeafRequest, LoadedTree, NodeInfo
from m4bt.tree.names import skeleton
from m4bt.tree.plugins import import_plugins
from m4bt.tree.registry import BehaviourSpec, Registry, UnknownBehaviourError
from m4bt.tree.script import BOOL, UNKNOWN, CompiledScript, ScriptError, compile_script
from m4bt.tree.xml_source import is_xml, load_xml_tree_file
from m4bt.tree.yaml_source import YamlList, YamlMap, display_path, load_yaml_file

_IDENTIFIER = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
_KEY = re.compile(r"/?[A-Za-z_][A-Za-z0-9_]*(/[A-Za-z_][A-Za-z0-9_]*)*")
_SUBSTITUTION = re.compile(r"\$\{([^}]*)\}")
_INVALID: Any = object()  # a value that failed its check (the error is already recorded)


def sorted_unique(errors: Iterable[TreeError]) -> list[TreeError]:
    unique = list(dict.fromkeys(errors))
    return sorted(unique, key=lambda error: (error.file, error.line, error.column))


def _a(noun: str) -> str:
    """``noun`` with its indefinite article: 'a sequence', 'an inverter'."""
    return f"{'an' if noun[:1] in 'aeiou' else 'a'} {noun}"


def _one_of(names: Iterable[str], when_empty: str) -> str:
    listed = ", ".join(names)
    return f"one of {listed}" if listed else when_empty


def _suggest(name: object, candidates: Iterable[str]) -> list[str]:
    return difflib.get_close_matches(str(name), list(candidates), n=3, cutoff=0.6)


def _plain(value: Any) -> Any:
    """``value`` with located YAML containers turned into plain dicts and lists."""
    if isinstance(value, dict):
        return {key: _plain(item) for key, item in value.items()}
    if isinstance(value, list):
        return [_plain(item) for item in value]
    return value


def _shown(value: Any) -> str:
    """``value`` as a tree file writes it: ``true``, ``null``, ``'fast'``, ``[1, 2]``."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if value is None:
        return "null"
    return repr(_plain(value))


def _type_name(expected: type) -> str:
    return {bool: "a boolean", int: "an integer", float: "a number", str: "a string"}.get(
        expected, f"a {expected.__name__}"
    )


def _check_type(value: Any, expected: type) -> Any:
    """``value`` converted to ``expected`` (int -> float allowed), or ``_INVALID``."""
    if expected is float:
        if isinstance(value, int | float) and not isinstance(value, bool):
            return float(value)
        return _INVALID
    if expected is int:
        return value if isinstance(value, int) and not isinstance(value, bool) else _INVALID
    if expected is list:
        return _plain(value) if isinstance(value, list) else _INVALID
    if expected is dict:
        return _plain(value) if isinstance(value, dict) else _INVALID
    return value if isinstance(value, expected) else _INVALID


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def _like_default(value: Any, default: Any) -> Any:
    """``value`` if it may replace a tree parameter's ``default``, else ``_INVALID``.

    The default gives the type; numbers stand for each other (kept as given, since where
    the value is used its type is checked again); a ``None`` default takes anything.
    """
    if default is None:
        return _plain(value)
    if _is_number(default):
        return value if _is_number(value) else _INVALID
    return _check_type(value, type(default))


@dataclass
class _SourceFile:
    """One parsed tree file."""

    path: Path
    """Resolved path."""
    data: YamlMap
    parameter_defaults: dict[str, Any]
    subtrees: YamlMap
    inputs: dict[str, str]
    """Absolute key -> description: the keys that the file expects the mission to supply."""
    parameter_values: dict[str, Any] = field(default_factory=dict)
    """The file's parameters as its nodes see them: defaults, with the mission's overrides
    for the file that was loaded."""

    def __post_init__(self) -> None:
        self.parameter_values = dict(self.parameter_defaults)

    @property
    def display(self) -> str:
        return self.data.loc.file


@dataclass
class _Scope:
    """What names mean where a node is built: parameters and blackboard namespace."""

    file: _SourceFile
    parameters: dict[str, Any]
    namespace: str
    """Absolute namespace of keys that are not remapped: '' at the root, else the instance path."""
    remaps: dict[str, str] = field(default_factory=dict)
    """First segment of a relative key -> the absolute key it stands for."""
    used_keys: set[str] = field(default_factory=set)
    """First segments of the relative keys resolved in this scope."""
    chain: tuple[str, ...] = ()
    """The subtree instantiations that led here, for cycle detection."""

    def resolve_key(self, reference: str) -> str:
        if reference.startswith("/"):
            return reference
        first, _, rest = reference.partition("/")
        self.used_keys.add(first)
        if first in self.remaps:
            return self.remaps[first] + (f"/{rest}" if rest else "")
        return f"{self.namespace}/{reference}"


@dataclass(frozen=True)
class _KeyUse:
    key: str
    port: str
    node_path: str
    loc: Location
    type: type | None = None
    """The value's type as the node declares it (None: not declared)."""


def _types_agree(first: type, second: type) -> bool:
    numbers = (int, float)
    if first in numbers and second in numbers:
        return True
    return issubclass(first, second) or issubclass(second, first)


class Builder:
    """Builds one tree, collecting every error instead of stopping at the first."""

    def __init__(
        self,
        registry: Registry,
        context: Any,
        clock: Clock,
        leaf_override: LeafOverride | None,
        trees_root: Path,
    ) -> None:
        self.registry = registry
        self.context = context
        self.clock = clock
        self.leaf_override = leaf_override
        self.trees_root = trees_root.resolve()
        self.errors: list[TreeError] = []
        self.files: dict[Path, _SourceFile | None] = {}
        self.nodes: dict[str, NodeInfo] = {}
        self.reads: list[_KeyUse] = []
        self.writes: list[_KeyUse] = []
        self.plugins: list[str] = []
        self.instantiated: set[tuple[Path, str]] = set()
        """(file, subtree name) of every subtree definition that was instantiated."""
        self.keys_incomplete = False
        """True when some leaf could not be checked, so the read-before-write check would mislead."""
        self.failed_plugins: list[str] = []
        """Plugin modules that failed to import (an unknown behaviour may be theirs)."""
        self.reported_includes: set[Location] = set()
        """Include lines already reported as outside the trees folder (one error per line)."""
        self.literals: dict[str, Any] = {}
        """Key -> value of the literals written on input ports."""
        self.read_only_keys: set[str] = set()
        """Keys that scripts may not assign: the loaded file's ``inputs``."""
        self.unremapped_inputs: dict[str, tuple[Location, str, str, str]] = {}
        """Absolute key -> (instance location, instance path, subtree, input) for each input of an
        included subtree that its instance does not remap."""

    def error(self, loc: Location, message: str, node_path: str = "", **details: Any) -> None:
        self.errors.append(TreeError.at(loc, message, node_path=node_path, **details))

    # ---------------------------------------------------------------- files

    def build(
        self, path: Path, overrides: dict[str, Any], supplied_keys: Iterable[str] | None, subtree: str | None
    ) -> LoadedTree | None:
        """Build the tree of ``path``; ``supplied_keys`` None skips the read-before-write check."""
        source = self.source_file(path)
        if source is None:
            return None
        data = source.data
        self.read_only_keys = set(source.inputs)
        chain = (self.chain_label(source, None),)
        if subtree is None:
            if "tree" in data and "root" not in data:
                self.error(
                    data.key_loc("tree"),
                    "this is a mission file ('tree:' at the top level), not a tree file",
                    expected="a tree file with a 'root:' node (m4bt validate checks mission files)",
                )
                return None
            if "root" not in data:
                self.error(data.loc, "a tree file needs a 'root' node", expected="'root:' with one node")
                return None
            source.parameter_values = self.apply_overrides(source.parameter_defaults, overrides, data, "tree")
            scope = _Scope(source, dict(source.parameter_values), namespace="", chain=chain)
            root = self.build_node(data["root"], data.value_loc("root"), "", scope)
            self.check_unused_subtrees(source)
        else:
            definition = self.subtree_definition(source, subtree, data.loc, "")
            if definition is None:
                return None
            own_label = self.chain_label(source, subtree)
            target = self.subtree_target(source, subtree, definition, "", (*chain, own_label))
            if target is None:
                return None
            target_file, root_node, root_loc, declared, label = target
            resolved = self.apply_overrides(
                {**source.parameter_defaults, **declared}, overrides, data, f"subtree '{subtree}'"
            )
            source.parameter_values = {name: resolved[name] for name in source.parameter_defaults}
            parameters = {**target_file.parameter_values, **{name: resolved[name] for name in declared}}
            scope = _Scope(target_file, parameters, namespace="", chain=(*chain, own_label, label))
            root = self.build_node(root_node, root_loc, "", scope, name=subtree)
        if supplied_keys is not None:
            self.check_keys_are_written([*supplied_keys, *source.inputs])
        self.check_key_types()
        if root is None or self.errors:
            return None
        reads: dict[str, list[str]] = {}
        for use in self.reads:
            reads.setdefault(use.key, []).append(use.node_path)
        writes: dict[str, list[str]] = {}
        for use in self.writes:
            writes.setdefault(use.key, []).append(use.node_path)
        return LoadedTree(
            root=root,
            file=path,
            nodes=self.nodes_in_tree_order(root),
            blackboard_keys=set(reads) | set(writes),
            parameters=scope.parameters,
            reads=reads,
            writes=writes,
            plugins=self.plugins,
            inputs=dict(source.inputs),
            literals=dict(self.literals),
        )

    def source_file(self, path: Path) -> _SourceFile | None:
        """Parse ``path`` once (imports its plugins); None after recording its errors."""
        resolved = path.resolve()
        if resolved in self.files:
            return self.files[resolved]
        try:
            if is_xml(path):
                data = load_xml_tree_file(path, self.registry, needs_main=not self.files)
            else:
                data = load_yaml_file(path)
        except TreeLoadError as error:
            self.errors.extend(error.errors)
            self.files[resolved] = None
            return None
        is_mission = "tree" in data and "root" not in data  # build() says so once
        for key in data:
            if key not in TREE_FILE_KEYS and not is_mission:
                self.error(
                    data.key_loc(key),
                    f"unknown top-level key '{key}'",
                    expected=f"one of {', '.join(TREE_FILE_KEYS)}",
                    found=str(key),
                    suggestions=_suggest(key, TREE_FILE_KEYS),
                )
        self.import_file_plugins(data, path.parent)
        source = _SourceFile(
            path=resolved,
            data=data,
            parameter_defaults=self.parameter_declarations(data, "parameters"),
            subtrees=self.mapping_or_empty(data, "subtrees", "a mapping of subtree names to definitions"),
            inputs=self.input_declarations(data),
        )
        self.files[resolved] = source
        return source

    def import_file_plugins(self, data: YamlMap, folder: Path) -> None:
        if "plugins" not in data:
            return
        modules = data["plugins"]
        if not isinstance(modules, YamlList):
            self.error(
                data.value_loc("plugins"), "'plugins' must be a list", expected="a list of module names"
            )
            return
        plugin_errors = import_plugins(modules, [modules.item_loc(i) for i in range(len(modules))], folder)
        self.errors.extend(plugin_errors)
        self.failed_plugins.extend(error.found for error in plugin_errors if error.found)
        self.plugins.extend(name for name in modules if isinstance(name, str) and name not in self.plugins)

    def input_declarations(self, data: YamlMap) -> dict[str, str]:
        declared = self.mapping_or_empty(data, "inputs", "a mapping of blackboard keys to descriptions")
        inputs = {}
        for key, description in declared.items():
            if not isinstance(key, str) or not _KEY.fullmatch(key):
                self.error(
                    declared.key_loc(key),
                    f"invalid input key {key!r}",
                    expected="a blackboard key: identifiers separated by '/'",
                )
                continue
            inputs[key if key.startswith("/") else f"/{key}"] = (
                "" if description is None else str(description)
            )
        return inputs

    def mapping_or_empty(self, data: YamlMap, key: str, expected: str) -> YamlMap:
        value = data.get(key)
        if value is None:
            return YamlMap(data.value_loc(key))
        if not isinstance(value, YamlMap):
            self.error(
                data.value_loc(key), f"'{key}' must be a mapping", expected=expected, found=repr(value)
            )
            return YamlMap(data.value_loc(key))
        return value

    def parameter_declarations(self, data: YamlMap, key: str) -> dict[str, Any]:
        declared = self.mapping_or_empty(data, key, "a mapping of parameter names to default values")
        defaults = {}
        for name, default in declared.items():
            if not isinstance(name, str) or not _IDENTIFIER.fullmatch(name):
                self.error(
                    declared.key_loc(name),
                    f"invalid parameter name {name!r}",
                    expected="letters, digits and underscores, not starting with a digit",
                )
                continue
            if isinstance(default, dict):
                self.error(
                    declared.value_loc(name),
                    f"parameter '{name}' has a mapping as its default",
                    expected="a scalar or a list",
                )
                continue
            defaults[name] = _plain(default)
        return defaults

    def apply_overrides(
        self, defaults: dict[str, Any], overrides: Mapping[str, Any], data: YamlMap, what: str
    ) -> dict[str, Any]:
        resolved = dict(defaults)
        where = data.key_loc("parameters")
        for name, value in overrides.items():
            if name not in defaults:
                self.error(
                    where,
                    f"parameter override '{name}' is not a parameter of the {what}",
                    expected=f"one of {', '.join(defaults) or '(none declared)'}",
                    found=name,
                    suggestions=_suggest(name, defaults),
                )
                continue
            resolved[name] = self.override_value(name, defaults[name], value, where)
        return resolved

    def override_value(self, name: str, default: Any, value: Any, where: Location) -> Any:
        checked = _like_default(value, default)
        if checked is _INVALID:
            self.error(
                where,
                f"parameter override '{name}' = {value!r} has the wrong type",
                expected=f"{_type_name(type(default))} like its default {default!r}",
                found=type(value).__name__,
            )
            return default
        return checked

    def chain_label(self, source: _SourceFile, subtree: str | None) -> str:
        return source.display if subtree is None else f"{source.display}#{subtree}"

    # ---------------------------------------------------------------- subtrees

    def subtree_definition(
        self, source: _SourceFile, name: Any, loc: Location, node_path: str
    ) -> YamlMap | None:
        definition = source.subtrees.get(name) if isinstance(name, str) else None
        if definition is None:
            self.error(
                loc,
                f"unknown subtree {name!r}",
                node_path,
                expected=f"a subtree defined under 'subtrees:' in {source.display}",
                found=str(name),
                suggestions=_suggest(name, [key for key in source.subtrees if isinstance(key, str)]),
            )
            return None
        if not isinstance(definition, YamlMap):
            self.error(
                source.subtrees.value_loc(name),
                f"subtree '{name}' must be a mapping",
                expected="'root:' (and 'parameters:'), or 'file:' (and 'subtree:')",
            )
            return None
        return definition

    def subtree_target(
        self, source: _SourceFile, name: str, definition: YamlMap, node_path: str, chain: tuple[str, ...]
    ) -> tuple[_SourceFile, Any, Location, dict[str, Any], str] | None:
        """The file, root node, its location, declared parameters and label of a subtree."""
        for key in definition:
            if key not in SUBTREE_KEYS:
                self.error(
                    definition.key_loc(key),
                    f"unknown key '{key}' in subtree '{name}'",
                    expected=f"one of {', '.join(SUBTREE_KEYS)}",
                    suggestions=_suggest(key, SUBTREE_KEYS),
                )
        if "file" in definition:
            if "root" in definition or "parameters" in definition:
                self.error(
                    definition.loc,
                    f"subtree '{name}' has both 'file' and an inline 'root'/'parameters'",
                    expected="either 'file:' (and 'subtree:') or 'root:' (and 'parameters:')",
                )
                return None
            return self.included_target(source, definition, node_path, chain)
        if "root" not in definition:
            self.error(
                definition.loc,
                f"subtree '{name}' has no 'root'",
                expected="'root:' with one node, or 'file:'",
            )
            return None
        defaults = self.parameter_declarations(definition, "parameters")
        return source, definition["root"], definition.value_loc("root"), defaults, f"{source.display}#{name}"

    def included_target(
        self, source: _SourceFile, definition: YamlMap, node_path: str, chain: tuple[str, ...]
    ) -> tuple[_SourceFile, Any, Location, dict[str, Any], str] | None:
        reference = definition["file"]
        loc = definition.value_loc("file")
        if not isinstance(reference, str) or not reference:
            self.error(loc, "'file' must be a path", node_path, expected="a path relative to this file")
            return None
        path = (source.path.parent / reference).resolve()
        if not path.is_relative_to(self.trees_root):
            if loc not in self.reported_includes:
                self.reported_includes.add(loc)
                self.error(
                    loc,
                    f"include '{reference}' is outside the trees folder {self.trees_root}",
                    node_path,
                    expected="a file inside the trees folder, or a wider trees_root (--trees-root, "
                    "or trees_root: in the mission)",
                    found=display_path(path),
                )
            return None
        if not path.is_file():
            self.error(
                loc,
                f"included file '{reference}' not found",
                node_path,
                expected=f"a tree file at {display_path(path)}",
                found=reference,
            )
            return None
        included = self.source_file(path)
        if included is None:
            return None
        inner_name = definition.get("subtree")
        label = self.chain_label(included, inner_name if isinstance(inner_name, str) else None)
        if label in chain:
            cycle = " -> ".join((*chain[chain.index(label) :], label))
            self.error(loc, f"include cycle: {cycle}", node_path, expected="includes that form no cycle")
            return None
        if inner_name is None:
            if "root" not in included.data:
                self.error(
                    loc,
                    f"included file '{reference}' has no 'root'",
                    node_path,
                    expected="a file with 'root:', or 'subtree:' naming one of its subtrees",
                )
                return None
            data = included.data
            return included, data["root"], data.value_loc("root"), dict(included.parameter_defaults), label
        inner = self.subtree_definition(included, inner_name, definition.value_loc("subtree"), node_path)
        if inner is None:
            return None
        return self.subtree_target(included, inner_name, inner, node_path, (*chain, label))

    def check_unused_subtrees(self, source: _SourceFile) -> None:
        """Build (and drop) each subtree of ``source`` that the tree never instantiated."""
        for name in source.subtrees:
            if (source.path, name) in self.instantiated or not isinstance(name, str):
                continue
            saved = (self.nodes, self.reads, self.writes, self.keys_incomplete)
            self.nodes, self.reads, self.writes = {}, [], []
            definition = self.subtree_definition(source, name, source.subtrees.key_loc(name), "")
            if definition is not None:
                scope = _Scope(source, dict(source.parameter_values), namespace="", chain=(source.display,))
                self.instantiate(definition, name, source, scope, source.subtrees.value_loc(name), f"/{name}")
            self.nodes, self.reads, self.writes, self.keys_incomplete = saved

    # ---------------------------------------------------------------- nodes

    def build_node(
        self, node: Any, loc: Location, parent_path: str, scope: _Scope, name: str = ""
    ) -> Behaviour | None:
        """Build one node mapping; ``name`` is the name decided by the parent (unique among siblings)."""
        kind = self.node_kind(node, loc, parent_path)
        if kind is None:
            return None
        path = f"{parent_path}/{name or self.default_name(node, kind)}"
        conditions = {key: node[key] for key in CONDITION_KEYS if key in node}
        if conditions:
            node = self.without_keys(node, conditions)
        built = self.build_kind(node, kind, loc, path, scope)
        if built is None or not conditions:
            return built
        scripts = {}
        for key, code in conditions.items():
            mode = "condition" if key in ("_failureIf", "_successIf", "_skipIf", "_while") else "statements"
            compiled = self.compile_code(
                code, self.key_value_loc(node, key, loc), path, scope, f"'{key}'", mode
            )
            if compiled is None:
                return None
            scripts[key] = compiled
        attach_conditions(built, scripts)
        self.nodes[path].conditions = {key: script.absolute_source for key, script in scripts.items()}
        return built

    def build_kind(
        self, node: YamlMap, kind: str, loc: Location, path: str, scope: _Scope
    ) -> Behaviour | None:
        if kind == "behaviour":
            return self.build_leaf(node, loc, path, scope)
        if kind == "subtree":
            return self.build_instance(node, loc, path, scope)
        if kind in COMPOSITES:
            return self.build_composite(node, kind, loc, path, scope)
        if kind in ACTIONS:
            return self.build_action(node, kind, loc, path, scope)
        if kind == "guard":
            return self.build_guard(node, loc, path, scope)
        return self.build_decorator(node, kind, loc, path, scope)

    @staticmethod
    def without_keys(node: YamlMap, keys: Mapping[str, Any]) -> YamlMap:
        """A copy of ``node`` without ``keys`` (locations kept); the pre- and post-conditions."""
        kept = YamlMap(node.loc)
        for key, value in node.items():
            if key not in keys:
                kept[key] = value
                kept.key_locs[key] = node.key_loc(key)
                kept.value_locs[key] = node.value_loc(key)
        kept.key_locs.update({key: node.key_loc(key) for key in keys})
        kept.value_locs.update({key: node.value_loc(key) for key in keys})
        return kept

    @staticmethod
    def key_value_loc(node: YamlMap, key: str, fallback: Location) -> Location:
        return node.value_locs.get(key, fallback)

    def compile_code(
        self, code: Any, loc: Location, path: str, scope: _Scope, what: str, mode: str
    ) -> CompiledScript | None:
        """Compile a script of a node where it is (keys resolved as ports); None after an error."""
        try:
            compiled = compile_script(
                code,
                resolve=scope.resolve_key,
                read_only=self.read_only_keys,
                allow_assignment=mode == "statements",
            )
        except ScriptError as error:
            where = self.script_location(loc, error.offset)
            self.error(
                where,
                f"{what}: {error.message} (at character {error.offset + 1} of the script)",
                path,
                expected="a condition script that gives true or false, without assignments"
                if mode == "condition"
                else "a script (docs/trees.md, Scripts)",
                found=repr(code),
            )
            return None
        if mode == "condition" and compiled.result_type not in (BOOL, UNKNOWN):
            self.error(
                loc,
                f"{what}: the condition gives {_a(compiled.result_type)}, not true or false",
                path,
                expected="a comparison or a logical expression, e.g. count > 0",
                found=repr(code),
            )
            return None
        for key in compiled.reads:
            self.reads.append(_KeyUse(key, what, path, loc))
        for key in compiled.writes:
            self.writes.append(_KeyUse(key, what, path, loc))
        return compiled

    @staticmethod
    def script_location(loc: Location, offset: int) -> Location:
        """Where character ``offset`` of a script written at ``loc`` is: past the opening quote of
        a quoted YAML value. In XML only the element is known (expat gives no attribute places)."""
        if is_xml(Path(loc.file)):
            return loc
        try:
            line = Path(loc.file).read_text(encoding="utf-8").splitlines()[loc.line - 1]
        except (OSError, IndexError, UnicodeDecodeError):
            line = ""
        quoted = line[loc.column - 1 : loc.column] in ("'", '"')
        return Location(loc.file, loc.line, loc.column + offset + int(quoted))

    def build_action(
        self, node: YamlMap, kind: str, loc: Location, path: str, scope: _Scope
    ) -> Behaviour | None:
        spec = ACTIONS[kind]
        ok = self.check_keys(node, {kind: "", **spec.args, "doc": ""}, kind, path)
        ok = self.check_name(node, kind, path) and ok
        args = self.args(node, spec.args, kind, path, scope)
        if args is None or not ok:
            return None
        if kind == "set_blackboard":
            args["copy_from"] = None
            value = args["value"]
            if isinstance(value, str) and value.startswith("{") and value.endswith("}"):
                reference = self.parse_key_reference(value, "'value'", node.value_loc("value"), path)
                if reference is None:
                    return None
                args["copy_from"] = scope.resolve_key(reference)
                args["value"] = "{" + args["copy_from"] + "}"
                self.reads.append(_KeyUse(args["copy_from"], "value", path, node.value_loc("value")))
            else:  # the literal's type is the key's
                index = next(
                    i for i, use in enumerate(self.writes) if use.node_path == path and use.port == "key"
                )
                self.writes[index] = _KeyUse(
                    args["key"], "key", path, node.value_loc("key"), type(_plain(value))
                )
        behaviour = spec.build(path.rsplit("/", 1)[1], args, self.clock)
        self.record(path, kind, kind, loc, behaviour, self.recorded_args(args))
        return behaviour

    @staticmethod
    def recorded_args(args: Mapping[str, Any]) -> dict[str, Any]:
        """``args`` as the tree file wrote them (scripts as their source, no derived entries)."""
        return {
            arg: value.absolute_source if isinstance(value, CompiledScript) else value
            for arg, value in args.items()
            if arg != "copy_from"
        }

    def node_kind(self, node: Any, loc: Location, parent_path: str) -> str | None:
        expected = "a mapping with one of the keys " + ", ".join(NODE_KINDS)
        if not isinstance(node, YamlMap):
            self.error(loc, "a node must be a mapping", parent_path, expected=expected, found=repr(node))
            return None
        kinds = [key for key in node if key in NODE_KINDS]
        if len(kinds) > 1:
            self.error(
                node.key_loc(kinds[1]),
                f"a node has one type, found {' and '.join(kinds)}",
                parent_path,
                expected=expected,
            )
            return None
        if not kinds:
            unknown = next((key for key in node if key not in LEAF_KEYS), None)
            if unknown is None:
                self.error(node.loc, "node has no type", parent_path, expected=expected)
            else:
                written = suggestion_for(str(unknown))
                self.error(
                    node.key_loc(unknown),
                    f"unknown node type '{unknown}'"
                    + (f" (a BehaviorTree.CPP name: in m4bt it is {written})" if written else ""),
                    parent_path,
                    expected="one of " + ", ".join(NODE_KINDS),
                    found=str(unknown),
                    suggestions=[written.split(" ")[0]] if written else _suggest(unknown, NODE_KINDS),
                )
            return None
        return kinds[0]

    @staticmethod
    def default_name(node: YamlMap, kind: str) -> str:
        """The name a node gets when none is written."""
        if kind in ("behaviour", "subtree"):
            written = node.get("name")
            return str(written if written is not None else node[kind])
        written = node[kind]
        return str(written) if written is not None else "".join(part.title() for part in kind.split("_"))

    def check_keys(
        self,
        node: YamlMap,
        allowed: Mapping[str, Any],
        what: str,
        path: str,
        reported_elsewhere: Iterable[str] = (),
    ) -> bool:
        """Report each key of ``node`` that a ``what`` does not take (but those ``reported_elsewhere``)."""
        ok = True
        for key in node:
            if key in reported_elsewhere:
                ok = False
            elif key not in allowed:
                ok = False
                self.error(
                    node.key_loc(key),
                    f"unknown key '{key}' for {_a(what)}",
                    path,
                    expected=f"one of {', '.join(allowed)}",
                    found=str(key),
                    suggestions=_suggest(key, allowed),
                )
        return ok

    def check_name(self, node: YamlMap, kind: str, path: str) -> bool:
        key = kind if kind not in ("behaviour", "subtree") else "name"
        name = node.get(key)
        if key == "name" and "name" not in node:
            return True
        if name is None and key == kind:
            return True
        if not isinstance(name, str) or not name or "/" in name:
            self.error(
                node.value_loc(key),
                f"invalid node name {name!r}",
                path,
                expected="a non-empty string without '/'",
                found=repr(name),
            )
            return False
        return True

    def build_children(
        self, items: list[Any], locs: list[Location], parent_path: str, scope: _Scope
    ) -> list[Behaviour] | None:
        """Build sibling nodes with unique names; None if any failed."""
        names: list[str] = []
        explicit: dict[str, Location] = {}
        seen_as: dict[str, str] = {}  # skeleton -> the name written first
        for item, loc in zip(items, locs, strict=True):
            kind = (
                next((key for key in item if key in NODE_KINDS), None) if isinstance(item, YamlMap) else None
            )
            if kind is None:
                names.append("")
                continue
            written = item.get("name") if kind in ("behaviour", "subtree") else item.get(kind)
            if isinstance(written, str) and written:
                if written in explicit:
                    self.error(
                        loc,
                        f"duplicate node name '{written}' (first at line {explicit[written].line})",
                        parent_path,
                        expected="names unique among siblings",
                    )
                elif seen_as.setdefault(skeleton(written), written) != written:
                    first = seen_as[skeleton(written)]
                    self.error(
                        loc,
                        f"node name {written!a} looks the same as its sibling {first!a} "
                        f"(line {explicit[first].line}): they differ only by invisible or look-alike "
                        "characters",
                        parent_path,
                        expected="sibling names that a reader can tell apart",
                    )
                explicit.setdefault(written, loc)
                names.append(written)
            else:
                names.append("")
        taken = set(explicit)
        for index, item in enumerate(items):
            if names[index] or not isinstance(item, YamlMap):
                continue
            kind = next((key for key in item if key in NODE_KINDS), None)
            if kind is None:
                continue
            base = self.default_name(item, kind)
            candidate, count = base, 1
            while candidate in taken:
                count += 1
                candidate = f"{base}_{count}"
            taken.add(candidate)
            names[index] = candidate
        built = [
            self.build_node(item, loc, parent_path, scope, name)
            for item, loc, name in zip(items, locs, names, strict=True)
        ]
        if any(child is None for child in built):
            return None
        return [child for child in built if child is not None]

    def args(
        self, node: YamlMap, specs: Mapping[str, ArgSpec], kind: str, path: str, scope: _Scope
    ) -> dict[str, Any] | None:
        """Check and substitute the arguments of a control node."""
        values: dict[str, Any] = {}
        ok = True
        for arg, spec in specs.items():
            if arg not in node:
                if spec.required:
                    ok = False
                    self.error(
                        node.loc,
                        f"{_a(kind)} needs '{arg}'",
                        path,
                        expected=f"'{arg}:' with {_type_name(spec.type)} - {spec.doc}",
                    )
                elif spec.key:  # a default key is resolved where the node is, as a written one
                    reference = self.parse_key_reference(
                        spec.default, f"'{arg}' of {_a(kind)}", node.loc, path
                    )
                    values[arg] = scope.resolve_key(reference) if reference is not None else spec.default
                    uses = self.writes if spec.key == "writes" else self.reads
                    uses.append(_KeyUse(values[arg], arg, path, node.loc))
                else:
                    values[arg] = spec.default
                continue
            loc = node.value_loc(arg)
            value = self.substitute(node[arg], scope, loc, path)
            if value is _INVALID:
                ok = False
                continue
            checked = self.check_value(
                value, spec.type, spec.choices, f"'{arg}' of {_a(kind)}", loc, path, spec.doc
            )
            if checked is _INVALID:
                ok = False
                continue
            bound = self.check_bounds(checked, spec, arg, kind, loc, path)
            ok = ok and bound
            if spec.script:
                checked = self.compile_code(checked, loc, path, scope, f"'{arg}' of {_a(kind)}", spec.script)
                ok = ok and checked is not None
            elif spec.key:
                reference = self.parse_key_reference(checked, f"'{arg}' of {_a(kind)}", loc, path)
                if reference is None:
                    ok = False
                else:
                    checked = scope.resolve_key(reference)
                    uses = self.writes if spec.key == "writes" else self.reads
                    uses.append(_KeyUse(checked, arg, path, loc))
            values[arg] = checked
        return values if ok else None

    def check_bounds(self, value: Any, spec: ArgSpec, arg: str, kind: str, loc: Location, path: str) -> bool:
        if spec.minimum is not None and value < spec.minimum:
            self.error(loc, f"'{arg}' of {_a(kind)} is {value}", path, expected=f"at least {spec.minimum:g}")
            return False
        if spec.exclusive_minimum is not None and value <= spec.exclusive_minimum:
            self.error(
                loc,
                f"'{arg}' of {_a(kind)} is {value}",
                path,
                expected=f"more than {spec.exclusive_minimum:g}",
            )
            return False
        return True

    def check_value(
        self,
        value: Any,
        expected: type,
        choices: tuple[Any, ...],
        what: str,
        loc: Location,
        path: str,
        doc: str = "",
    ) -> Any:
        checked = _check_type(value, expected)
        listed = ", one of " + ", ".join(str(choice) for choice in choices) if choices else ""
        if checked is _INVALID:
            self.error(
                loc,
                f"{what} has the wrong type: {_shown(value)}",
                path,
                expected=_type_name(expected) + listed + (f" ({doc})" if doc else ""),
                found=type(value).__name__,
            )
            return _INVALID
        if choices and checked not in choices:
            self.error(
                loc,
                f"{what} is {_shown(checked)}",
                path,
                expected="one of " + ", ".join(str(choice) for choice in choices),
                found=repr(checked),
                suggestions=_suggest(checked, [str(choice) for choice in choices]),
            )
            return _INVALID
        return checked

    def substitute(self, value: Any, scope: _Scope, loc: Location, path: str) -> Any:
        """``value`` with ``${name}`` replaced by tree parameters; a whole ``${name}`` keeps its type."""
        if isinstance(value, list):
            items = [self.substitute(item, scope, loc, path) for item in value]
            return _INVALID if any(item is _INVALID for item in items) else items
        if isinstance(value, dict):
            entries = {key: self.substitute(item, scope, loc, path) for key, item in value.items()}
            return _INVALID if any(item is _INVALID for item in entries.values()) else entries
        if not isinstance(value, str) or "${" not in value:
            return value
        names = _SUBSTITUTION.findall(value)
        unknown = [name for name in names if name not in scope.parameters]
        if unknown:
            for name in unknown:
                self.error(
                    loc,
                    f"unknown parameter '${{{name}}}'",
                    path,
                    expected="a parameter declared under 'parameters:' of this tree or subtree"
                    + (f" ({', '.join(scope.parameters)})" if scope.parameters else ""),
                    found=name,
                    suggestions=_suggest(name, scope.parameters),
                )
            return _INVALID
        whole = _SUBSTITUTION.fullmatch(value)
        if whole:
            return scope.parameters[whole.group(1)]
        return _SUBSTITUTION.sub(lambda match: str(scope.parameters[match.group(1)]), value)

    def parse_key_reference(self, value: Any, what: str, loc: Location, path: str) -> str | None:
        """``"{key}"`` -> ``key``; None (error recorded) for anything else."""
        if isinstance(value, dict) and len(value) == 1 and next(iter(value.values())) is None:
            inner = next(iter(value))
            self.error(
                loc,
                f"{what} {{{inner}}} was read by YAML as a mapping",
                path,
                expected=f'a quoted reference: "{{{inner}}}"',
            )
            return None
        if isinstance(value, str) and value.startswith("{") and value.endswith("}"):
            key = value[1:-1].strip()
            if _KEY.fullmatch(key):
                return key
        self.error(
            loc,
            f"{what} must be a blackboard reference, found {value!r}",
            path,
            expected='"{key}" (relative to the subtree) or "{/key}" (absolute); key parts are identifiers',
            found=repr(value),
        )
        return None

    # ---------------------------------------------------------------- node kinds

    def build_composite(
        self, node: YamlMap, kind: str, loc: Location, path: str, scope: _Scope
    ) -> Behaviour | None:
        spec = COMPOSITES[kind]
        allowed = {kind: "", **spec.args, "children": "", "doc": ""}
        ok = self.check_keys(node, allowed, kind, path, reported_elsewhere=("child",))
        ok = self.check_name(node, kind, path) and ok
        if "child" in node:
            self.error(
                node.key_loc("child"),
                f"{_a(kind)} takes 'children', not 'child'",
                path,
                expected="'children:' with a list of nodes",
            )
        args = self.args(node, spec.args, kind, path, scope)
        children_value = node.get("children")
        if isinstance(children_value, YamlMap):
            self.error(
                node.value_loc("children"),
                f"'children' of {_a(kind)} is a mapping, not a list",
                path,
                expected="'children:' with a list of nodes, each item starting with '- '",
                found="a mapping",
            )
            return None
        if not isinstance(children_value, YamlList) or not children_value:
            found = "no 'children'" if "children" not in node else f"children: {children_value!r}"
            self.error(
                node.value_loc("children") if "children" in node else loc,
                f"{_a(kind)} needs at least one child",
                path,
                expected="'children:' with a list of nodes",
                found=found,
            )
            return None
        children = self.build_children(
            list(children_value),
            [children_value.item_loc(i) for i in range(len(children_value))],
            path,
            scope,
        )
        if children is None or args is None or not ok:
            return None
        name = path.rsplit("/", 1)[1]
        composite: Behaviour
        if spec.build is not None:
            if not self.child_count_fits(spec, len(children), children_value.loc, path):
                return None
            if kind == "switch" and len(args["cases"]) != len(children) - 1:
                self.error(
                    node.value_loc("cases"),
                    f"a switch with {len(children)} children needs {len(children) - 1} cases, "
                    f"found {len(args['cases'])}",
                    path,
                    expected="one case per child but the last (the default)",
                )
                return None
            composite = spec.build(name, children, args, self.clock)
        elif kind == "sequence":
            composite = py_trees.composites.Sequence(name, memory=args["memory"], children=children)
        elif kind == "selector":
            composite = py_trees.composites.Selector(name, memory=args["memory"], children=children)
        else:
            policy = self.parallel_policy(node, args, children, path)
            if policy is None:
                return None
            composite = py_trees.composites.Parallel(name, policy=policy, children=children)
        self.record(path, kind, kind, loc, composite, self.recorded_args(args))
        return composite

    def child_count_fits(self, spec: CompositeKind, count: int, loc: Location, path: str) -> bool:
        if spec.min_children <= count and (spec.max_children is None or count <= spec.max_children):
            return True
        wanted = (
            f"{spec.min_children} to {spec.max_children}"
            if spec.max_children is not None
            else f"at least {spec.min_children}"
        )
        self.error(loc, f"{_a(spec.name)} has {count} children", path, expected=f"{wanted} children")
        return False

    def parallel_policy(
        self, node: YamlMap, args: dict[str, Any], children: list[Behaviour], path: str
    ) -> py_trees.common.ParallelPolicy.Base | None:
        policy, selected, synchronise = args["policy"], args["selected"], args["synchronise"]
        if policy == "success_on_one":
            if synchronise:
                self.error(
                    node.value_loc("synchronise"),
                    "'synchronise' does not apply to success_on_one",
                    path,
                    expected="synchronise: false, or another policy",
                )
                return None
            if selected:
                self.error(node.key_loc("selected"), "'selected' needs policy success_on_selected", path)
                return None
            return py_trees.common.ParallelPolicy.SuccessOnOne()
        if policy == "success_on_all":
            if selected:
                self.error(node.key_loc("selected"), "'selected' needs policy success_on_selected", path)
                return None
            return py_trees.common.ParallelPolicy.SuccessOnAll(synchronise=synchronise)
        by_name = {child.name: child for child in children}
        if not selected:
            self.error(
                node.key_loc("policy"),
                "policy success_on_selected needs 'selected'",
                path,
                expected="'selected:' with the names of the children that must succeed",
            )
            return None
        chosen = []
        for name in selected:
            if name not in by_name:
                self.error(
                    node.value_loc("selected"),
                    f"selected child {name!r} is not a child of this parallel",
                    path,
                    expected="one of " + ", ".join(by_name),
                    found=repr(name),
                    suggestions=_suggest(name, by_name),
                )
                return None
            chosen.append(by_name[name])
        return py_trees.common.ParallelPolicy.SuccessOnSelected(children=chosen, synchronise=synchronise)

    def single_child(
        self, node: YamlMap, key: str, kind: str, loc: Location, path: str
    ) -> tuple[Any, Location] | None:
        if "children" in node and key == "child":
            count = len(node["children"]) if isinstance(node["children"], list) else 1
            self.error(
                node.key_loc("children"),
                f"{_a(kind)} decorates exactly one child, found 'children' with {count}",
                path,
                expected="'child:' with one node",
                found=f"{count} children",
            )
            return None
        if key not in node:
            self.error(loc, f"{_a(kind)} needs '{key}'", path, expected=f"'{key}:' with one node")
            return None
        value = node[key]
        if isinstance(value, YamlList):
            self.error(
                node.value_loc(key),
                f"{_a(kind)} decorates exactly one child, found a list of {len(value)}",
                path,
                expected=f"'{key}:' with one node (a mapping, not a list)",
                found=f"{len(value)} children",
            )
            return None
        return value, node.value_loc(key)

    def build_decorator(
        self, node: YamlMap, kind: str, loc: Location, path: str, scope: _Scope
    ) -> Behaviour | None:
        spec = DECORATORS[kind]
        allowed = {kind: "", **spec.args, "child": "", "doc": ""}
        ok = self.check_keys(node, allowed, kind, path, reported_elsewhere=("children",))
        ok = self.check_name(node, kind, path) and ok
        args = self.args(node, spec.args, kind, path, scope)
        child_entry = self.single_child(node, "child", kind, loc, path)
        if child_entry is None:
            return None
        child_node, child_loc = child_entry
        child = self.build_child(child_node, child_loc, path, scope)
        if child is None or args is None or not ok:
            return None
        decorator = spec.build(path.rsplit("/", 1)[1], child, args, self.clock)
        self.record(path, kind, kind, loc, decorator, self.recorded_args(args))
        return decorator

    def build_child(self, node: Any, loc: Location, parent_path: str, scope: _Scope) -> Behaviour | None:
        children = self.build_children([node], [loc], parent_path, scope)
        return children[0] if children else None

    def build_guard(self, node: YamlMap, loc: Location, path: str, scope: _Scope) -> Behaviour | None:
        allowed = {"guard": "", "condition": "", "child": "", "doc": ""}
        ok = self.check_keys(node, allowed, "guard", path, reported_elsewhere=("children",))
        ok = self.check_name(node, "guard", path) and ok
        condition_entry = self.single_child(node, "condition", "guard", loc, path)
        child_entry = self.single_child(node, "child", "guard", loc, path)
        if condition_entry is None or child_entry is None:
            return None
        built = self.build_children(
            [condition_entry[0], child_entry[0]], [condition_entry[1], child_entry[1]], path, scope
        )
        if built is None or not ok:
            return None
        guard = Guard(path.rsplit("/", 1)[1], condition=built[0], child=built[1])
        self.record(path, "guard", "guard", loc, guard, {})
        return guard

    def build_leaf(self, node: YamlMap, loc: Location, path: str, scope: _Scope) -> Behaviour | None:
        ok = self.check_keys(node, {"behaviour": "", **LEAF_KEYS}, "behaviour", path)
        ok = self.check_name(node, "behaviour", path) and ok
        behaviour_name = node["behaviour"]
        try:
            spec = self.registry.get(str(behaviour_name))
        except UnknownBehaviourError as unknown:
            self.keys_incomplete = True
            failed = (
                f" (plugin {', '.join(repr(name) for name in self.failed_plugins)} failed to import: "
                "it may be the one that registers it)"
                if self.failed_plugins
                else ""
            )
            self.error(
                node.value_loc("behaviour"),
                f"unknown behaviour '{behaviour_name}'{failed}",
                path,
                expected="a registered behaviour name",
                found=str(behaviour_name),
                suggestions=unknown.suggestions,
            )
            return None
        params = self.leaf_params(node, spec, path, scope)
        ports = self.leaf_ports(node, spec, path, scope)
        if params is None or ports is None or not ok:
            self.keys_incomplete = self.keys_incomplete or ports is None
            return None
        name = path.rsplit("/", 1)[1]
        request = LeafRequest(node_path=path, node_name=name, spec=spec, params=params, ports=ports)
        try:
            leaf = self.leaf_override(request) if self.leaf_override is not None else None
        except (KeyError, ValueError) as error:  # a substitution that does not fit this leaf
            self.error(loc, f"could not substitute behaviour '{spec.name}': {error}", path)
            return None
        if leaf is None:
            try:
                leaf = spec.cls(name=name, params=params, ports=ports, context=self.context)
            except Exception as error:
                self.error(
                    loc, f"could not build behaviour '{spec.name}': {type(error).__name__}: {error}", path
                )
                return None
        if not isinstance(leaf, Behaviour):
            self.error(
                loc,
                f"behaviour '{spec.name}' built a {type(leaf).__name__}",
                path,
                expected="a py_trees behaviour",
            )
            return None
        for port, key in ports.items():
            declared = spec.reads.get(port) or spec.writes[port]
            use = _KeyUse(key, port, path, self.port_loc(node, port), declared.type)
            if port in spec.reads:
                self.reads.append(use)
            if port in spec.writes:
                self.writes.append(use)
        self.record(path, "behaviour", spec.name, loc, leaf, params, ports)
        return leaf

    @staticmethod
    def port_loc(node: YamlMap, port: str) -> Location:
        ports = node.get("ports")
        if isinstance(ports, YamlMap) and port in ports:
            return ports.value_loc(port)
        return node.loc

    def leaf_params(
        self, node: YamlMap, spec: BehaviourSpec, path: str, scope: _Scope
    ) -> dict[str, Any] | None:
        written = node.get("params")
        if written is None:
            written = YamlMap(node.loc)
        if not isinstance(written, YamlMap):
            self.error(
                node.value_loc("params"), "'params' must be a mapping", path, expected="name: value lines"
            )
            return None
        ok = True
        values: dict[str, Any] = {}
        for name, value in written.items():
            if name not in spec.params:
                ok = False
                self.error(
                    written.key_loc(name),
                    f"unknown parameter '{name}' of behaviour '{spec.name}'",
                    path,
                    expected=_one_of(spec.params, "no parameters: it takes none"),
                    found=str(name),
                    suggestions=_suggest(name, spec.params),
                )
                continue
            param = spec.params[name]
            loc = written.value_loc(name)
            value = self.substitute(value, scope, loc, path)
            if value is _INVALID:
                ok = False
                continue
            unit = f" in {param.unit}" if param.unit else ""
            checked = self.check_value(
                value, param.type, param.choices, f"parameter '{name}'", loc, path, (param.doc + unit).strip()
            )
            if checked is _INVALID:
                ok = False
                continue
            values[name] = checked
        for name, param in spec.params.items():
            if name in values or name in written:
                continue
            if param.required:
                ok = False
                unit_text = f" in {param.unit}" if param.unit else ""
                self.error(
                    node.loc,
                    f"behaviour '{spec.name}' needs parameter '{name}'",
                    path,
                    expected=f"params: {{{name}: {_type_name(param.type)}{unit_text}}}",
                )
            else:
                values[name] = param.default
        return values if ok else None

    def leaf_ports(
        self, node: YamlMap, spec: BehaviourSpec, path: str, scope: _Scope
    ) -> dict[str, str] | None:
        written = node.get("ports")
        if written is None:
            written = YamlMap(node.loc)
        if not isinstance(written, YamlMap):
            self.error(
                node.value_loc("ports"), "'ports' must be a mapping", path, expected='port: "{key}" lines'
            )
            return None
        declared = {**spec.reads, **spec.writes}
        ok = True
        references: dict[str, str] = {}
        for port, value in written.items():
            if port not in declared:
                ok = False
                self.error(
                    written.key_loc(port),
                    f"unknown port '{port}' of behaviour '{spec.name}'",
                    path,
                    expected=_one_of(declared, "no ports: it has none"),
                    found=str(port),
                    suggestions=_suggest(port, declared),
                )
                continue
            loc = written.value_loc(port)
            value = self.substitute(value, scope, loc, path)
            if value is not _INVALID and not self.is_reference_like(value):
                literal_key = self.literal_port(value, spec, port, loc, path)
                if literal_key is None:
                    ok = False
                else:
                    references[port] = literal_key
                continue
            reference = (
                None if value is _INVALID else self.parse_key_reference(value, f"port '{port}'", loc, path)
            )
            if reference is None:
                ok = False
                continue
            references[port] = reference
        for port, port_spec in declared.items():
            if port_spec.required and port not in references:
                ok = False
                self.error(
                    node.loc,
                    f"behaviour '{spec.name}' needs port '{port}' mapped",
                    path,
                    expected=f'ports: {{{port}: "{{key}}"}}'
                    + (f" - {port_spec.doc}" if port_spec.doc else ""),
                )
        if not ok:
            return None
        return {port: scope.resolve_key(references.get(port, declared[port].key)) for port in declared}

    @staticmethod
    def is_reference_like(value: Any) -> bool:
        """A blackboard reference, or what was meant as one (``{goal}`` unquoted: a YAML mapping)."""
        if isinstance(value, str):
            return value.startswith("{")
        return isinstance(value, dict) and len(value) == 1 and next(iter(value.values())) is None

    def literal_port(
        self, value: Any, spec: BehaviourSpec, port: str, loc: Location, path: str
    ) -> str | None:
        """The key that holds a literal written on an input port (the runner writes it before the
        first tick); None after an error (a port that the behaviour writes needs a key)."""
        if port in spec.writes:
            self.error(
                loc,
                f"port '{port}' must be a blackboard reference, found {_shown(value)}",
                path,
                expected='"{key}": the behaviour writes this port, so it takes a key, not a literal',
                found=_shown(value),
            )
            return None
        key = f"/_literals{path}/{port}"
        self.literals[key] = _plain(value)
        self.writes.append(_KeyUse(key, port, path, loc, type(_plain(value))))
        return key

    def build_instance(self, node: YamlMap, loc: Location, path: str, scope: _Scope) -> Behaviour | None:
        ok = self.check_keys(node, {"subtree": "", **INSTANCE_KEYS}, "subtree instance", path)
        autoremap = node.get("autoremap", False)
        if not isinstance(autoremap, bool):
            ok = False
            self.error(node.value_loc("autoremap"), "'autoremap' must be true or false", path)
        ok = self.check_name(node, "subtree", path) and ok
        name = node["subtree"]
        definition = self.subtree_definition(scope.file, name, node.value_loc("subtree"), path)
        if definition is None or not ok:
            self.keys_incomplete = True
            return None
        return self.instantiate(definition, name, scope.file, scope, loc, path, node)

    def instantiate(
        self,
        definition: YamlMap,
        name: str,
        source: _SourceFile,
        outer: _Scope,
        loc: Location,
        path: str,
        node: YamlMap | None = None,
    ) -> Behaviour | None:
        """Build an instance of subtree ``name`` of ``source`` at ``path`` (``node``: its mapping)."""
        own_label = self.chain_label(source, name)
        if own_label in outer.chain:
            cycle = " -> ".join((*outer.chain[outer.chain.index(own_label) :], own_label))
            self.error(
                loc, f"subtree cycle: {cycle}", path, expected="subtrees that do not contain themselves"
            )
            self.keys_incomplete = True
            return None
        chain = (*outer.chain, own_label)
        target = self.subtree_target(source, name, definition, path, chain)
        self.instantiated.add((source.path, name))
        if target is None:
            self.keys_incomplete = True
            return None
        target_file, root_node, root_loc, declared, label = target
        if label != own_label:
            chain = (*chain, label)
        instance_node = node if node is not None else YamlMap(loc)
        parameters = self.instance_parameters(instance_node, name, declared, outer, path)
        remaps = self.instance_remaps(instance_node, outer, path)
        if parameters is None or remaps is None:
            self.keys_incomplete = True
            return None
        shares_keys = instance_node.get("autoremap") is True
        scope = _Scope(
            target_file,
            {**target_file.parameter_values, **parameters},
            namespace=outer.namespace if shares_keys else path,
            remaps={**outer.remaps, **remaps} if shares_keys else remaps,
            chain=chain,
        )
        for key in target_file.inputs if target_file is not source and not shares_keys else ():
            relative = key.lstrip("/")  # an included file's inputs are relative to its root
            if relative.split("/")[0] not in remaps:
                self.unremapped_inputs[f"{path}/{relative}"] = (loc, path, name, relative)
        parent_path, _, instance_name = path.rpartition("/")
        root = self.build_node(root_node, root_loc, parent_path, scope, instance_name)
        if root is None:
            return None
        unused = sorted(set(remaps) - scope.used_keys)
        ports = instance_node.get("ports")
        for key in unused:
            where = ports.key_loc(key) if isinstance(ports, YamlMap) else loc
            self.error(
                where,
                f"subtree '{name}' uses no key '{key}'",
                path,
                expected="one of the keys its nodes use: " + (", ".join(sorted(scope.used_keys)) or "(none)"),
                found=key,
                suggestions=_suggest(key, scope.used_keys),
            )
        if unused:
            return None
        info = self.nodes[path]
        info.subtree = name
        info.line, info.column, info.file = loc.line, loc.column, loc.file
        return root

    def instance_parameters(
        self, node: YamlMap, name: str, declared: dict[str, Any], outer: _Scope, path: str
    ) -> dict[str, Any] | None:
        written = node.get("params")
        if written is None:
            return dict(declared)
        if not isinstance(written, YamlMap):
            self.error(
                node.value_loc("params"), "'params' must be a mapping", path, expected="name: value lines"
            )
            return None
        values = dict(declared)
        ok = True
        for param, value in written.items():
            if param not in declared:
                ok = False
                self.error(
                    written.key_loc(param),
                    f"unknown parameter '{param}' of subtree '{name}'",
                    path,
                    expected=_one_of(declared, "no parameters: it declares none"),
                    found=str(param),
                    suggestions=_suggest(param, declared),
                )
                continue
            loc = written.value_loc(param)
            value = self.substitute(_plain(value), outer, loc, path)
            if value is _INVALID:
                ok = False
                continue
            default = declared[param]
            if default is not None:
                checked = _like_default(value, default)
                if checked is _INVALID:
                    ok = False
                    self.error(
                        loc,
                        f"parameter '{param}' of subtree '{name}' has the wrong type: {value!r}",
                        path,
                        expected=f"{_type_name(type(default))} like its default {default!r}",
                        found=type(value).__name__,
                    )
                    continue
                value = checked
            values[param] = value
        return values if ok else None

    def instance_remaps(self, node: YamlMap, outer: _Scope, path: str) -> dict[str, str] | None:
        written = node.get("ports")
        if written is None:
            return {}
        if not isinstance(written, YamlMap):
            self.error(
                node.value_loc("ports"),
                "'ports' must be a mapping",
                path,
                expected='key: "{outer_key}" lines',
            )
            return None
        remaps = {}
        ok = True
        for inner, value in written.items():
            loc = written.value_loc(inner)
            if not isinstance(inner, str) or not _IDENTIFIER.fullmatch(inner):
                ok = False
                self.error(
                    written.key_loc(inner),
                    f"invalid key name {inner!r}",
                    path,
                    expected="an identifier (the first part of a key)",
                )
                continue
            value = self.substitute(value, outer, loc, path)
            if isinstance(value, str) and value.replace(" ", "") == "{=}":
                value = "{" + inner + "}"  # BT.CPP's {=}: the key of the same name where the instance is
            reference = (
                None if value is _INVALID else self.parse_key_reference(value, f"key '{inner}'", loc, path)
            )
            if reference is None:
                ok = False
                continue
            remaps[inner] = outer.resolve_key(reference)
        return remaps if ok else None

    # ---------------------------------------------------------------- results

    def record(
        self,
        path: str,
        kind: str,
        type_name: str,
        loc: Location,
        behaviour: Behaviour,
        params: dict[str, Any],
        ports: dict[str, str] | None = None,
    ) -> None:
        self.nodes[path] = NodeInfo(
            path=path,
            name=behaviour.name,
            kind=kind,
            type_name=type_name,
            file=loc.file,
            line=loc.line,
            column=loc.column,
            behaviour=behaviour,
            params=dict(params),
            ports=dict(ports or {}),
        )

    def nodes_in_tree_order(self, root: Behaviour) -> dict[str, NodeInfo]:
        """The recorded nodes, parents before children (the loader records them children first)."""
        by_id = {id(info.behaviour): info for info in self.nodes.values()}
        ordered: dict[str, NodeInfo] = {}
        pending = [root]
        while pending:
            behaviour = pending.pop()
            info = by_id[id(behaviour)]
            ordered[info.path] = info
            pending.extend(reversed(behaviour.children))
        return ordered

    def check_key_types(self) -> None:
        """A key whose writers and readers declare types that do not agree is an error."""
        first_typed: dict[str, tuple[type, _KeyUse]] = {}
        for use in [*self.writes, *self.reads]:
            if use.type is None:
                continue
            first_type, first = first_typed.setdefault(use.key, (use.type, use))
            if not _types_agree(first_type, use.type):
                self.error(
                    use.loc,
                    f"blackboard key '{use.key}' is {_a(use.type.__name__)} for port '{use.port}' here, "
                    f"but {_a(first_type.__name__)} for {first.node_path} (port '{first.port}')",
                    use.node_path,
                    expected=f"one type per key: {first_type.__name__}",
                    found=use.type.__name__,
                )

    def check_keys_are_written(self, supplied_keys: Iterable[str]) -> None:
        if self.keys_incomplete:
            return
        supplied = {key if key.startswith("/") else f"/{key}" for key in supplied_keys}
        available = {use.key for use in self.writes} | supplied
        for use in self.reads:
            if use.key in available:
                continue
            if use.key in self.unremapped_inputs:
                loc, instance_path, subtree, name = self.unremapped_inputs[use.key]
                self.error(
                    loc,
                    f"subtree '{subtree}' reads its input '{name}' (at {use.loc}, port '{use.port}'), "
                    f"which this instance does not remap, and no node writes '{use.key}'",
                    instance_path,
                    expected=f'a remapping of the input: ports: {{{name}: "{{key}}"}} with a key that a '
                    "node writes or the mission supplies",
                    found=use.key,
                )
                continue
            self.error(
                use.loc,
                f"blackboard key '{use.key}' (port '{use.port}') is read, but no node writes it "
                "and it is not an input",
                use.node_path,
                expected="a key that a node writes, or one listed under the file's 'inputs:'",
                found=use.key,
                suggestions=_suggest(use.key, available),
            )
