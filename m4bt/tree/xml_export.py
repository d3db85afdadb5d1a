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

import enum
import json
import re
import xml.etree.ElementTree as ElementTree
from collections.abc import Mapping
from typing import Any

import yaml
from py_trees.behaviour import Behaviour

from m4bt.tree.btcpp import CONTROL_NAMES, SWITCH_NAMES, ControlName
from m4bt.tree.grammar import ACTIONS, COMPOSITES, DECORATORS, ArgSpec
from m4bt.tree.model import LoadedTree, NodeInfo
from m4bt.tree.registry import Registry


def attribute_text(value: Any) -> str:
    """``value`` as an XML attribute that the importer reads back to the same value."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int | float):
        return repr(value)
    if isinstance(value, list | tuple | dict):
        return json.dumps(value)
    return str(value)


_NO_LITERAL = object()


class _Walk:
    """The built tree from its root, each node with its :class:`NodeInfo`."""

    def __init__(self, tree: LoadedTree, uids: Mapping[str, int] | None = None) -> None:
        self.tree = tree
        self.uids = uids
        self.info = {id(info.behaviour): info for info in tree.nodes.values()}

    def of(self, behaviour: Behaviour) -> NodeInfo:
        return self.info[id(behaviour)]


def _btcpp_name(info: NodeInfo) -> tuple[str, ControlName] | None:
    """The BT.CPP element that writes ``info`` exactly: its fixed arguments match and every
    other argument has an attribute."""
    for tag, control in CONTROL_NAMES.items():
        if not control.exported or control.kind != info.kind:
            continue
        fixed = all(info.params.get(arg) == value for arg, value in control.args.items())
        covered = set(info.params) <= set(control.args) | set(control.ports.values())
        if fixed and covered:
            return tag, control
    return None


def _switch_element(info: NodeInfo) -> ElementTree.Element | None:
    """``SwitchN variable="{key}"`` when the switch's value is a single key and N is 2..6."""
    value, cases = str(info.params["value"]), info.params["cases"]
    if not re.fullmatch(r"@[A-Za-z_][A-Za-z0-9_.]*", value) or f"Switch{len(cases)}" not in SWITCH_NAMES:
        return None
    element = ElementTree.Element(
        f"Switch{len(cases)}", {"name": info.name, "variable": "{/" + value[1:].replace(".", "/") + "}"}
    )
    for index, case in enumerate(cases, start=1):
        element.set(f"case_{index}", attribute_text(case.value if isinstance(case, enum.Enum) else case))
    return element


def _control_element(info: NodeInfo) -> ElementTree.Element:
    if info.kind == "switch":
        switch = _switch_element(info)
        if switch is not None:
            return switch
    named = _btcpp_name(info)
    key_args = {arg for arg, spec in _arg_specs(info.kind).items() if spec.key}
    if named is None:
        milliseconds: tuple[str, ...] = ()
        tag, attributes = info.kind, {arg: arg for arg in info.params}
    else:
        tag, control = named
        attributes = {arg: attr for attr, arg in control.ports.items()}
        milliseconds = control.milliseconds
    element = ElementTree.Element(tag, {"name": info.name})
    for arg, value in info.params.items():
        if arg not in attributes:
            continue  # fixed by the element's name
        if arg in key_args:
            text = "{" + str(value) + "}"
        elif arg in milliseconds:
            text = attribute_text(value * 1000.0)
        elif arg == "selected":
            text = ";".join(value)
        else:
            text = attribute_text(value)
        element.set(attributes[arg], text)
    return element


def _arg_specs(kind: str) -> dict[str, ArgSpec]:
    for table in (COMPOSITES, DECORATORS, ACTIONS):
        if kind in table:
            return dict(table[kind].args)
    return {}


def _element(walk: _Walk, behaviour: Behaviour) -> ElementTree.Element:
    info = walk.of(behaviour)
    if info.kind == "behaviour":
        element = ElementTree.Element(info.type_name, {"name": info.name})
        for param, value in info.params.items():
            if value is not None:
                element.set(param, attribute_text(value))
        for port, key in info.ports.items():
            literal = walk.tree.literals.get(key, _NO_LITERAL)
            element.set(port, "{" + key + "}" if literal is _NO_LITERAL else attribute_text(literal))
    else:
        element = _control_element(info)
        for child in behaviour.children:
            element.append(_element(walk, child))
    for key, script in info.conditions.items():
        element.set(key, script)
    if walk.uids is not None and info.path in walk.uids:
        element.set("_uid", str(walk.uids[info.path]))
    return element


def tree_to_xml(
    tree: LoadedTree, registry: Registry | None = None, uids: Mapping[str, int] | None = None
) -> str:
    """``tree`` as a BT.CPP v4 XML document; with ``registry``, its ``<TreeNodesModel>`` too.

    ``uids`` (node path -> number) adds a ``_uid`` attribute to each node, as BT.CPP does for
    Groot2's monitor, which names nodes by it; the importer ignores ``_uid``.
    """
    walk = _Walk(tree, uids)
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
            node["ports"] = {
                port: walk.tree.literals[key] if key in walk.tree.literals else "{" + key + "}"
                for port, key in info.ports.items()
            }
        node.update(info.conditions)
        return node
    node = {info.kind: info.name}
    key_args = {arg for arg, spec in _arg_specs(info.kind).items() if spec.key}
    for arg, value in info.params.items():
        node[arg] = "{" + value + "}" if arg in key_args else value
    node.update(info.conditions)
    children = [_yaml_node(walk, child) for child in behaviour.children]
    if info.kind in COMPOSITES:
        node["children"] = children
    elif info.kind == "guard":
        node["condition"], node["child"] = children
    elif children:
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


def _port_type(declared: type | None) -> str:
    """The Groot2 type name of a port's declared type (``any`` when it declares none)."""
    if declared is None:
        return "any"
    return _GROOT_TYPES.get(declared, declared.__name__)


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
            element.append(_port(direction, name, _port_type(port.type), "{" + port.key + "}", port.doc))
        for name, port in spec.writes.items():
            if name not in spec.reads:
                element.append(
                    _port("output_port", name, _port_type(port.type), "{" + port.key + "}", port.doc)
                )
        elements.append(element)
    native = [
        *(("Control", kind, composite.args) for kind, composite in COMPOSITES.items()),
        *(("Decorator", kind, decorator.args) for kind, decorator in DECORATORS.items()),
        *(("Action", kind, action.args) for kind, action in ACTIONS.items()),
    ]
    for category, kind, args in native:
        element = ElementTree.Element(category, {"ID": kind})
        element.extend(_arg_ports(dict(args)))
        elements.append(element)
    elements.append(ElementTree.Element("Control", {"ID": "guard"}))
    for tag in NAV2_CONTROLS:  # not built into Groot2, unlike BT.CPP's own names
        control = CONTROL_NAMES[tag]
        category = "Decorator" if control.kind in DECORATORS else "Control"
        specs = _arg_specs(control.kind)
        element = ElementTree.Element(category, {"ID": tag})
        element.extend(_arg_ports({attr: specs[arg] for attr, arg in control.ports.items() if arg in specs}))
        elements.append(element)
    return elements


NAV2_CONTROLS = ("PipelineSequence", "RecoveryNode", "RoundRobin", "RateController", "DistanceController")
"""Nav2's control nodes, which Groot2 knows only from a palette."""


def groot_model_xml(registry: Registry) -> str:
    """A ``<root>`` with the ``<TreeNodesModel>`` of ``registry``, for Groot2's palette."""
    document = ElementTree.Element("root", {"BTCPP_format": "4"})
    model = ElementTree.SubElement(document, "TreeNodesModel")
    model.extend(tree_nodes_model(registry))
    ElementTree.indent(document)
    return (
        '<?xml version="1.0" encoding="UTF-8"?>\n' + ElementTree.tostring(document, encoding="unicode") + "\n"
    )
