"""The control-node vocabulary of tree files: composites, decorators and their arguments.

One table drives both the loader (checking and building) and ``m4bt schema``.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import py_trees
from py_trees.behaviour import Behaviour
from py_trees.common import Status

from m4bt.clock import Clock
from m4bt.tree import controls
from m4bt.tree.decorators import ClockTimeout, HaltingRetry, RateLimiter
from m4bt.tree.registry import REQUIRED


@dataclass(frozen=True)
class ArgSpec:
    """A typed argument of a control node; ``type`` is bool, int, float, str or list."""

    type: type
    doc: str
    default: Any = REQUIRED
    minimum: float | None = None
    exclusive_minimum: float | None = None
    choices: tuple[Any, ...] = ()
    script: str = ""
    """``condition`` or ``expression``: a script that may not assign; ``statements``: one that
    may. The builder compiles it with the node's keys (:mod:`m4bt.tree.script`)."""
    key: str = ""
    """``reads`` or ``writes``: a blackboard reference (``"{key}"``) that the node reads or writes."""

    @property
    def required(self) -> bool:
        return self.default is REQUIRED


@dataclass(frozen=True)
class CompositeKind:
    """A node with ``children``: ``sequence``, ``selector``, ``parallel`` (built by the builder),
    or one that ``build(name, children, args, clock)`` makes, with ``min_children`` to
    ``max_children`` children (None: no upper bound)."""

    name: str
    doc: str
    args: Mapping[str, ArgSpec]
    build: controls.ControlBuilder | None = None
    min_children: int = 1
    max_children: int | None = None


ActionBuilder = Callable[[str, Mapping[str, Any], Clock], Behaviour]


@dataclass(frozen=True)
class ActionKind:
    """A leaf that m4bt provides itself (a script, a wait): ``build(name, args, clock)`` makes it."""

    name: str
    doc: str
    build: ActionBuilder
    args: Mapping[str, ArgSpec] = field(default_factory=dict)


DecoratorBuilder = Callable[[str, Behaviour, Mapping[str, Any], Clock], Behaviour]


@dataclass(frozen=True)
class DecoratorKind:
    """A node with exactly one ``child``; ``build(name, child, args, clock)`` makes it."""

    name: str
    doc: str
    build: DecoratorBuilder
    args: Mapping[str, ArgSpec] = field(default_factory=dict)


MEMORY = ArgSpec(
    bool,
    "true: resume at the child that was RUNNING; false: reactive, restart from the first child every tick",
)

COMPOSITES: dict[str, CompositeKind] = {
    "sequence": CompositeKind(
        "sequence",
        "Tick children in order; fail at the first failure, succeed when all succeed.",
        {"memory": MEMORY},
    ),
    "selector": CompositeKind(
        "selector",
        "Tick children in priority order; succeed at the first success, fail when all fail.",
        {"memory": MEMORY},
    ),
    "parallel": CompositeKind(
        "parallel",
        "Tick every child every tick; fail when any child fails, succeed as the policy says.",
        {
            "policy": ArgSpec(
                str,
                "success_on_all, success_on_one, or success_on_selected (the children named in 'selected')",
                choices=("success_on_all", "success_on_one", "success_on_selected"),
            ),
            "selected": ArgSpec(
                list, "names of the children that must succeed (success_on_selected only)", ()
            ),
            "synchronise": ArgSpec(
                bool,
                "skip children that already succeeded until the policy is met (not with success_on_one)",
                False,
            ),
        },
    ),
    "if_then_else": CompositeKind(
        "if_then_else",
        "Tick the first child; on SUCCESS run the second, on FAILURE the third (or fail); the chosen "
        "branch runs to completion.",
        {},
        lambda name, children, args, clock: controls.IfThenElse(name, children),
        min_children=2,
        max_children=3,
    ),
    "while_do_else": CompositeKind(
        "while_do_else",
        "Like if_then_else, but the first child is ticked every tick and a change halts the running branch.",
        {},
        lambda name, children, args, clock: controls.WhileDoElse(name, children),
        min_children=2,
        max_children=3,
    ),
    "switch": CompositeKind(
        "switch",
        "Tick the child of the case that 'value' equals (the last child is the default); reactive.",
        {
            "value": ArgSpec(str, "a script expression, e.g. mode or @switch_reason", script="expression"),
            "cases": ArgSpec(list, "the case values, one per child but the last (the default)"),
        },
        lambda name, children, args, clock: controls.Switch(name, children, args["value"], args["cases"]),
        min_children=2,
    ),
    "try_catch": CompositeKind(
        "try_catch",
        "Run the children but the last as a sequence; when one fails, run the last (the catch), then fail.",
        {},
        lambda name, children, args, clock: controls.TryCatch(name, children),
        min_children=2,
    ),
    "pipeline_sequence": CompositeKind(
        "pipeline_sequence",
        "Nav2's PipelineSequence: tick every child up to the furthest reached, every tick.",
        {},
        lambda name, children, args, clock: controls.PipelineSequence(name, children),
    ),
    "recovery": CompositeKind(
        "recovery",
        "Nav2's RecoveryNode: when the first child fails, run the second and retry, 'retries' times.",
        {"retries": ArgSpec(int, "how many times the recovery may run", 1, minimum=0)},
        lambda name, children, args, clock: controls.RecoveryNode(name, children, args["retries"]),
        min_children=2,
        max_children=2,
    ),
    "round_robin": CompositeKind(
        "round_robin",
        "Nav2's RoundRobin: tick the children in turn; succeed at the first success, "
        "fail after a round of failures.",
        {},
        lambda name, children, args, clock: controls.RoundRobin(name, children),
    ),
}

_STATUSES = {"SUCCESS": Status.SUCCESS, "FAILURE": Status.FAILURE, "RUNNING": Status.RUNNING}

ACTIONS: dict[str, ActionKind] = {
    "script": ActionKind(
        "script",
        "Run a script of assignments ('x := 1; y := x + 2'); SUCCESS, or FAILURE if it fails while running.",
        lambda name, args, clock: controls.ScriptNode(name, args["code"]),
        {"code": ArgSpec(str, "the script (docs/trees.md, Scripts)", script="statements")},
    ),
    "script_condition": ActionKind(
        "script_condition",
        "SUCCESS when the condition script is true, else FAILURE.",
        lambda name, args, clock: controls.ScriptCondition(name, args["code"]),
        {"code": ArgSpec(str, "a condition, e.g. battery > 0.2 && mode == GROUND", script="condition")},
    ),
    "set_blackboard": ActionKind(
        "set_blackboard",
        "Write 'value' (a literal, or \"{key}\" to copy that key) to the key 'key'; SUCCESS.",
        lambda name, args, clock: controls.SetBlackboard(name, args["key"], args["value"], args["copy_from"]),
        {
            "key": ArgSpec(str, 'the key to write, as "{key}"', key="writes"),
            "value": ArgSpec(object, 'the value: a literal, or "{key}" to copy that key'),
        },
    ),
    "wait": ActionKind(
        "wait",
        "RUNNING for 'seconds' of clock time, then SUCCESS (BT.CPP's Sleep, Nav2's Wait).",
        lambda name, args, clock: controls.Wait(name, args["seconds"], clock),
        {"seconds": ArgSpec(float, "how long, in seconds (s)", minimum=0.0)},
    ),
}


def _converter(cls: type[py_trees.decorators.Decorator]) -> DecoratorBuilder:
    return lambda name, child, args, clock: cls(name=name, child=child)


_ONESHOT_POLICIES = {
    "on_completion": py_trees.common.OneShotPolicy.ON_COMPLETION,
    "on_success": py_trees.common.OneShotPolicy.ON_SUCCESSFUL_COMPLETION,
}

DECORATORS: dict[str, DecoratorKind] = {
    "inverter": DecoratorKind(
        "inverter", "SUCCESS <-> FAILURE; RUNNING unchanged.", _converter(py_trees.decorators.Inverter)
    ),
    "retry": DecoratorKind(
        "retry",
        "Tick the child again after it fails, up to 'attempts' failures in all; then fail.",
        lambda name, child, args, clock: HaltingRetry(name, child, num_failures=args["attempts"]),
        {"attempts": ArgSpec(int, "number of failures after which the decorator fails", minimum=1)},
    ),
    "repeat": DecoratorKind(
        "repeat",
        "Tick the child again after it succeeds, until it has succeeded 'times' times; fail if it fails.",
        lambda name, child, args, clock: py_trees.decorators.Repeat(name, child, num_success=args["times"]),
        {"times": ArgSpec(int, "number of successes after which the decorator succeeds", minimum=1)},
    ),
    "timeout": DecoratorKind(
        "timeout",
        "Fail, halting the child, when it has been RUNNING for 'seconds' of clock time.",
        lambda name, child, args, clock: ClockTimeout(name, child, seconds=args["seconds"], clock=clock),
        {"seconds": ArgSpec(float, "time limit in seconds (s)", exclusive_minimum=0.0)},
    ),
    "oneshot": DecoratorKind(
        "oneshot",
        "Run the child to completion once; afterwards return that final status without ticking it.",
        lambda name, child, args, clock: py_trees.decorators.OneShot(
            name, child, policy=_ONESHOT_POLICIES[args["policy"]]
        ),
        {
            "policy": ArgSpec(
                str,
                "on_completion: done after SUCCESS or FAILURE; on_success: done only after SUCCESS",
                "on_completion",
                choices=tuple(_ONESHOT_POLICIES),
            )
        },
    ),
    "rate_limiter": DecoratorKind(
        "rate_limiter",
        "Tick the child at most 'hz' times a second (clock time), every tick while it is RUNNING.",
        lambda name, child, args, clock: RateLimiter(
            name, child, hz=args["hz"], clock=clock, between=args["between"]
        ),
        {
            "hz": ArgSpec(
                float, "highest rate at which the child is started, in hertz (Hz)", exclusive_minimum=0.0
            ),
            "between": ArgSpec(
                str,
                "status between child ticks: last_status (the child's last result) or running (as Nav2)",
                "last_status",
                choices=("last_status", "running"),
            ),
        },
    ),
    "delay": DecoratorKind(
        "delay",
        "RUNNING for 'seconds' of clock time after it starts, then tick the child.",
        lambda name, child, args, clock: controls.Delay(name, child, args["seconds"], clock),
        {"seconds": ArgSpec(float, "the delay in seconds (s)", minimum=0.0)},
    ),
    "distance_controller": DecoratorKind(
        "distance_controller",
        "Nav2's DistanceController: tick the child again once the robot has moved 'distance_m' since "
        "it last succeeded (every tick while it is RUNNING); between, return its last status.",
        lambda name, child, args, clock: controls.DistanceController(
            name, child, args["distance_m"], args["pose"]
        ),
        {
            "distance_m": ArgSpec(
                float, "distance travelled between child runs, in metres (m)", exclusive_minimum=0.0
            ),
            "pose": ArgSpec(
                str,
                'the robot\'s pose: an Odometry, Pose2D or (x, y) key, as "{key}"',
                "{/odometry}",
                key="reads",
            ),
        },
    ),
    "precondition": DecoratorKind(
        "precondition",
        "Tick the child while the condition 'if' holds (checked when the child is not RUNNING); "
        "otherwise return 'else'.",
        lambda name, child, args, clock: controls.Precondition(
            name, child, args["if"], _STATUSES[args["else"]]
        ),
        {
            "if": ArgSpec(str, "a condition script", script="condition"),
            "else": ArgSpec(str, "the status when it does not hold", "FAILURE", choices=tuple(_STATUSES)),
        },
    ),
    "keep_running_until_failure": DecoratorKind(
        "keep_running_until_failure",
        "SUCCESS -> RUNNING (the child runs again next tick); FAILURE ends it.",
        _converter(py_trees.decorators.SuccessIsRunning),
    ),
    "failure_is_success": DecoratorKind(
        "failure_is_success", "FAILURE -> SUCCESS.", _converter(py_trees.decorators.FailureIsSuccess)
    ),
    "failure_is_running": DecoratorKind(
        "failure_is_running", "FAILURE -> RUNNING.", _converter(py_trees.decorators.FailureIsRunning)
    ),
    "success_is_failure": DecoratorKind(
        "success_is_failure", "SUCCESS -> FAILURE.", _converter(py_trees.decorators.SuccessIsFailure)
    ),
    "success_is_running": DecoratorKind(
        "success_is_running", "SUCCESS -> RUNNING.", _converter(py_trees.decorators.SuccessIsRunning)
    ),
    "running_is_failure": DecoratorKind(
        "running_is_failure", "RUNNING -> FAILURE.", _converter(py_trees.decorators.RunningIsFailure)
    ),
    "running_is_success": DecoratorKind(
        "running_is_success", "RUNNING -> SUCCESS.", _converter(py_trees.decorators.RunningIsSuccess)
    ),
}

GUARD_DOC = (
    "Eternal guard: tick 'condition' every tick and 'child' only while the condition succeeds; "
    "otherwise halt the child and return the condition's status."
)
BEHAVIOUR_DOC = "A leaf: a behaviour registered under this name, with typed 'params' and remapped 'ports'."
SUBTREE_DOC = "An instance of a subtree of this file's 'subtrees', with 'params' and remapped 'ports'."

COMMON_KEYS: dict[str, str] = {
    "name": "node name, unique among its siblings (default: generated from the kind or behaviour name)",
    "doc": "free text, kept for readers",
}
CONDITION_KEYS: dict[str, str] = {
    "_failureIf": "condition script checked before the node starts: true -> FAILURE without ticking it",
    "_successIf": "condition script checked before the node starts: true -> SUCCESS without ticking it",
    "_skipIf": "condition script checked before the node starts: true -> skip it (SKIPPED)",
    "_while": "condition script checked every tick: false -> halt the node if it runs, and skip it (SKIPPED)",
    "_onSuccess": "script run when the node succeeds",
    "_onFailure": "script run when the node fails",
    "_onHalted": "script run when the node is halted while RUNNING",
    "_post": "script run when the node succeeds or fails",
}
"""Pre- and post-conditions that any node may carry (BT.CPP v4's names)."""

NODE_KINDS: tuple[str, ...] = (*COMPOSITES, *DECORATORS, *ACTIONS, "guard", "behaviour", "subtree")
"""Every key that makes a mapping a node of that kind."""

TREE_FILE_KEYS: dict[str, str] = {
    "root": "the tree: one node",
    "subtrees": "named subtrees: inline ('root:', 'parameters:') or from a file ('file:', 'subtree:')",
    "parameters": "tree parameters with their defaults, used as ${name}",
    "plugins": "modules to import before the tree is built (they register behaviours)",
    "inputs": "blackboard keys that the tree reads and the mission supplies: key -> description",
    "doc": "free text, kept for readers",
}
SUBTREE_KEYS: dict[str, str] = {
    "root": "the subtree: one node",
    "parameters": "the subtree's parameters with their defaults (an instance may set them)",
    "file": "a tree file, relative to this file, whose root (or 'subtree') this subtree is",
    "subtree": "with 'file': the name of a subtree of that file",
    "doc": "free text, kept for readers",
}
LEAF_KEYS = {
    **COMMON_KEYS,
    "params": "typed parameters of the behaviour",
    "ports": "blackboard key remappings",
}
AUTOREMAP_DOC = (
    "true: the subtree's keys that 'ports' does not remap mean the same keys where the instance is "
    "(BT.CPP's _autoremap), instead of keys in the instance's own namespace"
)
INSTANCE_KEYS = {**LEAF_KEYS, "autoremap": AUTOREMAP_DOC}
