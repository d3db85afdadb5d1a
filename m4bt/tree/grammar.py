"""The control-node vocabulary of tree files: composites, decorators and their arguments.

One table drives both the loader (checking and building) and ``m4bt schema``.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import py_trees
from py_trees.behaviour import Behaviour

from m4bt.clock import Clock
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

    @property
    def required(self) -> bool:
        return self.default is REQUIRED


@dataclass(frozen=True)
class CompositeKind:
    """``sequence``, ``selector`` or ``parallel``: a node with ``children``."""

    name: str
    doc: str
    args: Mapping[str, ArgSpec]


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

NODE_KINDS: tuple[str, ...] = (*COMPOSITES, *DECORATORS, "guard", "behaviour", "subtree")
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
