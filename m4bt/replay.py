"""``m4bt replay``: a run folder from its run.mcap drawn again, a moment shown, or published over ROS 2.

The command sits above :mod:`m4bt.observe` (which reads the logs) and :mod:`m4bt.ros` (which
publishes them), so that neither of the two imports the other's side of it.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path

from m4bt.observe.replay import (
    EXIT_BAD_FOLDER,
    EXIT_INCOMPLETE,
    EXIT_OK,
    IncompleteRunError,
    ReplayError,
    describe_end,
    print_state,
    read_run,
    render_again,
    state_at,
    tree_order,
)


def cli_main(argv: Sequence[str]) -> int:
    """``m4bt replay RUN_FOLDER [--at T] [--ros] [--output PNG]``."""
    parser = argparse.ArgumentParser(
        prog="m4bt replay",
        description=(
            "Replay a run folder from its run.mcap: draw report.png again, show a moment, or publish it."
        ),
        epilog=(
            "exit status: 0 done, 1 the log is cut short (what it had was used), "
            "2 not a run folder of this m4bt"
        ),
    )
    parser.add_argument("folder", type=Path, help="a run folder (with run.mcap)")
    parser.add_argument(
        "--at", type=float, default=None, metavar="T", help="show tree, blackboard and mode at T s"
    )
    parser.add_argument("--json", action="store_true", help="with --at: print the state as JSON")
    parser.add_argument(
        "--output", type=Path, default=None, help="where to draw report.png (default: the folder)"
    )
    parser.add_argument("--ros", action="store_true", help="publish the recorded topics over ROS 2")
    parser.add_argument("--rate", type=float, default=1.0, help="with --ros: playback speed (1 = real time)")
    parser.add_argument(
        "--wait-subscriber-s",
        type=float,
        default=1.0,
        help="with --ros: wait this long for a first subscriber before publishing (default 1 s)",
    )
    own = list(argv)
    if "--ros-args" in own:
        own = own[: own.index("--ros-args")]
    args = parser.parse_args(own)
    try:
        log = read_run(args.folder)
        print(describe_end(log), file=sys.stderr)
        if args.ros:
            if args.rate <= 0:
                raise ReplayError(f"--rate must be above 0, got {args.rate}")
            try:
                from m4bt.ros.replay import publish_run
            except ModuleNotFoundError as error:
                raise ReplayError(f"--ros needs ROS 2 (pip install 'm4bt[ros]'): {error}") from None
            publish_run(log, rate=args.rate, wait_subscriber_s=args.wait_subscriber_s)
        elif args.at is not None:
            state = state_at(log, args.at, tree_order(args.folder))
            if args.json:
                print(json.dumps(state, indent=2))
            else:
                print_state(state)
        else:
            output = args.output if args.output is not None else args.folder / "report.png"
            render_again(args.folder, log, output)
            print(f"m4bt replay: drew {output}", file=sys.stderr)
    except IncompleteRunError as error:
        print(f"m4bt replay: {error}", file=sys.stderr)
        return EXIT_INCOMPLETE
    except ReplayError as error:
        print(f"m4bt replay: {error}", file=sys.stderr)
        return EXIT_BAD_FOLDER
    return EXIT_OK if log.cut_at_byte is None else EXIT_INCOMPLETE
