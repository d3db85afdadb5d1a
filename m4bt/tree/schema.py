"""JSON Schema (draft 2020-12) of tree files, generated from the grammar and a registry.

Editors that understand JSON Schema (VS Code's YAML extension, for instance) use it to
complete node kinds, behaviour names, parameters and ports, and to flag mistakes while
typing. The loader remains the authority: it also checks what a schema cannot (key
references, include paths, names unique among siblings).
"""

from __future__ import annotations

from typing import Any

from m4bt.tree.grammar import (
    ACTIONS,
    AUTOREMAP_DOC,
    BEHAVIOUR_DOC,
    COMMON_KEYS,
    COMPOSITES,
    CONDITION_KEYS,
    DECORATORS,
    GUARD_DOC,
    NODE_KINDS,
    SUBTREE_DOC,
    SUBTREE_KEYS,
    TREE_FILE_KEYS,
    ArgSpec,
)
from m4bt.tree.registry import BehaviourSpec, ParamSpec, Registry

SCHEMA_DIALECT = "https://json-schema.org/draft/2020-12/schema"
_JSON_TYPES = {bool: "boolean", int: "integer", float: "number", str: "string", list: "array", dict: "object"}
_IDENTIFIER_PATTERN = "^[A-Za-z_][A-Za-z0-9_]*$"
_NODE = {"$ref": "#/$defs/node"}
_SUBSTITUTION = {"$ref": "#/$defs/substitution"}


def _value_schema(
    value_type: type, description: str, default: Any, choices: tuple[Any, ...]
) -> dict[str, Any]:
    typed: dict[str, Any] = {"type": _JSON_TYPES[value_type]} if value_type in _JSON_TYPES else {}
    if choices:
        typed["enum"] = list(choices)
    schema: dict[str, Any] = {"description": description, "anyOf": [typed, _SUBSTITUTION]}
    if default is not None:
        schema["default"] = list(default) if isinstance(default, tuple) else default
    return schema


def _arg_schema(spec: ArgSpec) -> dict[str, Any]:
    schema = _value_schema(spec.type, spec.doc, None if spec.required else spec.default, spec.choices)
    typed = schema["anyOf"][0]
    if spec.minimum is not None:
        typed["minimum"] = spec.minimum
    if spec.exclusive_minimum is not None:
        typed["exclusiveMinimum"] = spec.exclusive_minimum
    return schema


def _param_schema(param: ParamSpec) -> dict[str, Any]:
    description = param.doc
    if param.unit:
        description = f"{description} [{param.unit}]".strip()
    return _value_schema(param.type, description, None if param.required else param.default, param.choices)


def _object(properties: dict[str, Any], required: list[str], description: str = "") -> dict[str, Any]:
    schema: dict[str, Any] = {
        "type": "object",
        "properties": properties,
        "required": required,
        "additionalProperties": False,
    }
    if description:
        schema["description"] = description
    return schema


def _common_properties() -> dict[str, Any]:
    return {
        key: {"type": "string", "description": doc} for key, doc in {**COMMON_KEYS, **CONDITION_KEYS}.items()
    }


def _control_name(description: str) -> dict[str, Any]:
    return {"type": ["string", "null"], "description": f"{description} The value is the node name."}


def _leaf_schema(spec: BehaviourSpec) -> dict[str, Any]:
    ports = {
        **{
            port: {
                "$ref": "#/$defs/key_reference",
                "description": f"reads (default {{{p.key}}}) {p.doc}".strip(),
            }
            for port, p in spec.reads.items()
        },
        **{
            port: {
                "$ref": "#/$defs/key_reference",
                "description": f"writes (default {{{p.key}}}) {p.doc}".strip(),
            }
            for port, p in spec.writes.items()
        },
    }
    required_params = [name for name, param in spec.params.items() if param.required]
    properties: dict[str, Any] = {
        "behaviour": {"const": spec.name, "description": spec.doc or BEHAVIOUR_DOC},
        **_common_properties(),
        "params": {
            "type": "object",
            "properties": {name: _param_schema(param) for name, param in spec.params.items()},
            "required": required_params,
            "additionalProperties": False,
        },
        "ports": {"type": "object", "properties": ports, "additionalProperties": False},
    }
    required = ["behaviour", "params"] if required_params else ["behaviour"]
    return _object(properties, required, spec.doc)


def tree_schema(registry: Registry) -> dict[str, Any]:
    """The JSON Schema of a tree file whose leaves are the behaviours of ``registry``."""
    definitions: dict[str, Any] = {
        "substitution": {
            "type": "string",
            "pattern": r"^\$\{[A-Za-z_][A-Za-z0-9_]*\}$",
            "description": "a tree parameter: ${name}",
        },
        "key_reference": {
            "type": "string",
            "pattern": r"^\{.+\}$",
            "description": 'a blackboard key in braces: "{key}" (relative) or "{/key}" (absolute)',
        },
    }
    # (condition, schema): a node that has the condition's key is checked against the schema.
    # Conditions (if/then) rather than oneOf over full schemas, so that a validator checks each
    # node against its own kind only: oneOf would check every kind, recursively.
    alternatives: list[tuple[dict[str, Any], dict[str, Any]]] = []
    for kind, composite in COMPOSITES.items():
        properties = {
            kind: _control_name(composite.doc),
            **_common_properties(),
            **{arg: _arg_schema(spec) for arg, spec in composite.args.items()},
            "children": {"type": "array", "items": _NODE, "minItems": 1},
        }
        required = [kind, *(arg for arg, spec in composite.args.items() if spec.required), "children"]
        properties.pop("name")
        definitions[kind] = _object(properties, required, composite.doc)
        alternatives.append(({"required": [kind]}, {"$ref": f"#/$defs/{kind}"}))
    for kind, decorator in DECORATORS.items():
        properties = {
            kind: _control_name(decorator.doc),
            **_common_properties(),
            **{arg: _arg_schema(spec) for arg, spec in decorator.args.items()},
            "child": _NODE,
        }
        properties.pop("name")
        required = [kind, *(arg for arg, spec in decorator.args.items() if spec.required), "child"]
        definitions[kind] = _object(properties, required, decorator.doc)
        alternatives.append(({"required": [kind]}, {"$ref": f"#/$defs/{kind}"}))
    for kind, action in ACTIONS.items():
        properties = {
            kind: _control_name(action.doc),
            **_common_properties(),
            **{arg: _arg_schema(spec) for arg, spec in action.args.items()},
        }
        properties.pop("name")
        required = [kind, *(arg for arg, spec in action.args.items() if spec.required)]
        definitions[kind] = _object(properties, required, action.doc)
        alternatives.append(({"required": [kind]}, {"$ref": f"#/$defs/{kind}"}))
    guard_properties = {"guard": _control_name(GUARD_DOC), **_common_properties()}
    guard_properties.pop("name")
    definitions["guard"] = _object(
        {**guard_properties, "condition": _NODE, "child": _NODE}, ["guard", "condition", "child"], GUARD_DOC
    )
    alternatives.append(({"required": ["guard"]}, {"$ref": "#/$defs/guard"}))
    definitions["subtree_instance"] = _object(
        {
            "subtree": {"type": "string", "description": SUBTREE_DOC},
            **_common_properties(),
            "params": {"type": "object", "description": "the subtree's parameters"},
            "autoremap": {"type": "boolean", "description": AUTOREMAP_DOC},
            "ports": {
                "type": "object",
                "additionalProperties": {"$ref": "#/$defs/key_reference"},
                "description": "key used inside the subtree -> key where the instance is",
            },
        },
        ["subtree"],
        SUBTREE_DOC,
    )
    alternatives.append(({"required": ["subtree"]}, {"$ref": "#/$defs/subtree_instance"}))
    names = [spec.name for spec in registry]
    leaf_name: dict[str, Any] = {"type": "string", "description": BEHAVIOUR_DOC}
    if names:
        leaf_name["enum"] = names
    alternatives.append(({"required": ["behaviour"]}, {"properties": {"behaviour": leaf_name}}))
    for spec in registry:
        definitions[f"behaviour.{spec.name}"] = _leaf_schema(spec)
        chosen = {"required": ["behaviour"], "properties": {"behaviour": {"const": spec.name}}}
        alternatives.append((chosen, {"$ref": f"#/$defs/behaviour.{spec.name}"}))
    definitions["node"] = {
        "type": "object",
        "description": "one node: a mapping with exactly one kind key",
        "oneOf": [{"required": [kind]} for kind in NODE_KINDS],
        "allOf": [{"if": condition, "then": then} for condition, then in alternatives],
    }
    definitions["parameters"] = {
        "type": "object",
        "propertyNames": {"pattern": _IDENTIFIER_PATTERN},
        "additionalProperties": {"not": {"type": "object"}},
        "description": "parameter name -> default value",
    }
    definitions["subtree_definition"] = {
        "oneOf": [
            _object(
                {"root": _NODE, "parameters": {"$ref": "#/$defs/parameters"}, "doc": {"type": "string"}},
                ["root"],
                SUBTREE_KEYS["root"],
            ),
            _object(
                {"file": {"type": "string"}, "subtree": {"type": "string"}, "doc": {"type": "string"}},
                ["file"],
                SUBTREE_KEYS["file"],
            ),
        ]
    }
    return {
        "$schema": SCHEMA_DIALECT,
        "$id": "https://m4bt.invalid/schemas/tree.schema.json",
        "title": "m4bt tree file",
        "description": "A YAML behaviour tree for m4bt (see docs/trees.md).",
        "type": "object",
        "properties": {
            "root": {**_NODE, "description": TREE_FILE_KEYS["root"]},
            "subtrees": {
                "type": "object",
                "additionalProperties": {"$ref": "#/$defs/subtree_definition"},
                "description": TREE_FILE_KEYS["subtrees"],
            },
            "parameters": {"$ref": "#/$defs/parameters", "description": TREE_FILE_KEYS["parameters"]},
            "plugins": {
                "type": "array",
                "items": {
                    "type": "string",
                    "pattern": r"^[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)*$",
                },
                "description": TREE_FILE_KEYS["plugins"],
            },
            "inputs": {
                "type": "object",
                "additionalProperties": {"type": ["string", "null"]},
                "description": TREE_FILE_KEYS["inputs"],
            },
            "doc": {"type": "string", "description": TREE_FILE_KEYS["doc"]},
        },
        "additionalProperties": False,
        "$defs": definitions,
    }
