"""Files that someone sent: they never run code, never exhaust the machine, never forge output.

Each kind of hostile file is refused with file:line:col, quickly, without a traceback.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from m4bt.executive.mission import MAX_GOALS, validate_mission
from m4bt.sim.world import MAX_FEATURE_PARTS, MAX_WORLD_CELLS, MAX_WORLD_FEATURES
from m4bt.tree import TreeLoadError, load_yaml_file
from m4bt.tree.yaml_source import (
    MAX_ALIAS_EXPANSION_NODES,
    MAX_FILE_BYTES,
    MAX_INTEGER_DIGITS,
    MAX_NESTING_DEPTH,
)

ROOT = Path(__file__).resolve().parents[1]
TREE = ROOT / "trees" / "default.yaml"


@pytest.fixture(autouse=True)
def in_tmp_path(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Errors name files relative to the working directory: work in the test's folder."""
    monkeypatch.chdir(tmp_path)


def alias_bomb(levels: int = 9, width: int = 9) -> str:
    """A 'billion laughs' mapping: each anchor lists ``width`` aliases of the one before."""
    lines = ["  l0: &l0 [" + ", ".join(["lol"] * width) + "]"]
    for level in range(1, levels):
        lines.append(f"  l{level}: &l{level} [" + ", ".join([f"*l{level - 1}"] * width) + "]")
    return "\n".join(lines) + "\n"


def errors_of(path: Path) -> list[str]:
    with pytest.raises(TreeLoadError) as raised:
        load_yaml_file(path)
    return [str(error) for error in raised.value.errors]


def m4bt(*args: str, cwd: Path, timeout_s: float = 60.0) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.run(
        [sys.executable, "-m", "m4bt", *args],
        capture_output=True,
        text=True,
        env=env,
        cwd=cwd,
        timeout=timeout_s,
    )


def test_an_alias_bomb_in_a_tree_is_refused_at_its_first_alias(tmp_path: Path) -> None:
    path = tmp_path / "t.yaml"
    path.write_text("root: {behaviour: StopRobot}\nparameters:\n" + alias_bomb())
    assert errors_of(path) == [
        f"t.yaml:4:12: aliases expand this file by more than {MAX_ALIAS_EXPANSION_NODES} values "
        f"(expected anchors and aliases that add at most {MAX_ALIAS_EXPANSION_NODES} values)"
    ]


def test_a_few_aliases_and_merge_keys_still_load(tmp_path: Path) -> None:
    path = tmp_path / "t.yaml"
    path.write_text("base: &b {x: 1, y: [1, 2, 3]}\nother: {<<: *b, z: 2}\nmore: [*b, *b]\n")
    data = load_yaml_file(path)
    assert data["other"] == {"x": 1, "y": [1, 2, 3], "z": 2}
    assert data["more"] == [data["base"], data["base"]]


def test_an_alias_bomb_in_a_mission_ends_validate_and_run_in_seconds(tmp_path: Path) -> None:
    mission = tmp_path / "m.yaml"
    mission.write_text(f"tree: {TREE}\ngoals: *l8\nconfig:\n  x: &x 1\n" + "anchors:\n" + alias_bomb())
    for command in ("validate", "run"):
        result = m4bt(command, str(mission), cwd=tmp_path, timeout_s=60)
        assert "Traceback" not in result.stderr
        assert result.returncode == 2
        assert "aliases expand this file by more than" in result.stderr or "alias" in result.stderr
        assert len(result.stderr) < 2000


def test_deep_nesting_is_refused_not_a_recursion_error(tmp_path: Path) -> None:
    path = tmp_path / "t.yaml"
    path.write_text("root: " + "[" * 10_000 + "]" * 10_000 + "\n")
    (error,) = errors_of(path)
    assert error.startswith(f"t.yaml:1:{7 + MAX_NESTING_DEPTH - 1}: nested deeper than {MAX_NESTING_DEPTH}")
    block = tmp_path / "b.yaml"
    block.write_text("".join(f"{'  ' * level}k{level}:\n" for level in range(200)) + "  " * 200 + "v: 1\n")
    (error,) = errors_of(block)
    assert f"nested deeper than {MAX_NESTING_DEPTH} levels" in error


def test_a_huge_integer_is_refused_at_its_line(tmp_path: Path) -> None:
    path = tmp_path / "t.yaml"
    path.write_text("root: {behaviour: StopRobot}\nparameters:\n  n: " + "9" * 5000 + "\n")
    assert errors_of(path) == [
        f"t.yaml:3:6: an integer of 5000 digits (expected an integer of at most {MAX_INTEGER_DIGITS} digits)"
    ]
    mission = tmp_path / "m.yaml"
    mission.write_text(f"tree: {TREE}\ngoals: [[{'1' * 400}, 0]]\n")
    result = m4bt("run", str(mission), cwd=tmp_path)
    assert result.returncode == 2
    assert "m.yaml:2:10: an integer of 400 digits" in result.stderr
    assert "Traceback" not in result.stderr


def test_a_file_beyond_the_size_limit_is_refused_before_it_is_parsed(tmp_path: Path) -> None:
    path = tmp_path / "big.yaml"
    path.write_text("root: {behaviour: StopRobot}\ndoc: '" + "x" * MAX_FILE_BYTES + "'\n")
    assert errors_of(path) == [
        f"big.yaml:1:1: tree file too large: more than {MAX_FILE_BYTES} bytes "
        f"(expected at most {MAX_FILE_BYTES} bytes)"
    ]


def test_a_newline_in_a_node_name_cannot_forge_a_line_of_output(tmp_path: Path) -> None:
    (tmp_path / "t.yaml").write_text(
        'root:\n  sequence: "S\\nforged.yaml: ok"\n  memory: true\n  children: [{behaviour: Nope}]\n'
    )
    result = m4bt("validate", "t.yaml", cwd=tmp_path)
    assert result.returncode == 2
    lines = (result.stdout + result.stderr).splitlines()
    assert not any(line.startswith("forged.yaml") for line in lines)
    assert any("/S\\nforged.yaml: ok/Nope: unknown behaviour 'Nope'" in line for line in lines)
    shown = m4bt("show", "t.yaml", cwd=tmp_path)
    assert "forged" not in shown.stdout.replace("S\\nforged", "")


@pytest.mark.parametrize(
    ("name", "escaped"),
    [("Pl\\u0430n", "'Pl\\u0430n'"), ("Pla\\u200bn", "'Pla\\u200bn'"), ("Plan\\u00a0", "'Plan\\xa0'")],
)
def test_sibling_names_that_differ_only_invisibly_are_an_error(
    tmp_path: Path, name: str, escaped: str
) -> None:
    (tmp_path / "t.yaml").write_text(
        "root:\n  sequence: S\n  memory: true\n  children:\n"
        '    - {behaviour: StopRobot, name: "Plan"}\n'
        f'    - {{behaviour: StopRobot, name: "{name}"}}\n'
    )
    result = m4bt("validate", "t.yaml", cwd=tmp_path)
    assert result.returncode == 2
    assert (
        f"t.yaml:6:7: /S: node name {escaped} looks the same as its sibling 'Plan' (line 5)" in result.stderr
    )


def test_sibling_names_that_look_different_are_fine(tmp_path: Path) -> None:
    (tmp_path / "t.yaml").write_text(
        "root:\n  sequence: S\n  memory: true\n  children:\n"
        '    - {behaviour: StopRobot, name: "Plan"}\n    - {behaviour: StopRobot, name: "plan 2"}\n'
    )
    assert m4bt("validate", "t.yaml", cwd=tmp_path).returncode == 0


def world_mission(tmp_path: Path, world: str, goals: str = "[[2.0, 2.0]]") -> Path:
    path = tmp_path / "m.yaml"
    path.write_text(f"tree: {TREE}\nbackend: sim\ngoals: {goals}\nworld:\n{world}")
    return path


def test_a_world_too_large_to_build_is_refused_at_its_size(tmp_path: Path) -> None:
    path = world_mission(tmp_path, "  size_m: [1000000.0, 1000000.0]\n  resolution_m: 0.01\n")
    (error,) = [str(e) for e in validate_mission(path)]
    assert error.startswith("m.yaml:6:17: this world needs 1e+16 height-field cells")
    assert f"at most {MAX_WORLD_CELLS} cells" in error


def test_too_many_features_are_refused_before_any_is_drawn(tmp_path: Path) -> None:
    generate = world_mission(tmp_path, "  size_m: [10.0, 10.0]\n  generate: {seed: 1, boxes: 100000000}\n")
    (error,) = [str(e) for e in validate_mission(generate)]
    assert error.startswith(f"m.yaml:6:30: generate.boxes must be at most {MAX_WORLD_FEATURES}")
    stones = world_mission(
        tmp_path,
        "  size_m: [10.0, 10.0]\n  features:\n"
        "    - {type: rubble, x: 5, y: 5, radius_m: 1, stone_size_m: 0.1, count: 100000000}\n",
    )
    (error,) = [str(e) for e in validate_mission(stones)]
    assert error.startswith(f"m.yaml:7:73: rubble.count must be between 1 and {MAX_FEATURE_PARTS}")
    listed = world_mission(
        tmp_path,
        "  size_m: [10.0, 10.0]\n  features: [" + ", ".join(["{type: floor_noise}"] * 10_001) + "]\n",
    )
    (error,) = [str(e) for e in validate_mission(listed)]
    assert error.startswith("m.yaml:6:13: 'features' lists 10001 features")


@pytest.mark.parametrize(
    ("feature", "message"),
    [
        ("{type: box, x: 5, y: 5, length_m: -1, width_m: 1, height_m: 1}", "box.length_m must be a positive"),
        ("{type: box, x: 5, y: 5, length_m: 1, width_m: 0, height_m: 1}", "box.width_m must be a positive"),
        ("{type: gap, x: 5, y: 5, length_m: 1, width_m: 1, depth_m: 0}", "gap.depth_m must be a positive"),
        ("{type: wall, x0: 1, y0: 1, x1: 5, y1: 1, thickness_m: -0.1}", "wall.thickness_m must be a"),
        ("{type: floor_noise, amplitude_m: -0.01}", "floor_noise.amplitude_m must be a size >= 0"),
    ],
)
def test_a_feature_with_a_zero_or_negative_size_is_refused(
    tmp_path: Path, feature: str, message: str
) -> None:
    path = world_mission(tmp_path, f"  size_m: [10.0, 10.0]\n  features:\n    - {feature}\n")
    (error,) = [str(e) for e in validate_mission(path)]
    assert error.startswith("m.yaml:7:") and message in error


def test_too_many_goals_are_refused_at_the_goals(tmp_path: Path) -> None:
    goals = "[" + ", ".join(["[1, 1]"] * (MAX_GOALS + 1)) + "]"
    path = tmp_path / "m.yaml"
    path.write_text(f"tree: {TREE}\ngoals: {goals}\n")
    errors = [str(e) for e in validate_mission(path)]
    assert errors == [f"m.yaml:2:8: {MAX_GOALS + 1} goals (expected at most {MAX_GOALS} goals)"]


def test_an_unbounded_value_is_not_printed_in_full(tmp_path: Path) -> None:
    path = tmp_path / "m.yaml"
    path.write_text(f"tree: {TREE}\ngoals: [[" + ", ".join(["1"] * 100_000) + "]]\n")
    errors = [str(e) for e in validate_mission(path)]
    assert len(errors) == 1 and "goal 1 is not [x, y]" in errors[0]
    assert len(errors[0]) < 300
