"""Scripted leaves and substitution rules: replace leaves of a tree by name, without Python.

A :class:`Script` plays a status per tick (with blackboard writes and a reason code); a
substitution maps glob patterns over a leaf's name, path or behaviour name to scripts. The
rules can come from a YAML or JSON file (:func:`load_substitution_rules`), in the spirit of
BehaviorTree.CPP's ``loadSubstitutionRuleFromJSON``, so that ``m4bt run --substitute FILE``
and ``m4bt.testing`` swap leaves the same way. See ``docs/testing.md``.
"""

from __future__ import annotations

import fnmatch
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from py_trees.behaviour import Behaviour
from py_trees.common import Access, Status

from m4bt.tree.errors import TreeError, TreeLoadError
from m4bt.tree.model import LeafOverride, LeafRequest
from m4bt.tree.yaml_source import YamlList, YamlMap, load_yaml_file
from m4bt.types import ReasonCode

SUCCESS = Status.SUCCESS
FAILURE = Status.FAILURE
RUNNING = Status.RUNNING
INVALID = Status.INVALID

StatusLike = Status | str


def as_status(value: StatusLike) -> Status:
    """``Status`` from a Status or its name ("success", "FAILURE", ...)."""
    if isinstance(value, Status):
        return value
    try:
        return Status[str(value).upper()]
    except KeyError:
        raise ValueError(f"not a status: {value!r} (expected SUCCESS, FAILURE or RUNNING)") from None


# --------------------------------------------------------------------------- scripted leaves


@dataclass(frozen=True)
class Step:
    """One scripted tick (or ``times`` ticks): a status, blackboard writes and a reason code.

    ``writes`` maps a port name of the replaced leaf, or an absolute key ("/goal"), to the value
    written on that tick.
    """

    status: Status
    writes: Mapping[str, Any] = field(default_factory=dict)
    reason: ReasonCode = ReasonCode.NONE
    times: int = 1


def step(
    status: StatusLike,
    *,
    writes: Mapping[str, Any] | None = None,
    reason: ReasonCode = ReasonCode.NONE,
    times: int = 1,
) -> Step:
    """A :class:`Step`; ``times`` repeats it on that many ticks."""
    if times < 1:
        raise ValueError(f"step times must be >= 1, got {times}")
    return Step(as_status(status), dict(writes or {}), reason, times)


class Script:
    """A scripted status sequence; calling it with a LeafRequest builds a fresh :class:`ScriptedLeaf`.

    The leaf plays one step per tick of its own. After the last step it repeats ``then``
    (a status or step) forever, or the last step if ``then`` is None.
    """

    def __init__(self, *steps: StatusLike | Step, then: StatusLike | Step | None = None) -> None:
        if not steps:
            raise ValueError("a script needs at least one step")
        self.steps: list[Step] = []
        for item in steps:
            one = item if isinstance(item, Step) else step(item)
            self.steps.extend([one] * one.times)
        if then is None:
            self.then = self.steps[-1]
        else:
            self.then = then if isinstance(then, Step) else step(then)

    def at(self, index: int) -> Step:
        """The step played on the leaf's ``index``-th tick (0-based)."""
        return self.steps[index] if index < len(self.steps) else self.then

    def leaf(self, name: str, ports: Mapping[str, str] | None = None) -> ScriptedLeaf:
        """A leaf playing this script, for trees built by hand."""
        return ScriptedLeaf(name, self, dict(ports or {}))

    def __call__(self, request: LeafRequest) -> ScriptedLeaf:
        return self.leaf(request.node_name, request.ports)


def script(*steps: StatusLike | Step, then: StatusLike | Step | None = None) -> Script:
    """A :class:`Script`: ``script(RUNNING, SUCCESS)``, ``script(step(FAILURE, times=3), then=SUCCESS)``."""
    return Script(*steps, then=then)


class ScriptedLeaf(Behaviour):
    """A leaf that plays a :class:`Script` and records how it was driven.

    ``ticks`` counts its ticks, ``initialised`` its starts, and ``terminated`` lists the
    status of every ``terminate()`` call (INVALID when it was halted).
    """

    def __init__(self, name: str, plan: Script, ports: dict[str, str]) -> None:
        super().__init__(name)
        self.script = plan
        self.ports = ports
        self.reason = ReasonCode.NONE
        self.ticks = 0
        self.initialised = 0
        self.terminated: list[Status] = []
        self._blackboard = self.attach_blackboard_client(name=name)
        for written in [*plan.steps, plan.then]:
            for target in written.writes:
                self._blackboard.register_key(key=self._key(target), access=Access.WRITE)

    def _key(self, target: str) -> str:
        if target.startswith("/"):
            return target
        if target not in self.ports:
            raise KeyError(
                f"scripted leaf '{self.name}' writes '{target}', which is neither one of its ports "
                f"({', '.join(self.ports) or 'none'}) nor an absolute key"
            )
        return self.ports[target]

    def initialise(self) -> None:
        self.initialised += 1
        self.reason = ReasonCode.NONE

    def update(self) -> Status:
        current = self.script.at(self.ticks)
        self.ticks += 1
        for target, value in current.writes.items():
            self._blackboard.set(self._key(target), value)
        self.reason = current.reason
        return current.status

    def terminate(self, new_status: Status) -> None:
        self.terminated.append(new_status)


def substitution(patterns: Mapping[str, LeafOverride]) -> tuple[LeafOverride, set[str]]:
    """A ``leaf_override`` for the loader that applies ``patterns``, and the set of patterns used."""
    used: set[str] = set()

    def override(request: LeafRequest) -> Behaviour | None:
        for pattern, make in patterns.items():
            names = (request.node_name, request.node_path, request.spec.name)
            if any(fnmatch.fnmatchcase(name, pattern) for name in names):
                used.add(pattern)
                return make(request)
        return None

    return override, used


# --------------------------------------------------------------------------- rules files

RULE_FILE_KEYS = {
    "test_nodes": "named scripts: name -> {steps: [...], then: status or step}",
    "substitutions": "leaf pattern -> the name of a test node, or a script written in place",
    "doc": "free text",
}
STEP_KEYS = ("status", "writes", "reason", "times")


class _RuleReader:
    """Reads a substitution rules file, collecting every error with its line and column."""

    def __init__(self) -> None:
        self.errors: list[TreeError] = []

    def step(self, value: Any, where: Any) -> Step | None:
        if isinstance(value, str):
            try:
                return step(value)
            except ValueError as error:
                self.errors.append(TreeError.at(where, str(error)))
                return None
        if not isinstance(value, YamlMap):
            self.errors.append(
                TreeError.at(
                    where,
                    f"a step must be a status or a mapping, found {value!r}",
                    expected="SUCCESS, FAILURE, RUNNING or {status: ...}",
                )
            )
            return None
        for key in value:
            if key not in STEP_KEYS:
                self.errors.append(
                    TreeError.at(
                        value.key_loc(key),
                        f"unknown key '{key}' of a step",
                        expected="one of " + ", ".join(STEP_KEYS),
                    )
                )
        writes = value.get("writes", {})
        reason_name = value.get("reason", "NONE")
        times = value.get("times", 1)
        if not isinstance(writes, dict):
            self.errors.append(
                TreeError.at(
                    value.value_loc("writes"), "'writes' must be a mapping", expected="port or /key: value"
                )
            )
            return None
        if reason_name not in ReasonCode.__members__:
            self.errors.append(
                TreeError.at(
                    value.value_loc("reason"),
                    f"unknown reason code {reason_name!r}",
                    expected="a ReasonCode name such as NO_PATH",
                )
            )
            return None
        if isinstance(times, bool) or not isinstance(times, int) or times < 1:
            self.errors.append(
                TreeError.at(value.value_loc("times"), f"'times' must be an integer >= 1, found {times!r}")
            )
            return None
        try:
            return step(
                str(value.get("status")), writes=_plain(writes), reason=ReasonCode[reason_name], times=times
            )
        except ValueError as error:
            self.errors.append(
                TreeError.at(value.value_loc("status") if "status" in value else value.loc, str(error))
            )
            return None

    def script(self, value: Any, where: Any) -> Script | None:
        if not isinstance(value, YamlMap) or "steps" not in value:
            self.errors.append(
                TreeError.at(
                    where, "a test node needs 'steps'", expected="{steps: [SUCCESS, ...], then: ...}"
                )
            )
            return None
        for key in value:
            if key not in ("steps", "then", "doc"):
                self.errors.append(
                    TreeError.at(
                        value.key_loc(key), f"unknown key '{key}' of a test node", expected="steps, then, doc"
                    )
                )
        steps_value = value["steps"]
        if not isinstance(steps_value, YamlList) or not steps_value:
            self.errors.append(TreeError.at(value.value_loc("steps"), "'steps' must be a non-empty list"))
            return None
        steps = [self.step(item, steps_value.item_loc(i)) for i, item in enumerate(steps_value)]
        then = self.step(value["then"], value.value_loc("then")) if "then" in value else None
        if any(item is None for item in steps) or ("then" in value and then is None):
            return None
        return Script(*[item for item in steps if item is not None], then=then)

    def read(self, path: Path) -> dict[str, Script]:
        data = load_yaml_file(path, what="substitution rules file")
        for key in data:
            if key not in RULE_FILE_KEYS:
                self.errors.append(
                    TreeError.at(
                        data.key_loc(key),
                        f"unknown key '{key}'",
                        expected="one of " + ", ".join(RULE_FILE_KEYS),
                    )
                )
        nodes_value = data.get("test_nodes", YamlMap(data.loc))
        rules_value = data.get("substitutions")
        if not isinstance(nodes_value, YamlMap):
            self.errors.append(TreeError.at(data.value_loc("test_nodes"), "'test_nodes' must be a mapping"))
            nodes_value = YamlMap(data.loc)
        if not isinstance(rules_value, YamlMap) or not rules_value:
            self.errors.append(
                TreeError.at(
                    data.value_loc("substitutions"),
                    "a rules file needs 'substitutions'",
                    expected="pattern: test node name or {steps: ...}",
                )
            )
            raise TreeLoadError(self.errors)
        named = {name: self.script(value, nodes_value.value_loc(name)) for name, value in nodes_value.items()}
        rules: dict[str, Script] = {}
        for pattern, target in rules_value.items():
            where = rules_value.value_loc(pattern)
            if isinstance(target, str):
                if target not in named:
                    self.errors.append(
                        TreeError.at(
                            where,
                            f"unknown test node '{target}'",
                            expected="one of " + (", ".join(named) or "(none under test_nodes)"),
                        )
                    )
                    continue
                chosen = named[target]
            else:
                chosen = self.script(target, where)
            if chosen is not None:
                rules[str(pattern)] = chosen
        if self.errors:
            raise TreeLoadError(self.errors)
        return rules


def _plain(value: Any) -> Any:
    if isinstance(value, dict):
        return {key: _plain(item) for key, item in value.items()}
    if isinstance(value, list):
        return [_plain(item) for item in value]
    return value


def load_substitution_rules(path: str | Path) -> dict[str, Script]:
    """The rules of a YAML or JSON file: leaf pattern -> :class:`Script`; raises
    :class:`~m4bt.tree.TreeLoadError` with every problem at its line and column."""
    return _RuleReader().read(Path(path))
