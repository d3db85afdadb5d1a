"""Parsing the nodes of a tree file: each node mapping is checked against the grammar and the
registry and built as a py_trees behaviour (composites, decorators, guards, leaves, actions).

Subtree instances (``subtree:``) are built by :class:`~m4bt.tree.build_subtrees.SubtreeBuilder`,
which derives from :class:`NodeParser`.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Iterable, Mapping
from typing import Any

import py_trees
from py_trees.behaviour import Behaviour

from m4bt.clock import Clock
from m4bt.tree.btcpp import suggestion_for
from m4bt.tree.build_errors import plain, suggest, with_article
from m4bt.tree.build_keys import KeyUse, PortsAndKeys
from m4bt.tree.build_scope import Scope
from m4bt.tree.controls import Fallback, attach_conditions, report_skips
from m4bt.tree.decorators import Guard
from m4bt.tree.errors import Location
from m4bt.tree.grammar import (
    ACTIONS,
    COMPOSITES,
    CONDITION_KEYS,
    DECORATORS,
    LEAF_KEYS,
    NODE_KINDS,
    CompositeKind,
)
from m4bt.tree.model import LeafOverride, LeafRequest, NodeInfo
from m4bt.tree.names import skeleton
from m4bt.tree.registry import Registry, UnknownBehaviourError
from m4bt.tree.script import CompiledScript
from m4bt.tree.yaml_source import YamlList, YamlMap


class NodeParser(PortsAndKeys, ABC):
    """Builds the node mappings of a tree, recording each node's :class:`~m4bt.tree.model.NodeInfo`."""

    def __init__(
        self, registry: Registry, context: Any, clock: Clock, leaf_override: LeafOverride | None
    ) -> None:
        super().__init__()
        self.registry = registry
        self.context = context
        self.clock = clock
        self.leaf_override = leaf_override
        self.nodes: dict[str, NodeInfo] = {}
        self.failed_plugins: list[str] = []
        """Plugin modules that failed to import (an unknown behaviour may be theirs)."""

    @abstractmethod
    def build_instance(self, node: YamlMap, loc: Location, path: str, scope: Scope) -> Behaviour | None:
        """A subtree instance node (``subtree:``): built by the subtree layer."""

    def build_node(
        self, node: Any, loc: Location, parent_path: str, scope: Scope, name: str = ""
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
        self, node: YamlMap, kind: str, loc: Location, path: str, scope: Scope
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

    def build_action(
        self, node: YamlMap, kind: str, loc: Location, path: str, scope: Scope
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
                self.reads.append(KeyUse(args["copy_from"], "value", path, node.value_loc("value")))
            else:  # the literal's type is the key's
                index = next(
                    i for i, use in enumerate(self.writes) if use.node_path == path and use.port == "key"
                )
                self.writes[index] = KeyUse(
                    args["key"], "key", path, node.value_loc("key"), type(plain(value))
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
                    suggestions=[written.split(" ")[0]] if written else suggest(unknown, NODE_KINDS),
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
                    f"unknown key '{key}' for {with_article(what)}",
                    path,
                    expected=f"one of {', '.join(allowed)}",
                    found=str(key),
                    suggestions=suggest(key, allowed),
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
        self, items: list[Any], locs: list[Location], parent_path: str, scope: Scope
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

    def build_composite(
        self, node: YamlMap, kind: str, loc: Location, path: str, scope: Scope
    ) -> Behaviour | None:
        spec = COMPOSITES[kind]
        allowed = {kind: "", **spec.args, "children": "", "doc": ""}
        ok = self.check_keys(node, allowed, kind, path, reported_elsewhere=("child",))
        ok = self.check_name(node, kind, path) and ok
        if "child" in node:
            self.error(
                node.key_loc("child"),
                f"{with_article(kind)} takes 'children', not 'child'",
                path,
                expected="'children:' with a list of nodes",
            )
        args = self.args(node, spec.args, kind, path, scope)
        children_value = node.get("children")
        if isinstance(children_value, YamlMap):
            self.error(
                node.value_loc("children"),
                f"'children' of {with_article(kind)} is a mapping, not a list",
                path,
                expected="'children:' with a list of nodes, each item starting with '- '",
                found="a mapping",
            )
            return None
        if not isinstance(children_value, YamlList) or not children_value:
            found = "no 'children'" if "children" not in node else f"children: {children_value!r}"
            self.error(
                node.value_loc("children") if "children" in node else loc,
                f"{with_article(kind)} needs at least one child",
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
            composite = Fallback(name, memory=args["memory"], children=children)
        else:
            policy = self.parallel_policy(node, args, children, path)
            if policy is None:
                return None
            composite = py_trees.composites.Parallel(name, policy=policy, children=children)
        report_skips(composite)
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
        self.error(
            loc, f"{with_article(spec.name)} has {count} children", path, expected=f"{wanted} children"
        )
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
                    suggestions=suggest(name, by_name),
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
                f"{with_article(kind)} decorates exactly one child, found 'children' with {count}",
                path,
                expected="'child:' with one node",
                found=f"{count} children",
            )
            return None
        if key not in node:
            self.error(loc, f"{with_article(kind)} needs '{key}'", path, expected=f"'{key}:' with one node")
            return None
        value = node[key]
        if isinstance(value, YamlList):
            self.error(
                node.value_loc(key),
                f"{with_article(kind)} decorates exactly one child, found a list of {len(value)}",
                path,
                expected=f"'{key}:' with one node (a mapping, not a list)",
                found=f"{len(value)} children",
            )
            return None
        return value, node.value_loc(key)

    def build_decorator(
        self, node: YamlMap, kind: str, loc: Location, path: str, scope: Scope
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
        report_skips(decorator)
        self.record(path, kind, kind, loc, decorator, self.recorded_args(args))
        return decorator

    def build_child(self, node: Any, loc: Location, parent_path: str, scope: Scope) -> Behaviour | None:
        children = self.build_children([node], [loc], parent_path, scope)
        return children[0] if children else None

    def build_guard(self, node: YamlMap, loc: Location, path: str, scope: Scope) -> Behaviour | None:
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

    def build_leaf(self, node: YamlMap, loc: Location, path: str, scope: Scope) -> Behaviour | None:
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
            use = KeyUse(key, port, path, self.port_loc(node, port), declared.type)
            if port in spec.reads:
                self.reads.append(use)
            if port in spec.writes:
                self.writes.append(use)
        self.record(path, "behaviour", spec.name, loc, leaf, params, ports)
        return leaf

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
