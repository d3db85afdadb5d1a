"""Ports and keys of the tree builder: node arguments, leaf parameters and ports, scripts, and the
blackboard keys they read and write.

Every read and write is recorded as a :class:`KeyUse`; after the tree is built,
:meth:`PortsAndKeys.check_key_types` and :meth:`PortsAndKeys.check_keys_are_written` check them
all at once. Values are checked against their declared types and bounds, and ``${name}``
substitutes a tree parameter.
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from m4bt.tree.build_errors import ErrorRecorder, one_of, plain, shown, suggest, type_name, with_article
from m4bt.tree.build_scope import Scope
from m4bt.tree.errors import Location
from m4bt.tree.grammar import ArgSpec
from m4bt.tree.registry import BehaviourSpec
from m4bt.tree.script import BOOL, UNKNOWN, CompiledScript, ScriptError, compile_script
from m4bt.tree.xml_source import is_xml
from m4bt.tree.yaml_source import YamlMap

KEY_PATTERN = re.compile(r"/?[A-Za-z_][A-Za-z0-9_]*(/[A-Za-z_][A-Za-z0-9_]*)*")
SUBSTITUTION = re.compile(r"\$\{([^}]*)\}")
INVALID: Any = object()  # a value that failed its check (the error is already recorded)


def check_type(value: Any, expected: type) -> Any:
    """``value`` converted to ``expected`` (int -> float allowed), or ``INVALID``."""
    if expected is float:
        if isinstance(value, int | float) and not isinstance(value, bool):
            return float(value)
        return INVALID
    if expected is int:
        return value if isinstance(value, int) and not isinstance(value, bool) else INVALID
    if expected is list:
        return plain(value) if isinstance(value, list) else INVALID
    if expected is dict:
        return plain(value) if isinstance(value, dict) else INVALID
    return value if isinstance(value, expected) else INVALID


def is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def like_default(value: Any, default: Any) -> Any:
    """``value`` if it may replace a tree parameter's ``default``, else ``INVALID``.

    The default gives the type; numbers stand for each other (kept as given, since where
    the value is used its type is checked again); a ``None`` default takes anything.
    """
    if default is None:
        return plain(value)
    if is_number(default):
        return value if is_number(value) else INVALID
    return check_type(value, type(default))


@dataclass(frozen=True)
class KeyUse:
    key: str
    port: str
    node_path: str
    loc: Location
    type: type | None = None
    """The value's type as the node declares it (None: not declared)."""


def types_agree(first: type, second: type) -> bool:
    """Whether one key may hold both: one type a subclass of the other, or both numbers (int and
    float), or both sequences (list and tuple: a tree file writes a tuple as a list)."""
    for family in ((int, float), (list, tuple)):
        if first in family and second in family:
            return True
    return issubclass(first, second) or issubclass(second, first)


class PortsAndKeys(ErrorRecorder):
    """Checks the values, ports and keys of the nodes being built, and records the keys' uses."""

    def __init__(self) -> None:
        super().__init__()
        self.reads: list[KeyUse] = []
        self.writes: list[KeyUse] = []
        self.keys_incomplete = False
        """True when some leaf could not be checked, so the read-before-write check would mislead."""
        self.literals: dict[str, Any] = {}
        """Key -> value of the literals written on input ports."""
        self.read_only_keys: set[str] = set()
        """Keys that scripts may not assign: the loaded file's ``inputs``."""
        self.unremapped_inputs: dict[str, tuple[Location, str, str, str]] = {}
        """Absolute key -> (instance location, instance path, subtree, input) for each input of an
        included subtree that its instance does not remap."""

    def compile_code(
        self, code: Any, loc: Location, path: str, scope: Scope, what: str, mode: str
    ) -> CompiledScript | None:
        """Compile a script of a node where it is (keys resolved as ports); None after an error."""
        try:
            compiled = compile_script(
                code,
                resolve=scope.resolve_key,
                read_only=self.read_only_keys,
                allow_assignment=mode == "statements",
            )
        except ScriptError as error:
            where = self.script_location(loc, error.offset)
            self.error(
                where,
                f"{what}: {error.message} (at character {error.offset + 1} of the script)",
                path,
                expected="a condition script that gives true or false, without assignments"
                if mode == "condition"
                else "a script (docs/trees.md, Scripts)",
                found=repr(code),
            )
            return None
        if mode == "condition" and compiled.result_type not in (BOOL, UNKNOWN):
            self.error(
                loc,
                f"{what}: the condition gives {with_article(compiled.result_type)}, not true or false",
                path,
                expected="a comparison or a logical expression, e.g. count > 0",
                found=repr(code),
            )
            return None
        for key in compiled.reads:
            self.reads.append(KeyUse(key, what, path, loc))
        for key in compiled.writes:
            self.writes.append(KeyUse(key, what, path, loc))
        return compiled

    @staticmethod
    def script_location(loc: Location, offset: int) -> Location:
        """Where character ``offset`` of a script whose YAML value starts at ``loc`` is.

        A value on one line: past the opening quote, if quoted. A block scalar (``|`` or ``>``):
        in its indented lines. A plain or quoted value folded over several lines: in its
        continuation lines, each starting at its first non-blank character. Each line break
        counts as one character of the script, as YAML loads it. (Escapes in double quotes are
        not unfolded.) In XML only the element is known (expat gives no attribute places).
        """
        if is_xml(Path(loc.file)):
            return loc
        try:
            lines = Path(loc.file).read_text(encoding="utf-8").splitlines()
        except (OSError, UnicodeDecodeError):
            return loc
        if not 0 < loc.line <= len(lines):
            return loc
        first = lines[loc.line - 1][loc.column - 1 :]
        segments: list[tuple[int, int, str]] = []
        """(line, column of its first character, text) of each line of the value, in order."""
        if first[:1] in ("|", ">"):
            body = lines[loc.line :]
            indent = next((len(text) - len(text.lstrip()) for text in body if text.strip()), 0)
            for number, text in enumerate(body, start=loc.line + 1):
                if text.strip() and len(text) - len(text.lstrip()) < indent:
                    break
                segments.append((number, indent + 1, text[indent:]))
        else:
            quoted = int(first[:1] in ("'", '"'))
            segments.append((loc.line, loc.column + quoted, first[quoted:]))
            key_line = lines[loc.line - 1]
            key_indent = len(key_line) - len(key_line.lstrip())
            for number, text in enumerate(lines[loc.line :], start=loc.line + 1):
                stripped = text.lstrip()
                if not stripped or len(text) - len(stripped) <= key_indent:
                    break  # a continuation line is indented past its key
                segments.append((number, len(text) - len(stripped) + 1, stripped))
        remaining = offset
        for number, column, text in segments:
            if remaining <= len(text):
                return Location(loc.file, number, column + remaining)
            remaining -= len(text) + 1
        return Location(loc.file, loc.line, loc.column)

    def args(
        self, node: YamlMap, specs: Mapping[str, ArgSpec], kind: str, path: str, scope: Scope
    ) -> dict[str, Any] | None:
        """Check and substitute the arguments of a control node."""
        values: dict[str, Any] = {}
        ok = True
        for arg, spec in specs.items():
            if arg not in node:
                if spec.required:
                    ok = False
                    self.error(
                        node.loc,
                        f"{with_article(kind)} needs '{arg}'",
                        path,
                        expected=f"'{arg}:' with {type_name(spec.type)} - {spec.doc}",
                    )
                elif spec.key:  # a default key is resolved where the node is, as a written one
                    reference = self.parse_key_reference(
                        spec.default, f"'{arg}' of {with_article(kind)}", node.loc, path
                    )
                    values[arg] = scope.resolve_key(reference) if reference is not None else spec.default
                    uses = self.writes if spec.key == "writes" else self.reads
                    uses.append(KeyUse(values[arg], arg, path, node.loc))
                else:
                    values[arg] = spec.default
                continue
            loc = node.value_loc(arg)
            value = self.substitute(node[arg], scope, loc, path)
            if value is INVALID:
                ok = False
                continue
            checked = self.check_value(
                value, spec.type, spec.choices, f"'{arg}' of {with_article(kind)}", loc, path, spec.doc
            )
            if checked is INVALID:
                ok = False
                continue
            bound = self.check_bounds(checked, spec, arg, kind, loc, path)
            ok = ok and bound
            if spec.script:
                checked = self.compile_code(
                    checked, loc, path, scope, f"'{arg}' of {with_article(kind)}", spec.script
                )
                ok = ok and checked is not None
            elif spec.key:
                reference = self.parse_key_reference(checked, f"'{arg}' of {with_article(kind)}", loc, path)
                if reference is None:
                    ok = False
                else:
                    checked = scope.resolve_key(reference)
                    uses = self.writes if spec.key == "writes" else self.reads
                    uses.append(KeyUse(checked, arg, path, loc))
            values[arg] = checked
        return values if ok else None

    def check_bounds(self, value: Any, spec: ArgSpec, arg: str, kind: str, loc: Location, path: str) -> bool:
        if spec.minimum is not None and value < spec.minimum:
            self.error(
                loc,
                f"'{arg}' of {with_article(kind)} is {value}",
                path,
                expected=f"at least {spec.minimum:g}",
            )
            return False
        if spec.exclusive_minimum is not None and value <= spec.exclusive_minimum:
            self.error(
                loc,
                f"'{arg}' of {with_article(kind)} is {value}",
                path,
                expected=f"more than {spec.exclusive_minimum:g}",
            )
            return False
        return True

    def check_value(
        self,
        value: Any,
        expected: type,
        choices: tuple[Any, ...],
        what: str,
        loc: Location,
        path: str,
        doc: str = "",
    ) -> Any:
        checked = check_type(value, expected)
        listed = ", one of " + ", ".join(str(choice) for choice in choices) if choices else ""
        if checked is INVALID:
            self.error(
                loc,
                f"{what} has the wrong type: {shown(value)}",
                path,
                expected=type_name(expected) + listed + (f" ({doc})" if doc else ""),
                found=type(value).__name__,
            )
            return INVALID
        if choices and checked not in choices:
            self.error(
                loc,
                f"{what} is {shown(checked)}",
                path,
                expected="one of " + ", ".join(str(choice) for choice in choices),
                found=repr(checked),
                suggestions=suggest(checked, [str(choice) for choice in choices]),
            )
            return INVALID
        return checked

    def substitute(self, value: Any, scope: Scope, loc: Location, path: str) -> Any:
        """``value`` with ``${name}`` replaced by tree parameters; a whole ``${name}`` keeps its type."""
        if isinstance(value, list):
            items = [self.substitute(item, scope, loc, path) for item in value]
            return INVALID if any(item is INVALID for item in items) else items
        if isinstance(value, dict):
            entries = {key: self.substitute(item, scope, loc, path) for key, item in value.items()}
            return INVALID if any(item is INVALID for item in entries.values()) else entries
        if not isinstance(value, str) or "${" not in value:
            return value
        names = SUBSTITUTION.findall(value)
        unknown = [name for name in names if name not in scope.parameters]
        if unknown:
            for name in unknown:
                self.error(
                    loc,
                    f"unknown parameter '${{{name}}}'",
                    path,
                    expected="a parameter declared under 'parameters:' of this tree or subtree"
                    + (f" ({', '.join(scope.parameters)})" if scope.parameters else ""),
                    found=name,
                    suggestions=suggest(name, scope.parameters),
                )
            return INVALID
        whole = SUBSTITUTION.fullmatch(value)
        if whole:
            return scope.parameters[whole.group(1)]
        return SUBSTITUTION.sub(lambda match: str(scope.parameters[match.group(1)]), value)

    def parse_key_reference(self, value: Any, what: str, loc: Location, path: str) -> str | None:
        """``"{key}"`` -> ``key``; None (error recorded) for anything else."""
        if isinstance(value, dict) and len(value) == 1 and next(iter(value.values())) is None:
            inner = next(iter(value))
            self.error(
                loc,
                f"{what} {{{inner}}} was read by YAML as a mapping",
                path,
                expected=f'a quoted reference: "{{{inner}}}"',
            )
            return None
        if isinstance(value, str) and value.startswith("{") and value.endswith("}"):
            key = value[1:-1].strip()
            if KEY_PATTERN.fullmatch(key):
                return key
        self.error(
            loc,
            f"{what} must be a blackboard reference, found {value!r}",
            path,
            expected='"{key}" (relative to the subtree) or "{/key}" (absolute); key parts are identifiers',
            found=repr(value),
        )
        return None

    @staticmethod
    def port_loc(node: YamlMap, port: str) -> Location:
        ports = node.get("ports")
        if isinstance(ports, YamlMap) and port in ports:
            return ports.value_loc(port)
        return node.loc

    def leaf_params(
        self, node: YamlMap, spec: BehaviourSpec, path: str, scope: Scope
    ) -> dict[str, Any] | None:
        written = node.get("params")
        if written is None:
            written = YamlMap(node.loc)
        if not isinstance(written, YamlMap):
            self.error(
                node.value_loc("params"), "'params' must be a mapping", path, expected="name: value lines"
            )
            return None
        ok = True
        values: dict[str, Any] = {}
        for name, value in written.items():
            if name not in spec.params:
                ok = False
                self.error(
                    written.key_loc(name),
                    f"unknown parameter '{name}' of behaviour '{spec.name}'",
                    path,
                    expected=one_of(spec.params, "no parameters: it takes none"),
                    found=str(name),
                    suggestions=suggest(name, spec.params),
                )
                continue
            param = spec.params[name]
            loc = written.value_loc(name)
            value = self.substitute(value, scope, loc, path)
            if value is INVALID:
                ok = False
                continue
            unit = f" in {param.unit}" if param.unit else ""
            checked = self.check_value(
                value, param.type, param.choices, f"parameter '{name}'", loc, path, (param.doc + unit).strip()
            )
            if checked is INVALID:
                ok = False
                continue
            values[name] = checked
        for name, param in spec.params.items():
            if name in values or name in written:
                continue
            if param.required:
                ok = False
                unit_text = f" in {param.unit}" if param.unit else ""
                self.error(
                    node.loc,
                    f"behaviour '{spec.name}' needs parameter '{name}'",
                    path,
                    expected=f"params: {{{name}: {type_name(param.type)}{unit_text}}}",
                )
            else:
                values[name] = param.default
        return values if ok else None

    def leaf_ports(
        self, node: YamlMap, spec: BehaviourSpec, path: str, scope: Scope
    ) -> dict[str, str] | None:
        written = node.get("ports")
        if written is None:
            written = YamlMap(node.loc)
        if not isinstance(written, YamlMap):
            self.error(
                node.value_loc("ports"), "'ports' must be a mapping", path, expected='port: "{key}" lines'
            )
            return None
        declared = {**spec.reads, **spec.writes}
        ok = True
        references: dict[str, str] = {}
        for port, value in written.items():
            if port not in declared:
                ok = False
                self.error(
                    written.key_loc(port),
                    f"unknown port '{port}' of behaviour '{spec.name}'",
                    path,
                    expected=one_of(declared, "no ports: it has none"),
                    found=str(port),
                    suggestions=suggest(port, declared),
                )
                continue
            loc = written.value_loc(port)
            value = self.substitute(value, scope, loc, path)
            if value is not INVALID and not self.is_reference_like(value):
                literal_key = self.literal_port(value, spec, port, loc, path)
                if literal_key is None:
                    ok = False
                else:
                    references[port] = literal_key
                continue
            reference = (
                None if value is INVALID else self.parse_key_reference(value, f"port '{port}'", loc, path)
            )
            if reference is None:
                ok = False
                continue
            references[port] = reference
        for port, port_spec in declared.items():
            if port_spec.required and port not in references:
                ok = False
                self.error(
                    node.loc,
                    f"behaviour '{spec.name}' needs port '{port}' mapped",
                    path,
                    expected=f'ports: {{{port}: "{{key}}"}}'
                    + (f" - {port_spec.doc}" if port_spec.doc else ""),
                )
        if not ok:
            return None
        return {port: scope.resolve_key(references.get(port, declared[port].key)) for port in declared}

    @staticmethod
    def is_reference_like(value: Any) -> bool:
        """A blackboard reference, or what was meant as one (``{goal}`` unquoted: a YAML mapping)."""
        if isinstance(value, str):
            return value.startswith("{")
        return isinstance(value, dict) and len(value) == 1 and next(iter(value.values())) is None

    def literal_port(
        self, value: Any, spec: BehaviourSpec, port: str, loc: Location, path: str
    ) -> str | None:
        """The key that holds a literal written on an input port (the runner writes it before the
        first tick); None after an error (a port that the behaviour writes needs a key)."""
        if port in spec.writes:
            self.error(
                loc,
                f"port '{port}' must be a blackboard reference, found {shown(value)}",
                path,
                expected='"{key}": the behaviour writes this port, so it takes a key, not a literal',
                found=shown(value),
            )
            return None
        key = f"/_literals{path}/{port}"
        self.literals[key] = plain(value)
        self.writes.append(KeyUse(key, port, path, loc, type(plain(value))))
        return key

    def check_key_types(self) -> None:
        """A key whose writers and readers declare types that do not agree is an error."""
        first_typed: dict[str, tuple[type, KeyUse]] = {}
        for use in [*self.writes, *self.reads]:
            if use.type is None:
                continue
            first_type, first = first_typed.setdefault(use.key, (use.type, use))
            if not types_agree(first_type, use.type):
                self.error(
                    use.loc,
                    f"blackboard key '{use.key}' is {with_article(use.type.__name__)} "
                    f"for port '{use.port}' here, "
                    f"but {with_article(first_type.__name__)} for {first.node_path} (port '{first.port}')",
                    use.node_path,
                    expected=f"one type per key: {first_type.__name__}",
                    found=use.type.__name__,
                )

    def check_keys_are_written(self, supplied_keys: Iterable[str]) -> None:
        if self.keys_incomplete:
            return
        supplied = {key if key.startswith("/") else f"/{key}" for key in supplied_keys}
        available = {use.key for use in self.writes} | supplied
        for use in self.reads:
            if use.key in available:
                continue
            if use.key in self.unremapped_inputs:
                loc, instance_path, subtree, name = self.unremapped_inputs[use.key]
                self.error(
                    loc,
                    f"subtree '{subtree}' reads its input '{name}' (at {use.loc}, port '{use.port}'), "
                    f"which this instance does not remap, and no node writes '{use.key}'",
                    instance_path,
                    expected=f'a remapping of the input: ports: {{{name}: "{{key}}"}} with a key that a '
                    "node writes or the mission supplies",
                    found=use.key,
                )
                continue
            self.error(
                use.loc,
                f"blackboard key '{use.key}' (port '{use.port}') is read, but no node writes it "
                "and it is not an input",
                use.node_path,
                expected="a key that a node writes, or one listed under the file's 'inputs:'",
                found=use.key,
                suggestions=suggest(use.key, available),
            )
