"""``m4bt validate``, ``m4bt show``, ``m4bt convert`` and ``m4bt schema``.

A bad file never produces a Python traceback: every problem is printed as
``file:line:col: node path: message`` and the command exits with status 1.
"""

from __future__ import annotations

import argparse
import importlib
import json
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from m4bt.tree.errors import Location, TreeError, TreeLoadError
from m4bt.tree.loader import import_plugins, load_tree, placeholder_leaf, validate_file
from m4bt.tree.names import escaped
from m4bt.tree.registry import DEFAULT_REGISTRY
from m4bt.tree.render import GRAPH_FORMATS, TEXT_FORMATS, RenderError, dot_tree, graphviz, text_tree
from m4bt.tree.schema import tree_schema
from m4bt.tree.xml_export import groot_model_xml, tree_to_xml, tree_to_yaml
from m4bt.tree.xml_source import is_xml
from m4bt.tree.yaml_source import display_path, load_yaml_file

EXIT_OK = 0
EXIT_INVALID = 2
"""A file with errors: bad input, like every command that reads a file (``m4bt.exits.EXIT_BAD_INPUT``)."""
EXIT_USAGE = 2
EXIT_INTERNAL = 3


def _is_mission(path: Path) -> bool:
    """True when ``path`` is a mission file: a mapping with a top-level ``tree:`` key."""
    if is_xml(path):
        return False  # missions are YAML; an XML file is a tree
    try:
        return "tree" in load_yaml_file(path)
    except TreeLoadError:
        return False  # the tree-file check reports the problem


def _mission_validator() -> tuple[Callable[..., list[TreeError]] | None, str]:
    """``m4bt.executive.mission.validate_mission`` if it can be imported, else why not."""
    try:
        executive = importlib.import_module("m4bt.executive.mission")
    except ImportError as error:
        return None, f"m4bt.executive.mission cannot be imported ({error})"
    validator = getattr(executive, "validate_mission", None)
    if validator is None:
        return None, "m4bt.executive.mission has no validate_mission"
    return validator, ""


def _mission_tree(path: Path, trees_root: Path | None) -> tuple[Path, dict[str, Any], Path | None]:
    """The tree file, parameter overrides and trees root of the mission file ``path``.

    Raises :class:`TreeLoadError` for a bad mission, or when missions cannot be read here.
    """
    try:
        executive = importlib.import_module("m4bt.executive.mission")
        load_mission = executive.load_mission
    except (ImportError, AttributeError) as error:
        where = Location(display_path(path))
        raise TreeLoadError([TreeError.at(where, f"cannot read mission files: {error}")]) from None
    mission = load_mission(path, trees_root=trees_root)
    return Path(mission.tree_file), dict(mission.parameters), mission.trees_root


def _validate_one(path: Path, trees_root: Path | None) -> list[TreeError]:
    if _is_mission(path):
        validator, why = _mission_validator()
        if validator is None:
            return [TreeError.at(Location(display_path(path)), f"mission validation is unavailable: {why}")]
        return list(validator(path, trees_root=trees_root))
    return validate_file(path, trees_root=trees_root)


def validate_main(argv: list[str]) -> int:
    """``m4bt validate FILES...``: check tree and mission files; exit 1 if any has an error."""
    parser = argparse.ArgumentParser(
        prog="m4bt validate",
        description="Check tree files (and mission files: those with a top-level 'tree:') and print "
        "every error as file:line:col: node path: message. Exit status 1 if any file has an error.",
    )
    parser.add_argument("files", nargs="+", type=Path, metavar="FILE")
    parser.add_argument(
        "--trees-root", type=Path, help="folder that includes may not leave (default: each file's folder)"
    )
    parser.add_argument("-q", "--quiet", action="store_true", help="print errors only")
    args = parser.parse_args(argv)
    failed = 0
    error_count = 0
    for path in args.files:
        try:
            errors = _validate_one(path, args.trees_root)
        except TreeLoadError as error:
            errors = error.errors
        except Exception as error:  # a bug, not a bad file: say so without a traceback
            print(f"{display_path(path)}: internal error: {type(error).__name__}: {error}", file=sys.stderr)
            return EXIT_INTERNAL
        for tree_error in errors:
            print(tree_error, file=sys.stderr)
        if errors:
            failed += 1
            error_count += len(errors)
        elif not args.quiet:
            print(escaped(f"{display_path(path)}: ok"))
    if failed:
        print(f"{error_count} error(s) in {failed} of {len(args.files)} file(s)", file=sys.stderr)
        return EXIT_INVALID
    return EXIT_OK


def show_main(argv: list[str]) -> int:
    """``m4bt show FILE``: draw a tree as ascii, unicode, dot, svg or png."""
    parser = argparse.ArgumentParser(
        prog="m4bt show",
        description="Draw a tree file (or a mission file's tree, with its parameters). Leaves are drawn "
        "as placeholders, so no service is needed. dot, svg and png use Graphviz.",
    )
    parser.add_argument("file", type=Path, metavar="FILE", help="a tree file or a mission file")
    parser.add_argument("--format", choices=(*TEXT_FORMATS, *GRAPH_FORMATS), default="unicode")
    parser.add_argument(
        "--output",
        "-o",
        type=Path,
        help="write here instead of standard output (png: default FILE's name with .png, in this folder)",
    )
    parser.add_argument("--subtree", help="draw this subtree of the file instead of its root")
    parser.add_argument("--trees-root", type=Path, help="folder that includes may not leave")
    args = parser.parse_args(argv)
    if args.format == "png" and args.output is None:
        args.output = Path(args.file.stem + ".png")  # a binary image does not belong on a terminal
    try:
        tree_file, parameters, trees_root = (
            _mission_tree(args.file, args.trees_root)
            if _is_mission(args.file)
            else (args.file, {}, args.trees_root)
        )
        tree = load_tree(
            tree_file,
            parameters=parameters,
            leaf_override=placeholder_leaf,
            subtree=args.subtree,
            trees_root=trees_root,
            check_reads=False,
        )
        if args.format in TEXT_FORMATS:
            content: str | bytes = text_tree(tree, style=args.format)
        else:
            source = dot_tree(tree)
            content = source if args.format == "dot" else graphviz(source, args.format)
    except TreeLoadError as error:
        for tree_error in error.errors:
            print(tree_error, file=sys.stderr)
        return EXIT_INVALID
    except RenderError as error:
        print(f"m4bt show: {error}", file=sys.stderr)
        return EXIT_INVALID
    _write(content, args.output)
    if args.output is not None:
        print(f"wrote {args.output}", file=sys.stderr)
    return EXIT_OK


def _write(content: str | bytes, output: Path | None) -> None:
    if output is None:
        if isinstance(content, bytes):
            sys.stdout.buffer.write(content)
        else:
            sys.stdout.write(content)
        return
    if isinstance(content, bytes):
        output.write_bytes(content)
    else:
        output.write_text(content, encoding="utf-8")


def schema_main(argv: list[str]) -> int:
    """``m4bt schema``: write the JSON Schema (draft 2020-12) of tree files."""
    parser = argparse.ArgumentParser(
        prog="m4bt schema",
        description="Write the JSON Schema of tree files, generated from the registered behaviours, "
        "for editors to validate and complete tree files.",
    )
    parser.add_argument("--output", "-o", type=Path, help="write here instead of standard output")
    parser.add_argument(
        "--plugin",
        action="append",
        default=[],
        metavar="MODULE",
        help="also include this plugin's behaviours (an installed plugin, or NAME.py in this folder)",
    )
    parser.add_argument(
        "--format",
        choices=("json", "groot"),
        default="json",
        help="json: the JSON Schema; groot: a BT.CPP <TreeNodesModel> of every behaviour, for Groot2",
    )
    args = parser.parse_args(argv)
    importlib.import_module("m4bt.behaviours")
    errors = import_plugins(args.plugin, Location("--plugin", 1, 1), Path.cwd())
    if errors:
        for error in errors:
            print(error, file=sys.stderr)
        return EXIT_INVALID
    if args.format == "groot":
        _write(groot_model_xml(DEFAULT_REGISTRY), args.output)
        return EXIT_OK
    schema: dict[str, Any] = tree_schema(DEFAULT_REGISTRY)
    _write(json.dumps(schema, indent=2) + "\n", args.output)
    if args.output is not None:
        print(f"wrote {args.output} (JSON Schema draft 2020-12 of tree files)", file=sys.stderr)
    return EXIT_OK


def convert_main(argv: list[str]) -> int:
    """``m4bt convert FILE --to yaml|xml``: a tree file in the other format (BT.CPP v4 XML or YAML)."""
    parser = argparse.ArgumentParser(
        prog="m4bt convert",
        description="Convert a tree file (YAML or BehaviorTree.CPP v4 XML) to YAML or XML. The result is "
        "the tree as built: subtrees inlined, blackboard keys absolute, parameters replaced by their "
        "values; loading it gives the same nodes, parameters and keys.",
    )
    parser.add_argument("file", type=Path, metavar="FILE", help="a tree file (.yaml or .xml)")
    parser.add_argument("--to", choices=("yaml", "xml"), required=True, help="the format to write")
    parser.add_argument("--output", "-o", type=Path, help="write here instead of standard output")
    parser.add_argument("--subtree", help="convert this subtree of the file instead of its root")
    parser.add_argument("--trees-root", type=Path, help="folder that includes may not leave")
    parser.add_argument(
        "--model", action="store_true", help="xml: add the <TreeNodesModel> of every behaviour"
    )
    args = parser.parse_args(argv)
    try:
        tree = load_tree(
            args.file,
            leaf_override=placeholder_leaf,
            subtree=args.subtree,
            trees_root=args.trees_root,
            check_reads=False,
        )
    except TreeLoadError as error:
        for tree_error in error.errors:
            print(tree_error, file=sys.stderr)
        return EXIT_INVALID
    text = (
        tree_to_yaml(tree)
        if args.to == "yaml"
        else tree_to_xml(tree, DEFAULT_REGISTRY if args.model else None)
    )
    _write(text, args.output)
    return EXIT_OK
