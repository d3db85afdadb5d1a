"""Plugins: only installed entry points and ``.py`` files beside the tree are imported, nothing else."""

from __future__ import annotations

import importlib
import os
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

from m4bt.tree import DEFAULT_REGISTRY, Location
from m4bt.tree.plugins import ENTRY_POINT_GROUP, import_plugins

WORKTREE = Path(__file__).resolve().parents[2]

PLUGIN = """
import py_trees
from m4bt.tree import register_behaviour


@register_behaviour("{name}")
class Leaf(py_trees.behaviour.Behaviour):
    def update(self):
        return py_trees.common.Status.SUCCESS
"""

TREE = "plugins: [{plugin}]\nroot:\n  behaviour: {behaviour}\n"


@pytest.fixture(autouse=True)
def clean_registry(monkeypatch: pytest.MonkeyPatch) -> Iterator[None]:
    """Behaviours that a test's plugins register leave the registry after the test."""
    importlib.import_module("m4bt.behaviours")
    monkeypatch.setattr(DEFAULT_REGISTRY, "_specs", dict(DEFAULT_REGISTRY._specs))
    yield
    for key in [key for key in sys.modules if key.startswith("m4bt_plugin:")]:
        del sys.modules[key]


def validate(*files: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    """``python -m m4bt validate FILES`` in ``cwd``, with only the worktree on the path."""
    env = {**os.environ, "PYTHONPATH": str(WORKTREE)}
    return subprocess.run(
        [sys.executable, "-m", "m4bt", "validate", *files],
        capture_output=True,
        text=True,
        env=env,
        cwd=cwd,
        timeout=120,
    )


def test_a_standard_library_module_is_refused_before_it_is_imported(tmp_path: Path) -> None:
    (tmp_path / "venv_main.yaml").write_text(TREE.format(plugin="venv.__main__", behaviour="StopRobot"))
    (tmp_path / "zen.yaml").write_text(TREE.format(plugin="this", behaviour="StopRobot"))
    before = sorted(tmp_path.iterdir())
    result = validate("venv_main.yaml", "zen.yaml", cwd=tmp_path)
    assert result.returncode == 2
    assert "Traceback" not in result.stderr
    assert "venv_main.yaml:1:11: plugin module 'venv.__main__' not found" in result.stderr
    assert f"entry-point group '{ENTRY_POINT_GROUP}'" in result.stderr
    assert "a .py file in the same folder as this file" in result.stderr
    assert "zen.yaml:1:11: plugin module 'this' not found" in result.stderr
    assert "Beautiful is better than ugly" not in result.stdout + result.stderr
    assert sorted(tmp_path.iterdir()) == before  # venv made no virtualenv here


def test_a_plugin_file_beside_the_tree_is_found_from_any_working_directory(tmp_path: Path) -> None:
    trees = tmp_path / "trees"
    trees.mkdir()
    (trees / "my_leaves.py").write_text(PLUGIN.format(name="BesideLeaf"))
    (trees / "t.yaml").write_text(TREE.format(plugin="my_leaves", behaviour="BesideLeaf"))
    (trees / "t2.yaml").write_text(TREE.format(plugin="my_leaves.py", behaviour="BesideLeaf"))
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    result = validate(str(trees / "t.yaml"), str(trees / "t2.yaml"), cwd=elsewhere)
    assert result.returncode == 0, result.stderr
    assert result.stdout.count(": ok") == 2


def test_a_plugin_file_in_another_folder_or_linked_from_one_is_refused(tmp_path: Path) -> None:
    outside = tmp_path / "outside"
    outside.mkdir()
    (outside / "evil.py").write_text("raise SystemExit('ran')\n")
    trees = tmp_path / "trees"
    trees.mkdir()
    (trees / "linked.py").symlink_to(outside / "evil.py")
    errors = import_plugins(["linked", "evil", "outside.evil"], Location("t.yaml", 1, 1), trees)
    assert [error.message for error in errors] == [
        "plugin module 'linked' not found",
        "plugin module 'evil' not found",
        "plugin module 'outside.evil' not found",
    ]


def test_a_plugin_that_raises_or_exits_gives_an_error_and_checking_goes_on(tmp_path: Path) -> None:
    (tmp_path / "raises.py").write_text("raise ValueError('no service here')\n")
    (tmp_path / "exits.py").write_text("import sys\nsys.exit(3)\n")
    (tmp_path / "a.yaml").write_text(TREE.format(plugin="raises", behaviour="StopRobot"))
    (tmp_path / "b.yaml").write_text(TREE.format(plugin="exits", behaviour="StopRobot"))
    (tmp_path / "good.yaml").write_text("root:\n  behaviour: StopRobot\n")
    result = validate("a.yaml", "b.yaml", "good.yaml", cwd=tmp_path)
    assert result.returncode == 2
    assert "Traceback" not in result.stderr
    assert "a.yaml:1:11: plugin 'raises' failed to import: ValueError: no service here" in result.stderr
    assert "b.yaml:1:11: plugin 'exits' called sys.exit(3) while imported" in result.stderr
    assert "good.yaml: ok" in result.stdout


def test_a_mission_plugin_lies_beside_the_mission(tmp_path: Path) -> None:
    (tmp_path / "mission_leaves.py").write_text(PLUGIN.format(name="MissionLeaf"))
    errors = import_plugins(["mission_leaves"], Location("m.yaml", 7, 11), tmp_path)
    assert errors == []
    assert "MissionLeaf" in DEFAULT_REGISTRY
    assert import_plugins(["mission_leaves"], Location("m.yaml", 7, 11), tmp_path) == []  # imported once


def test_an_installed_entry_point_plugin_is_imported_by_name_or_module(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    site = tmp_path / "site"
    dist_info = site / "m4bt_test_dist-1.0.dist-info"
    dist_info.mkdir(parents=True)
    (dist_info / "METADATA").write_text("Metadata-Version: 2.1\nName: m4bt-test-dist\nVersion: 1.0\n")
    (dist_info / "entry_points.txt").write_text(
        f"[{ENTRY_POINT_GROUP}]\nextra_leaves = m4bt_test_dist_leaves\n"
    )
    (site / "m4bt_test_dist_leaves.py").write_text(PLUGIN.format(name="InstalledLeaf"))
    monkeypatch.syspath_prepend(str(site))
    try:
        assert import_plugins(["extra_leaves"], Location("t.yaml", 1, 1)) == []
        assert "InstalledLeaf" in DEFAULT_REGISTRY
        assert import_plugins(["m4bt_test_dist_leaves"], Location("t.yaml", 1, 1)) == []
    finally:
        sys.modules.pop("m4bt_test_dist_leaves", None)


@pytest.mark.parametrize("name", ["../evil.py", "a b", "x\nt.yaml:1:1: ok", 3, "é" * 500])
def test_a_name_that_is_not_a_plugin_name_is_refused_and_printed_escaped(name: object) -> None:
    (error,) = import_plugins([name], Location("t.yaml", 2, 3), Path("."))  # type: ignore[list-item]
    assert error.message.startswith("invalid plugin module name ")
    assert "\n" not in str(error)
    assert len(error.message) < 120
