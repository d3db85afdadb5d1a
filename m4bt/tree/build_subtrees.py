"""Tree files, subtrees and namespaces: reading a file and its declarations, finding a subtree
(in the same file or an included one), and instantiating it in a namespace of its own with its
parameters and key remaps.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from py_trees.behaviour import Behaviour

from m4bt.clock import Clock
from m4bt.tree.build_errors import one_of, plain, suggest, type_name
from m4bt.tree.build_keys import INVALID, KEY_PATTERN, like_default
from m4bt.tree.build_nodes import NodeParser
from m4bt.tree.build_scope import Scope, SourceFile
from m4bt.tree.errors import Location, TreeLoadError
from m4bt.tree.grammar import INSTANCE_KEYS, SUBTREE_KEYS, TREE_FILE_KEYS
from m4bt.tree.model import LeafOverride
from m4bt.tree.plugins import import_plugins
from m4bt.tree.registry import Registry
from m4bt.tree.xml_source import is_xml, load_xml_tree_file
from m4bt.tree.yaml_source import YamlList, YamlMap, display_path, load_yaml_file

IDENTIFIER = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")


class SubtreeBuilder(NodeParser):
    """Reads tree files and builds subtree instances; includes are resolved inside ``trees_root``."""

    def __init__(
        self,
        registry: Registry,
        context: Any,
        clock: Clock,
        leaf_override: LeafOverride | None,
        trees_root: Path,
    ) -> None:
        super().__init__(registry, context, clock, leaf_override)
        self.trees_root = trees_root.resolve()
        self.files: dict[Path, SourceFile | None] = {}
        self.plugins: list[str] = []
        self.instantiated: set[tuple[Path, str]] = set()
        """(file, subtree name) of every subtree definition that was instantiated."""
        self.reported_includes: set[Location] = set()
        """Include lines already reported as outside the trees folder (one error per line)."""

    def source_file(self, path: Path) -> SourceFile | None:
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
                    suggestions=suggest(key, TREE_FILE_KEYS),
                )
        self.import_file_plugins(data, path.parent)
        source = SourceFile(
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
            if not isinstance(key, str) or not KEY_PATTERN.fullmatch(key):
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
            if not isinstance(name, str) or not IDENTIFIER.fullmatch(name):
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
            defaults[name] = plain(default)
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
                    suggestions=suggest(name, defaults),
                )
                continue
            resolved[name] = self.override_value(name, defaults[name], value, where)
        return resolved

    def override_value(self, name: str, default: Any, value: Any, where: Location) -> Any:
        checked = like_default(value, default)
        if checked is INVALID:
            self.error(
                where,
                f"parameter override '{name}' = {value!r} has the wrong type",
                expected=f"{type_name(type(default))} like its default {default!r}",
                found=type(value).__name__,
            )
            return default
        return checked

    def chain_label(self, source: SourceFile, subtree: str | None) -> str:
        return source.display if subtree is None else f"{source.display}#{subtree}"

    def subtree_definition(
        self, source: SourceFile, name: Any, loc: Location, node_path: str
    ) -> YamlMap | None:
        definition = source.subtrees.get(name) if isinstance(name, str) else None
        if definition is None:
            self.error(
                loc,
                f"unknown subtree {name!r}",
                node_path,
                expected=f"a subtree defined under 'subtrees:' in {source.display}",
                found=str(name),
                suggestions=suggest(name, [key for key in source.subtrees if isinstance(key, str)]),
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
        self, source: SourceFile, name: str, definition: YamlMap, node_path: str, chain: tuple[str, ...]
    ) -> tuple[SourceFile, Any, Location, dict[str, Any], str] | None:
        """The file, root node, its location, declared parameters and label of a subtree."""
        for key in definition:
            if key not in SUBTREE_KEYS:
                self.error(
                    definition.key_loc(key),
                    f"unknown key '{key}' in subtree '{name}'",
                    expected=f"one of {', '.join(SUBTREE_KEYS)}",
                    suggestions=suggest(key, SUBTREE_KEYS),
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
        self, source: SourceFile, definition: YamlMap, node_path: str, chain: tuple[str, ...]
    ) -> tuple[SourceFile, Any, Location, dict[str, Any], str] | None:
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

    def check_unused_subtrees(self, source: SourceFile) -> None:
        """Build (and drop) each subtree of ``source`` that the tree never instantiated."""
        for name in source.subtrees:
            if (source.path, name) in self.instantiated or not isinstance(name, str):
                continue
            saved = (self.nodes, self.reads, self.writes, self.keys_incomplete)
            self.nodes, self.reads, self.writes = {}, [], []
            definition = self.subtree_definition(source, name, source.subtrees.key_loc(name), "")
            if definition is not None:
                scope = Scope(source, dict(source.parameter_values), namespace="", chain=(source.display,))
                self.instantiate(definition, name, source, scope, source.subtrees.value_loc(name), f"/{name}")
            self.nodes, self.reads, self.writes, self.keys_incomplete = saved

    def build_instance(self, node: YamlMap, loc: Location, path: str, scope: Scope) -> Behaviour | None:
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
        source: SourceFile,
        outer: Scope,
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
        scope = Scope(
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
                suggestions=suggest(key, scope.used_keys),
            )
        if unused:
            return None
        info = self.nodes[path]
        info.subtree = name
        info.line, info.column, info.file = loc.line, loc.column, loc.file
        return root

    def instance_parameters(
        self, node: YamlMap, name: str, declared: dict[str, Any], outer: Scope, path: str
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
                    expected=one_of(declared, "no parameters: it declares none"),
                    found=str(param),
                    suggestions=suggest(param, declared),
                )
                continue
            loc = written.value_loc(param)
            value = self.substitute(plain(value), outer, loc, path)
            if value is INVALID:
                ok = False
                continue
            default = declared[param]
            if default is not None:
                checked = like_default(value, default)
                if checked is INVALID:
                    ok = False
                    self.error(
                        loc,
                        f"parameter '{param}' of subtree '{name}' has the wrong type: {value!r}",
                        path,
                        expected=f"{type_name(type(default))} like its default {default!r}",
                        found=type(value).__name__,
                    )
                    continue
                value = checked
            values[param] = value
        return values if ok else None

    def instance_remaps(self, node: YamlMap, outer: Scope, path: str) -> dict[str, str] | None:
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
            if not isinstance(inner, str) or not IDENTIFIER.fullmatch(inner):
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
                None if value is INVALID else self.parse_key_reference(value, f"key '{inner}'", loc, path)
            )
            if reference is None:
                ok = False
                continue
            remaps[inner] = outer.resolve_key(reference)
        return remaps if ok else None
