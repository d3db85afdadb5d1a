"""A small blackboard expression and assignment language, in the spirit of BehaviorTree.CPP's scripts.

Used by ``script`` and ``script_condition`` nodes and by the pre- and post-conditions that any
node may carry. A script is parsed and type-checked when the tree loads (errors give the
column inside the script) and compiled to Python closures; it is never given to ``eval``.
There is no attribute access, no call and no import: a script can only read and write
blackboard keys.

::

    battery := battery - 0.1; low := battery < 0.2 && mode == AERIAL
    (retries > 2 || !ok) && reason != NO_PATH

* Values: numbers (``3``, ``0.5``, ``1e3``), strings (``'text'`` or ``"text"``), ``true`` and
  ``false``, and the enum members of :data:`ENUMS` (``GROUND``, ``AERIAL``, ``NO_PATH``, ...).
* Keys: identifiers; relative to where the node is, as ports are (``goal``), or absolute with
  ``@`` (``@goal`` is ``/goal``). Key parts may be joined with ``.`` (``robot.mode`` is
  ``robot/mode``).
* Operators, loosest first: ``:=`` ``=`` ``+=`` ``-=`` ``*=`` ``/=`` (assignment, as a whole
  statement), ``? :``, ``||``, ``&&``, ``==`` ``!=``, ``<`` ``<=`` ``>`` ``>=``, ``+`` ``-``,
  ``*`` ``/`` ``%``, unary ``!`` and ``-``. ``;`` separates statements; a script's value is its
  last statement's.
"""

from __future__ import annotations

import enum
import operator
import re
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any

from m4bt.types import Mode, ReasonCode

MAX_SCRIPT_CHARS = 2000
"""Longest script, in characters."""
MAX_SCRIPT_DEPTH = 32
"""Deepest nesting of parentheses and operators in a script."""

ENUMS: dict[str, enum.Enum] = {
    **{member.name: member for member in Mode},
    **{member.name: member for member in ReasonCode},
}
"""Enum members that a script may name: the locomotion modes and the reason codes."""


class ScriptError(Exception):
    """A script that does not parse or check; ``offset`` is the 0-based character of the fault."""

    def __init__(self, message: str, offset: int) -> None:
        super().__init__(message)
        self.message = message
        self.offset = offset


class ScriptRuntimeError(Exception):
    """A script that failed while it ran (a key not set, a value of the wrong type)."""


Storage = dict[str, Any]
Evaluator = Callable[[Storage], Any]

# --------------------------------------------------------------------------- tokens

_TOKEN = re.compile(
    r"""
    (?P<space>\s+)
  | (?P<number>(?:\d+\.\d*|\.\d+|\d+)(?:[eE][+-]?\d+)?)
  | (?P<string>'[^']*'|"[^"]*")
  | (?P<name>@?[A-Za-z_][A-Za-z0-9_]*(?:\.[A-Za-z_][A-Za-z0-9_]*)*)
  | (?P<op>:=|\+=|-=|\*=|/=|==|!=|<=|>=|&&|\|\||[-+*/%<>!()?:;=])
    """,
    re.VERBOSE,
)


@dataclass(frozen=True)
class _Token:
    kind: str
    text: str
    offset: int


def tokenize(source: str) -> list[_Token]:
    """The tokens of ``source``, ending with an ``end`` token; :class:`ScriptError` on a bad character."""
    if len(source) > MAX_SCRIPT_CHARS:
        raise ScriptError(f"script longer than {MAX_SCRIPT_CHARS} characters", MAX_SCRIPT_CHARS)
    tokens = []
    position = 0
    while position < len(source):
        match = _TOKEN.match(source, position)
        if match is None:
            unclosed = source[position] in "'\""
            raise ScriptError(
                "unclosed string" if unclosed else f"unexpected character {source[position]!r}", position
            )
        kind = match.lastgroup or ""
        if kind != "space":
            tokens.append(_Token(kind, match.group(), position))
        position = match.end()
    tokens.append(_Token("end", "", len(source)))
    return tokens


# --------------------------------------------------------------------------- types

NUMBER, STRING, BOOL, UNKNOWN = "number", "string", "boolean", "unknown"


@dataclass
class _Expr:
    """A compiled expression: its evaluator, its static type, where it starts."""

    run: Evaluator
    type: str
    offset: int
    constant: bool = False


@dataclass
class CompiledScript:
    """A checked script: ``run(storage)`` executes it on the blackboard storage (absolute keys).

    ``reads`` and ``writes`` are the absolute keys it reads and assigns, for the loader's
    read-before-write check and the event log.
    """

    source: str
    run: Evaluator
    reads: list[str] = field(default_factory=list)
    writes: list[str] = field(default_factory=list)
    result_type: str = UNKNOWN
    absolute_source: str = ""
    """The script with every key written absolute (``@ns.key``): the same script anywhere."""

    def evaluate(self, storage: Storage) -> Any:
        """Run the script; its last statement's value. :class:`ScriptRuntimeError` on a fault."""
        return self.run(storage)

    def truth(self, storage: Storage) -> bool:
        """Run a condition; it must give a boolean."""
        value = self.run(storage)
        if not isinstance(value, bool):
            raise ScriptRuntimeError(f"condition {self.source!r} gave {value!r}, not true or false")
        return value


# --------------------------------------------------------------------------- parser


def _numeric(value: Any, what: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ScriptRuntimeError(f"{what} needs numbers, got {value!r}")
    return value


def _boolean(value: Any, what: str) -> bool:
    if not isinstance(value, bool):
        raise ScriptRuntimeError(f"{what} needs true or false, got {value!r}")
    return value


def _equal(left: Any, right: Any) -> bool:
    if isinstance(left, enum.Enum) and isinstance(right, str):
        return bool(left.value == right)
    if isinstance(right, enum.Enum) and isinstance(left, str):
        return bool(right.value == left)
    return bool(left == right)


_ARITHMETIC: dict[str, Callable[[Any, Any], Any]] = {
    "+": operator.add,
    "-": operator.sub,
    "*": operator.mul,
    "/": operator.truediv,
    "%": operator.mod,
}
_ORDER: dict[str, Callable[[Any, Any], bool]] = {
    "<": operator.lt,
    "<=": operator.le,
    ">": operator.gt,
    ">=": operator.ge,
}
_ASSIGNMENTS = {":=": None, "=": None, "+=": "+", "-=": "-", "*=": "*", "/=": "/"}


class _Parser:
    """Recursive descent over the tokens; compiles as it parses, checking types when they are known."""

    def __init__(
        self,
        source: str,
        resolve: Callable[[str], str],
        read_only: Iterable[str],
        allow_assignment: bool,
    ) -> None:
        self.source = source
        self.tokens = tokenize(source)
        self.position = 0
        self.depth = 0
        self.resolve = resolve
        self.read_only = set(read_only)
        self.allow_assignment = allow_assignment
        self.reads: list[str] = []
        self.writes: list[str] = []
        self.key_spans: list[tuple[int, int, str]] = []
        """(offset, length, absolute key) of every key name, for ``absolute_source``."""

    # --- token helpers

    @property
    def current(self) -> _Token:
        return self.tokens[self.position]

    def take(self) -> _Token:
        token = self.tokens[self.position]
        self.position += 1
        return token

    def at(self, *texts: str) -> bool:
        token = self.current
        return token.kind in ("op", "name") and token.text in texts

    def expect(self, text: str) -> _Token:
        if not self.at(text):
            raise ScriptError(f"expected '{text}', found {self.describe(self.current)}", self.current.offset)
        return self.take()

    @staticmethod
    def describe(token: _Token) -> str:
        return "the end of the script" if token.kind == "end" else f"'{token.text}'"

    # --- program

    def program(self) -> CompiledScript:
        if self.current.kind == "end":
            raise ScriptError("empty script", 0)
        statements = [self.statement()]
        while self.at(";"):
            self.take()
            if self.current.kind == "end":
                break
            statements.append(self.statement())
        if self.current.kind != "end":
            raise ScriptError(f"unexpected {self.describe(self.current)}", self.current.offset)
        runs = [statement.run for statement in statements]
        if len(runs) == 1:
            run = runs[0]
        else:

            def run(storage: Storage) -> Any:
                value = None
                for step in runs:
                    value = step(storage)
                return value

        return CompiledScript(
            self.source,
            run,
            reads=list(dict.fromkeys(self.reads)),
            writes=list(dict.fromkeys(self.writes)),
            result_type=statements[-1].type,
            absolute_source=self.absolute_source(),
        )

    def absolute_source(self) -> str:
        text = self.source
        for offset, length, key in sorted(self.key_spans, reverse=True):
            text = text[:offset] + "@" + key[1:].replace("/", ".") + text[offset + length :]
        return text

    def statement(self) -> _Expr:
        token = self.current
        following = self.tokens[self.position + 1]
        if token.kind == "name" and token.text not in ENUMS and following.text in _ASSIGNMENTS:
            return self.assignment()
        return self.expression()

    def assignment(self) -> _Expr:
        target = self.take()
        symbol = self.take()
        if not self.allow_assignment:
            raise ScriptError(
                f"a condition cannot assign ('{symbol.text}'); use '==' to compare", symbol.offset
            )
        key = self.key_of(target)
        if key in self.read_only:
            raise ScriptError(f"key '{target.text}' ({key}) is a read-only input of the tree", target.offset)
        value = self.expression()
        combine = _ASSIGNMENTS[symbol.text]
        self.writes.append(key)
        if combine is None:
            evaluate = value.run

            def assign(storage: Storage) -> Any:
                result = evaluate(storage)
                storage[key] = result
                return result

            return _Expr(assign, value.type, target.offset)
        self.check(value.type, (NUMBER,) if combine != "+" else (NUMBER, STRING), symbol, value)
        self.reads.append(key)
        step = _ARITHMETIC[combine]
        evaluate = value.run

        def update(storage: Storage) -> Any:
            if key not in storage:
                raise ScriptRuntimeError(f"key '{key}' is not set")
            result = step(storage[key], evaluate(storage))
            storage[key] = result
            return result

        return _Expr(update, value.type, target.offset)

    def key_of(self, token: _Token) -> str:
        name = token.text.replace(".", "/")
        key = f"/{name[1:]}" if name.startswith("@") else self.resolve(name)
        self.key_spans.append((token.offset, len(token.text), key))
        return key

    # --- expressions, loosest first

    def nested(self) -> None:
        self.depth += 1
        if self.depth > MAX_SCRIPT_DEPTH:
            raise ScriptError(f"script nested deeper than {MAX_SCRIPT_DEPTH}", self.current.offset)

    def expression(self) -> _Expr:
        self.nested()
        try:
            return self.ternary()
        finally:
            self.depth -= 1

    def ternary(self) -> _Expr:
        condition = self.logical_or()
        if not self.at("?"):
            return condition
        mark = self.take()
        self.check(condition.type, (BOOL,), mark, condition)
        when_true = self.expression()
        self.expect(":")
        when_false = self.expression()
        test, first, second = condition.run, when_true.run, when_false.run

        def choose(storage: Storage) -> Any:
            return first(storage) if _boolean(test(storage), "'? :'") else second(storage)

        same = when_true.type if when_true.type == when_false.type else UNKNOWN
        return _Expr(choose, same, condition.offset)

    def logical_or(self) -> _Expr:
        left = self.logical_and()
        while self.at("||"):
            mark = self.take()
            right = self.logical_and()
            left = self.logic(left, right, mark, any_true=True)
        return left

    def logical_and(self) -> _Expr:
        left = self.equality()
        while self.at("&&"):
            mark = self.take()
            right = self.equality()
            left = self.logic(left, right, mark, any_true=False)
        return left

    def logic(self, left: _Expr, right: _Expr, mark: _Token, *, any_true: bool) -> _Expr:
        self.check(left.type, (BOOL,), mark, left)
        self.check(right.type, (BOOL,), mark, right)
        first, second = left.run, right.run
        symbol = mark.text
        if any_true:

            def either(storage: Storage) -> bool:
                return _boolean(first(storage), symbol) or _boolean(second(storage), symbol)

            return _Expr(either, BOOL, left.offset)

        def both(storage: Storage) -> bool:
            return _boolean(first(storage), symbol) and _boolean(second(storage), symbol)

        return _Expr(both, BOOL, left.offset)

    def equality(self) -> _Expr:
        left = self.comparison()
        while self.at("==", "!="):
            mark = self.take()
            right = self.comparison()
            self.comparable(left, right, mark)
            first, second, negate = left.run, right.run, mark.text == "!="

            def equal(
                storage: Storage, first: Evaluator = first, second: Evaluator = second, negate: bool = negate
            ) -> bool:
                return _equal(first(storage), second(storage)) != negate

            left = _Expr(equal, BOOL, left.offset)
        return left

    def comparison(self) -> _Expr:
        left = self.additive()
        while self.at("<", "<=", ">", ">="):
            mark = self.take()
            right = self.additive()
            self.check(left.type, (NUMBER,), mark, left)
            self.check(right.type, (NUMBER,), mark, right)
            first, second, compare, symbol = left.run, right.run, _ORDER[mark.text], mark.text

            def ordered(
                storage: Storage,
                first: Evaluator = first,
                second: Evaluator = second,
                compare: Callable[[Any, Any], bool] = compare,
                symbol: str = symbol,
            ) -> bool:
                return compare(_numeric(first(storage), symbol), _numeric(second(storage), symbol))

            left = _Expr(ordered, BOOL, left.offset)
        return left

    def additive(self) -> _Expr:
        left = self.multiplicative()
        while self.at("+", "-"):
            mark = self.take()
            left = self.arithmetic(left, self.multiplicative(), mark)
        return left

    def multiplicative(self) -> _Expr:
        left = self.unary()
        while self.at("*", "/", "%"):
            mark = self.take()
            left = self.arithmetic(left, self.unary(), mark)
        return left

    def arithmetic(self, left: _Expr, right: _Expr, mark: _Token) -> _Expr:
        symbol = mark.text
        allowed = (NUMBER, STRING) if symbol == "+" else (NUMBER,)
        self.check(left.type, allowed, mark, left)
        self.check(right.type, allowed, mark, right)
        if STRING in (left.type, right.type) and NUMBER in (left.type, right.type):
            raise ScriptError(f"'{symbol}' of a string and a number", mark.offset)
        if symbol in "/%" and right.constant and right.run({}) == 0:
            raise ScriptError("division by zero", mark.offset)
        first, second, step = left.run, right.run, _ARITHMETIC[symbol]

        def apply(storage: Storage) -> Any:
            a, b = first(storage), second(storage)
            if isinstance(a, str) and isinstance(b, str) and symbol == "+":
                return a + b
            a, b = _numeric(a, symbol), _numeric(b, symbol)
            if symbol in "/%" and b == 0:
                raise ScriptRuntimeError("division by zero")
            return step(a, b)

        result_type = left.type if left.type == right.type else UNKNOWN
        if result_type == UNKNOWN and NUMBER in (left.type, right.type) and symbol != "+":
            result_type = NUMBER
        return _Expr(apply, result_type, left.offset)

    def unary(self) -> _Expr:
        if self.at("!", "-"):
            mark = self.take()
            self.nested()
            try:
                operand = self.unary()
            finally:
                self.depth -= 1
            inner = operand.run
            if mark.text == "!":
                self.check(operand.type, (BOOL,), mark, operand)
                return _Expr(lambda storage: not _boolean(inner(storage), "!"), BOOL, mark.offset)
            self.check(operand.type, (NUMBER,), mark, operand)
            return _Expr(
                lambda storage: -_numeric(inner(storage), "-"), NUMBER, mark.offset, operand.constant
            )
        return self.primary()

    def primary(self) -> _Expr:
        token = self.take()
        if token.kind == "number":
            number: float = float(token.text) if any(c in token.text for c in ".eE") else int(token.text)
            return _Expr(lambda storage: number, NUMBER, token.offset, constant=True)
        if token.kind == "string":
            text = token.text[1:-1]
            return _Expr(lambda storage: text, STRING, token.offset, constant=True)
        if token.kind == "name":
            if token.text in ("true", "false"):
                truth = token.text == "true"
                return _Expr(lambda storage: truth, BOOL, token.offset, constant=True)
            if token.text in ENUMS:
                member = ENUMS[token.text]
                return _Expr(lambda storage: member, type(member).__name__, token.offset, constant=True)
            key = self.key_of(token)
            self.reads.append(key)

            def read(storage: Storage) -> Any:
                try:
                    return storage[key]
                except KeyError:
                    raise ScriptRuntimeError(f"key '{key}' is not set") from None

            return _Expr(read, UNKNOWN, token.offset)
        if token.kind == "op" and token.text == "(":
            inner = self.expression()
            self.expect(")")
            return inner
        raise ScriptError(f"expected a value, found {self.describe(token)}", token.offset)

    # --- checks

    @staticmethod
    def check(actual: str, allowed: tuple[str, ...], mark: _Token, operand: _Expr) -> None:
        if actual == UNKNOWN or actual in allowed:
            return
        wanted = " or ".join(allowed)
        raise ScriptError(f"'{mark.text}' needs {wanted}, found a {actual}", operand.offset)

    @staticmethod
    def comparable(left: _Expr, right: _Expr, mark: _Token) -> None:
        kinds = {left.type, right.type}
        if UNKNOWN in kinds or len(kinds) == 1:
            return
        enum_names = {type(member).__name__ for member in ENUMS.values()}
        if kinds & enum_names and STRING in kinds:
            return  # an enum compares with its value
        raise ScriptError(f"'{mark.text}' compares a {left.type} with a {right.type}", mark.offset)


def compile_script(
    source: str,
    *,
    resolve: Callable[[str], str] = lambda name: f"/{name}",
    read_only: Iterable[str] = (),
    allow_assignment: bool = True,
) -> CompiledScript:
    """Parse, check and compile ``source``; raises :class:`ScriptError` with the fault's offset.

    ``resolve`` turns a relative key name into an absolute key (the loader resolves it as a
    port reference where the node is). Assigning to a key of ``read_only`` is an error, and so
    is any assignment when ``allow_assignment`` is false (a condition).
    """
    if not isinstance(source, str):
        raise ScriptError(f"a script must be a string, found {source!r}", 0)
    return _Parser(source, resolve, read_only, allow_assignment).program()
