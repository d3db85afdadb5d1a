"""The tree builder behind :func:`m4bt.tree.load_tree`: checks a tree file and builds its nodes.

It walks the located YAML of a tree file (and of the files it includes), checks every node
against the grammar and the registry, and builds py_trees behaviours. It never stops at
the first problem: each is recorded as a :class:`~m4bt.tree.errors.TreeError`, and the
node that has it is left out, so that one load reports everything that is wrong.

The builder is split by concern, one layer per module, each deriving from the one before:

- :mod:`m4bt.tree.build_errors`: recording errors, and the words of the messages;
- :mod:`m4bt.tree.build_scope`: the source file, parameters and namespace a node is built in;
- :mod:`m4bt.tree.build_keys`: values, ports and blackboard keys (:class:`PortsAndKeys`);
- :mod:`m4bt.tree.build_nodes`: parsing the node mappings (:class:`NodeParser`);
- :mod:`m4bt.tree.build_subtrees`: files, includes, subtrees and their namespaces
  (:class:`SubtreeBuilder`);
- here: :class:`Builder`, one load from the file to the :class:`~m4bt.tree.model.LoadedTree`.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path
from typing import Any

from py_trees.behaviour import Behaviour

from m4bt.tree.build_scope import Scope
from m4bt.tree.build_subtrees import SubtreeBuilder
from m4bt.tree.model import LoadedTree, NodeInfo


class Builder(SubtreeBuilder):
    """Builds one tree, collecting every error instead of stopping at the first."""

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
            scope = Scope(source, dict(source.parameter_values), namespace="", chain=chain)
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
            scope = Scope(target_file, parameters, namespace="", chain=(*chain, own_label, label))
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
