"""``m4bt ros executive``: the mission executive as a ROS 2 node.

Loads a mission (the same files as ``m4bt run``), builds its services over ROS
(:class:`~m4bt.ros.backend.RosBackend`) and runs its tree with the
:class:`~m4bt.executive.Executive`, one tick each time the tick timer fires, in the node's
SingleThreadedExecutor. It starts with the mission's goals (unless ``--wait-for-goal``), then
takes goals from ``/goal_pose`` (``geometry_msgs/PoseStamped``, RViz's 2D Goal Pose): a goal
that arrives while a mission runs preempts it, unless it repeats the single goal being run
(within ``SAME_GOAL_M``: a second click or a resend is not a new goal). The preempted run ends
CANCELED, the robot stops, and a new run starts toward the new goal.

Publishes ``/cmd_vel`` (the controller), ``/m4bt/path``, ``/m4bt/mode`` (JSON: the robot's
mode, the tree's decision and its reason), ``/m4bt/tree`` (JSON: every node's status after
each tick), ``/m4bt/result`` (JSON: each run's MissionResult) and ``/m4bt/executive/health``
(JSON: runs, tick timing, dropped messages).
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import sys
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import py_trees
from geometry_msgs.msg import PoseStamped
from std_msgs.msg import String

from m4bt.behaviours.services import LeafContext
from m4bt.behaviours.signals import Point2D
from m4bt.executive.events import to_json
from m4bt.executive.mission import GOALS_KEY, Mission, build_tree, load_checked_mission
from m4bt.executive.runner import Executive, MissionOutcome, MissionResult, TreeRunner
from m4bt.exits import bad_input_errors
from m4bt.observe.session import Watchers, add_watch_arguments, open_run_logs, watchers_from_arguments
from m4bt.ros import topics
from m4bt.ros.backend import RosBackend
from m4bt.ros.conversions import pose_stamped_to_pose2d
from m4bt.ros.drops import DropCounter, DropReason
from m4bt.ros.node_main import add_node_arguments, split_ros_arguments, stop_on_signals
from m4bt.ros.qos import latched_qos, state_qos
from m4bt.tree import TreeLoadError
from m4bt.types import Mode, ReasonCode

log = logging.getLogger(__name__)

SWITCH_REASON_KEY = "/switch_reason"
"""The blackboard key of the default tree that holds why the robot left the ground."""
EXIT_SUCCEEDED, EXIT_MISSION_DID_NOT_SUCCEED, EXIT_BAD_MISSION = 0, 1, 2


SAME_GOAL_M = 0.01
"""A goal on /goal_pose this close (m) to the single goal being run repeats it: it does not preempt."""


class ExecutiveNode:
    """Runs missions on a :class:`RosBackend` and publishes what the tree does (see the module docstring)."""

    def __init__(
        self, backend: RosBackend, events_folder: Path | None = None, watchers: Watchers | None = None
    ) -> None:
        self.backend = backend
        self._watchers = watchers if watchers is not None else Watchers()
        node = backend.runtime.node
        config = backend.config
        self._events_folder = events_folder
        self._tree_publisher = node.create_publisher(String, topics.TREE, state_qos(config.ros))
        self._mode_publisher = node.create_publisher(String, topics.MODE, latched_qos())
        self._result_publisher = node.create_publisher(String, topics.RESULT, latched_qos())
        self._health_publisher = node.create_publisher(String, topics.EXECUTIVE_HEALTH, state_qos(config.ros))
        self.goal_drops = DropCounter(
            f"{node.get_name()} {topics.GOAL_POSE}", backend.clock, config.ros.drop_warning_period_s
        )
        node.create_subscription(PoseStamped, topics.GOAL_POSE, self._on_goal, state_qos(config.ros))
        node.create_timer(config.ros.health_period_s, self.publish_health)
        self.pending_goals: tuple[Point2D, ...] | None = None
        self.runs = 0
        self.results: list[MissionResult] = []
        self._executive: Executive | None = None
        self._running_goals: tuple[Point2D, ...] | None = None
        self._runner: TreeRunner | None = None
        self._mode_state: dict[str, Any] | None = None

    # -- goals -----------------------------------------------------------------------------
    def _on_goal(self, msg: PoseStamped) -> None:
        frame = msg.header.frame_id.lstrip("/")
        if frame not in ("", self.backend.config.ros.map_frame):
            self.goal_drops.drop(
                DropReason.GOAL_FRAME, f"goal in frame '{frame}', not '{self.backend.config.ros.map_frame}'"
            )
            return
        pose = pose_stamped_to_pose2d(msg, self.goal_drops, self.backend.config.ros.quaternion_norm_tolerance)
        if pose is None:
            return
        goal = (pose.x, pose.y)
        running = self._running_goals
        repeated = running is not None and len(running) == 1 and math.dist(running[0], goal) <= SAME_GOAL_M
        if self._executive is not None and repeated:
            return  # the goal being run, sent again (a second click, a resend): no preemption
        self.pending_goals = (goal,)
        if self._executive is not None:
            self._executive.cancel()

    # -- runs ------------------------------------------------------------------------------
    def run(self, goals: tuple[Point2D, ...]) -> MissionResult:
        """Run the mission's tree toward ``goals`` until it ends; publish and return its result."""
        backend, mission = self.backend, self.backend.mission
        folder = self._events_folder
        run_logs = open_run_logs(
            folder / f"events-{self.runs + 1}.jsonl" if folder is not None else None,
            folder / f"run-{self.runs + 1}" if folder is not None else None,
            mission,
            backend.services,
            backend.clock,
            self._watchers,
        )
        events, logs = run_logs.events, run_logs.logs
        tap = run_logs.tap_services
        context = LeafContext(
            clock=backend.clock,
            config=mission.config,
            services=tap(backend.services) if tap is not None else backend.services,
            events=events.leaf_sink,
        )
        tree = build_tree(mission, context)
        runner = TreeRunner(tree.root, events, tree.blackboard_keys, tree.initial_values({GOALS_KEY: goals}))
        executive = Executive(
            runner,
            clock=backend.clock,
            config=mission.config,
            services=backend.services,
            wait_until=self._between_ticks,
            observers=run_logs.observers,
        )
        self._executive, self._runner = executive, runner
        self._running_goals = goals
        self.runs += 1
        energy_before_j = backend.robot.measured_flight_energy_j()
        backend.restart_ticking()
        try:
            result = executive.run()
        finally:
            self._executive = None
            events.close()
            if logs is not None:
                logs.close()
        self._publish_tree(runner)
        self._publish_mode()
        self.results.append(result)
        preempted = result.reason == ReasonCode.CANCELED and self.pending_goals is not None
        document = result.to_json() | {"run": self.runs, "goals": [list(goal) for goal in goals]}
        energy_after_j = backend.robot.measured_flight_energy_j()
        if energy_after_j is not None:  # a flight node reports what the battery gave (BATTERY_STATUS)
            document["energy_j"] = {"aerial": round(energy_after_j - (energy_before_j or 0.0), 1)}
            document["energy_source"] = {"aerial": "measured (BATTERY_STATUS)"}
        self._result_publisher.publish(String(data=json.dumps(document | {"preempted": preempted})))
        return result

    def settle_on_ground(self, stop: threading.Event) -> bool:
        """After a run: let a transform or flight in progress finish (the robot lands a flight), then
        fold back to ground mode, so that the next run starts on the ground. True once there.

        Waits at most ``ros.settle_timeout_s`` (clock time), and not past ``stop``.
        """
        backend = self.backend
        robot = backend.robot
        deadline_s = backend.clock.now() + backend.config.ros.settle_timeout_s

        def wait(until: Callable[[], bool]) -> bool:
            while not until():
                remaining_s = deadline_s - backend.clock.now()
                if remaining_s <= 0 or stop.is_set():
                    return False
                backend.spin_for(min(remaining_s, 0.1), until=until)
            return True

        settled = wait(lambda: not robot.busy())
        if settled and robot.mode() != Mode.GROUND:
            log.warning(
                "the last run ended in %s mode: folding back to ground before the next", robot.mode().value
            )
            folded = robot.transform(Mode.GROUND)
            settled = (
                wait(folded.done)
                and folded.exception() is None  # refused or failed: the error is logged below
                and folded.result() is True
                and robot.mode() == Mode.GROUND
            )
        if settled:
            # The ended run's aerial decision no longer holds: /m4bt/mode says ground, as the robot is.
            py_trees.blackboard.Blackboard.storage[SWITCH_REASON_KEY] = ReasonCode.NONE
        else:
            log.error("the robot did not return to ground mode (it is %s)", robot.mode().value)
        self._publish_mode()
        return settled

    def cancel(self) -> None:
        """End the running mission (CANCELED) before its next tick."""
        if self._executive is not None:
            self._executive.cancel()

    def _between_ticks(self, time_s: float) -> None:
        if self._runner is not None:
            self._publish_tree(self._runner)
        self._publish_mode()
        self.backend.wait_until(time_s)

    # -- publications ----------------------------------------------------------------------
    def _publish_tree(self, runner: TreeRunner) -> None:
        nodes = []
        for node in runner.root.iterate():
            entry = {"path": runner.paths[id(node)], "status": node.status.name}
            reason = getattr(node, "reason", ReasonCode.NONE)
            if isinstance(reason, ReasonCode) and reason != ReasonCode.NONE:
                entry["reason"] = reason.value
            nodes.append(entry)
        snapshot = {
            "run": self.runs,
            "tick": runner.ticks,
            "stamp_s": self.backend.clock.now(),
            "status": runner.root.status.name,
            "nodes": nodes,
        }
        self._tree_publisher.publish(String(data=json.dumps(snapshot)))

    def _publish_mode(self) -> None:
        """The robot's mode and the tree's decision with its reason, whenever they change."""
        reason = py_trees.blackboard.Blackboard.storage.get(SWITCH_REASON_KEY, ReasonCode.NONE)
        reason = reason if isinstance(reason, ReasonCode) else ReasonCode.NONE
        state = {
            "mode": self.backend.robot.mode().value,
            "decision": "ground" if reason == ReasonCode.NONE else "aerial",
            "reason": reason.value,
        }
        if state != self._mode_state:
            self._mode_state = state
            self._mode_publisher.publish(
                String(data=json.dumps(state | {"stamp_s": self.backend.clock.now()}))
            )

    def health(self) -> dict[str, Any]:
        """Runs, tick timing over the newest ticks, dropped messages, as JSON data."""
        starts = np.array(self.backend.tick_starts_s)
        period_ms = 1e3 / self.backend.config.executive.tick_rate_hz
        intervals_ms = np.diff(starts) * 1e3
        jitter_ms = np.abs(intervals_ms - period_ms)
        robot = self.backend.robot
        return {
            "runs": self.runs,
            "running": self._executive is not None,
            "ticks": self._runner.ticks if self._runner is not None else 0,
            "tick_period_mean_ms": to_json(float(intervals_ms.mean())) if intervals_ms.size else None,
            "tick_jitter_p99_ms": to_json(float(np.percentile(jitter_ms, 99))) if jitter_ms.size else None,
            "tick_intervals": int(intervals_ms.size),
            "cmd_vel_sent": robot.commands_sent,
            "paths_published": self.backend.path_publisher.paths_published,
            "costmaps_received": remote.received if (remote := self.backend.remote_costmap) else None,
            "dropped": {"goal_pose": self.goal_drops.counts, "robot": robot.drops.counts},
        }

    def publish_health(self) -> None:
        self._health_publisher.publish(String(data=json.dumps(self.health())))


def main(argv: list[str]) -> int:
    """``m4bt ros executive``: run missions over ROS until SIGINT or SIGTERM (or the first mission ends)."""
    own, ros_arguments = split_ros_arguments(argv)
    parser = argparse.ArgumentParser(
        prog="m4bt ros executive",
        description="The mission executive as a ROS 2 node: ticks the mission's tree on a ROS timer, takes "
        "goals from /goal_pose, publishes /cmd_vel, /m4bt/path, /m4bt/mode, /m4bt/tree and /m4bt/result.",
    )
    add_node_arguments(parser)
    parser.add_argument(
        "--wait-for-goal", action="store_true", help="ignore the mission's goals: wait for one on /goal_pose"
    )
    parser.add_argument(
        "--exit-after-mission",
        action="store_true",
        help="exit when the first mission ends (status 0 if it succeeded, else 1), instead of waiting "
        "for more goals",
    )
    parser.add_argument(
        "--out",
        type=Path,
        default=None,
        help="folder for each run's events-N.jsonl and run-N/ (tree.btlog, run.mcap: m4bt replay DIR/run-N)",
    )
    add_watch_arguments(parser, "the runs")
    args = parser.parse_args(own)
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    if args.mission is None:
        parser.error("--mission is required: the tree and parameters come from a mission file")
    try:
        mission = load_checked_mission(args.mission)
    except TreeLoadError as error:
        print(f"m4bt ros executive: {error}", file=sys.stderr)
        return EXIT_BAD_MISSION
    stop = stop_on_signals()
    try:
        backend = RosBackend(mission, ros_arguments)
    except bad_input_errors() as error:  # a bad parameter or weights file: no traceback
        print(f"m4bt ros executive: {error}", file=sys.stderr)
        return EXIT_BAD_MISSION
    watchers = watchers_from_arguments("m4bt ros executive", mission, backend.clock, args)
    if watchers is None:
        backend.close()
        return EXIT_BAD_MISSION
    try:
        return _serve(ExecutiveNode(backend, args.out, watchers), mission, stop, args)
    finally:
        watchers.close()
        backend.close()


def _serve(node: ExecutiveNode, mission: Mission, stop: threading.Event, args: argparse.Namespace) -> int:
    if not args.wait_for_goal:
        node.pending_goals = mission.goals

    def cancel_on_stop() -> None:
        stop.wait()
        node.cancel()

    threading.Thread(target=cancel_on_stop, name="cancel-on-signal", daemon=True).start()
    print(json.dumps({"event": "started", "mission": str(mission.file)}), flush=True)
    while not stop.is_set():
        if node.pending_goals is None:
            node.backend.spin_for(
                node.backend.config.ros.health_period_s,
                until=lambda: node.pending_goals is not None or stop.is_set(),
            )
            continue
        goals, node.pending_goals = node.pending_goals, None
        result = node.run(goals)
        print(
            json.dumps(
                {"event": "mission_end", "outcome": result.outcome.value, "reason": result.reason.value}
            ),
            flush=True,
        )
        if args.exit_after_mission:
            return (
                EXIT_SUCCEEDED if result.outcome == MissionOutcome.SUCCEEDED else EXIT_MISSION_DID_NOT_SUCCEED
            )
        if not stop.is_set():
            node.settle_on_ground(stop)  # a preempted flight lands and folds back before the next run
    print(json.dumps({"event": "stopped"}), flush=True)  # SIGINT or SIGTERM, like the other nodes
    return EXIT_SUCCEEDED
