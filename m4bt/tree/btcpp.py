"""BehaviorTree.CPP v4 and Nav2 node names and what they are in m4bt's tree language.

One table serves the YAML loader (an unknown node type that is a BT.CPP name gets the m4bt
kind as its suggestion), the XML importer (each element becomes that kind) and the XML
exporter (each kind becomes the element).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any


@dataclass(frozen=True)
class ControlName:
    """A BT.CPP control or decorator element and the m4bt node it is.

    ``kind`` is the m4bt node kind, ``args`` the arguments that the name fixes (a BT.CPP
    ``Sequence`` is a ``sequence`` with ``memory: true``), ``ports`` maps the element's
    attributes to m4bt arguments (``num_attempts`` -> ``attempts``), ``milliseconds`` names
    the arguments that BT.CPP gives in milliseconds and m4bt in seconds. The exporter writes
    a node as the first ``exported`` name whose fixed arguments it has, if every other
    argument of the node has an attribute.
    """

    kind: str
    args: Mapping[str, Any] = field(default_factory=dict)
    ports: Mapping[str, str] = field(default_factory=dict)
    milliseconds: tuple[str, ...] = ()
    exported: bool = True

    def written(self) -> str:
        """How the node is written in YAML, for a suggestion: ``sequence (memory: false)``."""
        fixed = ", ".join(f"{arg}: {_yaml_word(value)}" for arg, value in self.args.items())
        return f"{self.kind} ({fixed})" if fixed else self.kind


def _yaml_word(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    return str(value)


CONTROL_NAMES: dict[str, ControlName] = {
    # BT.CPP's Sequence and Fallback keep their place while a child is RUNNING, and start again
    # from the first child after a result: m4bt's memory: true. The Reactive ones start from
    # the first child every tick: memory: false.
    "Sequence": ControlName("sequence", {"memory": True}),
    "SequenceWithMemory": ControlName("sequence", {"memory": True}, exported=False),
    "SequenceStar": ControlName("sequence", {"memory": True}, exported=False),
    "ReactiveSequence": ControlName("sequence", {"memory": False}),
    "Fallback": ControlName("selector", {"memory": True}),
    "ReactiveFallback": ControlName("selector", {"memory": False}),
    "Parallel": ControlName("parallel", {"policy": "success_on_all"}, exported=False),
    "ParallelAll": ControlName("parallel", {"policy": "success_on_all"}, exported=False),
    "Inverter": ControlName("inverter"),
    "RetryUntilSuccessful": ControlName("retry", ports={"num_attempts": "attempts"}),
    "Repeat": ControlName("repeat", ports={"num_cycles": "times"}),
    "Timeout": ControlName("timeout", ports={"msec": "seconds"}, milliseconds=("seconds",)),
    "RunOnce": ControlName("oneshot", {"policy": "on_completion"}, exported=False),
    "ForceSuccess": ControlName("failure_is_success", exported=False),
    "ForceFailure": ControlName("success_is_failure", exported=False),
    "KeepRunningUntilFailure": ControlName("keep_running_until_failure"),
    "Delay": ControlName("delay", ports={"delay_msec": "seconds"}, milliseconds=("seconds",)),
    "Precondition": ControlName("precondition", ports={"if": "if", "else": "else"}),
    "Script": ControlName("script", ports={"code": "code"}),
    "ScriptCondition": ControlName("script_condition", ports={"code": "code"}),
    "SetBlackboard": ControlName("set_blackboard", ports={"output_key": "key", "value": "value"}),
    "Sleep": ControlName("wait", ports={"msec": "seconds"}, milliseconds=("seconds",)),
    "Wait": ControlName("wait", ports={"wait_duration": "seconds"}, exported=False),  # Nav2's
    "IfThenElse": ControlName("if_then_else"),
    "WhileDoElse": ControlName("while_do_else"),
    "TryCatch": ControlName("try_catch"),
    "PipelineSequence": ControlName("pipeline_sequence"),
    "RecoveryNode": ControlName("recovery", ports={"number_of_retries": "retries"}),
    "RoundRobin": ControlName("round_robin"),
    "RateController": ControlName("rate_limiter", {"between": "running"}, ports={"hz": "hz"}),
    "DistanceController": ControlName("distance_controller", ports={"distance": "distance_m"}),
}
SWITCH_NAMES = {f"Switch{count}": count for count in range(2, 7)}
"""BT.CPP's ``SwitchN`` (``variable``, ``case_1`` .. ``case_N``, N + 1 children): m4bt's ``switch``."""
"""BT.CPP / Nav2 control and decorator elements that m4bt has, by element name."""

LOWER_CASE_NAMES: dict[str, str] = {
    "fallback": "selector",
    "reactive_sequence": "sequence (memory: false)",
    "reactive_fallback": "selector (memory: false)",
    "force_success": "failure_is_success",
    "force_failure": "success_is_failure",
    "run_once": "oneshot",
    "retry_until_successful": "retry",
    "rate_controller": "rate_limiter",
    "action": "behaviour",
    "condition": "behaviour",
}
"""Names a BT.CPP or py_trees user may write in YAML, and the m4bt kind to write instead."""


@dataclass(frozen=True)
class Nav2Param:
    """A Nav2 leaf's attribute that becomes a parameter of the m4bt behaviour: ``param`` is its
    name, ``scale`` multiplies the value, ``magnitude`` drops its sign (Nav2's BackUp took a
    negative ``backup_dist`` before Jazzy, a positive one since)."""

    param: str
    scale: float = 1.0
    magnitude: bool = False


@dataclass(frozen=True)
class Nav2Leaf:
    """A Nav2 behaviour-tree leaf and the registered m4bt behaviour it becomes on import."""

    behaviour: str
    params: Mapping[str, Nav2Param] = field(default_factory=dict)


TIME_ALLOWANCE = Nav2Param("time_allowance_s")
NAV2_LEAVES: dict[str, Nav2Leaf] = {
    "ComputePathToPose": Nav2Leaf("ComputeGroundPath"),
    "FollowPath": Nav2Leaf("FollowPath"),
    "GoalReached": Nav2Leaf("GoalReached"),
    "ClearEntireCostmap": Nav2Leaf("ClearEntireCostmap"),
    # Nav2 clears a square of side reset_distance; m4bt clears a disc: the one inscribed in it.
    "ClearCostmapAroundRobot": Nav2Leaf(
        "ClearCostmapAroundRobot", {"reset_distance": Nav2Param("radius_m", scale=0.5)}
    ),
    "Spin": Nav2Leaf("Spin", {"spin_dist": Nav2Param("angle_rad"), "time_allowance": TIME_ALLOWANCE}),
    "BackUp": Nav2Leaf(
        "BackUp",
        {
            "backup_dist": Nav2Param("distance_m", magnitude=True),
            "backup_speed": Nav2Param("speed_mps", magnitude=True),
            "time_allowance": TIME_ALLOWANCE,
        },
    ),
}
"""Nav2 behaviour-tree leaves and how each imports."""

NAV2_DROPPED_ATTRIBUTES = frozenset(
    {
        "server_name",
        "server_timeout",
        "service_name",
        "plugins",
        "is_recovery",
        "planner_id",
        "controller_id",
        "goal_checker_id",
        "progress_checker_id",
        "robot_base_frame",
        "global_frame",
        "error_code_id",
        "error_msg",
    }
)
"""Attributes of Nav2 leaves that name ROS servers, plugins, frames or error outputs: m4bt's
services are in-process and need none of them, so an import drops them."""


def suggestion_for(name: str) -> str | None:
    """The m4bt way to write ``name`` when it is a BT.CPP or py_trees node name, else None."""
    if name in CONTROL_NAMES:
        return CONTROL_NAMES[name].written()
    if name in ("Action", "Condition"):
        return "behaviour"
    if name == "SubTree":
        return "subtree"
    if name in SWITCH_NAMES:
        return "switch"
    return LOWER_CASE_NAMES.get(name)
