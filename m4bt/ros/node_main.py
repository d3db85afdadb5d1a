"""What every ``m4bt ros NODE`` command shares: ROS arguments, the DDS scope, the mission's config, signals.

This module imports no ROS package, so that :func:`prepare_dds` can run before rclpy loads.
"""

from __future__ import annotations

import argparse
import atexit
import json
import os
import shutil
import signal
import sys
import threading
from collections.abc import Callable, Iterable
from pathlib import Path
from types import FrameType
from typing import TYPE_CHECKING, cast

from m4bt.config import ConfigError, M4Config
from m4bt.exits import EXIT_INTERNAL_ERROR, bad_input_errors
from m4bt.ros.environment import DdsScope, dds_environment
from m4bt.tree import TreeLoadError

if TYPE_CHECKING:
    from m4bt.ros.runtime import RosRuntime

ROS_ARGUMENTS_FLAG = "--ros-args"
DDS_CHOICES = ("local", "network", "inherit")


def split_ros_arguments(argv: list[str]) -> tuple[list[str], list[str]]:
    """``(m4bt's arguments, ROS arguments)``: ROS's start at the first ``--ros-args``."""
    if ROS_ARGUMENTS_FLAG not in argv:
        return list(argv), []
    index = argv.index(ROS_ARGUMENTS_FLAG)
    return list(argv[:index]), list(argv[index:])


def add_node_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of every node: ``--dds`` and ``--mission``, and a note on ``--ros-args``."""
    parser.add_argument(
        "--dds",
        choices=DDS_CHOICES,
        default="local",
        help="local (default): DDS traffic stays on this machine (see 'm4bt ros env'); network: nodes "
        "on several machines; inherit: use the environment as it is (a sourced ROS 2 setup)",
    )
    parser.add_argument(
        "--mission",
        type=Path,
        default=None,
        help="mission file (missions/*.yaml) whose config: section sets the parameters "
        "(default: the built-in defaults)",
    )
    parser.epilog = (
        "ROS arguments follow --ros-args: remap a topic with -r cmd_vel:=/robot/cmd_vel, override a "
        "parameter with -p section.field:=value (e.g. -p drive.port:=/dev/ttyUSB1) or --params-file FILE."
    )


def prepare_dds(argv: list[str]) -> None:
    """Apply the DDS environment that ``--dds`` in ``argv`` asks for (before rclpy starts).

    ``local`` and ``network`` keep the domain id and ``ROS_HOME`` already set; without a
    ``ROS_HOME`` a fresh temporary one is used and removed at exit.
    """
    pre = argparse.ArgumentParser(add_help=False)
    pre.add_argument("--dds", choices=DDS_CHOICES, default="local")
    known, _ = pre.parse_known_args(split_ros_arguments(argv)[0])
    if known.dds == "inherit":
        return
    given_home = os.environ.get("ROS_HOME")
    environment = dds_environment(scope=cast(DdsScope, known.dds), ros_home=given_home or None)
    environment.apply()
    if not given_home:
        atexit.register(shutil.rmtree, environment.ros_home, True)


def mission_config(mission: Path | None) -> M4Config:
    """The configuration of ``mission`` (its ``config:`` overrides applied), or the defaults."""
    if mission is None:
        return M4Config()
    from m4bt.executive.mission import load_mission

    return load_mission(mission).config


def stop_on_signals() -> threading.Event:
    """An event set by SIGTERM or SIGINT (the node then stops cleanly)."""
    stop = threading.Event()

    def request_stop(signum: int, frame: FrameType | None) -> None:
        stop.set()

    signal.signal(signal.SIGTERM, request_stop)
    signal.signal(signal.SIGINT, request_stop)
    return stop


EXIT_BAD_CONFIG = 2
"""Exit status of a node whose mission file or parameters are wrong."""


def run_node(
    prog: str,
    node_name: str,
    mission: Path | None,
    ros_arguments: list[str],
    sections: Iterable[str],
    serve: Callable[[RosRuntime, M4Config, threading.Event], int],
) -> int:
    """Start a node the way every ``m4bt ros NODE`` does; returns the exit status.

    Loads the mission's configuration, stops on SIGINT or SIGTERM, starts rclpy as
    ``node_name``, declares ``sections`` of the configuration as parameters (the ROS arguments
    may override them), then calls ``serve(ros, config, stop)`` until it returns. A wrong
    mission file or parameter prints ``prog: error`` and gives :data:`EXIT_BAD_CONFIG`; a
    callback that raises stops the node (its traceback is logged) and gives
    :data:`~m4bt.exits.EXIT_INTERNAL_ERROR`; a ``serve`` that returns 0 is followed by the
    ``stopped`` event line.
    """
    from m4bt.ros.parameters import declare_config_parameters
    from m4bt.ros.runtime import RosRuntime

    try:
        config = mission_config(mission)
    except TreeLoadError as error:
        print(f"{prog}: {error}", file=sys.stderr)
        return EXIT_BAD_CONFIG
    stop = stop_on_signals()
    with RosRuntime(node_name, arguments=ros_arguments, on_failure=stop.set) as ros:
        try:
            config = declare_config_parameters(ros.node, config, sections)
        except ConfigError as error:
            print(f"{prog}: {error}", file=sys.stderr)
            return EXIT_BAD_CONFIG
        try:
            status = serve(ros, config, stop)
        except bad_input_errors() as error:  # e.g. a weights file that does not load: no traceback
            print(f"{prog}: {error}", file=sys.stderr)
            return EXIT_BAD_CONFIG
    if ros.failure is not None:
        print(f"{prog}: internal error: {type(ros.failure).__name__}: {ros.failure}", file=sys.stderr)
        return EXIT_INTERNAL_ERROR
    if status == 0:
        print(json.dumps({"event": "stopped"}), flush=True)
    return status
