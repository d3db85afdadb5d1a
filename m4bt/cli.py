"""``m4bt`` command line: one entry point, each command implemented next to its subject.

Each command maps to a ``module:function`` that takes the remaining arguments and
returns an exit status. Modules are imported only when their command runs, so that
``m4bt validate`` does not pay for torch or rclpy.
"""

from __future__ import annotations

import importlib
import signal
import sys
import threading
import traceback
from collections.abc import Callable, Sequence
from types import FrameType

from m4bt.exits import EXIT_BAD_INPUT, EXIT_INTERNAL_ERROR, EXIT_INTERRUPTED, bad_input_errors

# command -> (module, function, one-line help)
COMMANDS: dict[str, tuple[str, str, str]] = {
    "run": ("m4bt.run", "cli_main", "run a mission (simulated unless a robot is attached)"),
    "validate": ("m4bt.tree.commands", "validate_main", "check tree and mission files"),
    "show": ("m4bt.tree.commands", "show_main", "render a tree as ascii, unicode, dot, svg or png"),
    "schema": ("m4bt.tree.commands", "schema_main", "write the JSON Schema of the tree format"),
    "convert": ("m4bt.tree.commands", "convert_main", "convert a tree between YAML and BehaviorTree.CPP XML"),
    "replay": ("m4bt.replay", "cli_main", "replay a run folder: report.png, the state at T, ROS 2"),
    "bench": ("benchmarks", "main", "run a benchmark suite and print JSON figures"),
    "train": ("m4bt.learning.training", "cli_main", "train the traversability CNN"),
    "drive": ("m4bt.hardware.drive", "cli_main", "run the Dynamixel ground drive alone"),
    "dxl-emulator": ("m4bt.hardware.emulator", "cli_main", "serve a Dynamixel emulator on a pty"),
    "mavlink-emulator": (
        "m4bt.hardware.mavlink_emulator",
        "cli_main",
        "emulate a MAVLink autopilot on a UDP port of this machine",
    ),
    "ros": ("m4bt.ros.commands", "cli_main", "run an m4bt ROS 2 node"),
}


def _usage() -> str:
    lines = ["usage: m4bt COMMAND [ARGS...]", "", "commands:"]
    lines += [f"  {name:<13} {help_text}" for name, (_, _, help_text) in COMMANDS.items()]
    lines += ["", "Run 'm4bt COMMAND --help' for a command's options."]
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    """Dispatch ``argv`` (default ``sys.argv[1:]``) to its command; return the exit status."""
    args = list(sys.argv[1:] if argv is None else argv)
    if not args or args[0] in ("-h", "--help"):
        print(_usage())
        return 0 if args else 2
    if args[0] == "--version":
        from m4bt import __version__

        print(__version__)
        return 0
    name, rest = args[0], args[1:]
    if name not in COMMANDS:
        print(f"m4bt: unknown command '{name}'\n\n{_usage()}", file=sys.stderr)
        return 2
    module_name, function_name, _ = COMMANDS[name]
    interrupted = threading.Event()

    def on_sigint(signum: int, frame: FrameType | None) -> None:
        interrupted.set()
        raise KeyboardInterrupt

    # Ctrl-C while a C extension imports (numpy, torch) can surface as an ImportError: the
    # handler remembers that it came, so that it is reported as an interruption, not as a bug.
    in_main_thread = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGINT, on_sigint) if in_main_thread else None
    try:
        command: Callable[[list[str]], int] = getattr(importlib.import_module(module_name), function_name)
        return command(rest)
    except KeyboardInterrupt:
        print(f"\nm4bt {name}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except Exception as error:
        if interrupted.is_set():
            print(f"\nm4bt {name}: interrupted", file=sys.stderr)
            return EXIT_INTERRUPTED
        if isinstance(error, bad_input_errors()):  # the input is wrong, not m4bt: no traceback
            print(f"m4bt {name}: {error}", file=sys.stderr)
            return EXIT_BAD_INPUT
        traceback.print_exc()
        print(f"m4bt {name}: internal error (a bug; please report the traceback above)", file=sys.stderr)
        return EXIT_INTERNAL_ERROR
    finally:
        if previous is not None:
            signal.signal(signal.SIGINT, previous)


if __name__ == "__main__":
    raise SystemExit(main())
