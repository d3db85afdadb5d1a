"""``m4bt run``: run a mission on its backend, write its run folder (:mod:`m4bt.report`), print a summary."""

from __future__ import annotations

import argparse
import difflib
import json
import signal
import sys
from collections.abc import Sequence
from pathlib import Path
from types import FrameType
from typing import IO

from m4bt import report
from m4bt.executive.backends import BackendUnavailableError, resolve_backend
from m4bt.executive.mission import (
    DEFAULT_MISSION_FILE,
    GOALS_KEY,
    Mission,
    load_checked_mission,
)
from m4bt.executive.runner import MissionOutcome, run_mission
from m4bt.exits import EXIT_INTERRUPTED, bad_input_errors
from m4bt.observe import session
from m4bt.tree import LeafOverride, Location, TreeError, TreeLoadError, load_yaml_file, validate_file
from m4bt.tree.yaml_source import display_path


def mission_path_problem(path: Path) -> str:
    """Why ``path`` cannot be a mission file, for a person ('' when it may be one): a folder, a
    missing file (with the names it may be a typo of), or a tree file."""
    if path.is_dir():
        inside = sorted(str(found) for found in path.glob("*.yaml"))[:5]
        listing = f": {', '.join(inside)}" if inside else ""
        return f"{path} is a folder; name a mission file in it{listing}"
    if not path.exists():
        folder = path.parent if path.parent.is_dir() else Path(".")
        candidates = [str(found) for found in folder.glob("*.yaml")] + [
            str(found) for found in Path("missions").glob("*.yaml")
        ]
        close = difflib.get_close_matches(str(path), sorted(set(candidates)), n=2, cutoff=0.75)
        hint = f"; did you mean {' or '.join(close)}?" if close else ""
        return f"mission file {path} not found{hint}"
    is_tree = path.suffix.lower() == ".xml"  # a BehaviorTree.CPP tree, never a mission
    if not is_tree:
        try:
            data = load_yaml_file(path, what="mission file")
        except TreeLoadError:
            return ""  # load_mission reports the problem with its line
        is_tree = "root" in data and "tree" not in data
    if is_tree:
        return (
            f"{path} is a tree file, not a mission: a mission file names it ('tree: {path.name}') with its "
            f"goals and world; run one with 'm4bt run missions/default.yaml', or draw this tree with "
            f"'m4bt show {path}' (docs/missions.md)"
        )
    return ""


class RunInterrupts:
    """What Ctrl-C does in ``m4bt run``: the first cancels the mission (the tree is halted, the
    robot stopped) and the run folder is still written; another one, before or while the report
    is drawn, leaves ``report.png`` out once ``summary.json`` is written, and never before."""

    def __init__(self, stream: IO[str]) -> None:
        self.stream = stream
        self.count = 0
        self.summary_written = False

    def during_run(self) -> None:
        """Called by the run's SIGINT handler (the mission is already being cancelled)."""
        self.count += 1
        if self.count == 1:
            print(
                "\nm4bt run: cancelling, writing the report… (Ctrl-C again: summary.json only)",
                file=self.stream,
            )

    def during_report(self, signum: int, frame: FrameType | None) -> None:
        """SIGINT handler while the run folder is written."""
        self.count += 1
        if self.summary_written:
            raise KeyboardInterrupt
        print("\nm4bt run: writing summary.json, then stopping", file=self.stream)

    def after_summary(self) -> None:
        """Called once ``summary.json`` is on disk: stop now if a second Ctrl-C came."""
        self.summary_written = True
        if self.count >= 2:
            raise KeyboardInterrupt


EXIT_SUCCEEDED, EXIT_MISSION_DID_NOT_SUCCEED, EXIT_BAD_MISSION, EXIT_NO_BACKEND = 0, 1, 2, 3


def _substitution_override(rules_file: Path, mission: Mission) -> tuple[LeafOverride | None, list[TreeError]]:
    """The leaf override of a rules file, or the file's errors (a pattern that matches no leaf
    of the mission's tree is one: it is usually a typo)."""
    from m4bt.tree.substitution import load_substitution_rules, substitution

    try:
        rules = load_substitution_rules(rules_file)
    except TreeLoadError as error:
        return None, error.errors
    override, used = substitution(rules)
    validate_file(
        mission.tree_file,
        parameters=mission.parameters,
        supplied_keys=[GOALS_KEY],
        trees_root=mission.trees_root,
        leaf_override=override,
    )
    unused = sorted(set(rules) - used)
    where = Location(display_path(rules_file))
    return override, [
        TreeError.at(where, f"substitution pattern {pattern!r} matches no leaf") for pattern in unused
    ]


def cli_main(argv: Sequence[str]) -> int:
    """``m4bt run [MISSION]``: run a mission on its backend, write its run folder, print its summary."""
    parser = argparse.ArgumentParser(
        prog="m4bt run",
        description=(
            "Run a mission file (missions/*.yaml) on its backend. A live progress line shows the run; "
            "the run folder gets summary.json, events.jsonl and report.png; one summary line is printed "
            "(the whole summary as JSON with --json)."
        ),
        epilog=(
            "exit status: 0 succeeded, 1 failed or canceled (the reason is printed), 2 bad input (a "
            "mission, tree, world, config value or weights file), 3 internal error or backend not "
            "available, 130 interrupted. Ctrl-C cancels the mission (the tree is halted, the robot "
            "stopped) and the run folder is still written; a second Ctrl-C writes summary.json only."
        ),
    )
    parser.add_argument(
        "mission",
        type=Path,
        nargs="?",
        default=DEFAULT_MISSION_FILE,
        help=f"mission file (default: {DEFAULT_MISSION_FILE})",
    )
    parser.add_argument(
        "--output",
        "--out",
        dest="output",
        type=Path,
        default=None,
        help="run folder (default: a new folder runs/<mission name>-NNN)",
    )
    parser.add_argument(
        "--show-tree", action="store_true", help="print a unicode snapshot of the tree each tick"
    )
    parser.add_argument("--quiet", action="store_true", help="no live progress line")
    parser.add_argument(
        "--json", action="store_true", help="print the whole summary as JSON instead of one line"
    )
    parser.add_argument(
        "--trees-root",
        type=Path,
        help="folder that the tree's includes may not leave (default: the mission's trees_root, "
        "else the tree file's folder)",
    )
    parser.add_argument(
        "--substitute",
        type=Path,
        metavar="FILE",
        help="replace leaves by scripted ones, as a YAML or JSON rules file says (docs/testing.md)",
    )
    session.add_watch_arguments(parser, "the run")
    parser.add_argument(
        "--no-logs", action="store_true", help="write no tree.btlog and run.mcap (events.jsonl only)"
    )
    args = parser.parse_args(list(argv))
    not_a_mission = mission_path_problem(args.mission)
    if not_a_mission:
        print(f"m4bt run: {not_a_mission}", file=sys.stderr)
        return EXIT_BAD_MISSION
    try:
        mission = load_checked_mission(args.mission, trees_root=args.trees_root)
    except TreeLoadError as error:
        for problem in error.errors:
            print(problem, file=sys.stderr)
        return EXIT_BAD_MISSION
    leaf_override: LeafOverride | None = None
    problems: list[TreeError] = []
    if args.substitute is not None:
        leaf_override, problems = _substitution_override(args.substitute, mission)
    if problems:
        for problem in problems:
            print(problem, file=sys.stderr)
        return EXIT_BAD_MISSION
    try:
        factory = resolve_backend(mission.backend)
    except BackendUnavailableError as error:
        print(f"m4bt run: {error}. The mission and its tree are valid; nothing was run.", file=sys.stderr)
        return EXIT_NO_BACKEND
    try:
        backend = factory(mission)
    except TreeLoadError as error:
        for problem in error.errors:
            print(problem, file=sys.stderr)
        return EXIT_BAD_MISSION
    except bad_input_errors() as error:  # a bad weights file or configuration value: no traceback
        print(f"m4bt run: {error}", file=sys.stderr)
        return EXIT_BAD_MISSION
    watch = session.watchers_from_arguments("m4bt run", mission, backend.clock, args)
    if watch is None:
        backend.close()
        return EXIT_BAD_MISSION
    out = args.output if args.output is not None else report.new_run_folder(Path("runs"), mission.file.stem)
    run_logs = session.open_run_logs(
        out / report.EVENTS_FILE,
        None if args.no_logs else out,
        mission,
        backend.services,
        backend.clock,
        watch,
    )
    events, logs = run_logs.events, run_logs.logs
    progress = (
        None
        if args.quiet or args.show_tree
        else report.ProgressLine.for_backend(sys.stderr, backend, mission.config, len(mission.goals))
    )
    interrupts = RunInterrupts(sys.stderr)
    try:
        result = run_mission(
            mission,
            backend,
            events=events,
            show_tree=print if args.show_tree else None,
            on_tick=progress.update if progress is not None else None,
            install_sigint=True,
            on_sigint=interrupts.during_run,
            leaf_override=leaf_override,
            observers=run_logs.observers,
            tap_services=run_logs.tap_services,
        )
    finally:
        events.close()
        watch.close()
        if progress is not None:
            progress.finish()
    previous_handler = signal.signal(signal.SIGINT, interrupts.during_report)
    try:
        record = backend.run_record() if isinstance(backend, report.RecordingBackend) else None
        if logs is not None:
            logs.close(record)
        summary = report.write_run_folder(
            out,
            mission.file,
            result,
            events.events,
            record,
            mission.config.report,
            after_summary=interrupts.after_summary,
        )
    except KeyboardInterrupt:
        print(f"m4bt run: interrupted: wrote {out / report.SUMMARY_FILE}, not the report", file=sys.stderr)
        return EXIT_INTERRUPTED
    finally:
        signal.signal(signal.SIGINT, previous_handler)
        backend.close()
    if args.json:
        print(json.dumps(summary | {"folder": str(out)}, indent=2))
    else:
        print(report.summary_line(summary, out))
    if result.outcome == MissionOutcome.SUCCEEDED:
        return EXIT_SUCCEEDED
    print(f"m4bt run: mission {result.outcome.value}: {result.reason.value} (see {out})", file=sys.stderr)
    return EXIT_MISSION_DID_NOT_SUCCEED
