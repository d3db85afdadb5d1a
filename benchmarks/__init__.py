"""The code behind ``m4bt bench SUITE``: each suite prints one JSON object of figures.

A suite is a module ``benchmarks/<suite>.py`` with ``run(args) -> dict`` and
``add_arguments(parser)``. Figures go to JSON, never into timed unit tests. Only the
suite that runs is imported, so one suite's heavy or missing dependency (torch, rclpy)
never breaks another.
"""

from __future__ import annotations

import argparse
import importlib
import json
import sys
from collections.abc import Sequence

SUITES = ("tree", "perception", "planning", "drive", "missions", "ros")
USAGE = (
    "Measure how fast m4bt runs on this machine and print the figures (aligned text, or one JSON "
    "object with --json). Suites: tree (loading and ticking the default tree), perception (map "
    "fusion, costmap, CNN), planning (A*, controller, the thesis's scenarios), drive (the wheel "
    "loop against the servo emulator), missions (whole simulated runs; minutes), ros (messages on "
    "real DDS). Figures measured while the machine is busy are not comparable. "
    "'m4bt bench SUITE --help' lists a suite's options."
)
"""What ``m4bt bench --help`` says (the module docstring is for developers)."""


def main(argv: Sequence[str]) -> int:
    """Run one suite and print its figures as JSON (``--json``) or as aligned text."""
    args = list(argv)
    if not args or args[0] not in SUITES:
        parser = argparse.ArgumentParser(prog="m4bt bench", description=USAGE)
        parser.add_argument("suite", choices=SUITES, help="the benchmark suite to run")
        parser.parse_args(args[:1])  # prints usage or the bad choice, and exits
        return 2
    suite = args[0]
    module = importlib.import_module(f"benchmarks.{suite}")
    parser = argparse.ArgumentParser(
        prog=f"m4bt bench {suite}", description=(module.__doc__ or "").strip().splitlines()[0]
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    module.add_arguments(parser)
    options = parser.parse_args(args[1:])
    figures = module.run(options)
    if options.json:
        json.dump(figures, sys.stdout, indent=2, sort_keys=False)
        sys.stdout.write("\n")
    else:
        for key, value in figures.items():
            print(f"{key:<40} {value}")
    return 0
