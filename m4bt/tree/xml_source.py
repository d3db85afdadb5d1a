"""BehaviorTree.CPP v4 XML tree files, read into the same located form as a YAML tree file.

``<root BTCPP_format="4" main_tree_to_execute="Main">`` with ``<BehaviorTree ID>`` elements,
``<SubTree ID>`` instances with port remapping (``{=}``, ``_autoremap``), ``<include path>``
and a ``<TreeNodesModel>`` (its ``<SubTree>`` input ports become the file's ``inputs``).
Every ``<BehaviorTree>`` becomes a subtree of that ID; the root is an instance of the main
tree that shares the root namespace (``autoremap``), so that node paths and keys are the ones
the tree would have in YAML. The tree builder then checks it as it checks YAML, with the
errors at the elements' lines and columns.

The file is parsed with :mod:`defusedxml`: a DTD's entity declarations (the "billion laughs")
and external entities are refused, never expanded or fetched. Size and nesting are capped.
"""

from __future__ import annotations

import difflib
import io
import xml.sax
import xml.sax.handler
import xml.sax.xmlreader
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import defusedxml
import defusedxml.sax
import yaml

from m4bt.tree.btcpp import CONTROL_NAMES, NAV2_DROPPED_ATTRIBUTES, NAV2_LEAVES, SWITCH_NAMES, Nav2Leaf
from m4bt.tree.errors import Location, TreeError, TreeLoadError
from m4bt.tree.grammar import ACTIONS, COMPOSITES, CONDITION_KEYS, DECORATORS, ArgSpec
from m4bt.tree.registry import Registry
from m4bt.tree.yaml_source import YamlList, YamlMap, display_path

MAX_XML_BYTES = 4 * 1024 * 1024
"""Largest XML tree file that is read, in bytes."""
MAX_XML_DEPTH = 64
"""Deepest element nesting of an XML tree file."""

XML_SUFFIXES = (".xml",)


@dataclass
class XmlElement:
    """One element: tag, attributes (in order), where its start tag begins, children, text."""

    tag: str
    attrs: dict[str, str]
    loc: Location
    children: list[XmlElement] = field(default_factory=list)
    text: str = ""


class _TooDeepError(Exception):
    """The element nesting passed :data:`MAX_XML_DEPTH`."""


class _Handler(xml.sax.handler.ContentHandler):
    """Builds :class:`XmlElement` s with locations from the SAX events."""

    def __init__(self, display_name: str) -> None:
        super().__init__()
        self.display_name = display_name
        self.locator: xml.sax.xmlreader.Locator | None = None
        self.stack: list[XmlElement] = []
        self.root: XmlElement | None = None

    def setDocumentLocator(self, locator: xml.sax.xmlreader.Locator) -> None:  # noqa: N802  (SAX API)
        self.locator = locator

    def here(self) -> Location:
        if self.locator is None:
            return Location(self.display_name)
        line, column = self.locator.getLineNumber() or 1, self.locator.getColumnNumber() or 0
        return Location(self.display_name, line, column + 1)

    def startElement(self, name: str, attrs: xml.sax.xmlreader.AttributesImpl) -> None:  # noqa: N802
        if len(self.stack) >= MAX_XML_DEPTH:
            raise _TooDeepError
        element = XmlElement(name, {key: attrs[key] for key in attrs.getNames()}, self.here())
        if self.stack:
            self.stack[-1].children.append(element)
        else:
            self.root = element
        self.stack.append(element)

    def endElement(self, name: str) -> None:  # noqa: N802
        self.stack.pop()

    def characters(self, content: str) -> None:
        if self.stack:
            self.stack[-1].text += content


def parse_xml(data: bytes, display_name: str) -> XmlElement:
    """The root element of ``data``; raises :class:`TreeLoadError` at the fault's line and column."""
    handler = _Handler(display_name)
    parser = defusedxml.sax.make_parser()
    parser.setFeature(xml.sax.handler.feature_external_ges, False)
    parser.setFeature(xml.sax.handler.feature_external_pes, False)
    parser.setContentHandler(handler)
    try:
        parser.parse(io.BytesIO(data))
    except xml.sax.SAXParseException as error:
        where = Location(display_name, error.getLineNumber() or 1, (error.getColumnNumber() or 0) + 1)
        raise TreeLoadError([TreeError.at(where, f"XML is not well formed: {error.getMessage()}")]) from None
    except defusedxml.EntitiesForbidden as error:
        what = "external entity" if error.sysid or error.pubid else "entity declaration"
        raise TreeLoadError(
            [
                TreeError.at(
                    handler.here(),
                    f"XML {what} '{error.name}' refused",
                    expected="a tree file without <!ENTITY> declarations (they can expand without bound "
                    "or read other files)",
                )
            ]
        ) from None
    except (defusedxml.ExternalReferenceForbidden, defusedxml.DTDForbidden) as error:
        raise TreeLoadError(
            [
                TreeError.at(
                    handler.here(),
                    f"XML external reference refused: {error}",
                    expected="a self-contained tree file (use <include path=...> for other trees)",
                )
            ]
        ) from None
    except _TooDeepError:
        raise TreeLoadError(
            [TreeError.at(handler.here(), f"XML nesting deeper than {MAX_XML_DEPTH} elements")]
        ) from None
    if handler.root is None:
        raise TreeLoadError([TreeError.at(Location(display_name), "empty XML tree file")])
    return handler.root


def read_xml_file(path: Path) -> XmlElement:
    """Read and parse ``path`` (at most :data:`MAX_XML_BYTES`)."""
    display_name = display_path(path)
    try:
        with path.open("rb") as stream:
            data = stream.read(MAX_XML_BYTES + 1)
    except FileNotFoundError:
        raise TreeLoadError([TreeError.at(Location(display_name), "tree file not found")]) from None
    except OSError as error:
        raise TreeLoadError(
            [TreeError.at(Location(display_name), f"cannot read tree file: {error}")]
        ) from None
    if len(data) > MAX_XML_BYTES:
        raise TreeLoadError(
            [TreeError.at(Location(display_name), f"XML tree file larger than {MAX_XML_BYTES} bytes")]
        )
    return parse_xml(data, display_name)


def is_xml(path: Path) -> bool:
    return path.suffix.lower() in XML_SUFFIXES


# --------------------------------------------------------------------------- to a tree file


def _map(loc: Location, entries: dict[str, Any]) -> YamlMap:
    result = YamlMap(loc)
    for key, value in entries.items():
        result[key] = value
        result.key_locs[key] = loc
        result.value_locs[key] = value.loc if isinstance(value, YamlMap | YamlList) else loc
    return result


def _list(loc: Location, items: list[Any]) -> YamlList:
    result = YamlList(loc)
    for item in items:
        result.append(item)
        result.item_locs.append(item.loc if isinstance(item, YamlMap | YamlList) else loc)
    return result


def _typed(text: str, expected: type) -> Any:
    """An attribute's text as ``expected`` (the builder reports what does not convert)."""
    stripped = text.strip()
    if expected is str:
        return text
    if expected is list:
        if stripped.startswith("["):
            return _yaml_scalar(stripped)
        return [part.strip() for part in stripped.split(";") if part.strip()]
    if expected is dict:
        return _yaml_scalar(stripped)
    if expected is bool:
        lowered = stripped.lower()
        return {"true": True, "false": False}.get(lowered, text)
    if expected in (int, float):
        try:
            return int(stripped)
        except ValueError:
            pass
        try:
            return float(stripped)
        except ValueError:
            return text
    return _yaml_scalar(stripped)


def _yaml_scalar(text: str) -> Any:
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError:
        return text


class XmlTreeReader:
    """Turns one XML tree file into a tree-file mapping; collects errors instead of stopping."""

    def __init__(self, path: Path, registry: Registry, needs_main: bool) -> None:
        self.path = path
        self.registry = registry
        self.needs_main = needs_main
        self.errors: list[TreeError] = []

    def error(self, loc: Location, message: str, **details: Any) -> None:
        self.errors.append(TreeError.at(loc, message, **details))

    def read(self) -> YamlMap:
        root = read_xml_file(self.path)
        if root.tag != "root":
            raise TreeLoadError(
                [
                    TreeError.at(
                        root.loc, f"the top element is <{root.tag}>", expected='<root BTCPP_format="4">'
                    )
                ]
            )
        version = root.attrs.get("BTCPP_format", "4")
        if version != "4":
            self.error(root.loc, f"BTCPP_format {version!r} is not supported", expected='BTCPP_format="4"')
        trees: dict[str, XmlElement] = {}
        written_trees = sum(1 for element in root.children if element.tag == "BehaviorTree")
        subtrees: dict[str, Any] = {}
        inputs: dict[str, str] = {}
        for element in root.children:
            if element.tag == "BehaviorTree":
                tree_id = element.attrs.get("ID", "")
                if not tree_id:
                    self.error(
                        element.loc, "a <BehaviorTree> needs an ID", expected='<BehaviorTree ID="Name">'
                    )
                elif tree_id in trees:
                    self.error(
                        element.loc,
                        f"duplicate BehaviorTree ID '{tree_id}' (first at line {trees[tree_id].loc.line})",
                    )
                else:
                    trees[tree_id] = element
            elif element.tag == "include":
                subtrees.update(self.included(element))
            elif element.tag == "TreeNodesModel":
                continue  # read below, once the main tree is known
            else:
                self.error(
                    element.loc,
                    f"unknown element <{element.tag}> in <root>",
                    expected="<BehaviorTree>, <include> or <TreeNodesModel>",
                )
        for tree_id, element in trees.items():
            node = self.tree_root(element)
            if node is not None:
                subtrees[tree_id] = _map(element.loc, {"root": node})
        entries: dict[str, Any] = {"subtrees": _map(root.loc, subtrees)}
        main = self.main_tree(root, trees, written_trees)
        if main is not None:
            entries["root"] = _map(trees[main].loc, {"subtree": main, "autoremap": True})
            inputs = self.model_inputs(root, main)
        if inputs:
            entries["inputs"] = _map(root.loc, dict(inputs))
        if self.errors:
            raise TreeLoadError(self.errors)
        return _map(root.loc, entries)

    def main_tree(self, root: XmlElement, trees: dict[str, XmlElement], written: int) -> str | None:
        """The ID of the tree to run; ``written`` counts the <BehaviorTree> elements (with or
        without an ID), so that a tree without an ID gives one error, not two."""
        named = root.attrs.get("main_tree_to_execute")
        if named is not None:
            if named not in trees:
                self.error(
                    root.loc,
                    f"main_tree_to_execute '{named}' names no BehaviorTree",
                    expected="one of " + (", ".join(trees) or "(no trees)"),
                    found=named,
                    suggestions=difflib.get_close_matches(named, trees, n=3, cutoff=0.6),
                )
                return None
            return named
        if len(trees) == 1:
            return next(iter(trees))
        if self.needs_main and written == len(trees):
            self.error(
                root.loc,
                f"{len(trees)} BehaviorTree IDs and no main_tree_to_execute"
                if trees
                else "no <BehaviorTree> in the file",
                expected='main_tree_to_execute="ID" on <root>' if trees else '<BehaviorTree ID="Name">',
            )
        return None

    def model_inputs(self, root: XmlElement, main: str) -> dict[str, str]:
        """The input ports that ``<TreeNodesModel>`` declares for the main tree: the file's inputs."""
        inputs = {}
        for model in (element for element in root.children if element.tag == "TreeNodesModel"):
            for declared in model.children:
                if declared.tag != "SubTree" or declared.attrs.get("ID") != main:
                    continue
                for port in declared.children:
                    if port.tag in ("input_port", "inout_port") and port.attrs.get("name"):
                        inputs[port.attrs["name"]] = port.text.strip() or port.attrs.get("description", "")
        return inputs

    def included(self, element: XmlElement) -> dict[str, Any]:
        """``<include path="x.xml"/>``: each BehaviorTree of that file, as a subtree of this one."""
        reference = element.attrs.get("path", "")
        if not reference:
            self.error(element.loc, "an <include> needs a path", expected='<include path="other.xml"/>')
            return {}
        target = self.path.parent / reference
        if not target.is_file():
            self.error(
                element.loc,
                f"included file '{reference}' not found",
                expected=f"a tree file at {display_path(target)}",
            )
            return {}
        if not is_xml(target):
            return {Path(reference).stem: _map(element.loc, {"file": reference})}
        try:
            included = read_xml_file(target)
        except TreeLoadError as error:
            self.errors.extend(error.errors)
            return {}
        ids = [child.attrs.get("ID", "") for child in included.children if child.tag == "BehaviorTree"]
        return {
            tree_id: _map(element.loc, {"file": reference, "subtree": tree_id}) for tree_id in ids if tree_id
        }

    def tree_root(self, element: XmlElement) -> YamlMap | None:
        if len(element.children) != 1:
            self.error(
                element.loc,
                f"BehaviorTree '{element.attrs.get('ID')}' has {len(element.children)} root elements",
                expected="exactly one",
            )
            return None
        return self.node(element.children[0])

    # ------------------------------------------------------------------ nodes

    def node(self, element: XmlElement) -> YamlMap | None:
        """The node of ``element``, with its pre- and post-conditions (``_skipIf``, ...)."""
        conditions = {attr: text for attr, text in element.attrs.items() if attr in CONDITION_KEYS}
        if "_uid" in element.attrs:  # written by BT.CPP (and tree_to_xml) for Groot2: not a node setting
            attrs = {attr: text for attr, text in element.attrs.items() if attr != "_uid"}
            element = XmlElement(element.tag, attrs, element.loc, element.children, element.text)
        for attr in element.attrs:
            if attr.startswith("_") and attr != "_autoremap" and attr not in CONDITION_KEYS:
                self.error(
                    element.loc,
                    f"attribute '{attr}' of <{element.tag}> is not supported",
                    expected="one of the pre- and post-conditions " + ", ".join(CONDITION_KEYS),
                )
                return None
        if conditions:
            attrs = {attr: text for attr, text in element.attrs.items() if attr not in conditions}
            element = XmlElement(element.tag, attrs, element.loc, element.children, element.text)
        built = self.node_of_kind(element)
        if built is not None:
            for attr, text in conditions.items():
                built[attr] = text
                built.key_locs[attr] = built.value_locs[attr] = element.loc
        return built

    def node_of_kind(self, element: XmlElement) -> YamlMap | None:
        if element.tag == "SubTree":
            return self.subtree_instance(element)
        if element.tag in ("Action", "Condition"):
            return self.leaf(element, element.attrs.get("ID", ""), skip=("ID",))
        if element.tag == "Parallel":
            return self.parallel(element)
        if element.tag in SWITCH_NAMES:
            return self.switch(element, SWITCH_NAMES[element.tag])
        if element.tag in CONTROL_NAMES:
            return self.control(element)
        if element.tag in (*COMPOSITES, *DECORATORS, *ACTIONS, "guard"):
            return self.native(element)
        name = element.tag
        nav2 = NAV2_LEAVES.get(name)
        if nav2 is not None and (name not in self.registry or nav2.behaviour == name):
            return self.nav2_leaf(element, nav2)  # not when a plugin registered the name for itself
        return self.leaf(element, name)

    def nav2_leaf(self, element: XmlElement, nav2: Nav2Leaf) -> YamlMap | None:
        """A Nav2 leaf as the m4bt behaviour it maps to: its numeric attributes renamed and scaled
        to the behaviour's parameters, the attributes naming ROS servers dropped; any other
        attribute (the behaviour's own parameters, ports in braces) is read as on any leaf."""
        attrs: dict[str, str] = {}
        for attr, text in element.attrs.items():
            if attr in NAV2_DROPPED_ATTRIBUTES:
                continue
            if attr == "disable_collision_checks":
                if text.strip().lower() != "false":
                    self.error(
                        element.loc,
                        f"<{element.tag}> disable_collision_checks={text!r}: m4bt never moves the robot "
                        "without its footprint check",
                        expected='disable_collision_checks="false", or no such attribute',
                    )
                    return None
                continue
            param = nav2.params.get(attr)
            if param is None:
                attrs[attr] = text
                continue
            try:
                value = float(text)
            except ValueError:
                self.error(
                    element.loc,
                    f"<{element.tag}> {attr}={text!r} is not a number",
                    expected=f"a number (it becomes {nav2.behaviour}'s {param.param})",
                )
                return None
            value = (abs(value) if param.magnitude else value) * param.scale
            attrs[param.param] = repr(value)
        return self.leaf(XmlElement(element.tag, attrs, element.loc, element.children), nav2.behaviour)

    def children(self, element: XmlElement) -> list[YamlMap] | None:
        built = [self.node(child) for child in element.children]
        if any(child is None for child in built):
            return None
        return [child for child in built if child is not None]

    def with_children(self, element: XmlElement, kind: str, entries: dict[str, Any]) -> YamlMap | None:
        children = self.children(element)
        if children is None:
            return None
        if kind in COMPOSITES:
            entries["children"] = _list(element.loc, children)
        elif kind in ACTIONS:
            if children:
                self.error(element.loc, f"<{element.tag}> takes no child elements", expected="a leaf")
                return None
        elif kind == "guard":
            if len(children) != 2:
                self.error(
                    element.loc,
                    f"a <guard> has {len(children)} child elements",
                    expected="two: the condition, then the child",
                )
                return None
            entries["condition"], entries["child"] = children
        elif len(children) == 1:
            entries["child"] = children[0]
        else:
            self.error(
                element.loc,
                f"<{element.tag}> decorates exactly one child, found {len(children)}",
                expected="one child element",
            )
            return None
        return _map(element.loc, entries)

    @staticmethod
    def arg_specs(kind: str) -> dict[str, ArgSpec]:
        for table in (COMPOSITES, DECORATORS, ACTIONS):
            if kind in table:
                return dict(table[kind].args)
        return {}

    def args(
        self, element: XmlElement, kind: str, renamed: dict[str, str], milliseconds: tuple[str, ...] = ()
    ) -> dict[str, Any]:
        """The element's attributes as the kind's arguments, typed as it declares them."""
        specs = self.arg_specs(kind)
        entries: dict[str, Any] = {}
        for attr, text in element.attrs.items():
            if attr == "name":
                continue
            arg = renamed.get(attr, attr)
            spec = specs.get(arg)
            value: Any = text
            if spec is not None and spec.key:
                value = text.strip() if text.strip().startswith("{") else "{" + text.strip() + "}"
            elif spec is not None and spec.type is object:
                value = text.strip() if text.strip().startswith("{") else _yaml_scalar(text)
            elif spec is not None:
                value = _typed(text, spec.type)
            if arg in milliseconds and isinstance(value, int | float) and not isinstance(value, bool):
                value = value / 1000.0
            entries[arg] = value
        return entries

    def control(self, element: XmlElement) -> YamlMap | None:
        control = CONTROL_NAMES[element.tag]
        kind = control.kind
        entries: dict[str, Any] = {kind: element.attrs.get("name"), **control.args}
        entries.update(self.args(element, kind, dict(control.ports), control.milliseconds))
        return self.with_children(element, kind, entries)

    def native(self, element: XmlElement) -> YamlMap | None:
        kind = element.tag
        entries: dict[str, Any] = {kind: element.attrs.get("name")}
        entries.update(self.args(element, kind, {}))
        return self.with_children(element, kind, entries)

    def switch(self, element: XmlElement, count: int) -> YamlMap | None:
        """``<SwitchN variable="{key}" case_1=".." ...>``: m4bt's switch over the key's value."""
        variable = element.attrs.get("variable", "").strip()
        if not (variable.startswith("{") and variable.endswith("}")):
            self.error(
                element.loc,
                f'<{element.tag}> needs variable="{{key}}"',
                expected="the blackboard key whose value picks the child",
                found=repr(variable),
            )
            return None
        key = variable[1:-1].strip()
        expression = "@" + key[1:].replace("/", ".") if key.startswith("/") else key.replace("/", ".")
        cases = []
        for index in range(1, count + 1):
            case = element.attrs.get(f"case_{index}")
            if case is None:
                self.error(
                    element.loc, f"<{element.tag}> has no case_{index}", expected=f"case_1 .. case_{count}"
                )
                return None
            cases.append(_yaml_scalar(case) if case.strip() else case)
        unknown = set(element.attrs) - {"name", "variable", *(f"case_{i}" for i in range(1, count + 1))}
        for attr in sorted(unknown):
            self.error(element.loc, f"unknown attribute '{attr}' of <{element.tag}>")
        if unknown:
            return None
        entries: dict[str, Any] = {
            "switch": element.attrs.get("name"),
            "value": expression,
            "cases": _list(element.loc, cases),
        }
        return self.with_children(element, "switch", entries)

    def parallel(self, element: XmlElement) -> YamlMap | None:
        """BT.CPP's Parallel: success_count -1 (all) or 1, failure_count 1 (py_trees' rule)."""
        count = len(element.children)
        success = element.attrs.get("success_count", "-1").strip()
        failure = element.attrs.get("failure_count", "1").strip()
        if success in ("-1", str(count)):
            policy = "success_on_all"
        elif success == "1":
            policy = "success_on_one"
        else:
            self.error(
                element.loc,
                f"Parallel success_count={success} is not supported",
                expected=f"-1 or {count} (all children), or 1",
            )
            return None
        if failure != "1":
            self.error(
                element.loc,
                f"Parallel failure_count={failure} is not supported",
                expected="1: the parallel fails when one child fails",
            )
            return None
        unknown = set(element.attrs) - {"name", "success_count", "failure_count"}
        for attr in sorted(unknown):
            self.error(element.loc, f"unknown attribute '{attr}' of <Parallel>")
        if unknown:
            return None
        return self.with_children(
            element, "parallel", {"parallel": element.attrs.get("name"), "policy": policy}
        )

    def subtree_instance(self, element: XmlElement) -> YamlMap | None:
        tree_id = element.attrs.get("ID", "")
        if not tree_id:
            self.error(element.loc, "a <SubTree> needs an ID", expected='<SubTree ID="Name"/>')
            return None
        entries: dict[str, Any] = {"subtree": tree_id}
        ports: dict[str, Any] = {}
        ok = True
        for attr, text in element.attrs.items():
            if attr == "ID":
                continue
            if attr == "name":
                entries["name"] = text
            elif attr == "_autoremap":
                entries["autoremap"] = _typed(text, bool)
            elif text.strip().startswith("{"):
                ports[attr] = text.strip()
            else:
                ok = False
                self.error(
                    element.loc,
                    f"SubTree port '{attr}' has the literal value {text!r}",
                    expected='a blackboard reference: "{key}", or "{=}" for the key of the same name',
                )
        if ports:
            entries["ports"] = _map(element.loc, ports)
        return _map(element.loc, entries) if ok else None

    def leaf(self, element: XmlElement, name: str, skip: tuple[str, ...] = ()) -> YamlMap | None:
        if element.children:
            self.error(
                element.loc,
                f"<{element.tag}> has child elements, but it is not a control node of m4bt",
                expected="a leaf (a registered behaviour) without children, or a supported control node",
            )
            return None
        entries: dict[str, Any] = {"behaviour": name}
        spec = self.registry.get(name) if name in self.registry else None
        params: dict[str, Any] = {}
        ports: dict[str, Any] = {}
        for attr, text in element.attrs.items():
            if attr in skip:
                continue
            if attr == "name":
                entries["name"] = text
            elif spec is not None and attr in spec.params:
                params[attr] = _typed(text, spec.params[attr].type)
            elif text.strip().startswith("{"):
                ports[attr] = text.strip()
            elif spec is not None and attr in {**spec.reads, **spec.writes}:
                ports[attr] = _yaml_scalar(text)  # a literal on an input port
            else:
                params[attr] = _yaml_scalar(text)
        if params:
            entries["params"] = _map(element.loc, params)
        if ports:
            entries["ports"] = _map(element.loc, ports)
        return _map(element.loc, entries)


def load_xml_tree_file(path: Path, registry: Registry, *, needs_main: bool = True) -> YamlMap:
    """``path`` as a tree-file mapping; raises :class:`TreeLoadError` with every problem.

    ``needs_main``: the file is loaded for its main tree (not only included for its subtrees),
    so several trees need ``main_tree_to_execute``.
    """
    return XmlTreeReader(path, registry, needs_main).read()
