"""Draw a loaded tree: as text (ascii or unicode) or as a Graphviz DOT graph (then svg or png).

The drawings use what the loader recorded for each node (its kind, arguments, behaviour
name and subtree), so they show more than py_trees' own displays.
"""

from __future__ import annotations

import shutil
import subprocess

from m4bt.tree.loader import LoadedTree, NodeInfo
from m4bt.tree.names import escaped

TEXT_FORMATS = ("ascii", "unicode")
GRAPH_FORMATS = ("dot", "svg", "png")

_DOT_SHAPES = {
    "sequence": ("box", "#dbe9f6"),
    "selector": ("octagon", "#fbe3c7"),
    "parallel": ("parallelogram", "#e4dcf1"),
    "guard": ("hexagon", "#f6d9d9"),
    "behaviour": ("box", "#ffffff"),
}
_DECORATOR_SHAPE = ("ellipse", "#eeeeee")


def describe(info: NodeInfo) -> str:
    """A short description of a node's kind and settings, e.g. ``rate_limiter 5 Hz``.

    Empty for a leaf named after its behaviour (the name says it all).
    """
    args = info.params
    if info.kind == "behaviour":
        text = "" if info.type_name == info.name else info.type_name
    elif info.kind in ("sequence", "selector"):
        text = f"{info.kind}, {'memory' if args.get('memory') else 'reactive'}"
    elif info.kind == "parallel":
        text = f"parallel {args.get('policy')}"
        if args.get("selected"):
            text += ": " + ", ".join(args["selected"])
        if args.get("synchronise"):
            text += ", synchronised"
    elif info.kind == "retry":
        text = f"retry {args['attempts']}x"
    elif info.kind == "repeat":
        text = f"repeat {args['times']}x"
    elif info.kind == "timeout":
        text = f"timeout {args['seconds']:g} s"
    elif info.kind == "rate_limiter":
        text = f"rate_limiter {args['hz']:g} Hz"
    elif info.kind == "oneshot":
        text = f"oneshot {args['policy']}"
    elif info.kind in ("wait", "delay"):
        text = f"{info.kind} {args['seconds']:g} s"
    elif info.kind in ("script", "script_condition"):
        text = f"{info.kind}: {args['code']}"
    elif info.kind == "precondition":
        text = f"precondition: {args['if']} (else {args['else']})"
    elif info.kind == "switch":
        text = f"switch {args['value']}: " + ", ".join(map(str, args["cases"]))
    elif info.kind == "recovery":
        text = f"recovery {args['retries']}x"
    elif info.kind == "distance_controller":
        text = f"distance_controller {args['distance_m']:g} m"
    else:
        text = info.kind
    if info.subtree is not None:
        text = f"subtree {info.subtree}: {text}"
    if info.conditions:
        text += " " + " ".join(f"{key}({script})" for key, script in info.conditions.items())
    return text


def text_tree(tree: LoadedTree, *, style: str = "unicode") -> str:
    """The tree as indented text, one node a line: ``name  [kind and settings]``."""
    branch, last, pipe = ("├── ", "└── ", "│   ") if style == "unicode" else ("+-- ", "`-- ", "|   ")
    lines = []

    def walk(path: str, prefix: str, connector: str, child_prefix: str) -> None:
        info = tree.nodes[path]
        description = describe(info)
        line = f"{prefix}{connector}{info.name}" + (f"  [{description}]" if description else "")
        lines.append(escaped(line))  # a name with a newline cannot forge a line
        children = [tree.path_of(child) for child in info.behaviour.children]
        for index, child in enumerate(children):
            final = index == len(children) - 1
            walk(child, prefix + child_prefix, last if final else branch, "    " if final else pipe)

    walk(tree.path_of(tree.root), "", "", "")
    return "\n".join(lines) + "\n"


def _quote(text: str) -> str:
    return '"' + text.replace("\\", "\\\\").replace('"', '\\"') + '"'


def dot_tree(tree: LoadedTree) -> str:
    """The tree as a Graphviz DOT digraph, top to bottom."""
    lines = [
        f"digraph {_quote(tree.root.name)} {{",
        "  graph [rankdir=TB, ordering=out, fontname=Helvetica];",
        "  node [style=filled, fontname=Helvetica, fontsize=11];",
    ]
    ids = {path: f"n{index}" for index, path in enumerate(tree.nodes)}
    for path, info in tree.nodes.items():
        shape, colour = _DOT_SHAPES.get(info.kind, _DECORATOR_SHAPE)
        style = "filled,rounded" if info.kind == "behaviour" else "filled"
        description = describe(info)
        name = escaped(info.name).replace("\\", "\\\\")
        label = (f"{name}\\n{description}" if description else name).replace('"', '\\"')
        lines.append(
            f'  {ids[path]} [label="{label}", shape={shape}, fillcolor="{colour}", style="{style}"];'
        )
    for path, info in tree.nodes.items():
        for child in info.behaviour.children:
            lines.append(f"  {ids[path]} -> {ids[tree.path_of(child)]};")
    lines.append("}")
    return "\n".join(lines) + "\n"


class RenderError(RuntimeError):
    """Graphviz is missing or failed."""


def graphviz(dot_source: str, output_format: str) -> bytes:
    """Run Graphviz ``dot`` to turn ``dot_source`` into ``svg`` or ``png`` bytes."""
    executable = shutil.which("dot")
    if executable is None:
        raise RenderError("Graphviz 'dot' is not installed (apt-get install graphviz)")
    result = subprocess.run(
        [executable, f"-T{output_format}"], input=dot_source.encode(), capture_output=True, check=False
    )
    if result.returncode != 0:
        raise RenderError(f"dot failed: {result.stderr.decode(errors='replace').strip()}")
    return result.stdout
