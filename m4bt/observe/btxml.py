"""An m4bt (py_trees) tree as BehaviorTree.CPP XML, the form Groot2 reads.

:class:`TreeIndex` numbers the nodes as BT.CPP does (``_uid`` from 1, depth first, parent
before children) and writes the XML that BT.CPP's ``WriteTreeToXML(tree, true, true)`` gives:
one ``<BehaviorTree ID="MainTree">``, each node an element named by its type with ``name``,
``_uid`` and ``_fullpath`` (the node's ``/Root/Child/...`` path of ``events.jsonl``), then a
``<TreeNodesModel>`` that declares every type used. The py_trees composites map to BT.CPP's
builtin ones: a sequence without memory is a ``ReactiveSequence``, a selector a
``ReactiveFallback`` or ``Fallback``; other types keep their class name.

Statuses map to BT.CPP's ``NodeStatus`` codes: INVALID -> IDLE (0), RUNNING 1, SUCCESS 2,
FAILURE 3, and a skipped node (:func:`m4bt.tree.controls.is_skipped`) SKIPPED 4.
"""

from __future__ import annotations

import xml.etree.ElementTree as ElementTree
from dataclasses import dataclass

import py_trees
from py_trees.behaviour import Behaviour

from m4bt.tree.controls import Fallback, status_name

TREE_ID = "MainTree"
"""The ``BehaviorTree`` ID (and the one blackboard name) that m4bt serves."""

STATUS_NAMES = ("IDLE", "RUNNING", "SUCCESS", "FAILURE", "SKIPPED")
"""BT.CPP ``NodeStatus`` code -> name."""
PY_TREES_STATUS = {"INVALID": 0, "RUNNING": 1, "SUCCESS": 2, "FAILURE": 3, "SKIPPED": 4}
"""Status name as in ``events.jsonl`` (py_trees' names, and SKIPPED) -> BT.CPP code."""


@dataclass(frozen=True)
class IndexedNode:
    """One node of the tree: its BT.CPP uid, ``/Root/...`` path, BT.CPP type and category."""

    uid: int
    path: str
    type_id: str
    category: str
    """BT.CPP model category: Action, Condition, Control, Decorator."""
    node: Behaviour


def _type_of(node: Behaviour) -> tuple[str, str]:
    """(BT.CPP type ID, model category) of a py_trees node."""
    if isinstance(node, py_trees.composites.Parallel):
        return "Parallel", "Control"
    if isinstance(node, py_trees.composites.Sequence) and type(node) is py_trees.composites.Sequence:
        return ("SequenceWithMemory" if node.memory else "ReactiveSequence"), "Control"
    if isinstance(node, py_trees.composites.Selector) and type(node) in (
        Fallback,
        py_trees.composites.Selector,
    ):
        return ("Fallback" if node.memory else "ReactiveFallback"), "Control"
    if isinstance(node, py_trees.composites.Composite):
        return type(node).__name__, "Control"
    if isinstance(node, py_trees.decorators.Decorator):
        return type(node).__name__, "Decorator"
    return type(node).__name__, "Action"


class TreeIndex:
    """The nodes of a tree with their BT.CPP uids; the tree's XML; a status buffer."""

    def __init__(self, root: Behaviour, paths: dict[int, str]) -> None:
        self.root = root
        self.nodes: list[IndexedNode] = []
        pending = [root]
        while pending:
            node = pending.pop()
            type_id, category = _type_of(node)
            self.nodes.append(IndexedNode(len(self.nodes) + 1, paths[id(node)], type_id, category, node))
            pending.extend(reversed(node.children))
        if len(self.nodes) > 0xFFFF:
            raise ValueError(f"a tree of {len(self.nodes)} nodes has no 16-bit uids")
        self.uid_of_id = {id(entry.node): entry.uid for entry in self.nodes}
        self.uid_of_path = {entry.path: entry.uid for entry in self.nodes}

    def statuses(self) -> list[tuple[int, int]]:
        """(uid, BT.CPP status) of every node now."""
        return [(entry.uid, PY_TREES_STATUS[status_name(entry.node)]) for entry in self.nodes]

    def to_xml(self) -> str:
        """The tree as BT.CPP 4 XML with ``_uid``/``_fullpath`` metadata and its node models."""
        root = ElementTree.Element("root", BTCPP_format="4", main_tree_to_execute=TREE_ID)
        tree = ElementTree.SubElement(root, "BehaviorTree", ID=TREE_ID, _fullpath="")
        elements: dict[int, ElementTree.Element] = {}
        for entry in self.nodes:
            parent = entry.node.parent
            container = elements[id(parent)] if parent is not None and id(parent) in elements else tree
            elements[id(entry.node)] = ElementTree.SubElement(
                container,
                entry.type_id,
                name=entry.node.name,
                _uid=str(entry.uid),
                _fullpath=entry.path,
            )
        models = ElementTree.SubElement(root, "TreeNodesModel")
        declared: set[str] = set()
        for entry in self.nodes:
            if entry.type_id not in declared:
                declared.add(entry.type_id)
                ElementTree.SubElement(models, entry.category, ID=entry.type_id)
        ElementTree.indent(root)
        return '<?xml version="1.0" encoding="UTF-8"?>\n' + ElementTree.tostring(root, encoding="unicode")
