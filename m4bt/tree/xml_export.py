"""Write a loaded tree as BehaviorTree.CPP v4 XML or as YAML, and the registry as a Groot2 palette.

:func:`tree_to_xml` and :func:`tree_to_yaml` write the tree as it was built: one tree,
subtrees inlined (each instance's root keeps the instance's name), every blackboard key
absolute (``{/goal}``), parameters replaced by their values. Loading the result gives a tree
with the same node paths, kinds, behaviours, parameters and keys. Kinds with a BT.CPP
equivalent get its element (``Sequence``, ``ReactiveFallback``, ``RetryUntilSuccessful``,
``Timeout``...); the others keep m4bt's name (``rate_limiter``, ``guard``, ``parallel``).
:func:`tree_nodes_model` is the ``<TreeNodesModel>`` of every registered behaviour and of
m4bt's own control nodes, which Groot2 shows in its palette. The Groot2 monitor of a running
tree can send :func:`tree_to_xml` of its ``LoadedTree``.
"""

from __future__ import annotations

import json
import xml.etree.ElementTree as ElementTree
from typing import Any

import yaml
from py_trees.behaviour import Behaviour

from m4bt.tree.grammar import COMPOSITES, DECORATORS, ArgSpec
from m4bt.tree.model import LoadedTree, NodeInfo
from m4bt.tree.registry import Registry

_BTCPP_ELEMENTS: dict[tuple[str, bool | None], str] = {
    ("sequence", True): "Sequence",
    ("sequence", False): "ReactiveSequence",
    ("selector", True): "Fallback",
    ("selector", False): "ReactiveFallback",
    ("inverter", None): "Inverter",
    ("retry", None): "RetryUntilSuccessful",
    ("repeat", None): "Repeat",
    ("timeout", None): "Timeout",
}
"""m4bt kind (and memory) -> the BT.CPP element that behaves the same."""
_BTCPP_ATTRIBUTES = {"retry": {"attempts": "num_attempts"}, "repeat": {"times": "num_cycles"}}


def attribute_text(value: Any) -> str:
    """``value`` as an XML attribute that the importer reads back to the same value."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int | float):
        return repr(value)
    if isinstance(value, list | tuple | dict):
        return json.dumps(value)
    return str(value)


class _Walk:
    """The built tree from its root, each node with its :class:`NodeInfo`."""

    def __init__(self, tree: LoadedTree) -> None:
        self.tree = tree
        self.info = {id(info.behaviour): info for info in tree.nodes.values()}

    def of(self, behaviour: Behaviour) -> NodeInfo:
        return self.info[id(behaviour)]


def _element(walk: _Walk, behaviour: Behaviour) -> ElementTree.Element:
    info = walk.of(behaviour)
    if info.kind == "behaviour":
        element = ElementTree.Element(info.type_name, {"name": info.name})
        for param, value in info.params.items():
            if value is not None:
                element.set(param, attribute_text(value))
        for port, key in info.ports.items():
            element.set(port, "{" + key + "}")
        return element
    args = dict(info.params)
    memory = args.get("memory") if info.kind in ("sequence", "selector") else None
    tag = _BTCPP_ELEMENTS.get((info.kind, memory))
    if tag is None:
        tag = info.kind
    else:
        args.pop("memory", None)
    element = ElementTree.Element(tag, {"name": info.name})
    renamed = _BTCPP_ATTRIBUTES.get(info.kind, {})
    for arg, value in args.items():
        if info.kind == "timeout" and arg == "seconds":
            element.set("msec", attribute_text(value * 1000.0))
        elif arg == "selected":
            element.set(arg, ";".join(value))
        else:
            element.set(renamed.get(arg, arg), attribute_text(value))
    for child in behaviour.children:
        element.append(_element(walk, child))
    return element


def tree_to_xml(tree: LoadedTree, registry: Registry | None = None) -> str:
    """``tree`` as a BT.CPP v4 XML document; with ``registry``, its ``<TreeNodesModel>`` too."""
    walk = _Walk(tree)
    main = tree.root.name
    document = ElementTree.Element("root", {"BTCPP_format": "4", "main_tree_to_execute": main})
    behaviour_tree = ElementTree.SubElement(document, "BehaviorTree", {"ID": main})
    behaviour_tree.append(_element(walk, tree.root))
    model = ElementTree.SubElement(document, "TreeNodesModel")
    main_model = ElementTree.SubElement(model, "SubTree", {"ID": main})
    for key, description in tree.inputs.items():
        port = ElementTree.SubElement(main_model, "input_port", {"name": key.lstrip("/")})
        port.text = description
    if registry is not None:
        model.extend(tree_nodes_model(registry))
    ElementTree.indent(document)
    return (
        '<?xml version="1.0" encoding="UTF-8"?>\n' + ElementTree.tostring(document, encoding="unicode") + "\n"
    )


def _yaml_node(walk: _Walk, behaviour: Behaviour) -> dict[str, Any]:
    info = walk.of(behaviour)
    if info.kind == "behaviour":
        node: dict[str, Any] = {"behaviour": info.type_name, "name": info.name}
        if info.params:
            node["params"] = dict(info.params)
        if info.ports:
            node["ports"] = {port: "{" + key + "}" for port, key in info.ports.items()}
        return node
    node = {info.kind: info.name, **info.params}
    children = [_yaml_node(walk, child) for child in behaviour.children]
    if info.kind in COMPOSITES:
        node["children"] = children
    elif info.kind == "guard":
        node["condition"], node["child"] = children
    else:
        node["child"] = children[0]
    return node


def tree_to_yaml(tree: LoadedTree) -> str:
    """``tree`` as a YAML tree file (subtrees inlined, keys absolute)."""
    walk = _Walk(tree)
    data: dict[str, Any] = {}
    if tree.plugins:
        data["plugins"] = list(tree.plugins)
    if tree.inputs:
        data["inputs"] = {key.lstrip("/"): description for key, description in tree.inputs.items()}
    data["root"] = _yaml_node(walk, tree.root)
    return yaml.safe_dump(data, sort_keys=False, allow_unicode=True, width=110)


# --------------------------------------------------------------------------- Groot2 palette

_GROOT_TYPES = {
    bool: "bool",
    int: "int",
    float: "double",
    str: "std::string",
    list: "std::vector",
    dict: "json",
}


def _port(direction: str, name: str, type_name: str, default: Any, description: str) -> ElementTree.Element:
    attributes = {"name": name, "type": type_name}
    if default is not None:
        attributes["default"] = attribute_text(default)
    port = ElementTree.Element(direction, attributes)
    port.text = description
    return port


def _arg_ports(args: dict[str, ArgSpec]) -> list[ElementTree.Element]:
    return [
        _port(
            "input_port",
            arg,
            _GROOT_TYPES.get(spec.type, spec.type.__name__),
            None if spec.required else spec.default,
            spec.doc,
        )
        for arg, spec in args.items()
    ]


def tree_nodes_model(registry: Registry) -> list[ElementTree.Element]:
    """``<Action>``/``<Condition>`` of every registered behaviour (ports and parameters, with
    types and descriptions), and ``<Control>``/``<Decorator>`` of m4bt's own control nodes."""
    elements = []
    for spec in registry:
        element = ElementTree.Element("Condition" if spec.is_condition else "Action", {"ID": spec.name})
        for name, param in spec.params.items():
            unit = f" ({param.unit})" if param.unit else ""
            choices = f"; one of {', '.join(map(str, param.choices))}" if param.choices else ""
            default = None if param.required else param.default
            type_name = _GROOT_TYPES.get(param.type, param.type.__name__)
            element.append(_port("input_port", name, type_name, default, f"{param.doc}{unit}{choices}"))
        for name, port in spec.reads.items():
            direction = "inout_port" if name in spec.writes else "input_port"
            element.append(_port(direction, name, "any", "{" + port.key + "}", port.doc))
        for name, port in spec.writes.items():
            if name not in spec.reads:
                element.append(_port("output_port", name, "any", "{" + port.key + "}", port.doc))
        elements.append(element)
    btcpp_kinds = {kind for kind, _ in _BTCPP_ELEMENTS}
    for kind, composite in COMPOSITES.items():
        if kind in btcpp_kinds:
            continue
        element = ElementTree.Element("Control", {"ID": kind})
        element.extend(_arg_ports(dict(composite.args)))
        elements.append(element)
    for kind, decorator in DECORATORS.items():
        if kind in btcpp_kinds:
            continue
        element = ElementTree.Element("Decorator", {"ID": kind})
        element.extend(_arg_ports(dict(decorator.args)))
        elements.append(element)
    elements.append(ElementTree.Element("Control", {"ID": "guard"}))
    return elements


def groot_model_xml(registry: Registry) -> str:
    """A ``<root>`` with the ``<TreeNodesModel>`` of ``registry``, for Groot2's palette."""
    document = ElementTree.Element("root", {"BTCPP_format": "4"})
    model = ElementTree.SubElement(document, "TreeNodesModel")
    model.extend(tree_nodes_model(registry))
    ElementTree.indent(document)
    return (
        '<?xml version="1.0" encoding="UTF-8"?>\n' + ElementTree.tostring(document, encoding="unicode") + "\n"
    )
