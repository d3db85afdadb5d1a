"""A mission file read and checked: its tree, parameters, configuration, goals, plugins and backend.

A mission file (``missions/*.yaml``) names a tree file, the tree's parameters, overrides of
:class:`~m4bt.config.M4Config`, the goals, plugin modules, a time limit and a backend; a
backend may add keys of its own (the simulator's ``world:``), which it checks itself
(:mod:`m4bt.executive.backends`). Every problem is a :class:`~m4bt.tree.TreeError` with the
file, line and column.
"""

from __future__ import annotations

import difflib
import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from m4bt.behaviours.services import LeafContext
from m4bt.behaviours.signals import Point2D
from m4bt.config import ConfigProblem, M4Config, apply_overrides, override_problems
from m4bt.executive.backends import DEFAULT_BACKEND, backend_errors, backend_keys, backend_names
from m4bt.planning.geofence import fence_problems, mission_area
from m4bt.tree import (
    LeafOverride,
    LoadedTree,
    Location,
    TreeError,
    TreeLoadError,
    YamlList,
    YamlMap,
    import_plugins,
    load_tree,
    load_yaml_file,
    validate_file,
)
from m4bt.tree.names import bounded_repr

MISSION_KEYS: dict[str, str] = {
    "tree": "the tree file, relative to the mission file",
    "trees_root": "the folder that the tree's includes may not leave, relative to the mission file "
    "(default: the tree file's folder)",
    "parameters": "values for the tree's parameters",
    "config": "overrides of the m4bt configuration (section: {field: value})",
    "goals": "the goals, in order: a list of [x, y] in metres, map frame",
    "plugins": "modules to import (they register behaviours)",
    "time_limit_s": "the mission is CANCELED (MISSION_TIMEOUT) after this much clock time, in seconds",
    "backend": "what the tree drives: the name of a registered backend (m4bt.executive.backends)",
    "doc": "free text, kept for readers",
}
MAX_GOALS = 10_000
"""The most goals a mission file may list."""
GOALS_KEY = "/goals"
"""The blackboard key that holds the goals not yet started (the tree declares it as an input)."""
DEFAULT_MISSION_FILE = Path("missions/default.yaml")
"""What ``m4bt run`` runs when no mission is named (relative to the working directory)."""


@dataclass(frozen=True)
class Mission:
    """A checked mission file. ``config`` has the mission's overrides and time limit applied."""

    file: Path
    tree_file: Path
    parameters: dict[str, Any]
    config: M4Config
    goals: tuple[Point2D, ...]
    plugins: tuple[str, ...]
    backend: str
    trees_root: Path | None = None
    """The folder that the tree's includes may not leave (None: the tree file's folder)."""
    given_keys: frozenset[str] = frozenset()
    """The top-level keys the file gives (a backend checks its own, :func:`validate_mission`)."""

    def initial_values(self) -> dict[str, Any]:
        """What the executive writes to the blackboard before the first tick."""
        return {GOALS_KEY: self.goals}


def _error(where: Location, message: str, **details: Any) -> TreeError:
    return TreeError.at(where, message, **details)


def _config_errors(data: YamlMap) -> tuple[M4Config, list[TreeError]]:
    """Apply the mission's ``config:`` overrides; every bad entry gives an error at its line."""
    overrides = data.get("config")
    if overrides is None:
        return M4Config(), []
    if not isinstance(overrides, YamlMap):
        return M4Config(), [
            _error(data.value_loc("config"), "'config' must be a mapping", expected="section: {...}")
        ]
    config, problems = override_problems(overrides)
    errors = [_error(_override_loc(overrides, problem), f"config: {problem.message}") for problem in problems]
    return (M4Config(), errors) if errors else (config, [])


def _override_loc(overrides: YamlMap, problem: ConfigProblem) -> Location:
    """Where the file gives the first field of ``problem`` that it overrides (its key when the key is
    unknown): the deepest entry of the dotted path that the file holds."""
    for dotted in problem.paths:
        entries, where = overrides, None
        for depth, key in enumerate(parts := dotted.split(".")):
            if not isinstance(entries, YamlMap) or key not in entries:
                break
            last = depth == len(parts) - 1
            where = entries.key_loc(key) if last and problem.unknown_key else entries.value_loc(key)
            entries = entries[key]
        else:
            return where if where is not None else overrides.loc
    return overrides.loc


def _config_section(data: YamlMap, name: str) -> Mapping[str, Any]:
    """The mission's ``config.<name>`` overrides (empty when absent or not a mapping)."""
    config = data.get("config")
    section = config.get(name) if isinstance(config, Mapping) else None
    return section if isinstance(section, Mapping) else {}


def _geofence_errors(data: YamlMap, config: M4Config) -> list[TreeError]:
    """Fence settings that cannot fence plans (:func:`fence_problems`), each at its line."""
    planner = _config_section(data, "planner")
    errors = []
    for problem in fence_problems(config):
        where = planner.value_loc(problem.field) if isinstance(planner, YamlMap) else data.loc
        zones = planner.get(problem.field) if isinstance(planner, YamlMap) else None
        if problem.zone is not None and isinstance(zones, YamlList):
            where = zones.item_loc(problem.zone)
        errors.append(_error(where, f"config: {problem.message}"))
    return errors


def _fenced_goal_errors(data: YamlMap, config: M4Config, goals: tuple[Point2D, ...]) -> list[TreeError]:
    """Goals that the mission's own fence settings keep plans from, each at its line."""
    area = mission_area(config)
    if area is None:
        return []
    goal_list = data.get("goals")
    errors = []
    for index, (x_m, y_m) in enumerate(goals):
        if reason := area.why_fenced(x_m, y_m):
            where = goal_list.item_loc(index) if isinstance(goal_list, YamlList) else data.loc
            errors.append(_error(where, f"goal {index + 1} cannot be planned to: {reason}"))
    return errors


def _goal_errors(data: YamlMap) -> tuple[tuple[Point2D, ...], list[TreeError]]:
    goals = data.get("goals")
    expected = "goals: a non-empty list of [x, y] in metres"
    if not isinstance(goals, YamlList) or not goals:
        where = data.value_loc("goals") if "goals" in data else data.loc
        return (), [_error(where, "a mission needs goals", expected=expected, found=bounded_repr(goals))]
    if len(goals) > MAX_GOALS:
        return (), [
            _error(data.value_loc("goals"), f"{len(goals)} goals", expected=f"at most {MAX_GOALS} goals")
        ]
    parsed: list[Point2D] = []
    errors = []
    for index, goal in enumerate(goals):
        numbers = (
            isinstance(goal, list)
            and len(goal) == 2
            and all(isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) for v in goal)
        )
        if not numbers:
            errors.append(
                _error(
                    goals.item_loc(index),
                    f"goal {index + 1} is not [x, y]",
                    expected="[x, y]",
                    found=bounded_repr(goal),
                )
            )
            continue
        parsed.append((float(goal[0]), float(goal[1])))
    return tuple(parsed), errors


def load_mission(path: str | Path, *, trees_root: Path | None = None) -> Mission:
    """Read and check a mission file; raises :class:`~m4bt.tree.TreeLoadError` with every problem.

    The tree itself is not built here (see :func:`validate_mission` and :func:`build_tree`),
    but the mission's plugins are imported, so that their behaviours can be found.
    ``trees_root`` (``--trees-root``) replaces the mission's own ``trees_root:``.
    """
    mission_path = Path(path)
    data = load_yaml_file(mission_path, what="mission file")
    errors: list[TreeError] = []
    known_keys = MISSION_KEYS | backend_keys()
    for key in data:
        if key not in known_keys:
            errors.append(
                _error(
                    data.key_loc(key),
                    f"unknown mission key {bounded_repr(key)}",
                    expected="one of " + ", ".join(known_keys),
                    found=bounded_repr(key),
                    suggestions=difflib.get_close_matches(str(key), known_keys, n=3, cutoff=0.6),
                )
            )
    tree = data.get("tree")
    tree_file = mission_path
    if not isinstance(tree, str) or not tree:
        where = data.value_loc("tree") if "tree" in data else data.loc
        errors.append(
            _error(
                where, "a mission needs 'tree: <tree file>'", expected="a file name", found=bounded_repr(tree)
            )
        )
    else:
        tree_file = mission_path.parent / tree
        if not tree_file.is_file():
            errors.append(
                _error(data.value_loc("tree"), f"tree file '{tree}' not found", found=str(tree_file))
            )
    if trees_root is None and "trees_root" in data:
        written = data["trees_root"]
        trees_root = mission_path.parent / str(written)
        if not isinstance(written, str) or not written or not trees_root.is_dir():
            errors.append(
                _error(
                    data.value_loc("trees_root"),
                    f"trees_root {written!r} is not a folder",
                    expected="a folder, relative to the mission file",
                    found=str(trees_root),
                )
            )
            trees_root = None
    parameters = data.get("parameters", {})
    if not isinstance(parameters, dict):
        errors.append(
            _error(data.value_loc("parameters"), "'parameters' must be a mapping", expected="name: value")
        )
        parameters = {}
    config, config_errors = _config_errors(data)
    fence_errors = config_errors or _geofence_errors(data, config)
    errors += fence_errors
    goals, goal_errors = _goal_errors(data)
    errors += goal_errors or (_fenced_goal_errors(data, config, goals) if not fence_errors else [])
    plugins = data.get("plugins", YamlList(data.loc))
    if not isinstance(plugins, YamlList):
        errors.append(_error(data.value_loc("plugins"), "'plugins' must be a list", expected="[module, ...]"))
        plugins = YamlList(data.loc)
    locations = [plugins.item_loc(i) for i in range(len(plugins))]
    errors += import_plugins(plugins, locations, mission_path.parent)
    if "time_limit_s" in data:
        limit = data["time_limit_s"]
        if isinstance(limit, bool) or not isinstance(limit, int | float) or not 0 < limit < math.inf:
            errors.append(
                _error(data.value_loc("time_limit_s"), "'time_limit_s' must be a positive number of seconds")
            )
        elif "mission_timeout_s" in _config_section(data, "executive"):
            errors.append(
                _error(
                    data.key_loc("time_limit_s"),
                    "the time limit is given twice (time_limit_s and config.executive.mission_timeout_s)",
                )
            )
        elif not config_errors:
            config = apply_overrides(config, {"executive": {"mission_timeout_s": float(limit)}})
    backend = data.get("backend", DEFAULT_BACKEND)
    names = backend_names()
    if backend not in names:
        errors.append(
            _error(
                data.value_loc("backend"),
                f"unknown backend {bounded_repr(backend)}",
                expected="one of " + ", ".join(names),
                found=bounded_repr(backend),
                suggestions=difflib.get_close_matches(str(backend), names, n=3, cutoff=0.6),
            )
        )
    if errors:
        raise TreeLoadError(errors)
    return Mission(
        file=mission_path,
        tree_file=tree_file,
        parameters=dict(parameters),
        config=config,
        goals=goals,
        plugins=tuple(plugins),
        backend=str(backend),
        trees_root=trees_root,
        given_keys=frozenset(str(key) for key in data),
    )


def validate_mission(path: str | Path, *, trees_root: Path | None = None) -> list[TreeError]:
    """Every problem of a mission file, of its tree and of its backend's keys (the simulator's
    world and goals; empty when all load); needs no services. ``trees_root`` as for
    :func:`load_mission`."""
    try:
        mission = load_mission(path, trees_root=trees_root)
    except TreeLoadError as error:
        return error.errors
    return validate_tree(mission) + backend_errors(mission, set(mission.given_keys))


def load_checked_mission(path: str | Path, *, trees_root: Path | None = None) -> Mission:
    """:func:`load_mission`, and its tree checked too: a TreeLoadError with every problem of either
    (what ``m4bt run`` and ``m4bt ros executive`` do before they build a backend)."""
    mission = load_mission(path, trees_root=trees_root)
    problems = validate_tree(mission)
    if problems:
        raise TreeLoadError(problems)
    return mission


def validate_tree(mission: Mission) -> list[TreeError]:
    """Every problem of the mission's tree, loaded with its parameters, goals and trees root."""
    return validate_file(
        mission.tree_file,
        parameters=mission.parameters,
        supplied_keys=[GOALS_KEY],
        trees_root=mission.trees_root,
    )


def build_tree(
    mission: Mission, context: LeafContext, *, leaf_override: LeafOverride | None = None
) -> LoadedTree:
    """Load the mission's tree with its parameters, the leaves given ``context``."""
    return load_tree(
        mission.tree_file,
        parameters=mission.parameters,
        context=context,
        clock=context.clock,
        leaf_override=leaf_override,
        supplied_keys=[GOALS_KEY],
        trees_root=mission.trees_root,
    )
