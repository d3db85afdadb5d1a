"""The ROS 2 commands of m4bt (``m4bt ros COMMAND``).

``m4bt ros env`` prints the DDS environment that m4bt's ROS processes use, as shell
``export`` lines (``eval "$(m4bt ros env)"`` applies it to a shell, e.g. before starting
RViz so that it sees the same domain) or as JSON. The other commands run a node; each
takes ``--help``. Before a node's module (and rclpy) is imported, the DDS environment that
its ``--dds`` option names is applied.
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import sys
from pathlib import Path
from typing import cast

from m4bt.ros.environment import DdsScope, dds_environment
from m4bt.ros.node_main import prepare_dds

NODE_COMMANDS: dict[str, tuple[str, str]] = {
    "executive": (
        "m4bt.ros.executive_node",
        "the mission executive: goals in, /cmd_vel, path, mode, tree out",
    ),
    "perception": (
        "m4bt.ros.perception_node",
        "the perception pipeline: FAST-LIO's scans in, /m4bt/costmap out",
    ),
    "drive": ("m4bt.ros.drive_node", "the ground drive (dyn4wd_gs): /cmd_vel -> wheel servos, /odom"),
    "flight": (
        "m4bt.ros.flight_node",
        "the flight bridge: flight requests -> a MAVLink autopilot (pymavlink), /m4bt/flight/status",
    ),
    "sim": ("m4bt.ros.sim_node", "the simulated M4 as a ROS robot (FAST-LIO's topics, /odom, /cmd_vel)"),
}
"""Node command -> (module with ``main(argv) -> int``, one-line help)."""


def cli_main(argv: list[str]) -> int:
    """Entry point of ``m4bt ros``; returns the exit status."""
    if argv and argv[0] in NODE_COMMANDS:
        prepare_dds(argv[1:])
        module = importlib.import_module(NODE_COMMANDS[argv[0]][0])
        status: int = module.main(argv[1:])
        return status
    parser = argparse.ArgumentParser(prog="m4bt ros", description=__doc__.split("\n\n")[0])
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, (_, help_text) in NODE_COMMANDS.items():
        commands.add_parser(name, help=help_text, add_help=False)
    env = commands.add_parser(
        "env",
        help="print the DDS environment of m4bt's ROS processes",
        description="Print the ROS 2 / Fast DDS variables that m4bt sets before rclpy starts.",
    )
    env.add_argument(
        "--scope",
        choices=("local", "network"),
        default="local",
        help="local: DDS traffic stays on this machine (shared memory only, localhost discovery); "
        "network: nodes on several machines (subnet discovery, shared memory and UDPv4)",
    )
    env.add_argument(
        "--domain-id",
        type=int,
        default=None,
        help="ROS domain id (default: $ROS_DOMAIN_ID, else 0)",
    )
    env.add_argument(
        "--ros-home",
        default=None,
        help="ROS_HOME, where ROS writes its logs (default: $ROS_HOME, else ROS's own ~/.ros; "
        "nothing is created)",
    )
    env.add_argument("--json", action="store_true", help="print one JSON object instead of shell lines")
    args = parser.parse_args(argv)
    return _print_environment(args)


def _print_environment(args: argparse.Namespace) -> int:
    ros_home = args.ros_home or os.environ.get("ROS_HOME") or str(Path.home() / ".ros")
    try:
        environment = dds_environment(
            scope=cast(DdsScope, args.scope), domain_id=args.domain_id, ros_home=ros_home
        )
    except ValueError as error:
        print(f"m4bt ros env: {error}", file=sys.stderr)
        return 2
    if args.json:
        document = {"set": dict(environment.variables), "unset": list(environment.removed)}
        json.dump(document, sys.stdout, indent=2)
        sys.stdout.write("\n")
    else:
        print("\n".join(environment.shell_lines()))
    return 0
