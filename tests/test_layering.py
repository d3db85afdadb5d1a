"""The package layering of ``m4bt/``, read from the source files (``ast``; nothing is imported).

Every import counts: at module level, inside a function (a deferred import is still a
dependency) and under ``TYPE_CHECKING``. The rules (docs/architecture.md, "Rules of the house"):

- no import cycle between modules, and none between the packages of ``m4bt`` (``m4bt.sim``,
  ``m4bt.perception``, ... and the top-level modules such as ``m4bt.executive``);
- perception does not import the simulator;
- only ``m4bt/ros/`` imports rclpy, or any ROS 2 package (messages, rosidl, tf2_ros, ament);
- production code does not import the test harness ``m4bt.testing``.
"""

from __future__ import annotations

import ast
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path

import pytest

M4BT = Path(__file__).resolve().parent.parent / "m4bt"
ROS_PACKAGES = frozenset(
    {"rclpy", "tf2_ros", "ament_index_python", "launch", "launch_ros", "message_filters"}
)
"""Top-level ROS 2 modules, besides every ``*_msgs``/``*_srvs`` message package and ``rosidl*``."""

"""(importing module, imported module), dotted names."""


@dataclass(frozen=True)
class Import:
    """One import statement's target, resolved to a module of the tree where it is one."""

    importer: str
    target: str
    """The module imported (for ``from a.b import c``: ``a.b.c`` when that is a module, else ``a.b``)."""
    path: Path
    line: int

    def where(self) -> str:
        return f"{self.path}:{self.line}: {self.importer} imports {self.target}"


def module_files(root: Path) -> dict[str, Path]:
    """Dotted module name -> file, for every ``.py`` under ``root`` (a package named ``root.name``)."""
    modules: dict[str, Path] = {}
    for path in sorted(root.rglob("*.py")):
        parts = list(path.relative_to(root.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts.pop()
        modules[".".join(parts)] = path
    return modules


def imports_of(root: Path) -> list[Import]:
    """Every import of every module under ``root``, with its file and line."""
    modules = module_files(root)
    found: list[Import] = []
    for module, path in modules.items():
        package = module if path.name == "__init__.py" else module.rpartition(".")[0]
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), str(path))):
            if isinstance(node, ast.Import):
                targets = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    anchor = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                    base = ".".join([*anchor, *([base] if base else [])])
                targets = [
                    f"{base}.{alias.name}" if f"{base}.{alias.name}" in modules else base
                    for alias in node.names
                ]
            else:
                continue
            found += [Import(module, target, path, node.lineno) for target in targets]
    return found


def owning_module(name: str, modules: Iterable[str]) -> str | None:
    """The longest module of the tree that ``name`` is or lies in (``a.b.C`` -> ``a.b``), else None."""
    known = set(modules)
    while name and name not in known:
        name = name.rpartition(".")[0]
    return name or None


def is_ros(top_level: str) -> bool:
    """Whether a top-level module name is a ROS 2 package (rclpy, messages, rosidl, ...)."""
    return (
        top_level in ROS_PACKAGES
        or top_level.startswith("rosidl")
        or top_level.endswith(("_msgs", "_srvs", "_interfaces"))
    )


def package_of(module: str) -> str:
    """The layer a module belongs to: ``m4bt.sim.world`` -> ``m4bt.sim``, ``m4bt.report`` -> itself."""
    return ".".join(module.split(".")[:2])


def cycles(graph: Mapping[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one node (Tarjan's algorithm, iterative)."""
    index: dict[str, int] = {}
    lowest: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []
    for start in sorted(graph):
        if start in index:
            continue
        work: list[tuple[str, list[str]]] = [(start, sorted(graph.get(start, ())))]
        index[start] = lowest[start] = len(index)
        stack.append(start)
        on_stack.add(start)
        while work:
            node, successors = work[-1]
            if successors:
                successor = successors.pop(0)
                if successor not in index:
                    index[successor] = lowest[successor] = len(index)
                    stack.append(successor)
                    on_stack.add(successor)
                    work.append((successor, sorted(graph.get(successor, ()))))
                elif successor in on_stack:
                    lowest[node] = min(lowest[node], index[successor])
                continue
            work.pop()
            if work:
                lowest[work[-1][0]] = min(lowest[work[-1][0]], lowest[node])
            if lowest[node] == index[node]:
                component: list[str] = []
                while True:
                    member = stack.pop()
                    on_stack.discard(member)
                    component.append(member)
                    if member == node:
                        break
                if len(component) > 1:
                    found.append(sorted(component))
    return sorted(found)


@dataclass(frozen=True)
class Layering:
    """What breaks the rules in a tree of modules."""

    module_cycles: list[list[str]]
    package_cycles: list[list[str]]
    forbidden: list[str]
    """``file:line: importer imports target (rule)`` for each forbidden edge."""


def check_layering(root: Path) -> Layering:
    """Apply the rules to the package at ``root``."""
    name = root.name
    modules = module_files(root)
    module_graph: dict[str, set[str]] = {module: set() for module in modules}
    package_graph: dict[str, set[str]] = {package_of(module): set() for module in modules if module != name}
    forbidden: list[str] = []
    for found in imports_of(root):
        top = found.target.split(".")[0]
        if is_ros(top) and not found.importer.startswith(f"{name}.ros"):
            forbidden.append(f"{found.where()} (only {name}/ros/ imports ROS 2)")
        if top != name:
            continue
        target = owning_module(found.target, modules)
        if target is None or target == found.importer:
            continue
        module_graph[found.importer].add(target)
        if package_of(found.importer) == f"{name}.perception" and package_of(target) == f"{name}.sim":
            forbidden.append(f"{found.where()} (perception must not import sim)")
        if target == f"{name}.testing" and found.importer != f"{name}.testing":
            forbidden.append(f"{found.where()} (production code must not import the test harness)")
        source_package, target_package = package_of(found.importer), package_of(target)
        if name not in (source_package, target_package) and source_package != target_package:
            package_graph[source_package].add(target_package)
    return Layering(cycles(module_graph), cycles(package_graph), forbidden)


def write_package(root: Path, files: Mapping[str, str]) -> Path:
    """A package ``root/pkg`` with ``files`` (relative path -> source); returns its folder."""
    package = root / "pkg"
    for relative, source in files.items():
        path = package / relative
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(source, encoding="utf-8")
    return package


# --------------------------------------------------------------------------- the checker itself


def test_the_checker_finds_every_kind_of_breach(tmp_path: Path) -> None:
    package = write_package(
        tmp_path,
        {
            "__init__.py": "",
            "testing.py": "from pkg.runner import run\n",
            "runner.py": "def run() -> None:\n    from pkg import report  # deferred: still an edge\n",
            "report.py": (
                "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from pkg.runner import run\n"
            ),
            "perception/__init__.py": "",
            "perception/labels.py": (
                "from pkg.sim.terrain import Terrain\nimport rclpy\nfrom sensor_msgs.msg import Image\n"
            ),
            "sim/__init__.py": "",
            "sim/terrain.py": "from ..perception import labels\nclass Terrain: ...\n",
            "sim/backend.py": "from pkg.testing import helper\n",
            "ros/__init__.py": "",
            "ros/node.py": "import rclpy.node\nfrom . import other\n",
            "ros/other.py": "from .node import x\n",
        },
    )
    layering = check_layering(package)
    assert layering.module_cycles == [
        ["pkg.perception.labels", "pkg.sim.terrain"],
        ["pkg.report", "pkg.runner"],
        ["pkg.ros.node", "pkg.ros.other"],
    ]
    assert layering.package_cycles == [["pkg.perception", "pkg.sim"], ["pkg.report", "pkg.runner"]]
    assert layering.forbidden == [
        f"{package}/perception/labels.py:1: pkg.perception.labels imports pkg.sim.terrain "
        "(perception must not import sim)",
        f"{package}/perception/labels.py:2: pkg.perception.labels imports rclpy "
        "(only pkg/ros/ imports ROS 2)",
        f"{package}/perception/labels.py:3: pkg.perception.labels imports sensor_msgs.msg "
        "(only pkg/ros/ imports ROS 2)",
        f"{package}/sim/backend.py:1: pkg.sim.backend imports pkg.testing "
        "(production code must not import the test harness)",
    ]


def test_the_checker_passes_a_clean_tree(tmp_path: Path) -> None:
    package = write_package(
        tmp_path,
        {
            "__init__.py": "",
            "types.py": "",
            "perception/__init__.py": "from pkg.types import *\n",
            "sim/__init__.py": "",
            "sim/world.py": "from pkg.perception import x\nfrom pkg import types\n",
            "ros/__init__.py": "",
            "ros/node.py": "import rclpy\nfrom nav_msgs.msg import Path\n",
            "observe/mcap.py": "from mcap_ros2.decoder import DecoderFactory  # ROS encodings, not ROS\n",
        },
    )
    assert check_layering(package) == Layering([], [], [])


# --------------------------------------------------------------------------- m4bt


@pytest.fixture(scope="module")
def m4bt_layering() -> Layering:
    return check_layering(M4BT)


def test_m4bt_has_no_import_cycle_between_modules(m4bt_layering: Layering) -> None:
    assert m4bt_layering.module_cycles == [], "import cycles between modules of m4bt/"


def test_m4bt_has_no_import_cycle_between_packages(m4bt_layering: Layering) -> None:
    assert m4bt_layering.package_cycles == [], "import cycles between the packages of m4bt/"


def test_m4bt_has_no_forbidden_import(m4bt_layering: Layering) -> None:
    assert m4bt_layering.forbidden == [], "\n".join(m4bt_layering.forbidden)
